//! Geometry shared by the renderer, the solver and the metrics: the 3D box and its corner order,
//! the GP2C 19-vector, and 2D boxes in continuous pixel coordinates.

mod box2;

pub use box2::Box2;

use nalgebra::Vector3;

use crate::camera::{CameraModel, Intrinsics, Pose};

/// The 8 corners of the object's 3D box `[-d/2, +d/2]^3` in the documented order: corner `k` is
/// `(sx*dx/2, sy*dy/2, sz*dz/2)` with `sx = +1 if k & 1 else -1`, `sy = +1 if k & 2 else -1`,
/// `sz = +1 if k & 4 else -1`.
pub fn box_corners(dims: &Vector3<f64>) -> [Vector3<f64>; 8] {
    std::array::from_fn(|k| {
        let sign = |bit: usize| if k & bit != 0 { 1.0 } else { -1.0 };
        Vector3::new(
            sign(1) * dims.x / 2.0,
            sign(2) * dims.y / 2.0,
            sign(4) * dims.z / 2.0,
        )
    })
}

/// The 12 edges of the 3D box as pairs of corner indices (corners that differ in one bit).
pub const BOX_EDGES: [[usize; 2]; 12] = [
    [0, 1],
    [2, 3],
    [4, 5],
    [6, 7],
    [0, 2],
    [1, 3],
    [4, 6],
    [5, 7],
    [0, 4],
    [1, 5],
    [2, 6],
    [3, 7],
];

/// Projections of the 8 box corners, or `None` if any corner is not in front of the camera.
pub fn project_box_corners(
    intrinsics: &Intrinsics,
    camera_from_object: &Pose,
    dims: &Vector3<f64>,
) -> Option<[[f64; 2]; 8]> {
    let corners = box_corners(dims);
    let mut out = [[0.0; 2]; 8];
    for (o, c) in out.iter_mut().zip(&corners) {
        let p = intrinsics.project(&camera_from_object.transform(c))?;
        *o = [p.x, p.y];
    }
    Some(out)
}

/// [`project_box_corners`] through a full camera (aspect, skew, principal point, lens
/// distortion); `None` when a corner is behind the camera or beyond the lens's valid field.
pub fn project_box_corners_through(
    camera: &CameraModel,
    camera_from_object: &Pose,
    dims: &Vector3<f64>,
) -> Option<[[f64; 2]; 8]> {
    let corners = box_corners(dims);
    let mut out = [[0.0; 2]; 8];
    for (o, c) in out.iter_mut().zip(&corners) {
        let p = camera.project(&camera_from_object.transform(c))?;
        *o = [p.x, p.y];
    }
    Some(out)
}

/// The GP2C 19-vector: the 8 projected corners `(u0, v0, ..., u7, v7)` in pixels, then
/// `(dx, dy, dz)` in metres.
pub fn vector19(corners_2d: &[[f64; 2]; 8], dims: &Vector3<f64>) -> [f64; 19] {
    let mut v = [0.0; 19];
    for (k, c) in corners_2d.iter().enumerate() {
        v[2 * k] = c[0];
        v[2 * k + 1] = c[1];
    }
    v[16] = dims.x;
    v[17] = dims.y;
    v[18] = dims.z;
    v
}

/// The visible box of instance `id` in a row-major instance mask `width` pixels wide, in
/// pixel-edge coordinates (a single pixel (i, j) gives `[i, j, i + 1, j + 1]`); `None` when no
/// pixel holds `id`.
pub fn visible_box(ids: &[u32], width: u32, id: u32) -> Option<Box2> {
    let width = width as usize;
    let mut bounds: Option<(usize, usize, usize, usize)> = None;
    for (i, _) in ids.iter().enumerate().filter(|&(_, &v)| v == id) {
        let (col, row) = (i % width, i / width);
        bounds = Some(match bounds {
            None => (col, row, col, row),
            Some((c0, r0, c1, r1)) => (c0.min(col), r0.min(row), c1.max(col), r1.max(row)),
        });
    }
    bounds.map(|(c0, r0, c1, r1)| {
        Box2::from([c0 as f64, r0 as f64, c1 as f64 + 1.0, r1 as f64 + 1.0])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corner_order_follows_the_bits() {
        let c = box_corners(&Vector3::new(2.0, 4.0, 6.0));
        assert_eq!(c[0], Vector3::new(-1.0, -2.0, -3.0));
        assert_eq!(c[1], Vector3::new(1.0, -2.0, -3.0));
        assert_eq!(c[2], Vector3::new(-1.0, 2.0, -3.0));
        assert_eq!(c[7], Vector3::new(1.0, 2.0, 3.0));
        for [a, b] in BOX_EDGES {
            assert_eq!((a ^ b).count_ones(), 1);
        }
    }
}
