//! Backgrounds drawn on the CPU: solid colours, linear gradients and fBm value-noise textures.
//!
//! A [`Background`] holds only the sampled parameters; [`Background::render`] is a pure
//! function of them and the image size. Noise is evaluated on a coarse grid every
//! [`NOISE_GRID_STEP_PX`] pixels (from per-octave tables of lattice values) and bilinearly
//! upsampled; colours come from a tabulated colour map. That keeps every kind well below
//! 2 ms at 512 x 512 (see `benches/scene.rs`).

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
        /// Number of octaves; at most [`NOISE_MAX_OCTAVES`] are used, and those whose cells are
        /// finer than [`NOISE_MIN_CELL_PX`] are dropped.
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

/// The colour map `s in [0, 1] -> from + (to - from) * s`, tabulated at [`COLOR_MAP_LEVELS`]
/// evenly spaced values of `s` (rounded to the nearest sRGB level).
struct ColorMap {
    table: Vec<[u8; 3]>,
}

/// Entries of a tabulated colour map: far finer than the 256 output levels, so the table
/// changes no colour by more than one level against exact evaluation.
pub const COLOR_MAP_LEVELS: usize = 4096;

impl ColorMap {
    fn new(from: [u8; 3], to: [u8; 3]) -> Self {
        let last = (COLOR_MAP_LEVELS - 1) as f64;
        let table = (0..COLOR_MAP_LEVELS)
            .map(|k| {
                let s = k as f64 / last;
                std::array::from_fn(|c| {
                    let (a, b) = (f64::from(from[c]), f64::from(to[c]));
                    (a + (b - a) * s).round().clamp(0.0, 255.0) as u8
                })
            })
            .collect();
        Self { table }
    }

    fn get(&self, s: f32) -> [u8; 3] {
        let last = (COLOR_MAP_LEVELS - 1) as f32;
        let index = (s.clamp(0.0, 1.0) * last + 0.5) as usize;
        self.table[index.min(COLOR_MAP_LEVELS - 1)]
    }
}

/// Fills a `width x height` RGB image row by row from `row_fn(y, row)`, where `row` holds the
/// row's pixels as `[r, g, b]` triples.
fn image_from_rows(width: u32, height: u32, mut row_fn: impl FnMut(u32, &mut [u8])) -> RgbImage {
    let row_len = width as usize * 3;
    let mut pixels = vec![0u8; row_len * height as usize];
    if row_len > 0 {
        for (y, row) in pixels.chunks_exact_mut(row_len).enumerate() {
            row_fn(y as u32, row);
        }
    }
    RgbImage::from_raw(width, height, pixels).unwrap_or_else(|| RgbImage::new(width, height))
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
    let scale = if half_extent > 0.0 {
        0.5 / half_extent
    } else {
        0.0
    };
    let map = ColorMap::new(from, to);
    let step_x = (cos_a * scale) as f32;
    image_from_rows(width, height, |y, row| {
        // s is affine along a row: s(x) = s(0) + x * step_x.
        let along_first = (0.5 - half_w) * cos_a + (f64::from(y) + 0.5 - half_h) * sin_a;
        let s_first = (0.5 + along_first * scale) as f32;
        for (x, pixel) in row.chunks_exact_mut(3).enumerate() {
            pixel.copy_from_slice(&map.get(s_first + x as f32 * step_x));
        }
    })
}

/// SplitMix64's finaliser.
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// One octave of value noise: lattice values in `[0, 1)` at integer points `(ix, iy)`, keyed by
/// the octave's key, tabulated for `ix in 0..=nx`, `iy in 0..=ny`.
struct Lattice {
    values: Vec<f64>,
    stride: usize,
    cell_px: f64,
    amplitude: f64,
}

impl Lattice {
    fn new(key: u64, cell_px: f64, amplitude: f64, width: u32, height: u32) -> Self {
        // Nodes up to the last coarse grid node, which lies at most one grid step past the edge.
        let extent = |side: u32| {
            let last_px = f64::from(side.div_ceil(NOISE_GRID_STEP_PX) * NOISE_GRID_STEP_PX);
            (last_px / cell_px).floor() as usize + 2
        };
        let (nx, ny) = (extent(width), extent(height));
        let mut values = Vec::with_capacity(nx * ny);
        for iy in 0..ny as u64 {
            let row_key = mix64(key ^ iy);
            values.extend((0..nx as u64).map(|ix| {
                let h = mix64(row_key.wrapping_add(ix.wrapping_mul(0x9e37_79b9_7f4a_7c15)));
                (h >> 11) as f64 / (1u64 << 53) as f64
            }));
        }
        Self {
            values,
            stride: nx,
            cell_px,
            amplitude,
        }
    }

    /// Adds `amplitude *` this octave's smoothly interpolated value at every coarse grid node
    /// (node `(i, j)` at pixel position `(i, j) * step_px`) to `sums`, row-major.
    fn accumulate(&self, sums: &mut [f64], grid_w: usize, step_px: f64) {
        let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
        let split = |node: usize| {
            let g = node as f64 * step_px / self.cell_px;
            let g0 = g.floor();
            (g0 as usize, smooth(g - g0))
        };
        let columns: Vec<(usize, f64)> = (0..grid_w).map(split).collect();
        for (j, row_sums) in sums.chunks_exact_mut(grid_w).enumerate() {
            let (y0, sy) = split(j);
            let top = &self.values[y0 * self.stride..(y0 + 1) * self.stride];
            let bottom = &self.values[(y0 + 1) * self.stride..(y0 + 2) * self.stride];
            for (sum, &(x0, sx)) in row_sums.iter_mut().zip(&columns) {
                let upper = top[x0] + (top[x0 + 1] - top[x0]) * sx;
                let lower = bottom[x0] + (bottom[x0 + 1] - bottom[x0]) * sx;
                *sum += self.amplitude * (upper + (lower - upper) * sy);
            }
        }
    }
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
    let base_cell_px = cell_px.max(NOISE_MIN_CELL_PX);
    let lattices: Vec<Lattice> = (0..octaves.min(NOISE_MAX_OCTAVES))
        .map(|k| (k, base_cell_px / f64::from(1u32 << k)))
        .take_while(|&(k, cell)| k == 0 || cell >= NOISE_MIN_CELL_PX)
        .map(|(k, cell)| {
            let key = mix64(seed ^ mix64(u64::from(k) + 1));
            Lattice::new(key, cell, NOISE_PERSISTENCE.powi(k as i32), width, height)
        })
        .collect();
    let amplitude_sum: f64 = lattices.iter().map(|l| l.amplitude).sum();
    let mut sums = vec![0.0f64; grid_w * grid_h];
    for lattice in &lattices {
        lattice.accumulate(&mut sums, grid_w, f64::from(NOISE_GRID_STEP_PX));
    }
    let values = sums
        .into_iter()
        .map(|sum| {
            let fbm = if amplitude_sum > 0.0 {
                sum / amplitude_sum
            } else {
                0.5
            };
            (0.5 + (fbm - 0.5) * NOISE_CONTRAST).clamp(0.0, 1.0) as f32
        })
        .collect();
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
    let map = ColorMap::new(low, high);
    let mut between_rows = vec![0f32; grid_w];
    image_from_rows(width, height, |y, row| {
        // Bilinear: first between the two grid rows, then along the row.
        let (j0, ty) = rows[y as usize];
        let top = &grid[j0 * grid_w..(j0 + 1) * grid_w];
        let bottom = &grid[(j0 + 1) * grid_w..(j0 + 2) * grid_w];
        for ((v, &t), &b) in between_rows.iter_mut().zip(top).zip(bottom) {
            *v = t + (b - t) * ty;
        }
        for (pixel, &(i0, tx)) in row.chunks_exact_mut(3).zip(&columns) {
            let (left, right) = (between_rows[i0], between_rows[i0 + 1]);
            pixel.copy_from_slice(&map.get(left + (right - left) * tx));
        }
    })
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
    fn tabulated_colour_map_is_within_one_level_of_exact() {
        let (from, to) = ([3u8, 250, 128], [255u8, 0, 129]);
        let map = ColorMap::new(from, to);
        for k in 0..=10_000 {
            let s = k as f32 / 10_000.0;
            let got = map.get(s);
            for c in 0..3 {
                let exact = f32::from(from[c]) + (f32::from(to[c]) - f32::from(from[c])) * s;
                assert!(
                    (f32::from(got[c]) - exact).abs() <= 1.0,
                    "s = {s}, channel {c}"
                );
            }
        }
        assert_eq!(map.get(-1.0), from);
        assert_eq!(map.get(2.0), to);
    }

    #[test]
    fn empty_image_renders() {
        assert_eq!(NOISE.render(0, 0).dimensions(), (0, 0));
    }
}
