//! The on-disk dataset: its layout, the annotation records, the manifest, and reading it back.
//!
//! Layout of a dataset root (default `generated/<category>/`):
//! `rgb/{i:06}.png`, `lf/{i:06}.exr`, `mask/{i:06}.png`, `depth/{i:06}.exr`,
//! `annotations.jsonl` (one [`ImageAnnotation`] per line, in `image_id` order) and
//! `manifest.json`. What exports and previews add to a root, and how synth tells it from a
//! user's files, is [`outputs`]; how they write it is [`atomic`]. A webdataset run keeps the
//! same files and lines in `.tar` shards instead ([`webdataset`], in the [`tar`] format).
//!
//! [`Dataset`] is the one reader: every consumer (export, simulate, check, preview) opens a
//! dataset through it, so the manifest is validated, every path stays inside the root and
//! every file is decoded with its size checked in one place.

pub mod annotation;
pub mod atomic;
pub mod exr;
pub mod files;
pub mod lock;
pub mod manifest;
pub mod merge;
pub mod outputs;
pub mod paths;
pub mod png;
pub mod reader;
pub mod tar;
pub mod webdataset;

use std::fs;
use std::io::{BufRead as _, BufReader};
use std::path::{Path, PathBuf};

pub use annotation::{
    DistractorAnnotation, ImageAnnotation, LightRecord, ModelRef, ObjectAnnotation,
    RandomisationRecord,
};
pub use paths::{UnsafePath, resolve_inside};
pub use reader::{
    DEPTH_CHANNEL, Dataset, DatasetModel, InstanceMask, SampleFile, SampleFiles, read_depth_exr,
    read_location_field_exr, read_mask_png, read_png_bytes_sized, read_rgb_png, read_sample_files,
    sample_path,
};

/// A temporary folder for the dataset modules' unit tests, `synth-NAME-PID` under the
/// system's temporary folder, emptied when made and removed on drop.
#[cfg(test)]
pub(crate) struct TestDir(pub(crate) PathBuf);

#[cfg(test)]
impl TestDir {
    pub(crate) fn new(name: &str) -> Self {
        let path = std::env::temp_dir().join(format!("synth-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&path);
        fs::create_dir_all(&path).expect("mkdir");
        Self(path)
    }
}

#[cfg(test)]
impl Drop for TestDir {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

/// File name of the annotation index inside a dataset root.
pub const ANNOTATIONS_FILE: &str = "annotations.jsonl";
/// Folders of sample and model files a dataset root holds.
pub const SAMPLE_DIRS: [&str; 5] = ["rgb", "lf", "mask", "depth", "models"];
/// File name of the manifest inside a dataset root.
pub const MANIFEST_FILE: &str = "manifest.json";

/// Why a dataset could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Data could not be encoded.
    #[error("could not encode {what}: {detail}")]
    Encode {
        /// Which format.
        what: &'static str,
        /// The encoder's message.
        detail: String,
    },
    /// A file could not be decoded.
    #[error("{path}: cannot decode: {detail}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        detail: String,
    },
    /// The directory holds no `manifest.json`.
    #[error("{root}: not a synth dataset (no manifest.json)")]
    NotADataset {
        /// The directory.
        root: PathBuf,
    },
    /// `manifest.json` is not a valid manifest.
    #[error("{path}: not a valid synth manifest: {source}")]
    BadManifest {
        /// The manifest.
        path: PathBuf,
        /// The parse error.
        source: serde_json::Error,
    },
    /// `manifest.json` parses but says something synth cannot read.
    #[error("{path}: {problem}")]
    InvalidManifest {
        /// The manifest.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A file does not have the size its annotation records.
    #[error(
        "{path}: is {actual_width}x{actual_height}, but annotations.jsonl says {width}x{height}"
    )]
    SizeMismatch {
        /// The file.
        path: PathBuf,
        /// Recorded width.
        width: u32,
        /// Recorded height.
        height: u32,
        /// Width of the file.
        actual_width: u32,
        /// Height of the file.
        actual_height: u32,
    },
    /// A file a dataset names is not a regular file (a directory, a device, a FIFO).
    #[error("{path}: not a regular file")]
    NotAFile {
        /// The file.
        path: PathBuf,
    },
    /// A path a dataset file names leaves the dataset root.
    #[error("{file}{}: {field}: {reason}", .line.map(|l| format!(":{l}")).unwrap_or_default())]
    UnsafePath {
        /// The file that names the path (`annotations.jsonl` or `manifest.json`).
        file: PathBuf,
        /// 1-based line of `annotations.jsonl`; `None` for the manifest.
        line: Option<usize>,
        /// The field holding the path.
        field: String,
        /// Why it may not be followed.
        reason: UnsafePath,
    },
    /// An annotation refers to a model the manifest does not list.
    #[error(
        "{manifest}: image {image_id} uses model '{model_id}', which the manifest does not list"
    )]
    UnknownModel {
        /// The manifest.
        manifest: PathBuf,
        /// The image.
        image_id: u64,
        /// The model id.
        model_id: String,
    },
    /// A model file could not be read.
    #[error(transparent)]
    Model(#[from] Box<crate::mesh::library::LoadError>),
    /// A model file was read but its mesh is not valid.
    #[error("{path}: {source}")]
    InvalidModel {
        /// The model file.
        path: PathBuf,
        /// What is wrong with the mesh.
        source: crate::mesh::MeshError,
    },
    /// A file lacks a channel it must have.
    #[error("{path}: no channel '{channel}' ({what})")]
    MissingChannel {
        /// The file.
        path: PathBuf,
        /// The channel.
        channel: &'static str,
        /// What the file should hold.
        what: &'static str,
    },
    /// A line of `annotations.jsonl` is not a valid annotation record.
    #[error("{path}:{line}: {source}")]
    BadRecord {
        /// The annotation file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The parse error.
        source: serde_json::Error,
    },
}

/// Reads and parses `<root>/manifest.json`: [`DatasetError::NotADataset`] when there is none,
/// [`DatasetError::BadManifest`] when it is not a manifest.
pub fn read_manifest(root: &Path) -> Result<manifest::Manifest, DatasetError> {
    let path = root.join(MANIFEST_FILE);
    let text = match fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(DatasetError::NotADataset {
                root: root.to_owned(),
            });
        }
        Err(source) => return Err(DatasetError::Io { path, source }),
    };
    serde_json::from_str(&text).map_err(|source| DatasetError::BadManifest { path, source })
}

/// Reads every record of `<root>/annotations.jsonl`, in file order (blank lines skipped).
pub fn read_annotations(root: &Path) -> Result<Vec<ImageAnnotation>, DatasetError> {
    Ok(read_annotation_lines(root)?
        .into_iter()
        .map(|(_, record)| record)
        .collect())
}

/// Reads every record of `<root>/annotations.jsonl` with its 1-based line number, in file
/// order (blank lines skipped).
pub fn read_annotation_lines(root: &Path) -> Result<Vec<(usize, ImageAnnotation)>, DatasetError> {
    let path = root.join(ANNOTATIONS_FILE);
    let file = fs::File::open(&path).map_err(|source| DatasetError::Io {
        path: path.clone(),
        source,
    })?;
    let mut records = Vec::new();
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|source| DatasetError::Io {
            path: path.clone(),
            source,
        })?;
        if line.trim().is_empty() {
            continue;
        }
        let record = serde_json::from_str(&line).map_err(|source| DatasetError::BadRecord {
            path: path.clone(),
            line: i + 1,
            source,
        })?;
        records.push((i + 1, record));
    }
    Ok(records)
}
