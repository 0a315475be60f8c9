//! `synth merge`: shard datasets -> the dataset one run would have written.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;

use crate::dataset::merge::{Transfer, merge_shards};

/// Arguments of `synth merge`.
#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// The merged dataset's root (must be absent or empty, unless --overwrite).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace the synth dataset already in --out, such as an interrupted merge: removes
    /// exactly the files synth wrote and refuses if it holds any other.
    #[arg(long)]
    pub overwrite: bool,
    /// Hard-link sample files instead of copying them (same file system).
    #[arg(long)]
    pub link: bool,
    /// The shard datasets (`synth generate --shard K/N` outputs), in any order.
    #[arg(required = true, value_name = "SHARD_DIR")]
    pub shards: Vec<PathBuf>,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Runs `synth merge`.
pub fn run(args: MergeArgs) -> anyhow::Result<ExitCode> {
    let how = if args.link {
        Transfer::HardLink
    } else {
        Transfer::Copy
    };
    super::generate::check_not_dangling(&args.out)?;
    let bytes = merge_shards(&args.out, &args.shards, how, args.overwrite)
        .with_context(|| format!("merge into {}", args.out.display()))?;
    if !args.quiet {
        eprintln!(
            "synth: merged {} shards into {} ({:.1} MB copied)",
            args.shards.len(),
            args.out.display(),
            bytes as f64 / 1e6
        );
    }
    Ok(ExitCode::SUCCESS)
}
