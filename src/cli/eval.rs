//! `synth eval`: scores predictions (or `synth solve` solutions) against a dataset's ground truth
//! with the paper's metrics ([`crate::predictions::eval`]), prints the paper-style table (per
//! category and mean), optionally writes JSON and CSV, and lists every prediction it could not
//! score. Exit code 1 when any prediction could not be scored.

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context as _;
use nalgebra::Vector3;
use serde::Serialize;

use super::args::{QuietArg, print};
use crate::dataset::{Dataset, ObjectAnnotation};
use crate::geometry::box_corners;
use crate::metrics::{
    ACC_RT_CURVE_STEPS, PAPER_SCALE_MED_ERR_F, PAPER_SCALE_MED_ERR_P, PAPER_SCALE_MED_ERR_R,
    PAPER_SCALE_MED_ERR_RT, PAPER_SCALE_MED_ERR_T, Table,
};
use crate::predictions::eval::{Evaluation, Missed, ModelPoints, ScoredObject, Unscored, evaluate};
use crate::predictions::{PredictionLine, read_predictions};

/// Exit code when some predictions could not be scored (the table is still printed).
const EXIT_PARTIAL: u8 = 1;

/// Arguments of `synth eval`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Exit status: 0 when every prediction was scored; 1 when some could not be (the table is still\nprinted; stderr and --json list them with reasons); 2 when the run could not start."
)]
pub struct EvalArgs {
    /// The dataset root, as `synth generate` writes it (manifest.json, annotations.jsonl, models/).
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
    /// `-q/--quiet`.
    #[command(flatten)]
    pub quiet: QuietArg,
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
struct Models<'a> {
    dataset: &'a Dataset,
    points: HashMap<String, Vec<Vector3<f64>>>,
    /// Model ids scored with the 8 box corners instead, with the reason.
    fallbacks: BTreeMap<String, String>,
}

impl ModelPoints for Models<'_> {
    fn points(&mut self, image_id: u64, object: &ObjectAnnotation) -> &[Vector3<f64>] {
        let id = &object.model.id;
        if !self.points.contains_key(id) {
            let points = match self.dataset.model_points(image_id, id) {
                Ok(points) if !points.is_empty() => points,
                Ok(_) => {
                    self.fallbacks
                        .insert(id.clone(), "the model has no vertices".to_owned());
                    box_corners(&Vector3::from(object.dims)).to_vec()
                }
                Err(reason) => {
                    self.fallbacks.insert(id.clone(), reason.to_string());
                    box_corners(&Vector3::from(object.dims)).to_vec()
                }
            };
            self.points.insert(id.clone(), points);
        }
        self.points.get(id).map_or(&[], Vec::as_slice)
    }
}

/// Predictions scored against a dataset: the evaluation, its table and the models scored with
/// their 8 box corners (with the reason).
pub struct Scored {
    /// Every scored, unscored and missed object.
    pub evaluation: Evaluation,
    /// The paper's table.
    pub table: Table,
    /// Model ids scored with their box corners, and why.
    pub fallbacks: BTreeMap<String, String>,
}

/// Scores prediction lines against the dataset at `gt`, as `synth eval` does.
pub fn score(gt: &Path, lines: Vec<PredictionLine>) -> anyhow::Result<Scored> {
    let dataset = Dataset::open(gt).context("cannot read the ground truth")?;
    let mut models = Models {
        dataset: &dataset,
        points: HashMap::new(),
        fallbacks: BTreeMap::new(),
    };
    let evaluation = evaluate(dataset.images(), lines, &mut models);
    let table = evaluation.table();
    Ok(Scored {
        evaluation,
        table,
        fallbacks: models.fallbacks,
    })
}

/// The `--json` report of `scored`: `gt` and `predictions` as it names them.
pub fn report_json(
    scored: &Scored,
    gt: &Path,
    predictions: &str,
    curve_steps: usize,
) -> anyhow::Result<String> {
    let Scored {
        evaluation,
        table,
        fallbacks,
    } = scored;
    let report = Report {
        ground_truth: gt.display().to_string(),
        predictions: predictions.to_owned(),
        table,
        paper_scale_factors: ScaleFactors {
            med_err_r_deg: PAPER_SCALE_MED_ERR_R,
            med_err_t: PAPER_SCALE_MED_ERR_T,
            med_err_rt: PAPER_SCALE_MED_ERR_RT,
            med_err_f: PAPER_SCALE_MED_ERR_F,
            med_err_p: PAPER_SCALE_MED_ERR_P,
        },
        acc_rt_curves: evaluation.acc_rt_curves(curve_steps),
        objects: &evaluation.objects,
        unscored: &evaluation.unscored,
        missed: &evaluation.missed,
        model_fallbacks: fallbacks.keys().cloned().collect(),
    };
    Ok(serde_json::to_string_pretty(&report).context("cannot encode the JSON report")? + "\n")
}

/// Runs `synth eval`.
pub fn run(args: EvalArgs) -> anyhow::Result<ExitCode> {
    let lines = read_predictions(&args.pred)?.collect::<Result<Vec<_>, _>>()?;
    let scored = score(&args.gt, lines)?;
    let Scored {
        evaluation,
        table,
        fallbacks,
    } = &scored;
    if !args.quiet.quiet {
        print(format_args!(
            "{}scored {} objects; {} predictions not scored; {} ground-truth objects without a \
             prediction\n",
            table.render(),
            evaluation.objects.len(),
            evaluation.unscored.len(),
            evaluation.missed.len()
        ))?;
    }
    for u in &evaluation.unscored {
        eprintln!(
            "synth eval: {}:{}: {}",
            args.pred.display(),
            u.line,
            u.reason
        );
    }
    if evaluation.unsolved > 0 {
        eprintln!(
            "synth eval: {} objects have correspondences but no pose: run `synth solve --pred {} \
             --out SOLUTIONS` and evaluate SOLUTIONS",
            evaluation.unsolved,
            args.pred.display()
        );
    }
    if !args.quiet.quiet {
        for (id, reason) in fallbacks {
            eprintln!("synth eval: model {id}: scored with its 8 box corners ({reason})");
        }
    }

    if let Some(path) = &args.csv {
        fs::write(path, table.to_csv())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(path) = &args.json {
        let text = report_json(
            &scored,
            &args.gt,
            &args.pred.display().to_string(),
            args.curve_steps,
        )?;
        fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(if evaluation.unscored.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(EXIT_PARTIAL)
    })
}
