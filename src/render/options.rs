//! How the RGB image is rendered: shading model, anti-aliasing, texture filtering and shadows.
//! None changes the location field, the instance mask or depth, which always come from the
//! single-sample pass.

/// The shading model of the RGB image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Shading {
    /// Lambert diffuse on the base colour (and its texture) plus a uniform ambient: synth's
    /// original look, every other material field ignored.
    #[default]
    Lambert,
    /// glTF's metallic-roughness model (`shaders/brdf.wgsl`): GGX, Smith height-correlated
    /// visibility, Schlick Fresnel, Lambert diffuse, with normal, metallic-roughness and
    /// occlusion maps and the procedural families' material patterns.
    Pbr,
}

/// Rendering options of a [`Renderer`](super::Renderer). The default renders as synth always
/// has: Lambert shading, one sample per pixel, textures without mipmaps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RenderOptions {
    /// Samples per pixel of the RGB image: 1 (no anti-aliasing) or 4 (4x multisampling,
    /// resolved in linear light). The only counts every wgpu adapter supports.
    pub antialias_samples: u32,
    /// Give every texture a full mip chain (box-filtered in linear light on the CPU) and sample
    /// it trilinearly, with anisotropic filtering where the adapter has it.
    pub mipmaps: bool,
    /// Shadows of the directional light: the objects cast them on each other and on the scene
    /// context, through a shadow map ([`super::SHADOW_MAP_PX`] texels square, filtered
    /// over 3 x 3 comparisons).
    pub shadows: bool,
    /// The shading model.
    pub shading: Shading,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            antialias_samples: Self::NO_ANTIALIAS,
            mipmaps: false,
            shadows: false,
            shading: Shading::Lambert,
        }
    }
}

impl RenderOptions {
    /// `antialias_samples` that turns anti-aliasing off.
    pub const NO_ANTIALIAS: u32 = 1;
    /// The sample counts accepted for `antialias_samples`.
    pub const ANTIALIAS_SAMPLES: [u32; 2] = [1, 4];
    /// The largest anisotropy asked of the sampler when mipmaps are on.
    pub const MAX_ANISOTROPY: u16 = 16;

    /// Whether the RGB image is multisampled.
    pub fn antialiased(&self) -> bool {
        self.antialias_samples > Self::NO_ANTIALIAS
    }

    /// Checks the sample count.
    pub fn validate(&self) -> Result<(), super::RenderError> {
        if Self::ANTIALIAS_SAMPLES.contains(&self.antialias_samples) {
            Ok(())
        } else {
            Err(super::RenderError::AntialiasSamples {
                samples: self.antialias_samples,
            })
        }
    }
}
