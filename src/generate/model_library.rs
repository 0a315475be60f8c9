//! The run's model source and running a model library (`--models DIR`) with its fingerprints.
//!
//! A run draws from the category's procedural pool or from a library ([`ModelSource`]).
//! [`RunLibrary::load`] loads every model of the category at start, in parallel: that is what
//! validates the directory (the `--on-bad-model` policy acts before anything is written) and
//! what gives each model its fingerprint (a hash of the normalised mesh, materials and texels)
//! for resume and shard checks. Where the CPU copies of all models fit in half the cache budget
//! they stay resident; otherwise only their descriptions are kept and a model drawn again after
//! eviction is read from its file again, its fingerprint checked against the one taken at
//! start.
//!
//! Dataset model ids are the library ids (paths relative to the library directory) made safe
//! as file names: extension dropped, `/` as `-`, every other character outside
//! `[A-Za-z0-9_-]` as `_`, and `-2`, `-3`, ... appended in id order where two would collide.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;

use super::fingerprint::{Fingerprint, mesh_fingerprint};
use super::model_sampler::{ModelSampler, ModelWeights, WeightsError, read_weights_file};
use crate::category::Category;
use crate::dataset::manifest::{LibraryModelRecord, LibraryRecord, ModelInfo, SkippedModelRecord};
use crate::mesh::Mesh;
use crate::mesh::library::{
    self, Catalog, CatalogChoice, LibraryOptions, LoadError, LoadOptions, OnBadModel, ScaleFrom,
};
use crate::mesh::normalise::{Axis, AxisConvention, SizePrior};

/// Bytes per texel of a decoded RGBA8 texture.
const TEXEL_BYTES: u64 = 4;

/// The models a run draws from.
#[derive(Clone, Debug, Default)]
#[non_exhaustive]
pub enum ModelSource {
    /// The category's procedural pool of `scene.objects.procedural_models` models.
    #[default]
    Procedural,
    /// The models of a library directory.
    Library(Arc<RunLibrary>),
}

impl ModelSource {
    /// The library, if the run draws from one.
    pub fn library(&self) -> Option<&RunLibrary> {
        match self {
            ModelSource::Procedural => None,
            ModelSource::Library(library) => Some(library),
        }
    }

    /// The sampler of model indices for a run with `scene`'s procedural pool size.
    pub fn sampler(&self, procedural_models: u32) -> ModelSampler {
        match self {
            ModelSource::Procedural => ModelSampler::uniform(procedural_models as usize),
            ModelSource::Library(library) => library.sampler.clone(),
        }
    }

    /// The model index behind a dataset model id, as annotations name it.
    pub fn index_of(&self, category: Category, id: &str) -> Option<u64> {
        match self {
            ModelSource::Procedural => {
                let (prefix, index) = id.rsplit_once('-')?;
                (prefix == category.name())
                    .then(|| index.parse().ok())
                    .flatten()
            }
            ModelSource::Library(library) => library
                .models
                .iter()
                .position(|m| m.info.id == id)
                .map(|k| k as u64),
        }
    }

    /// What the manifest records of the source (`None` for procedural models).
    pub fn record(&self) -> Option<LibraryRecord> {
        self.library().map(|l| l.record.clone())
    }
}

/// Why a library cannot be used for a run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LibraryError {
    /// A model file or the directory failed to load.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// The sampling weights are unusable.
    #[error(transparent)]
    Weights(#[from] WeightsError),
    /// The weights file names a model the library directory does not hold.
    #[error("{path}:{line}: no model file {id:?} under {dir}")]
    UnknownModel {
        /// The weights file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The id given.
        id: String,
        /// The library directory.
        dir: PathBuf,
    },
    /// The library is not the one a run began with.
    #[error(
        "{dir}: the model library changed since the run began: {detail}; restore it, or start \
         a new run"
    )]
    Changed {
        /// The library directory.
        dir: PathBuf,
        /// What differs.
        detail: String,
    },
    /// A manifest's library record is unusable.
    #[error("manifest library record: {problem}")]
    BadRecord {
        /// What is wrong.
        problem: String,
    },
}

/// How to load a library for a run: the directory, the category and the loader options.
#[derive(Clone, Debug)]
pub struct LibrarySpec {
    /// The library directory, as given.
    pub dir: PathBuf,
    /// The category whose models are taken (the catalog's or sidecars' `category`).
    pub category: Category,
    /// The files' up axis; `None` takes each entry's, else +y.
    pub up: Option<Axis>,
    /// The files' front axis; `None` takes each entry's, else +z.
    pub front: Option<Axis>,
    /// Where each model's scale comes from. The size prior is the category's procedural
    /// dimension range.
    pub scale_from: ScaleFrom,
    /// Metres per file unit; `None` takes each entry's, else 1.
    pub unit_m: Option<f64>,
    /// What to do with a file that fails to load.
    pub on_bad_model: OnBadModel,
    /// The sampling weights.
    pub weights: ModelWeights,
}

impl LibrarySpec {
    /// The spec a manifest's library record describes, its weights as recorded.
    pub fn from_record(record: &LibraryRecord) -> Result<Self, LibraryError> {
        let bad = |problem: String| LibraryError::BadRecord { problem };
        Ok(Self {
            dir: PathBuf::from(&record.dir),
            category: record.category,
            up: record.up,
            front: record.front,
            scale_from: record.scale_from.parse().map_err(bad)?,
            unit_m: record.unit_m,
            on_bad_model: record.on_bad_model.parse().map_err(bad)?,
            weights: ModelWeights::Recorded(
                record
                    .models
                    .iter()
                    .map(|m| (m.source.clone(), m.weight))
                    .collect(),
            ),
        })
    }

    fn axes(&self) -> Option<AxisConvention> {
        match (self.up, self.front) {
            (None, None) => None,
            (up, front) => Some(AxisConvention {
                up: up.unwrap_or(AxisConvention::CANONICAL.up),
                front: front.unwrap_or(AxisConvention::CANONICAL.front),
            }),
        }
    }
}

/// The written form of a scale source, as `ScaleFrom::from_str` reads it.
fn scale_from_name(scale_from: ScaleFrom) -> &'static str {
    match scale_from {
        ScaleFrom::Catalog => "catalog",
        ScaleFrom::Prior => "prior",
        ScaleFrom::File => "file",
        _ => "auto",
    }
}

/// The written form of a bad-model policy.
fn on_bad_model_name(policy: OnBadModel) -> &'static str {
    match policy {
        OnBadModel::Skip => "skip",
        _ => "fail",
    }
}

/// One model of a run's library.
struct RunModel {
    info: ModelInfo,
    path: PathBuf,
    fingerprint: Fingerprint,
    /// The mesh, where the library is resident.
    mesh: Option<Arc<Mesh>>,
}

/// A library loaded for a run: its models' descriptions, their sampler, what the manifest
/// records, and the meshes where they fit in memory.
pub struct RunLibrary {
    record: LibraryRecord,
    models: Vec<RunModel>,
    sampler: ModelSampler,
    load: LoadOptions,
    resident: bool,
}

impl fmt::Debug for RunLibrary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RunLibrary")
            .field("dir", &self.record.dir)
            .field("category", &self.record.category)
            .field("models", &self.models.len())
            .field("skipped", &self.record.skipped.len())
            .field("fingerprint", &self.record.fingerprint)
            .field("resident", &self.resident)
            .finish()
    }
}

/// Approximate bytes a mesh occupies on the CPU (positions, normals, UVs, triangles,
/// material indices, decoded textures).
pub(super) fn mesh_cpu_bytes(mesh: &Mesh) -> u64 {
    let vertex = std::mem::size_of::<[f32; 3]>() * 2 + std::mem::size_of::<[f32; 2]>();
    let triangle = std::mem::size_of::<[u32; 3]>() + std::mem::size_of::<u32>();
    let (textures, _) = crate::mesh::obj::distinct_textures(mesh);
    let texels: u64 = textures
        .iter()
        .map(|t| u64::from(t.image.width()) * u64::from(t.image.height()) * TEXEL_BYTES)
        .sum();
    (mesh.positions.len() * vertex + mesh.triangles.len() * triangle) as u64 + texels
}

/// Dataset model ids for library ids (in library id order): safe as file names, unique.
pub fn dataset_model_ids(library_ids: &[String]) -> Vec<String> {
    let mut taken = BTreeSet::new();
    library_ids
        .iter()
        .map(|id| {
            let stem = Path::new(id).with_extension("");
            let base: String = stem
                .to_string_lossy()
                .chars()
                .map(|c| match c {
                    '/' | '\\' => '-',
                    c if c.is_ascii_alphanumeric() || c == '_' || c == '-' => c,
                    _ => '_',
                })
                .collect();
            let base = if base.is_empty() {
                "model".to_owned()
            } else {
                base
            };
            let mut candidate = base.clone();
            let mut k = 1;
            while taken.contains(&candidate) {
                k += 1;
                candidate = format!("{base}-{k}");
            }
            taken.insert(candidate.clone());
            candidate
        })
        .collect()
}

impl RunLibrary {
    /// Loads the library `spec` describes: every model of its category, the bad ones
    /// handled by `spec.on_bad_model`, the weights read and checked, each model fingerprinted.
    /// The meshes stay in memory where their CPU copies fit in half of `cache_budget_bytes`.
    pub fn load(spec: &LibrarySpec, cache_budget_bytes: u64) -> Result<Self, LibraryError> {
        let catalog = match Catalog::discover(&spec.dir, |_| true) {
            Ok(Some(catalog)) => CatalogChoice::Given(Arc::new(catalog)),
            Ok(None) => CatalogChoice::Ignore,
            Err(LoadError::Io { .. }) if !spec.dir.is_dir() => CatalogChoice::Ignore,
            Err(e) => return Err(e.into()),
        };
        let load = LoadOptions {
            axes: spec.axes(),
            scale_from: spec.scale_from,
            unit_m: spec.unit_m,
            size_prior: Some(SizePrior::from(crate::procedural::dims_range(
                spec.category,
            ))),
            catalog,
            root: None,
        };
        let loaded = library::load_library(
            &spec.dir,
            spec.category,
            &LibraryOptions {
                load: load.clone(),
                on_bad_model: spec.on_bad_model,
            },
        )?;
        let library_ids: Vec<String> = loaded.models.iter().map(|m| m.id.clone()).collect();
        let ids = dataset_model_ids(&library_ids);
        let weights = resolve_weights(spec, &loaded, &library_ids, &ids)?;
        let sampler = ModelSampler::weighted(
            &ids.iter()
                .cloned()
                .zip(weights.iter().copied())
                .collect::<Vec<_>>(),
            &weights_origin(&spec.weights),
        )?;

        let cpu_bytes: u64 = loaded
            .models
            .iter()
            .map(|m| mesh_cpu_bytes(&m.model.mesh))
            .sum();
        let resident = cpu_bytes <= cache_budget_bytes / 2;
        let models: Vec<RunModel> = loaded
            .models
            .into_par_iter()
            .zip(ids.par_iter())
            .enumerate()
            .map(|(index, (m, id))| {
                let mesh = m.model.mesh;
                let report = m.model.report;
                let (textures, _) = if mesh.uvs.is_empty() {
                    (Vec::new(), Vec::new())
                } else {
                    crate::mesh::obj::distinct_textures(&mesh)
                };
                let info = ModelInfo {
                    file: format!("models/{id}.obj"),
                    id: id.clone(),
                    source: m.id.clone(),
                    category: spec.category,
                    variant: format!("{} model", report.format),
                    triangles: mesh.triangle_count(),
                    dims: mesh.dims().into(),
                    pool_index: index as u64,
                    scale: Some(report.scale),
                    scale_source: Some(describe_scale_source(&report.scale_source, &spec.dir)),
                    textures: (0..textures.len())
                        .map(|k| format!("models/{}", crate::mesh::obj::texture_file_name(id, k)))
                        .collect(),
                };
                RunModel {
                    info,
                    path: m.model.source,
                    fingerprint: mesh_fingerprint(&mesh),
                    mesh: resident.then(|| Arc::new(mesh)),
                }
            })
            .collect();

        let records: Vec<LibraryModelRecord> = models
            .iter()
            .zip(&weights)
            .map(|(m, &weight)| LibraryModelRecord {
                id: m.info.id.clone(),
                source: m.info.source.clone(),
                weight,
                fingerprint: m.fingerprint.hex(),
            })
            .collect();
        let skipped: Vec<SkippedModelRecord> = loaded
            .skipped
            .iter()
            .map(|s| SkippedModelRecord {
                source: s.id.clone(),
                error: s.error.to_string(),
            })
            .collect();
        let mut whole = Fingerprint::new();
        for r in &records {
            whole.bytes(r.id.as_bytes());
            whole.bytes(r.source.as_bytes());
            whole.word(r.weight.to_bits());
            whole.bytes(r.fingerprint.as_bytes());
        }
        for s in &skipped {
            whole.bytes(s.source.as_bytes());
        }
        let record = LibraryRecord {
            dir: spec.dir.to_string_lossy().into_owned(),
            category: spec.category,
            up: spec.up,
            front: spec.front,
            scale_from: scale_from_name(spec.scale_from).to_owned(),
            unit_m: spec.unit_m,
            on_bad_model: on_bad_model_name(spec.on_bad_model).to_owned(),
            weights_file: match &spec.weights {
                ModelWeights::File(path) => Some(path.to_string_lossy().into_owned()),
                _ => None,
            },
            fingerprint: whole.hex(),
            models: records,
            skipped,
        };
        Ok(Self {
            record,
            models,
            sampler,
            load,
            resident,
        })
    }

    /// What the manifest records of the library.
    pub fn record(&self) -> &LibraryRecord {
        &self.record
    }

    /// The number of usable models.
    pub fn len(&self) -> usize {
        self.models.len()
    }

    /// Whether there are no usable models (never, for a loaded library).
    pub fn is_empty(&self) -> bool {
        self.models.is_empty()
    }

    /// The descriptions of the models, in index order.
    pub fn infos(&self) -> impl Iterator<Item = &ModelInfo> {
        self.models.iter().map(|m| &m.info)
    }

    /// The sampler of model indices.
    pub fn sampler(&self) -> &ModelSampler {
        &self.sampler
    }

    /// Checks that this library is the one `recorded` describes (a resumed run or a shard
    /// of the same run): the same models with the same contents and weights.
    pub fn check_matches(&self, recorded: &LibraryRecord) -> Result<(), LibraryError> {
        if self.record.fingerprint == recorded.fingerprint {
            return Ok(());
        }
        let changed = |detail: String| LibraryError::Changed {
            dir: PathBuf::from(&self.record.dir),
            detail,
        };
        let now: BTreeMap<&str, &LibraryModelRecord> = self
            .record
            .models
            .iter()
            .map(|m| (m.source.as_str(), m))
            .collect();
        let then: BTreeMap<&str, &LibraryModelRecord> = recorded
            .models
            .iter()
            .map(|m| (m.source.as_str(), m))
            .collect();
        if let Some(gone) = then.keys().find(|s| !now.contains_key(*s)) {
            return Err(changed(format!("{gone} is no longer a usable model")));
        }
        if let Some(new) = now.keys().find(|s| !then.contains_key(*s)) {
            return Err(changed(format!("{new} is a new model")));
        }
        for (source, m) in &now {
            let before = then[source];
            if m.fingerprint != before.fingerprint {
                return Err(changed(format!(
                    "{source} has other contents (fingerprint {} then, {} now)",
                    before.fingerprint, m.fingerprint
                )));
            }
            if m.weight != before.weight {
                return Err(changed(format!(
                    "{source} has weight {} now, {} then",
                    m.weight, before.weight
                )));
            }
        }
        Err(changed(format!(
            "fingerprint {} then, {} now",
            recorded.fingerprint, self.record.fingerprint
        )))
    }

    /// The mesh of model `index`: the resident copy, or read from its file again and checked
    /// against the fingerprint taken at load.
    pub(super) fn mesh(&self, index: u64) -> Result<(ModelInfo, Arc<Mesh>), LibraryError> {
        let model = usize::try_from(index)
            .ok()
            .and_then(|k| self.models.get(k))
            .ok_or_else(|| LibraryError::BadRecord {
                problem: format!("no model {index} in a library of {}", self.models.len()),
            })?;
        if let Some(mesh) = &model.mesh {
            return Ok((model.info.clone(), Arc::clone(mesh)));
        }
        let loaded = library::load_model(&model.path, &self.load)?;
        if mesh_fingerprint(&loaded.mesh) != model.fingerprint {
            return Err(LibraryError::Changed {
                dir: PathBuf::from(&self.record.dir),
                detail: format!("{} changed during the run", model.info.source),
            });
        }
        Ok((model.info.clone(), Arc::new(loaded.mesh)))
    }
}

/// `path` relative to `base` (both made canonical where they exist), `..` where it lies
/// above; as given where they share no ancestor.
fn relative_to(path: &Path, base: &Path) -> String {
    let canonical = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_owned());
    let (path, base) = (canonical(path), canonical(base));
    for (up, ancestor) in base.ancestors().enumerate() {
        if let Ok(rest) = path.strip_prefix(ancestor) {
            let mut parts: Vec<String> = vec!["..".to_owned(); up];
            parts.extend(
                rest.components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned()),
            );
            return parts.join("/");
        }
    }
    path.to_string_lossy().into_owned()
}

/// Where a model's scale came from, with files named relative to the library directory so
/// that the description does not depend on where the library lives.
fn describe_scale_source(source: &library::ScaleSource, dir: &Path) -> String {
    match source {
        library::ScaleSource::Catalog { path } => format!("catalog {}", relative_to(path, dir)),
        library::ScaleSource::Sidecar { path } => format!("sidecar {}", relative_to(path, dir)),
        other => other.to_string(),
    }
}

/// The name weights errors give for where the weights came from.
fn weights_origin(weights: &ModelWeights) -> String {
    match weights {
        ModelWeights::Uniform => "uniform weights".to_owned(),
        ModelWeights::File(path) => format!("--model-weights {}", path.display()),
        ModelWeights::Recorded(_) => "the manifest's library weights".to_owned(),
    }
}

/// Each model's weight, in library order.
fn resolve_weights(
    spec: &LibrarySpec,
    loaded: &library::ModelLibrary,
    library_ids: &[String],
    ids: &[String],
) -> Result<Vec<f64>, LibraryError> {
    match &spec.weights {
        ModelWeights::Uniform => Ok(vec![1.0; library_ids.len()]),
        ModelWeights::Recorded(by_source) => Ok(library_ids
            .iter()
            .map(|id| by_source.get(id).copied().unwrap_or(1.0))
            .collect()),
        ModelWeights::File(path) => {
            let lines = read_weights_file(path)?;
            let mut weights = vec![1.0; library_ids.len()];
            let elsewhere: BTreeSet<&str> = loaded
                .skipped
                .iter()
                .map(|s| s.id.as_str())
                .chain(loaded.other_category.iter().map(String::as_str))
                .collect();
            for line in lines {
                let position = library_ids
                    .iter()
                    .position(|id| *id == line.id)
                    .or_else(|| ids.iter().position(|id| *id == line.id));
                match position {
                    Some(k) => weights[k] = line.weight,
                    // A model of another category or a bad file: a weights file may serve
                    // several categories and policies.
                    None if elsewhere.contains(line.id.as_str()) => {}
                    None => {
                        return Err(LibraryError::UnknownModel {
                            path: path.clone(),
                            line: line.line,
                            id: line.id,
                            dir: spec.dir.clone(),
                        });
                    }
                }
            }
            Ok(weights)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dataset_ids_are_file_names_and_unique() {
        let ids: Vec<String> = [
            "chair/chair.obj",
            "chair/chair.glb",
            "a b/ü..x.obj",
            "../up.obj",
            "chair-chair.obj",
        ]
        .iter()
        .map(|s| (*s).to_owned())
        .collect();
        let out = dataset_model_ids(&ids);
        assert_eq!(out[0], "chair-chair");
        assert_eq!(out[1], "chair-chair-2");
        assert_eq!(out[4], "chair-chair-3");
        let unique: BTreeSet<&String> = out.iter().collect();
        assert_eq!(unique.len(), out.len());
        for id in &out {
            assert!(
                id.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-'),
                "{id}"
            );
            assert!(!id.is_empty() && !id.contains(".."));
        }
    }
}
