//! `synth generate`: flags -> validated [`GenerateConfig`] -> run with a progress bar.

use std::fs;
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context as _, bail};

use crate::category::Category;
use crate::cli::models::{OnBadModelArg, ScaleFromArg};
use crate::dataset::exr::ExrCompression;
use crate::dataset::manifest::{BackgroundsRecord, LibraryRecord, Manifest};
use crate::dataset::{ANNOTATIONS_FILE, MANIFEST_FILE};
use crate::generate::{
    BackgroundPhotos, DATASET_DIRS, DEFAULT_BACKGROUND_CACHE_BYTES, DEFAULT_MODEL_CACHE_BYTES,
    GenerateConfig, GenerateSummary, LibrarySpec, ModelSource, ModelWeights, RunLibrary, Shard,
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
    /// Number of samples of the whole run (all shards) [default: 100].
    #[arg(long)]
    pub n: Option<u64>,
    /// Run seed: sample i depends only on (seed, i) [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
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
    /// Location-field sample type: f32 (exact) or f16 (half the size; reprojects within a few
    /// hundredths of a pixel) [default: f32].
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
}

fn parse_size(text: &str) -> anyhow::Result<(u32, u32)> {
    let parse = || -> Option<(u32, u32)> {
        let (w, h) = text.split_once(['x', 'X'])?;
        Some((w.trim().parse().ok()?, h.trim().parse().ok()?))
    };
    parse().with_context(|| format!("--size {text}: expected WIDTHxHEIGHT, e.g. 512x512"))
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
    let up = super::models::parse_axis("up", &args.up)?;
    let front = super::models::parse_axis("front", &args.front)?;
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

/// Validates the flags into a configuration without touching the file system; the model
/// library, if any, is loaded by [`load_library`].
pub fn config_from_args(args: &GenerateArgs) -> anyhow::Result<GenerateConfig> {
    Ok(plan(args)?.config)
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
        return Ok(Plan {
            config,
            library: spec,
            backgrounds,
        });
    }
    let n = args.n.unwrap_or(DEFAULT_N);
    if n == 0 {
        bail!("--n 0: nothing to generate; --n must be at least 1");
    }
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
    if let Some(shard) = shard
        && shard.range(n).is_empty()
    {
        bail!(
            "shard {}/{}: a run of {n} samples leaves this shard empty; use at most {n} shards",
            shard.index,
            shard.count
        );
    }
    let scene = resolve_scene(args)?;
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
    Ok(Plan {
        config: GenerateConfig {
            scene,
            n,
            seed: args.seed.unwrap_or(0),
            out_dir,
            backend,
            exr_compression,
            lf_precision: args
                .lf_precision
                .as_deref()
                .map(str::parse)
                .transpose()
                .map_err(|e: String| anyhow::anyhow!("--lf-precision: {e}"))?
                .unwrap_or_default(),
            lf_crop: args.lf_crop,
            encoder_threads: args.threads,
            shard,
            resume: false,
            model_cache_bytes: args.model_cache_mb * 1024 * 1024,
            models: ModelSource::Procedural,
            backgrounds: None,
        },
        library: spec,
        backgrounds: args.backgrounds.clone(),
    })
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
) -> anyhow::Result<(
    GenerateConfig,
    Option<LibraryRecord>,
    Option<BackgroundsRecord>,
)> {
    let given: Vec<&str> = [
        ("--category", args.category.is_some()),
        ("--n", args.n.is_some()),
        ("--seed", args.seed.is_some()),
        ("--size", args.size.is_some()),
        ("--scene", args.scene.is_some()),
        ("--objects", args.objects.is_some()),
        ("--exr-compression", args.exr_compression.is_some()),
        ("--lf-precision", args.lf_precision.is_some()),
        ("--lf-crop", args.lf_crop),
        ("--shard", args.shard.is_some() || args.shard_from_env),
        ("--overwrite", args.overwrite),
    ]
    .into_iter()
    .filter_map(|(flag, set)| set.then_some(flag))
    .collect();
    if !given.is_empty() {
        bail!(
            "--resume takes the run's settings from its manifest.json; drop {}",
            given.join(", ")
        );
    }
    let loader_flags: Vec<&str> = [
        ("--up", args.up.is_some()),
        ("--front", args.front.is_some()),
        ("--scale-from", args.scale_from.is_some()),
        ("--unit-m", args.unit_m.is_some()),
        ("--on-bad-model", args.on_bad_model.is_some()),
        ("--model-weights", args.model_weights.is_some()),
    ]
    .into_iter()
    .filter_map(|(flag, set)| set.then_some(flag))
    .collect();
    if !loader_flags.is_empty() {
        bail!(
            "--resume loads the run's model library with the options in its manifest.json; \
             drop {}",
            loader_flags.join(", ")
        );
    }
    let Some(out_dir) = args.out.clone() else {
        bail!("--resume needs --out DIR, the dataset to continue");
    };
    let path = out_dir.join(MANIFEST_FILE);
    let text = fs::read_to_string(&path).with_context(|| {
        format!(
            "--resume: {}: cannot read the run's manifest",
            path.display()
        )
    })?;
    let manifest: Manifest = serde_json::from_str(&text)
        .with_context(|| format!("--resume: {}: not a synth manifest", path.display()))?;
    let scene: SceneSpec = serde_json::from_value(manifest.scene.clone())
        .with_context(|| format!("--resume: {}: bad scene", path.display()))?;
    let origin = path.display().to_string();
    let scene = SceneSpec::from_toml_str(&scene.to_toml_string()?, &origin)?;
    Ok((
        GenerateConfig {
            scene,
            n: manifest.n,
            seed: manifest.seed,
            out_dir,
            backend: parse_backend(&args.backend)?,
            exr_compression: manifest.exr_compression,
            lf_precision: manifest.lf_precision,
            lf_crop: manifest.lf_crop,
            encoder_threads: args.threads,
            shard: manifest.shard.map(|s| Shard {
                index: s.index,
                count: s.count,
            }),
            resume: true,
            model_cache_bytes: args.model_cache_mb * 1024 * 1024,
            models: ModelSource::Procedural,
            backgrounds: None,
        },
        manifest.library,
        manifest.backgrounds,
    ))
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
        format!(" from {} library models{skipped}", summary.library_models)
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
    if !config.resume {
        prepare_out_dir(&config.out_dir, args.overwrite)?;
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
    let summary = generate(&config, &progress, &cancel).with_context(|| {
        let out = config.out_dir.display();
        if config.out_dir.join(MANIFEST_FILE).exists() {
            format!("generate into {out} (the dataset is resumable: synth generate --resume --out {out})")
        } else {
            format!("generate into {out}")
        }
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
