//! The location field and instance mask a location-field prediction names: an OpenEXR file with
//! float channels R, G, B = X, Y, Z and a one-channel 8- or 16-bit PNG of the same size.

use std::num::TryFromIntError;
use std::path::{Path, PathBuf};

use super::grid::LocationFieldView;
use crate::dataset::paths::{UnsafePath, resolve_inside};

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
    /// The EXR cannot be read.
    #[error(
        "cannot read location field {} (needs float channels R, G, B = X, Y, Z)",
        path.display()
    )]
    Exr {
        /// The file.
        path: PathBuf,
        /// The decoder's reason.
        #[source]
        source: exr::error::Error,
    },
    /// The mask cannot be opened.
    #[error("cannot open mask {}", path.display())]
    OpenMask {
        /// The file.
        path: PathBuf,
        /// The system's reason.
        #[source]
        source: std::io::Error,
    },
    /// The mask cannot be decoded.
    #[error("cannot decode mask {}", path.display())]
    DecodeMask {
        /// The file.
        path: PathBuf,
        /// The decoder's reason.
        #[source]
        source: image::ImageError,
    },
    /// The mask is not one-channel 8- or 16-bit.
    #[error("mask {} is {color:?}; it must be a one-channel 8- or 16-bit PNG", path.display())]
    MaskFormat {
        /// The file.
        path: PathBuf,
        /// What it is.
        color: image::ColorType,
    },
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
/// (8- or 16-bit, one channel).
pub fn load_location_field(exr_path: &Path, mask_path: &Path) -> Result<LoadedField, FieldError> {
    let image = exr::prelude::read_first_rgba_layer_from_file(
        exr_path,
        |resolution, _channels| {
            let (w, h) = (resolution.width(), resolution.height());
            (w, h, vec![[0.0f32; 3]; w * h])
        },
        |(w, _h, xyz): &mut (usize, usize, Vec<[f32; 3]>),
         position,
         (r, g, b, _a): (f32, f32, f32, f32)| {
            xyz[position.y() * *w + position.x()] = [r, g, b];
        },
    )
    .map_err(|source| FieldError::Exr {
        path: exr_path.to_owned(),
        source,
    })?;
    let (width, height, xyz) = image.layer_data.channel_data.pixels;
    let decoded = image::ImageReader::open(mask_path)
        .map_err(|source| FieldError::OpenMask {
            path: mask_path.to_owned(),
            source,
        })?
        .decode()
        .map_err(|source| FieldError::DecodeMask {
            path: mask_path.to_owned(),
            source,
        })?;
    let (mask_width, mask_height, mask): (u32, u32, Vec<u16>) = match decoded {
        image::DynamicImage::ImageLuma8(m) => (
            m.width(),
            m.height(),
            m.into_raw().into_iter().map(u16::from).collect(),
        ),
        image::DynamicImage::ImageLuma16(m) => (m.width(), m.height(), m.into_raw()),
        other => {
            return Err(FieldError::MaskFormat {
                path: mask_path.to_owned(),
                color: other.color(),
            });
        }
    };
    if (mask_width as usize, mask_height as usize) != (width, height) {
        return Err(FieldError::MaskSize {
            path: mask_path.to_owned(),
            mask_width,
            mask_height,
            width,
            height,
        });
    }
    Ok(LoadedField {
        width,
        height,
        xyz,
        mask,
    })
}
