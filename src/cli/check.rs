//! `synth check DATASET`: verifies a dataset as a whole (manifest, annotation lines, ids, paths,
//! files, models) and every sample (files against annotations, visibility fields, and Stage 2
//! from the ground truth's own correspondences giving back the annotated R, t and f), prints a
//! summary with each problem and the worst samples, optionally writes it as JSON. Exit code 0
//! when everything passes, 1 when anything fails.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context as _;

use super::args::{QuietArg, ThreadsArg, print};
use crate::check::{CheckOptions, DEFAULT_WORST, check_dataset, summary_text};

/// Exit code when a sample fails a check.
const EXIT_FAILED: u8 = 1;

/// Arguments of `synth check`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Exit status: 0 when the dataset and every sample pass; 1 when the dataset has a problem\n(manifest missing, invalid or incomplete, records missing, duplicated or out of order, a file\nmissing, outside the dataset, undecodable or of the wrong size, a model missing or unreadable)\nor a sample fails a check (the summary and --json list each); 2 when the directory is no\ndataset at all."
)]
pub struct CheckArgs {
    /// The dataset root (holds annotations.jsonl).
    pub dataset: PathBuf,
    /// Write the full report (tolerances, maxima, worst samples, failed ids) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// How many of the worst samples to list.
    #[arg(long, default_value_t = DEFAULT_WORST)]
    pub worst: usize,
    /// `--threads N`.
    #[command(flatten)]
    pub threads: ThreadsArg,
    /// `-q/--quiet`.
    #[command(flatten)]
    pub quiet: QuietArg,
    /// Skip the per-pixel geometry (location field, depth, Stage 2); the dataset's structure and
    /// every file's decoding are still checked.
    #[arg(long)]
    pub quick: bool,
}

/// Runs `synth check`.
pub fn run(args: CheckArgs) -> anyhow::Result<ExitCode> {
    let options = CheckOptions {
        worst: args.worst,
        quick: args.quick,
        ..CheckOptions::default()
    };
    let started = Instant::now();
    let report = args
        .threads
        .install(|| check_dataset(&args.dataset, &options))?
        // Every error names the dataset root (or the file in it) already.
        .context("cannot check")?;
    let seconds = started.elapsed().as_secs_f64();
    if args.quiet.quiet {
        print(format_args!(
            "{}: {} samples, {} passed, {} failed{}\n",
            report.root,
            report.samples,
            report.passed,
            report.failed,
            crate::check::problems_suffix(&report)
        ))?;
    } else {
        print(format_args!(
            "{}checked {} samples in {seconds:.1} s ({:.0} samples/s)\n",
            summary_text(&report),
            report.samples,
            report.samples as f64 / seconds.max(1e-9)
        ))?;
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report).context("cannot encode the report")?;
        std::fs::write(path, text + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(if report.passed() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(EXIT_FAILED)
    })
}
