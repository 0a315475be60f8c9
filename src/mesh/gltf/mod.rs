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
//! A buffer or image URI naming a file is read only when it is a regular file inside the
//! glTF's folder (no absolute paths, no `..` or symlink out of it, no FIFO or device), of at
//! most `files::MAX_INPUT_FILE_BYTES`; anything else is an error naming the buffer (a warning
//! for an image).
//!
//! The scene is the file's `scene`, else scene 0, else every root node. Each node's mesh is
//! placed by the product of the transforms from the root (mirroring transforms flip the
//! winding). Primitives in modes other than triangles, or without positions, are skipped
//! with a warning. A primitive's colour is its material's `baseColorFactor` (linear RGB, alpha
//! dropped) times its `baseColorTexture`; an image that cannot be loaded is a warning and the
//! material keeps its factor. Units are metres and axes glTF's (+y up, front +z), which are
//! synth's.
//!
//! Split: `check` (the checks before the crate sees the file), `build` (the mesh from the
//! validated document), this file (the container, buffers and URIs, and [`read_gltf`]).

mod build;
mod check;

use std::collections::{BTreeSet, HashMap};
use std::panic::AssertUnwindSafe;
use std::path::Path;

use serde_json::Value;

use crate::mesh::Mesh;
use crate::mesh::files::{self, MAX_INPUT_FILE_BYTES};
use crate::mesh::import::{ImportedMesh, LoadError, ModelFormat, panic_message};
use build::Builder;
pub use build::{DEFAULT_BASE_COLOR, DEFAULT_MATERIAL_NAME, MAX_NODE_VISITS};
use check::{array, check_json, field_usize, fill_missing_position_bounds};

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
        return Err(format!(
            "URI scheme of {:?} is not supported",
            files::excerpt(uri)
        ));
    }
    let relative = uri.strip_prefix("file://").unwrap_or(uri);
    let path = base_dir.join(percent_decode(relative));
    files::read_confined(&path, Some(base_dir), MAX_INPUT_FILE_BYTES)
        .map_err(|e| format!("{}: {e}", files::excerpt(&path.display().to_string())))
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

/// Reads a `.gltf` or `.glb` file (see the module docs); the file itself only when it is a
/// regular file inside `root` (when given).
pub fn read_gltf(path: &Path, root: Option<&Path>) -> Result<ImportedMesh, LoadError> {
    let bytes = files::read_confined(path, root, MAX_INPUT_FILE_BYTES).map_err(|problem| {
        LoadError::File {
            path: path.to_owned(),
            problem,
        }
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
    ImportedMesh::from_reader(path, mesh, textures_found, textures_missing, warnings, 0)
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
}
