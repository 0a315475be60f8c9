//! RANSAC over EPnP hypotheses, with local optimisation that refines the focal length.
//!
//! The correspondences are first put in a canonical order (sorted by their 3D, then 2D
//! coordinates), so that the result does not depend on the order they were given in: the same
//! subsets are drawn or enumerated, the same sums formed, and ties go to the first subset in that
//! order. Hypotheses come from EPnP on `sample_size` correspondences at the initial focal length
//! (for 4 and 5 points: P3P on every triple of the sample, general EPnP, and a fixed-focal
//! polish of the best): every subset when there are at most `exhaustive_limit` of them (56
//! five-point subsets of the 8 box corners), otherwise seeded random samples until the standard
//! bound `ln(1 - confidence) / ln(1 - w^k)` for the best inlier ratio `w` is met.
//!
//! Hypotheses are scored by MSAC, `sum min(e_i^2, threshold^2)`. The initial focal length may be
//! well off the true one (a network's prediction), and then no pose at that focal length
//! reprojects every good correspondence within a tight threshold. So each hypothesis (every one
//! when enumerating, each new best when sampling) is locally optimised: the pose and focal
//! length are refined by least squares on its inliers (the focal length only from
//! [`LOCAL_FOCAL_MIN_INLIERS`] inliers on, and only with `refine_focal`), the inliers are taken
//! again under the refined camera, and this repeats while the score improves. Its score is the
//! score after local optimisation. The threshold is by default a fraction of the diagonal of the
//! 2D box of the observed points ([`RansacThreshold::BoxFraction`]), so that it scales with the
//! object's size in the image.

use nalgebra::{Point2, Vector3};
use rand::RngExt as _;

use std::collections::HashMap;

use super::epnp::{Thoroughness, epnp_unchecked};
use super::{
    EpnpBranch, Loss, MIN_CORRESPONDENCES, PrincipalAxes, RefineParams, SolverError,
    check_image_points, is_positive, refine, validate,
};
use crate::camera::{Intrinsics, Pose};
use crate::seed::rng_from_seed;

/// Default inlier threshold: this fraction of the diagonal of the 2D box of the observed points
/// (12 px for an object whose points span a 300 px diagonal), but at least
/// [`MIN_RANSAC_THRESHOLD_PX`].
pub const DEFAULT_RANSAC_THRESHOLD_FRACTION: f64 = 0.04;

/// The least threshold of [`RansacThreshold::BoxFraction`]: a small object's points carry
/// pixel-level noise whatever their spread (with 1 px Gaussian noise per coordinate, 4e-6 of
/// the points lie beyond 5 px: one of 784 in 300 objects).
pub const MIN_RANSAC_THRESHOLD_PX: f64 = 5.0;

/// Rounds of local optimisation of one hypothesis.
const LOCAL_OPTIMIZATION_ROUNDS: usize = 4;

/// Levenberg-Marquardt steps of one round of local optimisation.
const LOCAL_OPTIMIZATION_ITERATIONS: usize = 15;

/// Local optimisation refines the focal length only from this many inliers on (12 equations
/// for 7 unknowns); below, it refines the pose alone.
pub const LOCAL_FOCAL_MIN_INLIERS: usize = 6;

/// Samples of at most this many points get P3P on every triple as hypotheses beside EPnP
/// (EPnP alone is poorly conditioned on so few).
const P3P_SAMPLE_MAX: usize = 5;

/// Attempts at drawing a non-degenerate random sample before a hypothesis counts as failed.
const SAMPLE_ATTEMPTS: usize = 10;

/// The inlier threshold of RANSAC.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum RansacThreshold {
    /// This fraction of the diagonal of the axis-aligned 2D box of the observed points, at
    /// least [`MIN_RANSAC_THRESHOLD_PX`].
    BoxFraction(f64),
    /// A fixed number of pixels.
    Px(f64),
}

impl Default for RansacThreshold {
    fn default() -> Self {
        Self::BoxFraction(DEFAULT_RANSAC_THRESHOLD_FRACTION)
    }
}

impl RansacThreshold {
    /// The threshold in pixels for these observed points.
    pub fn resolve_px(&self, points_2d: &[Point2<f64>]) -> f64 {
        match *self {
            Self::Px(px) => px,
            Self::BoxFraction(fraction) => {
                (fraction * box_diagonal_px(points_2d)).max(MIN_RANSAC_THRESHOLD_PX)
            }
        }
    }

    fn is_valid(&self) -> bool {
        let (Self::Px(v) | Self::BoxFraction(v)) = *self;
        v.is_finite() && is_positive(v)
    }
}

/// The diagonal of the axis-aligned box of the points, in pixels.
pub fn box_diagonal_px(points_2d: &[Point2<f64>]) -> f64 {
    let mut lo = Point2::new(f64::INFINITY, f64::INFINITY);
    let mut hi = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in points_2d {
        lo = Point2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Point2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    if points_2d.is_empty() {
        0.0
    } else {
        (hi - lo).norm()
    }
}

/// Settings of RANSAC.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacParams {
    /// A correspondence is an inlier when its reprojection error is below this.
    pub threshold: RansacThreshold,
    /// Correspondences per hypothesis (at least 4).
    pub sample_size: usize,
    /// The most random hypotheses.
    pub max_iterations: usize,
    /// The probability of having drawn one all-inlier sample that ends random sampling.
    pub confidence: f64,
    /// Enumerate every subset when there are at most this many.
    pub exhaustive_limit: usize,
    /// Locally optimise hypotheses (see the module docs); without it a hypothesis is scored as
    /// EPnP gives it and only the best is refitted on its inliers.
    pub local_optimization: bool,
    /// Whether local optimisation refines the focal length with the pose.
    pub refine_focal: bool,
    /// Seed of the random sampler.
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self {
            threshold: RansacThreshold::default(),
            sample_size: 5,
            max_iterations: 1000,
            confidence: 0.999,
            exhaustive_limit: 1000,
            local_optimization: true,
            refine_focal: true,
            seed: 0,
        }
    }
}

impl RansacParams {
    fn validate(&self) -> Result<(), SolverError> {
        if !self.threshold.is_valid() {
            return Err(SolverError::InvalidParameter {
                name: "threshold",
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

/// The consensus found by RANSAC.
#[derive(Clone, Debug, PartialEq)]
pub struct RansacResult {
    /// The pose of the best hypothesis after local optimisation.
    pub pose: Pose,
    /// Its focal length in pixels (the initial one unless local optimisation refined it).
    pub f_px: f64,
    /// The EPnP branch of the hypothesis.
    pub branch: EpnpBranch,
    /// Whether each correspondence is an inlier of `pose` and `f_px`, in input order.
    pub inliers: Vec<bool>,
    /// How many are.
    pub inlier_count: usize,
    /// Root-mean-square reprojection error of the inliers in pixels.
    pub inlier_rmse_px: f64,
    /// The MSAC score `sum min(e_i^2, threshold^2)` of `pose` and `f_px`.
    pub score: f64,
    /// The inlier threshold in pixels.
    pub threshold_px: f64,
    /// Hypotheses fitted (sampled or enumerated, plus local optimisation refits).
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
    run(points_3d, points_2d, intrinsics, params, exhaustive)
}

/// RANSAC over every `sample_size` subset (deterministic); an error when there are more than
/// `exhaustive_limit` subsets.
pub fn ransac_exhaustive(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    params: &RansacParams,
) -> Result<RansacResult, SolverError> {
    if binomial(points_3d.len(), params.sample_size) > params.exhaustive_limit as u128 {
        return Err(SolverError::InvalidParameter {
            name: "exhaustive_limit",
            reason: "fewer than C(n, sample_size) subsets allowed; use ransac_lo",
        });
    }
    run(points_3d, points_2d, intrinsics, params, true)
}

/// LO-RANSAC with seeded random samples.
pub fn ransac_lo(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    params: &RansacParams,
) -> Result<RansacResult, SolverError> {
    run(points_3d, points_2d, intrinsics, params, false)
}

/// The canonical order of a correspondence set: indices sorted by the 3D point, then the 2D
/// point (IEEE total order on each coordinate). Equal keys are equal correspondences, so the
/// sorted sets of any two orderings are identical.
pub(crate) fn canonical_order(points_3d: &[Vector3<f64>], points_2d: &[Point2<f64>]) -> Vec<usize> {
    let key = |i: usize| {
        let (x, p) = (&points_3d[i], &points_2d[i]);
        [x.x, x.y, x.z, p.x, p.y]
    };
    let mut order: Vec<usize> = (0..points_3d.len()).collect();
    order.sort_by(|&a, &b| {
        let (ka, kb) = (key(a), key(b));
        ka.iter()
            .zip(&kb)
            .map(|(x, y)| x.total_cmp(y))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    order
}

/// `values` in `order`.
pub(crate) fn reorder<T: Copy>(values: &[T], order: &[usize]) -> Vec<T> {
    order.iter().map(|&i| values[i]).collect()
}

/// Flags in canonical order mapped back to input order.
pub(crate) fn restore_order(flags: &[bool], order: &[usize]) -> Vec<bool> {
    let mut out = vec![false; flags.len()];
    for (&flag, &i) in flags.iter().zip(order) {
        out[i] = flag;
    }
    out
}

fn run(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    params: &RansacParams,
    exhaustive: bool,
) -> Result<RansacResult, SolverError> {
    params.validate()?;
    validate(points_3d, points_2d, intrinsics, params.sample_size)?;
    PrincipalAxes::of(points_3d)?;
    check_image_points(points_2d)?;
    let order = canonical_order(points_3d, points_2d);
    let canonical_3d = reorder(points_3d, &order);
    let canonical_2d = reorder(points_2d, &order);
    let threshold_px = params.threshold.resolve_px(&canonical_2d);
    let mut result = ransac_canonical(
        &canonical_3d,
        &canonical_2d,
        intrinsics,
        params,
        threshold_px,
        exhaustive,
    )?;
    result.inliers = restore_order(&result.inliers, &order);
    Ok(result)
}

/// RANSAC on validated correspondences already in canonical order; the inliers come back in
/// that order.
pub(crate) fn ransac_canonical(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    params: &RansacParams,
    threshold_px: f64,
    exhaustive: bool,
) -> Result<RansacResult, SolverError> {
    let n = points_3d.len();
    let k = params.sample_size;
    let mut search = Search {
        points_3d,
        points_2d,
        intrinsics,
        params,
        threshold_sq: threshold_px * threshold_px,
        best: None,
        best_raw_score: f64::INFINITY,
        hypotheses: 0,
        optimized: HashMap::new(),
        p3p_poses: HashMap::new(),
        cache_p3p: exhaustive,
    };
    if exhaustive {
        let mut subset: Vec<usize> = (0..k).collect();
        loop {
            search.try_sample(&subset, true);
            if !next_combination(&mut subset, n) {
                break;
            }
        }
    } else {
        let mut rng = rng_from_seed(params.seed);
        let mut subset = vec![0usize; k];
        let mut iteration = 0;
        while iteration < params.max_iterations.min(search.needed_iterations()) {
            iteration += 1;
            for _ in 0..SAMPLE_ATTEMPTS {
                draw_distinct(&mut rng, n, &mut subset);
                if search.try_sample(&subset, false) {
                    break;
                }
            }
        }
    }
    search.finish(threshold_px, exhaustive)
}

/// The state of a RANSAC search: the best hypothesis so far and its score.
struct Search<'a> {
    points_3d: &'a [Vector3<f64>],
    points_2d: &'a [Point2<f64>],
    intrinsics: &'a Intrinsics,
    params: &'a RansacParams,
    threshold_sq: f64,
    best: Option<Scored>,
    /// The lowest score of a hypothesis before local optimisation (random sampling optimises
    /// only new bests of it).
    best_raw_score: f64,
    hypotheses: usize,
    /// Local optimisation by the inlier set it started from: hypotheses with the same inliers
    /// share it (the first one's, in canonical order). Only looked up, never iterated.
    optimized: HashMap<Vec<bool>, Scored>,
    /// P3P poses by triple, when enumerating (random samples rarely share a triple).
    p3p_poses: HashMap<[usize; 3], Vec<Pose>>,
    cache_p3p: bool,
}

/// A scored hypothesis.
#[derive(Clone, Debug)]
struct Scored {
    pose: Pose,
    f_px: f64,
    branch: EpnpBranch,
    score: f64,
    inliers: Vec<bool>,
    inlier_count: usize,
}

/// MSAC score and inliers of a pose and focal length on a correspondence set.
pub(crate) fn msac(
    points_3d: &[Vector3<f64>],
    points_2d: &[Point2<f64>],
    intrinsics: &Intrinsics,
    pose: &Pose,
    threshold_sq: f64,
) -> (f64, Vec<bool>) {
    let mut score = 0.0;
    let mut inliers = Vec::with_capacity(points_3d.len());
    for (x, p) in points_3d.iter().zip(points_2d) {
        let error_sq = intrinsics
            .project(&pose.transform(x))
            .map_or(f64::INFINITY, |q| (q - p).norm_squared());
        inliers.push(error_sq < threshold_sq);
        score += error_sq.min(threshold_sq);
    }
    (score, inliers)
}

impl Search<'_> {
    fn with_focal(&self, f_px: f64) -> Intrinsics {
        Intrinsics {
            f_px,
            ..*self.intrinsics
        }
    }

    fn score(&self, pose: Pose, f_px: f64, branch: EpnpBranch) -> Scored {
        let (score, inliers) = msac(
            self.points_3d,
            self.points_2d,
            &self.with_focal(f_px),
            &pose,
            self.threshold_sq,
        );
        let inlier_count = inliers.iter().filter(|i| **i).count();
        Scored {
            pose,
            f_px,
            branch,
            score,
            inliers,
            inlier_count,
        }
    }

    /// The P3P poses of a triple (ascending indices), computed once per triple when
    /// enumerating.
    fn p3p_of(&mut self, triple: [usize; 3]) -> Vec<Pose> {
        if let Some(poses) = self.p3p_poses.get(&triple) {
            return poses.clone();
        }
        let bearing = |i: usize| {
            let p = self.points_2d[i];
            Vector3::new(
                (p.x - self.intrinsics.cx) / self.intrinsics.f_px,
                (p.y - self.intrinsics.cy) / self.intrinsics.f_px,
                1.0,
            )
            .normalize()
        };
        let poses = super::p3p::p3p(&triple.map(|i| self.points_3d[i]), &triple.map(bearing));
        if self.cache_p3p {
            self.p3p_poses.insert(triple, poses.clone());
        }
        poses
    }

    /// EPnP on the given indices at the initial focal length, with P3P on every triple of
    /// them when they are few; `None` when the subset is degenerate.
    fn fit(&mut self, indices: &[usize]) -> Option<(Pose, EpnpBranch)> {
        let sample_3d: Vec<Vector3<f64>> = indices.iter().map(|&i| self.points_3d[i]).collect();
        let sample_2d: Vec<Point2<f64>> = indices.iter().map(|&i| self.points_2d[i]).collect();
        self.hypotheses += 1;
        let axes = PrincipalAxes::of(&sample_3d).ok()?;
        check_image_points(&sample_2d).ok()?;
        let mut p3p = Vec::new();
        if indices.len() <= P3P_SAMPLE_MAX {
            let mut sorted = indices.to_vec();
            sorted.sort_unstable();
            for a in 0..sorted.len() {
                for b in a + 1..sorted.len() {
                    for c in b + 1..sorted.len() {
                        p3p.extend(self.p3p_of([sorted[a], sorted[b], sorted[c]]));
                    }
                }
            }
        }
        epnp_unchecked(
            &sample_3d,
            &sample_2d,
            self.intrinsics,
            &axes,
            Thoroughness::Sample(&p3p),
        )
        .ok()
        .map(|s| (s.pose, s.branch))
    }

    /// Scores the hypothesis of one sample (locally optimised when `optimize_all`, or when it
    /// is a new best before optimisation); false when the sample was degenerate.
    fn try_sample(&mut self, subset: &[usize], optimize_all: bool) -> bool {
        let Some((pose, branch)) = self.fit(subset) else {
            return false;
        };
        let mut scored = self.score(pose, self.intrinsics.f_px, branch);
        let new_raw_best = scored.score < self.best_raw_score;
        if new_raw_best {
            self.best_raw_score = scored.score;
        }
        if self.params.local_optimization && (optimize_all || new_raw_best) {
            scored = self.locally_optimize(scored);
        }
        if self.best.as_ref().is_none_or(|b| scored.score < b.score) {
            self.best = Some(scored);
        }
        true
    }

    /// Least squares on the inliers of a hypothesis (pose, and focal length when there are
    /// enough inliers), inliers taken again, while the score improves.
    fn locally_optimize(&mut self, start: Scored) -> Scored {
        if let Some(done) = self.optimized.get(&start.inliers) {
            return if done.score < start.score {
                done.clone()
            } else {
                start
            };
        }
        let key = start.inliers.clone();
        let mut current = start;
        for _ in 0..LOCAL_OPTIMIZATION_ROUNDS {
            if current.inlier_count < MIN_CORRESPONDENCES {
                break;
            }
            let Some((pose, f_px)) = self.refit(&current) else {
                break;
            };
            let next = self.score(pose, f_px, current.branch);
            if next.score >= current.score {
                break;
            }
            let same_inliers = next.inliers == current.inliers;
            current = next;
            if same_inliers {
                break;
            }
        }
        self.optimized.insert(key, current.clone());
        current
    }

    /// The least-squares pose (and focal length) on the inliers of a hypothesis.
    fn refit(&mut self, hypothesis: &Scored) -> Option<(Pose, f64)> {
        let (sel_3d, sel_2d): (Vec<Vector3<f64>>, Vec<Point2<f64>>) = self
            .points_3d
            .iter()
            .zip(self.points_2d)
            .zip(&hypothesis.inliers)
            .filter(|(_, inlier)| **inlier)
            .map(|((x, p), _)| (*x, *p))
            .unzip();
        self.hypotheses += 1;
        let params = RefineParams {
            loss: Loss::Squared,
            refine_focal: self.params.refine_focal
                && hypothesis.inlier_count >= LOCAL_FOCAL_MIN_INLIERS,
            max_iterations: LOCAL_OPTIMIZATION_ITERATIONS,
            ..RefineParams::default()
        };
        let start = self.with_focal(hypothesis.f_px);
        refine(&sel_3d, &sel_2d, &start, &hypothesis.pose, &params)
            .ok()
            .map(|r| (r.pose(), r.f_px))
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

    fn finish(mut self, threshold_px: f64, exhaustive: bool) -> Result<RansacResult, SolverError> {
        let required = self.params.sample_size.max(MIN_CORRESPONDENCES);
        // Without local optimisation, the best hypothesis is still refitted on its inliers.
        if !self.params.local_optimization
            && let Some(best) = self.best.take()
        {
            self.best = Some(self.locally_optimize(best));
        }
        let best_count = self.best.as_ref().map_or(0, |b| b.inlier_count);
        let Some(best) = self.best.filter(|_| best_count >= required) else {
            return Err(SolverError::NoConsensus {
                required,
                best: best_count,
            });
        };
        let k = Intrinsics {
            f_px: best.f_px,
            ..*self.intrinsics
        };
        let mut sum = 0.0;
        for ((x, p), _) in self
            .points_3d
            .iter()
            .zip(self.points_2d)
            .zip(&best.inliers)
            .filter(|(_, inlier)| **inlier)
        {
            if let Some(q) = k.project(&best.pose.transform(x)) {
                sum += (q - p).norm_squared();
            }
        }
        Ok(RansacResult {
            pose: best.pose,
            f_px: best.f_px,
            branch: best.branch,
            inlier_rmse_px: (sum / best.inlier_count as f64).sqrt(),
            inliers: best.inliers,
            inlier_count: best.inlier_count,
            score: best.score,
            threshold_px,
            hypotheses: self.hypotheses,
            exhaustive,
        })
    }
}

/// `C(n, k)`, saturating.
pub(crate) fn binomial(n: usize, k: usize) -> u128 {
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

    #[test]
    fn canonical_order_does_not_depend_on_the_input_order() {
        let p3: Vec<Vector3<f64>> = (0..6)
            .map(|i| Vector3::new(f64::from(i % 3), f64::from(i), -f64::from(i)))
            .collect();
        let p2: Vec<Point2<f64>> = (0..6).map(|i| Point2::new(f64::from(i), 1.0)).collect();
        let shuffled = [4usize, 1, 5, 0, 3, 2];
        let s3 = reorder(&p3, &shuffled);
        let s2 = reorder(&p2, &shuffled);
        let a = reorder(&p3, &canonical_order(&p3, &p2));
        let b = reorder(&s3, &canonical_order(&s3, &s2));
        assert_eq!(a, b);
        let flags: Vec<bool> = (0..6).map(|i| i % 2 == 0).collect();
        let order = canonical_order(&s3, &s2);
        let canonical_flags = reorder(&flags, &order);
        assert_eq!(restore_order(&canonical_flags, &order), flags);
    }

    #[test]
    fn the_default_threshold_scales_with_the_points() {
        let small = [Point2::new(0.0, 0.0), Point2::new(75.0, 100.0)];
        let large = [Point2::new(0.0, 0.0), Point2::new(300.0, 400.0)];
        let t = RansacThreshold::default();
        assert!((t.resolve_px(&small) - 125.0 * DEFAULT_RANSAC_THRESHOLD_FRACTION).abs() < 1e-12);
        let tiny = [Point2::new(0.0, 0.0), Point2::new(3.0, 4.0)];
        assert_eq!(t.resolve_px(&tiny), MIN_RANSAC_THRESHOLD_PX);
        assert!((t.resolve_px(&large) - 500.0 * DEFAULT_RANSAC_THRESHOLD_FRACTION).abs() < 1e-12);
        assert_eq!(RansacThreshold::Px(8.0).resolve_px(&large), 8.0);
        assert!(!RansacThreshold::Px(0.0).is_valid());
    }
}
