//! `synth solve`: Stage 2 on a predictions file (docs/predictions.md). The flags become
//! [`SolveOptions`]; [`crate::predictions::solve_file`] does the work; this file prints what it
//! reports. The exit code is 1 when any object or line failed or any refinement did not
//! converge.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::bail;

use super::args::{CameraRefineArgs, LossArg, QuietArg, RansacArgs, RobustFormArg};
use crate::predictions::{SolveEvent, SolveOptions, SolveSummary, solve_file};
use crate::solver::{DEFAULT_LOSS_SCALE_PX, RansacParams, RefineParams, Stage2Params};

/// Default iteration cap of the refinement.
const DEFAULT_MAX_ITERATIONS: usize = 100;

/// Exit code when some objects or lines could not be solved, or a refinement stopped at its
/// iteration cap (the output is still written).
const EXIT_PARTIAL: u8 = 1;

/// Arguments of `synth solve`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Exit status: 0 when every object was solved and its refinement converged; 1 when some\nobjects or lines failed or a refinement stopped at its iteration cap (the solutions are still\nwritten, not-converged poses included; each says why in solver.message or solver.status and on\nstderr); 2 when the run could not start."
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
    /// `--ransac` and its threshold.
    #[command(flatten)]
    pub ransac: RansacArgs,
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
    /// `--refine-k1`, `--refine-principal-point`.
    #[command(flatten)]
    pub camera: CameraRefineArgs,
    /// `-q/--quiet`.
    #[command(flatten)]
    pub quiet: QuietArg,
}

/// The solve options the flags ask for.
pub fn options(args: &SolveArgs) -> anyhow::Result<SolveOptions> {
    let scale_px = args.loss_scale_px;
    let Some(loss) = args.loss.loss(scale_px, args.robust_form.into()) else {
        bail!("--loss-scale-px must be a positive number of pixels, got {scale_px}");
    };
    let threshold = args.ransac.threshold.threshold()?;
    Ok(SolveOptions {
        stage2: Stage2Params {
            refine: RefineParams {
                loss,
                refine_focal: !args.fixed_focal,
                max_iterations: args.max_iterations,
                ..RefineParams::default()
            },
            skip_refinement: args.no_refine || args.joint,
            ransac: args.ransac.ransac.then_some(RansacParams {
                threshold,
                seed: args.seed,
                ..RansacParams::default()
            }),
        },
        joint: args.joint,
        base_dir: args
            .pred
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default(),
        camera_refinement: args.camera.refinement(),
    })
}

/// Runs `synth solve`.
pub fn run(args: SolveArgs) -> anyhow::Result<ExitCode> {
    let options = options(&args)?;
    let pred = args.pred.display();
    let summary = solve_file(&args.pred, &args.out, &options, |event| match event {
        SolveEvent::UnreadableLine { line, error } => {
            eprintln!("synth solve: {pred}:{line}: {error}");
        }
        SolveEvent::ObjectFailed {
            image_id,
            instance_id,
            message,
        } => eprintln!("synth solve: image {image_id} object {instance_id}: {message}"),
        SolveEvent::ObjectNotConverged {
            image_id,
            instance_id,
            iterations,
        } => eprintln!(
            "synth solve: image {image_id} object {instance_id}: the refinement stopped at its \
             iteration cap ({iterations} steps; --max-iterations); its pose is written"
        ),
    })?;
    let SolveSummary {
        images,
        objects,
        solved,
        not_converged,
        given,
        failed,
        bad_lines,
    } = summary;
    if !args.quiet.quiet {
        eprintln!(
            "synth solve: {images} images, {objects} objects: {solved} solved, {not_converged} \
             not converged, {given} with a given pose, {failed} failed; {bad_lines} unreadable \
             lines; wrote {}",
            args.out.display()
        );
    }
    Ok(if summary.is_complete() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(EXIT_PARTIAL)
    })
}
