//! Wavefront OBJ with an MTL material library: reading real models ([`read_obj`], through
//! tobj, tolerant of the encodings and broken references real files have) and writing meshes
//! so that any viewer opens them ([`write_obj`]).
//!
//! Writing:
//! The OBJ holds `v` (metres, the canonical object frame: +y up, front towards +z), `vn` (one
//! normal per position, same index), one `usemtl` group per material and `f v//vn` triangles,
//! counter-clockwise from outside as OBJ expects. The MTL gives each material its diffuse
//! colour as `Kd`, in linear RGB. Material names are written with whitespace replaced by `_`,
//! since most OBJ readers end a name at the first space. Coordinates are written in the
//! shortest form that reads back to the same f32. A mesh with textured materials (and UVs)
//! also gets `vt` lines (OBJ's v points up: `1 - v` of the mesh's), `f v/vt/vn` triangles,
//! `map_Kd` in the MTL, and each distinct texture as a PNG next to the MTL, named
//! `<stem>-texture<k>.png` in order of first use.

use std::cell::RefCell;
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::fs;
use std::io::{self, Write};
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::library::{ImportedMesh, LoadError, ModelFormat, panic_message};
use super::texture::{TextureCache, resolve_texture_path};
use super::{Material, Mesh, MeshError, Texture};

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
        // Writing into a String cannot fail.
        let _ = write!(
            mtl,
            "\nnewmtl {name}\nKa 0 0 0\nKd {r} {g} {b}\nKs 0 0 0\nNs 10\nd 1\nillum 1\n"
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

/// Diffuse colour of materials an OBJ does not define (no MTL, a broken MTL, an unknown
/// `usemtl` name, or a `Kd` of 0 0 0 beside a texture that is missing), linear RGB.
pub const FALLBACK_BASE_COLOR: [f32; 3] = [0.5, 0.5, 0.5];

/// Name of the material given to faces without a usable one.
pub const FALLBACK_MATERIAL_NAME: &str = "fallback-grey";

/// A UTF-16 text without a byte-order mark is recognised when at least this fraction of its
/// high bytes are zero (ASCII text in UTF-16).
const UTF16_ZERO_FRACTION: f64 = 0.4;

/// How [`decode_text`] read a file's bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum TextEncoding {
    /// UTF-8 (with or without a byte-order mark).
    Utf8,
    /// UTF-16, little-endian.
    Utf16Le,
    /// UTF-16, big-endian.
    Utf16Be,
    /// Bytes that are not UTF-8, read as ISO 8859-1 (Latin-1).
    Latin1,
}

impl std::fmt::Display for TextEncoding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            TextEncoding::Utf8 => "UTF-8",
            TextEncoding::Utf16Le => "UTF-16LE",
            TextEncoding::Utf16Be => "UTF-16BE",
            TextEncoding::Latin1 => "Latin-1",
        })
    }
}

/// Decodes the bytes of an OBJ or MTL file: a UTF-8 or UTF-16 byte-order mark decides; then
/// UTF-16 is recognised by its zero high bytes; then valid UTF-8 is UTF-8; anything else is
/// read as Latin-1 (every byte a code point), which cannot fail.
pub fn decode_text(bytes: &[u8]) -> (String, TextEncoding) {
    fn utf16(bytes: &[u8], little_endian: bool) -> String {
        let units: Vec<u16> = bytes
            .chunks_exact(2)
            .map(|c| {
                if little_endian {
                    u16::from_le_bytes([c[0], c[1]])
                } else {
                    u16::from_be_bytes([c[0], c[1]])
                }
            })
            .collect();
        String::from_utf16_lossy(&units)
    }
    fn utf8_or_latin1(bytes: &[u8]) -> (String, TextEncoding) {
        match std::str::from_utf8(bytes) {
            Ok(text) => (text.to_owned(), TextEncoding::Utf8),
            Err(_) => (
                bytes.iter().map(|&b| char::from(b)).collect(),
                TextEncoding::Latin1,
            ),
        }
    }
    if let Some(rest) = bytes.strip_prefix(&[0xEF, 0xBB, 0xBF]) {
        return utf8_or_latin1(rest);
    }
    if let Some(rest) = bytes.strip_prefix(&[0xFF, 0xFE]) {
        return (utf16(rest, true), TextEncoding::Utf16Le);
    }
    if let Some(rest) = bytes.strip_prefix(&[0xFE, 0xFF]) {
        return (utf16(rest, false), TextEncoding::Utf16Be);
    }
    if bytes.len() >= 4 && bytes.len().is_multiple_of(2) {
        let pairs = (bytes.len() / 2) as f64;
        let odd_zero = bytes.iter().skip(1).step_by(2).filter(|&&b| b == 0).count() as f64;
        let even_zero = bytes.iter().step_by(2).filter(|&&b| b == 0).count() as f64;
        if odd_zero / pairs >= UTF16_ZERO_FRACTION && even_zero == 0.0 {
            return (utf16(bytes, true), TextEncoding::Utf16Le);
        }
        if even_zero / pairs >= UTF16_ZERO_FRACTION && odd_zero == 0.0 {
            return (utf16(bytes, false), TextEncoding::Utf16Be);
        }
    }
    utf8_or_latin1(bytes)
}

/// Reads a text file through [`decode_text`], noting a non-UTF-8 encoding in `warnings`.
fn read_text(path: &Path, warnings: &mut Vec<String>) -> io::Result<String> {
    let bytes = fs::read(path)?;
    let (text, encoding) = decode_text(&bytes);
    if encoding != TextEncoding::Utf8 {
        warnings.push(format!(
            "{} is not UTF-8; read as {encoding}",
            path.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        ));
    }
    Ok(text)
}

/// A face index that cannot be resolved, found by [`check_face_indices`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BadFaceIndex {
    /// 1-based line number.
    pub line: usize,
    /// `vertex`, `texture coordinate` or `normal`.
    pub what: &'static str,
    /// The index as written.
    pub index: i64,
    /// How many of them the file defines before that line.
    pub count: usize,
}

/// Finds the first `f` (or `l`, `p`) element whose index is zero or refers beyond the
/// vertices, texture coordinates or normals defined so far (negative indices count back).
pub fn check_face_indices(text: &str) -> Option<BadFaceIndex> {
    const WHAT: [&str; 3] = ["vertex", "texture coordinate", "normal"];
    let mut counts = [0usize; 3];
    for (n, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => counts[0] += 1,
            Some("vt") => counts[1] += 1,
            Some("vn") => counts[2] += 1,
            Some("f" | "l" | "p") => {
                for word in words {
                    for (slot, part) in word.split('/').enumerate().take(3) {
                        if part.is_empty() {
                            continue;
                        }
                        // Unparsable indices are the parser's to report.
                        let Ok(index) = part.parse::<i64>() else {
                            continue;
                        };
                        let count = counts[slot];
                        let resolved = if index < 0 {
                            count as i64 + index
                        } else {
                            index - 1
                        };
                        if index == 0 || resolved < 0 || resolved >= count as i64 {
                            return Some(BadFaceIndex {
                                line: n + 1,
                                what: WHAT[slot],
                                index,
                                count,
                            });
                        }
                    }
                }
            }
            _ => {}
        }
    }
    None
}

/// The 1-based line of the first `v` line with a NaN or infinite coordinate.
fn first_non_finite_vertex_line(text: &str) -> Option<usize> {
    text.lines().enumerate().find_map(|(n, line)| {
        let mut words = line.split_whitespace();
        (words.next() == Some("v")
            && words
                .take(3)
                .any(|w| w.parse::<f32>().is_ok_and(|v| !v.is_finite())))
        .then_some(n + 1)
    })
}

/// The texture file of a `map_Kd` value: options such as `-s 1 1 1` or `-bm 0.5` dropped.
fn map_file_name(value: &str) -> &str {
    let mut rest = value.trim();
    while rest.starts_with('-') {
        let mut parts = rest.splitn(2, char::is_whitespace);
        let _option = parts.next();
        rest = parts.next().unwrap_or("").trim_start();
        // The option's arguments: numbers, or on/off.
        loop {
            let mut parts = rest.splitn(2, char::is_whitespace);
            let word = parts.next().unwrap_or("");
            let is_argument = word.parse::<f64>().is_ok() || word == "on" || word == "off";
            let after = parts.next().unwrap_or("").trim_start();
            if is_argument && !after.is_empty() {
                rest = after;
            } else {
                break;
            }
        }
    }
    rest
}

/// Reads an OBJ file, its MTL libraries and their `map_Kd` textures, in the file's own axes
/// and units. Polygons are triangulated (fans); a missing or broken MTL or texture is a
/// warning, its faces get the material's `Kd` or [`FALLBACK_BASE_COLOR`]. A loaded texture
/// replaces `Kd` (`base_color` becomes white, as Sweet Home 3D and most viewers render it);
/// texture coordinates are flipped to v down (`v = 1 - v_obj`). Vertex normals are kept only
/// where every vertex has one.
pub fn read_obj(path: &Path) -> Result<ImportedMesh, LoadError> {
    let mut warnings = Vec::new();
    let text = read_text(path, &mut warnings).map_err(|error| LoadError::Io {
        path: path.to_owned(),
        error,
    })?;
    if let Some(bad) = check_face_indices(&text) {
        return Err(LoadError::IndexOutOfRange {
            path: path.to_owned(),
            location: format!("line {}", bad.line),
            what: bad.what,
            index: bad.index,
            count: bad.count,
        });
    }
    let dir = path.parent().unwrap_or(Path::new(".")).to_owned();
    let mtl_warnings = RefCell::new(Vec::new());
    let load_mtl = |reference: &Path| -> tobj::MTLLoadResult {
        let reference = reference.to_string_lossy();
        let Some(mtl_path) = resolve_texture_path(&dir, &reference) else {
            mtl_warnings.borrow_mut().push(format!(
                "material library {reference:?} not found; its materials fall back to grey"
            ));
            return Ok((Vec::new(), Default::default()));
        };
        let mut local = Vec::new();
        let parsed = read_text(&mtl_path, &mut local)
            .map_err(|e| e.to_string())
            .and_then(|text| {
                tobj::load_mtl_buf(&mut io::BufReader::new(text.as_bytes()))
                    .map_err(|e| e.to_string())
            });
        mtl_warnings.borrow_mut().extend(local);
        parsed.or_else(|reason| {
            mtl_warnings.borrow_mut().push(format!(
                "material library {}: {reason}; its materials fall back to grey",
                mtl_path.display()
            ));
            Ok((Vec::new(), Default::default()))
        })
    };
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let parsed = std::panic::catch_unwind(AssertUnwindSafe(|| {
        tobj::load_obj_buf(&mut io::BufReader::new(text.as_bytes()), &options, load_mtl)
    }))
    .map_err(|payload| LoadError::ReaderPanic {
        path: path.to_owned(),
        format: ModelFormat::Obj,
        message: panic_message(payload.as_ref()),
    })?;
    let (models, materials) = parsed.map_err(|e| LoadError::Obj {
        path: path.to_owned(),
        reason: e.to_string(),
    })?;
    warnings.extend(mtl_warnings.into_inner());
    let materials = materials.unwrap_or_default();

    let mut textures = TextureCache::new();
    let mut textures_found = BTreeSet::new();
    let mut textures_missing = BTreeSet::new();
    let mut mesh = Mesh::default();
    for m in &materials {
        let kd = m.diffuse.unwrap_or(FALLBACK_BASE_COLOR);
        let mut material = Material {
            name: m.name.clone(),
            base_color: kd.map(|c| {
                if c.is_finite() {
                    c.clamp(0.0, 1.0)
                } else {
                    0.0
                }
            }),
            base_color_texture: None,
        };
        if let Some(reference) = m.diffuse_texture.as_deref().map(map_file_name) {
            match textures.load(&dir, reference) {
                Ok(texture) => {
                    textures_found.insert(texture.name.clone());
                    material.base_color = [1.0; 3];
                    material.base_color_texture = Some(texture);
                }
                Err(e) => {
                    if !textures_missing.contains(reference) {
                        warnings.push(format!("material {}: {e}", m.name));
                    }
                    textures_missing.insert(reference.to_owned());
                    if material.base_color == [0.0; 3] {
                        material.base_color = FALLBACK_BASE_COLOR;
                    }
                }
            }
        }
        mesh.materials.push(material);
    }

    let mut fallback: Option<u32> = None;
    let mut all_normals = true;
    let mut any_uvs = false;
    let mut uvs: Vec<Option<[f32; 2]>> = Vec::new();
    for model in &models {
        let m = &model.mesh;
        let offset = mesh.positions.len();
        let count = m.positions.len() / 3;
        let offset_u32 = u32::try_from(offset + count).map_err(|_| LoadError::Obj {
            path: path.to_owned(),
            reason: "more than 2^32 vertices".to_owned(),
        })? - count as u32;
        mesh.positions
            .extend(m.positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
        if m.normals.len() == m.positions.len() {
            mesh.normals
                .extend(m.normals.chunks_exact(3).map(|n| [n[0], n[1], n[2]]));
        } else {
            all_normals = false;
        }
        if m.texcoords.len() == 2 * count {
            any_uvs = true;
            uvs.extend(
                m.texcoords
                    .chunks_exact(2)
                    .map(|t| Some([t[0], 1.0 - t[1]])),
            );
        } else {
            uvs.extend(std::iter::repeat_n(None, count));
        }
        let material = match m.material_id {
            Some(id) if id < mesh.materials.len() => id as u32,
            _ => *fallback.get_or_insert_with(|| {
                mesh.materials.push(Material {
                    name: FALLBACK_MATERIAL_NAME.to_owned(),
                    base_color: FALLBACK_BASE_COLOR,
                    base_color_texture: None,
                });
                mesh.materials.len() as u32 - 1
            }),
        };
        for t in m.indices.chunks_exact(3) {
            for &i in t {
                if i as usize >= count {
                    return Err(LoadError::IndexOutOfRange {
                        path: path.to_owned(),
                        location: format!("object {:?}", model.name),
                        what: "vertex",
                        index: i64::from(i),
                        count,
                    });
                }
            }
            mesh.triangles
                .push([t[0] + offset_u32, t[1] + offset_u32, t[2] + offset_u32]);
            mesh.triangle_materials.push(material);
        }
    }
    if !all_normals {
        mesh.normals.clear();
    }
    if any_uvs {
        mesh.uvs = uvs.into_iter().map(|uv| uv.unwrap_or([0.0; 2])).collect();
    }
    if !mesh.uvs.is_empty() && mesh.uvs.iter().any(|uv| !uv.iter().all(|v| v.is_finite())) {
        warnings.push("non-finite texture coordinates; texture coordinates dropped".to_owned());
        mesh.uvs.clear();
    }
    let non_finite = mesh
        .triangles
        .iter()
        .flatten()
        .any(|&i| !mesh.positions[i as usize].iter().all(|v| v.is_finite()));
    if non_finite {
        let location = first_non_finite_vertex_line(&text)
            .map(|line| format!("line {line}"))
            .unwrap_or_else(|| "a face".to_owned());
        return Err(LoadError::NonFiniteVertex {
            path: path.to_owned(),
            location,
        });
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
    fn textured_meshes_write_their_textures_and_read_back() {
        let mut mesh = procedural::generate(Category::Car, 2).mesh;
        assert!(mesh.materials.len() > 3);
        // UVs from the positions, two textures shared by three materials.
        mesh.uvs = mesh
            .positions
            .iter()
            .map(|p| [p[0].rem_euclid(1.0), p[2].rem_euclid(1.0)])
            .collect();
        let checker = |size: u32, k: u8| {
            Arc::new(image::RgbaImage::from_fn(size, size, |x, y| {
                image::Rgba([(x * 17) as u8 ^ k, (y * 29) as u8, k, 255])
            }))
        };
        let (a, b) = (checker(8, 3), checker(4, 200));
        for (k, m) in mesh.materials.iter_mut().enumerate().take(3) {
            m.base_color = [1.0; 3];
            m.base_color_texture = Some(Texture {
                name: format!("t{k}"),
                image: if k == 1 {
                    Arc::clone(&b)
                } else {
                    Arc::clone(&a)
                },
            });
        }
        let dir = std::env::temp_dir().join(format!("synth-obj-textures-{}", std::process::id()));
        fs::create_dir_all(&dir).expect("mkdir");
        let files = write_obj(&mesh, &dir.join("m.obj"), "textured").expect("write");
        assert_eq!(
            files.textures,
            vec![dir.join("m-texture0.png"), dir.join("m-texture1.png")]
        );
        let read = read_obj(&dir.join("m.obj")).expect("read back");
        let _ = fs::remove_dir_all(&dir);
        assert!(
            read.textures_missing.is_empty(),
            "{:?}",
            read.textures_missing
        );
        assert_eq!(read.mesh.triangle_count(), mesh.triangle_count());
        for (k, m) in read.mesh.materials.iter().enumerate().take(3) {
            let texture = m.base_color_texture.as_ref().expect("textured");
            let expected = if k == 1 { &b } else { &a };
            assert_eq!(texture.image.as_raw(), expected.as_raw(), "material {k}");
        }
        assert!(read.mesh.materials[3].base_color_texture.is_none());
        // UVs survive the flip to OBJ's v-up and back, to f32 rounding. Vertices may be
        // reordered, so each read vertex is matched by its (exactly written) position.
        let mut uvs_at: HashMap<[u32; 3], Vec<[f32; 2]>> = HashMap::new();
        for (p, uv) in mesh.positions.iter().zip(&mesh.uvs) {
            uvs_at.entry(p.map(f32::to_bits)).or_default().push(*uv);
        }
        assert_eq!(read.mesh.uvs.len(), read.mesh.positions.len());
        for (p, uv) in read.mesh.positions.iter().zip(&read.mesh.uvs) {
            let candidates = &uvs_at[&p.map(f32::to_bits)];
            assert!(
                candidates
                    .iter()
                    .any(|c| (c[0] - uv[0]).abs() < 1e-6 && (c[1] - uv[1]).abs() < 1e-6),
                "uv {uv:?} at {p:?} not among {candidates:?}"
            );
        }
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
