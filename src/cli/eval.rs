//! `synth eval`: scores predictions (or `synth solve` solutions) against a dataset's ground truth
//! with the paper's metrics. Matches objects by `image_id` and `instance_id`, prints the
//! paper-style table (per category and mean), optionally writes JSON and CSV, and lists every
//! prediction it could not score. Exit code 1 when any prediction could not be scored.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fs;
use std::io::{BufRead as _, BufReader};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use nalgebra::{Rotation3, Vector3};
use serde::Serialize;

use crate::camera::{Intrinsics, Pose};
use crate::category::Category;
use crate::dataset::{ImageAnnotation, ObjectAnnotation, read_annotations};
use crate::geometry::box_corners;
use crate::metrics::{
    self, ACC_RT_CURVE_STEPS, ObjectErrors, PAPER_SCALE_MED_ERR_F, PAPER_SCALE_MED_ERR_P,
    PAPER_SCALE_MED_ERR_R, PAPER_SCALE_MED_ERR_RT, PAPER_SCALE_MED_ERR_T, ProjectionParams, Table,
};
use crate::simulate::data::read_obj_vertices;
use crate::solver::predictions::ImagePrediction;

/// Folder of the dataset's models, OBJ files named `<model.id>.obj`.
const MODELS_DIR: &str = "models";

/// Exit code when some predictions could not be scored (the table is still printed).
const EXIT_PARTIAL: u8 = 1;

/// Arguments of `synth eval`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Exit status: 0 when every prediction was scored; 1 when some could not be (the table is still\nprinted; stderr and --json list them with reasons); 2 when the run could not start."
)]
pub struct EvalArgs {
    /// The dataset root (holds annotations.jsonl and models/).
    #[arg(long)]
    pub gt: PathBuf,
    /// Predictions or solutions: JSON Lines with a pose per object (see docs/predictions.md).
    #[arg(long)]
    pub pred: PathBuf,
    /// Write the table, the Acc_Rt curves, per-object errors and the unscored list as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the table as CSV (unscaled values).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Steps of the Acc_Rt curves over [0, 1].
    #[arg(long, default_value_t = ACC_RT_CURVE_STEPS)]
    pub curve_steps: usize,
}

/// One scored object in the JSON report.
#[derive(Serialize)]
struct ScoredObject {
    image_id: u64,
    instance_id: u32,
    category: Category,
    errors: ObjectErrors,
}

/// A prediction that could not be scored.
#[derive(Serialize)]
struct Unscored {
    /// Line of the predictions file.
    line: usize,
    image_id: Option<u64>,
    instance_id: Option<u32>,
    reason: String,
}

/// A ground-truth object without a prediction.
#[derive(Serialize)]
struct Missed {
    image_id: u64,
    instance_id: u32,
}

/// The paper's table scale factors, recorded in the JSON report.
#[derive(Serialize)]
struct ScaleFactors {
    med_err_r_deg: f64,
    med_err_t: f64,
    med_err_rt: f64,
    med_err_f: f64,
    med_err_p: f64,
}

/// The JSON report.
#[derive(Serialize)]
struct Report<'a> {
    ground_truth: String,
    predictions: String,
    table: &'a Table,
    paper_scale_factors: ScaleFactors,
    acc_rt_curves: BTreeMap<String, Vec<[f64; 2]>>,
    objects: &'a [ScoredObject],
    unscored: &'a [Unscored],
    missed: &'a [Missed],
    model_fallbacks: Vec<String>,
}

/// Model points per model id, loaded once.
struct Models {
    root: PathBuf,
    points: HashMap<String, Vec<Vector3<f64>>>,
    /// Model ids scored with the 8 box corners instead, with the reason.
    fallbacks: BTreeMap<String, String>,
}

impl Models {
    fn points(&mut self, object: &ObjectAnnotation) -> &[Vector3<f64>] {
        let id = &object.model.id;
        if !self.points.contains_key(id) {
            let path = self.root.join(MODELS_DIR).join(format!("{id}.obj"));
            let points = match read_obj_vertices(&path) {
                Ok(points) if !points.is_empty() => points,
                Ok(_) => {
                    self.fallbacks
                        .insert(id.clone(), format!("{} has no vertices", path.display()));
                    box_corners(&Vector3::from(object.dims)).to_vec()
                }
                Err(reason) => {
                    self.fallbacks.insert(id.clone(), reason);
                    box_corners(&Vector3::from(object.dims)).to_vec()
                }
            };
            self.points.insert(id.clone(), points);
        }
        self.points.get(id).map_or(&[], Vec::as_slice)
    }
}

/// The ground-truth projection parameters and 2D box of an object.
fn ground_truth(
    image: &ImageAnnotation,
    object: &ObjectAnnotation,
) -> (ProjectionParams, crate::geometry::Box2) {
    let r = nalgebra::Matrix3::from_fn(|i, j| object.rotation[i][j]);
    let pose = Pose::new(Rotation3::from_matrix_unchecked(r), Vector3::from(object.t));
    let intrinsics = Intrinsics {
        f_px: image.f_px,
        cx: image.k[0][2],
        cy: image.k[1][2],
        width: image.width,
        height: image.height,
    };
    let gt_box = object.bbox_visible.unwrap_or(object.bbox_amodal);
    (ProjectionParams { pose, intrinsics }, gt_box)
}

/// Runs `synth eval`.
pub fn run(args: EvalArgs) -> anyhow::Result<ExitCode> {
    let annotations = read_annotations(&args.gt)
        .with_context(|| format!("cannot read the ground truth in {}", args.gt.display()))?;
    let images: HashMap<u64, &ImageAnnotation> =
        annotations.iter().map(|a| (a.image_id, a)).collect();
    let mut models = Models {
        root: args.gt.clone(),
        points: HashMap::new(),
        fallbacks: BTreeMap::new(),
    };
    let input = fs::File::open(&args.pred)
        .with_context(|| format!("cannot open predictions {}", args.pred.display()))?;

    let mut scored: Vec<ScoredObject> = Vec::new();
    let mut unscored: Vec<Unscored> = Vec::new();
    let mut seen: BTreeSet<(u64, u32)> = BTreeSet::new();
    for (index, line) in BufReader::new(input).lines().enumerate() {
        let line_number = index + 1;
        let line =
            line.with_context(|| format!("cannot read {}:{line_number}", args.pred.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let prediction: ImagePrediction = match serde_json::from_str(&line) {
            Ok(p) => p,
            Err(e) => {
                unscored.push(Unscored {
                    line: line_number,
                    image_id: None,
                    instance_id: None,
                    reason: format!("not a prediction record: {e}{}", json_hint(&line)),
                });
                continue;
            }
        };
        let mut fail = |instance_id: Option<u32>, reason: String| {
            let reason = match instance_id {
                Some(o) if !reason.starts_with("image ") => {
                    format!("image {} object {o}: {reason}", prediction.image_id)
                }
                _ => reason,
            };
            unscored.push(Unscored {
                line: line_number,
                image_id: Some(prediction.image_id),
                instance_id,
                reason,
            });
        };
        let Some(gt_image) = images.get(&prediction.image_id) else {
            fail(
                None,
                format!("image {} is not in the ground truth", prediction.image_id),
            );
            continue;
        };
        let image_intrinsics = prediction.intrinsics();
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
                        "image {} has no object {} in the ground truth",
                        prediction.image_id, object.instance_id
                    ),
                );
                continue;
            };
            if !seen.insert((prediction.image_id, object.instance_id)) {
                fail(id, "a second prediction for this object".to_owned());
                continue;
            }
            let Some(pose) = &object.pose else {
                let why = object
                    .solver
                    .as_ref()
                    .and_then(|s| s.message.clone())
                    .map_or_else(|| "no pose".to_owned(), |m| format!("no pose: {m}"));
                fail(id, why);
                continue;
            };
            let pose = match pose.to_pose() {
                Ok(p) => p,
                Err(e) => {
                    fail(id, e.to_string());
                    continue;
                }
            };
            let intrinsics = match (&image_intrinsics, object.f_px) {
                (Ok(k), Some(f_px)) if f_px.is_finite() && f_px > 0.0 => Intrinsics { f_px, ..*k },
                (Ok(_), Some(f_px)) => {
                    fail(
                        id,
                        format!("object f_px = {f_px} is not a positive focal length"),
                    );
                    continue;
                }
                (Ok(k), None) => *k,
                (Err(e), _) => {
                    fail(id, e.to_string());
                    continue;
                }
            };
            let pred_box = match object.checked_bbox() {
                Ok(b) => b,
                Err(e) => {
                    fail(id, e.to_string());
                    continue;
                }
            };
            let (gt, gt_box) = ground_truth(gt_image, gt_object);
            let pred = ProjectionParams { pose, intrinsics };
            match metrics::object_errors(
                models.points(gt_object),
                &gt,
                &gt_box,
                &pred,
                pred_box.as_ref(),
            ) {
                Ok(errors) => scored.push(ScoredObject {
                    image_id: prediction.image_id,
                    instance_id: object.instance_id,
                    category: gt_object.category,
                    errors,
                }),
                Err(e) => fail(id, format!("cannot score: {e}")),
            }
        }
    }

    let missed: Vec<Missed> = annotations
        .iter()
        .flat_map(|a| a.objects.iter().map(move |o| (a.image_id, o.instance_id)))
        .filter(|key| !seen.contains(key))
        .map(|(image_id, instance_id)| Missed {
            image_id,
            instance_id,
        })
        .collect();

    let mut by_category: BTreeMap<Category, Vec<ObjectErrors>> = BTreeMap::new();
    for s in &scored {
        by_category.entry(s.category).or_default().push(s.errors);
    }
    let table = Table::from_groups(
        by_category
            .iter()
            .map(|(c, errors)| (c.name().to_owned(), errors.as_slice())),
    );
    let thresholds = metrics::curve_thresholds(args.curve_steps);
    let mut acc_rt_curves: BTreeMap<String, Vec<[f64; 2]>> = by_category
        .iter()
        .map(|(c, errors)| {
            let pose: Vec<f64> = errors.iter().map(|e| e.pose).collect();
            (
                c.name().to_owned(),
                metrics::acc_rt_curve(&pose, &thresholds),
            )
        })
        .collect();
    let all_pose: Vec<f64> = scored.iter().map(|s| s.errors.pose).collect();
    acc_rt_curves.insert(
        "all".to_owned(),
        metrics::acc_rt_curve(&all_pose, &thresholds),
    );

    print!("{}", table.render());
    println!(
        "scored {} objects; {} predictions not scored; {} ground-truth objects without a prediction",
        scored.len(),
        unscored.len(),
        missed.len()
    );
    for u in &unscored {
        eprintln!(
            "synth eval: {}:{}: {}",
            args.pred.display(),
            u.line,
            u.reason
        );
    }
    for (id, reason) in &models.fallbacks {
        eprintln!("synth eval: model {id}: scored with its 8 box corners ({reason})");
    }

    if let Some(path) = &args.csv {
        fs::write(path, table.to_csv())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(path) = &args.json {
        let report = Report {
            ground_truth: args.gt.display().to_string(),
            predictions: args.pred.display().to_string(),
            table: &table,
            paper_scale_factors: ScaleFactors {
                med_err_r_deg: PAPER_SCALE_MED_ERR_R,
                med_err_t: PAPER_SCALE_MED_ERR_T,
                med_err_rt: PAPER_SCALE_MED_ERR_RT,
                med_err_f: PAPER_SCALE_MED_ERR_F,
                med_err_p: PAPER_SCALE_MED_ERR_P,
            },
            acc_rt_curves,
            objects: &scored,
            unscored: &unscored,
            missed: &missed,
            model_fallbacks: models.fallbacks.keys().cloned().collect(),
        };
        let text =
            serde_json::to_string_pretty(&report).context("cannot encode the JSON report")?;
        fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(if unscored.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(EXIT_PARTIAL)
    })
}

/// A hint for a common cause of unparsable lines: Python's `json.dumps` writes NaN and Infinity,
/// which JSON does not have.
pub(crate) fn json_hint(line: &str) -> &'static str {
    if line.contains("NaN") || line.contains("Infinity") {
        " (NaN and Infinity are not JSON numbers; write null or drop the item)"
    } else {
        ""
    }
}
