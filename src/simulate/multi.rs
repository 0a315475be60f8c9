//! Multi-object images, simulated: joint refinement of several objects with one shared focal
//! length (the paper's `1 + 6N` parameters, Sec. 3.2, which it could not evaluate) against
//! refining each object alone.
//!
//! Objects of different images were seen by different cameras, so pooling them is not a valid
//! multi-object image. Instead each group puts 2 to 4 annotated objects under one camera: the first
//! member's camera (its lens distortion, aspect ratio and skew included); every other member keeps
//! its rotation and the ray through its box centre and moves along it by `f_shared / f_own`, so
//! that it keeps its apparent size and place in the image. Its Stage-1 prediction is replayed under
//! that camera: the same predicted 3D points (LF) and predicted dimensions (BB), the 2D positions
//! re-projected from the true surface points or corners plus the same pixel noise. The image's
//! predicted focal length is the first member's. Occlusion between members is not simulated
//! (nothing is rendered), and a member's ground-truth 2D box (for `d_bbox` and the IoU) is its
//! visible box in its own image, which the move keeps to first order (same centre, same apparent
//! size). Stage 2 sees the shared camera: [`solver::refine_multi`] for a square-pixel pinhole,
//! [`refine_multi_with_camera`] (principal point, aspect, skew and distortion given) otherwise.

use serde::Serialize;

use super::data::SimDataset;
use super::experiment::{
    KeptPrediction, Method, SolveSettings, failed_errors, score_pose, solve_correspondences,
};
use super::stage1::{ImageCamera, ObjectTruth};
use nalgebra::{Point2, Vector3};

use crate::camera::Pose;
use crate::geometry::Box2;
use crate::metrics::{ObjectErrors, Summary};
use crate::seed::{Stream, derive_seed};
use crate::solver::{
    self, CameraRefinement, ObjectCorrespondences, RefineParams, SolverError,
    refine_multi_with_camera,
};

/// Group sizes, used in turn.
pub const GROUP_SIZES: [usize; 3] = [2, 3, 4];

/// The key of RANSAC seeds in multi-object groups (not used by the standard strategy, kept for
/// a fixed seed layout).
const MULTI_SEED_KEY: u64 = 0x4d55_4c54;

/// One group's member: the object, its pose under the shared camera and its correspondences.
struct Member<'a> {
    truth: ObjectTruth<'a>,
    pred_box: Box2,
    correspondences: super::stage1::SimulatedCorrespondences,
}

/// Per-object against joint refinement for one method.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MultiRow {
    /// The method.
    pub method: Method,
    /// `per-object` or `joint`.
    pub mode: &'static str,
    /// Aggregates over all group members.
    pub summary: Summary,
}

/// The multi-object experiment's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MultiResult {
    /// Groups formed.
    pub groups: usize,
    /// Objects in them.
    pub objects: usize,
    /// Rows: per method, per-object then joint.
    pub rows: Vec<MultiRow>,
}

/// Forms the groups from the kept predictions (consecutive images, sizes from
/// [`GROUP_SIZES`] in turn, detected objects only, images of the first member's size only) and
/// runs both refinements for each method; at most `max_groups` groups.
pub fn run_multi(
    dataset: &SimDataset,
    kept: &[KeptPrediction],
    methods: &[Method],
    max_groups: usize,
    seed: u64,
) -> MultiResult {
    let mut images: Vec<Vec<&KeptPrediction>> = Vec::new();
    for k in kept.iter().filter(|k| k.prediction.detected) {
        match images.last_mut() {
            Some(last) if last[0].image_index == k.image_index => last.push(k),
            _ => images.push(vec![k]),
        }
    }
    let mut groups: Vec<Vec<&KeptPrediction>> = Vec::new();
    let mut cursor = 0;
    while cursor < images.len() && groups.len() < max_groups {
        let size = GROUP_SIZES[groups.len() % GROUP_SIZES.len()];
        let end = (cursor + size).min(images.len());
        let first = &dataset.images[images[cursor][0].image_index];
        let members: Vec<&KeptPrediction> = images[cursor..end]
            .iter()
            .filter(|objects| {
                let im = &dataset.images[objects[0].image_index];
                (im.width, im.height) == (first.width, first.height)
            })
            .flat_map(|objects| objects.iter().copied())
            .collect();
        if members.len() >= 2 {
            groups.push(members);
        }
        cursor = end;
    }
    let mut rows = Vec::new();
    for &method in methods {
        let mut per_object: Vec<ObjectErrors> = Vec::new();
        let mut joint: Vec<ObjectErrors> = Vec::new();
        for (g, members) in groups.iter().enumerate() {
            let (a, b) = run_group(
                dataset,
                members,
                method,
                derive_seed(seed, Stream::Noise, &[MULTI_SEED_KEY, g as u64]),
            );
            per_object.extend(a);
            joint.extend(b);
        }
        for (mode, errors) in [("per-object", per_object), ("joint", joint)] {
            if let Some(summary) = Summary::of(&errors) {
                rows.push(MultiRow {
                    method,
                    mode,
                    summary,
                });
            }
        }
    }
    MultiResult {
        groups: groups.len(),
        objects: groups.iter().map(Vec::len).sum(),
        rows,
    }
}

/// Places the members under the first one's camera; `None` for members that cannot be
/// replayed (a point behind the camera).
fn place_members<'a>(
    dataset: &'a SimDataset,
    members: &[&KeptPrediction],
    method: Method,
) -> (ImageCamera, Vec<Option<Member<'a>>>) {
    let shared = dataset.cameras[members[0].image_index];
    let placed = members
        .iter()
        .map(|k| {
            let image = &dataset.images[k.image_index];
            let object = &image.objects[k.object_index];
            let mut truth = dataset.truth(k.image_index, object);
            let scale = shared.f_px() / truth.camera.f_px();
            truth.pose = Pose::new(truth.pose.rotation, truth.pose.translation * scale);
            truth.camera = shared;
            let source = match method {
                Method::Lf => &k.prediction.lf,
                Method::Bb => &k.prediction.bb,
            };
            let correspondences = source.replayed(&shared, &truth.pose, 1.0)?;
            Some(Member {
                truth,
                pred_box: k.prediction.bbox,
                correspondences,
            })
        })
        .collect();
    (shared, placed)
}

fn errors_of(member: &Member<'_>, pose: Pose, f_px: f64) -> ObjectErrors {
    score_pose(&member.truth, pose, f_px, &member.pred_box)
        .unwrap_or_else(|_| unsolved_errors(member))
}

/// The joint refinement's poses (in the order of the problems) and shared focal length.
struct JointSolution {
    poses: Vec<Pose>,
    f_px: f64,
}

/// One refinement of every member's pose and the shared focal length through `camera` (its
/// focal length is the initial one).
fn refine_jointly(
    problems: &[ObjectCorrespondences<'_>],
    camera: &ImageCamera,
) -> Result<JointSolution, SolverError> {
    let params = RefineParams::default();
    match camera {
        ImageCamera::Pinhole(intrinsics) => solver::refine_multi(problems, intrinsics, &params)
            .map(|r| JointSolution {
                poses: r.poses,
                f_px: r.f_px,
            }),
        ImageCamera::Full(camera) => {
            refine_multi_with_camera(problems, camera, &params, &CameraRefinement::default()).map(
                |r| JointSolution {
                    f_px: r.camera.f_px(),
                    poses: r.poses,
                },
            )
        }
    }
}

/// The errors of a detected member Stage 2 could not solve: the detection stands, so
/// `Acc_D0.5` scores its box; every pose error is infinite.
fn unsolved_errors(member: &Member<'_>) -> ObjectErrors {
    ObjectErrors {
        iou: Some(member.truth.gt_box.iou(&member.pred_box)),
        ..failed_errors()
    }
}

/// A member's EPnP pose and its correspondences in front of the camera under it.
type Start = (Pose, Vec<Vector3<f64>>, Vec<Point2<f64>>);

/// Per-object and joint errors of one group's members.
fn run_group(
    dataset: &SimDataset,
    members: &[&KeptPrediction],
    method: Method,
    ransac_seed: u64,
) -> (Vec<ObjectErrors>, Vec<ObjectErrors>) {
    let (shared, placed) = place_members(dataset, members, method);
    let f_pred = members[0].prediction.f_px;
    let initial = shared.with_f_px(f_pred);
    let standard = SolveSettings::standard(method);
    let epnp_only = SolveSettings {
        refine: false,
        ..standard
    };
    let mut per_object = Vec::new();
    // Per member: the EPnP pose and the correspondences in front of the camera under it.
    let mut starts: Vec<Option<Start>> = Vec::new();
    for m in &placed {
        let Some(m) = m else {
            per_object.push(failed_errors());
            starts.push(None);
            continue;
        };
        per_object.push(
            solve_correspondences(&m.correspondences, &initial, &standard, ransac_seed)
                .map_or_else(|_| unsolved_errors(m), |s| errors_of(m, s.pose(), s.f_px)),
        );
        starts.push(
            solve_correspondences(&m.correspondences, &initial, &epnp_only, ransac_seed)
                .ok()
                .map(|s| {
                    let c = &m.correspondences;
                    let (p3, p2) = c
                        .points_3d
                        .iter()
                        .zip(&c.points_2d)
                        .zip(&s.used)
                        .filter(|(_, u)| **u)
                        .map(|((x, p), _)| (*x, *p))
                        .unzip();
                    (s.pose(), p3, p2)
                }),
        );
    }
    // Joint refinement over the members with an initial pose; the others fail.
    let problems: Vec<ObjectCorrespondences<'_>> = starts
        .iter()
        .flatten()
        .map(|(start, p3, p2)| ObjectCorrespondences {
            points_3d: p3,
            points_2d: p2,
            initial: *start,
        })
        .collect();
    let joint_result = refine_jointly(&problems, &initial);
    let mut joint = Vec::new();
    let mut next = 0;
    for (m, s) in placed.iter().zip(&starts) {
        match (m, s, &joint_result) {
            (Some(m), Some(_), Ok(result)) => {
                joint.push(errors_of(m, result.poses[next], result.f_px));
                next += 1;
            }
            (Some(m), _, _) => joint.push(unsolved_errors(m)),
            (None, _, _) => joint.push(failed_errors()),
        }
    }
    (per_object, joint)
}
