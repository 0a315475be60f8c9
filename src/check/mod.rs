//! `synth check`: verifies a dataset as a whole and every sample against its annotation, and
//! reports each problem and the worst samples.
//!
//! The dataset as a whole ([`structure`]): the manifest is present, valid, complete and agrees
//! with the annotation lines; the lines parse and hold image ids `first..end` once each, in
//! order; every path stays inside the root; every model is present and reads. Every file a
//! sample names must be a regular file inside the root that decodes at its annotated size (each
//! decode bounded by that size before it allocates).
//!
//! Per sample: the file-level checks of [`crate::verify::check_sample`] (location-field round
//! trip onto pixel centres, depth against the pose, corners, 19-vector, rotation, intrinsics,
//! boxes and pixel counts against the mask); the visibility fields against each other
//! (`px_count_visib <= px_count_all`, `visib_fract`, `occluded`, `truncated`, the visible box
//! inside the image and, within a pixel, inside the amodal box); and Stage 2 from the ground
//! truth's own correspondences: the location field sampled on the paper's 28 x 28 grid inside
//! the visible box, and the 8 annotated box corners, each solved from an initial focal length
//! [`STAGE2_FOCAL_OFFSET`] off, must give back the annotated R, t and f (from the location field
//! only for objects with at least [`STAGE2_MIN_VISIBLE_PX`] visible pixels; the others are
//! skipped with the reason). [`CheckOptions::quick`] skips the location-field, depth and Stage 2
//! checks (the per-pixel geometry), never the structure or the files' decoding. Samples are
//! checked in parallel; the result does not depend on the thread count.

pub mod structure;

use std::path::{Path, PathBuf};

use nalgebra::{Point2, Vector3};
use rayon::prelude::*;
use serde::Serialize;

use crate::camera::{CameraModel, Intrinsics};
use crate::dataset::annotation::is_occluded;
use crate::dataset::exr::LfPrecision;
use crate::dataset::{DatasetError, ImageAnnotation, read_sample_files};
use crate::geometry::box_corners;
use crate::metrics::{rotation_error_rad, translation_error};
use crate::predictions::{LOCATION_FIELD_GRID, LocationFieldView, sample_location_field};
use crate::solver::{self, Stage2Params};
use crate::verify::{SampleCheck, SampleFiles, check_loaded};

/// Stage 2 starts from the annotated focal length times `1 + STAGE2_FOCAL_OFFSET`, so that the
/// refinement has to recover the focal length rather than keep it.
pub const STAGE2_FOCAL_OFFSET: f64 = 0.1;

/// Stage 2 from the location field runs only on objects with at least this many visible pixels
/// in the mask; below it the recovery is skipped with the reason. A sliver of an occluded object,
/// a few pixels of a far, small one, gives a handful of nearly coplanar points seen under weak
/// perspective, from which R, t and f are ill-conditioned: the measured errors there are the
/// solver's, not the annotation's. Measured on 900 images of 6 to 16 chairs (96 x 72 and
/// 128 x 96, 9600 objects): objects of 4 to 49 visible pixels exceeded the tolerances, none of
/// 50 or more. The box corners need no such minimum: they are exact in f64.
pub const STAGE2_MIN_VISIBLE_PX: u64 = 100;

/// Default number of worst samples listed.
pub const DEFAULT_WORST: usize = 10;

/// A visible box may reach this far past the amodal box: a mask pixel is in when its centre is
/// covered, so its edge can lie half a pixel outside the projected mesh, plus rounding.
const VISIBLE_IN_AMODAL_SLACK_PX: f64 = 1.0;

/// `visib_fract` is a ratio of counts; it is compared with this tolerance.
const VISIB_FRACT_TOLERANCE: f64 = 1e-12;

/// Rounding of a half-precision float, relative to its magnitude: half its 10-bit mantissa's
/// spacing.
pub const HALF_ROUNDING_REL: f64 = 1.0 / 2048.0;

/// Stage 2 from a half-precision location field meets its tolerances times this.
pub const HALF_STAGE2_FACTOR: f64 = 10.0;

/// The thresholds a sample must meet.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CheckTolerances {
    /// Location-field point reprojected onto its pixel centre, pixels.
    pub lf_reprojection_px: f64,
    /// Depth against `(R X + t).z`, relative.
    pub depth_rel: f64,
    /// Annotated 2D corner against the projection of its 3D corner, pixels.
    pub corner_px: f64,
    /// Annotated 3D corners against the corners of `dims`, metres.
    pub corner_3d_m: f64,
    /// 19-vector against the corners and dims.
    pub vector19: f64,
    /// `|R^T R - I|` and `|det R - 1|`.
    pub rotation_orthonormality: f64,
    /// `K`, `f_mm` and `f_px` against each other.
    pub intrinsics: f64,
    /// How far a location-field point may lie outside its object's 3D box, metres.
    pub lf_outside_box_m: f64,
    /// Stage 2 from the location field: rotation error, radians.
    pub lf_rotation_rad: f64,
    /// Stage 2 from the location field: relative translation error.
    pub lf_translation_rel: f64,
    /// Stage 2 from the location field: relative focal error.
    pub lf_focal_rel: f64,
    /// Stage 2 from the box corners: rotation error, radians.
    pub bb_rotation_rad: f64,
    /// Stage 2 from the box corners: relative translation error.
    pub bb_translation_rel: f64,
    /// Stage 2 from the box corners: relative focal error.
    pub bb_focal_rel: f64,
}

impl Default for CheckTolerances {
    /// The bounds every sample `synth generate` writes meets with a wide margin (measured worst
    /// cases in docs/simulate.md).
    fn default() -> Self {
        Self {
            lf_reprojection_px: 0.01,
            depth_rel: 1e-5,
            corner_px: 1e-6,
            corner_3d_m: 1e-9,
            vector19: 1e-9,
            rotation_orthonormality: 1e-9,
            intrinsics: 1e-9,
            lf_outside_box_m: 1e-3,
            lf_rotation_rad: 1e-4,
            lf_translation_rel: 1e-3,
            lf_focal_rel: 1e-3,
            bb_rotation_rad: 1e-6,
            bb_translation_rel: 1e-6,
            bb_focal_rel: 1e-6,
        }
    }
}

impl CheckTolerances {
    /// The tolerances for one sample whose location field is stored in half precision: the
    /// location-field measures widen by the largest effect of rounding each coordinate (at most
    /// [`HALF_ROUNDING_REL`] of the object's largest half extent) at the object's nearest
    /// depth; the other measures are unchanged.
    pub fn for_half_precision(&self, annotation: &ImageAnnotation) -> Self {
        let mut out = *self;
        let (mut extra_px, mut extra_rel, mut extra_m) = (0.0f64, 0.0f64, 0.0f64);
        for o in &annotation.objects {
            let half = Vector3::from(o.dims) / 2.0;
            // A coordinate of magnitude at most `half.max()` moves by at most this, in 3D.
            let moved_m = 3f64.sqrt() * HALF_ROUNDING_REL * half.max();
            let nearest_m = (o.t[2] - half.norm()).max(f64::EPSILON);
            // A point at depth z moved by d projects at most f d (1 + |x/z|) / z away; the
            // factor 2 bounds (1 + |x/z|) inside any image whose field of view is below 90 deg.
            extra_px = extra_px.max(2.0 * annotation.f_px * moved_m / nearest_m);
            extra_rel = extra_rel.max(moved_m / nearest_m);
            extra_m = extra_m.max(moved_m);
        }
        out.lf_reprojection_px += extra_px;
        out.depth_rel += extra_rel;
        out.lf_outside_box_m += extra_m;
        out.lf_rotation_rad *= HALF_STAGE2_FACTOR;
        out.lf_translation_rel *= HALF_STAGE2_FACTOR;
        out.lf_focal_rel *= HALF_STAGE2_FACTOR;
        out
    }
}

/// Stage 2 of one object from one kind of ground-truth correspondences.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Stage2Recovery {
    /// Correspondences used.
    pub correspondences: usize,
    /// Rotation error against the annotation, radians.
    pub rotation_rad: f64,
    /// Relative translation error.
    pub translation_rel: f64,
    /// Relative focal error.
    pub focal_rel: f64,
    /// Why Stage 2 failed, if it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Why Stage 2 was not run, if it was not (the errors are then 0 and count for nothing).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skipped: Option<String>,
}

impl Stage2Recovery {
    fn failed(correspondences: usize, error: String) -> Self {
        Self {
            correspondences,
            rotation_rad: f64::INFINITY,
            translation_rel: f64::INFINITY,
            focal_rel: f64::INFINITY,
            error: Some(error),
            skipped: None,
        }
    }

    fn skipped(reason: String) -> Self {
        Self {
            correspondences: 0,
            rotation_rad: 0.0,
            translation_rel: 0.0,
            focal_rel: 0.0,
            error: None,
            skipped: Some(reason),
        }
    }
}

/// Stage 2 of one object.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObjectCheck {
    /// The object.
    pub instance_id: u32,
    /// The largest distance of one of its location-field points outside its 3D box, metres
    /// (the points lie on the model's surface, so inside its box).
    pub lf_outside_box_m: f64,
    /// From the location field.
    pub lf: Stage2Recovery,
    /// From the box corners.
    pub bb: Stage2Recovery,
}

/// Everything checked for one sample.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SampleReport {
    /// The sample.
    pub image_id: u64,
    /// The file-level checks; `None` when a file could not be read.
    pub files: Option<SampleCheck>,
    /// Stage 2 per object.
    pub objects: Vec<ObjectCheck>,
    /// Each failed check, in words.
    pub failures: Vec<String>,
    /// The largest ratio of a measured deviation to its tolerance (infinite for a failure
    /// without a measure); above 1 means failed. Samples are ranked by it.
    pub score: f64,
}

impl SampleReport {
    /// Whether every check passed.
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

/// The dataset's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DatasetReport {
    /// The dataset root.
    pub root: String,
    /// Samples checked.
    pub samples: usize,
    /// Samples that passed every check.
    pub passed: usize,
    /// Samples that failed one or more.
    pub failed: usize,
    /// The tolerances applied.
    pub tolerances: CheckTolerances,
    /// The `occluded` threshold the manifest records.
    pub occluded_below_visib_fract: f64,
    /// The location fields' sample type (from the manifest); with f16 each sample's
    /// location-field tolerances widen ([`CheckTolerances::for_half_precision`]).
    pub lf_precision: LfPrecision,
    /// The largest value of each measure over the dataset.
    pub maxima: Vec<(String, f64)>,
    /// The worst samples, worst first.
    pub worst: Vec<SampleReport>,
    /// Image ids of every failed sample.
    pub failed_ids: Vec<u64>,
    /// Objects whose Stage 2 from the location field was skipped (fewer than
    /// [`STAGE2_MIN_VISIBLE_PX`] visible pixels).
    pub lf_stage2_skipped: usize,
    /// Problems of the dataset as a whole (manifest, annotation lines, ids, paths, models), in
    /// words; absent from the JSON when there are none.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub problems: Vec<String>,
    /// Whether the per-pixel geometry was skipped (`--quick`); absent from the JSON when not.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub quick: bool,
}

impl DatasetReport {
    /// Whether the dataset passed: no problem of the whole and no failed sample.
    pub fn passed(&self) -> bool {
        self.problems.is_empty() && self.failed == 0
    }
}

/// Why a dataset could not be checked at all.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CheckError {
    /// The manifest or `annotations.jsonl` could not be read.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The dataset has no samples.
    #[error("{root}: annotations.jsonl has no samples")]
    Empty {
        /// The dataset root.
        root: PathBuf,
    },
}

/// Settings of a check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CheckOptions {
    /// The thresholds.
    pub tolerances: CheckTolerances,
    /// How many worst samples to list.
    pub worst: usize,
    /// Skip the per-pixel geometry (location field, depth, Stage 2); the structure and every
    /// file's decoding are still checked.
    pub quick: bool,
}

impl Default for CheckOptions {
    fn default() -> Self {
        Self {
            tolerances: CheckTolerances::default(),
            worst: DEFAULT_WORST,
            quick: false,
        }
    }
}

/// Checks every sample of the dataset at `root`.
pub fn check_dataset(root: &Path, options: &CheckOptions) -> Result<DatasetReport, CheckError> {
    let structure = structure::check_structure(root)?;
    if structure.records.is_empty() && structure.problems.is_empty() {
        return Err(CheckError::Empty {
            root: root.to_owned(),
        });
    }
    let threshold = structure.occluded_below_visib_fract;
    let lf_precision = structure.lf_precision;
    let reports: Vec<SampleReport> = structure
        .records
        .par_iter()
        .map(|a| {
            let tolerances = match lf_precision {
                LfPrecision::F32 => options.tolerances,
                LfPrecision::F16 => options.tolerances.for_half_precision(a),
            };
            check_one(root, a, &tolerances, threshold, options.quick)
        })
        .collect();
    let failed_ids: Vec<u64> = reports
        .iter()
        .filter(|r| !r.passed())
        .map(|r| r.image_id)
        .collect();
    let maxima = maxima(&reports);
    let mut ranked: Vec<&SampleReport> = reports.iter().collect();
    ranked.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(a.image_id.cmp(&b.image_id))
    });
    let worst = ranked.into_iter().take(options.worst).cloned().collect();
    let lf_stage2_skipped = reports
        .iter()
        .flat_map(|r| &r.objects)
        .filter(|o| o.lf.skipped.is_some())
        .count();
    Ok(DatasetReport {
        root: root.display().to_string(),
        samples: reports.len(),
        passed: reports.len() - failed_ids.len(),
        failed: failed_ids.len(),
        tolerances: options.tolerances,
        occluded_below_visib_fract: threshold,
        lf_precision,
        maxima,
        worst,
        failed_ids,
        lf_stage2_skipped,
        problems: structure.problems,
        quick: options.quick,
    })
}

/// The measures of the per-pixel sample checks, which `--quick` skips.
const PER_PIXEL_MEASURES: [&str; 7] = [
    "lf_reprojection_px",
    "depth_rel",
    "corner_px",
    "corner_3d_m",
    "vector19",
    "rotation_orthonormality",
    "intrinsics",
];

/// The largest value of each measure (NaN-free: a missing measure counts as infinite).
fn maxima(reports: &[SampleReport]) -> Vec<(String, f64)> {
    let files = |f: fn(&SampleCheck) -> f64| {
        reports
            .iter()
            .map(|r| r.files.as_ref().map_or(f64::INFINITY, f))
            .fold(0.0, f64::max)
    };
    let objects = |f: fn(&ObjectCheck) -> f64| {
        reports
            .iter()
            .flat_map(|r| r.objects.iter().map(f))
            .fold(0.0, f64::max)
    };
    vec![
        (
            "lf_reprojection_px".to_owned(),
            files(|c| c.lf_reprojection_max_px),
        ),
        ("depth_rel".to_owned(), files(|c| c.depth_max_rel)),
        ("corner_px".to_owned(), files(|c| c.corner_max_px)),
        ("corner_3d_m".to_owned(), files(|c| c.corner_3d_max_m)),
        ("vector19".to_owned(), files(|c| c.vector19_max)),
        (
            "rotation_orthonormality".to_owned(),
            files(|c| c.rotation_orthonormality_max),
        ),
        ("intrinsics".to_owned(), files(|c| c.intrinsics_max)),
        (
            "lf_outside_box_m".to_owned(),
            objects(|o| o.lf_outside_box_m),
        ),
        ("lf_rotation_rad".to_owned(), objects(|o| o.lf.rotation_rad)),
        (
            "lf_translation_rel".to_owned(),
            objects(|o| o.lf.translation_rel),
        ),
        ("lf_focal_rel".to_owned(), objects(|o| o.lf.focal_rel)),
        ("bb_rotation_rad".to_owned(), objects(|o| o.bb.rotation_rad)),
        (
            "bb_translation_rel".to_owned(),
            objects(|o| o.bb.translation_rel),
        ),
        ("bb_focal_rel".to_owned(), objects(|o| o.bb.focal_rel)),
    ]
}

/// Accumulates failures and the score.
struct Verdict<'a> {
    failures: Vec<String>,
    score: f64,
    tolerances: &'a CheckTolerances,
}

impl Verdict<'_> {
    fn measure(&mut self, what: &str, value: f64, tolerance: f64) {
        let ratio = if value.is_nan() {
            f64::INFINITY
        } else {
            value / tolerance
        };
        self.score = self.score.max(ratio);
        if value.is_nan() || value > tolerance {
            self.failures
                .push(format!("{what} = {value:.3e} exceeds {tolerance:.0e}"));
        }
    }

    fn fail(&mut self, message: String) {
        self.score = f64::INFINITY;
        self.failures.push(message);
    }
}

/// The correspondences with their 2D points in `camera`'s square-pixel undistorted image
/// ([`CameraModel::to_square_undistorted`]); a point without an inverse is left out.
fn undistorted(
    camera: &CameraModel,
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
) -> (Vec<Vector3<f64>>, Vec<Point2<f64>>) {
    points_3d
        .iter()
        .zip(points_2d)
        .filter_map(|(p, q)| camera.to_square_undistorted(q).ok().map(|q| (*p, q)))
        .unzip()
}

/// Stage 2 from correspondences, scored against the annotation.
fn recover(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    truth_k: &Intrinsics,
    truth: &crate::camera::Pose,
) -> Stage2Recovery {
    let start = Intrinsics {
        f_px: truth_k.f_px * (1.0 + STAGE2_FOCAL_OFFSET),
        ..*truth_k
    };
    match solver::solve(points_3d, points_2d, &start, &Stage2Params::default()) {
        Ok(s) => Stage2Recovery {
            correspondences: points_3d.len(),
            rotation_rad: rotation_error_rad(&truth.rotation, &s.rotation),
            translation_rel: translation_error(&truth.translation, &s.translation)
                .unwrap_or(f64::INFINITY),
            focal_rel: (s.f_px - truth_k.f_px).abs() / truth_k.f_px,
            error: None,
            skipped: None,
        },
        Err(e) => Stage2Recovery::failed(points_3d.len(), e.to_string()),
    }
}

/// Checks one sample of the dataset at `root`: its files are read (every one, RGB included,
/// paths resolved inside `root`, sizes checked); unless `quick`, the per-pixel geometry and
/// Stage 2 are checked too.
pub fn check_one(
    root: &Path,
    annotation: &ImageAnnotation,
    tolerances: &CheckTolerances,
    occluded_below_visib_fract: f64,
    quick: bool,
) -> SampleReport {
    let mut v = Verdict {
        failures: Vec::new(),
        score: 0.0,
        tolerances,
    };
    let loaded = match read_sample_files(root, annotation) {
        Ok(f) => Some(SampleFiles::from(f)),
        Err(e) => {
            v.fail(format!("files: {e}"));
            None
        }
    };
    if quick {
        check_visibility(annotation, occluded_below_visib_fract, &mut v);
        return SampleReport {
            image_id: annotation.image_id,
            files: None,
            objects: Vec::new(),
            failures: v.failures,
            score: v.score,
        };
    }
    let files = loaded.as_ref().map(|f| check_loaded(annotation, f));
    if let Some(c) = &files {
        let t = v.tolerances;
        let measures = [
            (
                "location-field reprojection [px]",
                c.lf_reprojection_max_px,
                t.lf_reprojection_px,
            ),
            ("depth against the pose [rel]", c.depth_max_rel, t.depth_rel),
            (
                "2D corner against its projection [px]",
                c.corner_max_px,
                t.corner_px,
            ),
            (
                "3D corner against dims [m]",
                c.corner_3d_max_m,
                t.corner_3d_m,
            ),
            (
                "vector19 against corners and dims",
                c.vector19_max,
                t.vector19,
            ),
            (
                "R orthonormality",
                c.rotation_orthonormality_max,
                t.rotation_orthonormality,
            ),
            ("K, f_px and f_mm agreement", c.intrinsics_max, t.intrinsics),
        ];
        for (what, value, tolerance) in measures {
            v.measure(what, value, tolerance);
        }
        for id in &c.bbox_mismatches {
            v.fail(format!(
                "object {id}: bbox_visible differs from the mask's box"
            ));
        }
        for id in &c.count_mismatches {
            v.fail(format!(
                "object {id}: px_count_visib differs from the mask's pixel count"
            ));
        }
        if c.unknown_mask_px > 0 {
            v.fail(format!(
                "{} mask pixels name no annotated object",
                c.unknown_mask_px
            ));
        }
    }
    check_visibility(annotation, occluded_below_visib_fract, &mut v);
    let objects = stage2_checks(annotation, loaded.as_ref(), &mut v);
    SampleReport {
        image_id: annotation.image_id,
        files,
        objects,
        failures: v.failures,
        score: v.score,
    }
}

fn check_visibility(annotation: &ImageAnnotation, occluded_below: f64, v: &mut Verdict<'_>) {
    let (w, h) = (annotation.width, annotation.height);
    for d in &annotation.distractors {
        let id = d.instance_id;
        if !d.distractor {
            v.fail(format!("distractor {id}: distractor is false"));
        }
        if annotation.objects.iter().any(|o| o.instance_id == id) {
            v.fail(format!(
                "distractor {id}: an object has the same instance_id"
            ));
        }
        if d.px_count_visib > d.px_count_all {
            v.fail(format!(
                "distractor {id}: px_count_visib {} exceeds px_count_all {}",
                d.px_count_visib, d.px_count_all
            ));
        }
        let fract = if d.px_count_all > 0 {
            d.px_count_visib as f64 / d.px_count_all as f64
        } else {
            0.0
        };
        let deviation = (d.visib_fract - fract).abs();
        if deviation.is_nan() || deviation > VISIB_FRACT_TOLERANCE {
            v.fail(format!(
                "distractor {id}: visib_fract {} is not px_count_visib / px_count_all = {fract}",
                d.visib_fract
            ));
        }
    }
    for o in &annotation.objects {
        let id = o.instance_id;
        if o.px_count_visib > o.px_count_all {
            v.fail(format!(
                "object {id}: px_count_visib {} exceeds px_count_all {}",
                o.px_count_visib, o.px_count_all
            ));
        }
        let fract = if o.px_count_all > 0 {
            o.px_count_visib as f64 / o.px_count_all as f64
        } else {
            0.0
        };
        let deviation = (o.visib_fract - fract).abs();
        if deviation.is_nan() || deviation > VISIB_FRACT_TOLERANCE {
            v.fail(format!(
                "object {id}: visib_fract {} is not px_count_visib / px_count_all = {fract}",
                o.visib_fract
            ));
        }
        if o.occluded != is_occluded(o.visib_fract, occluded_below) {
            v.fail(format!(
                "object {id}: occluded = {} but visib_fract {} (threshold {occluded_below})",
                o.occluded, o.visib_fract
            ));
        }
        let truncated = !o.bbox_amodal.is_inside_image(w, h);
        if o.truncated != truncated {
            v.fail(format!(
                "object {id}: truncated = {} but the amodal box {:?} {} the image",
                o.truncated,
                <[f64; 4]>::from(o.bbox_amodal),
                if truncated { "leaves" } else { "lies inside" }
            ));
        }
        match o.bbox_visible {
            None if o.px_count_visib > 0 => {
                v.fail(format!(
                    "object {id}: {} visible pixels but no bbox_visible",
                    o.px_count_visib
                ));
            }
            Some(_) if o.px_count_visib == 0 => {
                v.fail(format!("object {id}: a bbox_visible but no visible pixel"));
            }
            Some(b) => {
                if !b.is_inside_image(w, h) {
                    v.fail(format!(
                        "object {id}: bbox_visible {:?} leaves the image",
                        <[f64; 4]>::from(b)
                    ));
                }
                let a = o.bbox_amodal;
                let s = VISIBLE_IN_AMODAL_SLACK_PX;
                let inside = b.x_min >= a.x_min - s
                    && b.y_min >= a.y_min - s
                    && b.x_max <= a.x_max + s
                    && b.y_max <= a.y_max + s;
                if !inside {
                    v.fail(format!(
                        "object {id}: bbox_visible {:?} is not inside the amodal box {:?}",
                        <[f64; 4]>::from(b),
                        <[f64; 4]>::from(a)
                    ));
                }
            }
            None => {}
        }
    }
}

fn stage2_checks(
    annotation: &ImageAnnotation,
    loaded: Option<&SampleFiles>,
    v: &mut Verdict<'_>,
) -> Vec<ObjectCheck> {
    // Stage 2 runs on the square-pixel pinhole image of the full camera: every 2D point is
    // moved there by the exact inverse (the identity for the ideal camera).
    let camera = annotation
        .camera()
        .unwrap_or_else(|_| CameraModel::ideal(&annotation.intrinsics()));
    let k = camera.undistorted_intrinsics();
    let (w, h) = (annotation.width as usize, annotation.height as usize);
    let field = loaded.map(|f| {
        let mask: Vec<u16> = f
            .ids
            .iter()
            .map(|&id| u16::try_from(id).unwrap_or(u16::MAX))
            .collect();
        (w, h, &f.points, mask)
    });
    let t = *v.tolerances;
    let mut out = Vec::new();
    for o in &annotation.objects {
        let pose = o.pose();
        let visible_px = loaded.map_or(o.px_count_visib, |f| {
            f.ids.iter().filter(|&&id| id == o.instance_id).count() as u64
        });
        let lf = match (&field, o.bbox_visible, u16::try_from(o.instance_id)) {
            (None, _, _) => {
                Stage2Recovery::failed(0, "the location field or mask could not be read".to_owned())
            }
            _ if visible_px < STAGE2_MIN_VISIBLE_PX => Stage2Recovery::skipped(format!(
                "{visible_px} visible pixels, below the {STAGE2_MIN_VISIBLE_PX} Stage 2 from \
                 the location field needs"
            )),
            (Some((w, h, xyz, mask)), Some(bbox), Ok(id)) => {
                let view = LocationFieldView {
                    width: *w,
                    height: *h,
                    xyz,
                    mask,
                };
                let c = sample_location_field(&view, &bbox, id, LOCATION_FIELD_GRID);
                let (points_3d, points_2d) = undistorted(&camera, &c.points_3d, &c.points_2d);
                recover(&points_3d, &points_2d, &k, &pose)
            }
            (_, None, _) => Stage2Recovery::failed(
                0,
                format!("{visible_px} visible pixels in the mask but no bbox_visible"),
            ),
            (_, _, Err(_)) => {
                Stage2Recovery::failed(0, "instance id does not fit a 16-bit mask".to_owned())
            }
        };
        let corners_3d = box_corners(&Vector3::from(o.dims));
        let corners_2d: Vec<Point2<f64>> = o
            .box_corners_2d
            .iter()
            .map(|c| Point2::new(c[0], c[1]))
            .collect();
        let (corners_3d, corners_2d) = undistorted(&camera, &corners_3d, &corners_2d);
        let bb = recover(&corners_3d, &corners_2d, &k, &pose);
        let id = o.instance_id;
        let half = Vector3::from(o.dims) / 2.0;
        let lf_outside_box_m = loaded.map_or(0.0, |f| {
            f.ids
                .iter()
                .zip(&f.points)
                .filter(|(i, _)| **i == id)
                .map(|(_, p)| {
                    Vector3::from_fn(|c, _| (f64::from(p[c]).abs() - half[c]).max(0.0)).norm()
                })
                .fold(0.0, f64::max)
        });
        v.measure(
            &format!("object {id}: location-field point outside the 3D box [m]"),
            lf_outside_box_m,
            t.lf_outside_box_m,
        );
        for (name, r, tol) in [
            (
                "location field",
                &lf,
                (t.lf_rotation_rad, t.lf_translation_rel, t.lf_focal_rel),
            ),
            (
                "box corners",
                &bb,
                (t.bb_rotation_rad, t.bb_translation_rel, t.bb_focal_rel),
            ),
        ] {
            if r.skipped.is_some() {
                continue;
            }
            if let Some(e) = &r.error {
                v.fail(format!("object {id}: Stage 2 from the {name} failed: {e}"));
                continue;
            }
            v.measure(
                &format!("object {id}: Stage 2 from the {name}: R error [rad]"),
                r.rotation_rad,
                tol.0,
            );
            v.measure(
                &format!("object {id}: Stage 2 from the {name}: t error [rel]"),
                r.translation_rel,
                tol.1,
            );
            v.measure(
                &format!("object {id}: Stage 2 from the {name}: f error [rel]"),
                r.focal_rel,
                tol.2,
            );
        }
        out.push(ObjectCheck {
            instance_id: id,
            lf_outside_box_m,
            lf,
            bb,
        });
    }
    out
}

/// `", N dataset problems"` when there are any, else nothing.
pub fn problems_suffix(report: &DatasetReport) -> String {
    match report.problems.len() {
        0 => String::new(),
        1 => ", 1 dataset problem".to_owned(),
        n => format!(", {n} dataset problems"),
    }
}

/// Human-readable summary lines of a report.
pub fn summary_text(report: &DatasetReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}: {} samples, {} passed, {} failed{}",
        report.root,
        report.samples,
        report.passed,
        report.failed,
        problems_suffix(report)
    );
    for problem in &report.problems {
        let _ = writeln!(out, "problem: {problem}");
    }
    if report.quick {
        let _ = writeln!(
            out,
            "--quick: location-field, depth and Stage 2 checks skipped"
        );
    }
    if report.lf_precision == LfPrecision::F16 {
        let _ = writeln!(
            out,
            "location fields are f16: each sample's location-field tolerances widen by its \
             half-precision rounding"
        );
    }
    if report.lf_stage2_skipped > 0 {
        let _ = writeln!(
            out,
            "{} objects with fewer than {STAGE2_MIN_VISIBLE_PX} visible pixels: Stage 2 from \
             their location field skipped",
            report.lf_stage2_skipped
        );
    }
    let _ = writeln!(out, "largest deviations (tolerance):");
    let t = serde_json::to_value(report.tolerances).unwrap_or_default();
    for (name, value) in &report.maxima {
        let tol = t
            .get(name)
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(f64::NAN);
        if report.quick && PER_PIXEL_MEASURES.contains(&name.as_str()) {
            let _ = writeln!(out, "  {name:<26} {:>10}  ({tol:.0e})", "skipped");
        } else {
            let _ = writeln!(out, "  {name:<26} {value:>10.3e}  ({tol:.0e})");
        }
    }
    let _ = writeln!(out, "worst samples:");
    for r in &report.worst {
        let status = if r.passed() { "ok" } else { "FAILED" };
        let _ = writeln!(
            out,
            "  {:>8}  score {:>9.3e}  {status}",
            r.image_id, r.score
        );
        for f in r.failures.iter().take(4) {
            let _ = writeln!(out, "            {f}");
        }
        if r.failures.len() > 4 {
            let _ = writeln!(out, "            ... {} more", r.failures.len() - 4);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verdicts_rank_and_name_failures() {
        let t = CheckTolerances::default();
        let mut v = Verdict {
            failures: Vec::new(),
            score: 0.0,
            tolerances: &t,
        };
        v.measure("a", 0.5, 1.0);
        assert!(v.failures.is_empty());
        assert!((v.score - 0.5).abs() < 1e-15);
        v.measure("b", 3.0, 1.0);
        assert_eq!(v.failures.len(), 1);
        assert!(v.failures[0].starts_with("b = 3.000e0"));
        v.measure("c", f64::NAN, 1.0);
        assert_eq!(v.failures.len(), 2, "NaN fails");
        assert_eq!(v.score, f64::INFINITY);
    }
}
