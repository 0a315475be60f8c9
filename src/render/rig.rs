//! The light rig of a frame: an environment (prefiltered, see [`super::ibl`]), up to
//! [`MAX_PUNCTUAL_LIGHTS`] directional lights with soft shadows, and screen-space ambient
//! occlusion; and its uniform as `shaders/lighting.wgsl` reads it.

use bytemuck::{Pod, Zeroable};
use nalgebra::Rotation3;

use super::ibl::{Prefiltered, SPECULAR_LEVELS};

/// The most punctual lights a rig holds (one shadow-map layer each).
pub const MAX_PUNCTUAL_LIGHTS: usize = 3;

/// Radius of the shadow filter (a 16-tap Poisson disk) when a rig does not say, shadow-map
/// texels: about the 3 x 3 filter's reach, with the softer falloff of a disk.
pub const DEFAULT_SHADOW_FILTER_TEXELS: f32 = 2.0;

/// One directional light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PunctualLight {
    /// Unit vector from the surface towards the light, camera coordinates.
    pub direction_in_camera: [f32; 3],
    /// Colour times intensity, linear RGB: a white Lambertian surface facing the light reflects
    /// this radiance (the legacy [`super::Lighting::radiance`] convention).
    pub radiance: [f32; 3],
}

/// Screen-space ambient occlusion of the environment light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AmbientOcclusion {
    /// 0 (none) to 1 (full): how much of the estimated occlusion darkens the environment light.
    pub strength: f32,
    /// Radius of the neighbourhood searched for occluders, metres.
    pub radius_m: f32,
}

/// How a frame is lit when it is not lit by its [`super::Lighting`] alone.
#[derive(Clone, Copy, Debug)]
pub struct LightRig<'a> {
    /// The environment, prefiltered; with its specular chain (`prefilter(map, true)`) for
    /// [`super::Shading::Pbr`], whose specular term reads it (without one it reads the chain
    /// last uploaded, black at first). Lambert shading reads the harmonics alone.
    pub environment: &'a Prefiltered,
    /// Camera coordinates to the environment frame (+y up), rotation only.
    pub environment_from_camera: Rotation3<f64>,
    /// Factor on the environment's radiance.
    pub environment_intensity: f32,
    /// The directional lights, at most [`MAX_PUNCTUAL_LIGHTS`] (more are ignored). Each casts
    /// shadows when the renderer's [`super::RenderOptions::shadows`] is on.
    pub lights: &'a [PunctualLight],
    /// Radius of the shadow filter, shadow-map texels.
    pub shadow_filter_texels: f32,
    /// Ambient occlusion, or none.
    pub ambient_occlusion: Option<AmbientOcclusion>,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct PunctualLightUniform {
    pub direction_in_camera: [f32; 4],
    pub radiance: [f32; 4],
    pub light_clip_from_camera: [[f32; 4]; 4],
    pub shadow: [f32; 4],
}

/// `LightRig` of lighting.wgsl; all zero: the frame's own light shades.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(super) struct RigUniform {
    pub mode: [f32; 4],
    pub environment_from_camera: [[f32; 4]; 3],
    pub sh: [[f32; 4]; 9],
    pub specular: [f32; 4],
    pub lights: [PunctualLightUniform; MAX_PUNCTUAL_LIGHTS],
}

/// A light's shadow in the uniform's terms: the light's clip transform (columns), depth bias
/// in shadow-map depth units, normal offset in metres.
pub(super) struct LightShadow {
    pub light_clip_from_camera: [[f32; 4]; 4],
    pub depth_bias: f32,
    pub normal_offset_m: f32,
}

impl RigUniform {
    /// The uniform of `rig`; `shadows[k]` is light k's shadow, if it casts one;
    /// `filter_uv` the filter radius in shadow-map UV.
    pub fn new(rig: &LightRig<'_>, shadows: &[Option<LightShadow>], filter_uv: f32) -> Self {
        let mut uniform = Self::zeroed();
        let light_count = rig.lights.len().min(MAX_PUNCTUAL_LIGHTS);
        let (strength, radius_m) = rig
            .ambient_occlusion
            .map_or((0.0, 0.0), |ao| (ao.strength, ao.radius_m));
        uniform.mode = [1.0, light_count as f32, strength, radius_m];
        let m = rig.environment_from_camera.matrix();
        uniform.environment_from_camera =
            std::array::from_fn(|c| [m[(0, c)] as f32, m[(1, c)] as f32, m[(2, c)] as f32, 0.0]);
        for (slot, k) in uniform.sh.iter_mut().zip(&rig.environment.sh) {
            *slot = [
                k[0] * rig.environment_intensity,
                k[1] * rig.environment_intensity,
                k[2] * rig.environment_intensity,
                0.0,
            ];
        }
        uniform.specular = [(SPECULAR_LEVELS - 1) as f32, 0.0, 0.0, 0.0];
        for (k, light) in rig.lights.iter().take(MAX_PUNCTUAL_LIGHTS).enumerate() {
            let [x, y, z] = light.direction_in_camera;
            let [r, g, b] = light.radiance;
            let shadow = shadows.get(k).and_then(Option::as_ref);
            uniform.lights[k] = PunctualLightUniform {
                direction_in_camera: [x, y, z, if shadow.is_some() { 1.0 } else { 0.0 }],
                radiance: [r, g, b, 0.0],
                light_clip_from_camera: shadow.map_or([[0.0; 4]; 4], |s| s.light_clip_from_camera),
                shadow: shadow.map_or([0.0; 4], |s| {
                    [0.0, s.depth_bias, filter_uv, s.normal_offset_m]
                }),
            };
        }
        uniform
    }
}
