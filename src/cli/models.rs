//! `synth models`: the built-in procedural model families, exported for inspection.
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

use crate::category::Category;
use crate::mesh::glb::{GlbMetadata, write_glb};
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
    /// Print nothing but errors.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `synth models`.
pub fn run(args: ModelsArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        ModelsCommand::Export(args) => export(args),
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
    let result = write_all(&plan, &staging, args.quiet);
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
    if !args.quiet {
        println!(
            "wrote {} {} models ({}) to {}: {} triangles, {:.1} MB in {:.2} s ({:.0} models/s)",
            plan.n,
            plan.category,
            plan.format.label(),
            plan.out.display(),
            written.triangles,
            written.bytes as f64 / 1e6,
            seconds,
            plan.n as f64 / seconds.max(1e-9)
        );
    }
    Ok(ExitCode::SUCCESS)
}
