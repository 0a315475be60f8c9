//! Aggregates of the per-object errors: medians, accuracies, the `Acc_Rt` curve, and the
//! paper-style table (one row per category and their mean).

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::{DETECTION_IOU_THRESHOLD, ObjectErrors, PROJECTION_THRESHOLD, ROTATION_THRESHOLD_RAD};

/// The paper's table shows `MedErr_R` in degrees, unscaled.
pub const PAPER_SCALE_MED_ERR_R: f64 = 1.0;
/// The paper's table shows `MedErr_t x 10`.
pub const PAPER_SCALE_MED_ERR_T: f64 = 10.0;
/// The paper's table shows `MedErr_Rt x 10`.
pub const PAPER_SCALE_MED_ERR_RT: f64 = 10.0;
/// The paper's table shows `MedErr_f x 10`.
pub const PAPER_SCALE_MED_ERR_F: f64 = 10.0;
/// The paper's table shows `MedErr_P x 100`.
pub const PAPER_SCALE_MED_ERR_P: f64 = 100.0;

/// Steps of the default `Acc_Rt` curve over `[0, 1]` (the paper's Figure 6 uses 0.05).
pub const ACC_RT_CURVE_STEPS: usize = 20;

/// The label of the row that averages the per-category rows.
const MEAN_LABEL: &str = "mean";

/// The median; the mean of the two middle values for an even count; `None` when empty. NaN
/// sorts last, as infinity does.
pub fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted: Vec<f64> = values
        .iter()
        .map(|v| if v.is_nan() { f64::INFINITY } else { *v })
        .collect();
    sorted.sort_by(f64::total_cmp);
    let mid = sorted.len() / 2;
    Some(if sorted.len() % 2 == 1 {
        sorted[mid]
    } else {
        (sorted[mid - 1] + sorted[mid]) / 2.0
    })
}

/// The fraction of `values` strictly below `threshold`; 0 when empty.
pub fn accuracy(values: &[f64], threshold: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.iter().filter(|v| **v < threshold).count() as f64 / values.len() as f64
}

/// `steps + 1` evenly spaced thresholds over `[0, 1]`.
pub fn curve_thresholds(steps: usize) -> Vec<f64> {
    let steps = steps.max(1);
    (0..=steps).map(|i| i as f64 / steps as f64).collect()
}

/// `Acc_Rt(threshold)` for each threshold: the fraction of `e_Rt` values below it.
pub fn acc_rt_curve(pose_errors: &[f64], thresholds: &[f64]) -> Vec<[f64; 2]> {
    thresholds
        .iter()
        .map(|&t| [t, accuracy(pose_errors, t)])
        .collect()
}

/// The paper's aggregate metrics over a set of objects. Medians and accuracies are plain
/// fractions (not scaled, not percent).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Objects aggregated (for the mean row: summed over its rows).
    pub count: usize,
    /// `Acc_D0.5`: fraction with IoU > 0.5, over objects with a predicted box; `None` if none has.
    pub acc_d_05: Option<f64>,
    /// `MedErr_R` in degrees.
    pub med_err_r_deg: f64,
    /// `Acc_R(pi/6)`.
    pub acc_r_pi6: f64,
    /// `MedErr_t`.
    pub med_err_t: f64,
    /// `MedErr_Rt`.
    pub med_err_rt: f64,
    /// `MedErr_f`.
    pub med_err_f: f64,
    /// `MedErr_P`.
    pub med_err_p: f64,
    /// `Acc_P0.1`.
    pub acc_p_01: f64,
}

/// The CSV columns of a [`Summary`], in the order of [`Summary::csv_fields`].
pub const SUMMARY_CSV_HEADER: &str =
    "count,acc_d_05,med_err_r_deg,acc_r_pi6,med_err_t,med_err_rt,med_err_f,med_err_p,acc_p_01";

impl Summary {
    /// The summary as CSV fields under [`SUMMARY_CSV_HEADER`], unscaled (fractions, degrees for
    /// `med_err_r_deg`); an empty `acc_d_05` field where no object had a predicted box.
    pub fn csv_fields(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{}",
            self.count,
            self.acc_d_05.map_or_else(String::new, |v| v.to_string()),
            self.med_err_r_deg,
            self.acc_r_pi6,
            self.med_err_t,
            self.med_err_rt,
            self.med_err_f,
            self.med_err_p,
            self.acc_p_01
        )
    }

    /// The aggregates of a set of objects; `None` when it is empty.
    pub fn of(errors: &[ObjectErrors]) -> Option<Self> {
        if errors.is_empty() {
            return None;
        }
        let column = |f: fn(&ObjectErrors) -> f64| errors.iter().map(f).collect::<Vec<_>>();
        let ious: Vec<f64> = errors.iter().filter_map(|e| e.iou).collect();
        let rotation = column(|e| e.rotation_rad);
        let projection = column(|e| e.projection);
        let med = |v: Vec<f64>| median(&v).unwrap_or(f64::NAN);
        Some(Self {
            count: errors.len(),
            acc_d_05: (!ious.is_empty()).then(|| {
                ious.iter()
                    .filter(|v| **v > DETECTION_IOU_THRESHOLD)
                    .count() as f64
                    / ious.len() as f64
            }),
            med_err_r_deg: med(rotation.clone()).to_degrees(),
            acc_r_pi6: accuracy(&rotation, ROTATION_THRESHOLD_RAD),
            med_err_t: med(column(|e| e.translation)),
            med_err_rt: med(column(|e| e.pose)),
            med_err_f: med(column(|e| e.focal)),
            med_err_p: med(projection.clone()),
            acc_p_01: accuracy(&projection, PROJECTION_THRESHOLD),
        })
    }

    /// The mean of each metric over several summaries (the paper's `mean` row averages the
    /// per-category values); `None` when there are none.
    pub fn mean_of(rows: &[&Summary]) -> Option<Self> {
        if rows.is_empty() {
            return None;
        }
        let n = rows.len() as f64;
        let mean = |f: fn(&Summary) -> f64| rows.iter().map(|r| f(r)).sum::<f64>() / n;
        let detections: Vec<f64> = rows.iter().filter_map(|r| r.acc_d_05).collect();
        Some(Self {
            count: rows.iter().map(|r| r.count).sum(),
            acc_d_05: (!detections.is_empty())
                .then(|| detections.iter().sum::<f64>() / detections.len() as f64),
            med_err_r_deg: mean(|r| r.med_err_r_deg),
            acc_r_pi6: mean(|r| r.acc_r_pi6),
            med_err_t: mean(|r| r.med_err_t),
            med_err_rt: mean(|r| r.med_err_rt),
            med_err_f: mean(|r| r.med_err_f),
            med_err_p: mean(|r| r.med_err_p),
            acc_p_01: mean(|r| r.acc_p_01),
        })
    }
}

/// One row of the table: a label (a category, or `mean`) and its aggregates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableRow {
    /// The category name, or `mean`.
    pub label: String,
    /// The aggregates.
    pub summary: Summary,
}

/// The paper-style table: one row per group in the given order, then (for two or more groups)
/// the `mean` row.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// The rows.
    pub rows: Vec<TableRow>,
}

impl Table {
    /// A table from labelled groups of per-object errors; empty groups are left out.
    pub fn from_groups<'a>(groups: impl IntoIterator<Item = (String, &'a [ObjectErrors])>) -> Self {
        let mut rows: Vec<TableRow> = groups
            .into_iter()
            .filter_map(|(label, errors)| {
                Summary::of(errors).map(|summary| TableRow { label, summary })
            })
            .collect();
        if rows.len() >= 2 {
            let summaries: Vec<&Summary> = rows.iter().map(|r| &r.summary).collect();
            if let Some(summary) = Summary::mean_of(&summaries) {
                rows.push(TableRow {
                    label: MEAN_LABEL.to_owned(),
                    summary,
                });
            }
        }
        Self { rows }
    }

    /// The table as text, with the paper's columns and scale factors.
    pub fn render(&self) -> String {
        let header = [
            "Class",
            "N",
            "Acc_D0.5",
            "MedErr_R",
            "Acc_R(pi/6)",
            "MedErr_t",
            "MedErr_Rt",
            "MedErr_f",
            "MedErr_P",
            "Acc_P0.1",
        ];
        let scales = ["", "", "", "x1 [deg]", "", "x10", "x10", "x10", "x100", ""];
        let percent = |v: f64| format!("{:.1}%", 100.0 * v);
        let mut cells: Vec<Vec<String>> = vec![
            header.iter().map(|s| (*s).to_owned()).collect(),
            scales.iter().map(|s| (*s).to_owned()).collect(),
        ];
        for row in &self.rows {
            let s = &row.summary;
            cells.push(vec![
                row.label.clone(),
                s.count.to_string(),
                s.acc_d_05.map_or_else(|| "-".to_owned(), percent),
                format!("{:.2}", s.med_err_r_deg * PAPER_SCALE_MED_ERR_R),
                percent(s.acc_r_pi6),
                format!("{:.2}", s.med_err_t * PAPER_SCALE_MED_ERR_T),
                format!("{:.2}", s.med_err_rt * PAPER_SCALE_MED_ERR_RT),
                format!("{:.2}", s.med_err_f * PAPER_SCALE_MED_ERR_F),
                format!("{:.2}", s.med_err_p * PAPER_SCALE_MED_ERR_P),
                percent(s.acc_p_01),
            ]);
        }
        let widths: Vec<usize> = (0..header.len())
            .map(|c| cells.iter().map(|r| r[c].len()).max().unwrap_or(0))
            .collect();
        let mut out = String::new();
        for (i, row) in cells.iter().enumerate() {
            let mut line = String::new();
            for (c, cell) in row.iter().enumerate() {
                if c == 0 {
                    let _ = write!(line, "{cell:<w$}", w = widths[c]);
                } else {
                    let _ = write!(line, "  {cell:>w$}", w = widths[c]);
                }
            }
            out.push_str(line.trim_end());
            out.push('\n');
            if i == 1 {
                let total = widths.iter().sum::<usize>() + 2 * (widths.len() - 1);
                out.push_str(&"-".repeat(total));
                out.push('\n');
            }
        }
        out
    }

    /// The table as CSV with unscaled values (fractions, degrees for `med_err_r_deg`); an empty
    /// `acc_d_05` cell where no object had a predicted box.
    pub fn to_csv(&self) -> String {
        let mut out = format!("class,{SUMMARY_CSV_HEADER}\n");
        for row in &self.rows {
            let _ = writeln!(
                out,
                "{},{}",
                csv_field(&row.label),
                row.summary.csv_fields()
            );
        }
        out
    }
}

/// A CSV field, quoted when it holds a comma, quote or newline.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn errors(rotation_deg: f64, projection: f64, iou: Option<f64>) -> ObjectErrors {
        ObjectErrors {
            iou,
            rotation_rad: rotation_deg.to_radians(),
            translation: 0.1,
            pose: 0.05,
            focal: 0.2,
            projection,
        }
    }

    #[test]
    fn medians_and_accuracies_by_hand() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[1.0, f64::INFINITY, 2.0]), Some(2.0));
        assert_eq!(median(&[]), None);
        assert_eq!(accuracy(&[0.05, 0.1, 0.2, 0.01], 0.1), 0.5);
        let curve = acc_rt_curve(&[0.1, 0.3, 0.5, 0.9], &curve_thresholds(4));
        assert_eq!(curve.len(), 5);
        assert_eq!(curve[0], [0.0, 0.0]);
        assert_eq!(curve[2], [0.5, 0.5]);
        assert_eq!(curve[4], [1.0, 1.0]);
    }

    #[test]
    fn summary_and_mean_row() {
        let chairs = [errors(10.0, 0.05, Some(0.9)), errors(40.0, 0.2, Some(0.3))];
        let tables = [errors(5.0, 0.01, None)];
        let table = Table::from_groups([
            ("chair".to_owned(), &chairs[..]),
            ("table".to_owned(), &tables[..]),
        ]);
        assert_eq!(table.rows.len(), 3);
        let chair = &table.rows[0].summary;
        assert!((chair.med_err_r_deg - 25.0).abs() < 1e-12);
        assert_eq!(chair.acc_r_pi6, 0.5);
        assert_eq!(chair.acc_d_05, Some(0.5));
        assert_eq!(chair.acc_p_01, 0.5);
        let mean = &table.rows[2].summary;
        assert_eq!(table.rows[2].label, "mean");
        assert!((mean.med_err_r_deg - 15.0).abs() < 1e-12);
        assert_eq!(mean.acc_r_pi6, 0.75);
        assert_eq!(mean.acc_d_05, Some(0.5));
        assert_eq!(mean.count, 3);
        let text = table.render();
        assert!(text.contains("MedErr_Rt") && text.contains("x100"));
        let csv = table.to_csv();
        assert_eq!(csv.lines().count(), 4);
        assert!(
            csv.lines()
                .nth(2)
                .is_some_and(|l| l.starts_with("table,1,,"))
        );
    }
}
