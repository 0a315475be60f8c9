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
//!
//! A camera model's rays ([`CameraRays`]) come in two grades: every pixel gets a ray accurate
//! to a hundredth of a pixel, interpolated from a table of exact rays along the radius (a lens
//! without tangential terms) or from a grid of exact rays (with Newton steps where the
//! interpolation alone is not certified that close), which sizes the buffer, resamples the
//! colour and finds the pixels near an object; only those get the exact ray and the casts. A pixel whose 5 x 5 visibility window around its approximate ray holds
//! no object cannot see one through its exact ray's 3 x 3 window, so the rest stay background
//! without it ([`RayCasts`]).

use nalgebra::{Matrix3, Vector2, Vector3};
use rayon::prelude::*;

use crate::camera::{CameraModel, Intrinsics, Pose};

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

/// Twice [`INSIDE_BARYCENTRIC`]: a numerator below this times the determinant's size gives a
/// quotient below `INSIDE_BARYCENTRIC` however its products and division round.
const EARLY_REJECT_BARYCENTRIC: f64 = 2.0 * INSIDE_BARYCENTRIC;

/// Output pixels between the exact rays of a [`CameraRays`] grid. The grid's interpolation is
/// of the third order in this step: at 8 px it lands within 2e-4 px on the phone preset's
/// strongest lens and within 1.3e-3 px on the strongest lenses tested, every cell certified
/// (`approximate_rays_lie_within_a_hundredth_of_a_pixel_of_the_exact_ones`); at 16 px some
/// cells of a strong rational lens are not.
pub const RAY_GRID_STEP_PX: u32 = 8;

/// A [`CameraRays`] approximate ray lands within this many output pixels of its pixel centre:
/// far below what resampling the colour or finding the pixels near an object can tell
/// (`approximate_rays_lie_within_a_hundredth_of_a_pixel_of_the_exact_ones`).
pub const APPROXIMATE_TOLERANCE_PX: f64 = 0.01;

/// A grid cell's pixels take the interpolation of its corners ([`RayGrid::row_polynomial`]) as
/// it is when it lands within this many pixels at the cell's centre and at the middles of its
/// four sides: half the tolerance, for what the five points do not see.
const CERTIFIED_CELL_PX: f64 = 0.5 * APPROXIMATE_TOLERANCE_PX;

/// Elsewhere a [`CameraRays`] approximate ray stands once the Newton step that produced it
/// started from a point projecting within this many pixels of the pixel centre; Newton's
/// quadratic convergence leaves it off by about the square of that times the lens's curvature
/// (measured below 6e-5 px for lenses beyond the presets' strongest).
const APPROXIMATE_ACCEPT_PX: f64 = 0.1;

/// A [`RadialTable`]'s nodes lie this many pixels apart (at most) along the radius.
const RADIAL_TABLE_STEP_PX: f64 = 0.25;

/// A [`RadialTable`] has at most this many intervals (an image 2^16 pixels across).
const RADIAL_TABLE_MAX_INTERVALS: usize = 1 << 18;

/// Newton steps an approximate ray takes from its interpolated guess before it falls back to
/// the exact solve.
const APPROXIMATE_MAX_STEPS: usize = 4;

/// Pinhole pixels around an approximate ray's pinhole pixel that are searched for an object
/// before its exact ray is skipped: the exact ray lies within one pinhole pixel of it, so its
/// 3 x 3 window lies inside this 5 x 5 one.
const SKIP_WINDOW_RADIUS_PX: usize = 2;

/// Rays with a determinant below this (relative to the triangle's edge lengths) run parallel
/// to the triangle's plane and miss it.
const PARALLEL_DETERMINANT: f64 = 1e-14;

/// `x.floor()` as an index, without the libm call (`NaN` gives 0, as `x.floor() as i64` does).
fn floor_index(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x { i - 1 } else { i }
}

/// `x.round().clamp(0.0, 255.0) as u8` (halves away from zero), without the libm call.
fn round_to_u8(x: f32) -> u8 {
    let x = x.clamp(0.0, 255.0);
    let i = x as u8;
    if x - f32::from(i) >= 0.5 { i + 1 } else { i }
}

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

    /// The pinhole camera of the visibility buffer: square pixels no larger (in normalised
    /// coordinates) than the closest two neighbouring rays, a principal point and size that
    /// hold every ray with 2 pixels to spare, each side at most `max_side_px` and
    /// [`MAX_PINHOLE_SCALE`] times the output's larger side (coarser focal length then).
    pub fn pinhole(&self, max_side_px: u32) -> Intrinsics {
        let w = (self.width as usize).max(1);
        // Per row: extent and the smallest squared distance to the right and lower neighbours.
        let rows: Vec<([f64; 2], [f64; 2], f64)> = self
            .rays
            .par_chunks(w)
            .enumerate()
            .map(|(row, rays)| {
                let below = self.rays.get((row + 1) * w..(row + 2) * w);
                let mut lo = [f64::INFINITY; 2];
                let mut hi = [f64::NEG_INFINITY; 2];
                let mut spacing2 = f64::INFINITY;
                let mut neighbour = |a: [f64; 2], b: [f64; 2]| {
                    let d2 = (b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2);
                    if d2 > 0.0 {
                        spacing2 = spacing2.min(d2);
                    }
                };
                for (col, &[x, y]) in rays.iter().enumerate() {
                    lo = [lo[0].min(x), lo[1].min(y)];
                    hi = [hi[0].max(x), hi[1].max(y)];
                    if let Some(&right) = rays.get(col + 1) {
                        neighbour([x, y], right);
                    }
                    if let Some(below) = below {
                        neighbour([x, y], below[col]);
                    }
                }
                (lo, hi, spacing2)
            })
            .collect();
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let mut spacing2 = f64::INFINITY;
        for (row_lo, row_hi, row_spacing2) in rows {
            lo = [lo[0].min(row_lo[0]), lo[1].min(row_lo[1])];
            hi = [hi[0].max(row_hi[0]), hi[1].max(row_hi[1])];
            spacing2 = spacing2.min(row_spacing2);
        }
        let mut spacing = spacing2.sqrt();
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

/// Which output pixels get their exact ray and the ray casts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub enum RayCasts {
    /// Those whose 5 x 5 visibility window around the approximate ray holds an object; the
    /// others are background (the result is the same as [`RayCasts::Everywhere`]'s).
    #[default]
    NearObjects,
    /// Every pixel: the reference the default is checked against.
    Everywhere,
}

/// The rays of a [`CameraModel`]'s pixels in two grades: an approximate ray for every pixel
/// (within [`APPROXIMATE_TOLERANCE_PX`] of the pixel centre) and the exact one
/// ([`CameraModel::undistort_near_to_tolerance`] from the approximate ray, to `1e-12` in normalised
/// coordinates) on demand. For a lens without tangential terms the approximate rays come from
/// a table of exact rays along the radius, interpolated linearly (every interval certified
/// within half the tolerance). For any other lens they interpolate a grid of exact rays and
/// their derivatives every [`RAY_GRID_STEP_PX`] pixels (`RayGrid::row_polynomial`), as they
/// are in the grid cells where that interpolation is certified (within half the tolerance at
/// five points of the cell) and improved by Newton steps in the others. So each pixel's rays are a function of the camera
/// and the pixel alone, whichever pixels are asked for and whatever the thread count.
pub struct CameraRays<'a> {
    camera: &'a CameraModel,
    approximate: std::borrow::Cow<'a, PixelRays>,
}

impl<'a> CameraRays<'a> {
    /// The grid and every pixel's approximate ray (rows in parallel).
    pub fn new(camera: &'a CameraModel) -> Self {
        let (width, height) = (camera.width(), camera.height());
        if let Some(table) = RadialTable::new(camera) {
            let approximate = PixelRays::from_fn(width, height, |u, v| {
                table
                    .ray(camera, u, v)
                    .unwrap_or_else(|| approximate_ray(camera, u, v, None))
            });
            return Self {
                camera,
                approximate: std::borrow::Cow::Owned(approximate),
            };
        }
        let grid = RayGrid::new(camera);
        let w = width as usize;
        let mut rays = vec![[0.0; 2]; w * height as usize];
        rays.par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(row, out)| grid.fill_row(camera, row as u32, out));
        let approximate = PixelRays {
            width,
            height,
            rays,
        };
        Self {
            camera,
            approximate: std::borrow::Cow::Owned(approximate),
        }
    }

    /// The rays of `camera` from its approximate rays `approximate`, as [`Self::new`] made
    /// them for a camera with the same parameters.
    pub(super) fn with_approximate(camera: &'a CameraModel, approximate: &'a PixelRays) -> Self {
        Self {
            camera,
            approximate: std::borrow::Cow::Borrowed(approximate),
        }
    }

    /// Gives back the approximate rays, to be kept for the next frame through the same camera.
    pub(super) fn into_approximate(self) -> PixelRays {
        self.approximate.into_owned()
    }

    /// Every pixel's approximate ray.
    pub fn approximate(&self) -> &PixelRays {
        &self.approximate
    }

    /// The exact ray of pixel `index` (row-major), NaN where the pixel has none.
    pub fn exact(&self, index: usize) -> [f64; 2] {
        let w = (self.approximate.width as usize).max(1);
        let (u, v) = ((index % w) as f64 + 0.5, (index / w) as f64 + 0.5);
        exact_ray(self.camera, u, v, self.approximate.rays[index])
    }
}

/// The exact ray through `(u, v)`, from `near`, a ray close to it; NaN where there is none.
fn exact_ray(camera: &CameraModel, u: f64, v: f64, near: [f64; 2]) -> [f64; 2] {
    let ray = if near.iter().all(|c| c.is_finite()) {
        camera.undistort_near_to_tolerance(u, v, Vector2::new(near[0], near[1]))
    } else {
        camera.undistort(u, v)
    };
    ray.map_or([f64::NAN; 2], |p| [p.x, p.y])
}

/// Newton steps from `guess` until the point they start from projects within
/// [`APPROXIMATE_ACCEPT_PX`] of `(u, v)`; the exact ray where they do not get there.
fn approximate_ray(camera: &CameraModel, u: f64, v: f64, guess: Option<[f64; 2]>) -> [f64; 2] {
    if let Some([x, y]) = guess {
        let mut point = Vector2::new(x, y);
        for _ in 0..APPROXIMATE_MAX_STEPS {
            let Some((next, residual_px2)) = camera.undistort_step(u, v, point) else {
                break;
            };
            point = next;
            if residual_px2 <= APPROXIMATE_ACCEPT_PX * APPROXIMATE_ACCEPT_PX {
                return [point.x, point.y];
            }
        }
    }
    exact_ray(camera, u, v, [f64::NAN; 2])
}

/// `f(i, j)` for every `i < width`, `j < height`, row-major, rows in parallel.
fn grid_of(width: usize, height: usize, f: impl Fn(usize, usize) -> bool + Sync) -> Vec<bool> {
    let mut out = vec![false; width * height];
    out.par_chunks_mut(width.max(1))
        .enumerate()
        .for_each(|(j, row)| {
            for (i, value) in row.iter_mut().enumerate() {
                *value = f(i, j);
            }
        });
    out
}

/// A lens without tangential terms (the fisheye model, the standard and rational models with
/// `p1 = p2 = 0`) moves each point along its radius: the undistorted point of the distorted
/// normalised point `d` is `d * scale(|d|)`. This table holds `scale` at radii `k * step` up
/// to the image's farthest corner (or the valid range's edge, if nearer), each node exact,
/// and interpolates it linearly in between; an interval is certified when its interpolation
/// lands within [`CERTIFIED_CELL_PX`] at its middle, where a smooth scale's linear
/// interpolation error peaks.
struct RadialTable {
    step: f64,
    /// `scale` at each node; `NaN` beyond the valid range.
    scales: Vec<f64>,
    /// Per interval between nodes `k` and `k + 1`.
    certified: Vec<bool>,
}

impl RadialTable {
    /// The table of `camera`'s lens, or `None` when it has tangential terms or an interval
    /// inside the valid range is not certified (then the grid of [`RayGrid`] serves).
    fn new(camera: &CameraModel) -> Option<Self> {
        let distortion = camera.distortion();
        if !distortion.is_radial() || distortion.is_none() {
            return None;
        }
        let (w, h) = (f64::from(camera.width()), f64::from(camera.height()));
        let farthest = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)]
            .into_iter()
            .map(|(u, v)| camera.pixel_to_distorted(u, v).norm())
            .fold(0.0, f64::max);
        let params = camera.params();
        // An upper bound of how far a distorted normalised offset moves in pixels: the
        // Frobenius norm of K's 2 x 2 part.
        let px_per_unit = (params.fx.powi(2) + params.fy.powi(2) + params.skew.powi(2)).sqrt();
        if !(farthest.is_finite() && px_per_unit.is_finite() && px_per_unit > 0.0) {
            return None;
        }
        // Pixels beyond the valid range have no ray: the table stops there.
        let range = camera.valid_range();
        let extent = farthest.min(range.distorted_radius);
        let intervals = ((extent * px_per_unit / RADIAL_TABLE_STEP_PX).ceil() as usize)
            .clamp(1, RADIAL_TABLE_MAX_INTERVALS);
        let step = extent / intervals as f64;
        let scale_at = |rho: f64| -> f64 {
            if rho == 0.0 {
                return 1.0;
            }
            distortion
                .undistort(Vector2::new(rho, 0.0), range)
                .map_or(f64::NAN, |p| p.x / rho)
        };
        let scales: Vec<f64> = (0..=intervals)
            .into_par_iter()
            .map(|k| scale_at(k as f64 * step))
            .collect();
        let certified: Vec<bool> = (0..intervals)
            .into_par_iter()
            .map(|k| {
                let rho = (k as f64 + 0.5) * step;
                let scale = 0.5 * (scales[k] + scales[k + 1]);
                let r = rho * scale;
                if !(r.is_finite() && r < range.undistorted_radius) {
                    return false;
                }
                let landed = distortion.distort(Vector2::new(r, 0.0)).x;
                (landed - rho).abs() * px_per_unit <= CERTIFIED_CELL_PX
            })
            .collect();
        // Inside the valid range every interval must hold; beyond it pixels have no ray.
        let inside = |k: usize| (k as f64 + 1.0) * step < range.distorted_radius;
        (0..intervals)
            .all(|k| certified[k] || !inside(k))
            .then_some(Self {
                step,
                scales,
                certified,
            })
    }

    /// The interpolated ray at pixel `(u, v)`; `None` in an interval not certified and beyond
    /// the table.
    fn ray(&self, camera: &CameraModel, u: f64, v: f64) -> Option<[f64; 2]> {
        let distorted = camera.pixel_to_distorted(u, v);
        let t = distorted.norm() / self.step;
        let k = t as usize;
        if t.is_nan() || !*self.certified.get(k)? {
            return None;
        }
        let (a, b) = (self.scales[k], self.scales[k + 1]);
        let scale = a + (b - a) * (t - k as f64);
        Some([distorted.x * scale, distorted.y * scale])
    }
}

/// Exact rays, and their derivatives along the image's axes, at the pixel centres of every
/// [`RAY_GRID_STEP_PX`]-th column and row and of the last ones.
struct RayGrid {
    cols: Vec<u32>,
    rows: Vec<u32>,
    /// `rows.len()` x `cols.len()`, row-major.
    rays: Vec<[f64; 2]>,
    /// Per node, the derivatives of its ray along the image's columns and rows, per pixel:
    /// `[d (x, y) / du, d (x, y) / dv]`.
    slopes: Vec<[[f64; 2]; 2]>,
    /// Per cell, `(rows.len() - 1)` x `(cols.len() - 1)`, row-major: whether its
    /// interpolation is within [`CERTIFIED_CELL_PX`] at its five test points.
    certified: Vec<bool>,
    /// [`RayGrid::cell`] of every column, then of every row.
    col_cells: Vec<(usize, f64)>,
    row_cells: Vec<(usize, f64)>,
}

impl RayGrid {
    fn new(camera: &CameraModel) -> Self {
        let nodes = |n: u32| -> Vec<u32> {
            let last = n.saturating_sub(1);
            let mut nodes: Vec<u32> = (0..last).step_by(RAY_GRID_STEP_PX as usize).collect();
            nodes.push(last);
            nodes
        };
        let (cols, rows) = (nodes(camera.width()), nodes(camera.height()));
        let mut rays = vec![[0.0; 2]; cols.len() * rows.len()];
        // Along each grid row, each node starts from its left neighbours' rays extrapolated.
        rays.par_chunks_mut(cols.len())
            .zip(&rows)
            .for_each(|(out, &row)| {
                let v = f64::from(row) + 0.5;
                for k in 0..cols.len() {
                    let u = f64::from(cols[k]) + 0.5;
                    let near = match k {
                        0 => [f64::NAN; 2],
                        1 => out[0],
                        _ => {
                            let (a, b) = (out[k - 1], out[k - 2]);
                            let t = f64::from(cols[k] - cols[k - 1])
                                / f64::from(cols[k - 1] - cols[k - 2]);
                            [a[0] + (a[0] - b[0]) * t, a[1] + (a[1] - b[1]) * t]
                        }
                    };
                    out[k] = exact_ray(camera, u, v, near);
                }
            });
        let slopes = rays
            .par_iter()
            .map(|&ray| ray_slopes(camera, ray))
            .collect();
        let cells_of = |nodes: &[u32], n: u32| -> Vec<(usize, f64)> {
            (0..n).map(|at| Self::cell(nodes, at)).collect()
        };
        let (col_cells, row_cells) = (
            cells_of(&cols, camera.width()),
            cells_of(&rows, camera.height()),
        );
        let mut grid = Self {
            cols,
            rows,
            rays,
            slopes,
            certified: Vec::new(),
            col_cells,
            row_cells,
        };
        grid.certified = grid.certify(camera);
        grid
    }

    /// [`Self::certified`] of every cell, rows of cells in parallel.
    fn certify(&self, camera: &CameraModel) -> Vec<bool> {
        let cells = |nodes: &[u32]| nodes.len().saturating_sub(1);
        let (nc, nr) = (cells(&self.cols), cells(&self.rows));
        let lands_within = |col: u32, row: u32| -> bool {
            let Some([x, y]) = self.guess(col, row) else {
                return false;
            };
            let Some(landed) = camera.project(&Vector3::new(x, y, 1.0)) else {
                return false;
            };
            let (u, v) = (f64::from(col) + 0.5, f64::from(row) + 0.5);
            (landed.x - u).powi(2) + (landed.y - v).powi(2) <= CERTIFIED_CELL_PX.powi(2)
        };
        let middle = |nodes: &[u32], k: usize| nodes[k] + (nodes[k + 1] - nodes[k]) / 2;
        // The five points of a cell: its centre, then the middles of its sides, each side
        // shared with the neighbouring cell and tested only beside a centre that lands.
        let centres = grid_of(nc, nr, |i, j| {
            lands_within(middle(&self.cols, i), middle(&self.rows, j))
        });
        let horizontal = grid_of(nc, nr + 1, |i, j| {
            let beside = (j > 0 && centres[(j - 1) * nc + i]) || (j < nr && centres[j * nc + i]);
            beside && lands_within(middle(&self.cols, i), self.rows[j])
        });
        let vertical = grid_of(nc + 1, nr, |i, j| {
            let beside = (i > 0 && centres[j * nc + i - 1]) || (i < nc && centres[j * nc + i]);
            beside && lands_within(self.cols[i], middle(&self.rows, j))
        });
        grid_of(nc, nr, |i, j| {
            centres[j * nc + i]
                && horizontal[j * nc + i]
                && horizontal[(j + 1) * nc + i]
                && vertical[j * (nc + 1) + i]
                && vertical[j * (nc + 1) + i + 1]
        })
    }

    /// The cell of pixel `at` among `nodes` (the multiples of the step, then the last pixel)
    /// and its position across the cell in `[0, 1]`.
    fn cell(nodes: &[u32], at: u32) -> (usize, f64) {
        if nodes.len() < 2 {
            return (0, 0.0);
        }
        let k = ((at / RAY_GRID_STEP_PX) as usize).min(nodes.len() - 2);
        let t = f64::from(at - nodes[k]) / f64::from(nodes[k + 1] - nodes[k]);
        (k, t)
    }

    /// [`RayGrid::cell`] of column `col`.
    fn cell_of_col(&self, col: u32) -> (usize, f64) {
        self.col_cells
            .get(col as usize)
            .copied()
            .unwrap_or_else(|| Self::cell(&self.cols, col))
    }

    /// [`RayGrid::cell`] of row `row`.
    fn cell_of_row(&self, row: u32) -> (usize, f64) {
        self.row_cells
            .get(row as usize)
            .copied()
            .unwrap_or_else(|| Self::cell(&self.rows, row))
    }

    /// The approximate rays of row `row`'s pixels: [`Self::guess`] as it is in certified
    /// cells, improved by [`approximate_ray`] in the others. The same rays as asking pixel by
    /// pixel, each cell's polynomial along the row made once.
    fn fill_row(&self, camera: &CameraModel, row: u32, out: &mut [[f64; 2]]) {
        let v = f64::from(row) + 0.5;
        if self.cols.len() < 2 || self.rows.len() < 2 {
            for (col, ray) in out.iter_mut().enumerate() {
                let guess = self.guess(col as u32, row);
                *ray = approximate_ray(camera, f64::from(col as u32) + 0.5, v, guess);
            }
            return;
        }
        let (j, t) = self.cell_of_row(row);
        let cells = self.cols.len() - 1;
        let mut cell = usize::MAX;
        let mut polynomial = [[0.0; 3]; 2];
        let mut certified = false;
        for (col, ray) in out.iter_mut().enumerate() {
            let (i, s) = self.cell_of_col(col as u32);
            if i != cell {
                cell = i;
                polynomial = self.row_polynomial(i, j, t);
                certified = self.certified[j * cells + i];
            }
            let guess = evaluate(&polynomial, s);
            let guess = guess.iter().all(|x| x.is_finite()).then_some(guess);
            *ray = match guess {
                Some(guess) if certified => guess,
                _ => approximate_ray(camera, f64::from(col as u32) + 0.5, v, guess),
            };
        }
    }

    /// The grid's interpolation at pixel `(col, row)`; `None` next to a node without a ray.
    fn guess(&self, col: u32, row: u32) -> Option<[f64; 2]> {
        let ((i, s), (j, t)) = (self.cell_of_col(col), self.cell_of_row(row));
        let ray = evaluate(&self.row_polynomial(i, j, t), s);
        ray.iter().all(|c| c.is_finite()).then_some(ray)
    }

    /// The interpolation across cell `(i, j)` at height `t` in it, as a quadratic in the
    /// position `s` across the cell: `c[axis][0] + s (c[axis][1] + s c[axis][2])`.
    ///
    /// The interpolation is the mean of the corners' rays and of their first-order Taylor
    /// expansions, blended bilinearly: `sum w_k (r_k + A_k (p - p_k) / 2)` with `A_k` corner
    /// `k`'s slopes. Each blend alone is off by the curvature's term `t (1 - t) h^2 / 2` in
    /// opposite directions, so the mean reproduces every quadratic and its error is of the
    /// third order in the cell's size (bilinear interpolation's is of the second). Along a
    /// side it depends on that side's corners alone: continuous from cell to cell.
    fn row_polynomial(&self, i: usize, j: usize, t: f64) -> [[f64; 3]; 2] {
        let n = self.cols.len();
        let last_row = self.rows.len() - 1;
        let node = |i: usize, j: usize| j.min(last_row) * n + i.min(n - 1);
        let size = |nodes: &[u32], k: usize| {
            let last = nodes.len() - 1;
            f64::from(nodes[(k + 1).min(last)] - nodes[k.min(last)])
        };
        let (width, height) = (size(&self.cols, i), size(&self.rows, j));
        // Per corner, the ray plus half its vertical slope times the vertical offset (the
        // constant part), and half its horizontal slope times the width (the part linear in
        // the horizontal offset `s - s_k`).
        let corner = |i: usize, j: usize, dy: f64| -> [[f64; 2]; 2] {
            let k = node(i, j);
            let (ray, [d_du, d_dv]) = (self.rays[k], self.slopes[k]);
            let half_dv = 0.5 * dy * height;
            let half_du = 0.5 * width;
            [
                [ray[0] + half_dv * d_dv[0], ray[1] + half_dv * d_dv[1]],
                [half_du * d_du[0], half_du * d_du[1]],
            ]
        };
        let [base_a, lin_a] = corner(i, j, t);
        let [base_b, lin_b] = corner(i + 1, j, t);
        let [base_c, lin_c] = corner(i, j + 1, t - 1.0);
        let [base_d, lin_d] = corner(i + 1, j + 1, t - 1.0);
        // A pair of corners' blend in s: (1 - s)(base_a + s lin_a) + s(base_b + (s - 1) lin_b),
        // then the top pair's and the bottom pair's mixed at t.
        let mut polynomial = [[0.0; 3]; 2];
        for (axis, out) in polynomial.iter_mut().enumerate() {
            let top = [
                base_a[axis],
                lin_a[axis] - base_a[axis] + base_b[axis] - lin_b[axis],
                lin_b[axis] - lin_a[axis],
            ];
            let bottom = [
                base_c[axis],
                lin_c[axis] - base_c[axis] + base_d[axis] - lin_d[axis],
                lin_d[axis] - lin_c[axis],
            ];
            for k in 0..3 {
                out[k] = top[k] + (bottom[k] - top[k]) * t;
            }
        }
        polynomial
    }
}

/// `polynomial` ([`RayGrid::row_polynomial`]) at `s`.
#[inline(always)]
fn evaluate(polynomial: &[[f64; 3]; 2], s: f64) -> [f64; 2] {
    let [[x0, x1, x2], [y0, y1, y2]] = *polynomial;
    [x0 + s * (x1 + s * x2), y0 + s * (y1 + s * y2)]
}

/// The derivatives of the ray `ray` of `camera` along the image's columns and rows, per
/// pixel: the inverse of `d pixel / d ray`, through the lens's Jacobian and `K`; not finite
/// where `ray` is not or the lens is singular there.
fn ray_slopes(camera: &CameraModel, ray: [f64; 2]) -> [[f64; 2]; 2] {
    let (_, jacobian) = camera
        .distortion()
        .distort_with_jacobian(Vector2::new(ray[0], ray[1]));
    let (fx, fy, skew) = (camera.fx(), camera.fy(), camera.skew());
    // d pixel / d ray = [[fx, skew], [0, fy]] J.
    let m = [
        [
            fx * jacobian.m11 + skew * jacobian.m21,
            fx * jacobian.m12 + skew * jacobian.m22,
        ],
        [fy * jacobian.m21, fy * jacobian.m22],
    ];
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    // Column u of the inverse: d ray / du; column v: d ray / dv.
    [
        [m[1][1] / det, -m[1][0] / det],
        [-m[0][1] / det, m[0][0] / det],
    ]
}

/// Where the ray casts take each output pixel's ray from: an approximate ray for every pixel
/// and the exact one on demand (the same for [`PixelRays`], whose rays are exact).
pub(super) trait RaySource: Sync {
    /// Every pixel's approximate ray, within a small fraction of a visibility pixel of its
    /// exact ray.
    fn approximate(&self) -> &PixelRays;
    /// The exact ray of pixel `index`.
    fn exact(&self, index: usize) -> [f64; 2];
}

impl RaySource for PixelRays {
    fn approximate(&self) -> &PixelRays {
        self
    }

    fn exact(&self, index: usize) -> [f64; 2] {
        self.rays[index]
    }
}

impl RaySource for CameraRays<'_> {
    fn approximate(&self) -> &PixelRays {
        &self.approximate
    }

    fn exact(&self, index: usize) -> [f64; 2] {
        CameraRays::exact(self, index)
    }
}

/// Per visibility pixel: whether an object is seen within [`SKIP_WINDOW_RADIUS_PX`] of it.
pub(super) struct NearObjects {
    width: usize,
    height: usize,
    near: Vec<bool>,
}

impl NearObjects {
    /// The dilation of `ids`'s object pixels by a (2 r + 1)-square, rows in parallel: along
    /// each row by the distance to the nearest object pixel on either side, then across rows.
    pub(super) fn new(ids: &ReadBackIds<'_>) -> Self {
        let width = (ids.width as usize).max(1);
        let height = ids.instance_ids.len() / width;
        let r = SKIP_WINDOW_RADIUS_PX;
        let mut across = vec![false; width * height];
        across
            .par_chunks_mut(width)
            .zip(ids.instance_ids.par_chunks(width))
            .for_each(|(out, row)| {
                // Columns since the last object pixel on the left, then on the right.
                let mut since = usize::MAX / 2;
                for (near, &id) in out.iter_mut().zip(row) {
                    since = if id != 0 { 0 } else { since + 1 };
                    *near = since <= r;
                }
                since = usize::MAX / 2;
                for (near, &id) in out.iter_mut().zip(row).rev() {
                    since = if id != 0 { 0 } else { since + 1 };
                    *near |= since <= r;
                }
            });
        let mut near = vec![false; width * height];
        near.par_chunks_mut(width).enumerate().for_each(|(j, out)| {
            for jj in j.saturating_sub(r)..(j + r + 1).min(height) {
                for (o, &a) in out.iter_mut().zip(&across[jj * width..(jj + 1) * width]) {
                    *o |= a;
                }
            }
        });
        Self {
            width,
            height,
            near,
        }
    }

    /// Whether the ray at visibility-buffer position `(u, v)` may see an object through a
    /// ray within one pixel of it (true outside the buffer and for positions that are not
    /// finite, which the casts decide).
    fn may_see(&self, u: f64, v: f64) -> bool {
        if !(u >= 0.0 && v >= 0.0) {
            return true;
        }
        let (i, j) = (u as usize, v as usize);
        if i >= self.width || j >= self.height {
            return true;
        }
        self.near[j * self.width + i]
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
    #[cfg(test)]
    fn hit(&self, triangle: u32, ray: [f64; 2]) -> Option<(f64, Vector3<f64>)> {
        self.hit_along(triangle, &self.direction(ray))
    }

    /// The object-frame direction of the camera ray `(x, y, 1)`.
    fn direction(&self, ray: [f64; 2]) -> Vector3<f64> {
        self.object_from_camera * Vector3::new(ray[0], ray[1], 1.0)
    }

    /// [`Self::hit`] for the ray whose object-frame direction is `direction`
    /// ([`Self::direction`]). Moller-Trumbore, leaving as soon as one barycentric coordinate
    /// is outside (most candidates of a sliver search are missed); the parallel-ray test, which
    /// only ever rejects, comes last, so the answer is that of testing it first.
    fn hit_along(&self, triangle: u32, direction: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        let [a, b, c] = self
            .corners
            .get(triangle as usize)?
            .map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])));
        let origin = self.camera_centre_in_object;
        let e1 = b - a;
        let e2 = c - a;
        let p = direction.cross(&e2);
        let det = e1.dot(&p);
        if det == 0.0 {
            return None;
        }
        let to_origin = origin - a;
        // A barycentric coordinate whose numerator lies this far beyond the bound rejects the
        // triangle without its division: the quotient is then below the bound whatever the
        // rounding, so the answer is that of dividing first. A subnormal determinant (whose
        // product with the bound rounds coarsely) always divides.
        let (sign, det_abs) = (det.signum(), det.abs());
        let early_bound = if det_abs >= f64::MIN_POSITIVE {
            EARLY_REJECT_BARYCENTRIC * det_abs
        } else {
            f64::NEG_INFINITY
        };
        let u_numerator = to_origin.dot(&p);
        if u_numerator * sign < early_bound {
            return None;
        }
        let u = u_numerator / det;
        if u.is_nan() || u < INSIDE_BARYCENTRIC {
            return None;
        }
        let q = to_origin.cross(&e1);
        let v_numerator = direction.dot(&q);
        if v_numerator * sign < early_bound {
            return None;
        }
        let v = v_numerator / det;
        if !(v >= INSIDE_BARYCENTRIC && 1.0 - u - v >= INSIDE_BARYCENTRIC) {
            return None;
        }
        let s = e2.dot(&q) / det;
        if s.is_nan() || s <= 0.0 {
            return None;
        }
        let scale = e1.norm() * e2.norm() * direction.norm();
        if det.abs() <= PARALLEL_DETERMINANT * scale {
            return None;
        }
        Some((s, origin + direction * s))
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
        let (i, j) = (floor_index(u), floor_index(v));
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

/// The location field, instance ids and colour of the output image, and, when asked for, the
/// exact rays that were cast.
pub(super) struct Cast {
    pub(super) points_in_object: Vec<[f32; 3]>,
    pub(super) instance_ids: Vec<u32>,
    /// sRGB8 RGBA: the visibility buffer's colour resampled at each pixel's ray (the exact one
    /// where it was cast, the approximate one elsewhere).
    pub(super) color_srgb: Vec<u8>,
    /// Per pixel, its exact ray where it was cast (`None` elsewhere); kept for
    /// [`count_hits`] when [`cast_rays`] is asked to.
    exact: Option<Vec<Option<[f64; 2]>>>,
}

/// Which triangles the current ray's sliver search has tested: triangle `t` of the call's
/// `k`-th object (at index `t` plus the triangles of the objects before it) holds the ray's
/// stamp once tested. Kept per thread between rays and frames, so a ray costs no clearing.
#[derive(Default)]
struct Tested {
    stamp: u32,
    marks: Vec<u32>,
}

impl Tested {
    /// Starts a new ray over `triangles` triangles in all.
    fn next_ray(&mut self, triangles: usize) {
        if self.marks.len() < triangles {
            self.marks.resize(triangles, 0);
        }
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.marks.fill(0);
            self.stamp = 1;
        }
    }

    /// Marks triangle `index` as tested; whether it was untested for this ray.
    fn first(&mut self, index: usize) -> bool {
        match self.marks.get_mut(index) {
            Some(mark) if *mark != self.stamp => {
                *mark = self.stamp;
                true
            }
            Some(_) => false,
            // Not a triangle of the objects: `hit_along` misses it.
            None => true,
        }
    }
}

thread_local! {
    static TESTED: std::cell::RefCell<Tested> = std::cell::RefCell::default();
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
    let consider = |best: &mut Option<(f64, u32, Vector3<f64>)>,
                    object: &CastObject<'_>,
                    direction: &Vector3<f64>,
                    triangle: u32| {
        if let Some((s, point)) = object.hit_along(triangle, direction)
            && best.is_none_or(|(s_best, _, _)| s < s_best)
        {
            *best = Some((s, object.instance_id, point));
        }
    };
    // Neighbouring candidates mostly belong to one object: its direction is reused.
    let mut last_direction: Option<(usize, Vector3<f64>)> = None;
    for &(id, triangle) in candidates.iter() {
        if let Some(k) = objects.iter().position(|o| o.instance_id == id) {
            let direction = match last_direction {
                Some((last, direction)) if last == k => direction,
                _ => {
                    let direction = objects[k].direction(ray);
                    last_direction = Some((k, direction));
                    direction
                }
            };
            consider(&mut best, &objects[k], &direction, triangle);
        }
    }
    // A sliver beside the seen triangles (a face almost edge-on, thinner than a visibility
    // pixel) may hold the hit: their neighbours are the candidates, then the neighbours'
    // neighbours, each triangle tested once (a repeat cannot be nearer than its first test).
    if best.is_some() {
        return best.map(|(_, id, point)| (id, point));
    }
    let triangles: usize = objects.iter().map(|o| o.corners.len()).sum();
    TESTED.with_borrow_mut(|tested| {
        tested.next_ray(triangles);
        let first_of = |object: &CastObject<'_>| -> usize {
            objects
                .iter()
                .take_while(|o| !std::ptr::eq(*o, object))
                .map(|o| o.corners.len())
                .sum()
        };
        for &(id, triangle) in candidates.iter() {
            if let Some(object) = objects.iter().find(|o| o.instance_id == id) {
                tested.first(first_of(object) + triangle as usize);
            }
        }
        for ring in 1..=SLIVER_RINGS {
            if best.is_some() {
                break;
            }
            for &(id, triangle) in candidates.iter() {
                let Some(object) = objects.iter().find(|o| o.instance_id == id) else {
                    continue;
                };
                let first = first_of(object);
                let direction = object.direction(ray);
                let mut test = |t: u32| {
                    if tested.first(first + t as usize) {
                        consider(&mut best, object, &direction, t);
                    }
                };
                for &n in object.neighbours.of_triangle(triangle) {
                    if ring == 1 {
                        test(n);
                    } else {
                        for &m in object.neighbours.of_triangle(n) {
                            test(m);
                        }
                    }
                }
            }
        }
    });
    best.map(|(_, id, point)| (id, point))
}

/// Whether the pixel with approximate ray `ray` needs its exact ray and the casts: always
/// without `near`, else where its approximate ray may see an object.
fn may_see(near: Option<&NearObjects>, pinhole: &Intrinsics, ray: [f64; 2]) -> bool {
    near.is_none_or(|near| {
        near.may_see(
            pinhole.f_px * ray[0] + pinhole.cx,
            pinhole.f_px * ray[1] + pinhole.cy,
        )
    })
}

/// Casts the exact ray of every output pixel that may see an object (every pixel without
/// `near`) against the candidates the visibility buffer `ids` names, and resamples the
/// buffer's colour `color_srgb` at each pixel's ray. Keeps the exact rays when `keep_rays`.
pub(super) fn cast_rays(
    rays: &dyn RaySource,
    pinhole: &Intrinsics,
    ids: &ReadBackIds<'_>,
    color_srgb: &[u8],
    objects: &[CastObject<'_>],
    near: Option<&NearObjects>,
    keep_rays: bool,
) -> Cast {
    let approximate = rays.approximate();
    let n = approximate.rays.len();
    let mut points_in_object = vec![[0f32; 3]; n];
    let mut instance_ids = vec![0u32; n];
    let mut color = vec![0u8; n * 4];
    let w = (approximate.width as usize).max(1);
    // Per row, the exact rays cast (column and ray) when they are kept.
    let cast_rows: Vec<Vec<(usize, [f64; 2])>> = points_in_object
        .par_chunks_mut(w)
        .zip(instance_ids.par_chunks_mut(w))
        .zip(color.par_chunks_mut(w * 4))
        .enumerate()
        .map_init(Vec::new, |candidates, (row, ((points, out_ids), color))| {
            let mut kept = Vec::new();
            let approximate_row = &approximate.rays[row * w..(row * w + w).min(n)];
            for (col, ((point, id), (pixel, &approximate_ray))) in points
                .iter_mut()
                .zip(out_ids)
                .zip(color.chunks_exact_mut(4).zip(approximate_row))
                .enumerate()
            {
                if !may_see(near, pinhole, approximate_ray) {
                    resample_at(pixel, approximate_ray, pinhole, color_srgb);
                    continue;
                }
                let ray = rays.exact(row * w + col);
                if keep_rays {
                    kept.push((col, ray));
                }
                resample_at(pixel, ray, pinhole, color_srgb);
                if let Some((hit_id, p)) = nearest_hit(ray, pinhole, ids, objects, candidates) {
                    *id = hit_id;
                    *point = [p.x as f32, p.y as f32, p.z as f32];
                }
            }
            kept
        })
        .collect();
    let exact = keep_rays.then(|| {
        let mut exact = vec![None; n];
        for (row, kept) in cast_rows.iter().enumerate() {
            for &(col, ray) in kept {
                exact[row * w + col] = Some(ray);
            }
        }
        exact
    });
    Cast {
        points_in_object,
        instance_ids,
        color_srgb: color,
        exact,
    }
}

/// The output pixels whose exact ray hits `object` when it is drawn alone (`alone` its
/// visibility buffer, `near` that buffer's [`NearObjects`] or `None` to cast every pixel),
/// reusing the exact rays of `cast`.
pub(super) fn count_hits(
    rays: &dyn RaySource,
    cast: &Cast,
    pinhole: &Intrinsics,
    alone: &ReadBackIds<'_>,
    near: Option<&NearObjects>,
    object: &CastObject<'_>,
) -> u64 {
    let approximate = rays.approximate();
    let w = (approximate.width as usize).max(1);
    approximate
        .rays
        .par_chunks(w)
        .enumerate()
        .map_init(Vec::new, |candidates, (row, approximate_row)| {
            let mut count = 0u64;
            for (col, &ray) in approximate_row.iter().enumerate() {
                if !may_see(near, pinhole, ray) {
                    continue;
                }
                let k = row * w + col;
                let ray = match cast.exact.as_ref().and_then(|exact| exact[k]) {
                    Some(ray) => ray,
                    None => rays.exact(k),
                };
                let hit = nearest_hit(
                    ray,
                    pinhole,
                    alone,
                    std::slice::from_ref(object),
                    candidates,
                );
                count += u64::from(hit.is_some());
            }
            count
        })
        .sum()
}

/// Writes into `pixel` the pinhole colour image `color_srgb` (sRGB8 RGBA, `pinhole`'s size)
/// interpolated bilinearly at `ray`.
fn resample_at(pixel: &mut [u8], [x, y]: [f64; 2], pinhole: &Intrinsics, color_srgb: &[u8]) {
    let (pw, ph) = (i64::from(pinhole.width), i64::from(pinhole.height));
    let texel = |i: i64, j: i64| -> [f32; 4] {
        let k = (j.clamp(0, ph - 1) * pw + i.clamp(0, pw - 1)) as usize * 4;
        let c = &color_srgb[k..k + 4];
        [c[0], c[1], c[2], c[3]].map(f32::from)
    };
    let u = pinhole.f_px * x + pinhole.cx - 0.5;
    let v = pinhole.f_px * y + pinhole.cy - 0.5;
    let (i, j) = (floor_index(u), floor_index(v));
    let (fu, fv) = ((u - i as f64) as f32, (v - j as f64) as f32);
    // Inside the image the four texels are read without clamping (the same texels).
    let [t00, t10, t01, t11] = if i >= 0 && j >= 0 && i + 1 < pw && j + 1 < ph {
        let k = (j * pw + i) as usize * 4;
        let row_bytes = pw as usize * 4;
        let bytes = |k: usize| -> [u8; 4] { color_srgb[k..k + 4].try_into().expect("4 bytes") };
        let texels = [
            bytes(k),
            bytes(k + 4),
            bytes(k + row_bytes),
            bytes(k + row_bytes + 4),
        ];
        // Four equal texels (the background, flat colour) interpolate to themselves exactly
        // at any finite weights: the same bytes, without the arithmetic.
        if texels[1..].iter().all(|t| *t == texels[0]) && fu.is_finite() && fv.is_finite() {
            pixel.copy_from_slice(&texels[0]);
            return;
        }
        texels.map(|t| t.map(f32::from))
    } else {
        [
            texel(i, j),
            texel(i + 1, j),
            texel(i, j + 1),
            texel(i + 1, j + 1),
        ]
    };
    for c in 0..4 {
        let top = t00[c] + (t10[c] - t00[c]) * fu;
        let bottom = t01[c] + (t11[c] - t01[c]) * fu;
        pixel[c] = round_to_u8(top + (bottom - top) * fv);
    }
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

    /// Cameras at and beyond the presets' extremes (`scenes/phone.toml`,
    /// `scenes/action-camera.toml`), with `fx != fy`, skew and an off-centre principal point.
    fn strong_cameras() -> Vec<(&'static str, CameraModel)> {
        use crate::camera::{CameraParams, Distortion};
        let camera = |fx: f64, aspect: f64, skew: f64, cx: f64, distortion| {
            CameraModel::new(CameraParams {
                fx,
                fy: fx * aspect,
                cx,
                cy: 118.0,
                skew,
                width: 320,
                height: 240,
                distortion,
            })
            .expect("a valid camera")
        };
        vec![
            // The phone preset's strongest barrel at its shortest focal length (22 mm).
            (
                "phone",
                camera(
                    220.0,
                    1.0,
                    0.0,
                    163.0,
                    Distortion::standard(-0.1, 0.05, 0.002, -0.002, 0.0),
                ),
            ),
            (
                "pincushion, skew, aspect",
                camera(
                    260.0,
                    1.1,
                    4.0,
                    150.0,
                    Distortion::standard(0.15, 0.02, -0.003, 0.002, 0.0),
                ),
            ),
            (
                "rational",
                camera(
                    240.0,
                    1.0,
                    0.0,
                    160.0,
                    Distortion::rational([-0.2, 0.05, 0.001, 0.001, 0.0, 0.1, 0.0, 0.0]),
                ),
            ),
            // Radial terms only, with skew and aspect: the radial table's rays.
            (
                "barrel without tangential terms",
                camera(
                    210.0,
                    0.9,
                    3.0,
                    166.0,
                    Distortion::standard(-0.25, 0.08, 0.0, 0.0, 0.0),
                ),
            ),
            // The action-camera preset's shortest focal length (20 mm), k1 beyond its range.
            (
                "fisheye",
                camera(
                    200.0,
                    1.0,
                    0.0,
                    160.0,
                    Distortion::fisheye(0.08, -0.01, 0.0, 0.0),
                ),
            ),
        ]
    }

    #[test]
    fn approximate_rays_lie_within_a_hundredth_of_a_pixel_of_the_exact_ones() {
        for (name, camera) in strong_cameras() {
            let rays = CameraRays::new(&camera);
            let grid = RayGrid::new(&camera);
            let (mut max_px, mut max_exact, mut max_guess_px) = (0.0f64, 0.0f64, 0.0f64);
            for (k, &[x, y]) in rays.approximate().rays.iter().enumerate() {
                let (col, row) = (k % 320, k / 320);
                let (u, v) = (col as f64 + 0.5, row as f64 + 0.5);
                // The interpolated guess alone, for comparison.
                let [gx, gy] = grid.guess(col as u32, row as u32).expect("a guess");
                let guessed = camera
                    .project(&Vector3::new(gx, gy, 1.0))
                    .expect("projects");
                max_guess_px = max_guess_px.max((guessed.x - u).hypot(guessed.y - v));
                // Where the approximate ray lands, against its pixel centre.
                let landed = camera
                    .project(&Vector3::new(x, y, 1.0))
                    .unwrap_or_else(|| panic!("{name}: ray {k} beyond the valid range"));
                max_px = max_px.max((landed.x - u).hypot(landed.y - v));
                // The exact ray meets the full solve's tolerance.
                let exact = rays.exact(k);
                let full = camera.undistort(u, v).expect("undistorts");
                max_exact = max_exact.max((exact[0] - full.x).hypot(exact[1] - full.y));
            }
            let certified = grid.certified.iter().filter(|&&c| c).count();
            let table = RadialTable::new(&camera).map(|t| t.certified.len());
            eprintln!(
                "{name}: interpolated guesses within {max_guess_px:.1e} px, approximate rays \
                 within {max_px:.1e} px ({certified} of {} cells interpolated alone; radial \
                 table intervals: {table:?}), exact within {max_exact:.1e}",
                grid.certified.len()
            );
            // Every lens without tangential terms takes the radial table.
            assert_eq!(table.is_some(), camera.distortion().is_radial(), "{name}");
            // The grid's interpolation alone holds every cell of these strong lenses.
            assert_eq!(certified, grid.certified.len(), "{name}");
            assert!(
                max_guess_px < CERTIFIED_CELL_PX,
                "{name}: the grid's interpolation {max_guess_px} px off"
            );
            assert!(
                max_px < APPROXIMATE_TOLERANCE_PX,
                "{name}: approximate rays {max_px} px off"
            );
            assert!(max_exact < 1e-11, "{name}: exact rays {max_exact} off");
        }
    }

    #[test]
    fn a_grid_row_filled_at_once_holds_each_pixels_own_rays() {
        // Row by row (a cell's corners read once) the rays are those asked for pixel by pixel:
        // the interpolation where the cell is certified, Newton steps from it elsewhere.
        for (name, camera) in strong_cameras() {
            let grid = RayGrid::new(&camera);
            let cells = grid.cols.len() - 1;
            let (mut certified, mut stepped) = (0, 0);
            for row in 0..camera.height() {
                let mut out = vec![[0.0; 2]; camera.width() as usize];
                grid.fill_row(&camera, row, &mut out);
                for (col, ray) in out.iter().enumerate() {
                    let col = col as u32;
                    let guess = grid.guess(col, row);
                    let ((i, _), (j, _)) = (grid.cell_of_col(col), grid.cell_of_row(row));
                    let own = match guess {
                        Some(guess) if grid.certified[j * cells + i] => {
                            certified += 1;
                            guess
                        }
                        _ => {
                            stepped += 1;
                            let (u, v) = (f64::from(col) + 0.5, f64::from(row) + 0.5);
                            approximate_ray(&camera, u, v, guess)
                        }
                    };
                    assert_eq!(
                        ray.map(f64::to_bits),
                        own.map(f64::to_bits),
                        "{name}: pixel ({col}, {row})"
                    );
                }
            }
            eprintln!("{name}: {certified} pixels interpolated, {stepped} stepped");
        }
    }

    #[test]
    fn each_pixels_rays_do_not_depend_on_the_thread_count() {
        let (_, camera) = strong_cameras().remove(0);
        let many = CameraRays::new(&camera);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("pool")
            .install(|| CameraRays::new(&camera));
        assert!(many.approximate() == one.approximate());
        for k in (0..320 * 240).step_by(97) {
            assert_eq!(
                many.exact(k).map(f64::to_bits),
                one.exact(k).map(f64::to_bits)
            );
        }
    }

    #[test]
    fn the_integer_shortcuts_agree_with_floor_and_round() {
        let mut values: Vec<f64> = (-2000..=2000).map(|k| f64::from(k) * 0.125).collect();
        values.extend([
            f64::NAN,
            -0.0,
            1e-300,
            -1e-300,
            0.49999999999999994,
            254.5,
            255.5,
        ]);
        for &x in &values {
            assert_eq!(floor_index(x), x.floor() as i64, "floor of {x}");
            for y in [x as f32, (x as f32).next_up(), (x as f32).next_down()] {
                assert_eq!(
                    round_to_u8(y),
                    y.round().clamp(0.0, 255.0) as u8,
                    "round of {y}"
                );
            }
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
    fn the_pixels_near_an_object_are_those_with_one_in_their_window() {
        use rand::{RngExt as _, SeedableRng as _};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let r = SKIP_WINDOW_RADIUS_PX as i64;
        for (width, height, density) in [(37, 23, 0.02), (64, 64, 0.2), (5, 9, 0.1), (1, 1, 0.5)] {
            let instance_ids: Vec<u32> = (0..width * height)
                .map(|_| u32::from(rng.random_bool(density)))
                .collect();
            let points_in_object = vec![[0f32; 3]; instance_ids.len()];
            let ids = ReadBackIds {
                width: width as u32,
                points_in_object: &points_in_object,
                instance_ids: &instance_ids,
            };
            let near = NearObjects::new(&ids);
            for j in 0..height as i64 {
                for i in 0..width as i64 {
                    let expected = (j - r..=j + r).any(|jj| {
                        (i - r..=i + r).any(|ii| {
                            (0..width as i64).contains(&ii)
                                && (0..height as i64).contains(&jj)
                                && instance_ids[(jj * width as i64 + ii) as usize] != 0
                        })
                    });
                    assert_eq!(
                        near.may_see(i as f64 + 0.5, j as f64 + 0.5),
                        expected,
                        "pixel ({i}, {j}) of {width} x {height}"
                    );
                }
            }
        }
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

    /// Moller-Trumbore dividing before each rejection: what `hit_along`'s early rejections
    /// must agree with.
    fn hit_dividing_first(
        object: &CastObject<'_>,
        triangle: u32,
        direction: &Vector3<f64>,
    ) -> Option<(f64, Vector3<f64>)> {
        let [a, b, c] = object.corners[triangle as usize]
            .map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])));
        let origin = object.camera_centre_in_object;
        let (e1, e2) = (b - a, c - a);
        let p = direction.cross(&e2);
        let det = e1.dot(&p);
        if det == 0.0 {
            return None;
        }
        let to_origin = origin - a;
        let u = to_origin.dot(&p) / det;
        if u.is_nan() || u < INSIDE_BARYCENTRIC {
            return None;
        }
        let q = to_origin.cross(&e1);
        let v = direction.dot(&q) / det;
        if !(v >= INSIDE_BARYCENTRIC && 1.0 - u - v >= INSIDE_BARYCENTRIC) {
            return None;
        }
        let s = e2.dot(&q) / det;
        if s.is_nan() || s <= 0.0 {
            return None;
        }
        let scale = e1.norm() * e2.norm() * direction.norm();
        if det.abs() <= PARALLEL_DETERMINANT * scale {
            return None;
        }
        Some((s, origin + direction * s))
    }

    #[test]
    fn rejecting_before_the_division_gives_the_answers_of_dividing_first() {
        use rand::{RngExt as _, SeedableRng as _};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut hits, mut rays) = (0, 0);
        for trial in 0..2000 {
            let mut corner =
                || -> [f32; 3] { std::array::from_fn(|_| rng.random_range(-0.5f32..0.5)) };
            let mut corners = [[corner(), corner(), corner()]];
            if trial % 5 == 0 {
                // Tiny triangles: determinants near the subnormal range.
                corners[0] = corners[0].map(|p| p.map(|x| x * 1e-30));
            }
            let pose = Pose::new(
                nalgebra::Rotation3::from_euler_angles(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                ),
                Vector3::new(0.0, 0.0, rng.random_range(0.5..5.0)),
            );
            let neighbours = TriangleNeighbours::of(&corners);
            let object = CastObject::new(&corners, &neighbours, &pose, 1);
            let image = corners[0].map(|p| {
                let c = pose.transform(&Vector3::new(p[0].into(), p[1].into(), p[2].into()));
                [c.x / c.z, c.y / c.z]
            });
            for _ in 0..50 {
                // Rays at barycentric coordinates around the sides: on, just inside and out.
                let mut w: [f64; 3] = std::array::from_fn(|_| rng.random_range(0.0..1.0));
                w[rng.random_range(0..3usize)] = rng.random_range(-3e-9..1e-9);
                let sum: f64 = w.iter().sum();
                let ray =
                    [0, 1].map(|axis| (0..3).map(|i| w[i] * image[i][axis]).sum::<f64>() / sum);
                let direction = object.direction(ray);
                let expected = hit_dividing_first(&object, 0, &direction);
                assert_eq!(
                    object.hit_along(0, &direction),
                    expected,
                    "trial {trial}, ray {ray:?}"
                );
                hits += usize::from(expected.is_some());
                rays += 1;
            }
        }
        // Both outcomes are exercised.
        assert!(hits > rays / 10 && hits < rays * 9 / 10, "{hits} of {rays}");
    }
}
