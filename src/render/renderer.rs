//! The object pass: pipeline, uploaded models, frame rendering and readback.

use std::num::NonZeroU64;

use bytemuck::{Pod, Zeroable};
use nalgebra::{Matrix4, Vector3};

use super::context::{AdapterSummary, BackendChoice, GpuContext};
use super::ibl::{BRDF_LUT_PX, SPECULAR_LEVELS, SPECULAR_WIDTH_PX};
use super::options::Shading;
use super::rays::{
    CameraRays, CastObject, NearObjects, PixelRays, RayCasts, RaySource, ReadBackIds, cast_rays,
    count_hits,
};
use super::rig::{LightRig, LightShadow, MAX_PUNCTUAL_LIGHTS, RigUniform};
use super::{RenderError, RenderOptions, mipmaps, shaders};
use crate::camera::{CameraModel, CameraParams, Intrinsics, Pose};
use crate::mesh::{Material, MaterialClass, Mesh};

const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const ID_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Uint;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// The camera depth of the ambient-occlusion pre-pass, as bits (float targets are not
/// renderable on GL).
const VIEW_DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
/// The environment's specular chain and the BRDF table.
const ENVIRONMENT_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba16Float;
/// The near plane of the context pass, metres: context closer to the camera is clipped.
pub const CONTEXT_NEAR_M: f64 = 0.01;

/// Side of the shadow map in texels, when shadows are on.
pub const SHADOW_MAP_PX: u32 = 2048;

/// Layers of every shadow array: GL tells a texture array from a plain texture by its layer
/// count, so an array has at least two.
const MIN_SHADOW_LAYERS: u32 = 2;

/// The shadow map's depth range reaches this far before and behind the objects along the light,
/// metres, so that every receiver in the scene is compared.
const SHADOW_DEPTH_MARGIN_M: f64 = 50.0;

/// Depth bias of the shadow comparison, in shadow-map texels (converted to depth units).
const SHADOW_BIAS_TEXELS: f64 = 1.0;

/// The shaded point moves this many shadow-map texels along its normal before the comparison.
const SHADOW_NORMAL_OFFSET_TEXELS: f64 = 1.5;

/// The light's view of a frame, for its shadow map.
struct ShadowView {
    light_clip_from_camera: Matrix4<f64>,
    /// In shadow-map depth units.
    depth_bias: f64,
    normal_offset_m: f64,
}

/// The context pass's near plane never comes closer than this fraction of its far plane.
/// Smaller than the objects' ([`MIN_NEAR_OVER_FAR`]): a street reaches hundreds of metres and
/// the ground under a low camera must not be clipped; the context has no coplanar faces closer
/// than 1 cm, which 32-bit float depth still tells apart at that ratio.
const CONTEXT_MIN_NEAR_OVER_FAR: f64 = 2e-5;

/// Dynamic uniform offsets are kept at 256 bytes, the strictest alignment real GPUs ask for.
const UNIFORM_STRIDE: u64 = 256;
/// Bytes per pixel of the colour target.
const COLOR_BYTES_PER_PIXEL: u32 = 4;
/// Bytes per pixel of the XYZ + id target.
const ID_BYTES_PER_PIXEL: u32 = 16;
/// The near plane never comes closer than this fraction of the far plane, to keep depth precision.
const MIN_NEAR_OVER_FAR: f64 = 1e-3;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct GpuVertex {
    position: [f32; 3],
    normal: [f32; 3],
    uv: [f32; 2],
    /// The corners of the vertex's triangle, for the location field's ray/triangle hit.
    corners: [[f32; 3]; 3],
    /// The triangle's tangent (object frame) and bitangent handedness, for normal maps.
    tangent: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct FrameUniform {
    clip_from_camera: [[f32; 4]; 4],
    light_direction_in_camera: [f32; 4],
    light_radiance: [f32; 4],
    ambient: [f32; 4],
    intrinsics: [f32; 4],
    light_clip_from_camera: [[f32; 4]; 4],
    /// On (1 or 0), depth bias, one texel in UV, normal offset in metres.
    shadow: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ObjectUniform {
    camera_from_object: [[f32; 4]; 4],
    /// mat3x3 columns, each padded to 16 bytes as WGSL lays them out.
    object_from_camera_rotation: [[f32; 4]; 3],
    camera_centre_in_object: [f32; 4],
    albedo_scale: [f32; 4],
    instance_id: u32,
    /// 1: the XYZ + id target holds triangle indices (a visibility buffer), 0: XYZ bits.
    triangle_ids: u32,
    pad: [u32; 2],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct MaterialUniform {
    base_color: [f32; 4],
    /// Metallic, roughness, normal scale, occlusion strength.
    pbr: [f32; 4],
    /// Pattern feature size in metres, pattern strength.
    pattern: [f32; 4],
    /// The pattern's unit direction in object coordinates.
    pattern_axis: [f32; 4],
    /// Unused, maps attached (`MAP_*` bits), class code, pattern seed.
    flags: [u32; 4],
}

/// `MaterialUniform::flags` bits of the attached maps (`shaders/material.wgsl`).
const MAP_METALLIC_ROUGHNESS: u32 = 1;
const MAP_NORMAL: u32 = 2;
const MAP_OCCLUSION: u32 = 4;

/// The shader's code of a material class (`CLASS_*` in `shaders/material.wgsl`); 0 is none.
fn class_code(class: MaterialClass) -> u32 {
    match class {
        MaterialClass::Wood => 1,
        MaterialClass::Fabric => 2,
        MaterialClass::Leather => 3,
        MaterialClass::Metal => 4,
        MaterialClass::Plastic => 5,
    }
}

/// The uniform of `material`. Lambert shading reads only the base colour; whether a pipeline
/// shades by PBR is its constant `pbr_shading` ([`ObjectShaderSwitches`]).
fn material_uniform(material: &Material, textured: bool) -> MaterialUniform {
    let [r, g, b] = material.base_color;
    let mut maps = 0;
    if textured {
        for (map, bit) in [
            (&material.metallic_roughness_texture, MAP_METALLIC_ROUGHNESS),
            (&material.normal_texture, MAP_NORMAL),
            (&material.occlusion_texture, MAP_OCCLUSION),
        ] {
            if map.is_some() {
                maps |= bit;
            }
        }
    }
    let (class, pattern, axis, seed) = match &material.procedural {
        None => (0, [0.0; 4], [0.0, 1.0, 0.0, 0.0], 0),
        Some(p) => (
            class_code(p.class),
            [p.scale_m, p.strength, 0.0, 0.0],
            [p.axis[0], p.axis[1], p.axis[2], 0.0],
            p.seed,
        ),
    };
    MaterialUniform {
        base_color: [r, g, b, 1.0],
        pbr: [
            material.metallic,
            material.roughness,
            material.normal_scale,
            material.occlusion_strength,
        ],
        pattern,
        pattern_axis: axis,
        flags: [0, maps, class, seed],
    }
}

/// The tangent of triangle `(a, b, c)` with texture coordinates `uv` (glTF's: v down): the
/// direction of increasing u, and in w the handedness of the bitangent `cross(n, t) * w`, which
/// points up the texture (decreasing v), as glTF's normal maps expect. A triangle without
/// usable UVs gets any unit tangent perpendicular to its normal.
fn triangle_tangent(p: [[f32; 3]; 3], uv: [[f32; 2]; 3]) -> [f32; 4] {
    let v = |q: [f32; 3]| Vector3::new(f64::from(q[0]), f64::from(q[1]), f64::from(q[2]));
    let (a, b, c) = (v(p[0]), v(p[1]), v(p[2]));
    let (e1, e2) = (b - a, c - a);
    let n = e1.cross(&e2);
    let (du1, dv1) = (
        f64::from(uv[1][0] - uv[0][0]),
        f64::from(uv[1][1] - uv[0][1]),
    );
    let (du2, dv2) = (
        f64::from(uv[2][0] - uv[0][0]),
        f64::from(uv[2][1] - uv[0][1]),
    );
    let det = du1 * dv2 - du2 * dv1;
    let fallback = || {
        let helper = if n.x.abs() > 0.9 * n.norm() {
            Vector3::y()
        } else {
            Vector3::x()
        };
        let t = n
            .cross(&helper)
            .try_normalize(0.0)
            .unwrap_or_else(Vector3::x);
        [t.x as f32, t.y as f32, t.z as f32, 1.0]
    };
    if det.abs() < 1e-20 || !det.is_finite() {
        return fallback();
    }
    let tangent = (e1 * dv2 - e2 * dv1) / det;
    let along_v = (e2 * du1 - e1 * du2) / det;
    let Some(t) = tangent.try_normalize(0.0) else {
        return fallback();
    };
    // The bitangent points up the texture: against increasing v.
    let w = if n.cross(&t).dot(&-along_v) < 0.0 {
        -1.0
    } else {
        1.0
    };
    [t.x as f32, t.y as f32, t.z as f32, w]
}

/// Lighting of a frame, in camera coordinates and linear RGB.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lighting {
    /// Unit vector from the surface towards the light, camera coordinates.
    pub direction_in_camera: [f32; 3],
    /// Light colour times intensity.
    pub radiance: [f32; 3],
    /// Ambient light.
    pub ambient: [f32; 3],
}

/// A handle to a model uploaded with [`Renderer::upload`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ModelHandle(usize);

/// One object to draw: which model, where, its instance id and its colour factor.
#[derive(Clone, Copy, Debug)]
pub struct ObjectInstance {
    /// The uploaded model.
    pub model: ModelHandle,
    /// Object to camera.
    pub camera_from_object: Pose,
    /// 1-based id written into the instance mask.
    pub instance_id: u32,
    /// Per-channel factor on every material colour of this instance, linear RGB
    /// ([`ObjectInstance::UNIT_ALBEDO`] draws the model's own colours).
    pub albedo_scale: [f32; 3],
}

impl ObjectInstance {
    /// The albedo scale that keeps a model's own colours.
    pub const UNIT_ALBEDO: [f32; 3] = [1.0; 3];

    /// An instance drawn in its model's own colours.
    pub fn new(model: ModelHandle, camera_from_object: Pose, instance_id: u32) -> Self {
        Self {
            model,
            camera_from_object,
            instance_id,
            albedo_scale: Self::UNIT_ALBEDO,
        }
    }
}

/// What to render: camera, light and objects.
#[derive(Clone, Debug)]
pub struct FrameSpec<'a> {
    /// The camera.
    pub intrinsics: Intrinsics,
    /// The light.
    pub lighting: Lighting,
    /// The objects, in instance order.
    pub objects: &'a [ObjectInstance],
}

/// Scene context drawn behind the objects into the colour image only: a room, a street.
///
/// It is drawn in a pass of its own, before the objects and with its own depth range, and the
/// objects are drawn over it. That is right when no part of it lies between the camera and an
/// object (the caller's promise: [`crate::scene::Environment`] keeps it so), and it leaves the
/// XYZ + id target, hence the location field, mask and depth, exactly as without it.
#[derive(Clone, Copy, Debug)]
pub struct ContextInstance {
    /// The uploaded context mesh.
    pub model: ModelHandle,
    /// Context to camera.
    pub camera_from_context: Pose,
}

/// A rendered frame read back to the CPU. Pixels are row-major, top row first.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderedFrame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Shaded objects, sRGB8 RGBA; background pixels are transparent black.
    pub color_srgb: Vec<u8>,
    /// Per pixel, the object-frame XYZ (metres) of the surface seen at the pixel centre; zero
    /// where `instance_ids` is 0.
    pub points_in_object: Vec<[f32; 3]>,
    /// Per pixel, the instance id of the visible object, 0 for background.
    pub instance_ids: Vec<u32>,
    /// Per object of the frame spec, the pixels it covers when rendered alone.
    pub px_count_all: Vec<u64>,
    /// Where the time went.
    pub timings: RenderTimings,
}

/// Time spent on a frame, split by stage.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RenderTimings {
    /// Recording, submitting and waiting for the device to finish drawing and copying.
    pub render: std::time::Duration,
    /// Copying the mapped buffers into de-padded CPU images.
    pub readback: std::time::Duration,
}

/// One object of a [`Visibility`]: its triangles and pose, for the ray casts.
struct VisibleObject {
    corners: std::sync::Arc<[[[f32; 3]; 3]]>,
    neighbours: std::sync::Arc<super::rays::TriangleNeighbours>,
    camera_from_object: Pose,
    instance_id: u32,
}

/// The device's part of a frame through per-pixel rays, read back ([`Renderer::visibility`]).
struct Visibility {
    /// The visibility buffer's camera.
    pinhole: Intrinsics,
    /// The visibility buffer: colour, and per pixel the instance id and the triangle index
    /// (the bits of the location field's X channel).
    visible: RenderedFrame,
    objects: Vec<VisibleObject>,
    /// With several objects, each one's own visibility buffer (triangle bits, instance ids).
    alone: Vec<(Vec<[f32; 3]>, Vec<u32>)>,
    timings: RenderTimings,
}

impl Visibility {
    /// The frame seen through `rays`: exact ray casts where `casts` says, the colour
    /// resampled at the rays, the pixel counts.
    fn cast(self, rays: &dyn RaySource, casts: RayCasts) -> RenderedFrame {
        let approximate = rays.approximate();
        let pinhole = self.pinhole;
        let objects: Vec<CastObject<'_>> = self
            .objects
            .iter()
            .map(|o| {
                CastObject::new(
                    &o.corners,
                    &o.neighbours,
                    &o.camera_from_object,
                    o.instance_id,
                )
            })
            .collect();
        let visible_ids = ReadBackIds {
            width: self.visible.width,
            points_in_object: &self.visible.points_in_object,
            instance_ids: &self.visible.instance_ids,
        };
        let near = |ids: &ReadBackIds<'_>| match casts {
            RayCasts::NearObjects => Some(NearObjects::new(ids)),
            RayCasts::Everywhere => None,
        };
        let cast = cast_rays(
            rays,
            &pinhole,
            &visible_ids,
            &self.visible.color_srgb,
            &objects,
            near(&visible_ids).as_ref(),
            objects.len() > 1,
        );
        let px_count_all = if objects.len() == 1 {
            vec![cast.instance_ids.iter().filter(|&&id| id != 0).count() as u64]
        } else {
            self.alone
                .iter()
                .zip(&objects)
                .map(|((points, ids), object)| {
                    let alone = ReadBackIds {
                        width: pinhole.width,
                        points_in_object: points,
                        instance_ids: ids,
                    };
                    count_hits(rays, &cast, &pinhole, &alone, near(&alone).as_ref(), object)
                })
                .collect()
        };
        RenderedFrame {
            width: approximate.width,
            height: approximate.height,
            color_srgb: cast.color_srgb,
            points_in_object: cast.points_in_object,
            instance_ids: cast.instance_ids,
            px_count_all,
            timings: self.timings,
        }
    }
}

/// A frame through a [`CameraModel`] whose device work is done
/// ([`Renderer::render_camera_pending`]): what is left needs no renderer.
pub struct PendingCast {
    camera: CameraModel,
    approximate: std::sync::Arc<PixelRays>,
    visibility: Visibility,
    casts: RayCasts,
}

impl PendingCast {
    /// The exact rays, the ray casts and the colour's resampling (rows in parallel): the
    /// frame [`Renderer::render_camera_lit`] gives. Its timings are those of the device work.
    pub fn finish(self) -> RenderedFrame {
        let rays = CameraRays::with_approximate(&self.camera, &self.approximate);
        self.visibility.cast(&rays, self.casts)
    }

    /// The time the device work took.
    pub fn timings(&self) -> RenderTimings {
        self.visibility.timings
    }
}

struct GpuModel {
    /// Three vertices per triangle, triangles sorted by material.
    vertices: wgpu::Buffer,
    /// `(first vertex, vertex count, material slot)` per material.
    draws: Vec<(u32, u32, u32)>,
    /// One bind group per material slot: uniform, texture, sampler.
    materials: Vec<wgpu::BindGroup>,
    radius_m: f64,
    /// The triangles' corners in vertex-buffer order (object coordinates), for the exact ray
    /// casts of cameras with lens distortion ([`Renderer::render_rays`]); empty for contexts.
    corners: std::sync::Arc<[[[f32; 3]; 3]]>,
    /// Each triangle's neighbours in `corners`, built on the first ray cast.
    neighbours: std::sync::OnceLock<std::sync::Arc<super::rays::TriangleNeighbours>>,
}

struct Targets {
    width: u32,
    height: u32,
    color: wgpu::Texture,
    ids: wgpu::Texture,
    depth: wgpu::Texture,
    color_readback: wgpu::Buffer,
    ids_readback: wgpu::Buffer,
    /// The multisampled colour and depth targets of the anti-aliased colour pass; the colour
    /// resolves into `color`.
    multisampled: Option<(wgpu::Texture, wgpu::Texture)>,
    /// Camera z of the ambient-occlusion pre-pass.
    view_depth: wgpu::TextureView,
}

/// What every rig group binds whatever the frame: the uniform, the environment's tables and
/// the samplers.
struct RigTables {
    layout: wgpu::BindGroupLayout,
    buffer: wgpu::Buffer,
    specular: wgpu::Texture,
    specular_view: wgpu::TextureView,
    sampler: wgpu::Sampler,
    brdf_lut: wgpu::TextureView,
    shadow_sampler: wgpu::Sampler,
}

/// The GPU side of the light rig (group 3 of the object pass).
struct RigResources {
    tables: RigTables,
    /// One layer per punctual light, grown on demand; a 1 x 1 stand-in until a rig casts
    /// shadows.
    shadow_maps: wgpu::Texture,
    /// Layers of `shadow_maps` at [`SHADOW_MAP_PX`]; 0 for the stand-in.
    shadow_layers: u32,
    /// For passes that draw a shadow map or the view depth: 1 x 1 stand-ins for both.
    pass_group: wgpu::BindGroup,
    /// For the colour pass of a rig frame; rebuilt when the targets or shadow maps change.
    frame_group: Option<wgpu::BindGroup>,
    /// The frame uniforms of the shadow passes, one per light (its clip transform in
    /// `light_clip_from_camera`).
    shadow_frames: Vec<(wgpu::Buffer, wgpu::BindGroup)>,
    /// `fs_view_depth`: camera z, single sample.
    view_depth_pipeline: wgpu::RenderPipeline,
}

/// What the current frame draws beyond the plain passes.
#[derive(Clone, Copy, Default)]
struct RigFrame {
    /// Shadow layers to draw (lights casting shadows).
    shadow_layers: u32,
    /// Whether the view depth pre-pass runs (ambient occlusion).
    view_depth: bool,
    /// Whether the colour pass binds the full rig group.
    active: bool,
}

/// Target sets of other sizes a renderer keeps besides the current one.
const SPARE_TARGETS: usize = 2;

/// A headless renderer: one device, one pipeline, the uploaded models and reusable targets.
pub struct Renderer {
    gpu: GpuContext,
    options: RenderOptions,
    /// The colour pipelines without the light rig's code, for frames without a rig.
    colour: ColourPipelines,
    /// The colour pipelines with it, built for the first frame with a rig.
    rig_colour: Option<ColourPipelines>,
    /// XYZ + id alone at one sample, when the colour is anti-aliased.
    antialias_ids: Option<wgpu::RenderPipeline>,
    /// The object module and the layout its pipelines share, for the rig's pipelines.
    object_module: wgpu::ShaderModule,
    object_pipeline_layout: wgpu::PipelineLayout,
    frame_buffer: wgpu::Buffer,
    frame_group: wgpu::BindGroup,
    /// The frame uniform of the context pass (its own depth range).
    context_frame_buffer: wgpu::Buffer,
    context_frame_group: wgpu::BindGroup,
    /// Depth along the light, for shadows.
    shadow_pipeline: wgpu::RenderPipeline,
    /// The frame uniform with a stand-in shadow map, for drawing the shadow map.
    shadow_frame_group: wgpu::BindGroup,
    /// `SHADOW_MAP_PX` square with shadows on, else 1 x 1 and never drawn.
    shadow_map: wgpu::TextureView,
    object_layout: wgpu::BindGroupLayout,
    material_layout: wgpu::BindGroupLayout,
    /// Bound for materials without a linear data map: one white texel.
    white_data_texture: wgpu::TextureView,
    /// Bound for materials without a texture: one white texel.
    white_texture: wgpu::TextureView,
    sampler: wgpu::Sampler,
    /// `sampler` without anisotropic filtering, for context meshes.
    context_sampler: wgpu::Sampler,
    object_buffer: wgpu::Buffer,
    object_group: wgpu::BindGroup,
    object_capacity: u64,
    models: Vec<Option<GpuModel>>,
    targets: Option<Targets>,
    /// Targets of other sizes used lately (most recent last, at most [`SPARE_TARGETS`]):
    /// frames through lenses size their visibility buffer per camera, among a few sizes.
    spare_targets: Vec<Targets>,
    rig: RigResources,
    rig_frame: RigFrame,
    /// The last camera [`Renderer::render_camera_lit`] rendered through and its approximate
    /// rays, reused while the camera repeats.
    last_camera_rays: Option<(CameraParams, std::sync::Arc<PixelRays>)>,
}

fn uniform_layout(
    device: &wgpu::Device,
    label: &str,
    dynamic: bool,
    size: u64,
) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: dynamic,
                min_binding_size: NonZeroU64::new(size),
            },
            count: None,
        }],
    })
}

/// The frame group: the frame uniform, the shadow map and its comparison sampler.
fn frame_layout(device: &wgpu::Device, size: u64) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("frame"),
        entries: &[
            wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: NonZeroU64::new(size),
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 1,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Texture {
                    sample_type: wgpu::TextureSampleType::Depth,
                    view_dimension: wgpu::TextureViewDimension::D2,
                    multisampled: false,
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 2,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Comparison),
                count: None,
            },
        ],
    })
}

/// A frame group over `buffer` with `shadow_map` sampled through `sampler`.
fn frame_group(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    buffer: &wgpu::Buffer,
    shadow_map: &wgpu::TextureView,
    sampler: &wgpu::Sampler,
) -> wgpu::BindGroup {
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("frame"),
        layout,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: buffer.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::TextureView(shadow_map),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: wgpu::BindingResource::Sampler(sampler),
            },
        ],
    })
}

/// Group 3, the light rig: uniform, specular chain, its sampler, BRDF table, shadow layers,
/// their comparison sampler, the view depth.
fn rig_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    let texture = |binding, sample_type, view_dimension| wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Texture {
            sample_type,
            view_dimension,
            multisampled: false,
        },
        count: None,
    };
    let float = wgpu::TextureSampleType::Float { filterable: true };
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("light rig"),
        entries: &[
            wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: NonZeroU64::new(std::mem::size_of::<RigUniform>() as u64),
                },
                count: None,
            },
            texture(1, float, wgpu::TextureViewDimension::D2),
            wgpu::BindGroupLayoutEntry {
                binding: 2,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                count: None,
            },
            texture(3, float, wgpu::TextureViewDimension::D2),
            texture(
                4,
                wgpu::TextureSampleType::Depth,
                wgpu::TextureViewDimension::D2Array,
            ),
            wgpu::BindGroupLayoutEntry {
                binding: 5,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Comparison),
                count: None,
            },
            texture(
                6,
                wgpu::TextureSampleType::Uint,
                wgpu::TextureViewDimension::D2,
            ),
        ],
    })
}

/// A rig group over the rig's uniform and tables with `shadow_maps` and `view_depth`.
fn rig_group(
    device: &wgpu::Device,
    rig: &RigTables,
    shadow_maps: &wgpu::TextureView,
    view_depth: &wgpu::TextureView,
) -> wgpu::BindGroup {
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("light rig"),
        layout: &rig.layout,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: rig.buffer.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::TextureView(&rig.specular_view),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: wgpu::BindingResource::Sampler(&rig.sampler),
            },
            wgpu::BindGroupEntry {
                binding: 3,
                resource: wgpu::BindingResource::TextureView(&rig.brdf_lut),
            },
            wgpu::BindGroupEntry {
                binding: 4,
                resource: wgpu::BindingResource::TextureView(shadow_maps),
            },
            wgpu::BindGroupEntry {
                binding: 5,
                resource: wgpu::BindingResource::Sampler(&rig.shadow_sampler),
            },
            wgpu::BindGroupEntry {
                binding: 6,
                resource: wgpu::BindingResource::TextureView(view_depth),
            },
        ],
    })
}

/// A depth texture of `side` x `side` with `layers` layers.
fn shadow_array(device: &wgpu::Device, side: u32, layers: u32) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some("light shadow maps"),
        size: wgpu::Extent3d {
            width: side,
            height: side,
            depth_or_array_layers: layers,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: DEPTH_FORMAT,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
        view_formats: &[],
    })
}

/// A pass drawing depth alone into `view`, cleared to the far plane first.
fn depth_only_pass<'e>(
    encoder: &'e mut wgpu::CommandEncoder,
    label: &str,
    view: &wgpu::TextureView,
) -> wgpu::RenderPass<'e> {
    encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: &[],
        depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
            view,
            depth_ops: Some(wgpu::Operations {
                load: wgpu::LoadOp::Clear(1.0),
                store: wgpu::StoreOp::Store,
            }),
            stencil_ops: None,
        }),
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    })
}

/// The view of every layer of a shadow array.
fn array_view(texture: &wgpu::Texture) -> wgpu::TextureView {
    texture.create_view(&wgpu::TextureViewDescriptor {
        dimension: Some(wgpu::TextureViewDimension::D2Array),
        ..Default::default()
    })
}

/// Linear RGB texels as half floats, alpha 1.
fn half_texels(texels: impl Iterator<Item = [f32; 3]>) -> Vec<u16> {
    texels
        .flat_map(|[r, g, b]| [r, g, b, 1.0])
        .map(|v| half::f16::from_f32(v).to_bits())
        .collect()
}

/// Writes `data` (half-float RGBA) into mip `level` of `texture`, `width x height`.
fn write_half_level(
    queue: &wgpu::Queue,
    texture: &wgpu::Texture,
    level: u32,
    width: u32,
    height: u32,
    data: &[u16],
) {
    queue.write_texture(
        wgpu::TexelCopyTextureInfo {
            texture,
            mip_level: level,
            origin: wgpu::Origin3d::ZERO,
            aspect: wgpu::TextureAspect::All,
        },
        bytemuck::cast_slice(data),
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(8 * width),
            rows_per_image: Some(height),
        },
        wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
    );
}

fn uniform_group(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    buffer: &wgpu::Buffer,
    size: u64,
) -> wgpu::BindGroup {
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer,
                offset: 0,
                size: NonZeroU64::new(size),
            }),
        }],
    })
}

/// Approximate bytes a mesh occupies on the device once uploaded: three vertices per triangle,
/// the material uniforms and the decoded textures (shared ones counted once).
pub fn device_bytes(mesh: &Mesh) -> u64 {
    let vertices = mesh.triangles.len() * 3 * std::mem::size_of::<GpuVertex>();
    let uniforms = mesh.materials.len().max(1) * UNIFORM_STRIDE as usize;
    let mut seen: Vec<*const image::RgbaImage> = Vec::new();
    let mut texels = 0u64;
    for texture in mesh.materials.iter().flat_map(|m| {
        [
            &m.base_color_texture,
            &m.metallic_roughness_texture,
            &m.normal_texture,
            &m.occlusion_texture,
        ]
        .into_iter()
        .flatten()
    }) {
        let key = std::sync::Arc::as_ptr(&texture.image);
        if !seen.contains(&key) {
            seen.push(key);
            texels += u64::from(texture.image.width()) * u64::from(texture.image.height()) * 4;
        }
    }
    (vertices + uniforms) as u64 + texels
}

/// The material group: the parameters (a uniform or, on lavapipe, a read-only storage
/// buffer: [`shaders::object_module_for`]), colour texture, the sampler, then the
/// metallic-roughness, normal and occlusion textures.
fn material_layout(
    device: &wgpu::Device,
    uniform_size: u64,
    buffer: shaders::MaterialBuffer,
) -> wgpu::BindGroupLayout {
    let texture = |binding| wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable: true },
            view_dimension: wgpu::TextureViewDimension::D2,
            multisampled: false,
        },
        count: None,
    };
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("material"),
        entries: &[
            wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: match buffer {
                        shaders::MaterialBuffer::Uniform => wgpu::BufferBindingType::Uniform,
                        shaders::MaterialBuffer::Storage => {
                            wgpu::BufferBindingType::Storage { read_only: true }
                        }
                    },
                    has_dynamic_offset: false,
                    min_binding_size: NonZeroU64::new(uniform_size),
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 1,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Texture {
                    sample_type: wgpu::TextureSampleType::Float { filterable: true },
                    view_dimension: wgpu::TextureViewDimension::D2,
                    multisampled: false,
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 2,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                count: None,
            },
            texture(3),
            texture(4),
            texture(5),
        ],
    })
}

/// The texture scaled down (keeping its aspect) to fit the device's largest 2D texture.
fn fit_texture(
    image: &image::RgbaImage,
    max_dimension: u32,
) -> std::borrow::Cow<'_, image::RgbaImage> {
    let (w, h) = image.dimensions();
    if w <= max_dimension && h <= max_dimension {
        return std::borrow::Cow::Borrowed(image);
    }
    let scale = f64::from(max_dimension) / f64::from(w.max(h));
    let fit = |x: u32| ((f64::from(x) * scale).floor() as u32).clamp(1, max_dimension);
    std::borrow::Cow::Owned(image::imageops::resize(
        image,
        fit(w),
        fit(h),
        image::imageops::FilterType::Triangle,
    ))
}

/// Uploads an 8-bit RGBA image as a sampled texture, with its full mip chain if `mipmaps`:
/// colour (`srgb`, decoded to linear by sampling and filtered in linear light) or linear data
/// (normal, metallic-roughness and occlusion maps, filtered as stored).
fn upload_texture(
    gpu: &GpuContext,
    image: &image::RgbaImage,
    label: &str,
    mipmaps: bool,
    srgb: bool,
) -> wgpu::TextureView {
    let size = wgpu::Extent3d {
        width: image.width(),
        height: image.height(),
        depth_or_array_layers: 1,
    };
    let levels = if mipmaps {
        mipmaps::level_count(image.width(), image.height())
    } else {
        1
    };
    let texture = gpu.device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size,
        mip_level_count: levels,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: if srgb {
            wgpu::TextureFormat::Rgba8UnormSrgb
        } else {
            wgpu::TextureFormat::Rgba8Unorm
        },
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    let write = |level: u32, image: &image::RgbaImage| {
        gpu.queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: level,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            image.as_raw(),
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(4 * image.width()),
                rows_per_image: Some(image.height()),
            },
            wgpu::Extent3d {
                width: image.width(),
                height: image.height(),
                depth_or_array_layers: 1,
            },
        );
    };
    write(0, image);
    if mipmaps {
        let chain = if srgb {
            mipmaps::chain(image)
        } else {
            mipmaps::chain_linear(image)
        };
        for (level, smaller) in (1..).zip(chain) {
            write(level, &smaller);
        }
    }
    texture.create_view(&Default::default())
}

fn padded_row_bytes(width: u32, bytes_per_pixel: u32) -> u32 {
    (width * bytes_per_pixel).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
        * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
}

/// The clip-from-camera matrix for OpenCV camera axes: pixel centres of the render target land
/// exactly where [`Intrinsics::project`] puts them, with depth in [0, 1] between the planes.
pub fn clip_from_camera(intrinsics: &Intrinsics, near_m: f64, far_m: f64) -> Matrix4<f64> {
    let w = f64::from(intrinsics.width);
    let h = f64::from(intrinsics.height);
    let f = intrinsics.f_px;
    let depth_scale = far_m / (far_m - near_m);
    Matrix4::new(
        2.0 * f / w,
        0.0,
        2.0 * intrinsics.cx / w - 1.0,
        0.0, //
        0.0,
        -2.0 * f / h,
        1.0 - 2.0 * intrinsics.cy / h,
        0.0, //
        0.0,
        0.0,
        depth_scale,
        -depth_scale * near_m, //
        0.0,
        0.0,
        1.0,
        0.0,
    )
}

fn to_columns(m: &Matrix4<f64>) -> [[f32; 4]; 4] {
    std::array::from_fn(|c| std::array::from_fn(|r| m[(r, c)] as f32))
}

fn pose_matrix(pose: &Pose) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(pose.rotation.matrix());
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&pose.translation);
    m
}

/// The frame uniform of `spec` with depth range `near..far` and `shadow` (the light's view and
/// the shadow parameters; off when `None`).
fn frame_uniform(
    spec: &FrameSpec<'_>,
    near: f64,
    far: f64,
    shadow: Option<&ShadowView>,
) -> FrameUniform {
    let l = &spec.lighting;
    FrameUniform {
        light_clip_from_camera: shadow
            .map_or([[0.0; 4]; 4], |s| to_columns(&s.light_clip_from_camera)),
        shadow: shadow.map_or([0.0; 4], |s| {
            [
                1.0,
                s.depth_bias as f32,
                (1.0 / f64::from(SHADOW_MAP_PX)) as f32,
                s.normal_offset_m as f32,
            ]
        }),
        clip_from_camera: to_columns(&clip_from_camera(&spec.intrinsics, near, far)),
        light_direction_in_camera: [
            l.direction_in_camera[0],
            l.direction_in_camera[1],
            l.direction_in_camera[2],
            0.0,
        ],
        light_radiance: [l.radiance[0], l.radiance[1], l.radiance[2], 0.0],
        ambient: [l.ambient[0], l.ambient[1], l.ambient[2], 0.0],
        intrinsics: [
            spec.intrinsics.f_px as f32,
            spec.intrinsics.cx as f32,
            spec.intrinsics.cy as f32,
            0.0,
        ],
    }
}

/// The object uniform of one instance.
fn object_uniform(
    pose: &Pose,
    albedo_scale: [f32; 3],
    instance_id: u32,
    triangle_ids: bool,
) -> ObjectUniform {
    let object_from_camera = pose.rotation.inverse();
    let centre = -(object_from_camera * pose.translation);
    let m = object_from_camera.matrix();
    ObjectUniform {
        camera_from_object: to_columns(&pose_matrix(pose)),
        object_from_camera_rotation: std::array::from_fn(|c| {
            [m[(0, c)] as f32, m[(1, c)] as f32, m[(2, c)] as f32, 0.0]
        }),
        camera_centre_in_object: [centre.x as f32, centre.y as f32, centre.z as f32, 0.0],
        albedo_scale: [albedo_scale[0], albedo_scale[1], albedo_scale[2], 0.0],
        instance_id,
        triangle_ids: u32::from(triangle_ids),
        pad: [0; 2],
    }
}

/// The values of the object pass's pipeline-overridable constants, which leave code out of a
/// pipeline instead of branching on a uniform: a software rasteriser (llvmpipe, lavapipe) runs
/// both sides of a branch on a uniform with the lanes masked, so every fragment would pay for
/// the code a frame does not use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct ObjectShaderSwitches {
    /// object.wgsl's `rig_lighting`: the light rig's environment, lights and occlusion.
    rig_lighting: bool,
    /// material.wgsl's `pbr_shading`: metallic-roughness shading instead of Lambert's.
    pbr_shading: bool,
    /// object.wgsl's `shadows`: the directional light's shadow-map lookups.
    shadows: bool,
}

impl ObjectShaderSwitches {
    /// The switches of a pipeline that shades as `options` say, with the light rig or without.
    fn new(options: RenderOptions, rig_lighting: bool) -> Self {
        Self {
            rig_lighting,
            pbr_shading: options.shading == Shading::Pbr,
            shadows: options.shadows,
        }
    }

    /// The constants as wgpu takes them (a bool is 0 or 1).
    fn constants(self) -> [(&'static str, f64); 3] {
        let value = |on: bool| f64::from(u8::from(on));
        [
            ("rig_lighting", value(self.rig_lighting)),
            ("pbr_shading", value(self.pbr_shading)),
            ("shadows", value(self.shadows)),
        ]
    }
}

/// The object pipeline with fragment entry point `entry`, writing `formats` (one per colour
/// attachment) at `samples` samples per pixel, its fragment stage built with `switches`.
fn object_pipeline(
    device: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    module: &wgpu::ShaderModule,
    entry: &str,
    formats: &[Option<wgpu::TextureFormat>],
    samples: u32,
    switches: ObjectShaderSwitches,
) -> wgpu::RenderPipeline {
    let constants = switches.constants();
    let attributes = wgpu::vertex_attr_array![
        0 => Float32x3, 1 => Float32x3, 2 => Float32x2,
        3 => Float32x3, 4 => Float32x3, 5 => Float32x3, 6 => Float32x4
    ];
    let targets: Vec<Option<wgpu::ColorTargetState>> = formats
        .iter()
        .map(|format| {
            format.map(|format| wgpu::ColorTargetState {
                format,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })
        })
        .collect();
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(entry),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module,
            entry_point: Some("vs_main"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<GpuVertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &attributes,
            })],
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            front_face: wgpu::FrontFace::Ccw,
            // Culling is off: imported CAD meshes mix windings, and the depth test alone
            // decides what is visible.
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: Some(depth_test()),
        multisample: wgpu::MultisampleState {
            count: samples,
            ..Default::default()
        },
        fragment: Some(wgpu::FragmentState {
            module,
            entry_point: Some(entry),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &constants,
                ..Default::default()
            },
            targets: &targets,
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// The sampler of base-colour textures: repeating, bilinear, trilinear across mip levels with
/// mipmaps on, and anisotropic where `anisotropic` (mipmaps on and the adapter has it).
fn base_colour_sampler(
    device: &wgpu::Device,
    options: RenderOptions,
    anisotropic: bool,
) -> wgpu::Sampler {
    device.create_sampler(&wgpu::SamplerDescriptor {
        label: Some("base colour"),
        address_mode_u: wgpu::AddressMode::Repeat,
        address_mode_v: wgpu::AddressMode::Repeat,
        address_mode_w: wgpu::AddressMode::Repeat,
        mag_filter: wgpu::FilterMode::Linear,
        min_filter: wgpu::FilterMode::Linear,
        mipmap_filter: if options.mipmaps {
            wgpu::MipmapFilterMode::Linear
        } else {
            wgpu::MipmapFilterMode::Nearest
        },
        anisotropy_clamp: if options.mipmaps && anisotropic {
            RenderOptions::MAX_ANISOTROPY
        } else {
            1
        },
        ..Default::default()
    })
}

/// The depth test of every pass: nearer fragments win and write their depth.
fn depth_test() -> wgpu::DepthStencilState {
    wgpu::DepthStencilState {
        format: DEPTH_FORMAT,
        depth_write_enabled: Some(true),
        depth_compare: Some(wgpu::CompareFunction::Less),
        stencil: Default::default(),
        bias: Default::default(),
    }
}

/// The shadow pass: `vs_shadow` writes the objects' depth along the light, no colour.
fn shadow_pipeline(
    device: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    module: &wgpu::ShaderModule,
) -> wgpu::RenderPipeline {
    let attributes = wgpu::vertex_attr_array![0 => Float32x3];
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("shadow"),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module,
            entry_point: Some("vs_shadow"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<GpuVertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &attributes,
            })],
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: Some(depth_test()),
        multisample: Default::default(),
        fragment: None,
        multiview_mask: None,
        cache: None,
    })
}

/// The pipelines that shade colour, all built with or all without the light rig's code.
struct ColourPipelines {
    /// Colour and XYZ + id in one single-sample pass (`fs_main`).
    main: wgpu::RenderPipeline,
    /// Colour alone, multisampled (`fs_color`), when the colour is anti-aliased.
    antialiased: Option<wgpu::RenderPipeline>,
    /// Colour alone at the colour pass's sample count (`fs_color`), for [`ContextInstance`]s.
    context: wgpu::RenderPipeline,
}

impl ColourPipelines {
    fn new(
        device: &wgpu::Device,
        layout: &wgpu::PipelineLayout,
        module: &wgpu::ShaderModule,
        options: RenderOptions,
        rig_lighting: bool,
    ) -> Self {
        let switches = ObjectShaderSwitches::new(options, rig_lighting);
        let main = object_pipeline(
            device,
            layout,
            module,
            "fs_main",
            &[Some(COLOR_FORMAT), Some(ID_FORMAT)],
            1,
            switches,
        );
        let color_only = || {
            object_pipeline(
                device,
                layout,
                module,
                "fs_color",
                &[Some(COLOR_FORMAT)],
                options.antialias_samples,
                switches,
            )
        };
        Self {
            main,
            antialiased: options.antialiased().then(color_only),
            context: color_only(),
        }
    }
}

impl Renderer {
    /// Opens a device on the chosen backend and builds the pipeline, with the default
    /// [`RenderOptions`] (no anti-aliasing, no mipmaps).
    pub fn new(backend: BackendChoice) -> Result<Self, RenderError> {
        Self::with_options(backend, RenderOptions::default())
    }

    /// Opens a device on the chosen backend and builds the pipelines for `options`.
    pub fn with_options(
        backend: BackendChoice,
        options: RenderOptions,
    ) -> Result<Self, RenderError> {
        options.validate()?;
        let gpu = GpuContext::open(backend)?;
        let device = &gpu.device;
        let frame_size = std::mem::size_of::<FrameUniform>() as u64;
        let object_size = std::mem::size_of::<ObjectUniform>() as u64;
        let material_size = std::mem::size_of::<MaterialUniform>() as u64;
        let frame_layout = frame_layout(device, frame_size);
        let object_layout = uniform_layout(device, "object", true, object_size);
        let material_layout = material_layout(device, material_size, gpu.material_buffer);
        let rig_layout = rig_layout(device);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("object.wgsl"),
            source: wgpu::ShaderSource::Wgsl(
                shaders::object_module_for(gpu.material_buffer).into(),
            ),
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("object"),
            bind_group_layouts: &[
                Some(&frame_layout),
                Some(&object_layout),
                Some(&material_layout),
                Some(&rig_layout),
            ],
            immediate_size: 0,
        });
        // The rig's colour pipelines wait for the first frame with a rig; the passes that
        // shade no colour never take its code.
        let colour = ColourPipelines::new(device, &layout, &module, options, false);
        let without_rig = ObjectShaderSwitches::new(options, false);
        // With anti-aliasing: XYZ + id alone at one sample, colour alone multisampled.
        let antialias_ids = options.antialiased().then(|| {
            object_pipeline(
                device,
                &layout,
                &module,
                "fs_ids",
                &[Some(ID_FORMAT)],
                1,
                without_rig,
            )
        });
        let shadow_side = if options.shadows { SHADOW_MAP_PX } else { 1 };
        let depth_texture = |label, side, usage| {
            device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d {
                        width: side,
                        height: side,
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format: DEPTH_FORMAT,
                    usage,
                    view_formats: &[],
                })
                .create_view(&Default::default())
        };
        let shadow_map = depth_texture(
            "shadow map",
            shadow_side,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
        );
        // Bound while the shadow map itself is being drawn.
        let no_shadow_map = depth_texture("no shadow map", 1, wgpu::TextureUsages::TEXTURE_BINDING);
        let shadow_sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("shadow map"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            compare: Some(wgpu::CompareFunction::LessEqual),
            ..Default::default()
        });
        let frame_uniform = |label, shadow_map: &wgpu::TextureView| {
            let buffer = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: frame_size,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let group = frame_group(device, &frame_layout, &buffer, shadow_map, &shadow_sampler);
            (buffer, group)
        };
        let shadow_frame_group = |buffer: &wgpu::Buffer| {
            frame_group(
                device,
                &frame_layout,
                buffer,
                &no_shadow_map,
                &shadow_sampler,
            )
        };
        let shadow_frames = (0..MAX_PUNCTUAL_LIGHTS)
            .map(|_| {
                let buffer = device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("light shadow frame"),
                    size: frame_size,
                    usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                let group = shadow_frame_group(&buffer);
                (buffer, group)
            })
            .collect();
        let (frame_buffer, frame_bind_group) = frame_uniform("frame", &shadow_map);
        let shadow_frame_group = shadow_frame_group(&frame_buffer);
        let (context_frame_buffer, context_frame_group) =
            frame_uniform("context frame", &shadow_map);
        let shadow_pipeline = shadow_pipeline(device, &layout, &module);
        let rig = Self::rig_resources(
            &gpu,
            rig_layout,
            shadow_frames,
            object_pipeline(
                device,
                &layout,
                &module,
                "fs_view_depth",
                &[Some(VIEW_DEPTH_FORMAT)],
                1,
                without_rig,
            ),
        );
        let (object_buffer, object_group) = Self::object_uniforms(device, &object_layout, 1);
        let white = image::RgbaImage::from_pixel(1, 1, image::Rgba([255; 4]));
        let white_texture = upload_texture(&gpu, &white, "white", false, true);
        let white_data_texture = upload_texture(&gpu, &white, "white data", false, false);
        let sampler = base_colour_sampler(device, options, gpu.anisotropic_filtering);
        let context_sampler = base_colour_sampler(device, options, false);
        Ok(Self {
            options,
            colour,
            rig_colour: None,
            antialias_ids,
            object_module: module,
            object_pipeline_layout: layout,
            frame_buffer,
            frame_group: frame_bind_group,
            context_frame_buffer,
            context_frame_group,
            shadow_pipeline,
            shadow_frame_group,
            shadow_map,
            object_layout,
            material_layout,
            white_texture,
            white_data_texture,
            sampler,
            context_sampler,
            object_buffer,
            object_group,
            object_capacity: 1,
            models: Vec::new(),
            targets: None,
            spare_targets: Vec::new(),
            rig,
            rig_frame: RigFrame::default(),
            last_camera_rays: None,
            gpu,
        })
    }

    /// The rig's buffer, tables and stand-ins; its uniform starts all zero (the frame's own
    /// light shades).
    fn rig_resources(
        gpu: &GpuContext,
        layout: wgpu::BindGroupLayout,
        shadow_frames: Vec<(wgpu::Buffer, wgpu::BindGroup)>,
        view_depth_pipeline: wgpu::RenderPipeline,
    ) -> RigResources {
        let device = &gpu.device;
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("light rig"),
            size: std::mem::size_of::<RigUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let texture_2d = |label, width, height, levels, format| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d {
                    width,
                    height,
                    depth_or_array_layers: 1,
                },
                mip_level_count: levels,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                view_formats: &[],
            })
        };
        let specular = texture_2d(
            "environment specular",
            SPECULAR_WIDTH_PX,
            SPECULAR_WIDTH_PX / 2,
            SPECULAR_LEVELS,
            ENVIRONMENT_FORMAT,
        );
        let specular_view = specular.create_view(&Default::default());
        let lut = texture_2d(
            "brdf table",
            BRDF_LUT_PX,
            BRDF_LUT_PX,
            1,
            ENVIRONMENT_FORMAT,
        );
        let table = half_texels(super::ibl::brdf_lut().into_iter().map(|[a, b]| [a, b, 0.0]));
        write_half_level(&gpu.queue, &lut, 0, BRDF_LUT_PX, BRDF_LUT_PX, &table);
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("environment"),
            address_mode_u: wgpu::AddressMode::Repeat,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            mipmap_filter: wgpu::MipmapFilterMode::Linear,
            ..Default::default()
        });
        let shadow_sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("light shadow maps"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            compare: Some(wgpu::CompareFunction::LessEqual),
            ..Default::default()
        });
        let shadow_maps = shadow_array(device, 1, MIN_SHADOW_LAYERS);
        let stand_in_shadows = shadow_array(device, 1, MIN_SHADOW_LAYERS);
        let stand_in_depth = device
            .create_texture(&wgpu::TextureDescriptor {
                label: Some("no view depth"),
                size: wgpu::Extent3d {
                    width: 1,
                    height: 1,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: VIEW_DEPTH_FORMAT,
                usage: wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            })
            .create_view(&Default::default());
        let tables = RigTables {
            layout,
            buffer,
            specular,
            specular_view,
            sampler,
            brdf_lut: lut.create_view(&Default::default()),
            shadow_sampler,
        };
        let pass_group = rig_group(
            device,
            &tables,
            &array_view(&stand_in_shadows),
            &stand_in_depth,
        );
        RigResources {
            tables,
            shadow_maps,
            shadow_layers: 0,
            pass_group,
            frame_group: None,
            shadow_frames,
            view_depth_pipeline,
        }
    }

    fn object_uniforms(
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
        capacity: u64,
    ) -> (wgpu::Buffer, wgpu::BindGroup) {
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("objects"),
            size: capacity * UNIFORM_STRIDE,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let group = uniform_group(
            device,
            layout,
            &buffer,
            std::mem::size_of::<ObjectUniform>() as u64,
        );
        (buffer, group)
    }

    /// The adapter in use.
    pub fn adapter(&self) -> &AdapterSummary {
        &self.gpu.summary
    }

    /// The options the renderer was built with.
    pub fn options(&self) -> RenderOptions {
        self.options
    }

    /// Whether textures are filtered anisotropically (mipmaps on and the adapter supports it).
    pub fn anisotropic_filtering(&self) -> bool {
        self.options.mipmaps && self.gpu.anisotropic_filtering
    }

    /// Uploads a mesh (validated first) and returns its handle.
    ///
    /// Vertices are not shared on the device: each triangle gets its own three, which carry its
    /// corners for the location field. Textures shared by several materials are uploaded once.
    pub fn upload(&mut self, mesh: &Mesh) -> Result<ModelHandle, RenderError> {
        mesh.validate()?;
        self.upload_valid(mesh, false)
    }

    /// Uploads the mesh of a [`ContextInstance`]: like [`Renderer::upload`], but the mesh may
    /// be flat ([`Mesh::validate_surface`]).
    pub fn upload_context(&mut self, mesh: &Mesh) -> Result<ModelHandle, RenderError> {
        mesh.validate_surface()?;
        self.upload_valid(mesh, true)
    }

    /// A context's textures are sampled without anisotropic filtering: the ground of a street
    /// reaches the horizon at grazing angles everywhere, where a software rasteriser's
    /// anisotropic filtering costs seconds per frame (trilinear filtering keeps it free of
    /// moire, slightly blurred towards the horizon).
    fn upload_valid(&mut self, mesh: &Mesh, context: bool) -> Result<ModelHandle, RenderError> {
        let sampler = if context {
            &self.context_sampler
        } else {
            &self.sampler
        };
        let limits = self.gpu.device.limits();
        let mut order: Vec<usize> = (0..mesh.triangles.len()).collect();
        order.sort_by_key(|&t| mesh.triangle_materials[t]);
        let vertex_bytes = (order.len() * 3 * std::mem::size_of::<GpuVertex>()) as u64;
        if vertex_bytes > limits.max_buffer_size {
            return Err(RenderError::MeshTooLarge {
                bytes: vertex_bytes,
                limit: limits.max_buffer_size,
            });
        }
        let mut vertices = Vec::with_capacity(order.len() * 3);
        let mut triangle_corners = Vec::with_capacity(if context { 0 } else { order.len() });
        let mut draws: Vec<(u32, u32, u32)> = Vec::new();
        for &t in &order {
            let material = mesh.triangle_materials[t];
            let first = vertices.len() as u32;
            match draws.last_mut() {
                Some((_, count, m)) if *m == material => *count += 3,
                _ => draws.push((first, 3, material)),
            }
            let triangle = mesh.triangles[t];
            let corners = triangle.map(|v| mesh.positions[v as usize]);
            if !context {
                triangle_corners.push(corners);
            }
            let uvs = triangle.map(|v| mesh.uvs.get(v as usize).copied().unwrap_or_default());
            let tangent = triangle_tangent(corners, uvs);
            vertices.extend(triangle.map(|v| {
                let v = v as usize;
                GpuVertex {
                    position: mesh.positions[v],
                    normal: mesh.normals[v],
                    uv: mesh.uvs.get(v).copied().unwrap_or_default(),
                    corners,
                    tangent,
                }
            }));
        }
        let device = &self.gpu.device;
        let create = |label: &str, contents: &[u8], usage: wgpu::BufferUsages| {
            let buffer = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: contents.len() as u64,
                usage: usage | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            self.gpu.queue.write_buffer(&buffer, 0, contents);
            buffer
        };
        let vertex_buffer = create(
            "vertices",
            bytemuck::cast_slice(&vertices),
            wgpu::BufferUsages::VERTEX,
        );
        drop(vertices);
        let slots = mesh.materials.len().max(1);
        // Without UVs every texel lookup would read one corner: such a mesh keeps its colours.
        let textured = !mesh.uvs.is_empty();
        let mut material_bytes = vec![0u8; slots * UNIFORM_STRIDE as usize];
        for (slot, material) in mesh.materials.iter().enumerate() {
            let uniform = material_uniform(material, textured);
            let start = slot * UNIFORM_STRIDE as usize;
            material_bytes[start..start + std::mem::size_of::<MaterialUniform>()]
                .copy_from_slice(bytemuck::bytes_of(&uniform));
        }
        let material_usage = match self.gpu.material_buffer {
            shaders::MaterialBuffer::Uniform => wgpu::BufferUsages::UNIFORM,
            shaders::MaterialBuffer::Storage => wgpu::BufferUsages::STORAGE,
        };
        let material_buffer = create("materials", &material_bytes, material_usage);
        // Each image is uploaded once per encoding (colour or data), however many maps share it.
        let mut views: Vec<((*const image::RgbaImage, bool), wgpu::TextureView)> = Vec::new();
        let mut view_index = |texture: Option<&crate::mesh::Texture>, srgb: bool| {
            let texture = texture.filter(|_| textured)?;
            let key = (std::sync::Arc::as_ptr(&texture.image), srgb);
            Some(match views.iter().position(|(k, _)| *k == key) {
                Some(k) => k,
                None => {
                    let fitted = fit_texture(&texture.image, limits.max_texture_dimension_2d);
                    let view = upload_texture(
                        &self.gpu,
                        &fitted,
                        &texture.name,
                        self.options.mipmaps,
                        srgb,
                    );
                    views.push((key, view));
                    views.len() - 1
                }
            })
        };
        // Under Lambert shading only the colour texture is read: the data maps stay off the
        // device.
        let pbr = self.options.shading == Shading::Pbr;
        let slot_views: Vec<[Option<usize>; 4]> = (0..slots)
            .map(|slot| {
                let m = mesh.materials.get(slot);
                let data = |f: fn(&Material) -> Option<&crate::mesh::Texture>| {
                    m.filter(|_| pbr).and_then(f)
                };
                [
                    view_index(m.and_then(|m| m.base_color_texture.as_ref()), true),
                    view_index(data(|m| m.metallic_roughness_texture.as_ref()), false),
                    view_index(data(|m| m.normal_texture.as_ref()), false),
                    view_index(data(|m| m.occlusion_texture.as_ref()), false),
                ]
            })
            .collect();
        let mut materials = Vec::with_capacity(slots);
        for indices in &slot_views {
            let view = indices[0].map_or(&self.white_texture, |k| &views[k].1);
            let data_view = |i: usize| indices[i].map_or(&self.white_data_texture, |k| &views[k].1);
            let slot = materials.len();
            materials.push(device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("material"),
                layout: &self.material_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                            buffer: &material_buffer,
                            offset: slot as u64 * UNIFORM_STRIDE,
                            size: NonZeroU64::new(std::mem::size_of::<MaterialUniform>() as u64),
                        }),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: wgpu::BindingResource::TextureView(view),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: wgpu::BindingResource::Sampler(sampler),
                    },
                    wgpu::BindGroupEntry {
                        binding: 3,
                        resource: wgpu::BindingResource::TextureView(data_view(1)),
                    },
                    wgpu::BindGroupEntry {
                        binding: 4,
                        resource: wgpu::BindingResource::TextureView(data_view(2)),
                    },
                    wgpu::BindGroupEntry {
                        binding: 5,
                        resource: wgpu::BindingResource::TextureView(data_view(3)),
                    },
                ],
            }));
        }
        let (min, max) = mesh.aabb();
        let radius_m = min.abs().sup(&max.abs()).norm();
        self.models.push(Some(GpuModel {
            vertices: vertex_buffer,
            draws,
            materials,
            radius_m,
            corners: triangle_corners.into(),
            neighbours: std::sync::OnceLock::new(),
        }));
        Ok(ModelHandle(self.models.len() - 1))
    }

    /// Frees an uploaded model's buffers; its handle becomes invalid.
    pub fn remove(&mut self, model: ModelHandle) {
        if let Some(slot) = self.models.get_mut(model.0) {
            *slot = None;
        }
    }

    fn ensure_targets(&mut self, width: u32, height: u32) -> Result<(), RenderError> {
        if self
            .targets
            .as_ref()
            .is_some_and(|t| t.width == width && t.height == height)
        {
            return Ok(());
        }
        if let Some(k) = self
            .spare_targets
            .iter()
            .position(|t| t.width == width && t.height == height)
        {
            let spare = self.spare_targets.remove(k);
            if let Some(current) = self.targets.replace(spare) {
                self.spare_targets.push(current);
            }
            self.rig.frame_group = None;
            return Ok(());
        }
        let max = self.gpu.device.limits().max_texture_dimension_2d;
        if width == 0 || height == 0 || width > max || height > max {
            return Err(RenderError::ImageTooLarge { width, height, max });
        }
        let device = &self.gpu.device;
        let samples_texture =
            |label: &str, format: wgpu::TextureFormat, usage: wgpu::TextureUsages, samples: u32| {
                device.create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d {
                        width,
                        height,
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: samples,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage,
                    view_formats: &[],
                })
            };
        let texture = |label: &str, format: wgpu::TextureFormat, usage: wgpu::TextureUsages| {
            samples_texture(label, format, usage, 1)
        };
        let samples = self.options.antialias_samples;
        let multisampled = self.options.antialiased().then(|| {
            (
                samples_texture(
                    "color multisampled",
                    COLOR_FORMAT,
                    wgpu::TextureUsages::RENDER_ATTACHMENT,
                    samples,
                ),
                samples_texture(
                    "depth multisampled",
                    DEPTH_FORMAT,
                    wgpu::TextureUsages::RENDER_ATTACHMENT,
                    samples,
                ),
            )
        });
        let attachment = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let readback = |label: &str, bytes_per_pixel: u32| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: u64::from(padded_row_bytes(width, bytes_per_pixel)) * u64::from(height),
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            })
        };
        let made = Targets {
            width,
            height,
            color: texture("color", COLOR_FORMAT, attachment),
            ids: texture("ids", ID_FORMAT, attachment),
            depth: texture(
                "depth",
                DEPTH_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            ),
            color_readback: readback("color readback", COLOR_BYTES_PER_PIXEL),
            ids_readback: readback("ids readback", ID_BYTES_PER_PIXEL),
            multisampled,
            view_depth: texture(
                "view depth",
                VIEW_DEPTH_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
            )
            .create_view(&Default::default()),
        };
        if let Some(current) = self.targets.replace(made) {
            self.spare_targets.push(current);
            if self.spare_targets.len() > SPARE_TARGETS {
                self.spare_targets.remove(0);
            }
        }
        self.rig.frame_group = None;
        Ok(())
    }

    fn depth_range(&self, spec: &FrameSpec<'_>) -> (f64, f64) {
        let mut nearest = f64::INFINITY;
        let mut farthest: f64 = 0.0;
        for object in spec.objects {
            let radius = self
                .models
                .get(object.model.0)
                .and_then(Option::as_ref)
                .map_or(0.0, |m| m.radius_m);
            let z = object.camera_from_object.translation.z;
            nearest = nearest.min(z - radius);
            farthest = farthest.max(z + radius);
        }
        let far = (farthest * 1.01).max(1e-3);
        let near = nearest.max(far * MIN_NEAR_OVER_FAR) * 0.99;
        (near, far)
    }

    /// Near and far planes that hold every vertex of the context: its bounding sphere's far
    /// side, and a near plane of [`CONTEXT_NEAR_M`] or the far plane's
    /// [`CONTEXT_MIN_NEAR_OVER_FAR`], whichever is farther.
    fn context_depth_range(&self, context: &ContextInstance) -> (f64, f64) {
        let radius = self
            .models
            .get(context.model.0)
            .and_then(Option::as_ref)
            .map_or(0.0, |m| m.radius_m);
        let far = ((context.camera_from_context.translation.norm() + radius) * 1.01).max(1e-3);
        (CONTEXT_NEAR_M.max(far * CONTEXT_MIN_NEAR_OVER_FAR), far)
    }

    /// The orthographic view along the light `towards_light` (camera coordinates, from the
    /// surface to the light) of the objects' bounding spheres, square, reaching
    /// [`SHADOW_DEPTH_MARGIN_M`] before and behind them along the light.
    fn shadow_view(&self, spec: &FrameSpec<'_>, towards_light: Vector3<f64>) -> ShadowView {
        let forward = -towards_light.normalize();
        let helper = if forward.y.abs() < 0.9 {
            Vector3::y()
        } else {
            Vector3::x()
        };
        let right = helper.cross(&forward).normalize();
        let up = forward.cross(&right);
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for object in spec.objects {
            let radius = self
                .models
                .get(object.model.0)
                .and_then(Option::as_ref)
                .map_or(0.0, |m| m.radius_m);
            let c = object.camera_from_object.translation;
            let in_light = Vector3::new(c.dot(&right), c.dot(&up), c.dot(&forward));
            lo = lo.inf(&(in_light - Vector3::repeat(radius)));
            hi = hi.sup(&(in_light + Vector3::repeat(radius)));
        }
        let centre = (lo + hi) / 2.0;
        let side = (hi.x - lo.x).max(hi.y - lo.y).max(1e-3);
        let (z0, z1) = (lo.z - SHADOW_DEPTH_MARGIN_M, hi.z + SHADOW_DEPTH_MARGIN_M);
        // Rows: NDC x and y in [-1, 1] over the square, z in [0, 1] over [z0, z1].
        let sx = 2.0 / side;
        let sz = 1.0 / (z1 - z0);
        let light_clip_from_camera = Matrix4::new(
            sx * right.x,
            sx * right.y,
            sx * right.z,
            -sx * centre.x,
            sx * up.x,
            sx * up.y,
            sx * up.z,
            -sx * centre.y,
            sz * forward.x,
            sz * forward.y,
            sz * forward.z,
            -sz * z0,
            0.0,
            0.0,
            0.0,
            1.0,
        );
        let texel_m = side / f64::from(SHADOW_MAP_PX);
        ShadowView {
            light_clip_from_camera,
            depth_bias: SHADOW_BIAS_TEXELS * texel_m * sz,
            normal_offset_m: SHADOW_NORMAL_OFFSET_TEXELS * texel_m,
        }
    }

    /// Writes the rig's uniform and environment for this frame (zeros without a rig, so that
    /// the frame's own light shades) and the shadow frames of its lights; grows the shadow
    /// layers and rebuilds the rig group when needed.
    fn prepare_rig(
        &mut self,
        spec: &FrameSpec<'_>,
        rig: Option<&LightRig<'_>>,
        near: f64,
        far: f64,
    ) -> Result<(), RenderError> {
        let Some(rig) = rig else {
            if self.rig_frame.active {
                self.gpu.queue.write_buffer(
                    &self.rig.tables.buffer,
                    0,
                    bytemuck::bytes_of(&RigUniform::zeroed()),
                );
            }
            self.rig_frame = RigFrame::default();
            return Ok(());
        };
        let lights = &rig.lights[..rig.lights.len().min(MAX_PUNCTUAL_LIGHTS)];
        let shadow_layers = if self.options.shadows {
            lights.len() as u32
        } else {
            0
        };
        if shadow_layers > self.rig.shadow_layers {
            self.rig.shadow_maps = shadow_array(
                &self.gpu.device,
                SHADOW_MAP_PX,
                shadow_layers.max(MIN_SHADOW_LAYERS),
            );
            self.rig.shadow_layers = shadow_layers;
            self.rig.frame_group = None;
        }
        let mut shadows = Vec::with_capacity(lights.len());
        for (k, light) in lights.iter().enumerate() {
            if (k as u32) >= shadow_layers {
                shadows.push(None);
                continue;
            }
            let d = light.direction_in_camera;
            let view = self.shadow_view(spec, Vector3::new(d[0].into(), d[1].into(), d[2].into()));
            let frame = frame_uniform(spec, near, far, Some(&view));
            self.gpu.queue.write_buffer(
                &self.rig.shadow_frames[k].0,
                0,
                bytemuck::bytes_of(&frame),
            );
            shadows.push(Some(LightShadow {
                light_clip_from_camera: to_columns(&view.light_clip_from_camera),
                depth_bias: view.depth_bias as f32,
                normal_offset_m: view.normal_offset_m as f32,
            }));
        }
        let filter_uv = rig.shadow_filter_texels / SHADOW_MAP_PX as f32;
        let uniform = RigUniform::new(rig, &shadows, filter_uv);
        self.gpu
            .queue
            .write_buffer(&self.rig.tables.buffer, 0, bytemuck::bytes_of(&uniform));
        for (level, map) in (0..).zip(&rig.environment.specular) {
            write_half_level(
                &self.gpu.queue,
                &self.rig.tables.specular,
                level,
                map.width(),
                map.height(),
                &half_texels(map.texels().iter().copied()),
            );
        }
        if self.rig_colour.is_none() {
            self.rig_colour = Some(ColourPipelines::new(
                &self.gpu.device,
                &self.object_pipeline_layout,
                &self.object_module,
                self.options,
                true,
            ));
        }
        if self.rig.frame_group.is_none() {
            let targets = self.targets.as_ref().ok_or(RenderError::NoTargets)?;
            self.rig.frame_group = Some(rig_group(
                &self.gpu.device,
                &self.rig.tables,
                &array_view(&self.rig.shadow_maps),
                &targets.view_depth,
            ));
        }
        self.rig_frame = RigFrame {
            shadow_layers,
            view_depth: rig.ambient_occlusion.is_some_and(|ao| ao.strength > 0.0),
            active: true,
        };
        Ok(())
    }

    /// Renders a frame and reads it back.
    pub fn render(&mut self, spec: &FrameSpec<'_>) -> Result<RenderedFrame, RenderError> {
        self.render_in(spec, None)
    }

    /// Renders a frame with `context` (if any) behind its objects and reads it back. The
    /// context changes the colour image only.
    pub fn render_in(
        &mut self,
        spec: &FrameSpec<'_>,
        context: Option<&ContextInstance>,
    ) -> Result<RenderedFrame, RenderError> {
        self.render_lit(spec, context, None)
    }

    /// Renders a frame with `context` (if any) behind its objects, lit by `rig` instead of
    /// `spec.lighting` when one is given, and reads it back. Neither changes anything but the
    /// colour image.
    pub fn render_lit(
        &mut self,
        spec: &FrameSpec<'_>,
        context: Option<&ContextInstance>,
        rig: Option<&LightRig<'_>>,
    ) -> Result<RenderedFrame, RenderError> {
        self.render_pinhole(spec, context, false, rig)
    }

    /// Renders a frame through a camera with lens distortion or any other linear or nonlinear
    /// pixel-to-ray map: `rays` gives, for every output pixel centre, the ray it sees. The
    /// location field, instance ids and pixel counts are exact ray casts in `f64` against the
    /// triangles a wider pinhole visibility buffer names around each ray; the colour is the
    /// pinhole colour image resampled bilinearly at the rays (docs/cameras.md). `spec`'s
    /// intrinsics are not used.
    pub fn render_rays(
        &mut self,
        spec: &FrameSpec<'_>,
        context: Option<&ContextInstance>,
        rays: &PixelRays,
    ) -> Result<RenderedFrame, RenderError> {
        self.render_rays_lit(spec, context, rays, None)
    }

    /// [`Renderer::render_rays`], the pinhole colour image lit by `rig` instead of
    /// `spec.lighting` when one is given (as [`Renderer::render_lit`]).
    pub fn render_rays_lit(
        &mut self,
        spec: &FrameSpec<'_>,
        context: Option<&ContextInstance>,
        rays: &PixelRays,
        rig: Option<&LightRig<'_>>,
    ) -> Result<RenderedFrame, RenderError> {
        self.render_through(spec, context, rays, rig, RayCasts::NearObjects)
    }

    /// Renders a frame through `camera` (lens distortion, `fx != fy`, skew) as
    /// [`Renderer::render_rays_lit`] does, with the rays of [`CameraRays`]: the visibility
    /// buffer's size and the colour come from every pixel's approximate ray, and only the
    /// pixels `casts` names get their exact ray and the ray casts. The location field,
    /// instance ids and pixel counts are the same whichever `casts` is. `spec`'s intrinsics
    /// are not used.
    pub fn render_camera_lit(
        &mut self,
        spec: &FrameSpec<'_>,
        context: Option<&ContextInstance>,
        camera: &CameraModel,
        rig: Option<&LightRig<'_>>,
        casts: RayCasts,
    ) -> Result<RenderedFrame, RenderError> {
        Ok(self
            .render_camera_pending(spec, context, camera, rig, casts)?
            .finish())
    }

    /// [`Renderer::render_camera_lit`] up to the end of its device work: the approximate rays
    /// and the visibility buffers, read back. The exact rays, the ray casts and the colour's
    /// resampling are left to [`PendingCast::finish`], which needs no renderer, so that
    /// another thread can run them while this one renders the next frame. The frame it gives
    /// is the one `render_camera_lit` gives, bit for bit.
    pub fn render_camera_pending(
        &mut self,
        spec: &FrameSpec<'_>,
        context: Option<&ContextInstance>,
        camera: &CameraModel,
        rig: Option<&LightRig<'_>>,
        casts: RayCasts,
    ) -> Result<PendingCast, RenderError> {
        let approximate = match self.last_camera_rays.take() {
            Some((params, approximate)) if params == *camera.params() => approximate,
            _ => std::sync::Arc::new(CameraRays::new(camera).into_approximate()),
        };
        self.last_camera_rays = Some((*camera.params(), approximate.clone()));
        let visibility = self.visibility(spec, context, &approximate, rig)?;
        Ok(PendingCast {
            camera: *camera,
            approximate,
            visibility,
            casts,
        })
    }

    fn render_through(
        &mut self,
        spec: &FrameSpec<'_>,
        context: Option<&ContextInstance>,
        rays: &dyn RaySource,
        rig: Option<&LightRig<'_>>,
        casts: RayCasts,
    ) -> Result<RenderedFrame, RenderError> {
        let visibility = self.visibility(spec, context, rays.approximate(), rig)?;
        Ok(visibility.cast(rays, casts))
    }

    /// The device's part of a frame through per-pixel rays: the wider pinhole visibility
    /// buffer holding every approximate ray, rendered and read back with triangle ids, and,
    /// with several objects, each object's own buffer for its pixel count.
    fn visibility(
        &mut self,
        spec: &FrameSpec<'_>,
        context: Option<&ContextInstance>,
        approximate: &PixelRays,
        rig: Option<&LightRig<'_>>,
    ) -> Result<Visibility, RenderError> {
        let max = self.gpu.device.limits().max_texture_dimension_2d;
        let pinhole = approximate.pinhole(max);
        let wide = FrameSpec {
            intrinsics: pinhole,
            ..spec.clone()
        };
        let started = std::time::Instant::now();
        let visible = self.render_pinhole(&wide, context, true, rig)?;
        let mut timings = visible.timings;
        let objects: Vec<VisibleObject> = spec
            .objects
            .iter()
            .map(|o| {
                let (corners, neighbours) = self
                    .models
                    .get(o.model.0)
                    .and_then(Option::as_ref)
                    .map_or_else(
                        || (std::sync::Arc::from(Vec::new()), Default::default()),
                        |m| {
                            let neighbours = m.neighbours.get_or_init(|| {
                                std::sync::Arc::new(super::rays::TriangleNeighbours::of(&m.corners))
                            });
                            (m.corners.clone(), neighbours.clone())
                        },
                    );
                VisibleObject {
                    corners,
                    neighbours,
                    camera_from_object: o.camera_from_object,
                    instance_id: o.instance_id,
                }
            })
            .collect();
        let mut alone = Vec::new();
        if spec.objects.len() > 1 {
            for (k, object) in spec.objects.iter().enumerate() {
                self.draw(&[(k, object.model)], false, None)?;
                let ((_, points, ids), readback) = self.read_back(false)?;
                timings.readback += readback;
                alone.push((points, ids));
            }
        }
        timings.render = started.elapsed() - timings.readback;
        Ok(Visibility {
            pinhole,
            visible,
            objects,
            alone,
            timings,
        })
    }

    /// [`Renderer::render_lit`], with the XYZ + id target holding triangle indices when
    /// `triangle_ids` (then the per-object pixel counts are left to the caller).
    fn render_pinhole(
        &mut self,
        spec: &FrameSpec<'_>,
        context: Option<&ContextInstance>,
        triangle_ids: bool,
        rig: Option<&LightRig<'_>>,
    ) -> Result<RenderedFrame, RenderError> {
        let handles = spec
            .objects
            .iter()
            .map(|o| o.model)
            .chain(context.map(|c| c.model));
        for handle in handles {
            if self.models.get(handle.0).is_none_or(Option::is_none) {
                return Err(RenderError::UnknownModel(handle.0));
            }
        }
        let (width, height) = (spec.intrinsics.width, spec.intrinsics.height);
        self.ensure_targets(width, height)?;
        // The context's uniforms follow the objects'.
        let needed = (spec.objects.len() + usize::from(context.is_some())).max(1) as u64;
        if needed > self.object_capacity {
            let capacity = needed.next_power_of_two();
            let (buffer, group) =
                Self::object_uniforms(&self.gpu.device, &self.object_layout, capacity);
            self.object_buffer = buffer;
            self.object_group = group;
            self.object_capacity = capacity;
        }
        let (near, far) = self.depth_range(spec);
        // With a rig the frame's own light casts no shadow: the rig's lights do.
        let shadow = (self.options.shadows && rig.is_none()).then(|| {
            let d = spec.lighting.direction_in_camera;
            self.shadow_view(spec, Vector3::new(d[0].into(), d[1].into(), d[2].into()))
        });
        self.prepare_rig(spec, rig, near, far)?;
        let frame = frame_uniform(spec, near, far, shadow.as_ref());
        self.gpu
            .queue
            .write_buffer(&self.frame_buffer, 0, bytemuck::bytes_of(&frame));
        if let Some(context) = context {
            let (near, far) = self.context_depth_range(context);
            let frame = frame_uniform(spec, near, far, shadow.as_ref());
            self.gpu
                .queue
                .write_buffer(&self.context_frame_buffer, 0, bytemuck::bytes_of(&frame));
        }
        let mut object_bytes = vec![0u8; (needed * UNIFORM_STRIDE) as usize];
        let poses = spec
            .objects
            .iter()
            .map(|o| (o.camera_from_object, o.albedo_scale, o.instance_id))
            .chain(context.map(|c| (c.camera_from_context, ObjectInstance::UNIT_ALBEDO, 0)));
        for (k, (pose, albedo_scale, instance_id)) in poses.enumerate() {
            let uniform = object_uniform(&pose, albedo_scale, instance_id, triangle_ids);
            let start = k * UNIFORM_STRIDE as usize;
            object_bytes[start..start + std::mem::size_of::<ObjectUniform>()]
                .copy_from_slice(bytemuck::bytes_of(&uniform));
        }
        self.gpu
            .queue
            .write_buffer(&self.object_buffer, 0, &object_bytes);

        let all: Vec<(usize, ModelHandle)> = spec
            .objects
            .iter()
            .enumerate()
            .map(|(k, o)| (k, o.model))
            .collect();
        let context_draw = context.map(|c| (spec.objects.len(), c.model));
        let started = std::time::Instant::now();
        self.draw(&all, true, context_draw)?;
        let ((color_srgb, points_in_object, instance_ids), readback) = self.read_back(true)?;
        let mut timings = RenderTimings {
            render: started.elapsed() - readback,
            readback,
        };

        let px_count_all = if triangle_ids {
            Vec::new()
        } else if spec.objects.len() == 1 {
            vec![instance_ids.iter().filter(|&&id| id != 0).count() as u64]
        } else {
            let mut counts = Vec::with_capacity(spec.objects.len());
            for (k, object) in spec.objects.iter().enumerate() {
                self.draw(&[(k, object.model)], false, None)?;
                let started = std::time::Instant::now();
                let ((_, _, ids), readback) = self.read_back(false)?;
                timings.render += started.elapsed() - readback;
                timings.readback += readback;
                counts.push(ids.iter().filter(|&&id| id == object.instance_id).count() as u64);
            }
            counts
        };
        Ok(RenderedFrame {
            width,
            height,
            color_srgb,
            points_in_object,
            instance_ids,
            px_count_all,
            timings,
        })
    }

    /// Draws the given objects of the current frame into the targets and copies them out.
    /// `context`, `(uniform slot, model)`, is drawn first, into the colour alone.
    fn draw(
        &mut self,
        objects: &[(usize, ModelHandle)],
        with_color: bool,
        context: Option<(usize, ModelHandle)>,
    ) -> Result<(), RenderError> {
        let targets = self.targets.as_ref().ok_or(RenderError::NoTargets)?;
        let color_view = targets.color.create_view(&Default::default());
        let ids_view = targets.ids.create_view(&Default::default());
        let depth_view = targets.depth.create_view(&Default::default());
        let mut encoder = self
            .gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        let clear = wgpu::Operations {
            load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
            store: wgpu::StoreOp::Store,
        };
        let depth_attachment = |view| {
            Some(wgpu::RenderPassDepthStencilAttachment {
                view,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            })
        };
        let ids_attachment = Some(wgpu::RenderPassColorAttachment {
            view: &ids_view,
            depth_slice: None,
            resolve_target: None,
            ops: clear,
        });
        // With a context the colour pass loads what the context pass drew.
        let context = context.filter(|_| with_color);
        let color_ops = if context.is_some() {
            wgpu::Operations {
                load: wgpu::LoadOp::Load,
                store: wgpu::StoreOp::Store,
            }
        } else {
            clear
        };
        let multisampled = targets.multisampled.as_ref().map(|(color, depth)| {
            (
                color.create_view(&Default::default()),
                depth.create_view(&Default::default()),
            )
        });
        // The frame light's shadow map; a rig frame shades through its own lights' maps alone.
        if self.options.shadows && with_color && !self.rig_frame.active {
            let mut pass = depth_only_pass(&mut encoder, "shadow pass", &self.shadow_map);
            self.record(
                &mut pass,
                &self.shadow_pipeline,
                (&self.shadow_frame_group, &self.rig.pass_group),
                objects,
            );
        }
        let rig_frame = if with_color {
            self.rig_frame
        } else {
            RigFrame::default()
        };
        // The colour passes of a rig frame bind the whole rig; every other pass the stand-ins.
        let color_rig = match (&self.rig.frame_group, rig_frame.active) {
            (Some(group), true) => group,
            _ => &self.rig.pass_group,
        };
        // A rig frame shades through the pipelines with the rig's code; every other frame
        // through those without it, which shade the same where the rig is off.
        let colour = match (&self.rig_colour, rig_frame.active) {
            (Some(pipelines), true) => pipelines,
            _ => &self.colour,
        };
        for layer in 0..rig_frame.shadow_layers {
            let view = self
                .rig
                .shadow_maps
                .create_view(&wgpu::TextureViewDescriptor {
                    dimension: Some(wgpu::TextureViewDimension::D2),
                    base_array_layer: layer,
                    array_layer_count: Some(1),
                    ..Default::default()
                });
            let mut pass = depth_only_pass(&mut encoder, "light shadow pass", &view);
            self.record(
                &mut pass,
                &self.shadow_pipeline,
                (
                    &self.rig.shadow_frames[layer as usize].1,
                    &self.rig.pass_group,
                ),
                objects,
            );
        }
        if rig_frame.view_depth {
            // Context first, then the objects over it, each with its own depth range.
            let passes = [
                (
                    context,
                    &self.context_frame_group,
                    wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                ),
                (None, &self.frame_group, wgpu::LoadOp::Load),
            ];
            for (k, (context_draw, frame_group, load)) in passes.into_iter().enumerate() {
                let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("view depth pass"),
                    color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                        view: &targets.view_depth,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load,
                            store: wgpu::StoreOp::Store,
                        },
                    })],
                    depth_stencil_attachment: depth_attachment(&depth_view),
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                });
                let draws = match (k, context_draw) {
                    (0, Some(c)) => vec![c],
                    (0, None) => Vec::new(),
                    _ => objects.to_vec(),
                };
                self.record(
                    &mut pass,
                    &self.rig.view_depth_pipeline,
                    (frame_group, &self.rig.pass_group),
                    &draws,
                );
            }
        }
        if let Some(context) = context {
            let (color, depth) = multisampled
                .as_ref()
                .map_or((&color_view, &depth_view), |(c, d)| (c, d));
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("context pass"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: color,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: depth_attachment(depth),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            self.record(
                &mut pass,
                &colour.context,
                (&self.context_frame_group, color_rig),
                &[context],
            );
        }
        match (&self.antialias_ids, &colour.antialiased) {
            (None, _) | (_, None) => {
                let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("object pass"),
                    color_attachments: &[
                        Some(wgpu::RenderPassColorAttachment {
                            view: &color_view,
                            depth_slice: None,
                            resolve_target: None,
                            ops: color_ops,
                        }),
                        ids_attachment,
                    ],
                    depth_stencil_attachment: depth_attachment(&depth_view),
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                });
                self.record(
                    &mut pass,
                    &colour.main,
                    (&self.frame_group, color_rig),
                    objects,
                );
            }
            (Some(antialias_ids), Some(antialiased)) => {
                {
                    let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                        label: Some("location pass"),
                        color_attachments: &[ids_attachment],
                        depth_stencil_attachment: depth_attachment(&depth_view),
                        timestamp_writes: None,
                        occlusion_query_set: None,
                        multiview_mask: None,
                    });
                    self.record(
                        &mut pass,
                        antialias_ids,
                        (&self.frame_group, &self.rig.pass_group),
                        objects,
                    );
                }
                if with_color {
                    let (color_multisampled, depth_multisampled) =
                        multisampled.as_ref().ok_or(RenderError::NoTargets)?;
                    let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                        label: Some("multisampled colour pass"),
                        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                            view: color_multisampled,
                            depth_slice: None,
                            resolve_target: Some(&color_view),
                            ops: wgpu::Operations {
                                load: color_ops.load,
                                store: wgpu::StoreOp::Discard,
                            },
                        })],
                        depth_stencil_attachment: depth_attachment(depth_multisampled),
                        timestamp_writes: None,
                        occlusion_query_set: None,
                        multiview_mask: None,
                    });
                    self.record(
                        &mut pass,
                        antialiased,
                        (&self.frame_group, color_rig),
                        objects,
                    );
                }
            }
        }
        let copy = |encoder: &mut wgpu::CommandEncoder,
                    texture: &wgpu::Texture,
                    buffer: &wgpu::Buffer,
                    bytes_per_pixel: u32| {
            encoder.copy_texture_to_buffer(
                texture.as_image_copy(),
                wgpu::TexelCopyBufferInfo {
                    buffer,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(padded_row_bytes(targets.width, bytes_per_pixel)),
                        rows_per_image: Some(targets.height),
                    },
                },
                wgpu::Extent3d {
                    width: targets.width,
                    height: targets.height,
                    depth_or_array_layers: 1,
                },
            );
        };
        if with_color {
            copy(
                &mut encoder,
                &targets.color,
                &targets.color_readback,
                COLOR_BYTES_PER_PIXEL,
            );
        }
        copy(
            &mut encoder,
            &targets.ids,
            &targets.ids_readback,
            ID_BYTES_PER_PIXEL,
        );
        self.gpu.queue.submit([encoder.finish()]);
        Ok(())
    }

    /// Records the draws of `objects` into `pass` with `pipeline`, the frame group
    /// `frame_group` and the rig group `rig_group`.
    fn record(
        &self,
        pass: &mut wgpu::RenderPass<'_>,
        pipeline: &wgpu::RenderPipeline,
        (frame_group, rig_group): (&wgpu::BindGroup, &wgpu::BindGroup),
        objects: &[(usize, ModelHandle)],
    ) {
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, frame_group, &[]);
        pass.set_bind_group(3, rig_group, &[]);
        for &(k, handle) in objects {
            // Object k of the frame spec has its uniforms at slot k.
            let Some(Some(model)) = self.models.get(handle.0) else {
                continue;
            };
            pass.set_bind_group(1, &self.object_group, &[(k as u64 * UNIFORM_STRIDE) as u32]);
            pass.set_vertex_buffer(0, model.vertices.slice(..));
            for &(first, count, material) in &model.draws {
                let group = &model.materials[(material as usize).min(model.materials.len() - 1)];
                pass.set_bind_group(2, group, &[]);
                pass.draw(first..first + count, 0..1);
            }
        }
    }

    /// Maps the readback buffers and de-pads their rows.
    /// Also returns the time spent after the device finished, copying rows out.
    fn read_back(&self, with_color: bool) -> Result<(ReadBack, std::time::Duration), RenderError> {
        let targets = self.targets.as_ref().ok_or(RenderError::NoTargets)?;
        let (width, height) = (targets.width as usize, targets.height as usize);
        let map = |buffer: &wgpu::Buffer| {
            let (sender, receiver) = std::sync::mpsc::channel();
            buffer.map_async(wgpu::MapMode::Read, .., move |result| {
                // The receiver waits below; a failed send only means it is gone.
                let _ = sender.send(result);
            });
            receiver
        };
        let mut pending = vec![map(&targets.ids_readback)];
        if with_color {
            pending.push(map(&targets.color_readback));
        }
        self.gpu
            .device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Device(e.to_string()))?;
        let mapped = std::time::Instant::now();
        for receiver in &pending {
            receiver
                .recv()
                .map_err(|e| RenderError::Device(e.to_string()))?
                .map_err(|e| RenderError::Device(e.to_string()))?;
        }

        let mut points_in_object = vec![[0f32; 3]; width * height];
        let mut instance_ids = vec![0u32; width * height];
        {
            let padded = padded_row_bytes(targets.width, ID_BYTES_PER_PIXEL) as usize;
            let view = targets
                .ids_readback
                .get_mapped_range(..)
                .map_err(|e| RenderError::Device(e.to_string()))?;
            for row in 0..height {
                let texels: &[[u32; 4]] =
                    bytemuck::cast_slice(&view[row * padded..row * padded + width * 16]);
                let points = &mut points_in_object[row * width..(row + 1) * width];
                let ids = &mut instance_ids[row * width..(row + 1) * width];
                for ((texel, point), id) in texels.iter().zip(points).zip(ids) {
                    *id = texel[3];
                    if texel[3] != 0 {
                        *point = [
                            f32::from_bits(texel[0]),
                            f32::from_bits(texel[1]),
                            f32::from_bits(texel[2]),
                        ];
                    }
                }
            }
        }
        targets.ids_readback.unmap();

        let mut color_srgb = Vec::new();
        if with_color {
            let padded = padded_row_bytes(targets.width, COLOR_BYTES_PER_PIXEL) as usize;
            color_srgb = vec![0u8; width * height * 4];
            {
                let view = targets
                    .color_readback
                    .get_mapped_range(..)
                    .map_err(|e| RenderError::Device(e.to_string()))?;
                for (row, out) in color_srgb.chunks_exact_mut(width * 4).enumerate() {
                    out.copy_from_slice(&view[row * padded..row * padded + width * 4]);
                }
            }
            targets.color_readback.unmap();
        }
        Ok((
            (color_srgb, points_in_object, instance_ids),
            mapped.elapsed(),
        ))
    }
}

/// Colour bytes, per-pixel object points and per-pixel instance ids.
type ReadBack = (Vec<u8>, Vec<[f32; 3]>, Vec<u32>);
