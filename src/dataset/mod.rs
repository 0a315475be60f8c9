//! The on-disk dataset: its layout, the annotation records, the manifest, and reading it back.
//!
//! Layout of a dataset root (default `generated/<category>/`):
//! `rgb/{i:06}.png`, `lf/{i:06}.exr`, `mask/{i:06}.png`, `depth/{i:06}.exr`,
//! `annotations.jsonl` (one [`ImageAnnotation`] per line, in `image_id` order) and
//! `manifest.json`. What exports and previews add to a root, and how synth tells it from a
//! user's files, is [`outputs`]; how they write it is [`atomic`].

pub mod annotation;
pub mod atomic;
pub mod exr;
pub mod files;
pub mod manifest;
pub mod merge;
pub mod outputs;
pub mod png;

use std::fs;
use std::io::{BufRead as _, BufReader};
use std::path::{Path, PathBuf};

pub use annotation::{ImageAnnotation, ModelRef, ObjectAnnotation, RandomisationRecord};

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

/// Reads every record of `<root>/annotations.jsonl`, in file order.
pub fn read_annotations(root: &Path) -> Result<Vec<ImageAnnotation>, DatasetError> {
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
        records.push(record);
    }
    Ok(records)
}
