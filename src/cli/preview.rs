//! `synth preview`: a contact sheet of a dataset's samples with their annotations drawn on.

use std::path::PathBuf;
use std::process::ExitCode;

use super::args::{QuietArg, print};
use crate::dataset::{Dataset, outputs};
use crate::export::IfExists;
use crate::preview::{self, SheetOptions};

/// File name of the default sheet, inside the dataset root.
pub const DEFAULT_FILE: &str = outputs::PREVIEW_FILE;

/// Arguments of `synth preview`.
#[derive(Debug, clap::Args)]
pub struct PreviewArgs {
    /// The dataset root: a folder written by `synth generate`.
    pub dataset: PathBuf,
    /// Number of samples, spread evenly over the dataset.
    #[arg(long, default_value_t = preview::DEFAULT_SAMPLES)]
    pub n: usize,
    /// Tiles per row (default: a roughly square sheet).
    #[arg(long)]
    pub columns: Option<usize>,
    /// Images wider than this are scaled down to it on the sheet (pixels).
    #[arg(long, default_value_t = preview::DEFAULT_MAX_PANEL_WIDTH_PX)]
    pub max_width: u32,
    /// The PNG to write (default DATASET/preview.png). Never a file of the dataset.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace the PNG if it exists.
    #[arg(long)]
    pub overwrite: bool,
    /// `-q/--quiet`.
    #[command(flatten)]
    pub quiet: QuietArg,
}

/// Runs `synth preview`.
pub fn run(args: PreviewArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.n > 0, "--n must be at least 1");
    anyhow::ensure!(args.columns != Some(0), "--columns must be at least 1");
    let dataset = Dataset::open(&args.dataset)?;
    anyhow::ensure!(
        !dataset.images().is_empty(),
        "{}: has no images",
        args.dataset
            .join(crate::dataset::ANNOTATIONS_FILE)
            .display()
    );
    let out = args.out.unwrap_or_else(|| args.dataset.join(DEFAULT_FILE));
    let options = SheetOptions {
        samples: args.n,
        columns: args.columns,
        max_panel_width_px: args.max_width,
    };
    let if_exists = IfExists::from_overwrite(args.overwrite);
    let _locks = super::export::lock_output_folders(&args.dataset, &[&out])?;
    let (w, h) = preview::write_contact_sheet(&dataset, &options, &out, if_exists)?;
    if !args.quiet.quiet {
        print(format_args!(
            "wrote {} ({w}x{h}, {} samples)\n",
            out.display(),
            args.n.min(dataset.images().len())
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}
