//! The experiment runner: simulated Stage 1, then Stage 2, then the paper's metrics, for a list
//! of variants (noise preset, correspondence method, initial focal length, PnP strategy) over
//! every object of a dataset.
//!
//! Stage 2 and the metrics see the image's camera: square-pixel pinhole images go through
//! [`solver::solve`] and [`metrics::object_errors`] as they always have; any other camera
//! through [`solve_with_camera`] (principal point, aspect ratio, skew and distortion given,
//! the focal length `fx` as the variant's initial one) and [`metrics::object_errors_with_cameras`]
//! (`e_P` through each side's full camera), as `synth solve` and `synth eval` do.
//!
//! Images are processed in parallel (rayon), each by one worker that loads its location field
//! once, draws every object's noise once and evaluates all variants on it; results are
//! collected in image order, so the output does not depend on the thread count.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::Serialize;

use super::SimulateError;
use super::data::{LoadedField, SimDataset, load_field};
use super::noise::NoisePreset;
use super::stage1::{
    ImageCamera, NoiseDraws, ObjectTruth, SimulatedCorrespondences, Stage1Prediction,
    Stage1Request, simulate_object,
};
use crate::camera::{Intrinsics, Pose, f_mm_to_px};
use crate::category::Category;
use crate::geometry::Box2;
use crate::metrics::{self, CameraProjection, MetricsError, ObjectErrors, ProjectionParams, Table};
use crate::seed::{Stream, derive_seed};
use crate::solver::{
    self, CameraRefinement, Loss, RansacParams, RansacThreshold, RefineParams, SolverError,
    Stage2Params, solve_with_camera,
};

/// The key that separates RANSAC's sampler seed from the noise draws of the same object.
const RANSAC_SEED_KEY: u64 = 0x5241_4e53;

/// The correspondence representation (the paper's two Stage-1 branches).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Location field: dense 3D points at known 2D positions (`Ours-LF`).
    Lf,
    /// Box corners: 2D projections of the 8 corners of the predicted 3D box (`Ours-BB`).
    Bb,
}

impl Method {
    /// Both methods, LF first.
    pub const ALL: [Method; 2] = [Method::Lf, Method::Bb];

    /// `LF` or `BB`.
    pub fn name(self) -> &'static str {
        match self {
            Method::Lf => "LF",
            Method::Bb => "BB",
        }
    }
}

/// Where Stage 2's initial focal length comes from (the paper's Figure 6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FocalInit {
    /// The annotated focal length.
    GroundTruth,
    /// The simulated network's prediction.
    Predicted,
    /// One focal length for every image: the dataset's median in millimetres, converted per
    /// image (the paper's best constant, the median of its training set).
    Constant,
}

impl FocalInit {
    /// `f GT`, `f pred` or `f constant`, as the paper labels its curves.
    pub fn label(self) -> &'static str {
        match self {
            FocalInit::GroundTruth => "f GT",
            FocalInit::Predicted => "f pred",
            FocalInit::Constant => "f constant",
        }
    }
}

/// How Stage 2 turns one object's correspondences into a pose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SolveSettings {
    /// The correspondences.
    pub method: Method,
    /// The initial focal length.
    pub focal_init: FocalInit,
    /// The refinement's loss.
    #[serde(skip)]
    pub loss: Loss,
    /// A label for the loss in reports.
    pub loss_name: &'static str,
    /// RANSAC (EPnP hypotheses at the initial focal length) before the refinement.
    pub ransac: bool,
    /// RANSAC's inlier threshold.
    #[serde(skip)]
    pub ransac_threshold: RansacThreshold,
    /// Refine the pose; `false` keeps the initial EPnP pose and focal length.
    pub refine: bool,
    /// Refine the focal length with the pose (the paper's 7 parameters); `false` holds it at
    /// its initial value (6 parameters).
    pub refine_focal: bool,
}

impl SolveSettings {
    /// The paper's standard Stage 2: EPnP at the predicted focal length, then the squared-loss
    /// joint refinement.
    pub fn standard(method: Method) -> Self {
        Self {
            method,
            focal_init: FocalInit::Predicted,
            loss: Loss::Squared,
            loss_name: "squared",
            ransac: false,
            ransac_threshold: RansacThreshold::default(),
            refine: true,
            refine_focal: true,
        }
    }

    /// What this Stage 2 does, in words, for reports: the initial solution and what the
    /// refinement refines, e.g. `EPnP at f pred + joint R, t, f refinement (squared)`.
    pub fn stage2_label(&self) -> String {
        let start = if self.ransac {
            format!("RANSAC (EPnP at {})", self.focal_init.label())
        } else {
            format!("EPnP at {}", self.focal_init.label())
        };
        if !self.refine {
            return format!("{start}, no refinement");
        }
        let refined = if self.refine_focal {
            "joint R, t, f refinement"
        } else {
            "R, t refinement, f held"
        };
        let on = if self.ransac { " on the inliers" } else { "" };
        format!("{start} + {refined}{on} ({})", self.loss_name)
    }
}

/// One line of an experiment: a noise preset (by index into the plan's presets) and Stage 2.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Variant {
    /// A label unique within the plan.
    pub label: String,
    /// Index into [`Plan::presets`].
    pub preset: usize,
    /// Stage 2.
    pub settings: SolveSettings,
}

/// What to run.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The noise presets the variants refer to.
    pub presets: Vec<NoisePreset>,
    /// The variants.
    pub variants: Vec<Variant>,
    /// The run seed of the noise.
    pub seed: u64,
    /// Keep the Stage-1 predictions of preset 0 for the objects of the first this many images
    /// (the multi-object experiment replays them); they hold the correspondences of the
    /// methods the plan's variants use with preset 0.
    pub keep_predictions_for_images: usize,
}

/// What happened to one object in one variant.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObjectOutcome {
    /// Image.
    pub image_id: u64,
    /// Object.
    pub instance_id: u32,
    /// Category.
    pub category: Category,
    /// The paper's errors; infinite for a missed or unsolvable object.
    pub errors: ObjectErrors,
    /// `|f_init - f_gt| / f_gt` of the initial focal length Stage 2 started from.
    pub initial_focal_error: f64,
    /// Why there is no pose: `missed` (not detected), the solver's error or why it cannot be
    /// scored; written as its message.
    #[serde(
        skip_serializing_if = "Option::is_none",
        serialize_with = "serialize_failure"
    )]
    pub failure: Option<ObjectFailure>,
}

/// Why an object of a variant has no errors to score.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ObjectFailure {
    /// The simulated detector missed it.
    #[error("missed")]
    Missed,
    /// Stage 2 found no pose.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// The solution cannot be scored.
    #[error("cannot score: {0}")]
    Score(#[from] MetricsError),
}

/// An [`ObjectFailure`] in reports: its message.
fn serialize_failure<S: serde::Serializer>(
    failure: &Option<ObjectFailure>,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    match failure {
        Some(f) => serializer.collect_str(f),
        None => serializer.serialize_none(),
    }
}

/// The outcomes of one variant, in image order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VariantResult {
    /// The variant.
    pub variant: Variant,
    /// Every object.
    pub objects: Vec<ObjectOutcome>,
}

impl VariantResult {
    /// The errors grouped by category, categories in their fixed order.
    pub fn by_category(&self) -> BTreeMap<Category, Vec<ObjectErrors>> {
        let mut groups: BTreeMap<Category, Vec<ObjectErrors>> = BTreeMap::new();
        for o in &self.objects {
            groups.entry(o.category).or_default().push(o.errors);
        }
        groups
    }

    /// The paper-style table: one row per category and, for two or more, the mean.
    pub fn table(&self) -> Table {
        let groups = self.by_category();
        Table::from_groups(
            groups
                .iter()
                .map(|(c, e)| (c.name().to_owned(), e.as_slice())),
        )
    }

    /// The table's last row: the mean over categories (or the only category).
    pub fn mean_summary(&self) -> Option<metrics::Summary> {
        self.table().rows.last().map(|r| r.summary.clone())
    }

    /// `Acc_Rt` at each threshold over all objects.
    pub fn acc_rt_curve(&self, thresholds: &[f64]) -> Vec<[f64; 2]> {
        let pose: Vec<f64> = self.objects.iter().map(|o| o.errors.pose).collect();
        metrics::acc_rt_curve(&pose, thresholds)
    }

    /// Objects not detected.
    pub fn missed(&self) -> usize {
        self.objects
            .iter()
            .filter(|o| o.failure == Some(ObjectFailure::Missed))
            .count()
    }

    /// Objects detected but not solved.
    pub fn unsolved(&self) -> usize {
        self.objects
            .iter()
            .filter(|o| {
                o.failure
                    .as_ref()
                    .is_some_and(|f| *f != ObjectFailure::Missed)
            })
            .count()
    }

    /// The median initial focal error over detected objects.
    pub fn median_initial_focal_error(&self) -> f64 {
        let v: Vec<f64> = self
            .objects
            .iter()
            .filter(|o| o.failure != Some(ObjectFailure::Missed))
            .map(|o| o.initial_focal_error)
            .collect();
        metrics::median(&v).unwrap_or(f64::NAN)
    }
}

/// A Stage-1 prediction kept for the multi-object experiment.
#[derive(Clone, Debug, PartialEq)]
pub struct KeptPrediction {
    /// Index of the image in [`SimDataset::images`].
    pub image_index: usize,
    /// Index of the object in the image's `objects`.
    pub object_index: usize,
    /// The prediction under preset 0 (both methods).
    pub prediction: Stage1Prediction,
}

/// The results of a plan.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanResult {
    /// One per variant, in plan order.
    pub variants: Vec<VariantResult>,
    /// The kept predictions, in image order.
    pub kept: Vec<KeptPrediction>,
    /// The constant focal length in millimetres (`FocalInit::Constant`).
    pub constant_f_mm: f64,
}

/// The errors of an object without a prediction: it fails every accuracy and sorts last in
/// every median. A detected object that Stage 2 could not solve keeps its box's IoU.
pub fn failed_errors() -> ObjectErrors {
    ObjectErrors {
        iou: Some(0.0),
        rotation_rad: f64::INFINITY,
        translation: f64::INFINITY,
        pose: f64::INFINITY,
        focal: f64::INFINITY,
        projection: f64::INFINITY,
    }
}

/// Stage 2 of one object from simulated correspondences seen through `camera` (its focal
/// length is the initial one): the pose and focal length (`fx`). A full camera runs
/// [`solve_with_camera`] with its principal point, aspect ratio, skew and distortion given.
pub fn solve_correspondences(
    correspondences: &SimulatedCorrespondences,
    camera: &ImageCamera,
    settings: &SolveSettings,
    ransac_seed: u64,
) -> Result<solver::Stage2Result, SolverError> {
    let params = Stage2Params {
        refine: RefineParams {
            loss: settings.loss,
            refine_focal: settings.refine_focal,
            ..RefineParams::default()
        },
        skip_refinement: !settings.refine,
        ransac: settings.ransac.then_some(RansacParams {
            threshold: settings.ransac_threshold,
            seed: ransac_seed,
            ..RansacParams::default()
        }),
    };
    let (points_3d, points_2d) = (&correspondences.points_3d, &correspondences.points_2d);
    match camera {
        ImageCamera::Pinhole(intrinsics) => {
            solver::solve(points_3d, points_2d, intrinsics, &params)
        }
        ImageCamera::Full(camera) => solve_with_camera(
            points_3d,
            points_2d,
            camera,
            &params,
            &CameraRefinement::default(),
        )
        .map(|solved| solved.stage2),
    }
}

/// Scores a Stage-2 solution against the ground truth.
pub fn score(
    truth: &ObjectTruth<'_>,
    solution: &solver::Stage2Result,
    pred_box: &Box2,
) -> Result<ObjectErrors, MetricsError> {
    score_pose(truth, solution.pose(), solution.f_px, pred_box)
}

/// Scores a pose and focal length (`fx`; a full camera keeps its aspect ratio and skew angle)
/// against the ground truth, through the true camera: the pinhole's metrics for a square-pixel
/// pinhole image, `e_P` through both full cameras otherwise.
pub fn score_pose(
    truth: &ObjectTruth<'_>,
    pose: Pose,
    f_px: f64,
    pred_box: &Box2,
) -> Result<ObjectErrors, MetricsError> {
    match truth.camera {
        ImageCamera::Pinhole(intrinsics) => metrics::object_errors(
            truth.model_points,
            &ProjectionParams {
                pose: truth.pose,
                intrinsics,
            },
            &truth.gt_box,
            &ProjectionParams {
                pose,
                intrinsics: Intrinsics { f_px, ..intrinsics },
            },
            Some(pred_box),
        ),
        ImageCamera::Full(camera) => metrics::object_errors_with_cameras(
            truth.model_points,
            &CameraProjection {
                pose: truth.pose,
                camera,
            },
            &truth.gt_box,
            &CameraProjection {
                pose,
                camera: camera.with_f_px(f_px),
            },
            Some(pred_box),
        ),
    }
}

/// The initial focal length of a variant.
fn initial_f_px(
    truth: &ObjectTruth<'_>,
    prediction: &Stage1Prediction,
    focal_init: FocalInit,
    constant_f_mm: f64,
) -> f64 {
    match focal_init {
        FocalInit::GroundTruth => truth.camera.f_px(),
        FocalInit::Predicted => prediction.f_px,
        FocalInit::Constant => f_mm_to_px(constant_f_mm, truth.camera.width()),
    }
}

/// One variant on one object.
fn evaluate(
    truth: &ObjectTruth<'_>,
    prediction: &Stage1Prediction,
    settings: &SolveSettings,
    constant_f_mm: f64,
    ransac_seed: u64,
) -> ObjectOutcome {
    let f_init = initial_f_px(truth, prediction, settings.focal_init, constant_f_mm);
    let mut outcome = ObjectOutcome {
        image_id: truth.image_id,
        instance_id: truth.instance_id,
        category: truth.category,
        errors: failed_errors(),
        initial_focal_error: (f_init - truth.camera.f_px()).abs() / truth.camera.f_px(),
        failure: None,
    };
    if !prediction.detected {
        outcome.failure = Some(ObjectFailure::Missed);
        return outcome;
    }
    let correspondences = match settings.method {
        Method::Lf => &prediction.lf,
        Method::Bb => &prediction.bb,
    };
    let camera = truth.camera.with_f_px(f_init);
    let result = solve_correspondences(correspondences, &camera, settings, ransac_seed)
        .map_err(ObjectFailure::from)
        .and_then(|solution| {
            score(truth, &solution, &prediction.bbox).map_err(ObjectFailure::from)
        });
    match result {
        Ok(errors) => outcome.errors = errors,
        Err(reason) => {
            // The detection stands whatever Stage 2 did: Acc_D0.5 scores the box.
            outcome.errors.iou = Some(truth.gt_box.iou(&prediction.bbox));
            outcome.failure = Some(reason);
        }
    }
    outcome
}

/// Outcomes of one image: per variant, per object; and the kept predictions.
type ImageOutcome = (Vec<Vec<ObjectOutcome>>, Vec<KeptPrediction>);

fn run_image(
    dataset: &SimDataset,
    plan: &Plan,
    image_index: usize,
    constant_f_mm: f64,
) -> Result<ImageOutcome, SimulateError> {
    let image = &dataset.images[image_index];
    let keep = image_index < plan.keep_predictions_for_images;
    // Which presets need which correspondences.
    let mut requests = vec![Stage1Request::default(); plan.presets.len()];
    for v in &plan.variants {
        let r = &mut requests[v.preset];
        match v.settings.method {
            Method::Lf => r.lf = true,
            Method::Bb => r.bb = true,
        }
    }
    let field: Option<LoadedField> = if requests.iter().any(|r| r.lf) && !image.objects.is_empty() {
        Some(load_field(dataset.root_of(image_index), image)?)
    } else {
        None
    };
    let view = field.as_ref().map(LoadedField::view);
    let mut per_variant: Vec<Vec<ObjectOutcome>> = vec![Vec::new(); plan.variants.len()];
    let mut kept = Vec::new();
    for (object_index, object) in image.objects.iter().enumerate() {
        let truth = dataset.truth(image_index, object);
        let seed = dataset.noise_seed(plan.seed, image_index);
        let grids: Vec<usize> = plan.presets.iter().map(|p| p.location_field.grid).collect();
        let mut draws_by_grid: BTreeMap<usize, NoiseDraws> = BTreeMap::new();
        for g in grids {
            draws_by_grid
                .entry(g)
                .or_insert_with(|| NoiseDraws::draw(seed, image.image_id, object.instance_id, g));
        }
        let predictions: Vec<Option<Stage1Prediction>> = plan
            .presets
            .iter()
            .zip(&requests)
            .map(|(preset, request)| {
                (request.lf || request.bb).then(|| {
                    let draws = &draws_by_grid[&preset.location_field.grid];
                    simulate_object(&truth, view.as_ref(), preset, draws, *request)
                })
            })
            .collect();
        let ransac_seed = derive_seed(
            seed,
            Stream::Noise,
            &[
                image.image_id,
                u64::from(object.instance_id),
                RANSAC_SEED_KEY,
            ],
        );
        for (v, out) in plan.variants.iter().zip(per_variant.iter_mut()) {
            let Some(prediction) = &predictions[v.preset] else {
                continue;
            };
            out.push(evaluate(
                &truth,
                prediction,
                &v.settings,
                constant_f_mm,
                ransac_seed,
            ));
        }
        if keep && let Some(Some(prediction)) = predictions.first() {
            kept.push(KeptPrediction {
                image_index,
                object_index,
                prediction: prediction.clone(),
            });
        }
    }
    Ok((per_variant, kept))
}

/// Runs a plan over every object of the dataset.
pub fn run_plan(dataset: &SimDataset, plan: &Plan) -> Result<PlanResult, SimulateError> {
    for (i, v) in plan.variants.iter().enumerate() {
        if v.preset >= plan.presets.len() {
            return Err(SimulateError::UnknownPreset {
                variant: i,
                label: v.label.clone(),
                preset: v.preset,
                presets: plan.presets.len(),
            });
        }
    }
    let constant_f_mm = dataset.median_f_mm();
    let per_image: Vec<ImageOutcome> = (0..dataset.images.len())
        .into_par_iter()
        .map(|i| run_image(dataset, plan, i, constant_f_mm))
        .collect::<Result<_, _>>()?;
    let mut variants: Vec<VariantResult> = plan
        .variants
        .iter()
        .map(|v| VariantResult {
            variant: v.clone(),
            objects: Vec::new(),
        })
        .collect();
    let mut kept = Vec::new();
    for (outcomes, k) in per_image {
        for (v, o) in variants.iter_mut().zip(outcomes) {
            v.objects.extend(o);
        }
        kept.extend(k);
    }
    Ok(PlanResult {
        variants,
        kept,
        constant_f_mm,
    })
}

/// A plan of one variant: `synth simulate`.
pub fn single_plan(preset: NoisePreset, settings: SolveSettings, seed: u64) -> Plan {
    Plan {
        presets: vec![preset],
        variants: vec![Variant {
            label: format!("{} {}", settings.method.name(), settings.focal_init.label()),
            preset: 0,
            settings,
        }],
        seed,
        keep_predictions_for_images: 0,
    }
}
