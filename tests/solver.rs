//! Stage 2 solvers on synthetic correspondences: noise-free round trips, noise, outliers,
//! multi-object refinement and bad input.

use nalgebra::{Point2, Quaternion, Rotation3, UnitQuaternion, Vector3};
use rand::RngExt as _;
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;

use synth::camera::{Intrinsics, Pose};
use synth::geometry::box_corners;
use synth::metrics::rotation_error_rad;
use synth::solver::{
    self, Loss, ObjectCorrespondences, RansacParams, RansacThreshold, RefineParams, SolverError,
    Stage2Params,
};

/// The number of location-field correspondences of the paper's 28 x 28 grid that an object
/// typically fills.
pub const DENSE_POINTS: usize = 784;

/// Which correspondences a synthetic object provides.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// The 8 corners of a box.
    BoxCorners,
    /// Points spread over the surface of a box.
    Dense,
    /// The corners of a thin slab (relative thickness 1e-3): near-planar.
    ThinSlab,
    /// Points on a flat table top (exactly planar).
    TableTop,
}

/// How large the object appears.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Range {
    /// The object spans about 60% of the image width.
    Near,
    /// About 8%.
    Far,
}

/// A synthetic view of one object.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The true intrinsics.
    pub intrinsics: Intrinsics,
    /// The true pose.
    pub pose: Pose,
    /// Object points.
    pub points_3d: Vec<Vector3<f64>>,
    /// Their exact projections.
    pub points_2d: Vec<Point2<f64>>,
}

/// A standard normal sample (Box-Muller).
pub fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A uniformly distributed rotation.
pub fn random_rotation(rng: &mut ChaCha8Rng) -> Rotation3<f64> {
    let q = Quaternion::new(gaussian(rng), gaussian(rng), gaussian(rng), gaussian(rng));
    UnitQuaternion::from_quaternion(q).to_rotation_matrix()
}

/// A random view: focal length 0.5x to 4x the image width, the object anywhere in the central
/// part of the image, every point in front of the camera.
pub fn random_scene(rng: &mut ChaCha8Rng, shape: Shape, range: Range) -> Scene {
    let (width, height) = (640u32, 480u32);
    let f_px = rng.random_range(0.5..4.0) * f64::from(width);
    let intrinsics = Intrinsics::centred(f_px, width, height);
    let dims = Vector3::new(
        rng.random_range(0.4..2.0),
        rng.random_range(0.4..2.0),
        rng.random_range(0.4..2.0),
    );
    let points_3d: Vec<Vector3<f64>> = match shape {
        Shape::BoxCorners => box_corners(&dims).to_vec(),
        Shape::ThinSlab => box_corners(&Vector3::new(dims.x, 1e-3 * dims.x, dims.z)).to_vec(),
        Shape::Dense => (0..DENSE_POINTS)
            .map(|_| {
                // A random point on a random face of the box.
                let axis = rng.random_range(0..3usize);
                let mut p = Vector3::new(
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.5..0.5),
                );
                p[axis] = if rng.random_bool(0.5) { 0.5 } else { -0.5 };
                p.component_mul(&dims)
            })
            .collect(),
        Shape::TableTop => (0..200)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-0.5..0.5) * dims.x,
                    dims.y / 2.0,
                    rng.random_range(-0.5..0.5) * dims.z,
                )
            })
            .collect(),
    };
    let rotation = match shape {
        // A plane seen face-on fixes only f / z, and edge-on it images to a line: tilt the
        // normal (+y) of the table top or slab by 20 to 70 degrees from the viewing direction.
        Shape::TableTop | Shape::ThinSlab => {
            let tilt = rng.random_range(20.0f64..70.0).to_radians();
            let spin = rng.random_range(0.0..std::f64::consts::TAU);
            let toward_camera = Rotation3::rotation_between(&Vector3::y(), &-Vector3::z())
                .unwrap_or_else(Rotation3::identity);
            Rotation3::from_axis_angle(&Vector3::z_axis(), spin)
                * Rotation3::from_axis_angle(&Vector3::x_axis(), tilt)
                * toward_camera
                * Rotation3::from_axis_angle(
                    &Vector3::y_axis(),
                    rng.random_range(0.0..std::f64::consts::TAU),
                )
        }
        _ => random_rotation(rng),
    };
    let coverage = match range {
        Range::Near => 0.6,
        Range::Far => 0.08,
    };
    let size = dims.norm();
    let depth = (f_px * size / (coverage * f64::from(width))).max(1.5 * size);
    let u = rng.random_range(0.3..0.7) * f64::from(width);
    let v = rng.random_range(0.3..0.7) * f64::from(height);
    let ray = intrinsics.ray(u, v);
    let translation = ray * (depth / ray.z);
    let pose = Pose::new(rotation, translation);
    let points_2d = points_3d
        .iter()
        .map(|x| intrinsics.project(&pose.transform(x)).expect("in front"))
        .collect();
    Scene {
        intrinsics,
        pose,
        points_3d,
        points_2d,
    }
}

/// Relative errors of a solution: (rotation angle, |dt| / |t|, |df| / f).
pub fn relative_errors(scene: &Scene, pose: &Pose, f_px: f64) -> [f64; 3] {
    [
        rotation_error_rad(&scene.pose.rotation, &pose.rotation),
        (pose.translation - scene.pose.translation).norm() / scene.pose.translation.norm(),
        (f_px - scene.intrinsics.f_px).abs() / scene.intrinsics.f_px,
    ]
}

fn with_focal(k: &Intrinsics, f_px: f64) -> Intrinsics {
    Intrinsics { f_px, ..*k }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Noise-free round trip: EPnP from an initial focal length up to 25% off, then the joint
/// refinement, recovers R, t and f to 1e-9 relative, for every shape and range.
#[test]
fn noise_free_round_trip_recovers_pose_and_focal() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let tolerance = 1e-9;
    for shape in [
        Shape::BoxCorners,
        Shape::Dense,
        Shape::ThinSlab,
        Shape::TableTop,
    ] {
        for range in [Range::Near, Range::Far] {
            let mut worst = [0.0f64; 3];
            for _ in 0..25 {
                let scene = random_scene(&mut rng, shape, range);
                let factor = if rng.random_bool(0.5) {
                    rng.random_range(0.8..0.95)
                } else {
                    rng.random_range(1.05..1.25)
                };
                let start = with_focal(&scene.intrinsics, scene.intrinsics.f_px * factor);
                let solution = solver::solve(
                    &scene.points_3d,
                    &scene.points_2d,
                    &start,
                    &Stage2Params::default(),
                )
                .unwrap_or_else(|e| panic!("{shape:?} {range:?}: {e}"));
                let errors = relative_errors(&scene, &solution.pose(), solution.f_px);
                for (w, e) in worst.iter_mut().zip(errors) {
                    *w = w.max(e);
                }
            }
            eprintln!("{shape:?} {range:?}: worst R, t, f errors {worst:?}");
            assert!(
                worst.iter().all(|e| *e < tolerance),
                "{shape:?} {range:?}: worst R, t, f errors {worst:?}"
            );
        }
    }
}

/// EPnP alone with the true focal length is exact up to rounding (1e-9), on the general branch
/// (box corners, dense points) and on the planar one (table tops).
#[test]
fn epnp_with_the_true_focal_length_is_exact() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for (shape, tolerance) in [
        (Shape::BoxCorners, 1e-9),
        (Shape::Dense, 1e-9),
        (Shape::TableTop, 1e-9),
    ] {
        for range in [Range::Near, Range::Far] {
            let mut worst = [0.0f64; 2];
            for _ in 0..25 {
                let scene = random_scene(&mut rng, shape, range);
                let sol = solver::epnp(&scene.points_3d, &scene.points_2d, &scene.intrinsics)
                    .unwrap_or_else(|e| panic!("{shape:?} {range:?}: {e}"));
                let [r, t, _] = relative_errors(&scene, &sol.pose, scene.intrinsics.f_px);
                worst = [worst[0].max(r), worst[1].max(t)];
            }
            eprintln!("EPnP {shape:?} {range:?}: worst R, t errors {worst:?}");
            assert!(
                worst.iter().all(|e| *e < tolerance),
                "{shape:?} {range:?}: worst R, t errors {worst:?}"
            );
        }
    }
}

/// The smallest sets EPnP accepts, 4 and 5 points (P3P on every triple joins the EPnP
/// hypotheses there): noise-free with the true focal length, every pose to 1e-9.
#[test]
fn epnp_solves_minimal_point_sets() {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    for n in [4usize, 5] {
        let mut failures = 0;
        let trials = 200;
        for _ in 0..trials {
            let mut scene = random_scene(&mut rng, Shape::Dense, Range::Near);
            scene.points_3d.truncate(n);
            scene.points_2d.truncate(n);
            let ok = solver::epnp(&scene.points_3d, &scene.points_2d, &scene.intrinsics)
                .map(|sol| {
                    let [r, t, _] = relative_errors(&scene, &sol.pose, scene.intrinsics.f_px);
                    r < 1e-9 && t < 1e-9
                })
                .unwrap_or(false);
            failures += usize::from(!ok);
        }
        eprintln!("EPnP with {n} points: {failures} of {trials} not recovered to 1e-9");
        assert_eq!(failures, 0, "{n} points: {failures} of {trials} failed");
    }
}

/// Adds Gaussian noise of `sigma_px` to every image point.
fn add_noise(rng: &mut ChaCha8Rng, points: &mut [Point2<f64>], sigma_px: f64) {
    for p in points {
        p.x += sigma_px * gaussian(rng);
        p.y += sigma_px * gaussian(rng);
    }
}

/// With 1 px noise on 784 points and the initial focal length 20% off, the median focal error
/// after refinement is below 1%.
#[test]
fn one_pixel_noise_keeps_the_focal_error_below_one_percent() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut focal = Vec::new();
    let mut rotation = Vec::new();
    for trial in 0..40 {
        let mut scene = random_scene(&mut rng, Shape::Dense, Range::Near);
        add_noise(&mut rng, &mut scene.points_2d, 1.0);
        let factor = if trial % 2 == 0 { 1.2 } else { 0.8 };
        let start = with_focal(&scene.intrinsics, scene.intrinsics.f_px * factor);
        let sol = solver::solve(
            &scene.points_3d,
            &scene.points_2d,
            &start,
            &Stage2Params::default(),
        )
        .expect("solvable");
        let [r, _, f] = relative_errors(&scene, &sol.pose(), sol.f_px);
        focal.push(f);
        rotation.push(r);
    }
    let median_focal = median(focal);
    eprintln!(
        "1 px noise: median focal error {median_focal:.4}, median rotation error {:.4} deg",
        median(rotation).to_degrees()
    );
    assert!(median_focal < 0.01, "median focal error {median_focal}");
}

/// Replaces a fraction of the image points by points anywhere in the image.
fn add_outliers(rng: &mut ChaCha8Rng, scene: &mut Scene, fraction: f64) -> usize {
    let n = scene.points_2d.len();
    let count = ((n as f64) * fraction).round() as usize;
    let (w, h) = (
        f64::from(scene.intrinsics.width),
        f64::from(scene.intrinsics.height),
    );
    for p in scene.points_2d.iter_mut().take(count) {
        *p = Point2::new(rng.random_range(0.0..w), rng.random_range(0.0..h));
    }
    count
}

/// 20% gross outliers among 784 points with 1 px noise: squared loss loses the rotation (median
/// error above 1 degree), Cauchy and LO-RANSAC keep it below 1 degree.
#[test]
fn robust_losses_and_ransac_survive_twenty_percent_outliers() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let cauchy = Stage2Params {
        refine: RefineParams {
            loss: Loss::cauchy(2.0),
            ..RefineParams::default()
        },
        ..Stage2Params::default()
    };
    let ransac = Stage2Params {
        ransac: Some(RansacParams {
            threshold: RansacThreshold::Px(4.0),
            seed: 7,
            ..RansacParams::default()
        }),
        ..Stage2Params::default()
    };
    let huber = Stage2Params {
        refine: RefineParams {
            loss: Loss::huber(2.0),
            ..RefineParams::default()
        },
        ..Stage2Params::default()
    };
    let variants = [
        ("squared", Stage2Params::default()),
        ("cauchy", cauchy),
        ("huber", huber),
        ("ransac", ransac),
    ];
    let mut errors: Vec<Vec<f64>> = vec![Vec::new(); variants.len()];
    for _ in 0..20 {
        let mut scene = random_scene(&mut rng, Shape::Dense, Range::Near);
        add_noise(&mut rng, &mut scene.points_2d, 1.0);
        add_outliers(&mut rng, &mut scene, 0.2);
        let start = with_focal(&scene.intrinsics, scene.intrinsics.f_px * 1.1);
        for ((_, params), errs) in variants.iter().zip(&mut errors) {
            let e = match solver::solve(&scene.points_3d, &scene.points_2d, &start, params) {
                Ok(sol) => rotation_error_rad(&scene.pose.rotation, &sol.rotation),
                Err(_) => std::f64::consts::PI,
            };
            errs.push(e);
        }
    }
    let medians: Vec<f64> = errors.into_iter().map(|e| median(e).to_degrees()).collect();
    for ((name, _), m) in variants.iter().zip(&medians) {
        eprintln!("20% outliers, {name}: median rotation error {m:.3} deg");
    }
    assert!(medians[0] > 1.0, "squared loss should suffer: {medians:?}");
    assert!(medians[1] < 1.0, "Cauchy: {medians:?}");
    assert!(medians[3] < 1.0, "RANSAC: {medians:?}");
}

/// Two of the 8 box corners moved by 30 to 60 px: exhaustive RANSAC over the 56 five-corner
/// subsets finds the 6 good corners.
#[test]
fn exhaustive_ransac_rejects_bad_box_corners() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut squared = Vec::new();
    let mut ransac = Vec::new();
    for _ in 0..20 {
        let mut scene = random_scene(&mut rng, Shape::BoxCorners, Range::Near);
        add_noise(&mut rng, &mut scene.points_2d, 0.5);
        for p in scene.points_2d.iter_mut().take(2) {
            let angle = rng.random_range(0.0..std::f64::consts::TAU);
            let distance = rng.random_range(30.0..60.0);
            p.x += distance * angle.cos();
            p.y += distance * angle.sin();
        }
        let params = RansacParams {
            threshold: RansacThreshold::Px(5.0),
            ..RansacParams::default()
        };
        let r = solver::ransac(
            &scene.points_3d,
            &scene.points_2d,
            &scene.intrinsics,
            &params,
        )
        .expect("consensus");
        assert!(r.exhaustive);
        assert!(r.hypotheses >= 56);
        assert!(
            !r.inliers[0] && !r.inliers[1],
            "outliers flagged: {:?}",
            r.inliers
        );
        ransac.push(rotation_error_rad(&scene.pose.rotation, &r.pose.rotation));
        let e = solver::epnp(&scene.points_3d, &scene.points_2d, &scene.intrinsics).expect("epnp");
        squared.push(rotation_error_rad(&scene.pose.rotation, &e.pose.rotation));
    }
    let (m_ransac, m_plain) = (median(ransac).to_degrees(), median(squared).to_degrees());
    eprintln!("box corners with 2 outliers: RANSAC {m_ransac:.3} deg, plain EPnP {m_plain:.3} deg");
    assert!(m_ransac < m_plain);
    assert!(m_ransac < 1.0);
}

/// Three objects of one image share the focal length: noise-free, the joint refinement
/// recovers every pose and the focal length to 1e-9; with noise, its focal error is lower than
/// that of the objects refined one by one (medians over 20 images).
#[test]
fn multi_object_refinement_shares_the_focal_length() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut joint_errors = Vec::new();
    let mut single_errors = Vec::new();
    for trial in 0..20 {
        let first = random_scene(&mut rng, Shape::BoxCorners, Range::Near);
        let k = first.intrinsics;
        let mut scenes = vec![first];
        for _ in 0..2 {
            // Further objects in the same camera.
            let mut s = random_scene(&mut rng, Shape::BoxCorners, Range::Near);
            s.intrinsics = k;
            s.points_2d = s
                .points_3d
                .iter()
                .map(|x| k.project(&s.pose.transform(x)).expect("in front"))
                .collect();
            scenes.push(s);
        }
        let noisy = trial > 0;
        if noisy {
            for s in &mut scenes {
                add_noise(&mut rng, &mut s.points_2d, 1.0);
            }
        }
        let start = with_focal(&k, k.f_px * 1.15);
        let initial: Vec<Pose> = scenes
            .iter()
            .map(|s| {
                solver::epnp(&s.points_3d, &s.points_2d, &start)
                    .expect("epnp")
                    .pose
            })
            .collect();
        let objects: Vec<ObjectCorrespondences<'_>> = scenes
            .iter()
            .zip(&initial)
            .map(|(s, p)| ObjectCorrespondences {
                points_3d: &s.points_3d,
                points_2d: &s.points_2d,
                initial: *p,
            })
            .collect();
        let joint =
            solver::refine_multi(&objects, &start, &RefineParams::default()).expect("joint");
        assert_eq!(joint.poses.len(), 3);
        if !noisy {
            for (s, p) in scenes.iter().zip(&joint.poses) {
                let e = relative_errors(s, p, joint.f_px);
                assert!(e.iter().all(|v| *v < 1e-9), "noise-free joint errors {e:?}");
            }
            continue;
        }
        joint_errors.push((joint.f_px - k.f_px).abs() / k.f_px);
        for (s, p) in scenes.iter().zip(&initial) {
            let single = solver::refine(
                &s.points_3d,
                &s.points_2d,
                &start,
                p,
                &RefineParams::default(),
            )
            .expect("single");
            single_errors.push((single.f_px - k.f_px).abs() / k.f_px);
        }
    }
    let (joint, single) = (median(joint_errors), median(single_errors));
    eprintln!("focal error: joint {joint:.4}, one by one {single:.4}");
    assert!(joint < single);
}

/// Fixed-focal refinement leaves the focal length alone and still fits the pose.
#[test]
fn fixed_focal_mode_holds_the_focal_length() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let scene = random_scene(&mut rng, Shape::Dense, Range::Near);
    let params = Stage2Params {
        refine: RefineParams {
            refine_focal: false,
            ..RefineParams::default()
        },
        ..Stage2Params::default()
    };
    let sol = solver::solve(
        &scene.points_3d,
        &scene.points_2d,
        &scene.intrinsics,
        &params,
    )
    .expect("solvable");
    assert_eq!(sol.f_px, scene.intrinsics.f_px);
    let e = relative_errors(&scene, &sol.pose(), sol.f_px);
    assert!(e.iter().all(|v| *v < 1e-9), "{e:?}");
}

/// Bad input gives errors that name the problem, never a panic.
#[test]
fn bad_input_is_reported() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let scene = random_scene(&mut rng, Shape::BoxCorners, Range::Near);
    let k = scene.intrinsics;
    let params = Stage2Params::default();
    let p3 = &scene.points_3d;
    let p2 = &scene.points_2d;

    assert!(matches!(
        solver::solve(&p3[..3], &p2[..3], &k, &params),
        Err(SolverError::TooFewCorrespondences {
            required: 4,
            actual: 3
        })
    ));
    assert!(matches!(
        solver::solve(p3, &p2[..7], &k, &params),
        Err(SolverError::LengthMismatch { .. })
    ));
    for f_px in [0.0, -100.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            solver::solve(p3, p2, &with_focal(&k, f_px), &params),
            Err(SolverError::InvalidFocalLength { .. })
        ));
    }
    let mut nan_2d = p2.clone();
    nan_2d[5].x = f64::NAN;
    assert_eq!(
        solver::solve(p3, &nan_2d, &k, &params).err(),
        Some(SolverError::NonFinite {
            what: "2D point",
            index: 5
        })
    );
    let mut nan_3d = p3.clone();
    nan_3d[1].z = f64::INFINITY;
    assert!(matches!(
        solver::solve(&nan_3d, p2, &k, &params),
        Err(SolverError::NonFinite {
            what: "3D point",
            index: 1
        })
    ));
    let collinear: Vec<_> = (0..8)
        .map(|i| Vector3::new(0.1 * f64::from(i), 0.0, 0.0))
        .collect();
    assert!(matches!(
        solver::solve(&collinear, p2, &k, &params),
        Err(SolverError::Degenerate { .. })
    ));
    let same_pixel = vec![Point2::new(320.0, 240.0); 8];
    assert!(matches!(
        solver::solve(p3, &same_pixel, &k, &params),
        Err(SolverError::Degenerate { .. })
    ));
    // Every point behind the camera: the initial pose for the refinement is invalid.
    let behind = Pose::new(scene.pose.rotation, -scene.pose.translation * 3.0);
    assert!(matches!(
        solver::refine(p3, p2, &k, &behind, &RefineParams::default()),
        Err(SolverError::PointsBehindCamera { .. })
    ));
    let bad_loss = RefineParams {
        loss: Loss::cauchy(-1.0),
        ..RefineParams::default()
    };
    assert!(matches!(
        solver::refine(p3, p2, &k, &scene.pose, &bad_loss),
        Err(SolverError::InvalidParameter { .. })
    ));
    assert_eq!(
        solver::refine_multi(&[], &k, &RefineParams::default()).err(),
        Some(SolverError::NoObjects)
    );
}
