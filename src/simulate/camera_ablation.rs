//! `synth ablate camera`: what Stage 2 loses by assuming the ideal camera when the true one is
//! not, and what refining recovers, on simulated correspondences (no renders).
//!
//! Three sweeps, each over one property of the true camera with the others ideal: the
//! principal-point offset (a fraction of the image size, right and up), the aspect ratio
//! `fy / fx`, and the radial distortion `k1`. At each level the same simulated objects (a box's
//! surface points seen through the true camera, Gaussian pixel noise, an initial focal length
//! off by a log-normal factor) are solved under each assumption: the true camera given, the
//! ideal camera assumed (centred, square, undistorted), and the ideal camera with the
//! principal point or `k1` refined. Medians of `e_f`, `e_Rt` and `e_P` (through each side's own
//! camera) per assumption and level make the tables and plots.

use nalgebra::{Point2, Quaternion, UnitQuaternion, Vector2, Vector3};
use rand::RngExt as _;
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::SimulateError;
use super::plot::{DEFAULT_PLOT_SIZE_PX, LinePlot, STYLES, Series, render_png};
use crate::camera::{CameraModel, CameraParams, Distortion, Intrinsics, Pose};
use crate::geometry::Box2;
use crate::metrics::{CameraProjection, camera_projection_error, median, pose_error};
use crate::solver::{CameraRefinement, Stage2Params, solve_with_camera};

/// Default simulated objects per level.
pub const DEFAULT_CAMERA_OBJECTS: usize = 100;

/// Default correspondences per object.
pub const DEFAULT_CAMERA_POINTS: usize = 200;

/// Default pixel noise (standard deviation per coordinate).
pub const DEFAULT_CAMERA_NOISE_PX: f64 = 1.0;

/// The spread (`log_sigma`) of the initial focal length around the true one.
const INITIAL_FOCAL_LOG_SIGMA: f64 = 0.1;

/// The image of the simulation.
const WIDTH: u32 = 640;
/// The image of the simulation.
const HEIGHT: u32 = 480;

/// Levels of the principal-point sweep: offsets as fractions of the image size.
const OFFSET_LEVELS: [f64; 5] = [0.0, 0.05, 0.1, 0.15, 0.2];
/// Levels of the aspect-ratio sweep.
const ASPECT_LEVELS: [f64; 6] = [0.8, 0.9, 1.0, 1.1, 1.2, 1.25];
/// Levels of the distortion sweep: `k1` of the standard model.
const K1_LEVELS: [f64; 7] = [-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3];

/// Settings of [`run_camera_ablation`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CameraAblationOptions {
    /// Seed of the simulated objects and noise.
    pub seed: u64,
    /// Simulated objects per level.
    pub objects: usize,
    /// Correspondences per object.
    pub points: usize,
    /// Pixel noise, standard deviation per coordinate.
    pub noise_px: f64,
}

impl Default for CameraAblationOptions {
    fn default() -> Self {
        Self {
            seed: 0,
            objects: DEFAULT_CAMERA_OBJECTS,
            points: DEFAULT_CAMERA_POINTS,
            noise_px: DEFAULT_CAMERA_NOISE_PX,
        }
    }
}

/// One row: the medians of one assumption at one level of one sweep.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CameraAblationRow {
    /// The sweep: `principal_point`, `aspect` or `k1`.
    pub sweep: &'static str,
    /// The level of the true camera.
    pub level: f64,
    /// The assumption: `given`, `ideal` or `refined`.
    pub assumption: &'static str,
    /// `MedErr_f`.
    pub med_err_f: f64,
    /// `MedErr_Rt`.
    pub med_err_rt: f64,
    /// `MedErr_P`.
    pub med_err_p: f64,
    /// Objects Stage 2 could not solve (scored as infinite errors).
    pub failed: usize,
}

/// The result of [`run_camera_ablation`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CameraAblationReport {
    /// The settings.
    pub options: CameraAblationOptions,
    /// Every row, sweep by sweep, level by level.
    pub rows: Vec<CameraAblationRow>,
}

/// A sweep: its name, the label of its levels, its levels, the true camera at a level, and the
/// refinement of its `refined` assumption.
struct Sweep {
    name: &'static str,
    label: &'static str,
    levels: &'static [f64],
    camera: fn(f64, f64) -> CameraParams,
    refinement: CameraRefinement,
}

fn ideal(fx: f64) -> CameraParams {
    CameraParams {
        fx,
        fy: fx,
        cx: f64::from(WIDTH) / 2.0,
        cy: f64::from(HEIGHT) / 2.0,
        skew: 0.0,
        width: WIDTH,
        height: HEIGHT,
        distortion: Distortion::None,
    }
}

fn sweeps() -> [Sweep; 3] {
    [
        Sweep {
            name: "principal_point",
            label: "principal-point offset [fraction of the image]",
            levels: &OFFSET_LEVELS,
            camera: |fx, offset| CameraParams {
                cx: f64::from(WIDTH) * (0.5 + offset),
                cy: f64::from(HEIGHT) * (0.5 - offset),
                ..ideal(fx)
            },
            refinement: CameraRefinement {
                k1: false,
                principal_point: true,
            },
        },
        Sweep {
            name: "aspect",
            label: "aspect ratio fy / fx",
            levels: &ASPECT_LEVELS,
            camera: |fx, aspect| CameraParams {
                fy: aspect * fx,
                ..ideal(fx)
            },
            refinement: CameraRefinement::default(),
        },
        Sweep {
            name: "k1",
            label: "radial distortion k1",
            levels: &K1_LEVELS,
            camera: |fx, k1| CameraParams {
                distortion: if k1 == 0.0 {
                    Distortion::None
                } else {
                    Distortion::standard(k1, 0.0, 0.0, 0.0, 0.0)
                },
                ..ideal(fx)
            },
            refinement: CameraRefinement {
                k1: true,
                principal_point: false,
            },
        },
    ]
}

/// A standard normal sample (Box-Muller).
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// One simulated object: its points, pose and the true focal length.
struct Object {
    fx: f64,
    pose: Pose,
    points_3d: Vec<Vector3<f64>>,
    /// Standard normal noise per point, scaled by the noise level when used.
    noise: Vec<Vector2<f64>>,
    /// The factor on the initial focal length.
    initial_factor: f64,
}

fn object(rng: &mut ChaCha8Rng, points: usize) -> Object {
    let fx: f64 = rng.random_range(1.0..2.0) * f64::from(WIDTH);
    let dims: Vector3<f64> = Vector3::new(
        rng.random_range(0.4..1.2),
        rng.random_range(0.4..1.2),
        rng.random_range(0.4..1.2),
    );
    let points_3d = (0..points)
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
        .collect();
    let q = Quaternion::new(gaussian(rng), gaussian(rng), gaussian(rng), gaussian(rng));
    let rotation = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    // The object spans about 40% of the image width, somewhere in its central part.
    let size = dims.norm();
    let depth = (fx * size / (0.4 * f64::from(WIDTH))).max(1.5 * size);
    let x = rng.random_range(-0.15..0.15) * f64::from(WIDTH) / fx;
    let y = rng.random_range(-0.15..0.15) * f64::from(HEIGHT) / fx;
    let pose = Pose::new(rotation, Vector3::new(x, y, 1.0) * depth);
    let noise = (0..points)
        .map(|_| Vector2::new(gaussian(rng), gaussian(rng)))
        .collect();
    Object {
        fx,
        pose,
        points_3d,
        noise,
        initial_factor: (INITIAL_FOCAL_LOG_SIGMA * gaussian(rng)).exp(),
    }
}

/// `(e_f, e_Rt, e_P)` of one object under one assumption; infinite when it fails.
fn score(
    object: &Object,
    truth: &CameraModel,
    assumed: &CameraModel,
    refinement: &CameraRefinement,
    noise_px: f64,
) -> Option<[f64; 3]> {
    let mut points_3d = Vec::with_capacity(object.points_3d.len());
    let mut observed = Vec::with_capacity(object.points_3d.len());
    let mut exact = Vec::with_capacity(object.points_3d.len());
    for (x, n) in object.points_3d.iter().zip(&object.noise) {
        let p = truth.project(&object.pose.transform(x))?;
        points_3d.push(*x);
        exact.push([p.x, p.y]);
        observed.push(Point2::from(p.coords + n * noise_px));
    }
    let gt_box = Box2::from_points(exact)?;
    let start = assumed.with_f_px(object.fx * object.initial_factor);
    let solved = solve_with_camera(
        &points_3d,
        &observed,
        &start,
        &Stage2Params::default(),
        refinement,
    )
    .ok()?;
    let pred_pose = solved.stage2.pose();
    let e_f = (solved.camera.fx() - truth.fx()).abs() / truth.fx();
    let e_rt = pose_error(
        &points_3d,
        &object.pose,
        &pred_pose,
        &gt_box,
        &truth.undistorted_intrinsics(),
    )
    .ok()?;
    let e_p = camera_projection_error(
        &points_3d,
        &CameraProjection {
            pose: object.pose,
            camera: *truth,
        },
        &CameraProjection {
            pose: pred_pose,
            camera: solved.camera,
        },
        &gt_box,
    )
    .ok()?;
    Some([e_f, e_rt, e_p])
}

/// Runs the three sweeps. Deterministic: the objects of a level are drawn from the seed alone,
/// and every assumption and level sees the same objects.
pub fn run_camera_ablation(
    options: &CameraAblationOptions,
) -> Result<CameraAblationReport, SimulateError> {
    if options.objects == 0
        || options.points < 6
        || options.noise_px.is_nan()
        || options.noise_px < 0.0
    {
        return Err(SimulateError::BadPlan {
            detail: format!(
                "the camera ablation needs at least 1 object, 6 points per object and a noise \
                 of at least 0 px (got {} objects, {} points, {} px)",
                options.objects, options.points, options.noise_px
            ),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let objects: Vec<Object> = (0..options.objects)
        .map(|_| object(&mut rng, options.points))
        .collect();
    let mut rows = Vec::new();
    for sweep in sweeps() {
        for &level in sweep.levels {
            let assumptions: [(&'static str, bool, CameraRefinement); 3] = [
                ("given", true, CameraRefinement::default()),
                ("ideal", false, CameraRefinement::default()),
                ("refined", false, sweep.refinement),
            ];
            for (assumption, given, refinement) in assumptions {
                if assumption == "refined" && !refinement.any() {
                    continue;
                }
                let mut errors: [Vec<f64>; 3] = Default::default();
                let mut failed = 0;
                for o in &objects {
                    let truth = CameraModel::new((sweep.camera)(o.fx, level)).map_err(|e| {
                        SimulateError::BadPlan {
                            detail: format!("the true camera at {} = {level}: {e}", sweep.name),
                        }
                    })?;
                    let assumed = if given {
                        truth
                    } else {
                        CameraModel::ideal(&Intrinsics::centred(o.fx, WIDTH, HEIGHT))
                    };
                    match score(o, &truth, &assumed, &refinement, options.noise_px) {
                        Some(e) => {
                            for (list, value) in errors.iter_mut().zip(e) {
                                list.push(value);
                            }
                        }
                        None => {
                            failed += 1;
                            for list in &mut errors {
                                list.push(f64::INFINITY);
                            }
                        }
                    }
                }
                let [f, rt, p] = errors.map(|e| median(&e).unwrap_or(f64::NAN));
                rows.push(CameraAblationRow {
                    sweep: sweep.name,
                    level,
                    assumption,
                    med_err_f: f,
                    med_err_rt: rt,
                    med_err_p: p,
                    failed,
                });
            }
        }
    }
    Ok(CameraAblationReport {
        options: options.clone(),
        rows,
    })
}

/// What each assumption means in a sweep, for the report.
fn assumption_label(sweep: &str, assumption: &str) -> &'static str {
    match (sweep, assumption) {
        (_, "given") => "true camera given",
        ("principal_point", "ideal") => "centred principal point assumed",
        ("principal_point", _) => "centred start, principal point refined",
        ("aspect", _) => "square pixels assumed",
        ("k1", "ideal") => "no distortion assumed",
        _ => "no distortion assumed, k1 refined",
    }
}

/// The report as Markdown: one table per sweep.
pub fn camera_markdown(report: &CameraAblationReport, files: &[String]) -> String {
    let o = &report.options;
    let mut md = format!(
        "# Camera ablation\n\nSimulated correspondences: {} objects per level, {} surface points \
         each, {} px Gaussian noise per coordinate, initial focal length off by a log-normal \
         factor (log_sigma {INITIAL_FOCAL_LOG_SIGMA}), {WIDTH} x {HEIGHT} images, seed {}. \
         Stage 2: EPnP + joint refinement (squared loss) through the assumed camera, refined \
         again in the observed pixels. Medians; `e_P` projects through each side's own camera.\n",
        o.objects, o.points, o.noise_px, o.seed
    );
    for sweep in sweeps() {
        md.push_str(&format!(
            "\n## {}\n\n| {} | assumption | MedErr_f | MedErr_Rt | MedErr_P | failed |\n|---|---|---|---|---|---|\n",
            sweep.label, sweep.name
        ));
        for r in report.rows.iter().filter(|r| r.sweep == sweep.name) {
            md.push_str(&format!(
                "| {} | {} | {:.4} | {:.4} | {:.4} | {} |\n",
                r.level,
                assumption_label(r.sweep, r.assumption),
                r.med_err_f,
                r.med_err_rt,
                r.med_err_p,
                r.failed
            ));
        }
    }
    if !files.is_empty() {
        md.push_str("\nFiles: ");
        md.push_str(&files.join(", "));
        md.push('\n');
    }
    md
}

/// The rows as CSV: `sweep,level,assumption,med_err_f,med_err_rt,med_err_p,failed`.
pub fn camera_csv(report: &CameraAblationReport) -> String {
    let mut csv = "sweep,level,assumption,med_err_f,med_err_rt,med_err_p,failed\n".to_owned();
    for r in &report.rows {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{}\n",
            r.sweep, r.level, r.assumption, r.med_err_f, r.med_err_rt, r.med_err_p, r.failed
        ));
    }
    csv
}

/// One PNG per sweep and metric: `camera_{sweep}_{metric}.png`.
pub fn camera_plot_files(
    report: &CameraAblationReport,
) -> Result<Vec<(String, Vec<u8>)>, SimulateError> {
    let mut files = Vec::new();
    for sweep in sweeps() {
        let rows: Vec<&CameraAblationRow> = report
            .rows
            .iter()
            .filter(|r| r.sweep == sweep.name)
            .collect();
        let x_range = (
            sweep.levels.iter().copied().fold(f64::INFINITY, f64::min),
            sweep
                .levels
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max),
        );
        type Metric = fn(&CameraAblationRow) -> f64;
        let metrics: [(&str, &str, Metric); 3] = [
            ("f", "MedErr_f", |r| r.med_err_f),
            ("rt", "MedErr_Rt", |r| r.med_err_rt),
            ("p", "MedErr_P", |r| r.med_err_p),
        ];
        for (short, name, value) in metrics {
            let mut series = Vec::new();
            for (i, assumption) in ["given", "ideal", "refined"].into_iter().enumerate() {
                let points: Vec<[f64; 2]> = rows
                    .iter()
                    .filter(|r| r.assumption == assumption)
                    .map(|r| [r.level, value(r)])
                    .collect();
                if points.is_empty() {
                    continue;
                }
                series.push(Series {
                    label: assumption_label(sweep.name, assumption).to_owned(),
                    points,
                    style: STYLES[i],
                });
            }
            let y_max = series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p[1]))
                .filter(|v| v.is_finite())
                .fold(0.0f64, f64::max);
            let plot = LinePlot {
                title: format!("{name} against the {}", sweep.label),
                x_label: sweep.label.to_owned(),
                y_label: name.to_owned(),
                x_range,
                y_range: (0.0, if y_max > 0.0 { y_max } else { 1.0 }),
                series,
            };
            files.push((
                format!("camera_{}_{short}.png", sweep.name),
                render_png(&plot, DEFAULT_PLOT_SIZE_PX)?,
            ));
        }
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assuming_the_ideal_camera_costs_and_refining_recovers() {
        // Noise-free correspondences: what an assumption costs is then its bias alone (with
        // pixel noise the medians of a few objects are dominated by the noise).
        let report = run_camera_ablation(&CameraAblationOptions {
            seed: 3,
            objects: 7,
            points: 60,
            noise_px: 0.0,
        })
        .expect("runs");
        let row = |sweep: &str, level: f64, assumption: &str| {
            report
                .rows
                .iter()
                .find(|r| r.sweep == sweep && r.level == level && r.assumption == assumption)
                .unwrap_or_else(|| panic!("{sweep} {level} {assumption}"))
                .clone()
        };
        // At the ideal level, assuming the ideal camera is the given camera.
        assert_eq!(
            row("k1", 0.0, "ideal").med_err_f,
            row("k1", 0.0, "given").med_err_f
        );
        // Strong barrel distortion ignored costs more than 1% in focal length; refining k1
        // recovers the given camera's exact solution.
        let ignored = row("k1", -0.3, "ideal");
        let refined = row("k1", -0.3, "refined");
        let given = row("k1", -0.3, "given");
        assert!(ignored.med_err_f > 0.01, "{ignored:?}");
        assert!(
            given.med_err_f < 1e-6 && given.med_err_p < 1e-6,
            "{given:?}"
        );
        assert!(
            refined.med_err_f < 1e-6 && refined.med_err_p < 1e-6,
            "{refined:?} vs {ignored:?}"
        );
        // Assuming square pixels at aspect 1.25 costs reprojection accuracy and focal length.
        let square = row("aspect", 1.25, "ideal");
        assert!(
            square.med_err_p > 0.01 && square.med_err_f > 0.05,
            "{square:?}"
        );
        assert!(row("aspect", 1.25, "given").med_err_p < 1e-6);
        // A principal point 20% off assumed centred costs; refining it from a centred start
        // brings e_P back below a tenth of that.
        let centred = row("principal_point", 0.2, "ideal");
        let moved = row("principal_point", 0.2, "refined");
        assert!(centred.med_err_p > 1e-3, "{centred:?}");
        assert!(
            moved.med_err_p < 0.1 * centred.med_err_p,
            "{moved:?} vs {centred:?}"
        );
        assert!(camera_csv(&report).lines().count() == report.rows.len() + 1);
    }
}
