//! Stage 2 through a full camera: aspect ratio, skew, principal point and lens distortion given,
//! and optionally `k1` and the principal point refined beside `R`, `t` and `f`.
//!
//! The observed pixels are first undistorted with the given camera into the square-pixel
//! pinhole camera of focal length `fx` and the same principal point
//! ([`CameraModel::to_square_undistorted`]), where the pinhole pipeline ([`solve`] or
//! [`refine_multi`]: EPnP or RANSAC, then the joint refinement) runs unchanged. Its pose and
//! focal length then start a Levenberg-Marquardt refinement in the observed (distorted) pixels
//! through the full model ([`refine_camera`]): per object `R` (so3, right-multiplied) and `t`,
//! shared by every object of the image `log f` (`fx`, `fy` and the skew scale together: aspect
//! ratio and skew angle are given), and, when asked, `k1` and `(cx, cy)`. So the reprojection
//! error is minimised where the noise is, not in the undistorted image whose local scale
//! varies. The ideal camera without `k1` or principal-point refinement skips all of this: its
//! results are [`solve`]'s, bit for bit.
//!
//! The principal point is ill-conditioned from one object: a shift of `(cx, cy)` is nearly the
//! same image motion as a small rotation about the camera's y and x axes (exactly so in the
//! affine limit of a small, far object), so it is only determined by perspective and
//! distortion; see docs/solver.md.

use nalgebra::{DMatrix, DVector, Point2, Rotation3, Vector2, Vector3};

use super::{
    Loss, MIN_CORRESPONDENCES, ObjectCorrespondences, RefineParams, RefineStatus, RobustForm,
    SolverError, Stage2Params, Stage2Result, is_positive, refine_multi, solve,
};
use crate::camera::{CameraModel, CameraParams, Distortion, Pose};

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

/// The observed pixels moved into the square-pixel undistorted camera; an error names the
/// first point without a ray.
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
            camera
                .to_square_undistorted(p)
                .map_err(|source| SolverError::Undistort { index, source })
        })
        .collect()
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
    let undistorted = undistort_points(camera, points_2d)?;
    let mut stage2 = solve(points_3d, &undistorted, &square, params)?;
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
/// parameters, plus `k1` and the principal point when asked): [`refine_multi`] on the
/// undistorted points, then [`refine_camera`] in the observed pixels. For the ideal camera
/// with nothing else to refine, [`refine_multi`]'s result alone.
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

/// Cost and normal equations at a state; `None` when a point does not project.
struct Linearization {
    cost_sum: f64,
    hessian: DMatrix<f64>,
    gradient: DVector<f64>,
}

/// Levenberg-Marquardt in the observed pixels through the full camera, from the objects'
/// initial poses and `camera`: per object `(w, t)`, shared `log f` (unless
/// `params.refine_focal` is false), `k1` and `(cx, cy)` as `refinement` asks. Robust losses
/// enter as IRLS weights. Stops on the cost and step tolerances of `params`, or after
/// `params.max_iterations` steps.
pub fn refine_camera(
    objects: &[ObjectCorrespondences<'_>],
    camera: &CameraModel,
    params: &RefineParams,
    refinement: &CameraRefinement,
) -> Result<CameraRefineResult, SolverError> {
    if objects.is_empty() {
        return Err(SolverError::NoObjects);
    }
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
    let start_camera = if refinement.k1 && camera.distortion().is_none() {
        CameraModel::new(CameraParams {
            distortion: Distortion::standard(0.0, 0.0, 0.0, 0.0, 0.0),
            ..*camera.params()
        })
        .map_err(|source| SolverError::Undistort { index: 0, source })?
    } else {
        *camera
    };
    let mut state = State {
        poses: objects.iter().map(|o| o.initial).collect(),
        camera: start_camera,
    };
    let point_count: usize = objects.iter().map(|o| o.points_3d.len()).sum();
    let n = point_count as f64;
    let mut lin =
        linearize(objects, &state, shared, params.loss).ok_or(SolverError::PointsBehindCamera {
            count: 0,
            total: point_count,
        })?;
    let initial_cost = lin.cost_sum / n;
    let mut lambda = params.initial_damping;
    let mut nu = 2.0;
    let mut iterations = 0;
    let size = lin.gradient.len();
    let status = loop {
        if lin.cost_sum == 0.0 {
            break RefineStatus::ZeroCost;
        }
        if iterations >= params.max_iterations {
            break RefineStatus::MaxIterations;
        }
        iterations += 1;
        let max_diagonal = lin.hessian.diagonal().max();
        let mut damped = lin.hessian.clone();
        for i in 0..size {
            damped[(i, i)] += lambda * lin.hessian[(i, i)].max(1e-12 * max_diagonal);
        }
        let Some(step) = damped.cholesky().map(|c| -c.solve(&lin.gradient)) else {
            lambda *= nu;
            nu *= 2.0;
            if lambda > super::MAX_DAMPING {
                break RefineStatus::NoDecrease;
            }
            continue;
        };
        let predicted = -lin.gradient.dot(&step) * 2.0 - step.dot(&(&lin.hessian * &step));
        let Some(trial) = apply(&state, &step, shared) else {
            lambda *= nu;
            nu *= 2.0;
            if lambda > super::MAX_DAMPING {
                break RefineStatus::NoDecrease;
            }
            continue;
        };
        let step_norm = scaled_step_norm(&state, &step, shared);
        let accepted =
            linearize(objects, &trial, shared, params.loss).filter(|t| t.cost_sum < lin.cost_sum);
        if let Some(trial_lin) = accepted {
            let relative_decrease = (lin.cost_sum - trial_lin.cost_sum) / lin.cost_sum;
            let gain = if predicted > 0.0 {
                (lin.cost_sum - trial_lin.cost_sum) / predicted
            } else {
                0.0
            };
            state = trial;
            lin = trial_lin;
            lambda *= (1.0f64 / 3.0).max(1.0 - (2.0 * gain - 1.0).powi(3));
            nu = 2.0;
            if step_norm <= params.step_tolerance {
                break RefineStatus::StepTolerance;
            }
            if relative_decrease <= params.cost_tolerance {
                break RefineStatus::CostTolerance;
            }
        } else {
            if step_norm <= params.step_tolerance {
                break RefineStatus::StepTolerance;
            }
            lambda *= nu;
            nu *= 2.0;
            if lambda > super::MAX_DAMPING {
                break RefineStatus::NoDecrease;
            }
        }
    };
    let reproj_rmse_px = objects
        .iter()
        .zip(&state.poses)
        .map(|(o, pose)| {
            let used = vec![true; o.points_3d.len()];
            rmse_px(o.points_3d, o.points_2d, &state.camera, pose, &used)
        })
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

/// The IRLS-weighted normal equations `H = sum w J^T J`, `g = sum w J^T r` (residuals in
/// pixels) over every object's points, the poses first (6 per object), then the shared block.
fn linearize(
    objects: &[ObjectCorrespondences<'_>],
    state: &State,
    shared: Shared,
    loss: Loss,
) -> Option<Linearization> {
    let m = shared.count();
    let size = 6 * objects.len() + m;
    let mut hessian = DMatrix::zeros(size, size);
    let mut gradient = DVector::zeros(size);
    let mut cost_sum = 0.0;
    let camera = &state.camera;
    let (cx, cy) = (camera.cx(), camera.cy());
    let pixel_matrix = camera.pixel_matrix();
    let form = loss.form();
    // One row of the Jacobian: 6 pose entries, then the shared ones.
    let mut rows = [[0.0f64; 10]; 2];
    for (k, (o, pose)) in objects.iter().zip(&state.poses).enumerate() {
        let r = pose.rotation.matrix();
        for (x, obs) in o.points_3d.iter().zip(o.points_2d) {
            let pc = r * x + pose.translation;
            let (pixel, d_pixel) = camera.project_with_jacobian(&pc)?;
            let residual = Vector2::new(pixel.x - obs.x, pixel.y - obs.y);
            // d(pc)/d(w) = -R [X]x, so d(pixel)/d(w) = (J R) [X]x^T = -(J R) [X]x.
            let jr = d_pixel * r;
            for (axis, row) in rows.iter_mut().enumerate() {
                let a = Vector3::new(jr[(axis, 0)], jr[(axis, 1)], jr[(axis, 2)]);
                let w = x.cross(&a);
                row[..6].copy_from_slice(&[
                    w.x,
                    w.y,
                    w.z,
                    d_pixel[(axis, 0)],
                    d_pixel[(axis, 1)],
                    d_pixel[(axis, 2)],
                ]);
            }
            let mut column = 6;
            if shared.focal {
                rows[0][column] = pixel.x - cx;
                rows[1][column] = pixel.y - cy;
                column += 1;
            }
            if shared.k1 {
                let normalised = Vector2::new(pc.x / pc.z, pc.y / pc.z);
                let d_k1 = pixel_matrix * camera.distortion().d_distorted_d_k1(normalised);
                rows[0][column] = d_k1.x;
                rows[1][column] = d_k1.y;
                column += 1;
            }
            if shared.principal_point {
                rows[0][column] = 1.0;
                rows[1][column] = 0.0;
                rows[0][column + 1] = 0.0;
                rows[1][column + 1] = 1.0;
            }
            let weights = match form {
                RobustForm::PerCoordinate => {
                    let (zu, zv) = (residual.x * residual.x, residual.y * residual.y);
                    cost_sum += loss.rho(zu) + loss.rho(zv);
                    [loss.weight(zu), loss.weight(zv)]
                }
                _ => {
                    let z = residual.norm_squared();
                    cost_sum += loss.rho(z);
                    let w = loss.weight(z);
                    [w, w]
                }
            };
            // Scatter into the pose block of object k and the shared block.
            let index = |i: usize| {
                if i < 6 {
                    6 * k + i
                } else {
                    6 * objects.len() + i - 6
                }
            };
            for (axis, (full_row, weight)) in rows.iter().zip(weights).enumerate() {
                let row = &full_row[..6 + m];
                for (i, &ji) in row.iter().enumerate() {
                    if ji == 0.0 {
                        continue;
                    }
                    gradient[index(i)] += weight * ji * residual[axis];
                    for (j, &jj) in row.iter().enumerate().take(i + 1) {
                        hessian[(index(i), index(j))] += weight * ji * jj;
                    }
                }
            }
        }
    }
    hessian.fill_upper_triangle_with_lower_triangle();
    Some(Linearization {
        cost_sum,
        hessian,
        gradient,
    })
}

/// The state after a step; `None` when the stepped camera is invalid (its `k1` folds over).
fn apply(state: &State, step: &DVector<f64>, shared: Shared) -> Option<State> {
    let poses: Vec<Pose> = state
        .poses
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let d = step.fixed_rows::<6>(6 * k);
            Pose::new(
                p.rotation * Rotation3::new(Vector3::new(d[0], d[1], d[2])),
                p.translation + Vector3::new(d[3], d[4], d[5]),
            )
        })
        .collect();
    let mut index = 6 * state.poses.len();
    let mut camera = state.camera;
    if shared.focal {
        camera = camera.with_f_px(camera.f_px() * step[index].exp());
        index += 1;
    }
    if shared.k1 || shared.principal_point {
        let mut params = *camera.params();
        if shared.k1 {
            params.distortion = params
                .distortion
                .with_k1(params.distortion.k1() + step[index]);
            index += 1;
        }
        if shared.principal_point {
            params.cx += step[index];
            params.cy += step[index + 1];
        }
        camera = CameraModel::new(params).ok()?;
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
fn scaled_step_norm(state: &State, step: &DVector<f64>, shared: Shared) -> f64 {
    let mut sum = 0.0;
    for (k, p) in state.poses.iter().enumerate() {
        let d = step.fixed_rows::<6>(6 * k);
        let t = p.translation.norm().max(f64::MIN_POSITIVE);
        sum += d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        sum += (d[3] * d[3] + d[4] * d[4] + d[5] * d[5]) / (t * t);
    }
    let mut index = 6 * state.poses.len();
    if shared.focal {
        sum += step[index] * step[index];
        index += 1;
    }
    if shared.k1 {
        sum += step[index] * step[index];
        index += 1;
    }
    if shared.principal_point {
        let f = state.camera.f_px();
        sum += (step[index] * step[index] + step[index + 1] * step[index + 1]) / (f * f);
    }
    debug_assert!(is_positive(sum) || sum == 0.0);
    sum.sqrt()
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
