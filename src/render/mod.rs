//! Headless rendering with wgpu: the only module that knows about the GPU.
//!
//! One pass draws every object of a frame into an sRGB colour target and an `Rgba32Uint` target
//! holding the bits of the object-frame XYZ and the instance id; both are read back and handed
//! out as plain buffers ([`RenderedFrame`]). A frame is lit by its [`Lighting`] (ambient and one
//! directional light) or by a [`LightRig`] ([`Renderer::render_lit`]: an environment
//! prefiltered by [`ibl`], up to three directional lights with soft shadows, ambient
//! occlusion). With anti-aliasing on ([`RenderOptions`]) the colour comes from a second,
//! multisampled pass instead, resolved to one colour per pixel; the XYZ + id pass stays
//! single-sample. Split by layer: `context` opens the device, `renderer` owns the pipelines,
//! models and targets, `options` says how the RGB image is rendered, `rays` renders through
//! cameras with lens distortion (per-pixel rays, exact ray casts), `mipmaps` builds texture mip
//! chains, `ibl` prefilters environment maps on the CPU, `rig` holds the light rig and its
//! uniform, `shaders` loads the WGSL, `brdf` is the shader's BRDF on the CPU (the tests'
//! reference).

pub mod brdf;
mod context;
pub mod ibl;
mod mipmaps;
mod options;
mod rays;
mod renderer;
mod rig;
pub mod shaders;

pub use context::{AdapterSummary, BackendChoice};
pub use mipmaps::{srgb_decode_table, srgb_encode};
pub use options::{RenderOptions, Shading};
pub use rays::{
    APPROXIMATE_TOLERANCE_PX, CameraRays, MAX_PINHOLE_SCALE, PixelRays, RAY_GRID_STEP_PX, RayCasts,
};
pub use renderer::{
    CONTEXT_NEAR_M, ContextInstance, FrameSpec, Lighting, ModelHandle, ObjectInstance, PendingCast,
    RenderTimings, RenderedFrame, Renderer, SHADOW_MAP_PX, clip_from_camera, device_bytes,
};
pub use rig::{
    AmbientOcclusion, DEFAULT_SHADOW_FILTER_TEXELS, LightRig, MAX_PUNCTUAL_LIGHTS, PunctualLight,
};

use crate::mesh::MeshError;

/// Why rendering failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    /// No adapter could be opened.
    #[error(
        "no graphics adapter found for backend '{backend}'{}; on Debian/Ubuntu install a CPU \
         Vulkan driver with `apt-get install mesa-vulkan-drivers libvulkan1` (or the Mesa EGL \
         libraries `libegl1 libegl-mesa0 libgl1-mesa-dri` for --backend gl), or a GPU driver",
        detail.as_ref().map(|d| format!(" (last error: {d})")).unwrap_or_default()
    )]
    NoAdapter {
        /// The backend that was asked for.
        backend: String,
        /// The last device error, if an adapter was found but failed to open.
        detail: Option<String>,
    },
    /// The backend does not exist on this operating system.
    #[error(
        "backend '{backend}' is not available on {os} (Metal runs on macOS and iOS, DX12 on \
         Windows); use auto, vulkan or gl"
    )]
    BackendUnavailable {
        /// The backend that was asked for.
        backend: String,
        /// The operating system, as `std::env::consts::OS` names it.
        os: &'static str,
    },
    /// The mesh cannot be rendered.
    #[error("invalid mesh: {0}")]
    Mesh(#[from] MeshError),
    /// The mesh needs a bigger buffer than the device allows.
    #[error("the mesh needs a {bytes}-byte buffer, the device allows {limit}")]
    MeshTooLarge {
        /// Bytes needed.
        bytes: u64,
        /// The device's limit.
        limit: u64,
    },
    /// The image size is not supported by the device.
    #[error("image size {width}x{height} is not supported (each side 1..={max})")]
    ImageTooLarge {
        /// Requested width.
        width: u32,
        /// Requested height.
        height: u32,
        /// The device's largest texture side.
        max: u32,
    },
    /// The anti-aliasing sample count is not one synth renders with.
    #[error("antialias = {samples} is not supported (1 = off, or 4)")]
    AntialiasSamples {
        /// The samples per pixel asked for.
        samples: u32,
    },
    /// A frame refers to a model that was never uploaded.
    #[error("model handle {0} was not uploaded to this renderer")]
    UnknownModel(usize),
    /// Internal: a frame was read before any target existed.
    #[error("no render targets exist yet")]
    NoTargets,
    /// The device failed while rendering or reading back.
    #[error("device error: {0}")]
    Device(String),
}
