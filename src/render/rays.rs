//! Frames through cameras a pinhole rasteriser cannot place: the per-pixel rays, the wider
//! pinhole visibility buffer that covers them, and the exact `f64` ray casts against the
//! triangles it names.
//!
//! A camera with lens distortion maps straight lines to curves, so its pixels are not the
//! cells of any pinhole image. [`crate::render::Renderer::render_rays`] rasterises a pinhole
//! image ([`PixelRays::pinhole`]) wide enough to hold every output pixel's ray and at least as
//! dense as the output everywhere, writing per pinhole pixel the instance and triangle seen at
//! its centre. For each output pixel, the triangles seen at the 3 x 3 pinhole pixels around its
//! ray are the candidates; the ray is intersected with each in `f64` and the nearest hit wins.
//! So the location field, mask and depth describe the surface point on each pixel's own ray
//! (docs/cameras.md gives the accuracy and the failure cases). The colour is the pinhole colour
//! image resampled bilinearly at the rays.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::camera::{Intrinsics, Pose};

/// Pinhole pixels of margin around the rays' extent, so that every 3 x 3 neighbourhood lies
/// inside the visibility buffer.
const MARGIN_PX: f64 = 2.0;

/// The visibility buffer's sides are multiples of this many pixels.
const TARGET_GRAIN_PX: u32 = 64;

/// The visibility buffer's side is at most this many times the output's larger side; beyond
/// it the buffer gets coarser than the output where the rays spread most (docs/cameras.md).
pub const MAX_PINHOLE_SCALE: f64 = 4.0;

/// A ray counts as hitting a triangle down to this barycentric coordinate, so that a ray
/// through an edge shared by two triangles hits at least one of them despite rounding.
const INSIDE_BARYCENTRIC: f64 = -1e-9;

/// Rays with a determinant below this (relative to the triangle's edge lengths) run parallel
/// to the triangle's plane and miss it.
const PARALLEL_DETERMINANT: f64 = 1e-14;

/// The ray through every pixel centre of an image, as normalised camera coordinates
/// `(x / z, y / z)`: the pixel centre `(i + 0.5, j + 0.5)` sees the points `z * (x, y, 1)`.
#[derive(Clone, Debug, PartialEq)]
pub struct PixelRays {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Row-major, top row first: `(x / z, y / z)` of each pixel centre's ray.
    pub rays: Vec<[f64; 2]>,
}

impl PixelRays {
    /// The rays of a `width` x `height` image from `ray_at`, which maps a pixel position
    /// `(u, v)` to its normalised ray `(x / z, y / z)`; evaluated at every pixel centre, rows
    /// in parallel.
    pub fn from_fn(width: u32, height: u32, ray_at: impl Fn(f64, f64) -> [f64; 2] + Sync) -> Self {
        let w = width as usize;
        let mut rays = vec![[0.0; 2]; w * height as usize];
        rays.par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(row, out)| {
                let v = row as f64 + 0.5;
                for (col, ray) in out.iter_mut().enumerate() {
                    *ray = ray_at(col as f64 + 0.5, v);
                }
            });
        Self {
            width,
            height,
            rays,
        }
    }

    /// [`Self::from_fn`] with a guess for each pixel's ray handed to `ray_at`, for solvers that
    /// start from a nearby answer: the left neighbour's ray extrapolated linearly from the two
    /// before it (the left neighbour's alone at the second pixel, `None` at the start of a row
    /// and after a pixel without a ray). Rows in parallel, so each row's sequence, and the
    /// result, does not depend on the thread count.
    pub fn from_fn_along_rows(
        width: u32,
        height: u32,
        ray_at: impl Fn(f64, f64, Option<[f64; 2]>) -> [f64; 2] + Sync,
    ) -> Self {
        let w = width as usize;
        let mut rays = vec![[0.0; 2]; w * height as usize];
        rays.par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(row, out)| {
                let v = row as f64 + 0.5;
                let (mut last, mut before): (Option<[f64; 2]>, Option<[f64; 2]>) = (None, None);
                for (col, ray) in out.iter_mut().enumerate() {
                    let guess = match (last, before) {
                        (Some(a), Some(b)) => Some([2.0 * a[0] - b[0], 2.0 * a[1] - b[1]]),
                        (Some(a), None) => Some(a),
                        _ => None,
                    };
                    *ray = ray_at(col as f64 + 0.5, v, guess);
                    before = last;
                    last = ray.iter().all(|c| c.is_finite()).then_some(*ray);
                    if last.is_none() {
                        before = None;
                    }
                }
            });
        Self {
            width,
            height,
            rays,
        }
    }

    /// The pinhole camera of the visibility buffer: square pixels no larger (in normalised
    /// coordinates) than the closest two neighbouring rays, a principal point and size that
    /// hold every ray with 2 pixels to spare, each side at most `max_side_px` and
    /// [`MAX_PINHOLE_SCALE`] times the output's larger side (coarser focal length then).
    pub fn pinhole(&self, max_side_px: u32) -> Intrinsics {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let mut spacing = f64::INFINITY;
        for row in 0..h {
            for col in 0..w {
                let [x, y] = self.rays[row * w + col];
                lo = [lo[0].min(x), lo[1].min(y)];
                hi = [hi[0].max(x), hi[1].max(y)];
                let mut neighbour = |other: [f64; 2]| {
                    let d = (other[0] - x).hypot(other[1] - y);
                    if d > 0.0 {
                        spacing = spacing.min(d);
                    }
                };
                if col + 1 < w {
                    neighbour(self.rays[row * w + col + 1]);
                }
                if row + 1 < h {
                    neighbour(self.rays[(row + 1) * w + col]);
                }
            }
        }
        if !spacing.is_finite() {
            spacing = 1.0;
        }
        let cap = (f64::from(max_side_px.saturating_sub(TARGET_GRAIN_PX)) - 1.0)
            .min(MAX_PINHOLE_SCALE * f64::from(self.width.max(self.height)))
            .max(1.0);
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(0.0);
        let mut f_px = 1.0 / spacing;
        if extent * f_px + 2.0 * MARGIN_PX + 1.0 > cap {
            f_px = ((cap - 2.0 * MARGIN_PX - 1.0) / extent).max(1.0);
        }
        // Sides rounded up to a multiple of TARGET_GRAIN_PX (extra margin on the right and at
        // the bottom), so that frames of similar cameras reuse the renderer's targets.
        let side = |lo: f64, hi: f64| {
            let px = ((hi - lo) * f_px + 2.0 * MARGIN_PX).ceil().max(1.0) as u32;
            px.div_ceil(TARGET_GRAIN_PX)
                .saturating_mul(TARGET_GRAIN_PX)
                .min(max_side_px.max(1))
        };
        Intrinsics {
            f_px,
            cx: MARGIN_PX - lo[0] * f_px,
            cy: MARGIN_PX - lo[1] * f_px,
            width: side(lo[0], hi[0]),
            height: side(lo[1], hi[1]),
        }
    }
}

/// How many rings of neighbours around the seen triangles a ray that hits none of them tries.
const SLIVER_RINGS: usize = 2;

/// For each triangle of a model, the triangles that share a corner with it (by position), so
/// that a ray through a sliver no visibility pixel centre sees (a face seen almost edge-on)
/// still finds it beside the triangles that are seen.
#[derive(Debug, Default)]
pub(super) struct TriangleNeighbours {
    /// Triangle `t`'s neighbours are `list[offsets[t]..offsets[t + 1]]`.
    offsets: Vec<u32>,
    list: Vec<u32>,
}

impl TriangleNeighbours {
    /// The neighbours of every triangle of `corners`.
    pub(super) fn of(corners: &[[[f32; 3]; 3]]) -> Self {
        let mut by_corner: std::collections::HashMap<[u32; 3], Vec<u32>> =
            std::collections::HashMap::new();
        for (t, triangle) in corners.iter().enumerate() {
            for corner in triangle {
                by_corner
                    .entry(corner.map(f32::to_bits))
                    .or_default()
                    .push(t as u32);
            }
        }
        let mut offsets = Vec::with_capacity(corners.len() + 1);
        let mut list = Vec::new();
        offsets.push(0);
        for (t, triangle) in corners.iter().enumerate() {
            let start = list.len();
            for corner in triangle {
                for &n in &by_corner[&corner.map(f32::to_bits)] {
                    if n != t as u32 && !list[start..].contains(&n) {
                        list.push(n);
                    }
                }
            }
            offsets.push(list.len() as u32);
        }
        Self { offsets, list }
    }

    fn of_triangle(&self, triangle: u32) -> &[u32] {
        let t = triangle as usize;
        match (self.offsets.get(t), self.offsets.get(t + 1)) {
            (Some(&a), Some(&b)) => &self.list[a as usize..b as usize],
            _ => &[],
        }
    }
}

/// One object of a frame as the ray casts see it: its triangles and where the camera is.
pub(super) struct CastObject<'a> {
    corners: &'a [[[f32; 3]; 3]],
    neighbours: &'a TriangleNeighbours,
    object_from_camera: Matrix3<f64>,
    camera_centre_in_object: Vector3<f64>,
    instance_id: u32,
}

impl<'a> CastObject<'a> {
    pub(super) fn new(
        corners: &'a [[[f32; 3]; 3]],
        neighbours: &'a TriangleNeighbours,
        camera_from_object: &Pose,
        instance_id: u32,
    ) -> Self {
        let object_from_camera = camera_from_object.rotation.inverse();
        Self {
            corners,
            neighbours,
            object_from_camera: *object_from_camera.matrix(),
            camera_centre_in_object: -(object_from_camera * camera_from_object.translation),
            instance_id,
        }
    }

    /// The ray parameter `s` (the hit's camera z) and the object-frame hit point of the ray
    /// `s * (x, y, 1)` with triangle `triangle`, if it hits it in front of the camera.
    fn hit(&self, triangle: u32, ray: [f64; 2]) -> Option<(f64, Vector3<f64>)> {
        let [a, b, c] = self
            .corners
            .get(triangle as usize)?
            .map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])));
        let origin = self.camera_centre_in_object;
        let direction = self.object_from_camera * Vector3::new(ray[0], ray[1], 1.0);
        let e1 = b - a;
        let e2 = c - a;
        let p = direction.cross(&e2);
        let det = e1.dot(&p);
        let scale = e1.norm() * e2.norm() * direction.norm();
        if det.abs() <= PARALLEL_DETERMINANT * scale {
            return None;
        }
        let to_origin = origin - a;
        let u = to_origin.dot(&p) / det;
        let q = to_origin.cross(&e1);
        let v = direction.dot(&q) / det;
        let s = e2.dot(&q) / det;
        let inside =
            u >= INSIDE_BARYCENTRIC && v >= INSIDE_BARYCENTRIC && 1.0 - u - v >= INSIDE_BARYCENTRIC;
        (inside && s > 0.0).then(|| (s, origin + direction * s))
    }
}

/// The instance and triangle ids of a visibility buffer, as read back: the triangle index
/// travels as the bits of the X channel.
pub(super) struct ReadBackIds<'a> {
    pub(super) width: u32,
    pub(super) points_in_object: &'a [[f32; 3]],
    pub(super) instance_ids: &'a [u32],
}

impl ReadBackIds<'_> {
    /// Up to nine distinct `(instance id, triangle)` pairs seen at the 3 x 3 pinhole pixels
    /// around the position `(u, v)`.
    fn candidates(&self, u: f64, v: f64, out: &mut Vec<(u32, u32)>) {
        out.clear();
        let height = self.instance_ids.len() / self.width.max(1) as usize;
        let (i, j) = (u.floor() as i64, v.floor() as i64);
        for jj in (j - 1)..=(j + 1) {
            for ii in (i - 1)..=(i + 1) {
                if ii < 0 || jj < 0 || ii >= i64::from(self.width) || jj >= height as i64 {
                    continue;
                }
                let k = jj as usize * self.width as usize + ii as usize;
                let id = self.instance_ids[k];
                if id == 0 {
                    continue;
                }
                let pair = (id, self.points_in_object[k][0].to_bits());
                if !out.contains(&pair) {
                    out.push(pair);
                }
            }
        }
    }
}

/// The location field and instance ids of the output image.
pub(super) struct Cast {
    pub(super) points_in_object: Vec<[f32; 3]>,
    pub(super) instance_ids: Vec<u32>,
}

/// The nearest hit of `ray` among the candidates around it: instance id and object point.
fn nearest_hit(
    ray: [f64; 2],
    pinhole: &Intrinsics,
    ids: &ReadBackIds<'_>,
    objects: &[CastObject<'_>],
    candidates: &mut Vec<(u32, u32)>,
) -> Option<(u32, Vector3<f64>)> {
    let u = pinhole.f_px * ray[0] + pinhole.cx;
    let v = pinhole.f_px * ray[1] + pinhole.cy;
    ids.candidates(u, v, candidates);
    let mut best: Option<(f64, u32, Vector3<f64>)> = None;
    let consider =
        |best: &mut Option<(f64, u32, Vector3<f64>)>, object: &CastObject<'_>, triangle: u32| {
            if let Some((s, point)) = object.hit(triangle, ray)
                && best.is_none_or(|(s_best, _, _)| s < s_best)
            {
                *best = Some((s, object.instance_id, point));
            }
        };
    for &(id, triangle) in candidates.iter() {
        if let Some(object) = objects.iter().find(|o| o.instance_id == id) {
            consider(&mut best, object, triangle);
        }
    }
    // A sliver beside the seen triangles (a face almost edge-on, thinner than a visibility
    // pixel) may hold the hit: their neighbours are the candidates, then the neighbours'
    // neighbours.
    for ring in 1..=SLIVER_RINGS {
        if best.is_some() {
            break;
        }
        for &(id, triangle) in candidates.iter() {
            let Some(object) = objects.iter().find(|o| o.instance_id == id) else {
                continue;
            };
            for &n in object.neighbours.of_triangle(triangle) {
                if ring == 1 {
                    consider(&mut best, object, n);
                } else {
                    for &m in object.neighbours.of_triangle(n) {
                        consider(&mut best, object, m);
                    }
                }
            }
        }
    }
    best.map(|(_, id, point)| (id, point))
}

/// Casts every output ray against the candidates the visibility buffer `ids` names.
pub(super) fn cast_rays(
    rays: &PixelRays,
    pinhole: &Intrinsics,
    ids: &ReadBackIds<'_>,
    objects: &[CastObject<'_>],
) -> Cast {
    let n = rays.rays.len();
    let mut points_in_object = vec![[0f32; 3]; n];
    let mut instance_ids = vec![0u32; n];
    let w = (rays.width as usize).max(1);
    points_in_object
        .par_chunks_mut(w)
        .zip(instance_ids.par_chunks_mut(w))
        .zip(rays.rays.par_chunks(w))
        .for_each_init(Vec::new, |candidates, ((points, out_ids), row)| {
            for ((point, id), &ray) in points.iter_mut().zip(out_ids).zip(row) {
                if let Some((hit_id, p)) = nearest_hit(ray, pinhole, ids, objects, candidates) {
                    *id = hit_id;
                    *point = [p.x as f32, p.y as f32, p.z as f32];
                }
            }
        });
    Cast {
        points_in_object,
        instance_ids,
    }
}

/// The output pixels whose ray hits `object` when it is drawn alone (`alone` its visibility
/// buffer).
pub(super) fn count_hits(
    rays: &PixelRays,
    pinhole: &Intrinsics,
    alone: &ReadBackIds<'_>,
    object: &CastObject<'_>,
) -> u64 {
    let w = (rays.width as usize).max(1);
    rays.rays
        .par_chunks(w)
        .map_init(Vec::new, |candidates, row| {
            row.iter()
                .filter(|&&ray| {
                    nearest_hit(
                        ray,
                        pinhole,
                        alone,
                        std::slice::from_ref(object),
                        candidates,
                    )
                    .is_some()
                })
                .count() as u64
        })
        .sum()
}

/// The pinhole colour image `color_srgb` (sRGB8 RGBA, `pinhole`'s size) resampled bilinearly
/// at every output ray.
pub(super) fn resample_color(rays: &PixelRays, pinhole: &Intrinsics, color_srgb: &[u8]) -> Vec<u8> {
    let (pw, ph) = (i64::from(pinhole.width), i64::from(pinhole.height));
    let texel = |i: i64, j: i64| -> [f32; 4] {
        let k = (j.clamp(0, ph - 1) * pw + i.clamp(0, pw - 1)) as usize * 4;
        let c = &color_srgb[k..k + 4];
        [c[0], c[1], c[2], c[3]].map(f32::from)
    };
    let w = (rays.width as usize).max(1);
    let mut color = vec![0u8; rays.rays.len() * 4];
    color
        .par_chunks_mut(w * 4)
        .zip(rays.rays.par_chunks(w))
        .for_each(|(out, row)| {
            for (pixel, &[x, y]) in out.chunks_exact_mut(4).zip(row) {
                let u = pinhole.f_px * x + pinhole.cx - 0.5;
                let v = pinhole.f_px * y + pinhole.cy - 0.5;
                let (i, j) = (u.floor(), v.floor());
                let (fu, fv) = ((u - i) as f32, (v - j) as f32);
                let (i, j) = (i as i64, j as i64);
                let [t00, t10, t01, t11] = [
                    texel(i, j),
                    texel(i + 1, j),
                    texel(i, j + 1),
                    texel(i + 1, j + 1),
                ];
                for c in 0..4 {
                    let top = t00[c] + (t10[c] - t00[c]) * fu;
                    let bottom = t01[c] + (t11[c] - t01[c]) * fu;
                    pixel[c] = (top + (bottom - top) * fv).round().clamp(0.0, 255.0) as u8;
                }
            }
        });
    color
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pinhole_of_a_pinhole_camera_has_its_focal_length_and_holds_every_ray() {
        let camera = Intrinsics {
            f_px: 400.0,
            cx: 100.0,
            cy: 70.0,
            width: 160,
            height: 120,
        };
        let rays = PixelRays::from_fn(160, 120, |u, v| {
            [(u - camera.cx) / camera.f_px, (v - camera.cy) / camera.f_px]
        });
        let pinhole = rays.pinhole(8192);
        // Spacing 1 / f between neighbouring rays, up to rounding.
        assert!((pinhole.f_px - 400.0).abs() < 1e-6, "{}", pinhole.f_px);
        for &[x, y] in &rays.rays {
            let u = pinhole.f_px * x + pinhole.cx;
            let v = pinhole.f_px * y + pinhole.cy;
            assert!(u >= MARGIN_PX - 1e-9 && u <= f64::from(pinhole.width) - MARGIN_PX + 1e-9);
            assert!(v >= MARGIN_PX - 1e-9 && v <= f64::from(pinhole.height) - MARGIN_PX + 1e-9);
        }
    }

    #[test]
    fn a_spread_too_wide_for_the_cap_gets_a_coarser_pinhole() {
        // Spacing 0.1 near the centre, extent 2 sinh(5) ~ 148: 1480 px at full density.
        let rays = PixelRays::from_fn(100, 100, |u, v| {
            [((u - 50.0) / 10.0).sinh(), ((v - 50.0) / 10.0).sinh()]
        });
        let pinhole = rays.pinhole(8192);
        assert!(f64::from(pinhole.width) <= MAX_PINHOLE_SCALE * 100.0 + f64::from(TARGET_GRAIN_PX));
        assert!(pinhole.f_px < 3.0, "{}", pinhole.f_px);
    }

    #[test]
    fn a_ray_hits_a_triangle_at_its_own_point_and_misses_outside() {
        let corners = [[[-1.0f32, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]]];
        let pose = Pose::new(
            nalgebra::Rotation3::from_euler_angles(0.2, -0.3, 0.1),
            Vector3::new(0.05, -0.02, 4.0),
        );
        let neighbours = TriangleNeighbours::of(&corners);
        let object = CastObject::new(&corners, &neighbours, &pose, 1);
        let ray = [0.01, 0.02];
        let (s, point) = object.hit(0, ray).expect("hits");
        let in_camera = pose.transform(&point);
        assert!((in_camera.z - s).abs() < 1e-12);
        assert!((in_camera.x / in_camera.z - ray[0]).abs() < 1e-14);
        assert!((in_camera.y / in_camera.z - ray[1]).abs() < 1e-14);
        assert!(point.z.abs() < 1e-12);
        assert!(object.hit(0, [0.5, 0.5]).is_none());
        assert!(object.hit(1, ray).is_none());
    }
}
