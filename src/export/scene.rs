//! One sample's scene as glTF 2.0 binary (`synth scene export`): the camera with its exact
//! intrinsics, every target and distractor with its materials and pose, the room or street,
//! the directional light (`KHR_lights_punctual`) and the ambient term and environment map in
//! `extras`, for Blender and any glTF viewer.
//!
//! Frames. The glTF world is the sample's camera in glTF's camera axes: synth's camera looks
//! down +z with +y down (OpenCV), glTF's down -z with +y up, so a camera point maps to the
//! world by `C = diag(1, -1, -1)` and the camera node sits at the origin unrotated. An object's
//! node matrix is `C [R | t]`. glTF's perspective camera has no principal point, skew or
//! distortion: `yfov = 2 atan(H / (2 fy))` and `aspectRatio = (W / fx) / (H / fy)` give the focal
//! lengths exactly (`W / H` for square pixels), and the node's camera `extras` hold `K` in full,
//! `f_px` (`fx`), `fy`, `skew`, `cx`, `cy`, `width`, `height`, the principal point's offset from
//! the image centre in pixels (`shift_px`; Blender's lens shift is `shift_px / max(W, H)`) and,
//! for a lens with distortion, `distortion` (`{model, coefficients}`, docs/cameras.md).
//! Every node's `extras` repeat its pose (`R`, `t`, f64, synth's camera axes) beside the f32
//! matrix glTF stores.

use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};
use serde_json::{Value, json};

use crate::camera::{CameraModel, Pose};
use crate::mesh::Mesh;

/// glTF component type FLOAT.
const COMPONENT_F32: u32 = 5126;
/// glTF component type UNSIGNED_INT.
const COMPONENT_U32: u32 = 5125;
/// Primitive mode TRIANGLES.
const MODE_TRIANGLES: u32 = 4;
/// Near plane of the exported camera, metres (synth's context pass uses 1 cm too).
const ZNEAR_M: f64 = 0.01;

/// One mesh placed in the scene.
#[derive(Clone, Debug)]
pub struct SceneNode<'a> {
    /// Node name (the model id, or `environment`).
    pub name: String,
    /// The mesh, in its own frame.
    pub mesh: &'a Mesh,
    /// Its pose: object to synth camera.
    pub camera_from_object: Pose,
    /// Extra JSON for the node's `extras` (instance id, category, distractor flag ...).
    pub extras: Value,
}

/// The directional light and the ambient term of a sample, synth's camera axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneLight {
    /// Unit vector from the surface towards the light.
    pub towards_light_in_camera: Vector3<f64>,
    /// Light colour times intensity, linear RGB.
    pub radiance: [f64; 3],
    /// Ambient light, linear RGB.
    pub ambient: [f64; 3],
}

/// A further directional light of a sample, synth's camera axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FillLight {
    /// Unit vector from the surface towards the light.
    pub towards_light_in_camera: Vector3<f64>,
    /// Light colour times intensity, linear RGB.
    pub radiance: [f64; 3],
}

/// A directional light as a `KHR_lights_punctual` light (colour normalised to its peak, the
/// peak as intensity) and the rotation of its node (which shines down its -z).
fn directional_light(
    name: &str,
    towards_light_in_camera: &Vector3<f64>,
    radiance: [f64; 3],
) -> (Value, [f64; 4]) {
    let l = gltf_from_camera() * towards_light_in_camera;
    // The light shines down its node's -z: the node's +z points towards the light.
    let light_rotation = Rotation3::rotation_between(&Vector3::z(), &l)
        .unwrap_or_else(|| Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&light_rotation);
    let peak = radiance.iter().copied().fold(0.0, f64::max);
    let colour = radiance.map(|r| if peak > 0.0 { r / peak } else { 1.0 });
    (
        json!({ "name": name, "type": "directional", "color": colour, "intensity": peak }),
        [q.i, q.j, q.k, q.w],
    )
}

/// A sample's scene, ready to write.
#[derive(Clone, Debug)]
pub struct SceneDescription<'a> {
    /// The camera: `fx`, `fy`, principal point, skew and distortion.
    pub camera: CameraModel,
    /// Targets, distractors and the environment.
    pub nodes: Vec<SceneNode<'a>>,
    /// The light.
    pub light: SceneLight,
    /// The light rig's fill lights (`[lighting] lights` above 1), after the main light.
    pub fill_lights: Vec<FillLight>,
    /// The environment map's name, if the sample used one.
    pub environment_map: Option<String>,
    /// JSON for the scene's `extras` (dataset, image id, seed).
    pub extras: Value,
}

/// Why a scene could not be written as GLB.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneGlbError {
    /// A texture could not be encoded as PNG.
    #[error("texture {name}: {detail}")]
    Texture {
        /// The texture's name.
        name: String,
        /// The encoder's message.
        detail: String,
    },
    /// The result would exceed the 4 GiB a GLB can address.
    #[error("{bytes} bytes exceed the GLB limit of 4 GiB")]
    TooLarge {
        /// The size it would have.
        bytes: u64,
    },
}

/// `C = diag(1, -1, -1)`: synth (OpenCV) camera axes to glTF camera axes.
fn gltf_from_camera() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

/// The column-major 4x4 world matrix of a node with pose `camera_from_object`.
pub fn node_matrix(camera_from_object: &Pose) -> Matrix4<f64> {
    let c = gltf_from_camera();
    let r = c * camera_from_object.rotation.matrix();
    let t = c * camera_from_object.translation;
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    m
}

/// The glTF perspective camera of `camera`: `(yfov, aspectRatio)`, the vertical field of view
/// from `fy` and the ratio of the horizontal to the vertical half-angle tangents,
/// `(W / fx) / (H / fy)` (`W / H` for square pixels).
pub fn perspective_of(camera: &CameraModel) -> (f64, f64) {
    let (w, h) = (f64::from(camera.width()), f64::from(camera.height()));
    (
        2.0 * (h / (2.0 * camera.fy())).atan(),
        (w / camera.fx()) / (h / camera.fy()),
    )
}

/// Encodes `texture` as PNG into the binary chunk and returns its glTF texture index.
fn push_texture(
    texture: &crate::mesh::Texture,
    buffers: &mut Buffers,
    images: &mut Vec<Value>,
    textures: &mut Vec<Value>,
) -> Result<usize, SceneGlbError> {
    let mut png = Vec::new();
    image::DynamicImage::ImageRgba8((*texture.image).clone())
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| SceneGlbError::Texture {
            name: texture.name.clone(),
            detail: e.to_string(),
        })?;
    let view = buffers.view(&png);
    images.push(json!({ "bufferView": view, "mimeType": "image/png", "name": texture.name }));
    textures.push(json!({ "source": images.len() - 1 }));
    Ok(textures.len() - 1)
}

/// Binary chunk builder: appends aligned data and records buffer views and accessors.
#[derive(Default)]
struct Buffers {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Buffers {
    fn view(&mut self, bytes: &[u8]) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        self.views.push(json!({
            "buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len(),
        }));
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }

    fn accessor(&mut self, bytes: &[u8], component: u32, count: usize, kind: &str) -> usize {
        let view = self.view(bytes);
        self.accessors.push(json!({
            "bufferView": view, "componentType": component, "count": count, "type": kind,
        }));
        self.accessors.len() - 1
    }
}

fn f32_bytes<const N: usize>(values: &[[f32; N]]) -> Vec<u8> {
    values
        .iter()
        .flat_map(|v| v.iter().flat_map(|c| c.to_le_bytes()))
        .collect()
}

/// The GLB bytes of `scene`.
pub fn scene_glb_bytes(scene: &SceneDescription<'_>) -> Result<Vec<u8>, SceneGlbError> {
    let mut buffers = Buffers::default();
    let mut meshes = Vec::new();
    let mut materials = Vec::new();
    let mut textures = Vec::new();
    let mut images = Vec::new();
    let mut nodes = Vec::new();
    let (yfov, aspect) = perspective_of(&scene.camera);
    let k = &scene.camera;
    let (width, height) = (k.width(), k.height());
    let mut camera_extras = json!({
        "K": k.k_rows(), "f_px": k.fx(), "fy": k.fy(), "skew": k.skew(), "cx": k.cx(), "cy": k.cy(),
        "width": width, "height": height,
        "shift_px": [k.cx() - f64::from(width) / 2.0, k.cy() - f64::from(height) / 2.0],
        "axes": "glTF camera: +x right, +y up, looks down -z; synth (OpenCV) camera = diag(1, -1, -1) * this",
    });
    if !k.distortion().is_none() {
        camera_extras["distortion"] = json!(k.distortion());
    }
    nodes.push(json!({
        "name": "camera",
        "camera": 0,
        "extras": camera_extras,
    }));
    let mut lights = Vec::new();
    let sun = directional_light(
        "sun",
        &scene.light.towards_light_in_camera,
        scene.light.radiance,
    );
    let fills = scene.fill_lights.iter().enumerate().map(|(k, fill)| {
        directional_light(
            &format!("fill {}", k + 1),
            &fill.towards_light_in_camera,
            fill.radiance,
        )
    });
    for (index, (light, rotation)) in std::iter::once(sun).chain(fills).enumerate() {
        nodes.push(json!({
            "name": light["name"],
            "rotation": rotation,
            "extensions": { "KHR_lights_punctual": { "light": index } },
        }));
        lights.push(light);
    }
    for node in &scene.nodes {
        let mesh = node.mesh;
        let position = buffers.accessor(
            &f32_bytes(&mesh.positions),
            COMPONENT_F32,
            mesh.positions.len(),
            "VEC3",
        );
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for p in &mesh.positions {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        buffers.accessors[position]["min"] = json!(lo);
        buffers.accessors[position]["max"] = json!(hi);
        let normal = buffers.accessor(
            &f32_bytes(&mesh.normals),
            COMPONENT_F32,
            mesh.normals.len(),
            "VEC3",
        );
        let uv = (!mesh.uvs.is_empty()).then(|| {
            buffers.accessor(&f32_bytes(&mesh.uvs), COMPONENT_F32, mesh.uvs.len(), "VEC2")
        });
        let first_material = materials.len();
        for material in &mesh.materials {
            let [r, g, b] = material.base_color;
            let mut pbr = json!({
                "baseColorFactor": [r, g, b, 1.0f32],
                "metallicFactor": material.metallic,
                "roughnessFactor": material.roughness,
            });
            let mut entry = json!({ "name": material.name });
            if uv.is_some() {
                let mut texture_index = |texture: &crate::mesh::Texture| {
                    push_texture(texture, &mut buffers, &mut images, &mut textures)
                };
                if let Some(texture) = &material.base_color_texture {
                    pbr["baseColorTexture"] = json!({ "index": texture_index(texture)? });
                }
                if let Some(texture) = &material.metallic_roughness_texture {
                    pbr["metallicRoughnessTexture"] = json!({ "index": texture_index(texture)? });
                }
                if let Some(texture) = &material.normal_texture {
                    entry["normalTexture"] =
                        json!({ "index": texture_index(texture)?, "scale": material.normal_scale });
                }
                if let Some(texture) = &material.occlusion_texture {
                    entry["occlusionTexture"] = json!({
                        "index": texture_index(texture)?,
                        "strength": material.occlusion_strength,
                    });
                }
            }
            // glTF has no procedural patterns: the class and its parameters go in `extras`.
            if let Some(surface) = &material.procedural {
                entry["extras"] = json!({ "synth_procedural": {
                    "class": surface.class.name(),
                    "scale_m": surface.scale_m,
                    "strength": surface.strength,
                    "axis": surface.axis,
                    "seed": surface.seed,
                } });
            }
            entry["pbrMetallicRoughness"] = pbr;
            materials.push(entry);
        }
        let mut primitives = Vec::new();
        for m in 0..mesh.materials.len() {
            let indices: Vec<u8> = mesh
                .triangles
                .iter()
                .zip(&mesh.triangle_materials)
                .filter(|&(_, &tm)| tm as usize == m)
                .flat_map(|(t, _)| t.iter().flat_map(|i| i.to_le_bytes()))
                .collect();
            if indices.is_empty() {
                continue;
            }
            let count = indices.len() / 4;
            let accessor = buffers.accessor(&indices, COMPONENT_U32, count, "SCALAR");
            let mut attributes = json!({ "POSITION": position, "NORMAL": normal });
            if let Some(uv) = uv {
                attributes["TEXCOORD_0"] = json!(uv);
            }
            primitives.push(json!({
                "attributes": attributes, "indices": accessor,
                "material": first_material + m, "mode": MODE_TRIANGLES,
            }));
        }
        meshes.push(json!({ "name": node.name, "primitives": primitives }));
        let matrix = node_matrix(&node.camera_from_object);
        let mut extras = node.extras.clone();
        if let Some(object) = extras.as_object_mut() {
            object.insert("R".into(), json!(node.camera_from_object.rotation_rows()));
            object.insert(
                "t".into(),
                json!(<[f64; 3]>::from(node.camera_from_object.translation)),
            );
        }
        nodes.push(json!({
            "name": node.name,
            "mesh": meshes.len() - 1,
            "matrix": matrix.as_slice(),
            "extras": extras,
        }));
    }
    let mut scene_extras = scene.extras.clone();
    if let Some(object) = scene_extras.as_object_mut() {
        object.insert("environment_map".into(), json!(scene.environment_map));
        object.insert("ambient".into(), json!(scene.light.ambient));
    }
    let mut document = json!({
        "asset": { "version": "2.0", "generator": concat!("synth ", env!("CARGO_PKG_VERSION")) },
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": { "KHR_lights_punctual": { "lights": lights } },
        "scene": 0,
        "scenes": [ { "name": "sample", "nodes": (0..nodes.len()).collect::<Vec<_>>(), "extras": scene_extras } ],
        "cameras": [ { "name": "camera", "type": "perspective", "perspective": {
            "yfov": yfov, "aspectRatio": aspect, "znear": ZNEAR_M,
        } } ],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "accessors": buffers.accessors,
        "bufferViews": buffers.views,
        "buffers": [ { "byteLength": buffers.bin.len() } ],
    });
    if !textures.is_empty() {
        document["textures"] = json!(textures);
        document["images"] = json!(images);
        document["samplers"] = json!([{}]);
        for t in document["textures"].as_array_mut().into_iter().flatten() {
            t["sampler"] = json!(0);
        }
    }
    let mut json_bytes = document.to_string().into_bytes();
    while !json_bytes.len().is_multiple_of(4) {
        json_bytes.push(b' ');
    }
    let mut bin = buffers.bin;
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 16 + json_bytes.len() + bin.len();
    let too_large = || SceneGlbError::TooLarge {
        bytes: total as u64,
    };
    let word = |n: usize| u32::try_from(n).map_err(|_| too_large());
    let mut out = Vec::with_capacity(total);
    for w in [
        0x4654_6c67,
        2,
        word(total)?,
        word(json_bytes.len())?,
        0x4e4f_534a,
    ] {
        out.extend(u32::to_le_bytes(w));
    }
    out.extend(json_bytes);
    for w in [word(bin.len())?, 0x004e_4942] {
        out.extend(u32::to_le_bytes(w));
    }
    out.extend(bin);
    Ok(out)
}
