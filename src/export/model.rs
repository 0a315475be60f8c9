//! Models in the frames the exports ship them in (Pix3D's model frame). The dataset's models
//! are read by [`crate::dataset::Dataset::models`].

use nalgebra::Vector3;

use crate::mesh::Mesh;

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

    fn vector(p: [f32; 3]) -> Vector3<f64> {
        Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
    }

    #[test]
    fn a_half_turn_about_y_keeps_the_winding_outward() {
        // The unit tetrahedron at the origin, outward winding, each vertex's normal pointing
        // away from the centroid.
        let positions = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ];
        let centroid = positions.iter().map(|&p| vector(p)).sum::<Vector3<f64>>() / 4.0;
        let normals = positions
            .iter()
            .map(|&p| {
                let n = (vector(p) - centroid).normalize();
                [n.x as f32, n.y as f32, n.z as f32]
            })
            .collect();
        let mesh = Mesh {
            positions,
            normals,
            uvs: vec![],
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            triangle_materials: vec![0; 4],
            materials: vec![],
        };
        let turn = nalgebra::Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, -1.0));
        let turned = rotated(&mesh, &turn);
        // Each face of the turned mesh, by its winding, faces the way its turned normals do.
        for t in &turned.triangles {
            let [a, b, c] = t.map(|i| vector(turned.positions[i as usize]));
            let face = (b - a).cross(&(c - a));
            for &i in t {
                assert!(face.dot(&vector(turned.normals[i as usize])) > 0.0);
            }
        }
        for (n, m) in turned.normals.iter().zip(&mesh.normals) {
            assert!((vector(*n) - turn * vector(*m)).norm() < 1e-6);
        }
        assert_eq!(turned.positions[1], [-1.0, 0.0, 0.0]);
        assert_eq!(turned.positions[3], [0.0, 0.0, -1.0]);
    }
}
