//! Writing meshes as Wavefront OBJ + MTL so that any viewer opens them ([`write_obj`]).
//!
//! The OBJ holds `v` (metres, the canonical object frame: +y up, front towards +z), `vn` (one
//! normal per position, same index), one `usemtl` group per material and `f v//vn` triangles,
//! counter-clockwise from outside as OBJ expects. The MTL gives each material its diffuse
//! colour as `Kd`, in linear RGB. Material names are written with whitespace replaced by `_`,
//! since most OBJ readers end a name at the first space. Coordinates are written in the
//! shortest form that reads back to the same f32. A mesh with textured materials (and UVs)
//! also gets `vt` lines (OBJ's v points up: `1 - v` of the mesh's), `f v/vt/vn` triangles,
//! `map_Kd` in the MTL, and each distinct texture as a PNG next to the MTL, named
//! `<stem>-texture<k>.png` in order of first use.

use std::fmt::Write as _;
use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::mesh::{Mesh, MeshError, Texture};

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
    /// The texture PNGs next to them, in order of first use.
    pub textures: Vec<PathBuf>,
    /// Bytes written to all of them.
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
    obj_text_with_textures(mesh, object_name, mtl_file_name, &[], comment)
}

/// The distinct textures of `mesh`'s materials in order of first use, and for each material
/// the index of its texture in that list. Materials share a texture when they hold the same
/// decoded image.
pub fn distinct_textures(mesh: &Mesh) -> (Vec<&Texture>, Vec<Option<usize>>) {
    let mut distinct: Vec<&Texture> = Vec::new();
    let per_material = mesh
        .materials
        .iter()
        .map(|m| {
            let texture = m.base_color_texture.as_ref()?;
            let k = distinct
                .iter()
                .position(|t| Arc::ptr_eq(&t.image, &texture.image))
                .unwrap_or_else(|| {
                    distinct.push(texture);
                    distinct.len() - 1
                });
            Some(k)
        })
        .collect();
    (distinct, per_material)
}

/// The file name of texture `k` of the OBJ whose stem is `stem`.
pub fn texture_file_name(stem: &str, k: usize) -> String {
    format!("{stem}-texture{k}.png")
}

/// [`obj_text`] with `map_Kd` references: `material_textures[m]` is the texture file of
/// material `m` (missing or `None`: untextured). Texture coordinates are written when the mesh
/// has UVs and some material is textured.
pub fn obj_text_with_textures(
    mesh: &Mesh,
    object_name: &str,
    mtl_file_name: &str,
    material_textures: &[Option<String>],
    comment: &str,
) -> Result<(String, String), MeshError> {
    mesh.validate()?;
    let textured = !mesh.uvs.is_empty() && material_textures.iter().any(Option::is_some);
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
    for (k, (m, name)) in mesh.materials.iter().zip(&names).enumerate() {
        let [r, g, b] = m.base_color;
        // Metallic and roughness as the PBR extension writes them (`Pm`, `Pr`, which synth's
        // reader takes as written), and for Phong-era readers `Ks` (the base colour for a
        // metal, none for a dielectric) with the exponent whose lobe matches the roughness
        // (`Ns = 2 / roughness^2 - 2`, the inverse of the reader's mapping).
        let (metallic, roughness) = (m.metallic.clamp(0.0, 1.0), m.roughness.clamp(0.0, 1.0));
        let [sr, sg, sb] = if metallic >= 0.5 {
            m.base_color
        } else {
            [0.0; 3]
        };
        let ns = (2.0 / roughness.max(0.01).powi(2) - 2.0).max(0.0);
        // Writing into a String cannot fail.
        let _ = write!(
            mtl,
            "\nnewmtl {name}\nKa 0 0 0\nKd {r} {g} {b}\nKs {sr} {sg} {sb}\nNs {ns}\nd 1\nillum 2\nPm {metallic}\nPr {roughness}\n"
        );
        if textured && let Some(Some(file)) = material_textures.get(k) {
            let _ = writeln!(mtl, "map_Kd {file}");
        }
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
    if textured {
        for [u, v] in &mesh.uvs {
            let _ = writeln!(obj, "vt {u} {}", 1.0 - v);
        }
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
            if textured {
                let _ = writeln!(obj, "f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}");
            } else {
                let _ = writeln!(obj, "f {a}//{a} {b}//{b} {c}//{c}");
            }
        }
    }
    Ok((obj, mtl))
}

/// Writes `mesh` to `obj_path`, its materials to the `.mtl` file of the same stem next to it
/// and its textures (if any, and the mesh has UVs) as PNGs beside them; `comment` lines head
/// the OBJ and MTL files.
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
    let (distinct, per_material) = if mesh.uvs.is_empty() {
        (Vec::new(), Vec::new())
    } else {
        distinct_textures(mesh)
    };
    let texture_names: Vec<String> = (0..distinct.len())
        .map(|k| texture_file_name(&object_name, k))
        .collect();
    let material_textures: Vec<Option<String>> = per_material
        .iter()
        .map(|k| k.map(|k| texture_names[k].clone()))
        .collect();
    let (obj, mtl) = obj_text_with_textures(
        mesh,
        &object_name,
        &mtl_file_name,
        &material_textures,
        comment,
    )
    .map_err(|source| ObjError::InvalidMesh {
        path: obj_path.to_owned(),
        source,
    })?;
    let dir = obj_path.parent().unwrap_or(Path::new("."));
    let mut files: Vec<(PathBuf, Vec<u8>)> = Vec::with_capacity(2 + distinct.len());
    for (texture, name) in distinct.iter().zip(&texture_names) {
        let path = dir.join(name);
        let mut png = Vec::new();
        texture
            .image
            .write_to(&mut io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| ObjError::Io {
                path: path.clone(),
                source: io::Error::other(e.to_string()),
            })?;
        files.push((path, png));
    }
    let textures: Vec<PathBuf> = files.iter().map(|(p, _)| p.clone()).collect();
    files.push((mtl_path.clone(), mtl.into_bytes()));
    files.push((obj_path.to_owned(), obj.into_bytes()));
    let mut bytes = 0;
    for (path, data) in &files {
        fs::File::create(path)
            .and_then(|mut f| f.write_all(data))
            .map_err(|source| ObjError::Io {
                path: path.clone(),
                source,
            })?;
        bytes += data.len() as u64;
    }
    Ok(ObjFiles {
        obj: obj_path.to_owned(),
        mtl: mtl_path,
        textures,
        bytes,
    })
}
