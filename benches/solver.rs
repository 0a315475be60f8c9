//! Stage 2 speed: EPnP, EPnP + joint refinement (BB: 8 box corners; LF: 784 points), RANSAC
//! variants, the multi-object refinement and Stage 2 through full cameras (the same views
//! through a distorted lens with the principal point moved and non-square pixels), one thread,
//! 1 px noise, initial focal length 10% off. Run with `cargo bench --bench solver`.
//!
//! Times are the benchmark thread's CPU time (Linux `/proc/thread-self/schedstat`, nanoseconds
//! on a core), so that a machine shared with other builds does not inflate them; where that file
//! cannot be read they fall back to wall-clock time. Set `SYNTH_BENCH_WALL_TIME=1` to force
//! wall-clock time.
//!
//! `SYNTH_BENCH_RATIOS=1 cargo bench --bench solver` measures instead the full-camera cases of
//! 784 points as ratios to the ideal camera's, interleaved ([`camera_ratios`]).

use std::hint::black_box;

use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{Criterion, SamplingMode, Throughput, criterion_group};
use nalgebra::{Point2, Rotation3, Vector3};
use rand::RngExt as _;
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;

use synth::camera::{CameraModel, CameraParams, Distortion, Intrinsics, Pose};
use synth::geometry::box_corners;
use synth::solver::{
    self, CameraRefinement, Loss, ObjectCorrespondences, RansacParams, RefineParams, Stage2Params,
};

/// Location-field correspondences: the paper's 28 x 28 grid, filled.
const DENSE_POINTS: usize = 784;
/// Image noise in pixels.
const NOISE_PX: f64 = 1.0;
/// The initial focal length relative to the true one.
const INITIAL_FOCAL_FACTOR: f64 = 1.1;

/// The file whose first field is the calling thread's time on a CPU in nanoseconds.
const SCHEDSTAT: &str = "/proc/thread-self/schedstat";

/// Criterion measurement of the thread's CPU time (or wall-clock time, see the module docs).
struct ThreadTime {
    cpu: bool,
    origin: std::time::Instant,
}

impl ThreadTime {
    fn new() -> Self {
        let cpu = std::env::var_os("SYNTH_BENCH_WALL_TIME").is_none() && read_schedstat().is_some();
        Self {
            cpu,
            origin: std::time::Instant::now(),
        }
    }

    fn now_ns(&self) -> u64 {
        if self.cpu
            && let Some(ns) = read_schedstat()
        {
            return ns;
        }
        u64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

fn read_schedstat() -> Option<u64> {
    std::fs::read_to_string(SCHEDSTAT)
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

impl Measurement for ThreadTime {
    type Intermediate = u64;
    type Value = u64;

    fn start(&self) -> u64 {
        self.now_ns()
    }

    fn end(&self, start: u64) -> u64 {
        self.now_ns().saturating_sub(start)
    }

    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }

    fn zero(&self) -> u64 {
        0
    }

    fn to_f64(&self, value: &u64) -> f64 {
        *value as f64
    }

    fn formatter(&self) -> &dyn ValueFormatter {
        &NanosecondFormatter
    }
}

/// Formats nanoseconds as ns, µs, ms or s.
struct NanosecondFormatter;

impl ValueFormatter for NanosecondFormatter {
    fn scale_values(&self, typical_ns: f64, values: &mut [f64]) -> &'static str {
        let (factor, unit) = if typical_ns < 1e3 {
            (1.0, "ns")
        } else if typical_ns < 1e6 {
            (1e-3, "µs")
        } else if typical_ns < 1e9 {
            (1e-6, "ms")
        } else {
            (1e-9, "s")
        };
        for v in values {
            *v *= factor;
        }
        unit
    }

    fn scale_throughputs(
        &self,
        typical_ns: f64,
        throughput: &Throughput,
        values: &mut [f64],
    ) -> &'static str {
        let per_iteration = match throughput {
            Throughput::Elements(n) | Throughput::Bytes(n) | Throughput::BytesDecimal(n) => {
                *n as f64
            }
            _ => 1.0,
        };
        for v in values {
            *v = per_iteration * 1e9 / *v;
        }
        let _ = typical_ns;
        "elem/s"
    }

    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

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

/// Samples per benchmark: flat sampling with few, long samples, because the thread CPU clock
/// advances in scheduler ticks (milliseconds).
const SAMPLES: usize = 20;

/// A group of benchmarks with flat sampling.
fn group<'a>(
    c: &'a mut Criterion<ThreadTime>,
    name: &str,
) -> criterion::BenchmarkGroup<'a, ThreadTime> {
    let mut g = c.benchmark_group(name);
    g.sampling_mode(SamplingMode::Flat).sample_size(SAMPLES);
    g
}

fn bench_epnp(c: &mut Criterion<ThreadTime>) {
    let mut g = group(c, "epnp");
    for (name, dense) in [("8", false), ("784", true)] {
        let case = case(dense, 0.0, 1);
        g.bench_function(name, |b| {
            b.iter(|| {
                solver::epnp(
                    black_box(&case.points_3d),
                    black_box(&case.points_2d),
                    &case.start,
                )
            })
        });
    }
    g.finish();
}

fn bench_stage2(c: &mut Criterion<ThreadTime>) {
    let cauchy = Stage2Params {
        refine: RefineParams {
            loss: Loss::cauchy(2.0),
            ..RefineParams::default()
        },
        ..Stage2Params::default()
    };
    let mut g = group(c, "stage2");
    for (name, dense, params) in [
        ("squared/8", false, Stage2Params::default()),
        ("squared/784", true, Stage2Params::default()),
        ("cauchy/8", false, cauchy),
        ("cauchy/784", true, cauchy),
    ] {
        let case = case(dense, 0.0, 2);
        g.bench_function(name, |b| {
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
    g.finish();
}

fn bench_ransac(c: &mut Criterion<ThreadTime>) {
    let params = RansacParams {
        threshold: synth::solver::RansacThreshold::Px(4.0),
        ..RansacParams::default()
    };
    let mut g = group(c, "ransac");
    let corners = case(false, 0.25, 3);
    g.bench_function("exhaustive/8", |b| {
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
    g.bench_function("lo/784", |b| {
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
    g.bench_function("stage2/784", |b| {
        b.iter(|| {
            solver::solve(
                black_box(&dense.points_3d),
                &dense.points_2d,
                &dense.start,
                &with_ransac,
            )
        })
    });
    g.finish();
}

fn bench_multi(c: &mut Criterion<ThreadTime>) {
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
    let mut g = group(c, "refine_multi");
    g.bench_function("3x8", |b| {
        b.iter(|| {
            solver::refine_multi(
                black_box(&objects),
                &cases[0].start,
                &RefineParams::default(),
            )
        })
    });
    g.finish();
}

/// The views of [`case`] observed through `distortion` (with the principal point 10% off the
/// centre and `fy = 1.1 fx`), and that camera with the initial focal length.
fn camera_case(dense: bool, distortion: Distortion, seed: u64) -> (Case, CameraModel) {
    let ideal = case(dense, 0.0, seed);
    let truth = CameraModel::new(CameraParams {
        fx: 960.0,
        fy: 1056.0,
        cx: 384.0,
        cy: 192.0,
        skew: 0.0,
        width: 640,
        height: 480,
        distortion,
    })
    .expect("a valid camera");
    let pinhole = Intrinsics::centred(960.0, 640, 480);
    // Move each observed point from the pinhole image to the distorted one, noise included.
    let points_2d = ideal
        .points_2d
        .iter()
        .map(|p| {
            let ray = pinhole.ray(p.x, p.y);
            truth.project(&ray).expect("projects")
        })
        .collect();
    let start = truth.with_f_px(960.0 * INITIAL_FOCAL_FACTOR);
    (Case { points_2d, ..ideal }, start)
}

/// A full-camera case of `stage2_camera`: name, dense correspondences, the lens and what the
/// refinement frees beside the pose and the focal length.
type CameraCase = (&'static str, bool, Distortion, CameraRefinement);

fn camera_cases() -> Vec<CameraCase> {
    let none = CameraRefinement::default();
    let k1 = CameraRefinement {
        k1: true,
        principal_point: false,
    };
    let standard = Distortion::standard(-0.2, 0.05, 1e-3, -1e-3, 0.0);
    let fisheye = Distortion::fisheye(0.05, -0.01, 0.002, 0.0);
    vec![
        ("ideal/8", false, Distortion::None, none),
        ("ideal/784", true, Distortion::None, none),
        ("standard/8", false, standard, none),
        ("standard/784", true, standard, none),
        ("fisheye/784", true, fisheye, none),
        ("standard_k1/8", false, standard, k1),
        ("standard_k1/784", true, standard, k1),
        ("fisheye_k1/784", true, fisheye, k1),
    ]
}

/// The correspondences and the starting camera of a [`CameraCase`].
fn camera_case_input(dense: bool, distortion: Distortion) -> (Case, CameraModel) {
    if distortion.is_none() {
        let ideal = case(dense, 0.0, 2);
        let start = CameraModel::ideal(&ideal.start);
        (ideal, start)
    } else {
        camera_case(dense, distortion, 2)
    }
}

fn bench_camera(c: &mut Criterion<ThreadTime>) {
    let mut g = group(c, "stage2_camera");
    for (name, dense, distortion, refinement) in camera_cases() {
        let (case, start) = camera_case_input(dense, distortion);
        g.bench_function(name, |b| {
            b.iter(|| {
                solver::solve_with_camera(
                    black_box(&case.points_3d),
                    black_box(&case.points_2d),
                    &start,
                    &Stage2Params::default(),
                    &refinement,
                )
            })
        });
    }
    g.finish();
}

/// Rounds of [`camera_ratios`].
const RATIO_ROUNDS: usize = 300;
/// Solves per case and round.
const RATIO_SOLVES: usize = 10;

/// `SYNTH_BENCH_RATIOS=1 cargo bench --bench solver`: each full-camera case of 784 points
/// against the ideal camera's, as the ratio of their fastest rounds (wall-clock time). The
/// cases take turns round by round, so that a machine whose speed drifts within seconds moves
/// them alike, and the fastest round of each is the one least disturbed.
fn camera_ratios() {
    let cases: Vec<(&str, Case, CameraModel, CameraRefinement)> = camera_cases()
        .into_iter()
        .filter(|(_, dense, _, _)| *dense)
        .map(|(name, dense, distortion, refinement)| {
            let (case, start) = camera_case_input(dense, distortion);
            (name, case, start, refinement)
        })
        .collect();
    let mut fastest_us = vec![f64::INFINITY; cases.len()];
    let mut rounds_us = vec![Vec::with_capacity(RATIO_ROUNDS); cases.len()];
    for _ in 0..RATIO_ROUNDS {
        for (k, (_, case, start, refinement)) in cases.iter().enumerate() {
            let started = std::time::Instant::now();
            for _ in 0..RATIO_SOLVES {
                black_box(solver::solve_with_camera(
                    black_box(&case.points_3d),
                    black_box(&case.points_2d),
                    start,
                    &Stage2Params::default(),
                    refinement,
                ))
                .expect("solves");
            }
            let us = started.elapsed().as_secs_f64() * 1e6 / RATIO_SOLVES as f64;
            fastest_us[k] = fastest_us[k].min(us);
            rounds_us[k].push(us);
        }
    }
    println!(
        "Stage 2 through full cameras, 784 points, {RATIO_ROUNDS} interleaved rounds of \
         {RATIO_SOLVES} solves"
    );
    println!("case\tfastest us\tof ideal\tmedian us");
    for (k, (name, ..)) in cases.iter().enumerate() {
        rounds_us[k].sort_by(f64::total_cmp);
        println!(
            "{name}\t{:.1}\t{:.3}x\t{:.1}",
            fastest_us[k],
            fastest_us[k] / fastest_us[0],
            rounds_us[k][RATIO_ROUNDS / 2]
        );
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().with_measurement(ThreadTime::new());
    targets = bench_epnp, bench_stage2, bench_ransac, bench_multi, bench_camera
}
fn main() {
    if std::env::var_os("SYNTH_BENCH_RATIOS").is_some() {
        camera_ratios();
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
