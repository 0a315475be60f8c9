//! EPnP for a known focal length (Lepetit, Moreno-Noguer and Fua, IJCV 2009), in f64.
//!
//! The points are written as barycentric combinations of four control points (the centroid and
//! the centroid plus each principal axis scaled by its standard deviation), which turns the
//! projection equations into a 2n x 12 linear system `M c = 0` in the camera-frame control
//! points. `c` lies in the span of the four right singular vectors of `M` with the smallest
//! singular values; its coefficients (betas) follow from the six control-point distances, linearised
//! for 1, 2 and 3 null vectors and then refined by Gauss-Newton over all four. Each hypothesis gives
//! camera-frame points whose sign is chosen by the majority of their depths, and the pose follows
//! by absolute orientation; the hypothesis with the lowest reprojection error wins.
//!
//! Planar and near-planar point sets (a box face, a table top) make the fourth control point
//! unobservable, so below a relative thickness of [`NEAR_PLANAR_THICKNESS`] the homography branch
//! (`planar.rs`) adds its hypothesis, and below [`PLANAR_THICKNESS`] it is the only one.

use nalgebra::{
    Matrix3, Matrix4, Point2, SMatrix, SVector, SymmetricEigen, Vector2, Vector3, Vector4,
};

use super::{
    MIN_CORRESPONDENCES, PrincipalAxes, SolverError, check_image_points, is_positive,
    nearest_rotation, planar, reprojection_rmse_px, validate,
};
use crate::camera::{Intrinsics, Pose};

/// Below this relative thickness (`sqrt(variance_3 / variance_1)` of the 3D points) the point set
/// counts as planar and only the homography branch runs.
pub const PLANAR_THICKNESS: f64 = 1e-4;

/// Below this relative thickness the homography branch runs beside the general one, and the
/// hypothesis with the lower reprojection error wins.
pub const NEAR_PLANAR_THICKNESS: f64 = 0.1;

/// Gauss-Newton iterations on the betas (EPnP paper, Sec. 3.4); each is a 4x4 solve.
const BETA_GAUSS_NEWTON_ITERATIONS: usize = 5;

/// Gauss-Newton iterations on the betas for fewer than [`WEAK_PERSPECTIVE_START_BELOW`] points,
/// whose starts are further from the solution.
const BETA_GAUSS_NEWTON_ITERATIONS_FEW_POINTS: usize = 25;

/// Iterations of the fixed-focal polish of each hypothesis for fewer than
/// [`WEAK_PERSPECTIVE_START_BELOW`] points.
const FEW_POINTS_POLISH_ITERATIONS: usize = 30;

/// With fewer points than this the null space of `M` has two or more near-zero directions and
/// the linearised beta starts are arbitrary, so a weak-perspective start joins them.
const WEAK_PERSPECTIVE_START_BELOW: usize = 6;

/// Gauss-Newton on the betas also stops once a step lowers the distance error by less than this
/// fraction (noisy data: the stationary point is reached).
const BETA_DECREASE_TOLERANCE: f64 = 1e-10;

/// Halvings of a Gauss-Newton step on the betas before it counts as failed.
const BETA_BACKTRACKING_STEPS: usize = 12;

/// Gauss-Newton on the betas stops once the step is this small relative to the betas.
const BETA_STEP_TOLERANCE: f64 = 1e-15;

/// The six pairs of control points whose distances fix the betas.
const CONTROL_PAIRS: [[usize; 2]; 6] = [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]];

/// Which EPnP branch produced a pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum EpnpBranch {
    /// Four control points, the general case.
    General,
    /// The homography of a planar (or near-planar) point set.
    Planar,
}

/// An EPnP pose and how well it explains the correspondences.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpnpSolution {
    /// The pose, `camera_from_object`.
    pub pose: Pose,
    /// Root-mean-square reprojection error in pixels.
    pub reproj_rmse_px: f64,
    /// The branch that produced it.
    pub branch: EpnpBranch,
}

/// EPnP: the pose of `points_3d` (object frame, metres) seen at `points_2d` (pixels) through
/// `intrinsics` (focal length and principal point held fixed). Needs at least 4 points that are
/// not collinear; planar sets go through the homography branch.
pub fn epnp(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
) -> Result<EpnpSolution, SolverError> {
    validate(points_3d, points_2d, intrinsics, MIN_CORRESPONDENCES)?;
    let axes = PrincipalAxes::of(points_3d)?;
    check_image_points(points_2d)?;
    epnp_unchecked(points_3d, points_2d, intrinsics, &axes, Thoroughness::Full)
}

/// How hard EPnP works on 4 and 5 points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Thoroughness<'a> {
    /// P3P on every triple beside general EPnP, and a fixed-focal polish of the winner.
    Full,
    /// A RANSAC hypothesis: the given P3P poses (those of every triple of the sample, which the
    /// caller computes once per triple), general EPnP only when there are none, no polish
    /// (local optimisation refits it on its inliers).
    Sample(&'a [Pose]),
}

/// EPnP on validated input with its principal axes already computed. On 4 and 5 points P3P on
/// every triple joins the hypotheses.
pub(crate) fn epnp_unchecked(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    axes: &PrincipalAxes,
    thoroughness: Thoroughness<'_>,
) -> Result<EpnpSolution, SolverError> {
    let normalized: Vec<Vector2<f64>> = points_2d
        .iter()
        .map(|p| {
            Vector2::new(
                (p.x - intrinsics.cx) / intrinsics.f_px,
                (p.y - intrinsics.cy) / intrinsics.f_px,
            )
        })
        .collect();
    let thickness = axes.relative_thickness();
    let mut best: Option<EpnpSolution> = None;
    let mut consider = |pose: Pose, branch: EpnpBranch| {
        let reproj_rmse_px = reprojection_rmse_px(points_3d, points_2d, intrinsics, &pose);
        if reproj_rmse_px.is_finite()
            && best.is_none_or(|b: EpnpSolution| reproj_rmse_px < b.reproj_rmse_px)
        {
            best = Some(EpnpSolution {
                pose,
                reproj_rmse_px,
                branch,
            });
        }
    };
    let few_points = points_3d.len() < WEAK_PERSPECTIVE_START_BELOW;
    if thickness >= PLANAR_THICKNESS {
        match thoroughness {
            Thoroughness::Full if few_points => {
                for pose in p3p_hypotheses(points_3d, &normalized) {
                    consider(pose, EpnpBranch::General);
                }
            }
            Thoroughness::Sample(poses) => {
                for pose in poses {
                    consider(*pose, EpnpBranch::General);
                }
            }
            Thoroughness::Full => {}
        }
        // P3P on every triple of a small sample is its minimal solver; general EPnP, poorly
        // conditioned on so few points, runs only where those gave nothing.
        let minimal_done = matches!(thoroughness, Thoroughness::Sample(poses) if !poses.is_empty());
        if !minimal_done {
            for pose in general_hypotheses(points_3d, &normalized, axes) {
                consider(pose, EpnpBranch::General);
            }
        }
    }
    if thickness < NEAR_PLANAR_THICKNESS
        && let Some(pose) = planar::homography_pose(points_3d, &normalized, axes)
    {
        consider(pose, EpnpBranch::Planar);
    }
    let mut best = best.ok_or(SolverError::Degenerate {
        reason: "no EPnP hypothesis puts the points in front of the camera",
    })?;
    // Few points leave the linear solution poorly constrained: polish it on the reprojection
    // error with the focal length fixed.
    if few_points
        && thoroughness == Thoroughness::Full
        && let Some(pose) = polish(points_3d, points_2d, intrinsics, &best.pose)
    {
        let reproj_rmse_px = reprojection_rmse_px(points_3d, points_2d, intrinsics, &pose);
        if reproj_rmse_px < best.reproj_rmse_px {
            best.pose = pose;
            best.reproj_rmse_px = reproj_rmse_px;
        }
    }
    Ok(best)
}

/// A fixed-focal least-squares polish of a pose; `None` when it does not apply (points behind
/// the camera).
fn polish(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    pose: &Pose,
) -> Option<Pose> {
    let params = super::RefineParams {
        refine_focal: false,
        max_iterations: FEW_POINTS_POLISH_ITERATIONS,
        ..super::RefineParams::default()
    };
    super::refine(points_3d, points_2d, intrinsics, pose, &params)
        .ok()
        .map(|r| r.pose())
}

/// P3P on every triple of the points (4 or 5 of them): up to 4 poses per triple.
fn p3p_hypotheses(points_3d: &[Vector3<f64>], normalized: &[Vector2<f64>]) -> Vec<Pose> {
    let bearings: Vec<Vector3<f64>> = normalized
        .iter()
        .map(|m| Vector3::new(m.x, m.y, 1.0).normalize())
        .collect();
    let n = points_3d.len();
    let mut poses = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                poses.extend(super::p3p::p3p(
                    &[points_3d[i], points_3d[j], points_3d[k]],
                    &[bearings[i], bearings[j], bearings[k]],
                ));
            }
        }
    }
    poses
}

/// The pose hypotheses of the general (four control point) branch, one per beta
/// initialisation, each refined by Gauss-Newton.
fn general_hypotheses(
    points_3d: &[Vector3<f64>],
    normalized: &[Vector2<f64>],
    axes: &PrincipalAxes,
) -> Vec<Pose> {
    let sigma = axes.variances.map(f64::sqrt);
    let c0 = axes.centroid;
    let control_object: [Vector3<f64>; 4] = [
        c0,
        c0 + axes.axes[0] * sigma[0],
        c0 + axes.axes[1] * sigma[1],
        c0 + axes.axes[2] * sigma[2],
    ];
    let alphas: Vec<Vector4<f64>> = points_3d
        .iter()
        .map(|x| {
            let d = x - c0;
            let a = [
                axes.axes[0].dot(&d) / sigma[0],
                axes.axes[1].dot(&d) / sigma[1],
                axes.axes[2].dot(&d) / sigma[2],
            ];
            Vector4::new(1.0 - a[0] - a[1] - a[2], a[0], a[1], a[2])
        })
        .collect();

    let mtm = m_transpose_m(&alphas, normalized);
    let eigen = SymmetricEigen::new(mtm);
    let mut order: [usize; 12] = std::array::from_fn(|k| k);
    order.sort_by(|&a, &b| eigen.eigenvalues[a].total_cmp(&eigen.eigenvalues[b]));
    let null: [SVector<f64, 12>; 4] =
        std::array::from_fn(|k| eigen.eigenvectors.column(order[k]).into());

    let (l, rho) = distance_system(&null, &control_object);
    let mut initial = vec![beta_n1(&null, &control_object)];
    initial.extend(beta_weak_perspective(
        &null,
        &alphas,
        normalized,
        &control_object,
    ));
    initial.extend(beta_n2(&l, &rho));
    initial.extend(beta_n3(&l, &rho));
    let iterations = if points_3d.len() < WEAK_PERSPECTIVE_START_BELOW {
        BETA_GAUSS_NEWTON_ITERATIONS_FEW_POINTS
    } else {
        BETA_GAUSS_NEWTON_ITERATIONS
    };
    initial
        .into_iter()
        .map(|beta| {
            let beta = gauss_newton_betas(&l, &rho, beta, iterations);
            pose_from_betas(&null, &beta, &alphas, &control_object)
        })
        .collect()
}

/// `M^T M` (12 x 12) accumulated per point from the sums of `alpha_j alpha_k` times
/// `1, x, y, x^2 + y^2` without forming `M`: each point contributes the 3x3 blocks
/// `alpha_j alpha_k [[1, 0, -x], [0, 1, -y], [-x, -y, x^2 + y^2]]`.
fn m_transpose_m(alphas: &[Vector4<f64>], normalized: &[Vector2<f64>]) -> SMatrix<f64, 12, 12> {
    // sums[j][k] = (sum a_j a_k, sum a_j a_k x, sum a_j a_k y, sum a_j a_k (x^2 + y^2)), j <= k.
    let mut sums = [[[0.0f64; 4]; 4]; 4];
    for (a, p) in alphas.iter().zip(normalized) {
        let r2 = p.x * p.x + p.y * p.y;
        for j in 0..4 {
            for k in j..4 {
                let w = a[j] * a[k];
                let s = &mut sums[j][k];
                s[0] += w;
                s[1] += w * p.x;
                s[2] += w * p.y;
                s[3] += w * r2;
            }
        }
    }
    let mut mtm = SMatrix::<f64, 12, 12>::zeros();
    for (j, row) in sums.iter().enumerate() {
        for (k, &[s, sx, sy, sr]) in row.iter().enumerate().skip(j) {
            let block = Matrix3::new(s, 0.0, -sx, 0.0, s, -sy, -sx, -sy, sr);
            mtm.fixed_view_mut::<3, 3>(3 * j, 3 * k).copy_from(&block);
            if j != k {
                mtm.fixed_view_mut::<3, 3>(3 * k, 3 * j)
                    .copy_from(&block.transpose());
            }
        }
    }
    mtm
}

/// The 3-vector of control point `j` inside a 12-vector.
fn sub3(v: &SVector<f64, 12>, j: usize) -> Vector3<f64> {
    Vector3::new(v[3 * j], v[3 * j + 1], v[3 * j + 2])
}

/// The linear system `L b = rho` of the six squared control-point distances in the ten products
/// `b = (b11, b12, b22, b13, b23, b33, b14, b24, b34, b44)` of the betas.
fn distance_system(
    null: &[SVector<f64, 12>; 4],
    control_object: &[Vector3<f64>; 4],
) -> (SMatrix<f64, 6, 10>, SVector<f64, 6>) {
    let mut l = SMatrix::<f64, 6, 10>::zeros();
    let mut rho = SVector::<f64, 6>::zeros();
    for (row, &[a, b]) in CONTROL_PAIRS.iter().enumerate() {
        let s: [Vector3<f64>; 4] = std::array::from_fn(|k| sub3(&null[k], a) - sub3(&null[k], b));
        let entries = [
            s[0].dot(&s[0]),
            2.0 * s[0].dot(&s[1]),
            s[1].dot(&s[1]),
            2.0 * s[0].dot(&s[2]),
            2.0 * s[1].dot(&s[2]),
            s[2].dot(&s[2]),
            2.0 * s[0].dot(&s[3]),
            2.0 * s[1].dot(&s[3]),
            2.0 * s[2].dot(&s[3]),
            s[3].dot(&s[3]),
        ];
        for (col, e) in entries.into_iter().enumerate() {
            l[(row, col)] = e;
        }
        rho[row] = (control_object[a] - control_object[b]).norm_squared();
    }
    (l, rho)
}

/// One null vector: the scale that matches the control-point distances in the least-squares
/// sense of the paper's Eq. (13).
fn beta_n1(null: &[SVector<f64, 12>; 4], control_object: &[Vector3<f64>; 4]) -> Vector4<f64> {
    let (mut num, mut den) = (0.0, 0.0);
    for &[a, b] in &CONTROL_PAIRS {
        let d_camera = (sub3(&null[0], a) - sub3(&null[0], b)).norm();
        let d_object = (control_object[a] - control_object[b]).norm();
        num += d_camera * d_object;
        den += d_camera * d_camera;
    }
    let beta = if den > 0.0 { num / den } else { 0.0 };
    Vector4::new(beta, 0.0, 0.0, 0.0)
}

/// All four null vectors, started from a weak-perspective guess: every point at the same depth
/// on its ray, the control points fitted to that in least squares and projected onto the null
/// space, the scale matched to the control-point distances. With 4 or 5 points the null space has
/// no dominant direction and the linearised starts above are arbitrary; this one is not.
fn beta_weak_perspective(
    null: &[SVector<f64, 12>; 4],
    alphas: &[Vector4<f64>],
    normalized: &[Vector2<f64>],
    control_object: &[Vector3<f64>; 4],
) -> Option<Vector4<f64>> {
    let mut ata = Matrix4::zeros();
    let mut atp = SMatrix::<f64, 4, 3>::zeros();
    for (a, m) in alphas.iter().zip(normalized) {
        ata += a * a.transpose();
        atp += a * nalgebra::RowVector3::new(m.x, m.y, 1.0);
    }
    let control = ata.cholesky()?.solve(&atp);
    let stacked = SVector::<f64, 12>::from_fn(|i, _| control[(i / 3, i % 3)]);
    let beta = Vector4::from_fn(|k, _| null[k].dot(&stacked));
    let combined: SVector<f64, 12> =
        null[0] * beta[0] + null[1] * beta[1] + null[2] * beta[2] + null[3] * beta[3];
    let (mut num, mut den) = (0.0, 0.0);
    for &[a, b] in &CONTROL_PAIRS {
        let d_camera = (sub3(&combined, a) - sub3(&combined, b)).norm();
        num += d_camera * (control_object[a] - control_object[b]).norm();
        den += d_camera * d_camera;
    }
    (den > 0.0).then(|| beta * (num / den))
}

/// Two null vectors: least squares in `(b11, b12, b22)`.
fn beta_n2(l: &SMatrix<f64, 6, 10>, rho: &SVector<f64, 6>) -> Option<Vector4<f64>> {
    let l3: SMatrix<f64, 6, 3> = l.fixed_columns::<3>(0).into();
    let b = (l3.transpose() * l3)
        .cholesky()?
        .solve(&(l3.transpose() * rho));
    let beta1 = b[0].abs().sqrt();
    let beta2 = b[2].abs().sqrt() * b[1].signum() * b[0].signum();
    Some(Vector4::new(beta1, beta2, 0.0, 0.0))
}

/// Three null vectors: the 6 x 6 system in `(b11, b12, b22, b13, b23, b33)`.
fn beta_n3(l: &SMatrix<f64, 6, 10>, rho: &SVector<f64, 6>) -> Option<Vector4<f64>> {
    let l6: SMatrix<f64, 6, 6> = l.fixed_columns::<6>(0).into();
    let b = l6.lu().solve(rho)?;
    let beta1 = b[0].abs().sqrt();
    if !is_positive(beta1) {
        return None;
    }
    let sign = b[0].signum();
    let beta2 = b[2].abs().sqrt() * b[1].signum() * sign;
    let beta3 = b[3] * sign / beta1;
    Some(Vector4::new(beta1, beta2, beta3, 0.0))
}

/// The ten products `(b11, b12, b22, b13, b23, b33, b14, b24, b34, b44)`.
fn beta_products(beta: &Vector4<f64>) -> SVector<f64, 10> {
    let [b1, b2, b3, b4] = [beta[0], beta[1], beta[2], beta[3]];
    SVector::<f64, 10>::from([
        b1 * b1,
        b1 * b2,
        b2 * b2,
        b1 * b3,
        b2 * b3,
        b3 * b3,
        b1 * b4,
        b2 * b4,
        b3 * b4,
        b4 * b4,
    ])
}

/// Gauss-Newton on `|L b(beta) - rho|^2` over the four betas; keeps the start if no step helps.
fn gauss_newton_betas(
    l: &SMatrix<f64, 6, 10>,
    rho: &SVector<f64, 6>,
    start: Vector4<f64>,
    iterations: usize,
) -> Vector4<f64> {
    let error = |beta: &Vector4<f64>| (l * beta_products(beta) - rho).norm_squared();
    let mut beta = start;
    let mut current = error(&beta);
    for _ in 0..iterations {
        let residual = l * beta_products(&beta) - rho;
        let [b1, b2, b3, b4] = [beta[0], beta[1], beta[2], beta[3]];
        let mut jacobian = SMatrix::<f64, 6, 4>::zeros();
        for r in 0..6 {
            let c = |k: usize| l[(r, k)];
            jacobian[(r, 0)] = 2.0 * c(0) * b1 + c(1) * b2 + c(3) * b3 + c(6) * b4;
            jacobian[(r, 1)] = c(1) * b1 + 2.0 * c(2) * b2 + c(4) * b3 + c(7) * b4;
            jacobian[(r, 2)] = c(3) * b1 + c(4) * b2 + 2.0 * c(5) * b3 + c(8) * b4;
            jacobian[(r, 3)] = c(6) * b1 + c(7) * b2 + c(8) * b3 + 2.0 * c(9) * b4;
        }
        let jtj: Matrix4<f64> = jacobian.transpose() * jacobian;
        let Some(step) = jtj.lu().solve(&(-(jacobian.transpose() * residual))) else {
            break;
        };
        // Backtrack along the Gauss-Newton direction until the error decreases.
        let mut scale = 1.0;
        let mut accepted = None;
        for _ in 0..BETA_BACKTRACKING_STEPS {
            let candidate = beta + step * scale;
            let candidate_error = error(&candidate);
            if candidate_error < current {
                accepted = Some((candidate, candidate_error));
                break;
            }
            scale *= 0.5;
        }
        let Some((candidate, candidate_error)) = accepted else {
            break;
        };
        let step_norm = (candidate - beta).norm();
        let decrease = current - candidate_error;
        beta = candidate;
        let previous = current;
        current = candidate_error;
        if step_norm <= BETA_STEP_TOLERANCE * beta.norm()
            || decrease <= BETA_DECREASE_TOLERANCE * previous
        {
            break;
        }
    }
    beta
}

/// The pose from a set of betas: camera-frame control points, the sign that puts most points in
/// front of the camera, then absolute orientation on the control points (which equals absolute
/// orientation on all points, because the barycentric coordinates along the principal axes are
/// uncorrelated with unit variance).
fn pose_from_betas(
    null: &[SVector<f64, 12>; 4],
    beta: &Vector4<f64>,
    alphas: &[Vector4<f64>],
    control_object: &[Vector3<f64>; 4],
) -> Pose {
    let combined: SVector<f64, 12> =
        null[0] * beta[0] + null[1] * beta[1] + null[2] * beta[2] + null[3] * beta[3];
    let mut control_camera: [Vector3<f64>; 4] = std::array::from_fn(|j| sub3(&combined, j));
    let depths = Vector4::new(
        control_camera[0].z,
        control_camera[1].z,
        control_camera[2].z,
        control_camera[3].z,
    );
    let behind = alphas.iter().filter(|a| a.dot(&depths) < 0.0).count();
    if 2 * behind > alphas.len() {
        for c in &mut control_camera {
            *c = -*c;
        }
    }
    let mut cross = Matrix3::zeros();
    for j in 1..4 {
        cross += (control_camera[j] - control_camera[0])
            * (control_object[j] - control_object[0]).transpose();
    }
    let rotation = nearest_rotation(&cross);
    let translation = control_camera[0] - rotation * control_object[0];
    Pose::new(
        nalgebra::Rotation3::from_matrix_unchecked(rotation),
        translation,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    fn project_all(k: &Intrinsics, pose: &Pose, pts: &[Vector3<f64>]) -> Vec<Point2<f64>> {
        pts.iter()
            .map(|x| k.project(&pose.transform(x)).expect("in front"))
            .collect()
    }

    #[test]
    fn recovers_a_pose_from_box_corners_exactly() {
        let k = Intrinsics::centred(800.0, 640, 480);
        let pose = Pose::new(
            Rotation3::from_euler_angles(0.4, -0.9, 0.2),
            Vector3::new(0.1, -0.05, 3.0),
        );
        let corners = crate::geometry::box_corners(&Vector3::new(0.6, 0.9, 0.5));
        let image = project_all(&k, &pose, &corners);
        let sol = epnp(&corners, &image, &k).expect("solvable");
        assert_eq!(sol.branch, EpnpBranch::General);
        assert!(crate::metrics::rotation_error_rad(&sol.pose.rotation, &pose.rotation) < 1e-9);
        assert!((sol.pose.translation - pose.translation).norm() < 1e-9 * 3.0);
        assert!(sol.reproj_rmse_px < 1e-7);
    }

    #[test]
    fn four_points_suffice() {
        let k = Intrinsics::centred(600.0, 640, 480);
        let pose = Pose::new(
            Rotation3::from_euler_angles(-0.2, 0.5, 1.0),
            Vector3::new(-0.2, 0.1, 2.5),
        );
        let pts = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.5, 0.0, 0.1),
            Vector3::new(0.0, 0.4, -0.2),
            Vector3::new(0.1, 0.2, 0.5),
        ];
        let image = project_all(&k, &pose, &pts);
        let sol = epnp(&pts, &image, &k).expect("solvable");
        assert!(crate::metrics::rotation_error_rad(&sol.pose.rotation, &pose.rotation) < 1e-8);
        assert!((sol.pose.translation - pose.translation).norm() < 1e-8);
    }

    #[test]
    fn planar_points_use_the_homography_branch() {
        let k = Intrinsics::centred(700.0, 640, 480);
        let pose = Pose::new(
            Rotation3::from_euler_angles(1.0, 0.3, -0.4),
            Vector3::new(0.0, 0.2, 2.0),
        );
        // A table top: every point at y = 0.37.
        let pts: Vec<_> = (0..30)
            .map(|i| {
                let a = f64::from(i) * 0.7;
                Vector3::new(0.6 * a.cos(), 0.37, 0.4 * (1.3 * a).sin())
            })
            .collect();
        let image = project_all(&k, &pose, &pts);
        let sol = epnp(&pts, &image, &k).expect("solvable");
        assert_eq!(sol.branch, EpnpBranch::Planar);
        assert!(crate::metrics::rotation_error_rad(&sol.pose.rotation, &pose.rotation) < 1e-8);
        assert!((sol.pose.translation - pose.translation).norm() < 1e-8);
    }

    #[test]
    fn collinear_and_too_few_points_are_errors() {
        let k = Intrinsics::centred(700.0, 640, 480);
        let line: Vec<_> = (0..5)
            .map(|i| Vector3::new(f64::from(i), 0.0, 0.0))
            .collect();
        let image: Vec<_> = (0..5)
            .map(|i| Point2::new(f64::from(i) * 10.0, f64::from(i * i)))
            .collect();
        assert!(matches!(
            epnp(&line, &image, &k),
            Err(SolverError::Degenerate { .. })
        ));
        assert!(matches!(
            epnp(&line[..3], &image[..3], &k),
            Err(SolverError::TooFewCorrespondences {
                required: 4,
                actual: 3
            })
        ));
    }
}
