//! Exports of a synth dataset into the formats the field's tools load unchanged: COCO
//! (pycocotools, detectron2), Pix3D (Mesh R-CNN), BOP (bop_toolkit) and NOCS, one external
//! format per file. Every exporter reads the dataset through [`SourceDataset`] and writes new
//! files only; the dataset itself is never modified.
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

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use image::ImageEncoder as _;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use nalgebra::Matrix3;
use serde::Serialize;

use crate::dataset::atomic::{self, OutputError, StagedDir};
use crate::dataset::manifest::{Manifest, ModelInfo};
use crate::dataset::{self, DatasetError, ImageAnnotation};
use crate::mesh::Mesh;

pub use crate::dataset::atomic::IfExists;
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
    /// `manifest.json` is not valid.
    #[error("{path}: {source}")]
    BadManifest {
        /// The manifest.
        path: PathBuf,
        /// The parse error.
        source: serde_json::Error,
    },
    /// An image file does not have the size its annotation records.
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
    /// A file lacks something the export needs.
    #[error("{path}: {problem}")]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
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
    /// A model file could not be written.
    #[error(transparent)]
    ObjWrite(#[from] crate::mesh::obj::ObjError),
    /// A model file could not be loaded.
    #[error("{path}: cannot load the model: {detail}")]
    Model {
        /// The OBJ file.
        path: PathBuf,
        /// The loader's message.
        detail: String,
    },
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

/// A dataset opened for export: its annotations and manifest, and readers for its files.
#[derive(Clone, Debug)]
pub struct SourceDataset {
    /// The dataset root.
    pub root: PathBuf,
    /// Every image record of `annotations.jsonl`, in file order.
    pub images: Vec<ImageAnnotation>,
    /// The manifest.
    pub manifest: Manifest,
}

/// An instance mask: per pixel the `instance_id` of the object seen there, 0 for background.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InstanceMask {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Ids, row-major.
    pub ids: Vec<u32>,
}

impl InstanceMask {
    /// The id at column `x`, row `y`; 0 outside the image.
    pub fn id_at(&self, x: i64, y: i64) -> u32 {
        if x < 0 || y < 0 || x >= i64::from(self.width) || y >= i64::from(self.height) {
            return 0;
        }
        self.ids[y as usize * self.width as usize + x as usize]
    }

    /// Row-major membership of one instance.
    pub fn select(&self, instance_id: u32) -> Vec<bool> {
        self.ids.iter().map(|&id| id == instance_id).collect()
    }
}

impl SourceDataset {
    /// Opens the dataset at `root`: reads `annotations.jsonl` and `manifest.json`, and checks that
    /// every model an annotation names is in the manifest.
    pub fn open(root: &Path) -> Result<Self, ExportError> {
        let manifest_path = root.join(dataset::MANIFEST_FILE);
        let text = fs::read_to_string(&manifest_path).map_err(|source| ExportError::Io {
            path: manifest_path.clone(),
            source,
        })?;
        let manifest: Manifest =
            serde_json::from_str(&text).map_err(|source| ExportError::BadManifest {
                path: manifest_path.clone(),
                source,
            })?;
        let images = dataset::read_annotations(root)?;
        let dataset = Self {
            root: root.to_owned(),
            images,
            manifest,
        };
        for image in &dataset.images {
            for object in &image.objects {
                dataset.model_info(image.image_id, &object.model.id)?;
            }
        }
        Ok(dataset)
    }

    /// The manifest's entry for a model.
    pub fn model_info(&self, image_id: u64, model_id: &str) -> Result<&ModelInfo, ExportError> {
        self.manifest
            .models
            .iter()
            .find(|m| m.id == model_id)
            .ok_or_else(|| ExportError::UnknownModel {
                manifest: self.root.join(dataset::MANIFEST_FILE),
                image_id,
                model_id: model_id.to_owned(),
            })
    }

    /// The models the annotations use, by id (sorted), each loaded once.
    pub fn load_used_models(&self) -> Result<BTreeMap<String, (ModelInfo, Mesh)>, ExportError> {
        let mut models = BTreeMap::new();
        for image in &self.images {
            for object in &image.objects {
                if models.contains_key(&object.model.id) {
                    continue;
                }
                let info = self.model_info(image.image_id, &object.model.id)?.clone();
                let mesh = model::load_obj(&self.root.join(&info.file))?;
                models.insert(object.model.id.clone(), (info, mesh));
            }
        }
        Ok(models)
    }

    /// The instance mask of an image, checked against the recorded size.
    pub fn mask(&self, image: &ImageAnnotation) -> Result<InstanceMask, ExportError> {
        let path = self.root.join(&image.mask);
        let (width, height, ids) = dataset::png::decode_mask(&path)?;
        check_size(&path, image, width, height)?;
        Ok(InstanceMask { width, height, ids })
    }

    /// The location field of an image: per pixel object XYZ in metres, row-major.
    pub fn location_field(&self, image: &ImageAnnotation) -> Result<Vec<[f32; 3]>, ExportError> {
        let path = self.root.join(&image.lf);
        let (width, height, points) = dataset::exr::read_location_field(&path)?;
        check_size(&path, image, width, height)?;
        Ok(points)
    }

    /// The depth map of an image: camera z in metres per pixel, 0 for background, row-major.
    pub fn depth(&self, image: &ImageAnnotation) -> Result<Vec<f32>, ExportError> {
        let path = self.root.join(&image.depth);
        let exr = dataset::exr::read_exr(&path)?;
        check_size(&path, image, exr.width, exr.height)?;
        exr.channels
            .get(DEPTH_CHANNEL)
            .cloned()
            .ok_or_else(|| ExportError::BadFile {
                path,
                problem: format!("no channel '{DEPTH_CHANNEL}' (depth is stored as channel Y)"),
            })
    }
}

/// Millimetres per metre: BOP and NOCS store millimetres.
pub const MM_PER_M: f64 = 1000.0;

/// The EXR channel depth maps are stored in.
pub const DEPTH_CHANNEL: &str = "Y";

fn check_size(
    path: &Path,
    image: &ImageAnnotation,
    actual_width: u32,
    actual_height: u32,
) -> Result<(), ExportError> {
    if (actual_width, actual_height) == (image.width, image.height) {
        Ok(())
    } else {
        Err(ExportError::SizeMismatch {
            path: path.to_owned(),
            width: image.width,
            height: image.height,
            actual_width,
            actual_height,
        })
    }
}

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
