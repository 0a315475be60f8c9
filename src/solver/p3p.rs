//! P3P by Grunert's method (in the form of Haralick et al., IJCV 1994): the up to four poses
//! that put three object points on three viewing rays. EPnP uses it for 4 and 5 points, whose
//! barycentric null space is too large for the linearised beta starts.
//!
//! With bearing cosines `cos(alpha) = j2.j3`, `cos(beta) = j1.j3`, `cos(gamma) = j1.j2` and side
//! lengths `a = |P2 - P3|`, `b = |P1 - P3|`, `c = |P1 - P2|`, the depth ratio `v = s3 / s1` solves
//! a quartic; `u = s2 / s1` and `s1` follow, and the pose from the three camera-frame points by
//! absolute orientation. Quartic roots are the eigenvalues of the companion matrix, polished by
//! Newton steps.

use nalgebra::{Matrix3, Matrix4, Vector3};

use super::nearest_rotation;
use crate::camera::Pose;

/// A root counts as real when its imaginary part is below this (relative to its modulus + 1).
const REAL_ROOT_TOLERANCE: f64 = 1e-6;

/// Newton steps that polish each quartic root.
const NEWTON_STEPS: usize = 3;

/// Below this relative size the leading quartic coefficient counts as zero.
const LEADING_COEFFICIENT_FLOOR: f64 = 1e-12;

/// The poses of three object points seen along three unit bearing vectors (camera frame).
pub(crate) fn p3p(points: &[Vector3<f64>; 3], bearings: &[Vector3<f64>; 3]) -> Vec<Pose> {
    let [p1, p2, p3] = points;
    let [j1, j2, j3] = bearings;
    let a2 = (p2 - p3).norm_squared();
    let b2 = (p1 - p3).norm_squared();
    let c2 = (p1 - p2).norm_squared();
    if !super::is_positive(b2) || !super::is_positive(c2) {
        return Vec::new();
    }
    let (ca, cb, cg) = (j2.dot(j3), j1.dot(j3), j1.dot(j2));
    let amc = (a2 - c2) / b2;
    let apc = (a2 + c2) / b2;
    let bmc = (b2 - c2) / b2;
    let bma = (b2 - a2) / b2;
    let coefficients = [
        (amc - 1.0).powi(2) - 4.0 * c2 / b2 * ca * ca,
        4.0 * (amc * (1.0 - amc) * cb - (1.0 - apc) * ca * cg + 2.0 * c2 / b2 * ca * ca * cb),
        2.0 * (amc * amc - 1.0 + 2.0 * amc * amc * cb * cb + 2.0 * bmc * ca * ca
            - 4.0 * apc * ca * cb * cg
            + 2.0 * bma * cg * cg),
        4.0 * (-amc * (1.0 + amc) * cb + 2.0 * a2 / b2 * cg * cg * cb - (1.0 - apc) * ca * cg),
        (1.0 + amc).powi(2) - 4.0 * a2 / b2 * cg * cg,
    ];
    let mut poses = Vec::with_capacity(4);
    for v in real_roots(&coefficients) {
        let denominator = 2.0 * (cg - v * ca);
        if denominator.abs() < f64::EPSILON {
            continue;
        }
        let u = ((-1.0 + amc) * v * v - 2.0 * amc * cb * v + 1.0 + amc) / denominator;
        let s1_sq = c2 / (1.0 + u * u - 2.0 * u * cg);
        if !(super::is_positive(s1_sq) && u > 0.0 && v > 0.0) {
            continue;
        }
        let s1 = s1_sq.sqrt();
        let camera = [j1 * s1, j2 * (u * s1), j3 * (v * s1)];
        if let Some(pose) = absolute_orientation(points, &camera) {
            poses.push(pose);
        }
    }
    poses
}

/// The rigid transform taking three object points onto three camera points (least squares).
fn absolute_orientation(object: &[Vector3<f64>; 3], camera: &[Vector3<f64>; 3]) -> Option<Pose> {
    let co = (object[0] + object[1] + object[2]) / 3.0;
    let cc = (camera[0] + camera[1] + camera[2]) / 3.0;
    let mut cross = Matrix3::zeros();
    for (o, c) in object.iter().zip(camera) {
        cross += (c - cc) * (o - co).transpose();
    }
    let rotation = nearest_rotation(&cross);
    let translation = cc - rotation * co;
    rotation
        .iter()
        .chain(translation.iter())
        .all(|x| x.is_finite())
        .then(|| {
            Pose::new(
                nalgebra::Rotation3::from_matrix_unchecked(rotation),
                translation,
            )
        })
}

/// Real roots of `c0 x^4 + c1 x^3 + c2 x^2 + c3 x + c4` (a cubic when `c0` vanishes).
fn real_roots(c: &[f64; 5]) -> Vec<f64> {
    let scale = c.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if !super::is_positive(scale) {
        return Vec::new();
    }
    let candidates: Vec<nalgebra::Complex<f64>> = if c[0].abs() > LEADING_COEFFICIENT_FLOOR * scale
    {
        let companion = Matrix4::new(
            -c[1] / c[0],
            -c[2] / c[0],
            -c[3] / c[0],
            -c[4] / c[0], //
            1.0,
            0.0,
            0.0,
            0.0, //
            0.0,
            1.0,
            0.0,
            0.0, //
            0.0,
            0.0,
            1.0,
            0.0,
        );
        companion.complex_eigenvalues().iter().copied().collect()
    } else if c[1].abs() > LEADING_COEFFICIENT_FLOOR * scale {
        let companion = Matrix3::new(
            -c[2] / c[1],
            -c[3] / c[1],
            -c[4] / c[1], //
            1.0,
            0.0,
            0.0, //
            0.0,
            1.0,
            0.0,
        );
        companion.complex_eigenvalues().iter().copied().collect()
    } else {
        return Vec::new();
    };
    let value = |x: f64| (((c[0] * x + c[1]) * x + c[2]) * x + c[3]) * x + c[4];
    let slope = |x: f64| ((4.0 * c[0] * x + 3.0 * c[1]) * x + 2.0 * c[2]) * x + c[3];
    candidates
        .into_iter()
        .filter(|z| z.re.is_finite() && z.im.abs() <= REAL_ROOT_TOLERANCE * (z.norm() + 1.0))
        .map(|z| {
            let mut x = z.re;
            for _ in 0..NEWTON_STEPS {
                let d = slope(x);
                if d == 0.0 {
                    break;
                }
                let next = x - value(x) / d;
                if !next.is_finite() {
                    break;
                }
                x = next;
            }
            x
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn one_of_the_solutions_is_the_true_pose() {
        let pose = Pose::new(
            Rotation3::from_euler_angles(0.7, -0.3, 1.9),
            Vector3::new(0.2, -0.1, 3.5),
        );
        let points = [
            Vector3::new(0.3, -0.2, 0.1),
            Vector3::new(-0.4, 0.5, 0.0),
            Vector3::new(0.1, 0.3, -0.6),
        ];
        let bearings = points.map(|p| pose.transform(&p).normalize());
        let solutions = p3p(&points, &bearings);
        assert!(!solutions.is_empty() && solutions.len() <= 4);
        let best = solutions
            .iter()
            .map(|s| {
                crate::metrics::rotation_error_rad(&s.rotation, &pose.rotation)
                    + (s.translation - pose.translation).norm()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(best < 1e-9, "{best}");
        let roots = real_roots(&[1.0, -10.0, 35.0, -50.0, 24.0]);
        let mut sorted = roots.clone();
        sorted.sort_by(f64::total_cmp);
        assert_eq!(sorted.len(), 4);
        for (r, want) in sorted.iter().zip([1.0, 2.0, 3.0, 4.0]) {
            assert!((r - want).abs() < 1e-12);
        }
    }
}
