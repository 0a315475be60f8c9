//! Image-based light on the CPU: equirectangular environment maps, their prefiltering (diffuse
//! irradiance as nine spherical-harmonic coefficients, specular as a small mip chain by
//! roughness, GGX importance-sampled) and the split-sum BRDF table. No GPU here: the renderer
//! uploads what this module computes.
//!
//! # Directions
//!
//! A map lives in its *environment frame*: +y up (the scene's ground normal), like the object
//! and group frames. Texel column `i` of `W`, row `j` of `H` (row 0 at the top) covers
//! longitude `phi = 2 pi ((i + 0.5) / W - 0.5)` and polar angle `theta = pi (j + 0.5) / H` from
//! +y, direction `(sin theta sin phi, cos theta, -sin theta cos phi)`: the image's centre
//! column looks along -z, its top row straight up.

use std::f64::consts::PI;

use super::brdf;

/// Width of the map every environment is resampled to before prefiltering, texels (its height
/// is half of it). Small on purpose: IBL carries low frequencies, and llvmpipe samples every
/// texel fetch on the CPU.
pub const PREFILTER_WIDTH_PX: u32 = 128;
/// Width of level 0 of the specular chain (roughness 0), texels; each level halves it.
pub const SPECULAR_WIDTH_PX: u32 = 64;
/// Levels of the specular chain: level `k` holds roughness `k / (levels - 1)`.
pub const SPECULAR_LEVELS: u32 = 5;
/// GGX samples per texel of a specular level above 0.
pub const SPECULAR_SAMPLES: u32 = 64;
/// Side of the split-sum BRDF table (n . v along x, roughness along y), texels.
pub const BRDF_LUT_PX: u32 = 32;
/// Samples per texel of the BRDF table.
pub const BRDF_LUT_SAMPLES: u32 = 128;

/// The real spherical-harmonic basis up to band 2, in the order of [`Prefiltered::sh`]:
/// `Y00, Y1-1 (y), Y10 (z), Y11 (x), Y2-2 (xy), Y2-1 (yz), Y20 (3z^2 - 1), Y21 (xz),
/// Y22 (x^2 - y^2)`, with the environment frame's axes.
pub fn sh_basis(d: [f64; 3]) -> [f64; 9] {
    let [x, y, z] = d;
    [
        0.282_094_791_773_878,
        0.488_602_511_902_919 * y,
        0.488_602_511_902_919 * z,
        0.488_602_511_902_919 * x,
        1.092_548_430_592_079 * x * y,
        1.092_548_430_592_079 * y * z,
        0.315_391_565_252_520 * (3.0 * z * z - 1.0),
        1.092_548_430_592_079 * x * z,
        0.546_274_215_296_039 * (x * x - y * y),
    ]
}

/// The cosine lobe's convolution weights per band (Ramamoorthi and Hanrahan 2001), divided by
/// pi: multiplied into the radiance coefficients they give irradiance / pi, the radiance a
/// white Lambertian surface reflects.
const COSINE_LOBE_OVER_PI: [f64; 3] = [1.0, 2.0 / 3.0, 1.0 / 4.0];

/// Why an environment map cannot be used.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum EnvironmentMapError {
    /// The texel count does not match the size, or the size is empty.
    #[error("environment map of {width}x{height} has {texels} texels")]
    Size {
        /// Width asked for.
        width: u32,
        /// Height asked for.
        height: u32,
        /// Texels given.
        texels: usize,
    },
    /// A texel is negative, NaN or infinite.
    #[error("environment map texel {index} is {value} (radiance must be finite and >= 0)")]
    Texel {
        /// Index of the texel.
        index: usize,
        /// The offending channel value.
        value: f32,
    },
}

/// An equirectangular environment map: linear RGB radiance, row-major, top row first.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvironmentMap {
    width: u32,
    height: u32,
    texels: Vec<[f32; 3]>,
}

impl EnvironmentMap {
    /// A map from its texels; every value must be finite and non-negative.
    pub fn new(
        width: u32,
        height: u32,
        texels: Vec<[f32; 3]>,
    ) -> Result<Self, EnvironmentMapError> {
        if width == 0 || height == 0 || texels.len() != width as usize * height as usize {
            return Err(EnvironmentMapError::Size {
                width,
                height,
                texels: texels.len(),
            });
        }
        for (index, texel) in texels.iter().enumerate() {
            if let Some(&value) = texel.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
                return Err(EnvironmentMapError::Texel { index, value });
            }
        }
        Ok(Self {
            width,
            height,
            texels,
        })
    }

    /// A map of the same radiance in every direction.
    pub fn uniform(radiance: [f32; 3]) -> Self {
        Self {
            width: 8,
            height: 4,
            texels: vec![radiance; 32],
        }
    }

    /// A map of `width x height` whose texel holds `radiance(direction)` at its centre.
    pub fn from_fn(width: u32, height: u32, radiance: impl Fn([f64; 3]) -> [f32; 3]) -> Self {
        let mut texels = Vec::with_capacity(width as usize * height as usize);
        for j in 0..height {
            for i in 0..width {
                texels.push(radiance(texel_direction(i, j, width, height)));
            }
        }
        Self {
            width,
            height,
            texels,
        }
    }

    /// Width in texels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in texels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The texels, row-major, top row first.
    pub fn texels(&self) -> &[[f32; 3]] {
        &self.texels
    }

    /// The map resampled to `width x height` by area: each output texel averages the input
    /// texels whose centres fall in it (nearest input texel when none does), so that a small
    /// bright source keeps its energy.
    pub fn resampled(&self, width: u32, height: u32) -> Self {
        if width == self.width && height == self.height {
            return self.clone();
        }
        let mut sums = vec![[0f64; 3]; width as usize * height as usize];
        let mut counts = vec![0u32; sums.len()];
        for j in 0..self.height {
            let out_j = (u64::from(j) * u64::from(height) / u64::from(self.height)) as usize;
            for i in 0..self.width {
                let out_i = (u64::from(i) * u64::from(width) / u64::from(self.width)) as usize;
                let k = out_j * width as usize + out_i;
                let texel = self.texels[(j * self.width + i) as usize];
                for c in 0..3 {
                    sums[k][c] += f64::from(texel[c]);
                }
                counts[k] += 1;
            }
        }
        let texels = (0..sums.len())
            .map(|k| {
                if counts[k] > 0 {
                    sums[k].map(|s| (s / f64::from(counts[k])) as f32)
                } else {
                    let (i, j) = (k as u32 % width, k as u32 / width);
                    let src_i = ((u64::from(i) * 2 + 1) * u64::from(self.width)
                        / (2 * u64::from(width))) as u32;
                    let src_j = ((u64::from(j) * 2 + 1) * u64::from(self.height)
                        / (2 * u64::from(height))) as u32;
                    self.texels[(src_j * self.width + src_i) as usize]
                }
            })
            .collect();
        Self {
            width,
            height,
            texels,
        }
    }

    /// Radiance towards `d` (a unit vector of the environment frame), bilinear, wrapping in
    /// longitude and clamped at the poles.
    pub fn sample(&self, d: [f64; 3]) -> [f64; 3] {
        let (u, v) = direction_uv(d);
        let x = u * f64::from(self.width) - 0.5;
        let y = (v * f64::from(self.height) - 0.5).clamp(0.0, f64::from(self.height - 1));
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let w = i64::from(self.width);
        let col = |c: f64| (c as i64).rem_euclid(w) as u32;
        let row = |r: f64| (r as u32).min(self.height - 1);
        let at = |c: u32, r: u32| self.texels[(r * self.width + c) as usize];
        let (c0, c1, r0, r1) = (col(x0), col(x0 + 1.0), row(y0), row(y0 + 1.0));
        std::array::from_fn(|k| {
            let top = f64::from(at(c0, r0)[k]) * (1.0 - fx) + f64::from(at(c1, r0)[k]) * fx;
            let bottom = f64::from(at(c0, r1)[k]) * (1.0 - fx) + f64::from(at(c1, r1)[k]) * fx;
            top * (1.0 - fy) + bottom * fy
        })
    }

    /// The nine spherical-harmonic coefficients of the radiance, per channel, integrated over
    /// the texels' solid angles.
    pub fn sh_radiance(&self) -> [[f64; 3]; 9] {
        let mut coefficients = [[0f64; 3]; 9];
        let texel_area = (2.0 * PI / f64::from(self.width)) * (PI / f64::from(self.height));
        for j in 0..self.height {
            let theta = PI * (f64::from(j) + 0.5) / f64::from(self.height);
            let solid_angle = texel_area * theta.sin();
            for i in 0..self.width {
                let basis = sh_basis(texel_direction(i, j, self.width, self.height));
                let texel = self.texels[(j * self.width + i) as usize];
                for (coefficient, y) in coefficients.iter_mut().zip(basis) {
                    for c in 0..3 {
                        coefficient[c] += f64::from(texel[c]) * y * solid_angle;
                    }
                }
            }
        }
        coefficients
    }
}

/// The unit direction at the centre of texel `(i, j)` of a `width x height` map.
pub fn texel_direction(i: u32, j: u32, width: u32, height: u32) -> [f64; 3] {
    let phi = 2.0 * PI * ((f64::from(i) + 0.5) / f64::from(width) - 0.5);
    let theta = PI * (f64::from(j) + 0.5) / f64::from(height);
    let (sin_t, cos_t) = theta.sin_cos();
    let (sin_p, cos_p) = phi.sin_cos();
    [sin_t * sin_p, cos_t, -sin_t * cos_p]
}

/// Map coordinates `(u, v)` in [0, 1] of the unit direction `d`.
pub fn direction_uv(d: [f64; 3]) -> (f64, f64) {
    let phi = d[0].atan2(-d[2]);
    let theta = d[1].clamp(-1.0, 1.0).acos();
    (0.5 + phi / (2.0 * PI), theta / PI)
}

/// What the renderer needs of one environment: computed once per map.
#[derive(Clone, Debug, PartialEq)]
pub struct Prefiltered {
    /// Diffuse light: the radiance a white Lambertian surface of normal `n` reflects is
    /// `sum_k sh[k] * Y_k(n)` ([`sh_basis`]), linear RGB.
    pub sh: [[f32; 3]; 9],
    /// The specular chain, level 0 first (roughness 0, [`SPECULAR_WIDTH_PX`] wide), each level
    /// half the size of the one before; level `k` is the radiance prefiltered with GGX of
    /// roughness `k / (SPECULAR_LEVELS - 1)` around the reflected direction (n = v = r).
    /// Empty when the specular chain was not asked for.
    pub specular: Vec<EnvironmentMap>,
}

impl Prefiltered {
    /// Bytes this holds (for cache budgets).
    pub fn bytes(&self) -> u64 {
        let texels: usize = self.specular.iter().map(|m| m.texels.len()).sum();
        (texels * std::mem::size_of::<[f32; 3]>() + std::mem::size_of::<Self>()) as u64
    }

    /// The radiance a white Lambertian surface with unit normal `n` (environment frame)
    /// reflects, from the spherical harmonics.
    pub fn diffuse(&self, n: [f64; 3]) -> [f64; 3] {
        let basis = sh_basis(n);
        std::array::from_fn(|c| {
            self.sh
                .iter()
                .zip(basis)
                .map(|(k, y)| f64::from(k[c]) * y)
                .sum::<f64>()
                .max(0.0)
        })
    }
}

/// Prefilters `map`: the irradiance spherical harmonics always, the GGX specular chain when
/// `specular`.
pub fn prefilter(map: &EnvironmentMap, specular: bool) -> Prefiltered {
    let base = map.resampled(PREFILTER_WIDTH_PX, PREFILTER_WIDTH_PX / 2);
    let radiance = base.sh_radiance();
    let mut sh = [[0f32; 3]; 9];
    for (k, coefficient) in radiance.iter().enumerate() {
        let band = match k {
            0 => 0,
            1..=3 => 1,
            _ => 2,
        };
        sh[k] = coefficient.map(|c| (c * COSINE_LOBE_OVER_PI[band]) as f32);
    }
    let specular = if specular {
        specular_chain(&base)
    } else {
        Vec::new()
    };
    Prefiltered { sh, specular }
}

/// The `i`th of `n` points of the Hammersley set in the unit square.
fn hammersley(i: u32, n: u32) -> (f64, f64) {
    (
        (f64::from(i) + 0.5) / f64::from(n),
        f64::from(i.reverse_bits()) / 4_294_967_296.0,
    )
}

/// A GGX half vector about +z for roughness `alpha = roughness^2`, from the unit-square point.
fn ggx_half_vector(point: (f64, f64), alpha: f64) -> [f64; 3] {
    let phi = 2.0 * PI * point.0;
    let cos_theta = ((1.0 - point.1) / (1.0 + (alpha * alpha - 1.0) * point.1)).sqrt();
    let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
    [sin_theta * phi.cos(), sin_theta * phi.sin(), cos_theta]
}

/// An orthonormal basis `(t, b)` completing the unit vector `n`.
fn tangent_frame(n: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let helper = if n[1].abs() < 0.999 {
        [0.0, 1.0, 0.0]
    } else {
        [1.0, 0.0, 0.0]
    };
    let t = normalize(cross(helper, n));
    (t, cross(n, t))
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn normalize(a: [f64; 3]) -> [f64; 3] {
    let length = dot(a, a).sqrt();
    a.map(|x| x / length)
}

/// The GGX-prefiltered chain of `base` (Karis 2013, n = v = r, weighted by n . l).
fn specular_chain(base: &EnvironmentMap) -> Vec<EnvironmentMap> {
    (0..SPECULAR_LEVELS)
        .map(|level| {
            let width = (SPECULAR_WIDTH_PX >> level).max(2);
            let height = (width / 2).max(1);
            if level == 0 {
                return base.resampled(width, height);
            }
            let roughness = f64::from(level) / f64::from(SPECULAR_LEVELS - 1);
            let alpha = roughness * roughness;
            // Sources blurred to about the lobe's width, so few samples do not alias.
            let source = base.resampled((width * 2).min(base.width), (height * 2).min(base.height));
            EnvironmentMap::from_fn(width, height, |n| {
                let (t, b) = tangent_frame(n);
                let mut sum = [0f64; 3];
                let mut weight = 0.0;
                for s in 0..SPECULAR_SAMPLES {
                    let h = ggx_half_vector(hammersley(s, SPECULAR_SAMPLES), alpha);
                    let h = [0, 1, 2].map(|k| t[k] * h[0] + b[k] * h[1] + n[k] * h[2]);
                    let v_dot_h = dot(n, h);
                    let l = [0, 1, 2].map(|k| 2.0 * v_dot_h * h[k] - n[k]);
                    let n_dot_l = dot(n, l);
                    if n_dot_l > 0.0 {
                        let radiance = source.sample(l);
                        for c in 0..3 {
                            sum[c] += radiance[c] * n_dot_l;
                        }
                        weight += n_dot_l;
                    }
                }
                sum.map(|s| (s / weight.max(1e-12)) as f32)
            })
        })
        .collect()
}

/// The split-sum BRDF table (Karis 2013): texel `(i, j)` holds the scale and bias on F0 of the
/// GGX / height-correlated Smith / Schlick specular integral of `shaders/brdf.wgsl`
/// ([`brdf`]) at `n . v = (i + 0.5) / side` and roughness
/// `(j + 0.5) / side`, row-major.
pub fn brdf_lut() -> Vec<[f32; 2]> {
    let side = BRDF_LUT_PX;
    let mut table = Vec::with_capacity((side * side) as usize);
    for j in 0..side {
        let roughness = (f64::from(j) + 0.5) / f64::from(side);
        let alpha = roughness * roughness;
        for i in 0..side {
            let n_dot_v = (f64::from(i) + 0.5) / f64::from(side);
            let v = [(1.0 - n_dot_v * n_dot_v).sqrt(), 0.0, n_dot_v];
            let (mut scale, mut bias) = (0.0, 0.0);
            for s in 0..BRDF_LUT_SAMPLES {
                let h = ggx_half_vector(hammersley(s, BRDF_LUT_SAMPLES), alpha);
                let v_dot_h = dot(v, h);
                let l = [0, 1, 2].map(|k| 2.0 * v_dot_h * h[k] - v[k]);
                let (n_dot_l, n_dot_h) = (l[2], h[2]);
                if n_dot_l > 0.0 {
                    // F D V n.l over the sample's density D n.h / (4 v.h), with the shader's
                    // height-correlated visibility V (brdf.wgsl).
                    let visibility = brdf::visibility_smith_ggx_correlated(n_dot_v, n_dot_l, alpha);
                    let g_vis = 4.0 * visibility * n_dot_l * v_dot_h.max(0.0) / n_dot_h.max(1e-12);
                    let fc = (1.0 - v_dot_h.max(0.0)).powi(5);
                    scale += (1.0 - fc) * g_vis;
                    bias += fc * g_vis;
                }
            }
            let n = f64::from(BRDF_LUT_SAMPLES);
            table.push([(scale / n) as f32, (bias / n) as f32]);
        }
    }
    table
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn texel_directions_round_trip_through_uv() {
        for (i, j) in [(0, 0), (5, 3), (63, 31), (32, 16)] {
            let d = texel_direction(i, j, 64, 32);
            let (u, v) = direction_uv(d);
            assert!((u * 64.0 - (f64::from(i) + 0.5)).abs() < 1e-9, "{i} {j}");
            assert!((v * 32.0 - (f64::from(j) + 0.5)).abs() < 1e-9, "{i} {j}");
        }
        // The centre column looks along -z, the top row up.
        let d = texel_direction(32, 0, 64, 1024);
        assert!(d[1] > 0.999);
        let d = texel_direction(31, 16, 64, 33);
        assert!(d[2] < -0.99, "{d:?}");
    }

    #[test]
    fn a_uniform_map_reflects_its_radiance_from_every_normal() {
        let prefiltered = prefilter(&EnvironmentMap::uniform([0.5, 1.0, 2.0]), true);
        for n in [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.6, -0.8, 0.0]] {
            let d = prefiltered.diffuse(n);
            for (got, want) in d.iter().zip([0.5, 1.0, 2.0]) {
                assert!((got - want).abs() < 1e-3 * want, "{n:?}: {d:?}");
            }
        }
        for level in &prefiltered.specular {
            for texel in level.texels() {
                assert!((texel[1] - 1.0).abs() < 1e-3, "{texel:?}");
            }
        }
    }

    #[test]
    fn sh_irradiance_of_a_bright_upper_hemisphere_is_the_analytic_value() {
        // Radiance 1 above the horizon, 0 below. Irradiance / pi at polar angle t of the
        // normal: (1 + cos t) / 2 exactly; order-2 SH reproduce it within 1.5 % of the maximum
        // (its band-3 and higher terms are small).
        let map = EnvironmentMap::from_fn(256, 128, |d| [if d[1] > 0.0 { 1.0 } else { 0.0 }; 3]);
        let prefiltered = prefilter(&map, false);
        for t_deg in [0.0f64, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0] {
            let t = t_deg.to_radians();
            let n = [t.sin(), t.cos(), 0.0];
            let got = prefiltered.diffuse(n)[0];
            let want = (1.0 + t.cos()) / 2.0;
            assert!((got - want).abs() < 0.015, "{t_deg} deg: {got} vs {want}");
        }
    }

    #[test]
    fn resampling_keeps_the_energy_of_a_small_source() {
        let mut texels = vec![[0.0f32; 3]; 512 * 256];
        texels[100 * 512 + 300] = [1000.0; 3];
        let map = EnvironmentMap::new(512, 256, texels).expect("valid");
        let small = map.resampled(64, 32);
        let total: f64 = small.texels().iter().map(|t| f64::from(t[0])).sum();
        // 64 input texels per output texel: the sum shrinks by exactly that factor.
        assert!((total - 1000.0 / 64.0).abs() < 1e-3, "{total}");
    }

    #[test]
    fn bad_texels_are_refused() {
        assert!(matches!(
            EnvironmentMap::new(2, 1, vec![[0.0; 3], [f32::NAN, 0.0, 0.0]]),
            Err(EnvironmentMapError::Texel { index: 1, .. })
        ));
        assert!(matches!(
            EnvironmentMap::new(2, 2, vec![[0.0; 3]]),
            Err(EnvironmentMapError::Size { .. })
        ));
    }

    #[test]
    fn the_brdf_table_is_bounded_and_smooth_dielectrics_reflect_little() {
        let lut = brdf_lut();
        assert_eq!(lut.len(), (BRDF_LUT_PX * BRDF_LUT_PX) as usize);
        for &[scale, bias] in &lut {
            assert!((0.0..=1.05).contains(&(scale + bias)), "{scale} {bias}");
        }
        // Smooth, seen head on: the integral is F0 itself (scale near 1, bias near 0).
        let [scale, bias] = lut[(BRDF_LUT_PX - 1) as usize];
        assert!(scale > 0.9 && bias < 0.05, "{scale} {bias}");
    }

    /// The specular lobe's directional albedo of `brdf.rs` (F D V n.l over the hemisphere, the
    /// midpoint rule in cos theta and phi) for `f0` at `n_dot_v` and `roughness`.
    fn integrated_specular_albedo(f0: f64, n_dot_v: f64, roughness: f64) -> f64 {
        let alpha = roughness * roughness;
        let v = [(1.0 - n_dot_v * n_dot_v).sqrt(), 0.0, n_dot_v];
        let (rings, segments) = (400u32, 200u32);
        let mut sum = 0.0;
        for i in 0..rings {
            let cos_t = (f64::from(i) + 0.5) / f64::from(rings);
            let sin_t = (1.0 - cos_t * cos_t).sqrt();
            for j in 0..segments {
                let phi = 2.0 * PI * (f64::from(j) + 0.5) / f64::from(segments);
                let l = [sin_t * phi.cos(), sin_t * phi.sin(), cos_t];
                let h = normalize([v[0] + l[0], v[1] + l[1], v[2] + l[2]]);
                let fresnel = f0 + (1.0 - f0) * (1.0 - dot(v, h).clamp(0.0, 1.0)).powi(5);
                sum += fresnel
                    * brdf::distribution_ggx(h[2].clamp(0.0, 1.0), alpha)
                    * brdf::visibility_smith_ggx_correlated(n_dot_v, cos_t, alpha)
                    * cos_t;
            }
        }
        sum * 2.0 * PI / f64::from(rings * segments)
    }

    #[test]
    fn the_brdf_table_is_the_shaders_specular_lobe_integrated() {
        // The table's f0 * scale + bias against the hemisphere integral of brdf.rs's GGX /
        // Smith / Schlick lobe, for a metal (f0 = 1) and a dielectric (f0 = 0.04), at texel
        // centres from smooth to rough and oblique to head on. Tolerance 3 % relative plus
        // 0.002: 128 Hammersley samples per texel against a 400 x 200 midpoint rule.
        let lut = brdf_lut();
        let side = BRDF_LUT_PX as usize;
        for (i, j) in [(8usize, 16usize), (20, 12), (28, 20), (16, 31), (31, 26)] {
            let n_dot_v = (i as f64 + 0.5) / side as f64;
            let roughness = (j as f64 + 0.5) / side as f64;
            let [scale, bias] = lut[j * side + i].map(f64::from);
            for f0 in [1.0, 0.04] {
                let want = integrated_specular_albedo(f0, n_dot_v, roughness);
                let got = f0 * scale + bias;
                assert!(
                    (got - want).abs() <= 0.03 * want + 0.002,
                    "n.v {n_dot_v} roughness {roughness} f0 {f0}: table {got}, integral {want}"
                );
            }
        }
    }
}
