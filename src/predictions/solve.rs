//! Stage 2 on a predictions file: every object with correspondences is solved (EPnP or RANSAC,
//! then the joint pose and focal refinement, or one refinement per image with `joint`), and the
//! same records are written back with `pose`, `f_px` and `solver` filled in. Objects that cannot
//! be solved keep no pose and say why in `solver.message`; unreadable lines are skipped. What
//! went wrong is also handed to the caller as [`SolveEvent`]s, in file order.

use std::collections::HashMap;
use std::fs;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::rc::Rc;

use nalgebra::{Point2, Vector3};

use super::field::{FieldError, LoadedField, load_location_field, resolve_field_path};
use super::grid::{LOCATION_FIELD_GRID, sample_location_field};
use super::read::{PredictionsFileError, UnreadableLine, read_predictions};
use super::schema::{
    CorrespondenceSource, Correspondences, ImagePrediction, LocationFieldRef, ObjectPrediction,
    PosePrediction, PredictionError, SolveStatus, SolverReport,
};
use crate::camera::CameraModel;
use crate::message;
use crate::solver::{
    CameraRefinement, CameraStage2Result, Loss, ObjectCorrespondences, RefineStatus, RobustForm,
    SolverError, Stage2Params, Stage2Result,
};

/// How to solve a predictions file.
#[derive(Clone, Debug, PartialEq)]
pub struct SolveOptions {
    /// The single-object pipeline (with `joint`, its initial poses only).
    pub stage2: Stage2Params,
    /// Refine all objects of an image together with one shared focal length (1 + 6N
    /// parameters), starting from the initial poses.
    pub joint: bool,
    /// The folder that relative location-field paths are relative to (the predictions file's).
    pub base_dir: PathBuf,
    /// What is refined beside the pose and focal length: `k1`, the principal point.
    pub camera_refinement: CameraRefinement,
}

impl SolveOptions {
    /// The steps as recorded in `solver.method`: `epnp` or `ransac`, then `+refine` or `+joint`.
    pub fn method(&self) -> String {
        let init = if self.stage2.ransac.is_some() {
            "ransac"
        } else {
            "epnp"
        };
        if self.joint {
            format!("{init}+joint")
        } else if self.stage2.skip_refinement {
            init.to_owned()
        } else {
            format!("{init}+refine")
        }
    }

    /// The loss as recorded in `solver.loss`: `squared`, `cauchy(S px, FORM)`, `huber(S px, FORM)`.
    pub fn loss_name(&self) -> String {
        let form_name = |form: RobustForm| match form {
            RobustForm::PerCoordinate => "coordinate",
            _ => "norm",
        };
        match self.stage2.refine.loss {
            Loss::Squared => "squared".to_owned(),
            Loss::Cauchy { scale_px, form } => {
                format!("cauchy({scale_px} px, {})", form_name(form))
            }
            Loss::Huber { scale_px, form } => format!("huber({scale_px} px, {})", form_name(form)),
        }
    }
}

/// Why a predictions file cannot be solved at all.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SolveFileError {
    /// The predictions cannot be read.
    #[error(transparent)]
    Predictions(#[from] PredictionsFileError),
    /// The output is the predictions file itself.
    #[error(
        "the output {} is the predictions file; writing it would destroy the input",
        path.display()
    )]
    OutputIsInput {
        /// The file.
        path: PathBuf,
    },
    /// The output cannot be created.
    #[error("cannot create {}", path.display())]
    Create {
        /// The output.
        path: PathBuf,
        /// The system's reason.
        #[source]
        source: std::io::Error,
    },
    /// The output cannot be written.
    #[error("cannot write {}", path.display())]
    Write {
        /// The output.
        path: PathBuf,
        /// The system's reason.
        #[source]
        source: std::io::Error,
    },
}

/// Why one object has no solution.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ObjectSolveError {
    /// The prediction is invalid.
    #[error(transparent)]
    Prediction(#[from] PredictionError),
    /// Its location field cannot be used.
    #[error(transparent)]
    Field(#[from] FieldError),
    /// Stage 2 failed.
    #[error(transparent)]
    Solver(#[from] SolverError),
}

/// Something the caller may want to report, in file order.
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
pub enum SolveEvent<'a> {
    /// A line is not a prediction record; it is skipped.
    UnreadableLine {
        /// The 1-based line number.
        line: usize,
        /// Why.
        error: &'a UnreadableLine,
    },
    /// An object's refinement stopped at its iteration cap; its pose is still written.
    ObjectNotConverged {
        /// The image.
        image_id: u64,
        /// The object.
        instance_id: u32,
        /// The steps it took.
        iterations: usize,
    },
    /// An object has no solution.
    ObjectFailed {
        /// The image.
        image_id: u64,
        /// The object.
        instance_id: u32,
        /// Why (as in its `solver.message`).
        message: &'a str,
    },
}

/// Counts of what happened.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SolveSummary {
    /// Images read.
    pub images: usize,
    /// Objects read.
    pub objects: usize,
    /// Objects solved, refinement converged.
    pub solved: usize,
    /// Objects solved, refinement at its iteration cap.
    pub not_converged: usize,
    /// Objects with a given pose and no correspondences, passed through.
    pub given: usize,
    /// Objects without a solution.
    pub failed: usize,
    /// Lines that are not prediction records.
    pub bad_lines: usize,
}

impl SolveSummary {
    /// Whether every line was read and every object solved (or given), its refinement
    /// converged.
    pub fn is_complete(&self) -> bool {
        self.failed + self.not_converged + self.bad_lines == 0
    }
}

/// Solves every image of the predictions file `pred` and writes the solutions to `out`.
pub fn solve_file(
    pred: &Path,
    out: &Path,
    options: &SolveOptions,
    mut on_event: impl FnMut(SolveEvent<'_>),
) -> Result<SolveSummary, SolveFileError> {
    let lines = read_predictions(pred)?;
    if let (Ok(a), Ok(b)) = (fs::canonicalize(pred), fs::canonicalize(out))
        && a == b
    {
        return Err(SolveFileError::OutputIsInput {
            path: out.to_owned(),
        });
    }
    let write_error = |source| SolveFileError::Write {
        path: out.to_owned(),
        source,
    };
    let output = fs::File::create(out).map_err(|source| SolveFileError::Create {
        path: out.to_owned(),
        source,
    })?;
    let mut writer = BufWriter::new(output);
    let mut summary = SolveSummary::default();
    for line in lines {
        let line = line?;
        let mut image = match line.record {
            Ok(image) => image,
            Err(error) => {
                on_event(SolveEvent::UnreadableLine {
                    line: line.line,
                    error: &error,
                });
                summary.bad_lines += 1;
                continue;
            }
        };
        solve_image(&mut image, options, &mut summary, &mut on_event);
        serde_json::to_writer(&mut writer, &image).map_err(|e| write_error(e.into()))?;
        writer.write_all(b"\n").map_err(write_error)?;
    }
    writer.flush().map_err(write_error)?;
    Ok(summary)
}

/// The location fields of one image, loaded once for all its objects.
type FieldCache = HashMap<(PathBuf, PathBuf), Rc<LoadedField>>;

/// Solves every object of an image in place, counting outcomes into `summary`.
pub fn solve_image(
    image: &mut ImagePrediction,
    options: &SolveOptions,
    summary: &mut SolveSummary,
    on_event: &mut impl FnMut(SolveEvent<'_>),
) {
    summary.images += 1;
    summary.objects += image.objects.len();
    let camera = image.camera();
    let mut fields = FieldCache::new();
    // Per object: its correspondences and initial solution, if it has one.
    let mut solved: Vec<Option<(Correspondences, Stage2Result)>> = Vec::new();
    for index in 0..image.objects.len() {
        let outcome = solve_object(image, index, &camera, options, &mut fields);
        let object = &mut image.objects[index];
        match outcome {
            Ok(Some((c, solution))) => {
                let k = camera.as_ref().map(|k| k.f_px()).unwrap_or_default();
                let CameraStage2Result {
                    stage2: result,
                    camera: refined_camera,
                    camera_refinement,
                } = solution;
                object.pose = Some(PosePrediction::from_pose(&result.pose()));
                object.f_px = Some(result.f_px);
                write_refined_camera(object, &refined_camera, options);
                let mut solver_report = report(options, &result, c.points_3d.len(), k);
                if let Some(r) = &camera_refinement {
                    solver_report.iterations =
                        Some(solver_report.iterations.unwrap_or_default() + r.iterations);
                    solver_report.final_cost = Some(r.final_cost);
                    // Least squares refines in the observed pixels alone (no pinhole
                    // refinement first): its loss, start and stop are this refinement's.
                    solver_report
                        .loss
                        .get_or_insert_with(|| options.loss_name());
                    solver_report.initial_cost.get_or_insert(r.initial_cost);
                    if !r.status.is_converged() || solver_report.stop.is_none() {
                        solver_report.stop = Some(r.status.name().to_owned());
                    }
                    if !r.status.is_converged() {
                        solver_report.status = SolveStatus::NotConverged;
                    }
                }
                object.solver = Some(solver_report);
                solved.push(Some((c, result)));
            }
            Ok(None) => {
                object.solver = Some(SolverReport::new(SolveStatus::Given));
                solved.push(None);
            }
            Err(e) => {
                object.pose = None;
                object.f_px = None;
                object.solver = Some(SolverReport::failed(message::one_line(&e)));
                solved.push(None);
            }
        }
    }
    if options.joint
        && let Ok(k) = &camera
    {
        refine_jointly(image, k, options, &solved);
    }
    for object in &image.objects {
        let Some(report) = &object.solver else {
            continue;
        };
        match report.status {
            SolveStatus::Solved => summary.solved += 1,
            SolveStatus::NotConverged => {
                summary.not_converged += 1;
                on_event(SolveEvent::ObjectNotConverged {
                    image_id: image.image_id,
                    instance_id: object.instance_id,
                    iterations: report.iterations.unwrap_or_default(),
                });
            }
            SolveStatus::Given => summary.given += 1,
            _ => {
                summary.failed += 1;
                on_event(SolveEvent::ObjectFailed {
                    image_id: image.image_id,
                    instance_id: object.instance_id,
                    message: report.message.as_deref().unwrap_or("failed"),
                });
            }
        }
    }
}

/// The correspondences of one object, or `None` when it has none.
fn correspondences(
    object: &ObjectPrediction,
    image: &ImagePrediction,
    options: &SolveOptions,
    fields: &mut FieldCache,
) -> Result<Option<Correspondences>, ObjectSolveError> {
    let source = object.source()?;
    if source != Some(CorrespondenceSource::LocationField) {
        return Ok(object.inline_correspondences()?);
    }
    let Some(lf) = &object.location_field else {
        return Ok(None);
    };
    let bbox = object.checked_bbox()?.ok_or(PredictionError::MissingBox)?;
    let exr_path = resolve_field_path(&options.base_dir, "exr", &lf.exr)?;
    let mask_path = resolve_field_path(&options.base_dir, "mask", &lf.mask)?;
    let key = (exr_path.clone(), mask_path.clone());
    let field = match fields.get(&key) {
        Some(f) => Rc::clone(f),
        None => {
            let loaded = Rc::new(load_location_field(
                &exr_path,
                &mask_path,
                image.width,
                image.height,
            )?);
            fields.insert(key, Rc::clone(&loaded));
            loaded
        }
    };
    let mask_value = location_field_mask_value(lf, object)?;
    Ok(Some(sample_location_field(
        &field.view(),
        &bbox,
        mask_value,
        LOCATION_FIELD_GRID,
    )))
}

/// The mask value of an object's location field: given, or its instance id.
fn location_field_mask_value(
    lf: &LocationFieldRef,
    object: &ObjectPrediction,
) -> Result<u16, FieldError> {
    match lf.mask_value {
        Some(v) => Ok(v),
        None => u16::try_from(object.instance_id).map_err(|source| FieldError::MaskValue {
            instance_id: object.instance_id,
            source,
        }),
    }
}

/// The refined principal point and distortion of an object, written when they were refined.
fn write_refined_camera(
    object: &mut ObjectPrediction,
    camera: &CameraModel,
    options: &SolveOptions,
) {
    if options.camera_refinement.principal_point {
        object.principal_point = Some([camera.cx(), camera.cy()]);
    }
    if options.camera_refinement.k1 {
        object.distortion = Some(*camera.distortion());
    }
}

/// The report of a solved object.
fn report(
    options: &SolveOptions,
    result: &Stage2Result,
    given: usize,
    f_px_initial: f64,
) -> SolverReport {
    let refinement = result.refinement.as_ref();
    let status = match refinement.map(|r| r.status) {
        Some(RefineStatus::MaxIterations) => SolveStatus::NotConverged,
        _ => SolveStatus::Solved,
    };
    SolverReport {
        status,
        message: None,
        method: Some(options.method()),
        loss: refinement.map(|_| options.loss_name()),
        correspondences: Some(given),
        used: Some(result.used_count),
        f_px_initial: Some(f_px_initial),
        iterations: refinement.map(|r| r.iterations),
        stop: refinement.map(|r| r.status.name().to_owned()),
        initial_cost: refinement.map(|r| r.initial_cost),
        final_cost: refinement.map(|r| r.final_cost),
        reproj_rmse_px: Some(result.reproj_rmse_px),
        ransac: result.ransac.map(|r| r.choice.name().to_owned()),
        ransac_threshold_px: result.ransac.map(|r| r.threshold_px),
    }
}

/// One object: `Ok(None)` for a pose-only prediction.
fn solve_object(
    image: &ImagePrediction,
    index: usize,
    camera: &Result<CameraModel, PredictionError>,
    options: &SolveOptions,
    fields: &mut FieldCache,
) -> Result<Option<(Correspondences, CameraStage2Result)>, ObjectSolveError> {
    let object = &image.objects[index];
    object.checked_bbox()?;
    let Some(c) = correspondences(object, image, options, fields)? else {
        return match &object.pose {
            Some(pose) => pose.to_pose().map(|_| None).map_err(Into::into),
            None => Err(PredictionError::NothingToSolve.into()),
        };
    };
    let camera = camera.as_ref().map_err(Clone::clone)?;
    let result = crate::solver::solve_with_camera(
        &c.points_3d,
        &c.points_2d,
        camera,
        &options.stage2,
        &options.camera_refinement,
    )?;
    Ok(Some((c, result)))
}

/// An object of a joint refinement: its index in the image, the correspondences the initial
/// solution used, and that solution.
type JointMember<'a> = (usize, Vec<Vector3<f64>>, Vec<Point2<f64>>, &'a Stage2Result);

/// `joint`: the objects with an initial pose refined together with one focal length.
fn refine_jointly(
    image: &mut ImagePrediction,
    camera: &CameraModel,
    options: &SolveOptions,
    solved: &[Option<(Correspondences, Stage2Result)>],
) {
    let members: Vec<JointMember<'_>> = solved
        .iter()
        .enumerate()
        .filter_map(|(i, s)| s.as_ref().map(|(c, r)| (i, c, r)))
        .map(|(i, c, r)| {
            let (p3, p2): (Vec<_>, Vec<_>) = c
                .points_3d
                .iter()
                .zip(&c.points_2d)
                .zip(&r.used)
                .filter(|(_, u)| **u)
                .map(|((a, b), _)| (*a, *b))
                .unzip();
            (i, p3, p2, r)
        })
        .collect();
    if members.is_empty() {
        return;
    }
    let objects: Vec<ObjectCorrespondences<'_>> = members
        .iter()
        .map(|(_, p3, p2, r)| ObjectCorrespondences {
            points_3d: p3,
            points_2d: p2,
            initial: r.initial_pose,
        })
        .collect();
    match crate::solver::refine_multi_with_camera(
        &objects,
        camera,
        &options.stage2.refine,
        &options.camera_refinement,
    ) {
        Ok(joint) => {
            for (m, (index, _, _, _)) in members.iter().enumerate() {
                let object = &mut image.objects[*index];
                object.pose = Some(PosePrediction::from_pose(&joint.poses[m]));
                object.f_px = Some(joint.camera.f_px());
                write_refined_camera(object, &joint.camera, options);
                if let Some(report) = object.solver.as_mut() {
                    report.status = if joint.status.is_converged() {
                        SolveStatus::Solved
                    } else {
                        SolveStatus::NotConverged
                    };
                    report.loss = Some(options.loss_name());
                    report.iterations = Some(joint.iterations);
                    report.stop = Some(joint.status.name().to_owned());
                    report.initial_cost = Some(joint.initial_cost);
                    report.final_cost = Some(joint.final_cost);
                    report.reproj_rmse_px = Some(joint.reproj_rmse_px[m]);
                }
            }
        }
        Err(e) => {
            for (index, _, _, _) in &members {
                let object = &mut image.objects[*index];
                object.pose = None;
                object.f_px = None;
                object.solver = Some(SolverReport::failed(format!("joint refinement: {e}")));
            }
        }
    }
}
