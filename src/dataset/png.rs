//! PNG: RGB images (sRGB8) and instance masks (8-bit ids, 16-bit past 255 objects).

use image::ImageEncoder as _;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};

use super::DatasetError;

fn encode(
    width: u32,
    height: u32,
    bytes: &[u8],
    color: image::ExtendedColorType,
) -> Result<Vec<u8>, DatasetError> {
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(bytes, width, height, color)
        .map_err(|e| DatasetError::Encode {
            what: "PNG",
            detail: e.to_string(),
        })?;
    Ok(out)
}

/// Encodes an 8-bit RGB image, 3 bytes per pixel, row-major.
pub fn encode_rgb(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, DatasetError> {
    encode(width, height, rgb, image::ExtendedColorType::Rgb8)
}

/// Encodes an instance mask: 8-bit grey when every id fits in a byte, else 16-bit grey.
pub fn encode_mask(width: u32, height: u32, ids: &[u32]) -> Result<Vec<u8>, DatasetError> {
    let max = ids.iter().copied().max().unwrap_or(0);
    if max <= u32::from(u8::MAX) {
        let bytes: Vec<u8> = ids.iter().map(|&id| id as u8).collect();
        encode(width, height, &bytes, image::ExtendedColorType::L8)
    } else if max <= u32::from(u16::MAX) {
        // `image` takes 16-bit samples in native byte order and writes them big-endian.
        let bytes: Vec<u8> = ids
            .iter()
            .flat_map(|&id| (id as u16).to_be_bytes())
            .collect();
        encode(width, height, &bytes, image::ExtendedColorType::L16)
    } else {
        Err(DatasetError::Encode {
            what: "PNG mask",
            detail: format!("instance id {max} does not fit in 16 bits"),
        })
    }
}

/// Decodes an instance mask PNG (8- or 16-bit grey) into ids.
pub fn decode_mask(path: &std::path::Path) -> Result<(u32, u32, Vec<u32>), DatasetError> {
    let decoded = image::open(path).map_err(|e| DatasetError::Decode {
        path: path.to_owned(),
        detail: e.to_string(),
    })?;
    let (width, height) = (decoded.width(), decoded.height());
    Ok((width, height, mask_ids(path, decoded)?))
}

/// The instance ids of a decoded mask image read from `path` (8- or 16-bit grey).
pub(crate) fn mask_ids(
    path: &std::path::Path,
    decoded: image::DynamicImage,
) -> Result<Vec<u32>, DatasetError> {
    match decoded {
        image::DynamicImage::ImageLuma8(img) => {
            Ok(img.into_raw().into_iter().map(u32::from).collect())
        }
        image::DynamicImage::ImageLuma16(img) => {
            Ok(img.into_raw().into_iter().map(u32::from).collect())
        }
        other => Err(DatasetError::Decode {
            path: path.to_owned(),
            detail: format!(
                "a mask must be 8- or 16-bit grey, found {:?}",
                other.color()
            ),
        }),
    }
}
