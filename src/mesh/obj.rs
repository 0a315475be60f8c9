//! Wavefront OBJ with an MTL material library: writing meshes so that any viewer opens them.
//!
//! The OBJ holds `v` (metres, the canonical object frame: +y up, front towards +z), `vn` (one
//! normal per position, same index), one `usemtl` group per material and `f v//vn` triangles,
//! counter-clockwise from outside as OBJ expects. The MTL gives each material its diffuse
//! colour as `Kd`, in linear RGB. Material names are written with whitespace replaced by `_`,
//! since most OBJ readers end a name at the first space. Coordinates are written in the
//! shortest form that reads back to the same f32.

use std::fmt::Write as _;
use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use super::{Mesh, MeshError};

/// Why an OBJ could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ObjError {
    /// The mesh is not valid.
    #[error("cannot write {path}: {source}")]
    InvalidMesh {
        /// The file that was to be written.
        path: PathBuf,
        /// What is wrong with the mesh.
        source: MeshError,
    },
    /// A file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
}

/// The two files an OBJ export consists of.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ObjFiles {
    /// The `.obj` file.
    pub obj: PathBuf,
    /// The `.mtl` file next to it.
    pub mtl: PathBuf,
    /// Bytes written to both.
    pub bytes: u64,
}

/// A material name as OBJ and MTL can carry it: whitespace becomes `_`, an empty name
/// becomes `material`.
pub fn obj_material_name(name: &str) -> String {
    let cleaned: String = name
        .trim()
        .chars()
        .map(|c| if c.is_whitespace() { '_' } else { c })
        .collect();
    if cleaned.is_empty() {
        "material".to_owned()
    } else {
        cleaned
    }
}

/// The OBJ and MTL text of `mesh`. The OBJ names its library `mtl_file_name` and its object
/// `object_name`; each line of `comment` becomes a `#` line at the top of both files.
pub fn obj_text(
    mesh: &Mesh,
    object_name: &str,
    mtl_file_name: &str,
    comment: &str,
) -> Result<(String, String), MeshError> {
    mesh.validate()?;
    let header: String = comment.lines().map(|l| format!("# {l}\n")).collect();

    // Unique names: a repeated name gets a numeric suffix.
    let mut names: Vec<String> = Vec::with_capacity(mesh.materials.len());
    for m in &mesh.materials {
        let base = obj_material_name(&m.name);
        let mut name = base.clone();
        let mut k = 1;
        while names.contains(&name) {
            k += 1;
            name = format!("{base}_{k}");
        }
        names.push(name);
    }

    let mut mtl = header.clone();
    for (m, name) in mesh.materials.iter().zip(&names) {
        let [r, g, b] = m.base_color;
        // Writing into a String cannot fail.
        let _ = write!(
            mtl,
            "\nnewmtl {name}\nKa 0 0 0\nKd {r} {g} {b}\nKs 0 0 0\nNs 10\nd 1\nillum 1\n"
        );
    }

    let mut obj = header;
    let _ = write!(
        obj,
        "mtllib {mtl_file_name}\no {}\n",
        obj_material_name(object_name)
    );
    for [x, y, z] in &mesh.positions {
        let _ = writeln!(obj, "v {x} {y} {z}");
    }
    for [x, y, z] in &mesh.normals {
        let _ = writeln!(obj, "vn {x} {y} {z}");
    }
    for (material, name) in names.iter().enumerate() {
        let mut group = mesh
            .triangles
            .iter()
            .zip(&mesh.triangle_materials)
            .filter(|&(_, &m)| m as usize == material)
            .map(|(t, _)| t)
            .peekable();
        if group.peek().is_none() {
            continue;
        }
        let _ = writeln!(obj, "usemtl {name}");
        for t in group {
            let [a, b, c] = t.map(|i| u64::from(i) + 1);
            let _ = writeln!(obj, "f {a}//{a} {b}//{b} {c}//{c}");
        }
    }
    Ok((obj, mtl))
}

/// Writes `mesh` to `obj_path` and its materials to the `.mtl` file of the same stem next to
/// it; `comment` lines head both files.
pub fn write_obj(mesh: &Mesh, obj_path: &Path, comment: &str) -> Result<ObjFiles, ObjError> {
    let mtl_path = obj_path.with_extension("mtl");
    let mtl_file_name = mtl_path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "materials.mtl".to_owned());
    let object_name = obj_path
        .file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "object".to_owned());
    let (obj, mtl) = obj_text(mesh, &object_name, &mtl_file_name, comment).map_err(|source| {
        ObjError::InvalidMesh {
            path: obj_path.to_owned(),
            source,
        }
    })?;
    for (path, text) in [(obj_path, &obj), (mtl_path.as_path(), &mtl)] {
        fs::File::create(path)
            .and_then(|mut f| f.write_all(text.as_bytes()))
            .map_err(|source| ObjError::Io {
                path: path.to_owned(),
                source,
            })?;
    }
    Ok(ObjFiles {
        obj: obj_path.to_owned(),
        mtl: mtl_path,
        bytes: (obj.len() + mtl.len()) as u64,
    })
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;
    use std::io::BufReader;

    use super::*;
    use crate::category::Category;
    use crate::procedural;

    /// Largest allowed difference of a position after the round trip, metres.
    const POSITION_TOLERANCE_M: f32 = 1e-6;

    fn read_back(obj: &str, mtl: &str) -> (Vec<tobj::Model>, Vec<tobj::Material>) {
        let options = tobj::LoadOptions {
            single_index: true,
            triangulate: false,
            ..Default::default()
        };
        let (models, materials) =
            tobj::load_obj_buf(&mut BufReader::new(obj.as_bytes()), &options, |_| {
                tobj::load_mtl_buf(&mut BufReader::new(mtl.as_bytes()))
            })
            .expect("tobj reads the OBJ");
        (models, materials.expect("tobj reads the MTL"))
    }

    #[test]
    fn procedural_models_read_back_through_tobj() {
        for category in Category::ALL {
            for seed in 0..3 {
                let model = procedural::generate(category, seed);
                let mesh = &model.mesh;
                let (obj, mtl) = obj_text(mesh, "m", "m.mtl", &model.variant).expect("valid mesh");
                let (models, materials) = read_back(&obj, &mtl);

                let names: Vec<String> = mesh
                    .materials
                    .iter()
                    .map(|m| obj_material_name(&m.name))
                    .collect();
                assert_eq!(
                    materials.iter().map(|m| m.name.clone()).collect::<Vec<_>>(),
                    names
                );
                for (m, read) in mesh.materials.iter().zip(&materials) {
                    assert_eq!(read.diffuse, Some(m.base_color), "Kd of {}", m.name);
                }

                // tobj splits the object by material; each piece holds that material's
                // triangles in the original order.
                let total: usize = models.iter().map(|m| m.mesh.indices.len() / 3).sum();
                assert_eq!(total, mesh.triangle_count(), "{}", model.variant);
                let mut by_material: HashMap<usize, Vec<[u32; 3]>> = HashMap::new();
                for (t, &m) in mesh.triangles.iter().zip(&mesh.triangle_materials) {
                    by_material.entry(m as usize).or_default().push(*t);
                }
                for piece in &models {
                    let material = piece.mesh.material_id.expect("every face has a material");
                    let expected = &by_material[&material];
                    let read = &piece.mesh;
                    assert_eq!(read.indices.len(), expected.len() * 3);
                    for (k, t) in expected.iter().enumerate() {
                        for (corner, &original) in t.iter().enumerate() {
                            let i = read.indices[3 * k + corner] as usize;
                            let p = &read.positions[3 * i..3 * i + 3];
                            let n = &read.normals[3 * i..3 * i + 3];
                            let original = original as usize;
                            for a in 0..3 {
                                let dp = (p[a] - mesh.positions[original][a]).abs();
                                assert!(dp <= POSITION_TOLERANCE_M, "position off by {dp}");
                                assert_eq!(n[a], mesh.normals[original][a]);
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn names_with_spaces_and_duplicates_stay_distinct() {
        let mut mesh = procedural::generate(Category::Sofa, 0).mesh;
        mesh.materials[0].name = "seat cushion".into();
        mesh.materials[1].name = "seat_cushion".into();
        let (_, mtl) = obj_text(&mesh, "m", "m.mtl", "").expect("valid mesh");
        assert!(mtl.contains("newmtl seat_cushion\n"));
        assert!(mtl.contains("newmtl seat_cushion_2\n"));
    }

    #[test]
    fn an_invalid_mesh_is_refused_with_the_file_name() {
        let mut mesh = procedural::generate(Category::Chair, 0).mesh;
        mesh.normals.pop();
        let err = write_obj(&mesh, Path::new("/nonexistent/x.obj"), "").expect_err("invalid");
        assert!(matches!(err, ObjError::InvalidMesh { .. }));
        assert!(err.to_string().contains("x.obj"), "{err}");
    }
}
