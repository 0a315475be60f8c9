//! Backgrounds drawn on the CPU: solid colours, linear gradients and fBm value-noise textures.
//!
//! A [`Background`] holds only the sampled parameters; [`Background::render`] is a pure
//! function of them and the image size. Noise is evaluated on a coarse lattice every
//! [`NOISE_GRID_STEP_PX`] pixels and bilinearly upsampled, which keeps a 512 x 512 texture far
//! below a millisecond's worth of noise evaluations per pixel.

use std::f64::consts::TAU;

use image::{Rgb, RgbImage};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::scene::distribution::unit;
use crate::scene::spec::BackgroundSpec;

/// Spacing in pixels of the coarse grid the noise is evaluated on before upsampling.
pub const NOISE_GRID_STEP_PX: u32 = 4;
/// Octaves whose cells would be smaller than this (in pixels) are dropped, so the coarse grid
/// always resolves every octave it keeps.
pub const NOISE_MIN_CELL_PX: f64 = 2.0 * NOISE_GRID_STEP_PX as f64;
/// Smallest and largest base noise cell, as fractions of the larger image side (log-uniform).
pub const NOISE_CELL_FRACTION: [f64; 2] = [0.03, 0.5];
/// The most noise octaves a background draws (uniform in `1..=NOISE_MAX_OCTAVES`).
pub const NOISE_MAX_OCTAVES: u32 = 5;
/// Amplitude ratio between successive octaves.
pub const NOISE_PERSISTENCE: f64 = 0.5;
/// Contrast stretch of the fBm value around 0.5 (the sum of octaves clusters near its mean).
pub const NOISE_CONTRAST: f64 = 1.8;

/// A sampled background. Colours are sRGB 8-bit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Background {
    /// One colour everywhere.
    Solid {
        /// The colour.
        color: [u8; 3],
    },
    /// A linear ramp, interpolated in sRGB, from `from` to `to` across the image along the
    /// direction `(cos angle, sin angle)` in pixel axes (x right, y down).
    Gradient {
        /// Colour at the start of the ramp.
        from: [u8; 3],
        /// Colour at the end of the ramp.
        to: [u8; 3],
        /// Direction of the ramp, radians, from the +x (right) pixel axis towards +y (down).
        angle_rad: f64,
    },
    /// Fractal value noise (fBm) mapped between two colours.
    Noise {
        /// Colour where the noise is 0.
        low: [u8; 3],
        /// Colour where the noise is 1.
        high: [u8; 3],
        /// Lattice spacing of the first octave, pixels; each further octave halves it.
        cell_px: f64,
        /// Number of octaves (those finer than [`NOISE_MIN_CELL_PX`] are dropped).
        octaves: u32,
        /// Seed of the lattice values.
        seed: u64,
    },
}

impl Background {
    /// Draws a background (11 draws, whatever the kind): kind, two colours, gradient angle,
    /// noise cell size, octave count and noise seed; the image size sets the noise scale.
    pub fn sample(
        weights: &BackgroundSpec,
        rng: &mut (impl Rng + ?Sized),
        width: u32,
        height: u32,
    ) -> Self {
        let kind_u = unit(rng);
        let first: [u8; 3] = std::array::from_fn(|_| unit_to_u8(unit(rng)));
        let second: [u8; 3] = std::array::from_fn(|_| unit_to_u8(unit(rng)));
        let angle_rad = TAU * unit(rng);
        let larger_side_px = f64::from(width.max(height));
        let [cell_min, cell_max] = NOISE_CELL_FRACTION;
        let cell_fraction = (cell_min.ln() + (cell_max.ln() - cell_min.ln()) * unit(rng)).exp();
        let octaves =
            1 + ((unit(rng) * f64::from(NOISE_MAX_OCTAVES)) as u32).min(NOISE_MAX_OCTAVES - 1);
        let seed = rng.next_u64();

        let BackgroundSpec {
            solid,
            gradient,
            noise: _,
        } = *weights;
        let total = weights.solid + weights.gradient + weights.noise;
        let pick = kind_u * total;
        if pick < solid {
            Self::Solid { color: first }
        } else if pick < solid + gradient {
            Self::Gradient {
                from: first,
                to: second,
                angle_rad,
            }
        } else {
            Self::Noise {
                low: first,
                high: second,
                cell_px: cell_fraction * larger_side_px,
                octaves,
                seed,
            }
        }
    }

    /// Renders the background at `width x height` (sRGB 8-bit); a pure function of `self`.
    pub fn render(&self, width: u32, height: u32) -> RgbImage {
        match *self {
            Self::Solid { color } => RgbImage::from_pixel(width, height, Rgb(color)),
            Self::Gradient {
                from,
                to,
                angle_rad,
            } => render_gradient(from, to, angle_rad, width, height),
            Self::Noise {
                low,
                high,
                cell_px,
                octaves,
                seed,
            } => render_noise(low, high, cell_px, octaves, seed, width, height),
        }
    }
}

fn unit_to_u8(u: f64) -> u8 {
    (u * 256.0).floor().clamp(0.0, 255.0) as u8
}

fn mix(a: [u8; 3], b: [u8; 3], s: f64) -> Rgb<u8> {
    Rgb(std::array::from_fn(|c| {
        let (a, b) = (f64::from(a[c]), f64::from(b[c]));
        (a + (b - a) * s).round().clamp(0.0, 255.0) as u8
    }))
}

fn render_gradient(
    from: [u8; 3],
    to: [u8; 3],
    angle_rad: f64,
    width: u32,
    height: u32,
) -> RgbImage {
    let (sin_a, cos_a) = angle_rad.sin_cos();
    let (half_w, half_h) = (f64::from(width) / 2.0, f64::from(height) / 2.0);
    // Half the image's extent along the ramp direction: the ramp spans the image exactly.
    let half_extent = (half_w * cos_a).abs() + (half_h * sin_a).abs();
    RgbImage::from_fn(width, height, |x, y| {
        let along = (f64::from(x) + 0.5 - half_w) * cos_a + (f64::from(y) + 0.5 - half_h) * sin_a;
        let s = if half_extent > 0.0 {
            (0.5 + 0.5 * along / half_extent).clamp(0.0, 1.0)
        } else {
            0.5
        };
        mix(from, to, s)
    })
}

/// SplitMix64's finaliser.
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The value in `[0, 1)` at lattice point `(ix, iy)` of one octave.
fn lattice_value(octave_key: u64, ix: i64, iy: i64) -> f64 {
    let h = mix64(mix64(octave_key ^ ix as u64).wrapping_add(iy as u64));
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smoothly interpolated value noise at `(x, y)` in lattice units.
fn value_noise(octave_key: u64, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (smooth(x - x0), smooth(y - y0));
    let (ix, iy) = (x0 as i64, y0 as i64);
    let v00 = lattice_value(octave_key, ix, iy);
    let v10 = lattice_value(octave_key, ix + 1, iy);
    let v01 = lattice_value(octave_key, ix, iy + 1);
    let v11 = lattice_value(octave_key, ix + 1, iy + 1);
    let top = v00 + (v10 - v00) * sx;
    let bottom = v01 + (v11 - v01) * sx;
    top + (bottom - top) * sy
}

/// The fBm field on the coarse grid: node `(i, j)` sits at pixel position
/// `(i, j) * NOISE_GRID_STEP_PX`; returns the values row-major and the grid width.
fn coarse_noise(
    cell_px: f64,
    octaves: u32,
    seed: u64,
    width: u32,
    height: u32,
) -> (Vec<f32>, usize) {
    let grid_w = width.div_ceil(NOISE_GRID_STEP_PX) as usize + 1;
    let grid_h = height.div_ceil(NOISE_GRID_STEP_PX) as usize + 1;
    let kept: Vec<(u64, f64, f64)> = (0..octaves)
        .map(|k| {
            (
                k,
                cell_px / f64::from(1u32 << k.min(31)),
                NOISE_PERSISTENCE.powi(k as i32),
            )
        })
        .take_while(|&(k, cell, _)| k == 0 || cell >= NOISE_MIN_CELL_PX)
        .map(|(k, cell, amplitude)| {
            (
                mix64(seed ^ mix64(u64::from(k) + 1)),
                cell.max(f64::MIN_POSITIVE),
                amplitude,
            )
        })
        .collect();
    let amplitude_sum: f64 = kept.iter().map(|&(_, _, a)| a).sum();
    let step = f64::from(NOISE_GRID_STEP_PX);
    let mut values = Vec::with_capacity(grid_w * grid_h);
    for j in 0..grid_h {
        for i in 0..grid_w {
            let (x, y) = (i as f64 * step, j as f64 * step);
            let sum: f64 = kept
                .iter()
                .map(|&(key, cell, amplitude)| amplitude * value_noise(key, x / cell, y / cell))
                .sum();
            let fbm = sum / amplitude_sum;
            values.push((0.5 + (fbm - 0.5) * NOISE_CONTRAST).clamp(0.0, 1.0) as f32);
        }
    }
    (values, grid_w)
}

/// Per output column (or row): the coarse node to the left and the weight of the next one.
fn upsample_weights(len: u32) -> Vec<(usize, f32)> {
    let step = f64::from(NOISE_GRID_STEP_PX);
    (0..len)
        .map(|x| {
            let g = (f64::from(x) + 0.5) / step;
            let i0 = g.floor();
            (i0 as usize, (g - i0) as f32)
        })
        .collect()
}

fn render_noise(
    low: [u8; 3],
    high: [u8; 3],
    cell_px: f64,
    octaves: u32,
    seed: u64,
    width: u32,
    height: u32,
) -> RgbImage {
    let (grid, grid_w) = coarse_noise(cell_px, octaves, seed, width, height);
    let columns = upsample_weights(width);
    let rows = upsample_weights(height);
    let low_f = low.map(f32::from);
    let high_f = high.map(f32::from);
    let mut pixels = Vec::with_capacity(width as usize * height as usize * 3);
    for &(j0, ty) in &rows {
        let top = &grid[j0 * grid_w..(j0 + 1) * grid_w];
        let bottom = &grid[(j0 + 1) * grid_w..(j0 + 2) * grid_w];
        for &(i0, tx) in &columns {
            let upper = top[i0] + (top[i0 + 1] - top[i0]) * tx;
            let lower = bottom[i0] + (bottom[i0 + 1] - bottom[i0]) * tx;
            let s = upper + (lower - upper) * ty;
            for c in 0..3 {
                let v = low_f[c] + (high_f[c] - low_f[c]) * s;
                pixels.push(v.round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    RgbImage::from_raw(width, height, pixels).unwrap_or_else(|| RgbImage::new(width, height))
}

#[cfg(test)]
mod tests {
    use super::*;

    const NOISE: Background = Background::Noise {
        low: [10, 20, 30],
        high: [240, 200, 100],
        cell_px: 96.0,
        octaves: 4,
        seed: 7,
    };

    #[test]
    fn noise_upsampling_stays_between_neighbouring_nodes() {
        // Bilinear upsampling never leaves the range of the four surrounding coarse nodes.
        let (grid, grid_w) = coarse_noise(96.0, 4, 7, 64, 48);
        let img = NOISE.render(64, 48);
        for (x, y, p) in img.enumerate_pixels() {
            let i = (x / NOISE_GRID_STEP_PX) as usize;
            let j = (y / NOISE_GRID_STEP_PX) as usize;
            let corners = [
                grid[j * grid_w + i],
                grid[j * grid_w + i + 1],
                grid[(j + 1) * grid_w + i],
                grid[(j + 1) * grid_w + i + 1],
            ];
            let (lo, hi) = corners
                .iter()
                .fold((f32::MAX, f32::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
            // Channel 0 goes from 10 to 240: invert the colour map and compare (1 level slack).
            let s = (f32::from(p[0]) - 10.0) / 230.0;
            let slack = 1.0 / 230.0;
            assert!(
                s >= lo - slack && s <= hi + slack,
                "({x}, {y}): {s} not in [{lo}, {hi}]"
            );
        }
    }

    #[test]
    fn gradient_runs_from_one_colour_to_the_other() {
        let g = Background::Gradient {
            from: [0, 0, 0],
            to: [255, 255, 255],
            angle_rad: 0.0,
        };
        let img = g.render(256, 8);
        // Left to right along +x: the first column is near `from`, the last near `to`, and
        // every row is non-decreasing.
        assert!(img.get_pixel(0, 3)[0] <= 1);
        assert!(img.get_pixel(255, 3)[0] >= 254);
        for y in 0..8 {
            for x in 1..256 {
                assert!(img.get_pixel(x, y)[0] >= img.get_pixel(x - 1, y)[0]);
            }
        }
    }

    #[test]
    fn noise_has_structure() {
        let img = NOISE.render(128, 128);
        let values: Vec<f64> = img.pixels().map(|p| f64::from(p[0])).collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64;
        // Not flat, and spatially correlated: neighbours differ far less than the spread.
        assert!(var.sqrt() > 10.0, "std {}", var.sqrt());
        let neighbour_diff = img
            .enumerate_pixels()
            .filter(|(x, _, _)| *x + 1 < 128)
            .map(|(x, y, p)| (f64::from(p[0]) - f64::from(img.get_pixel(x + 1, y)[0])).abs())
            .sum::<f64>()
            / (127.0 * 128.0);
        assert!(
            neighbour_diff < 0.25 * var.sqrt(),
            "{neighbour_diff} vs {}",
            var.sqrt()
        );
    }

    #[test]
    fn empty_image_renders() {
        assert_eq!(NOISE.render(0, 0).dimensions(), (0, 0));
    }
}
