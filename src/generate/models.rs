//! The run's models and where they come from: the category's procedural pool, or a library of
//! model files (`--models DIR`). Either way a sample draws a model index with a
//! [`ModelSampler`] from its own RNG, so sample `i` depends only on `(seed, draw key, i)`; models are
//! built (or loaded) on first use, written into the dataset's `models/`, uploaded once, and
//! kept within a memory budget by evicting the least recently used. A model is a pure function
//! of the run seed and its index (procedural) or of its file and the loader options (library),
//! so an evicted model comes back bit for bit when a later sample draws it again.
//!
//! # Libraries
//!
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

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rand::RngExt as _;
use rayon::prelude::*;

use super::{GenerateConfig, GenerateError};
use crate::category::Category;
use crate::dataset::manifest::{LibraryModelRecord, LibraryRecord, ModelInfo, SkippedModelRecord};
use crate::mesh::Mesh;
use crate::mesh::library::{
    self, Catalog, CatalogChoice, LibraryOptions, LoadError, LoadOptions, OnBadModel, ScaleFrom,
};
use crate::mesh::normalise::{Axis, AxisConvention, SizePrior};
use crate::render::{ModelHandle, Renderer};
use crate::seed::{rng_from_seed, sample_seed};

/// Default budget for cached models, CPU and GPU copies together.
pub const DEFAULT_MODEL_CACHE_BYTES: u64 = 256 << 20;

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

/// Draws model indices: uniformly, or in proportion to weights.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelSampler {
    /// Number of models.
    count: usize,
    /// Running sums of the weights; empty for a uniform draw.
    cumulative: Vec<f64>,
}

impl ModelSampler {
    /// Every one of `count` models equally likely.
    pub fn uniform(count: usize) -> Self {
        Self {
            count,
            cumulative: Vec::new(),
        }
    }

    /// Models drawn in proportion to `weights` (`(id, weight)`, the ids only for messages).
    /// Weights must be finite and non-negative, and at least one positive; `origin` names
    /// where they came from in the error. Equal weights draw exactly as [`Self::uniform`].
    pub fn weighted(weights: &[(String, f64)], origin: &str) -> Result<Self, LibraryError> {
        for (id, weight) in weights {
            if !(weight.is_finite() && *weight >= 0.0) {
                return Err(LibraryError::InvalidWeight {
                    origin: origin.to_owned(),
                    id: id.clone(),
                    weight: *weight,
                });
            }
        }
        if weights.is_empty() || weights.iter().all(|(_, w)| *w == 0.0) {
            return Err(LibraryError::AllWeightsZero {
                origin: origin.to_owned(),
            });
        }
        let first = weights[0].1;
        if weights.iter().all(|(_, w)| *w == first) {
            return Ok(Self::uniform(weights.len()));
        }
        let mut sum = 0.0;
        let cumulative = weights
            .iter()
            .map(|(_, w)| {
                sum += w;
                sum
            })
            .collect();
        Ok(Self {
            count: weights.len(),
            cumulative,
        })
    }

    /// The number of models.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The probability of drawing model `index`.
    pub fn probability(&self, index: usize) -> f64 {
        if index >= self.count {
            return 0.0;
        }
        match self.cumulative.last() {
            None => 1.0 / self.count as f64,
            Some(total) => {
                let before = if index == 0 {
                    0.0
                } else {
                    self.cumulative[index - 1]
                };
                (self.cumulative[index] - before) / total
            }
        }
    }

    /// Draws one model index. A uniform draw takes one `random_range(0..count)`, a weighted
    /// one a `random::<f64>()` scaled by the total weight; zero-weight models are never drawn.
    pub fn draw(&self, rng: &mut impl rand::Rng) -> usize {
        let Some(&total) = self.cumulative.last() else {
            return rng.random_range(0..self.count as u64) as usize;
        };
        let x = rng.random::<f64>() * total;
        // The first model whose running sum exceeds x; a zero weight repeats the sum before it
        // and so is never the first.
        let k = self.cumulative.partition_point(|&c| c <= x);
        if k < self.count {
            return k;
        }
        // x rounded up to the total: the last model with a positive weight.
        (1..=self.count)
            .rev()
            .find(|&k| self.probability(k - 1) > 0.0)
            .map_or(0, |k| k - 1)
    }
}

/// The model index sample `image_id` of a one-object run (`objects.min = objects.max = 1`) with
/// seed `run_seed` and draw key `draw_key` ([`super::GenerateConfig::draw_key`]) draws: the first
/// draw from the sample's RNG, exactly as `synth generate` makes it. With several objects per
/// image the count may be drawn first (see `generate::render_sample`).
pub fn draw_model_index(
    sampler: &ModelSampler,
    run_seed: u64,
    draw_key: u64,
    image_id: u64,
) -> usize {
    let mut rng = rng_from_seed(sample_seed(run_seed, draw_key, image_id));
    sampler.draw(&mut rng)
}

/// Why a library cannot be used for a run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LibraryError {
    /// A model file or the directory failed to load.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// The weights file cannot be read.
    #[error("{path}: cannot read the weights file: {source}")]
    WeightsRead {
        /// The weights file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A line of the weights file is malformed.
    #[error("{path}:{line}: {problem}")]
    WeightsSyntax {
        /// The weights file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        problem: String,
    },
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
    /// A weight is negative, NaN or infinite.
    #[error("{origin}: model {id}: weight {weight} is not a finite number >= 0")]
    InvalidWeight {
        /// Where the weights came from.
        origin: String,
        /// The model.
        id: String,
        /// The weight.
        weight: f64,
    },
    /// Every weight is zero.
    #[error("{origin}: every model's weight is zero; at least one must be positive")]
    AllWeightsZero {
        /// Where the weights came from.
        origin: String,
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

/// Where a library run's sampling weights come from.
#[derive(Clone, Debug, Default, PartialEq)]
#[non_exhaustive]
pub enum ModelWeights {
    /// Every model equally likely.
    #[default]
    Uniform,
    /// A weights file (`--model-weights`): one `ID WEIGHT` per line.
    File(PathBuf),
    /// Weights by model source (library id), as a manifest recorded them; a resumed run takes
    /// them from there.
    Recorded(BTreeMap<String, f64>),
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
    fingerprint: u64,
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

/// 64-bit FNV-1a over 8-byte words: a stable (machine-, run- and Rust-version-independent)
/// fingerprint for telling whether model contents changed. Not for adversarial input.
#[derive(Clone, Copy)]
pub(super) struct Fingerprint(u64);

impl Fingerprint {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;

    pub(super) fn new() -> Self {
        Self(Self::OFFSET)
    }

    pub(super) fn word(&mut self, w: u64) {
        self.0 = (self.0 ^ w).wrapping_mul(Self::PRIME);
    }

    pub(super) fn bytes(&mut self, bytes: &[u8]) {
        self.word(bytes.len() as u64);
        let mut chunks = bytes.chunks_exact(8);
        for chunk in &mut chunks {
            let mut w = [0u8; 8];
            w.copy_from_slice(chunk);
            self.word(u64::from_le_bytes(w));
        }
        let mut last = [0u8; 8];
        last[..chunks.remainder().len()].copy_from_slice(chunks.remainder());
        self.word(u64::from_le_bytes(last));
    }

    fn floats(&mut self, values: impl Iterator<Item = f32>) {
        for v in values {
            self.word(u64::from(v.to_bits()));
        }
    }

    pub(super) fn hex(self) -> String {
        format!("{:016x}", self.0)
    }
}

/// The fingerprint of a mesh: positions, normals, UVs, triangles, materials and texels.
fn mesh_fingerprint(mesh: &Mesh) -> u64 {
    let mut h = Fingerprint::new();
    h.word(mesh.positions.len() as u64);
    h.floats(mesh.positions.iter().flatten().copied());
    h.floats(mesh.normals.iter().flatten().copied());
    h.word(mesh.uvs.len() as u64);
    h.floats(mesh.uvs.iter().flatten().copied());
    h.word(mesh.triangles.len() as u64);
    for t in &mesh.triangles {
        h.word(u64::from(t[0]) | u64::from(t[1]) << 32);
        h.word(u64::from(t[2]));
    }
    for &m in &mesh.triangle_materials {
        h.word(u64::from(m));
    }
    h.word(mesh.materials.len() as u64);
    for m in &mesh.materials {
        h.bytes(m.name.as_bytes());
        h.floats(m.base_color.iter().copied());
        match &m.base_color_texture {
            None => h.word(0),
            Some(t) => {
                h.word(1);
                h.bytes(t.name.as_bytes());
                h.word(u64::from(t.image.width()) | u64::from(t.image.height()) << 32);
                h.bytes(t.image.as_raw());
            }
        }
    }
    h.0
}

/// Approximate bytes a mesh occupies on the CPU (positions, normals, UVs, triangles,
/// material indices, decoded textures).
fn mesh_cpu_bytes(mesh: &Mesh) -> u64 {
    let vertex = std::mem::size_of::<[f32; 3]>() * 2 + std::mem::size_of::<[f32; 2]>();
    let triangle = std::mem::size_of::<[u32; 3]>() + std::mem::size_of::<u32>();
    let (textures, _) = crate::mesh::obj::distinct_textures(mesh);
    let texels: u64 = textures
        .iter()
        .map(|t| u64::from(t.image.width()) * u64::from(t.image.height()) * TEXEL_BYTES)
        .sum();
    (mesh.positions.len() * vertex + mesh.triangles.len() * triangle) as u64 + texels
}

/// Approximate bytes a cached mesh occupies, its CPU and device copies together.
fn mesh_bytes(mesh: &Mesh) -> u64 {
    mesh_cpu_bytes(mesh) + crate::render::device_bytes(mesh)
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

/// One line of a weights file.
#[derive(Clone, Debug, PartialEq)]
pub struct WeightLine {
    /// 1-based line number.
    pub line: usize,
    /// The model: its library id (path relative to the library directory) or dataset id.
    pub id: String,
    /// Its weight.
    pub weight: f64,
}

/// Reads a weights file: one `ID WEIGHT` per line, the weight the last whitespace-separated
/// field (so ids may hold spaces); blank lines and lines starting with `#` are ignored.
pub fn read_weights_file(path: &Path) -> Result<Vec<WeightLine>, LibraryError> {
    let text = std::fs::read_to_string(path).map_err(|source| LibraryError::WeightsRead {
        path: path.to_owned(),
        source,
    })?;
    let mut lines = Vec::new();
    let mut seen = BTreeMap::new();
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let syntax = |problem: String| LibraryError::WeightsSyntax {
            path: path.to_owned(),
            line,
            problem,
        };
        let Some((id, weight)) = trimmed.rsplit_once(char::is_whitespace) else {
            return Err(syntax(format!("expected `ID WEIGHT`, got {trimmed:?}")));
        };
        let id = id.trim().to_owned();
        let weight: f64 = weight
            .parse()
            .map_err(|_| syntax(format!("weight {weight:?} is not a number")))?;
        if !(weight.is_finite() && weight >= 0.0) {
            return Err(LibraryError::InvalidWeight {
                origin: format!("{}:{line}", path.display()),
                id,
                weight,
            });
        }
        if let Some(first) = seen.insert(id.clone(), line) {
            return Err(syntax(format!(
                "model {id:?} is already given on line {first}"
            )));
        }
        lines.push(WeightLine { line, id, weight });
    }
    Ok(lines)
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
                fingerprint: Fingerprint(m.fingerprint).hex(),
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
    fn mesh(&self, index: u64) -> Result<(ModelInfo, Arc<Mesh>), LibraryError> {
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

/// A cached model.
pub(super) struct PoolEntry {
    /// What the manifest says about it.
    pub info: ModelInfo,
    /// The mesh, shared with encoder threads (amodal boxes).
    pub mesh: Arc<Mesh>,
    /// Its buffers on the device.
    pub handle: ModelHandle,
    bytes: u64,
    last_used: u64,
}

/// Model `index` of the run's source and its description.
fn source_model(
    config: &GenerateConfig,
    index: u64,
) -> Result<(ModelInfo, Arc<Mesh>), GenerateError> {
    match &config.models {
        ModelSource::Procedural => {
            let (info, mesh) = super::pool_model_info(config, index)?;
            Ok((info, Arc::new(mesh)))
        }
        ModelSource::Library(library) => Ok(library.mesh(index)?),
    }
}

/// Writes a model into the dataset's `models/` (OBJ, MTL and textures).
pub(super) fn write_model(
    config: &GenerateConfig,
    info: &ModelInfo,
    mesh: &Mesh,
) -> Result<(), GenerateError> {
    let path = config.out_dir.join(&info.file);
    let comment = match &config.models {
        ModelSource::Procedural => format!("synth procedural model {} ({})", info.id, info.variant),
        ModelSource::Library(_) => format!(
            "synth library model {} from {}\nobject frame: metres, origin at the box centre, +y \
             up, front towards +z",
            info.id, info.source
        ),
    };
    crate::mesh::obj::write_obj(mesh, &path, &comment).map_err(|err| GenerateError::Model {
        id: info.id.clone(),
        detail: err.to_string(),
    })?;
    Ok(())
}

/// The cache of a run's models.
pub(super) struct ModelCache {
    budget_bytes: u64,
    used_bytes: u64,
    clock: u64,
    /// Entries used at or after this clock belong to the sample being drawn: never evicted.
    pinned_from: u64,
    entries: HashMap<u64, PoolEntry>,
    /// Every model drawn so far, by index, cached or not.
    infos: BTreeMap<u64, ModelInfo>,
}

impl ModelCache {
    /// An empty cache with a budget.
    pub fn new(budget_bytes: u64) -> Self {
        Self {
            budget_bytes,
            used_bytes: 0,
            clock: 0,
            pinned_from: 1,
            entries: HashMap::new(),
            infos: BTreeMap::new(),
        }
    }

    /// Every model drawn so far.
    pub fn infos(&self) -> &BTreeMap<u64, ModelInfo> {
        &self.infos
    }

    /// Starts a new sample: models fetched from now on stay cached (even over the budget) until
    /// the next call, so that every model of one image is on the device together.
    pub fn begin_sample(&mut self) {
        self.pinned_from = self.clock + 1;
    }

    /// Model `index`, built or loaded, written to the dataset (once per process, so a file
    /// torn by an earlier, killed process is written again) and uploaded if it is not cached.
    pub fn get(
        &mut self,
        config: &GenerateConfig,
        renderer: &mut Renderer,
        index: u64,
        write_model: &dyn Fn(&ModelInfo, &Mesh) -> Result<(), GenerateError>,
    ) -> Result<&PoolEntry, GenerateError> {
        self.clock += 1;
        if !self.entries.contains_key(&index) {
            let (info, mesh) = source_model(config, index)?;
            if !self.infos.contains_key(&index) {
                write_model(&info, &mesh)?;
            }
            let bytes = mesh_bytes(&mesh);
            self.evict_for(bytes, renderer);
            let handle = renderer.upload(&mesh)?;
            self.infos.insert(index, info.clone());
            self.used_bytes += bytes;
            self.entries.insert(
                index,
                PoolEntry {
                    info,
                    mesh,
                    handle,
                    bytes,
                    last_used: 0,
                },
            );
        }
        let clock = self.clock;
        let entry = self
            .entries
            .get_mut(&index)
            .ok_or(GenerateError::EncoderLost)?;
        entry.last_used = clock;
        Ok(entry)
    }

    /// Writes the models of `indices` that this process has not written (models only samples
    /// of an earlier, interrupted process drew) and returns the descriptions of all of them.
    pub fn write_remaining(
        &mut self,
        config: &GenerateConfig,
        indices: impl IntoIterator<Item = u64>,
        write_model: &dyn Fn(&ModelInfo, &Mesh) -> Result<(), GenerateError>,
    ) -> Result<Vec<ModelInfo>, GenerateError> {
        let mut infos = Vec::new();
        for index in indices {
            if let Some(info) = self.infos.get(&index) {
                infos.push(info.clone());
                continue;
            }
            let (info, mesh) = source_model(config, index)?;
            write_model(&info, &mesh)?;
            self.infos.insert(index, info.clone());
            infos.push(info);
        }
        Ok(infos)
    }

    /// Evicts least recently used models until `incoming` more bytes fit (or nothing is left).
    fn evict_for(&mut self, incoming: u64, renderer: &mut Renderer) {
        while self.used_bytes + incoming > self.budget_bytes {
            let pinned_from = self.pinned_from;
            let Some((&oldest, _)) = self
                .entries
                .iter()
                .filter(|(_, e)| e.last_used < pinned_from)
                .min_by_key(|(_, e)| e.last_used)
            else {
                break;
            };
            if let Some(entry) = self.entries.remove(&oldest) {
                renderer.remove(entry.handle);
                self.used_bytes -= entry.bytes;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mesh_bytes_grow_with_the_mesh() {
        let small = crate::procedural::build_model(crate::Category::Table, 1).mesh;
        let big = crate::procedural::build_model(crate::Category::Sofa, 1).mesh;
        assert!(mesh_bytes(&small) > 0);
        assert_eq!(
            mesh_bytes(&small) < mesh_bytes(&big),
            small.triangle_count() < big.triangle_count()
        );
    }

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

    #[test]
    fn fingerprints_see_any_change() {
        let mesh = crate::procedural::build_model(crate::Category::Chair, 4).mesh;
        let base = mesh_fingerprint(&mesh);
        assert_eq!(base, mesh_fingerprint(&mesh.clone()));
        let mut moved = mesh.clone();
        moved.positions[0][1] = f32::from_bits(moved.positions[0][1].to_bits() ^ 1);
        assert_ne!(base, mesh_fingerprint(&moved));
        let mut recoloured = mesh.clone();
        recoloured.materials[0].base_color[2] += 0.01;
        assert_ne!(base, mesh_fingerprint(&recoloured));
    }

    #[test]
    fn samplers_reject_bad_weights_and_skip_zero_weights() {
        let w = |v: &[f64]| -> Vec<(String, f64)> {
            v.iter()
                .enumerate()
                .map(|(k, &w)| (format!("m{k}"), w))
                .collect()
        };
        for bad in [&[1.0, -1.0][..], &[f64::NAN, 1.0], &[f64::INFINITY]] {
            assert!(matches!(
                ModelSampler::weighted(&w(bad), "test"),
                Err(LibraryError::InvalidWeight { .. })
            ));
        }
        assert!(matches!(
            ModelSampler::weighted(&w(&[0.0, 0.0]), "test"),
            Err(LibraryError::AllWeightsZero { .. })
        ));
        assert_eq!(
            ModelSampler::weighted(&w(&[2.0, 2.0, 2.0]), "test").expect("uniform"),
            ModelSampler::uniform(3)
        );
        let sampler = ModelSampler::weighted(&w(&[0.0, 1.0, 0.0, 3.0, 0.0]), "t").expect("ok");
        assert_eq!(sampler.probability(3), 0.75);
        let mut rng = rng_from_seed(5);
        for _ in 0..2000 {
            let k = sampler.draw(&mut rng);
            assert!(k == 1 || k == 3, "drew zero-weight model {k}");
        }
    }
}
