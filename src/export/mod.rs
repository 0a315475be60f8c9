//! Exports of a synth dataset into the formats the field's tools load unchanged: COCO
//! (pycocotools, detectron2), Pix3D (Mesh R-CNN), BOP (bop_toolkit) and NOCS, one external
//! format per file. Every exporter reads the dataset through [`crate::dataset::Dataset`] and
//! writes new files only; the dataset itself is never modified.
//!
//! Outputs are written through [`crate::dataset::atomic`]: checked before any work (never on a
//! file of the dataset; an existing output only with [`IfExists::Replace`]), a file output
//! written to a temporary and renamed into place, a folder output built in a marked temporary
//! folder ([`crate::dataset::outputs::EXPORT_MARKER_FILE`]) and renamed into place at the end.
//! So an interrupted export leaves its old output or none, never half of one.
//!
//! The rules each format imposes, and every choice synth makes where a format leaves room, are
//! in `docs/export.md`.

pub mod bop;
pub mod coco;
pub mod model;
pub mod nocs;
pub mod pix3d;
pub mod ply;
pub mod raster;
pub mod rle;
pub mod scene;

use std::fs;
use std::path::{Path, PathBuf};

use image::ImageEncoder as _;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use nalgebra::Matrix3;
use serde::Serialize;

use crate::dataset::DatasetError;
use crate::dataset::atomic::{self, OutputError, StagedDir};

pub use crate::dataset::atomic::IfExists;
pub use crate::dataset::{DEPTH_CHANNEL, InstanceMask};
pub use rle::{Rle, RleError};

/// Why an export failed. Every variant names the file or item it is about.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    /// The dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// An output may not be written where it was asked for, or could not be put in place.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// Two outputs of one export would land on each other.
    #[error("{path}: clashes with {other}, which the same export writes")]
    OutputClash {
        /// The output asked for.
        path: PathBuf,
        /// The other output of the export.
        other: PathBuf,
    },
    /// A file could not be read, written or created.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A file lacks something the export needs.
    #[error("{path}: {problem}")]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// A model file could not be written.
    #[error(transparent)]
    ObjWrite(#[from] crate::mesh::obj::ObjError),
    /// An image cannot be expressed in the target format.
    #[error("image {image_id}: cannot export to {format}: {reason}")]
    Unsupported {
        /// The format.
        format: &'static str,
        /// The image.
        image_id: u64,
        /// Why.
        reason: String,
    },
    /// A PNG could not be encoded.
    #[error("{path}: cannot encode PNG: {detail}")]
    Encode {
        /// The file it was meant for.
        path: PathBuf,
        /// The encoder's message.
        detail: String,
    },
}

/// Millimetres per metre: BOP and NOCS store millimetres.
pub const MM_PER_M: f64 = 1000.0;

/// A 3x3 matrix as three rows.
pub fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// Creates a folder and its parents.
pub fn create_dir(path: &Path) -> Result<(), ExportError> {
    fs::create_dir_all(path).map_err(|source| ExportError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Checks, before any work, that an export may write the file `out`: not onto the dataset at
/// `dataset_root`, and not over an existing file unless `if_exists` says so.
pub fn check_file_output(
    dataset_root: &Path,
    out: &Path,
    if_exists: IfExists,
) -> Result<(), ExportError> {
    atomic::check_outside_dataset(dataset_root, out)?;
    Ok(atomic::check_file(out, if_exists)?)
}

/// Starts the folder output `out` of a `synth export FORMAT`: checked as [`check_file_output`]
/// does for files, then built in a marked temporary folder that [`StagedDir::commit`] renames
/// to `out`.
pub fn stage_folder(
    dataset_root: &Path,
    out: &Path,
    format: &str,
    if_exists: IfExists,
) -> Result<StagedDir, ExportError> {
    atomic::check_outside_dataset(dataset_root, out)?;
    let marker = format!("written by synth export {format}\n");
    Ok(StagedDir::create(out, &marker, if_exists)?)
}

/// Writes bytes to a file inside a folder being built (a [`StagedDir`]), creating its folder.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), ExportError> {
    if let Some(parent) = path.parent() {
        create_dir(parent)?;
    }
    fs::write(path, bytes).map_err(|source| ExportError::Io {
        path: path.to_owned(),
        source,
    })
}

/// A value as JSON bytes (compact, keys in struct or map order); `path` names the file in errors.
pub fn json_bytes(path: &Path, value: &impl Serialize) -> Result<Vec<u8>, ExportError> {
    serde_json::to_vec(value).map_err(|e| ExportError::BadFile {
        path: path.to_owned(),
        problem: format!("cannot serialise JSON: {e}"),
    })
}

/// Writes a value as JSON into a folder being built.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<(), ExportError> {
    write_file(path, &json_bytes(path, value)?)
}

/// Copies a file, creating the destination's folder.
pub fn copy_file(from: &Path, to: &Path) -> Result<(), ExportError> {
    let bytes = fs::read(from).map_err(|source| ExportError::Io {
        path: from.to_owned(),
        source,
    })?;
    write_file(to, &bytes)
}

/// Encodes 8-bit grey pixels (row-major) as PNG bytes; `path` only names the file in errors.
pub fn encode_gray8(
    path: &Path,
    width: u32,
    height: u32,
    pixels: &[u8],
) -> Result<Vec<u8>, ExportError> {
    encode_png(path, width, height, pixels, image::ExtendedColorType::L8)
}

/// Encodes 16-bit grey pixels (row-major) as PNG bytes.
pub fn encode_gray16(
    path: &Path,
    width: u32,
    height: u32,
    pixels: &[u16],
) -> Result<Vec<u8>, ExportError> {
    // The encoder takes 16-bit samples in native byte order and writes PNG's big-endian.
    let bytes: Vec<u8> = pixels.iter().flat_map(|v| v.to_ne_bytes()).collect();
    encode_png(path, width, height, &bytes, image::ExtendedColorType::L16)
}

/// Encodes 8-bit RGB pixels (row-major, 3 bytes each) as PNG bytes.
pub fn encode_rgb8(
    path: &Path,
    width: u32,
    height: u32,
    pixels: &[u8],
) -> Result<Vec<u8>, ExportError> {
    encode_png(path, width, height, pixels, image::ExtendedColorType::Rgb8)
}

fn encode_png(
    path: &Path,
    width: u32,
    height: u32,
    bytes: &[u8],
    color: image::ExtendedColorType,
) -> Result<Vec<u8>, ExportError> {
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Default, FilterType::Adaptive)
        .write_image(bytes, width, height, color)
        .map_err(|e| ExportError::Encode {
            path: path.to_owned(),
            detail: e.to_string(),
        })?;
    Ok(out)
}

/// A binary mask (row-major) as 0/255 8-bit grey pixels, the form Pix3D and BOP store.
pub fn mask_to_gray(mask: &[bool]) -> Vec<u8> {
    mask.iter().map(|&m| if m { u8::MAX } else { 0 }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sixteen_bit_pngs_decode_to_the_values_written() {
        // 0x1234 tells the two byte orders apart.
        let values = [0u16, 1, 255, 256, 0x1234, u16::MAX];
        let png = encode_gray16(Path::new("test.png"), 3, 2, &values).expect("encode");
        let decoded = image::load_from_memory(&png).expect("decode");
        let decoded = decoded.as_luma16().expect("16-bit grey");
        assert_eq!(decoded.as_raw().as_slice(), &values);
    }

    #[test]
    fn masks_select_one_instance() {
        let mask = InstanceMask {
            width: 3,
            height: 2,
            ids: vec![0, 1, 2, 2, 1, 0],
        };
        assert_eq!(mask.select(2), vec![false, false, true, true, false, false]);
        assert_eq!(
            (mask.id_at(1, 1), mask.id_at(-1, 0), mask.id_at(3, 0)),
            (1, 0, 0)
        );
        assert_eq!(mask_to_gray(&mask.select(1)), vec![0, 255, 0, 0, 255, 0]);
    }
}
