//! `synth generate`: flags -> validated [`GenerateConfig`] -> run with a progress bar.

use std::fs;
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context as _, anyhow, bail};

use crate::category::Category;
use crate::cli::args::{OnBadModelArg, OutputFormatArg, ScaleFromArg, parse_size};
use crate::dataset::exr::ExrCompression;
use crate::dataset::files::check_new_dataset;
use crate::dataset::manifest::{FileSetRecord, LibraryRecord, Manifest};
use crate::dataset::webdataset::{DEFAULT_SHARD_SIZE, MAX_SHARD_SIZE, shard_count};
use crate::dataset::{DatasetError, MANIFEST_FILE, read_manifest};
use crate::generate::{
    BackgroundPhotos, DEFAULT_BACKGROUND_CACHE_BYTES, DEFAULT_ENVIRONMENT_CACHE_MAPS,
    DEFAULT_MODEL_CACHE_BYTES, DistractorFiles, EnvironmentMaps, GenerateConfig, GenerateError,
    GenerateSummary, LibrarySpec, ModelSource, ModelWeights, OutputFormat, RunLibrary, Shard,
    generate,
};
use crate::mesh::library::{OnBadModel, ScaleFrom};
use crate::mesh::normalise::AxisConvention;
use crate::render::BackendChoice;
use crate::scene::SceneSpec;

/// Exit code of a run stopped by SIGINT or SIGTERM (128 + SIGINT).
pub const EXIT_INTERRUPTED: u8 = 130;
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
    /// Number of samples of the whole run (all shards), a positive integer [default: 100].
    #[arg(long, allow_hyphen_values = true, value_name = "N")]
    pub n: Option<String>,
    /// Run seed, an integer in 0..2^64: sample i depends only on (seed, the run's draw key, i)
    /// [default: 0].
    #[arg(long, allow_hyphen_values = true)]
    pub seed: Option<String>,
    /// Dataset root [default: generated/CATEGORY, or generated/CATEGORY/shard-K-of-N].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Image size as WIDTHxHEIGHT (overrides the scene's [image]).
    #[arg(long, value_name = "WxH")]
    pub size: Option<String>,
    /// Objects per image as MIN..MAX (each image draws its count uniformly) or N (overrides the
    /// scene's objects.min and objects.max; at most 16).
    #[arg(long, value_name = "MIN..MAX")]
    pub objects: Option<String>,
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
    /// writes files about 30% smaller at about 4x the encoding time [default: rle].
    #[arg(long)]
    pub exr_compression: Option<String>,
    /// Location-field sample type: f32 (exact) or f16 (half the size; coordinates keep 11
    /// significant bits, so points reproject within about 1/2000 of the object's size in
    /// pixels: a few tenths of a pixel for an object filling a 512x512 image) [default: f32].
    #[arg(long, value_name = "f32|f16")]
    pub lf_precision: Option<String>,
    /// Store each location field cropped to its foreground rectangle (the EXR data window; the
    /// display window stays the whole image). Readers that honour data windows (OpenEXR, synth)
    /// see zeros outside it; OpenCV returns the data window alone.
    #[arg(long)]
    pub lf_crop: bool,
    /// Render only shard K of N (K in 0..N): a contiguous block of the run's samples, which
    /// `synth merge` combines into the dataset one run would write.
    #[arg(long, value_name = "K/N", conflicts_with = "shard_from_env")]
    pub shard: Option<String>,
    /// Take the shard index K from JOB_COMPLETION_INDEX (Kubernetes Indexed Jobs) or
    /// SLURM_ARRAY_TASK_ID minus SLURM_ARRAY_TASK_MIN (Slurm arrays); N from --shards, else
    /// SLURM_ARRAY_TASK_COUNT.
    #[arg(long)]
    pub shard_from_env: bool,
    /// Number of shards N, with --shard-from-env.
    #[arg(long, value_name = "N", requires = "shard_from_env")]
    pub shards: Option<u64>,
    /// Continue the interrupted run in --out with the settings in its manifest.json; the
    /// result is byte-identical to an uninterrupted run.
    #[arg(long)]
    pub resume: bool,
    /// Memory budget in MiB for cached models (CPU and device copies); the least recently used
    /// are evicted and regenerated when drawn again. Output bytes do not depend on it.
    #[arg(long, value_name = "MIB", default_value_t = DEFAULT_MODEL_CACHE_BYTES >> 20)]
    pub model_cache_mb: u64,
    /// Encoder threads [default: one per core]. Output bytes do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Draw the category's models from the OBJ, glTF and GLB files under DIR (searched
    /// recursively; a catalog.json or sidecar files give sizes and categories, see
    /// docs/models.md) instead of procedural ones. With --resume: where the run's library is
    /// now, if it moved.
    #[arg(long, value_name = "DIR")]
    pub models: Option<PathBuf>,
    /// The model files' up axis (+x, -x, +y, -y, +z, -z) [default: the catalog's, else +y].
    #[arg(long, allow_hyphen_values = true, requires = "models")]
    pub up: Option<String>,
    /// The axis the model files' fronts face [default: the catalog's, else +z].
    #[arg(long, allow_hyphen_values = true, requires = "models")]
    pub front: Option<String>,
    /// Where the models' real-world scale comes from: auto (catalog or sidecar size, else the
    /// category's size range), catalog, prior (the category's size range) or file (the files'
    /// units times --unit-m) [default: auto].
    #[arg(long, value_enum, requires = "models")]
    pub scale_from: Option<ScaleFromArg>,
    /// Metres per model file unit [default: the catalog's, else 1].
    #[arg(long, value_name = "M", requires = "models")]
    pub unit_m: Option<f64>,
    /// What to do with a model file that fails to load: fail (stop before writing anything,
    /// naming the file) or skip (one line per skipped file on stderr) [default: fail].
    #[arg(long, value_enum, requires = "models")]
    pub on_bad_model: Option<OnBadModelArg>,
    /// Sampling weights of the models: lines `ID WEIGHT`, ID the file's path relative to
    /// --models (as `synth models inspect` prints it); unlisted models weigh 1 [default: every
    /// model equally likely].
    #[arg(long, value_name = "FILE", requires = "models")]
    pub model_weights: Option<PathBuf>,
    /// Background photos: the PNG, JPEG, BMP and TGA files under DIR (searched recursively).
    /// The scene's randomisation.background_images (default 0.5) is the share of samples
    /// showing a random crop of one; see docs/scene.md. With --resume: where the run's photos
    /// are now, if they moved.
    #[arg(long, value_name = "DIR")]
    pub backgrounds: Option<PathBuf>,
    /// How the samples are stored: directory (rgb/, lf/, mask/, depth/ and annotations.jsonl)
    /// or webdataset (.tar shards samples-000000.tar, ... of --shard-size samples each, beside
    /// manifest.json and models/, that webdataset.WebDataset reads; see docs/webdataset.md)
    /// [default: directory].
    #[arg(long, value_enum)]
    pub format: Option<OutputFormatArg>,
    /// Samples per .tar shard with --format webdataset, 1 to 1000000 (the last shard of a run
    /// may hold fewer); with --shard K/N each process renders whole .tar shards [default: 1000].
    #[arg(long, value_name = "N", allow_hyphen_values = true)]
    pub shard_size: Option<String>,
    /// Environment light from the equirectangular .hdr and .exr maps under DIR (searched
    /// recursively): sets the scene's lighting.environment = "maps" and lighting.environments
    /// = DIR. Every map is decoded when the run starts (a corrupt one stops it, nothing
    /// written); each sample draws one and turns it about the up axis (docs/realism.md). A
    /// resumed run reopens the folder its manifest names, or DIR if the maps moved (they must
    /// be the same files).
    #[arg(long, value_name = "DIR")]
    pub environments: Option<PathBuf>,
    /// Distractors from the OBJ, glTF and GLB files under DIR (searched recursively, like
    /// --models): sets the scene's distractors.files_dir = DIR; distractors.files gives their
    /// weight beside procedural and primitives (docs/scene.md). Every file is loaded when the
    /// run starts (a bad one stops it, nothing written). A resumed run reopens the folder its
    /// manifest names, or DIR if the files moved (they must be the same files).
    #[arg(long, value_name = "DIR")]
    pub distractor_models: Option<PathBuf>,
}

/// The output format `--format` and `--shard-size` ask for.
fn output_format(
    format: Option<OutputFormatArg>,
    shard_size: &Option<String>,
) -> anyhow::Result<OutputFormat> {
    match (format, shard_size) {
        (Some(OutputFormatArg::Webdataset), size) => {
            let shard_size = match size.as_deref() {
                None => DEFAULT_SHARD_SIZE,
                Some(text) => match text.trim().parse::<u64>() {
                    Ok(k) if (1..=MAX_SHARD_SIZE).contains(&k) => k,
                    _ => bail!(
                        "--shard-size {text}: must be a positive integer, at most \
                         {MAX_SHARD_SIZE} samples per .tar shard"
                    ),
                },
            };
            Ok(OutputFormat::Webdataset { shard_size })
        }
        (_, Some(text)) => {
            bail!("--shard-size {text}: .tar shards are written only with --format webdataset")
        }
        (_, None) => Ok(OutputFormat::Directory),
    }
}

/// The format as `--format` and `--shard-size` spell it (`webdataset, 1000 per shard`).
fn format_words(format: OutputFormat) -> String {
    match format {
        OutputFormat::Directory => "directory".to_owned(),
        OutputFormat::Webdataset { shard_size } => format!("webdataset --shard-size {shard_size}"),
    }
}

/// Parses a positive count such as `--n`'s.
fn parse_count(flag: &str, text: &str) -> anyhow::Result<u64> {
    match text.trim().parse::<u64>() {
        Ok(0) => bail!("{flag} 0: nothing to generate; {flag} must be at least 1"),
        Ok(n) => Ok(n),
        Err(_) => bail!("{flag} {text}: must be a positive integer"),
    }
}

/// Parses `--seed`: an integer in 0..2^64.
fn parse_seed(text: &str) -> anyhow::Result<u64> {
    text.trim()
        .parse()
        .with_context(|| format!("--seed {text}: must be an integer in 0..2^64"))
}

/// Parses `MIN..MAX` or `N` into the smallest and largest object counts (range checks are the
/// scene's).
fn parse_objects(text: &str) -> anyhow::Result<(u32, u32)> {
    let parse = || -> Option<(u32, u32)> {
        match text.split_once("..") {
            Some((min, max)) => Some((min.trim().parse().ok()?, max.trim().parse().ok()?)),
            None => {
                let n = text.trim().parse().ok()?;
                Some((n, n))
            }
        }
    };
    parse().with_context(|| format!("--objects {text}: expected MIN..MAX or N, e.g. 2..4 or 3"))
}

/// Resolves the scene from --scene, --category, --size and --objects.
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
    if let Some(objects) = &args.objects {
        let (min, max) = parse_objects(objects)?;
        scene = scene.with_objects_per_image(min, max, &format!("--objects {objects}"))?;
    }
    if let Some(dir) = &args.environments {
        let dir = dir
            .to_str()
            .with_context(|| format!("--environments {}: not UTF-8", dir.display()))?;
        scene = scene.with_environments(dir);
    }
    if let Some(dir) = &args.distractor_models {
        let dir = dir
            .to_str()
            .with_context(|| format!("--distractor-models {}: not UTF-8", dir.display()))?;
        scene = scene.with_distractor_files(dir);
    }
    Ok(scene)
}

/// Checks that `out` can take a new dataset (with --overwrite: that it holds nothing synth did
/// not write). Reads only: the run checks again with the output locked, then clears it.
fn check_out_dir(out: &Path, overwrite: bool) -> anyhow::Result<()> {
    check_not_dangling(out)?;
    if out.exists() {
        if !out.is_dir() {
            bail!("--out {}: exists and is not a directory", out.display());
        }
        check_new_dataset(out, overwrite).with_context(|| {
            if overwrite {
                "--overwrite".to_owned()
            } else {
                "--out".to_owned()
            }
        })?;
        probe_writable(out)?;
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

/// Refuses an output path that is a symbolic link to nothing (creating it would fail with a
/// puzzling "File exists").
pub fn check_not_dangling(out: &Path) -> anyhow::Result<()> {
    if let Ok(meta) = fs::symlink_metadata(out)
        && meta.file_type().is_symlink()
        && !out.exists()
    {
        let target = fs::read_link(out).unwrap_or_default();
        bail!(
            "--out {}: is a symbolic link to {}, which does not exist",
            out.display(),
            target.display()
        );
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

/// The default number of samples.
pub const DEFAULT_N: u64 = 100;

/// Parses `K/N` into a shard.
fn parse_shard(text: &str) -> anyhow::Result<Shard> {
    let parsed = text
        .split_once('/')
        .and_then(|(k, n)| Some((k.trim().parse().ok()?, n.trim().parse().ok()?)));
    let Some((index, count)) = parsed else {
        bail!("--shard {text}: expected K/N, e.g. 3/16");
    };
    shard_checked(index, count, &format!("--shard {text}"))
}

fn shard_checked(index: u64, count: u64, origin: &str) -> anyhow::Result<Shard> {
    if count == 0 || index >= count {
        bail!("{origin}: the shard index must lie in 0..N (got index {index} of {count})");
    }
    Ok(Shard { index, count })
}

/// The shard from the environment of a Kubernetes Indexed Job or a Slurm array task.
fn shard_from_env(shards: Option<u64>) -> anyhow::Result<Shard> {
    let var = |name: &str| -> anyhow::Result<Option<u64>> {
        std::env::var(name)
            .ok()
            .map(|v| {
                v.trim()
                    .parse::<u64>()
                    .with_context(|| format!("--shard-from-env: {name}={v} is not an integer"))
            })
            .transpose()
    };
    let (index, origin) = if let Some(k) = var("JOB_COMPLETION_INDEX")? {
        (k, "JOB_COMPLETION_INDEX")
    } else if let Some(k) = var("SLURM_ARRAY_TASK_ID")? {
        let min = var("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
        let Some(k) = k.checked_sub(min) else {
            bail!("--shard-from-env: SLURM_ARRAY_TASK_ID {k} is below SLURM_ARRAY_TASK_MIN {min}");
        };
        (k, "SLURM_ARRAY_TASK_ID")
    } else {
        bail!("--shard-from-env: neither JOB_COMPLETION_INDEX nor SLURM_ARRAY_TASK_ID is set");
    };
    let count = match shards {
        Some(n) => n,
        None => var("SLURM_ARRAY_TASK_COUNT")?.with_context(|| {
            "--shard-from-env: pass --shards N (or run in a Slurm array, which sets \
             SLURM_ARRAY_TASK_COUNT)"
        })?,
    };
    shard_checked(index, count, &format!("--shard-from-env ({origin})"))
}

fn parse_backend(text: &str) -> anyhow::Result<BackendChoice> {
    text.parse()
        .map_err(|e: String| anyhow::anyhow!("--backend: {e}"))
}

/// The library a new run's flags ask for, if any (nothing is read yet).
pub fn library_spec(
    args: &GenerateArgs,
    category: Category,
) -> anyhow::Result<Option<LibrarySpec>> {
    let Some(dir) = &args.models else {
        return Ok(None);
    };
    let up = super::args::parse_axis("up", &args.up)?;
    let front = super::args::parse_axis("front", &args.front)?;
    if up.is_some() || front.is_some() {
        AxisConvention {
            up: up.unwrap_or(AxisConvention::CANONICAL.up),
            front: front.unwrap_or(AxisConvention::CANONICAL.front),
        }
        .canonical_from_source()
        .context("--up/--front")?;
    }
    if let Some(unit_m) = args.unit_m
        && !(unit_m.is_finite() && unit_m > 0.0)
    {
        bail!("--unit-m must be positive (got {unit_m})");
    }
    Ok(Some(LibrarySpec {
        dir: dir.clone(),
        category,
        up,
        front,
        scale_from: match args.scale_from.unwrap_or(ScaleFromArg::Auto) {
            ScaleFromArg::Auto => ScaleFrom::Auto,
            ScaleFromArg::Catalog => ScaleFrom::Catalog,
            ScaleFromArg::Prior => ScaleFrom::Prior,
            ScaleFromArg::File => ScaleFrom::File,
        },
        unit_m: args.unit_m,
        on_bad_model: match args.on_bad_model.unwrap_or(OnBadModelArg::Fail) {
            OnBadModelArg::Fail => OnBadModel::Fail,
            OnBadModelArg::Skip => OnBadModel::Skip,
        },
        weights: args
            .model_weights
            .clone()
            .map_or(ModelWeights::Uniform, ModelWeights::File),
    }))
}

/// A run's configuration and what is still to be loaded into it.
struct Plan {
    config: GenerateConfig,
    library: Option<LibrarySpec>,
    backgrounds: Option<PathBuf>,
}

/// The configuration, the library and the background directory to load into it.
fn plan(args: &GenerateArgs) -> anyhow::Result<Plan> {
    if args.resume {
        let (config, record, backgrounds_record) = resume_config(args)?;
        let backgrounds = match (backgrounds_record, &args.backgrounds) {
            (Some(_), Some(dir)) => Some(dir.clone()),
            (Some(record), None) => Some(PathBuf::from(record.dir)),
            (None, Some(_)) => {
                bail!("--resume --backgrounds: the run in --out has no background photos")
            }
            (None, None) => None,
        };
        let spec = record
            .map(|record| -> anyhow::Result<LibrarySpec> {
                let mut spec = LibrarySpec::from_record(&record)?;
                if let Some(dir) = &args.models {
                    spec.dir = dir.clone();
                }
                Ok(spec)
            })
            .transpose()?;
        if spec.is_none() && args.models.is_some() {
            bail!("--resume --models: the run in --out draws procedural models, not a library");
        }
        let mut config = config;
        if let Some(dir) = &args.environments {
            if config.scene.lighting().environment != crate::scene::LightEnvironment::Maps {
                bail!("--resume --environments: the run in --out has no environment maps");
            }
            let dir = dir
                .to_str()
                .with_context(|| format!("--environments {}: not UTF-8", dir.display()))?;
            config.scene = config.scene.with_environments(dir);
        }
        if let Some(dir) = &args.distractor_models {
            if !config.scene.distractors().draws_files() {
                bail!("--resume --distractor-models: the run in --out has no file distractors");
            }
            let dir = dir
                .to_str()
                .with_context(|| format!("--distractor-models {}: not UTF-8", dir.display()))?;
            config.scene = config.scene.with_distractor_files(dir);
        }
        return Ok(Plan {
            config,
            library: spec,
            backgrounds,
        });
    }
    let n = args
        .n
        .as_deref()
        .map(|text| parse_count("--n", text))
        .transpose()?
        .unwrap_or(DEFAULT_N);
    if n > MAX_SAMPLES {
        bail!("--n {n}: at most {MAX_SAMPLES} samples per run");
    }
    if args.threads == Some(0) {
        bail!("--threads 0: at least one encoder thread is needed");
    }
    let backend = parse_backend(&args.backend)?;
    let exr_compression: ExrCompression = args
        .exr_compression
        .as_deref()
        .map(str::parse)
        .transpose()
        .map_err(|e: String| anyhow::anyhow!("--exr-compression: {e}"))?
        .unwrap_or_default();
    let shard = match (&args.shard, args.shard_from_env) {
        (Some(text), _) => Some(parse_shard(text)?),
        (None, true) => Some(shard_from_env(args.shards)?),
        (None, false) => None,
    };
    let format = output_format(args.format, &args.shard_size)?;
    if let Some(shard) = shard {
        match format {
            OutputFormat::Directory if shard.range(n).is_empty() => bail!(
                "shard {}/{}: a run of {n} samples leaves this shard empty; use at most {n} shards",
                shard.index,
                shard.count
            ),
            OutputFormat::Webdataset { shard_size }
                if shard.range(shard_count(n, shard_size)).is_empty() =>
            {
                let tars = shard_count(n, shard_size);
                bail!(
                    "shard {}/{}: a run of {n} samples in {tars} .tar shards of {shard_size} \
                     leaves this shard empty (each process renders whole .tar shards); use at \
                     most {tars} shards or a smaller --shard-size",
                    shard.index,
                    shard.count
                )
            }
            _ => {}
        }
    }
    let scene = resolve_scene(args)?;
    if args.distractor_models.is_some() && !scene.distractors().draws_files() {
        bail!(
            "--distractor-models: the scene draws no distractors from files; set \
             distractors.files > 0 and distractors.max > 0 in [distractors]"
        );
    }
    let spec = library_spec(args, scene.objects().category)?;
    if spec.is_some() && !scene.objects().mix.is_empty() {
        bail!(
            "--models gives the models of one category ({}); the scene's [objects.mix] mixes \
             procedural categories and cannot be combined with it",
            scene.objects().category
        );
    }
    let out_dir = args.out.clone().unwrap_or_else(|| {
        let root = Path::new(DEFAULT_OUTPUT_ROOT).join(scene.objects().category.name());
        match shard {
            Some(s) => root.join(format!("shard-{:04}-of-{:04}", s.index, s.count)),
            None => root,
        }
    });
    let seed = args
        .seed
        .as_deref()
        .map(parse_seed)
        .transpose()?
        .unwrap_or(0);
    let mut config = GenerateConfig::new(scene, n, seed, out_dir);
    config.backend = backend;
    config.exr_compression = exr_compression;
    config.lf_precision = args
        .lf_precision
        .as_deref()
        .map(str::parse)
        .transpose()
        .map_err(|e: String| anyhow::anyhow!("--lf-precision: {e}"))?
        .unwrap_or_default();
    config.lf_crop = args.lf_crop;
    config.encoder_threads = args.threads;
    config.shard = shard;
    config.format = format;
    config.overwrite = args.overwrite;
    config.model_cache_bytes = args.model_cache_mb * 1024 * 1024;
    Ok(Plan {
        config,
        library: spec,
        backgrounds: args.backgrounds.clone(),
    })
}

/// Checks the flags of a new run as `synth generate` does (the scene file read and validated,
/// the flags parsed), without loading models or photos and without touching `--out`.
pub fn check(args: &GenerateArgs) -> anyhow::Result<()> {
    plan(args).map(|_| ())
}

/// The configuration `synth generate` runs with these flags, its model library and background
/// photos loaded, for callers that render samples in memory: the same checks and messages,
/// but `--out` is neither checked nor touched.
pub fn configure(args: &GenerateArgs) -> anyhow::Result<GenerateConfig> {
    let Plan {
        mut config,
        library,
        backgrounds,
    } = plan(args)?;
    if let Some(spec) = &library {
        load_library(&mut config, spec)?;
    }
    if let Some(dir) = &backgrounds {
        load_backgrounds(&mut config, dir)?;
    }
    load_distractor_files(&mut config)?;
    Ok(config)
}

/// Loads the library `spec` names into `config`; prints one line per bad file skipped.
pub fn load_library(config: &mut GenerateConfig, spec: &LibrarySpec) -> anyhow::Result<()> {
    let library = RunLibrary::load(spec, config.model_cache_bytes)
        .with_context(|| format!("--models {}", spec.dir.display()))?;
    for skipped in &library.record().skipped {
        eprintln!(
            "synth: skipped bad model {}: {}",
            skipped.source, skipped.error
        );
    }
    config.models = ModelSource::Library(std::sync::Arc::new(library));
    Ok(())
}

/// Opens the environment maps of a scene with `lighting.environment = "maps"` (every map
/// decoded and prefiltered) into `config`.
pub fn load_environments(config: &mut GenerateConfig) -> anyhow::Result<()> {
    let lighting = config.scene.lighting();
    if lighting.environment != crate::scene::LightEnvironment::Maps {
        return Ok(());
    }
    if lighting.environments.is_empty() {
        bail!("{}", GenerateError::NoEnvironmentMaps);
    }
    let dir = PathBuf::from(&lighting.environments);
    // The specular chain only where a material reads it (PBR shading).
    let specular = config.scene.render().shading == crate::scene::ShadingModel::Pbr;
    let maps = EnvironmentMaps::open(&dir, DEFAULT_ENVIRONMENT_CACHE_MAPS, specular)
        .with_context(|| format!("environment maps {}", dir.display()))?;
    config.environments = Some(Arc::new(maps));
    Ok(())
}

/// Loads the distractor model files of a scene with `distractors.files > 0` (every file
/// loaded) into `config`.
pub fn load_distractor_files(config: &mut GenerateConfig) -> anyhow::Result<()> {
    let distractors = config.scene.distractors();
    if !distractors.draws_files() {
        return Ok(());
    }
    if distractors.files_dir.is_empty() {
        bail!("{}", GenerateError::NoDistractorFiles);
    }
    let dir = PathBuf::from(&distractors.files_dir);
    let files = DistractorFiles::open(&dir)?;
    config.distractor_files = Some(Arc::new(files));
    Ok(())
}

/// Opens the background photos under `dir` (every file's header is read) into `config`.
pub fn load_backgrounds(config: &mut GenerateConfig, dir: &Path) -> anyhow::Result<()> {
    let photos = BackgroundPhotos::open(dir, DEFAULT_BACKGROUND_CACHE_BYTES)
        .with_context(|| format!("--backgrounds {}", dir.display()))?;
    config.backgrounds = Some(Arc::new(photos));
    Ok(())
}

/// The configuration of the interrupted run in --out, from its manifest, its library and its
/// background photos.
fn resume_config(
    args: &GenerateArgs,
) -> anyhow::Result<(GenerateConfig, Option<LibraryRecord>, Option<FileSetRecord>)> {
    let Some(out_dir) = args.out.clone() else {
        bail!("--resume needs --out DIR, the dataset to continue");
    };
    check_not_dangling(&out_dir)?;
    let path = out_dir.join(MANIFEST_FILE);
    let manifest = read_manifest(&out_dir).map_err(|e| match e {
        DatasetError::BadManifest { source, .. } => anyhow::Error::new(source).context(format!(
            "--resume: {}: not a synth manifest",
            path.display()
        )),
        DatasetError::NotADataset { .. } => anyhow!(
            "--resume: {}: cannot read the run's manifest: no such file",
            path.display()
        ),
        other => anyhow::Error::new(other).context(format!(
            "--resume: {}: cannot read the run's manifest",
            path.display()
        )),
    })?;
    let mut config = GenerateConfig::from_manifest(&manifest, out_dir).context("--resume")?;
    config.backend = parse_backend(&args.backend)?;
    config.encoder_threads = args.threads;
    config.model_cache_bytes = args.model_cache_mb * 1024 * 1024;
    let differences = resume_differences(args, &manifest)?;
    if !differences.is_empty() {
        let list: Vec<String> = differences
            .iter()
            .map(|d| format!("{} (manifest {}, given {})", d.flag, d.manifest, d.given))
            .collect();
        bail!(
            "--resume: {}: the run was begun with other settings: {}; drop these flags or \
             give the run's values",
            path.display(),
            list.join(", ")
        );
    }
    Ok((config, manifest.library, manifest.backgrounds))
}

/// A flag of a resumed run whose value differs from the run's manifest.
struct Difference {
    flag: &'static str,
    manifest: String,
    given: String,
}

/// A value as the manifest spells it (`"rle"`, `"f16"`).
fn spelled(value: &impl serde::Serialize) -> String {
    match serde_json::to_value(value) {
        Ok(serde_json::Value::String(s)) => s,
        Ok(other) => other.to_string(),
        Err(_) => "?".to_owned(),
    }
}

/// The first place two JSON values differ: (dotted key, left value, right value).
fn first_difference(
    key: &str,
    a: &serde_json::Value,
    b: &serde_json::Value,
) -> Option<(String, String, String)> {
    use serde_json::Value;
    let join = |k: &str| {
        if key.is_empty() {
            k.to_owned()
        } else {
            format!("{key}.{k}")
        }
    };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            keys.into_iter().find_map(|k| {
                let null = Value::Null;
                first_difference(
                    &join(k),
                    x.get(k).unwrap_or(&null),
                    y.get(k).unwrap_or(&null),
                )
            })
        }
        _ if a == b => None,
        _ => Some((key.to_owned(), a.to_string(), b.to_string())),
    }
}

/// The run-defining flags given with --resume that differ from the run's manifest. A flag
/// equal to the manifest's value is accepted, so a scheduler may rerun one fixed command line
/// with --resume added.
fn resume_differences(args: &GenerateArgs, manifest: &Manifest) -> anyhow::Result<Vec<Difference>> {
    if args.overwrite {
        bail!("--resume continues the run in --out; --overwrite would replace it: give one");
    }
    let mut out = Vec::new();
    let mut differ = |flag: &'static str, manifest: String, given: String| {
        if manifest != given {
            out.push(Difference {
                flag,
                manifest,
                given,
            });
        }
    };
    if let Some(text) = &args.n {
        differ(
            "--n",
            manifest.n.to_string(),
            parse_count("--n", text)?.to_string(),
        );
    }
    if let Some(text) = &args.seed {
        differ(
            "--seed",
            manifest.seed.to_string(),
            parse_seed(text)?.to_string(),
        );
    }
    let recorded_scene: SceneSpec =
        serde_json::from_value(manifest.scene.clone()).context("--resume: the manifest's scene")?;
    if let Some(path) = &args.scene {
        let mut given = serde_json::to_value(resolve_scene(args)?)?;
        // The maps' and the distractor models' folders may move between runs; the checks of
        // their files compare them.
        if args.environments.is_some()
            && let (Some(then), Some(now)) = (
                manifest.scene.pointer("/lighting/environments"),
                given.pointer_mut("/lighting/environments"),
            )
        {
            *now = then.clone();
        }
        if args.distractor_models.is_some()
            && let (Some(then), Some(now)) = (
                manifest.scene.pointer("/distractors/files_dir"),
                given.pointer_mut("/distractors/files_dir"),
            )
        {
            *now = then.clone();
        }
        if let Some((key, then, now)) = first_difference("", &manifest.scene, &given) {
            differ(
                "--scene",
                format!("{key} = {then}"),
                format!("{key} = {now} in {}", path.display()),
            );
        }
    } else {
        if let Some(text) = &args.category {
            let category: Category = text.parse()?;
            differ(
                "--category",
                recorded_scene.objects().category.to_string(),
                category.to_string(),
            );
        }
        if let Some(text) = &args.size {
            let (width, height) = parse_size(text)?;
            let image = recorded_scene.image();
            differ(
                "--size",
                format!("{}x{}", image.width, image.height),
                format!("{width}x{height}"),
            );
        }
        if let Some(text) = &args.objects {
            let (min, max) = parse_objects(text)?;
            let objects = recorded_scene.objects();
            differ(
                "--objects",
                format!("{}..{}", objects.min, objects.max),
                format!("{min}..{max}"),
            );
        }
    }
    if let Some(text) = &args.exr_compression {
        let given: ExrCompression = text
            .parse()
            .map_err(|e: String| anyhow::anyhow!("--exr-compression: {e}"))?;
        differ(
            "--exr-compression",
            spelled(&manifest.exr_compression),
            spelled(&given),
        );
    }
    if let Some(text) = &args.lf_precision {
        let given: crate::dataset::exr::LfPrecision = text
            .parse()
            .map_err(|e: String| anyhow::anyhow!("--lf-precision: {e}"))?;
        differ(
            "--lf-precision",
            spelled(&manifest.lf_precision),
            spelled(&given),
        );
    }
    if args.lf_crop {
        differ("--lf-crop", manifest.lf_crop.to_string(), true.to_string());
    }
    if args.format.is_some() || args.shard_size.is_some() {
        let recorded = manifest
            .webdataset
            .as_ref()
            .map_or(OutputFormat::Directory, |w| OutputFormat::Webdataset {
                shard_size: w.shard_size,
            });
        // --shard-size alone keeps the run's format.
        let format = args.format.or(match recorded {
            OutputFormat::Webdataset { .. } => Some(OutputFormatArg::Webdataset),
            OutputFormat::Directory => None,
        });
        let given = output_format(format, &args.shard_size)?;
        differ("--format", format_words(recorded), format_words(given));
    }
    let shard = match (&args.shard, args.shard_from_env) {
        (Some(text), _) => Some(parse_shard(text)?),
        (None, true) => Some(shard_from_env(args.shards)?),
        (None, false) => None,
    };
    if let Some(shard) = shard {
        differ(
            "--shard",
            manifest
                .shard
                .map_or("none".to_owned(), |s| format!("{}/{}", s.index, s.count)),
            format!("{}/{}", shard.index, shard.count),
        );
    }
    let loader_given = args.up.is_some()
        || args.front.is_some()
        || args.scale_from.is_some()
        || args.unit_m.is_some()
        || args.on_bad_model.is_some()
        || args.model_weights.is_some();
    match (&manifest.library, loader_given) {
        (_, false) => {}
        (None, true) => bail!(
            "--resume: the run draws procedural models; drop the model-loading flags (--up, \
             --front, --scale-from, --unit-m, --on-bad-model, --model-weights)"
        ),
        (Some(record), true) => {
            let recorded = LibrarySpec::from_record(record)?;
            if let Some(given) = library_spec(args, record.category)? {
                let axis = |a: Option<crate::mesh::normalise::Axis>| {
                    a.map_or("unset".to_owned(), |a| spelled(&a))
                };
                if args.up.is_some() {
                    differ("--up", axis(recorded.up), axis(given.up));
                }
                if args.front.is_some() {
                    differ("--front", axis(recorded.front), axis(given.front));
                }
                if args.scale_from.is_some() {
                    differ(
                        "--scale-from",
                        format!("{:?}", recorded.scale_from).to_lowercase(),
                        format!("{:?}", given.scale_from).to_lowercase(),
                    );
                }
                if args.unit_m.is_some() {
                    differ(
                        "--unit-m",
                        format!("{:?}", recorded.unit_m),
                        format!("{:?}", given.unit_m),
                    );
                }
                if args.on_bad_model.is_some() {
                    differ(
                        "--on-bad-model",
                        format!("{:?}", recorded.on_bad_model).to_lowercase(),
                        format!("{:?}", given.on_bad_model).to_lowercase(),
                    );
                }
                if let Some(file) = &args.model_weights {
                    differ(
                        "--model-weights",
                        record
                            .weights_file
                            .clone()
                            .unwrap_or_else(|| "none".to_owned()),
                        file.to_string_lossy().into_owned(),
                    );
                }
            }
        }
    }
    Ok(out)
}

/// The one-line summary printed at the end of a run.
pub fn summary_line(summary: &GenerateSummary, out: &Path) -> String {
    let seconds = summary.elapsed.as_secs_f64();
    let rate = if seconds > 0.0 {
        summary.samples as f64 / seconds
    } else {
        0.0
    };
    let resumed = if summary.resumed_from > 0 {
        format!(" after {} found done", summary.resumed_from)
    } else {
        String::new()
    };
    let library = if summary.library_models > 0 {
        let skipped = match summary.skipped_models {
            0 => String::new(),
            1 => ", 1 bad file skipped".to_owned(),
            k => format!(", {k} bad files skipped"),
        };
        let models = match summary.library_models {
            1 => "1 library model".to_owned(),
            k => format!("{k} library models"),
        };
        format!(" from {models}{skipped}")
    } else {
        String::new()
    };
    let rss = summary
        .peak_rss_bytes
        .map(|b| format!(", peak RSS {:.0} MB", b as f64 / 1e6))
        .unwrap_or_default();
    format!(
        "synth: wrote {} samples{resumed}{library} to {} in {seconds:.1} s ({rate:.1} samples/s, {:.1} MB{rss}) on {}",
        summary.samples,
        out.display(),
        summary.bytes_written as f64 / 1e6,
        summary.adapter
    )
}

/// Runs `synth generate`.
pub fn run(args: GenerateArgs) -> anyhow::Result<ExitCode> {
    let Plan {
        mut config,
        library,
        backgrounds,
    } = plan(&args)?;
    // The library and the background photos are loaded and checked before the output
    // directory is touched: a bad model under the default policy, or an unreadable photo,
    // leaves everything as it was.
    if let Some(spec) = &library {
        load_library(&mut config, spec)?;
    }
    if let Some(dir) = &backgrounds {
        if config.resume && args.backgrounds.is_none() {
            load_backgrounds(&mut config, dir).context(
                "--resume: the run's background photos (pass --backgrounds DIR if they moved)",
            )?;
        } else {
            load_backgrounds(&mut config, dir)?;
        }
    }
    if config.resume && args.environments.is_none() {
        load_environments(&mut config).context(
            "--resume: the run's environment maps (pass --environments DIR if they moved)",
        )?;
    } else {
        load_environments(&mut config)?;
    }
    if config.resume && args.distractor_models.is_none() {
        load_distractor_files(&mut config).context(
            "--resume: the run's distractor model files (pass --distractor-models DIR if they \
             moved)",
        )?;
    } else {
        load_distractor_files(&mut config)?;
    }
    if config.resume {
        check_not_dangling(&config.out_dir)?;
    } else {
        check_out_dir(&config.out_dir, args.overwrite)?;
    }
    let cancel = Arc::new(AtomicBool::new(false));
    {
        let cancel = Arc::clone(&cancel);
        // SIGINT / SIGTERM: finish the samples in flight, then stop with a resumable dataset.
        // Failing to install the handler (another one exists) only loses that convenience.
        let _ = ctrlc::set_handler(move || cancel.store(true, Ordering::SeqCst));
    }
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
    let summary = generate(&config, &progress, &cancel).map_err(|e| {
        let out = config.out_dir.display();
        let resumable = config.out_dir.join(MANIFEST_FILE).exists()
            && !matches!(e, GenerateError::Lock(_) | GenerateError::Overwrite(_));
        let context = if resumable {
            format!("generate into {out} (the dataset is resumable: synth generate --resume --out {out})")
        } else {
            format!("generate into {out}")
        };
        anyhow::Error::new(e).context(context)
    })?;
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    if !args.quiet {
        eprintln!("{}", summary_line(&summary, &config.out_dir));
    }
    if summary.interrupted {
        eprintln!(
            "synth: interrupted; continue with: synth generate --resume --out {}",
            config.out_dir.display()
        );
        return Ok(ExitCode::from(EXIT_INTERRUPTED));
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_counts_library_models_in_words() {
        let mut summary = GenerateSummary {
            samples: 3,
            library_models: 1,
            adapter: "llvmpipe".into(),
            ..GenerateSummary::default()
        };
        let line = summary_line(&summary, Path::new("out"));
        assert!(line.contains(" from 1 library model to out "), "{line}");
        summary.library_models = 2;
        summary.skipped_models = 1;
        let line = summary_line(&summary, Path::new("out"));
        assert!(
            line.contains(" from 2 library models, 1 bad file skipped to out "),
            "{line}"
        );
    }

    #[test]
    fn counts_and_seeds_say_what_they_must_be() {
        assert_eq!(parse_count("--n", "12").expect("12"), 12);
        for bad in ["-5", "1.5", "", "x"] {
            let err = parse_count("--n", bad).expect_err(bad).to_string();
            assert!(err.contains("must be a positive integer"), "{err}");
        }
        assert!(parse_seed("-1").is_err());
        assert_eq!(parse_seed(" 7 ").expect("7"), 7);
    }
}
