//! Stage 2 of GP2C: pose and focal length from 2D-3D correspondences (no GPU, no I/O).
//!
//! The pipeline (paper, Sec. 3.2): [`epnp`] with the predicted focal length gives an initial
//! pose; [`refine`] then minimises the mean loss of the reprojection errors jointly over the
//! rotation (so3, right-multiplied updates), the translation and the focal length (7 parameters,
//! or 6 with the focal length fixed) by Levenberg-Marquardt with analytic Jacobians. [`ransac`]
//! (exhaustive over small sets such as the 8 box corners, LO-RANSAC over dense sets) is the
//! outlier-robust alternative to a robust [`Loss`] (with local optimisation that refines the
//! focal length, and a fallback to the all-points solution), and [`refine_multi`] shares one focal length
//! between several objects of an image (1 + 6N parameters). [`solve`] chains the steps.
//!
//! [`solve_with_camera`] and [`refine_multi_with_camera`] run the same pipeline through a full
//! camera (aspect ratio, skew, principal point and lens distortion given; `k1` and the
//! principal point optionally refined): the points are undistorted into the square-pixel
//! pinhole camera, solved there, and refined again in the observed pixels (`camera.rs`).
//!
//! Split by step: `epnp.rs` (general EPnP), `planar.rs` (the homography branch for planar and
//! near-planar point sets), `loss.rs`, `refine.rs` (the LM core, single and multi-object),
//! `p3p.rs` (Grunert's P3P, for 4 and 5 points), `ransac.rs` and `stage2.rs` (the chained
//! pipeline, and the choice between RANSAC's consensus and the all-points solution). The predictions files that feed it are `crate::predictions`'s business.

mod camera;
mod epnp;
mod loss;
mod p3p;
mod planar;
mod ransac;
mod refine;
mod stage2;

pub use camera::{
    CameraRefineResult, CameraRefinement, CameraStage2Result, refine_camera,
    refine_multi_with_camera, solve_with_camera, undistort_points,
};
pub use epnp::{EpnpBranch, EpnpSolution, NEAR_PLANAR_THICKNESS, PLANAR_THICKNESS, epnp};
pub use loss::{DEFAULT_LOSS_SCALE_PX, Loss, RobustForm};
pub use ransac::{
    DEFAULT_RANSAC_THRESHOLD_FRACTION, LOCAL_FOCAL_MIN_INLIERS, MIN_RANSAC_THRESHOLD_PX,
    RansacParams, RansacResult, RansacThreshold, box_diagonal_px, ransac, ransac_exhaustive,
    ransac_lo,
};
pub use refine::{
    MAX_DAMPING, MultiRefineResult, ObjectCorrespondences, RefineParams, RefineResult,
    RefineStatus, refine, refine_multi,
};
pub use stage2::{RansacChoice, RansacOutcome, Stage2Params, Stage2Result, solve};

use nalgebra::{Matrix3, Point2, SymmetricEigen, Vector3};

use crate::camera::{Intrinsics, Pose};

/// The fewest correspondences any Stage 2 solver accepts: EPnP needs 4, and so does the
/// 7-parameter refinement (8 equations for 7 unknowns).
pub const MIN_CORRESPONDENCES: usize = 4;

/// Below this ratio of the second to the first principal variance, a point set counts as
/// collinear (or as a single point) and no pose is defined.
const COLLINEAR_VARIANCE_RATIO: f64 = 1e-20;

/// Why a Stage 2 solver could not produce a pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SolverError {
    /// Fewer correspondences than the solver needs.
    #[error("{actual} correspondences given, at least {required} needed")]
    TooFewCorrespondences {
        /// The minimum.
        required: usize,
        /// How many were given.
        actual: usize,
    },
    /// The 3D and 2D point lists differ in length.
    #[error("{points_3d} 3D points but {points_2d} 2D points")]
    LengthMismatch {
        /// Number of 3D points.
        points_3d: usize,
        /// Number of 2D points.
        points_2d: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("{what} {index} is not finite")]
    NonFinite {
        /// Which list: "3D point" or "2D point".
        what: &'static str,
        /// Its index.
        index: usize,
    },
    /// The focal length is zero, negative or not finite.
    #[error("focal length {f_px} px is not a positive finite number")]
    InvalidFocalLength {
        /// The focal length given.
        f_px: f64,
    },
    /// The principal point is not finite.
    #[error("principal point ({cx}, {cy}) is not finite")]
    InvalidPrincipalPoint {
        /// x.
        cx: f64,
        /// y.
        cy: f64,
    },
    /// The points admit no unique pose (collinear or coincident 3D or 2D points).
    #[error("degenerate configuration: {reason}")]
    Degenerate {
        /// What is degenerate.
        reason: &'static str,
    },
    /// Points lie behind the camera under the initial pose, so the reprojection error is
    /// undefined for them.
    #[error("{count} of {total} points lie behind the camera under the initial pose")]
    PointsBehindCamera {
        /// How many.
        count: usize,
        /// Out of.
        total: usize,
    },
    /// A parameter is out of its documented range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// RANSAC found no hypothesis with enough inliers.
    #[error("RANSAC found no pose with at least {required} inliers (best: {best})")]
    NoConsensus {
        /// Inliers needed.
        required: usize,
        /// Inliers of the best hypothesis.
        best: usize,
    },
    /// An observed pixel has no ray through the given camera (it lies beyond the distortion's
    /// valid range).
    #[error("2D point {index}: {source}")]
    Undistort {
        /// Its index.
        index: usize,
        /// Why it has no ray.
        source: crate::camera::CameraError,
    },
    /// Multi-object refinement was given no objects.
    #[error("no objects to refine")]
    NoObjects,
    /// One object of a multi-object problem is invalid.
    #[error("object {index}: {source}")]
    Object {
        /// Its index in the input.
        index: usize,
        /// What is wrong with it.
        source: Box<SolverError>,
    },
}

/// `x > 0`, false for NaN: the form every positivity check takes, so that NaN fails it.
pub(crate) fn is_positive(x: f64) -> bool {
    x > 0.0
}

/// Checks a correspondence set and the intrinsics: equal lengths, at least `required` points,
/// finite coordinates, a positive focal length and a finite principal point.
pub(crate) fn validate(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    required: usize,
) -> Result<(), SolverError> {
    if points_3d.len() != points_2d.len() {
        return Err(SolverError::LengthMismatch {
            points_3d: points_3d.len(),
            points_2d: points_2d.len(),
        });
    }
    if points_3d.len() < required {
        return Err(SolverError::TooFewCorrespondences {
            required,
            actual: points_3d.len(),
        });
    }
    validate_intrinsics(intrinsics)?;
    if let Some(index) = points_3d
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite()))
    {
        return Err(SolverError::NonFinite {
            what: "3D point",
            index,
        });
    }
    if let Some(index) = points_2d
        .iter()
        .position(|p| !(p.x.is_finite() && p.y.is_finite()))
    {
        return Err(SolverError::NonFinite {
            what: "2D point",
            index,
        });
    }
    Ok(())
}

/// Checks that the focal length is positive and finite and the principal point finite.
pub(crate) fn validate_intrinsics(intrinsics: &Intrinsics) -> Result<(), SolverError> {
    if !(intrinsics.f_px.is_finite() && is_positive(intrinsics.f_px)) {
        return Err(SolverError::InvalidFocalLength {
            f_px: intrinsics.f_px,
        });
    }
    if !(intrinsics.cx.is_finite() && intrinsics.cy.is_finite()) {
        return Err(SolverError::InvalidPrincipalPoint {
            cx: intrinsics.cx,
            cy: intrinsics.cy,
        });
    }
    Ok(())
}

/// Principal axes of a 3D point set.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PrincipalAxes {
    /// The centroid.
    pub centroid: Vector3<f64>,
    /// Variances along the axes (eigenvalues of the scatter matrix divided by n), descending.
    pub variances: [f64; 3],
    /// Unit axes, matching `variances`; `axes[2] = axes[0] x axes[1]` (right-handed).
    pub axes: [Vector3<f64>; 3],
}

impl PrincipalAxes {
    /// PCA of the points; `Degenerate` when they are collinear or coincide.
    pub fn of(points: &[Vector3<f64>]) -> Result<Self, SolverError> {
        let n = points.len() as f64;
        let centroid = points.iter().sum::<Vector3<f64>>() / n;
        let mut scatter = Matrix3::zeros();
        for p in points {
            let d = p - centroid;
            scatter += d * d.transpose();
        }
        scatter /= n;
        let eigen = SymmetricEigen::new(scatter);
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
        let variances = order.map(|k| eigen.eigenvalues[k].max(0.0));
        let first: Vector3<f64> = eigen.eigenvectors.column(order[0]).into();
        let second: Vector3<f64> = eigen.eigenvectors.column(order[1]).into();
        if !is_positive(variances[0]) || variances[1] <= COLLINEAR_VARIANCE_RATIO * variances[0] {
            return Err(SolverError::Degenerate {
                reason: "the 3D points are collinear or coincide",
            });
        }
        let third = first.cross(&second).normalize();
        Ok(Self {
            centroid,
            variances,
            axes: [first, second, third],
        })
    }

    /// `sqrt(variance_3 / variance_1)`: 0 for exactly planar points.
    pub fn relative_thickness(&self) -> f64 {
        (self.variances[2] / self.variances[0]).sqrt()
    }
}

/// Checks that the 2D points are not collinear (they would determine no pose).
pub(crate) fn check_image_points(points_2d: &[Point2<f64>]) -> Result<(), SolverError> {
    let n = points_2d.len() as f64;
    let mean = points_2d
        .iter()
        .map(|p| p.coords)
        .sum::<nalgebra::Vector2<f64>>()
        / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points_2d {
        let d = p.coords - mean;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let trace = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    // The smaller eigenvalue of the 2x2 scatter is about det / trace.
    if !is_positive(trace) || det <= COLLINEAR_VARIANCE_RATIO.sqrt() * trace * trace {
        return Err(SolverError::Degenerate {
            reason: "the 2D points are collinear or coincide",
        });
    }
    Ok(())
}

/// Root-mean-square reprojection error in pixels of a pose; infinite when a point is not in
/// front of the camera.
pub fn reprojection_rmse_px(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    camera_from_object: &Pose,
) -> f64 {
    if points_3d.is_empty() {
        return 0.0;
    }
    let mut sum = 0.0;
    for (x, p) in points_3d.iter().zip(points_2d) {
        let Some(q) = intrinsics.project(&camera_from_object.transform(x)) else {
            return f64::INFINITY;
        };
        sum += (q - p).norm_squared();
    }
    (sum / points_3d.len() as f64).sqrt()
}

/// The proper rotation nearest (in Frobenius norm) to a 3x3 matrix, by SVD.
pub(crate) fn nearest_rotation(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Matrix3::identity();
    };
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    u * d * v_t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rotation_is_proper_and_fixes_rotations() {
        let r = nalgebra::Rotation3::from_euler_angles(0.3, -0.7, 1.1);
        let back = nearest_rotation(r.matrix());
        assert!((back - r.matrix()).norm() < 1e-14);
        // A reflection maps to a proper rotation.
        let reflection = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        let fixed = nearest_rotation(&(reflection * r.matrix()));
        assert!((fixed.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn collinear_points_are_rejected() {
        let pts: Vec<_> = (0..6)
            .map(|i| Vector3::new(f64::from(i), 2.0 * f64::from(i), -f64::from(i)))
            .collect();
        assert!(matches!(
            PrincipalAxes::of(&pts),
            Err(SolverError::Degenerate { .. })
        ));
        let flat: Vec<_> = (0..6)
            .map(|i| Point2::new(f64::from(i), 3.0 * f64::from(i) + 1.0))
            .collect();
        assert!(check_image_points(&flat).is_err());
    }

    #[test]
    fn validation_names_the_problem() {
        let k = Intrinsics::centred(500.0, 640, 480);
        let p3 = vec![Vector3::zeros(); 4];
        let mut p2 = vec![Point2::origin(); 4];
        assert!(validate(&p3, &p2, &k, 4).is_ok());
        p2[2].y = f64::NAN;
        assert_eq!(
            validate(&p3, &p2, &k, 4),
            Err(SolverError::NonFinite {
                what: "2D point",
                index: 2
            })
        );
        assert!(matches!(
            validate(&p3[..3], &p2[..3], &k, 4),
            Err(SolverError::TooFewCorrespondences { .. })
        ));
        let bad = Intrinsics::centred(-1.0, 640, 480);
        assert!(matches!(
            validate(&p3, &p2, &bad, 4),
            Err(SolverError::InvalidFocalLength { .. })
        ));
    }
}
