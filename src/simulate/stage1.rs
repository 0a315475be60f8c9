//! The simulated Stage 1: what a GP2C network would predict for one object (focal length,
//! detection box, location-field or box-corner correspondences), made from the ground truth and
//! a [`NoisePreset`].
//!
//! All randomness of an object is drawn up front into [`NoiseDraws`], always the same values in
//! the same order whatever the preset says, and the preset only scales them. Two presets that
//! differ in one scale therefore see the same random numbers (common random numbers), so that a
//! sweep over a noise level is monotone sample by sample rather than only on average. Draws are
//! seeded by `derive_seed(seed, Stream::Noise, &[image_id, instance_id])`; the focal length,
//! one per image, by `&[image_id, 0]` (instance ids start at 1).
//!
//! Correspondences are what a network outputs on the image: 2D points in observed pixels. The
//! location-field points are pixel centres; box corners and the perspective error's
//! foreshortening project through the image's [`ImageCamera`], its lens distortion included.

use nalgebra::{Point2, Rotation3, Vector2, Vector3};
use rand::Rng as _;

use super::noise::NoisePreset;
use crate::camera::{CameraModel, Intrinsics, Pose};
use crate::category::Category;
use crate::geometry::{Box2, box_corners};
use crate::predictions::{GridSample, LocationFieldView, grid_samples};
use crate::scene::normal_quantile;
use crate::seed::{Stream, SynthRng, derive_seed, rng_from_seed};

/// The instance key of the per-image focal-length draw (instance ids start at 1).
const IMAGE_KEY: u64 = 0;

/// Erosion is skipped when it would leave fewer location-field points than this (a network
/// always returns some mask; Stage 2 needs at least 4 points and noisy ones need more).
pub const MIN_ERODED_POINTS: usize = 8;

/// The half-turn about the up axis maps corner `k` to corner `k ^ FLIP_CORNER_BITS` (x and z
/// signs swapped).
const FLIP_CORNER_BITS: usize = 0b101;

/// How far past the true corners' 2D box a box-corner outlier may land, as a fraction of the
/// box size on every side.
const BB_OUTLIER_MARGIN: f64 = 0.5;

/// The Gaussian kernel of the smooth field is cut at this many sigmas.
const KERNEL_RADIUS_SIGMAS: f64 = 3.0;

/// The smallest predicted box side in pixels after jitter.
const MIN_BOX_SIDE_PX: f64 = 1.0;

/// An image's camera as the simulator projects through it. Square-pixel pinhole images keep
/// [`Intrinsics`]' arithmetic (and so the outputs they always had); any other camera (aspect
/// ratio, skew, lens distortion) projects through its [`CameraModel`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ImageCamera {
    /// Square pixels, no skew, no distortion; any principal point.
    Pinhole(Intrinsics),
    /// A full camera.
    Full(CameraModel),
}

impl ImageCamera {
    /// The pinhole path for an ideal camera, the full model otherwise.
    pub fn from_model(camera: CameraModel) -> Self {
        match camera.pinhole() {
            Some(intrinsics) => Self::Pinhole(intrinsics),
            None => Self::Full(camera),
        }
    }

    /// Projects a camera point to its observed pixel; `None` behind the camera (or beyond
    /// the distortion's valid radius).
    pub fn project(&self, point_in_camera: &Vector3<f64>) -> Option<Point2<f64>> {
        match self {
            Self::Pinhole(k) => k.project(point_in_camera),
            Self::Full(camera) => camera.project(point_in_camera),
        }
    }

    /// The focal length in pixels (`fx`).
    pub fn f_px(&self) -> f64 {
        match self {
            Self::Pinhole(k) => k.f_px,
            Self::Full(camera) => camera.f_px(),
        }
    }

    /// Image width, pixels.
    pub fn width(&self) -> u32 {
        match self {
            Self::Pinhole(k) => k.width,
            Self::Full(camera) => camera.width(),
        }
    }

    /// Image height, pixels.
    pub fn height(&self) -> u32 {
        match self {
            Self::Pinhole(k) => k.height,
            Self::Full(camera) => camera.height(),
        }
    }

    /// The same camera with focal length `f_px`: `fx = f_px`, and for a full camera `fy` and
    /// the skew scaled by the same factor (aspect ratio, skew angle, principal point and
    /// distortion kept).
    pub fn with_f_px(&self, f_px: f64) -> Self {
        match self {
            Self::Pinhole(k) => Self::Pinhole(Intrinsics { f_px, ..*k }),
            Self::Full(camera) => Self::Full(camera.with_f_px(f_px)),
        }
    }

    /// The camera as a [`CameraModel`] (the ideal one for a pinhole).
    pub fn model(&self) -> CameraModel {
        match self {
            Self::Pinhole(k) => CameraModel::ideal(k),
            Self::Full(camera) => *camera,
        }
    }
}

/// The ground truth of one object: what the simulated network imitates and the metrics compare
/// with.
#[derive(Clone, Debug)]
pub struct ObjectTruth<'a> {
    /// The image.
    pub image_id: u64,
    /// The object within it (its mask value).
    pub instance_id: u32,
    /// The category.
    pub category: Category,
    /// The true camera.
    pub camera: ImageCamera,
    /// `camera_from_object`.
    pub pose: Pose,
    /// 3D box dimensions in metres.
    pub dims: Vector3<f64>,
    /// The ground-truth 2D box (visible box, or the amodal one when nothing is visible).
    pub gt_box: Box2,
    /// Points of the object's model (object frame, metres) for the metrics.
    pub model_points: &'a [Vector3<f64>],
}

impl ObjectTruth<'_> {
    /// The true projections of the 8 box corners; `None` if one is behind the camera.
    pub fn corners_2d(&self) -> Option<[Point2<f64>; 8]> {
        let corners = box_corners(&self.dims);
        let mut out = [Point2::origin(); 8];
        for (o, c) in out.iter_mut().zip(&corners) {
            *o = self.camera.project(&self.pose.transform(c))?;
        }
        Some(out)
    }
}

/// Every random number one object's simulation uses, drawn in a fixed order.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseDraws {
    /// Standard normal of the image's focal-length error.
    pub focal: f64,
    /// Standard normals of the viewpoint error's rotation vector.
    pub viewpoint: [f64; 3],
    /// Standard normal of the object's own part of the perspective error.
    pub perspective: f64,
    /// Standard normals of the dimensions: shared, then x, y, z.
    pub dims: [f64; 4],
    /// Standard normals of the corners: the shared (u, v), then (u, v) per corner.
    pub corners: [f64; 18],
    /// Uniform of the detection miss.
    pub miss: f64,
    /// Standard normals of the box edges: x_min, y_min, x_max, y_max.
    pub box_edges: [f64; 4],
    /// Uniform of the half-turn confusion.
    pub flip: f64,
    /// Side of the location-field grid these draws are for.
    pub grid: usize,
    /// White noise of the smooth field, 3 per cell (x, y, z), row-major cells.
    pub lf_smooth: Vec<f64>,
    /// Independent noise, 3 per cell.
    pub lf_point: Vec<f64>,
    /// Uniforms of the corrupted region: whether, and which point is its centre.
    pub corrupted: [f64; 2],
    /// Standard normals of the corrupted region's offset.
    pub corrupted_offset: [f64; 3],
    /// Uniform per cell: whether its point is an outlier.
    pub lf_outlier_pick: Vec<f64>,
    /// Uniforms per cell: where in the 3D box an outlier lands.
    pub lf_outlier_value: Vec<f64>,
    /// Uniform per corner: whether it is an outlier.
    pub bb_outlier_pick: [f64; 8],
    /// Uniforms per corner: where an outlier lands.
    pub bb_outlier_value: [f64; 16],
    /// Standard normal of the location field's scale error (drawn last, so that the draws
    /// before it are those of earlier versions).
    pub lf_scale: f64,
}

/// A uniform in (0, 1), never 0 or 1: 53 random bits, centred in their interval.
fn open_unit(rng: &mut SynthRng) -> f64 {
    ((rng.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
}

/// A standard normal by inversion (one uniform each, so the draw count is fixed).
fn standard_normal(rng: &mut SynthRng) -> f64 {
    normal_quantile(open_unit(rng))
}

impl NoiseDraws {
    /// The draws of object `instance_id` of image `image_id` in a run with seed `run_seed`, for
    /// a `grid x grid` location field.
    pub fn draw(run_seed: u64, image_id: u64, instance_id: u32, grid: usize) -> Self {
        let mut image_rng =
            rng_from_seed(derive_seed(run_seed, Stream::Noise, &[image_id, IMAGE_KEY]));
        let focal = standard_normal(&mut image_rng);
        let mut rng = rng_from_seed(derive_seed(
            run_seed,
            Stream::Noise,
            &[image_id, u64::from(instance_id)],
        ));
        let r = &mut rng;
        let viewpoint = std::array::from_fn(|_| standard_normal(r));
        let perspective = standard_normal(r);
        let dims = std::array::from_fn(|_| standard_normal(r));
        let corners = std::array::from_fn(|_| standard_normal(r));
        let miss = open_unit(r);
        let box_edges = std::array::from_fn(|_| standard_normal(r));
        let flip = open_unit(r);
        let cells = grid * grid;
        let lf_smooth = (0..3 * cells).map(|_| standard_normal(r)).collect();
        let lf_point = (0..3 * cells).map(|_| standard_normal(r)).collect();
        let corrupted = [open_unit(r), open_unit(r)];
        let corrupted_offset = std::array::from_fn(|_| standard_normal(r));
        let lf_outlier_pick = (0..cells).map(|_| open_unit(r)).collect();
        let lf_outlier_value = (0..3 * cells).map(|_| open_unit(r)).collect();
        let bb_outlier_pick = std::array::from_fn(|_| open_unit(r));
        let bb_outlier_value = std::array::from_fn(|_| open_unit(r));
        let lf_scale = standard_normal(r);
        Self {
            focal,
            viewpoint,
            perspective,
            dims,
            corners,
            miss,
            box_edges,
            flip,
            grid,
            lf_smooth,
            lf_point,
            corrupted,
            corrupted_offset,
            lf_outlier_pick,
            lf_outlier_value,
            bb_outlier_pick,
            bb_outlier_value,
            lf_scale,
        }
    }
}

/// Simulated correspondences of one object. `true_points_3d[i]` is the surface point (or box
/// corner) whose true projection, plus `offsets_2d[i]`, is `points_2d[i]`: the record that lets
/// the same prediction be replayed under another camera (multi-object images).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SimulatedCorrespondences {
    /// Predicted object-frame points, metres.
    pub points_3d: Vec<Vector3<f64>>,
    /// Their image positions, pixels.
    pub points_2d: Vec<Point2<f64>>,
    /// The true object points behind each image position.
    pub true_points_3d: Vec<Vector3<f64>>,
    /// The image-space noise in pixels added to each true projection.
    pub offsets_2d: Vec<Vector2<f64>>,
}

impl SimulatedCorrespondences {
    /// The same prediction seen by another camera: each true point projected with
    /// `camera` and `pose`, plus its offset scaled by `offset_scale`; `None` if a point does not
    /// project (behind that camera, or beyond its distortion's valid radius).
    pub fn replayed(
        &self,
        camera: &ImageCamera,
        pose: &Pose,
        offset_scale: f64,
    ) -> Option<SimulatedCorrespondences> {
        let mut out = self.clone();
        for ((p2, x), o) in out
            .points_2d
            .iter_mut()
            .zip(&self.true_points_3d)
            .zip(&self.offsets_2d)
        {
            *p2 = camera.project(&pose.transform(x))? + o * offset_scale;
        }
        Some(out)
    }
}

/// What the simulated network predicts for one object.
#[derive(Clone, Debug, PartialEq)]
pub struct Stage1Prediction {
    /// Whether the object was detected; undetected objects have no prediction.
    pub detected: bool,
    /// The predicted 2D box (the location field's region of interest).
    pub bbox: Box2,
    /// The predicted focal length of the image, pixels.
    pub f_px: f64,
    /// Whether the prediction confuses front and back.
    pub flipped: bool,
    /// The predicted 3D dimensions (BB).
    pub dims: Vector3<f64>,
    /// Location-field correspondences (LF); empty without a location field.
    pub lf: SimulatedCorrespondences,
    /// Box-corner correspondences (BB); empty when a corner is behind the camera.
    pub bb: SimulatedCorrespondences,
}

/// Which correspondences to simulate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Stage1Request {
    /// The location field (needs the field).
    pub lf: bool,
    /// The box corners.
    pub bb: bool,
}

/// The simulated Stage 1 of one object.
pub fn simulate_object(
    truth: &ObjectTruth<'_>,
    field: Option<&LocationFieldView<'_>>,
    preset: &NoisePreset,
    draws: &NoiseDraws,
    request: Stage1Request,
) -> Stage1Prediction {
    let f_px = truth.camera.f_px() * focal_log_error(preset, draws).exp();
    let detected = draws.miss >= preset.detection.miss_probability;
    let flipped = draws.flip < preset.outliers.flip_probability;
    let bbox = jittered_box(
        &truth.gt_box,
        preset.detection.box_jitter_rel,
        &draws.box_edges,
    );
    let dims = predicted_dims(&truth.dims, preset, &draws.dims);
    let turn = viewpoint_error(preset, draws);
    let seen_by = perspective_camera(truth, preset, draws);
    let lf = match (request.lf, field) {
        (true, Some(view)) => {
            let mut lf = simulate_location_field(truth, view, &bbox, &turn, flipped, preset, draws);
            if let Some((k, pose)) = &seen_by {
                foreshorten_location_field(&mut lf, truth, k, pose);
            }
            lf
        }
        _ => SimulatedCorrespondences::default(),
    };
    let bb = if request.bb {
        let (k, pose) = seen_by.unwrap_or((truth.camera, truth.pose));
        simulate_box_corners(truth, &k, &pose, &dims, &turn, flipped, preset, draws)
    } else {
        SimulatedCorrespondences::default()
    };
    Stage1Prediction {
        detected,
        bbox,
        f_px,
        flipped,
        dims,
        lf,
        bb,
    }
}

/// `ln(f_pred / f_gt)` of the image's focal prediction.
fn focal_log_error(preset: &NoisePreset, draws: &NoiseDraws) -> f64 {
    preset.focal.log_bias + preset.focal.log_sigma * draws.focal
}

/// The dolly-zoom camera the correspondences are foreshortened by (the image's camera with its
/// focal length scaled, lens kept, at the distance scaled alike); `None` without perspective
/// error.
fn perspective_camera(
    truth: &ObjectTruth<'_>,
    preset: &NoisePreset,
    draws: &NoiseDraws,
) -> Option<(ImageCamera, Pose)> {
    let p = &preset.perspective;
    let log_ratio = p.log_ratio(focal_log_error(preset, draws), draws.perspective);
    if log_ratio == 0.0 {
        return None;
    }
    let ratio = log_ratio.exp();
    Some((
        truth.camera.with_f_px(truth.camera.f_px() * ratio),
        Pose::new(truth.pose.rotation, truth.pose.translation * ratio),
    ))
}

/// Moves each location-field point's image position to where the dolly-zoom camera sees its
/// true surface point.
fn foreshorten_location_field(
    lf: &mut SimulatedCorrespondences,
    truth: &ObjectTruth<'_>,
    camera: &ImageCamera,
    pose: &Pose,
) {
    for ((p2, x), offset) in lf
        .points_2d
        .iter_mut()
        .zip(&lf.true_points_3d)
        .zip(lf.offsets_2d.iter_mut())
    {
        let (Some(seen), Some(true_2d)) = (
            camera.project(&pose.transform(x)),
            truth.camera.project(&truth.pose.transform(x)),
        ) else {
            continue;
        };
        *p2 = seen;
        // The offset is kept relative to the true projection for replays.
        *offset = seen - true_2d;
    }
}

/// The viewpoint error `dR`.
fn viewpoint_error(preset: &NoisePreset, draws: &NoiseDraws) -> Rotation3<f64> {
    let sigma_rad = preset.viewpoint.rotation_sigma_deg.to_radians();
    Rotation3::new(Vector3::from(draws.viewpoint) * sigma_rad)
}

fn jittered_box(gt: &Box2, jitter_rel: f64, z: &[f64; 4]) -> Box2 {
    let (w, h) = (gt.width(), gt.height());
    let mut b = Box2 {
        x_min: gt.x_min + jitter_rel * w * z[0],
        y_min: gt.y_min + jitter_rel * h * z[1],
        x_max: gt.x_max + jitter_rel * w * z[2],
        y_max: gt.y_max + jitter_rel * h * z[3],
    };
    if b.x_max - b.x_min < MIN_BOX_SIDE_PX {
        let c = 0.5 * (b.x_min + b.x_max);
        (b.x_min, b.x_max) = (c - 0.5 * MIN_BOX_SIDE_PX, c + 0.5 * MIN_BOX_SIDE_PX);
    }
    if b.y_max - b.y_min < MIN_BOX_SIDE_PX {
        let c = 0.5 * (b.y_min + b.y_max);
        (b.y_min, b.y_max) = (c - 0.5 * MIN_BOX_SIDE_PX, c + 0.5 * MIN_BOX_SIDE_PX);
    }
    b
}

fn predicted_dims(dims: &Vector3<f64>, preset: &NoisePreset, z: &[f64; 4]) -> Vector3<f64> {
    let rho = preset.dims.correlation;
    let (shared, own) = (rho.sqrt(), (1.0 - rho).sqrt());
    Vector3::from_fn(|i, _| {
        dims[i] * (preset.dims.log_sigma * (shared * z[0] + own * z[1 + i])).exp()
    })
}

#[allow(clippy::too_many_arguments)]
fn simulate_box_corners(
    truth: &ObjectTruth<'_>,
    seen_k: &ImageCamera,
    seen_pose: &Pose,
    dims_pred: &Vector3<f64>,
    turn: &Rotation3<f64>,
    flipped: bool,
    preset: &NoisePreset,
    draws: &NoiseDraws,
) -> SimulatedCorrespondences {
    let Some(true_2d) = truth.corners_2d() else {
        return SimulatedCorrespondences::default();
    };
    // The corners as the network sees them: turned by the viewpoint error.
    let turned_3d: Vec<Vector3<f64>> = box_corners(&truth.dims).iter().map(|c| turn * c).collect();
    // Where the network puts them (through the perspective camera), and where the true camera
    // sees them (offsets are recorded against the latter, for replays under other cameras).
    let mut turned_2d = Vec::with_capacity(8);
    let mut true_turned_2d = Vec::with_capacity(8);
    for c in &turned_3d {
        let (Some(p), Some(q)) = (
            seen_k.project(&seen_pose.transform(c)),
            truth.camera.project(&truth.pose.transform(c)),
        ) else {
            return SimulatedCorrespondences::default();
        };
        turned_2d.push(p);
        true_turned_2d.push(q);
    }
    let pred_3d = box_corners(dims_pred);
    let extent =
        Box2::from_points(true_2d.iter().map(|p| [p.x, p.y])).unwrap_or(Box2::from([0.0; 4]));
    let scale_px = preset.box_corners.sigma_rel * extent.diagonal();
    let rho = preset.box_corners.correlation;
    let (shared, own) = (rho.sqrt(), (1.0 - rho).sqrt());
    let mut out = SimulatedCorrespondences::default();
    for (k, predicted_corner) in pred_3d.iter().enumerate() {
        // Under a half turn, the network puts corner k where corner k ^ 5 is seen.
        let seen = if flipped { k ^ FLIP_CORNER_BITS } else { k };
        let noise = Vector2::new(
            scale_px * (shared * draws.corners[0] + own * draws.corners[2 + 2 * k]),
            scale_px * (shared * draws.corners[1] + own * draws.corners[3 + 2 * k]),
        );
        let mut p2 = turned_2d[seen] + noise;
        if draws.bb_outlier_pick[k] < preset.outliers.bb_fraction {
            let (w, h) = (extent.width(), extent.height());
            let u = extent.x_min - BB_OUTLIER_MARGIN * w
                + (1.0 + 2.0 * BB_OUTLIER_MARGIN) * w * draws.bb_outlier_value[2 * k];
            let v = extent.y_min - BB_OUTLIER_MARGIN * h
                + (1.0 + 2.0 * BB_OUTLIER_MARGIN) * h * draws.bb_outlier_value[2 * k + 1];
            p2 = Point2::new(u, v);
        }
        let offset = p2 - true_turned_2d[seen];
        out.points_3d.push(*predicted_corner);
        out.points_2d.push(p2);
        out.true_points_3d.push(turned_3d[seen]);
        out.offsets_2d.push(offset);
    }
    out
}

/// The grid mask after `steps` 4-neighbour erosions (cells outside the grid count as empty).
fn erode(occupied: &[bool], grid: usize, steps: u32) -> Vec<bool> {
    let mut current = occupied.to_vec();
    for _ in 0..steps {
        let prev = current.clone();
        let at = |i: isize, j: isize| {
            i >= 0
                && j >= 0
                && (i as usize) < grid
                && (j as usize) < grid
                && prev[j as usize * grid + i as usize]
        };
        for j in 0..grid {
            for i in 0..grid {
                let (ii, jj) = (i as isize, j as isize);
                current[j * grid + i] = prev[j * grid + i]
                    && at(ii - 1, jj)
                    && at(ii + 1, jj)
                    && at(ii, jj - 1)
                    && at(ii, jj + 1);
            }
        }
    }
    current
}

/// A Gaussian random field on the grid with unit variance in every cell: white noise
/// convolved with a Gaussian of sigma `length_cells` (separably, cut at 3 sigma and the grid's
/// edges), each cell divided by its kernel's norm. `channel` picks one of the 3 interleaved
/// white-noise channels. White noise itself for a zero length.
pub fn smooth_field(white: &[f64], grid: usize, channel: usize, length_cells: f64) -> Vec<f64> {
    let at = |cell: usize| white[3 * cell + channel];
    if length_cells <= 0.0 {
        return (0..grid * grid).map(at).collect();
    }
    let radius = (KERNEL_RADIUS_SIGMAS * length_cells).ceil() as isize;
    let kernel: Vec<f64> = (-radius..=radius)
        .map(|d| (-0.5 * (d as f64 / length_cells).powi(2)).exp())
        .collect();
    // Per line position, the squared norm of the kernel cut at the edges.
    let norms: Vec<f64> = (0..grid as isize)
        .map(|p| {
            (-radius..=radius)
                .filter(|d| (0..grid as isize).contains(&(p + d)))
                .map(|d| kernel[(d + radius) as usize].powi(2))
                .sum()
        })
        .collect();
    let mut rows = vec![0.0; grid * grid];
    for j in 0..grid {
        for i in 0..grid as isize {
            rows[j * grid + i as usize] = (-radius..=radius)
                .filter(|d| (0..grid as isize).contains(&(i + d)))
                .map(|d| kernel[(d + radius) as usize] * at(j * grid + (i + d) as usize))
                .sum();
        }
    }
    let mut out = vec![0.0; grid * grid];
    for j in 0..grid as isize {
        for i in 0..grid {
            let sum: f64 = (-radius..=radius)
                .filter(|d| (0..grid as isize).contains(&(j + d)))
                .map(|d| kernel[(d + radius) as usize] * rows[(j + d) as usize * grid + i])
                .sum();
            out[j as usize * grid + i] = sum / (norms[i] * norms[j as usize]).sqrt();
        }
    }
    out
}

fn simulate_location_field(
    truth: &ObjectTruth<'_>,
    view: &LocationFieldView<'_>,
    bbox: &Box2,
    turn: &Rotation3<f64>,
    flipped: bool,
    preset: &NoisePreset,
    draws: &NoiseDraws,
) -> SimulatedCorrespondences {
    let noise = &preset.location_field;
    let grid = draws.grid;
    let Ok(mask_value) = u16::try_from(truth.instance_id) else {
        return SimulatedCorrespondences::default();
    };
    let samples = grid_samples(view, bbox, mask_value, grid);
    let mut occupied = vec![false; grid * grid];
    for s in &samples {
        occupied[s.cell] = true;
    }
    let kept_cells = {
        let eroded = erode(&occupied, grid, noise.erosion_cells);
        let remaining = samples
            .iter()
            .filter(|s| s.first_of_pixel && eroded[s.cell])
            .count();
        if remaining >= MIN_ERODED_POINTS {
            eroded
        } else {
            occupied
        }
    };
    let kept: Vec<&GridSample> = samples
        .iter()
        .filter(|s| s.first_of_pixel && kept_cells[s.cell])
        .collect();
    let diagonal_m = truth.dims.norm();
    let smooth: [Vec<f64>; 3] = std::array::from_fn(|c| {
        if noise.smooth_sigma_rel > 0.0 {
            smooth_field(&draws.lf_smooth, grid, c, noise.smooth_length_cells)
        } else {
            vec![0.0; grid * grid]
        }
    });
    let corrupted_centre = (draws.corrupted[0] < noise.corrupted_probability && !kept.is_empty())
        .then(|| {
            let pick = ((draws.corrupted[1] * kept.len() as f64) as usize).min(kept.len() - 1);
            kept[pick].cell
        });
    let corrupted_radius = noise.corrupted_radius_rel * grid as f64;
    let corrupted_offset =
        Vector3::from(draws.corrupted_offset) * noise.corrupted_sigma_rel * diagonal_m;
    let half = truth.dims / 2.0;
    let scale = (noise.scale_log_sigma * draws.lf_scale).exp();
    let mut out = SimulatedCorrespondences::default();
    for s in kept {
        let c = s.cell;
        let mut error = Vector3::from_fn(|k, _| {
            diagonal_m
                * (noise.smooth_sigma_rel * smooth[k][c]
                    + noise.point_sigma_rel * draws.lf_point[3 * c + k])
        });
        if let Some(centre) = corrupted_centre {
            let (ci, cj) = ((centre % grid) as f64, (centre / grid) as f64);
            let (i, j) = ((c % grid) as f64, (c / grid) as f64);
            if (i - ci).hypot(j - cj) <= corrupted_radius {
                error += corrupted_offset;
            }
        }
        let mut predicted = scale * (turn.inverse() * s.point + error);
        if flipped {
            predicted = Vector3::new(-predicted.x, predicted.y, -predicted.z);
        }
        if draws.lf_outlier_pick[c] < preset.outliers.lf_fraction {
            predicted = Vector3::from_fn(|k, _| {
                -half[k] + 2.0 * half[k] * draws.lf_outlier_value[3 * c + k]
            });
        }
        out.points_3d.push(predicted);
        out.points_2d.push(s.pixel_centre);
        out.true_points_3d.push(s.point);
        // The 2D position is the pixel centre; its offset from the true point's projection is
        // the renderer's sub-pixel error, replayed as zero.
        out.offsets_2d.push(Vector2::zeros());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::predictions::sample_location_field;

    #[test]
    fn draws_are_fixed_by_their_keys() {
        let a = NoiseDraws::draw(5, 3, 1, 28);
        assert_eq!(a, NoiseDraws::draw(5, 3, 1, 28));
        assert_ne!(a.dims, NoiseDraws::draw(5, 3, 2, 28).dims);
        // The focal draw belongs to the image, not the object.
        assert_eq!(a.focal, NoiseDraws::draw(5, 3, 2, 28).focal);
        assert_ne!(a.focal, NoiseDraws::draw(5, 4, 1, 28).focal);
        assert_eq!(a.lf_smooth.len(), 3 * 28 * 28);
    }

    #[test]
    fn draws_have_their_distributions() {
        // Over many objects: uniforms have mean 1/2, normals unit variance, and the focal
        // error's median matches the closed form for the preset's spread.
        let n = 4000;
        let draws: Vec<NoiseDraws> = (0..n).map(|i| NoiseDraws::draw(7, i, 1, 2)).collect();
        let miss_rate = draws.iter().filter(|d| d.miss < 0.03).count() as f64 / n as f64;
        assert!((miss_rate - 0.03).abs() < 0.01, "miss rate {miss_rate}");
        let var = draws.iter().map(|d| d.focal * d.focal).sum::<f64>() / n as f64;
        assert!((var - 1.0).abs() < 0.08, "focal variance {var}");
        let sigma = 0.259;
        let errors: Vec<f64> = draws
            .iter()
            .map(|d| ((sigma * d.focal).exp() - 1.0).abs())
            .collect();
        let m = crate::metrics::median(&errors).expect("non-empty");
        let expected = super::super::noise::focal_median_error(0.0, sigma);
        assert!(
            (m - expected).abs() < 0.012,
            "median focal error {m}, expected {expected}"
        );
    }

    #[test]
    fn smooth_field_has_unit_variance_and_correlation() {
        let grid = 28;
        let mut rng = rng_from_seed(9);
        let trials = 200;
        let (mut var, mut neighbour, mut count) = (0.0, 0.0, 0.0);
        for _ in 0..trials {
            let white: Vec<f64> = (0..3 * grid * grid)
                .map(|_| standard_normal(&mut rng))
                .collect();
            let f = smooth_field(&white, grid, 1, 3.0);
            for j in 0..grid {
                for i in 0..grid - 1 {
                    var += f[j * grid + i].powi(2);
                    neighbour += f[j * grid + i] * f[j * grid + i + 1];
                    count += 1.0;
                }
            }
        }
        let (var, corr) = (var / count, neighbour / var);
        // Unit variance within sampling error (~1%); a Gaussian kernel of sigma L gives the
        // correlation exp(-1 / (4 L^2)) between neighbours, 0.97 for L = 3 (less near edges).
        assert!((var - 1.0).abs() < 0.05, "variance {var}");
        assert!(
            (corr - (-1.0f64 / 36.0).exp()).abs() < 0.02,
            "neighbour correlation {corr}"
        );
        let white: Vec<f64> = (0..3 * grid * grid)
            .map(|_| standard_normal(&mut rng))
            .collect();
        let f = smooth_field(&white, grid, 2, 0.0);
        assert_eq!(f[5], white[3 * 5 + 2]);
    }

    #[test]
    fn erosion_removes_thin_parts() {
        // A 6 x 6 block and a 1-cell-wide leg below it on a 10 x 10 grid.
        let grid = 10;
        let mut occupied = vec![false; grid * grid];
        for j in 1..7 {
            for i in 2..8 {
                occupied[j * grid + i] = true;
            }
        }
        for j in 7..10 {
            occupied[j * grid + 3] = true;
        }
        let eroded = erode(&occupied, grid, 1);
        assert!((7..10).all(|j| !eroded[j * grid + 3]), "the leg is gone");
        // The 4 x 4 core of the block, and the block cell the leg hangs from.
        assert_eq!(eroded.iter().filter(|o| **o).count(), 17);
        assert!(eroded[6 * grid + 3] && !eroded[6 * grid + 2]);
        assert_eq!(erode(&occupied, grid, 0), occupied);
    }

    #[test]
    fn noise_free_sampling_matches_stage2_sampling() {
        let (w, h) = (40usize, 30usize);
        let xyz: Vec<[f32; 3]> = (0..w * h)
            .map(|i| [(i % w) as f32 * 0.01, (i / w) as f32 * 0.01, 0.5])
            .collect();
        let mask: Vec<u16> = (0..w * h)
            .map(|i| u16::from((5..30).contains(&(i % w)) && (3..25).contains(&(i / w))))
            .collect();
        let view = LocationFieldView {
            width: w,
            height: h,
            xyz: &xyz,
            mask: &mask,
        };
        let gt_box = Box2::from([5.0, 3.0, 30.0, 25.0]);
        let truth = ObjectTruth {
            image_id: 0,
            instance_id: 1,
            category: Category::Chair,
            camera: ImageCamera::Pinhole(Intrinsics::centred(50.0, w as u32, h as u32)),
            pose: Pose::new(nalgebra::Rotation3::identity(), Vector3::new(0.0, 0.0, 3.0)),
            dims: Vector3::new(0.5, 0.5, 0.5),
            gt_box,
            model_points: &[],
        };
        let draws = NoiseDraws::draw(1, 0, 1, 28);
        let preset = NoisePreset::noise_free();
        let p = simulate_object(
            &truth,
            Some(&view),
            &preset,
            &draws,
            Stage1Request { lf: true, bb: true },
        );
        let reference = sample_location_field(&view, &gt_box, 1, 28);
        assert_eq!(p.lf.points_2d, reference.points_2d);
        assert_eq!(p.lf.points_3d, reference.points_3d);
        assert_eq!(p.f_px, 50.0);
        assert!(p.detected && !p.flipped);
        assert_eq!(p.bbox, gt_box);
        let corners = truth.corners_2d().expect("in front");
        assert_eq!(p.bb.points_2d, corners.to_vec());
    }

    /// The replay test's full camera: `fy != fx`, skew, an off-centre principal point and
    /// barrel distortion.
    fn full_camera() -> ImageCamera {
        let camera = CameraModel::new(crate::camera::CameraParams {
            fx: 400.0,
            fy: 420.0,
            cx: 170.0,
            cy: 115.0,
            skew: 8.0,
            width: 320,
            height: 240,
            distortion: crate::camera::Distortion::standard(-0.12, 0.03, 0.001, -0.002, 0.0),
        })
        .expect("valid camera");
        ImageCamera::from_model(camera)
    }

    #[test]
    fn replay_under_a_dolly_camera_keeps_the_offsets() {
        let pinhole = ImageCamera::Pinhole(Intrinsics::centred(400.0, 320, 240));
        for camera in [pinhole, full_camera()] {
            let truth = ObjectTruth {
                image_id: 2,
                instance_id: 1,
                category: Category::Sofa,
                camera,
                pose: Pose::new(
                    nalgebra::Rotation3::from_euler_angles(0.1, 0.8, -0.05),
                    Vector3::new(-0.2, 0.1, 5.0),
                ),
                dims: Vector3::new(2.0, 0.9, 0.9),
                gt_box: Box2::from([60.0, 80.0, 260.0, 170.0]),
                model_points: &[],
            };
            let preset = NoisePreset::resolve("pix3d").expect("preset");
            let draws = NoiseDraws::draw(3, 2, 1, 28);
            let request = Stage1Request {
                lf: false,
                bb: true,
            };
            let p = simulate_object(&truth, None, &preset, &draws, request);
            assert_eq!(p.bb.points_2d.len(), 8, "{camera:?}");
            // Under its own camera the replay is the prediction itself.
            let same =
                p.bb.replayed(&truth.camera, &truth.pose, 1.0)
                    .expect("in front");
            for (a, b) in same.points_2d.iter().zip(&p.bb.points_2d) {
                assert!((a - b).norm() < 1e-9, "{camera:?}: {a} against {b}");
            }
            // Under a camera with twice the focal length at twice the distance the offsets
            // stay.
            let k2 = truth.camera.with_f_px(800.0);
            let pose2 = Pose::new(truth.pose.rotation, truth.pose.translation * 2.0);
            let moved = p.bb.replayed(&k2, &pose2, 1.0).expect("in front");
            for ((q, x), o) in moved
                .points_2d
                .iter()
                .zip(&p.bb.true_points_3d)
                .zip(&p.bb.offsets_2d)
            {
                let seen = k2.project(&pose2.transform(x)).expect("in front");
                assert!((q - seen - o).norm() < 1e-9, "{camera:?}");
            }
        }
    }

    #[test]
    fn noise_free_corners_project_through_the_full_camera() {
        // Without noise the corners are the full camera's projections, which differ from the
        // pinhole part's by pixels under this lens: the distortion is not dropped.
        let camera = full_camera();
        let truth = ObjectTruth {
            image_id: 0,
            instance_id: 1,
            category: Category::Table,
            camera,
            pose: Pose::new(
                nalgebra::Rotation3::from_euler_angles(0.3, -0.6, 0.1),
                Vector3::new(0.3, -0.1, 4.0),
            ),
            dims: Vector3::new(1.6, 0.8, 0.9),
            gt_box: Box2::from([40.0, 50.0, 280.0, 200.0]),
            model_points: &[],
        };
        let request = Stage1Request {
            lf: false,
            bb: true,
        };
        let draws = NoiseDraws::draw(1, 0, 1, 28);
        let p = simulate_object(&truth, None, &NoisePreset::noise_free(), &draws, request);
        let ImageCamera::Full(model) = camera else {
            panic!("a full camera")
        };
        let pinhole = model.undistorted_intrinsics();
        let mut largest_px: f64 = 0.0;
        for (x, p2) in box_corners(&truth.dims).iter().zip(&p.bb.points_2d) {
            let exact = model.project(&truth.pose.transform(x)).expect("projects");
            assert!((exact - p2).norm() < 1e-12, "{exact} against {p2}");
            let ideal = pinhole.project(&truth.pose.transform(x)).expect("in front");
            largest_px = largest_px.max((ideal - p2).norm());
        }
        assert!(
            largest_px > 1.0,
            "the lens moves corners by {largest_px} px"
        );
    }

    #[test]
    fn flipped_corners_are_matched_a_half_turn_away() {
        let truth = ObjectTruth {
            image_id: 0,
            instance_id: 1,
            category: Category::Car,
            camera: ImageCamera::Pinhole(Intrinsics::centred(500.0, 640, 480)),
            pose: Pose::new(
                nalgebra::Rotation3::from_euler_angles(0.2, 0.5, 0.1),
                Vector3::new(0.1, 0.0, 6.0),
            ),
            dims: Vector3::new(1.8, 1.5, 4.2),
            gt_box: Box2::from([100.0, 100.0, 300.0, 300.0]),
            model_points: &[],
        };
        let mut preset = NoisePreset::noise_free();
        preset.outliers.flip_probability = 1.0;
        let draws = NoiseDraws::draw(1, 0, 1, 28);
        let p = simulate_object(
            &truth,
            None,
            &preset,
            &draws,
            Stage1Request {
                lf: false,
                bb: true,
            },
        );
        assert!(p.flipped);
        // The flipped prediction is exactly the projection of the object turned a half turn.
        let half_turn =
            nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
        let turned = Pose::new(truth.pose.rotation * half_turn, truth.pose.translation);
        for (x, p2) in p.bb.points_3d.iter().zip(&p.bb.points_2d) {
            let q = truth
                .camera
                .project(&turned.transform(x))
                .expect("in front");
            assert!((q - p2).norm() < 1e-9);
        }
    }
}
