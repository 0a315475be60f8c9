//! Reading Wavefront OBJ models with their MTL material libraries ([`read_obj`], through
//! tobj), tolerant of the encodings and broken references real files have.

use std::cell::RefCell;
use std::collections::BTreeSet;
use std::io;
use std::panic::AssertUnwindSafe;
use std::path::Path;

use crate::mesh::files::{self, FileError, MAX_INPUT_FILE_BYTES};
use crate::mesh::import::{ImportedMesh, LoadError, ModelFormat, panic_message};
use crate::mesh::texture::{TextureCache, resolve_texture_path};
use crate::mesh::{Material, Mesh};

use super::pbr;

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

/// Reads a text file (a regular file inside `root`, when given, of at most
/// [`MAX_INPUT_FILE_BYTES`]) through [`decode_text`], noting a non-UTF-8 encoding in
/// `warnings`.
fn read_text(
    path: &Path,
    root: Option<&Path>,
    warnings: &mut Vec<String>,
) -> Result<String, FileError> {
    let bytes = files::read_confined(path, root, MAX_INPUT_FILE_BYTES)?;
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
    let mut counts = [0usize; 3];
    for (n, line) in text.lines().enumerate() {
        if let Some(bad) = line_bad_indices(n + 1, line, &mut counts).next() {
            return Some(bad);
        }
    }
    None
}

/// What an index slot (`v/vt/vn`) of a face element names, for errors.
const INDEX_WHAT: [&str; 3] = ["vertex", "texture coordinate", "normal"];

/// Counts a `v`, `vt` or `vn` line in `counts`; for an `f`, `l` or `p` line, the indices
/// that are zero or refer beyond what `counts` says is defined (negative ones count back).
fn line_bad_indices<'a>(
    line_number: usize,
    line: &'a str,
    counts: &'a mut [usize; 3],
) -> impl Iterator<Item = BadFaceIndex> + 'a {
    let mut words = line.split_whitespace();
    let element = match words.next() {
        Some("v") => {
            counts[0] += 1;
            false
        }
        Some("vt") => {
            counts[1] += 1;
            false
        }
        Some("vn") => {
            counts[2] += 1;
            false
        }
        Some("f" | "l" | "p") => true,
        _ => false,
    };
    let counts = *counts;
    words
        .filter(move |_| element)
        .flat_map(|word| word.split('/').enumerate().take(3))
        .filter_map(move |(slot, part)| {
            // Empty and unparsable indices are the parser's to report.
            let index = part.parse::<i64>().ok()?;
            let count = counts[slot];
            let resolved = if index < 0 {
                count as i64 + index
            } else {
                index - 1
            };
            (index == 0 || resolved < 0 || resolved >= count as i64).then_some(BadFaceIndex {
                line: line_number,
                what: INDEX_WHAT[slot],
                index,
                count,
            })
        })
}

/// What [`repair_face_indices`] changed.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FaceRepairs {
    /// Faces (and `l`, `p` elements) that lost their texture coordinates or normals.
    pub faces: usize,
    /// The first bad index met, for the warning.
    pub first: Option<BadFaceIndex>,
}

/// Repairs what real files get wrong and the field's loaders repair: a face whose texture
/// coordinate or normal index is zero or out of range loses that attribute (on all its
/// corners), as if the file had not given it. A bad vertex index cannot be repaired and is
/// returned as the error. `Ok(None)`: nothing to repair.
pub fn repair_face_indices(text: &str) -> Result<Option<(String, FaceRepairs)>, BadFaceIndex> {
    let mut counts = [0usize; 3];
    let mut repairs = FaceRepairs::default();
    // The repaired text, started at the first repair: everything before it is copied once.
    let mut out: Option<String> = None;
    let mut copied_to = 0;
    let mut line_start = 0;
    for (n, line) in text.split_inclusive('\n').enumerate() {
        let start = line_start;
        line_start += line.len();
        let mut drop = [false; 3];
        for bad in line_bad_indices(n + 1, line, &mut counts) {
            let slot = INDEX_WHAT.iter().position(|w| *w == bad.what).unwrap_or(0);
            if slot == 0 {
                return Err(bad);
            }
            drop[slot] = true;
            repairs.first.get_or_insert(bad);
        }
        if !drop[1] && !drop[2] {
            continue;
        }
        repairs.faces += 1;
        let out = out.get_or_insert_with(|| String::with_capacity(text.len()));
        out.push_str(&text[copied_to..start]);
        copied_to = line_start;
        let mut words = line.split_whitespace();
        out.push_str(words.next().unwrap_or("f"));
        for word in words {
            let parts: Vec<&str> = word.split('/').collect();
            let v = parts.first().copied().unwrap_or("");
            let vt = parts.get(1).copied().filter(|_| !drop[1]).unwrap_or("");
            let vn = parts.get(2).copied().filter(|_| !drop[2]).unwrap_or("");
            out.push(' ');
            out.push_str(v);
            match (vt.is_empty(), vn.is_empty()) {
                (true, true) => {}
                (false, true) => {
                    out.push('/');
                    out.push_str(vt);
                }
                (_, false) => {
                    out.push('/');
                    out.push_str(vt);
                    out.push('/');
                    out.push_str(vn);
                }
            }
        }
        out.push('\n');
    }
    Ok(out.map(|mut out| {
        out.push_str(&text[copied_to..]);
        (out, repairs)
    }))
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
///
/// A face whose texture coordinate or normal index is out of range loses that attribute
/// ([`repair_face_indices`]), with one warning and the count in
/// [`ImportedMesh::repaired_faces`]; a bad vertex index is an error.
///
/// The OBJ file is read only when it is a regular file inside `root` (when given); its MTL
/// libraries and textures only when they are regular files inside `root`, or the OBJ's own
/// folder without one.
pub fn read_obj(path: &Path, root: Option<&Path>) -> Result<ImportedMesh, LoadError> {
    let mut warnings = Vec::new();
    let text = read_text(path, root, &mut warnings).map_err(|problem| LoadError::File {
        path: path.to_owned(),
        problem,
    })?;
    let bad_index = |bad: BadFaceIndex| LoadError::IndexOutOfRange {
        path: path.to_owned(),
        location: format!("line {}", bad.line),
        what: bad.what,
        index: bad.index,
        count: bad.count,
    };
    let (text, repaired_faces) = match repair_face_indices(&text).map_err(bad_index)? {
        None => (text, 0),
        Some((repaired, repairs)) => {
            if let Some(first) = &repairs.first {
                warnings.push(format!(
                    "{} faces refer to texture coordinates or normals that do not exist \
                     (first: line {}, {} {} of {}); those faces lose that attribute",
                    repairs.faces, first.line, first.what, first.index, first.count
                ));
            }
            (repaired, repairs.faces)
        }
    };
    let dir = path.parent().unwrap_or(Path::new(".")).to_owned();
    let companion_root = root.map_or_else(|| dir.clone(), Path::to_owned);
    let mtl_warnings = RefCell::new(Vec::new());
    let load_mtl = |reference: &Path| -> tobj::MTLLoadResult {
        let reference = reference.to_string_lossy();
        let Some(mtl_path) = resolve_texture_path(&dir, &reference, &companion_root) else {
            mtl_warnings.borrow_mut().push(format!(
                "material library {reference:?} not found; its materials fall back to grey"
            ));
            return Ok((Vec::new(), Default::default()));
        };
        let mut local = Vec::new();
        let parsed = read_text(&mtl_path, Some(&companion_root), &mut local)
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

    let mut textures = TextureCache::new(&companion_root);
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
            ..Default::default()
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
        pbr::apply_phong(&mut material, m.specular, m.shininess);
        // The other maps: a missing or broken file is a warning naming it, as for `map_Kd`,
        // and the material goes without that map.
        let mut load_map = |statement: &str| -> Option<crate::mesh::Texture> {
            let reference = map_file_name(statement);
            match textures.load(&dir, reference) {
                Ok(texture) => {
                    textures_found.insert(texture.name.clone());
                    Some(texture)
                }
                Err(e) => {
                    if !textures_missing.contains(reference) {
                        warnings.push(format!("material {}: {e}", m.name));
                    }
                    textures_missing.insert(reference.to_owned());
                    None
                }
            }
        };
        if let Some(statement) = m.unknown_param.get("norm") {
            material.normal_texture = load_map(statement);
        } else if let Some(statement) = m.normal_texture.as_deref() {
            material.normal_texture = load_map(statement)
                .map(|t| pbr::bump_to_normal_texture(t, pbr::bump_multiplier(statement)));
        }
        let roughness_map = m.unknown_param.get("map_Pr").and_then(|s| load_map(s));
        let metallic_map = m.unknown_param.get("map_Pm").and_then(|s| load_map(s));
        if let Some(roughness) = pbr::unit_parameter(m.unknown_param.get("Pr")) {
            material.roughness = roughness;
        } else if roughness_map.is_some() {
            material.roughness = 1.0;
        }
        if let Some(metallic) = pbr::unit_parameter(m.unknown_param.get("Pm")) {
            material.metallic = metallic;
        } else if metallic_map.is_some() {
            material.metallic = 1.0;
        }
        material.metallic_roughness_texture =
            pbr::metallic_roughness_texture(roughness_map.as_ref(), metallic_map.as_ref());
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
                    ..Default::default()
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
    ImportedMesh::from_reader(
        path,
        mesh,
        textures_found,
        textures_missing,
        warnings,
        repaired_faces,
    )
}

/// The points of every `v x y z` line of an OBJ file, in file order, whether or not a face
/// uses them: the model points the pose metrics score with. The file is read only when it is a
/// regular file inside `root` (when given). A `v` line without three finite coordinates is an
/// error naming its line.
pub fn read_obj_vertices(
    path: &Path,
    root: Option<&Path>,
) -> Result<Vec<nalgebra::Vector3<f64>>, LoadError> {
    let mut warnings = Vec::new();
    let text = read_text(path, root, &mut warnings).map_err(|problem| LoadError::File {
        path: path.to_owned(),
        problem,
    })?;
    let mut points = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut fields = line.split_whitespace();
        if fields.next() != Some("v") {
            continue;
        }
        let coords: Vec<f64> = fields.take(3).filter_map(|f| f.parse().ok()).collect();
        match coords.as_slice() {
            [x, y, z] if x.is_finite() && y.is_finite() && z.is_finite() => {
                points.push(nalgebra::Vector3::new(*x, *y, *z));
            }
            _ => {
                return Err(LoadError::Obj {
                    path: path.to_owned(),
                    reason: format!("line {}: a vertex needs three finite coordinates", n + 1),
                });
            }
        }
    }
    Ok(points)
}
