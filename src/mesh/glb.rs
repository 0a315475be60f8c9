//! glTF 2.0 binary (`.glb`) writing: one mesh in one scene node, for any glTF viewer.
//!
//! Layout: a 12-byte header, a JSON chunk padded with spaces and a BIN chunk padded with
//! zeros, both to 4 bytes. The BIN chunk holds all positions (f32 VEC3, with the min/max the
//! specification requires), all normals (f32 VEC3), then the u32 indices of one triangle
//! primitive per material that has triangles. Materials are metallic-roughness with
//! `baseColorFactor` = the linear base colour. glTF's axes are synth's object frame (+y up,
//! the asset's front towards +z, metres), so coordinates are written unchanged.

use std::fs;
use std::io::{self, Write as _};
use std::path::{Path, PathBuf};

use serde_json::json;

use super::{Mesh, MeshError};

/// `glTF` in little-endian ASCII: the GLB magic.
const GLB_MAGIC: u32 = 0x4654_6c67;
/// GLB container version.
const GLB_VERSION: u32 = 2;
/// Chunk type of the JSON chunk (`JSON`).
const CHUNK_JSON: u32 = 0x4e4f_534a;
/// Chunk type of the binary chunk (`BIN\0`).
const CHUNK_BIN: u32 = 0x004e_4942;
/// Bytes of the GLB header and of a chunk header.
const GLB_HEADER_BYTES: usize = 12;
/// Bytes of a chunk header.
const CHUNK_HEADER_BYTES: usize = 8;
/// glTF component type FLOAT.
const COMPONENT_F32: u32 = 5126;
/// glTF component type UNSIGNED_INT.
const COMPONENT_U32: u32 = 5125;
/// Buffer view target ARRAY_BUFFER (vertex attributes).
const TARGET_ARRAY_BUFFER: u32 = 34962;
/// Buffer view target ELEMENT_ARRAY_BUFFER (indices).
const TARGET_ELEMENT_ARRAY_BUFFER: u32 = 34963;
/// Primitive mode TRIANGLES.
const MODE_TRIANGLES: u32 = 4;

/// Why a GLB could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GlbError {
    /// The mesh is not valid.
    #[error("cannot write {path}: {source}")]
    InvalidMesh {
        /// The file that was to be written.
        path: PathBuf,
        /// What is wrong with the mesh.
        source: MeshError,
    },
    /// The file would exceed the 4 GiB a GLB can address.
    #[error("cannot write {path}: {bytes} bytes exceed the GLB limit of 4 GiB")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size.
        bytes: u64,
    },
    /// The file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
}

/// Why GLB bytes could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GlbBuildError {
    /// The mesh is not valid.
    #[error(transparent)]
    InvalidMesh(#[from] MeshError),
    /// The result would exceed the 4 GiB a GLB can address.
    #[error("{bytes} bytes exceed the GLB limit of 4 GiB")]
    TooLarge {
        /// The size it would have.
        bytes: u64,
    },
}

/// Names and metadata written with a mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GlbMetadata {
    /// Name of the scene node (e.g. the model id).
    pub node_name: String,
    /// Name of the mesh (e.g. the model's variant).
    pub mesh_name: String,
    /// JSON stored as the node's `extras` (e.g. seed and parameters), if any.
    pub extras: Option<serde_json::Value>,
}

fn pad_to_4(bytes: &mut Vec<u8>, fill: u8) {
    while !bytes.len().is_multiple_of(4) {
        bytes.push(fill);
    }
}

/// The GLB file contents of `mesh`, named and annotated by `metadata`.
pub fn glb_bytes(mesh: &Mesh, metadata: &GlbMetadata) -> Result<Vec<u8>, GlbBuildError> {
    mesh.validate()?;
    let vertex_count = mesh.positions.len();

    let mut bin: Vec<u8> = Vec::new();
    for p in &mesh.positions {
        bin.extend(p.iter().flat_map(|c| c.to_le_bytes()));
    }
    let normals_offset = bin.len();
    for n in &mesh.normals {
        bin.extend(n.iter().flat_map(|c| c.to_le_bytes()));
    }
    let indices_offset = bin.len();

    let mut min = [f32::INFINITY; 3];
    let mut max = [f32::NEG_INFINITY; 3];
    for p in &mesh.positions {
        for a in 0..3 {
            min[a] = min[a].min(p[a]);
            max[a] = max[a].max(p[a]);
        }
    }

    let mut accessors = vec![
        json!({
            "bufferView": 0, "componentType": COMPONENT_F32, "count": vertex_count,
            "type": "VEC3", "min": min, "max": max,
        }),
        json!({
            "bufferView": 1, "componentType": COMPONENT_F32, "count": vertex_count,
            "type": "VEC3",
        }),
    ];
    let mut primitives = Vec::new();
    for material in 0..mesh.materials.len() {
        let start = bin.len() - indices_offset;
        let mut count = 0usize;
        for (t, &m) in mesh.triangles.iter().zip(&mesh.triangle_materials) {
            if m as usize == material {
                bin.extend(t.iter().flat_map(|i| i.to_le_bytes()));
                count += 3;
            }
        }
        if count == 0 {
            continue;
        }
        primitives.push(json!({
            "attributes": { "POSITION": 0, "NORMAL": 1 },
            "indices": accessors.len(),
            "material": material,
            "mode": MODE_TRIANGLES,
        }));
        accessors.push(json!({
            "bufferView": 2, "byteOffset": start, "componentType": COMPONENT_U32,
            "count": count, "type": "SCALAR",
        }));
    }
    let bin_len = bin.len();

    let materials: Vec<_> = mesh
        .materials
        .iter()
        .map(|m| {
            let [r, g, b] = m.base_color;
            json!({
                "name": m.name,
                "pbrMetallicRoughness": {
                    "baseColorFactor": [r, g, b, 1.0f32],
                    "metallicFactor": m.metallic,
                    "roughnessFactor": m.roughness,
                },
            })
        })
        .collect();
    let mut node = json!({ "mesh": 0, "name": metadata.node_name });
    if let (Some(extras), Some(object)) = (&metadata.extras, node.as_object_mut()) {
        object.insert("extras".to_owned(), extras.clone());
    }
    let document = json!({
        "asset": { "version": "2.0", "generator": concat!("synth ", env!("CARGO_PKG_VERSION")) },
        "scene": 0,
        "scenes": [ { "nodes": [0] } ],
        "nodes": [ node ],
        "meshes": [ { "name": metadata.mesh_name, "primitives": primitives } ],
        "materials": materials,
        "accessors": accessors,
        "bufferViews": [
            { "buffer": 0, "byteOffset": 0, "byteLength": normals_offset,
              "byteStride": 12, "target": TARGET_ARRAY_BUFFER },
            { "buffer": 0, "byteOffset": normals_offset,
              "byteLength": indices_offset - normals_offset,
              "byteStride": 12, "target": TARGET_ARRAY_BUFFER },
            { "buffer": 0, "byteOffset": indices_offset, "byteLength": bin_len - indices_offset,
              "target": TARGET_ELEMENT_ARRAY_BUFFER },
        ],
        "buffers": [ { "byteLength": bin_len } ],
    });
    let mut json_bytes = document.to_string().into_bytes();
    pad_to_4(&mut json_bytes, b' ');
    pad_to_4(&mut bin, 0);

    let total = GLB_HEADER_BYTES + 2 * CHUNK_HEADER_BYTES + json_bytes.len() + bin.len();
    let too_large = || GlbBuildError::TooLarge {
        bytes: total as u64,
    };
    let total_u32 = u32::try_from(total).map_err(|_| too_large())?;
    let json_len = u32::try_from(json_bytes.len()).map_err(|_| too_large())?;
    let bin_chunk_len = u32::try_from(bin.len()).map_err(|_| too_large())?;

    let mut out = Vec::with_capacity(total);
    for word in [GLB_MAGIC, GLB_VERSION, total_u32, json_len, CHUNK_JSON] {
        out.extend(word.to_le_bytes());
    }
    out.extend(json_bytes);
    for word in [bin_chunk_len, CHUNK_BIN] {
        out.extend(word.to_le_bytes());
    }
    out.extend(bin);
    Ok(out)
}

/// Writes `mesh` as a GLB file, named and annotated by `metadata`. Returns the bytes written.
pub fn write_glb(mesh: &Mesh, path: &Path, metadata: &GlbMetadata) -> Result<u64, GlbError> {
    let bytes = glb_bytes(mesh, metadata).map_err(|e| match e {
        GlbBuildError::InvalidMesh(source) => GlbError::InvalidMesh {
            path: path.to_owned(),
            source,
        },
        GlbBuildError::TooLarge { bytes } => GlbError::TooLarge {
            path: path.to_owned(),
            bytes,
        },
    })?;
    fs::File::create(path)
        .and_then(|mut f| f.write_all(&bytes))
        .map_err(|source| GlbError::Io {
            path: path.to_owned(),
            source,
        })?;
    Ok(bytes.len() as u64)
}
