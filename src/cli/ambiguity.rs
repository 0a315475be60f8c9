//! `synth ambiguity --category C`: the focal ambiguity made visible. One procedural object is
//! rendered at several focal lengths, each at the distance that keeps its apparent size (a dolly
//! zoom); writes a contact sheet (renders and their differences to the reference frame), the
//! table of image and pose differences as Markdown and JSON, and prints the table.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;

use super::args::{QuietArg, parse_size, print};
use crate::category::Category;
use crate::render::{BackendChoice, Renderer};
use crate::simulate::ambiguity::{
    AmbiguityOptions, DEFAULT_APPARENT_SIZE, DEFAULT_FOCALS_MM, DEFAULT_REFERENCE_MM,
    DEFAULT_VIEW_DEG, contact_sheet, markdown_table, render_series,
};

/// Arguments of `synth ambiguity`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Writes FILE (PNG), FILE with .md and .json for the table. Exit status: 0 on success; 2 on bad\ninput or when no graphics adapter is available."
)]
pub struct AmbiguityArgs {
    /// The object category.
    #[arg(long, default_value = "chair")]
    pub category: Category,
    /// The contact sheet (PNG); default generated/ambiguity-CATEGORY.png.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Focal lengths in mm on the 32 mm sensor, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = DEFAULT_FOCALS_MM)]
    pub focals: Vec<f64>,
    /// The reference focal length in mm the others are compared with.
    #[arg(long, default_value_t = DEFAULT_REFERENCE_MM)]
    pub reference: f64,
    /// Image size as WIDTHxHEIGHT.
    #[arg(long, default_value = "256x256")]
    pub size: String,
    /// Seed of the procedural model pool (as synth generate --seed).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Index of the model in the pool.
    #[arg(long, default_value_t = 0)]
    pub model: u64,
    /// View azimuth in degrees.
    #[arg(long, default_value_t = DEFAULT_VIEW_DEG.0)]
    pub azimuth: f64,
    /// View elevation in degrees.
    #[arg(long, default_value_t = DEFAULT_VIEW_DEG.1)]
    pub elevation: f64,
    /// The object's box diagonal over the image diagonal.
    #[arg(long, default_value_t = DEFAULT_APPARENT_SIZE)]
    pub apparent_size: f64,
    /// Graphics backend: auto, vulkan, gl, metal or dx12.
    #[arg(long, default_value = "auto")]
    pub backend: String,
    /// `-q/--quiet`.
    #[command(flatten)]
    pub quiet: QuietArg,
}

/// Runs `synth ambiguity`.
pub fn run(args: AmbiguityArgs) -> anyhow::Result<ExitCode> {
    let backend: BackendChoice = args
        .backend
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--backend: {e}"))?;
    let options = AmbiguityOptions {
        category: args.category,
        seed: args.seed,
        model_index: args.model,
        size_px: parse_size(&args.size)?,
        focals_mm: args.focals.clone(),
        reference_mm: args.reference,
        view_deg: (args.azimuth, args.elevation),
        apparent_size: args.apparent_size,
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("generated/ambiguity-{}.png", args.category)));
    let mut renderer = Renderer::new(backend).context("cannot start the renderer")?;
    let (series, frames) = render_series(&mut renderer, &options)?;
    let sheet = contact_sheet(&series, &frames);
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let png = crate::dataset::png::encode_rgb(sheet.width(), sheet.height(), sheet.as_raw())?;
    std::fs::write(&out, png).with_context(|| format!("cannot write {}", out.display()))?;
    let table = markdown_table(&series);
    let md = out.with_extension("md");
    std::fs::write(&md, &table).with_context(|| format!("cannot write {}", md.display()))?;
    let json = out.with_extension("json");
    let text = serde_json::to_string_pretty(&series).context("cannot encode the table")?;
    std::fs::write(&json, text + "\n")
        .with_context(|| format!("cannot write {}", json.display()))?;
    if !args.quiet.quiet {
        print(format_args!(
            "{table}wrote {}, {} and {}\n",
            out.display(),
            md.display(),
            json.display()
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}
