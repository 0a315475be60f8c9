//! Seeded parameter sampling for the procedural families: documented ranges, and a sampler that
//! records every named value it draws, so that each model carries its own parameter summary.

use std::collections::BTreeMap;

use rand::RngExt as _;

use crate::mesh::normalise::SizePrior;
use crate::seed::{SynthRng, rng_from_seed};

/// A closed range `[min, max]` of a continuous model parameter (metres, radians or a ratio, as
/// the constant's name says).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamRange {
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl ParamRange {
    /// The range `[min, max]`.
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    /// Whether `value` lies in the range.
    pub fn contains(&self, value: f64) -> bool {
        (self.min..=self.max).contains(&value)
    }

    /// The value a fraction `t` of the way from `min` to `max`.
    pub fn lerp(&self, t: f64) -> f64 {
        self.min + (self.max - self.min) * t
    }
}

/// Slack of [`DimsRange::contains`]: mesh positions are f32, so a dimension at a limit may
/// differ from it by rounding, metres.
pub const DIMS_ROUNDING_M: f64 = 1e-5;

/// The per-axis limits of a family's 3D box `(dx, dy, dz)`, in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DimsRange {
    /// Smallest `(dx, dy, dz)`.
    pub min_m: [f64; 3],
    /// Largest `(dx, dy, dz)`.
    pub max_m: [f64; 3],
}

impl DimsRange {
    /// Whether every dimension lies within its limits, up to the f32 rounding of mesh
    /// positions ([`DIMS_ROUNDING_M`]).
    pub fn contains(&self, dims_m: [f64; 3]) -> bool {
        (0..3).all(|a| {
            (self.min_m[a] - DIMS_ROUNDING_M..=self.max_m[a] + DIMS_ROUNDING_M).contains(&dims_m[a])
        })
    }
}

/// A family's box limits as the size prior that scales library models of its category into
/// the same range (the conversion lives here so that `mesh` never depends on `procedural`).
impl From<DimsRange> for SizePrior {
    fn from(range: DimsRange) -> Self {
        Self {
            min_m: range.min_m,
            max_m: range.max_m,
        }
    }
}

/// Draws model parameters from one seeded stream and records the named ones.
pub(crate) struct Sampler {
    rng: SynthRng,
    parameters: BTreeMap<&'static str, f64>,
}

impl Sampler {
    /// A sampler whose every draw is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: rng_from_seed(seed),
            parameters: BTreeMap::new(),
        }
    }

    /// A uniform draw from `range`, recorded under `name`.
    pub fn uniform(&mut self, name: &'static str, range: ParamRange) -> f64 {
        let value = range.lerp(self.unit());
        self.parameters.insert(name, value);
        value
    }

    /// Records a derived value under `name`.
    pub fn record(&mut self, name: &'static str, value: f64) {
        self.parameters.insert(name, value);
    }

    /// An unrecorded uniform draw from `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        self.rng.random::<f64>()
    }

    /// An unrecorded uniform draw from `[lo, hi)`.
    pub fn between(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// A uniform integer in `[lo, hi]`, recorded under `name`.
    pub fn count(&mut self, name: &'static str, lo: usize, hi: usize) -> usize {
        let value = if hi <= lo {
            lo
        } else {
            self.rng.random_range(lo..=hi)
        };
        self.parameters.insert(name, value as f64);
        value
    }

    /// One of `options`, drawn with probability proportional to its weight.
    pub fn pick<T: Copy, const N: usize>(&mut self, options: &[(T, f64); N]) -> T {
        const { assert!(N > 0, "pick needs at least one option") };
        let total: f64 = options.iter().map(|(_, w)| w.max(0.0)).sum();
        let mut remaining = self.unit() * total;
        for &(option, weight) in options {
            remaining -= weight.max(0.0);
            if remaining < 0.0 {
                return option;
            }
        }
        options[N - 1].0
    }

    /// The named values drawn so far.
    pub fn into_parameters(self) -> BTreeMap<&'static str, f64> {
        self.parameters
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_stay_in_range_and_repeat_for_a_seed() {
        let range = ParamRange::new(0.25, 0.75);
        let mut a = Sampler::new(7);
        let mut b = Sampler::new(7);
        for _ in 0..1000 {
            let x = a.uniform("x", range);
            assert!(range.contains(x), "{x} outside {range:?}");
            assert_eq!(x, b.uniform("x", range));
            let n = a.count("n", 2, 4);
            assert!((2..=4).contains(&n));
            assert_eq!(n, b.count("n", 2, 4));
        }
        assert_eq!(a.into_parameters().len(), 2);
    }

    #[test]
    fn pick_follows_the_weights() {
        let mut s = Sampler::new(3);
        let options = [(0usize, 1.0), (1, 3.0), (2, 0.0)];
        let mut counts = [0usize; 3];
        for _ in 0..4000 {
            counts[s.pick(&options)] += 1;
        }
        assert_eq!(counts[2], 0, "a zero weight is never drawn");
        let share = counts[1] as f64 / 4000.0;
        assert!(
            (share - 0.75).abs() < 0.03,
            "share of weight 3 of 4: {share}"
        );
    }
}
