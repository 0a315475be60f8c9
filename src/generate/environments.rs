//! Environment maps from files (`[lighting] environment = "maps"`, `--environments DIR`): the
//! folder's equirectangular `.hdr` (Radiance RGBE) and `.exr` (OpenEXR, its RGB channels)
//! files, decoded, prefiltered and kept in a bounded cache.
//!
//! Every file under the folder (recursively, at most [`MAX_ENVIRONMENT_DEPTH`] levels; by
//! extension, case insensitive; hidden files and folders left out) is one map; they are sorted
//! by relative path, and a sample's map index points into that list. Every map is decoded and
//! prefiltered once when the folder is opened, so a corrupt or unsupported file stops the run
//! before anything is written; at most [`DEFAULT_ENVIRONMENT_CACHE_MAPS`] prefiltered maps
//! stay in memory (least recently used evicted, decoded again when drawn), so memory does not
//! grow with the run's length. A prefiltered map depends only on its file, so the output bytes
//! do not depend on the cache.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use super::file_set::{self, ListError};
use crate::dataset::manifest::FileSetRecord;
use crate::render::ibl::{EnvironmentMap, Prefiltered, prefilter};

/// File extensions (lower case) taken as environment maps.
pub const ENVIRONMENT_EXTENSIONS: [&str; 2] = ["hdr", "exr"];
/// Deepest folder nesting the listing descends into.
pub const MAX_ENVIRONMENT_DEPTH: usize = 16;
/// Prefiltered maps kept in memory (each about 100 KB with its specular chain).
pub const DEFAULT_ENVIRONMENT_CACHE_MAPS: usize = 64;

/// Why the environment maps cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EnvironmentError {
    /// A folder or file could not be read.
    #[error("{}: {error}", path.display())]
    Io {
        /// The folder or file.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The path is not a folder.
    #[error("{}: not a directory", path.display())]
    NotADirectory {
        /// The path given.
        path: PathBuf,
    },
    /// The folder holds no map.
    #[error("{}: no environment map (.hdr, .exr) in the directory or below", dir.display())]
    NoMaps {
        /// The folder.
        dir: PathBuf,
    },
    /// The maps are not the ones a run began with.
    #[error(
        "{}: the environment maps changed since the run began: {detail}; restore them, or \
         start a new run",
        dir.display()
    )]
    Changed {
        /// The folder.
        dir: PathBuf,
        /// What differs.
        detail: String,
    },
    /// A file cannot be decoded as an environment map.
    #[error("{}: not a readable environment map: {detail}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        detail: String,
    },
}

/// Reads an equirectangular `.hdr` or `.exr` file as linear RGB radiance (an EXR's alpha is
/// ignored; negative and non-finite values are refused).
pub fn read_environment_map(path: &Path) -> Result<EnvironmentMap, EnvironmentError> {
    let decode = |detail: String| EnvironmentError::Decode {
        path: path.to_owned(),
        detail,
    };
    let image = image::ImageReader::open(path)
        .map_err(|error| EnvironmentError::Io {
            path: path.to_owned(),
            error,
        })?
        .with_guessed_format()
        .map_err(|e| decode(e.to_string()))?;
    let format = image.format();
    if !matches!(
        format,
        Some(image::ImageFormat::Hdr | image::ImageFormat::OpenExr)
    ) {
        return Err(decode(format!(
            "unsupported format {}; use Radiance .hdr or OpenEXR .exr",
            format.map_or("unknown".to_owned(), |f| format!("{f:?}"))
        )));
    }
    let rgb = image
        .decode()
        .map_err(|e| decode(e.to_string()))?
        .into_rgb32f();
    let (width, height) = rgb.dimensions();
    let texels = rgb.pixels().map(|p| p.0).collect();
    EnvironmentMap::new(width, height, texels).map_err(|e| decode(e.to_string()))
}

impl From<ListError> for EnvironmentError {
    fn from(error: ListError) -> Self {
        match error {
            ListError::Io { path, error } => Self::Io { path, error },
            ListError::NotADirectory { path } => Self::NotADirectory { path },
            ListError::Empty { dir } => Self::NoMaps { dir },
        }
    }
}

/// The maps of a run.
pub struct EnvironmentMaps {
    dir: PathBuf,
    /// The full path of each map, in the order of `record.files`.
    files: Vec<PathBuf>,
    /// What the manifest records of the folder.
    record: FileSetRecord,
    capacity: usize,
    specular: bool,
    cache: Mutex<MapCache>,
}

impl std::fmt::Debug for EnvironmentMaps {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnvironmentMaps")
            .field("dir", &self.dir)
            .field("maps", &self.files.len())
            .field("capacity", &self.capacity)
            .finish_non_exhaustive()
    }
}

#[derive(Default)]
struct MapCache {
    tick: u64,
    entries: BTreeMap<usize, (Arc<Prefiltered>, u64)>,
}

impl EnvironmentMaps {
    /// Lists, decodes and prefilters the maps under `dir`, keeping at most `capacity`
    /// prefiltered (at least one); `specular` also builds each map's specular chain.
    pub fn open(dir: &Path, capacity: usize, specular: bool) -> Result<Self, EnvironmentError> {
        let (records, files): (Vec<_>, Vec<_>) =
            file_set::list(dir, &ENVIRONMENT_EXTENSIONS, MAX_ENVIRONMENT_DEPTH)?
                .into_iter()
                .unzip();
        let maps = Self {
            dir: dir.to_owned(),
            files,
            record: file_set::record(dir, records),
            capacity: capacity.max(1),
            specular,
            cache: Mutex::new(MapCache::default()),
        };
        for index in 0..maps.files.len() {
            maps.prefiltered(index)?;
        }
        Ok(maps)
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Number of maps.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    /// Whether there is no map (never, once opened).
    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }

    /// The relative path of map `index`.
    pub fn relative_path(&self, index: usize) -> Option<&str> {
        self.record.files.get(index).map(|f| f.path.as_str())
    }

    /// What the manifest records.
    pub fn record(&self) -> &FileSetRecord {
        &self.record
    }

    /// Checks that these are the maps `recorded` describes (a resumed run or another shard):
    /// the same relative paths and sizes.
    pub fn check_matches(&self, recorded: &FileSetRecord) -> Result<(), EnvironmentError> {
        match file_set::difference(&self.record, recorded) {
            None => Ok(()),
            Some(detail) => Err(EnvironmentError::Changed {
                dir: self.dir.clone(),
                detail,
            }),
        }
    }

    /// Map `index`, prefiltered (from the cache, or decoded again).
    pub fn prefiltered(&self, index: usize) -> Result<Arc<Prefiltered>, EnvironmentError> {
        let index = index.min(self.files.len().saturating_sub(1));
        {
            let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
            cache.tick += 1;
            let tick = cache.tick;
            if let Some((map, used)) = cache.entries.get_mut(&index) {
                *used = tick;
                return Ok(Arc::clone(map));
            }
        }
        let map = read_environment_map(&self.files[index])?;
        let prefiltered = Arc::new(prefilter(&map, self.specular));
        let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        cache.tick += 1;
        let tick = cache.tick;
        cache
            .entries
            .insert(index, (Arc::clone(&prefiltered), tick));
        while cache.entries.len() > self.capacity {
            let oldest = cache
                .entries
                .iter()
                .min_by_key(|(_, (_, used))| *used)
                .map(|(&k, _)| k);
            match oldest {
                Some(k) => {
                    cache.entries.remove(&k);
                }
                None => break,
            }
        }
        Ok(prefiltered)
    }

    /// Prefiltered maps held now.
    pub fn cached(&self) -> usize {
        self.cache
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .entries
            .len()
    }
}
