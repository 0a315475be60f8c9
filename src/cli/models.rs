//! `synth models`: the built-in procedural model families, exported for inspection, and
//! real model files inspected the way the generator will load them.
//!
//! `synth models inspect PATH` loads a model file or a directory of them through
//! [`crate::mesh::library`] and prints what synth will use: triangles, materials, textures
//! found and missing, extents before and after normalisation, the scale and where it came
//! from, and warnings.
//!
//! `synth models export` writes models `0..n` of a category's model pool for a run seed, so a
//! dataset generated with `--seed S` uses exactly the models `models export --seed S` writes.
//! Files are written into a staging directory inside the output directory and moved into place
//! only once every model is written: a failed export leaves no partial files.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context as _, bail};
use rayon::prelude::*;

use super::args::{OnBadModelArg, QuietArg, ScaleFromArg, parse_axis, print};
use crate::category::Category;
use crate::mesh::glb::{GlbMetadata, write_glb};
use crate::mesh::library::{
    self, LibraryOptions, LoadOptions, ModelLibrary, ModelReport, OnBadModel, ScaleFrom,
};
use crate::mesh::normalise::{AxisConvention, SizePrior};
use crate::mesh::obj::write_obj;
use crate::procedural::{self, ProceduralModel};

/// The run seed when `--seed` is not given.
pub const DEFAULT_RUN_SEED: u64 = 0;
/// Most models one export writes.
pub const MAX_EXPORT_MODELS: u64 = 100_000;
/// Default output root; models go to `<root>/<category>/`.
const DEFAULT_OUT_ROOT: &str = "generated/models";

/// Arguments of `synth models`.
#[derive(Debug, clap::Args)]
pub struct ModelsArgs {
    /// What to do with the models.
    #[command(subcommand)]
    pub command: ModelsCommand,
}

/// The `synth models` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum ModelsCommand {
    /// Write procedural models of one category as OBJ (+ MTL) or GLB files, named
    /// `<category>-<index>` (e.g. chair-0007.obj), for inspection in any viewer.
    Export(ExportArgs),
    /// Load an OBJ, glTF or GLB file, or every model file under a directory, and print what
    /// synth will use: triangles, materials, textures, extents before and after
    /// normalisation, scale, warnings.
    Inspect(InspectArgs),
}

/// Arguments of `synth models inspect`.
#[derive(Debug, clap::Args)]
pub struct InspectArgs {
    /// A model file (.obj, .gltf, .glb) or a directory searched recursively.
    pub path: PathBuf,
    /// The files' up axis (+x, -x, +y, -y, +z, -z) [default: the catalog's, else +y].
    #[arg(long, allow_hyphen_values = true)]
    pub up: Option<String>,
    /// The axis the files' fronts face [default: the catalog's, else +z].
    #[arg(long, allow_hyphen_values = true)]
    pub front: Option<String>,
    /// Where the real-world scale comes from.
    #[arg(long, value_enum, default_value_t = ScaleFromArg::Auto)]
    pub scale_from: ScaleFromArg,
    /// Metres per file unit, for --scale-from file and prior [default: the catalog's, else 1].
    #[arg(long)]
    pub unit_m: Option<f64>,
    /// Only models of this category (a directory's catalog lists categories); also sets the
    /// size prior.
    #[arg(long)]
    pub category: Option<String>,
    /// What to do with a file that fails to load.
    #[arg(long, value_enum, default_value_t = OnBadModelArg::Fail)]
    pub on_bad_model: OnBadModelArg,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// File formats of `synth models export`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// Wavefront OBJ with an MTL material library next to each model.
    Obj,
    /// glTF 2.0 binary, one self-contained file per model.
    Glb,
}

impl ExportFormat {
    fn extensions(self) -> &'static [&'static str] {
        match self {
            ExportFormat::Obj => &["obj", "mtl"],
            ExportFormat::Glb => &["glb"],
        }
    }

    fn label(self) -> &'static str {
        match self {
            ExportFormat::Obj => "OBJ + MTL",
            ExportFormat::Glb => "GLB",
        }
    }
}

/// Arguments of `synth models export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// Category: chair, table, sofa, bed or car.
    #[arg(long)]
    pub category: String,
    /// Number of models to write: pool indices 0 to n-1.
    #[arg(long, default_value_t = 20)]
    pub n: u64,
    /// Output directory, created if missing [default: generated/models/CATEGORY].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// File format.
    #[arg(long, value_enum, default_value_t = ExportFormat::Obj)]
    pub format: ExportFormat,
    /// Run seed: model k is model k of the model pool of a dataset generated with this seed.
    #[arg(long, default_value_t = DEFAULT_RUN_SEED)]
    pub seed: u64,
    /// Replace model files that already exist in the output directory.
    #[arg(long)]
    pub overwrite: bool,
    /// `-q/--quiet`.
    #[command(flatten)]
    pub quiet: QuietArg,
}

/// Runs `synth models`.
pub fn run(args: ModelsArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        ModelsCommand::Export(args) => export(args),
        ModelsCommand::Inspect(args) => inspect(&args),
    }
}

/// What one written model amounts to.
struct Written {
    triangles: usize,
    bytes: u64,
}

/// Validated `export` arguments.
struct ExportPlan {
    category: Category,
    n: u64,
    out: PathBuf,
    format: ExportFormat,
    seed: u64,
}

impl ExportPlan {
    fn from_args(args: &ExportArgs) -> anyhow::Result<Self> {
        let category: Category = args.category.parse()?;
        if args.n == 0 {
            bail!("--n must be at least 1 (got 0)");
        }
        if args.n > MAX_EXPORT_MODELS {
            bail!("--n must be at most {MAX_EXPORT_MODELS} (got {})", args.n);
        }
        let out = args
            .out
            .clone()
            .unwrap_or_else(|| Path::new(DEFAULT_OUT_ROOT).join(category.name()));
        Ok(Self {
            category,
            n: args.n,
            out,
            format: args.format,
            seed: args.seed,
        })
    }

    /// The file names model `index` is written to.
    fn file_names(&self, index: u64) -> Vec<String> {
        let id = procedural::model_id(self.category, index);
        self.format
            .extensions()
            .iter()
            .map(|ext| format!("{id}.{ext}"))
            .collect()
    }
}

/// The first ancestor of `path` (itself included) that does not exist: what creating `path`
/// creates, and what to remove if the export fails.
fn first_missing_ancestor(path: &Path) -> Option<PathBuf> {
    let mut missing = None;
    let mut current = Some(path);
    while let Some(p) = current {
        if p.as_os_str().is_empty() || p.exists() {
            break;
        }
        missing = Some(p.to_owned());
        current = p.parent();
    }
    missing
}

/// The comment heading each exported file: what the model is and how to get it again.
fn describe(model: &ProceduralModel, id: &str, run_seed: u64, index: u64) -> String {
    let dims = model.mesh.dims();
    let parameters: Vec<String> = model
        .parameters
        .iter()
        .map(|(name, value)| format!("{name}={value:.4}"))
        .collect();
    format!(
        "synth {} procedural model {id}\n\
         variant {}\n\
         run seed {run_seed}, pool index {index}, model seed {}\n\
         dims_m {:.4} {:.4} {:.4}; triangles {}\n\
         object frame: metres, origin at the box centre, +y up, front towards +z\n\
         parameters {}",
        env!("CARGO_PKG_VERSION"),
        model.variant,
        model.seed,
        dims.x,
        dims.y,
        dims.z,
        model.mesh.triangle_count(),
        parameters.join(" ")
    )
}

/// Writes model `index` into `dir`.
fn write_model(plan: &ExportPlan, dir: &Path, index: u64) -> anyhow::Result<Written> {
    let model = procedural::pool_model(plan.category, plan.seed, index);
    let id = procedural::model_id(plan.category, index);
    let comment = describe(&model, &id, plan.seed, index);
    let bytes = match plan.format {
        ExportFormat::Obj => {
            write_obj(&model.mesh, &dir.join(format!("{id}.obj")), &comment)?.bytes
        }
        ExportFormat::Glb => {
            let metadata = GlbMetadata {
                node_name: id.clone(),
                mesh_name: model.variant.clone(),
                extras: Some(serde_json::json!({
                    "source": procedural::SOURCE,
                    "variant": model.variant,
                    "run_seed": plan.seed,
                    "pool_index": index,
                    "model_seed": model.seed,
                    "parameters": model.parameters,
                })),
            };
            write_glb(&model.mesh, &dir.join(format!("{id}.glb")), &metadata)?
        }
    };
    Ok(Written {
        triangles: model.mesh.triangle_count(),
        bytes,
    })
}

/// Writes every model into the staging directory, then moves the files into `plan.out`.
fn write_all(plan: &ExportPlan, staging: &Path, quiet: bool) -> anyhow::Result<Written> {
    fs::create_dir(staging).with_context(|| format!("cannot write to {}", plan.out.display()))?;
    let progress = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(plan.n)
    };
    progress.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} models  {per_sec}  eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let written: Vec<Written> = (0..plan.n)
        .into_par_iter()
        .map(|index| {
            let w = write_model(plan, staging, index);
            progress.inc(1);
            w
        })
        .collect::<anyhow::Result<_>>()?;
    progress.finish_and_clear();

    let mut moved: Vec<PathBuf> = Vec::new();
    for index in 0..plan.n {
        for name in plan.file_names(index) {
            let target = plan.out.join(&name);
            if let Err(e) = fs::rename(staging.join(&name), &target) {
                for path in &moved {
                    let _ = fs::remove_file(path);
                }
                return Err(e).with_context(|| {
                    format!("cannot move {name} into place at {}", target.display())
                });
            }
            moved.push(target);
        }
    }
    Ok(Written {
        triangles: written.iter().map(|w| w.triangles).sum(),
        bytes: written.iter().map(|w| w.bytes).sum(),
    })
}

/// `synth models export`.
fn export(args: ExportArgs) -> anyhow::Result<ExitCode> {
    let plan = ExportPlan::from_args(&args)?;
    if plan.out.exists() && !plan.out.is_dir() {
        bail!(
            "output {} exists and is not a directory",
            plan.out.display()
        );
    }
    if !args.overwrite {
        for index in 0..plan.n {
            for name in plan.file_names(index) {
                let path = plan.out.join(name);
                if path.exists() {
                    bail!(
                        "{} already exists (pass --overwrite to replace it)",
                        path.display()
                    );
                }
            }
        }
    }
    let created = first_missing_ancestor(&plan.out);
    fs::create_dir_all(&plan.out)
        .with_context(|| format!("cannot create output directory {}", plan.out.display()))?;

    let start = Instant::now();
    let staging = plan
        .out
        .join(format!(".synth-export-{}", std::process::id()));
    let result = write_all(&plan, &staging, args.quiet.quiet);
    let _ = fs::remove_dir_all(&staging);
    let written = match result {
        Ok(w) => w,
        Err(e) => {
            if let Some(dir) = created {
                let _ = fs::remove_dir_all(dir);
            }
            return Err(e);
        }
    };
    let seconds = start.elapsed().as_secs_f64();
    if !args.quiet.quiet {
        print(format_args!(
            "wrote {} {} models ({}) to {}: {} triangles, {:.1} MB in {:.2} s ({:.0} models/s)\n",
            plan.n,
            plan.category,
            plan.format.label(),
            plan.out.display(),
            written.triangles,
            written.bytes as f64 / 1e6,
            seconds,
            plan.n as f64 / seconds.max(1e-9)
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Load options from `inspect` flags.
fn load_options(args: &InspectArgs, category: Option<Category>) -> anyhow::Result<LoadOptions> {
    let up = parse_axis("up", &args.up)?;
    let front = parse_axis("front", &args.front)?;
    let axes = match (up, front) {
        (None, None) => None,
        (up, front) => {
            let axes = AxisConvention {
                up: up.unwrap_or(AxisConvention::CANONICAL.up),
                front: front.unwrap_or(AxisConvention::CANONICAL.front),
            };
            axes.canonical_from_source()?;
            Some(axes)
        }
    };
    if let Some(unit_m) = args.unit_m
        && !(unit_m.is_finite() && unit_m > 0.0)
    {
        bail!("--unit-m must be positive (got {unit_m})");
    }
    let scale_from = match args.scale_from {
        ScaleFromArg::Auto => ScaleFrom::Auto,
        ScaleFromArg::Catalog => ScaleFrom::Catalog,
        ScaleFromArg::Prior => ScaleFrom::Prior,
        ScaleFromArg::File => ScaleFrom::File,
    };
    if scale_from == ScaleFrom::Prior && category.is_none() {
        bail!("--scale-from prior needs --category (the prior is the category's size range)");
    }
    Ok(LoadOptions {
        axes,
        scale_from,
        unit_m: args.unit_m,
        size_prior: category.map(|c| SizePrior::from(procedural::dims_range(c))),
        ..LoadOptions::default()
    })
}

fn fmt_dims(d: [f64; 3]) -> String {
    format!("{:.4} x {:.4} x {:.4}", d[0], d[1], d[2])
}

fn fmt_list(items: &[String]) -> String {
    if items.is_empty() {
        "none".to_owned()
    } else {
        items.join(", ")
    }
}

/// The text block `inspect` prints for one model.
fn describe_report(id: &str, report: &ModelReport) -> String {
    let mut out = format!(
        "{id} ({})\n  triangles {}, vertices {}, materials {}, normals {}\n",
        report.format,
        report.triangles,
        report.vertices,
        report.materials,
        if report.normals_computed {
            "computed"
        } else {
            "from the file"
        }
    );
    if let Some(category) = &report.category {
        out += &format!("  category {category}\n");
    }
    out += &format!(
        "  textures found: {}\n  textures missing: {}\n",
        fmt_list(&report.textures_found),
        fmt_list(&report.textures_missing)
    );
    out += &format!(
        "  axes: {}\n  extents before: {} (file units and axes)\n  extents after:  {} m (x y z)\n",
        report.axes,
        fmt_dims(report.extents_before),
        fmt_dims(report.extents_after_m)
    );
    out += &format!(
        "  scale: x {:.6}, y {:.6}, z {:.6} from {}\n",
        report.scale[0], report.scale[1], report.scale[2], report.scale_source
    );
    if report.degenerate_triangles > 0 {
        out += &format!(
            "  degenerate triangles dropped: {}\n",
            report.degenerate_triangles
        );
    }
    if report.repaired_faces > 0 {
        out += &format!(
            "  faces repaired (an out-of-range texture coordinate or normal dropped): {}\n",
            report.repaired_faces
        );
    }
    for w in &report.warnings {
        out += &format!("  warning: {w}\n");
    }
    out
}

/// The JSON `inspect --json` prints.
fn library_json(library: &ModelLibrary) -> serde_json::Value {
    serde_json::json!({
        "dir": library.dir,
        "category": library.category.map(Category::name),
        "models": library.models.iter().map(|m| serde_json::json!({
            "id": m.id,
            "path": m.model.source,
            "report": m.model.report,
        })).collect::<Vec<_>>(),
        "skipped": library.skipped.iter().map(|s| serde_json::json!({
            "id": s.id,
            "path": s.error.path(),
            "error": s.error.to_string(),
        })).collect::<Vec<_>>(),
        "other_category": library.other_category,
    })
}

/// `synth models inspect`.
fn inspect(args: &InspectArgs) -> anyhow::Result<ExitCode> {
    let category: Option<Category> = args.category.as_deref().map(str::parse).transpose()?;
    let load = load_options(args, category)?;
    if !args.path.exists() {
        bail!("{} does not exist", args.path.display());
    }
    let library = if args.path.is_dir() {
        let options = LibraryOptions {
            load,
            on_bad_model: match args.on_bad_model {
                OnBadModelArg::Fail => OnBadModel::Fail,
                OnBadModelArg::Skip => OnBadModel::Skip,
            },
        };
        library::load_models(&args.path, category, &options)?
    } else {
        let model = library::load_model(&args.path, &load)?;
        let id = args
            .path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        ModelLibrary {
            dir: args.path.parent().map(Path::to_owned).unwrap_or_default(),
            category,
            models: vec![library::LibraryModel { id, model }],
            skipped: Vec::new(),
            other_category: Vec::new(),
        }
    };
    if args.json {
        print(format_args!(
            "{}\n",
            serde_json::to_string_pretty(&library_json(&library))?
        ))?;
        return Ok(ExitCode::SUCCESS);
    }
    for m in &library.models {
        print(describe_report(&m.id, &m.model.report))?;
    }
    for s in &library.skipped {
        print(format_args!("skipped {}: {}\n", s.id, s.error))?;
    }
    if args.path.is_dir() {
        print(format_args!("{}\n", library.summary()))?;
    }
    Ok(ExitCode::SUCCESS)
}
