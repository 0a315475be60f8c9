//! Stage 2 speed: EPnP, EPnP + joint refinement (BB: 8 box corners; LF: 784 points), RANSAC
//! variants and the multi-object refinement, one thread, 1 px noise, initial focal length 10%
//! off. Run with `cargo bench --bench solver`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point2, Rotation3, Vector3};
use rand::RngExt as _;
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;

use synth::camera::{Intrinsics, Pose};
use synth::geometry::box_corners;
use synth::solver::{self, Loss, ObjectCorrespondences, RansacParams, RefineParams, Stage2Params};

/// Location-field correspondences: the paper's 28 x 28 grid, filled.
const DENSE_POINTS: usize = 784;
/// Image noise in pixels.
const NOISE_PX: f64 = 1.0;
/// The initial focal length relative to the true one.
const INITIAL_FOCAL_FACTOR: f64 = 1.1;

struct Case {
    start: Intrinsics,
    points_3d: Vec<Vector3<f64>>,
    points_2d: Vec<Point2<f64>>,
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A chair-sized box 3 m away seen at f = 1.5 W, with box-corner or dense correspondences and
/// optionally a fraction of gross outliers.
fn case(dense: bool, outlier_fraction: f64, seed: u64) -> Case {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let k = Intrinsics::centred(960.0, 640, 480);
    let dims = Vector3::new(0.6, 0.9, 0.55);
    let pose = Pose::new(
        Rotation3::from_euler_angles(0.3, 0.9, -0.1),
        Vector3::new(0.1, -0.05, 3.0),
    );
    let points_3d: Vec<Vector3<f64>> = if dense {
        (0..DENSE_POINTS)
            .map(|_| {
                let axis = rng.random_range(0..3usize);
                let mut p = Vector3::new(
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.5..0.5),
                );
                p[axis] = if rng.random_bool(0.5) { 0.5 } else { -0.5 };
                p.component_mul(&dims)
            })
            .collect()
    } else {
        box_corners(&dims).to_vec()
    };
    let outliers = (points_3d.len() as f64 * outlier_fraction).round() as usize;
    let points_2d = points_3d
        .iter()
        .enumerate()
        .map(|(i, x)| {
            if i < outliers {
                return Point2::new(rng.random_range(0.0..640.0), rng.random_range(0.0..480.0));
            }
            let p = k.project(&pose.transform(x)).expect("in front");
            Point2::new(
                p.x + NOISE_PX * gaussian(&mut rng),
                p.y + NOISE_PX * gaussian(&mut rng),
            )
        })
        .collect();
    Case {
        start: Intrinsics {
            f_px: k.f_px * INITIAL_FOCAL_FACTOR,
            ..k
        },
        points_3d,
        points_2d,
    }
}

fn bench_epnp(c: &mut Criterion) {
    for (name, dense) in [("epnp/8", false), ("epnp/784", true)] {
        let case = case(dense, 0.0, 1);
        c.bench_function(name, |b| {
            b.iter(|| {
                solver::epnp(
                    black_box(&case.points_3d),
                    black_box(&case.points_2d),
                    &case.start,
                )
            })
        });
    }
}

fn bench_stage2(c: &mut Criterion) {
    let cauchy = Stage2Params {
        refine: RefineParams {
            loss: Loss::cauchy(2.0),
            ..RefineParams::default()
        },
        ..Stage2Params::default()
    };
    for (name, dense, params) in [
        ("stage2_squared/8", false, Stage2Params::default()),
        ("stage2_squared/784", true, Stage2Params::default()),
        ("stage2_cauchy/8", false, cauchy),
        ("stage2_cauchy/784", true, cauchy),
    ] {
        let case = case(dense, 0.0, 2);
        c.bench_function(name, |b| {
            b.iter(|| {
                solver::solve(
                    black_box(&case.points_3d),
                    black_box(&case.points_2d),
                    &case.start,
                    &params,
                )
            })
        });
    }
}

fn bench_ransac(c: &mut Criterion) {
    let params = RansacParams {
        threshold_px: 4.0,
        ..RansacParams::default()
    };
    let corners = case(false, 0.25, 3);
    c.bench_function("ransac_exhaustive/8", |b| {
        b.iter(|| {
            solver::ransac_exhaustive(
                black_box(&corners.points_3d),
                &corners.points_2d,
                &corners.start,
                &params,
            )
        })
    });
    let dense = case(true, 0.2, 4);
    c.bench_function("ransac_lo/784", |b| {
        b.iter(|| {
            solver::ransac_lo(
                black_box(&dense.points_3d),
                &dense.points_2d,
                &dense.start,
                &params,
            )
        })
    });
    let with_ransac = Stage2Params {
        ransac: Some(params),
        ..Stage2Params::default()
    };
    c.bench_function("stage2_ransac/784", |b| {
        b.iter(|| {
            solver::solve(
                black_box(&dense.points_3d),
                &dense.points_2d,
                &dense.start,
                &with_ransac,
            )
        })
    });
}

fn bench_multi(c: &mut Criterion) {
    let cases: Vec<Case> = (0..3).map(|i| case(false, 0.0, 10 + i)).collect();
    let initial: Vec<Pose> = cases
        .iter()
        .map(|c| {
            solver::epnp(&c.points_3d, &c.points_2d, &c.start)
                .expect("epnp")
                .pose
        })
        .collect();
    let objects: Vec<ObjectCorrespondences<'_>> = cases
        .iter()
        .zip(&initial)
        .map(|(c, p)| ObjectCorrespondences {
            points_3d: &c.points_3d,
            points_2d: &c.points_2d,
            initial: *p,
        })
        .collect();
    c.bench_function("refine_multi/3x8", |b| {
        b.iter(|| {
            solver::refine_multi(
                black_box(&objects),
                &cases[0].start,
                &RefineParams::default(),
            )
        })
    });
}

criterion_group!(benches, bench_epnp, bench_stage2, bench_ransac, bench_multi);
criterion_main!(benches);
