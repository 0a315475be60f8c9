//! The checks a glTF document passes before the `gltf` crate sees it, because the crate
//! assumes a valid file in places and panics on some invalid ones: the version must be 2.x
//! (glTF 1.0 is rejected), required extensions are rejected (Draco, mesh quantization and
//! meshopt with a hint), every image needs a `uri` or a `bufferView`, the node graph must be
//! acyclic, every accessor and material a primitive names must exist, and every buffer view
//! and accessor must lie inside its buffer. Also the repair of POSITION accessors without
//! bounds, and the small JSON helpers the reader shares.

use std::collections::BTreeSet;
use std::path::Path;

use serde_json::Value;

use crate::mesh::import::LoadError;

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

pub(super) fn as_index(value: &Value) -> Option<usize> {
    value.as_u64().and_then(|v| usize::try_from(v).ok())
}

pub(super) fn array<'a>(root: &'a Value, key: &str) -> &'a [Value] {
    root.get(key)
        .and_then(Value::as_array)
        .map(Vec::as_slice)
        .unwrap_or(&[])
}

pub(super) fn field_usize(object: &Value, key: &str) -> Option<usize> {
    object.get(key).and_then(as_index)
}

/// Bytes per component of an accessor component type.
pub(super) fn component_bytes(component_type: u64) -> Option<usize> {
    match component_type {
        5120 | 5121 => Some(1),
        5122 | 5123 => Some(2),
        5125 | 5126 => Some(4),
        _ => None,
    }
}

/// Components of an accessor type.
pub(super) fn type_components(kind: &str) -> Option<usize> {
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
pub(super) fn check_json(path: &Path, root: &Value) -> Result<(), LoadError> {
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
pub(super) fn fill_missing_position_bounds(root: &mut Value, warnings: &mut Vec<String>) {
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

#[cfg(test)]
mod tests {
    use super::*;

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
