//! The RGB-only effects of domain randomisation: the photo-background crop (geometry and
//! bilinear resampling), separable Gaussian blur and additive Gaussian sensor noise. Pure CPU
//! functions of their inputs, on sRGB8 buffers; the location field, mask and depth never pass
//! through here.

use std::f64::consts::TAU;

use image::RgbImage;
use rand::RngExt as _;

use crate::scene::{SensorEffects, SensorNoise};
use crate::seed::rng_from_seed;

/// The blur kernel reaches this many standard deviations either side of its centre.
pub const BLUR_RADIUS_SIGMAS: f64 = 3.0;
/// The 8-bit full scale that noise standard deviations are fractions of.
pub const FULL_SCALE_8BIT: f64 = 255.0;

/// The part of a `photo_width x photo_height` photo a crop shows, as fractions of the photo's
/// width and height: `[x_min, y_min, x_max, y_max]`. The crop is the largest rectangle of the
/// output's aspect inside the photo, divided by `zoom` (>= 1), placed `position` of the way
/// across the room left on each axis (0 = left / top edge, 1 = right / bottom edge).
pub fn crop_fractions(
    photo_width: u32,
    photo_height: u32,
    out_width: u32,
    out_height: u32,
    zoom: f64,
    position: [f64; 2],
) -> [f64; 4] {
    let photo_aspect = f64::from(photo_width) / f64::from(photo_height);
    let out_aspect = f64::from(out_width) / f64::from(out_height);
    let (width, height) = if photo_aspect > out_aspect {
        (out_aspect / photo_aspect, 1.0)
    } else {
        (1.0, photo_aspect / out_aspect)
    };
    let zoom = zoom.max(1.0);
    let (width, height) = (width / zoom, height / zoom);
    let x_min = position[0].clamp(0.0, 1.0) * (1.0 - width);
    let y_min = position[1].clamp(0.0, 1.0) * (1.0 - height);
    [x_min, y_min, x_min + width, y_min + height]
}

/// Resamples the crop `fractions` (see [`crop_fractions`]) of `photo` bilinearly to
/// `out_width x out_height`, mirrored left to right when `mirrored`. Output pixel centres map
/// to evenly spaced points across the crop; samples outside the photo's pixel centres take the
/// edge values.
pub fn resample_crop(
    photo: &RgbImage,
    fractions: [f64; 4],
    mirrored: bool,
    out_width: u32,
    out_height: u32,
) -> RgbImage {
    let (pw, ph) = (photo.width() as usize, photo.height() as usize);
    let [x0, y0, x1, y1] = fractions;
    let src = photo.as_raw();
    // Per output column: the two source columns and the weight of the second.
    let taps =
        |count: u32, lo: f64, hi: f64, size: usize, flip: bool| -> Vec<(usize, usize, f32)> {
            (0..count)
                .map(|i| {
                    let mut u = (f64::from(i) + 0.5) / f64::from(count);
                    if flip {
                        u = 1.0 - u;
                    }
                    let x =
                        ((lo + (hi - lo) * u) * size as f64 - 0.5).clamp(0.0, (size - 1) as f64);
                    let a = x.floor() as usize;
                    let b = (a + 1).min(size - 1);
                    (a, b, (x - a as f64) as f32)
                })
                .collect()
        };
    let columns = taps(out_width, x0, x1, pw, mirrored);
    let rows = taps(out_height, y0, y1, ph, false);
    let mut out = vec![0u8; out_width as usize * out_height as usize * 3];
    for (j, &(ra, rb, wy)) in rows.iter().enumerate() {
        for (i, &(ca, cb, wx)) in columns.iter().enumerate() {
            for c in 0..3 {
                let at = |r: usize, col: usize| f32::from(src[(r * pw + col) * 3 + c]);
                let top = at(ra, ca) + (at(ra, cb) - at(ra, ca)) * wx;
                let bottom = at(rb, ca) + (at(rb, cb) - at(rb, ca)) * wx;
                let v = top + (bottom - top) * wy;
                out[(j * out_width as usize + i) * 3 + c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    RgbImage::from_raw(out_width, out_height, out).unwrap_or_else(|| RgbImage::new(0, 0))
}

/// The normalised 1D Gaussian kernel of standard deviation `sigma_px`, radius
/// `ceil(3 sigma)`.
pub fn gaussian_kernel(sigma_px: f64) -> Vec<f32> {
    let radius = (BLUR_RADIUS_SIGMAS * sigma_px).ceil().max(0.0) as i64;
    let weights: Vec<f64> = (-radius..=radius)
        .map(|k| (-((k * k) as f64) / (2.0 * sigma_px * sigma_px)).exp())
        .collect();
    let sum: f64 = weights.iter().sum();
    weights.iter().map(|w| (w / sum) as f32).collect()
}

/// Blurs (separably, edges clamped) and then adds noise to an sRGB8 RGB image of
/// `width x height`, rounding once at the end. Nothing changes when both are `None`.
///
/// The noise is `sigma * 255 * z` per pixel and channel, with `z` standard normal from
/// Box-Muller on the noise's own RNG (seeded by `noise.seed`), in row-major, channel order.
pub fn blur_and_noise(
    rgb: &mut [u8],
    width: u32,
    height: u32,
    blur_sigma_px: Option<f64>,
    noise: Option<SensorNoise>,
) {
    if blur_sigma_px.is_none() && noise.is_none() {
        return;
    }
    let (w, h) = (width as usize, height as usize);
    let mut values: Vec<f32> = rgb.iter().map(|&v| f32::from(v)).collect();
    if let Some(sigma) = blur_sigma_px {
        let kernel = gaussian_kernel(sigma);
        let mut pass = vec![0f32; values.len()];
        blur_pass(&values, &mut pass, w, h, &kernel, BlurAxis::Rows);
        blur_pass(&pass, &mut values, w, h, &kernel, BlurAxis::Columns);
    }
    if let Some(noise) = noise {
        let scale = noise.sigma * FULL_SCALE_8BIT;
        let mut rng = rng_from_seed(noise.seed);
        for pair in values.chunks_mut(2) {
            // Box-Muller: 1 - u lies in (0, 1], so its logarithm is finite.
            let u1 = 1.0 - rng.random::<f64>();
            let u2 = rng.random::<f64>();
            let r = (-2.0 * u1.ln()).sqrt() * scale;
            let (s, c) = (TAU * u2).sin_cos();
            pair[0] += (r * c) as f32;
            if let Some(second) = pair.get_mut(1) {
                *second += (r * s) as f32;
            }
        }
    }
    for (out, v) in rgb.iter_mut().zip(values) {
        *out = v.round().clamp(0.0, 255.0) as u8;
    }
}

/// The direction of one pass of a separable blur.
#[derive(Clone, Copy)]
enum BlurAxis {
    /// Along each row (x).
    Rows,
    /// Along each column (y).
    Columns,
}

/// One pass of a separable blur over interleaved RGB of `w x h`: each value of `target` is
/// `kernel` (centred, odd length) applied to `source` along `axis`, edges clamped, summed in
/// kernel order.
fn blur_pass(
    source: &[f32],
    target: &mut [f32],
    w: usize,
    h: usize,
    kernel: &[f32],
    axis: BlurAxis,
) {
    let radius = (kernel.len() / 2) as isize;
    let clamp = |i: usize, k: usize, len: usize| {
        (i as isize + k as isize - radius).clamp(0, len as isize - 1) as usize
    };
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut acc = 0f32;
                for (k, weight) in kernel.iter().enumerate() {
                    let (xs, ys) = match axis {
                        BlurAxis::Rows => (clamp(x, k, w), y),
                        BlurAxis::Columns => (x, clamp(y, k, h)),
                    };
                    acc += weight * source[(ys * w + xs) * 3 + c];
                }
                target[(y * w + x) * 3 + c] = acc;
            }
        }
    }
}

/// The camera response of `[sensor]` on an sRGB8 image, in linear light: exposure (`2^ev`),
/// white balance (per-channel gains) and vignetting (`1 - v (r / r_corner)^2`, `r` from the
/// image centre to the pixel centre). The JPEG round trip is [`jpeg_round_trip`], applied last.
pub fn apply_camera_response(rgb: &mut [u8], width: u32, height: u32, effects: &SensorEffects) {
    if effects.exposure_ev.is_none()
        && effects.white_balance.is_none()
        && effects.vignetting.is_none()
    {
        return;
    }
    let decode = crate::render::srgb_decode_table();
    let exposure = effects.exposure_ev.map_or(1.0, |ev| 2f64.powf(ev));
    let gains = effects
        .white_balance
        .unwrap_or([1.0; 3])
        .map(|g| g * exposure);
    let vignetting = effects.vignetting.unwrap_or(0.0);
    let (cx, cy) = (f64::from(width) / 2.0, f64::from(height) / 2.0);
    let corner_sq = cx * cx + cy * cy;
    for (i, pixel) in rgb.chunks_exact_mut(3).enumerate() {
        let (col, row) = ((i as u32 % width) as f64, (i as u32 / width) as f64);
        let (dx, dy) = (col + 0.5 - cx, row + 0.5 - cy);
        let falloff = 1.0 - vignetting * (dx * dx + dy * dy) / corner_sq;
        for (c, value) in pixel.iter_mut().enumerate() {
            let linear = f64::from(decode[usize::from(*value)]) * gains[c] * falloff;
            *value = crate::render::srgb_encode(linear as f32);
        }
    }
}

/// The image after JPEG compression at `quality` (1-100, 4:2:0 chroma subsampling as the
/// `image` crate's baseline encoder writes it) and decoding again: the blocking and ringing of
/// a photo that went through a phone's or a website's JPEG.
pub fn jpeg_round_trip(
    rgb: &[u8],
    width: u32,
    height: u32,
    quality: u8,
) -> Result<Vec<u8>, image::ImageError> {
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality).encode(
        rgb,
        width,
        height,
        image::ExtendedColorType::Rgb8,
    )?;
    let decoded = image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg)?;
    Ok(decoded.to_rgb8().into_raw())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_keeps_the_output_aspect_and_stays_inside() {
        for (pw, ph) in [(640, 480), (300, 900), (512, 512)] {
            for zoom in [1.0, 1.7, 4.0] {
                for position in [[0.0, 0.0], [0.99, 0.5], [0.3, 0.99]] {
                    let [x0, y0, x1, y1] = crop_fractions(pw, ph, 160, 120, zoom, position);
                    assert!(x0 >= 0.0 && y0 >= 0.0 && x1 <= 1.0 + 1e-12 && y1 <= 1.0 + 1e-12);
                    let aspect = (x1 - x0) * f64::from(pw) / ((y1 - y0) * f64::from(ph));
                    assert!((aspect - 160.0 / 120.0).abs() < 1e-9, "{aspect}");
                    // At zoom 1 one side spans the whole photo.
                    if zoom == 1.0 {
                        assert!((x1 - x0 - 1.0).abs() < 1e-12 || (y1 - y0 - 1.0).abs() < 1e-12);
                    }
                }
            }
        }
    }

    #[test]
    fn resampling_a_ramp_is_linear_and_mirrors() {
        // A horizontal ramp 0, 10, 20, ... stays a ramp at equal size, mirrored reversed.
        let photo = RgbImage::from_fn(16, 4, |x, _| image::Rgb([(10 * x) as u8; 3]));
        let same = resample_crop(&photo, [0.0, 0.0, 1.0, 1.0], false, 16, 4);
        assert_eq!(same, photo);
        let flipped = resample_crop(&photo, [0.0, 0.0, 1.0, 1.0], true, 16, 4);
        for x in 0..16 {
            assert_eq!(flipped.get_pixel(x, 2)[0], photo.get_pixel(15 - x, 2)[0]);
        }
        // Twice the size: output pixel 3's centre (3.5 / 32 of the width) lies at source
        // x = 1.25 in pixel-centre units, between 10 and 20: 12.5, rounded half up.
        let double = resample_crop(&photo, [0.0, 0.0, 1.0, 1.0], false, 32, 8);
        assert_eq!(double.get_pixel(3, 0)[0], 13);
    }

    #[test]
    fn kernel_is_normalised_with_radius_three_sigma() {
        for sigma in [0.4, 1.0, 2.5] {
            let k = gaussian_kernel(sigma);
            assert_eq!(k.len(), 2 * (3.0 * sigma).ceil() as usize + 1);
            let sum: f32 = k.iter().sum();
            assert!((sum - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn blur_keeps_a_constant_image_and_smooths_a_step() {
        let (w, h) = (20u32, 6u32);
        let mut flat = vec![77u8; (w * h * 3) as usize];
        blur_and_noise(&mut flat, w, h, Some(1.5), None);
        assert!(flat.iter().all(|&v| v == 77));
        let mut step: Vec<u8> = (0..w * h)
            .flat_map(|i| [if i % w < w / 2 { 0u8 } else { 200 }; 3])
            .collect();
        blur_and_noise(&mut step, w, h, Some(1.0), None);
        let row: Vec<u8> = (0..w as usize).map(|x| step[x * 3]).collect();
        assert_eq!(row[0], 0);
        assert_eq!(row[w as usize - 1], 200);
        assert!(row.windows(2).all(|p| p[0] <= p[1]), "{row:?}");
        assert!(row[w as usize / 2 - 1] > 0 && row[w as usize / 2] < 200);
    }

    #[test]
    fn noise_has_the_asked_standard_deviation() {
        let (w, h) = (200u32, 150u32);
        let mut rgb = vec![128u8; (w * h * 3) as usize];
        let sigma = 0.02;
        blur_and_noise(&mut rgb, w, h, None, Some(SensorNoise { sigma, seed: 5 }));
        let n = rgb.len() as f64;
        let mean = rgb.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var = rgb
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / n;
        // Rounding adds a uniform error of variance 1/12.
        let expected = ((sigma * FULL_SCALE_8BIT).powi(2) + 1.0 / 12.0).sqrt();
        assert!((mean - 128.0).abs() < 0.1, "{mean}");
        assert!((var.sqrt() / expected - 1.0).abs() < 0.02, "{}", var.sqrt());
    }
}
