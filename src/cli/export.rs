//! `synth export`: writes a dataset in an external format (COCO, Pix3D, BOP, NOCS).

use std::path::PathBuf;
use std::process::ExitCode;

use super::args::{QuietArg, print};
use crate::dataset::Dataset;
use crate::export::{IfExists, bop, coco, nocs, pix3d};

/// Arguments of `synth export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// The format to write.
    #[arg(value_enum)]
    pub format: Format,
    /// The dataset root: a folder written by `synth generate`.
    pub dataset: PathBuf,
    /// Where to write. coco and pix3d: the JSON file (default DATASET/coco.json,
    /// DATASET/pix3d.json; paths inside it are relative to DATASET). bop and nocs: the output
    /// folder (default DATASET/bop, DATASET/nocs). Never a file or folder of the dataset
    /// itself. Written aside and renamed into place at the end.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace existing output: a file, or a folder that synth exported (pix3d also replaces
    /// DATASET/pix3d/ and the Mesh R-CNN file). Without it an existing output is an error.
    #[arg(long)]
    pub overwrite: bool,
    /// `-q/--quiet`.
    #[command(flatten)]
    pub quiet: QuietArg,
}

/// The external formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// COCO instances with RLE masks and box-corner keypoints (pycocotools, detectron2).
    Coco,
    /// Pix3D's pix3d.json with masks and models, plus Mesh R-CNN's COCO-style file.
    Pix3d,
    /// A BOP dataset folder (bop_toolkit).
    Bop,
    /// NOCS-style coordinate maps, masks and meta files.
    Nocs,
}

/// Runs `synth export`.
pub fn run(args: ExportArgs) -> anyhow::Result<ExitCode> {
    let dataset = Dataset::open(&args.dataset)?;
    let default_out = |name: &str| args.dataset.join(name);
    let if_exists = IfExists::from_overwrite(args.overwrite);
    let (out, report) = match args.format {
        Format::Coco => {
            let out = args.out.unwrap_or_else(|| default_out(coco::DEFAULT_FILE));
            let s = coco::export(&dataset, &out, if_exists)?;
            let report = format!(
                "{} images, {} annotations ({} objects without visible pixels left out)",
                s.images, s.annotations, s.skipped_invisible
            );
            (out, report)
        }
        Format::Pix3d => {
            let out = args.out.unwrap_or_else(|| default_out(pix3d::DEFAULT_FILE));
            let s = pix3d::export(&dataset, &out, if_exists)?;
            let report = format!(
                "{} entries, {} models ({} objects without visible pixels left out); Mesh R-CNN \
                 file {}",
                s.entries,
                s.models,
                s.skipped_invisible,
                out.with_file_name(pix3d::MESHRCNN_FILE).display()
            );
            (out, report)
        }
        Format::Bop => {
            let out = args.out.unwrap_or_else(|| default_out(bop::DEFAULT_FOLDER));
            let s = bop::export(&dataset, &out, if_exists)?;
            let report = format!(
                "{} scenes, {} images, {} poses, {} models",
                s.scenes, s.images, s.poses, s.models
            );
            (out, report)
        }
        Format::Nocs => {
            let out = args
                .out
                .unwrap_or_else(|| default_out(nocs::DEFAULT_FOLDER));
            let s = nocs::export(&dataset, &out, if_exists)?;
            (out, format!("{} images, {} models", s.images, s.models))
        }
    };
    if !args.quiet.quiet {
        print(format_args!("wrote {}: {report}\n", out.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
