//! RANSAC over EPnP hypotheses with the focal length held at its predicted value.
//!
//! Hypotheses come from EPnP on `sample_size` correspondences: every subset when there are at
//! most `exhaustive_limit` of them (56 five-point subsets of the 8 box corners), otherwise seeded
//! random samples until the standard bound `ln(1 - confidence) / ln(1 - w^k)` for the best inlier
//! ratio `w` is met. Hypotheses are scored by MSAC, `sum min(e_i^2, threshold^2)`, and each new
//! best is locally optimised (LO-RANSAC): EPnP on all of its inliers, repeated while the score
//! improves. The result is the EPnP pose on the inliers of the best hypothesis.

use nalgebra::{Point2, Vector3};
use rand::RngExt as _;

use super::epnp::{Thoroughness, epnp_unchecked};
use super::{
    EpnpBranch, MIN_CORRESPONDENCES, PrincipalAxes, SolverError, check_image_points, validate,
};
use crate::camera::{Intrinsics, Pose};
use crate::seed::rng_from_seed;

/// Rounds of local optimisation after each new best hypothesis.
const LOCAL_OPTIMIZATION_ROUNDS: usize = 4;

/// Attempts at drawing a non-degenerate random sample before a hypothesis counts as failed.
const SAMPLE_ATTEMPTS: usize = 10;

/// Settings of RANSAC.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacParams {
    /// A correspondence is an inlier when its reprojection error is below this, in pixels.
    pub threshold_px: f64,
    /// Correspondences per hypothesis (at least 4).
    pub sample_size: usize,
    /// The most random hypotheses.
    pub max_iterations: usize,
    /// The probability of having drawn one all-inlier sample that ends random sampling.
    pub confidence: f64,
    /// Enumerate every subset when there are at most this many.
    pub exhaustive_limit: usize,
    /// Refit EPnP on the inliers of each new best hypothesis (LO-RANSAC).
    pub local_optimization: bool,
    /// Seed of the random sampler.
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self {
            threshold_px: 8.0,
            sample_size: 5,
            max_iterations: 1000,
            confidence: 0.999,
            exhaustive_limit: 1000,
            local_optimization: true,
            seed: 0,
        }
    }
}

impl RansacParams {
    fn validate(&self) -> Result<(), SolverError> {
        if !(self.threshold_px.is_finite() && self.threshold_px > 0.0) {
            return Err(SolverError::InvalidParameter {
                name: "threshold_px",
                reason: "must be a positive finite number",
            });
        }
        if self.sample_size < MIN_CORRESPONDENCES {
            return Err(SolverError::InvalidParameter {
                name: "sample_size",
                reason: "must be at least 4",
            });
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return Err(SolverError::InvalidParameter {
                name: "confidence",
                reason: "must lie in (0, 1)",
            });
        }
        Ok(())
    }
}

/// The consensus pose found by RANSAC.
#[derive(Clone, Debug, PartialEq)]
pub struct RansacResult {
    /// EPnP on the inliers of the best hypothesis.
    pub pose: Pose,
    /// The EPnP branch of `pose`.
    pub branch: EpnpBranch,
    /// Whether each correspondence is an inlier of `pose`.
    pub inliers: Vec<bool>,
    /// How many are.
    pub inlier_count: usize,
    /// Root-mean-square reprojection error of the inliers in pixels.
    pub inlier_rmse_px: f64,
    /// Hypotheses scored (sampled or enumerated, plus local optimisation refits).
    pub hypotheses: usize,
    /// Whether every subset was enumerated.
    pub exhaustive: bool,
}

/// RANSAC: exhaustive when `C(n, sample_size) <= exhaustive_limit`, LO-RANSAC otherwise.
pub fn ransac(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    params: &RansacParams,
) -> Result<RansacResult, SolverError> {
    let exhaustive =
        binomial(points_3d.len(), params.sample_size) <= params.exhaustive_limit as u128;
    if exhaustive {
        ransac_exhaustive(points_3d, points_2d, intrinsics, params)
    } else {
        ransac_lo(points_3d, points_2d, intrinsics, params)
    }
}

/// RANSAC over every `sample_size` subset (deterministic); an error when there are more than
/// `exhaustive_limit` subsets.
pub fn ransac_exhaustive(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    params: &RansacParams,
) -> Result<RansacResult, SolverError> {
    check_input(points_3d, points_2d, intrinsics, params)?;
    let n = points_3d.len();
    let k = params.sample_size;
    if binomial(n, k) > params.exhaustive_limit as u128 {
        return Err(SolverError::InvalidParameter {
            name: "exhaustive_limit",
            reason: "fewer than C(n, sample_size) subsets allowed; use ransac_lo",
        });
    }
    let mut search = Search::new(points_3d, points_2d, intrinsics, params);
    let mut subset: Vec<usize> = (0..k).collect();
    loop {
        search.try_sample(&subset);
        if !next_combination(&mut subset, n) {
            break;
        }
    }
    search.finish(true)
}

/// LO-RANSAC with seeded random samples.
pub fn ransac_lo(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    params: &RansacParams,
) -> Result<RansacResult, SolverError> {
    check_input(points_3d, points_2d, intrinsics, params)?;
    let n = points_3d.len();
    let k = params.sample_size;
    let mut rng = rng_from_seed(params.seed);
    let mut search = Search::new(points_3d, points_2d, intrinsics, params);
    let mut subset = vec![0usize; k];
    let mut iteration = 0;
    while iteration < params.max_iterations.min(search.needed_iterations()) {
        iteration += 1;
        for _ in 0..SAMPLE_ATTEMPTS {
            draw_distinct(&mut rng, n, &mut subset);
            if search.try_sample(&subset) {
                break;
            }
        }
    }
    search.finish(false)
}

fn check_input(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    params: &RansacParams,
) -> Result<(), SolverError> {
    params.validate()?;
    validate(points_3d, points_2d, intrinsics, params.sample_size)?;
    PrincipalAxes::of(points_3d)?;
    check_image_points(points_2d)?;
    Ok(())
}

/// The state of a RANSAC search: the best hypothesis so far and its score.
struct Search<'a> {
    points_3d: &'a [Vector3<f64>],
    points_2d: &'a [Point2<f64>],
    intrinsics: &'a Intrinsics,
    params: &'a RansacParams,
    best: Option<Scored>,
    hypotheses: usize,
    sample_3d: Vec<Vector3<f64>>,
    sample_2d: Vec<Point2<f64>>,
}

#[derive(Clone, Debug)]
struct Scored {
    pose: Pose,
    branch: EpnpBranch,
    score: f64,
    inliers: Vec<bool>,
    inlier_count: usize,
}

impl<'a> Search<'a> {
    fn new(
        points_3d: &'a [Vector3<f64>],
        points_2d: &'a [Point2<f64>],
        intrinsics: &'a Intrinsics,
        params: &'a RansacParams,
    ) -> Self {
        Self {
            points_3d,
            points_2d,
            intrinsics,
            params,
            best: None,
            hypotheses: 0,
            sample_3d: Vec::new(),
            sample_2d: Vec::new(),
        }
    }

    /// MSAC score and inliers of a pose.
    fn score(&self, pose: Pose, branch: EpnpBranch) -> Scored {
        let threshold_sq = self.params.threshold_px * self.params.threshold_px;
        let mut score = 0.0;
        let mut inliers = Vec::with_capacity(self.points_3d.len());
        let mut inlier_count = 0;
        for (x, p) in self.points_3d.iter().zip(self.points_2d) {
            let error_sq = self
                .intrinsics
                .project(&pose.transform(x))
                .map_or(f64::INFINITY, |q| (q - p).norm_squared());
            let inlier = error_sq < threshold_sq;
            inlier_count += usize::from(inlier);
            inliers.push(inlier);
            score += error_sq.min(threshold_sq);
        }
        Scored {
            pose,
            branch,
            score,
            inliers,
            inlier_count,
        }
    }

    /// EPnP on the given indices; `None` when the subset is degenerate.
    fn fit(&mut self, indices: impl Iterator<Item = usize>) -> Option<(Pose, EpnpBranch)> {
        self.sample_3d.clear();
        self.sample_2d.clear();
        for i in indices {
            self.sample_3d.push(self.points_3d[i]);
            self.sample_2d.push(self.points_2d[i]);
        }
        self.hypotheses += 1;
        let thoroughness = if self.sample_3d.len() == self.params.sample_size {
            Thoroughness::Sample
        } else {
            Thoroughness::Full
        };
        let axes = PrincipalAxes::of(&self.sample_3d).ok()?;
        check_image_points(&self.sample_2d).ok()?;
        epnp_unchecked(
            &self.sample_3d,
            &self.sample_2d,
            self.intrinsics,
            &axes,
            thoroughness,
        )
        .ok()
        .map(|s| (s.pose, s.branch))
    }

    /// Scores the hypothesis of one sample; false when the sample was degenerate.
    fn try_sample(&mut self, subset: &[usize]) -> bool {
        let Some((pose, branch)) = self.fit(subset.iter().copied()) else {
            return false;
        };
        let scored = self.score(pose, branch);
        if self.best.as_ref().is_none_or(|b| scored.score < b.score) {
            self.best = Some(scored);
            if self.params.local_optimization {
                self.locally_optimize();
            }
        }
        true
    }

    /// EPnP on the inliers of the best hypothesis, while that improves its score.
    fn locally_optimize(&mut self) {
        for _ in 0..LOCAL_OPTIMIZATION_ROUNDS {
            let Some(best) = self.best.as_ref() else {
                return;
            };
            if best.inlier_count < MIN_CORRESPONDENCES {
                return;
            }
            let inliers = best.inliers.clone();
            let best_score = best.score;
            let indices = inliers
                .iter()
                .enumerate()
                .filter_map(|(i, &inlier)| inlier.then_some(i));
            let Some((pose, branch)) = self.fit(indices) else {
                return;
            };
            let scored = self.score(pose, branch);
            if scored.score < best_score {
                self.best = Some(scored);
            } else {
                return;
            }
        }
    }

    /// Random hypotheses needed for `confidence` at the best inlier ratio so far.
    fn needed_iterations(&self) -> usize {
        let Some(best) = self.best.as_ref() else {
            return usize::MAX;
        };
        let ratio = best.inlier_count as f64 / self.points_3d.len() as f64;
        let all_inlier = ratio.powi(self.params.sample_size as i32);
        if all_inlier >= 1.0 {
            return 0;
        }
        if all_inlier <= 0.0 {
            return usize::MAX;
        }
        let needed = (1.0 - self.params.confidence).ln() / (1.0 - all_inlier).ln();
        if needed.is_finite() {
            needed.ceil() as usize
        } else {
            usize::MAX
        }
    }

    fn finish(mut self, exhaustive: bool) -> Result<RansacResult, SolverError> {
        let required = self.params.sample_size.max(MIN_CORRESPONDENCES);
        let best_count = self.best.as_ref().map_or(0, |b| b.inlier_count);
        if best_count < required {
            return Err(SolverError::NoConsensus {
                required,
                best: best_count,
            });
        }
        // A final refit on the inliers when local optimisation did not already do it.
        if !self.params.local_optimization {
            self.locally_optimize();
        }
        let Some(best) = self.best else {
            return Err(SolverError::NoConsensus { required, best: 0 });
        };
        let inlier_rmse_px = {
            let mut sum = 0.0;
            for ((x, p), _) in self
                .points_3d
                .iter()
                .zip(self.points_2d)
                .zip(&best.inliers)
                .filter(|(_, inlier)| **inlier)
            {
                if let Some(q) = self.intrinsics.project(&best.pose.transform(x)) {
                    sum += (q - p).norm_squared();
                }
            }
            (sum / best.inlier_count as f64).sqrt()
        };
        Ok(RansacResult {
            pose: best.pose,
            branch: best.branch,
            inliers: best.inliers,
            inlier_count: best.inlier_count,
            inlier_rmse_px,
            hypotheses: self.hypotheses,
            exhaustive,
        })
    }
}

/// `C(n, k)`, saturating.
fn binomial(n: usize, k: usize) -> u128 {
    if k > n {
        return 0;
    }
    let k = k.min(n - k);
    let mut c: u128 = 1;
    for i in 0..k {
        c = c.saturating_mul((n - i) as u128) / (i as u128 + 1);
    }
    c
}

/// Advances a sorted k-subset of `0..n` to the next in lexicographic order; false after the last.
fn next_combination(subset: &mut [usize], n: usize) -> bool {
    let k = subset.len();
    let mut i = k;
    while i > 0 {
        i -= 1;
        if subset[i] < n - k + i {
            subset[i] += 1;
            for j in i + 1..k {
                subset[j] = subset[j - 1] + 1;
            }
            return true;
        }
    }
    false
}

/// Fills `out` with distinct indices from `0..n` (rejection sampling; `out.len() <= n`).
fn draw_distinct(rng: &mut crate::seed::SynthRng, n: usize, out: &mut [usize]) {
    for i in 0..out.len() {
        loop {
            let candidate = rng.random_range(0..n);
            if !out[..i].contains(&candidate) {
                out[i] = candidate;
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn combinations_are_enumerated_once() {
        let mut subset: Vec<usize> = (0..5).collect();
        let mut count = 1;
        while next_combination(&mut subset, 8) {
            count += 1;
            assert!(subset.windows(2).all(|w| w[0] < w[1]));
        }
        assert_eq!(count, 56);
        assert_eq!(binomial(8, 5), 56);
        assert_eq!(binomial(784, 5), 2_436_963_184_656);
        assert_eq!(binomial(3, 5), 0);
    }
}
