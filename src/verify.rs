//! Geometric self-checks of a written sample: every file is read back with the real format
//! rules and compared with the annotation (the location field reprojects onto pixel centres,
//! depth matches the pose, corners match their projections, boxes and counts match the mask).

use std::path::Path;

use nalgebra::{Matrix3, Vector3};

use crate::camera::{CameraModel, Pose};
use crate::dataset::{self, DatasetError, ImageAnnotation};
use crate::geometry::{Box2, box_corners, vector19, visible_box};

/// The largest deviations found in one sample; all zero for a perfect sample.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SampleCheck {
    /// Image id.
    pub image_id: u64,
    /// Foreground pixels checked.
    pub foreground_px: u64,
    /// Largest distance between a pixel centre and the projection of its location-field point.
    pub lf_reprojection_max_px: f64,
    /// Largest relative difference between the depth map and `(R X + t).z`.
    pub depth_max_rel: f64,
    /// Largest distance between an annotated 2D corner and the projection of its 3D corner.
    pub corner_max_px: f64,
    /// Largest difference between annotated 3D corners and the corners of `dims`.
    pub corner_3d_max_m: f64,
    /// Largest difference between `vector19` and the corners and dims it is made of.
    pub vector19_max: f64,
    /// Largest |R^T R - I| entry, or |det R - 1|.
    pub rotation_orthonormality_max: f64,
    /// Largest difference between `K`, `f_mm` and `f_px`.
    pub intrinsics_max: f64,
    /// Objects whose `bbox_visible` differs from their mask's box.
    pub bbox_mismatches: Vec<u32>,
    /// Objects whose `px_count_visib` differs from their mask's pixel count.
    pub count_mismatches: Vec<u32>,
    /// Mask pixels whose id names no annotated object or distractor.
    pub unknown_mask_px: u64,
}

/// Why a check could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VerifyError {
    /// A file could not be read, or does not have the annotated size.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
}

/// A sample's mask, location field and depth, as the checks compare them with the annotation.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleFiles {
    /// Instance id per pixel, row-major.
    pub ids: Vec<u32>,
    /// Location-field XYZ per pixel, row-major.
    pub points: Vec<[f32; 3]>,
    /// Depth per pixel, row-major.
    pub depth: Vec<f32>,
}

impl From<dataset::SampleFiles> for SampleFiles {
    fn from(files: dataset::SampleFiles) -> Self {
        Self {
            ids: files.mask.ids,
            points: files.location_field,
            depth: files.depth,
        }
    }
}

/// Reads every file of a sample (RGB included, paths resolved inside `root`), each checked
/// against the annotated size ([`dataset::read_sample_files`]).
pub fn load_sample_files(
    root: &Path,
    annotation: &ImageAnnotation,
) -> Result<SampleFiles, VerifyError> {
    Ok(dataset::read_sample_files(root, annotation)?.into())
}

/// Checks one sample of the dataset at `root`.
pub fn check_sample(root: &Path, annotation: &ImageAnnotation) -> Result<SampleCheck, VerifyError> {
    let files = load_sample_files(root, annotation)?;
    Ok(check_loaded(annotation, &files))
}

/// Checks one sample whose files are already read (see [`load_sample_files`]).
pub fn check_loaded(annotation: &ImageAnnotation, files: &SampleFiles) -> SampleCheck {
    let w = annotation.width;
    let SampleFiles {
        ids,
        points,
        depth: depth_y,
    } = files;
    let mut check = SampleCheck {
        image_id: annotation.image_id,
        ..Default::default()
    };
    // The full camera of `K` and the distortion; one without an inverse fails the intrinsics
    // check, and the rest is measured with the ideal camera of `f_px` and `K`'s centre.
    let camera = annotation.camera();
    check.intrinsics_max = match &camera {
        Err(_) => f64::INFINITY,
        Ok(camera) => {
            let k_expected = camera.k_rows();
            (0..3)
                .flat_map(|r| (0..3).map(move |c| (r, c)))
                .map(|(r, c)| (annotation.k[r][c] - k_expected[r][c]).abs())
                .fold(0.0, f64::max)
                .max((annotation.f_px - camera.f_px()).abs())
                .max((annotation.f_mm - camera.f_mm()).abs())
        }
    };
    let camera = camera.unwrap_or_else(|_| CameraModel::ideal(&annotation.intrinsics()));

    // Distractor pixels are checked against the distractor's pose like a target's.
    let poses: Vec<(u32, Pose)> = annotation
        .objects
        .iter()
        .map(|o| (o.instance_id, o.pose()))
        .chain(
            annotation
                .distractors
                .iter()
                .map(|d| (d.instance_id, d.pose())),
        )
        .collect();
    for (i, (&id, p)) in ids.iter().zip(points).enumerate() {
        if id == 0 {
            continue;
        }
        let Some((_, pose)) = poses.iter().find(|(k, _)| *k == id) else {
            check.unknown_mask_px += 1;
            continue;
        };
        check.foreground_px += 1;
        let (col, row) = ((i as u32 % w) as f64 + 0.5, (i as u32 / w) as f64 + 0.5);
        let x = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let in_camera = pose.transform(&x);
        let err = camera
            .project(&in_camera)
            .map_or(f64::INFINITY, |uv| (uv.x - col).hypot(uv.y - row));
        check.lf_reprojection_max_px = check.lf_reprojection_max_px.max(err);
        let d = depth_y.get(i).copied().map_or(f64::NAN, f64::from);
        let rel = ((d - in_camera.z) / in_camera.z).abs();
        check.depth_max_rel =
            check
                .depth_max_rel
                .max(if rel.is_nan() { f64::INFINITY } else { rel });
    }

    for object in &annotation.objects {
        let pose = object.pose();
        let r = pose.rotation.matrix();
        let ortho = (r.transpose() * r - Matrix3::identity()).abs().max();
        check.rotation_orthonormality_max = check
            .rotation_orthonormality_max
            .max(ortho)
            .max((r.determinant() - 1.0).abs());
        let dims = Vector3::from(object.dims);
        for (k, corner) in box_corners(&dims).iter().enumerate() {
            let annotated = Vector3::from(object.box_corners_3d[k]);
            check.corner_3d_max_m = check.corner_3d_max_m.max((annotated - corner).norm());
            let err = camera
                .project(&pose.transform(&annotated))
                .map_or(f64::INFINITY, |uv| {
                    (uv.x - object.box_corners_2d[k][0]).hypot(uv.y - object.box_corners_2d[k][1])
                });
            check.corner_max_px = check.corner_max_px.max(err);
        }
        let v19 = vector19(&object.box_corners_2d, &dims);
        check.vector19_max = if object.vector19.len() == 19 {
            v19.iter()
                .zip(&object.vector19)
                .map(|(a, b)| (a - b).abs())
                .fold(check.vector19_max, f64::max)
        } else {
            f64::INFINITY
        };
        let from_mask: Option<Box2> = visible_box(ids, w, object.instance_id);
        if from_mask != object.bbox_visible {
            check.bbox_mismatches.push(object.instance_id);
        }
        let count = ids.iter().filter(|&&id| id == object.instance_id).count() as u64;
        if count != object.px_count_visib {
            check.count_mismatches.push(object.instance_id);
        }
    }
    for distractor in &annotation.distractors {
        let r = distractor.pose().rotation.into_inner();
        let ortho = (r.transpose() * r - Matrix3::identity()).abs().max();
        check.rotation_orthonormality_max = check
            .rotation_orthonormality_max
            .max(ortho)
            .max((r.determinant() - 1.0).abs());
        if visible_box(ids, w, distractor.instance_id) != distractor.bbox_visible {
            check.bbox_mismatches.push(distractor.instance_id);
        }
        let count = ids
            .iter()
            .filter(|&&id| id == distractor.instance_id)
            .count() as u64;
        if count != distractor.px_count_visib {
            check.count_mismatches.push(distractor.instance_id);
        }
    }
    check
}
