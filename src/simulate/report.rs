//! The focal ablation's report: Markdown with the paper's numbers beside the simulated ones,
//! CSV tables, and the PNG plots. Everything is formatted with fixed decimals from data in a
//! fixed order, so a report is the same bytes for the same dataset, preset and seed.

use std::fmt::Write as _;

use super::SimulateError;
use super::ablation::{AblationReport, SAME_END_TOLERANCE, SummaryRow, SweepRow};
use super::calibration::{self, Comparison, Margin};
use super::experiment::{FocalInit, Method};
use super::paper::{self, PaperRow};
use super::plot::{
    DEFAULT_PLOT_SIZE_PX, Figure, LinePlot, STYLES, Series, render_figure, render_png,
};
use crate::metrics::{
    PAPER_SCALE_MED_ERR_F, PAPER_SCALE_MED_ERR_P, PAPER_SCALE_MED_ERR_R, PAPER_SCALE_MED_ERR_RT,
    PAPER_SCALE_MED_ERR_T, SUMMARY_CSV_HEADER, Summary,
};

/// Thresholds at which the report tabulates the `Acc_Rt` curves.
const CURVE_TABLE_THRESHOLDS: [f64; 7] = [0.05, 0.1, 0.15, 0.2, 0.3, 0.5, 1.0];

/// The three initial focal lengths of Figure 6, in its order.
const FOCAL_INITS: [FocalInit; 3] = [
    FocalInit::GroundTruth,
    FocalInit::Predicted,
    FocalInit::Constant,
];

/// The header of the paper-style Markdown tables.
const METRIC_HEADER: &str = "Acc_D0.5 | MedErr_R | Acc_R(pi/6) | MedErr_t x10 | MedErr_Rt x10 | MedErr_f x10 | MedErr_P x100 | Acc_P0.1";

/// A value with `decimals` decimals, `inf` or `-` where it is not finite.
fn num(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else if v == f64::INFINITY {
        "inf".to_owned()
    } else {
        "-".to_owned()
    }
}

fn percent(v: f64) -> String {
    if v.is_finite() {
        format!("{:.1}%", 100.0 * v)
    } else {
        "-".to_owned()
    }
}

/// The paper-style cells of a summary (scaled as the paper prints them).
fn summary_cells(s: &Summary) -> String {
    format!(
        "{} | {} | {} | {} | {} | {} | {} | {}",
        s.acc_d_05.map_or_else(|| "-".to_owned(), percent),
        num(s.med_err_r_deg * PAPER_SCALE_MED_ERR_R, 2),
        percent(s.acc_r_pi6),
        num(s.med_err_t * PAPER_SCALE_MED_ERR_T, 2),
        num(s.med_err_rt * PAPER_SCALE_MED_ERR_RT, 2),
        num(s.med_err_f * PAPER_SCALE_MED_ERR_F, 2),
        num(s.med_err_p * PAPER_SCALE_MED_ERR_P, 2),
        percent(s.acc_p_01),
    )
}

fn paper_cells(r: &PaperRow) -> String {
    format!(
        "{} | {:.2} | {:.1}% | {:.2} | {:.2} | {:.2} | {:.2} | {:.1}%",
        r.acc_d_05
            .map_or_else(|| "-".to_owned(), |v| format!("{v:.1}%")),
        r.med_err_r_deg,
        r.acc_r_pi6,
        r.med_err_t_x10,
        r.med_err_rt_x10,
        r.med_err_f_x10,
        r.med_err_p_x100,
        r.acc_p_01
    )
}

/// How the refinement treated the focal length, for tables.
fn refinement_label(refine_focal: bool) -> &'static str {
    if refine_focal {
        "R, t, f"
    } else {
        "R, t (f held)"
    }
}

/// The file name of a method's `Acc_Rt` plot.
fn curve_plot_name(method: Method, refine_focal: bool) -> String {
    format!(
        "acc_rt_{}{}.png",
        method.name().to_lowercase(),
        if refine_focal { "" } else { "_fixed_f" }
    )
}

/// The paper's curve value at `threshold`, linearly interpolated.
fn paper_curve_at(method: Method, focal_init: FocalInit, threshold: f64) -> f64 {
    let curve = paper::figure6(method, focal_init);
    interpolate(&curve, threshold)
}

fn interpolate(curve: &[[f64; 2]], x: f64) -> f64 {
    for w in curve.windows(2) {
        let ([x0, y0], [x1, y1]) = (w[0], w[1]);
        if x >= x0 && x <= x1 {
            return if x1 > x0 {
                y0 + (y1 - y0) * (x - x0) / (x1 - x0)
            } else {
                y0
            };
        }
    }
    f64::NAN
}

/// The paper's Stage 2 (Sec. 3.2), for the rows that show its numbers.
const PAPER_STAGE2: &str = "EPnP at f pred + joint R, t, f refinement";

/// The Stage 2 of the paper's Table 4 initial rows.
const PAPER_INITIAL_STAGE2: &str = "EPnP at f pred, no refinement";

/// The Stage 2 of a multi-object row, by its mode.
fn multi_stage2(mode: &str) -> &'static str {
    if mode == "joint" {
        "EPnP per object at the image's f pred + one joint refinement of f and every R, t \
         (1 + 6N, squared)"
    } else {
        "EPnP at the image's f pred + joint R, t, f refinement per object (squared)"
    }
}

/// A comparison's margin, in words.
fn margin_cell(c: &Comparison) -> String {
    match c.margin {
        Margin::Absolute(m) => format!("±{m}"),
        Margin::Relative(m) => format!("±{:.0}%", 100.0 * m),
        Margin::Improves { lower_is_better } => {
            (if lower_is_better { "< 0" } else { "> 0" }).to_owned()
        }
    }
}

/// The calibration section: every number compared with the paper's, with the Stage 2 that
/// produced it, then the findings.
fn calibration_section(w: &mut String, report: &AblationReport) {
    let rows = calibration::comparisons(report);
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(w, "## Calibration against the paper\n");
    let _ = writeln!(
        w,
        "Each simulated number beside the paper's, in the paper's printed units, with the Stage 2 \
         that produced it (the paper's own numbers come from its Stage 2: EPnP at the predicted \
         focal length, in Figure 6 at the curve's initial one, then the joint R, t, f \
         refinement; its Table 4 initial rows from EPnP alone). Margins: accuracies ±{} points, median errors ±{:.0}% of the paper's value, \
         Figure 6 ±{} points, differences between PnP strategies ±{}; a change from initial to \
         refined must improve the metric (`< 0` for an error, `> 0` for an accuracy), as the \
         paper's all do.\n",
        calibration::ACCURACY_MARGIN_POINTS,
        100.0 * calibration::MEDIAN_MARGIN_REL,
        calibration::FIGURE6_MARGIN_POINTS,
        calibration::STRATEGY_MARGIN
    );
    let _ = writeln!(
        w,
        "| Experiment | Method | Quantity | Stage 2 | simulated | paper | difference | margin | holds |"
    );
    let _ = writeln!(w, "|---|---|---|---|---:|---:|---:|---|---|");
    for c in &rows {
        let _ = writeln!(
            w,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            c.experiment,
            c.method.name(),
            c.quantity,
            c.stage2,
            num(c.simulated, 2),
            num(c.paper, 2),
            num(c.difference(), 2),
            margin_cell(c),
            if c.holds() { "yes" } else { "no" }
        );
    }
    let held = rows.iter().filter(|c| c.holds()).count();
    let _ = writeln!(w, "\n{held} of {} comparisons hold.\n", rows.len());
    for method in Method::ALL {
        let ordering = |refine_focal| {
            calibration::figure6_ordering(report, method, refine_focal)
                .map(|holds| if holds { "holds" } else { "does not hold" })
        };
        if let (Some(joint), Some(held_f)) = (ordering(true), ordering(false)) {
            let _ = writeln!(
                w,
                "- {}: Figure 6's ordering (f GT > f pred > f constant at Acc_Rt({})) {joint} \
                 under the joint R, t, f refinement (the paper's Stage 2) and {held_f} with f held \
                 at its initial value.",
                method.name(),
                calibration::FIGURE6_THRESHOLD
            );
        }
        if let Some(e) = report.joint_endpoints.iter().find(|e| e.method == method) {
            let verdict = if e.solved > 0 && e.same_end * 20 >= e.solved * 19 {
                ": the joint refinement converges to the minimum that the correspondences alone \
                 set, whatever focal length it started from, so its three Figure 6 curves \
                 coincide"
            } else {
                ""
            };
            let _ = writeln!(
                w,
                "- {}: of {} objects solved from all three initial focal lengths, {} end at the \
                 same solution under the joint refinement (focal and pose errors equal within \
                 {SAME_END_TOLERANCE:e}){verdict}.",
                method.name(),
                e.solved,
                e.same_end
            );
        }
    }
    let _ = writeln!(w);
}

/// The Markdown report; `files` are the names of the data files and plots written beside it.
pub fn markdown(report: &AblationReport, files: &[String]) -> String {
    let mut out = String::new();
    let w = &mut out;
    let _ = writeln!(
        w,
        "# Focal-length ablation on simulated Stage-1 predictions\n"
    );
    let categories: Vec<String> = report
        .objects_by_category
        .iter()
        .map(|(c, n)| format!("{c} {n}"))
        .collect();
    let _ = writeln!(
        w,
        "Dataset `{}`: {} images; objects: {}. Noise preset `{}` (seed {}): {}\n",
        report.dataset,
        report.images,
        categories.join(", "),
        report.preset.name,
        report.seed,
        report.preset.description.trim()
    );
    let _ = writeln!(
        w,
        "Metrics are the paper's (GP2C, Sec. 4) with its scale factors: `MedErr_R` in degrees, \
         `MedErr_t`, `MedErr_Rt`, `MedErr_f` times 10, `MedErr_P` times 100. Missed or unsolvable \
         objects count as failures in every accuracy and as infinite errors in every median. The \
         paper's numbers are its Pix3D results (Table 1, Table 3, supplementary Table 4, Figure 6); \
         the simulated ones come from this dataset's ground truth and the preset's noise, not from a \
         network.\n"
    );
    if !report.model_fallbacks.is_empty() {
        let _ = writeln!(
            w,
            "Scored with their 8 box corners (model file missing or empty): {}.\n",
            report.model_fallbacks.join(", ")
        );
    }

    calibration_section(w, report);

    let _ = writeln!(
        w,
        "## Simulated results beside the paper's Pix3D numbers (Table 1)\n"
    );
    for m in &report.main {
        let _ = writeln!(w, "### {}\n", m.method.name());
        let _ = writeln!(w, "Stage 2: {}.\n", m.stage2);
        let _ = writeln!(w, "| Class | Source | N | {METRIC_HEADER} |");
        let _ = writeln!(w, "|---|---|---:|{}", "---:|".repeat(8));
        let paper_rows = paper::table1(m.method);
        for row in &m.table.rows {
            let _ = writeln!(
                w,
                "| {} | simulated | {} | {} |",
                row.label,
                row.summary.count,
                summary_cells(&row.summary)
            );
            if let Some(p) = paper_rows.iter().find(|p| p.class == row.label) {
                let _ = writeln!(w, "| {} | paper | | {} |", row.label, paper_cells(p));
            }
        }
        let paper_initial_f = paper::table4(m.method)[0].med_err_f_x10;
        let _ = writeln!(
            w,
            "\nMissed: {}; detected but not solved: {}; initial (predicted) `MedErr_f` x10: {} \
             (paper, initial: {:.2}).\n",
            m.missed,
            m.unsolved,
            num(m.median_initial_focal_error * PAPER_SCALE_MED_ERR_F, 2),
            paper_initial_f
        );
    }

    let _ = writeln!(w, "## Initial focal length (Figure 6)\n");
    let _ = writeln!(
        w,
        "`Acc_Rt(threshold)` over all objects, with Stage 2 started from the ground-truth focal \
         length, the prediction, or the constant {} mm (the dataset's median), then refining R, t \
         and f jointly (the paper's Stage 2) or R and t with f held at its initial value. Paper \
         values are read from its Figure 6 data, interpolated.\n",
        num(report.constant_f_mm, 2)
    );
    for &method in &Method::ALL {
        let curves: Vec<_> = report
            .curves
            .iter()
            .filter(|c| c.method == method)
            .collect();
        if curves.is_empty() {
            continue;
        }
        let _ = writeln!(w, "### {}\n", method.name());
        let header: Vec<String> = CURVE_TABLE_THRESHOLDS
            .iter()
            .map(|t| format!("{t:.2}"))
            .collect();
        let _ = writeln!(
            w,
            "| Initial f | Stage 2 | MedErr_Rt x10 | MedErr_f x10 | {} |",
            header.join(" | ")
        );
        let _ = writeln!(w, "|---|---|---:|---:|{}", "---:|".repeat(header.len()));
        for focal_init in FOCAL_INITS {
            for c in curves.iter().filter(|c| c.focal_init == focal_init) {
                let cells: Vec<String> = CURVE_TABLE_THRESHOLDS
                    .iter()
                    .map(|&t| percent(interpolate(&c.points, t)))
                    .collect();
                let _ = writeln!(
                    w,
                    "| {} | {} | {} | {} | {} |",
                    focal_init.label(),
                    c.stage2,
                    num(c.med_err_rt * PAPER_SCALE_MED_ERR_RT, 2),
                    num(c.med_err_f * PAPER_SCALE_MED_ERR_F, 2),
                    cells.join(" | ")
                );
            }
            let cells: Vec<String> = CURVE_TABLE_THRESHOLDS
                .iter()
                .map(|&t| percent(paper_curve_at(method, focal_init, t)))
                .collect();
            let _ = writeln!(
                w,
                "| {} | paper (EPnP at {} + joint R, t, f refinement) | | | {} |",
                focal_init.label(),
                focal_init.label(),
                cells.join(" | ")
            );
        }
        let _ = writeln!(w);
        for refine_focal in [true, false] {
            let plot = curve_plot_name(method, refine_focal);
            if files.contains(&plot) {
                let _ = writeln!(
                    w,
                    "![Acc_Rt, {}, {}]({plot})",
                    method.name(),
                    refinement_label(refine_focal)
                );
            }
        }
        let _ = writeln!(w);
    }

    let _ = writeln!(w, "## PnP strategies (Table 3)\n");
    let _ = writeln!(
        w,
        "Standard: squared loss; RANSAC: as `synth solve --ransac` (docs/solver.md), then the \
         joint refinement on the inliers; Cauchy: the loss `ln(1 + r^2)` (scale 1 px). The \
         Stage 2 column says which produced each row.\n"
    );
    let _ = writeln!(
        w,
        "| Method | PnP | Stage 2 | MedErr_P x100 | Acc_P0.1 | paper MedErr_P x100 | paper Acc_P0.1 |"
    );
    let _ = writeln!(w, "|---|---|---|---:|---:|---:|---:|");
    for r in &report.pnp {
        let paper = paper::table3(r.method)
            .into_iter()
            .find(|(name, _, _)| *name == r.label);
        let _ = writeln!(
            w,
            "| {} | {} | {} | {} | {} | {} | {} |",
            r.method.name(),
            r.label,
            r.stage2,
            num(r.summary.med_err_p * PAPER_SCALE_MED_ERR_P, 2),
            percent(r.summary.acc_p_01),
            paper.map_or_else(|| "-".to_owned(), |p| format!("{:.2}", p.1)),
            paper.map_or_else(|| "-".to_owned(), |p| format!("{:.1}%", p.2)),
        );
    }
    let _ = writeln!(w);

    let _ = writeln!(w, "## Initial against refined (Table 4)\n");
    let _ = writeln!(w, "| Method | Stage | Source | Stage 2 | {METRIC_HEADER} |");
    let _ = writeln!(w, "|---|---|---|---|{}", "---:|".repeat(8));
    for r in &report.initial_refined {
        let _ = writeln!(
            w,
            "| {} | {} | simulated | {} | {} |",
            r.method.name(),
            r.label,
            r.stage2,
            summary_cells(&r.summary)
        );
        if let Some(p) = paper::table4(r.method).iter().find(|p| p.class == r.label) {
            let _ = writeln!(
                w,
                "| {} | {} | paper | {} | {} |",
                r.method.name(),
                r.label,
                if r.label == "initial" {
                    PAPER_INITIAL_STAGE2
                } else {
                    PAPER_STAGE2
                },
                paper_cells(p)
            );
        }
    }
    let _ = writeln!(w);

    let _ = writeln!(w, "## Joint multi-object refinement (not in the paper)\n");
    match &report.multi {
        Some(multi) => {
            let _ = writeln!(
                w,
                "{} simulated images of 2 to 4 objects ({} objects) under one camera each: every \
                 member keeps its rotation and the ray through its centre and moves along it so \
                 that it keeps its apparent size; its Stage-1 prediction is replayed under that \
                 camera. Per-object: each object refined alone from the image's predicted focal \
                 length (each ends with its own f). Joint: one shared focal length, `1 + 6N` \
                 parameters.\n",
                multi.groups, multi.objects
            );
            let _ = writeln!(w, "| Method | Refinement | Stage 2 | N | {METRIC_HEADER} |");
            let _ = writeln!(w, "|---|---|---|---:|{}", "---:|".repeat(8));
            for r in &multi.rows {
                let _ = writeln!(
                    w,
                    "| {} | {} | {} | {} | {} |",
                    r.method.name(),
                    r.mode,
                    multi_stage2(r.mode),
                    r.summary.count,
                    summary_cells(&r.summary)
                );
            }
        }
        None => {
            let _ = writeln!(w, "Not run (no groups of two or more detected objects).");
        }
    }
    let _ = writeln!(w);

    sweep_section(
        w,
        "Sweep: focal-prediction error",
        "The preset with `focal.log_sigma` set to each level (bias kept), everything else fixed; \
         the same noise draws at every level. Stage 2 refines R, t and f, or R and t with f held \
         at the prediction.",
        "log_sigma",
        &report.focal_sweep,
        files,
        "sweep_focal.png",
    );
    sweep_section(
        w,
        "Sweep: correspondence noise",
        "Every correspondence error of the preset (viewpoint, perspective, box corners, \
         dimensions, location-field errors, corrupted-region offsets) times a factor; the focal \
         prediction, detection and the probabilities of corruption and confusion fixed. Stage 2 \
         refines R, t and f.",
        "factor",
        &report.noise_sweep,
        files,
        "sweep_noise.png",
    );

    let _ = writeln!(w, "## The noise preset\n");
    let _ = writeln!(w, "```toml\n{}```\n", report.preset.to_toml_string());
    if !files.is_empty() {
        let _ = writeln!(w, "## Files\n");
        for f in files {
            let _ = writeln!(w, "- `{f}`");
        }
    }
    out
}

fn sweep_section(
    w: &mut String,
    title: &str,
    explanation: &str,
    level_name: &str,
    rows: &[SweepRow],
    files: &[String],
    plot: &str,
) {
    let _ = writeln!(w, "## {title}\n");
    let _ = writeln!(w, "{explanation}\n");
    let _ = writeln!(
        w,
        "| Method | Stage 2 | {level_name} | initial MedErr_f x10 | {METRIC_HEADER} |"
    );
    let _ = writeln!(w, "|---|---|---:|---:|{}", "---:|".repeat(8));
    for r in rows {
        let _ = writeln!(
            w,
            "| {} | {} | {} | {} | {} |",
            r.method.name(),
            r.stage2,
            num(r.level, 3),
            num(r.median_initial_focal_error * PAPER_SCALE_MED_ERR_F, 2),
            summary_cells(&r.summary)
        );
    }
    if files.iter().any(|f| f == plot) {
        let _ = writeln!(w, "\n![{title}]({plot})");
    }
    let _ = writeln!(w);
}

fn rows_csv(rows: &[SummaryRow]) -> String {
    let mut out = format!("method,label,{SUMMARY_CSV_HEADER}\n");
    for r in rows {
        let _ = writeln!(
            out,
            "{},{},{}",
            r.method.name(),
            r.label,
            r.summary.csv_fields()
        );
    }
    out
}

fn sweep_csv(level_name: &str, rows: &[SweepRow]) -> String {
    let mut out = format!(
        "method,refine_focal,{level_name},median_initial_focal_error,{SUMMARY_CSV_HEADER}\n"
    );
    for r in rows {
        let _ = writeln!(
            out,
            "{},{},{},{},{}",
            r.method.name(),
            r.refine_focal,
            r.level,
            r.median_initial_focal_error,
            r.summary.csv_fields()
        );
    }
    out
}

/// The CSV files: `(file name, contents)`, unscaled values (fractions, degrees).
pub fn csv_files(report: &AblationReport) -> Vec<(String, String)> {
    let mut files = Vec::new();
    for m in &report.main {
        files.push((
            format!("table_{}.csv", m.method.name().to_lowercase()),
            m.table.to_csv(),
        ));
    }
    let mut curves = String::from("method,focal_init,refine_focal,threshold,acc_rt,paper_acc_rt\n");
    for c in &report.curves {
        for [t, acc] in &c.points {
            let _ = writeln!(
                curves,
                "{},{},{},{t},{acc},{}",
                c.method.name(),
                c.focal_init.label(),
                c.refine_focal,
                paper_curve_at(c.method, c.focal_init, *t)
            );
        }
    }
    files.push(("acc_rt_curves.csv".to_owned(), curves));
    files.push(("pnp.csv".to_owned(), rows_csv(&report.pnp)));
    files.push((
        "initial_refined.csv".to_owned(),
        rows_csv(&report.initial_refined),
    ));
    if let Some(multi) = &report.multi {
        let mut out = format!("method,refinement,{SUMMARY_CSV_HEADER}\n");
        for r in &multi.rows {
            let _ = writeln!(
                out,
                "{},{},{}",
                r.method.name(),
                r.mode,
                r.summary.csv_fields()
            );
        }
        files.push(("multi_object.csv".to_owned(), out));
    }
    files.push((
        "sweep_focal.csv".to_owned(),
        sweep_csv("log_sigma", &report.focal_sweep),
    ));
    files.push((
        "sweep_noise.csv".to_owned(),
        sweep_csv("factor", &report.noise_sweep),
    ));
    files
}

/// The y range `[0, max * 1.05]` of finite values, at least `[0, floor]`: room above the
/// highest line, which the axis then rounds up to a tick.
fn y_range(values: impl IntoIterator<Item = f64>, floor: f64) -> (f64, f64) {
    let max = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(floor, f64::max);
    (0.0, max * 1.05)
}

/// One metric of a summary, scaled as the tables print it.
type SummaryMetric = fn(&Summary) -> f64;

/// Size of the sweep figures (four panels and the legend).
const SWEEP_PLOT_SIZE_PX: (u32, u32) = (1100, 760);

/// The sweep figure: one panel per metric, each scaled as the tables print it, with a line per
/// method and refinement.
fn sweep_plot(title: &str, x_label: &str, rows: &[SweepRow]) -> Option<Figure> {
    if rows.is_empty() {
        return None;
    }
    let metrics: [(&str, SummaryMetric, Option<f64>); 4] = [
        (
            "MedErr_t x10",
            |s| s.med_err_t * PAPER_SCALE_MED_ERR_T,
            None,
        ),
        (
            "MedErr_Rt x10",
            |s| s.med_err_rt * PAPER_SCALE_MED_ERR_RT,
            None,
        ),
        (
            "MedErr_f x10",
            |s| s.med_err_f * PAPER_SCALE_MED_ERR_F,
            None,
        ),
        ("Acc_P0.1 [%]", |s| 100.0 * s.acc_p_01, Some(100.0)),
    ];
    let x_max = rows.iter().map(|r| r.level).fold(0.0, f64::max);
    let mut panels = Vec::new();
    for (name, f, fixed_max) in metrics {
        let mut series = Vec::new();
        for (mi, &method) in Method::ALL.iter().enumerate() {
            for (ri, refine_focal) in [true, false].into_iter().enumerate() {
                let points: Vec<[f64; 2]> = rows
                    .iter()
                    .filter(|r| r.method == method && r.refine_focal == refine_focal)
                    .map(|r| [r.level, f(&r.summary)])
                    .collect();
                if points.is_empty() {
                    continue;
                }
                series.push(Series {
                    label: format!(
                        "Ours-{}, refining {}",
                        method.name(),
                        refinement_label(refine_focal)
                    ),
                    points,
                    // Solid, dashed, dotted, dash-dotted in turn.
                    style: STYLES[[0, 1, 2, 9][2 * mi + ri]],
                });
            }
        }
        let y = fixed_max.map_or_else(
            || {
                y_range(
                    series.iter().flat_map(|s| s.points.iter().map(|p| p[1])),
                    0.1,
                )
            },
            |max| (0.0, max),
        );
        panels.push(LinePlot {
            title: String::new(),
            x_label: x_label.to_owned(),
            y_label: name.to_owned(),
            x_range: (0.0, if x_max > 0.0 { x_max } else { 1.0 }),
            y_range: y,
            series,
        });
    }
    Some(Figure {
        title: title.to_owned(),
        panels,
        columns: 2,
    })
}

/// The PNG plots: `(file name, bytes)`.
pub fn plot_files(report: &AblationReport) -> Result<Vec<(String, Vec<u8>)>, SimulateError> {
    let mut files = Vec::new();
    for &method in &Method::ALL {
        for refine_focal in [true, false] {
            let curves: Vec<_> = report
                .curves
                .iter()
                .filter(|c| c.method == method && c.refine_focal == refine_focal)
                .collect();
            if curves.is_empty() {
                continue;
            }
            // Accuracies in percent, as the tables print them. The simulated curves are solid,
            // dashed and dotted (they may coincide); the paper's dash-dotted in a darker shade
            // of the same hue.
            let percent_points =
                |points: &[[f64; 2]]| points.iter().map(|p| [p[0], 100.0 * p[1]]).collect();
            let mut series = Vec::new();
            for (k, focal_init) in FOCAL_INITS.iter().enumerate() {
                if let Some(c) = curves.iter().find(|c| c.focal_init == *focal_init) {
                    series.push(Series {
                        label: format!("{} (simulated)", focal_init.label()),
                        points: percent_points(&c.points),
                        style: STYLES[k],
                    });
                }
            }
            for (k, focal_init) in FOCAL_INITS.iter().enumerate() {
                series.push(Series {
                    label: format!("{} (paper)", focal_init.label()),
                    points: percent_points(&paper::figure6(method, *focal_init)),
                    style: STYLES[k + 3],
                });
            }
            let plot = LinePlot {
                title: format!(
                    "Ours-{}: Acc_Rt by initial f, refining {}",
                    method.name(),
                    refinement_label(refine_focal)
                ),
                x_label: "threshold on e_Rt".to_owned(),
                y_label: "Acc_Rt [%]".to_owned(),
                x_range: (0.0, 1.0),
                y_range: (0.0, 100.0),
                series,
            };
            files.push((
                curve_plot_name(method, refine_focal),
                render_png(&plot, DEFAULT_PLOT_SIZE_PX)?,
            ));
        }
    }
    if let Some(figure) = sweep_plot(
        "Metrics against the focal spread",
        "focal log_sigma",
        &report.focal_sweep,
    ) {
        files.push((
            "sweep_focal.png".to_owned(),
            render_figure(&figure, SWEEP_PLOT_SIZE_PX)?,
        ));
    }
    if let Some(figure) = sweep_plot(
        "Metrics against correspondence noise",
        "noise factor",
        &report.noise_sweep,
    ) {
        files.push((
            "sweep_noise.png".to_owned(),
            render_figure(&figure, SWEEP_PLOT_SIZE_PX)?,
        ));
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_and_formatting() {
        let curve = [[0.0, 0.0], [0.5, 1.0], [1.0, 1.0]];
        assert!((interpolate(&curve, 0.25) - 0.5).abs() < 1e-12);
        assert!(interpolate(&curve, 2.0).is_nan());
        assert_eq!(num(f64::INFINITY, 2), "inf");
        assert_eq!(num(0.125, 2), "0.12");
        assert_eq!(percent(0.5), "50.0%");
        // The paper's own curve at its own thresholds is its value.
        let v = paper_curve_at(Method::Lf, FocalInit::Predicted, 0.15);
        assert!((v - 0.5571).abs() < 1e-12);
    }
}
