//! The chained Stage 2 of one object: EPnP (or RANSAC) with the predicted focal length, then the
//! joint refinement.

use nalgebra::{Point2, Rotation3, Vector3};

use super::{
    EpnpBranch, MIN_CORRESPONDENCES, PrincipalAxes, RansacParams, RefineParams, RefineResult,
    SolverError, check_image_points,
    epnp::{Thoroughness, epnp_unchecked},
    is_positive, ransac, refine, validate,
};
use crate::camera::{Intrinsics, Pose};

/// Settings of [`solve`].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Stage2Params {
    /// The refinement (loss, fixed or free focal length, stopping criteria).
    pub refine: RefineParams,
    /// Stop after the initial pose: EPnP (or RANSAC) with the initial focal length.
    pub skip_refinement: bool,
    /// Find the initial pose by RANSAC and refine on its inliers only.
    pub ransac: Option<RansacParams>,
}

/// The Stage 2 solution of one object.
#[derive(Clone, Debug, PartialEq)]
pub struct Stage2Result {
    /// `R`, object to camera.
    pub rotation: Rotation3<f64>,
    /// `t` in metres.
    pub translation: Vector3<f64>,
    /// The focal length in pixels.
    pub f_px: f64,
    /// The initial pose from EPnP or RANSAC.
    pub initial_pose: Pose,
    /// The EPnP branch of the initial pose.
    pub initial_branch: EpnpBranch,
    /// The refinement, `None` when it was skipped.
    pub refinement: Option<RefineResult>,
    /// Which correspondences the refinement used: RANSAC inliers, less any point behind the
    /// camera under the initial pose (all of them otherwise).
    pub used: Vec<bool>,
    /// How many are used.
    pub used_count: usize,
    /// Root-mean-square reprojection error of the used correspondences in pixels, at the end.
    pub reproj_rmse_px: f64,
}

impl Stage2Result {
    /// The final pose.
    pub fn pose(&self) -> Pose {
        Pose::new(self.rotation, self.translation)
    }
}

/// Stage 2 of one object: the pose from `points_3d` (object frame, metres) and `points_2d`
/// (pixels), starting from the focal length `intrinsics.f_px`.
pub fn solve(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    params: &Stage2Params,
) -> Result<Stage2Result, SolverError> {
    validate(points_3d, points_2d, intrinsics, MIN_CORRESPONDENCES)?;
    let axes = PrincipalAxes::of(points_3d)?;
    check_image_points(points_2d)?;
    let (initial_pose, initial_branch, mut used) = match &params.ransac {
        Some(ransac_params) => {
            let r = ransac(points_3d, points_2d, intrinsics, ransac_params)?;
            (r.pose, r.branch, r.inliers)
        }
        None => {
            let e = epnp_unchecked(points_3d, points_2d, intrinsics, &axes, Thoroughness::Full)?;
            (e.pose, e.branch, vec![true; points_3d.len()])
        }
    };
    // Points behind the camera under the initial pose have no reprojection error; they are
    // outliers of this pose and are left out.
    for (u, x) in used.iter_mut().zip(points_3d) {
        if !is_positive(initial_pose.transform(x).z) {
            *u = false;
        }
    }
    let used_count = used.iter().filter(|u| **u).count();
    if used_count < MIN_CORRESPONDENCES {
        return Err(SolverError::PointsBehindCamera {
            count: points_3d.len() - used_count,
            total: points_3d.len(),
        });
    }
    let (used_3d, used_2d): (Vec<Vector3<f64>>, Vec<Point2<f64>>);
    let (sel_3d, sel_2d) = if used_count == points_3d.len() {
        (points_3d, points_2d)
    } else {
        (used_3d, used_2d) = points_3d
            .iter()
            .zip(points_2d)
            .zip(&used)
            .filter(|(_, u)| **u)
            .map(|((x, p), _)| (*x, *p))
            .unzip();
        (&used_3d[..], &used_2d[..])
    };
    if params.skip_refinement {
        let reproj_rmse_px = super::reprojection_rmse_px(sel_3d, sel_2d, intrinsics, &initial_pose);
        return Ok(Stage2Result {
            rotation: initial_pose.rotation,
            translation: initial_pose.translation,
            f_px: intrinsics.f_px,
            initial_pose,
            initial_branch,
            refinement: None,
            used,
            used_count,
            reproj_rmse_px,
        });
    }
    let refined = refine(sel_3d, sel_2d, intrinsics, &initial_pose, &params.refine)?;
    Ok(Stage2Result {
        rotation: refined.rotation,
        translation: refined.translation,
        f_px: refined.f_px,
        initial_pose,
        initial_branch,
        refinement: Some(refined),
        used,
        used_count,
        reproj_rmse_px: refined.reproj_rmse_px,
    })
}
