//! Real model files: the OBJ and glTF readers, normalisation to catalog sizes, textures,
//! node transforms, the malformed corpus in tests/data/models under both policies, and
//! `synth models inspect`.

use std::collections::BTreeMap;
use std::fs;
use std::io::Cursor;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use nalgebra::{Matrix4, Translation3, UnitQuaternion, Vector3, Vector4};
use serde_json::{Value, json};
use synth::category::Category;
use synth::mesh::Mesh;
use synth::mesh::glb::{GlbMetadata, glb_bytes, write_glb};
use synth::mesh::library::{
    CatalogChoice, LibraryOptions, LoadError, LoadOptions, OnBadModel, ScaleFrom, ScaleSource,
    import_model, load_library, load_model, load_models,
};
use synth::mesh::normalise::{Axis, AxisConvention, SizePrior};
use synth::mesh::obj::{FALLBACK_BASE_COLOR, decode_text, write_obj};
use synth::procedural;

use crate::util::{TempDir, png_bomb, stderr, synth};

/// Largest relative difference between a normalised extent and the catalog's.
const SIZE_TOLERANCE_RATIO: f64 = 0.01;
/// Largest allowed difference of a position after a round trip, metres.
const POSITION_TOLERANCE_M: f32 = 1e-6;
/// Largest allowed difference of a transformed position, file units.
const TRANSFORM_TOLERANCE: f64 = 1e-5;

fn shared_models() -> Option<PathBuf> {
    let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/models"));
    if dir.is_dir() {
        Some(dir.to_owned())
    } else {
        println!(
            "{} not found: skipping the real-model checks",
            dir.display()
        );
        None
    }
}

fn corpus(part: &str) -> PathBuf {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/models")).join(part)
}

fn file_units() -> LoadOptions {
    LoadOptions {
        scale_from: ScaleFrom::File,
        catalog: CatalogChoice::Ignore,
        ..LoadOptions::default()
    }
}

/// Each triangle as its three corner positions, rotated so the smallest corner comes first,
/// then sorted: a vertex-order independent description of a mesh.
fn triangle_soup(mesh: &Mesh) -> Vec<[[f32; 3]; 3]> {
    let mut soup: Vec<[[f32; 3]; 3]> = mesh
        .triangles
        .iter()
        .map(|t| {
            let corners = t.map(|i| mesh.positions[i as usize]);
            let first = (0..3)
                .min_by(|&a, &b| corners[a].partial_cmp(&corners[b]).expect("finite"))
                .expect("three corners");
            [0, 1, 2].map(|k| corners[(first + k) % 3])
        })
        .collect();
    soup.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    soup
}

fn assert_same_soup(a: &Mesh, b: &Mesh, what: &str) {
    let (a, b) = (triangle_soup(a), triangle_soup(b));
    assert_eq!(a.len(), b.len(), "{what}: triangle count");
    for (ta, tb) in a.iter().zip(&b) {
        for (pa, pb) in ta.iter().zip(tb) {
            for (x, y) in pa.iter().zip(pb) {
                assert!(
                    (x - y).abs() <= POSITION_TOLERANCE_M,
                    "{what}: {ta:?} vs {tb:?}"
                );
            }
        }
    }
}

#[test]
fn real_models_normalise_to_their_catalog_sizes() {
    let Some(dir) = shared_models() else { return };
    let catalog: Value =
        serde_json::from_slice(&fs::read(dir.join("catalog.json")).expect("catalog"))
            .expect("catalog JSON");
    let mut expected: BTreeMap<String, (String, [f64; 3])> = BTreeMap::new();
    for entry in catalog["models"].as_array().expect("models") {
        let cm = |k: &str| entry[k].as_f64().expect("size") / 100.0;
        expected.insert(
            entry["path"].as_str().expect("path").to_owned(),
            (
                entry["category"].as_str().expect("category").to_owned(),
                [cm("width_cm"), cm("height_cm"), cm("depth_cm")],
            ),
        );
    }
    let mut seen = 0;
    for category in Category::ALL {
        let library = load_library(&dir, category, &LibraryOptions::default()).expect("loads");
        assert!(library.skipped.is_empty());
        let want: Vec<&String> = expected
            .iter()
            .filter(|(_, (c, _))| c == category.name())
            .map(|(p, _)| p)
            .collect();
        let got: Vec<&String> = library.models.iter().map(|m| &m.id).collect();
        assert_eq!(got, want, "{category}: the catalog's models, sorted by id");
        for m in &library.models {
            let (_, dims) = &expected[&m.id];
            let report = &m.model.report;
            assert!(matches!(report.scale_source, ScaleSource::Catalog { .. }));
            for (a, (got, want)) in report.extents_after_m.iter().zip(dims).enumerate() {
                assert!(
                    (got / want - 1.0).abs() < SIZE_TOLERANCE_RATIO,
                    "{}: axis {a} is {got} m, catalog {want} m",
                    m.id,
                );
            }
            let mesh = &m.model.mesh;
            mesh.validate().expect("valid mesh");
            let (min, max) = mesh.aabb();
            assert!((min + max).norm() < 1e-5, "{}: centred on its box", m.id);
            let measured = mesh.dims();
            for a in 0..3 {
                assert!((measured[a] - report.extents_after_m[a]).abs() < 1e-9);
            }
            seen += 1;
        }
    }
    assert_eq!(seen, expected.len(), "every catalog model loads");
}

#[test]
fn a_textured_real_model_gets_its_textures_and_uvs() {
    let Some(dir) = shared_models() else { return };
    let model = load_model(&dir.join("chair/chair.obj"), &LoadOptions::default()).expect("loads");
    assert_eq!(
        model.report.textures_found,
        vec!["tecido.jpg".to_owned(), "wood.jpg".to_owned()]
    );
    assert!(model.report.textures_missing.is_empty());
    let mesh = &model.mesh;
    assert_eq!(mesh.uvs.len(), mesh.positions.len());
    for material in &mesh.materials {
        let texture = material
            .base_color_texture
            .as_ref()
            .expect("both materials are textured");
        let file = image::open(dir.join("chair").join(&texture.name))
            .expect("decode the texture independently")
            .to_rgba8();
        assert_eq!(*texture.image, file, "{}: same texels", texture.name);
        // A loaded texture carries the colour (Kd 0 0 0 in this MTL).
        assert_eq!(material.base_color, [1.0; 3]);
    }
}

#[test]
fn missing_textures_fall_back_without_an_error() {
    if let Some(dir) = shared_models() {
        // bed2.mtl names textures by absolute Windows paths that do not exist.
        let model = load_model(&dir.join("bed2/bed2.obj"), &LoadOptions::default()).expect("loads");
        assert_eq!(model.report.textures_missing.len(), 2);
        let couch = model
            .mesh
            .materials
            .iter()
            .find(|m| m.name == "couch")
            .expect("material couch");
        assert!(couch.base_color_texture.is_none());
        assert_eq!(couch.base_color, [0.555969, 0.588949, 0.662492], "its Kd");
    }
    let model = load_model(&corpus("tolerated/missing-texture.obj"), &file_units()).expect("loads");
    assert_eq!(
        model.report.textures_missing,
        vec![r"C:\Users\someone\textures\paint.jpg".to_owned()]
    );
    assert_eq!(model.mesh.materials[0].base_color, [0.8, 0.2, 0.1]);
    assert!(model.mesh.materials[0].base_color_texture.is_none());
}

/// A glTF document with one tetrahedron mesh in a base64 buffer, nodes supplied by the caller.
fn tetra_gltf(nodes: Value, scene_nodes: Value) -> (Value, Vec<[f32; 3]>) {
    let positions: Vec<[f32; 3]> = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    ];
    let indices: [u16; 12] = [0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3];
    let mut buffer: Vec<u8> = positions
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let position_bytes = buffer.len();
    buffer.extend(indices.iter().flat_map(|i| i.to_le_bytes()));
    let doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": scene_nodes}],
        "nodes": nodes,
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [{"byteLength": buffer.len(), "uri": format!("data:application/octet-stream;base64,{}", base64(&buffer))}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": position_bytes},
            {"buffer": 0, "byteOffset": position_bytes, "byteLength": 24}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 1]},
            {"bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR"}
        ]
    });
    (doc, positions)
}

/// Standard base64 with padding.
fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[test]
fn gltf_node_transforms_are_applied() {
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.7)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -0.3);
    let q = rotation.quaternion();
    let nodes = json!([
        {"name": "parent", "translation": [1.0, 2.0, 3.0], "scale": [2.0, 2.0, 2.0], "children": [1]},
        {"name": "child", "rotation": [q.i, q.j, q.k, q.w], "translation": [0.0, 0.5, 0.0], "mesh": 0},
        {"name": "mirrored", "matrix": [-1, 0, 0, 0,  0, 1, 0, 0,  0, 0, 1, 0,  10, 0, 0, 1], "mesh": 0}
    ]);
    let (doc, positions) = tetra_gltf(nodes, json!([0, 2]));
    let temp = TempDir::new("gltf-transforms");
    let path = temp.path().join("transforms.gltf");
    fs::write(&path, serde_json::to_vec(&doc).expect("json")).expect("write");

    let (_, imported) = import_model(&path, None).expect("loads");
    let mesh = &imported.mesh;
    assert_eq!(mesh.triangle_count(), 8, "the mesh twice");
    let parent = Translation3::new(1.0, 2.0, 3.0).to_homogeneous() * Matrix4::new_scaling(2.0);
    let child = Translation3::new(0.0, 0.5, 0.0).to_homogeneous() * rotation.to_homogeneous();
    let mirror = Translation3::new(10.0, 0.0, 0.0).to_homogeneous()
        * Matrix4::from_diagonal(&Vector4::new(-1.0, 1.0, 1.0, 1.0));
    for (k, world) in [parent * child, mirror].iter().enumerate() {
        for (i, p) in positions.iter().enumerate() {
            let want = world * Vector4::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]), 1.0);
            let got = mesh.positions[4 * k + i];
            for a in 0..3 {
                assert!(
                    (f64::from(got[a]) - want[a]).abs() < TRANSFORM_TOLERANCE,
                    "instance {k} vertex {i}: {got:?} vs {want:?}"
                );
            }
        }
    }
    // The mirrored instance keeps outward winding: same signed volume as the original.
    let volume = |tris: &[[u32; 3]]| -> f64 {
        tris.iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| {
                    let p = mesh.positions[i as usize];
                    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
                });
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    };
    let (first, second) = mesh.triangles.split_at(4);
    assert!((volume(first) - 8.0 / 6.0).abs() < 1e-5, "scaled by 2^3");
    assert!(
        (volume(second) - 1.0 / 6.0).abs() < 1e-5,
        "winding flipped back"
    );
}

#[test]
fn node_cycles_are_an_error() {
    let nodes = json!([{"children": [1]}, {"children": [2], "mesh": 0}, {"children": [1]}]);
    let (doc, _) = tetra_gltf(nodes, json!([0]));
    let temp = TempDir::new("gltf-cycle");
    let path = temp.path().join("cycle.gltf");
    fs::write(&path, serde_json::to_vec(&doc).expect("json")).expect("write");
    match load_model(&path, &file_units()) {
        Err(LoadError::NodeCycle { node, cycle, .. }) => {
            assert_eq!(node, 1);
            assert_eq!(cycle, vec![0, 1, 2, 1]);
        }
        other => panic!("expected a node cycle, got {other:?}"),
    }
}

/// The JSON and BIN chunks of a GLB file.
fn glb_chunks(bytes: &[u8]) -> (Value, Vec<u8>) {
    let word =
        |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes")) as usize;
    let json_length = word(12);
    let json: Value = serde_json::from_slice(&bytes[20..20 + json_length]).expect("json chunk");
    let bin_at = 20 + json_length;
    let bin_length = word(bin_at);
    (json, bytes[bin_at + 8..bin_at + 8 + bin_length].to_vec())
}

#[test]
fn glb_external_and_embedded_gltf_round_trip_procedural_models() {
    let temp = TempDir::new("gltf-variants");
    for category in Category::ALL {
        let original = procedural::build_model(category, 11).mesh;
        let glb_path = temp.path().join(format!("{category}.glb"));
        write_glb(&original, &glb_path, &GlbMetadata::default()).expect("write glb");
        let (json, bin) = glb_chunks(&fs::read(&glb_path).expect("read glb"));

        let mut external = json.clone();
        external["buffers"][0]["uri"] = json!(format!("{category} data.bin"));
        let external_path = temp.path().join(format!("{category}-external.gltf"));
        fs::write(temp.path().join(format!("{category} data.bin")), &bin).expect("bin");
        fs::write(&external_path, serde_json::to_vec(&external).expect("json")).expect("gltf");

        let mut embedded = json.clone();
        embedded["buffers"][0]["uri"] = json!(format!(
            "data:application/octet-stream;base64,{}",
            base64(&bin)
        ));
        let embedded_path = temp.path().join(format!("{category}-embedded.gltf"));
        fs::write(&embedded_path, serde_json::to_vec(&embedded).expect("json")).expect("gltf");

        for path in [&glb_path, &external_path, &embedded_path] {
            let model = load_model(path, &file_units()).expect("loads");
            assert_same_soup(&model.mesh, &original, &path.display().to_string());
            assert!(
                !model.report.normals_computed,
                "{}: normals kept",
                path.display()
            );
            let colours: Vec<[f32; 3]> =
                model.mesh.materials.iter().map(|m| m.base_color).collect();
            let want: Vec<[f32; 3]> = original.materials.iter().map(|m| m.base_color).collect();
            assert_eq!(colours, want, "{}: base colours", path.display());
            let finish = |m: &synth::mesh::Material| (m.metallic, m.roughness);
            let read: Vec<(f32, f32)> = model.mesh.materials.iter().map(finish).collect();
            let written: Vec<(f32, f32)> = original.materials.iter().map(finish).collect();
            assert_eq!(read, written, "{}: metallic and roughness", path.display());
        }
    }
}

#[test]
fn obj_round_trips_procedural_models() {
    let temp = TempDir::new("obj-round-trip");
    for category in Category::ALL {
        for seed in [0, 5] {
            let original = procedural::build_model(category, seed).mesh;
            let path = temp.path().join(format!("{category}-{seed}.obj"));
            write_obj(&original, &path, "round trip").expect("write obj");
            let model = load_model(&path, &file_units()).expect("loads");
            assert_same_soup(&model.mesh, &original, &path.display().to_string());
            // Metallic and roughness survive the MTL (its `Pm` / `Pr`), to f32 text precision.
            for (read, written) in model.mesh.materials.iter().zip(&original.materials) {
                assert!(
                    (read.metallic - written.metallic).abs() < 1e-6
                        && (read.roughness - written.roughness).abs() < 1e-6,
                    "{}: {} / {} read back as {} / {}",
                    written.name,
                    written.metallic,
                    written.roughness,
                    read.metallic,
                    read.roughness
                );
            }
            assert_eq!(model.report.scale, [1.0; 3]);
            assert_eq!(model.report.degenerate_triangles, 0);
            assert!(
                model.report.warnings.is_empty(),
                "{:?}",
                model.report.warnings
            );
        }
    }
}

/// A 2 x 2 texture with four distinct texels, as PNG bytes.
fn texture_png() -> (image::RgbaImage, Vec<u8>) {
    let image = image::RgbaImage::from_fn(2, 2, |x, y| {
        image::Rgba([200 * x as u8 + 10, 150 * y as u8 + 20, 90, 255])
    });
    let mut bytes = Vec::new();
    image
        .write_to(&mut Cursor::new(&mut bytes), image::ImageFormat::Png)
        .expect("encode png");
    (image, bytes)
}

#[test]
fn gltf_base_color_textures_load_from_buffer_views_and_data_uris() {
    let (texels, png) = texture_png();
    let mut mesh = procedural::build_model(Category::Table, 3).mesh;
    mesh.uvs = mesh
        .positions
        .iter()
        .map(|p| [p[0].rem_euclid(1.0), p[2].rem_euclid(1.0)])
        .collect();
    let glb = glb_bytes(&mesh, &GlbMetadata::default()).expect("glb");
    let (mut json, mut bin) = glb_chunks(&glb);
    // Append UVs and the PNG to the buffer, and texture material 0 with them.
    let uv_offset = bin.len();
    bin.extend(mesh.uvs.iter().flatten().flat_map(|v| v.to_le_bytes()));
    let png_offset = bin.len();
    bin.extend(&png);
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let views = json["bufferViews"].as_array_mut().expect("views");
    views.push(json!({"buffer": 0, "byteOffset": uv_offset, "byteLength": png_offset - uv_offset}));
    views.push(json!({"buffer": 0, "byteOffset": png_offset, "byteLength": png.len()}));
    let uv_view = views.len() - 2;
    let png_view = views.len() - 1;
    let accessors = json["accessors"].as_array_mut().expect("accessors");
    accessors.push(json!({"bufferView": uv_view, "componentType": 5126, "count": mesh.uvs.len(), "type": "VEC2"}));
    let uv_accessor = accessors.len() - 1;
    for primitive in json["meshes"][0]["primitives"]
        .as_array_mut()
        .expect("primitives")
    {
        primitive["attributes"]["TEXCOORD_0"] = json!(uv_accessor);
    }
    json["buffers"][0]["byteLength"] = json!(bin.len());
    json["textures"] = json!([{"source": 0}]);
    json["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] = json!({"index": 0});

    let temp = TempDir::new("gltf-textures");
    let mut in_view = json.clone();
    in_view["images"] =
        json!([{"name": "checker", "bufferView": png_view, "mimeType": "image/png"}]);
    in_view["buffers"][0]["uri"] = json!(format!(
        "data:application/octet-stream;base64,{}",
        base64(&bin)
    ));
    let mut as_uri = in_view.clone();
    as_uri["images"] = json!([{"uri": format!("data:image/png;base64,{}", base64(&png))}]);
    for (name, doc) in [("view.gltf", in_view), ("uri.gltf", as_uri)] {
        let path = temp.path().join(name);
        fs::write(&path, serde_json::to_vec(&doc).expect("json")).expect("write");
        let model = load_model(&path, &file_units()).expect("loads");
        assert_eq!(model.report.textures_found.len(), 1, "{name}");
        let material = &model.mesh.materials[0];
        let texture = material.base_color_texture.as_ref().expect("attached");
        assert_eq!(*texture.image, texels, "{name}: same texels");
        assert!(
            model.mesh.materials[1..]
                .iter()
                .all(|m| m.base_color_texture.is_none())
        );
        // Every vertex keeps its uv: match by position.
        let uv_of: BTreeMap<[u32; 3], [f32; 2]> = mesh
            .positions
            .iter()
            .zip(&mesh.uvs)
            .map(|(p, uv)| (p.map(f32::to_bits), *uv))
            .collect();
        assert_eq!(model.mesh.uvs.len(), model.mesh.positions.len());
        for (p, uv) in model.mesh.positions.iter().zip(&model.mesh.uvs) {
            assert_eq!(uv_of.get(&p.map(f32::to_bits)), Some(uv), "{name}");
        }
    }
}

#[test]
fn obj_texture_coordinates_point_down_the_image() {
    let temp = TempDir::new("obj-uv");
    let (_, png) = texture_png();
    fs::write(temp.path().join("t.png"), &png).expect("png");
    fs::write(
        temp.path().join("m.mtl"),
        "newmtl t\nKd 0.5 0.5 0.5\nmap_Kd -s 1 1 1 t.png\n",
    )
    .expect("mtl");
    fs::write(
        temp.path().join("m.obj"),
        "mtllib m.mtl\nusemtl t\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 0.25\nvt 1 1\nf 1/1 3/3 2/2\nf 1/1 2/2 4/4\nf 1/1 4/4 3/3\nf 2/2 3/3 4/4\n",
    )
    .expect("obj");
    let model = load_model(&temp.path().join("m.obj"), &file_units()).expect("loads");
    assert_eq!(model.report.textures_found, vec!["t.png".to_owned()]);
    let mut uvs: Vec<[f32; 2]> = model.mesh.uvs.clone();
    uvs.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    uvs.dedup();
    // vt (0, 0), (1, 0), (0, 0.25), (1, 1) with v flipped.
    assert_eq!(uvs, vec![[0.0, 0.75], [0.0, 1.0], [1.0, 0.0], [1.0, 1.0]]);
}

/// What each file of the malformed corpus must give.
fn expected_error(name: &str, error: &LoadError) -> bool {
    match name {
        "glb-truncated.glb"
        | "gltf-accessor-out-of-bounds.gltf"
        | "gltf-view-out-of-bounds.gltf"
        | "gltf-not-json.gltf"
        | "gltf-attribute-out-of-range.gltf" => matches!(error, LoadError::Gltf { .. }),
        "gltf-draco.gltf" => {
            matches!(error, LoadError::UnsupportedExtension { extension, .. } if extension == "KHR_draco_mesh_compression")
        }
        "gltf-mesh-quantization.gltf" => {
            matches!(error, LoadError::UnsupportedExtension { extension, .. } if extension == "KHR_mesh_quantization")
        }
        "gltf-meshopt.gltf" => {
            matches!(error, LoadError::UnsupportedExtension { extension, .. } if extension == "EXT_meshopt_compression")
        }
        "gltf-image-without-source.gltf" => {
            matches!(error, LoadError::ImageWithoutSource { image: 0, .. })
        }
        "gltf-index-out-of-range.gltf" => {
            matches!(
                error,
                LoadError::IndexOutOfRange {
                    index: 7,
                    count: 4,
                    ..
                }
            )
        }
        "gltf-nan-vertex.gltf" | "obj-nan-vertex.obj" | "obj-inf-vertex.obj" => {
            matches!(error, LoadError::NonFiniteVertex { .. })
        }
        "gltf-node-cycle.gltf" => matches!(error, LoadError::NodeCycle { .. }),
        "gltf-version-1.gltf" => {
            matches!(error, LoadError::GltfVersion { version, .. } if version == "1.0")
        }
        "obj-index-out-of-range.obj" => matches!(
            error,
            LoadError::IndexOutOfRange { index: 5, count: 4, location, .. } if location == "line 7"
        ),
        "obj-zero-area.obj" => matches!(error, LoadError::NoTriangles { degenerate: 2, .. }),
        "obj-no-faces.obj" => matches!(error, LoadError::NoTriangles { degenerate: 0, .. }),
        "obj-zero-extent.obj" => matches!(error, LoadError::Normalise { .. }),
        _ => panic!("{name} is in the corpus but has no expected error"),
    }
}

fn corpus_files(part: &str) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = fs::read_dir(corpus(part))
        .expect("corpus")
        .map(|e| e.expect("entry").path())
        .filter(|p| synth::mesh::library::ModelFormat::from_path(p).is_some())
        .collect();
    files.sort();
    files
}

#[test]
fn every_malformed_file_gives_its_documented_error_and_never_panics() {
    let files = corpus_files("bad");
    assert!(files.len() >= 19, "the corpus is in place");
    for path in &files {
        let name = path
            .file_name()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        let result = catch_unwind(AssertUnwindSafe(|| load_model(path, &file_units())))
            .unwrap_or_else(|_| panic!("{name}: the loader panicked"));
        let error = result.expect_err(&name);
        assert!(expected_error(&name, &error), "{name}: got {error}");
        assert_eq!(
            error.path(),
            path.as_path(),
            "{name}: the error names the file"
        );
        assert!(error.to_string().contains(&name), "{name}: {error}");
    }
}

#[test]
fn library_policies_fail_on_the_first_bad_file_or_skip_them_all() {
    let temp = TempDir::new("library-policies");
    let bad = corpus_files("bad");
    for path in &bad {
        fs::copy(path, temp.path().join(path.file_name().expect("name"))).expect("copy");
    }
    fs::create_dir_all(temp.path().join("good")).expect("dir");
    write_obj(
        &procedural::build_model(Category::Chair, 1).mesh,
        &temp.path().join("good/chair.obj"),
        "",
    )
    .expect("write the good model");

    let fail = LibraryOptions {
        load: file_units(),
        on_bad_model: OnBadModel::Fail,
    };
    let error = load_library(temp.path(), Category::Chair, &fail).expect_err("fails");
    let first = temp.path().join(bad[0].file_name().expect("name"));
    assert_eq!(
        error.path(),
        first.as_path(),
        "the first bad file in sorted order"
    );

    let skip = LibraryOptions {
        load: file_units(),
        on_bad_model: OnBadModel::Skip,
    };
    let library = load_library(temp.path(), Category::Chair, &skip).expect("skips");
    assert_eq!(
        library
            .models
            .iter()
            .map(|m| m.id.as_str())
            .collect::<Vec<_>>(),
        vec!["good/chair.obj"]
    );
    assert_eq!(library.skipped.len(), bad.len());
    for skipped in &library.skipped {
        assert!(
            expected_error(&skipped.id, &skipped.error),
            "{}",
            skipped.id
        );
    }
    assert!(
        library
            .summary()
            .contains(&format!("{} skipped", bad.len()))
    );

    fs::remove_dir_all(temp.path().join("good")).expect("remove the good model");
    match load_library(temp.path(), Category::Chair, &skip) {
        Err(LoadError::NoUsableModel { found, skipped, .. }) => {
            assert_eq!((found, skipped), (bad.len(), bad.len()));
        }
        other => panic!("expected no usable model, got {other:?}"),
    }
    let empty = TempDir::new("library-empty");
    assert!(matches!(
        load_library(empty.path(), Category::Chair, &skip),
        Err(LoadError::NoUsableModel { found: 0, .. })
    ));
}

#[test]
fn tolerated_files_load_with_warnings() {
    let cases: [(&str, &str); 9] = [
        ("missing-mtl.obj", "nowhere.mtl"),
        ("missing-texture.obj", "paint.jpg"),
        ("broken-texture.obj", "cannot decode"),
        ("utf16.obj", "UTF-16LE"),
        ("latin1.obj", "Latin-1"),
        ("degenerate-and-ngon.obj", "3 zero-area"),
        ("gltf-lines-primitive.gltf", "Lines skipped"),
        ("gltf-missing-texture.gltf", "missing texture.png"),
        ("gltf-no-position-bounds.gltf", "no min/max"),
    ];
    assert_eq!(
        cases.len(),
        corpus_files("tolerated").len(),
        "every file checked"
    );
    for (name, warning) in cases {
        let model = load_model(&corpus("tolerated").join(name), &file_units())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(
            model.report.warnings.iter().any(|w| w.contains(warning)),
            "{name}: {:?}",
            model.report.warnings
        );
        model.mesh.validate().expect("valid mesh");
    }
    let fallback = load_model(&corpus("tolerated/missing-mtl.obj"), &file_units()).expect("loads");
    assert_eq!(fallback.mesh.materials.len(), 1);
    assert_eq!(fallback.mesh.materials[0].base_color, FALLBACK_BASE_COLOR);
    let utf16 = load_model(&corpus("tolerated/utf16.obj"), &file_units()).expect("loads");
    assert_eq!(utf16.mesh.materials[0].name, "matériau");
    assert_eq!(utf16.mesh.materials[0].base_color, [0.3, 0.4, 0.5]);
    let latin1 = load_model(&corpus("tolerated/latin1.obj"), &file_units()).expect("loads");
    assert_eq!(latin1.mesh.materials[0].name, "Stoff_grün");
    let ngon =
        load_model(&corpus("tolerated/degenerate-and-ngon.obj"), &file_units()).expect("loads");
    assert_eq!(ngon.report.degenerate_triangles, 3);
    assert_eq!(ngon.report.triangles, 12, "a closed cube is left");
}

#[test]
fn text_decoding_handles_boms_utf16_and_latin1() {
    let text = "v 1 2 3\n# ü\n";
    let le: Vec<u8> = text.encode_utf16().flat_map(u16::to_le_bytes).collect();
    let be: Vec<u8> = text.encode_utf16().flat_map(u16::to_be_bytes).collect();
    assert_eq!(decode_text(&le).0, text, "UTF-16LE without a BOM");
    assert_eq!(decode_text(&be).0, text, "UTF-16BE without a BOM");
    assert_eq!(decode_text(&[&[0xFE, 0xFF][..], &be].concat()).0, text);
    assert_eq!(
        decode_text(&[&[0xEF, 0xBB, 0xBF][..], text.as_bytes()].concat()).0,
        text
    );
    assert_eq!(decode_text(b"# \xfc\n").0, "# ü\n", "Latin-1");
}

#[test]
fn sidecars_and_catalogs_give_axes_sizes_and_categories() {
    let temp = TempDir::new("sidecar");
    // A table file read as Z-up (front at -y), scaled by its sidecar to a 1.6 m height.
    let mesh = procedural::build_model(Category::Table, 2).mesh;
    let path = temp.path().join("zup.obj");
    write_obj(&mesh, &path, "").expect("write");
    fs::write(
        temp.path().join("zup.json"),
        r#"{"height_m": 1.6, "up": "+z", "front": "-y", "category": "table"}"#,
    )
    .expect("sidecar");
    let model = load_model(&path, &LoadOptions::default()).expect("loads");
    let dims = mesh.dims();
    assert_eq!(
        model.report.axes,
        AxisConvention {
            up: Axis::PosZ,
            front: Axis::NegY
        }
    );
    let s = 1.6 / dims.z;
    let want = [dims.x * s, 1.6, dims.y * s];
    for (got, want) in model.report.extents_after_m.iter().zip(want) {
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
    }
    assert!(matches!(
        model.report.scale_source,
        ScaleSource::Sidecar { .. }
    ));

    // A catalog one level up lists a chair and a table; a chair library keeps the chair.
    let chairs = temp.path().join("lib/chairs");
    fs::create_dir_all(&chairs).expect("dir");
    let chair = procedural::build_model(Category::Chair, 4).mesh;
    write_obj(&chair, &chairs.join("a.obj"), "").expect("write");
    write_obj(&mesh, &chairs.join("b.obj"), "").expect("write");
    fs::write(
        temp.path().join("lib/catalog.json"),
        r#"{"models": [
            {"path": "chairs/a.obj", "category": "chair", "width_cm": 50, "height_cm": 90, "depth_cm": 55},
            {"path": "chairs/b.obj", "category": "table", "height_cm": 75}
        ]}"#,
    )
    .expect("catalog");
    let library =
        load_library(&chairs, Category::Chair, &LibraryOptions::default()).expect("loads");
    assert_eq!(library.models.len(), 1);
    assert_eq!(library.models[0].id, "a.obj");
    assert_eq!(library.other_category, vec!["b.obj".to_owned()]);
    let report = &library.models[0].model.report;
    for (got, want) in report.extents_after_m.iter().zip([0.5, 0.9, 0.55]) {
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
    }
    let all = load_models(&chairs, None, &LibraryOptions::default()).expect("loads");
    assert_eq!(all.models.len(), 2);

    // A JSON file beside a model that says nothing synth reads is not a sidecar.
    fs::write(
        chairs.join("a.json"),
        r#"{"id": "a", "numVertices": 8, "min": [0, 0, 0], "max": [1, 1, 1]}"#,
    )
    .expect("unrelated json");
    let library =
        load_library(&chairs, Category::Chair, &LibraryOptions::default()).expect("loads");
    assert!(matches!(
        library.models[0].model.report.scale_source,
        ScaleSource::Catalog { .. }
    ));

    // --scale-from catalog without an entry is an error; a prior scales uniformly.
    let lone = temp.path().join("lone.obj");
    write_obj(&chair, &lone, "").expect("write");
    let catalog_only = LoadOptions {
        scale_from: ScaleFrom::Catalog,
        ..LoadOptions::default()
    };
    assert!(matches!(
        load_model(&lone, &catalog_only),
        Err(LoadError::NoKnownSize { .. })
    ));
    let prior = LoadOptions {
        scale_from: ScaleFrom::Prior,
        unit_m: Some(10.0),
        size_prior: Some(SizePrior::from(procedural::dims_range(Category::Chair))),
        ..LoadOptions::default()
    };
    let scaled = load_model(&lone, &prior).expect("loads");
    let range = procedural::dims_range(Category::Chair);
    let height = scaled.report.extents_after_m[1];
    assert!(height <= range.max_m[1] + 1e-6 && height >= range.min_m[1] - 1e-6);
    assert_eq!(scaled.report.scale[0], scaled.report.scale[2], "uniform");
}

#[test]
fn inspect_prints_what_synth_uses_and_fails_naming_the_file() {
    if let Some(dir) = shared_models() {
        let chair = dir.join("chair/chair.obj");
        let output = synth(&["models", "inspect", chair.to_str().expect("utf-8")]);
        assert!(output.status.success(), "{}", stderr(&output));
        let text = String::from_utf8_lossy(&output.stdout);
        for part in [
            "triangles",
            "wood.jpg",
            "extents after:  0.5130 x 0.8000 x 0.5310 m",
        ] {
            assert!(text.contains(part), "{part:?} in {text}");
        }
        let output = synth(&[
            "models",
            "inspect",
            dir.to_str().expect("utf-8"),
            "--category",
            "car",
            "--json",
        ]);
        assert!(output.status.success(), "{}", stderr(&output));
        let json: Value = serde_json::from_slice(&output.stdout).expect("json");
        let ids: Vec<&str> = json["models"]
            .as_array()
            .expect("models")
            .iter()
            .map(|m| m["id"].as_str().expect("id"))
            .collect();
        assert_eq!(
            ids,
            vec!["seat_leon/seat_leon.obj", "smart-car/smart-car.obj"]
        );
        assert_eq!(json["other_category"].as_array().expect("list").len(), 8);
    }
    let bad = corpus("bad/gltf-node-cycle.gltf");
    let output = synth(&["models", "inspect", bad.to_str().expect("utf-8")]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("gltf-node-cycle.gltf"),
        "{}",
        stderr(&output)
    );

    let dir = corpus("bad");
    let dir = dir.to_str().expect("utf-8");
    let output = synth(&["models", "inspect", dir, "--scale-from", "file"]);
    assert_eq!(output.status.code(), Some(2), "fail is the default");
    assert!(
        stderr(&output).contains("glb-truncated.glb"),
        "{}",
        stderr(&output)
    );
    let output = synth(&["models", "inspect", dir, "--on-bad-model", "skip"]);
    assert_eq!(output.status.code(), Some(2), "no usable model");
    assert!(stderr(&output).contains("no usable"), "{}", stderr(&output));

    let dir = corpus("tolerated");
    let output = synth(&[
        "models",
        "inspect",
        dir.to_str().expect("utf-8"),
        "--up",
        "+z",
        "--front",
        "-y",
        "--json",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let json: Value = serde_json::from_slice(&output.stdout).expect("json");
    for m in json["models"].as_array().expect("models") {
        assert_eq!(m["report"]["axes"], json!({"up": "+z", "front": "-y"}));
    }
    let output = synth(&["models", "inspect", "/nonexistent/model.obj"]);
    assert_eq!(output.status.code(), Some(2));
}

/// Every numeric leaf of a JSON value, as a path of keys and indices.
fn numeric_leaves(value: &Value, path: &mut Vec<Value>, out: &mut Vec<Vec<Value>>) {
    match value {
        Value::Number(_) => out.push(path.clone()),
        Value::Array(items) => {
            for (k, item) in items.iter().enumerate() {
                path.push(json!(k));
                numeric_leaves(item, path, out);
                path.pop();
            }
        }
        Value::Object(map) => {
            for (key, item) in map {
                path.push(json!(key));
                numeric_leaves(item, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

fn leaf_mut<'a>(value: &'a mut Value, path: &[Value]) -> &'a mut Value {
    path.iter().fold(value, |v, key| match key {
        Value::String(k) => &mut v[k.as_str()],
        _ => &mut v[key.as_u64().expect("index") as usize],
    })
}

/// Seeded mutants of valid files (numbers in the glTF JSON replaced by hostile values, bytes
/// of GLB and OBJ files flipped or cut) load or fail, but never panic, not even inside the
/// `catch_unwind` of the readers.
#[test]
fn mutated_files_never_panic() {
    use rand::{RngExt as _, SeedableRng as _};
    /// Mutants per source file.
    const MUTANTS: usize = 150;
    const HOSTILE: [f64; 9] = [0.0, 1.0, -1.0, 3.0, 7.0, 5126.0, 4_294_967_295.0, 1e12, 0.5];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let temp = TempDir::new("mutants");
    let (_, png) = texture_png();
    fs::write(temp.path().join("t.png"), &png).expect("png");

    let mesh = procedural::build_model(Category::Chair, 8).mesh;
    let glb = glb_bytes(&mesh, &GlbMetadata::default()).expect("glb");
    let (mut json, bin) = glb_chunks(&glb);
    json["buffers"][0]["uri"] = json!(format!(
        "data:application/octet-stream;base64,{}",
        base64(&bin)
    ));
    json["images"] = json!([{"uri": "t.png"}]);
    json["textures"] = json!([{"source": 0}]);
    json["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] = json!({"index": 0});
    json["nodes"] =
        json!([{"children": [1], "translation": [0, 1, 0]}, {"mesh": 0, "scale": [1, 2, 1]}]);
    json["scenes"] = json!([{"nodes": [0]}]);
    let mut leaves = Vec::new();
    numeric_leaves(&json, &mut Vec::new(), &mut leaves);

    let check = |path: &Path| {
        let outcome = catch_unwind(AssertUnwindSafe(|| load_model(path, &file_units())))
            .unwrap_or_else(|_| panic!("{} panicked", path.display()));
        // The checks before the gltf crate runs keep its panics from happening at all.
        if let Err(e @ LoadError::ReaderPanic { .. }) = outcome {
            panic!("{}: a reader panicked (caught): {e}", path.display());
        }
    };
    for k in 0..MUTANTS {
        let mut doc = json.clone();
        for _ in 0..rng.random_range(1..4) {
            let path = &leaves[rng.random_range(0..leaves.len())];
            *leaf_mut(&mut doc, path) = json!(HOSTILE[rng.random_range(0..HOSTILE.len())]);
        }
        let path = temp.path().join(format!("mutant-{k}.gltf"));
        fs::write(&path, serde_json::to_vec(&doc).expect("json")).expect("write");
        check(&path);
    }
    let obj_text = fs::read(corpus("tolerated/degenerate-and-ngon.obj")).expect("obj");
    for (k, source) in [glb.clone(), obj_text].into_iter().enumerate() {
        for m in 0..MUTANTS {
            let mut bytes = source.clone();
            if rng.random_bool(0.3) {
                bytes.truncate(rng.random_range(0..bytes.len()));
            }
            for _ in 0..rng.random_range(1..8) {
                if bytes.is_empty() {
                    break;
                }
                let at = rng.random_range(0..bytes.len());
                bytes[at] = rng.random::<u8>();
            }
            let extension = if k == 0 { "glb" } else { "obj" };
            let path = temp.path().join(format!("mutant-{m}.{extension}"));
            fs::write(&path, &bytes).expect("write");
            check(&path);
        }
    }
}

// Untrusted files: symlinks out of a library, devices, FIFOs, URIs leaving the glTF's folder,
// files above the size cap, decompression bombs, absurd scales, repairable face indices.

/// A tetrahedron with one vertex per corner, 1 m on each axis, `scale` times as large.
fn tetra_obj(scale: f64) -> String {
    format!(
        "v 0 0 0\nv {scale} 0 0\nv 0 {scale} 0\nv 0 0 {scale}\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
    )
}

/// Creates a FIFO with the system's `mkfifo`.
fn mkfifo(path: &Path) {
    let status = std::process::Command::new("mkfifo")
        .arg(path)
        .status()
        .expect("run mkfifo");
    assert!(status.success(), "mkfifo {}", path.display());
}

/// Runs `f` on another thread and fails the test if it takes longer than 20 s (a read that
/// blocks on a FIFO would never return).
fn within_time_limit<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (send, receive) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = send.send(f());
    });
    receive
        .recv_timeout(std::time::Duration::from_secs(20))
        .unwrap_or_else(|_| panic!("{what} hung"))
}

#[test]
fn a_library_never_walks_or_reads_out_of_its_directory() {
    let tmp = TempDir::new("library-escape");
    let lib = tmp.path().join("lib");
    fs::create_dir_all(&lib).expect("mkdir");
    fs::write(lib.join("good.obj"), tetra_obj(1.0)).expect("write");
    // Outside the library: a model the walk must not find, reached through `up -> ..`.
    let outside = tmp.path().join("outside");
    fs::create_dir_all(&outside).expect("mkdir");
    fs::write(outside.join("stray.obj"), tetra_obj(1.0)).expect("write");
    std::os::unix::fs::symlink("..", lib.join("up")).expect("symlink");
    std::os::unix::fs::symlink("/", lib.join("rootfs")).expect("symlink");
    let library = load_models(&lib, None, &LibraryOptions::default()).expect("loads");
    let ids: Vec<&str> = library.models.iter().map(|m| m.id.as_str()).collect();
    assert_eq!(ids, ["good.obj"]);

    // A model file that is a symlink out of the library is an error naming it, not read.
    fs::write(outside.join("secret.obj"), "SECRET-CONTENT\n").expect("write");
    std::os::unix::fs::symlink(outside.join("secret.obj"), lib.join("link.obj")).expect("symlink");
    let err = load_models(&lib, None, &LibraryOptions::default()).expect_err("escape");
    let message = err.to_string();
    assert!(matches!(err, LoadError::File { .. }), "{message}");
    assert!(
        message.contains("link.obj") && message.contains("outside"),
        "{message}"
    );
    assert!(!message.contains("SECRET"), "{message}");
    assert_eq!(
        fs::read_to_string(outside.join("secret.obj")).expect("read"),
        "SECRET-CONTENT\n"
    );
}

#[test]
fn devices_fifos_and_oversized_files_are_refused_before_reading() {
    let tmp = TempDir::new("special-files");
    let dir = tmp.path();
    std::os::unix::fs::symlink("/dev/zero", dir.join("zero.obj")).expect("symlink");
    mkfifo(&dir.join("pipe.obj"));
    // A sparse file one byte over the cap: its size is refused before a byte is read.
    let big = fs::File::create(dir.join("big.obj")).expect("create");
    big.set_len(synth::mesh::files::MAX_INPUT_FILE_BYTES + 1)
        .expect("sparse file");
    drop(big);
    for (name, problem) in [
        ("zero.obj", "not a regular file (a device)"),
        ("pipe.obj", "not a regular file (a FIFO)"),
        ("big.obj", "more than the 1073741824-byte limit"),
    ] {
        let path = dir.join(name);
        let err = within_time_limit(name, move || {
            load_model(&path, &file_units()).expect_err("refused")
        });
        let message = err.to_string();
        assert!(matches!(err, LoadError::File { .. }), "{message}");
        assert!(
            message.contains(name) && message.contains(problem),
            "{message}"
        );
    }
}

#[test]
fn gltf_uris_read_only_regular_files_inside_the_gltf_folder() {
    let tmp = TempDir::new("gltf-uris");
    let dir = tmp.path().join("model");
    fs::create_dir_all(&dir).expect("mkdir");
    fs::write(tmp.path().join("outside.bin"), b"SECRET-CONTENT-0123456789").expect("write");
    mkfifo(&dir.join("pipe.bin"));
    let (doc, _) = tetra_gltf(json!([{"mesh": 0}]), json!([0]));
    for uri in [
        "/dev/zero",
        "/dev/urandom",
        "file:///etc/passwd",
        "../outside.bin",
        "pipe.bin",
    ] {
        let mut doc = doc.clone();
        doc["buffers"][0]["uri"] = json!(uri);
        let path = dir.join("m.gltf");
        fs::write(&path, serde_json::to_vec(&doc).expect("json")).expect("write");
        let err = within_time_limit(uri, move || {
            load_model(&path, &file_units()).expect_err("refused")
        });
        let message = err.to_string();
        assert!(matches!(err, LoadError::Gltf { .. }), "{uri}: {message}");
        assert!(
            message.contains("buffers[0]")
                && (message.contains("not a regular file") || message.contains("resolves outside")),
            "{uri}: {message}"
        );
        assert!(
            !message.contains("SECRET") && !message.contains("root:"),
            "{message}"
        );
    }
}

#[test]
fn a_texture_bomb_is_refused_naming_the_file_and_the_model_keeps_its_colour() {
    let tmp = TempDir::new("texture-bomb");
    let dir = tmp.path();
    let bomb = png_bomb(22_000, 22_000, 1, 0);
    assert!(bomb.len() < 100);
    fs::write(dir.join("bomb.png"), &bomb).expect("write");
    fs::write(
        dir.join("m.mtl"),
        "newmtl wood\nKd 0.2 0.3 0.4\nmap_Kd bomb.png\n",
    )
    .expect("write");
    fs::write(
        dir.join("m.obj"),
        format!("mtllib m.mtl\nusemtl wood\n{}", tetra_obj(1.0)),
    )
    .expect("write");
    let model = load_model(&dir.join("m.obj"), &file_units()).expect("loads without the texture");
    assert_eq!(model.report.textures_missing, ["bomb.png"]);
    assert!(model.mesh.materials[0].base_color_texture.is_none());
    assert_eq!(model.mesh.materials[0].base_color, [0.2, 0.3, 0.4]);
    let warning = model
        .report
        .warnings
        .iter()
        .find(|w| w.contains("bomb.png"))
        .expect("a warning names the texture");
    assert!(
        warning.contains("22000 x 22000") && warning.contains("limit"),
        "{warning}"
    );
}

#[test]
fn absurd_scales_are_refused_at_load_time() {
    let tmp = TempDir::new("absurd-scales");
    let dir = tmp.path();
    for scale in [1e38, 1e-30] {
        let path = dir.join("m.obj");
        fs::write(&path, tetra_obj(scale)).expect("write");
        let err = load_model(&path, &file_units()).expect_err("absurd");
        let message = err.to_string();
        assert!(
            matches!(
                err,
                LoadError::Normalise {
                    problem: synth::mesh::normalise::NormaliseError::ImplausibleSize { .. },
                    ..
                }
            ),
            "{scale}: {message}"
        );
        assert!(
            message.contains("m.obj") && message.contains("accepted"),
            "{message}"
        );
    }
    // A catalog height of 1e9 cm (10,000 km).
    let path = dir.join("m.obj");
    fs::write(&path, tetra_obj(1.0)).expect("write");
    fs::write(dir.join("m.json"), r#"{"height_cm": 1e9}"#).expect("write");
    let err = load_model(&path, &LoadOptions::default()).expect_err("absurd catalog size");
    assert!(err.to_string().contains("accepted"), "{err}");
    // The limits themselves are accepted: 1 mm and 1 km.
    for height_m in [1e-3, 1e3] {
        fs::write(dir.join("m.json"), format!(r#"{{"height_m": {height_m}}}"#)).expect("write");
        let model = load_model(&path, &LoadOptions::default()).expect("plausible");
        assert!((model.report.extents_after_m[1] - height_m).abs() < 1e-9 * height_m.max(1.0));
    }
}

#[test]
fn out_of_range_texture_and_normal_indices_are_repaired_once_vertex_ones_rejected() {
    let tmp = TempDir::new("repair-indices");
    let dir = tmp.path();
    // Three texture coordinates and one normal; the second face names vt 4 and the third vn 2.
    let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\n\
                f 1/1 3/3 2/2\nf 1/4 2/2 4/3\nf 1//2 4//1 3//1\nf 2/2 3/3 4/1\n";
    let path = dir.join("m.obj");
    fs::write(&path, text).expect("write");
    let model = load_model(&path, &file_units()).expect("repaired");
    assert_eq!(model.report.repaired_faces, 2);
    assert_eq!(model.report.triangles, 4);
    let warnings: Vec<&String> = model
        .report
        .warnings
        .iter()
        .filter(|w| w.contains("do not exist"))
        .collect();
    assert_eq!(warnings.len(), 1, "{:?}", model.report.warnings);
    assert!(
        warnings[0].contains("line 10") && warnings[0].contains("texture coordinate 4 of 3"),
        "{}",
        warnings[0]
    );
    // A vertex index cannot be repaired.
    fs::write(&path, text.replace("f 2/2 3/3 4/1", "f 2/2 3/3 5/1")).expect("write");
    let err = load_model(&path, &file_units()).expect_err("bad vertex");
    assert!(
        matches!(
            err,
            LoadError::IndexOutOfRange {
                what: "vertex",
                index: 5,
                count: 4,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn a_huge_background_photo_stops_generate_before_the_output_exists() {
    let tmp = TempDir::new("background-bomb");
    let photos = tmp.path().join("photos");
    fs::create_dir_all(&photos).expect("mkdir");
    // 60000 x 60000 RGB8: 10.8 GB decoded, under 100 bytes on disk.
    fs::write(photos.join("huge.png"), png_bomb(60_000, 60_000, 8, 2)).expect("write");
    let out = tmp.path().join("out");
    let output = synth(&[
        "generate",
        "--quiet",
        "--n",
        "1",
        "--size",
        "64x64",
        "--out",
        out.to_str().expect("utf-8"),
        "--backgrounds",
        photos.to_str().expect("utf-8"),
    ]);
    let message = stderr(&output);
    assert_eq!(output.status.code(), Some(2), "{message}");
    assert!(
        message.contains("huge.png") && message.contains("60000 x 60000"),
        "{message}"
    );
    assert_eq!(message.trim().lines().count(), 1, "{message}");
    assert!(!out.exists(), "the output directory was created");
    assert_eq!(
        fs::read_dir(tmp.path()).expect("list").count(),
        1,
        "nothing but the photos beside the output"
    );
}
