//! Reading a dataset's model files (`models/<id>.obj`, canonical object frame, metres) for the
//! exports that ship meshes (Pix3D, BOP) or need silhouettes.

use std::path::Path;

use nalgebra::Vector3;

use super::ExportError;
use crate::mesh::{Material, Mesh};

/// Loads every object of an OBJ file into one triangle mesh (polygons fanned into triangles).
/// Normals come from the file where it has one per vertex, otherwise they are the area-weighted
/// average of the adjacent faces' normals. Materials keep their names and diffuse colours where
/// the `.mtl` file can be read; otherwise every triangle gets one white material.
pub fn load_obj(path: &Path) -> Result<Mesh, ExportError> {
    let options = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, materials) = tobj::load_obj(path, &options).map_err(|e| ExportError::Model {
        path: path.to_owned(),
        detail: e.to_string(),
    })?;
    // A missing or broken .mtl file only costs the colours.
    let mut materials: Vec<Material> = materials
        .unwrap_or_default()
        .into_iter()
        .map(|m| Material {
            name: m.name,
            base_color: m.diffuse.unwrap_or([1.0; 3]),
            base_color_texture: None,
        })
        .collect();
    let default_material = materials.len() as u32;
    materials.push(Material {
        name: "default".into(),
        base_color: [1.0; 3],
        base_color_texture: None,
    });
    let mut mesh = Mesh {
        materials,
        ..Mesh::default()
    };
    let mut has_normals = true;
    for model in &models {
        let m = &model.mesh;
        let offset = u32::try_from(mesh.positions.len()).map_err(|_| ExportError::Model {
            path: path.to_owned(),
            detail: "more than 2^32 vertices".into(),
        })?;
        let vertex_count = m.positions.len() / 3;
        mesh.positions
            .extend(m.positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
        if m.normals.len() == m.positions.len() {
            mesh.normals
                .extend(m.normals.chunks_exact(3).map(|n| [n[0], n[1], n[2]]));
        } else {
            has_normals = false;
            mesh.normals
                .extend(std::iter::repeat_n([0.0; 3], vertex_count));
        }
        let material = m
            .material_id
            .map_or(default_material, |id| (id as u32).min(default_material));
        for tri in m.indices.chunks_exact(3) {
            mesh.triangles
                .push([tri[0] + offset, tri[1] + offset, tri[2] + offset]);
            mesh.triangle_materials.push(material);
        }
    }
    if !has_normals {
        mesh.normals = vertex_normals(&mesh);
    }
    // Drop the fallback material when no triangle uses it.
    if !mesh.triangle_materials.contains(&default_material) {
        mesh.materials.pop();
    }
    mesh.validate().map_err(|e| ExportError::Model {
        path: path.to_owned(),
        detail: e.to_string(),
    })?;
    Ok(mesh)
}

/// Area-weighted vertex normals (unit; `+z` for vertices no face with area touches).
pub fn vertex_normals(mesh: &Mesh) -> Vec<[f32; 3]> {
    let point = |i: u32| {
        let p = mesh.positions[i as usize];
        Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
    };
    let mut sums = vec![Vector3::<f64>::zeros(); mesh.positions.len()];
    for tri in &mesh.triangles {
        if tri.iter().any(|&i| i as usize >= mesh.positions.len()) {
            continue;
        }
        let (a, b, c) = (point(tri[0]), point(tri[1]), point(tri[2]));
        // The cross product's length is twice the area: the weighting comes for free.
        let n = (b - a).cross(&(c - a));
        for &i in tri {
            sums[i as usize] += n;
        }
    }
    sums.into_iter()
        .map(|n| {
            let n = n.try_normalize(0.0).unwrap_or(Vector3::z());
            [n.x as f32, n.y as f32, n.z as f32]
        })
        .collect()
}

/// The mesh with every vertex and normal mapped by a rotation (a proper one keeps the winding).
pub fn rotated(mesh: &Mesh, rotation: &nalgebra::Matrix3<f64>) -> Mesh {
    let map = |p: &[f32; 3]| {
        let q = rotation * Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        [q.x as f32, q.y as f32, q.z as f32]
    };
    Mesh {
        positions: mesh.positions.iter().map(map).collect(),
        normals: mesh.normals.iter().map(map).collect(),
        ..mesh.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unit tetrahedron at the origin, outward winding, with computed normals.
    fn tetrahedron() -> Mesh {
        let mut mesh = Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            normals: vec![],
            uvs: vec![],
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            triangle_materials: vec![0; 4],
            materials: vec![],
        };
        mesh.normals = vertex_normals(&mesh);
        mesh
    }

    #[test]
    fn obj_text_round_trips_through_tobj() {
        let mut mesh = tetrahedron();
        let dir = std::env::temp_dir().join(format!("synth-export-obj-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("tetra.obj");
        mesh.materials = vec![Material {
            name: "red paint".into(),
            base_color: [0.8, 0.1, 0.1],
            base_color_texture: None,
        }];
        crate::mesh::obj::write_obj(&mesh, &path, "a tetrahedron\nin metres").expect("write");
        let back = load_obj(&path).expect("load");
        // tobj may renumber vertices; the triangles' corner positions and normals must match.
        let corners = |m: &Mesh| -> Vec<[[f32; 3]; 3]> {
            m.triangles
                .iter()
                .map(|t| t.map(|i| m.positions[i as usize]))
                .collect()
        };
        assert_eq!(corners(&back), corners(&mesh));
        let normal_of = |m: &Mesh, p: [f32; 3]| {
            let i = m.positions.iter().position(|&q| q == p).expect("vertex");
            m.normals[i]
        };
        for &p in &mesh.positions {
            let (a, b) = (normal_of(&back, p), normal_of(&mesh, p));
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-6);
            }
        }
        // The vertex at the origin touches three faces whose outward normals are -x, -y, -z.
        let n0 = normal_of(&back, [0.0, 0.0, 0.0]);
        assert_eq!(back.materials.len(), 1);
        assert_eq!(back.materials[0].name, "red_paint");
        assert_eq!(back.materials[0].base_color, [0.8, 0.1, 0.1]);
        let expected = -1.0 / 3f32.sqrt();
        assert!(n0.iter().all(|&v| (v - expected).abs() < 1e-6), "{n0:?}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_half_turn_about_y_keeps_the_winding_outward() {
        let mesh = tetrahedron();
        let turned = rotated(
            &mesh,
            &nalgebra::Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, -1.0)),
        );
        // Recomputed normals of the rotated mesh equal the rotated normals: winding kept.
        for (a, b) in vertex_normals(&turned).iter().zip(&turned.normals) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-6);
            }
        }
        assert_eq!(turned.positions[1], [-1.0, 0.0, 0.0]);
        assert_eq!(turned.positions[3], [0.0, 0.0, -1.0]);
    }
}
