//! `synth ablate focal DATASET [--noise PRESET]`: the paper's focal-length experiments on
//! simulated Stage-1 predictions (Figure 6, Tables 3 and 4), joint multi-object refinement and
//! the sweeps; writes a Markdown report with the paper's numbers beside the simulated ones, CSV
//! and JSON data and PNG plots. `synth ablate camera`: what assuming the ideal camera costs when
//! the true one has a principal-point offset, non-square pixels or distortion, and what refining
//! recovers, on simulated correspondences.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context as _;

use crate::metrics::ACC_RT_CURVE_STEPS;
use crate::simulate::ablation::{DEFAULT_FOCAL_SIGMAS, DEFAULT_MULTI_GROUPS, DEFAULT_NOISE_SCALES};
use crate::simulate::camera_ablation::{
    CameraAblationOptions, DEFAULT_CAMERA_NOISE_PX, DEFAULT_CAMERA_OBJECTS, DEFAULT_CAMERA_POINTS,
    camera_csv, camera_markdown, camera_plot_files, run_camera_ablation,
};
use crate::simulate::report::{csv_files, markdown, plot_files};
use crate::simulate::{AblationOptions, Method, NoisePreset, SimDataset, run_focal_ablation};

use super::args::{QuietArg, RansacThresholdArgs, ThreadsArg, print};
use super::simulate::MethodArg;

/// Default output folder.
const DEFAULT_OUT: &str = "generated/ablate-focal";

/// Default output folder of `synth ablate camera`.
const DEFAULT_CAMERA_OUT: &str = "generated/ablate-camera";

/// Default noise preset: the one that stands in for the paper's network on Pix3D.
const DEFAULT_NOISE: &str = "pix3d";

/// The report's file names.
const REPORT_MD: &str = "report.md";
const REPORT_JSON: &str = "report.json";

/// Arguments of `synth ablate`.
#[derive(Debug, clap::Args)]
pub struct AblateArgs {
    /// Which ablation.
    #[command(subcommand)]
    pub command: AblateCommand,
}

/// The ablations.
#[derive(Debug, clap::Subcommand)]
pub enum AblateCommand {
    /// Initial focal length (GT / predicted / median), PnP strategies, initial against refined,
    /// joint multi-object refinement, and sweeps over focal and correspondence noise.
    Focal(AblateFocalArgs),
    /// What assuming a centred principal point, square pixels or no distortion costs in e_f,
    /// e_Rt and e_P as the true camera departs from the ideal one, and what refining the
    /// principal point or k1 recovers (simulated correspondences, no dataset).
    Camera(AblateCameraArgs),
}

/// Arguments of `synth ablate camera`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Writes report.md, report.json, camera.csv and PNG plots into --out (files of the same name are\nreplaced). Exit status: 0 on success; 2 when the run could not start."
)]
pub struct AblateCameraArgs {
    /// Output folder.
    #[arg(long, default_value = DEFAULT_CAMERA_OUT)]
    pub out: PathBuf,
    /// Seed of the simulated objects and noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulated objects per level of each sweep.
    #[arg(long, default_value_t = DEFAULT_CAMERA_OBJECTS)]
    pub objects: usize,
    /// Correspondences (box surface points) per object; at least 6.
    #[arg(long, default_value_t = DEFAULT_CAMERA_POINTS)]
    pub points: usize,
    /// Gaussian pixel noise on the correspondences, standard deviation per coordinate.
    #[arg(long, default_value_t = DEFAULT_CAMERA_NOISE_PX)]
    pub noise_px: f64,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// `-q/--quiet`.
    #[command(flatten)]
    pub quiet: QuietArg,
}

/// Arguments of `synth ablate focal`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Writes report.md, report.json, CSV files and PNG plots into --out (files of the same name are\nreplaced). Exit status: 0 on success; 2 when the run could not start."
)]
pub struct AblateFocalArgs {
    /// Dataset roots (each holds annotations.jsonl, models/, lf/ and mask/); several are
    /// simulated as one, e.g. one per category for a per-category table. Images with a full
    /// camera (fy != fx, skew, lens distortion) are simulated and solved through it.
    #[arg(required = true)]
    pub datasets: Vec<PathBuf>,
    /// The noise preset: a built-in name (none, pix3d, outliers) or a TOML file; pix3d, the
    /// preset calibrated to the paper's Pix3D results, when not given.
    #[arg(long, default_value = DEFAULT_NOISE)]
    pub noise: String,
    /// Output folder.
    #[arg(long, default_value = DEFAULT_OUT)]
    pub out: PathBuf,
    /// Seed of the simulated noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Methods to run, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [MethodArg::Lf, MethodArg::Bb])]
    pub methods: Vec<MethodArg>,
    /// Focal spreads (log_sigma) of the focal sweep, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = DEFAULT_FOCAL_SIGMAS)]
    pub focal_sigmas: Vec<f64>,
    /// Factors on the correspondence noise of the noise sweep, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = DEFAULT_NOISE_SCALES)]
    pub noise_scales: Vec<f64>,
    /// Simulated multi-object images (0: skip the experiment).
    #[arg(long, default_value_t = DEFAULT_MULTI_GROUPS)]
    pub multi_groups: usize,
    /// Steps of the Acc_Rt curves over [0, 1].
    #[arg(long, default_value_t = ACC_RT_CURVE_STEPS)]
    pub curve_steps: usize,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// The inlier threshold of the RANSAC rows (Table 3).
    #[command(flatten)]
    pub ransac: RansacThresholdArgs,
    /// `--threads N`.
    #[command(flatten)]
    pub threads: ThreadsArg,
    /// `-q/--quiet`.
    #[command(flatten)]
    pub quiet: QuietArg,
}

/// Runs `synth ablate`.
pub fn run(args: AblateArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        AblateCommand::Focal(a) => run_focal(a),
        AblateCommand::Camera(a) => run_camera(a),
    }
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> anyhow::Result<()> {
    let path = dir.join(name);
    crate::dataset::files::write_atomic(&path, bytes)
        .with_context(|| format!("cannot write {}", path.display()))
}

fn run_focal(args: AblateFocalArgs) -> anyhow::Result<ExitCode> {
    let preset = NoisePreset::resolve(&args.noise).context("--noise")?;
    let mut methods: Vec<Method> = args.methods.iter().map(|&m| m.into()).collect();
    methods.sort();
    methods.dedup();
    let options = AblationOptions {
        seed: args.seed,
        methods,
        curve_steps: args.curve_steps,
        focal_sigmas: args.focal_sigmas.clone(),
        noise_scales: args.noise_scales.clone(),
        multi_groups: args.multi_groups,
        ransac_threshold: args.ransac.threshold()?,
    };
    let dataset = SimDataset::load_many(&args.datasets).context("cannot read the datasets")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let report = args
        .threads
        .install(|| run_focal_ablation(&dataset, &preset, &options))?
        .with_context(|| format!("cannot run the ablation on {}", dataset.describe()))?;
    let csvs = csv_files(&report);
    let plots = if args.no_plots {
        Vec::new()
    } else {
        plot_files(&report)?
    };
    let mut names: Vec<String> = vec![REPORT_JSON.to_owned()];
    names.extend(csvs.iter().map(|(n, _)| n.clone()));
    names.extend(plots.iter().map(|(n, _)| n.clone()));
    let md = markdown(&report, &names);
    write(&args.out, REPORT_MD, md.as_bytes())?;
    let json = serde_json::to_string_pretty(&report).context("cannot encode the report")?;
    write(&args.out, REPORT_JSON, (json + "\n").as_bytes())?;
    for (name, text) in &csvs {
        write(&args.out, name, text.as_bytes())?;
    }
    for (name, bytes) in &plots {
        write(&args.out, name, bytes)?;
    }
    if !args.quiet.quiet {
        for m in &report.main {
            print(format_args!(
                "Ours-{} (simulated, predicted focal length):\n{}",
                m.method.name(),
                m.table.render()
            ))?;
        }
        print(format_args!(
            "wrote {} and {} more files to {}\n",
            REPORT_MD,
            names.len(),
            args.out.display()
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn run_camera(args: AblateCameraArgs) -> anyhow::Result<ExitCode> {
    let options = CameraAblationOptions {
        seed: args.seed,
        objects: args.objects,
        points: args.points,
        noise_px: args.noise_px,
    };
    let report = run_camera_ablation(&options)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let plots = if args.no_plots {
        Vec::new()
    } else {
        camera_plot_files(&report)?
    };
    let mut names: Vec<String> = vec![REPORT_JSON.to_owned(), "camera.csv".to_owned()];
    names.extend(plots.iter().map(|(n, _)| n.clone()));
    write(
        &args.out,
        REPORT_MD,
        camera_markdown(&report, &names).as_bytes(),
    )?;
    let json = serde_json::to_string_pretty(&report).context("cannot encode the report")?;
    write(&args.out, REPORT_JSON, (json + "\n").as_bytes())?;
    write(&args.out, "camera.csv", camera_csv(&report).as_bytes())?;
    for (name, bytes) in &plots {
        write(&args.out, name, bytes)?;
    }
    if !args.quiet.quiet {
        print(format_args!(
            "wrote {} and {} more files to {}\n",
            REPORT_MD,
            names.len(),
            args.out.display()
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}
