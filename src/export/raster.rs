//! Silhouettes of triangle meshes on the CPU: which pixel centres a projected mesh covers.
//!
//! Exports need silhouettes the dataset does not store: BOP's `mask/` (the object alone,
//! ignoring occluders) and its `px_count_all` and `bbox_obj`, counted on a canvas three times
//! the image size so that truncated parts count too. A pixel is covered when its centre
//! `(i + 0.5, j + 0.5)` lies inside or on the edge of a projected triangle, the same sampling
//! rule as the renderer (up to the renderer's tie-breaking on exact edges).
//!
//! Through a full camera (`fx != fy`, skew, lens distortion) a straight triangle edge is no
//! longer straight in the image, so [`ray_cast_silhouette`] tests each pixel centre's exact ray
//! (the camera's inverse) against the triangles in `f64` instead, as the renderer does for such
//! cameras (docs/cameras.md); the distortion is only checked invertible inside the image, so
//! that silhouette covers the image alone.

use nalgebra::Vector3;

use crate::camera::{CameraModel, Intrinsics, Pose};
use crate::mesh::Mesh;

/// A rectangle of the pixel grid: columns `x0 .. x0 + width`, rows `y0 .. y0 + height`; it may
/// start at negative indices to reach past the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PixelWindow {
    /// First column.
    pub x0: i64,
    /// First row.
    pub y0: i64,
    /// Number of columns.
    pub width: u32,
    /// Number of rows.
    pub height: u32,
}

impl PixelWindow {
    /// The image itself: `[0, width) x [0, height)`.
    pub fn image(width: u32, height: u32) -> Self {
        Self {
            x0: 0,
            y0: 0,
            width,
            height,
        }
    }

    /// The image with one image size of margin on every side (3x the size), as the BOP
    /// toolkit's `calc_gt_info.py` renders silhouettes of truncated objects.
    pub fn image_with_margin(width: u32, height: u32) -> Self {
        Self {
            x0: -i64::from(width),
            y0: -i64::from(height),
            width: width.saturating_mul(3),
            height: height.saturating_mul(3),
        }
    }

    /// Index of pixel `(x, y)` (image coordinates) in a row-major buffer of this window.
    pub fn index(&self, x: i64, y: i64) -> Option<usize> {
        let (dx, dy) = (x - self.x0, y - self.y0);
        (dx >= 0 && dy >= 0 && dx < i64::from(self.width) && dy < i64::from(self.height))
            .then(|| dy as usize * self.width as usize + dx as usize)
    }
}

/// The pixel positions of a mesh's vertices seen through a camera; `None` for vertices not in
/// front of it.
pub fn project_vertices(
    mesh: &Mesh,
    intrinsics: &Intrinsics,
    camera_from_object: &Pose,
) -> Vec<Option<[f64; 2]>> {
    mesh.positions
        .iter()
        .map(|p| {
            let point_in_object =
                nalgebra::Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            crate::camera::project_object_point(intrinsics, camera_from_object, &point_in_object)
                .map(|q| [q.x, q.y])
        })
        .collect()
}

/// Marks, in a row-major buffer of `window`, every pixel whose centre a projected triangle
/// covers. Triangles with a vertex behind the camera, or with a vertex index out of range,
/// are skipped; degenerate triangles cover nothing.
pub fn rasterise_silhouette(
    points_px: &[Option<[f64; 2]>],
    triangles: &[[u32; 3]],
    window: PixelWindow,
) -> Vec<bool> {
    let mut covered = vec![false; window.width as usize * window.height as usize];
    let x_end = window.x0 + i64::from(window.width);
    let y_end = window.y0 + i64::from(window.height);
    for tri in triangles {
        let corner = |k: usize| points_px.get(tri[k] as usize).copied().flatten();
        let (Some(a), Some(b), Some(c)) = (corner(0), corner(1), corner(2)) else {
            continue;
        };
        let area = edge(a, b, c);
        if area == 0.0 || !area.is_finite() {
            continue;
        }
        let sign = area.signum();
        let min_x = a[0].min(b[0]).min(c[0]);
        let max_x = a[0].max(b[0]).max(c[0]);
        let min_y = a[1].min(b[1]).min(c[1]);
        let max_y = a[1].max(b[1]).max(c[1]);
        // Pixel i's centre i + 0.5 is in [min, max] for i in ceil(min - 0.5) ..= floor(max - 0.5).
        let col_start = ((min_x - 0.5).ceil() as i64).max(window.x0);
        let col_end = (((max_x - 0.5).floor() as i64) + 1).min(x_end);
        let row_start = ((min_y - 0.5).ceil() as i64).max(window.y0);
        let row_end = (((max_y - 0.5).floor() as i64) + 1).min(y_end);
        for y in row_start..row_end {
            let py = y as f64 + 0.5;
            for x in col_start..col_end {
                let p = [x as f64 + 0.5, py];
                if sign * edge(a, b, p) >= 0.0
                    && sign * edge(b, c, p) >= 0.0
                    && sign * edge(c, a, p) >= 0.0
                    && let Some(i) = window.index(x, y)
                {
                    covered[i] = true;
                }
            }
        }
    }
    covered
}

/// Points sampled along each triangle edge to bound its curved image.
const EDGE_SAMPLES: usize = 16;

/// The pixel centres of the image (`camera`'s size) whose rays meet a triangle of `mesh` at
/// `camera_from_object` in front of the camera, row-major. Each triangle's candidate pixels
/// are the box of its edges' images (sampled, one pixel of margin); a triangle with a point
/// that does not project (behind the camera, or past the distortion's valid radius) tests
/// every pixel. A pixel whose ray cannot be found is not covered.
pub fn ray_cast_silhouette(
    camera: &CameraModel,
    mesh: &Mesh,
    camera_from_object: &Pose,
) -> Vec<bool> {
    let (width, height) = (camera.width() as usize, camera.height() as usize);
    let mut covered = vec![false; width * height];
    // Rays found on first use: most pixels are never a candidate.
    let mut rays: Vec<Option<Option<Vector3<f64>>>> = vec![None; width * height];
    let corners: Vec<Vector3<f64>> = mesh
        .positions
        .iter()
        .map(|p| camera_from_object.transform(&Vector3::new(p[0].into(), p[1].into(), p[2].into())))
        .collect();
    for tri in &mesh.triangles {
        let corner = |k: u32| corners.get(k as usize).copied();
        let (Some(a), Some(b), Some(c)) = (corner(tri[0]), corner(tri[1]), corner(tri[2])) else {
            continue;
        };
        if a.z <= 0.0 && b.z <= 0.0 && c.z <= 0.0 {
            continue;
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        let mut bounded = true;
        'edges: for (p, q) in [(a, b), (b, c), (c, a)] {
            for k in 0..EDGE_SAMPLES {
                let s = k as f64 / EDGE_SAMPLES as f64;
                match camera.project(&(p + (q - p) * s)) {
                    Some(px) => {
                        lo = [lo[0].min(px.x), lo[1].min(px.y)];
                        hi = [hi[0].max(px.x), hi[1].max(px.y)];
                    }
                    None => {
                        bounded = false;
                        break 'edges;
                    }
                }
            }
        }
        let (cols, rows) = if bounded {
            let span = |lo: f64, hi: f64, n: usize| {
                let start = ((lo - 1.5).ceil().max(0.0) as usize).min(n);
                let end = (((hi + 0.5).floor() + 1.0).max(0.0) as usize).min(n);
                start..end
            };
            (span(lo[0], hi[0], width), span(lo[1], hi[1], height))
        } else {
            (0..width, 0..height)
        };
        for row in rows {
            for col in cols.clone() {
                let i = row * width + col;
                if covered[i] {
                    continue;
                }
                let ray = *rays[i]
                    .get_or_insert_with(|| camera.ray(col as f64 + 0.5, row as f64 + 0.5).ok());
                if ray.is_some_and(|d| ray_meets_triangle(&d, &a, &b, &c)) {
                    covered[i] = true;
                }
            }
        }
    }
    covered
}

/// Whether the ray from the camera centre along `d` meets the triangle `(a, b, c)` in front of
/// the camera (Moller-Trumbore, edges included down to rounding).
fn ray_meets_triangle(
    d: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> bool {
    const INSIDE: f64 = -1e-9;
    let (e1, e2) = (b - a, c - a);
    let p = d.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < 1e-300 {
        return false;
    }
    let inv = 1.0 / det;
    let s = -a;
    let u = s.dot(&p) * inv;
    if !(INSIDE..=1.0 - INSIDE).contains(&u) {
        return false;
    }
    let q = s.cross(&e1);
    let v = d.dot(&q) * inv;
    if v < INSIDE || u + v > 1.0 - INSIDE {
        return false;
    }
    e2.dot(&q) * inv > 0.0
}

/// Twice the signed area of the triangle `(a, b, p)`.
fn edge(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_covers_the_pixel_centres_inside_it() {
        // Two triangles covering [1, 4) x [2, 5): pixel centres 1.5..3.5 by 2.5..4.5.
        let points = [
            Some([1.0, 2.0]),
            Some([4.0, 2.0]),
            Some([4.0, 5.0]),
            Some([1.0, 5.0]),
        ];
        // Opposite windings: the rule must not depend on it.
        let covered =
            rasterise_silhouette(&points, &[[0, 1, 2], [0, 3, 2]], PixelWindow::image(6, 6));
        let count = covered.iter().filter(|&&c| c).count();
        assert_eq!(count, 9);
        for y in 0..6i64 {
            for x in 0..6i64 {
                let inside = (1..4).contains(&x) && (2..5).contains(&y);
                assert_eq!(covered[(y * 6 + x) as usize], inside, "pixel ({x}, {y})");
            }
        }
    }

    #[test]
    fn a_margin_window_counts_pixels_past_the_image() {
        // A triangle straddling the left edge: half of its pixels are at negative columns.
        let points = [Some([-4.0, 0.0]), Some([4.0, 0.0]), Some([0.0, 8.0])];
        let inside = rasterise_silhouette(&points, &[[0, 1, 2]], PixelWindow::image(10, 10));
        let all = rasterise_silhouette(
            &points,
            &[[0, 1, 2]],
            PixelWindow::image_with_margin(10, 10),
        );
        let n_inside = inside.iter().filter(|&&c| c).count();
        let n_all = all.iter().filter(|&&c| c).count();
        // The area is 32 px^2; by symmetry about x = 0 half of the centres are at x < 0.
        assert!((n_all as f64 - 32.0).abs() <= 4.0, "{n_all}");
        assert_eq!(n_all, 2 * n_inside);
    }

    #[test]
    fn triangles_behind_the_camera_are_skipped() {
        let points = [Some([0.0, 0.0]), None, Some([5.0, 5.0])];
        let covered =
            rasterise_silhouette(&points, &[[0, 1, 2], [0, 7, 2]], PixelWindow::image(5, 5));
        assert!(covered.iter().all(|&c| !c));
    }
}
