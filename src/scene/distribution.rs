//! The distributions a scene file draws from: `[min, max]` intervals (uniform) and the
//! focal-length distributions (log-uniform, truncated log-normal, constant).
//!
//! Every draw consumes exactly one `f64` from the RNG (one `next_u64`), whatever the
//! distribution, so that changing a distribution never shifts the draws that follow it.

use rand::{Rng, RngExt as _};
use serde::{Deserialize, Serialize};

/// A closed interval `[min, max]`, written `[min, max]` in scene files and drawn uniformly.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<f64>", into = "[f64; 2]")]
pub struct Interval {
    /// The lower bound.
    pub min: f64,
    /// The upper bound (`>= min` in a validated scene).
    pub max: f64,
}

impl Interval {
    /// The interval `[min, max]`.
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    /// The point a fraction `u` in `[0, 1]` of the way from `min` to `max`.
    pub fn lerp(&self, u: f64) -> f64 {
        self.min + (self.max - self.min) * u
    }

    /// A uniform draw from the interval (one RNG draw).
    pub fn sample(&self, rng: &mut (impl Rng + ?Sized)) -> f64 {
        self.lerp(unit(rng))
    }

    /// The interval with both bounds converted from degrees to radians.
    pub fn to_radians(&self) -> Self {
        Self::new(self.min.to_radians(), self.max.to_radians())
    }

    /// Whether `value` lies in `[min, max]`.
    pub fn contains(&self, value: f64) -> bool {
        (self.min..=self.max).contains(&value)
    }
}

impl From<[f64; 2]> for Interval {
    fn from([min, max]: [f64; 2]) -> Self {
        Self::new(min, max)
    }
}

/// A scene-file array that is not `[min, max]`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("expected [min, max] (2 numbers), got {count} number{}", if *count == 1 { "" } else { "s" })]
pub struct IntervalLengthError {
    /// How many numbers the array holds.
    pub count: usize,
}

/// Exactly two numbers: a longer or shorter array is an error, never truncated.
impl TryFrom<Vec<f64>> for Interval {
    type Error = IntervalLengthError;

    fn try_from(values: Vec<f64>) -> Result<Self, Self::Error> {
        match values.as_slice() {
            &[min, max] => Ok(Self::new(min, max)),
            _ => Err(IntervalLengthError {
                count: values.len(),
            }),
        }
    }
}

impl From<Interval> for [f64; 2] {
    fn from(interval: Interval) -> Self {
        [interval.min, interval.max]
    }
}

/// A uniform draw from `[0, 1)` (one `next_u64`).
pub(crate) fn unit(rng: &mut (impl Rng + ?Sized)) -> f64 {
    rng.random::<f64>()
}

/// The distribution of the focal length in millimetres on the 32 mm sensor
/// (`camera.focal_mm` in scene files, told apart by its `distribution` key).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "distribution", rename_all = "kebab-case", deny_unknown_fields)]
#[non_exhaustive]
pub enum FocalDistribution {
    /// `ln f` uniform on `[ln min, ln max]`: every zoom factor equally likely; median
    /// `sqrt(min * max)`.
    LogUniform {
        /// Smallest focal length, mm.
        min: f64,
        /// Largest focal length, mm.
        max: f64,
    },
    /// `ln f` normal with mean `ln median` and standard deviation `sigma`, truncated to
    /// `[min, max]` (drawn by inverting the truncated CDF, so one draw per sample).
    LogNormal {
        /// Median of the untruncated distribution, mm.
        median: f64,
        /// Standard deviation of `ln f` (dimensionless).
        sigma: f64,
        /// Smallest focal length, mm.
        min: f64,
        /// Largest focal length, mm.
        max: f64,
    },
    /// Always the same focal length.
    Constant {
        /// The focal length, mm.
        value: f64,
    },
}

impl Default for FocalDistribution {
    fn default() -> Self {
        Self::LogUniform {
            min: 18.0,
            max: 135.0,
        }
    }
}

impl FocalDistribution {
    /// The smallest and largest focal length the distribution can produce, mm.
    pub fn bounds_mm(&self) -> Interval {
        match *self {
            Self::LogUniform { min, max } | Self::LogNormal { min, max, .. } => {
                Interval::new(min, max)
            }
            Self::Constant { value } => Interval::new(value, value),
        }
    }

    /// A focal length in millimetres (one RNG draw, also for `Constant`).
    pub fn sample_mm(&self, rng: &mut (impl Rng + ?Sized)) -> f64 {
        let u = unit(rng);
        self.quantile_mm(u)
    }

    /// The focal length at cumulative probability `u` in `[0, 1]`, mm: the inverse CDF, which
    /// `sample_mm` applies to a uniform draw. The result is clamped to [`Self::bounds_mm`].
    pub fn quantile_mm(&self, u: f64) -> f64 {
        match *self {
            Self::LogUniform { min, max } => {
                let log_f = min.ln() + (max.ln() - min.ln()) * u;
                log_f.exp().clamp(min, max)
            }
            Self::LogNormal {
                median,
                sigma,
                min,
                max,
            } => {
                let p_min = normal_cdf((min / median).ln() / sigma);
                let p_max = normal_cdf((max / median).ln() / sigma);
                let p = p_min + (p_max - p_min) * u;
                (median * (sigma * normal_quantile(p)).exp()).clamp(min, max)
            }
            Self::Constant { value } => value,
        }
    }
}

/// The standard normal CDF `Phi(x) = erfc(-x / sqrt 2) / 2`.
///
/// Uses the Chebyshev fit of `erfc` from Numerical Recipes (`erfcc`, fractional error below
/// 1.2e-7 everywhere), which is ample for placing truncation bounds.
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// The standard normal quantile `Phi^-1(p)` for `p` in `(0, 1)`; `-inf` / `+inf` at 0 / 1.
///
/// Acklam's rational approximation (relative error below 1.15e-9).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const P_LOW: f64 = 0.024_25;

    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    let tail = |q: f64| {
        let q = (-2.0 * q.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < P_LOW {
        tail(p)
    } else if p > 1.0 - P_LOW {
        -tail(1.0 - p)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng as _;

    use super::*;
    use crate::seed::SynthRng;

    /// Reference values of Phi from standard tables (9 digits).
    const PHI_TABLE: [(f64, f64); 5] = [
        (0.0, 0.5),
        (1.0, 0.841_344_746),
        (-2.0, 0.022_750_132),
        (2.5, 0.993_790_335),
        (-3.5, 0.000_232_629),
    ];

    #[test]
    fn normal_cdf_matches_tables() {
        for (x, phi) in PHI_TABLE {
            let got = normal_cdf(x);
            assert!(
                (got - phi).abs() < 1e-7 * phi.max(1e-3) + 1e-9,
                "Phi({x}) = {got}, table {phi}"
            );
        }
    }

    #[test]
    fn normal_quantile_inverts_the_cdf() {
        for i in 1..1000 {
            let p = f64::from(i) / 1000.0;
            let x = normal_quantile(p);
            assert!((normal_cdf(x) - p).abs() < 1e-6, "p = {p}, x = {x}");
        }
        for p in [1e-12, 1e-6, 1.0 - 1e-6] {
            let x = normal_quantile(p);
            assert!(
                ((normal_cdf(x) - p) / p.min(1.0 - p)).abs() < 1e-4,
                "p = {p}"
            );
        }
        assert_eq!(normal_quantile(0.0), f64::NEG_INFINITY);
        assert_eq!(normal_quantile(1.0), f64::INFINITY);
    }

    #[test]
    fn log_normal_truncated_median_matches_the_quantile() {
        // An asymmetric window: 1 sigma below, 2 sigma above the median.
        let (median, sigma) = (50.0_f64, 0.4_f64);
        let dist = FocalDistribution::LogNormal {
            median,
            sigma,
            min: median * (-sigma).exp(),
            max: median * (2.0 * sigma).exp(),
        };
        let mut rng = SynthRng::seed_from_u64(3);
        let mut draws: Vec<f64> = (0..10_000).map(|_| dist.sample_mm(&mut rng)).collect();
        let bounds = dist.bounds_mm();
        assert!(draws.iter().all(|&f| bounds.contains(f)));
        draws.sort_by(f64::total_cmp);
        let empirical = draws[draws.len() / 2];
        let expected = dist.quantile_mm(0.5);
        // The truncated median lies above the untruncated one for this window.
        assert!(expected > median);
        assert!(
            (empirical / expected - 1.0).abs() < 0.02,
            "{empirical} vs {expected}"
        );
    }

    #[test]
    fn quantiles_hit_the_bounds() {
        let dists = [
            FocalDistribution::LogUniform {
                min: 18.0,
                max: 135.0,
            },
            FocalDistribution::LogNormal {
                median: 40.0,
                sigma: 0.5,
                min: 20.0,
                max: 120.0,
            },
        ];
        for dist in dists {
            let b = dist.bounds_mm();
            assert!(
                (dist.quantile_mm(0.0) - b.min).abs() < 1e-6 * b.min,
                "{dist:?}"
            );
            assert!(
                (dist.quantile_mm(1.0) - b.max).abs() < 1e-6 * b.max,
                "{dist:?}"
            );
        }
    }
}
