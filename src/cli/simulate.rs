//! `synth simulate DATASET --noise PRESET`: simulated Stage 1 (a noise preset standing in for
//! the network), then Stage 2, then the paper's metrics table per category and mean, each
//! image through its own camera.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use serde::Serialize;

use crate::metrics::{
    ACC_RT_CURVE_STEPS, PAPER_SCALE_MED_ERR_F, Table, acc_rt_curve, curve_thresholds,
};
use crate::simulate::experiment::{ObjectOutcome, single_plan};
use crate::simulate::{FocalInit, Method, NoisePreset, SimDataset, SolveSettings, run_plan};
use crate::solver::{DEFAULT_LOSS_SCALE_PX, RobustForm};

use super::args::{LossArg, QuietArg, RansacArgs, ThreadsArg, print};

/// The correspondences to simulate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    /// Location field: the 28 x 28 grid of 3D points (needs the dataset's lf/ and mask/).
    Lf,
    /// The 8 projected box corners and the 3D dimensions.
    Bb,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Lf => Method::Lf,
            MethodArg::Bb => Method::Bb,
        }
    }
}

/// Where Stage 2's initial focal length comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FocalInitArg {
    /// The simulated prediction.
    Pred,
    /// The ground truth.
    Gt,
    /// The dataset's median focal length (in mm), for every image.
    Median,
}

impl From<FocalInitArg> for FocalInit {
    fn from(f: FocalInitArg) -> Self {
        match f {
            FocalInitArg::Pred => FocalInit::Predicted,
            FocalInitArg::Gt => FocalInit::GroundTruth,
            FocalInitArg::Median => FocalInit::Constant,
        }
    }
}

/// Arguments of `synth simulate`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Built-in noise presets: none, pix3d, outliers (scenes/noise/*.toml); any other value is read\nas a preset file. Exit status: 0 on success (missed and unsolved objects count as failures in\nthe table, not as errors); 2 when the run could not start."
)]
pub struct SimulateArgs {
    /// Dataset roots (each holds annotations.jsonl, models/, lf/ and mask/); several are
    /// simulated as one, e.g. one per category for a per-category table. Images with a full
    /// camera (fy != fx, skew, lens distortion) are simulated and solved through it.
    #[arg(required = true)]
    pub datasets: Vec<PathBuf>,
    /// The noise preset: a built-in name or a TOML file.
    #[arg(long)]
    pub noise: String,
    /// The correspondences.
    #[arg(long, value_enum, default_value_t = MethodArg::Lf)]
    pub method: MethodArg,
    /// The refinement's loss.
    #[arg(long, value_enum, default_value_t = LossArg::Squared)]
    pub loss: LossArg,
    /// Scale of the robust losses in pixels.
    #[arg(long, default_value_t = DEFAULT_LOSS_SCALE_PX)]
    pub loss_scale: f64,
    /// `--ransac` and its threshold.
    #[command(flatten)]
    pub ransac: RansacArgs,
    /// Stop after the initial EPnP pose.
    #[arg(long)]
    pub no_refine: bool,
    /// Refine the pose only, the focal length held at its initial value.
    #[arg(long)]
    pub fixed_focal: bool,
    /// The initial focal length.
    #[arg(long, value_enum, default_value_t = FocalInitArg::Pred)]
    pub focal_init: FocalInitArg,
    /// Seed of the simulated noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the table, the Acc_Rt curve and every object's errors as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the table as CSV (unscaled values).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// `--threads N`.
    #[command(flatten)]
    pub threads: ThreadsArg,
    /// `-q/--quiet`.
    #[command(flatten)]
    pub quiet: QuietArg,
}

/// The JSON report.
#[derive(Serialize)]
struct Report<'a> {
    dataset: String,
    preset: &'a NoisePreset,
    seed: u64,
    settings: &'a SolveSettings,
    table: &'a Table,
    missed: usize,
    unsolved: usize,
    median_initial_focal_error: f64,
    acc_rt_curve: Vec<[f64; 2]>,
    objects: &'a [ObjectOutcome],
}

/// Runs `synth simulate`.
pub fn run(args: SimulateArgs) -> anyhow::Result<ExitCode> {
    let preset = NoisePreset::resolve(&args.noise).context("--noise")?;
    let scale_px = args.loss_scale;
    let loss = (scale_px.is_finite() && scale_px > 0.0)
        .then(|| args.loss.loss(scale_px, RobustForm::default()))
        .flatten();
    let Some(loss) = loss else {
        anyhow::bail!(
            "--loss-scale {}: must be a positive number of pixels",
            args.loss_scale
        );
    };
    let loss_name = args.loss.name();
    let settings = SolveSettings {
        method: args.method.into(),
        focal_init: args.focal_init.into(),
        loss,
        loss_name,
        ransac: args.ransac.ransac,
        ransac_threshold: args.ransac.threshold.threshold()?,
        refine: !args.no_refine,
        refine_focal: !args.fixed_focal,
    };
    let dataset = SimDataset::load_many(&args.datasets).context("cannot read the datasets")?;
    let plan = single_plan(preset.clone(), settings, args.seed);
    let result = args
        .threads
        .install(|| run_plan(&dataset, &plan))?
        .with_context(|| format!("cannot simulate on {}", dataset.describe()))?;
    let Some(v) = result.variants.first() else {
        anyhow::bail!("the simulation produced no results");
    };
    let table = v.table();
    if !args.quiet.quiet {
        print(format_args!(
            "{}{} objects ({} {} {}, preset {}, seed {}): {} missed, {} not solved; initial \
             MedErr_f x10 = {:.2}\n",
            table.render(),
            v.objects.len(),
            settings.method.name(),
            settings.focal_init.label(),
            loss_name,
            preset.name,
            args.seed,
            v.missed(),
            v.unsolved(),
            v.median_initial_focal_error() * PAPER_SCALE_MED_ERR_F
        ))?;
        for (id, reason) in &dataset.model_fallbacks {
            eprintln!("synth simulate: model {id}: scored with its 8 box corners ({reason})");
        }
    }
    if let Some(path) = &args.csv {
        std::fs::write(path, table.to_csv())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(path) = &args.json {
        let pose: Vec<f64> = v.objects.iter().map(|o| o.errors.pose).collect();
        let report = Report {
            dataset: dataset.describe(),
            preset: &preset,
            seed: args.seed,
            settings: &settings,
            table: &table,
            missed: v.missed(),
            unsolved: v.unsolved(),
            median_initial_focal_error: v.median_initial_focal_error(),
            acc_rt_curve: acc_rt_curve(&pose, &curve_thresholds(ACC_RT_CURVE_STEPS)),
            objects: &v.objects,
        };
        let text = serde_json::to_string_pretty(&report).context("cannot encode the report")?;
        std::fs::write(path, text + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
