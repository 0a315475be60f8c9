//! The chained Stage 2 of one object: EPnP (or RANSAC) with the predicted focal length, then the
//! joint refinement.
//!
//! With RANSAC, two candidates are solved on the correspondences in canonical order (so the
//! result does not depend on their order): the consensus (RANSAC, then the refinement on its
//! inliers, the inliers taken again under the refined camera and refined again while they
//! change) and the all-points solution (EPnP, then the same refinement on every point). The
//! all-points solution is kept when every point is an inlier of it, or when the consensus does
//! not have a lower MSAC score; [`RansacChoice`] records which. So RANSAC never does worse than
//! no RANSAC on data without outliers.

use nalgebra::{Point2, Rotation3, Vector3};

use super::ransac::{
    MIN_RANSAC_THRESHOLD_PX, canonical_order, msac, ransac_canonical, reorder, restore_order,
};
use super::{
    EpnpBranch, MIN_CORRESPONDENCES, PrincipalAxes, RansacParams, RefineParams, RefineResult,
    SolverError, check_image_points,
    epnp::{Thoroughness, epnp_unchecked},
    is_positive, refine, validate,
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
    /// What RANSAC did, `None` without it.
    pub ransac: Option<RansacOutcome>,
}

/// Which candidate a Stage 2 with RANSAC kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum RansacChoice {
    /// The consensus: RANSAC's inliers, refined.
    Consensus,
    /// The all-points solution: the consensus keeps every point, or every point is an inlier
    /// of the all-points solution at the consensus's noise level.
    AllInliers,
    /// The all-points solution: RANSAC found no consensus with a lower MSAC score.
    Fallback,
}

impl RansacChoice {
    /// A short lowercase name, as written in solution files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Consensus => "consensus",
            Self::AllInliers => "all_inliers",
            Self::Fallback => "fallback",
        }
    }
}

/// What RANSAC did in a Stage 2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacOutcome {
    /// The candidate kept.
    pub choice: RansacChoice,
    /// The inlier threshold in pixels.
    pub threshold_px: f64,
    /// Inliers of the consensus after its refinement, `None` when RANSAC found none.
    pub consensus_inliers: Option<usize>,
    /// The MSAC score of the kept solution.
    pub score: f64,
}

impl Stage2Result {
    /// The final pose.
    pub fn pose(&self) -> Pose {
        Pose::new(self.rotation, self.translation)
    }
}

/// Rounds of "refine on the inliers, take the inliers again" for the consensus candidate.
const CONSENSUS_REFINE_ROUNDS: usize = 4;

/// The consensus and the all-points solution are compared at `k` standard deviations of the
/// consensus's noise per coordinate, with `k` such that under Gaussian noise all N residual
/// norms stay below it with probability `1 - SELECTION_FALSE_ALARM` (`N exp(-k^2 / 2)` =
/// this): `k = 3.7` for 8 points, 4.8 for 784.
const SELECTION_FALSE_ALARM: f64 = 0.01;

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
    match &params.ransac {
        Some(ransac_params) => {
            solve_ransac(points_3d, points_2d, intrinsics, params, ransac_params)
        }
        None => solve_all_points(points_3d, points_2d, intrinsics, &axes, params),
    }
}

/// EPnP on every point, then the refinement on those in front of the camera.
fn solve_all_points(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    axes: &PrincipalAxes,
    params: &Stage2Params,
) -> Result<Stage2Result, SolverError> {
    let e = epnp_unchecked(points_3d, points_2d, intrinsics, axes, Thoroughness::Full)?;
    let used = vec![true; points_3d.len()];
    refine_used(
        points_3d, points_2d, intrinsics, e.pose, e.branch, used, params,
    )
}

/// The refinement of an initial pose on the `used` correspondences, less any behind the camera.
fn refine_used(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    initial_pose: Pose,
    initial_branch: EpnpBranch,
    mut used: Vec<bool>,
    params: &Stage2Params,
) -> Result<Stage2Result, SolverError> {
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
            ransac: None,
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
        ransac: None,
    })
}

/// RANSAC's consensus and the all-points solution, on the canonical order; the better kept.
fn solve_ransac(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    params: &Stage2Params,
    ransac_params: &RansacParams,
) -> Result<Stage2Result, SolverError> {
    let order = canonical_order(points_3d, points_2d);
    let c3 = reorder(points_3d, &order);
    let c2 = reorder(points_2d, &order);
    let threshold_px = ransac_params.threshold.resolve_px(&c2);
    let exhaustive = super::ransac::binomial(c3.len(), ransac_params.sample_size)
        <= ransac_params.exhaustive_limit as u128;
    let local = RansacParams {
        refine_focal: ransac_params.refine_focal
            && params.refine.refine_focal
            && !params.skip_refinement,
        ..*ransac_params
    };
    let axes = PrincipalAxes::of(&c3)?;
    let all_points = solve_all_points(&c3, &c2, intrinsics, &axes, params);
    let consensus = match ransac_canonical(&c3, &c2, intrinsics, &local, threshold_px, exhaustive) {
        Ok(found) => refine_consensus(&c3, &c2, intrinsics, params, &found, threshold_px),
        Err(SolverError::NoConsensus { .. }) => None,
        Err(e) => return Err(e),
    };
    let consensus_inliers = consensus.as_ref().map(|c| c.used_count);
    let msac_of = |r: &Stage2Result, threshold_px: f64| {
        let k = Intrinsics {
            f_px: r.f_px,
            ..*intrinsics
        };
        msac(&c3, &c2, &k, &r.pose(), threshold_px * threshold_px)
    };
    let (mut chosen, choice, score) = match (all_points, consensus) {
        (Err(e), None) => return Err(e),
        (Err(_), Some(c)) => {
            let score = msac_of(&c, threshold_px).0;
            (c, RansacChoice::Consensus, score)
        }
        (Ok(a), None) => {
            let score = msac_of(&a, threshold_px).0;
            (a, RansacChoice::Fallback, score)
        }
        (Ok(a), Some(c)) => {
            // The two are compared at the noise level the consensus shows (at most the
            // threshold): a least-squares fit of every point can absorb a few gross outliers
            // into residuals below a threshold loose enough for the noise of a network.
            let selection_px = selection_threshold_px(&c, c3.len(), params, threshold_px);
            let (score_a, inliers_a) = msac_of(&a, selection_px);
            let (score_c, _) = msac_of(&c, selection_px);
            if c.used_count == c3.len() || inliers_a.iter().all(|i| *i) {
                (a, RansacChoice::AllInliers, score_a)
            } else if score_c < score_a {
                (c, RansacChoice::Consensus, score_c)
            } else {
                (a, RansacChoice::Fallback, score_a)
            }
        }
    };
    chosen.used = restore_order(&chosen.used, &order);
    chosen.ransac = Some(RansacOutcome {
        choice,
        threshold_px,
        consensus_inliers,
        score,
    });
    Ok(chosen)
}

/// The threshold at which the consensus and the all-points solution of `n` points are
/// compared: `k` (see [`SELECTION_FALSE_ALARM`]) times the noise of the consensus's inliers
/// (per coordinate, corrected for the parameters fitted), within [`MIN_RANSAC_THRESHOLD_PX`]
/// and the inlier threshold.
fn selection_threshold_px(
    consensus: &Stage2Result,
    n: usize,
    params: &Stage2Params,
    threshold_px: f64,
) -> f64 {
    let parameters = if params.skip_refinement {
        0
    } else if params.refine.refine_focal {
        7
    } else {
        6
    };
    let equations = 2 * consensus.used_count;
    let dof = equations.saturating_sub(parameters).max(1) as f64;
    let sse = consensus.reproj_rmse_px.powi(2) * consensus.used_count as f64;
    let sigma_px = (sse / dof).sqrt();
    let k = (2.0 * (n as f64 / SELECTION_FALSE_ALARM).ln()).sqrt();
    (k * sigma_px).clamp(MIN_RANSAC_THRESHOLD_PX.min(threshold_px), threshold_px)
}

/// The consensus candidate: the refinement on RANSAC's inliers, the inliers taken again under
/// the refined camera, repeated while they change and the MSAC score falls. `None` when it
/// cannot be refined.
fn refine_consensus(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    params: &Stage2Params,
    found: &super::RansacResult,
    threshold_px: f64,
) -> Option<Stage2Result> {
    let threshold_sq = threshold_px * threshold_px;
    let mut inliers = found.inliers.clone();
    let mut start = (found.pose, found.f_px);
    let mut best: Option<(Stage2Result, f64)> = None;
    for _ in 0..CONSENSUS_REFINE_ROUNDS {
        let k = Intrinsics {
            f_px: start.1,
            ..*intrinsics
        };
        let Ok(mut candidate) = refine_used(
            points_3d,
            points_2d,
            &k,
            start.0,
            found.branch,
            inliers.clone(),
            params,
        ) else {
            break;
        };
        // The refinement starts from RANSAC's camera; the record keeps the initial pose.
        candidate.initial_pose = found.pose;
        let k_final = Intrinsics {
            f_px: candidate.f_px,
            ..*intrinsics
        };
        let (score, next_inliers) = msac(
            points_3d,
            points_2d,
            &k_final,
            &candidate.pose(),
            threshold_sq,
        );
        if best.as_ref().is_some_and(|(_, s)| score >= *s) {
            break;
        }
        let settled = next_inliers == inliers
            || next_inliers.iter().filter(|i| **i).count() < MIN_CORRESPONDENCES;
        start = (candidate.pose(), candidate.f_px);
        best = Some((candidate, score));
        if settled {
            break;
        }
        inliers = next_inliers;
    }
    best.map(|(candidate, _)| candidate)
}
