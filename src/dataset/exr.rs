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

/// Encodes named float32 channels of a `width x height` image into EXR bytes, scan lines in
/// increasing order so the bytes are a pure function of the input.
pub fn encode_f32_channels(
    width: u32,
    height: u32,
    channels: Vec<(&str, Vec<f32>)>,
    compression: ExrCompression,
) -> Result<Vec<u8>, DatasetError> {
    let list: Vec<AnyChannel<FlatSamples>> = channels
        .into_iter()
        .map(|(name, samples)| AnyChannel::new(name, FlatSamples::F32(samples)))
        .collect();
    let encoding = Encoding {
        compression: compression.to_exr(),
        blocks: exr::image::Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let image = Image::from_encoded_channels(
        (width as usize, height as usize),
        encoding,
        AnyChannels::sort(SmallVec::from_vec(list)),
    );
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

/// Encodes a location field: per pixel object XYZ as channels R, G, B.
pub fn encode_location_field(
    width: u32,
    height: u32,
    points_in_object: &[[f32; 3]],
    compression: ExrCompression,
) -> Result<Vec<u8>, DatasetError> {
    let channel = |axis: usize| points_in_object.iter().map(|p| p[axis]).collect();
    encode_f32_channels(
        width,
        height,
        vec![("R", channel(0)), ("G", channel(1)), ("B", channel(2))],
        compression,
    )
}

/// Encodes a depth map as channel Y.
pub fn encode_depth(
    width: u32,
    height: u32,
    depth_m: Vec<f32>,
    compression: ExrCompression,
) -> Result<Vec<u8>, DatasetError> {
    encode_f32_channels(width, height, vec![("Y", depth_m)], compression)
}

/// A decoded EXR: size and every channel as f32, by name.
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
        .from_file(path)
        .map_err(|e| DatasetError::Decode {
            path: path.to_owned(),
            detail: e.to_string(),
        })?;
    let layer = image.layer_data;
    let channels = layer
        .channel_data
        .list
        .iter()
        .map(|c| {
            (
                c.name.to_string(),
                c.sample_data.values_as_f32().collect::<Vec<f32>>(),
            )
        })
        .collect();
    Ok(ExrChannels {
        width: layer.size.width() as u32,
        height: layer.size.height() as u32,
        channels,
    })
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
}
