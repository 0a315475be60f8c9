//! `synth export`: writes a dataset in an external format (COCO, Pix3D, BOP, NOCS).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context as _;

use super::args::{QuietArg, print};
use crate::dataset::lock::OutputLock;
use crate::dataset::{Dataset, atomic};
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
            let _locks = lock_output_folders(&args.dataset, &[&out])?;
            let s = coco::export(&dataset, &out, if_exists)?;
            let report = format!(
                "{} images, {} annotations ({} objects without visible pixels left out)",
                s.images, s.annotations, s.skipped_invisible
            );
            (out, report)
        }
        Format::Pix3d => {
            let out = args.out.unwrap_or_else(|| default_out(pix3d::DEFAULT_FILE));
            let folder = args.dataset.join(pix3d::FOLDER);
            let _locks = lock_output_folders(&args.dataset, &[&out, &folder])?;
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
            let _locks = lock_output_folders(&args.dataset, &[&out])?;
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
            let _locks = lock_output_folders(&args.dataset, &[&out])?;
            let s = nocs::export(&dataset, &out, if_exists)?;
            (out, format!("{} images, {} models", s.images, s.models))
        }
    };
    if !args.quiet.quiet {
        print(format_args!("wrote {}: {report}\n", out.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Takes the output lock ([`OutputLock`]) of each folder the outputs go into (the dataset root
/// for the default names), after checking that none of them lands on the dataset: while the
/// locks are held no other synth process writes there, and one that tries fails at once naming
/// this one.
pub(crate) fn lock_output_folders(
    dataset: &Path,
    outputs: &[&Path],
) -> anyhow::Result<Vec<OutputLock>> {
    let mut folders: Vec<PathBuf> = Vec::new();
    for out in outputs {
        atomic::check_outside_dataset(dataset, out)?;
        let at = atomic::location(out)?;
        let folder = at.parent().map_or_else(|| at.clone(), Path::to_path_buf);
        if !folders.contains(&folder) {
            folders.push(folder);
        }
    }
    let mut locks = Vec::with_capacity(folders.len());
    for folder in &folders {
        std::fs::create_dir_all(folder)
            .with_context(|| format!("{}: cannot create the folder", folder.display()))?;
        locks.push(OutputLock::acquire(folder)?);
    }
    Ok(locks)
}
