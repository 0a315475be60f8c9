//! `synth solve`: Stage 2 on a predictions file. Reads JSON Lines predictions
//! (docs/predictions.md), solves every object with correspondences (EPnP or RANSAC, then the
//! joint pose and focal refinement), and writes the same records back with `pose`, `f_px` and
//! `solver` filled in. Objects that cannot be solved keep no pose and say why in
//! `solver.message`; the exit code is 1 when any object or line failed.

use std::collections::HashMap;
use std::fs;
use std::io::{BufRead as _, BufReader, BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::rc::Rc;

use anyhow::{Context as _, bail};
use nalgebra::{Point2, Vector3};

use crate::camera::Intrinsics;
use crate::solver::predictions::{
    CorrespondenceSource, Correspondences, ImagePrediction, LOCATION_FIELD_GRID, LocationFieldRef,
    LocationFieldView, ObjectPrediction, PosePrediction, PredictionError, SolveStatus,
    SolverReport, sample_location_field,
};
use crate::solver::{
    DEFAULT_LOSS_SCALE_PX, Loss, ObjectCorrespondences, RansacParams, RefineParams, RefineStatus,
    RobustForm, Stage2Params, Stage2Result,
};

/// Default RANSAC inlier threshold in pixels (OpenCV's `solvePnPRansac` default).
const DEFAULT_RANSAC_THRESHOLD_PX: f64 = 8.0;

/// Default iteration cap of the refinement.
const DEFAULT_MAX_ITERATIONS: usize = 100;

/// Exit code when some objects or lines could not be solved (the output is still written).
const EXIT_PARTIAL: u8 = 1;

/// The loss of the refinement.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LossArg {
    /// Least squares (Levenberg-Marquardt).
    Squared,
    /// Cauchy, `s^2 ln(1 + r^2 / s^2)`.
    Cauchy,
    /// Huber, quadratic up to `s`, linear beyond.
    Huber,
}

/// What a robust loss is applied to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RobustFormArg {
    /// The norm of each correspondence's 2D residual (as PoseLib; the paper's formula).
    Norm,
    /// Each pixel coordinate separately (as scipy `least_squares(loss=...)`).
    Coordinate,
}

/// Arguments of `synth solve`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Exit status: 0 when every object was solved; 1 when some objects or lines failed (the\nsolutions are still written, failures say why in solver.message and on stderr); 2 when the run\ncould not start."
)]
pub struct SolveArgs {
    /// Predictions file: JSON Lines, one image per line (see docs/predictions.md).
    #[arg(long)]
    pub pred: PathBuf,
    /// Where to write the solutions: the same records with pose, f_px and solver filled in.
    #[arg(long)]
    pub out: PathBuf,
    /// Loss of the refinement.
    #[arg(long, value_enum, default_value_t = LossArg::Squared)]
    pub loss: LossArg,
    /// Scale of the Cauchy and Huber losses in pixels.
    #[arg(long, default_value_t = DEFAULT_LOSS_SCALE_PX)]
    pub loss_scale_px: f64,
    /// What a robust loss is applied to.
    #[arg(long, value_enum, default_value_t = RobustFormArg::Norm)]
    pub robust_form: RobustFormArg,
    /// Initial pose by RANSAC (exhaustive over small sets such as the 8 box corners,
    /// LO-RANSAC otherwise); the refinement then uses its inliers only.
    #[arg(long)]
    pub ransac: bool,
    /// RANSAC inlier threshold in pixels.
    #[arg(long, default_value_t = DEFAULT_RANSAC_THRESHOLD_PX)]
    pub ransac_threshold_px: f64,
    /// Seed of RANSAC's sampler.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Hold the focal length at its predicted value (6-DoF refinement).
    #[arg(long)]
    pub fixed_focal: bool,
    /// Stop after EPnP (or RANSAC) with the predicted focal length: no refinement.
    #[arg(long, conflicts_with = "joint")]
    pub no_refine: bool,
    /// Refine all objects of an image together with one shared focal length (1 + 6N
    /// parameters).
    #[arg(long)]
    pub joint: bool,
    /// Iteration cap of the refinement.
    #[arg(long, default_value_t = DEFAULT_MAX_ITERATIONS)]
    pub max_iterations: usize,
}

/// The validated configuration of a run.
struct SolveConfig {
    stage2: Stage2Params,
    joint: bool,
    loss_name: String,
    base_dir: PathBuf,
}

impl SolveConfig {
    fn from_args(args: &SolveArgs) -> anyhow::Result<Self> {
        let form = match args.robust_form {
            RobustFormArg::Norm => RobustForm::ResidualNorm,
            RobustFormArg::Coordinate => RobustForm::PerCoordinate,
        };
        let scale_px = args.loss_scale_px;
        let loss = match args.loss {
            LossArg::Squared => Loss::Squared,
            LossArg::Cauchy => Loss::Cauchy { scale_px, form },
            LossArg::Huber => Loss::Huber { scale_px, form },
        };
        if !loss.is_valid() {
            bail!("--loss-scale-px must be a positive number of pixels, got {scale_px}");
        }
        if !(args.ransac_threshold_px.is_finite() && args.ransac_threshold_px > 0.0) {
            bail!(
                "--ransac-threshold-px must be a positive number of pixels, got {}",
                args.ransac_threshold_px
            );
        }
        let form_name = match form {
            RobustForm::PerCoordinate => "coordinate",
            _ => "norm",
        };
        let loss_name = match args.loss {
            LossArg::Squared => "squared".to_owned(),
            LossArg::Cauchy => format!("cauchy({scale_px} px, {form_name})"),
            LossArg::Huber => format!("huber({scale_px} px, {form_name})"),
        };
        let stage2 = Stage2Params {
            refine: RefineParams {
                loss,
                refine_focal: !args.fixed_focal,
                max_iterations: args.max_iterations,
                ..RefineParams::default()
            },
            skip_refinement: args.no_refine || args.joint,
            ransac: args.ransac.then_some(RansacParams {
                threshold_px: args.ransac_threshold_px,
                seed: args.seed,
                ..RansacParams::default()
            }),
        };
        let base_dir = args
            .pred
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        Ok(Self {
            stage2,
            joint: args.joint,
            loss_name,
            base_dir,
        })
    }

    fn method(&self) -> String {
        let init = if self.stage2.ransac.is_some() {
            "ransac"
        } else {
            "epnp"
        };
        if self.joint {
            format!("{init}+joint")
        } else if self.stage2.skip_refinement {
            init.to_owned()
        } else {
            format!("{init}+refine")
        }
    }
}

/// Counts of what happened, for the closing line and the exit code.
#[derive(Default)]
struct Tally {
    images: usize,
    objects: usize,
    solved: usize,
    not_converged: usize,
    given: usize,
    failed: usize,
    bad_lines: usize,
}

/// Runs `synth solve`.
pub fn run(args: SolveArgs) -> anyhow::Result<ExitCode> {
    let config = SolveConfig::from_args(&args)?;
    let input = fs::File::open(&args.pred)
        .with_context(|| format!("cannot open predictions {}", args.pred.display()))?;
    if let (Ok(a), Ok(b)) = (fs::canonicalize(&args.pred), fs::canonicalize(&args.out))
        && a == b
    {
        bail!(
            "--out {} is the predictions file; writing it would destroy the input",
            args.out.display()
        );
    }
    let output = fs::File::create(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut writer = BufWriter::new(output);
    let mut tally = Tally::default();
    for (index, line) in BufReader::new(input).lines().enumerate() {
        let line_number = index + 1;
        let line =
            line.with_context(|| format!("cannot read {}:{line_number}", args.pred.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let mut image: ImagePrediction = match serde_json::from_str(&line) {
            Ok(image) => image,
            Err(e) => {
                eprintln!(
                    "synth solve: {}:{line_number}: {e}{}",
                    args.pred.display(),
                    super::eval::json_hint(&line)
                );
                tally.bad_lines += 1;
                continue;
            }
        };
        solve_image(&mut image, &config, &mut tally);
        serde_json::to_writer(&mut writer, &image)
            .with_context(|| format!("cannot write {}", args.out.display()))?;
        writer
            .write_all(b"\n")
            .with_context(|| format!("cannot write {}", args.out.display()))?;
    }
    writer
        .flush()
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    let Tally {
        images,
        objects,
        solved,
        not_converged,
        given,
        failed,
        bad_lines,
    } = tally;
    eprintln!(
        "synth solve: {images} images, {objects} objects: {solved} solved, {not_converged} not \
         converged, {given} with a given pose, {failed} failed; {bad_lines} unreadable lines; \
         wrote {}",
        args.out.display()
    );
    Ok(if failed + bad_lines > 0 {
        ExitCode::from(EXIT_PARTIAL)
    } else {
        ExitCode::SUCCESS
    })
}

/// A loaded location field and mask, shared by the objects of an image.
struct LoadedField {
    width: usize,
    height: usize,
    xyz: Vec<[f32; 3]>,
    mask: Vec<u16>,
}

/// The correspondences of one object, or why there are none.
fn correspondences(
    object: &ObjectPrediction,
    image: &ImagePrediction,
    config: &SolveConfig,
    fields: &mut HashMap<(PathBuf, PathBuf), Rc<LoadedField>>,
) -> anyhow::Result<Option<Correspondences>> {
    let source = object.source()?;
    if source != Some(CorrespondenceSource::LocationField) {
        return Ok(object.inline_correspondences()?);
    }
    let Some(lf) = &object.location_field else {
        return Ok(None);
    };
    let bbox = object.checked_bbox()?.ok_or(PredictionError::MissingBox)?;
    let exr_path = config.base_dir.join(&lf.exr);
    let mask_path = config.base_dir.join(&lf.mask);
    let key = (exr_path.clone(), mask_path.clone());
    let field = match fields.get(&key) {
        Some(f) => Rc::clone(f),
        None => {
            let loaded = Rc::new(load_location_field(&exr_path, &mask_path)?);
            fields.insert(key, Rc::clone(&loaded));
            loaded
        }
    };
    if (field.width, field.height) != (image.width as usize, image.height as usize) {
        bail!(
            "location field {} is {} x {}, the image {} x {}",
            exr_path.display(),
            field.width,
            field.height,
            image.width,
            image.height
        );
    }
    let view = LocationFieldView {
        width: field.width,
        height: field.height,
        xyz: &field.xyz,
        mask: &field.mask,
    };
    let mask_value = location_field_mask_value(lf, object)?;
    Ok(Some(sample_location_field(
        &view,
        &bbox,
        mask_value,
        LOCATION_FIELD_GRID,
    )))
}

fn location_field_mask_value(
    lf: &LocationFieldRef,
    object: &ObjectPrediction,
) -> anyhow::Result<u16> {
    match lf.mask_value {
        Some(v) => Ok(v),
        None => u16::try_from(object.instance_id).with_context(|| {
            format!(
                "instance_id {} does not fit a 16-bit mask; give mask_value",
                object.instance_id
            )
        }),
    }
}

/// Reads a location field EXR (float32 channels R, G, B = X, Y, Z) and its instance mask PNG
/// (8- or 16-bit, one channel).
fn load_location_field(exr_path: &Path, mask_path: &Path) -> anyhow::Result<LoadedField> {
    let image = exr::prelude::read_first_rgba_layer_from_file(
        exr_path,
        |resolution, _channels| {
            let (w, h) = (resolution.width(), resolution.height());
            (w, h, vec![[0.0f32; 3]; w * h])
        },
        |(w, _h, xyz): &mut (usize, usize, Vec<[f32; 3]>),
         position,
         (r, g, b, _a): (f32, f32, f32, f32)| {
            xyz[position.y() * *w + position.x()] = [r, g, b];
        },
    )
    .with_context(|| {
        format!(
            "cannot read location field {} (needs float channels R, G, B = X, Y, Z)",
            exr_path.display()
        )
    })?;
    let (width, height, xyz) = image.layer_data.channel_data.pixels;
    let decoded = image::ImageReader::open(mask_path)
        .with_context(|| format!("cannot open mask {}", mask_path.display()))?
        .decode()
        .with_context(|| format!("cannot decode mask {}", mask_path.display()))?;
    let (mask_width, mask_height, mask): (u32, u32, Vec<u16>) = match decoded {
        image::DynamicImage::ImageLuma8(m) => (
            m.width(),
            m.height(),
            m.into_raw().into_iter().map(u16::from).collect(),
        ),
        image::DynamicImage::ImageLuma16(m) => (m.width(), m.height(), m.into_raw()),
        other => bail!(
            "mask {} is {:?}; it must be a one-channel 8- or 16-bit PNG",
            mask_path.display(),
            other.color()
        ),
    };
    if (mask_width as usize, mask_height as usize) != (width, height) {
        bail!(
            "mask {} is {mask_width} x {mask_height}, the location field {width} x {height}",
            mask_path.display()
        );
    }
    Ok(LoadedField {
        width,
        height,
        xyz,
        mask,
    })
}

/// The report of a solved object.
fn report(
    config: &SolveConfig,
    result: &Stage2Result,
    given: usize,
    f_px_initial: f64,
) -> SolverReport {
    let refinement = result.refinement.as_ref();
    let status = match refinement.map(|r| r.status) {
        Some(RefineStatus::MaxIterations) => SolveStatus::NotConverged,
        _ => SolveStatus::Solved,
    };
    SolverReport {
        status,
        message: None,
        method: Some(config.method()),
        loss: refinement.map(|_| config.loss_name.clone()),
        correspondences: Some(given),
        used: Some(result.used_count),
        f_px_initial: Some(f_px_initial),
        iterations: refinement.map(|r| r.iterations),
        stop: refinement.map(|r| r.status.name().to_owned()),
        initial_cost: refinement.map(|r| r.initial_cost),
        final_cost: refinement.map(|r| r.final_cost),
        reproj_rmse_px: Some(result.reproj_rmse_px),
    }
}

/// Solves every object of an image in place.
fn solve_image(image: &mut ImagePrediction, config: &SolveConfig, tally: &mut Tally) {
    tally.images += 1;
    tally.objects += image.objects.len();
    let intrinsics = image.intrinsics();
    let mut fields = HashMap::new();
    // Per object: its correspondences and initial solution, or the failure message.
    let mut solved: Vec<Option<(Correspondences, Stage2Result)>> = Vec::new();
    for index in 0..image.objects.len() {
        let outcome = solve_object(image, index, &intrinsics, config, &mut fields);
        let object = &mut image.objects[index];
        match outcome {
            Ok(Some((c, result))) => {
                let k = intrinsics.as_ref().map(|k| k.f_px).unwrap_or_default();
                object.pose = Some(PosePrediction::from_pose(&result.pose()));
                object.f_px = Some(result.f_px);
                object.solver = Some(report(config, &result, c.points_3d.len(), k));
                solved.push(Some((c, result)));
            }
            Ok(None) => {
                object.solver = Some(SolverReport::new(SolveStatus::Given));
                solved.push(None);
            }
            Err(e) => {
                object.pose = None;
                object.f_px = None;
                object.solver = Some(SolverReport::failed(format!("{e:#}")));
                solved.push(None);
            }
        }
    }
    if config.joint
        && let Ok(k) = &intrinsics
    {
        refine_jointly(image, k, config, &solved);
    }
    for object in &image.objects {
        let Some(report) = &object.solver else {
            continue;
        };
        match report.status {
            SolveStatus::Solved => tally.solved += 1,
            SolveStatus::NotConverged => tally.not_converged += 1,
            SolveStatus::Given => tally.given += 1,
            _ => {
                tally.failed += 1;
                eprintln!(
                    "synth solve: image {} object {}: {}",
                    image.image_id,
                    object.instance_id,
                    report.message.as_deref().unwrap_or("failed")
                );
            }
        }
    }
}

/// One object: `Ok(None)` for a pose-only prediction.
fn solve_object(
    image: &ImagePrediction,
    index: usize,
    intrinsics: &Result<Intrinsics, PredictionError>,
    config: &SolveConfig,
    fields: &mut HashMap<(PathBuf, PathBuf), Rc<LoadedField>>,
) -> anyhow::Result<Option<(Correspondences, Stage2Result)>> {
    let object = &image.objects[index];
    object.checked_bbox()?;
    let Some(c) = correspondences(object, image, config, fields)? else {
        return match &object.pose {
            Some(pose) => pose.to_pose().map(|_| None).map_err(Into::into),
            None => Err(PredictionError::NothingToSolve.into()),
        };
    };
    let k = intrinsics.as_ref().map_err(Clone::clone)?;
    let result = crate::solver::solve(&c.points_3d, &c.points_2d, k, &config.stage2)?;
    Ok(Some((c, result)))
}

/// An object of a joint refinement: its index in the image, the correspondences the initial
/// solution used, and that solution.
type JointMember<'a> = (usize, Vec<Vector3<f64>>, Vec<Point2<f64>>, &'a Stage2Result);

/// `--joint`: the objects with an initial pose refined together with one focal length.
fn refine_jointly(
    image: &mut ImagePrediction,
    intrinsics: &Intrinsics,
    config: &SolveConfig,
    solved: &[Option<(Correspondences, Stage2Result)>],
) {
    let members: Vec<JointMember<'_>> = solved
        .iter()
        .enumerate()
        .filter_map(|(i, s)| s.as_ref().map(|(c, r)| (i, c, r)))
        .map(|(i, c, r)| {
            let (p3, p2): (Vec<_>, Vec<_>) = c
                .points_3d
                .iter()
                .zip(&c.points_2d)
                .zip(&r.used)
                .filter(|(_, u)| **u)
                .map(|((a, b), _)| (*a, *b))
                .unzip();
            (i, p3, p2, r)
        })
        .collect();
    if members.is_empty() {
        return;
    }
    let objects: Vec<ObjectCorrespondences<'_>> = members
        .iter()
        .map(|(_, p3, p2, r)| ObjectCorrespondences {
            points_3d: p3,
            points_2d: p2,
            initial: r.initial_pose,
        })
        .collect();
    match crate::solver::refine_multi(&objects, intrinsics, &config.stage2.refine) {
        Ok(joint) => {
            for (m, (index, _, _, _)) in members.iter().enumerate() {
                let object = &mut image.objects[*index];
                object.pose = Some(PosePrediction::from_pose(&joint.poses[m]));
                object.f_px = Some(joint.f_px);
                if let Some(report) = object.solver.as_mut() {
                    report.status = if joint.status.is_converged() {
                        SolveStatus::Solved
                    } else {
                        SolveStatus::NotConverged
                    };
                    report.loss = Some(config.loss_name.clone());
                    report.iterations = Some(joint.iterations);
                    report.stop = Some(joint.status.name().to_owned());
                    report.initial_cost = Some(joint.initial_cost);
                    report.final_cost = Some(joint.final_cost);
                    report.reproj_rmse_px = Some(joint.reproj_rmse_px[m]);
                }
            }
        }
        Err(e) => {
            for (index, _, _, _) in &members {
                let object = &mut image.objects[*index];
                object.pose = None;
                object.f_px = None;
                object.solver = Some(SolverReport::failed(format!("joint refinement: {e}")));
            }
        }
    }
}
