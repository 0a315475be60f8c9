//! The GP2C paper's published Pix3D numbers (Grabner, Roth, Lepetit, ICCV 2019), for reports
//! that put simulated results beside them: Table 1 (Pix3D rows of Ours-LF and Ours-BB), Table 3
//! (PnP strategies), Table 4 (initial against refined, supplementary) and the Figure 6 curves.
//!
//! Values are as printed: `MedErr_R` in degrees, `MedErr_t`, `MedErr_Rt` and `MedErr_f` times
//! 10, `MedErr_P` times 100, accuracies in percent.

use super::experiment::{FocalInit, Method};

/// One row of the paper's metrics table, in its printed units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperRow {
    /// Category, or `mean`.
    pub class: &'static str,
    /// `Acc_D0.5` in percent; `None` where the table has no column for it.
    pub acc_d_05: Option<f64>,
    /// `MedErr_R` in degrees.
    pub med_err_r_deg: f64,
    /// `Acc_R(pi/6)` in percent.
    pub acc_r_pi6: f64,
    /// `MedErr_t` times 10.
    pub med_err_t_x10: f64,
    /// `MedErr_Rt` times 10.
    pub med_err_rt_x10: f64,
    /// `MedErr_f` times 10.
    pub med_err_f_x10: f64,
    /// `MedErr_P` times 100.
    pub med_err_p_x100: f64,
    /// `Acc_P0.1` in percent.
    pub acc_p_01: f64,
}

const fn row(class: &'static str, acc_d_05: f64, values: [f64; 7]) -> PaperRow {
    PaperRow {
        class,
        acc_d_05: Some(acc_d_05),
        med_err_r_deg: values[0],
        acc_r_pi6: values[1],
        med_err_t_x10: values[2],
        med_err_rt_x10: values[3],
        med_err_f_x10: values[4],
        med_err_p_x100: values[5],
        acc_p_01: values[6],
    }
}

/// Table 1, Pix3D, Ours-LF: bed, chair, sofa, table, mean.
pub const TABLE1_PIX3D_LF: [PaperRow; 5] = [
    row("bed", 99.0, [5.13, 96.3, 1.41, 1.04, 1.43, 3.52, 90.6]),
    row("chair", 95.2, [7.52, 88.8, 1.92, 1.21, 1.62, 3.41, 88.2]),
    row("sofa", 96.5, [4.49, 95.0, 1.92, 1.33, 1.79, 2.56, 93.7]),
    row("table", 94.0, [10.53, 73.5, 2.16, 1.62, 2.05, 5.92, 69.5]),
    row("mean", 96.2, [6.92, 88.4, 1.85, 1.30, 1.72, 3.85, 85.5]),
];

/// Table 1, Pix3D, Ours-BB: bed, chair, sofa, table, mean.
pub const TABLE1_PIX3D_BB: [PaperRow; 5] = [
    row("bed", 99.5, [5.40, 97.9, 1.66, 1.17, 1.59, 3.55, 93.2]),
    row("chair", 97.3, [6.95, 91.0, 1.68, 1.08, 1.58, 3.24, 90.9]),
    row("sofa", 98.3, [4.40, 97.0, 1.63, 1.16, 1.73, 2.13, 95.6]),
    row("table", 95.7, [10.80, 77.2, 2.81, 1.78, 2.10, 5.74, 72.4]),
    row("mean", 97.7, [6.89, 90.8, 1.94, 1.30, 1.75, 3.66, 88.0]),
];

/// Table 1's rows for a method.
pub fn table1(method: Method) -> &'static [PaperRow; 5] {
    match method {
        Method::Lf => &TABLE1_PIX3D_LF,
        Method::Bb => &TABLE1_PIX3D_BB,
    }
}

/// Table 4 (supplementary), Pix3D mean: `(initial, refined)` rows for a method (no `Acc_D0.5`).
pub fn table4(method: Method) -> [PaperRow; 2] {
    let no_detection = |r: PaperRow| PaperRow {
        acc_d_05: None,
        ..r
    };
    match method {
        Method::Lf => [
            no_detection(row(
                "initial",
                0.0,
                [7.10, 87.9, 1.89, 1.32, 1.73, 3.98, 84.7],
            )),
            no_detection(row(
                "refined",
                0.0,
                [6.92, 88.4, 1.85, 1.30, 1.72, 3.85, 85.5],
            )),
        ],
        Method::Bb => [
            no_detection(row(
                "initial",
                0.0,
                [7.04, 90.1, 1.98, 1.33, 1.77, 3.87, 86.8],
            )),
            no_detection(row(
                "refined",
                0.0,
                [6.89, 90.8, 1.94, 1.30, 1.75, 3.66, 88.0],
            )),
        ],
    }
}

/// Table 3: `(strategy, MedErr_P x 100, Acc_P0.1 in percent)` for standard, RANSAC and Cauchy.
pub fn table3(method: Method) -> [(&'static str, f64, f64); 3] {
    match method {
        Method::Lf => [
            ("standard", 3.88, 85.3),
            ("RANSAC", 3.87, 85.4),
            ("Cauchy", 3.85, 85.5),
        ],
        Method::Bb => [
            ("standard", 3.68, 87.5),
            ("RANSAC", 3.68, 87.6),
            ("Cauchy", 3.66, 88.0),
        ],
    }
}

/// Thresholds of the Figure 6 curves: 0, 0.05, ..., 1.
pub const FIGURE6_STEPS: usize = 20;

/// Figure 6 (a), Ours-LF: `Acc_Rt` at thresholds 0, 0.05, ..., 1 for f GT, f pred, f constant.
const FIGURE6_LF: [[f64; FIGURE6_STEPS + 1]; 3] = [
    [
        0.0, 0.5499, 0.8136, 0.8964, 0.9214, 0.9368, 0.9457, 0.9506, 0.9527, 0.9565, 0.9577,
        0.9604, 0.9604, 0.9611, 0.9611, 0.9611, 0.9616, 0.9616, 0.9617, 0.9617, 0.9617,
    ],
    [
        0.0, 0.1937, 0.4050, 0.5571, 0.6681, 0.7498, 0.7967, 0.8303, 0.8626, 0.8856, 0.9045,
        0.9179, 0.9289, 0.9367, 0.9407, 0.9455, 0.9481, 0.9506, 0.9510, 0.9514, 0.9525,
    ],
    [
        0.0, 0.0536, 0.1217, 0.2147, 0.3006, 0.3970, 0.4926, 0.5698, 0.6589, 0.7139, 0.7604,
        0.7971, 0.8387, 0.8653, 0.8893, 0.9074, 0.9274, 0.9342, 0.9415, 0.9456, 0.9516,
    ],
];

/// Figure 6 (b), Ours-BB, as [`FIGURE6_LF`].
const FIGURE6_BB: [[f64; FIGURE6_STEPS + 1]; 3] = [
    [
        0.0, 0.6063, 0.7906, 0.8650, 0.8995, 0.9200, 0.9335, 0.9452, 0.9573, 0.9603, 0.9655,
        0.9684, 0.9708, 0.9719, 0.9726, 0.9742, 0.9744, 0.9751, 0.9751, 0.9753, 0.9766,
    ],
    [
        0.0, 0.1986, 0.4138, 0.5692, 0.6613, 0.7302, 0.7830, 0.8203, 0.8589, 0.8831, 0.9025,
        0.9228, 0.9311, 0.9403, 0.9467, 0.9548, 0.9589, 0.9606, 0.9618, 0.9631, 0.9648,
    ],
    [
        0.0, 0.0594, 0.1202, 0.1933, 0.2840, 0.3707, 0.4634, 0.5416, 0.6098, 0.6747, 0.7300,
        0.7685, 0.8113, 0.8440, 0.8715, 0.8944, 0.9118, 0.9287, 0.9380, 0.9469, 0.9522,
    ],
];

/// The paper's Figure 6 curve of a method and initial focal length, as `[threshold, Acc_Rt]`.
pub fn figure6(method: Method, focal_init: FocalInit) -> Vec<[f64; 2]> {
    let table = match method {
        Method::Lf => &FIGURE6_LF,
        Method::Bb => &FIGURE6_BB,
    };
    let values = match focal_init {
        FocalInit::GroundTruth => &table[0],
        FocalInit::Predicted => &table[1],
        FocalInit::Constant => &table[2],
    };
    values
        .iter()
        .enumerate()
        .map(|(i, &v)| [i as f64 / FIGURE6_STEPS as f64, v])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_rows_agree_with_tables_3_and_4() {
        // The paper's refined rows of Table 4 are its Table 1 mean rows, and its Cauchy rows of
        // Table 3 the same numbers again.
        for method in Method::ALL {
            let mean = table1(method)[4];
            let refined = table4(method)[1];
            assert_eq!(mean.med_err_r_deg, refined.med_err_r_deg);
            assert_eq!(mean.med_err_p_x100, refined.med_err_p_x100);
            let cauchy = table3(method)[2];
            assert_eq!((cauchy.1, cauchy.2), (mean.med_err_p_x100, mean.acc_p_01));
            // Curves rise and f GT lies above f constant everywhere.
            let gt = figure6(method, FocalInit::GroundTruth);
            let constant = figure6(method, FocalInit::Constant);
            assert!(gt.windows(2).all(|w| w[1][1] >= w[0][1]));
            assert!(gt.iter().zip(&constant).all(|(a, b)| a[1] >= b[1]));
        }
    }
}
