//! The light rig's per-sample draws (`[lighting]`'s rig keys): the environment and its
//! rotation and intensity, the second and third lights, colour temperatures; and the radiance
//! of the procedural environments (sky, indoor rig) as functions of direction.
//!
//! The draws come from a stream of their own (`synth::seed::Stream::Lighting`, keyed by the
//! sample's seed), always [`LIGHTING_DRAWS`] of them, so that they never shift the view's,
//! the layout's or the randomisation's draws: a scene without rig keys keeps its bytes.
//! The first light is the view's own ([`crate::scene::Light`]); the rig only recolours it.

use std::f64::consts::PI;

use nalgebra::{Rotation3, Vector3};

use crate::scene::distribution::unit;
use crate::scene::environment::Sky;
use crate::scene::sample::{Light, view_direction};
use crate::scene::spec::{LightEnvironment, LightingSpec};
use crate::seed::{Stream, derive_seed, rng_from_seed};

/// How many unit draws one sample's light rig takes, whatever the scene.
pub const LIGHTING_DRAWS: usize = 32;

// Indices into the draws.
const ROTATION: usize = 0;
const INTENSITY: usize = 1;
const MAP: usize = 2;
const FILL: usize = 3; // 2 lights x (azimuth, elevation, intensity, r, g, b)
const TEMPERATURE: usize = 15; // 3 lights
const SKY: usize = 18; // zenith value, horizon value, hue shift
const WINDOW_AZIMUTH: usize = 21;
const WINDOW_ELEVATION: usize = 22;
const WINDOW_RADIANCE: usize = 23;
const CEILING_RADIANCE: usize = 24;
const WALL: usize = 25; // value, warmth

/// One directional light of a sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigLight {
    /// Unit vector in camera coordinates from the surface towards the light.
    pub direction_in_camera: Vector3<f64>,
    /// Colour times intensity, linear RGB.
    pub radiance: [f32; 3],
}

/// The environment drawn for one sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SampledEnvironment {
    /// The same radiance everywhere (white `radiance`).
    Uniform {
        /// Radiance, linear.
        radiance: f64,
    },
    /// The procedural sky.
    Sky(ProceduralSky),
    /// The procedural indoor rig.
    Indoor(IndoorRig),
    /// File `index` of the environment maps (sorted by path).
    Map {
        /// Index into the maps.
        index: usize,
    },
}

/// A sky gradient over a ground, linear RGB.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProceduralSky {
    /// Radiance at the horizon.
    pub horizon: [f64; 3],
    /// Radiance straight up.
    pub zenith: [f64; 3],
    /// Radiance from below the horizon (the ground lit by the sky).
    pub ground: [f64; 3],
}

/// Share of the horizon's radiance the ground sends back up (a mid-grey road).
pub const SKY_GROUND_ALBEDO: f64 = 0.3;

impl ProceduralSky {
    /// The sky of an `[environment]` street: its own colours, decoded from sRGB.
    pub fn from_sky(sky: &Sky) -> Self {
        let decode = |c: [u8; 3]| c.map(|v| srgb_to_linear(f64::from(v) / 255.0));
        let horizon = decode(sky.horizon);
        Self {
            horizon,
            zenith: decode(sky.zenith),
            ground: horizon.map(|h| h * SKY_GROUND_ALBEDO),
        }
    }

    /// Radiance towards the unit direction `d` (environment frame, +y up): above the horizon
    /// `horizon + (zenith - horizon) sqrt(d.y)`, as the street's visible sky is drawn; below
    /// it `ground`.
    pub fn radiance(&self, d: [f64; 3]) -> [f64; 3] {
        if d[1] >= 0.0 {
            let t = d[1].sqrt();
            std::array::from_fn(|c| self.horizon[c] + (self.zenith[c] - self.horizon[c]) * t)
        } else {
            self.ground
        }
    }
}

/// A room's light as an environment: walls, a ceiling panel straight up, a window, a floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IndoorRig {
    /// Radiance of the walls (and the ceiling around the panel), linear RGB.
    pub wall: [f64; 3],
    /// Radiance of the floor.
    pub floor: [f64; 3],
    /// Radiance of the ceiling panel: a cap of [`INDOOR_PANEL_DEG`] around straight up.
    pub panel: [f64; 3],
    /// Radiance of the window.
    pub window: [f64; 3],
    /// Azimuth of the window's centre (about +y from -z towards +x), radians.
    pub window_azimuth_rad: f64,
    /// Elevation of the window's centre, radians.
    pub window_elevation_rad: f64,
}

/// Half-angle of the indoor rig's ceiling panel, degrees.
pub const INDOOR_PANEL_DEG: f64 = 25.0;
/// Half-width (azimuth) and half-height (elevation) of the indoor rig's window, degrees.
pub const INDOOR_WINDOW_HALF_DEG: [f64; 2] = [22.0, 18.0];

impl IndoorRig {
    /// Radiance towards the unit direction `d` (environment frame, +y up).
    pub fn radiance(&self, d: [f64; 3]) -> [f64; 3] {
        let elevation = d[1].clamp(-1.0, 1.0).asin();
        if elevation < 0.0 {
            return self.floor;
        }
        if elevation > (90.0 - INDOOR_PANEL_DEG).to_radians() {
            return self.panel;
        }
        let azimuth = d[0].atan2(-d[2]);
        let mut off = (azimuth - self.window_azimuth_rad).rem_euclid(2.0 * PI);
        if off > PI {
            off -= 2.0 * PI;
        }
        if off.abs() < INDOOR_WINDOW_HALF_DEG[0].to_radians()
            && (elevation - self.window_elevation_rad).abs()
                < INDOOR_WINDOW_HALF_DEG[1].to_radians()
        {
            return self.window;
        }
        self.wall
    }
}

/// Everything the light rig draws for one sample.
#[derive(Clone, Debug, PartialEq)]
pub struct SampledLighting {
    /// The environment.
    pub environment: SampledEnvironment,
    /// Rotation of the environment about the up axis, radians.
    pub rotation_rad: f64,
    /// Factor on the environment's radiance.
    pub intensity: f64,
    /// The directional lights: the view's own first, then the fill lights.
    pub lights: Vec<RigLight>,
}

impl SampledEnvironment {
    /// Radiance towards `d` of a procedural environment (`None` for a map).
    pub fn radiance(&self, d: [f64; 3]) -> Option<[f64; 3]> {
        match self {
            Self::Uniform { radiance } => Some([*radiance; 3]),
            Self::Sky(sky) => Some(sky.radiance(d)),
            Self::Indoor(rig) => Some(rig.radiance(d)),
            Self::Map { .. } => None,
        }
    }
}

impl LightingSpec {
    /// The light rig of the sample with seed `sample_seed`, or `None` when the scene uses no
    /// rig key ([`LightingSpec::uses_rig`]). `light` is the view's own light (the first),
    /// `ambient` its drawn ambient (the environment of `environment = "none"`),
    /// `camera_from_group` the view's rotation (the group frame has +y up), `sky` the
    /// `[environment]`'s sky if it has one, `map_count` the number of environment maps.
    pub fn sample_rig(
        &self,
        sample_seed: u64,
        light: &Light,
        camera_from_group: &Rotation3<f64>,
        view_azimuth_rad: f64,
        sky: Option<&Sky>,
        map_count: usize,
    ) -> Option<SampledLighting> {
        if !self.uses_rig() {
            return None;
        }
        let mut rng = rng_from_seed(derive_seed(sample_seed, Stream::Lighting, &[]));
        let d: [f64; LIGHTING_DRAWS] = std::array::from_fn(|_| unit(&mut rng));
        let temperature = |k: usize| {
            if self.light_temperature_k.max > 0.0 {
                temperature_rgb(self.light_temperature_k.lerp(d[TEMPERATURE + k]))
            } else {
                [1.0; 3]
            }
        };
        let mut lights = Vec::with_capacity(self.lights as usize);
        let tint = temperature(0);
        lights.push(RigLight {
            direction_in_camera: light.direction_in_camera,
            radiance: std::array::from_fn(|c| {
                (f64::from(light.color[c]) * tint[c] * f64::from(light.intensity)) as f32
            }),
        });
        for k in 1..self.lights.min(3) as usize {
            let base = FILL + 6 * (k - 1);
            let azimuth_rad = view_azimuth_rad + self.azimuth_deg.lerp(d[base]).to_radians();
            let elevation_rad = self.elevation_deg.lerp(d[base + 1]).to_radians();
            let intensity = self.fill_intensity.lerp(d[base + 2]);
            let jittered: [f64; 3] =
                std::array::from_fn(|c| 1.0 + self.color_jitter * (2.0 * d[base + 3 + c] - 1.0));
            let mean = jittered.iter().sum::<f64>() / 3.0;
            let tint = temperature(k);
            lights.push(RigLight {
                direction_in_camera: camera_from_group * view_direction(azimuth_rad, elevation_rad),
                radiance: std::array::from_fn(|c| {
                    (jittered[c] / mean * tint[c] * intensity) as f32
                }),
            });
        }
        let environment = match self.environment {
            LightEnvironment::None => SampledEnvironment::Uniform {
                radiance: f64::from(light.ambient),
            },
            LightEnvironment::Uniform => SampledEnvironment::Uniform { radiance: 1.0 },
            LightEnvironment::Sky => SampledEnvironment::Sky(match sky {
                Some(sky) => ProceduralSky::from_sky(sky),
                None => {
                    let zenith_value = 0.25 + 0.35 * d[SKY];
                    let horizon_value = 0.5 + 0.4 * d[SKY + 1];
                    let shift = 0.1 * (d[SKY + 2] - 0.5);
                    let zenith = [
                        zenith_value * (0.45 + shift),
                        zenith_value * 0.7,
                        zenith_value,
                    ];
                    let horizon = [horizon_value * 0.85, horizon_value * 0.92, horizon_value];
                    ProceduralSky {
                        horizon,
                        zenith,
                        ground: horizon.map(|h| h * SKY_GROUND_ALBEDO),
                    }
                }
            }),
            LightEnvironment::Indoor => {
                let value = 0.2 + 0.25 * d[WALL];
                let warmth = 0.08 * d[WALL + 1];
                let wall = [value * (1.0 + warmth), value, value * (1.0 - warmth)];
                SampledEnvironment::Indoor(IndoorRig {
                    wall,
                    floor: wall.map(|w| w * 0.5),
                    panel: [1.5 + 2.5 * d[CEILING_RADIANCE]; 3],
                    window: {
                        let w = 2.0 + 4.0 * d[WINDOW_RADIANCE];
                        [w * 0.92, w * 0.97, w]
                    },
                    window_azimuth_rad: 2.0 * PI * d[WINDOW_AZIMUTH] - PI,
                    window_elevation_rad: (10.0 + 20.0 * d[WINDOW_ELEVATION]).to_radians(),
                })
            }
            LightEnvironment::Maps => SampledEnvironment::Map {
                index: ((d[MAP] * map_count as f64) as usize).min(map_count.saturating_sub(1)),
            },
        };
        Some(SampledLighting {
            environment,
            rotation_rad: self.environment_rotation_deg.lerp(d[ROTATION]).to_radians(),
            intensity: self.environment_intensity.lerp(d[INTENSITY]),
            lights,
        })
    }
}

/// The sRGB transfer function's inverse.
fn srgb_to_linear(v: f64) -> f64 {
    if v <= 0.040_45 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// The linear-sRGB colour of a black body at `kelvin` (1667 K to 25000 K, clamped), scaled to
/// channel mean 1: the CIE 1931 chromaticity of the Planckian locus from Kim et al.'s cubic
/// splines (2002), at luminance 1, through the XYZ to linear sRGB matrix, negative channels
/// clipped.
pub fn temperature_rgb(kelvin: f64) -> [f64; 3] {
    let t = kelvin.clamp(1667.0, 25000.0);
    let (t1, t2, t3) = (1e3 / t, 1e6 / (t * t), 1e9 / (t * t * t));
    let x = if t <= 4000.0 {
        -0.266_123_9 * t3 - 0.234_358_9 * t2 + 0.877_695_6 * t1 + 0.179_910
    } else {
        -3.025_846_9 * t3 + 2.107_037_9 * t2 + 0.222_634_7 * t1 + 0.240_390
    };
    let (x2, x3) = (x * x, x * x * x);
    let y = if t <= 2222.0 {
        -1.106_381_4 * x3 - 1.348_110_20 * x2 + 2.185_558_32 * x - 0.202_196_83
    } else if t <= 4000.0 {
        -0.954_947_6 * x3 - 1.374_185_93 * x2 + 2.091_370_15 * x - 0.167_488_67
    } else {
        3.081_758_0 * x3 - 5.873_386_70 * x2 + 3.751_129_97 * x - 0.370_014_83
    };
    let (big_x, big_y, big_z) = (x / y, 1.0, (1.0 - x - y) / y);
    let rgb = [
        (3.240_454_2 * big_x - 1.537_138_5 * big_y - 0.498_531_4 * big_z).max(0.0),
        (-0.969_266_0 * big_x + 1.876_010_8 * big_y + 0.041_556_0 * big_z).max(0.0),
        (0.055_643_4 * big_x - 0.204_025_9 * big_y + 1.057_225_2 * big_z).max(0.0),
    ];
    let mean = rgb.iter().sum::<f64>() / 3.0;
    rgb.map(|c| c / mean)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn daylight_is_near_white_and_candles_are_red() {
        let d65 = temperature_rgb(6504.0);
        for c in d65 {
            assert!((c - 1.0).abs() < 0.05, "{d65:?}");
        }
        let warm = temperature_rgb(2000.0);
        assert!(warm[0] > warm[1] && warm[1] > warm[2], "{warm:?}");
        let cold = temperature_rgb(12000.0);
        assert!(cold[2] > cold[0], "{cold:?}");
    }

    #[test]
    fn the_indoor_rig_has_its_panel_above_and_its_floor_below() {
        let rig = IndoorRig {
            wall: [0.3; 3],
            floor: [0.1; 3],
            panel: [3.0; 3],
            window: [5.0; 3],
            window_azimuth_rad: 0.0,
            window_elevation_rad: 0.3,
        };
        assert_eq!(rig.radiance([0.0, 1.0, 0.0]), [3.0; 3]);
        assert_eq!(rig.radiance([0.0, -1.0, 0.0]), [0.1; 3]);
        // Towards -z at the window's elevation.
        let e: f64 = 0.3;
        assert_eq!(rig.radiance([0.0, e.sin(), -e.cos()]), [5.0; 3]);
        assert_eq!(rig.radiance([0.0, e.sin(), e.cos()]), [0.3; 3]);
    }
}
