//! Distractors from model files (`distractors.files`, `--distractor-models DIR`): the OBJ,
//! glTF and GLB files under the folder, loaded once when the run starts and kept in memory.
//!
//! The folder is searched and every file loaded as the target model library's are
//! ([`crate::mesh::library::load_models`]): recursively, hidden entries left out, sorted by
//! relative path, cleaned and normalised into the canonical object frame (centred on its 3D
//! box, +y up). Scale: a catalog or sidecar size where one is given, else the file's own units
//! as metres (times a sidecar's or catalog's `unit_m`); there is no size prior, since a
//! distractor has no category. A file that fails to load stops the run before anything is
//! written, naming the file (the target library's default policy, `--on-bad-model fail`).
//! A distractor's model is its index into the sorted list; annotations name it by its path
//! relative to the folder. The manifest records the folder's files and sizes
//! ([`FileSetRecord`]), so a resumed run or a shard refuses another set.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::file_set;
use crate::dataset::manifest::{FileRecord, FileSetRecord};
use crate::mesh::Mesh;
use crate::mesh::library::{
    self, CatalogChoice, LibraryOptions, LoadError, LoadOptions, OnBadModel, ScaleFrom,
};

/// Why the distractor model files cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DistractorFilesError {
    /// The folder cannot be listed, or a file failed to load (the error names it).
    #[error("distractor models: {0}")]
    Load(#[from] LoadError),
    /// The folder holds no model file.
    #[error(
        "{}: no distractor model file (.obj, .gltf, .glb) in the directory or below",
        dir.display()
    )]
    Empty {
        /// The folder.
        dir: PathBuf,
    },
    /// A file's size could not be read.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The files are not the ones a run began with.
    #[error(
        "{}: the distractor model files changed since the run began: {detail}; restore them, \
         or start a new run",
        dir.display()
    )]
    Changed {
        /// The folder.
        dir: PathBuf,
        /// What differs.
        detail: String,
    },
    /// A distractor names a file the folder does not hold.
    #[error("no distractor model {index} in a folder of {count}")]
    UnknownFile {
        /// The index asked for.
        index: u32,
        /// The number of files.
        count: usize,
    },
}

/// The distractor model files of a run, loaded.
pub struct DistractorFiles {
    dir: PathBuf,
    /// Each file's path relative to `dir`, `/` separated, in index order.
    ids: Vec<String>,
    meshes: Vec<Arc<Mesh>>,
    record: FileSetRecord,
}

impl std::fmt::Debug for DistractorFiles {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DistractorFiles")
            .field("dir", &self.dir)
            .field("files", &self.ids.len())
            .field("fingerprint", &self.record.fingerprint)
            .finish_non_exhaustive()
    }
}

impl DistractorFiles {
    /// Lists and loads every model file under `dir` (see the module documentation).
    pub fn open(dir: &Path) -> Result<Self, DistractorFilesError> {
        let options = LibraryOptions {
            load: LoadOptions {
                axes: None,
                scale_from: ScaleFrom::Auto,
                unit_m: None,
                size_prior: None,
                catalog: CatalogChoice::Discover,
                root: None,
            },
            on_bad_model: OnBadModel::Fail,
        };
        let loaded = match library::load_models(dir, None, &options) {
            Ok(loaded) => loaded,
            Err(LoadError::NoUsableModel { dir, .. }) => {
                return Err(DistractorFilesError::Empty { dir });
            }
            Err(e) => return Err(e.into()),
        };
        let mut ids = Vec::with_capacity(loaded.models.len());
        let mut meshes = Vec::with_capacity(loaded.models.len());
        let mut files = Vec::with_capacity(loaded.models.len());
        for model in loaded.models {
            let path = &model.model.source;
            let bytes = std::fs::metadata(path)
                .map_err(|error| DistractorFilesError::Io {
                    path: path.clone(),
                    error,
                })?
                .len();
            files.push(FileRecord {
                path: model.id.clone(),
                bytes,
            });
            ids.push(model.id);
            meshes.push(Arc::new(model.model.mesh));
        }
        Ok(Self {
            dir: dir.to_owned(),
            ids,
            meshes,
            record: file_set::record(dir, files),
        })
    }

    /// The number of files.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether there are none (never, for an opened folder).
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Each file's path relative to the folder, in index order: the model ids annotations
    /// record.
    pub fn ids(&self) -> &[String] {
        &self.ids
    }

    /// What the manifest records of the folder.
    pub fn record(&self) -> &FileSetRecord {
        &self.record
    }

    /// Checks that these are the files `recorded` lists (a resumed run, a shard, a replay).
    pub fn check_matches(&self, recorded: &FileSetRecord) -> Result<(), DistractorFilesError> {
        match file_set::difference(&self.record, recorded) {
            None => Ok(()),
            Some(detail) => Err(DistractorFilesError::Changed {
                dir: self.dir.clone(),
                detail,
            }),
        }
    }

    /// The mesh of file `index`.
    pub fn mesh(&self, index: u32) -> Result<Arc<Mesh>, DistractorFilesError> {
        self.meshes
            .get(index as usize)
            .cloned()
            .ok_or(DistractorFilesError::UnknownFile {
                index,
                count: self.meshes.len(),
            })
    }
}
