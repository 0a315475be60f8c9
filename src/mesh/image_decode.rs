//! Decoding untrusted images with a bound on memory: every image synth decodes from a user's
//! files (model textures, background photos) goes through [`decode_bounded`].
//!
//! The bound is on the final buffer, checked from the header before any pixel is decoded: the
//! larger of the decoder's own buffer and `width x height x bytes_per_pixel` of the converted
//! image (4 for the RGBA8 of textures, 3 for the RGB8 of backgrounds). A small file can
//! describe a huge image (a 1-bit 22000 x 22000 PNG of a few kB expands to 1.9 GB of RGBA8);
//! such an image is refused, never decoded.

use std::io::{BufRead, Seek};

use image::{DynamicImage, ImageDecoder as _, ImageReader, Limits};

/// Bytes per pixel of an RGBA8 image (textures).
pub const RGBA8_BYTES_PER_PIXEL: u64 = 4;
/// Bytes per pixel of an RGB8 image (background photos).
pub const RGB8_BYTES_PER_PIXEL: u64 = 3;

/// Why an image was not decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ImageDecodeError {
    /// The decoded image would exceed the memory bound.
    #[error(
        "{width} x {height} pixels would take {bytes} bytes decoded, more than the limit of {max_bytes} bytes"
    )]
    TooLarge {
        /// Width from the header, pixels.
        width: u32,
        /// Height from the header, pixels.
        height: u32,
        /// Bytes the decoded (and converted) image would take.
        bytes: u64,
        /// The bound.
        max_bytes: u64,
    },
    /// The bytes are not an image the decoder reads.
    #[error("{reason}")]
    Decode {
        /// The decoder's message.
        reason: String,
    },
}

fn decode_error(error: impl ToString) -> ImageDecodeError {
    ImageDecodeError::Decode {
        reason: error.to_string(),
    }
}

/// Bytes an image of `width x height` takes at `bytes_per_pixel` (saturating).
pub fn decoded_bytes(width: u32, height: u32, bytes_per_pixel: u64) -> u64 {
    u64::from(width)
        .saturating_mul(u64::from(height))
        .saturating_mul(bytes_per_pixel)
}

/// The header's `(width, height)`, after checking that decoding the image and converting it to
/// `bytes_per_pixel` stays within `max_bytes` (see the module docs). Reads only the header.
pub fn check_header<R: BufRead + Seek>(
    reader: ImageReader<R>,
    bytes_per_pixel: u64,
    max_bytes: u64,
) -> Result<(u32, u32), ImageDecodeError> {
    let decoder = bounded_decoder(reader, bytes_per_pixel, max_bytes)?;
    Ok(decoder.dimensions())
}

/// The decoder of `reader` (format guessed from the content), refused when the image it
/// holds would exceed the bound.
fn bounded_decoder<'a, R: BufRead + Seek + 'a>(
    reader: ImageReader<R>,
    bytes_per_pixel: u64,
    max_bytes: u64,
) -> Result<impl image::ImageDecoder + 'a, ImageDecodeError> {
    let mut reader = reader.with_guessed_format().map_err(decode_error)?;
    if reader.format().is_none() {
        return Err(decode_error("unrecognised image format"));
    }
    let mut limits = Limits::default();
    limits.max_alloc = Some(max_bytes);
    reader.limits(limits);
    let decoder = reader.into_decoder().map_err(decode_error)?;
    let (width, height) = decoder.dimensions();
    let bytes = decoded_bytes(width, height, bytes_per_pixel).max(decoder.total_bytes());
    if bytes > max_bytes {
        return Err(ImageDecodeError::TooLarge {
            width,
            height,
            bytes,
            max_bytes,
        });
    }
    Ok(decoder)
}

/// Decodes the image `reader` holds (format guessed from the content) if it and its
/// conversion to `bytes_per_pixel` fit in `max_bytes`; the caller converts.
pub fn decode_bounded<R: BufRead + Seek>(
    reader: ImageReader<R>,
    bytes_per_pixel: u64,
    max_bytes: u64,
) -> Result<DynamicImage, ImageDecodeError> {
    let decoder = bounded_decoder(reader, bytes_per_pixel, max_bytes)?;
    DynamicImage::from_decoder(decoder).map_err(decode_error)
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use super::*;

    /// CRC-32 (IEEE) of a PNG chunk's type and data.
    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = !0u32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 == 1 {
                    (crc >> 1) ^ 0xEDB8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }

    /// A 1-bit greyscale PNG header of `size x size` pixels followed by a few bytes of image
    /// data: under 100 bytes, whatever the size. Decoding it would fail on the data; the
    /// bound must refuse it before.
    fn one_bit_png(size: u32) -> Vec<u8> {
        let mut bytes = b"\x89PNG\r\n\x1a\n".to_vec();
        let mut chunk = |kind: &[u8; 4], data: &[u8]| {
            bytes.extend((data.len() as u32).to_be_bytes());
            let mut body = kind.to_vec();
            body.extend(data);
            bytes.extend(&body);
            bytes.extend(crc32(&body).to_be_bytes());
        };
        let mut header = Vec::new();
        header.extend(size.to_be_bytes());
        header.extend(size.to_be_bytes());
        header.extend([1, 0, 0, 0, 0]);
        chunk(b"IHDR", &header);
        chunk(b"IDAT", &[0x78, 0x9C, 0x03, 0x00]);
        chunk(b"IEND", &[]);
        bytes
    }

    #[test]
    fn a_small_file_of_a_huge_image_is_refused_from_its_header() {
        let bytes = one_bit_png(22_000);
        assert!(bytes.len() < 100, "{} bytes", bytes.len());
        let reader = ImageReader::new(Cursor::new(&bytes));
        let err = decode_bounded(reader, RGBA8_BYTES_PER_PIXEL, 256 << 20).expect_err("bomb");
        assert_eq!(
            err,
            ImageDecodeError::TooLarge {
                width: 22_000,
                height: 22_000,
                bytes: 22_000 * 22_000 * 4,
                max_bytes: 256 << 20,
            }
        );
        let mut small = Vec::new();
        image::GrayImage::new(16, 16)
            .write_to(&mut Cursor::new(&mut small), image::ImageFormat::Png)
            .expect("encode");
        let image = decode_bounded(
            ImageReader::new(Cursor::new(&small)),
            RGBA8_BYTES_PER_PIXEL,
            16 * 16 * 4,
        )
        .expect("fits exactly");
        assert_eq!((image.width(), image.height()), (16, 16));
        assert!(matches!(
            decode_bounded(
                ImageReader::new(Cursor::new(&small)),
                RGBA8_BYTES_PER_PIXEL,
                16 * 16 * 4 - 1
            ),
            Err(ImageDecodeError::TooLarge { .. })
        ));
    }
}
