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
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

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

/// The maps of a run.
pub struct EnvironmentMaps {
    dir: PathBuf,
    /// Relative path and full path, sorted by relative path.
    files: Vec<(String, PathBuf)>,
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
        let meta = fs::metadata(dir).map_err(|error| EnvironmentError::Io {
            path: dir.to_owned(),
            error,
        })?;
        if !meta.is_dir() {
            return Err(EnvironmentError::NotADirectory {
                path: dir.to_owned(),
            });
        }
        let mut files = Vec::new();
        list(dir, dir, 0, &mut files)?;
        files.sort();
        if files.is_empty() {
            return Err(EnvironmentError::NoMaps {
                dir: dir.to_owned(),
            });
        }
        let maps = Self {
            dir: dir.to_owned(),
            files,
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
        self.files.get(index).map(|(relative, _)| relative.as_str())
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
        let map = read_environment_map(&self.files[index].1)?;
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

/// Appends the maps under `dir` (relative to `root`) to `out`.
fn list(
    root: &Path,
    dir: &Path,
    depth: usize,
    out: &mut Vec<(String, PathBuf)>,
) -> Result<(), EnvironmentError> {
    let io = |error| EnvironmentError::Io {
        path: dir.to_owned(),
        error,
    };
    for entry in fs::read_dir(dir).map_err(io)? {
        let entry = entry.map_err(io)?;
        let path = entry.path();
        let name = entry.file_name();
        if name.to_string_lossy().starts_with('.') {
            continue;
        }
        if path.is_dir() {
            if depth < MAX_ENVIRONMENT_DEPTH {
                list(root, &path, depth + 1, out)?;
            }
            continue;
        }
        let is_map = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| ENVIRONMENT_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()));
        if is_map {
            let relative = path
                .strip_prefix(root)
                .unwrap_or(&path)
                .to_string_lossy()
                .replace('\\', "/");
            out.push((relative, path));
        }
    }
    Ok(())
}
