//! PLY triangle meshes as the BOP toolkit's `inout.load_ply` reads them: binary little endian,
//! `float` x, y, z and nx, ny, nz per vertex, `list uchar int vertex_indices` per face.

/// The PLY header up to the vertex count.
const HEADER_START: &str = "ply\nformat binary_little_endian 1.0\n";

/// Encodes a triangle mesh as binary little-endian PLY bytes.
///
/// `positions` and `normals` are per vertex (in the caller's unit, millimetres for BOP);
/// `normals` may be empty, in which case no normal properties are written.
pub fn encode_ply(
    positions: &[[f32; 3]],
    normals: &[[f32; 3]],
    triangles: &[[u32; 3]],
    comment: &str,
) -> Vec<u8> {
    let with_normals = !normals.is_empty() && normals.len() == positions.len();
    let mut header = String::from(HEADER_START);
    for line in comment.lines() {
        header.push_str("comment ");
        header.push_str(line);
        header.push('\n');
    }
    header.push_str(&format!("element vertex {}\n", positions.len()));
    for axis in ["x", "y", "z"] {
        header.push_str(&format!("property float {axis}\n"));
    }
    if with_normals {
        for axis in ["nx", "ny", "nz"] {
            header.push_str(&format!("property float {axis}\n"));
        }
    }
    header.push_str(&format!("element face {}\n", triangles.len()));
    header.push_str("property list uchar int vertex_indices\nend_header\n");

    let vertex_bytes = if with_normals { 24 } else { 12 };
    let mut out =
        Vec::with_capacity(header.len() + positions.len() * vertex_bytes + triangles.len() * 13);
    out.extend_from_slice(header.as_bytes());
    for (i, p) in positions.iter().enumerate() {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
        if with_normals {
            for v in &normals[i] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    for tri in triangles {
        out.push(3);
        for &index in tri {
            // PLY's `int` is signed 32-bit; vertex counts beyond i32::MAX are not representable.
            let index = i32::try_from(index).unwrap_or(i32::MAX);
            out.extend_from_slice(&index.to_le_bytes());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_body_have_the_documented_layout() {
        let positions = [[0.0, 0.0, 0.0], [1000.0, 0.0, 0.0], [0.0, 500.0, -2.5]];
        let normals = [[0.0, 0.0, 1.0]; 3];
        let bytes = encode_ply(&positions, &normals, &[[0, 1, 2]], "units: mm");
        let end = b"end_header\n";
        let split = bytes
            .windows(end.len())
            .position(|w| w == end)
            .expect("header end")
            + end.len();
        let header = std::str::from_utf8(&bytes[..split]).expect("ASCII header");
        assert!(header.starts_with("ply\nformat binary_little_endian 1.0\ncomment units: mm\n"));
        assert!(header.contains("element vertex 3\n"));
        assert!(header.contains("property float nz\n"));
        assert!(header.contains("element face 1\nproperty list uchar int vertex_indices\n"));
        let body = &bytes[split..];
        assert_eq!(body.len(), 3 * 24 + 13);
        let f = |offset: usize| {
            f32::from_le_bytes(body[offset..offset + 4].try_into().expect("4 bytes"))
        };
        assert_eq!(f(24), 1000.0);
        assert_eq!(f(48 + 4), 500.0);
        assert_eq!(f(48 + 8), -2.5);
        assert_eq!(body[72], 3);
        let index = |k: usize| {
            i32::from_le_bytes(body[73 + 4 * k..77 + 4 * k].try_into().expect("4 bytes"))
        };
        assert_eq!([index(0), index(1), index(2)], [0, 1, 2]);
    }

    #[test]
    fn normals_are_optional() {
        let bytes = encode_ply(&[[1.0, 2.0, 3.0]; 3], &[], &[[0, 1, 2]], "");
        let text = String::from_utf8_lossy(&bytes);
        assert!(!text.contains("property float nx"));
        assert!(!text.contains("comment"));
    }
}
