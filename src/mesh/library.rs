//! Real CAD models from files: one model ([`load_model`]) or a directory of them
//! ([`load_library`]), read through the OBJ and glTF readers, cleaned, and normalised into the
//! canonical object frame at real-world scale, with a report of what synth will use.
//!
//! The top of `mesh`: it depends on the readers (`obj`, `gltf`), on `import` (their common
//! types) and on `catalog` (real sizes from catalog and sidecar files, whose module docs list
//! the keys), and re-exports what its callers name from them.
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

use super::Mesh;
use super::catalog::comparable;
pub use super::catalog::{
    CATALOG_FILE_NAME, CATALOG_SEARCH_LEVELS, Catalog, SizeEntry, read_sidecar, sidecar_path,
};
use super::import::panic_message;
pub use super::import::{ImportedMesh, LoadError, ModelFormat};
use super::normalise::{self, AxisConvention, ScaleTarget, SizePrior};
use crate::category::Category;

/// Deepest directory nesting [`load_library`] descends into.
pub const MAX_LIBRARY_DEPTH: usize = 16;

/// Where a model's scale comes from (see the `catalog` module docs).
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
    /// The directory every file read must lie in (symlinks followed): the model file, its
    /// MTL libraries and textures. [`load_models`] sets the library directory; `None` reads
    /// the model file wherever it is and its companions only from its own folder. glTF
    /// buffers and images always stay inside the glTF's folder.
    pub root: Option<PathBuf>,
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
    /// Faces that lost an attribute (texture coordinates or normals) whose index was out of
    /// range.
    pub repaired_faces: usize,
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

/// Reads a model file without normalising it: the reader for its format, nothing else. Reads
/// stay inside `root` (see [`LoadOptions::root`]).
pub fn import_model(
    path: &Path,
    root: Option<&Path>,
) -> Result<(ModelFormat, ImportedMesh), LoadError> {
    let format = ModelFormat::from_path(path).ok_or_else(|| LoadError::UnsupportedFormat {
        path: path.to_owned(),
    })?;
    let imported = match format {
        ModelFormat::Obj => super::obj::read_obj(path, root)?,
        ModelFormat::Gltf | ModelFormat::Glb => super::gltf::read_gltf(path, root)?,
    };
    Ok((format, imported))
}

/// Loads one model: reads it, drops degenerate triangles and unused vertices, computes
/// missing normals, and normalises it into the canonical frame at real scale.
pub fn load_model(path: &Path, options: &LoadOptions) -> Result<LoadedModel, LoadError> {
    let (format, imported) = import_model(path, options.root.as_deref())?;
    let ImportedMesh {
        mut mesh,
        textures_found,
        textures_missing,
        mut warnings,
        repaired_faces,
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
        repaired_faces,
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

/// Every model file under `dir`, sorted by path; hidden entries (`.name`) are left out, and
/// so are directories that resolve outside `dir` (a symlink `up -> ..` or `rootfs -> /`):
/// the walk never leaves the library. Model files that are symlinks are listed; loading them
/// fails unless they resolve to a regular file inside the library.
pub fn find_model_files(dir: &Path) -> Result<Vec<PathBuf>, LoadError> {
    fn walk(
        dir: &Path,
        root: &Path,
        depth: usize,
        seen: &mut BTreeSet<PathBuf>,
        out: &mut Vec<PathBuf>,
    ) -> Result<(), LoadError> {
        let canonical = comparable(dir);
        if depth > MAX_LIBRARY_DEPTH || !canonical.starts_with(root) || !seen.insert(canonical) {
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
                walk(&path, root, depth + 1, seen, out)?;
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
    let root = comparable(dir);
    walk(dir, &root, 0, &mut BTreeSet::new(), &mut out)?;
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
    if load.root.is_none() {
        load.root = Some(dir.to_owned());
    }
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
