//! The calibration of a noise preset against the paper: every published Pix3D number that the
//! focal ablation reproduces (Table 1's mean rows, Table 3, Table 4, Figure 6 at
//! `Acc_Rt(0.1)`), the simulated value beside it in the paper's printed units, the difference,
//! the Stage 2 that produced it, and whether it lies within the calibration margin; and the
//! qualitative claims (refinement improves each metric, Figure 6's ordering, whether the joint
//! refinement's end depends on where it started).
//!
//! Kept apart from `report.rs`, which only formats: the same comparisons are what the
//! calibration test checks.

use serde::Serialize;

use super::ablation::{AblationReport, SummaryRow};
use super::experiment::{FocalInit, Method};
use super::paper::{self, PaperRow};
use crate::metrics::{
    PAPER_SCALE_MED_ERR_F, PAPER_SCALE_MED_ERR_P, PAPER_SCALE_MED_ERR_R, PAPER_SCALE_MED_ERR_RT,
    PAPER_SCALE_MED_ERR_T, Summary,
};

/// Margin of an accuracy against the paper's, in percentage points (Tables 1, 3 and 4).
pub const ACCURACY_MARGIN_POINTS: f64 = 3.0;

/// Margin of a median error against the paper's, relative to the paper's value.
pub const MEDIAN_MARGIN_REL: f64 = 0.10;

/// Margin of a Figure 6 `Acc_Rt` value against the paper's curve, in percentage points.
pub const FIGURE6_MARGIN_POINTS: f64 = 5.0;

/// Margin of a difference between PnP strategies (Table 3) against the paper's difference:
/// percentage points for `Acc_P0.1`, printed units (x100) for `MedErr_P`.
pub const STRATEGY_MARGIN: f64 = 1.5;

/// The threshold at which Figure 6 is compared.
pub const FIGURE6_THRESHOLD: f64 = 0.1;

/// How a comparison is judged.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "value")]
pub enum Margin {
    /// `|simulated - paper| <= value` in printed units.
    Absolute(f64),
    /// `|simulated - paper| <= value * |paper|`.
    Relative(f64),
    /// A change (refined minus initial) that must improve the metric as the paper's does:
    /// negative for a median error, positive for an accuracy.
    Improves {
        /// Whether lower values are better (median errors).
        lower_is_better: bool,
    },
}

/// One number of the paper beside its simulated counterpart.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// `Table 1`, `Table 3`, `Table 4` or `Figure 6`.
    pub experiment: &'static str,
    /// The method.
    pub method: Method,
    /// What is compared, e.g. `mean MedErr_f x10` or `refined - initial Acc_P0.1`.
    pub quantity: String,
    /// The Stage 2 that produced the simulated value, in words.
    pub stage2: String,
    /// The simulated value, in the paper's printed units.
    pub simulated: f64,
    /// The paper's value.
    pub paper: f64,
    /// How it is judged.
    pub margin: Margin,
}

impl Comparison {
    /// `simulated - paper`.
    pub fn difference(&self) -> f64 {
        self.simulated - self.paper
    }

    /// Whether the simulated value lies within the margin (a non-finite one never does).
    pub fn holds(&self) -> bool {
        if !self.simulated.is_finite() {
            return false;
        }
        match self.margin {
            Margin::Absolute(m) => self.difference().abs() <= m,
            Margin::Relative(m) => self.difference().abs() <= m * self.paper.abs(),
            Margin::Improves { lower_is_better } => {
                if lower_is_better {
                    self.simulated < 0.0
                } else {
                    self.simulated > 0.0
                }
            }
        }
    }
}

/// One of the paper's metrics in its printed units.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Metric {
    AccD,
    MedErrR,
    AccR,
    MedErrT,
    MedErrRt,
    MedErrF,
    MedErrP,
    AccP,
}

impl Metric {
    const ALL: [Metric; 8] = [
        Metric::AccD,
        Metric::MedErrR,
        Metric::AccR,
        Metric::MedErrT,
        Metric::MedErrRt,
        Metric::MedErrF,
        Metric::MedErrP,
        Metric::AccP,
    ];

    fn name(self) -> &'static str {
        match self {
            Metric::AccD => "Acc_D0.5",
            Metric::MedErrR => "MedErr_R",
            Metric::AccR => "Acc_R(pi/6)",
            Metric::MedErrT => "MedErr_t x10",
            Metric::MedErrRt => "MedErr_Rt x10",
            Metric::MedErrF => "MedErr_f x10",
            Metric::MedErrP => "MedErr_P x100",
            Metric::AccP => "Acc_P0.1",
        }
    }

    fn is_accuracy(self) -> bool {
        matches!(self, Metric::AccD | Metric::AccR | Metric::AccP)
    }

    /// The simulated value in printed units (accuracies in percent).
    fn simulated(self, s: &Summary) -> Option<f64> {
        Some(match self {
            Metric::AccD => 100.0 * s.acc_d_05?,
            Metric::MedErrR => s.med_err_r_deg * PAPER_SCALE_MED_ERR_R,
            Metric::AccR => 100.0 * s.acc_r_pi6,
            Metric::MedErrT => s.med_err_t * PAPER_SCALE_MED_ERR_T,
            Metric::MedErrRt => s.med_err_rt * PAPER_SCALE_MED_ERR_RT,
            Metric::MedErrF => s.med_err_f * PAPER_SCALE_MED_ERR_F,
            Metric::MedErrP => s.med_err_p * PAPER_SCALE_MED_ERR_P,
            Metric::AccP => 100.0 * s.acc_p_01,
        })
    }

    fn paper(self, r: &PaperRow) -> Option<f64> {
        Some(match self {
            Metric::AccD => r.acc_d_05?,
            Metric::MedErrR => r.med_err_r_deg,
            Metric::AccR => r.acc_r_pi6,
            Metric::MedErrT => r.med_err_t_x10,
            Metric::MedErrRt => r.med_err_rt_x10,
            Metric::MedErrF => r.med_err_f_x10,
            Metric::MedErrP => r.med_err_p_x100,
            Metric::AccP => r.acc_p_01,
        })
    }

    fn margin(self) -> Margin {
        if self.is_accuracy() {
            Margin::Absolute(ACCURACY_MARGIN_POINTS)
        } else {
            Margin::Relative(MEDIAN_MARGIN_REL)
        }
    }
}

/// Every metric of a simulated row beside a paper row.
fn metric_rows(
    out: &mut Vec<Comparison>,
    experiment: &'static str,
    method: Method,
    prefix: &str,
    stage2: &str,
    simulated: &Summary,
    paper_row: &PaperRow,
) {
    for metric in Metric::ALL {
        let (Some(sim), Some(pap)) = (metric.simulated(simulated), metric.paper(paper_row)) else {
            continue;
        };
        out.push(Comparison {
            experiment,
            method,
            quantity: format!("{prefix} {}", metric.name()),
            stage2: stage2.to_owned(),
            simulated: sim,
            paper: pap,
            margin: metric.margin(),
        });
    }
}

fn find_row<'a>(rows: &'a [SummaryRow], method: Method, label: &str) -> Option<&'a SummaryRow> {
    rows.iter().find(|r| r.method == method && r.label == label)
}

/// Table 3: each strategy's `MedErr_P` and `Acc_P0.1`, and its difference to standard.
fn table3_rows(out: &mut Vec<Comparison>, report: &AblationReport, method: Method) {
    let paper_rows = paper::table3(method);
    let Some(standard) = find_row(&report.pnp, method, paper_rows[0].0) else {
        return;
    };
    let p_of = |s: &Summary| s.med_err_p * PAPER_SCALE_MED_ERR_P;
    let acc_of = |s: &Summary| 100.0 * s.acc_p_01;
    for (name, paper_p, paper_acc) in paper_rows {
        let Some(row) = find_row(&report.pnp, method, name) else {
            continue;
        };
        for (metric, sim, pap) in [
            (Metric::MedErrP, p_of(&row.summary), paper_p),
            (Metric::AccP, acc_of(&row.summary), paper_acc),
        ] {
            out.push(Comparison {
                experiment: "Table 3",
                method,
                quantity: format!("{name} {}", metric.name()),
                stage2: row.stage2.clone(),
                simulated: sim,
                paper: pap,
                margin: metric.margin(),
            });
        }
        if name == paper_rows[0].0 {
            continue;
        }
        let (standard_p, standard_acc) = (paper_rows[0].1, paper_rows[0].2);
        for (metric, sim, pap) in [
            (
                Metric::MedErrP,
                p_of(&row.summary) - p_of(&standard.summary),
                paper_p - standard_p,
            ),
            (
                Metric::AccP,
                acc_of(&row.summary) - acc_of(&standard.summary),
                paper_acc - standard_acc,
            ),
        ] {
            out.push(Comparison {
                experiment: "Table 3",
                method,
                quantity: format!("{name} - standard {}", metric.name()),
                stage2: format!("{} minus {}", row.stage2, standard.stage2),
                simulated: sim,
                paper: pap,
                margin: Margin::Absolute(STRATEGY_MARGIN),
            });
        }
    }
}

/// Table 4: the initial and refined rows, and each metric's change (which must improve).
fn table4_rows(out: &mut Vec<Comparison>, report: &AblationReport, method: Method) {
    let [paper_initial, paper_refined] = paper::table4(method);
    let (Some(initial), Some(refined)) = (
        find_row(&report.initial_refined, method, "initial"),
        find_row(&report.initial_refined, method, "refined"),
    ) else {
        return;
    };
    metric_rows(
        out,
        "Table 4",
        method,
        "initial",
        &initial.stage2,
        &initial.summary,
        &paper_initial,
    );
    metric_rows(
        out,
        "Table 4",
        method,
        "refined",
        &refined.stage2,
        &refined.summary,
        &paper_refined,
    );
    for metric in Metric::ALL {
        let (Some(si), Some(sr), Some(pi), Some(pr)) = (
            metric.simulated(&initial.summary),
            metric.simulated(&refined.summary),
            metric.paper(&paper_initial),
            metric.paper(&paper_refined),
        ) else {
            continue;
        };
        out.push(Comparison {
            experiment: "Table 4",
            method,
            quantity: format!("refined - initial {}", metric.name()),
            stage2: format!("{} minus {}", refined.stage2, initial.stage2),
            simulated: sr - si,
            paper: pr - pi,
            margin: Margin::Improves {
                lower_is_better: !metric.is_accuracy(),
            },
        });
    }
}

/// The three initial focal lengths of Figure 6, in its order.
const FOCAL_INITS: [FocalInit; 3] = [
    FocalInit::GroundTruth,
    FocalInit::Predicted,
    FocalInit::Constant,
];

/// `Acc_Rt(FIGURE6_THRESHOLD)` of a curve in percent, linearly interpolated.
fn acc_rt_at(points: &[[f64; 2]]) -> f64 {
    for w in points.windows(2) {
        let ([x0, y0], [x1, y1]) = (w[0], w[1]);
        if (x0..=x1).contains(&FIGURE6_THRESHOLD) {
            let y = if x1 > x0 {
                y0 + (y1 - y0) * (FIGURE6_THRESHOLD - x0) / (x1 - x0)
            } else {
                y0
            };
            return 100.0 * y;
        }
    }
    f64::NAN
}

/// Figure 6: `Acc_Rt(0.1)` per initial focal length, under the joint refinement (the paper's
/// Stage 2) and with f held, against the paper's curve.
fn figure6_rows(out: &mut Vec<Comparison>, report: &AblationReport, method: Method) {
    for refine_focal in [true, false] {
        for focal_init in FOCAL_INITS {
            let Some(curve) = report.curves.iter().find(|c| {
                c.method == method && c.focal_init == focal_init && c.refine_focal == refine_focal
            }) else {
                continue;
            };
            out.push(Comparison {
                experiment: "Figure 6",
                method,
                quantity: format!("{} Acc_Rt({FIGURE6_THRESHOLD})", focal_init.label()),
                stage2: curve.stage2.clone(),
                simulated: acc_rt_at(&curve.points),
                paper: acc_rt_at(&paper::figure6(method, focal_init)),
                margin: Margin::Absolute(FIGURE6_MARGIN_POINTS),
            });
        }
    }
}

/// Every comparison of the report with the paper, per method: Table 1, Table 3, Table 4,
/// Figure 6.
pub fn comparisons(report: &AblationReport) -> Vec<Comparison> {
    let mut out = Vec::new();
    for m in &report.main {
        let method = m.method;
        if let (Some(mean), Some(paper_mean)) = (m.table.rows.last(), paper::table1(method).last())
        {
            metric_rows(
                &mut out,
                "Table 1",
                method,
                "mean",
                &m.stage2,
                &mean.summary,
                paper_mean,
            );
        }
        table3_rows(&mut out, report, method);
        table4_rows(&mut out, report, method);
        figure6_rows(&mut out, report, method);
    }
    out
}

/// Whether Figure 6's ordering (f GT above f pred above f constant at `Acc_Rt(0.1)`) holds for
/// a method's curves of one Stage 2; `None` when a curve is missing.
pub fn figure6_ordering(
    report: &AblationReport,
    method: Method,
    refine_focal: bool,
) -> Option<bool> {
    let at = |focal_init: FocalInit| {
        report
            .curves
            .iter()
            .find(|c| {
                c.method == method && c.focal_init == focal_init && c.refine_focal == refine_focal
            })
            .map(|c| acc_rt_at(&c.points))
    };
    let (gt, pred, constant) = (
        at(FocalInit::GroundTruth)?,
        at(FocalInit::Predicted)?,
        at(FocalInit::Constant)?,
    );
    Some(gt > pred && pred > constant)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn margins_judge_as_documented() {
        let c = |simulated: f64, paper: f64, margin: Margin| Comparison {
            experiment: "Table 1",
            method: Method::Lf,
            quantity: String::new(),
            stage2: String::new(),
            simulated,
            paper,
            margin,
        };
        assert!(c(88.0, 85.5, Margin::Absolute(3.0)).holds());
        assert!(!c(82.0, 85.5, Margin::Absolute(3.0)).holds());
        assert!(c(1.80, 1.72, Margin::Relative(0.1)).holds());
        assert!(!c(1.50, 1.72, Margin::Relative(0.1)).holds());
        assert!(!c(f64::INFINITY, 1.72, Margin::Relative(0.1)).holds());
        let lower = Margin::Improves {
            lower_is_better: true,
        };
        assert!(c(-0.01, -0.01, lower).holds());
        assert!(!c(0.0, -0.01, lower).holds());
        let higher = Margin::Improves {
            lower_is_better: false,
        };
        assert!(c(0.5, 0.8, higher).holds() && !c(-0.5, 0.8, higher).holds());
        assert!((c(3.0, 2.0, lower).difference() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn the_paper_curve_is_read_at_its_own_grid() {
        // 0.1 is a grid point of the paper's 0.05 grid: its value exactly.
        let v = acc_rt_at(&paper::figure6(Method::Lf, FocalInit::Predicted));
        assert!((v - 40.50).abs() < 1e-9, "{v}");
        assert!(acc_rt_at(&[[0.2, 0.0], [1.0, 1.0]]).is_nan());
    }
}
