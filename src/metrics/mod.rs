//! The paper's pose and focal-length metrics (GP2C, Sec. 4), no GPU, no I/O.
//!
//! Per object ([`object_errors`]): the detection IoU, `e_R` (geodesic rotation distance),
//! `e_t` (relative translation error), `e_Rt` (normalised 3D distance of the transformed model
//! points), `e_f` (relative focal error) and `e_P` (reprojection distance normalised by the
//! ground-truth box diagonal). Over a set of objects ([`Summary`], [`Table`]): `Acc_D0.5`,
//! `MedErr_R`, `Acc_R(pi/6)`, `MedErr_t`, `MedErr_Rt`, `MedErr_f`, `MedErr_P`, `Acc_P0.1` and the
//! `Acc_Rt(threshold)` curve; per category and their mean. Functions take plain types (model
//! points, [`Pose`], [`Intrinsics`], [`Box2`]) so that simulations reuse them.
//!
//! Split: this file holds the per-object formulas, `summary.rs` the aggregation and the table.
//! Matching a predictions file to a dataset's ground truth is `crate::predictions::eval`'s.

mod summary;

pub use summary::{
    ACC_RT_CURVE_STEPS, PAPER_SCALE_MED_ERR_F, PAPER_SCALE_MED_ERR_P, PAPER_SCALE_MED_ERR_R,
    PAPER_SCALE_MED_ERR_RT, PAPER_SCALE_MED_ERR_T, SUMMARY_CSV_HEADER, Summary, Table, TableRow,
    acc_rt_curve, accuracy, curve_thresholds, median,
};

use nalgebra::{Matrix3, Point2, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{CameraModel, Intrinsics, Pose};
use crate::geometry::Box2;

/// `Acc_D0.5`: a detection counts when the IoU with the ground-truth box exceeds this.
pub const DETECTION_IOU_THRESHOLD: f64 = 0.5;

/// `Acc_R(pi/6)`: a rotation counts when `e_R` is below this, in radians (30 degrees).
pub const ROTATION_THRESHOLD_RAD: f64 = std::f64::consts::FRAC_PI_6;

/// `Acc_P0.1`: a projection counts when `e_P` is below this.
pub const PROJECTION_THRESHOLD: f64 = 0.1;

/// Why a metric is undefined for an object.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MetricsError {
    /// `e_t` and `e_Rt` divide by `|t_gt|`.
    #[error("the ground-truth translation is zero")]
    ZeroTranslation,
    /// `e_f` divides by `f_gt`.
    #[error("the ground-truth focal length {f_px} px is not positive")]
    InvalidFocalLength {
        /// The focal length.
        f_px: f64,
    },
    /// `e_Rt` and `e_P` divide by the ground-truth box diagonal.
    #[error("the ground-truth 2D box has no extent")]
    EmptyBox,
    /// `e_Rt` and `e_P` average over the model points.
    #[error("the model has no points")]
    EmptyModel,
    /// A model point is behind the ground-truth camera, so `e_P` is undefined.
    #[error("model point {index} is behind the ground-truth camera")]
    BehindGroundTruthCamera {
        /// The point.
        index: usize,
    },
    /// An input is NaN or infinite.
    #[error("{what} is not finite")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
}

/// A pose and the intrinsics it is seen through: everything `Proj_{R,t,f}` needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProjectionParams {
    /// `camera_from_object`.
    pub pose: Pose,
    /// Focal length and principal point (image size for `d_img`).
    pub intrinsics: Intrinsics,
}

/// A pose and the full camera it is seen through (principal point, aspect ratio, skew and lens
/// distortion): what `Proj_{R,t,f}` needs for a camera that is not a pinhole.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraProjection {
    /// `camera_from_object`.
    pub pose: Pose,
    /// The camera.
    pub camera: CameraModel,
}

/// The paper's per-object errors.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectErrors {
    /// IoU of the predicted and ground-truth 2D boxes; `None` without a predicted box.
    pub iou: Option<f64>,
    /// `e_R` in radians.
    pub rotation_rad: f64,
    /// `e_t` (relative).
    pub translation: f64,
    /// `e_Rt` (normalised, see [`pose_error`]).
    pub pose: f64,
    /// `e_f` (relative).
    pub focal: f64,
    /// `e_P` (relative to the ground-truth box diagonal).
    pub projection: f64,
}

/// `e_R = |log(R_gt^T R_pred)|_F / sqrt 2`: the angle of the relative rotation in `[0, pi]`,
/// computed as `atan2(|vee(M - M^T)| / 2, (tr M - 1) / 2)`, which stays accurate near 0 and pi.
pub fn rotation_error_rad(r_gt: &Rotation3<f64>, r_pred: &Rotation3<f64>) -> f64 {
    angle_of(&(r_gt.matrix().transpose() * r_pred.matrix()))
}

/// The rotation angle of a rotation matrix (see [`rotation_error_rad`]).
fn angle_of(m: &Matrix3<f64>) -> f64 {
    let cos = (m.trace() - 1.0) / 2.0;
    let sin = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    )
    .norm()
        / 2.0;
    sin.atan2(cos)
}

/// `e_t = |t_gt - t_pred| / |t_gt|`.
pub fn translation_error(t_gt: &Vector3<f64>, t_pred: &Vector3<f64>) -> Result<f64, MetricsError> {
    let norm = t_gt.norm();
    if !is_positive(norm) {
        return Err(MetricsError::ZeroTranslation);
    }
    Ok((t_gt - t_pred).norm() / norm)
}

/// `e_f = |f_gt - f_pred| / f_gt`.
pub fn focal_error(f_gt_px: f64, f_pred_px: f64) -> Result<f64, MetricsError> {
    if !is_positive(f_gt_px) {
        return Err(MetricsError::InvalidFocalLength { f_px: f_gt_px });
    }
    Ok((f_gt_px - f_pred_px).abs() / f_gt_px)
}

/// `e_Rt = avg_X (d_bbox / d_img) |T_gt(X) - T_pred(X)| / |t_gt|` over the model points, with
/// `d_bbox` the diagonal of the ground-truth 2D box and `d_img` the image diagonal.
pub fn pose_error(
    model_points: &[Vector3<f64>],
    gt: &Pose,
    pred: &Pose,
    gt_box: &Box2,
    gt_intrinsics: &Intrinsics,
) -> Result<f64, MetricsError> {
    if model_points.is_empty() {
        return Err(MetricsError::EmptyModel);
    }
    let t_norm = gt.translation.norm();
    if !is_positive(t_norm) {
        return Err(MetricsError::ZeroTranslation);
    }
    let d_bbox = box_diagonal(gt_box)?;
    let d_img = gt_intrinsics.diagonal_px();
    let mean_distance = model_points
        .iter()
        .map(|x| (gt.transform(x) - pred.transform(x)).norm())
        .sum::<f64>()
        / model_points.len() as f64;
    Ok(d_bbox / d_img * mean_distance / t_norm)
}

/// `e_P = avg_X |Proj_gt(X) - Proj_pred(X)| / d_bbox` over the model points. Infinite when a
/// model point is not in front of the predicted camera (a miss for `Acc_P0.1`, last in medians).
pub fn projection_error(
    model_points: &[Vector3<f64>],
    gt: &ProjectionParams,
    pred: &ProjectionParams,
    gt_box: &Box2,
) -> Result<f64, MetricsError> {
    mean_projection_distance(
        model_points,
        |x| gt.intrinsics.project(&gt.pose.transform(x)),
        |x| pred.intrinsics.project(&pred.pose.transform(x)),
        gt_box,
    )
}

/// `e_P` through full cameras: as [`projection_error`], with each side's points projected
/// through its own camera, distortion included. Infinite when a model point does not project
/// through the predicted camera (behind it, or beyond its distortion's valid radius).
pub fn camera_projection_error(
    model_points: &[Vector3<f64>],
    gt: &CameraProjection,
    pred: &CameraProjection,
    gt_box: &Box2,
) -> Result<f64, MetricsError> {
    mean_projection_distance(
        model_points,
        |x| gt.camera.project(&gt.pose.transform(x)),
        |x| pred.camera.project(&pred.pose.transform(x)),
        gt_box,
    )
}

/// `e_P` from the two projections of each model point: their mean distance over the
/// ground-truth box's diagonal. An error where `project_gt` fails, infinite where
/// `project_pred` does.
fn mean_projection_distance(
    model_points: &[Vector3<f64>],
    project_gt: impl Fn(&Vector3<f64>) -> Option<Point2<f64>>,
    project_pred: impl Fn(&Vector3<f64>) -> Option<Point2<f64>>,
    gt_box: &Box2,
) -> Result<f64, MetricsError> {
    if model_points.is_empty() {
        return Err(MetricsError::EmptyModel);
    }
    let d_bbox = box_diagonal(gt_box)?;
    let mut sum = 0.0;
    for (index, x) in model_points.iter().enumerate() {
        let Some(p_gt) = project_gt(x) else {
            return Err(MetricsError::BehindGroundTruthCamera { index });
        };
        let Some(p_pred) = project_pred(x) else {
            return Ok(f64::INFINITY);
        };
        sum += (p_gt - p_pred).norm();
    }
    Ok(sum / model_points.len() as f64 / d_bbox)
}

/// All of the paper's errors of one object seen through full cameras: [`object_errors`] with
/// `e_P` from [`camera_projection_error`]. `e_f` compares `fx` (the focal length of a camera
/// with `fx != fy`, docs/conventions.md).
pub fn object_errors_with_cameras(
    model_points: &[Vector3<f64>],
    gt: &CameraProjection,
    gt_box: &Box2,
    pred: &CameraProjection,
    pred_box: Option<&Box2>,
) -> Result<ObjectErrors, MetricsError> {
    let pinhole = |p: &CameraProjection| ProjectionParams {
        pose: p.pose,
        intrinsics: p.camera.undistorted_intrinsics(),
    };
    let (gt_pinhole, pred_pinhole) = (pinhole(gt), pinhole(pred));
    if gt.camera.is_ideal() && pred.camera.is_ideal() {
        return object_errors(model_points, &gt_pinhole, gt_box, &pred_pinhole, pred_box);
    }
    // Where the full cameras' e_P is defined, so is the pinhole one (the same points in
    // front), so computing it first keeps object_errors' errors and their order.
    let projection = camera_projection_error(model_points, gt, pred, gt_box)?;
    errors_given_projection(
        model_points,
        &gt_pinhole,
        gt_box,
        &pred_pinhole,
        pred_box,
        Some(projection),
    )
}

/// `x > 0`, false for NaN.
fn is_positive(x: f64) -> bool {
    x > 0.0
}

fn box_diagonal(b: &Box2) -> Result<f64, MetricsError> {
    let d = b.diagonal();
    if !d.is_finite() {
        return Err(MetricsError::NonFinite {
            what: "the ground-truth 2D box",
        });
    }
    if !(is_positive(b.width()) || is_positive(b.height())) || !is_positive(d) {
        return Err(MetricsError::EmptyBox);
    }
    Ok(d)
}

/// All of the paper's errors of one object. `gt_box` is the ground-truth 2D box (`d_bbox` and
/// the IoU), `pred_box` the predicted one (`None`: no IoU).
pub fn object_errors(
    model_points: &[Vector3<f64>],
    gt: &ProjectionParams,
    gt_box: &Box2,
    pred: &ProjectionParams,
    pred_box: Option<&Box2>,
) -> Result<ObjectErrors, MetricsError> {
    errors_given_projection(model_points, gt, gt_box, pred, pred_box, None)
}

/// [`object_errors`] with `e_P` given (`None`: the pinhole [`projection_error`]).
fn errors_given_projection(
    model_points: &[Vector3<f64>],
    gt: &ProjectionParams,
    gt_box: &Box2,
    pred: &ProjectionParams,
    pred_box: Option<&Box2>,
    projection: Option<f64>,
) -> Result<ObjectErrors, MetricsError> {
    let finite = |p: &ProjectionParams| {
        p.pose
            .rotation
            .matrix()
            .iter()
            .chain(p.pose.translation.iter())
            .chain([p.intrinsics.f_px, p.intrinsics.cx, p.intrinsics.cy].iter())
            .all(|v| v.is_finite())
    };
    if !finite(gt) {
        return Err(MetricsError::NonFinite {
            what: "the ground truth",
        });
    }
    if !finite(pred) {
        return Err(MetricsError::NonFinite {
            what: "the prediction",
        });
    }
    Ok(ObjectErrors {
        iou: pred_box.map(|b| gt_box.iou(b)),
        rotation_rad: rotation_error_rad(&gt.pose.rotation, &pred.pose.rotation),
        translation: translation_error(&gt.pose.translation, &pred.pose.translation)?,
        pose: pose_error(model_points, &gt.pose, &pred.pose, gt_box, &gt.intrinsics)?,
        focal: focal_error(gt.intrinsics.f_px, pred.intrinsics.f_px)?,
        projection: match projection {
            Some(e_p) => e_p,
            None => projection_error(model_points, gt, pred, gt_box)?,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn rotation_error_identities() {
        let r = Rotation3::from_euler_angles(0.3, 1.0, -2.0);
        assert!(rotation_error_rad(&r, &r) < 1e-15);
        let quarter = r * Rotation3::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2);
        assert!((rotation_error_rad(&r, &quarter) - FRAC_PI_2).abs() < 1e-14);
        let half = r * Rotation3::from_axis_angle(&Vector3::y_axis(), PI);
        assert!((rotation_error_rad(&r, &half) - PI).abs() < 1e-7);
        let tiny = r * Rotation3::from_axis_angle(&Vector3::z_axis(), 1e-9);
        // acos of the trace would lose this to rounding (error ~1e-8); atan2 keeps it.
        assert!((rotation_error_rad(&r, &tiny) - 1e-9).abs() < 1e-15);
        // Symmetric in its arguments.
        assert!((rotation_error_rad(&quarter, &r) - FRAC_PI_2).abs() < 1e-14);
    }

    #[test]
    fn hand_computed_translation_and_focal_errors() {
        let t_gt = Vector3::new(0.0, 0.0, 4.0);
        let t_pred = Vector3::new(0.0, 3.0, 4.0);
        assert_eq!(translation_error(&t_gt, &t_pred), Ok(0.75));
        assert_eq!(
            translation_error(&Vector3::zeros(), &t_pred),
            Err(MetricsError::ZeroTranslation)
        );
        assert_eq!(focal_error(1000.0, 1200.0), Ok(0.2));
        assert_eq!(focal_error(1000.0, 800.0), Ok(0.2));
        assert!(focal_error(0.0, 1.0).is_err());
    }

    /// A pure translation offset `d` moves every point by `|d|`, so
    /// `e_Rt = (d_bbox / d_img) |d| / |t_gt|`.
    #[test]
    fn hand_computed_pose_error() {
        let gt = Pose::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 5.0));
        let pred = Pose::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 6.0));
        let model = [Vector3::new(0.1, 0.2, 0.3), Vector3::new(-0.4, 0.0, 0.1)];
        let k = Intrinsics::centred(500.0, 300, 400); // diagonal 500
        let b = Box2::from([10.0, 10.0, 40.0, 50.0]); // diagonal 50
        let e = pose_error(&model, &gt, &pred, &b, &k).expect("defined");
        assert!((e - 50.0 / 500.0 * 1.0 / 5.0).abs() < 1e-15);
    }

    /// A pure image shift of the principal point by (3, 4) px moves every projection by 5 px.
    #[test]
    fn hand_computed_projection_error() {
        let pose = Pose::new(
            Rotation3::from_euler_angles(0.1, 0.2, 0.3),
            Vector3::new(0.0, 0.0, 3.0),
        );
        let k = Intrinsics::centred(600.0, 640, 480);
        let shifted = Intrinsics {
            cx: k.cx + 3.0,
            cy: k.cy + 4.0,
            ..k
        };
        let model = crate::geometry::box_corners(&Vector3::new(0.5, 0.4, 0.3));
        let b = Box2::from([0.0, 0.0, 60.0, 80.0]); // diagonal 100
        let gt = ProjectionParams {
            pose,
            intrinsics: k,
        };
        let pred = ProjectionParams {
            pose,
            intrinsics: shifted,
        };
        let e = projection_error(&model, &gt, &pred, &b).expect("defined");
        assert!((e - 0.05).abs() < 1e-12);
        assert_eq!(projection_error(&model, &gt, &gt, &b), Ok(0.0));
        let behind = ProjectionParams {
            pose: Pose::new(pose.rotation, -pose.translation),
            intrinsics: k,
        };
        assert_eq!(
            projection_error(&model, &gt, &behind, &b),
            Ok(f64::INFINITY)
        );
        assert_eq!(
            projection_error(&model, &gt, &pred, &Box2::from([1.0, 1.0, 1.0, 1.0])),
            Err(MetricsError::EmptyBox)
        );
    }

    #[test]
    fn object_errors_of_a_perfect_prediction_are_zero() {
        let pose = Pose::new(
            Rotation3::from_euler_angles(0.5, -0.2, 0.8),
            Vector3::new(0.3, -0.1, 4.0),
        );
        let k = Intrinsics::centred(700.0, 640, 480);
        let p = ProjectionParams {
            pose,
            intrinsics: k,
        };
        let model = crate::geometry::box_corners(&Vector3::new(1.0, 0.8, 0.6));
        let b = Box2::from([100.0, 100.0, 300.0, 250.0]);
        let e = object_errors(&model, &p, &b, &p, Some(&b)).expect("defined");
        assert_eq!(e.iou, Some(1.0));
        assert!(e.rotation_rad < 1e-15 && e.translation == 0.0 && e.pose == 0.0);
        assert!(e.focal == 0.0 && e.projection == 0.0);
    }
}
