//! Stage 2 through a full camera: aspect ratio, skew, principal point and lens distortion given,
//! and optionally `k1` and the principal point refined beside `R`, `t` and `f`.
//!
//! The observed pixels are first undistorted with the given camera into the square-pixel
//! pinhole camera of focal length `fx` and the same principal point
//! ([`CameraModel::to_square_undistorted`]). There EPnP gives the initial pose (least
//! squares), or the pinhole pipeline ([`solve`] or [`refine_multi`]: EPnP or RANSAC, then the
//! joint refinement) runs unchanged (a robust loss or RANSAC). That pose and focal length then
//! start a Levenberg-Marquardt refinement in the observed (distorted) pixels through the full
//! model ([`refine_camera`]): per object `R` (so3, right-multiplied) and `t`, shared by every
//! object of the image `log f` (`fx`, `fy` and the skew scale together: aspect ratio and skew
//! angle are given), and, when asked, `k1` and `(cx, cy)`. So the reprojection error is
//! minimised where the noise is, not in the undistorted image whose local scale varies. Its
//! normal equations are kept by blocks (per object 6 x 6, the shared `m x m`, the 6 x `m` cross
//! terms) and solved by the Schur complement on the shared block, in [`refine_multi`]'s damping
//! schedule. The ideal camera without `k1` or principal-point refinement skips all of this: its
//! results are [`solve`]'s, bit for bit.
//!
//! The principal point is ill-conditioned from one object: a shift of `(cx, cy)` is nearly the
//! same image motion as a small rotation about the camera's y and x axes (exactly so in the
//! affine limit of a small, far object), so it is only determined by perspective and
//! distortion; see docs/solver.md.

use std::cell::RefCell;

use nalgebra::{
    DMatrixView, Dyn, Matrix2, Matrix6, MatrixView, Point2, Rotation3, SMatrix, SVector, Vector2,
    Vector3, Vector6,
};

use super::refine::{DAMPING_DIAGONAL_FLOOR, LmOutcome, LmProblem, levenberg_marquardt};
use super::{
    Loss, MIN_CORRESPONDENCES, ObjectCorrespondences, RefineParams, RefineStatus, RobustForm,
    SolverError, Stage2Params, Stage2Result, is_positive, refine_multi, solve,
};
use crate::camera::{CameraError, CameraModel, CameraParams, Distortion, Pose};

/// What the full-camera refinement frees beside the poses and the focal length.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct CameraRefinement {
    /// Refine the first radial coefficient `k1` (a camera without distortion starts from the
    /// standard model with all coefficients zero).
    pub k1: bool,
    /// Refine the principal point `(cx, cy)` (ill-conditioned: see the module docs).
    pub principal_point: bool,
}

impl CameraRefinement {
    /// Whether anything beyond the pose and focal length is refined.
    pub fn any(&self) -> bool {
        self.k1 || self.principal_point
    }
}

/// The Stage 2 solution of one object through a full camera.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraStage2Result {
    /// The pinhole pipeline's solution on the undistorted square-pixel points, its pose, focal
    /// length and RMSE replaced by the full-model refinement's.
    pub stage2: Stage2Result,
    /// The camera at the end: the given one with the refined focal length (and `k1`, principal
    /// point when refined).
    pub camera: CameraModel,
    /// The full-model refinement; `None` for the ideal camera with nothing else to refine, and
    /// when the refinement was skipped.
    pub camera_refinement: Option<CameraRefineResult>,
}

/// The result of [`refine_camera`].
#[derive(Clone, Debug, PartialEq)]
pub struct CameraRefineResult {
    /// The refined poses, in input order.
    pub poses: Vec<Pose>,
    /// The refined camera.
    pub camera: CameraModel,
    /// The cost `(1/N) sum rho(z_i)` at the start, observed pixels.
    pub initial_cost: f64,
    /// The cost at the end.
    pub final_cost: f64,
    /// Root-mean-square reprojection error in observed pixels of each object at the end.
    pub reproj_rmse_px: Vec<f64>,
    /// Steps tried, accepted or not.
    pub iterations: usize,
    /// Why it stopped.
    pub status: RefineStatus,
}

/// The observed pixels moved into the square-pixel undistorted camera
/// ([`CameraModel::to_square_undistorted`], to the same tolerance); an error names the first
/// point without a ray.
pub fn undistort_points(
    camera: &CameraModel,
    points_2d: &[Point2<f64>],
) -> Result<Vec<Point2<f64>>, SolverError> {
    points_2d
        .iter()
        .enumerate()
        .map(|(index, p)| {
            if !(p.x.is_finite() && p.y.is_finite()) {
                return Err(SolverError::NonFinite {
                    what: "2D point",
                    index,
                });
            }
            if camera.is_ideal() {
                return Ok(*p);
            }
            // Newton's method from one fixed-point step (`x = d - (distort(d) - d)`, exact to
            // second order in the distortion), the full solve where it does not converge in a
            // few steps.
            let distorted = camera.pixel_to_distorted(p.x, p.y);
            let guess = distorted * 2.0 - camera.distortion().distort(distorted);
            let n = camera
                .undistort_near(p.x, p.y, guess)
                .map_err(|source| SolverError::Undistort { index, source })?;
            let f = camera.fx();
            Ok(Point2::new(f * n.x + camera.cx(), f * n.y + camera.cy()))
        })
        .collect()
}

/// `lens`'s distorted point and `d distorted / d normalised` at `normalised`, and `d
/// distorted / d k1` there ([`Distortion::d_distorted_d_k1`]) when `with_k1`, else zero.
#[inline(always)]
fn with_d_k1(
    distortion: &Distortion,
    normalised: Vector2<f64>,
    with_k1: bool,
    lens: impl Fn(Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>),
) -> (Vector2<f64>, Matrix2<f64>, Vector2<f64>) {
    let (distorted, jacobian) = lens(normalised);
    let d_k1 = if with_k1 {
        distortion.d_distorted_d_k1(normalised)
    } else {
        Vector2::zeros()
    };
    (distorted, jacobian, d_k1)
}

/// Whether the full-model refinement starts from EPnP (or the given poses) directly, without
/// the pinhole refinement on the undistorted points first: for least squares without RANSAC.
fn starts_from_epnp(params: &Stage2Params) -> bool {
    params.ransac.is_none() && params.refine.loss == Loss::Squared
}

/// The observed pixels moved into the square-pixel undistorted camera roughly (for a start,
/// not a solution): one fixed-point step and one Newton step, about `1e-8` in normalised
/// coordinates; the fisheye model: [`ROUGH_FISHEYE_STEPS`] Newton steps on the angle alone. An error names the first point
/// that is not finite or lies beyond the valid range.
fn undistort_points_roughly(
    camera: &CameraModel,
    points_2d: &[Point2<f64>],
) -> Result<Vec<Point2<f64>>, SolverError> {
    // The match on the model once, not per point, as in the refinement's linearisation (fn
    // items, not closures, so that each loop inlines its lens).
    match camera.distortion() {
        Distortion::Standard { .. } => {
            undistort_points_roughly_through(camera, points_2d, |distortion, d| {
                newton_from_fixed_point(distortion, d, Distortion::standard_with_jacobian)
            })
        }
        // Purely radial: Newton on the angle alone, no arctangent per step.
        Distortion::Fisheye { .. } => {
            undistort_points_roughly_through(camera, points_2d, |distortion, d| {
                distortion.fisheye_undistort_newton(d, ROUGH_FISHEYE_STEPS)
            })
        }
        _ => undistort_points_roughly_through(camera, points_2d, |distortion, d| {
            newton_from_fixed_point(distortion, d, Distortion::distort_with_jacobian)
        }),
    }
}

/// Newton steps of the fisheye model's rough undistortion: from `theta = |distorted|` they
/// reach about `5e-5` in normalised coordinates at 70 degrees off the axis through the action
/// camera's strongest lens (`k1 = 0.06`, `k2 = 0.01`: a few hundredths of a pixel), `1e-9` for
/// milder lenses; the refinement in the observed pixels starts from EPnP's pose on them.
const ROUGH_FISHEYE_STEPS: usize = 2;

/// One fixed-point step (`x = d - (distort(d) - d)`, exact to second order in the distortion)
/// and one Newton step through `lens` ([`Distortion::distort_with_jacobian`]) towards the
/// undistorted point of `distorted`; `None` where the Jacobian is singular or the result not
/// finite.
#[inline(always)]
fn newton_from_fixed_point(
    distortion: &Distortion,
    distorted: Vector2<f64>,
    lens: impl Fn(&Distortion, Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>),
) -> Option<Vector2<f64>> {
    let guess = distorted * 2.0 - lens(distortion, distorted).0;
    let (image, jacobian) = lens(distortion, guess);
    let residual = image - distorted;
    let det = jacobian.m11 * jacobian.m22 - jacobian.m12 * jacobian.m21;
    let newton = guess
        - Vector2::new(
            jacobian.m22 * residual.x - jacobian.m12 * residual.y,
            jacobian.m11 * residual.y - jacobian.m21 * residual.x,
        ) / det;
    (det != 0.0 && newton.x.is_finite() && newton.y.is_finite()).then_some(newton)
}

/// [`undistort_points_roughly`] through `rough`, the undistorted normalised point of a
/// distorted one (`None`: the full solve of [`CameraModel::undistort`]).
#[inline(always)]
fn undistort_points_roughly_through(
    camera: &CameraModel,
    points_2d: &[Point2<f64>],
    rough: impl Fn(&Distortion, Vector2<f64>) -> Option<Vector2<f64>>,
) -> Result<Vec<Point2<f64>>, SolverError> {
    let distortion = camera.distortion();
    let range = camera.valid_range();
    let (f, cx, cy) = (camera.fx(), camera.cx(), camera.cy());
    let mut undistorted = Vec::with_capacity(points_2d.len());
    for (index, p) in points_2d.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return Err(SolverError::NonFinite {
                what: "2D point",
                index,
            });
        }
        let distorted = camera.pixel_to_distorted(p.x, p.y);
        let radius = distorted.norm();
        if radius >= range.distorted_radius {
            return Err(SolverError::Undistort {
                index,
                source: CameraError::BeyondValidRange {
                    radius,
                    valid_radius: range.distorted_radius,
                },
            });
        }
        let n = match rough(distortion, distorted) {
            Some(n) => n,
            None => camera
                .undistort(p.x, p.y)
                .map_err(|source| SolverError::Undistort { index, source })?,
        };
        undistorted.push(Point2::new(f * n.x + cx, f * n.y + cy));
    }
    Ok(undistorted)
}

/// Stage 2 of one object through `camera` (its `fx` is the initial focal length).
pub fn solve_with_camera(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    camera: &CameraModel,
    params: &Stage2Params,
    refinement: &CameraRefinement,
) -> Result<CameraStage2Result, SolverError> {
    let square = camera.undistorted_intrinsics();
    if camera.is_ideal() && !refinement.any() {
        let stage2 = solve(points_3d, points_2d, &square, params)?;
        return Ok(CameraStage2Result {
            camera: camera.with_f_px(stage2.f_px),
            stage2,
            camera_refinement: None,
        });
    }
    // Least squares without RANSAC starts the full-model refinement from EPnP's pose: the
    // pinhole refinement would take as many iterations to reach nearly the same minimum, and
    // EPnP's start needs the undistorted points only roughly. A robust loss or RANSAC keeps
    // the pinhole refinement, for its graduated run and its choice of inliers, on exactly
    // undistorted points.
    let direct = !params.skip_refinement && starts_from_epnp(params);
    let undistorted = if direct {
        undistort_points_roughly(camera, points_2d)?
    } else {
        undistort_points(camera, points_2d)?
    };
    let pinhole_params = Stage2Params {
        skip_refinement: params.skip_refinement || direct,
        ..*params
    };
    let mut stage2 = solve(points_3d, &undistorted, &square, &pinhole_params)?;
    let start = camera.with_f_px(stage2.f_px);
    if params.skip_refinement {
        let rmse = rmse_px(points_3d, points_2d, &start, &stage2.pose(), &stage2.used);
        stage2.reproj_rmse_px = rmse;
        return Ok(CameraStage2Result {
            stage2,
            camera: start,
            camera_refinement: None,
        });
    }
    let (used_3d, used_2d): (Vec<Vector3<f64>>, Vec<Point2<f64>>) = points_3d
        .iter()
        .zip(points_2d)
        .zip(&stage2.used)
        .filter(|(_, u)| **u)
        .map(|((x, p), _)| (*x, *p))
        .unzip();
    let objects = [ObjectCorrespondences {
        points_3d: &used_3d,
        points_2d: &used_2d,
        initial: stage2.pose(),
    }];
    let refined = refine_camera(&objects, &start, &params.refine, refinement)?;
    stage2.rotation = refined.poses[0].rotation;
    stage2.translation = refined.poses[0].translation;
    stage2.f_px = refined.camera.f_px();
    stage2.reproj_rmse_px = refined.reproj_rmse_px[0];
    Ok(CameraStage2Result {
        stage2,
        camera: refined.camera,
        camera_refinement: Some(refined),
    })
}

/// The joint refinement of several objects of one image through one shared camera (1 + 6N
/// parameters, plus `k1` and the principal point when asked): [`refine_camera`] in the
/// observed pixels from the given poses, after [`refine_multi`] on the undistorted points for
/// a robust loss (its graduated run). For the ideal camera with nothing else to refine,
/// [`refine_multi`]'s result alone.
pub fn refine_multi_with_camera(
    objects: &[ObjectCorrespondences<'_>],
    camera: &CameraModel,
    params: &RefineParams,
    refinement: &CameraRefinement,
) -> Result<CameraRefineResult, SolverError> {
    let square = camera.undistorted_intrinsics();
    if camera.is_ideal() && !refinement.any() {
        let multi = refine_multi(objects, &square, params)?;
        return Ok(CameraRefineResult {
            camera: camera.with_f_px(multi.f_px),
            poses: multi.poses,
            initial_cost: multi.initial_cost,
            final_cost: multi.final_cost,
            reproj_rmse_px: multi.reproj_rmse_px,
            iterations: multi.iterations,
            status: multi.status,
        });
    }
    if params.loss == Loss::Squared {
        return refine_camera(objects, camera, params, refinement);
    }
    let undistorted: Vec<Vec<Point2<f64>>> = objects
        .iter()
        .enumerate()
        .map(|(index, o)| {
            undistort_points(camera, o.points_2d).map_err(|e| SolverError::Object {
                index,
                source: Box::new(e),
            })
        })
        .collect::<Result<_, _>>()?;
    let square_objects: Vec<ObjectCorrespondences<'_>> = objects
        .iter()
        .zip(&undistorted)
        .map(|(o, u)| ObjectCorrespondences { points_2d: u, ..*o })
        .collect();
    let multi = refine_multi(&square_objects, &square, params)?;
    let starts: Vec<ObjectCorrespondences<'_>> = objects
        .iter()
        .zip(&multi.poses)
        .map(|(o, pose)| ObjectCorrespondences {
            initial: *pose,
            ..*o
        })
        .collect();
    let mut refined = refine_camera(&starts, &camera.with_f_px(multi.f_px), params, refinement)?;
    refined.iterations += multi.iterations;
    refined.initial_cost = multi.initial_cost;
    Ok(refined)
}

/// Root-mean-square reprojection error through the full camera of the `used` points; infinite
/// when one does not project.
fn rmse_px(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    camera: &CameraModel,
    pose: &Pose,
    used: &[bool],
) -> f64 {
    let mut sum = 0.0;
    let mut count = 0usize;
    for ((x, p), u) in points_3d.iter().zip(points_2d).zip(used) {
        if !u {
            continue;
        }
        let Some(q) = camera.project(&pose.transform(x)) else {
            return f64::INFINITY;
        };
        sum += (q - p).norm_squared();
        count += 1;
    }
    if count == 0 {
        0.0
    } else {
        (sum / count as f64).sqrt()
    }
}

/// The state of [`refine_camera`].
#[derive(Clone, Debug)]
struct State {
    poses: Vec<Pose>,
    camera: CameraModel,
}

/// Which shared parameters are free, in the order of the shared block of the normal
/// equations: `log f`, `k1`, `cx`, `cy`.
#[derive(Clone, Copy, Debug)]
struct Shared {
    focal: bool,
    k1: bool,
    principal_point: bool,
}

impl Shared {
    fn count(&self) -> usize {
        usize::from(self.focal) + usize::from(self.k1) + 2 * usize::from(self.principal_point)
    }
}

/// The normal equations of one object: its 6 x 6 pose block, the 6 x `M` block coupling its
/// pose to the shared parameters, and its pose gradient.
struct ObjectBlocks<const M: usize> {
    pose: Matrix6<f64>,
    cross: SMatrix<f64, 6, M>,
    gradient: Vector6<f64>,
    /// `sum |r|^2` over the object's points, unweighted (its RMSE).
    squared_sum: f64,
}

/// The IRLS-weighted normal equations `H = sum w J^T J`, `g = sum w J^T r` at a state, by
/// blocks: per object, then the `M x M` block of the shared parameters (no object's pose
/// couples to another's).
struct Linearization<const M: usize> {
    objects: Vec<ObjectBlocks<M>>,
    shared: SMatrix<f64, M, M>,
    shared_gradient: SVector<f64, M>,
    cost_sum: f64,
    /// `sum w z`, the weighted squared residual norm of the gradient criterion.
    weighted_sum: f64,
}

/// A step: per object `(dw, dt)`, then the shared parameters.
struct Step<const M: usize> {
    objects: Vec<Vector6<f64>>,
    shared: SVector<f64, M>,
}

/// The refinement in observed pixels with `M` free shared parameters (`M = shared.count()`).
struct CameraProblem<'a, 'b, const M: usize> {
    objects: &'b [ObjectCorrespondences<'a>],
    shared: Shared,
    loss: Loss,
    /// Whether [`LmProblem::apply`] validates each trial camera with [`CameraModel::new`].
    validate_steps: bool,
    /// The weighted Jacobian rows of [`Self::linearize_through`], kept from one
    /// linearisation to the next (in cache, no allocation).
    columns: RefCell<Vec<[f64; GEMM_ROWS]>>,
    /// Each point of the object being linearised through the pose and the lens.
    lensed: RefCell<Vec<LensedPoint>>,
}

/// A point of [`CameraProblem::linearize_through`] in the camera: its normalised coordinates,
/// `1 / z`, and its distorted point with the lens's derivatives there.
#[derive(Clone, Copy)]
struct LensedPoint {
    normalised: Vector2<f64>,
    inv_z: f64,
    distorted: Vector2<f64>,
    d_distorted: Matrix2<f64>,
    /// The distorted point's derivative with respect to `k1` (zero unless `k1` is free).
    d_k1: Vector2<f64>,
}

/// Levenberg-Marquardt in the observed pixels through the full camera, from the objects'
/// initial poses and `camera`: per object `(w, t)`, shared `log f` (unless
/// `params.refine_focal` is false), `k1` and `(cx, cy)` as `refinement` asks. Robust losses
/// enter as IRLS weights. The damping schedule and stopping criteria are [`refine_multi`]'s,
/// as `params` sets them.
pub fn refine_camera(
    objects: &[ObjectCorrespondences<'_>],
    camera: &CameraModel,
    params: &RefineParams,
    refinement: &CameraRefinement,
) -> Result<CameraRefineResult, SolverError> {
    if objects.is_empty() {
        return Err(SolverError::NoObjects);
    }
    params.validate()?;
    for (index, o) in objects.iter().enumerate() {
        let check = || {
            super::validate(
                o.points_3d,
                o.points_2d,
                &camera.undistorted_intrinsics(),
                MIN_CORRESPONDENCES,
            )
        };
        check().map_err(|e| SolverError::Object {
            index,
            source: Box::new(e),
        })?;
    }
    let shared = Shared {
        focal: params.refine_focal,
        k1: refinement.k1,
        principal_point: refinement.principal_point,
    };
    // A camera without distortion whose k1 is refined starts from the standard model with
    // zeros: the same projection, and the same (unbounded) valid range.
    let start_camera = if refinement.k1 && camera.distortion().is_none() {
        camera.with_params_unvalidated(CameraParams {
            distortion: Distortion::standard(0.0, 0.0, 0.0, 0.0, 0.0),
            ..*camera.params()
        })
    } else {
        *camera
    };
    let poses: Vec<Pose> = objects.iter().map(|o| o.initial).collect();
    match shared.count() {
        0 => run::<0>(objects, poses, start_camera, shared, params),
        1 => run::<1>(objects, poses, start_camera, shared, params),
        2 => run::<2>(objects, poses, start_camera, shared, params),
        3 => run::<3>(objects, poses, start_camera, shared, params),
        _ => run::<4>(objects, poses, start_camera, shared, params),
    }
}

/// [`refine_camera`] on validated input with `M` shared parameters. A refined `k1` or
/// principal point leaves the intermediate cameras unvalidated ([`CameraModel::new`] costs
/// more than a pass over the points) and validates the last; where that fails (the minimum
/// folds over inside the image or moves the principal point out of range), the refinement runs
/// again validating every trial camera, which rejects such steps.
fn run<const M: usize>(
    objects: &[ObjectCorrespondences<'_>],
    poses: Vec<Pose>,
    camera: CameraModel,
    shared: Shared,
    params: &RefineParams,
) -> Result<CameraRefineResult, SolverError> {
    debug_assert_eq!(shared.count(), M);
    let camera_changes = shared.k1 || shared.principal_point;
    let mut problem = CameraProblem::<M> {
        objects,
        shared,
        loss: params.loss,
        validate_steps: false,
        columns: RefCell::default(),
        lensed: RefCell::default(),
    };
    let point_count: usize = objects.iter().map(|o| o.points_3d.len()).sum();
    let n = point_count as f64;
    let behind = SolverError::PointsBehindCamera {
        count: 0,
        total: point_count,
    };
    let start = State { poses, camera };
    let lin = problem.linearize(&start).ok_or_else(|| behind.clone())?;
    let initial_cost = lin.cost_sum / n;
    let mut outcome = levenberg_marquardt(&problem, start.clone(), lin, params);
    if camera_changes {
        match CameraModel::new(*outcome.state.camera.params()) {
            Ok(valid) => outcome.state.camera = valid,
            Err(_) => {
                problem.validate_steps = true;
                let start = State {
                    camera: CameraModel::new(*start.camera.params())
                        .map_err(|source| SolverError::Undistort { index: 0, source })?,
                    ..start
                };
                let lin = problem.linearize(&start).ok_or(behind)?;
                outcome = levenberg_marquardt(&problem, start, lin, params);
            }
        }
    }
    let LmOutcome {
        state,
        lin,
        iterations,
        status,
    } = outcome;
    // The last accepted state's normal equations carry each object's squared residuals.
    let reproj_rmse_px = objects
        .iter()
        .zip(&lin.objects)
        .map(|(o, blocks)| (blocks.squared_sum / o.points_3d.len() as f64).sqrt())
        .collect();
    Ok(CameraRefineResult {
        poses: state.poses,
        camera: state.camera,
        initial_cost,
        final_cost: lin.cost_sum / n,
        reproj_rmse_px,
        iterations,
        status,
    })
}

/// The most shared parameters: `log f`, `k1`, `cx` and `cy`.
const MAX_SHARED: usize = 4;

/// The largest `6 + M`: six pose parameters and at most four shared ones.
const MAX_PARAMETERS: usize = 6 + MAX_SHARED;

/// One shared parameter's column of the Jacobian.
#[derive(Clone, Copy)]
enum SharedParameter {
    Focal,
    K1,
    PrincipalX,
    PrincipalY,
}

/// The rows of `[J, r]` in the matrix product of [`CameraProblem::linearize_through`]: the
/// height of matrixmultiply's `f64` register tile.
const GEMM_ROWS: usize = 8;

impl<const M: usize> CameraProblem<'_, '_, M> {
    /// The normal equations over every object's points through `lens` (the distortion's
    /// [`Distortion::distort_with_jacobian`]); `None` when a point does not project
    /// ([`CameraModel::project`]'s conditions). Per object the weighted Jacobian rows
    /// `sqrt(w) [J, r]` of the pose, the first shared parameter and the residual (at most
    /// [`GEMM_ROWS`], one column per pixel coordinate) are stored, and one matrix product
    /// `[J, r]^T W [J, r]` gives their part of `H`, `g` and `sum w z` together (a blocked
    /// kernel instead of a rank-one update per coordinate). The rows of the other shared
    /// parameters (`k1` after `log f`, the principal point) are accumulated per coordinate
    /// against every row: a ninth row in the product would double the kernel's work, whose
    /// register tiles are 8 rows tall.
    #[inline(always)]
    fn linearize_through(
        &self,
        state: &State,
        lens: impl Fn(Vector2<f64>, bool) -> (Vector2<f64>, Matrix2<f64>, Vector2<f64>),
    ) -> Option<Linearization<M>> {
        let n_parameters = 6 + M;
        // A coordinate's row of `[J, r]` is held in slots: the parameters of the product, the
        // residual, then the other (`extra`) parameters, so that the product's rows come first.
        // Without shared parameters the product's last slot stays zero.
        let gemm_parameters = n_parameters.min(GEMM_ROWS - 1);
        // The slot of parameter `i` (`n_parameters`: the residual).
        let slot = |i: usize| {
            if i == n_parameters {
                gemm_parameters
            } else if i < gemm_parameters {
                i
            } else {
                i + 1
            }
        };
        let camera = &state.camera;
        let CameraParams {
            fx,
            fy,
            cx,
            cy,
            skew,
            ..
        } = *camera.params();
        let valid_radius = camera.valid_range().undistorted_radius;
        let valid_radius_squared = valid_radius * valid_radius;
        let form = self.loss.form();
        let unit_weights = self.loss == Loss::Squared;
        let mut shared = SMatrix::<f64, M, M>::zeros();
        let mut shared_gradient = SVector::<f64, M>::zeros();
        let mut cost_sum = 0.0;
        let mut weighted_sum = 0.0;
        // The free shared parameters in their order: `log f`, `k1`, `(cx, cy)`.
        let mut order = [SharedParameter::Focal; MAX_SHARED];
        let mut free = 0;
        for (is_free, parameter) in [
            (self.shared.focal, SharedParameter::Focal),
            (self.shared.k1, SharedParameter::K1),
            (self.shared.principal_point, SharedParameter::PrincipalX),
            (self.shared.principal_point, SharedParameter::PrincipalY),
        ] {
            if is_free {
                order[free] = parameter;
                free += 1;
            }
        }
        debug_assert_eq!(free, M);
        let mut blocks = Vec::with_capacity(self.objects.len());
        for (o, pose) in self.objects.iter().zip(&state.poses) {
            let r = pose.rotation.matrix();
            let t = pose.translation;
            let row0 = Vector3::new(r[(0, 0)], r[(0, 1)], r[(0, 2)]);
            let row1 = Vector3::new(r[(1, 0)], r[(1, 1)], r[(1, 2)]);
            let row2 = Vector3::new(r[(2, 0)], r[(2, 1)], r[(2, 2)]);
            // Column-major `GEMM_ROWS x 2N`: per pixel coordinate the product's slots of
            // `sqrt(w) (J, r)`.
            let mut columns = self.columns.borrow_mut();
            // Every entry is written below: resized, not cleared.
            columns.resize(2 * o.points_3d.len(), [0.0; GEMM_ROWS]);
            // Per extra parameter, its weighted row's products with every slot.
            let mut extra = [[0.0f64; MAX_PARAMETERS + 1]; MAX_PARAMETERS + 1 - GEMM_ROWS];
            let mut squared_sum = 0.0;
            // Three passes over the points: through the pose, through the lens, then the
            // Jacobian rows. The first two are short loops of independent iterations, whose
            // long chains of dependent operations (a division each, the lens's polynomials)
            // overlap from one point to the next, as they did not in one loop with the rest.
            let mut lensed = self.lensed.borrow_mut();
            lensed.clear();
            for x in o.points_3d {
                let pc = r * x + t;
                if pc.z.is_nan() || pc.z <= 0.0 {
                    return None;
                }
                let inv_z = 1.0 / pc.z;
                let normalised = Vector2::new(pc.x * inv_z, pc.y * inv_z);
                let radius_squared = normalised.norm_squared();
                if radius_squared.is_nan() || radius_squared >= valid_radius_squared {
                    return None;
                }
                lensed.push(LensedPoint {
                    normalised,
                    inv_z,
                    distorted: Vector2::zeros(),
                    d_distorted: Matrix2::zeros(),
                    d_k1: Vector2::zeros(),
                });
            }
            // The lens gives `d distorted / d k1` beside the point when `k1` is refined, from
            // the terms they share (the fisheye model's `atan(r) / r`).
            for point in lensed.iter_mut() {
                (point.distorted, point.d_distorted, point.d_k1) =
                    lens(point.normalised, self.shared.k1);
            }
            let points = o.points_3d.iter().zip(o.points_2d).zip(lensed.iter());
            for (((x, obs), lensed), out) in points.zip(columns.chunks_exact_mut(2)) {
                let LensedPoint {
                    normalised,
                    inv_z,
                    distorted,
                    d_distorted,
                    d_k1,
                } = *lensed;
                let pixel_x = fx * distorted.x + skew * distorted.y + cx;
                let pixel_y = fy * distorted.y + cy;
                let residual = [pixel_x - obs.x, pixel_y - obs.y];
                // d normalised / d pc = [[1, 0, -x], [0, 1, -y]] / z; d(pc)/d(w) = -R [X]x,
                // so with a = R^T (d normalised_k / d pc), d normalised_k / d w = X x a.
                // d pixel / d normalised = P = K2 d distorted / d normalised.
                let a0 = (row0 - row2 * normalised.x) * inv_z;
                let a1 = (row1 - row2 * normalised.y) * inv_z;
                let w0 = x.cross(&a0);
                let w1 = x.cross(&a1);
                let basis = [
                    [w0.x, w0.y, w0.z, inv_z, 0.0, -normalised.x * inv_z],
                    [w1.x, w1.y, w1.z, 0.0, inv_z, -normalised.y * inv_z],
                ];
                let p = [
                    [
                        fx * d_distorted.m11 + skew * d_distorted.m21,
                        fx * d_distorted.m12 + skew * d_distorted.m22,
                    ],
                    [fy * d_distorted.m21, fy * d_distorted.m22],
                ];
                // The shared parameters' Jacobian entries in their order, per pixel coordinate.
                let shared_row = |axis: usize| -> [f64; M] {
                    std::array::from_fn(|m| match (order[m], axis) {
                        (SharedParameter::Focal, 0) => pixel_x - cx,
                        (SharedParameter::Focal, _) => pixel_y - cy,
                        (SharedParameter::K1, 0) => fx * d_k1.x + skew * d_k1.y,
                        (SharedParameter::K1, _) => fy * d_k1.y,
                        (SharedParameter::PrincipalX, axis) => f64::from(u8::from(axis == 0)),
                        (SharedParameter::PrincipalY, axis) => f64::from(u8::from(axis == 1)),
                    })
                };
                let weights = match form {
                    RobustForm::PerCoordinate => {
                        let (zu, zv) = (residual[0] * residual[0], residual[1] * residual[1]);
                        cost_sum += self.loss.rho(zu) + self.loss.rho(zv);
                        [self.loss.weight(zu), self.loss.weight(zv)]
                    }
                    _ => {
                        let z = residual[0] * residual[0] + residual[1] * residual[1];
                        cost_sum += self.loss.rho(z);
                        let w = self.loss.weight(z);
                        [w, w]
                    }
                };
                squared_sum += residual[0] * residual[0] + residual[1] * residual[1];
                for axis in 0..2 {
                    let shared_j = shared_row(axis);
                    // The product's slots, built in registers and stored whole: entries
                    // written one by one into an array that is then read in pairs stall on
                    // store forwarding.
                    let mut row = [0.0f64; GEMM_ROWS];
                    for (k, entry) in row.iter_mut().take(6).enumerate() {
                        *entry = p[axis][0] * basis[0][k] + p[axis][1] * basis[1][k];
                    }
                    if M == 0 {
                        row[6] = residual[axis];
                    } else {
                        row[6] = shared_j[0];
                        row[7] = residual[axis];
                    }
                    let scale = if unit_weights {
                        out[axis] = row;
                        1.0
                    } else {
                        let scale = weights[axis].sqrt();
                        out[axis] = row.map(|v| v * scale);
                        scale
                    };
                    // Each extra's products with the whole row in slot order: the product's
                    // slots, then the extras.
                    for (sums, &value) in extra.iter_mut().zip(&shared_j[1.min(M)..]) {
                        let v = value * scale * scale;
                        let (product, extras) = sums.split_at_mut(GEMM_ROWS);
                        for (sum, w) in product.iter_mut().zip(&row) {
                            *sum += v * w;
                        }
                        for (sum, w) in extras.iter_mut().zip(&shared_j[1.min(M)..]) {
                            *sum += v * w;
                        }
                    }
                }
            }
            let count = columns.len();
            let flat = columns.as_flattened();
            let jacobian_transpose = DMatrixView::from_slice(flat, GEMM_ROWS, count);
            let jacobian = MatrixView::<f64, Dyn, Dyn, Dyn, Dyn>::from_slice_with_strides(
                flat, count, GEMM_ROWS, GEMM_ROWS, 1,
            );
            let gram = jacobian_transpose * jacobian;
            // The product's lower triangle, so that the blocks are exactly symmetric; an extra
            // parameter's entries from its own sums (the same products in the same order
            // either way round).
            let lower = |i: usize, k: usize| {
                let (i, k) = (slot(i), slot(k));
                if i >= GEMM_ROWS {
                    extra[i - GEMM_ROWS][k]
                } else if k >= GEMM_ROWS {
                    extra[k - GEMM_ROWS][i]
                } else {
                    gram[(i.max(k), i.min(k))]
                }
            };
            for m in 0..M {
                for k in 0..M {
                    shared[(m, k)] += lower(6 + m, 6 + k);
                }
                shared_gradient[m] += lower(6 + m, n_parameters);
            }
            weighted_sum += lower(n_parameters, n_parameters);
            blocks.push(ObjectBlocks {
                pose: Matrix6::from_fn(lower),
                cross: SMatrix::<f64, 6, M>::from_fn(|i, m| lower(6 + m, i)),
                gradient: Vector6::from_fn(|i, _| lower(i, n_parameters)),
                squared_sum,
            });
        }
        Some(Linearization {
            objects: blocks,
            shared,
            shared_gradient,
            cost_sum,
            weighted_sum,
        })
    }
}

impl<const M: usize> LmProblem for CameraProblem<'_, '_, M> {
    type State = State;
    type Linearization = Linearization<M>;
    type Step = Step<M>;

    /// The normal equations over every object's points; `None` when a point does not project
    /// ([`CameraModel::project`]'s conditions).
    fn linearize(&self, state: &State) -> Option<Linearization<M>> {
        // The match on the model once, not per point: each arm's loop inlines its lens.
        let distortion = state.camera.distortion();
        // Each lens gives `(distorted, d distorted / d normalised, d distorted / d k1)`, the
        // last zero unless asked for.
        match distortion {
            // Without the rational terms, an arm of its own with `d distorted / d k1 = n r^2`
            // written out: merged with the rational arm, the standard cases ran 6 % to 7 % slower.
            Distortion::Standard { rational: None, .. } => {
                self.linearize_through(state, |n, with_k1| {
                    let (distorted, jacobian) = distortion.standard_with_jacobian(n);
                    let d_k1 = if with_k1 {
                        n * (n.x * n.x + n.y * n.y)
                    } else {
                        Vector2::zeros()
                    };
                    (distorted, jacobian, d_k1)
                })
            }
            Distortion::Standard { .. } => self.linearize_through(state, |n, with_k1| {
                with_d_k1(distortion, n, with_k1, |n| {
                    distortion.standard_with_jacobian(n)
                })
            }),
            Distortion::Fisheye { .. } => self.linearize_through(state, |n, with_k1| {
                distortion.fisheye_with_jacobian_of_square_radius(n, with_k1)
            }),
            _ => self.linearize_through(state, |n, with_k1| {
                with_d_k1(distortion, n, with_k1, |n| {
                    distortion.distort_with_jacobian(n)
                })
            }),
        }
    }

    fn cost_sum(lin: &Linearization<M>) -> f64 {
        lin.cost_sum
    }

    /// `max_k |g_k| / sqrt(H_kk * sum w z)`, as [`refine_multi`]'s criterion.
    fn scaled_gradient(&self, lin: &Linearization<M>) -> f64 {
        let poses = lin
            .objects
            .iter()
            .flat_map(|o| (0..6).map(|i| (o.gradient[i], o.pose[(i, i)])));
        let shared = (0..M).map(|i| (lin.shared_gradient[i], lin.shared[(i, i)]));
        super::refine::largest_scaled_gradient(lin.weighted_sum, poses.chain(shared))
    }

    /// Solves `(H + lambda diag(H)) d = -g` by eliminating the poses: per object a 6 x 6
    /// Cholesky solve, then the `M x M` Schur complement of the shared parameters.
    fn damped_step(&self, lin: &Linearization<M>, lambda: f64) -> Option<(Step<M>, f64)> {
        let max_diagonal = lin
            .objects
            .iter()
            .map(|o| o.pose.diagonal().max())
            .chain(lin.shared.diagonal().iter().copied())
            .fold(0.0f64, f64::max);
        let floor = DAMPING_DIAGONAL_FLOOR * max_diagonal;
        let damp = |h: f64| lambda * h.max(floor);
        let mut reduced = lin.shared;
        for i in 0..M {
            reduced[(i, i)] += damp(lin.shared[(i, i)]);
        }
        let mut reduced_rhs = -lin.shared_gradient;
        let mut eliminated = Vec::with_capacity(lin.objects.len());
        for o in &lin.objects {
            let mut b = o.pose;
            for i in 0..6 {
                b[(i, i)] += damp(o.pose[(i, i)]);
            }
            let chol = b.cholesky()?;
            let y = chol.solve(&o.gradient);
            let z = chol.solve(&o.cross);
            reduced -= o.cross.transpose() * z;
            reduced_rhs += o.cross.transpose() * y;
            eliminated.push((y, z));
        }
        let shared_step = if M == 0 {
            SVector::<f64, M>::zeros()
        } else {
            reduced.cholesky()?.solve(&reduced_rhs)
        };
        let objects: Vec<Vector6<f64>> = eliminated
            .iter()
            .map(|(y, z)| -y - z * shared_step)
            .collect();
        // Predicted decrease of sum rho under the undamped model: -2 g.d - d.H.d.
        let mut g_dot_d = lin.shared_gradient.dot(&shared_step);
        let mut d_h_d = shared_step.dot(&(lin.shared * shared_step));
        for (o, d) in lin.objects.iter().zip(&objects) {
            g_dot_d += o.gradient.dot(d);
            d_h_d += d.dot(&(o.pose * d)) + 2.0 * d.dot(&(o.cross * shared_step));
        }
        let predicted = -2.0 * g_dot_d - d_h_d;
        Some((
            Step {
                objects,
                shared: shared_step,
            },
            predicted,
        ))
    }

    /// `None` when the pose is not finite, or, validating steps, the stepped camera is invalid
    /// (its `k1` folds over).
    fn apply(&self, state: &State, step: &Step<M>) -> Option<State> {
        let poses: Vec<Pose> = state
            .poses
            .iter()
            .zip(&step.objects)
            .map(|(p, d)| {
                Pose::new(
                    p.rotation * Rotation3::new(Vector3::new(d[0], d[1], d[2])),
                    p.translation + Vector3::new(d[3], d[4], d[5]),
                )
            })
            .collect();
        let mut index = 0;
        let mut camera = state.camera;
        if self.shared.focal {
            camera = camera.with_f_px(camera.f_px() * step.shared[index].exp());
            index += 1;
        }
        if self.shared.k1 || self.shared.principal_point {
            let mut params = *camera.params();
            if self.shared.k1 {
                params.distortion = params
                    .distortion
                    .with_k1(params.distortion.k1() + step.shared[index]);
                index += 1;
            }
            if self.shared.principal_point {
                params.cx += step.shared[index];
                params.cy += step.shared[index + 1];
            }
            camera = if self.validate_steps {
                CameraModel::new(params).ok()?
            } else {
                camera.with_params_unvalidated(params)
            };
        }
        if !poses
            .iter()
            .all(|p| p.translation.iter().all(|v| v.is_finite()))
        {
            return None;
        }
        Some(State { poses, camera })
    }

    /// `|(dw, dt / |t|, d log f, dk1, d(cx, cy) / fx)|`.
    fn step_norm(&self, state: &State, step: &Step<M>) -> f64 {
        let mut sum = 0.0;
        for (p, d) in state.poses.iter().zip(&step.objects) {
            let t = p.translation.norm().max(f64::MIN_POSITIVE);
            sum += d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            sum += (d[3] * d[3] + d[4] * d[4] + d[5] * d[5]) / (t * t);
        }
        let mut index = 0;
        if self.shared.focal {
            sum += step.shared[index] * step.shared[index];
            index += 1;
        }
        if self.shared.k1 {
            sum += step.shared[index] * step.shared[index];
            index += 1;
        }
        if self.shared.principal_point {
            let f = state.camera.f_px();
            sum += (step.shared[index] * step.shared[index]
                + step.shared[index + 1] * step.shared[index + 1])
                / (f * f);
        }
        debug_assert!(is_positive(sum) || sum == 0.0);
        sum.sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;

    fn scene() -> (Pose, Vec<Vector3<f64>>) {
        let pose = Pose::new(
            Rotation3::from_euler_angles(0.3, -0.5, 0.2),
            Vector3::new(0.1, -0.05, 3.0),
        );
        let points = (0..60)
            .map(|i| {
                let a = f64::from(i);
                Vector3::new(
                    0.5 * (a * 0.7).sin(),
                    0.4 * (a * 1.3).cos(),
                    0.3 * (a * 0.37).sin(),
                )
            })
            .collect();
        (pose, points)
    }

    fn camera(distortion: Distortion) -> CameraModel {
        CameraModel::new(CameraParams {
            fx: 600.0,
            fy: 660.0,
            cx: 350.0,
            cy: 220.0,
            skew: 0.0,
            width: 640,
            height: 480,
            distortion,
        })
        .expect("valid")
    }

    #[test]
    fn recovers_the_pose_and_focal_length_through_distortion() {
        let (pose, points) = scene();
        let truth = camera(Distortion::standard(-0.25, 0.05, 1e-3, -1e-3, 0.0));
        let observed: Vec<Point2<f64>> = points
            .iter()
            .map(|x| truth.project(&pose.transform(x)).expect("projects"))
            .collect();
        let start = truth.with_f_px(500.0);
        let result = solve_with_camera(
            &points,
            &observed,
            &start,
            &Stage2Params::default(),
            &CameraRefinement::default(),
        )
        .expect("solves");
        assert!(
            (result.stage2.f_px - 600.0).abs() < 1e-9 * 600.0,
            "{}",
            result.stage2.f_px
        );
        assert!((result.stage2.translation - pose.translation).norm() < 1e-9 * 3.0);
        assert!((result.camera.fy() - 660.0).abs() < 1e-9 * 660.0);
    }

    #[test]
    fn refining_k1_recovers_it() {
        let (pose, points) = scene();
        let truth = camera(Distortion::standard(-0.2, 0.0, 0.0, 0.0, 0.0));
        let observed: Vec<Point2<f64>> = points
            .iter()
            .map(|x| truth.project(&pose.transform(x)).expect("projects"))
            .collect();
        let assumed = camera(Distortion::None).with_f_px(550.0);
        let result = solve_with_camera(
            &points,
            &observed,
            &assumed,
            &Stage2Params::default(),
            &CameraRefinement {
                k1: true,
                principal_point: false,
            },
        )
        .expect("solves");
        assert!(
            (result.camera.distortion().k1() + 0.2).abs() < 1e-7,
            "{:?}",
            result.camera
        );
        assert!((result.stage2.f_px - 600.0).abs() < 1e-6 * 600.0);
    }

    /// The block normal equations of `M` shared parameters against `sum w J^T J` and
    /// `sum w J^T r` of a central-difference Jacobian of the residuals, with the IRLS weights
    /// of `loss` at the state's residuals.
    fn check_block_normal_equations<const M: usize>(
        distortion: Distortion,
        shared: Shared,
        loss: Loss,
    ) {
        let (pose, points) = scene();
        let truth = camera(distortion);
        let observed: Vec<Point2<f64>> = points[..5]
            .iter()
            .enumerate()
            .map(|(i, x)| {
                let noise = Vector2::new(0.7, -0.4) * (1.0 + i as f64);
                truth.project(&pose.transform(x)).expect("projects") + noise
            })
            .collect();
        let objects = [ObjectCorrespondences {
            points_3d: &points[..5],
            points_2d: &observed,
            initial: pose,
        }];
        let problem = CameraProblem::<M> {
            objects: &objects,
            shared,
            loss,
            validate_steps: false,
            columns: RefCell::default(),
            lensed: RefCell::default(),
        };
        let state = State {
            poses: vec![pose],
            camera: truth.with_f_px(630.0),
        };
        let residuals = |s: &State| -> Vec<f64> {
            points[..5]
                .iter()
                .zip(&observed)
                .flat_map(|(x, obs)| {
                    let p = s
                        .camera
                        .project(&s.poses[0].transform(x))
                        .expect("projects");
                    [p.x - obs.x, p.y - obs.y]
                })
                .collect()
        };
        let n = 6 + M;
        let h = 1e-6;
        let mut jacobian = nalgebra::DMatrix::<f64>::zeros(10, n);
        for k in 0..n {
            let step = |sign: f64| {
                let mut d = nalgebra::DVector::<f64>::zeros(n);
                d[k] = sign * h;
                Step::<M> {
                    objects: vec![Vector6::from_fn(|i, _| d[i])],
                    shared: SVector::<f64, M>::from_fn(|i, _| d[6 + i]),
                }
            };
            let plus = problem.apply(&state, &step(1.0)).expect("valid");
            let minus = problem.apply(&state, &step(-1.0)).expect("valid");
            for (i, (a, b)) in residuals(&plus).iter().zip(residuals(&minus)).enumerate() {
                jacobian[(i, k)] = (a - b) / (2.0 * h);
            }
        }
        let r = nalgebra::DVector::from_vec(residuals(&state));
        let weights = nalgebra::DVector::from_iterator(
            10,
            r.as_slice().chunks(2).flat_map(|uv| match loss.form() {
                RobustForm::PerCoordinate => {
                    [loss.weight(uv[0] * uv[0]), loss.weight(uv[1] * uv[1])]
                }
                _ => [loss.weight(uv[0] * uv[0] + uv[1] * uv[1]); 2],
            }),
        );
        let weighted = nalgebra::DMatrix::from_diagonal(&weights);
        let jtj = jacobian.transpose() * &weighted * &jacobian;
        let jtr = jacobian.transpose() * &weighted * r;
        let lin = problem.linearize(&state).expect("projects");
        let o = &lin.objects[0];
        let mut blocks = nalgebra::DMatrix::<f64>::zeros(n, n);
        blocks.view_mut((0, 0), (6, 6)).copy_from(&o.pose);
        blocks.view_mut((0, 6), (6, M)).copy_from(&o.cross);
        blocks
            .view_mut((6, 0), (M, 6))
            .copy_from(&o.cross.transpose());
        blocks.view_mut((6, 6), (M, M)).copy_from(&lin.shared);
        let gradient = nalgebra::DVector::from_iterator(
            n,
            o.gradient.iter().chain(lin.shared_gradient.iter()).copied(),
        );
        let name = format!("{} with {M} shared, {loss:?}", distortion.model_name());
        let rel = (&jtj - &blocks).norm() / jtj.norm();
        assert!(rel < 1e-7, "{name}: J^T J differs by {rel}");
        let rel_g = (&jtr - &gradient).norm() / jtr.norm();
        assert!(rel_g < 1e-7, "{name}: J^T r differs by {rel_g}");
        assert_eq!(blocks, blocks.transpose(), "{name}: not symmetric");
    }

    /// Every count of shared parameters: those in the matrix product (`log f`) and those
    /// summed beside it (`k1`, the principal point), unit and IRLS weights, both lens models.
    #[test]
    fn block_normal_equations_match_finite_differences() {
        let standard = Distortion::standard(-0.25, 0.05, 1e-3, -1e-3, 0.0);
        let fisheye = Distortion::fisheye(0.05, -0.01, 0.002, 0.0);
        let shared = |focal, k1, principal_point| Shared {
            focal,
            k1,
            principal_point,
        };
        for distortion in [standard, fisheye] {
            for loss in [Loss::Squared, Loss::cauchy(1.0)] {
                check_block_normal_equations::<0>(distortion, shared(false, false, false), loss);
                check_block_normal_equations::<1>(distortion, shared(true, false, false), loss);
                check_block_normal_equations::<2>(distortion, shared(true, true, false), loss);
                check_block_normal_equations::<3>(distortion, shared(true, false, true), loss);
                check_block_normal_equations::<4>(distortion, shared(true, true, true), loss);
                // Without `log f`: `k1` or `cx` joins the product, `cy` is summed beside it.
                check_block_normal_equations::<2>(distortion, shared(false, false, true), loss);
                check_block_normal_equations::<3>(distortion, shared(false, true, true), loss);
            }
        }
    }

    #[test]
    fn a_fixed_focal_length_through_a_lens_stays_fixed() {
        let (pose, points) = scene();
        let truth = camera(Distortion::fisheye(0.05, -0.01, 0.002, 0.0));
        let observed: Vec<Point2<f64>> = points
            .iter()
            .map(|x| truth.project(&pose.transform(x)).expect("projects"))
            .collect();
        let start = Pose::new(
            pose.rotation * Rotation3::new(Vector3::new(0.02, -0.01, 0.01)),
            pose.translation * 1.05,
        );
        let objects = [ObjectCorrespondences {
            points_3d: &points,
            points_2d: &observed,
            initial: start,
        }];
        let params = RefineParams {
            refine_focal: false,
            ..RefineParams::default()
        };
        let refined = refine_camera(&objects, &truth, &params, &CameraRefinement::default())
            .expect("refines");
        assert_eq!(refined.camera, truth);
        assert!(refined.status.is_converged(), "{:?}", refined.status);
        assert!((refined.poses[0].translation - pose.translation).norm() < 1e-9 * 3.0);
    }

    #[test]
    fn the_ideal_camera_is_the_pinhole_pipeline_bit_for_bit() {
        let (pose, points) = scene();
        let k = Intrinsics::centred(600.0, 640, 480);
        let observed: Vec<Point2<f64>> = points
            .iter()
            .map(|x| k.project(&pose.transform(x)).expect("projects") + Vector2::new(0.3, -0.2))
            .collect();
        let start = Intrinsics { f_px: 520.0, ..k };
        let a = solve(&points, &observed, &start, &Stage2Params::default()).expect("solves");
        let b = solve_with_camera(
            &points,
            &observed,
            &CameraModel::ideal(&start),
            &Stage2Params::default(),
            &CameraRefinement::default(),
        )
        .expect("solves");
        assert_eq!(a, b.stage2);
    }
}
