//! Real sizes of models from catalog and sidecar files.
//!
//! A model's real size comes, in this order, from
//! 1. a **sidecar** `<stem>.json` next to the model (`chair.obj` -> `chair.json`), holding one
//!    entry as below without `path`;
//! 2. a **catalog** `catalog.json` in the model's directory or one of its
//!    [`CATALOG_SEARCH_LEVELS`] ancestors, `{"models": [entry, ...]}`, whose entry `path` (relative
//!    to the catalog's directory) names the model file;
//! 3. a size prior given by the caller (uniform scale into a size range);
//! 4. the file's own units times `unit_m` (1 unless given).
//!
//! `ScaleFrom::Auto` (in `mesh::library`) takes the first that applies; the other values
//! insist on one. An entry's keys (all optional, unknown keys ignored):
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

use std::path::{Path, PathBuf};

use super::files::{self, MAX_INPUT_FILE_BYTES};
use super::import::LoadError;
use super::normalise::{self, AxisConvention, KnownSize};

/// The catalog file name looked for next to models and in their ancestors.
pub const CATALOG_FILE_NAME: &str = "catalog.json";
/// How many directories above a model's own are searched for a catalog.
pub const CATALOG_SEARCH_LEVELS: usize = 3;
/// Centimetres per metre.
const CM_PER_M: f64 = 100.0;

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
pub(super) fn comparable(path: &Path) -> PathBuf {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned())
}

impl Catalog {
    /// Reads a catalog file.
    pub fn read(path: &Path) -> Result<Self, LoadError> {
        let bytes = files::read_confined(path, None, MAX_INPUT_FILE_BYTES).map_err(|problem| {
            LoadError::File {
                path: path.to_owned(),
                problem,
            }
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
    let bytes = files::read_confined(&path, None, MAX_INPUT_FILE_BYTES).map_err(|problem| {
        LoadError::File {
            path: path.clone(),
            problem,
        }
    })?;
    serde_json::from_slice(&bytes)
        .map(Some)
        .map_err(|e| LoadError::Catalog {
            path,
            reason: e.to_string(),
        })
}
