//! A sample's distractors (`[distractors]`): which models, where, and their meshes on the
//! device.
//!
//! Every draw comes from the sample's own distractor stream
//! (`derive_seed(sample seed, Stream::Distractors)`), so distractors leave the targets, the
//! view, the randomisation and the environment exactly as without them. Draw order: the count
//! (only when `min < max`); per distractor its source (procedural, primitive or file, by
//! weight), then its category and pool index (procedural), its shape and pool index
//! (primitive) or its file index (file), then whether it stands in front and its spread; then
//! the placement ([`crate::scene::layout::place_distractors`]). A procedural distractor is
//! model `index` of its category's pool (`procedural::pool_model`, the same model a run of that
//! category renders under the same id); a primitive is `procedural::primitive::primitive_model`;
//! a file distractor is one of the run's [`super::DistractorFiles`]. None is written to
//! `models/`: procedural and primitive ones are rebuilt from the run seed and the scene, file
//! ones read from their folder. With `files = 0` (the default) the draws are those of a run
//! without file distractors, draw for draw.

use std::collections::HashMap;
use std::sync::Arc;

use nalgebra::Vector3;
use rand::RngExt as _;

use super::sample::PlacedDistractor;
use super::{GenerateConfig, GenerateError};
use crate::camera::Pose;
use crate::category::Category;
use crate::mesh::Mesh;
use crate::procedural::primitive::{DistractorModel, PrimitiveShape};
use crate::render::{ModelHandle, RenderError, Renderer};
use crate::scene::DistractorsSpec;
use crate::scene::layout::{DistractorRequest, compose, place_distractors};
use crate::seed::{Stream, SynthRng, derive_seed, rng_from_seed};

/// Primitives per shape a run draws from.
pub const PRIMITIVE_POOL: u64 = 64;

struct CachedModel {
    mesh: Arc<Mesh>,
    handle: ModelHandle,
    bytes: u64,
    last_used: u64,
}

/// The distractor models on the device, least recently used evicted beyond a budget; those of
/// the sample being drawn are never evicted.
pub(super) struct DistractorCache {
    budget_bytes: u64,
    used_bytes: u64,
    clock: u64,
    pinned_from: u64,
    entries: HashMap<DistractorModel, CachedModel>,
}

impl DistractorCache {
    /// An empty cache with a budget.
    pub fn new(budget_bytes: u64) -> Self {
        Self {
            budget_bytes,
            used_bytes: 0,
            clock: 0,
            pinned_from: 1,
            entries: HashMap::new(),
        }
    }

    /// Starts a new sample: models fetched from now on stay cached until the next call.
    pub fn begin_sample(&mut self) {
        self.pinned_from = self.clock + 1;
    }

    /// The mesh and device handle of `model`, built and uploaded on first use.
    pub fn get(
        &mut self,
        config: &GenerateConfig,
        renderer: &mut Renderer,
        model: DistractorModel,
    ) -> Result<(Arc<Mesh>, ModelHandle), GenerateError> {
        self.clock += 1;
        if !self.entries.contains_key(&model) {
            let mesh = distractor_mesh(config, model)?;
            let bytes =
                super::model_library::mesh_cpu_bytes(&mesh) + crate::render::device_bytes(&mesh);
            while self.used_bytes + bytes > self.budget_bytes {
                let pinned_from = self.pinned_from;
                let Some(&oldest) = self
                    .entries
                    .iter()
                    .filter(|(_, e)| e.last_used < pinned_from)
                    .min_by_key(|(_, e)| e.last_used)
                    .map(|(k, _)| k)
                else {
                    break;
                };
                if let Some(entry) = self.entries.remove(&oldest) {
                    renderer.remove(entry.handle);
                    self.used_bytes -= entry.bytes;
                }
            }
            let handle = renderer.upload(&mesh)?;
            self.used_bytes += bytes;
            self.entries.insert(
                model,
                CachedModel {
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
            .get_mut(&model)
            .ok_or(RenderError::UnknownModel(usize::MAX))?;
        entry.last_used = clock;
        Ok((Arc::clone(&entry.mesh), entry.handle))
    }
}

/// The mesh of a distractor's model: built from the run seed and the scene (procedural,
/// primitive) or the run's loaded file.
pub fn distractor_mesh(
    config: &GenerateConfig,
    model: DistractorModel,
) -> Result<Arc<Mesh>, GenerateError> {
    if let DistractorModel::File(index) = model {
        let files = config
            .distractor_files
            .as_deref()
            .ok_or(GenerateError::NoDistractorFiles)?;
        return Ok(files.mesh(index)?);
    }
    let size = config.scene.distractors().primitive_size_m;
    model
        .build(config.seed, [size.min, size.max])
        .map(Arc::new)
        .ok_or(GenerateError::NoDistractorFiles)
}

/// A placed distractor and its model.
#[derive(Clone, Debug)]
pub struct DrawnDistractor {
    /// Where it stands and what it is.
    pub placed: PlacedDistractor,
    /// Its model.
    pub model: DistractorModel,
    /// `group_from_object`, for the room around it.
    pub group_from_object: Pose,
}

/// Draws one distractor's model (2 or 3 draws: source, then category or shape, then index;
/// file distractors: source, then file index). `file_count` is the number of distractor model
/// files; with none, or `files = 0`, the draws are exactly those of procedural and primitive
/// distractors alone.
fn draw_model(
    rng: &mut SynthRng,
    spec: &DistractorsSpec,
    categories: &[Category],
    procedural_models: u32,
    file_count: usize,
) -> DistractorModel {
    if spec.files > 0.0 && file_count > 0 {
        let procedural = if categories.is_empty() {
            0.0
        } else {
            spec.procedural
        };
        let u = rng.random::<f64>() * (procedural + spec.primitives + spec.files);
        if u >= procedural + spec.primitives {
            let index = rng.random_range(0..file_count);
            return DistractorModel::File(u32::try_from(index).unwrap_or(u32::MAX));
        }
        if u < procedural {
            let category = categories[rng.random_range(0..categories.len())];
            return DistractorModel::Procedural(
                category,
                rng.random_range(0..u64::from(procedural_models.max(1))),
            );
        }
        let shape = PrimitiveShape::ALL[rng.random_range(0..PrimitiveShape::ALL.len())];
        return DistractorModel::Primitive(shape, rng.random_range(0..PRIMITIVE_POOL));
    }
    let total = spec.procedural + spec.primitives;
    let procedural = !categories.is_empty() && rng.random::<f64>() * total < spec.procedural;
    if procedural {
        let category = categories[rng.random_range(0..categories.len())];
        DistractorModel::Procedural(
            category,
            rng.random_range(0..u64::from(procedural_models.max(1))),
        )
    } else {
        let shape = PrimitiveShape::ALL[rng.random_range(0..PrimitiveShape::ALL.len())];
        DistractorModel::Primitive(shape, rng.random_range(0..PRIMITIVE_POOL))
    }
}

/// Draws and places the distractors of the sample with seed `sample_seed`: see the module
/// documentation. `mesh_of` hands out each drawn model's mesh (for its box), `targets` holds
/// each target's `group_from_object` and dims, `first_instance_id` the mask value of the first
/// distractor.
pub(super) fn draw_distractors(
    config: &GenerateConfig,
    mesh_of: &mut dyn FnMut(DistractorModel) -> Result<Arc<Mesh>, GenerateError>,
    sample_seed: u64,
    targets: &[(Pose, Vector3<f64>)],
    group_dims: &Vector3<f64>,
    camera_from_group: &Pose,
    first_instance_id: u32,
) -> Result<Vec<DrawnDistractor>, GenerateError> {
    let spec = config.scene.distractors();
    if spec.max == 0 {
        return Ok(Vec::new());
    }
    let mut rng = rng_from_seed(derive_seed(sample_seed, Stream::Distractors, &[]));
    let count = if spec.min == spec.max {
        spec.min
    } else {
        rng.random_range(spec.min..=spec.max)
    };
    let categories = spec.categories_for(&config.scene.target_categories());
    let procedural_models = config.scene.objects().procedural_models;
    let files = config.distractor_files.as_deref();
    if spec.draws_files() && files.is_none() {
        return Err(GenerateError::NoDistractorFiles);
    }
    let file_ids = files.map_or(&[][..], |f| f.ids());
    let mut chosen = Vec::with_capacity(count as usize);
    for _ in 0..count {
        let model = draw_model(
            &mut rng,
            spec,
            &categories,
            procedural_models,
            file_ids.len(),
        );
        let in_front = rng.random::<f64>() < spec.in_front_probability;
        let spread_m = spec.spread_m.sample(&mut rng);
        chosen.push((model, in_front, spread_m));
    }
    let mut models = Vec::with_capacity(chosen.len());
    let mut requests = Vec::with_capacity(chosen.len());
    for &(model, in_front, spread_m) in &chosen {
        let mesh = mesh_of(model)?;
        requests.push(DistractorRequest {
            dims: mesh.dims(),
            in_front,
            spread_m,
        });
        models.push(model);
    }
    let placed = place_distractors(&mut rng, targets, group_dims, camera_from_group, &requests);
    let mut out = Vec::new();
    for ((model, request), group_from_object) in models.into_iter().zip(&requests).zip(placed) {
        let Some(group_from_object) = group_from_object else {
            continue;
        };
        let (category, shape) = match model {
            DistractorModel::Procedural(category, _) => (Some(category), None),
            DistractorModel::Primitive(shape, _) => (None, Some(shape.name())),
            DistractorModel::File(_) => (None, None),
        };
        let kind = model.kind();
        let (id, source) = model.id_and_source(file_ids);
        out.push(DrawnDistractor {
            placed: PlacedDistractor {
                instance_id: first_instance_id + out.len() as u32,
                kind,
                category,
                shape,
                model: crate::dataset::ModelRef { id, source },
                dims: request.dims,
                camera_from_object: compose(camera_from_group, &group_from_object),
                in_front: request.in_front,
            },
            model,
            group_from_object,
        });
    }
    Ok(out)
}
