//! OpenEXR: location fields (float32 channels R, G, B = object X, Y, Z in metres) and depth
//! (float32 channel Y, camera z in metres), as OpenCV, OpenEXR's Python package and FreeImage
//! read them (docs/conventions.md, "OpenEXR").

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

use exr::prelude::{
    AnyChannel, AnyChannels, Encoding, FlatSamples, Image, LineOrder, ReadChannels as _,
    ReadLayers as _, SmallVec, WritableImage as _,
};

use super::DatasetError;

/// EXR compression for location fields and depth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExrCompression {
    /// No compression: fastest, largest.
    None,
    /// Run-length encoding: the default; fast, and the zero background costs almost nothing.
    #[default]
    Rle,
    /// Deflate over blocks of 16 scan lines: about 30% smaller than RLE, about 4x slower to write.
    Zip,
    /// Wavelet compression.
    Piz,
}

impl ExrCompression {
    fn to_exr(self) -> exr::compression::Compression {
        use exr::compression::Compression;
        match self {
            ExrCompression::None => Compression::Uncompressed,
            ExrCompression::Rle => Compression::RLE,
            ExrCompression::Zip => Compression::ZIP16,
            ExrCompression::Piz => Compression::PIZ,
        }
    }
}

impl std::str::FromStr for ExrCompression {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "none" => Ok(Self::None),
            "rle" => Ok(Self::Rle),
            "zip" => Ok(Self::Zip),
            "piz" => Ok(Self::Piz),
            other => Err(format!(
                "unknown EXR compression '{other}' (known: none, rle, zip, piz)"
            )),
        }
    }
}

/// Sample type of location-field channels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LfPrecision {
    /// 32-bit floats: exact (the default).
    #[default]
    F32,
    /// 16-bit floats: half the size; coordinates keep 11 significant bits (about 0.25 mm at
    /// 0.5 m from the object's centre), so the location field reprojects within a few
    /// hundredths of a pixel rather than exactly.
    F16,
}

impl std::str::FromStr for LfPrecision {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "f32" => Ok(Self::F32),
            "f16" => Ok(Self::F16),
            other => Err(format!("unknown precision '{other}' (known: f32, f16)")),
        }
    }
}

/// A sub-rectangle of an image in pixels: columns `x..x + width`, rows `y..y + height`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PixelRect {
    /// First column.
    pub x: u32,
    /// First row.
    pub y: u32,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
}

/// Encodes named channels of a `width x height` image into EXR bytes, scan lines in increasing
/// order so the bytes are a pure function of the input. With `window`, only that rectangle is
/// stored (the EXR data window) while the display window stays the whole image.
pub fn encode_channels(
    width: u32,
    height: u32,
    channels: Vec<(&str, FlatSamples)>,
    compression: ExrCompression,
    window: Option<PixelRect>,
) -> Result<Vec<u8>, DatasetError> {
    let window = window.unwrap_or(PixelRect {
        x: 0,
        y: 0,
        width,
        height,
    });
    let list: Vec<AnyChannel<FlatSamples>> = channels
        .into_iter()
        .map(|(name, samples)| AnyChannel::new(name, samples))
        .collect();
    let encoding = Encoding {
        compression: compression.to_exr(),
        blocks: exr::image::Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let layer_attributes = exr::meta::header::LayerAttributes {
        layer_position: exr::math::Vec2(window.x as i32, window.y as i32),
        ..Default::default()
    };
    let layer = exr::image::Layer::new(
        (window.width as usize, window.height as usize),
        layer_attributes,
        encoding,
        AnyChannels::sort(SmallVec::from_vec(list)),
    );
    let display =
        exr::meta::attribute::IntegerBounds::new((0, 0), (width as usize, height as usize));
    let image = Image::new(exr::meta::header::ImageAttributes::new(display), layer);
    let mut bytes = Cursor::new(Vec::new());
    image
        .write()
        .non_parallel()
        .to_buffered(&mut bytes)
        .map_err(|e| DatasetError::Encode {
            what: "EXR",
            detail: e.to_string(),
        })?;
    Ok(bytes.into_inner())
}

/// How location fields are stored.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LfEncoding {
    /// Compression.
    pub compression: ExrCompression,
    /// Sample type.
    pub precision: LfPrecision,
    /// Store only the rectangle holding the foreground (the EXR data window); readers that
    /// honour data windows (OpenEXR, synth) see zeros elsewhere.
    pub crop_to_foreground: bool,
}

/// The smallest rectangle holding every pixel where `foreground` is true; a 1x1 rectangle at
/// the origin when there is none (EXR data windows cannot be empty).
pub fn foreground_rect(width: u32, foreground: impl Iterator<Item = bool>) -> PixelRect {
    let mut bounds: Option<(u32, u32, u32, u32)> = None;
    for (i, _) in foreground.enumerate().filter(|(_, f)| *f) {
        let (col, row) = (i as u32 % width, i as u32 / width);
        bounds = Some(match bounds {
            None => (col, row, col, row),
            Some((c0, r0, c1, r1)) => (c0.min(col), r0.min(row), c1.max(col), r1.max(row)),
        });
    }
    let (c0, r0, c1, r1) = bounds.unwrap_or((0, 0, 0, 0));
    PixelRect {
        x: c0,
        y: r0,
        width: c1 - c0 + 1,
        height: r1 - r0 + 1,
    }
}

/// Encodes a location field: per pixel object XYZ as channels R, G, B. `foreground` (one flag
/// per pixel) sets the data window when cropping.
pub fn encode_location_field_with(
    width: u32,
    height: u32,
    points_in_object: &[[f32; 3]],
    foreground: &[bool],
    encoding: LfEncoding,
) -> Result<Vec<u8>, DatasetError> {
    let window = encoding
        .crop_to_foreground
        .then(|| foreground_rect(width, foreground.iter().copied()));
    let rect = window.unwrap_or(PixelRect {
        x: 0,
        y: 0,
        width,
        height,
    });
    let channel = |axis: usize| -> FlatSamples {
        let values = (rect.y..rect.y + rect.height).flat_map(|row| {
            let start = (row * width + rect.x) as usize;
            points_in_object[start..start + rect.width as usize]
                .iter()
                .map(move |p| p[axis])
        });
        match encoding.precision {
            LfPrecision::F32 => FlatSamples::F32(values.collect()),
            LfPrecision::F16 => FlatSamples::F16(values.map(exr::prelude::f16::from_f32).collect()),
        }
    };
    encode_channels(
        width,
        height,
        vec![("R", channel(0)), ("G", channel(1)), ("B", channel(2))],
        encoding.compression,
        window,
    )
}

/// Encodes a full-size float32 location field: per pixel object XYZ as channels R, G, B.
pub fn encode_location_field(
    width: u32,
    height: u32,
    points_in_object: &[[f32; 3]],
    compression: ExrCompression,
) -> Result<Vec<u8>, DatasetError> {
    let encoding = LfEncoding {
        compression,
        ..Default::default()
    };
    encode_location_field_with(width, height, points_in_object, &[], encoding)
}

/// Encodes a depth map as float32 channel Y.
pub fn encode_depth(
    width: u32,
    height: u32,
    depth_m: Vec<f32>,
    compression: ExrCompression,
) -> Result<Vec<u8>, DatasetError> {
    encode_channels(
        width,
        height,
        vec![("Y", FlatSamples::F32(depth_m))],
        compression,
        None,
    )
}

/// A decoded EXR: display-window size and every channel as f32, by name, expanded to the display
/// window (zeros outside the data window).
#[derive(Clone, Debug, PartialEq)]
pub struct ExrChannels {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Channel samples, row-major, by channel name.
    pub channels: BTreeMap<String, Vec<f32>>,
}

/// Reads the first layer of an EXR file, every channel converted to f32.
pub fn read_exr(path: &Path) -> Result<ExrChannels, DatasetError> {
    let image = exr::prelude::read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        // Callers decode many files in parallel; one file per thread is faster than the
        // crate's own thread pool per file.
        .non_parallel()
        .from_file(path)
        .map_err(|e| DatasetError::Decode {
            path: path.to_owned(),
            detail: e.to_string(),
        })?;
    let display = image.attributes.display_window;
    let layer = image.layer_data;
    let (width, height) = (display.size.width(), display.size.height());
    let origin = layer.attributes.layer_position - display.position;
    let (data_w, data_h) = (layer.size.width(), layer.size.height());
    let inside = origin.x() >= 0
        && origin.y() >= 0
        && origin.x() as usize + data_w <= width
        && origin.y() as usize + data_h <= height;
    if !inside {
        return Err(DatasetError::Decode {
            path: path.to_owned(),
            detail: "the data window leaves the display window".into(),
        });
    }
    let (x0, y0) = (origin.x() as usize, origin.y() as usize);
    let channels = layer
        .channel_data
        .list
        .iter()
        .map(|c| {
            let data: Vec<f32> = c.sample_data.values_as_f32().collect();
            let mut full = vec![0f32; width * height];
            for (row, chunk) in data.chunks_exact(data_w.max(1)).enumerate() {
                let start = (y0 + row) * width + x0;
                full[start..start + data_w].copy_from_slice(chunk);
            }
            (c.name.to_string(), full)
        })
        .collect();
    Ok(ExrChannels {
        width: width as u32,
        height: height as u32,
        channels,
    })
}

/// More channels than any EXR synth writes, by far: a header listing more is refused before
/// its pixels are read.
pub const MAX_EXR_CHANNELS: usize = 16;

/// Reads the first layer of an EXR file like [`read_exr`], but only after its header says the
/// display window is `width` x `height`, the data window lies inside it and it has at most
/// [`MAX_EXR_CHANNELS`] channels: what the decoder allocates is bounded by the expected size,
/// whatever the file claims (a decompression bomb fails on its header).
pub fn read_exr_sized(path: &Path, width: u32, height: u32) -> Result<ExrChannels, DatasetError> {
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(|e| match e {
        exr::error::Error::Io(source) => DatasetError::Io {
            path: path.to_owned(),
            source,
        },
        other => DatasetError::Decode {
            path: path.to_owned(),
            detail: other.to_string(),
        },
    })?;
    let decode = |detail: String| DatasetError::Decode {
        path: path.to_owned(),
        detail,
    };
    let header = meta
        .headers
        .first()
        .ok_or_else(|| decode("no layer".to_owned()))?;
    let display = header.shared_attributes.display_window.size;
    let (actual_width, actual_height) = (display.width(), display.height());
    if (actual_width, actual_height) != (width as usize, height as usize) {
        return Err(DatasetError::SizeMismatch {
            path: path.to_owned(),
            width,
            height,
            actual_width: u32::try_from(actual_width).unwrap_or(u32::MAX),
            actual_height: u32::try_from(actual_height).unwrap_or(u32::MAX),
        });
    }
    for header in meta.headers.iter() {
        if header.deep {
            return Err(decode("deep data is not a synth image".to_owned()));
        }
        if header.layer_size.width() > actual_width || header.layer_size.height() > actual_height {
            return Err(decode(
                "the data window is larger than the display window".to_owned(),
            ));
        }
        if header.channels.list.len() > MAX_EXR_CHANNELS {
            return Err(decode(format!(
                "{} channels, more than the {MAX_EXR_CHANNELS} synth reads",
                header.channels.list.len()
            )));
        }
    }
    read_exr(path)
}

/// Reads a location field written by [`encode_location_field`] back into per-pixel XYZ.
pub fn read_location_field(path: &Path) -> Result<(u32, u32, Vec<[f32; 3]>), DatasetError> {
    let exr = read_exr(path)?;
    let get = |name: &str| {
        exr.channels.get(name).ok_or_else(|| DatasetError::Decode {
            path: path.to_owned(),
            detail: format!("no channel '{name}' (a location field has channels R, G, B)"),
        })
    };
    let (r, g, b) = (get("R")?, get("G")?, get("B")?);
    let points = r
        .iter()
        .zip(g)
        .zip(b)
        .map(|((&x, &y), &z)| [x, y, z])
        .collect();
    Ok((exr.width, exr.height, points))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_compression_round_trips_exactly() {
        let (w, h) = (37u32, 21u32);
        let points: Vec<[f32; 3]> = (0..w * h)
            .map(|i| {
                let v = i as f32;
                if i % 3 == 0 {
                    [0.0; 3]
                } else {
                    [v * 1e-3, -v * 0.37, (v * 0.01).sin()]
                }
            })
            .collect();
        let dir = std::env::temp_dir().join(format!("synth-exr-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        for c in [
            ExrCompression::None,
            ExrCompression::Rle,
            ExrCompression::Zip,
            ExrCompression::Piz,
        ] {
            let bytes = encode_location_field(w, h, &points, c).expect("encode");
            let path = dir.join(format!("{c:?}.exr"));
            std::fs::write(&path, &bytes).expect("write");
            let (rw, rh, back) = read_location_field(&path).expect("read");
            assert_eq!((rw, rh), (w, h));
            assert_eq!(back, points, "{c:?}");
            assert_eq!(
                bytes,
                encode_location_field(w, h, &points, c).expect("again")
            );
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn cropped_and_half_location_fields_read_back() {
        let (w, h) = (40u32, 30u32);
        let foreground: Vec<bool> = (0..w * h)
            .map(|i| (5..17).contains(&(i % w)) && (8..21).contains(&(i / w)))
            .collect();
        let points: Vec<[f32; 3]> = foreground
            .iter()
            .enumerate()
            .map(|(i, &f)| {
                if f {
                    [i as f32 * 1e-3, 0.25, -0.125]
                } else {
                    [0.0; 3]
                }
            })
            .collect();
        let rect = foreground_rect(w, foreground.iter().copied());
        assert_eq!(
            rect,
            PixelRect {
                x: 5,
                y: 8,
                width: 12,
                height: 13
            }
        );
        let dir = std::env::temp_dir().join(format!("synth-exr-crop-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        for precision in [LfPrecision::F32, LfPrecision::F16] {
            let encoding = LfEncoding {
                compression: ExrCompression::Rle,
                precision,
                crop_to_foreground: true,
            };
            let bytes =
                encode_location_field_with(w, h, &points, &foreground, encoding).expect("encode");
            let path = dir.join(format!("{precision:?}.exr"));
            std::fs::write(&path, &bytes).expect("write");
            let (rw, rh, back) = read_location_field(&path).expect("read");
            assert_eq!((rw, rh), (w, h));
            for (a, b) in points.iter().zip(&back) {
                for k in 0..3 {
                    // f16 keeps 11 significant bits: relative error below 2^-11.
                    let tolerance = match precision {
                        LfPrecision::F32 => 0.0,
                        LfPrecision::F16 => a[k].abs() * 2f32.powi(-11),
                    };
                    assert!(
                        (a[k] - b[k]).abs() <= tolerance,
                        "{precision:?}: {a:?} vs {b:?}"
                    );
                }
            }
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
