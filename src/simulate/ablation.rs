//! `synth ablate focal`: the paper's focal-length experiments on simulated Stage-1 predictions,
//! and the ones it could not run.
//!
//! For each method (LF, BB) with the preset's noise: the initial focal length from the ground
//! truth, the prediction, or the dataset's median (Figure 6, `Acc_Rt` curves), each with the
//! joint refinement of R, t and f and with the focal length held at its initial value; PnP strategies
//! standard / RANSAC / Cauchy (Table 3); the initial EPnP pose against the refined one
//! (Table 4); joint multi-object refinement against per-object refinement (`multi.rs`); and two
//! sweeps: the metrics against the focal prediction's spread (`focal.log_sigma`) and against a
//! factor on every correspondence error. All variants share each object's noise draws.

use std::collections::BTreeMap;

use serde::Serialize;

use super::SimulateError;
use super::data::SimDataset;
use super::experiment::{
    FocalInit, Method, Plan, PlanResult, SolveSettings, Variant, VariantResult, run_plan,
};
use super::multi::{MultiResult, run_multi};
use super::noise::NoisePreset;
use crate::metrics::{ACC_RT_CURVE_STEPS, Summary, Table, curve_thresholds};
use crate::solver::{DEFAULT_LOSS_SCALE_PX, Loss, RansacThreshold};

/// Default focal spreads (`log_sigma`) of the focal sweep.
pub const DEFAULT_FOCAL_SIGMAS: [f64; 6] = [0.0, 0.05, 0.1, 0.2, 0.3, 0.5];

/// Default factors of the correspondence-noise sweep.
pub const DEFAULT_NOISE_SCALES: [f64; 5] = [0.0, 0.5, 1.0, 2.0, 4.0];

/// Default number of simulated multi-object images.
pub const DEFAULT_MULTI_GROUPS: usize = 100;

/// The most images whose predictions a multi-object group may draw from, per group.
const IMAGES_PER_GROUP: usize = 4;

/// What `synth ablate focal` runs.
#[derive(Clone, Debug, PartialEq)]
pub struct AblationOptions {
    /// The noise seed.
    pub seed: u64,
    /// The methods (LF needs the location fields).
    pub methods: Vec<Method>,
    /// Steps of the `Acc_Rt` curves over `[0, 1]`.
    pub curve_steps: usize,
    /// The focal sweep's `log_sigma` values.
    pub focal_sigmas: Vec<f64>,
    /// The noise sweep's factors.
    pub noise_scales: Vec<f64>,
    /// Simulated multi-object images (0: none).
    pub multi_groups: usize,
    /// The inlier threshold of the RANSAC rows.
    pub ransac_threshold: RansacThreshold,
}

impl Default for AblationOptions {
    fn default() -> Self {
        Self {
            seed: 0,
            methods: Method::ALL.to_vec(),
            curve_steps: ACC_RT_CURVE_STEPS,
            focal_sigmas: DEFAULT_FOCAL_SIGMAS.to_vec(),
            noise_scales: DEFAULT_NOISE_SCALES.to_vec(),
            multi_groups: DEFAULT_MULTI_GROUPS,
            ransac_threshold: RansacThreshold::default(),
        }
    }
}

/// The main table of one method: predicted focal length, standard Stage 2.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MethodTable {
    /// The method.
    pub method: Method,
    /// The Stage 2 that produced it, in words.
    pub stage2: String,
    /// Per category and mean.
    pub table: Table,
    /// Objects not detected.
    pub missed: usize,
    /// Objects detected but not solved.
    pub unsolved: usize,
    /// Median relative error of the predicted (initial) focal length.
    pub median_initial_focal_error: f64,
}

/// One `Acc_Rt` curve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Curve {
    /// The method.
    pub method: Method,
    /// The initial focal length.
    pub focal_init: FocalInit,
    /// Whether the refinement also refined the focal length (else it held the initial one).
    pub refine_focal: bool,
    /// The Stage 2 that produced it, in words.
    pub stage2: String,
    /// `[threshold, Acc_Rt]` over all objects.
    pub points: Vec<[f64; 2]>,
    /// The median of `e_Rt`.
    pub med_err_rt: f64,
    /// The median of `e_f` after Stage 2.
    pub med_err_f: f64,
}

/// One row of a comparison: a label and the mean row of its table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SummaryRow {
    /// The method.
    pub method: Method,
    /// What the row is (`standard`, `initial`, ...).
    pub label: String,
    /// The Stage 2 that produced it, in words.
    pub stage2: String,
    /// The mean over categories.
    pub summary: Summary,
}

/// One level of a sweep.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepRow {
    /// The method.
    pub method: Method,
    /// Whether the refinement also refined the focal length (else it held the initial one).
    pub refine_focal: bool,
    /// The Stage 2 that produced it, in words.
    pub stage2: String,
    /// The swept value (`log_sigma`, or the noise factor).
    pub level: f64,
    /// Median relative error of the initial focal length at this level.
    pub median_initial_focal_error: f64,
    /// The mean over categories.
    pub summary: Summary,
}

/// Whether the joint R, t, f refinement forgets where it started: per method, the objects
/// solved from all three initial focal lengths of Figure 6 and how many of them end at the same
/// solution from all three (focal and pose errors equal within [`SAME_END_TOLERANCE`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JointEndpoints {
    /// The method.
    pub method: Method,
    /// Objects solved from the ground-truth, predicted and constant focal length.
    pub solved: usize,
    /// Of those, the objects whose three refinements end at the same solution.
    pub same_end: usize,
}

/// Relative difference below which two refinements of one object count as the same solution.
pub const SAME_END_TOLERANCE: f64 = 1e-6;

/// Everything `synth ablate focal` measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AblationReport {
    /// The dataset root, as given.
    pub dataset: String,
    /// Images.
    pub images: usize,
    /// Objects per category.
    pub objects_by_category: BTreeMap<String, usize>,
    /// The preset.
    pub preset: NoisePreset,
    /// The noise seed.
    pub seed: u64,
    /// The constant focal length (dataset median) in millimetres.
    pub constant_f_mm: f64,
    /// Models scored with their box corners instead of their vertices.
    pub model_fallbacks: Vec<String>,
    /// The main table of each method.
    pub main: Vec<MethodTable>,
    /// The `Acc_Rt` curves of each method and initial focal length.
    pub curves: Vec<Curve>,
    /// Where the joint refinements from the three initial focal lengths end.
    pub joint_endpoints: Vec<JointEndpoints>,
    /// PnP strategies (Table 3).
    pub pnp: Vec<SummaryRow>,
    /// Initial against refined (Table 4).
    pub initial_refined: Vec<SummaryRow>,
    /// Joint against per-object refinement.
    pub multi: Option<MultiResult>,
    /// The focal sweep.
    pub focal_sweep: Vec<SweepRow>,
    /// The correspondence-noise sweep.
    pub noise_sweep: Vec<SweepRow>,
}

/// Variant labels of the plan, by role.
fn label(method: Method, role: &str) -> String {
    format!("{}/{role}", method.name())
}

fn build_plan(preset: &NoisePreset, options: &AblationOptions, keep_images: usize) -> Plan {
    let mut presets = vec![preset.clone()];
    let focal_base = presets.len();
    presets.extend(
        options
            .focal_sigmas
            .iter()
            .map(|&s| preset.with_focal_sigma(s)),
    );
    let noise_base = presets.len();
    presets.extend(
        options
            .noise_scales
            .iter()
            .map(|&k| preset.with_correspondence_scale(k)),
    );
    let mut variants = Vec::new();
    for &method in &options.methods {
        let standard = SolveSettings::standard(method);
        for focal_init in [
            FocalInit::GroundTruth,
            FocalInit::Predicted,
            FocalInit::Constant,
        ] {
            variants.push(Variant {
                label: label(method, &format!("init/{focal_init:?}")),
                preset: 0,
                settings: SolveSettings {
                    focal_init,
                    ..standard
                },
            });
            variants.push(Variant {
                label: label(method, &format!("init-fixed-f/{focal_init:?}")),
                preset: 0,
                settings: SolveSettings {
                    focal_init,
                    refine_focal: false,
                    ..standard
                },
            });
        }
        variants.push(Variant {
            label: label(method, "initial"),
            preset: 0,
            settings: SolveSettings {
                refine: false,
                ..standard
            },
        });
        variants.push(Variant {
            label: label(method, "ransac"),
            preset: 0,
            settings: SolveSettings {
                ransac: true,
                ransac_threshold: options.ransac_threshold,
                ..standard
            },
        });
        variants.push(Variant {
            label: label(method, "cauchy"),
            preset: 0,
            settings: SolveSettings {
                loss: Loss::cauchy(DEFAULT_LOSS_SCALE_PX),
                loss_name: "cauchy",
                ..standard
            },
        });
        for i in 0..options.focal_sigmas.len() {
            variants.push(Variant {
                label: label(method, &format!("focal-sweep/{i}")),
                preset: focal_base + i,
                settings: standard,
            });
            variants.push(Variant {
                label: label(method, &format!("focal-sweep-fixed-f/{i}")),
                preset: focal_base + i,
                settings: SolveSettings {
                    refine_focal: false,
                    ..standard
                },
            });
        }
        for i in 0..options.noise_scales.len() {
            variants.push(Variant {
                label: label(method, &format!("noise-sweep/{i}")),
                preset: noise_base + i,
                settings: standard,
            });
        }
    }
    Plan {
        presets,
        variants,
        seed: options.seed,
        keep_predictions_for_images: keep_images,
    }
}

fn find<'a>(result: &'a PlanResult, label: &str) -> Option<&'a VariantResult> {
    result.variants.iter().find(|v| v.variant.label == label)
}

fn mean_row(v: &VariantResult, method: Method, label: &str) -> Option<SummaryRow> {
    v.mean_summary().map(|summary| SummaryRow {
        method,
        label: label.to_owned(),
        stage2: v.variant.settings.stage2_label(),
        summary,
    })
}

/// Whether two errors are equal within [`SAME_END_TOLERANCE`] (relative, or absolute near 0).
fn same_value(a: f64, b: f64) -> bool {
    (a - b).abs() <= SAME_END_TOLERANCE * a.abs().max(b.abs()).max(1.0)
}

/// Counts the objects whose joint refinements from the three initial focal lengths end at
/// the same solution (`runs` in the order GT, predicted, constant, objects in the same order).
fn joint_endpoints(method: Method, runs: [&VariantResult; 3]) -> JointEndpoints {
    let (mut solved, mut same_end) = (0, 0);
    for ((a, b), c) in runs[0]
        .objects
        .iter()
        .zip(&runs[1].objects)
        .zip(&runs[2].objects)
    {
        if a.failure.is_some() || b.failure.is_some() || c.failure.is_some() {
            continue;
        }
        solved += 1;
        let same = |x: &super::experiment::ObjectOutcome| {
            same_value(x.errors.focal, a.errors.focal) && same_value(x.errors.pose, a.errors.pose)
        };
        if same(b) && same(c) {
            same_end += 1;
        }
    }
    JointEndpoints {
        method,
        solved,
        same_end,
    }
}

/// Runs every experiment of the focal ablation.
pub fn run_focal_ablation(
    dataset: &SimDataset,
    preset: &NoisePreset,
    options: &AblationOptions,
) -> Result<AblationReport, SimulateError> {
    if options.methods.is_empty() {
        return Err(SimulateError::InvalidOption {
            name: "methods",
            reason: "at least one of LF and BB".to_owned(),
        });
    }
    for (name, values) in [
        ("focal sigmas", &options.focal_sigmas),
        ("noise scales", &options.noise_scales),
    ] {
        if let Some(v) = values.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return Err(SimulateError::InvalidOption {
                name: if name == "focal sigmas" {
                    "focal sigmas"
                } else {
                    "noise scales"
                },
                reason: format!("{v} is not a finite number >= 0"),
            });
        }
    }
    let keep_images = options.multi_groups * IMAGES_PER_GROUP;
    let plan = build_plan(preset, options, keep_images);
    let result = run_plan(dataset, &plan)?;
    let thresholds = curve_thresholds(options.curve_steps);
    let mut report = AblationReport {
        dataset: dataset.describe(),
        images: dataset.images.len(),
        objects_by_category: BTreeMap::new(),
        preset: preset.clone(),
        seed: options.seed,
        constant_f_mm: result.constant_f_mm,
        model_fallbacks: dataset.model_fallbacks.keys().cloned().collect(),
        main: Vec::new(),
        curves: Vec::new(),
        joint_endpoints: Vec::new(),
        pnp: Vec::new(),
        initial_refined: Vec::new(),
        multi: None,
        focal_sweep: Vec::new(),
        noise_sweep: Vec::new(),
    };
    for o in dataset.images.iter().flat_map(|i| &i.objects) {
        *report
            .objects_by_category
            .entry(o.category.name().to_owned())
            .or_default() += 1;
    }
    for &method in &options.methods {
        let missing = || SimulateError::BadPlan {
            detail: format!("a {} variant is missing from the results", method.name()),
        };
        let predicted = find(&result, &label(method, "init/Predicted")).ok_or_else(missing)?;
        report.main.push(MethodTable {
            method,
            stage2: predicted.variant.settings.stage2_label(),
            table: predicted.table(),
            missed: predicted.missed(),
            unsolved: predicted.unsolved(),
            median_initial_focal_error: predicted.median_initial_focal_error(),
        });
        for (role, refine_focal) in [("init", true), ("init-fixed-f", false)] {
            for focal_init in [
                FocalInit::GroundTruth,
                FocalInit::Predicted,
                FocalInit::Constant,
            ] {
                let v = find(&result, &label(method, &format!("{role}/{focal_init:?}")))
                    .ok_or_else(missing)?;
                let pose: Vec<f64> = v.objects.iter().map(|o| o.errors.pose).collect();
                let focal: Vec<f64> = v.objects.iter().map(|o| o.errors.focal).collect();
                report.curves.push(Curve {
                    method,
                    focal_init,
                    refine_focal,
                    stage2: v.variant.settings.stage2_label(),
                    points: v.acc_rt_curve(&thresholds),
                    med_err_rt: crate::metrics::median(&pose).unwrap_or(f64::NAN),
                    med_err_f: crate::metrics::median(&focal).unwrap_or(f64::NAN),
                });
            }
        }
        let joint_runs = [
            FocalInit::GroundTruth,
            FocalInit::Predicted,
            FocalInit::Constant,
        ]
        .map(|focal_init| find(&result, &label(method, &format!("init/{focal_init:?}"))));
        if let [Some(gt), Some(pred), Some(constant)] = joint_runs {
            report
                .joint_endpoints
                .push(joint_endpoints(method, [gt, pred, constant]));
        }
        for (role, name) in [
            ("init/Predicted", "standard"),
            ("ransac", "RANSAC"),
            ("cauchy", "Cauchy"),
        ] {
            let v = find(&result, &label(method, role)).ok_or_else(missing)?;
            report.pnp.extend(mean_row(v, method, name));
        }
        for (role, name) in [("initial", "initial"), ("init/Predicted", "refined")] {
            let v = find(&result, &label(method, role)).ok_or_else(missing)?;
            report.initial_refined.extend(mean_row(v, method, name));
        }
        for (role, refine_focal) in [("focal-sweep", true), ("focal-sweep-fixed-f", false)] {
            for (i, &level) in options.focal_sigmas.iter().enumerate() {
                let v =
                    find(&result, &label(method, &format!("{role}/{i}"))).ok_or_else(missing)?;
                if let Some(summary) = v.mean_summary() {
                    report.focal_sweep.push(SweepRow {
                        method,
                        refine_focal,
                        stage2: v.variant.settings.stage2_label(),
                        level,
                        median_initial_focal_error: v.median_initial_focal_error(),
                        summary,
                    });
                }
            }
        }
        for (i, &level) in options.noise_scales.iter().enumerate() {
            let v =
                find(&result, &label(method, &format!("noise-sweep/{i}"))).ok_or_else(missing)?;
            if let Some(summary) = v.mean_summary() {
                report.noise_sweep.push(SweepRow {
                    method,
                    refine_focal: true,
                    stage2: v.variant.settings.stage2_label(),
                    level,
                    median_initial_focal_error: v.median_initial_focal_error(),
                    summary,
                });
            }
        }
    }
    if options.multi_groups > 0 {
        let multi = run_multi(
            dataset,
            &result.kept,
            &options.methods,
            options.multi_groups,
            options.seed,
        );
        if multi.groups > 0 {
            report.multi = Some(multi);
        }
    }
    Ok(report)
}
