//! `synth generate`: flags -> validated [`GenerateConfig`] -> run with a progress bar.

use std::fs;
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context as _, bail};

use crate::category::Category;
use crate::dataset::exr::ExrCompression;
use crate::dataset::{ANNOTATIONS_FILE, MANIFEST_FILE};
use crate::generate::{DATASET_DIRS, GenerateConfig, GenerateSummary, generate};
use crate::render::BackendChoice;
use crate::scene::SceneSpec;

/// Default root under which datasets are written, one folder per category.
pub const DEFAULT_OUTPUT_ROOT: &str = "generated";
/// The largest `--n` accepted: sample files are numbered with six digits at least, and a run
/// past this is surely a typo.
pub const MAX_SAMPLES: u64 = 100_000_000;

/// Arguments of `synth generate`.
#[derive(Debug, clap::Args)]
pub struct GenerateArgs {
    /// Object category: chair, table, sofa, bed or car. Selects the category's preset scene
    /// unless --scene is given, and overrides the scene's category when it is.
    #[arg(long)]
    pub category: Option<String>,
    /// Number of samples to render.
    #[arg(long, default_value_t = 100)]
    pub n: u64,
    /// Run seed: sample i depends only on (seed, i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Dataset root [default: generated/CATEGORY].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Image size as WIDTHxHEIGHT (overrides the scene's [image]).
    #[arg(long, value_name = "WxH")]
    pub size: Option<String>,
    /// Scene file (TOML; see docs/scene.md) [default: scenes/CATEGORY.toml, built in].
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Replace the synth dataset already in --out (refuses if it holds other files).
    #[arg(long)]
    pub overwrite: bool,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
    /// Graphics backend: auto, vulkan, gl, metal or dx12.
    #[arg(long, default_value = "auto")]
    pub backend: String,
    /// EXR compression of location fields and depth: none, rle, zip or piz. RLE is fast; ZIP
    /// writes files about 30% smaller at about 4x the encoding time.
    #[arg(long, default_value = "rle")]
    pub exr_compression: String,
    /// Encoder threads [default: one per core]. Output bytes do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

fn parse_size(text: &str) -> anyhow::Result<(u32, u32)> {
    let parse = || -> Option<(u32, u32)> {
        let (w, h) = text.split_once(['x', 'X'])?;
        Some((w.trim().parse().ok()?, h.trim().parse().ok()?))
    };
    parse().with_context(|| format!("--size {text}: expected WIDTHxHEIGHT, e.g. 512x512"))
}

/// Resolves the scene from --scene, --category and --size.
fn resolve_scene(args: &GenerateArgs) -> anyhow::Result<SceneSpec> {
    let category = args
        .category
        .as_deref()
        .map(str::parse::<Category>)
        .transpose()?;
    let mut scene = match (&args.scene, category) {
        (Some(path), _) => SceneSpec::load(path)?,
        (None, Some(category)) => SceneSpec::preset(category.name())?,
        (None, None) => SceneSpec::preset("default")?,
    };
    if let Some(category) = category {
        scene = scene.with_category(category);
    }
    if let Some(size) = &args.size {
        let (width, height) = parse_size(size)?;
        scene = scene.with_image_size(width, height, "--size")?;
    }
    Ok(scene)
}

/// Whether a directory entry is one that `synth generate` writes.
fn is_dataset_entry(name: &str) -> bool {
    DATASET_DIRS.contains(&name) || name == ANNOTATIONS_FILE || name == MANIFEST_FILE
}

/// Checks that `out` can take a new dataset, clearing an old one with --overwrite. Touches
/// nothing unless every check passes.
fn prepare_out_dir(out: &Path, overwrite: bool) -> anyhow::Result<()> {
    if out.exists() {
        if !out.is_dir() {
            bail!("--out {}: exists and is not a directory", out.display());
        }
        let entries: Vec<String> = fs::read_dir(out)
            .with_context(|| format!("--out {}: cannot list directory", out.display()))?
            .map(|e| e.map(|e| e.file_name().to_string_lossy().into_owned()))
            .collect::<Result<_, _>>()
            .with_context(|| format!("--out {}: cannot list directory", out.display()))?;
        if !entries.is_empty() {
            if !overwrite {
                bail!(
                    "--out {}: directory is not empty; pass --overwrite to replace the dataset \
                     in it",
                    out.display()
                );
            }
            let mut foreign: Vec<&String> =
                entries.iter().filter(|e| !is_dataset_entry(e)).collect();
            foreign.sort();
            if let Some(first) = foreign.first() {
                bail!(
                    "--out {}: holds '{first}', which synth did not write; refusing to \
                     overwrite a directory that is not a synth dataset",
                    out.display()
                );
            }
        }
        probe_writable(out)?;
        if overwrite {
            for entry in entries {
                let path = out.join(&entry);
                let removed = if path.is_dir() {
                    fs::remove_dir_all(&path)
                } else {
                    fs::remove_file(&path)
                };
                removed
                    .with_context(|| format!("--overwrite: cannot remove {}", path.display()))?;
            }
        }
    } else {
        let ancestor = out
            .ancestors()
            .skip(1)
            .find(|a| a.as_os_str().is_empty() || a.exists())
            .unwrap_or(Path::new("."));
        let ancestor = if ancestor.as_os_str().is_empty() {
            Path::new(".")
        } else {
            ancestor
        };
        if !ancestor.is_dir() {
            bail!(
                "--out {}: {} is not a directory",
                out.display(),
                ancestor.display()
            );
        }
        probe_writable(ancestor).with_context(|| format!("--out {}", out.display()))?;
    }
    Ok(())
}

/// Creates and removes a probe file to learn whether `dir` is writable.
fn probe_writable(dir: &Path) -> anyhow::Result<()> {
    let probe = dir.join(format!(".synth-write-probe-{}", std::process::id()));
    fs::write(&probe, b"")
        .with_context(|| format!("{}: directory is not writable", dir.display()))?;
    fs::remove_file(&probe)
        .with_context(|| format!("{}: cannot remove probe file", probe.display()))?;
    Ok(())
}

/// Validates the flags into a configuration without touching the file system.
pub fn config_from_args(args: &GenerateArgs) -> anyhow::Result<GenerateConfig> {
    if args.n == 0 {
        bail!("--n 0: nothing to generate; --n must be at least 1");
    }
    if args.n > MAX_SAMPLES {
        bail!(
            "--n {}: at most {MAX_SAMPLES} samples per run (use shards)",
            args.n
        );
    }
    if args.threads == Some(0) {
        bail!("--threads 0: at least one encoder thread is needed");
    }
    let backend: BackendChoice = args
        .backend
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--backend: {e}"))?;
    let exr_compression: ExrCompression = args
        .exr_compression
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--exr-compression: {e}"))?;
    let scene = resolve_scene(args)?;
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new(DEFAULT_OUTPUT_ROOT).join(scene.objects().category.name()));
    Ok(GenerateConfig {
        scene,
        n: args.n,
        seed: args.seed,
        out_dir,
        backend,
        exr_compression,
        encoder_threads: args.threads,
    })
}

/// The one-line summary printed at the end of a run.
pub fn summary_line(summary: &GenerateSummary, out: &Path) -> String {
    let seconds = summary.elapsed.as_secs_f64();
    let rate = if seconds > 0.0 {
        summary.samples as f64 / seconds
    } else {
        0.0
    };
    format!(
        "synth: wrote {} samples to {} in {seconds:.1} s ({rate:.1} samples/s, {:.1} MB) on {}",
        summary.samples,
        out.display(),
        summary.bytes_written as f64 / 1e6,
        summary.adapter
    )
}

/// Runs `synth generate`.
pub fn run(args: GenerateArgs) -> anyhow::Result<ExitCode> {
    let config = config_from_args(&args)?;
    prepare_out_dir(&config.out_dir, args.overwrite)?;
    let bar = (!args.quiet && std::io::stderr().is_terminal()).then(|| {
        let bar = indicatif::ProgressBar::new(config.n);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} samples  {per_sec}  ETA {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    });
    let progress = |done: u64| {
        if let Some(bar) = &bar {
            bar.set_position(done);
        }
    };
    let summary = generate(&config, &progress)
        .with_context(|| format!("generate into {}", config.out_dir.display()))?;
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    if !args.quiet {
        eprintln!("{}", summary_line(&summary, &config.out_dir));
    }
    Ok(ExitCode::SUCCESS)
}
