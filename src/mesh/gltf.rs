//! glTF 2.0 and GLB models: reading the triangle meshes of the default scene with their
//! node transforms, base colours and base colour textures.
//!
//! The file is checked before the `gltf` crate sees it, because the crate assumes a valid
//! file in places and panics on some invalid ones: the version must be 2.x (glTF 1.0 is
//! rejected), required extensions are rejected (Draco, mesh quantization and meshopt with a
//! hint), every image needs a `uri` or a `bufferView`, the node graph must be acyclic, and
//! every buffer view and accessor must lie inside its buffer. The crate then validates
//! references; buffers and images are loaded here (data URIs, GLB's BIN chunk, files beside
//! the model). As a last resort the reading runs under `catch_unwind`.
//!
//! The scene is the file's `scene`, else scene 0, else every root node. Each node's mesh is
//! placed by the product of the transforms from the root (mirroring transforms flip the
//! winding). Primitives in modes other than triangles, or without positions, are skipped
//! with a warning. A primitive's colour is its material's `baseColorFactor` (linear RGB, alpha
//! dropped) times its `baseColorTexture`; an image that cannot be loaded is a warning and the
//! material keeps its factor. Units are metres and axes glTF's (+y up, front +z), which are
//! synth's.

use std::collections::{BTreeSet, HashMap};
use std::panic::AssertUnwindSafe;
use std::path::Path;

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};
use serde_json::Value;

use super::library::{ImportedMesh, LoadError, ModelFormat, panic_message};
use super::texture::decode_texture;
use super::{Material, Mesh, Texture};

/// The first four bytes of a GLB file.
pub const GLB_MAGIC: &[u8; 4] = b"glTF";
/// GLB chunk type of the JSON chunk.
const CHUNK_JSON: u32 = 0x4E4F_534A;
/// GLB chunk type of the binary chunk.
const CHUNK_BIN: u32 = 0x004E_4942;
/// GLB header length, bytes.
const GLB_HEADER_BYTES: usize = 12;
/// GLB chunk header length, bytes.
const CHUNK_HEADER_BYTES: usize = 8;
/// Most node visits one scene walk makes (a node graph shared many ways can explode).
pub const MAX_NODE_VISITS: usize = 1_000_000;
/// The colour of primitives without a material: glTF's default material.
pub const DEFAULT_BASE_COLOR: [f32; 3] = [1.0, 1.0, 1.0];
/// Name of the material given to primitives without one.
pub const DEFAULT_MATERIAL_NAME: &str = "gltf-default";

/// Required extensions synth cannot read, with a way out.
const UNSUPPORTED_EXTENSIONS: [(&str, &str); 3] = [
    (
        "KHR_draco_mesh_compression",
        " (decompress it first, e.g. `gltf-transform copy in.glb out.glb` or Blender's exporter with compression off)",
    ),
    (
        "KHR_mesh_quantization",
        " (dequantize it first, e.g. `gltf-transform dequantize in.glb out.glb`)",
    ),
    (
        "EXT_meshopt_compression",
        " (decompress it first, e.g. `gltf-transform copy in.glb out.glb`)",
    ),
];

/// JSON chunk and optional BIN chunk of a GLB file.
fn split_glb(bytes: &[u8]) -> Result<(&[u8], Option<&[u8]>), String> {
    let word = |at: usize| -> Result<u32, String> {
        bytes
            .get(at..at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .ok_or_else(|| format!("GLB truncated at byte {at}"))
    };
    let version = word(4)?;
    if version != 2 {
        return Err(format!("GLB container version {version}"));
    }
    let length = (word(8)? as usize).min(bytes.len());
    let mut at = GLB_HEADER_BYTES;
    let mut json = None;
    let mut bin = None;
    while at + CHUNK_HEADER_BYTES <= length {
        let chunk_length = word(at)? as usize;
        let chunk_type = word(at + 4)?;
        let start = at + CHUNK_HEADER_BYTES;
        let end = start
            .checked_add(chunk_length)
            .filter(|&e| e <= length)
            .ok_or_else(|| {
                format!("GLB chunk at byte {at} claims {chunk_length} bytes past the file's end")
            })?;
        match chunk_type {
            CHUNK_JSON if json.is_none() => json = Some(&bytes[start..end]),
            CHUNK_BIN if bin.is_none() => bin = Some(&bytes[start..end]),
            _ => {}
        }
        at = end;
    }
    let json = json.ok_or("GLB has no JSON chunk")?;
    Ok((json, bin))
}

/// Decodes standard or URL-safe base64, ignoring whitespace and padding.
pub fn decode_base64(text: &str) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(text.len() * 3 / 4);
    let mut acc: u32 = 0;
    let mut bits = 0;
    for (k, c) in text.bytes().enumerate() {
        let value = match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            b'=' | b' ' | b'\n' | b'\r' | b'\t' => continue,
            _ => return Err(format!("invalid base64 character at {k}")),
        };
        acc = (acc << 6) | u32::from(value);
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    Ok(out)
}

/// `%XX` escapes decoded (a URI's file path); invalid escapes are kept as written.
fn percent_decode(text: &str) -> String {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut k = 0;
    while k < bytes.len() {
        if bytes[k] == b'%'
            && let Some(v) = text
                .get(k + 1..k + 3)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
        {
            out.push(v);
            k += 3;
            continue;
        }
        out.push(bytes[k]);
        k += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The bytes a URI names: a data URI, or a file relative to `base_dir`.
fn read_uri(base_dir: &Path, uri: &str) -> Result<Vec<u8>, String> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let Some((_, data)) = rest.split_once(";base64,") else {
            return Err("data URI is not base64".to_owned());
        };
        return decode_base64(data);
    }
    if uri.contains("://") && !uri.starts_with("file://") {
        return Err(format!("URI scheme of {uri:?} is not supported"));
    }
    let relative = uri.strip_prefix("file://").unwrap_or(uri);
    let path = base_dir.join(percent_decode(relative));
    std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))
}

fn as_index(value: &Value) -> Option<usize> {
    value.as_u64().and_then(|v| usize::try_from(v).ok())
}

fn array<'a>(root: &'a Value, key: &str) -> &'a [Value] {
    root.get(key)
        .and_then(Value::as_array)
        .map(Vec::as_slice)
        .unwrap_or(&[])
}

fn field_usize(object: &Value, key: &str) -> Option<usize> {
    object.get(key).and_then(as_index)
}

/// Bytes per component of an accessor component type.
fn component_bytes(component_type: u64) -> Option<usize> {
    match component_type {
        5120 | 5121 => Some(1),
        5122 | 5123 => Some(2),
        5125 | 5126 => Some(4),
        _ => None,
    }
}

/// Components of an accessor type.
fn type_components(kind: &str) -> Option<usize> {
    match kind {
        "SCALAR" => Some(1),
        "VEC2" => Some(2),
        "VEC3" => Some(3),
        "VEC4" | "MAT2" => Some(4),
        "MAT3" => Some(9),
        "MAT4" => Some(16),
        _ => None,
    }
}

/// The checks the `gltf` crate does not make (see the module docs).
fn check_json(path: &Path, root: &Value) -> Result<(), LoadError> {
    let gltf_error = |reason: String| LoadError::Gltf {
        path: path.to_owned(),
        reason,
    };
    if !root.is_object() {
        return Err(gltf_error("the top level is not a JSON object".to_owned()));
    }
    let version = root
        .get("asset")
        .and_then(|a| a.get("version"))
        .and_then(Value::as_str);
    match version {
        Some(v) if v.split('.').next() == Some("2") => {}
        Some(v) => {
            return Err(LoadError::GltfVersion {
                path: path.to_owned(),
                version: v.to_owned(),
            });
        }
        None => {
            // glTF 1.0 keeps its objects in dictionaries and may omit asset.version.
            let version = if root.get("scenes").is_some_and(Value::is_object)
                || root.get("meshes").is_some_and(Value::is_object)
            {
                "1.0"
            } else {
                "(no asset.version)"
            };
            return Err(LoadError::GltfVersion {
                path: path.to_owned(),
                version: version.to_owned(),
            });
        }
    }
    if let Some(extension) = array(root, "extensionsRequired").first() {
        let name = extension.as_str().unwrap_or("(not a string)");
        let hint = UNSUPPORTED_EXTENSIONS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, h)| *h)
            .unwrap_or("");
        return Err(LoadError::UnsupportedExtension {
            path: path.to_owned(),
            extension: name.to_owned(),
            hint,
        });
    }
    for (image, object) in array(root, "images").iter().enumerate() {
        if object.get("uri").is_none() && object.get("bufferView").is_none() {
            return Err(LoadError::ImageWithoutSource {
                path: path.to_owned(),
                image,
            });
        }
    }
    check_node_graph(path, root)?;
    check_primitive_references(path, root)?;

    let buffers = array(root, "buffers");
    let views = array(root, "bufferViews");
    for (k, view) in views.iter().enumerate() {
        let buffer = field_usize(view, "buffer")
            .and_then(|b| buffers.get(b))
            .ok_or_else(|| gltf_error(format!("bufferViews[{k}] names no existing buffer")))?;
        let buffer_length = field_usize(buffer, "byteLength").unwrap_or(0);
        let offset = field_usize(view, "byteOffset").unwrap_or(0);
        let length = field_usize(view, "byteLength").unwrap_or(0);
        if offset
            .checked_add(length)
            .is_none_or(|end| end > buffer_length)
        {
            return Err(gltf_error(format!(
                "bufferViews[{k}] (bytes {offset}..{}) runs past the end of its buffer ({buffer_length} bytes)",
                offset.saturating_add(length)
            )));
        }
    }
    for (k, accessor) in array(root, "accessors").iter().enumerate() {
        let count = field_usize(accessor, "count").unwrap_or(0);
        let element = accessor
            .get("componentType")
            .and_then(Value::as_u64)
            .and_then(component_bytes)
            .zip(
                accessor
                    .get("type")
                    .and_then(Value::as_str)
                    .and_then(type_components),
            )
            .map(|(c, n)| c * n)
            .ok_or_else(|| gltf_error(format!("accessors[{k}] has an invalid type")))?;
        let in_view = |view: usize, offset: usize, stride: usize, count: usize| -> bool {
            let Some(view) = views.get(view) else {
                return false;
            };
            let length = field_usize(view, "byteLength").unwrap_or(0);
            count == 0
                || stride
                    .checked_mul(count - 1)
                    .and_then(|s| s.checked_add(offset))
                    .and_then(|s| s.checked_add(element))
                    .is_some_and(|end| end <= length)
        };
        if let Some(view) = field_usize(accessor, "bufferView") {
            let stride = views
                .get(view)
                .and_then(|v| field_usize(v, "byteStride"))
                .unwrap_or(element);
            let offset = field_usize(accessor, "byteOffset").unwrap_or(0);
            if !in_view(view, offset, stride, count) {
                return Err(gltf_error(format!(
                    "accessors[{k}] ({count} elements of {element} bytes) runs past the end of bufferViews[{view}]"
                )));
            }
        }
        if let Some(sparse) = accessor.get("sparse") {
            let sparse_count = field_usize(sparse, "count").unwrap_or(0);
            let index_bytes = sparse
                .get("indices")
                .and_then(|i| i.get("componentType"))
                .and_then(Value::as_u64)
                .and_then(component_bytes)
                .unwrap_or(4);
            for (part, size) in [("indices", index_bytes), ("values", element)] {
                let Some(object) = sparse.get(part) else {
                    continue;
                };
                let view = field_usize(object, "bufferView").unwrap_or(usize::MAX);
                let offset = field_usize(object, "byteOffset").unwrap_or(0);
                let fits = views.get(view).is_some_and(|v| {
                    let length = field_usize(v, "byteLength").unwrap_or(0);
                    size.checked_mul(sparse_count)
                        .and_then(|s| s.checked_add(offset))
                        .is_some_and(|end| end <= length)
                });
                if !fits {
                    return Err(gltf_error(format!(
                        "accessors[{k}].sparse.{part} runs past the end of its buffer view"
                    )));
                }
            }
        }
    }
    Ok(())
}

/// Fails on a primitive whose accessor or material index does not exist (the `gltf` crate's
/// validation indexes the POSITION accessor before checking it).
fn check_primitive_references(path: &Path, root: &Value) -> Result<(), LoadError> {
    let accessors = array(root, "accessors").len();
    let materials = array(root, "materials").len();
    for (m, mesh) in array(root, "meshes").iter().enumerate() {
        for (p, primitive) in array(mesh, "primitives").iter().enumerate() {
            let mut references: Vec<(String, &Value)> = Vec::new();
            if let Some(attributes) = primitive.get("attributes").and_then(Value::as_object) {
                references.extend(
                    attributes
                        .iter()
                        .map(|(k, v)| (format!("attribute {k}"), v)),
                );
            }
            for (t, target) in array(primitive, "targets").iter().enumerate() {
                if let Some(target) = target.as_object() {
                    references.extend(
                        target
                            .iter()
                            .map(|(k, v)| (format!("morph target {t} attribute {k}"), v)),
                    );
                }
            }
            if let Some(indices) = primitive.get("indices") {
                references.push(("indices".to_owned(), indices));
            }
            for (what, value) in references {
                if as_index(value).is_none_or(|a| a >= accessors) {
                    return Err(LoadError::Gltf {
                        path: path.to_owned(),
                        reason: format!(
                            "meshes[{m}].primitives[{p}] {what} names accessor {value}, but there are {accessors}"
                        ),
                    });
                }
            }
            if let Some(material) = primitive.get("material")
                && as_index(material).is_none_or(|k| k >= materials)
            {
                return Err(LoadError::Gltf {
                    path: path.to_owned(),
                    reason: format!(
                        "meshes[{m}].primitives[{p}] names material {material}, but there are {materials}"
                    ),
                });
            }
        }
    }
    Ok(())
}

/// Gives POSITION accessors without `min`/`max` (required by the specification, left out by
/// some exporters) placeholder bounds so that validation passes; synth computes the box from
/// the positions and never reads them.
fn fill_missing_position_bounds(root: &mut Value, warnings: &mut Vec<String>) {
    let positions: BTreeSet<usize> = array(root, "meshes")
        .iter()
        .flat_map(|mesh| array(mesh, "primitives"))
        .filter_map(|p| p.get("attributes")?.get("POSITION").and_then(as_index))
        .collect();
    let Some(accessors) = root.get_mut("accessors").and_then(Value::as_array_mut) else {
        return;
    };
    for k in positions {
        let Some(accessor) = accessors.get_mut(k).and_then(Value::as_object_mut) else {
            continue;
        };
        let mut filled = false;
        for key in ["min", "max"] {
            if !accessor.contains_key(key) {
                accessor.insert(key.to_owned(), serde_json::json!([0.0, 0.0, 0.0]));
                filled = true;
            }
        }
        if filled {
            warnings.push(format!(
                "POSITION accessor {k} has no min/max (the specification requires them); ignored"
            ));
        }
    }
}

/// Fails on a node that is its own ancestor, or a child index that does not exist.
fn check_node_graph(path: &Path, root: &Value) -> Result<(), LoadError> {
    let nodes = array(root, "nodes");
    let children = |node: usize| -> Vec<Value> {
        nodes[node]
            .get("children")
            .and_then(Value::as_array)
            .cloned()
            .unwrap_or_default()
    };
    // 0: not seen, 1: on the current path, 2: done.
    let mut state = vec![0u8; nodes.len()];
    for start in 0..nodes.len() {
        if state[start] != 0 {
            continue;
        }
        // (node, its children, next child to visit)
        let mut stack: Vec<(usize, Vec<Value>, usize)> = vec![(start, children(start), 0)];
        state[start] = 1;
        while let Some((node, kids, next)) = stack.last_mut() {
            let Some(child) = kids.get(*next) else {
                state[*node] = 2;
                stack.pop();
                continue;
            };
            *next += 1;
            let child = as_index(child)
                .filter(|&c| c < nodes.len())
                .ok_or_else(|| LoadError::Gltf {
                    path: path.to_owned(),
                    reason: format!("nodes[{node}] has a child that is not a node: {child}"),
                })?;
            match state[child] {
                0 => {
                    state[child] = 1;
                    stack.push((child, children(child), 0));
                }
                1 => {
                    let mut cycle: Vec<usize> = stack.iter().map(|(n, _, _)| *n).collect();
                    cycle.push(child);
                    return Err(LoadError::NodeCycle {
                        path: path.to_owned(),
                        node: child,
                        cycle,
                    });
                }
                _ => {}
            }
        }
    }
    Ok(())
}

/// The loaded buffers: data URIs, files, or the GLB BIN chunk.
fn load_buffers(
    path: &Path,
    root: &Value,
    bin: Option<&[u8]>,
    base_dir: &Path,
) -> Result<Vec<Vec<u8>>, LoadError> {
    let mut out = Vec::new();
    for (k, buffer) in array(root, "buffers").iter().enumerate() {
        let length = field_usize(buffer, "byteLength").unwrap_or(0);
        let data = match buffer.get("uri").and_then(Value::as_str) {
            Some(uri) => read_uri(base_dir, uri),
            None if k == 0 => bin
                .map(<[u8]>::to_vec)
                .ok_or_else(|| "no uri and no GLB binary chunk".to_owned()),
            None => Err("no uri (only buffer 0 may use the GLB binary chunk)".to_owned()),
        }
        .map_err(|reason| LoadError::Gltf {
            path: path.to_owned(),
            reason: format!("buffers[{k}]: {reason}"),
        })?;
        if data.len() < length {
            return Err(LoadError::Gltf {
                path: path.to_owned(),
                reason: format!(
                    "buffers[{k}] holds {} bytes, byteLength says {length}",
                    data.len()
                ),
            });
        }
        out.push(data);
    }
    Ok(out)
}

/// What an image reference resolves to.
struct ImageSource {
    name: String,
    bytes: Result<Vec<u8>, String>,
}

fn image_source(root: &Value, buffers: &[Vec<u8>], base_dir: &Path, image: usize) -> ImageSource {
    let object = &array(root, "images")[image];
    let uri = object.get("uri").and_then(Value::as_str);
    let name = object
        .get("name")
        .and_then(Value::as_str)
        .map(str::to_owned)
        .or_else(|| uri.filter(|u| !u.starts_with("data:")).map(percent_decode))
        .unwrap_or_else(|| format!("image {image}"));
    let bytes = match (uri, field_usize(object, "bufferView")) {
        (Some(uri), _) => read_uri(base_dir, uri),
        (None, Some(view)) => {
            let view = &array(root, "bufferViews")[view];
            let buffer = field_usize(view, "buffer").unwrap_or(0);
            let offset = field_usize(view, "byteOffset").unwrap_or(0);
            let length = field_usize(view, "byteLength").unwrap_or(0);
            buffers
                .get(buffer)
                .and_then(|b| b.get(offset..offset + length))
                .map(<[u8]>::to_vec)
                .ok_or_else(|| "buffer view out of range".to_owned())
        }
        (None, None) => Err("no source".to_owned()),
    };
    ImageSource { name, bytes }
}

/// Builds the mesh from a checked, validated document.
struct Builder<'a> {
    path: &'a Path,
    root: &'a Value,
    buffers: &'a [Vec<u8>],
    base_dir: &'a Path,
    mesh: Mesh,
    uvs: Vec<Option<[f32; 2]>>,
    materials: HashMap<Option<usize>, u32>,
    images: HashMap<usize, Option<Texture>>,
    textures_found: BTreeSet<String>,
    textures_missing: BTreeSet<String>,
    warnings: Vec<String>,
}

impl Builder<'_> {
    fn material(&mut self, material: ::gltf::Material<'_>) -> u32 {
        let key = material.index();
        if let Some(&index) = self.materials.get(&key) {
            return index;
        }
        let pbr = material.pbr_metallic_roughness();
        let [r, g, b, _alpha] = pbr.base_color_factor();
        let name = match key {
            None => DEFAULT_MATERIAL_NAME.to_owned(),
            Some(k) => material
                .name()
                .map(str::to_owned)
                .unwrap_or_else(|| format!("material {k}")),
        };
        let base_color = if key.is_none() {
            DEFAULT_BASE_COLOR
        } else {
            [r, g, b].map(|c| {
                if c.is_finite() {
                    c.clamp(0.0, 1.0)
                } else {
                    1.0
                }
            })
        };
        let texture = pbr
            .base_color_texture()
            .and_then(|info| self.texture(info.texture().source().index()));
        self.mesh.materials.push(Material {
            name,
            base_color,
            base_color_texture: texture,
        });
        let index = self.mesh.materials.len() as u32 - 1;
        self.materials.insert(key, index);
        index
    }

    fn texture(&mut self, image: usize) -> Option<Texture> {
        if let Some(t) = self.images.get(&image) {
            return t.clone();
        }
        let source = image_source(self.root, self.buffers, self.base_dir, image);
        let texture = source
            .bytes
            .and_then(|bytes| decode_texture(&source.name, &bytes).map_err(|e| e.to_string()));
        let texture = match texture {
            Ok(t) => {
                self.textures_found.insert(source.name);
                Some(t)
            }
            Err(reason) => {
                self.warnings.push(format!(
                    "image {image} ({}): {reason}; its materials keep their base colour",
                    source.name
                ));
                self.textures_missing.insert(source.name);
                None
            }
        };
        self.images.insert(image, texture.clone());
        texture
    }

    fn primitive(
        &mut self,
        location: &str,
        primitive: &::gltf::Primitive<'_>,
        world: &Matrix4<f64>,
    ) -> Result<(), LoadError> {
        if primitive.mode() != ::gltf::mesh::Mode::Triangles {
            self.warnings.push(format!(
                "{location}: mode {:?} skipped (only triangles are read)",
                primitive.mode()
            ));
            return Ok(());
        }
        let buffers = self.buffers;
        let reader = primitive.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
        let Some(positions) = reader.read_positions() else {
            self.warnings
                .push(format!("{location}: no POSITION attribute; skipped"));
            return Ok(());
        };
        let positions: Vec<[f32; 3]> = positions.collect();
        let count = positions.len();
        let indices: Vec<u32> = match reader.read_indices() {
            Some(i) => i.into_u32().collect(),
            None => (0..u32::try_from(count).unwrap_or(u32::MAX)).collect(),
        };
        if !indices.len().is_multiple_of(3) {
            self.warnings.push(format!(
                "{location}: {} indices, not a multiple of 3; the last {} ignored",
                indices.len(),
                indices.len() % 3
            ));
        }
        if let Some(&bad) = indices.iter().find(|&&i| i as usize >= count) {
            return Err(LoadError::IndexOutOfRange {
                path: self.path.to_owned(),
                location: location.to_owned(),
                what: "vertex",
                index: i64::from(bad),
                count,
            });
        }
        let normals: Option<Vec<[f32; 3]>> = reader
            .read_normals()
            .map(Iterator::collect)
            .filter(|n: &Vec<[f32; 3]>| n.len() == count);
        let material = self.material(primitive.material());
        let tex_coord = primitive
            .material()
            .pbr_metallic_roughness()
            .base_color_texture()
            .map(|info| info.tex_coord())
            .unwrap_or(0);
        let uvs: Option<Vec<[f32; 2]>> = reader
            .read_tex_coords(tex_coord)
            .map(|t| t.into_f32().collect())
            .filter(|t: &Vec<[f32; 2]>| t.len() == count);

        let linear: Matrix3<f64> = world.fixed_view::<3, 3>(0, 0).into_owned();
        let normal_map = linear
            .try_inverse()
            .map(|m| m.transpose())
            .unwrap_or(linear);
        let mirrored = linear.determinant() < 0.0;
        let offset = self.mesh.positions.len();
        let offset_u32 = u32::try_from(offset + count).map_err(|_| LoadError::Gltf {
            path: self.path.to_owned(),
            reason: "more than 2^32 vertices".to_owned(),
        })? - count as u32;
        for (k, p) in positions.iter().enumerate() {
            let q = world * Vector4::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]), 1.0);
            let q = [q.x as f32, q.y as f32, q.z as f32];
            if !q.iter().all(|v| v.is_finite()) && indices.contains(&(k as u32)) {
                return Err(LoadError::NonFiniteVertex {
                    path: self.path.to_owned(),
                    location: format!("{location} vertex {k}"),
                });
            }
            self.mesh.positions.push(q);
        }
        match normals {
            Some(normals) => {
                for n in normals {
                    let m = normal_map
                        * Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]));
                    let m = m.try_normalize(0.0).unwrap_or(m);
                    self.mesh.normals.push([m.x as f32, m.y as f32, m.z as f32]);
                }
            }
            // An impossible normal: the mesh's normals are recomputed.
            None => self
                .mesh
                .normals
                .extend(std::iter::repeat_n([0.0; 3], count)),
        }
        match uvs {
            Some(uvs) => self.uvs.extend(uvs.into_iter().map(Some)),
            None => self.uvs.extend(std::iter::repeat_n(None, count)),
        }
        for t in indices.chunks_exact(3) {
            let mut t = [t[0] + offset_u32, t[1] + offset_u32, t[2] + offset_u32];
            if mirrored {
                t.swap(1, 2);
            }
            self.mesh.triangles.push(t);
            self.mesh.triangle_materials.push(material);
        }
        Ok(())
    }

    fn scene(&mut self, document: &::gltf::Document) -> Result<(), LoadError> {
        let scenes: Vec<::gltf::Scene<'_>> = document.scenes().collect();
        let roots: Vec<::gltf::Node<'_>> =
            match document.default_scene().or(scenes.first().cloned()) {
                Some(scene) => {
                    if scenes.len() > 1 {
                        self.warnings.push(format!(
                            "{} scenes; reading scene {}",
                            scenes.len(),
                            scene.index()
                        ));
                    }
                    scene.nodes().collect()
                }
                None => {
                    let children: BTreeSet<usize> = document
                        .nodes()
                        .flat_map(|n| n.children().map(|c| c.index()).collect::<Vec<_>>())
                        .collect();
                    document
                        .nodes()
                        .filter(|n| !children.contains(&n.index()))
                        .collect()
                }
            };
        let mut stack: Vec<(::gltf::Node<'_>, Matrix4<f64>)> = roots
            .into_iter()
            .rev()
            .map(|n| (n, Matrix4::identity()))
            .collect();
        let mut visits = 0;
        while let Some((node, parent)) = stack.pop() {
            visits += 1;
            if visits > MAX_NODE_VISITS {
                return Err(LoadError::Gltf {
                    path: self.path.to_owned(),
                    reason: format!("the scene has more than {MAX_NODE_VISITS} node instances"),
                });
            }
            let local = node.transform().matrix();
            let local = Matrix4::from_fn(|r, c| f64::from(local[c][r]));
            let world = parent * local;
            if let Some(mesh) = node.mesh() {
                for primitive in mesh.primitives() {
                    let location = format!(
                        "node {} mesh {} primitive {}",
                        node.index(),
                        mesh.index(),
                        primitive.index()
                    );
                    self.primitive(&location, &primitive, &world)?;
                }
            }
            let children: Vec<::gltf::Node<'_>> = node.children().collect();
            stack.extend(children.into_iter().rev().map(|c| (c, world)));
        }
        Ok(())
    }
}

/// Reads a `.gltf` or `.glb` file (see the module docs).
pub fn read_gltf(path: &Path) -> Result<ImportedMesh, LoadError> {
    let bytes = std::fs::read(path).map_err(|error| LoadError::Io {
        path: path.to_owned(),
        error,
    })?;
    let gltf_error = |reason: String| LoadError::Gltf {
        path: path.to_owned(),
        reason,
    };
    let (json_bytes, bin) = if bytes.starts_with(GLB_MAGIC) {
        if bytes.get(4..8) == Some(&1u32.to_le_bytes()) {
            return Err(LoadError::GltfVersion {
                path: path.to_owned(),
                version: "1.0 (binary glTF 1)".to_owned(),
            });
        }
        split_glb(&bytes).map_err(gltf_error)?
    } else {
        (bytes.as_slice(), None)
    };
    let json_bytes = json_bytes
        .strip_prefix(&[0xEF, 0xBB, 0xBF])
        .unwrap_or(json_bytes);
    let mut root: Value =
        serde_json::from_slice(json_bytes).map_err(|e| gltf_error(format!("not JSON: {e}")))?;
    check_json(path, &root)?;
    let mut early_warnings = Vec::new();
    fill_missing_position_bounds(&mut root, &mut early_warnings);
    let base_dir = path.parent().unwrap_or(Path::new(".")).to_owned();
    let buffers = load_buffers(path, &root, bin, &base_dir)?;

    let built = std::panic::catch_unwind(AssertUnwindSafe(|| -> Result<_, LoadError> {
        let json: ::gltf::json::Root = serde_json::from_value(root.clone())
            .map_err(|e| gltf_error(format!("not a glTF document: {e}")))?;
        let document = ::gltf::Document::from_json(json)
            .map_err(|e| gltf_error(format!("validation failed: {e}")))?;
        let mut builder = Builder {
            path,
            root: &root,
            buffers: &buffers,
            base_dir: &base_dir,
            mesh: Mesh::default(),
            uvs: Vec::new(),
            materials: HashMap::new(),
            images: HashMap::new(),
            textures_found: BTreeSet::new(),
            textures_missing: BTreeSet::new(),
            warnings: early_warnings,
        };
        builder.scene(&document)?;
        Ok(builder)
    }))
    .map_err(|payload| LoadError::ReaderPanic {
        path: path.to_owned(),
        format: ModelFormat::from_path(path).unwrap_or(ModelFormat::Gltf),
        message: panic_message(payload.as_ref()),
    })??;

    let Builder {
        mut mesh,
        uvs,
        textures_found,
        textures_missing,
        warnings,
        ..
    } = built;
    if uvs.iter().any(Option::is_some) {
        mesh.uvs = uvs.into_iter().map(|uv| uv.unwrap_or([0.0; 2])).collect();
    }
    if mesh.triangles.is_empty() {
        return Err(LoadError::NoTriangles {
            path: path.to_owned(),
            degenerate: 0,
        });
    }
    Ok(ImportedMesh {
        mesh,
        textures_found: textures_found.into_iter().collect(),
        textures_missing: textures_missing.into_iter().collect(),
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_decodes_known_vectors() {
        assert_eq!(decode_base64("").expect("valid"), b"");
        assert_eq!(decode_base64("Zg==").expect("valid"), b"f");
        assert_eq!(decode_base64("Zm9vYmFy").expect("valid"), b"foobar");
        assert_eq!(decode_base64("Zm9v\nYmE=").expect("valid"), b"fooba");
        assert!(decode_base64("Zm9v*").is_err());
    }

    #[test]
    fn percent_escapes_decode() {
        assert_eq!(percent_decode("my%20model.bin"), "my model.bin");
        assert_eq!(percent_decode("100%"), "100%");
    }

    #[test]
    fn node_cycles_are_found_with_their_path() {
        let root: Value = serde_json::json!({
            "asset": {"version": "2.0"},
            "nodes": [{"children": [1]}, {"children": [2]}, {"children": [0]}]
        });
        match check_json(Path::new("c.gltf"), &root) {
            Err(LoadError::NodeCycle { node, cycle, .. }) => {
                assert_eq!(node, 0);
                assert_eq!(cycle, vec![0, 1, 2, 0]);
            }
            other => panic!("expected a node cycle, got {other:?}"),
        }
        // A node shared by two parents is not a cycle.
        let root: Value = serde_json::json!({
            "asset": {"version": "2.0"},
            "nodes": [{"children": [2]}, {"children": [2]}, {}]
        });
        assert!(check_json(Path::new("d.gltf"), &root).is_ok());
    }
}
