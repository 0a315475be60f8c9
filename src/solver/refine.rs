//! Joint refinement of rotation, translation and focal length by Levenberg-Marquardt.
//!
//! Parameters per object: a rotation update `w` (so3, right-multiplied: `R <- R exp([w]x)`) and a
//! translation update; shared by all objects of an image: the focal length as `f <- f exp(df)`,
//! which keeps it positive and makes its step relative. One object is the 7-parameter problem of
//! the paper (6 with the focal length fixed); N objects share the focal length (1 + 6N). The
//! principal point stays fixed.
//!
//! The cost is `(1/N) sum_i rho(z_i)` over all correspondences (see [`Loss`]); residuals are in
//! pixels. Each iteration builds the IRLS-weighted normal equations `H = sum w J^T J`,
//! `g = sum w J^T r` with analytic Jacobians, solves `(H + lambda diag(H)) d = -g` by
//! eliminating the shared focal length (a Schur complement, so N objects cost N 6x6 Cholesky
//! solves), and accepts the step when the cost decreases. `lambda` follows Nielsen's rule:
//! times `max(1/3, 1 - (2 rho - 1)^3)` on success, times `nu` (doubling) on failure.
//!
//! Stopping criteria, checked in this order (see [`RefineStatus`]):
//! 1. zero cost;
//! 2. gradient: `max_k |g_k| / sqrt(H_kk * sum w z) <= gradient_tolerance` (the cosine between
//!    the weighted residual and each Jacobian column, as MINPACK's `gtol`);
//! 3. step: `|(dw, dt / |t|, df)| <= step_tolerance` (radians, relative translation, relative
//!    focal length);
//! 4. cost: an accepted step lowered the cost by at most `cost_tolerance` relative;
//! 5. no decrease: `lambda` exceeded [`MAX_DAMPING`] without a step lowering the cost (the cost
//!    is at its floor in floating point);
//! 6. `max_iterations` steps tried (accepted or not).
//!
//! A trial step that puts any point behind the camera is rejected.
//!
//! The loop itself (`LmProblem`, `levenberg_marquardt`) is shared with the full-camera
//! refinement of `camera.rs`.

use nalgebra::{Matrix6, Point2, Rotation3, SMatrix, SVector, Vector3, Vector6};

use super::{
    Loss, MIN_CORRESPONDENCES, PrincipalAxes, RobustForm, SolverError, is_positive, validate,
    validate_intrinsics,
};
use crate::camera::{Intrinsics, Pose};

/// Damping above which the refinement gives up looking for a decrease.
pub const MAX_DAMPING: f64 = 1e16;

/// The scales, as multiples of the loss's own, of the intermediate steps of the graduated
/// refinement of a robust loss (see `run`).
const CONTINUATION_SCALES: [f64; 3] = [8.0, 4.0, 2.0];

/// Floor of the damping diagonal relative to its largest entry, so that a parameter the data
/// does not constrain still gets a finite step.
pub(super) const DAMPING_DIAGONAL_FLOOR: f64 = 1e-12;

/// Settings of the Levenberg-Marquardt refinement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineParams {
    /// The loss of the reprojection errors.
    pub loss: Loss,
    /// Whether the focal length is refined (7 parameters per object) or held (6).
    pub refine_focal: bool,
    /// The most steps tried, accepted or not.
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the cost by at most this fraction.
    pub cost_tolerance: f64,
    /// Stop when the scaled step `|(dw, dt / |t|, df)|` is at most this.
    pub step_tolerance: f64,
    /// Stop when every scaled gradient entry is at most this.
    pub gradient_tolerance: f64,
    /// The initial damping `lambda`, relative to the diagonal of `H`.
    pub initial_damping: f64,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            loss: Loss::Squared,
            refine_focal: true,
            max_iterations: 100,
            cost_tolerance: 1e-12,
            step_tolerance: 1e-12,
            gradient_tolerance: 1e-12,
            initial_damping: 1e-4,
        }
    }
}

impl RefineParams {
    pub(super) fn validate(&self) -> Result<(), SolverError> {
        if !self.loss.is_valid() {
            return Err(SolverError::InvalidParameter {
                name: "loss scale",
                reason: "must be a positive finite number of pixels",
            });
        }
        let tolerances = [
            self.cost_tolerance,
            self.step_tolerance,
            self.gradient_tolerance,
        ];
        if tolerances.iter().any(|t| !(t.is_finite() && *t >= 0.0)) {
            return Err(SolverError::InvalidParameter {
                name: "tolerance",
                reason: "must be a finite number >= 0",
            });
        }
        if !(self.initial_damping.is_finite() && is_positive(self.initial_damping)) {
            return Err(SolverError::InvalidParameter {
                name: "initial_damping",
                reason: "must be a positive finite number",
            });
        }
        Ok(())
    }
}

/// Why the refinement stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum RefineStatus {
    /// The cost is exactly zero.
    ZeroCost,
    /// The scaled gradient fell below `gradient_tolerance`.
    GradientTolerance,
    /// The scaled step fell below `step_tolerance`.
    StepTolerance,
    /// An accepted step lowered the cost by at most `cost_tolerance` relative.
    CostTolerance,
    /// No step lowered the cost before the damping reached [`MAX_DAMPING`].
    NoDecrease,
    /// `max_iterations` steps were tried without meeting a criterion.
    MaxIterations,
}

impl RefineStatus {
    /// Whether a convergence criterion was met (everything but `MaxIterations`).
    pub fn is_converged(self) -> bool {
        self != Self::MaxIterations
    }

    /// A short lowercase name, as written in solution files.
    pub fn name(self) -> &'static str {
        match self {
            Self::ZeroCost => "zero_cost",
            Self::GradientTolerance => "gradient_tolerance",
            Self::StepTolerance => "step_tolerance",
            Self::CostTolerance => "cost_tolerance",
            Self::NoDecrease => "no_decrease",
            Self::MaxIterations => "max_iterations",
        }
    }
}

/// The refined pose and focal length of one object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineResult {
    /// `R`, object to camera.
    pub rotation: Rotation3<f64>,
    /// `t` in metres.
    pub translation: Vector3<f64>,
    /// The focal length in pixels (the initial one when it was held fixed).
    pub f_px: f64,
    /// The cost `(1/N) sum rho(z_i)` at the start.
    pub initial_cost: f64,
    /// The cost at the end.
    pub final_cost: f64,
    /// Root-mean-square reprojection error in pixels at the end (whatever the loss).
    pub reproj_rmse_px: f64,
    /// Steps tried, accepted or not.
    pub iterations: usize,
    /// Why it stopped.
    pub status: RefineStatus,
}

impl RefineResult {
    /// The refined pose.
    pub fn pose(&self) -> Pose {
        Pose::new(self.rotation, self.translation)
    }
}

/// One object of a multi-object refinement: its correspondences and initial pose.
#[derive(Clone, Copy, Debug)]
pub struct ObjectCorrespondences<'a> {
    /// Points in the object frame, metres.
    pub points_3d: &'a [Vector3<f64>],
    /// Their observed image positions, pixels.
    pub points_2d: &'a [Point2<f64>],
    /// The initial pose.
    pub initial: Pose,
}

/// The result of a multi-object refinement with a shared focal length.
#[derive(Clone, Debug, PartialEq)]
pub struct MultiRefineResult {
    /// The refined poses, in input order.
    pub poses: Vec<Pose>,
    /// The shared focal length in pixels.
    pub f_px: f64,
    /// The cost `(1/N) sum rho(z_i)` over all correspondences at the start.
    pub initial_cost: f64,
    /// The cost at the end.
    pub final_cost: f64,
    /// Root-mean-square reprojection error in pixels of each object at the end.
    pub reproj_rmse_px: Vec<f64>,
    /// Steps tried, accepted or not.
    pub iterations: usize,
    /// Why it stopped.
    pub status: RefineStatus,
}

/// Refines the pose of one object and (unless `params.refine_focal` is false) the focal length,
/// starting from `initial` and `intrinsics.f_px`.
pub fn refine(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    initial: &Pose,
    params: &RefineParams,
) -> Result<RefineResult, SolverError> {
    validate(points_3d, points_2d, intrinsics, MIN_CORRESPONDENCES)?;
    PrincipalAxes::of(points_3d)?;
    let objects = [ObjectCorrespondences {
        points_3d,
        points_2d,
        initial: *initial,
    }];
    let multi = run(&objects, intrinsics, params)?;
    Ok(RefineResult {
        rotation: multi.poses[0].rotation,
        translation: multi.poses[0].translation,
        f_px: multi.f_px,
        initial_cost: multi.initial_cost,
        final_cost: multi.final_cost,
        reproj_rmse_px: multi.reproj_rmse_px[0],
        iterations: multi.iterations,
        status: multi.status,
    })
}

/// Refines the poses of several objects of one image with one shared focal length
/// (1 + 6N parameters, or 6N with it fixed), starting from their initial poses and
/// `intrinsics.f_px`.
pub fn refine_multi(
    objects: &[ObjectCorrespondences<'_>],
    intrinsics: &Intrinsics,
    params: &RefineParams,
) -> Result<MultiRefineResult, SolverError> {
    if objects.is_empty() {
        return Err(SolverError::NoObjects);
    }
    validate_intrinsics(intrinsics)?;
    for (index, o) in objects.iter().enumerate() {
        validate(o.points_3d, o.points_2d, intrinsics, MIN_CORRESPONDENCES)
            .and_then(|()| PrincipalAxes::of(o.points_3d).map(|_| ()))
            .map_err(|e| SolverError::Object {
                index,
                source: Box::new(e),
            })?;
    }
    run(objects, intrinsics, params)
}

/// The parameter state: one pose per object and the shared focal length.
#[derive(Clone, Debug)]
struct State {
    rotations: Vec<Rotation3<f64>>,
    translations: Vec<Vector3<f64>>,
    f_px: f64,
}

/// The normal equations of one object: 7x7 over (w, t, log f) and the gradient.
struct ObjectSystem {
    /// The model Hessian (halved): `sum w J^T J` plus, for a robust loss, the second-order
    /// term of the loss, `sum 2 rho''(z) (J^T r)(J^T r)^T`; indefinite where the loss is concave.
    hessian: SMatrix<f64, 7, 7>,
    /// The diagonal of `sum w J^T J`, which scales the damping and the gradient criterion.
    diagonal: SVector<f64, 7>,
    gradient: SVector<f64, 7>,
}

/// The linearised problem at a state.
struct Linearization {
    objects: Vec<ObjectSystem>,
    /// `sum rho`.
    cost_sum: f64,
    /// `sum w z`, the weighted squared residual norm of the gradient criterion.
    weighted_sum: f64,
}

struct Problem<'a, 'b> {
    objects: &'b [ObjectCorrespondences<'a>],
    cx: f64,
    cy: f64,
    loss: Loss,
    form: RobustForm,
    point_count: usize,
    refine_focal: bool,
}

impl Problem<'_, '_> {
    /// Root-mean-square reprojection error of each object at a state.
    fn rmse(&self, state: &State) -> Vec<f64> {
        self.objects
            .iter()
            .enumerate()
            .map(|(k, o)| {
                let pose = Pose::new(state.rotations[k], state.translations[k]);
                let intrinsics = Intrinsics {
                    f_px: state.f_px,
                    cx: self.cx,
                    cy: self.cy,
                    width: 0,
                    height: 0,
                };
                super::reprojection_rmse_px(o.points_3d, o.points_2d, &intrinsics, &pose)
            })
            .collect()
    }

    /// The weighted normal equations at a state; `None` when a point is not in front.
    fn linearize(&self, state: &State) -> Option<Linearization> {
        let f = state.f_px;
        let mut systems = Vec::with_capacity(self.objects.len());
        let mut cost_sum = 0.0;
        let mut weighted_sum = 0.0;
        for (k, o) in self.objects.iter().enumerate() {
            let r = state.rotations[k].matrix();
            let t = state.translations[k];
            let row0 = Vector3::new(r[(0, 0)], r[(0, 1)], r[(0, 2)]);
            let row1 = Vector3::new(r[(1, 0)], r[(1, 1)], r[(1, 2)]);
            let row2 = Vector3::new(r[(2, 0)], r[(2, 1)], r[(2, 2)]);
            let mut hessian = SMatrix::<f64, 7, 7>::zeros();
            let mut curvature = SMatrix::<f64, 7, 7>::zeros();
            let mut gradient = SVector::<f64, 7>::zeros();
            for (x, obs) in o.points_3d.iter().zip(o.points_2d) {
                let pc = r * x + t;
                if !is_positive(pc.z) {
                    return None;
                }
                let iz = 1.0 / pc.z;
                let xn = pc.x * iz;
                let yn = pc.y * iz;
                let ru = f * xn + self.cx - obs.x;
                let rv = f * yn + self.cy - obs.y;
                let fiz = f * iz;
                // d(u, v) / d(pc) = f / z [[1, 0, -x/z], [0, 1, -y/z]]; d(pc)/d(w) = -R [X]x.
                let a_u = (row0 - row2 * xn) * fiz;
                let a_v = (row1 - row2 * yn) * fiz;
                let w_u = x.cross(&a_u);
                let w_v = x.cross(&a_v);
                let j_u =
                    SVector::<f64, 7>::from([w_u.x, w_u.y, w_u.z, fiz, 0.0, -fiz * xn, f * xn]);
                let j_v =
                    SVector::<f64, 7>::from([w_v.x, w_v.y, w_v.z, 0.0, fiz, -fiz * yn, f * yn]);
                let (weight_u, weight_v) = match self.form {
                    RobustForm::ResidualNorm => {
                        let z = ru * ru + rv * rv;
                        cost_sum += self.loss.rho(z);
                        let w = self.loss.weight(z);
                        let second = self.loss.second_derivative(z);
                        if second != 0.0 {
                            // d^2 rho(|r|^2) = 2 rho' J^T J + 4 rho'' (J^T r)(J^T r)^T, halved.
                            let q = j_u * ru + j_v * rv;
                            curvature.syger(2.0 * second, &q, &q, 1.0);
                        }
                        (w, w)
                    }
                    RobustForm::PerCoordinate => {
                        let (zu, zv) = (ru * ru, rv * rv);
                        cost_sum += self.loss.rho(zu) + self.loss.rho(zv);
                        let (second_u, second_v) = (
                            self.loss.second_derivative(zu),
                            self.loss.second_derivative(zv),
                        );
                        if second_u != 0.0 {
                            curvature.syger(2.0 * second_u * zu, &j_u, &j_u, 1.0);
                        }
                        if second_v != 0.0 {
                            curvature.syger(2.0 * second_v * zv, &j_v, &j_v, 1.0);
                        }
                        (self.loss.weight(zu), self.loss.weight(zv))
                    }
                };
                weighted_sum += weight_u * ru * ru + weight_v * rv * rv;
                hessian.syger(weight_u, &j_u, &j_u, 1.0);
                hessian.syger(weight_v, &j_v, &j_v, 1.0);
                gradient.axpy(weight_u * ru, &j_u, 1.0);
                gradient.axpy(weight_v * rv, &j_v, 1.0);
            }
            hessian.fill_upper_triangle_with_lower_triangle();
            let diagonal = hessian.diagonal();
            if self.loss != Loss::Squared {
                curvature.fill_upper_triangle_with_lower_triangle();
                hessian += curvature;
            }
            systems.push(ObjectSystem {
                hessian,
                diagonal,
                gradient,
            });
        }
        Some(Linearization {
            objects: systems,
            cost_sum,
            weighted_sum,
        })
    }
}

/// A step: per object (dw, dt), and d(log f).
struct Step {
    objects: Vec<Vector6<f64>>,
    focal: f64,
}

/// Solves `(H + lambda D) d = -g` by eliminating the focal length; `None` when a block is not
/// positive definite.
fn damped_step(lin: &Linearization, lambda: f64, refine_focal: bool) -> Option<(Step, f64)> {
    let max_diagonal = lin
        .objects
        .iter()
        .flat_map(|o| o.diagonal.iter().copied())
        .fold(0.0f64, f64::max);
    let floor = DAMPING_DIAGONAL_FLOOR * max_diagonal;
    let damp = |h: f64| lambda * h.max(floor);

    let mut focal_hessian = 0.0;
    let mut focal_diagonal = 0.0;
    let mut focal_gradient = 0.0;
    let mut schur = 0.0;
    let mut rhs = 0.0;
    let mut blocks = Vec::with_capacity(lin.objects.len());
    for o in &lin.objects {
        let mut b: Matrix6<f64> = o.hessian.fixed_view::<6, 6>(0, 0).into();
        for i in 0..6 {
            b[(i, i)] += damp(o.diagonal[i]);
        }
        let chol = b.cholesky()?;
        let g: Vector6<f64> = o.gradient.fixed_rows::<6>(0).into();
        let hf: Vector6<f64> = o.hessian.fixed_view::<6, 1>(0, 6).into();
        let y = chol.solve(&g);
        let z = chol.solve(&hf);
        focal_hessian += o.hessian[(6, 6)];
        focal_diagonal += o.diagonal[6];
        focal_gradient += o.gradient[6];
        schur -= hf.dot(&z);
        rhs += hf.dot(&y);
        blocks.push((y, z));
    }
    let focal = if refine_focal {
        let denominator = focal_hessian + damp(focal_diagonal) + schur;
        if !is_positive(denominator) {
            return None;
        }
        (rhs - focal_gradient) / denominator
    } else {
        0.0
    };
    let objects: Vec<Vector6<f64>> = blocks.iter().map(|(y, z)| -y - z * focal).collect();

    // Predicted decrease of sum rho under the model: -g.d + lambda d.D.d.
    let mut predicted = 0.0;
    for (o, d) in lin.objects.iter().zip(&objects) {
        let g: Vector6<f64> = o.gradient.fixed_rows::<6>(0).into();
        predicted -= g.dot(d);
        for i in 0..6 {
            predicted += damp(o.diagonal[i]) * d[i] * d[i];
        }
    }
    if refine_focal {
        predicted += -focal_gradient * focal + damp(focal_diagonal) * focal * focal;
    }
    Some((Step { objects, focal }, predicted))
}

/// Applies a step to a state.
fn apply(state: &State, step: &Step) -> State {
    let rotations = state
        .rotations
        .iter()
        .zip(&step.objects)
        .map(|(r, d)| r * Rotation3::new(Vector3::new(d[0], d[1], d[2])))
        .collect();
    let translations = state
        .translations
        .iter()
        .zip(&step.objects)
        .map(|(t, d)| t + Vector3::new(d[3], d[4], d[5]))
        .collect();
    State {
        rotations,
        translations,
        f_px: state.f_px * step.focal.exp(),
    }
}

/// The scaled step norm `|(dw, dt / |t|, df)|`.
fn scaled_step_norm(state: &State, step: &Step) -> f64 {
    let mut sum = step.focal * step.focal;
    for (t, d) in state.translations.iter().zip(&step.objects) {
        let t_norm = t.norm().max(f64::MIN_POSITIVE);
        sum += d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        sum += (d[3] * d[3] + d[4] * d[4] + d[5] * d[5]) / (t_norm * t_norm);
    }
    sum.sqrt()
}

/// The largest scaled gradient entry `|g_k| / sqrt(H_kk * sum w z)` over the parameters'
/// `(g_k, H_kk)`, with `sum w z` = `weighted_sum`; entries with `H_kk <= 0` are skipped, and
/// a zero weighted sum gives 0.
pub(super) fn largest_scaled_gradient(
    weighted_sum: f64,
    entries: impl IntoIterator<Item = (f64, f64)>,
) -> f64 {
    let norm = weighted_sum.sqrt();
    if !is_positive(norm) {
        return 0.0;
    }
    entries
        .into_iter()
        .filter(|&(_, h)| h > 0.0)
        .fold(0.0f64, |worst, (g, h)| {
            worst.max(g.abs() / (h.sqrt() * norm))
        })
}

/// The largest scaled gradient entry of the joint refinement's normal equations.
fn scaled_gradient(lin: &Linearization, refine_focal: bool) -> f64 {
    let focal = lin.objects.iter().fold((0.0, 0.0), |(g, h), o| {
        (g + o.gradient[6], h + o.diagonal[6])
    });
    let poses = lin
        .objects
        .iter()
        .flat_map(|o| (0..6).map(|i| (o.gradient[i], o.diagonal[i])));
    largest_scaled_gradient(lin.weighted_sum, poses.chain(refine_focal.then_some(focal)))
}

/// A least-squares problem as the Levenberg-Marquardt schedule of [`levenberg_marquardt`]
/// sees it: a state, its linearisation (which carries the cost), and damped steps.
pub(super) trait LmProblem {
    /// The parameters.
    type State;
    /// The normal equations and the cost at a state.
    type Linearization;
    /// A step of every parameter.
    type Step;
    /// The linearisation at a state; `None` when the cost is undefined there.
    fn linearize(&self, state: &Self::State) -> Option<Self::Linearization>;
    /// `sum rho` of a linearisation.
    fn cost_sum(lin: &Self::Linearization) -> f64;
    /// The largest scaled gradient entry, compared with `gradient_tolerance`.
    fn scaled_gradient(&self, lin: &Self::Linearization) -> f64;
    /// The step of the damped normal equations `(H + lambda D) d = -g` and the decrease of
    /// `sum rho` its model predicts; `None` when the damped system is not positive definite.
    fn damped_step(&self, lin: &Self::Linearization, lambda: f64) -> Option<(Self::Step, f64)>;
    /// The state after a step; `None` when it is not a valid state.
    fn apply(&self, state: &Self::State, step: &Self::Step) -> Option<Self::State>;
    /// The scaled step norm compared with `step_tolerance`.
    fn step_norm(&self, state: &Self::State, step: &Self::Step) -> f64;
}

/// Where [`levenberg_marquardt`] stopped.
pub(super) struct LmOutcome<S, L> {
    /// The last accepted state.
    pub state: S,
    /// Its linearisation.
    pub lin: L,
    /// Steps tried, accepted or not.
    pub iterations: usize,
    /// Why it stopped.
    pub status: RefineStatus,
}

/// Levenberg-Marquardt from `state` (linearised as `lin`) with the stopping criteria of the
/// module docs and Nielsen's damping rule, as `params` sets them.
pub(super) fn levenberg_marquardt<P: LmProblem>(
    problem: &P,
    mut state: P::State,
    mut lin: P::Linearization,
    params: &RefineParams,
) -> LmOutcome<P::State, P::Linearization> {
    let mut lambda = params.initial_damping;
    let mut nu = 2.0;
    let mut iterations = 0;
    let status = loop {
        let cost_sum = P::cost_sum(&lin);
        if cost_sum == 0.0 {
            break RefineStatus::ZeroCost;
        }
        if problem.scaled_gradient(&lin) <= params.gradient_tolerance {
            break RefineStatus::GradientTolerance;
        }
        if iterations >= params.max_iterations {
            break RefineStatus::MaxIterations;
        }
        iterations += 1;
        let Some((trial, step_norm, predicted)) =
            problem
                .damped_step(&lin, lambda)
                .and_then(|(step, predicted)| {
                    let trial = problem.apply(&state, &step)?;
                    Some((trial, problem.step_norm(&state, &step), predicted))
                })
        else {
            lambda *= nu;
            nu *= 2.0;
            if lambda > MAX_DAMPING {
                break RefineStatus::NoDecrease;
            }
            continue;
        };
        // The trial's normal equations carry its cost; on acceptance they are the next
        // iteration's, so an accepted step costs one pass over the points.
        let accepted = problem
            .linearize(&trial)
            .filter(|t| P::cost_sum(t) < cost_sum);
        if let Some(trial_lin) = accepted {
            let trial_cost_sum = P::cost_sum(&trial_lin);
            let relative_decrease = (cost_sum - trial_cost_sum) / cost_sum;
            let gain = if predicted > 0.0 {
                (cost_sum - trial_cost_sum) / predicted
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
            if lambda > MAX_DAMPING {
                break RefineStatus::NoDecrease;
            }
        }
    };
    LmOutcome {
        state,
        lin,
        iterations,
        status,
    }
}

impl LmProblem for Problem<'_, '_> {
    type State = State;
    type Linearization = Linearization;
    type Step = Step;

    fn linearize(&self, state: &State) -> Option<Linearization> {
        Problem::linearize(self, state)
    }

    fn cost_sum(lin: &Linearization) -> f64 {
        lin.cost_sum
    }

    fn scaled_gradient(&self, lin: &Linearization) -> f64 {
        scaled_gradient(lin, self.refine_focal)
    }

    fn damped_step(&self, lin: &Linearization, lambda: f64) -> Option<(Step, f64)> {
        damped_step(lin, lambda, self.refine_focal)
    }

    fn apply(&self, state: &State, step: &Step) -> Option<State> {
        Some(apply(state, step))
    }

    fn step_norm(&self, state: &State, step: &Step) -> f64 {
        scaled_step_norm(state, step)
    }
}

/// The refinement on validated input. A robust loss is non-convex, and from a start far off
/// (the focal length of a prediction) its Levenberg-Marquardt path can end in another valley
/// than the one around the least-squares solution. So it runs twice: from the start, and by
/// graduated non-convexity (least squares, then the loss at [`CONTINUATION_SCALES`] times its
/// scale, each from the last, then the loss itself); the lower final cost wins (the direct run
/// on a tie).
fn run(
    objects: &[ObjectCorrespondences<'_>],
    intrinsics: &Intrinsics,
    params: &RefineParams,
) -> Result<MultiRefineResult, SolverError> {
    let direct = run_from(objects, intrinsics, params)?;
    let Some(scale_px) = params.loss.scale_px() else {
        return Ok(direct);
    };
    let mut stages = vec![Loss::Squared];
    stages.extend(
        CONTINUATION_SCALES
            .iter()
            .map(|m| params.loss.with_scale_px(m * scale_px)),
    );
    stages.push(params.loss);
    let mut poses: Vec<Pose> = objects.iter().map(|o| o.initial).collect();
    let mut f_px = intrinsics.f_px;
    let mut iterations = direct.iterations;
    let mut last = None;
    for loss in stages {
        let starts: Vec<ObjectCorrespondences<'_>> = objects
            .iter()
            .zip(&poses)
            .map(|(o, pose)| ObjectCorrespondences {
                initial: *pose,
                ..*o
            })
            .collect();
        let k = Intrinsics {
            f_px,
            ..*intrinsics
        };
        let Ok(stage) = run_from(&starts, &k, &RefineParams { loss, ..*params }) else {
            return Ok(MultiRefineResult {
                iterations,
                ..direct
            });
        };
        iterations += stage.iterations;
        poses.clone_from(&stage.poses);
        f_px = stage.f_px;
        last = Some(stage);
    }
    Ok(match last {
        Some(graduated) if graduated.final_cost < direct.final_cost => MultiRefineResult {
            initial_cost: direct.initial_cost,
            iterations,
            ..graduated
        },
        _ => MultiRefineResult {
            iterations,
            ..direct
        },
    })
}

/// The Levenberg-Marquardt loop on validated input.
fn run_from(
    objects: &[ObjectCorrespondences<'_>],
    intrinsics: &Intrinsics,
    params: &RefineParams,
) -> Result<MultiRefineResult, SolverError> {
    params.validate()?;
    let problem = Problem {
        objects,
        cx: intrinsics.cx,
        cy: intrinsics.cy,
        loss: params.loss,
        form: params.loss.form(),
        point_count: objects.iter().map(|o| o.points_3d.len()).sum(),
        refine_focal: params.refine_focal,
    };
    for (index, o) in objects.iter().enumerate() {
        if !o
            .initial
            .rotation
            .matrix()
            .iter()
            .chain(o.initial.translation.iter())
            .all(|v| v.is_finite())
        {
            return Err(SolverError::Object {
                index,
                source: Box::new(SolverError::InvalidParameter {
                    name: "initial pose",
                    reason: "is not finite",
                }),
            });
        }
        let behind = o
            .points_3d
            .iter()
            .filter(|x| !is_positive(o.initial.transform(x).z))
            .count();
        if behind > 0 {
            let error = SolverError::PointsBehindCamera {
                count: behind,
                total: o.points_3d.len(),
            };
            return Err(if objects.len() == 1 {
                error
            } else {
                SolverError::Object {
                    index,
                    source: Box::new(error),
                }
            });
        }
    }
    let state = State {
        rotations: objects.iter().map(|o| o.initial.rotation).collect(),
        translations: objects.iter().map(|o| o.initial.translation).collect(),
        f_px: intrinsics.f_px,
    };
    let n = problem.point_count as f64;
    let lin = problem
        .linearize(&state)
        .ok_or(SolverError::PointsBehindCamera {
            count: 0,
            total: problem.point_count,
        })?;
    let initial_cost = lin.cost_sum / n;
    let LmOutcome {
        state,
        lin,
        iterations,
        status,
    } = levenberg_marquardt(&problem, state, lin, params);
    let poses = state
        .rotations
        .iter()
        .zip(&state.translations)
        .map(|(r, t)| Pose::new(*r, *t))
        .collect();
    Ok(MultiRefineResult {
        poses,
        f_px: state.f_px,
        initial_cost,
        final_cost: lin.cost_sum / n,
        reproj_rmse_px: problem.rmse(&state),
        iterations,
        status,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    fn setup() -> (Intrinsics, Pose, Vec<Vector3<f64>>, Vec<Point2<f64>>) {
        let k = Intrinsics::centred(900.0, 640, 480);
        let pose = Pose::new(
            Rotation3::from_euler_angles(0.3, 0.8, -0.5),
            Vector3::new(0.2, -0.1, 2.5),
        );
        let pts: Vec<_> = (0..20)
            .map(|i| {
                let a = f64::from(i);
                Vector3::new(
                    (a * 0.9).sin() * 0.4,
                    (a * 1.7).cos() * 0.3,
                    (a * 0.4).sin() * 0.5,
                )
            })
            .collect();
        let obs = pts
            .iter()
            .map(|x| k.project(&pose.transform(x)).expect("in front"))
            .collect();
        (k, pose, pts, obs)
    }

    /// The analytic Jacobian of the residuals against central differences of the projection.
    #[test]
    fn jacobian_matches_finite_differences() {
        let (k, pose, pts, obs) = setup();
        let objects = [ObjectCorrespondences {
            points_3d: &pts[..1],
            points_2d: &obs[..1],
            initial: pose,
        }];
        let problem = Problem {
            objects: &objects,
            cx: k.cx,
            cy: k.cy,
            loss: Loss::Squared,
            form: RobustForm::ResidualNorm,
            point_count: 1,
            refine_focal: true,
        };
        // With one point and zero residual offset, H = J^T J; recover J's columns via
        // residual differences instead: r(state + e_k h).
        let state = State {
            rotations: vec![pose.rotation],
            translations: vec![pose.translation],
            f_px: k.f_px * 1.1,
        };
        let residual = |s: &State| {
            let pc = s.rotations[0] * pts[0] + s.translations[0];
            Vector2::new(
                s.f_px * pc.x / pc.z + k.cx - obs[0].x,
                s.f_px * pc.y / pc.z + k.cy - obs[0].y,
            )
        };
        let lin = problem.linearize(&state).expect("in front");
        let r0 = residual(&state);
        let h = 1e-6;
        let mut numeric = SMatrix::<f64, 2, 7>::zeros();
        for p in 0..7 {
            let mut d = Vector6::zeros();
            let mut df = 0.0;
            if p < 6 {
                d[p] = h;
            } else {
                df = h;
            }
            let plus = apply(
                &state,
                &Step {
                    objects: vec![d],
                    focal: df,
                },
            );
            let minus = apply(
                &state,
                &Step {
                    objects: vec![-d],
                    focal: -df,
                },
            );
            let col = (residual(&plus) - residual(&minus)) / (2.0 * h);
            numeric.set_column(p, &col);
        }
        let jtj = numeric.transpose() * numeric;
        let jtr = numeric.transpose() * r0;
        let rel = (jtj - lin.objects[0].hessian).norm() / jtj.norm();
        assert!(rel < 1e-7, "J^T J differs by {rel}");
        let rel_g = (jtr - lin.objects[0].gradient).norm() / jtr.norm();
        assert!(rel_g < 1e-7, "J^T r differs by {rel_g}");
    }

    #[test]
    fn recovers_pose_and_focal_from_a_perturbed_start() {
        let (k, pose, pts, obs) = setup();
        let start = Pose::new(
            pose.rotation * Rotation3::new(Vector3::new(0.05, -0.03, 0.02)),
            pose.translation + Vector3::new(0.05, 0.02, 0.3),
        );
        let k_start = Intrinsics {
            f_px: k.f_px * 1.2,
            ..k
        };
        let result =
            refine(&pts, &obs, &k_start, &start, &RefineParams::default()).expect("refines");
        assert!(result.status.is_converged(), "{:?}", result.status);
        assert!((result.f_px - k.f_px).abs() < 1e-9 * k.f_px);
        assert!(crate::metrics::rotation_error_rad(&result.rotation, &pose.rotation) < 1e-9);
        assert!((result.translation - pose.translation).norm() < 1e-9 * pose.translation.norm());
        assert!(result.final_cost < result.initial_cost);
    }

    #[test]
    fn fixed_focal_keeps_the_focal_length() {
        let (k, pose, pts, obs) = setup();
        let params = RefineParams {
            refine_focal: false,
            ..RefineParams::default()
        };
        let start = Pose::new(
            pose.rotation * Rotation3::new(Vector3::new(0.02, 0.0, 0.01)),
            pose.translation,
        );
        let result = refine(&pts, &obs, &k, &start, &params).expect("refines");
        assert_eq!(result.f_px, k.f_px);
        assert!(crate::metrics::rotation_error_rad(&result.rotation, &pose.rotation) < 1e-9);
    }

    #[test]
    fn points_behind_the_camera_are_an_error() {
        let (k, pose, pts, obs) = setup();
        let behind = Pose::new(pose.rotation, -pose.translation);
        assert!(matches!(
            refine(&pts, &obs, &k, &behind, &RefineParams::default()),
            Err(SolverError::PointsBehindCamera { .. })
        ));
    }
}
