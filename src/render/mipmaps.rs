//! Mip chains of 8-bit textures, computed on the CPU: colour in linear light, data maps as
//! stored.
//!
//! Each level halves the one above (rounding down, at least 1 texel) with an area-weighted box
//! filter: every texel of the smaller level is the mean of the source area it covers, so a
//! level keeps the mean colour of the texture exactly (up to 8-bit rounding). Levels are
//! filtered from the linear values of the level above, not from its 8-bit encoding, so
//! rounding does not accumulate down the chain.

/// The number of levels of a full chain for a `width` x `height` texture.
pub fn level_count(width: u32, height: u32) -> u32 {
    32 - width.max(height).max(1).leading_zeros()
}

pub use crate::mesh::color::{srgb_decode_table, srgb_encode};

/// For each of `to` output texels, the source texels in `0..from` it covers and their weights
/// (overlap over footprint, summing to 1).
fn weights(from: u32, to: u32) -> Vec<Vec<(usize, f32)>> {
    let ratio = f64::from(from) / f64::from(to);
    (0..to)
        .map(|x| {
            let (start, end) = (f64::from(x) * ratio, f64::from(x + 1) * ratio);
            let first = start.floor() as u32;
            let last = (end.ceil() as u32).min(from);
            (first..last)
                .filter_map(|i| {
                    let overlap = end.min(f64::from(i + 1)) - start.max(f64::from(i));
                    (overlap > 0.0).then(|| (i as usize, (overlap / ratio) as f32))
                })
                .collect()
        })
        .collect()
}

/// The level below a linear RGBA level of `width` x `height`, and its size.
fn reduce(level: &[[f32; 4]], width: u32, height: u32) -> (Vec<[f32; 4]>, u32, u32) {
    let (w, h) = ((width / 2).max(1), (height / 2).max(1));
    let (wx, wy) = (weights(width, w), weights(height, h));
    // Rows first, then columns.
    let mut rows = vec![[0f32; 4]; (w * height) as usize];
    for y in 0..height as usize {
        let source = &level[y * width as usize..(y + 1) * width as usize];
        for (x, taps) in wx.iter().enumerate() {
            let mut sum = [0f32; 4];
            for &(i, weight) in taps {
                for c in 0..4 {
                    sum[c] += weight * source[i][c];
                }
            }
            rows[y * w as usize + x] = sum;
        }
    }
    let mut out = vec![[0f32; 4]; (w * h) as usize];
    for (y, taps) in wy.iter().enumerate() {
        for x in 0..w as usize {
            let mut sum = [0f32; 4];
            for &(j, weight) in taps {
                for c in 0..4 {
                    sum[c] += weight * rows[j * w as usize + x][c];
                }
            }
            out[y * w as usize + x] = sum;
        }
    }
    (out, w, h)
}

/// The levels below `image` (sRGB colour, linear alpha), largest first: `level_count - 1` of
/// them.
pub fn chain(image: &image::RgbaImage) -> Vec<image::RgbaImage> {
    chain_encoded(image, true)
}

/// The levels below `image` holding linear data in every channel (normal, metallic-roughness
/// and occlusion maps), filtered as stored.
pub fn chain_linear(image: &image::RgbaImage) -> Vec<image::RgbaImage> {
    chain_encoded(image, false)
}

fn chain_encoded(image: &image::RgbaImage, srgb: bool) -> Vec<image::RgbaImage> {
    let decode = srgb_decode_table();
    let colour = |v: u8| {
        if srgb {
            decode[v as usize]
        } else {
            f32::from(v) / 255.0
        }
    };
    let encode = |v: f32| {
        if srgb {
            srgb_encode(v)
        } else {
            (v.clamp(0.0, 1.0) * 255.0).round() as u8
        }
    };
    let (mut width, mut height) = image.dimensions();
    let mut level: Vec<[f32; 4]> = image
        .pixels()
        .map(|p| {
            let [r, g, b, a] = p.0;
            [colour(r), colour(g), colour(b), f32::from(a) / 255.0]
        })
        .collect();
    let mut out = Vec::new();
    while width > 1 || height > 1 {
        let (next, w, h) = reduce(&level, width, height);
        let bytes = next
            .iter()
            .flat_map(|t| {
                [
                    encode(t[0]),
                    encode(t[1]),
                    encode(t[2]),
                    (t[3].clamp(0.0, 1.0) * 255.0).round() as u8,
                ]
            })
            .collect();
        out.push(
            image::RgbaImage::from_raw(w, h, bytes)
                .unwrap_or_else(|| unreachable!("a level of {w}x{h} has {} texels", w * h)),
        );
        (level, width, height) = (next, w, h);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_chain_ends_at_one_texel() {
        assert_eq!(level_count(1, 1), 1);
        assert_eq!(level_count(2, 1), 2);
        assert_eq!(level_count(5, 3), 3);
        assert_eq!(level_count(512, 200), 10);
        let image = image::RgbaImage::from_pixel(5, 3, image::Rgba([10, 20, 30, 255]));
        let levels = chain(&image);
        let sizes: Vec<_> = levels.iter().map(|l| l.dimensions()).collect();
        assert_eq!(sizes, vec![(2, 1), (1, 1)]);
        assert_eq!(levels.len() as u32, level_count(5, 3) - 1);
        // A constant texture stays constant.
        assert!(
            levels
                .iter()
                .all(|l| l.pixels().all(|p| p.0 == [10, 20, 30, 255]))
        );
    }

    #[test]
    fn a_checker_filters_to_its_mean_in_linear_light() {
        // Black and white texels: the mean is linear 0.5, sRGB 188, not the sRGB mean 128.
        let image = image::RgbaImage::from_fn(8, 6, |x, y| {
            image::Rgba(if (x + y).is_multiple_of(2) {
                [255; 4]
            } else {
                [0, 0, 0, 255]
            })
        });
        for level in chain(&image) {
            for p in level.pixels() {
                assert_eq!(p.0, [188, 188, 188, 255], "{:?}", level.dimensions());
            }
        }
    }

    #[test]
    fn odd_sizes_weigh_texels_by_area() {
        // A 3x1 row reduced to 1x1: each texel weighs a third.
        let w = weights(3, 1);
        assert_eq!(w[0].len(), 3);
        for (_, weight) in &w[0] {
            assert!((weight - 1.0 / 3.0).abs() < 1e-6);
        }
        // 5 -> 2: texel 2 is split between both outputs.
        let w = weights(5, 2);
        let sums: Vec<f32> = w.iter().map(|t| t.iter().map(|(_, x)| x).sum()).collect();
        assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-6), "{sums:?}");
        assert_eq!(w[0].last().map(|t| t.0), Some(2));
        assert_eq!(w[1].first().map(|t| t.0), Some(2));
    }
}
