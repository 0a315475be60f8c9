//! Scoring predictions against a dataset's ground truth (`synth eval`): each predicted object
//! is matched to the ground-truth object with its `image_id` and `instance_id`, scored with the
//! paper's errors through each side's full camera
//! ([`crate::metrics::object_errors_with_cameras`]) and grouped by the ground truth's category
//! into the paper's table and `Acc_Rt` curves. Every prediction that cannot be scored is listed with the
//! reason, and every ground-truth object without a prediction is listed as missed. No I/O: the
//! records come parsed, the model points through [`ModelPoints`]. It lives here rather than in
//! `metrics` because it reads dataset and prediction records, which sit above the metrics.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use nalgebra::Vector3;
use serde::Serialize;

use super::read::PredictionLine;
use super::schema::{ImagePrediction, ObjectPrediction, PredictionError};
use crate::camera::{CameraModel, CameraParams};
use crate::category::Category;
use crate::dataset::{ImageAnnotation, ObjectAnnotation};
use crate::geometry::Box2;
use crate::metrics::{
    CameraProjection, ObjectErrors, Table, acc_rt_curve, curve_thresholds,
    object_errors_with_cameras,
};

/// The model points an object is scored with (`e_Rt`, `e_P`).
pub trait ModelPoints {
    /// The points of the model of `object`, an object of image `image_id`: object frame,
    /// metres.
    fn points(&mut self, image_id: u64, object: &ObjectAnnotation) -> &[Vector3<f64>];
}

/// One scored object.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScoredObject {
    /// The image.
    pub image_id: u64,
    /// The object.
    pub instance_id: u32,
    /// The ground truth's category.
    pub category: Category,
    /// The paper's errors.
    pub errors: ObjectErrors,
}

/// A prediction that could not be scored.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Unscored {
    /// Line of the predictions file.
    pub line: usize,
    /// The image, when the line is a record.
    pub image_id: Option<u64>,
    /// The object, when the problem is one object's.
    pub instance_id: Option<u32>,
    /// Why.
    pub reason: String,
}

/// A ground-truth object without a prediction.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Missed {
    /// The image.
    pub image_id: u64,
    /// The object.
    pub instance_id: u32,
}

/// The outcome of scoring a predictions file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Evaluation {
    /// Every scored object, in file order.
    pub objects: Vec<ScoredObject>,
    /// Every prediction that could not be scored, in file order.
    pub unscored: Vec<Unscored>,
    /// Ground-truth objects without a prediction, in ground-truth order.
    pub missed: Vec<Missed>,
    /// Objects among `unscored` that have correspondences but no pose: predictions that
    /// `synth solve` has not solved.
    pub unsolved: usize,
}

impl Evaluation {
    /// The errors grouped by the ground truth's category, categories in their fixed order.
    pub fn by_category(&self) -> BTreeMap<Category, Vec<ObjectErrors>> {
        let mut groups: BTreeMap<Category, Vec<ObjectErrors>> = BTreeMap::new();
        for s in &self.objects {
            groups.entry(s.category).or_default().push(s.errors);
        }
        groups
    }

    /// The paper-style table: one row per category and, for two or more, the mean.
    pub fn table(&self) -> Table {
        Table::from_groups(
            self.by_category()
                .iter()
                .map(|(c, errors)| (c.name().to_owned(), errors.as_slice())),
        )
    }

    /// The `Acc_Rt` curves at `steps` thresholds over [0, 1]: one per category and `all`.
    pub fn acc_rt_curves(&self, steps: usize) -> BTreeMap<String, Vec<[f64; 2]>> {
        let thresholds = curve_thresholds(steps);
        let mut curves: BTreeMap<String, Vec<[f64; 2]>> = self
            .by_category()
            .iter()
            .map(|(c, errors)| {
                let pose: Vec<f64> = errors.iter().map(|e| e.pose).collect();
                (c.name().to_owned(), acc_rt_curve(&pose, &thresholds))
            })
            .collect();
        let all_pose: Vec<f64> = self.objects.iter().map(|s| s.errors.pose).collect();
        curves.insert("all".to_owned(), acc_rt_curve(&all_pose, &thresholds));
        curves
    }
}

/// The ground-truth projection parameters and 2D box of an object.
/// The ground truth of one object: its pose through the image's full camera (aspect ratio,
/// skew and lens distortion as annotated), and its box.
fn ground_truth(
    image: &ImageAnnotation,
    object: &ObjectAnnotation,
) -> Result<(CameraProjection, Box2), String> {
    let camera = image
        .camera()
        .map_err(|e| format!("the ground truth's camera: {e}"))?;
    let projection = CameraProjection {
        pose: object.pose(),
        camera,
    };
    Ok((
        projection,
        object.bbox_visible.unwrap_or(object.bbox_amodal),
    ))
}

/// Why an object without a pose has none.
fn no_pose_reason(object: &ObjectPrediction) -> (String, bool) {
    if let Some(message) = object.solver.as_ref().and_then(|s| s.message.clone()) {
        return (format!("no pose: {message}"), false);
    }
    if matches!(object.source(), Ok(Some(_))) && object.solver.is_none() {
        return (
            "no pose: the object has correspondences but was not solved; run `synth solve` \
             on the predictions and evaluate its output"
                .to_owned(),
            true,
        );
    }
    ("no pose".to_owned(), false)
}

/// The errors of one predicted object matched to its ground truth, or why it cannot be scored.
fn score_object(
    gt_image: &ImageAnnotation,
    gt_object: &ObjectAnnotation,
    object: &ObjectPrediction,
    image_camera: &Result<CameraModel, PredictionError>,
    models: &mut impl ModelPoints,
) -> Result<ObjectErrors, String> {
    let pose = object
        .pose
        .as_ref()
        .ok_or_else(|| no_pose_reason(object).0)?
        .to_pose()
        .map_err(|e| e.to_string())?;
    let mut camera = match (image_camera, object.f_px) {
        (Ok(k), Some(f_px)) if f_px.is_finite() && f_px > 0.0 => k.with_f_px(f_px),
        (Ok(_), Some(f_px)) => {
            return Err(format!(
                "object f_px = {f_px} is not a positive focal length"
            ));
        }
        (Ok(k), None) => *k,
        (Err(e), _) => return Err(e.to_string()),
    };
    if object.principal_point.is_some() || object.distortion.is_some() {
        let mut params: CameraParams = *camera.params();
        if let Some([cx, cy]) = object.principal_point {
            (params.cx, params.cy) = (cx, cy);
        }
        if let Some(distortion) = object.distortion {
            params.distortion = distortion;
        }
        camera = CameraModel::new(params).map_err(|e| format!("object camera: {e}"))?;
    }
    let pred_box = object.checked_bbox().map_err(|e| e.to_string())?;
    let (gt, gt_box) = ground_truth(gt_image, gt_object)?;
    let pred = CameraProjection { pose, camera };
    object_errors_with_cameras(
        models.points(gt_image.image_id, gt_object),
        &gt,
        &gt_box,
        &pred,
        pred_box.as_ref(),
    )
    .map_err(|e| format!("cannot score: {e}"))
}

/// Scores every prediction line against `ground_truth`.
pub fn evaluate(
    ground_truth: &[ImageAnnotation],
    predictions: impl IntoIterator<Item = PredictionLine>,
    models: &mut impl ModelPoints,
) -> Evaluation {
    let images: HashMap<u64, &ImageAnnotation> =
        ground_truth.iter().map(|a| (a.image_id, a)).collect();
    let mut out = Evaluation::default();
    let mut seen: BTreeSet<(u64, u32)> = BTreeSet::new();
    for PredictionLine { line, record } in predictions {
        let prediction: ImagePrediction = match record {
            Ok(p) => p,
            Err(e) => {
                out.unscored.push(Unscored {
                    line,
                    image_id: None,
                    instance_id: None,
                    reason: format!("not a prediction record: {e}"),
                });
                continue;
            }
        };
        let image_id = prediction.image_id;
        let mut fail = |instance_id: Option<u32>, reason: String| {
            let reason = match instance_id {
                Some(o) if !reason.starts_with("image ") => {
                    format!("image {image_id} object {o}: {reason}")
                }
                _ => reason,
            };
            out.unscored.push(Unscored {
                line,
                image_id: Some(image_id),
                instance_id,
                reason,
            });
        };
        let Some(gt_image) = images.get(&image_id) else {
            fail(None, format!("image {image_id} is not in the ground truth"));
            continue;
        };
        let image_camera = prediction.camera();
        for object in &prediction.objects {
            let id = Some(object.instance_id);
            let Some(gt_object) = gt_image
                .objects
                .iter()
                .find(|o| o.instance_id == object.instance_id)
            else {
                fail(
                    id,
                    format!(
                        "image {image_id} has no object {} in the ground truth",
                        object.instance_id
                    ),
                );
                continue;
            };
            if !seen.insert((image_id, object.instance_id)) {
                fail(id, "a second prediction for this object".to_owned());
                continue;
            }
            if object.pose.is_none() && no_pose_reason(object).1 {
                out.unsolved += 1;
            }
            match score_object(gt_image, gt_object, object, &image_camera, models) {
                Ok(errors) => out.objects.push(ScoredObject {
                    image_id,
                    instance_id: object.instance_id,
                    category: gt_object.category,
                    errors,
                }),
                Err(reason) => fail(id, reason),
            }
        }
    }
    out.missed = ground_truth
        .iter()
        .flat_map(|a| a.objects.iter().map(move |o| (a.image_id, o.instance_id)))
        .filter(|key| !seen.contains(key))
        .map(|(image_id, instance_id)| Missed {
            image_id,
            instance_id,
        })
        .collect();
    out
}
