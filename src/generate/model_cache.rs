//! The cache of a run's models: models are built (procedural) or loaded (library) on first
//! use, written into the dataset's `models/`, uploaded once, and kept within a memory budget
//! by evicting the least recently used. A model is a pure function of the run seed and its
//! index (procedural) or of its file and the loader options (library), so an evicted model
//! comes back bit for bit when a later sample draws it again.

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use super::model_library::{ModelSource, mesh_cpu_bytes};
use super::{GenerateConfig, GenerateError};
use crate::dataset::manifest::ModelInfo;
use crate::mesh::Mesh;
use crate::render::{ModelHandle, Renderer};

/// Default budget for cached models, CPU and GPU copies together.
pub const DEFAULT_MODEL_CACHE_BYTES: u64 = 256 << 20;

/// Approximate bytes a cached mesh occupies, its CPU and device copies together.
fn mesh_bytes(mesh: &Mesh) -> u64 {
    mesh_cpu_bytes(mesh) + crate::render::device_bytes(mesh)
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
}
