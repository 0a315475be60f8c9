//! The location field and instance mask a location-field prediction names: an OpenEXR file with
//! float channels R, G, B = X, Y, Z and a one-channel 8- or 16-bit PNG of the same size.

use std::num::TryFromIntError;
use std::path::{Path, PathBuf};

use super::grid::LocationFieldView;
use crate::dataset::paths::{UnsafePath, resolve_inside};
use crate::dataset::reader::{read_location_field_exr, read_mask_png};
use crate::dataset::{DatasetError, InstanceMask};

/// A loaded location field and mask, shared by the objects of an image.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadedField {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Object-frame XYZ in metres per pixel, row-major.
    pub xyz: Vec<[f32; 3]>,
    /// Instance id per pixel, row-major.
    pub mask: Vec<u16>,
}

impl LoadedField {
    /// A `width` x `height` field from its XYZ and its mask as read (an 8- or 16-bit mask
    /// holds nothing above `u16::MAX`).
    pub(crate) fn from_read(
        width: u32,
        height: u32,
        xyz: Vec<[f32; 3]>,
        mask: InstanceMask,
    ) -> Self {
        let mask = mask
            .ids
            .into_iter()
            .map(|id| u16::try_from(id).unwrap_or(u16::MAX))
            .collect();
        Self {
            width: width as usize,
            height: height as usize,
            xyz,
            mask,
        }
    }

    /// The field as the grid sampler reads it.
    pub fn view(&self) -> LocationFieldView<'_> {
        LocationFieldView {
            width: self.width,
            height: self.height,
            xyz: &self.xyz,
            mask: &self.mask,
        }
    }
}

/// Why a location field or its mask cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FieldError {
    /// The EXR cannot be read (missing, not a regular file, undecodable, without float
    /// channels R, G, B).
    #[error("cannot read the location field")]
    Exr(#[source] DatasetError),
    /// The mask cannot be read (missing, not a regular file, undecodable, not 8- or 16-bit
    /// grey).
    #[error("cannot read the mask")]
    Mask(#[source] DatasetError),
    /// The mask and the location field differ in size.
    #[error(
        "mask {} is {mask_width} x {mask_height}, the location field {width} x {height}",
        path.display()
    )]
    MaskSize {
        /// The mask.
        path: PathBuf,
        /// Its width.
        mask_width: u32,
        /// Its height.
        mask_height: u32,
        /// The location field's width.
        width: usize,
        /// The location field's height.
        height: usize,
    },
    /// The location field and the image differ in size.
    #[error(
        "location field {} is {width} x {height}, the image {image_width} x {image_height}",
        path.display()
    )]
    ImageSize {
        /// The location field.
        path: PathBuf,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// The image's width.
        image_width: u32,
        /// The image's height.
        image_height: u32,
    },
    /// A path of the location field leads outside the predictions file's folder.
    #[error(
        "location_field {field} {path:?} {reason}; its paths are relative to the predictions \
         file's folder and must stay inside it"
    )]
    UnsafePath {
        /// `exr` or `mask`.
        field: &'static str,
        /// The path as written.
        path: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The instance id is no 16-bit mask value.
    #[error("instance_id {instance_id} does not fit a 16-bit mask; give mask_value")]
    MaskValue {
        /// The id.
        instance_id: u32,
        /// The conversion's reason.
        #[source]
        source: TryFromIntError,
    },
}

/// `folder.join(relative)` for a path the predictions file gives, refused unless it stays inside
/// `folder` (no `..`, not absolute, no symlink out).
pub fn resolve_field_path(
    folder: &Path,
    field: &'static str,
    relative: &str,
) -> Result<PathBuf, FieldError> {
    resolve_inside(folder, relative).map_err(|e| FieldError::UnsafePath {
        field,
        path: relative.to_owned(),
        reason: match e {
            UnsafePath::Empty => "is empty".to_owned(),
            UnsafePath::Absolute { .. } => "is absolute".to_owned(),
            UnsafePath::ParentDir { .. } => "contains '..'".to_owned(),
            UnsafePath::Escapes { target, .. } => {
                format!("resolves to {}, outside the folder", target.display())
            }
        },
    })
}

/// Reads a location field EXR (float channels R, G, B = X, Y, Z) and its instance mask PNG
/// (8- or 16-bit, one channel), both `width` x `height` (the image's size), through the dataset
/// readers (regular files only, decoding bounded by that size).
pub fn load_location_field(
    exr_path: &Path,
    mask_path: &Path,
    width: u32,
    height: u32,
) -> Result<LoadedField, FieldError> {
    let xyz = read_location_field_exr(exr_path, width, height).map_err(|e| match e {
        DatasetError::SizeMismatch {
            path,
            actual_width,
            actual_height,
            ..
        } => FieldError::ImageSize {
            path,
            width: actual_width as usize,
            height: actual_height as usize,
            image_width: width,
            image_height: height,
        },
        other => FieldError::Exr(other),
    })?;
    let mask = read_mask_png(mask_path, width, height).map_err(|e| match e {
        DatasetError::SizeMismatch {
            path,
            actual_width,
            actual_height,
            ..
        } => FieldError::MaskSize {
            path,
            mask_width: actual_width,
            mask_height: actual_height,
            width: width as usize,
            height: height as usize,
        },
        other => FieldError::Mask(other),
    })?;
    Ok(LoadedField::from_read(width, height, xyz, mask))
}
