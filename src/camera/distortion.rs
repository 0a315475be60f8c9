//! Lens distortion in OpenCV's conventions, in normalised coordinates (`x = X / Z`, `y = Y / Z`).
//!
//! Two models: OpenCV's standard model (`cv2.projectPoints`: radial `k1, k2, k3`, tangential
//! `p1, p2`, optionally the rational denominator `k4, k5, k6`) and its fisheye model
//! (`cv2.fisheye`: `theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)` with
//! `theta = atan(r)`). [`Distortion::distort`] maps an undistorted normalised point to a distorted
//! one, [`Distortion::undistort`] inverts it exactly (a radial 1D solve for the start, then
//! Newton's method with the analytic Jacobian), and [`Distortion::monotonic_radius`] is the
//! radius up to which the radial part is monotonic: beyond it the model folds over (two rays
//! meet at one pixel) and has no inverse.

use std::sync::OnceLock;

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use super::CameraError;

/// The residual, in normalised coordinates, below which [`Distortion::undistort`] accepts its
/// solution (the round trip `distort(undistort(p))` is within it of `p`).
pub const UNDISTORT_TOLERANCE: f64 = 1e-12;

/// The largest undistorted normalised radius (`tan` of 89.4 degrees) searched for a fold-over
/// of the standard model; the valid range of a model that has not folded by then ends there.
pub const MAX_SEARCHED_RADIUS: f64 = 100.0;

/// Newton steps [`Distortion::undistort`] takes at most.
const MAX_NEWTON_STEPS: usize = 60;

/// Newton steps [`Distortion::undistort_near`] takes from its guess before it hands the point
/// to [`Distortion::undistort`]. From a neighbouring pixel's answer two or three suffice.
const NEAR_NEWTON_STEPS: usize = 8;

/// The fraction of [`UNDISTORT_TOLERANCE`] at which [`Distortion::undistort_near`] stops.
const NEAR_ACCEPT: f64 = 0.01;

/// The residual at which [`Distortion::undistort_near`] stops: [`NEAR_ACCEPT`] of
/// [`UNDISTORT_TOLERANCE`].
pub(crate) const NEAR_TOLERANCE: f64 = NEAR_ACCEPT * UNDISTORT_TOLERANCE;

/// Grid points of the scan for the first fold-over (geometric in `r^2` for the standard model,
/// linear in `theta` for the fisheye model); each sign change is then bisected to the last bit.
const FOLD_SCAN_POINTS: usize = 4096;

/// The smallest `r^2` of the geometric scan of the standard model.
const FOLD_SCAN_MIN_R2: f64 = 1e-10;

/// Below this normalised radius the fisheye mapping is the identity to within `r^2 / 3`, i.e.
/// to machine precision.
const FISHEYE_TINY_RADIUS: f64 = 1e-9;

/// Cephes' `atan(x) = x + x^3 P(x^2) / Q(x^2)` for `0 <= x <= 0.66`, peak relative error
/// `2.6e-18`: `P`'s coefficients from the highest power down.
const ATAN_P: [f64; 5] = [
    -0.875_060_860_003_190_4,
    -16.157_537_187_333_652,
    -75.008_557_923_147_05,
    -122.886_668_449_013_61,
    -64.850_219_049_420_25,
];

/// `Q`'s coefficients below its leading 1, from the highest power down.
const ATAN_Q: [f64; 5] = [
    24.858_464_901_423_062,
    165.027_009_831_698_85,
    432.881_060_491_290_27,
    485.390_399_635_913_7,
    194.550_657_148_261_4,
];

/// The largest `x` of the rational approximation without range reduction.
const ATAN_DIRECT_MAX: f64 = 0.66;

/// `tan(3 pi / 8)`: above it the arctangent is reduced through `pi / 2 - atan(1 / x)`.
const TAN_3_PI_8: f64 = 2.414_213_562_373_095;

/// The part of `pi / 2` below `FRAC_PI_2`'s last bit.
const PI_2_LOW_BITS: f64 = 6.123_233_995_736_766e-17;

/// `P(z) / Q(z)` of [`ATAN_P`] and [`ATAN_Q`], with its derivative in `z` where `derivative`.
#[inline(always)]
fn atan_rational(z: f64, derivative: bool) -> (f64, f64) {
    let [p0, p1, p2, p3, p4] = ATAN_P;
    let [q0, q1, q2, q3, q4] = ATAN_Q;
    let p = (((p0 * z + p1) * z + p2) * z + p3) * z + p4;
    let q = ((((z + q0) * z + q1) * z + q2) * z + q3) * z + q4;
    let inv_q = 1.0 / q;
    let ratio = p * inv_q;
    if !derivative {
        return (ratio, 0.0);
    }
    let dp = ((4.0 * p0 * z + 3.0 * p1) * z + 2.0 * p2) * z + p3;
    let dq = (((5.0 * z + 4.0 * q0) * z + 3.0 * q1) * z + 2.0 * q2) * z + q3;
    (ratio, (dp - ratio * dq) * inv_q)
}

/// Cephes' `tan(z) = z + z^3 P(z^2) / Q(z^2)` on `|z| <= pi / 4`: numerator, highest power
/// first.
const TAN_P: [f64; 3] = [
    -13_093.693_918_138_379,
    1_153_516.648_385_874_2,
    -17_956_525.197_648_488,
];

/// The monic denominator of [`TAN_P`]'s ratio, below its leading `z^8`.
const TAN_Q: [f64; 4] = [
    13_681.296_347_069_296,
    -1_320_892.344_402_109_7,
    25_008_380.182_335_79,
    -53_869_575.592_945_464,
];

/// `tan(z)` for `|z| <= pi / 4` ([`TAN_P`], [`TAN_Q`]).
#[inline(always)]
fn tan_reduced(z: f64) -> f64 {
    let [p0, p1, p2] = TAN_P;
    let [q0, q1, q2, q3] = TAN_Q;
    let zz = z * z;
    let p = (p0 * zz + p1) * zz + p2;
    let q = (((zz + q0) * zz + q1) * zz + q2) * zz + q3;
    z + z * zz * p / q
}

/// `tan(theta)` of an angle in `[0, pi / 2)`, within a few units in the last place of
/// `theta.tan()` and without its general range reduction: above `pi / 4` it is
/// `1 / tan(pi / 2 - theta)`, the difference exact (Sterbenz) and `pi / 2`'s low bits added.
#[inline(always)]
fn tan_of_angle(theta: f64) -> f64 {
    if theta <= std::f64::consts::FRAC_PI_4 {
        tan_reduced(theta)
    } else {
        1.0 / tan_reduced((std::f64::consts::FRAC_PI_2 - theta) + PI_2_LOW_BITS)
    }
}

/// `A(s) = atan(r) / r` of `s = r^2 >= 0` and `dA / ds`: near the axis (`r <= 0.66`)
/// `A = 1 + s P(s) / Q(s)` with no square root and one division; farther out Cephes' range
/// reduction of `atan(r)` and `dA / ds = (1 / (1 + s) - A) / (2 s)`. Within a few units in the
/// last place of `r.atan() / r`.
#[inline(always)]
fn atan_over_radius(s: f64) -> (f64, f64) {
    if s <= ATAN_DIRECT_MAX * ATAN_DIRECT_MAX {
        let (ratio, d_ratio) = atan_rational(s, true);
        return (1.0 + s * ratio, ratio + s * d_ratio);
    }
    let r = s.sqrt();
    let (base, low_bits, reduced) = if r > TAN_3_PI_8 {
        (std::f64::consts::FRAC_PI_2, PI_2_LOW_BITS, -1.0 / r)
    } else {
        (
            std::f64::consts::FRAC_PI_4,
            0.5 * PI_2_LOW_BITS,
            (r - 1.0) / (r + 1.0),
        )
    };
    let z = reduced * reduced;
    let atan_reduced = reduced + reduced * z * atan_rational(z, false).0;
    let a = (base + (atan_reduced + low_bits)) / r;
    (a, (1.0 / (1.0 + s) - a) / (2.0 * s))
}

/// A lens distortion model and its coefficients.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[non_exhaustive]
pub enum Distortion {
    /// No distortion: the pinhole camera.
    #[default]
    None,
    /// OpenCV's standard model (`cv2.projectPoints`, `cv2.undistortPoints`).
    Standard {
        /// Radial, `r^2`.
        k1: f64,
        /// Radial, `r^4`.
        k2: f64,
        /// Tangential, first.
        p1: f64,
        /// Tangential, second.
        p2: f64,
        /// Radial, `r^6`.
        k3: f64,
        /// The rational model's denominator `1 + k4 r^2 + k5 r^4 + k6 r^6`, `None` without it
        /// (the same as zeros, but written as 5 coefficients).
        rational: Option<[f64; 3]>,
    },
    /// OpenCV's fisheye model (`cv2.fisheye`), in `theta = atan(r)`.
    Fisheye {
        /// `theta^3` term.
        k1: f64,
        /// `theta^5` term.
        k2: f64,
        /// `theta^7` term.
        k3: f64,
        /// `theta^9` term.
        k4: f64,
    },
}

/// Where the distortion stops being invertible: the radius range of [`Distortion`]'s domain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValidRange {
    /// The undistorted normalised radius (`tan` of the ray's angle to the axis) up to which the
    /// radial mapping is increasing; infinite when it never folds.
    pub undistorted_radius: f64,
    /// The distorted normalised radius it maps to: distorted points farther from the principal
    /// point have no ray.
    pub distorted_radius: f64,
}

impl Distortion {
    /// The standard model with radial `k1, k2, k3` and tangential `p1, p2` (OpenCV's 5
    /// coefficients).
    pub fn standard(k1: f64, k2: f64, p1: f64, p2: f64, k3: f64) -> Self {
        Self::Standard {
            k1,
            k2,
            p1,
            p2,
            k3,
            rational: None,
        }
    }

    /// The rational standard model (OpenCV's 8 coefficients `k1, k2, p1, p2, k3, k4, k5, k6`).
    pub fn rational(coefficients: [f64; 8]) -> Self {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = coefficients;
        Self::Standard {
            k1,
            k2,
            p1,
            p2,
            k3,
            rational: Some([k4, k5, k6]),
        }
    }

    /// The fisheye model with `k1..k4`.
    pub fn fisheye(k1: f64, k2: f64, k3: f64, k4: f64) -> Self {
        Self::Fisheye { k1, k2, k3, k4 }
    }

    /// The model's name as written in files: `none`, `standard` or `fisheye`.
    pub fn model_name(&self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Standard { .. } => "standard",
            Self::Fisheye { .. } => "fisheye",
        }
    }

    /// The coefficients in OpenCV's order: none; `k1, k2, p1, p2, k3` (and `k4, k5, k6` for
    /// the rational model); `k1, k2, k3, k4` for the fisheye model.
    pub fn coefficients(&self) -> Vec<f64> {
        match *self {
            Self::None => Vec::new(),
            Self::Standard {
                k1,
                k2,
                p1,
                p2,
                k3,
                rational,
            } => {
                let mut c = vec![k1, k2, p1, p2, k3];
                if let Some(r) = rational {
                    c.extend_from_slice(&r);
                }
                c
            }
            Self::Fisheye { k1, k2, k3, k4 } => vec![k1, k2, k3, k4],
        }
    }

    /// The model named `model` with `coefficients` in OpenCV's order. The standard model takes
    /// 4 (`k3 = 0`), 5 or 8 coefficients, the fisheye model 4, `none` none. Coefficients must be
    /// finite.
    pub fn from_coefficients(model: &str, coefficients: &[f64]) -> Result<Self, CameraError> {
        let count_error = |expected: &'static str| CameraError::CoefficientCount {
            model: model.to_owned(),
            expected,
            actual: coefficients.len(),
        };
        if let Some(index) = coefficients.iter().position(|c| !c.is_finite()) {
            return Err(CameraError::NonFinite {
                name: "distortion coefficient",
                index,
                value: coefficients[index],
            });
        }
        let c = coefficients;
        match model {
            "none" if c.is_empty() => Ok(Self::None),
            "none" => Err(count_error("0")),
            "standard" => match c.len() {
                4 => Ok(Self::standard(c[0], c[1], c[2], c[3], 0.0)),
                5 => Ok(Self::standard(c[0], c[1], c[2], c[3], c[4])),
                8 => Ok(Self::rational([
                    c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7],
                ])),
                _ => Err(count_error("4, 5 or 8")),
            },
            "fisheye" if c.len() == 4 => Ok(Self::fisheye(c[0], c[1], c[2], c[3])),
            "fisheye" => Err(count_error("4")),
            _ => Err(CameraError::UnknownModel {
                model: model.to_owned(),
            }),
        }
    }

    /// Whether this is the pinhole camera (no distortion at all).
    pub fn is_none(&self) -> bool {
        matches!(self, Self::None)
    }

    /// Whether the distortion moves each point along its radius only (no tangential terms):
    /// the fisheye model, and the standard and rational models with `p1 = p2 = 0`.
    pub fn is_radial(&self) -> bool {
        match *self {
            Self::None | Self::Fisheye { .. } => true,
            Self::Standard { p1, p2, .. } => p1 == 0.0 && p2 == 0.0,
        }
    }

    /// Whether every coefficient is finite.
    pub fn is_finite(&self) -> bool {
        self.coefficients().iter().all(|c| c.is_finite())
    }

    /// The distorted normalised point of the undistorted normalised point `(x, y) = (X/Z, Y/Z)`.
    pub fn distort(&self, point: Vector2<f64>) -> Vector2<f64> {
        self.distort_with_jacobian(point).0
    }

    /// The distorted point and the Jacobian `d distorted / d undistorted` (2 x 2).
    #[inline]
    pub fn distort_with_jacobian(&self, point: Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        match *self {
            Self::None => (point, Matrix2::identity()),
            Self::Standard { .. } => self.standard_with_jacobian(point),
            Self::Fisheye { .. } => self.fisheye_with_jacobian(point),
        }
    }

    /// [`Self::distort_with_jacobian`] of the standard model (the identity for another
    /// model), inlined: a loop over many points matches on the model once and calls this.
    #[inline(always)]
    pub(crate) fn standard_with_jacobian(
        &self,
        point: Vector2<f64>,
    ) -> (Vector2<f64>, Matrix2<f64>) {
        let Self::Standard {
            k1,
            k2,
            p1,
            p2,
            k3,
            rational,
        } = *self
        else {
            return (point, Matrix2::identity());
        };
        let (x, y) = (point.x, point.y);
        let s = x * x + y * y;
        let n = 1.0 + s * (k1 + s * (k2 + s * k3));
        let dn = k1 + s * (2.0 * k2 + s * 3.0 * k3);
        // Without the rational terms `d = 1` and `dd = 0`: the same values, no division.
        let (c, dc) = match rational {
            None => (n, dn),
            Some([k4, k5, k6]) => {
                let d = 1.0 + s * (k4 + s * (k5 + s * k6));
                let dd = k4 + s * (2.0 * k5 + s * 3.0 * k6);
                (n / d, (dn * d - n * dd) / (d * d))
            }
        };
        let distorted = Vector2::new(
            x * c + 2.0 * p1 * x * y + p2 * (s + 2.0 * x * x),
            y * c + p1 * (s + 2.0 * y * y) + 2.0 * p2 * x * y,
        );
        let cross = 2.0 * x * y * dc + 2.0 * p1 * x + 2.0 * p2 * y;
        let jacobian = Matrix2::new(
            c + 2.0 * x * x * dc + 2.0 * p1 * y + 6.0 * p2 * x,
            cross,
            cross,
            c + 2.0 * y * y * dc + 6.0 * p1 * y + 2.0 * p2 * x,
        );
        (distorted, jacobian)
    }

    /// [`Self::distort_with_jacobian`] of the fisheye model (the identity for another model),
    /// inlined as [`Self::standard_with_jacobian`].
    #[inline(always)]
    pub(crate) fn fisheye_with_jacobian(
        &self,
        point: Vector2<f64>,
    ) -> (Vector2<f64>, Matrix2<f64>) {
        let Self::Fisheye { .. } = *self else {
            return (point, Matrix2::identity());
        };
        let (x, y) = (point.x, point.y);
        let r = (x * x + y * y).sqrt();
        if r < FISHEYE_TINY_RADIUS {
            return (point, Matrix2::identity());
        }
        let theta = r.atan();
        let (theta_d, d_theta_d) = self.fisheye_theta_d(theta);
        let h = theta_d / r;
        // d h / d r, with d theta / d r = 1 / (1 + r^2).
        let dh = (d_theta_d / (1.0 + r * r) - h) / r;
        let g = dh / r;
        let jacobian = Matrix2::new(h + g * x * x, g * x * y, g * x * y, h + g * y * y);
        (point * h, jacobian)
    }

    /// [`Self::fisheye_with_jacobian`] for a refinement's many evaluations: from
    /// `atan(r) / r` as a rational function of `r^2` ([`atan_over_radius`]), without the square
    /// root, the arctangent and the divisions by `r`. With `s = r^2`, `A(s) = atan(r) / r` and
    /// `theta^2 = A^2 s`, the distorted point is `h(s) (x, y)` with
    /// `h = A (1 + k1 theta^2 + ... + k4 theta^8)` and its Jacobian is
    /// `h I + 2 h'(s) (x, y)^T (x, y)`. It agrees with [`Self::fisheye_with_jacobian`] to a few
    /// units in the last place; projections (annotations, the renderer's rays) keep that one, so
    /// their bits do not depend on this. With `with_k1` also [`Self::d_distorted_d_k1`] (the
    /// same bits, from the same `A`), else zero. The identity for another model.
    #[inline(always)]
    pub(crate) fn fisheye_with_jacobian_of_square_radius(
        &self,
        point: Vector2<f64>,
        with_k1: bool,
    ) -> (Vector2<f64>, Matrix2<f64>, Vector2<f64>) {
        let Self::Fisheye { k1, k2, k3, k4 } = *self else {
            return (point, Matrix2::identity(), Vector2::zeros());
        };
        let (x, y) = (point.x, point.y);
        let s = x * x + y * y;
        let (a, da) = atan_over_radius(s);
        let t2 = a * a * s;
        let poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)));
        let d_poly = k1 + t2 * (2.0 * k2 + t2 * (3.0 * k3 + t2 * 4.0 * k4));
        let h = a * poly;
        // d h / d s, with d theta^2 / d s = A^2 + 2 A A' s.
        let g = 2.0 * (da * poly + a * d_poly * (a * (a + 2.0 * da * s)));
        let jacobian = Matrix2::new(h + g * x * x, g * x * y, g * x * y, h + g * y * y);
        let d_k1 = if with_k1 {
            point * (a * a * a * s)
        } else {
            Vector2::zeros()
        };
        (point * h, jacobian, d_k1)
    }

    /// The fisheye model's undistorted point of `distorted` after `steps` Newton steps on
    /// `theta_d(theta) = |distorted|` from `theta = |distorted|` (the identity for another
    /// model): a polynomial per step and one tangent ([`tan_of_angle`]), for a start rather than a solution (three
    /// steps reach about `1e-12` for the coefficients of real lenses). `None` where the result
    /// is not finite or `theta` leaves `[0, 90)` degrees.
    #[inline(always)]
    pub(crate) fn fisheye_undistort_newton(
        &self,
        distorted: Vector2<f64>,
        steps: usize,
    ) -> Option<Vector2<f64>> {
        let Self::Fisheye { .. } = *self else {
            return Some(distorted);
        };
        let rho = distorted.norm();
        if rho < FISHEYE_TINY_RADIUS {
            return Some(distorted);
        }
        let mut theta = rho;
        for _ in 0..steps {
            let (theta_d, d_theta_d) = self.fisheye_theta_d(theta);
            theta -= (theta_d - rho) / d_theta_d;
        }
        let valid = (0.0..std::f64::consts::FRAC_PI_2).contains(&theta);
        valid.then(|| distorted * (tan_of_angle(theta) / rho))
    }

    /// The derivative of each distorted coordinate with respect to `k1` at an undistorted
    /// normalised point (zero without distortion): `(x, y) r^2 / D(r^2)` for the standard model
    /// (`D = 1` without the rational terms), `(x, y) theta^3 / r` for the fisheye model
    /// (`theta^3 / r = A^3 r^2` with `A = atan(r) / r`, evaluated without `atan`).
    #[inline(always)]
    pub fn d_distorted_d_k1(&self, point: Vector2<f64>) -> Vector2<f64> {
        let s = point.x * point.x + point.y * point.y;
        match *self {
            Self::None => Vector2::zeros(),
            Self::Standard { rational: None, .. } => point * s,
            Self::Standard {
                rational: Some([k4, k5, k6]),
                ..
            } => point * (s / (1.0 + s * (k4 + s * (k5 + s * k6)))),
            Self::Fisheye { .. } => {
                let a = atan_over_radius(s).0;
                point * (a * a * a * s)
            }
        }
    }

    /// The same model with `k1` replaced (no change without distortion).
    pub fn with_k1(&self, k1: f64) -> Self {
        match *self {
            Self::None => Self::None,
            Self::Standard {
                k2,
                p1,
                p2,
                k3,
                rational,
                ..
            } => Self::Standard {
                k1,
                k2,
                p1,
                p2,
                k3,
                rational,
            },
            Self::Fisheye { k2, k3, k4, .. } => Self::Fisheye { k1, k2, k3, k4 },
        }
    }

    /// `k1` (zero without distortion).
    pub fn k1(&self) -> f64 {
        match *self {
            Self::None => 0.0,
            Self::Standard { k1, .. } | Self::Fisheye { k1, .. } => k1,
        }
    }

    /// `theta_d(theta)` of the fisheye model and its derivative.
    #[inline(always)]
    fn fisheye_theta_d(&self, theta: f64) -> (f64, f64) {
        let Self::Fisheye { k1, k2, k3, k4 } = *self else {
            return (theta, 1.0);
        };
        let t2 = theta * theta;
        let poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)));
        let d_poly = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
        (theta * poly, d_poly)
    }

    /// The standard model's radial mapping `g(r) = r * N(r^2) / D(r^2)`, its derivative and
    /// the denominator `D`.
    fn standard_radial(&self, r: f64) -> (f64, f64, f64) {
        let Self::Standard {
            k1,
            k2,
            k3,
            rational,
            ..
        } = *self
        else {
            return (r, 1.0, 1.0);
        };
        let [k4, k5, k6] = rational.unwrap_or([0.0; 3]);
        let s = r * r;
        let n = 1.0 + s * (k1 + s * (k2 + s * k3));
        let dn = k1 + s * (2.0 * k2 + s * 3.0 * k3);
        let d = 1.0 + s * (k4 + s * (k5 + s * k6));
        let dd = k4 + s * (2.0 * k5 + s * 3.0 * k6);
        let c = n / d;
        let dc = (dn * d - n * dd) / (d * d);
        (r * c, c + 2.0 * s * dc, d)
    }

    /// The radial mapping from the undistorted to the distorted normalised radius, and its
    /// derivative (for the fisheye model, of `r = tan(theta)`).
    fn radial(&self, r: f64) -> (f64, f64) {
        match self {
            Self::None => (r, 1.0),
            Self::Standard { .. } => {
                let (g, dg, _) = self.standard_radial(r);
                (g, dg)
            }
            Self::Fisheye { .. } => {
                let theta = r.atan();
                let (theta_d, d_theta_d) = self.fisheye_theta_d(theta);
                (theta_d, d_theta_d / (1.0 + r * r))
            }
        }
    }

    /// The radius range in which the radial part is increasing (so the model has an inverse):
    /// the first zero of its derivative (or of the rational denominator), found on a fine scan
    /// and bisected to the last bit. The standard model is searched up to
    /// [`MAX_SEARCHED_RADIUS`], the fisheye model up to `theta = 90` degrees.
    pub fn monotonic_radius(&self) -> ValidRange {
        self.monotonic_radius_scanning(true)
    }

    /// [`Self::monotonic_radius`]; where `skip_certified`, the scan starts after its points
    /// where the radial derivative is certified positive ([`certified_positive`]), which
    /// cannot be bad: the same first bad point.
    fn monotonic_radius_scanning(&self, skip_certified: bool) -> ValidRange {
        match self {
            Self::None => ValidRange {
                undistorted_radius: f64::INFINITY,
                distorted_radius: f64::INFINITY,
            },
            Self::Standard {
                k1,
                k2,
                k3,
                rational,
                ..
            } => {
                let bad = |r: f64| {
                    if rational.is_none() {
                        return polynomial_folds_at(*k1, *k2, *k3, r);
                    }
                    let (_, dg, d) = self.standard_radial(r);
                    !(dg > 0.0 && d > 0.0)
                };
                // The first bad scan point: without the rational terms a loop of its own, so
                // that the polynomial is inlined.
                let radii = fold_scan_radii();
                let first_bad = if rational.is_none() {
                    let derivative = [3.0 * k1, 5.0 * k2, 7.0 * k3];
                    let start = if skip_certified {
                        radii.partition_point(|&r| certified_positive(&derivative, r * r))
                    } else {
                        0
                    };
                    radii[start..]
                        .iter()
                        .position(|&r| polynomial_folds_at(*k1, *k2, *k3, r))
                        .map(|i| i + start)
                } else {
                    radii.iter().position(|&r| bad(r))
                };
                let fold = first_bad.map(|i| {
                    let previous = if i == 0 { 0.0 } else { radii[i - 1] };
                    bisect_first(previous, radii[i], bad)
                });
                let undistorted_radius = fold.unwrap_or(MAX_SEARCHED_RADIUS);
                ValidRange {
                    undistorted_radius,
                    distorted_radius: self.standard_radial(undistorted_radius).0,
                }
            }
            Self::Fisheye { k1, k2, k3, k4 } => {
                let bad = |theta: f64| self.fisheye_theta_d(theta).1 <= 0.0;
                let max_theta = std::f64::consts::FRAC_PI_2;
                let theta_at = |i: usize| max_theta * i as f64 / FOLD_SCAN_POINTS as f64;
                // The certified scan points are a prefix of `1..=FOLD_SCAN_POINTS`, found by
                // bisection.
                let derivative = [3.0 * k1, 5.0 * k2, 7.0 * k3, 9.0 * k4];
                let certified = |i: usize| certified_positive(&derivative, theta_at(i).powi(2));
                let (mut low, mut high) = (1, FOLD_SCAN_POINTS + 1);
                while skip_certified && low < high {
                    let middle = low + (high - low) / 2;
                    if certified(middle) {
                        low = middle + 1;
                    } else {
                        high = middle;
                    }
                }
                let mut previous = if low > 1 { theta_at(low - 1) } else { 0.0 };
                let mut fold = None;
                for i in low..=FOLD_SCAN_POINTS {
                    let theta = theta_at(i);
                    if bad(theta) {
                        fold = Some(bisect_first(previous, theta, bad));
                        break;
                    }
                    previous = theta;
                }
                let theta = fold.unwrap_or(max_theta);
                ValidRange {
                    undistorted_radius: if fold.is_some() {
                        theta.tan()
                    } else {
                        f64::INFINITY
                    },
                    distorted_radius: self.fisheye_theta_d(theta).0,
                }
            }
        }
    }

    /// The undistorted normalised point whose distortion is `distorted`, to within
    /// [`UNDISTORT_TOLERANCE`]; `range` is [`Self::monotonic_radius`] (passed in, since it is
    /// computed once per camera). Errors when the point lies beyond the valid range or Newton's
    /// method does not converge (tangential terms can fold a valid radius over).
    pub fn undistort(
        &self,
        distorted: Vector2<f64>,
        range: &ValidRange,
    ) -> Result<Vector2<f64>, CameraError> {
        if self.is_none() {
            return Ok(distorted);
        }
        let rho = distorted.norm();
        if rho == 0.0 && !matches!(self, Self::Standard { p1, p2, .. } if *p1 != 0.0 || *p2 != 0.0)
        {
            return Ok(distorted);
        }
        // Start: invert the radial part along the distorted point's direction (exact for the
        // fisheye model and for the standard model without tangential terms).
        let start = if rho > 0.0 {
            if rho >= range.distorted_radius {
                return Err(CameraError::BeyondValidRange {
                    radius: rho,
                    valid_radius: range.distorted_radius,
                });
            }
            let r = self.invert_radial(rho, range)?;
            distorted * (r / rho)
        } else {
            distorted
        };
        if let Self::Fisheye { .. } = self {
            return Ok(start);
        }
        let mut point = start;
        let mut residual = self.distort(point) - distorted;
        for _ in 0..MAX_NEWTON_STEPS {
            if residual.norm() <= f64::EPSILON * rho.max(1.0) {
                break;
            }
            let (_, jacobian) = self.distort_with_jacobian(point);
            let Some(step) = jacobian.lu().solve(&residual) else {
                break;
            };
            // Backtrack when the full step does not lower the residual.
            let mut scale = 1.0;
            let mut accepted = false;
            for _ in 0..30 {
                let trial = point - step * scale;
                let trial_residual = self.distort(trial) - distorted;
                if trial_residual.norm() < residual.norm() {
                    point = trial;
                    residual = trial_residual;
                    accepted = true;
                    break;
                }
                scale *= 0.5;
            }
            if !accepted {
                break;
            }
        }
        let error = residual.norm();
        if error.is_finite()
            && error <= UNDISTORT_TOLERANCE
            && point.norm() < range.undistorted_radius
        {
            Ok(point)
        } else {
            Err(CameraError::NotConverged {
                x: distorted.x,
                y: distorted.y,
                residual: error,
            })
        }
    }

    /// [`Self::undistort`] started from `guess`, an undistorted point close to the answer (the
    /// neighbouring pixel's): plain Newton steps with the analytic Jacobian from there, and the
    /// full solve when they do not reach [`UNDISTORT_TOLERANCE`] inside the valid range within
    /// a few steps. The answer meets the same tolerance and range as [`Self::undistort`]'s; it
    /// may differ from it in the last bits.
    pub fn undistort_near(
        &self,
        distorted: Vector2<f64>,
        guess: Vector2<f64>,
        range: &ValidRange,
    ) -> Result<Vector2<f64>, CameraError> {
        self.undistort_near_with_jacobian(distorted, guess, range)
            .map(|(point, _)| point)
    }

    /// [`Self::undistort_near`] and the Jacobian `d distorted / d undistorted` at its answer
    /// (the last Newton step's, where the steps reach the answer).
    pub(crate) fn undistort_near_with_jacobian(
        &self,
        distorted: Vector2<f64>,
        guess: Vector2<f64>,
        range: &ValidRange,
    ) -> Result<(Vector2<f64>, Matrix2<f64>), CameraError> {
        self.undistort_near_accepting(distorted, guess, range, NEAR_TOLERANCE)
    }

    /// [`Self::undistort_near_with_jacobian`], whose Newton steps stop at the first point whose
    /// residual is within `accept` (at most [`UNDISTORT_TOLERANCE`]): with `accept` at the
    /// tolerance itself, a start already close takes one step fewer than with a hundredth of
    /// it, for an answer that meets the same tolerance.
    pub(crate) fn undistort_near_accepting(
        &self,
        distorted: Vector2<f64>,
        guess: Vector2<f64>,
        range: &ValidRange,
        accept: f64,
    ) -> Result<(Vector2<f64>, Matrix2<f64>), CameraError> {
        debug_assert!(accept <= UNDISTORT_TOLERANCE);
        if self.is_none() {
            return Ok((distorted, Matrix2::identity()));
        }
        let rho = distorted.norm();
        if rho >= range.distorted_radius {
            return Err(CameraError::BeyondValidRange {
                radius: rho,
                valid_radius: range.distorted_radius,
            });
        }
        let mut point = guess;
        for _ in 0..NEAR_NEWTON_STEPS {
            let (image, jacobian) = self.distort_with_jacobian(point);
            let residual = image - distorted;
            let error = residual.norm();
            // Newton converges quadratically: once this close, the next step would only move
            // the last bits, so the point stands (a hundredth of the tolerance).
            if error <= accept {
                if point.norm() < range.undistorted_radius {
                    return Ok((point, jacobian));
                }
                break;
            }
            let det = jacobian.m11 * jacobian.m22 - jacobian.m12 * jacobian.m21;
            if !det.is_finite() || det == 0.0 {
                break;
            }
            point -= Vector2::new(
                jacobian.m22 * residual.x - jacobian.m12 * residual.y,
                jacobian.m11 * residual.y - jacobian.m21 * residual.x,
            ) / det;
        }
        let (image, jacobian) = self.distort_with_jacobian(point);
        let error = (image - distorted).norm();
        if error <= UNDISTORT_TOLERANCE && point.norm() < range.undistorted_radius {
            return Ok((point, jacobian));
        }
        let point = self.undistort(distorted, range)?;
        Ok((point, self.distort_with_jacobian(point).1))
    }

    /// One Newton step with the analytic Jacobian from `guess` towards the undistorted point
    /// whose distortion is `distorted`: the stepped point and the residual
    /// `distort(guess) - distorted` it started from. `None` where the Jacobian is singular or
    /// not finite. Newton's method converges quadratically, so the stepped point is off by
    /// about the square of the residual (times the lens's curvature).
    pub fn newton_step(
        &self,
        distorted: Vector2<f64>,
        guess: Vector2<f64>,
    ) -> Option<(Vector2<f64>, Vector2<f64>)> {
        if self.is_none() {
            return Some((distorted, guess - distorted));
        }
        let (image, jacobian) = self.distort_with_jacobian(guess);
        let residual = image - distorted;
        let det = jacobian.m11 * jacobian.m22 - jacobian.m12 * jacobian.m21;
        if !det.is_finite() || det == 0.0 {
            return None;
        }
        let point = guess
            - Vector2::new(
                jacobian.m22 * residual.x - jacobian.m12 * residual.y,
                jacobian.m11 * residual.y - jacobian.m21 * residual.x,
            ) / det;
        point
            .iter()
            .all(|c| c.is_finite())
            .then_some((point, residual))
    }

    /// The undistorted radius `r < range.undistorted_radius` with `radial(r) = rho`, by Newton
    /// steps kept inside a shrinking bracket (bisection where a step leaves it).
    fn invert_radial(&self, rho: f64, range: &ValidRange) -> Result<f64, CameraError> {
        let mut low = 0.0;
        let mut high = if range.undistorted_radius.is_finite() {
            range.undistorted_radius
        } else {
            // Monotonic without end: find a bracket by doubling.
            let mut high = rho.max(1.0);
            while self.radial(high).0 < rho {
                high *= 2.0;
                if !high.is_finite() {
                    return Err(CameraError::BeyondValidRange {
                        radius: rho,
                        valid_radius: range.distorted_radius,
                    });
                }
            }
            high
        };
        let mut r = rho.min(0.5 * (low + high));
        for _ in 0..200 {
            let (g, dg) = self.radial(r);
            let f = g - rho;
            if f == 0.0 {
                return Ok(r);
            }
            if f < 0.0 {
                low = r;
            } else {
                high = r;
            }
            let newton = r - f / dg;
            let next = if dg > 0.0 && newton > low && newton < high {
                newton
            } else {
                0.5 * (low + high)
            };
            if (next - r).abs() <= f64::EPSILON * r.max(f64::MIN_POSITIVE) || high - low == 0.0 {
                return Ok(next);
            }
            r = next;
        }
        Ok(r)
    }
}

/// Whether the standard model without rational terms has stopped increasing at radius `r`:
/// `standard_radial`'s derivative without its divisions by `D = 1` (the same bits while `N` is
/// finite; where it is not, its derivative is NaN: folded).
#[inline(always)]
fn polynomial_folds_at(k1: f64, k2: f64, k3: f64, r: f64) -> bool {
    let s = r * r;
    let n = 1.0 + s * (k1 + s * (k2 + s * k3));
    let dn = k1 + s * (2.0 * k2 + s * 3.0 * k3);
    !(n.is_finite() && n + 2.0 * s * dn > 0.0)
}

/// Whether `1 + sum_i c_i u^i` (`c_i = coefficients[i - 1]`) is certainly positive, evaluated
/// in floating point, at every point of `[0, u]`: its negative terms at `u` leave at least a
/// half (the others are not negative there), and its terms are small enough that rounding
/// cannot take that half away. False for coefficients that are not finite.
fn certified_positive(coefficients: &[f64], u: f64) -> bool {
    let (mut power, mut lowest, mut magnitude) = (1.0, 1.0, 1.0);
    for &c in coefficients {
        power *= u;
        lowest += c.min(0.0) * power;
        magnitude += c.abs() * power;
    }
    lowest >= 0.5 && magnitude < 1e12
}

/// The radii of the standard model's fold-over scan ([`Distortion::monotonic_radius`]):
/// `r_i = sqrt(min(s_i, MAX_SEARCHED_RADIUS^2))` for `i = 0..=FOLD_SCAN_POINTS`, with
/// `s_0 = FOLD_SCAN_MIN_R2` and each `s` the previous one times a constant ratio. They are the
/// same for every lens, so they are computed once (a square root per scan point was most of a
/// scan's time, and a refinement of `k1` validates its result with one).
fn fold_scan_radii() -> &'static [f64] {
    static RADII: OnceLock<Vec<f64>> = OnceLock::new();
    RADII.get_or_init(|| {
        let max_r2 = MAX_SEARCHED_RADIUS * MAX_SEARCHED_RADIUS;
        let ratio = (max_r2 / FOLD_SCAN_MIN_R2).powf(1.0 / FOLD_SCAN_POINTS as f64);
        let mut s = FOLD_SCAN_MIN_R2;
        (0..=FOLD_SCAN_POINTS)
            .map(|_| {
                let r = s.min(max_r2).sqrt();
                s *= ratio;
                r
            })
            .collect()
    })
}

/// The first point of `(good, bad]` where `bad` holds, to the last bit (`bad(good)` is false,
/// `bad(bad_at)` true).
fn bisect_first(mut good: f64, mut bad_at: f64, bad: impl Fn(f64) -> bool) -> f64 {
    for _ in 0..200 {
        let middle = 0.5 * (good + bad_at);
        if middle <= good || middle >= bad_at {
            break;
        }
        if bad(middle) {
            bad_at = middle;
        } else {
            good = middle;
        }
    }
    good
}

/// The form files store: `{"model": "standard", "coefficients": [k1, k2, p1, p2, k3]}`.
#[derive(Serialize, Deserialize)]
struct DistortionRecord {
    model: String,
    coefficients: Vec<f64>,
}

impl Serialize for Distortion {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        DistortionRecord {
            model: self.model_name().to_owned(),
            coefficients: self.coefficients(),
        }
        .serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for Distortion {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let record = DistortionRecord::deserialize(deserializer)?;
        Self::from_coefficients(&record.model, &record.coefficients)
            .map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Strong models of each family, with the largest normalised radius each is tested to.
    fn strong_models() -> Vec<(&'static str, Distortion)> {
        vec![
            (
                "barrel",
                Distortion::standard(-0.35, 0.12, 1e-3, -2e-3, -0.02),
            ),
            (
                "pincushion",
                Distortion::standard(0.3, 0.1, -1e-3, 1e-3, 0.05),
            ),
            (
                "rational",
                Distortion::rational([2.5, 0.8, 5e-4, -5e-4, 0.02, 2.8, 1.5, 0.1]),
            ),
            ("fisheye", Distortion::fisheye(-0.05, 0.01, -0.003, 0.0005)),
        ]
    }

    #[test]
    fn the_valid_range_is_the_whole_scans_to_the_bit() {
        // Coefficients of every sign and size, folding early, late and never, and the
        // boundaries of the certified prefix (derivatives near a half).
        let mut rng = 0x2545_f491_4f6c_dd1d_u64;
        let mut uniform = |scale: f64| {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            scale * ((rng >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0)
        };
        let mut models = vec![
            Distortion::standard(0.0, 0.0, 0.0, 0.0, 0.0),
            Distortion::standard(-0.2, 0.05, 1e-3, -1e-3, 0.0),
            Distortion::standard(-1.0 / 6.0, 0.0, 0.0, 0.0, 0.0),
            Distortion::standard(1e-12, -1e-13, 1e-14, 0.0, 0.0),
            Distortion::fisheye(0.0, 0.0, 0.0, 0.0),
            Distortion::fisheye(0.05, -0.01, 0.002, 0.0),
            Distortion::fisheye(-0.2, 0.0, 0.0, 0.0),
        ];
        for _ in 0..400 {
            let scale = 10f64.powf(uniform(3.0) - 1.0);
            let (a, b, c, d) = (
                uniform(scale),
                uniform(scale),
                uniform(scale),
                uniform(scale),
            );
            models.push(Distortion::standard(a, b, 0.0, 0.0, c));
            models.push(Distortion::fisheye(a, b, c, d));
        }
        for model in models {
            let whole = model.monotonic_radius_scanning(false);
            let skipping = model.monotonic_radius();
            assert_eq!(
                (
                    whole.undistorted_radius.to_bits(),
                    whole.distorted_radius.to_bits()
                ),
                (
                    skipping.undistorted_radius.to_bits(),
                    skipping.distorted_radius.to_bits()
                ),
                "{model:?}: {whole:?} vs {skipping:?}"
            );
        }
    }

    #[test]
    fn a_derivative_is_certified_positive_only_where_it_is() {
        // 1 - 3 u: positive below u = 1/3, certified (at least a half) up to 1/6.
        assert!(certified_positive(&[-3.0], 1.0 / 6.0 - 1e-12));
        assert!(!certified_positive(&[-3.0], 1.0 / 6.0 + 1e-12));
        // Positive terms never lower the bound; huge or non-finite ones void it.
        assert!(certified_positive(&[3.0, 5.0], 100.0));
        assert!(!certified_positive(&[1e20], 1.0));
        assert!(!certified_positive(&[f64::NAN], 0.1));
    }

    #[test]
    fn round_trips_to_1e_9_over_the_valid_domain() {
        for (name, model) in strong_models() {
            let range = model.monotonic_radius();
            // Points up to 90% of the valid distorted radius (or of radius 3).
            let limit = range.distorted_radius.min(3.0) * 0.9;
            let mut worst = 0.0_f64;
            for i in 0..60 {
                for j in 0..36 {
                    let rho = limit * (f64::from(i) + 0.5) / 60.0;
                    let angle = std::f64::consts::TAU * f64::from(j) / 36.0;
                    let distorted = Vector2::new(rho * angle.cos(), rho * angle.sin());
                    let undistorted = model
                        .undistort(distorted, &range)
                        .unwrap_or_else(|e| panic!("{name}: {e} at {distorted:?}"));
                    let back = model.distort(undistorted);
                    worst = worst.max((back - distorted).norm());
                    // And the other way: distort then undistort.
                    let again = model.undistort(back, &range).expect("undistorts");
                    assert!(
                        (again - undistorted).norm() <= 1e-9 * undistorted.norm().max(1.0),
                        "{name}: {again:?} vs {undistorted:?}"
                    );
                }
            }
            assert!(worst <= 1e-9, "{name}: worst round trip {worst:e}");
        }
    }

    #[test]
    fn undistort_near_agrees_with_undistort_from_near_and_far_guesses() {
        for (name, model) in strong_models() {
            let range = model.monotonic_radius();
            let limit = range.distorted_radius.min(3.0) * 0.9;
            // A row of pixels 1/500 apart across the valid domain, each started from its left
            // neighbour's answer, then from far away.
            let step = 1.0 / 500.0;
            let mut previous: Option<Vector2<f64>> = None;
            let mut x = -limit * 0.7;
            while x < limit * 0.7 {
                let distorted = Vector2::new(x, 0.3 * limit * 0.7);
                let exact = model.undistort(distorted, &range).expect("undistorts");
                for guess in [previous, Some(Vector2::zeros()), Some(exact * 3.0)]
                    .into_iter()
                    .flatten()
                {
                    let near = model
                        .undistort_near(distorted, guess, &range)
                        .unwrap_or_else(|e| panic!("{name}: {e} from {guess:?}"));
                    assert!(
                        (near - exact).norm() <= 1e-11 * exact.norm().max(1.0),
                        "{name}: {near:?} vs {exact:?} from {guess:?}"
                    );
                    assert!((model.distort(near) - distorted).norm() <= UNDISTORT_TOLERANCE);
                }
                previous = Some(exact);
                x += step;
            }
            // Beyond the valid range it refuses, whatever the guess.
            if range.distorted_radius.is_finite() {
                let outside = Vector2::new(range.distorted_radius * 1.01, 0.0);
                assert!(
                    model
                        .undistort_near(outside, Vector2::zeros(), &range)
                        .is_err()
                );
            }
        }
    }

    #[test]
    fn atan_over_radius_is_within_a_few_ulps_of_the_arctangent() {
        // Radii from 1e-8 to 1e4, across both reductions' boundaries (0.66 and tan(3 pi / 8)).
        let mut worst = (0.0f64, 0.0f64);
        let mut worst_derivative = (0.0f64, 0.0f64);
        for i in 0..=24_000 {
            let r = 10f64.powf(-8.0 + 12.0 * f64::from(i) / 24_000.0);
            let s = r * r;
            let (a, da) = atan_over_radius(s);
            let exact = r.atan() / r;
            let error = (a - exact).abs() / exact;
            if error > worst.0 {
                worst = (error, r);
            }
            // d A / d s by the quotient rule in r, away from r = 0 where it cancels.
            if r > 1e-2 {
                let exact_derivative = (1.0 / (1.0 + s) - exact) / (2.0 * s);
                let error = (da - exact_derivative).abs() / exact_derivative.abs();
                if error > worst_derivative.0 {
                    worst_derivative = (error, r);
                }
            }
        }
        assert!(worst.0 < 8.0 * f64::EPSILON, "A: {worst:?}");
        assert!(worst_derivative.0 < 1e-9, "dA/ds: {worst_derivative:?}");
        let (a, da) = atan_over_radius(0.0);
        assert_eq!(a, 1.0);
        // The rational form's own slope at the axis: -1/3 to its 2.6e-18 (relative) on atan.
        assert!((da + 1.0 / 3.0).abs() < 1e-14, "{da}");
    }

    #[test]
    fn the_tangent_of_an_angle_agrees_with_the_library_one() {
        let mut worst = 0.0f64;
        for i in 0..=100_000 {
            // From 0 to just below pi / 2, both ends of each half included.
            let theta = std::f64::consts::FRAC_PI_2 * f64::from(i) / 100_001.0;
            for theta in [theta, std::f64::consts::FRAC_PI_4, theta.next_up()] {
                let (ours, reference) = (tan_of_angle(theta), theta.tan());
                let error = (ours - reference).abs() / reference.abs().max(f64::MIN_POSITIVE);
                worst = worst.max(if reference == 0.0 { ours.abs() } else { error });
            }
        }
        assert!(worst <= 4.0 * f64::EPSILON, "relative error {worst:e}");
    }

    #[test]
    fn the_fisheye_square_radius_form_agrees_with_the_arctangent_form() {
        let models = [
            Distortion::fisheye(0.05, -0.01, 0.002, 0.0),
            Distortion::fisheye(-0.02, 0.003, -0.0005, 0.0001),
            Distortion::fisheye(0.3, -0.1, 0.02, -0.001),
        ];
        for model in models {
            for i in 0..400 {
                let angle = f64::from(i) * 0.37;
                let radius = 10f64.powf(-6.0 + 7.0 * f64::from(i) / 400.0);
                let p = Vector2::new(angle.cos(), angle.sin()) * radius;
                let (d, j) = model.fisheye_with_jacobian(p);
                let (d2, j2, d_k1) = model.fisheye_with_jacobian_of_square_radius(p, true);
                let (d3, j3, none) = model.fisheye_with_jacobian_of_square_radius(p, false);
                // `d distorted / d k1` beside the point is the one on its own, bit for bit.
                assert_eq!(
                    d_k1.map(f64::to_bits),
                    model.d_distorted_d_k1(p).map(f64::to_bits),
                    "{p:?}"
                );
                assert_eq!((d3, j3, none), (d2, j2, Vector2::zeros()));
                assert!((d - d2).norm() <= 8.0 * f64::EPSILON * d.norm(), "{p:?}");
                assert!(
                    (j - j2).norm() <= 1e-12 * j.norm(),
                    "{p:?}: {j:?} vs {j2:?}"
                );
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let h = 1e-6;
        for (name, model) in strong_models() {
            for p in [Vector2::new(0.3, -0.2), Vector2::new(-0.6, 0.45)] {
                let (_, j) = model.distort_with_jacobian(p);
                for axis in 0..2 {
                    let mut e = Vector2::zeros();
                    e[axis] = h;
                    let numeric = (model.distort(p + e) - model.distort(p - e)) / (2.0 * h);
                    let analytic = j.column(axis);
                    assert!(
                        (numeric - analytic).norm() < 1e-7,
                        "{name} axis {axis}: {numeric:?} vs {analytic:?}"
                    );
                }
                let dk = model.d_distorted_d_k1(p);
                let k1 = model.k1();
                let numeric = (model.with_k1(k1 + h).distort(p) - model.with_k1(k1 - h).distort(p))
                    / (2.0 * h);
                assert!(
                    (numeric - dk).norm() < 1e-7,
                    "{name} k1: {numeric:?} vs {dk:?}"
                );
            }
        }
    }

    #[test]
    fn the_fold_over_radius_of_pure_k1_is_analytic() {
        // g(r) = r (1 + k1 r^2) turns at r = 1 / sqrt(-3 k1), where g = (2/3) r.
        let k1 = -0.4;
        let range = Distortion::standard(k1, 0.0, 0.0, 0.0, 0.0).monotonic_radius();
        let expected = 1.0 / (-3.0 * k1).sqrt();
        assert!((range.undistorted_radius - expected).abs() < 1e-12);
        assert!((range.distorted_radius - 2.0 / 3.0 * expected).abs() < 1e-12);
        // Beyond it the inverse is refused with the valid radius.
        let model = Distortion::standard(k1, 0.0, 0.0, 0.0, 0.0);
        let err = model
            .undistort(Vector2::new(range.distorted_radius * 1.01, 0.0), &range)
            .expect_err("beyond the fold");
        assert!(
            matches!(err, CameraError::BeyondValidRange { valid_radius, .. }
            if (valid_radius - range.distorted_radius).abs() < 1e-15)
        );
        // Pincushion never folds (within the searched radius).
        let pin = Distortion::standard(0.3, 0.1, 0.0, 0.0, 0.0).monotonic_radius();
        assert_eq!(pin.undistorted_radius, MAX_SEARCHED_RADIUS);
    }

    #[test]
    fn coefficients_round_trip_through_files() {
        for (_, model) in strong_models() {
            let json = serde_json::to_string(&model).expect("serialises");
            let back: Distortion = serde_json::from_str(&json).expect("parses");
            assert_eq!(back, model);
        }
        let err = Distortion::from_coefficients("standard", &[0.1, 0.2, 0.3])
            .expect_err("three coefficients");
        assert!(err.to_string().contains("4, 5 or 8"), "{err}");
        assert!(Distortion::from_coefficients("kannala", &[]).is_err());
        assert!(Distortion::from_coefficients("fisheye", &[0.0, f64::NAN, 0.0, 0.0]).is_err());
    }
}
