//! The OBJ and GLB writers read back by independent readers (tobj, the gltf crate) on
//! procedural models: names, colours, positions, normals, textures and triangles survive.

use std::collections::HashMap;
use std::fs;
use std::io::BufReader;
use std::path::Path;
use std::sync::Arc;

use synth::category::Category;
use synth::mesh::glb::{GlbBuildError, GlbMetadata, glb_bytes};
use synth::mesh::obj::{ObjError, obj_material_name, obj_text, read_obj, write_obj};
use synth::mesh::{MeshError, Texture};
use synth::procedural;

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
            let model = procedural::build_model(category, seed);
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
    let mut mesh = procedural::build_model(Category::Sofa, 0).mesh;
    mesh.materials[0].name = "seat cushion".into();
    mesh.materials[1].name = "seat_cushion".into();
    let (_, mtl) = obj_text(&mesh, "m", "m.mtl", "").expect("valid mesh");
    assert!(mtl.contains("newmtl seat_cushion\n"));
    assert!(mtl.contains("newmtl seat_cushion_2\n"));
}

#[test]
fn textured_meshes_write_their_textures_and_read_back() {
    let mut mesh = procedural::build_model(Category::Car, 2).mesh;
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
    let read = read_obj(&dir.join("m.obj"), None).expect("read back");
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
fn an_invalid_mesh_is_refused_as_obj_with_the_file_name() {
    let mut mesh = procedural::build_model(Category::Chair, 0).mesh;
    mesh.normals.pop();
    let err = write_obj(&mesh, Path::new("/nonexistent/x.obj"), "").expect_err("invalid");
    assert!(matches!(err, ObjError::InvalidMesh { .. }));
    assert!(err.to_string().contains("x.obj"), "{err}");
}

fn word(bytes: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
}

#[test]
fn glb_container_header_and_chunks_are_aligned() {
    let mesh = procedural::build_model(Category::Table, 1).mesh;
    let bytes = glb_bytes(&mesh, &GlbMetadata::default()).expect("valid mesh");
    assert_eq!(word(&bytes, 0), u32::from_le_bytes(*b"glTF"));
    assert_eq!(word(&bytes, 4), 2);
    assert_eq!(word(&bytes, 8) as usize, bytes.len());
    let json_len = word(&bytes, 12) as usize;
    assert_eq!(word(&bytes, 16), u32::from_le_bytes(*b"JSON"));
    assert_eq!(json_len % 4, 0);
    let bin_at = 20 + json_len;
    assert_eq!(word(&bytes, bin_at), (bytes.len() - bin_at - 8) as u32);
    assert_eq!(word(&bytes, bin_at + 4), u32::from_le_bytes(*b"BIN\0"));
    assert_eq!(bytes.len() % 4, 0);
}

#[test]
fn procedural_models_read_back_through_gltf() {
    for category in Category::ALL {
        for seed in 0..3 {
            let model = procedural::build_model(category, seed);
            let mesh = &model.mesh;
            let metadata = GlbMetadata {
                node_name: "node".into(),
                mesh_name: model.variant.clone(),
                extras: Some(serde_json::json!({ "seed": model.seed })),
            };
            let bytes = glb_bytes(mesh, &metadata).expect("valid mesh");
            let validated = gltf::Gltf::from_slice(&bytes).expect("valid glTF");
            assert_eq!(validated.document.meshes().count(), 1);
            let (document, buffers, _) = gltf::import_slice(&bytes).expect("imports");
            let read_mesh = document.meshes().next().expect("one mesh");
            assert_eq!(read_mesh.name(), Some(model.variant.as_str()));

            let mut triangles = 0;
            for primitive in read_mesh.primitives() {
                assert_eq!(primitive.mode(), gltf::mesh::Mode::Triangles);
                let material_index = primitive.material().index().expect("a material");
                let material = &mesh.materials[material_index];
                let pbr = primitive.material().pbr_metallic_roughness();
                let [r, g, b] = material.base_color;
                assert_eq!(pbr.base_color_factor(), [r, g, b, 1.0]);
                assert_eq!(primitive.material().name(), Some(material.name.as_str()));

                let reader = primitive.reader(|buffer| Some(&buffers[buffer.index()]));
                let positions: Vec<[f32; 3]> =
                    reader.read_positions().expect("positions").collect();
                let normals: Vec<[f32; 3]> = reader.read_normals().expect("normals").collect();
                assert_eq!(positions.len(), mesh.positions.len());
                for (read, original) in positions.iter().zip(&mesh.positions) {
                    for a in 0..3 {
                        assert!((read[a] - original[a]).abs() <= POSITION_TOLERANCE_M);
                    }
                }
                assert_eq!(normals, mesh.normals);

                let indices: Vec<u32> = match reader.read_indices().expect("indices") {
                    gltf::mesh::util::ReadIndices::U32(it) => it.collect(),
                    _ => panic!("indices are u32"),
                };
                let expected: Vec<u32> = mesh
                    .triangles
                    .iter()
                    .zip(&mesh.triangle_materials)
                    .filter(|&(_, &m)| m as usize == material_index)
                    .flat_map(|(t, _)| *t)
                    .collect();
                assert_eq!(indices, expected);
                triangles += indices.len() / 3;

                let bounds = primitive.bounding_box();
                let (min, max) = mesh.aabb();
                for a in 0..3 {
                    assert!((f64::from(bounds.min[a]) - min[a]).abs() < 1e-6);
                    assert!((f64::from(bounds.max[a]) - max[a]).abs() < 1e-6);
                }
            }
            assert_eq!(triangles, mesh.triangle_count(), "{}", model.variant);
        }
    }
}

#[test]
fn an_invalid_mesh_is_refused_as_glb() {
    let mut mesh = procedural::build_model(Category::Bed, 0).mesh;
    mesh.triangle_materials.pop();
    assert!(matches!(
        glb_bytes(&mesh, &GlbMetadata::default()),
        Err(GlbBuildError::InvalidMesh(MeshError::LengthMismatch { .. }))
    ));
}
