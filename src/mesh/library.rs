//! Real CAD models from files: one model ([`load_model`]) or a directory of them
//! ([`load_library`]), read through the OBJ and glTF readers, cleaned, and normalised into the
//! canonical object frame at real-world scale, with a report of what synth will use.
//!
//! # Sizes: catalog and sidecar files
//!
//! A model's real size comes, in this order, from
//! 1. a **sidecar** `<stem>.json` next to the model (`chair.obj` -> `chair.json`), holding one
//!    entry as below without `path`;
//! 2. a **catalog** `catalog.json` in the model's directory or one of its
//!    [`CATALOG_SEARCH_LEVELS`] ancestors, `{"models": [entry, ...]}`, whose entry `path` (relative
//!    to the catalog's directory) names the model file;
//! 3. a [`SizePrior`] given by the caller (uniform scale into a size range);
//! 4. the file's own units times `unit_m` (1 unless given).
//!
//! [`ScaleFrom::Auto`] takes the first that applies; the other [`ScaleFrom`] values insist on
//! one. An entry's keys (all optional, unknown keys ignored):
//!
//! | key | meaning |
//! |---|---|
//! | `path` | the model file, relative to the catalog (catalog entries only) |
//! | `category` | `chair`, `table`, `sofa`, `bed`, `car`; a library of one category skips models listed under another |
//! | `width_cm`, `height_cm`, `depth_cm` (or `width_m`, `height_m`, `depth_m`) | real extents along canonical x, y, z |
//! | `up`, `front` | the file's axis convention, e.g. `"+y"`, `"-z"` (default `+y`, `+z`) |
//! | `unit_m` | metres per file unit, for scaling from the file's units |
//!
//! With all three extents given the model is stretched to them axis by axis (as the Sweet
//! Home 3D catalogs do); with fewer, scaled uniformly by the mean factor of those given.
//!
//! # Model ids
//!
//! A library model's id is its path relative to the library directory, with `/` separators
//! and its extension (`thonet/thonet.obj`): stable across machines and runs, and unique.

use std::collections::BTreeSet;
use std::fmt;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

use rayon::prelude::*;

use super::normalise::{self, AxisConvention, KnownSize, NormaliseError, ScaleTarget, SizePrior};
use super::{Mesh, MeshError};
use crate::category::Category;

/// The catalog file name looked for next to models and in their ancestors.
pub const CATALOG_FILE_NAME: &str = "catalog.json";
/// How many directories above a model's own are searched for a catalog.
pub const CATALOG_SEARCH_LEVELS: usize = 3;
/// Deepest directory nesting [`load_library`] descends into.
pub const MAX_LIBRARY_DEPTH: usize = 16;
/// Centimetres per metre.
const CM_PER_M: f64 = 100.0;

/// A model file format synth reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum ModelFormat {
    /// Wavefront OBJ (+ MTL).
    Obj,
    /// glTF 2.0, JSON with external or embedded buffers.
    Gltf,
    /// glTF 2.0 binary.
    Glb,
}

impl ModelFormat {
    /// The format of a file, by extension (any case); `None` for other files.
    pub fn from_path(path: &Path) -> Option<Self> {
        let extension = path.extension()?.to_string_lossy().to_ascii_lowercase();
        match extension.as_str() {
            "obj" => Some(ModelFormat::Obj),
            "gltf" => Some(ModelFormat::Gltf),
            "glb" => Some(ModelFormat::Glb),
            _ => None,
        }
    }
}

impl fmt::Display for ModelFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ModelFormat::Obj => "OBJ",
            ModelFormat::Gltf => "glTF",
            ModelFormat::Glb => "GLB",
        })
    }
}

/// Why a model (or a library) could not be loaded. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LoadError {
    /// A file could not be read.
    #[error("{path}: cannot read: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The extension is not one synth reads.
    #[error("{path}: not a model file synth reads (expected .obj, .gltf or .glb)")]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
    },
    /// The OBJ parser rejected the file.
    #[error("{path}: invalid OBJ: {reason}")]
    Obj {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The glTF file is malformed (JSON, schema, references, buffers, accessors).
    #[error("{path}: invalid glTF: {reason}")]
    Gltf {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A glTF version other than 2.x.
    #[error(
        "{path}: glTF {version} is not supported (only glTF 2.0; convert the file, e.g. with gltf-pipeline or Blender)"
    )]
    GltfVersion {
        /// The file.
        path: PathBuf,
        /// The version the file declares.
        version: String,
    },
    /// The glTF file requires an extension synth does not implement.
    #[error("{path}: requires the glTF extension {extension}, which synth does not support{hint}")]
    UnsupportedExtension {
        /// The file.
        path: PathBuf,
        /// The extension.
        extension: String,
        /// How to get a file synth reads, or empty.
        hint: &'static str,
    },
    /// A glTF image has neither a `uri` nor a `bufferView`.
    #[error("{path}: glTF image {image} has neither a uri nor a bufferView")]
    ImageWithoutSource {
        /// The file.
        path: PathBuf,
        /// The image index.
        image: usize,
    },
    /// The glTF node graph has a cycle.
    #[error("{path}: glTF node {node} is its own ancestor (node cycle: {cycle:?})")]
    NodeCycle {
        /// The file.
        path: PathBuf,
        /// The node met twice on one path.
        node: usize,
        /// The path from the root to the repeated node.
        cycle: Vec<usize>,
    },
    /// A face or primitive refers to a vertex that does not exist.
    #[error("{path}: {location} refers to {what} {index}, but there are {count}")]
    IndexOutOfRange {
        /// The file.
        path: PathBuf,
        /// Where (`line 12`, `mesh 0 primitive 1`).
        location: String,
        /// `vertex`, `texture coordinate` or `normal`.
        what: &'static str,
        /// The bad index (as written: 1-based or negative for OBJ, 0-based for glTF).
        index: i64,
        /// How many there are.
        count: usize,
    },
    /// A vertex that a triangle uses is NaN or infinite.
    #[error("{path}: {location} has a non-finite vertex position")]
    NonFiniteVertex {
        /// The file.
        path: PathBuf,
        /// Where (`line 7`, `mesh 0 primitive 0 vertex 3`).
        location: String,
    },
    /// Nothing left to render: no triangles, or only degenerate ones.
    #[error("{path}: no usable triangles ({degenerate} degenerate triangles dropped)")]
    NoTriangles {
        /// The file.
        path: PathBuf,
        /// How many zero-area triangles were dropped.
        degenerate: usize,
    },
    /// Axes, scale or extents are unusable.
    #[error("{path}: {problem}")]
    Normalise {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: NormaliseError,
    },
    /// The finished mesh fails validation (a bug in a reader if it ever happens).
    #[error("{path}: {problem}")]
    Mesh {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: MeshError,
    },
    /// A catalog or sidecar file is malformed.
    #[error("{path}: invalid size file: {reason}")]
    Catalog {
        /// The catalog or sidecar.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The scale was to come from a catalog or sidecar, and neither lists the model.
    #[error("{path}: no size for this model (no sidecar {sidecar} and no catalog entry)")]
    NoKnownSize {
        /// The model.
        path: PathBuf,
        /// The sidecar looked for.
        sidecar: PathBuf,
    },
    /// The scale was to come from a size prior, and none was given.
    #[error("{path}: scaling from a size prior, but no prior was given")]
    NoSizePrior {
        /// The model.
        path: PathBuf,
    },
    /// A reader panicked; caught and reported instead of aborting.
    #[error("{path}: the {format} reader failed on this file: {message}")]
    ReaderPanic {
        /// The file.
        path: PathBuf,
        /// The format.
        format: ModelFormat,
        /// The panic message.
        message: String,
    },
    /// A library directory does not exist or is not a directory.
    #[error("{path}: not a directory")]
    NotADirectory {
        /// The path given.
        path: PathBuf,
    },
    /// A library directory holds no model synth could load.
    #[error("{dir}: no usable {} model ({found} model files found, {skipped} skipped as bad)", .category.map_or("", Category::name))]
    NoUsableModel {
        /// The directory.
        dir: PathBuf,
        /// The category asked for.
        category: Option<Category>,
        /// Model files found (of the category).
        found: usize,
        /// Of those, how many failed to load.
        skipped: usize,
    },
}

impl LoadError {
    /// The file (or directory) the error is about.
    pub fn path(&self) -> &Path {
        match self {
            LoadError::Io { path, .. }
            | LoadError::UnsupportedFormat { path }
            | LoadError::Obj { path, .. }
            | LoadError::Gltf { path, .. }
            | LoadError::GltfVersion { path, .. }
            | LoadError::UnsupportedExtension { path, .. }
            | LoadError::ImageWithoutSource { path, .. }
            | LoadError::NodeCycle { path, .. }
            | LoadError::IndexOutOfRange { path, .. }
            | LoadError::NonFiniteVertex { path, .. }
            | LoadError::NoTriangles { path, .. }
            | LoadError::Normalise { path, .. }
            | LoadError::Mesh { path, .. }
            | LoadError::Catalog { path, .. }
            | LoadError::NoKnownSize { path, .. }
            | LoadError::NoSizePrior { path }
            | LoadError::ReaderPanic { path, .. }
            | LoadError::NotADirectory { path } => path,
            LoadError::NoUsableModel { dir, .. } => dir,
        }
    }
}

/// A mesh as a reader produces it: the file's axes and units, materials and textures
/// attached, normals possibly missing (empty), plus what the reader noticed.
#[derive(Clone, Debug, Default)]
pub struct ImportedMesh {
    /// The mesh in file axes and units. `normals` is empty where the file has none.
    pub mesh: Mesh,
    /// Texture files (or glTF image names) found and attached.
    pub textures_found: Vec<String>,
    /// Texture references that could not be used; their materials keep their colour.
    pub textures_missing: Vec<String>,
    /// Problems tolerated on the way.
    pub warnings: Vec<String>,
}

/// Where a model's scale comes from (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub enum ScaleFrom {
    /// Sidecar or catalog size, else the size prior, else the file's units.
    #[default]
    Auto,
    /// The sidecar or catalog size; an error if there is none.
    Catalog,
    /// The size prior; an error if none is given.
    Prior,
    /// The file's units times `unit_m`.
    File,
}

impl FromStr for ScaleFrom {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(ScaleFrom::Auto),
            "catalog" => Ok(ScaleFrom::Catalog),
            "prior" => Ok(ScaleFrom::Prior),
            "file" => Ok(ScaleFrom::File),
            _ => Err(format!(
                "unknown scale source {s:?} (expected auto, catalog, prior or file)"
            )),
        }
    }
}

/// Which catalog [`load_model`] consults.
#[derive(Clone, Debug, Default)]
#[non_exhaustive]
pub enum CatalogChoice {
    /// Look for `catalog.json` beside the model and up to [`CATALOG_SEARCH_LEVELS`] above.
    #[default]
    Discover,
    /// Use this one.
    Given(Arc<Catalog>),
    /// Use none (sidecars still apply).
    Ignore,
}

/// How to load one model.
#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// The file's axis convention; `None` takes the sidecar or catalog entry's, else +y up
    /// and front towards +z (glTF's and Sweet Home 3D's convention).
    pub axes: Option<AxisConvention>,
    /// Where the scale comes from.
    pub scale_from: ScaleFrom,
    /// Metres per file unit; `None` takes the entry's `unit_m`, else 1.
    pub unit_m: Option<f64>,
    /// Size range for [`ScaleFrom::Prior`] and the fallback of [`ScaleFrom::Auto`].
    pub size_prior: Option<SizePrior>,
    /// The catalog to consult.
    pub catalog: CatalogChoice,
}

/// How a model's scale was decided.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
#[non_exhaustive]
pub enum ScaleSource {
    /// A sidecar file's size.
    Sidecar {
        /// The sidecar.
        path: PathBuf,
    },
    /// A catalog entry's size.
    Catalog {
        /// The catalog.
        path: PathBuf,
    },
    /// The caller's size prior.
    Prior,
    /// The file's units times `unit_m`.
    File {
        /// Metres per file unit.
        unit_m: f64,
    },
}

impl fmt::Display for ScaleSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ScaleSource::Sidecar { path } => write!(f, "sidecar {}", path.display()),
            ScaleSource::Catalog { path } => write!(f, "catalog {}", path.display()),
            ScaleSource::Prior => f.write_str("size prior"),
            ScaleSource::File { unit_m } => write!(f, "file units ({unit_m} m per unit)"),
        }
    }
}

/// What synth made of a model file.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ModelReport {
    /// The file format.
    pub format: ModelFormat,
    /// Triangles kept.
    pub triangles: usize,
    /// Vertices of the final mesh.
    pub vertices: usize,
    /// Materials.
    pub materials: usize,
    /// Textures found and attached.
    pub textures_found: Vec<String>,
    /// Texture references that could not be used.
    pub textures_missing: Vec<String>,
    /// Zero-area triangles dropped.
    pub degenerate_triangles: usize,
    /// Whether normals were computed (the file had none, or unusable ones).
    pub normals_computed: bool,
    /// The category the catalog or sidecar gives, if any.
    pub category: Option<String>,
    /// The file's axis convention used.
    pub axes: AxisConvention,
    /// Box dimensions in the file's own axes and units.
    pub extents_before: [f64; 3],
    /// Box dimensions after normalisation, metres (canonical x, y, z).
    pub extents_after_m: [f64; 3],
    /// Scale factors along canonical x, y, z (metres per file unit).
    pub scale: [f64; 3],
    /// Where the scale came from.
    pub scale_source: ScaleSource,
    /// Problems tolerated on the way.
    pub warnings: Vec<String>,
}

/// A model ready to render: the canonical mesh, where it came from, and the report.
#[derive(Clone, Debug)]
pub struct LoadedModel {
    /// The mesh in the canonical object frame, metres, centred on its box.
    pub mesh: Mesh,
    /// The model file.
    pub source: PathBuf,
    /// What synth made of it.
    pub report: ModelReport,
}

/// One entry of a catalog or a sidecar file (see the module docs for the keys).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize)]
pub struct SizeEntry {
    /// The model file relative to the catalog (catalog entries only).
    #[serde(default)]
    pub path: Option<String>,
    /// The category name.
    #[serde(default)]
    pub category: Option<String>,
    /// Real width (x), centimetres.
    #[serde(default)]
    pub width_cm: Option<f64>,
    /// Real height (y), centimetres.
    #[serde(default)]
    pub height_cm: Option<f64>,
    /// Real depth (z), centimetres.
    #[serde(default)]
    pub depth_cm: Option<f64>,
    /// Real width (x), metres.
    #[serde(default)]
    pub width_m: Option<f64>,
    /// Real height (y), metres.
    #[serde(default)]
    pub height_m: Option<f64>,
    /// Real depth (z), metres.
    #[serde(default)]
    pub depth_m: Option<f64>,
    /// The file's up axis.
    #[serde(default)]
    pub up: Option<normalise::Axis>,
    /// The file's front axis.
    #[serde(default)]
    pub front: Option<normalise::Axis>,
    /// Metres per file unit.
    #[serde(default)]
    pub unit_m: Option<f64>,
}

impl SizeEntry {
    /// The real extents along canonical x, y, z, metres; metres win over centimetres.
    pub fn known_size(&self) -> KnownSize {
        let pick = |m: Option<f64>, cm: Option<f64>| m.or(cm.map(|c| c / CM_PER_M));
        KnownSize {
            dims_m: [
                pick(self.width_m, self.width_cm),
                pick(self.height_m, self.height_cm),
                pick(self.depth_m, self.depth_cm),
            ],
        }
    }

    /// Whether it gives at least one extent.
    pub fn has_size(&self) -> bool {
        self.known_size().dims_m.iter().any(Option::is_some)
    }

    /// Whether it gives a size, an axis, a unit or a category. A JSON file beside a model that
    /// gives none of them (ShapeNet's `model_normalized.json`, say) is not taken for a sidecar.
    pub fn says_anything(&self) -> bool {
        self.has_size()
            || self.up.is_some()
            || self.front.is_some()
            || self.unit_m.is_some()
            || self.category.is_some()
    }

    /// The axis convention it gives, if it names either axis (the other keeps its default).
    pub fn axes(&self) -> Option<AxisConvention> {
        if self.up.is_none() && self.front.is_none() {
            return None;
        }
        Some(AxisConvention {
            up: self.up.unwrap_or(AxisConvention::CANONICAL.up),
            front: self.front.unwrap_or(AxisConvention::CANONICAL.front),
        })
    }
}

#[derive(serde::Deserialize)]
struct CatalogFile {
    models: Vec<SizeEntry>,
}

/// A parsed catalog: entries keyed by the model files they name.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Catalog {
    /// The catalog file.
    pub path: PathBuf,
    /// `(model file, entry)`, the model path resolved against the catalog's directory.
    pub entries: Vec<(PathBuf, SizeEntry)>,
}

/// A path made comparable: canonical where it exists, else as given.
fn comparable(path: &Path) -> PathBuf {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned())
}

impl Catalog {
    /// Reads a catalog file.
    pub fn read(path: &Path) -> Result<Self, LoadError> {
        let bytes = std::fs::read(path).map_err(|error| LoadError::Io {
            path: path.to_owned(),
            error,
        })?;
        let file: CatalogFile = serde_json::from_slice(&bytes).map_err(|e| LoadError::Catalog {
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut entries = Vec::with_capacity(file.models.len());
        for (k, entry) in file.models.into_iter().enumerate() {
            let Some(relative) = entry.path.clone() else {
                return Err(LoadError::Catalog {
                    path: path.to_owned(),
                    reason: format!("models[{k}] has no \"path\""),
                });
            };
            entries.push((comparable(&dir.join(relative)), entry));
        }
        Ok(Self {
            path: path.to_owned(),
            entries,
        })
    }

    /// The entry for a model file.
    pub fn entry(&self, model: &Path) -> Option<&SizeEntry> {
        let model = comparable(model);
        self.entries
            .iter()
            .find(|(path, _)| *path == model)
            .map(|(_, e)| e)
    }

    /// The nearest `catalog.json` at or above `dir` (up to [`CATALOG_SEARCH_LEVELS`] levels
    /// up) for which `accept` holds.
    pub fn discover(
        dir: &Path,
        accept: impl Fn(&Catalog) -> bool,
    ) -> Result<Option<Self>, LoadError> {
        let dir = comparable(dir);
        for ancestor in dir.ancestors().take(CATALOG_SEARCH_LEVELS + 1) {
            let candidate = ancestor.join(CATALOG_FILE_NAME);
            if candidate.is_file() {
                let catalog = Self::read(&candidate)?;
                if accept(&catalog) {
                    return Ok(Some(catalog));
                }
            }
        }
        Ok(None)
    }
}

/// The sidecar file of a model: `<stem>.json` beside it.
pub fn sidecar_path(model: &Path) -> PathBuf {
    model.with_extension("json")
}

/// Reads a sidecar, if there is one.
pub fn read_sidecar(model: &Path) -> Result<Option<SizeEntry>, LoadError> {
    let path = sidecar_path(model);
    if !path.is_file() {
        return Ok(None);
    }
    let bytes = std::fs::read(&path).map_err(|error| LoadError::Io {
        path: path.clone(),
        error,
    })?;
    serde_json::from_slice(&bytes)
        .map(Some)
        .map_err(|e| LoadError::Catalog {
            path,
            reason: e.to_string(),
        })
}

/// The size entry that applies to a model and the file it came from.
fn size_entry(
    path: &Path,
    options: &LoadOptions,
) -> Result<Option<(SizeEntry, ScaleSource)>, LoadError> {
    if let Some(entry) = read_sidecar(path)?.filter(SizeEntry::says_anything) {
        return Ok(Some((
            entry,
            ScaleSource::Sidecar {
                path: sidecar_path(path),
            },
        )));
    }
    let found = match &options.catalog {
        CatalogChoice::Ignore => None,
        CatalogChoice::Given(catalog) => catalog
            .entry(path)
            .map(|e| (e.clone(), catalog.path.clone())),
        CatalogChoice::Discover => {
            let dir = path.parent().unwrap_or(Path::new("."));
            Catalog::discover(dir, |c| c.entry(path).is_some())?.and_then(|catalog| {
                catalog
                    .entry(path)
                    .map(|e| (e.clone(), catalog.path.clone()))
            })
        }
    };
    Ok(found.map(|(entry, catalog)| (entry, ScaleSource::Catalog { path: catalog })))
}

/// Reads a model file without normalising it: the reader for its format, nothing else.
pub fn import_model(path: &Path) -> Result<(ModelFormat, ImportedMesh), LoadError> {
    let format = ModelFormat::from_path(path).ok_or_else(|| LoadError::UnsupportedFormat {
        path: path.to_owned(),
    })?;
    let imported = match format {
        ModelFormat::Obj => super::obj::read_obj(path)?,
        ModelFormat::Gltf | ModelFormat::Glb => super::gltf::read_gltf(path)?,
    };
    Ok((format, imported))
}

/// The message of a caught panic.
pub(crate) fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".to_owned())
}

/// Loads one model: reads it, drops degenerate triangles and unused vertices, computes
/// missing normals, and normalises it into the canonical frame at real scale.
pub fn load_model(path: &Path, options: &LoadOptions) -> Result<LoadedModel, LoadError> {
    let (format, imported) = import_model(path)?;
    let ImportedMesh {
        mut mesh,
        textures_found,
        textures_missing,
        mut warnings,
    } = imported;

    let degenerate = normalise::drop_degenerate_triangles(&mut mesh);
    if mesh.triangles.is_empty() {
        return Err(LoadError::NoTriangles {
            path: path.to_owned(),
            degenerate,
        });
    }
    if degenerate > 0 {
        warnings.push(format!("dropped {degenerate} zero-area triangles"));
    }
    normalise::drop_unused_vertices(&mut mesh);
    let normals_computed = !normalise::has_usable_normals(&mesh);
    if normals_computed {
        normalise::compute_normals(&mut mesh);
    }
    let before = mesh.dims();
    let extents_before = [before.x, before.y, before.z];

    let entry = size_entry(path, options)?;
    let entry_ref = entry.as_ref().map(|(e, _)| e);
    let axes = options
        .axes
        .or_else(|| entry_ref.and_then(SizeEntry::axes))
        .unwrap_or_default();
    let unit_m = options
        .unit_m
        .or_else(|| entry_ref.and_then(|e| e.unit_m))
        .unwrap_or(1.0);
    let known = entry
        .as_ref()
        .filter(|(e, _)| e.has_size())
        .map(|(e, source)| (e.known_size(), source.clone()));
    let (target, scale_source) = match (options.scale_from, known, options.size_prior) {
        (ScaleFrom::Auto | ScaleFrom::Catalog, Some((size, source)), _) => {
            (ScaleTarget::Known(size), source)
        }
        (ScaleFrom::Catalog, None, _) => {
            return Err(LoadError::NoKnownSize {
                path: path.to_owned(),
                sidecar: sidecar_path(path),
            });
        }
        (ScaleFrom::Auto | ScaleFrom::Prior, _, Some(prior)) => {
            (ScaleTarget::Prior { prior, unit_m }, ScaleSource::Prior)
        }
        (ScaleFrom::Prior, _, None) => {
            return Err(LoadError::NoSizePrior {
                path: path.to_owned(),
            });
        }
        (ScaleFrom::Auto | ScaleFrom::File, _, _) => {
            (ScaleTarget::File { unit_m }, ScaleSource::File { unit_m })
        }
    };
    let normalised =
        normalise::normalise(&mut mesh, axes, &target).map_err(|problem| LoadError::Normalise {
            path: path.to_owned(),
            problem,
        })?;
    warnings.extend(normalised.warnings);
    mesh.validate().map_err(|problem| LoadError::Mesh {
        path: path.to_owned(),
        problem,
    })?;

    let report = ModelReport {
        format,
        triangles: mesh.triangle_count(),
        vertices: mesh.positions.len(),
        materials: mesh.materials.len(),
        textures_found,
        textures_missing,
        degenerate_triangles: degenerate,
        normals_computed,
        category: entry.as_ref().and_then(|(e, _)| e.category.clone()),
        axes,
        extents_before,
        extents_after_m: normalised.extents_m,
        scale: normalised.scale,
        scale_source,
        warnings,
    };
    Ok(LoadedModel {
        mesh,
        source: path.to_owned(),
        report,
    })
}

/// What [`load_library`] does with a model file that fails to load.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub enum OnBadModel {
    /// Stop with the first error (in sorted file order), naming the file.
    #[default]
    Fail,
    /// Leave the file out, record it in [`ModelLibrary::skipped`], and go on.
    Skip,
}

impl FromStr for OnBadModel {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "fail" => Ok(OnBadModel::Fail),
            "skip" => Ok(OnBadModel::Skip),
            _ => Err(format!("unknown policy {s:?} (expected fail or skip)")),
        }
    }
}

/// How to load a directory of models.
#[derive(Clone, Debug, Default)]
pub struct LibraryOptions {
    /// How to load each model. A [`CatalogChoice::Discover`] here looks for one catalog at or
    /// above the library directory, used for every model.
    pub load: LoadOptions,
    /// What to do with bad files.
    pub on_bad_model: OnBadModel,
}

/// One model of a library.
#[derive(Clone, Debug)]
pub struct LibraryModel {
    /// Its id: the path relative to the library directory, `/`-separated, with extension.
    pub id: String,
    /// The loaded model.
    pub model: LoadedModel,
}

/// A file [`OnBadModel::Skip`] left out, and why.
#[derive(Debug)]
pub struct SkippedModel {
    /// The model's id.
    pub id: String,
    /// Why it failed.
    pub error: LoadError,
}

/// The usable models of one category in a directory, in id order.
#[derive(Debug)]
pub struct ModelLibrary {
    /// The directory.
    pub dir: PathBuf,
    /// The category asked for (`None`: every model, whatever the catalog says).
    pub category: Option<Category>,
    /// The models, sorted by id.
    pub models: Vec<LibraryModel>,
    /// Bad files left out under [`OnBadModel::Skip`].
    pub skipped: Vec<SkippedModel>,
    /// Files the catalog lists under another category, by id.
    pub other_category: Vec<String>,
}

impl ModelLibrary {
    /// One line: how many models loaded, skipped and left to other categories.
    pub fn summary(&self) -> String {
        let what = self.category.map(|c| format!(" {c}")).unwrap_or_default();
        let triangles: usize = self.models.iter().map(|m| m.model.report.triangles).sum();
        format!(
            "{}: {} usable{what} models ({triangles} triangles), {} skipped as bad, {} of other categories",
            self.dir.display(),
            self.models.len(),
            self.skipped.len(),
            self.other_category.len()
        )
    }
}

/// Every model file under `dir`, sorted by path; hidden entries (`.name`) are left out.
pub fn find_model_files(dir: &Path) -> Result<Vec<PathBuf>, LoadError> {
    fn walk(
        dir: &Path,
        depth: usize,
        seen: &mut BTreeSet<PathBuf>,
        out: &mut Vec<PathBuf>,
    ) -> Result<(), LoadError> {
        if depth > MAX_LIBRARY_DEPTH || !seen.insert(comparable(dir)) {
            return Ok(());
        }
        let entries = std::fs::read_dir(dir).map_err(|error| LoadError::Io {
            path: dir.to_owned(),
            error,
        })?;
        let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok()).map(|e| e.path()).collect();
        paths.sort();
        for path in paths {
            let hidden = path
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with('.'));
            if hidden {
                continue;
            }
            if path.is_dir() {
                walk(&path, depth + 1, seen, out)?;
            } else if ModelFormat::from_path(&path).is_some() {
                out.push(path);
            }
        }
        Ok(())
    }
    if !dir.is_dir() {
        return Err(LoadError::NotADirectory {
            path: dir.to_owned(),
        });
    }
    let mut out = Vec::new();
    walk(dir, 0, &mut BTreeSet::new(), &mut out)?;
    out.sort();
    Ok(out)
}

/// The id of a model file in a library directory.
pub fn model_id(dir: &Path, path: &Path) -> String {
    let relative = path.strip_prefix(dir).unwrap_or(path);
    relative
        .components()
        .map(|c| c.as_os_str().to_string_lossy())
        .collect::<Vec<_>>()
        .join("/")
}

/// Loads the models of `category` under `dir` (see [`load_models`]).
pub fn load_library(
    dir: &Path,
    category: Category,
    options: &LibraryOptions,
) -> Result<ModelLibrary, LoadError> {
    load_models(dir, Some(category), options)
}

/// Loads every model file under `dir` (sorted; see [`find_model_files`]), leaving out those the
/// catalog or their sidecar lists under a category other than `category` (`None` keeps all).
/// Files are loaded in parallel; the result does not depend on the thread count. Bad files
/// follow `options.on_bad_model`; a directory without one usable model is an error.
pub fn load_models(
    dir: &Path,
    category: Option<Category>,
    options: &LibraryOptions,
) -> Result<ModelLibrary, LoadError> {
    let files = find_model_files(dir)?;
    let mut load = options.load.clone();
    if matches!(load.catalog, CatalogChoice::Discover) {
        load.catalog = match Catalog::discover(dir, |_| true)? {
            Some(catalog) => CatalogChoice::Given(Arc::new(catalog)),
            None => CatalogChoice::Ignore,
        };
    }
    let listed_category = |path: &Path| -> Result<Option<String>, LoadError> {
        if let Some(entry) = read_sidecar(path)?.filter(SizeEntry::says_anything) {
            return Ok(entry.category);
        }
        Ok(match &load.catalog {
            CatalogChoice::Given(c) => c.entry(path).and_then(|e| e.category.clone()),
            _ => None,
        })
    };

    let mut wanted = Vec::new();
    let mut other_category = Vec::new();
    let mut early_failures = Vec::new();
    for path in files {
        let id = model_id(dir, &path);
        match (category, listed_category(&path)) {
            (Some(want), Ok(Some(listed))) if listed != want.name() => other_category.push(id),
            (_, Err(error)) => early_failures.push((id, path, error)),
            _ => wanted.push((id, path)),
        }
    }

    let loaded: Vec<(String, Result<LoadedModel, LoadError>)> = wanted
        .par_iter()
        .map(|(id, path)| {
            let result = std::panic::catch_unwind(AssertUnwindSafe(|| load_model(path, &load)))
                .unwrap_or_else(|payload| {
                    Err(LoadError::ReaderPanic {
                        path: path.clone(),
                        format: ModelFormat::from_path(path).unwrap_or(ModelFormat::Obj),
                        message: panic_message(payload.as_ref()),
                    })
                });
            (id.clone(), result)
        })
        .chain(
            early_failures
                .into_par_iter()
                .map(|(id, _, error)| (id, Err(error))),
        )
        .collect();
    let mut loaded = loaded;
    loaded.sort_by(|a, b| a.0.cmp(&b.0));

    let found = loaded.len();
    let mut models = Vec::new();
    let mut skipped = Vec::new();
    for (id, result) in loaded {
        match result {
            Ok(model) => models.push(LibraryModel { id, model }),
            Err(error) => match options.on_bad_model {
                OnBadModel::Fail => return Err(error),
                OnBadModel::Skip => skipped.push(SkippedModel { id, error }),
            },
        }
    }
    if models.is_empty() {
        return Err(LoadError::NoUsableModel {
            dir: dir.to_owned(),
            category,
            found,
            skipped: skipped.len(),
        });
    }
    Ok(ModelLibrary {
        dir: dir.to_owned(),
        category,
        models,
        skipped,
        other_category,
    })
}
