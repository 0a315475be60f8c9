//! RANSAC in Stage 2: independent of the order of the correspondences, never worse than no
//! RANSAC on data without outliers, and still right with outliers, with the initial focal
//! length well off the true one.

use nalgebra::Point2;
use rand::RngExt as _;
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;

use synth::camera::Intrinsics;
use synth::metrics::rotation_error_rad;
use synth::solver::{
    self, RansacChoice, RansacParams, RansacThreshold, Stage2Params, Stage2Result,
};

use crate::solver::{Range, Scene, Shape, gaussian, random_scene, relative_errors};

fn add_noise(rng: &mut ChaCha8Rng, points: &mut [Point2<f64>], sigma_px: f64) {
    for p in points {
        p.x += sigma_px * gaussian(rng);
        p.y += sigma_px * gaussian(rng);
    }
}

/// Moves the first `count` image points 30 to 60 px in a random direction.
fn move_points(rng: &mut ChaCha8Rng, points: &mut [Point2<f64>], count: usize) {
    for p in points.iter_mut().take(count) {
        let angle = rng.random_range(0.0..std::f64::consts::TAU);
        let distance = rng.random_range(30.0..60.0);
        p.x += distance * angle.cos();
        p.y += distance * angle.sin();
    }
}

fn with_focal(k: &Intrinsics, factor: f64) -> Intrinsics {
    Intrinsics {
        f_px: k.f_px * factor,
        ..*k
    }
}

fn ransac_params(seed: u64) -> Stage2Params {
    Stage2Params {
        ransac: Some(RansacParams {
            seed,
            ..RansacParams::default()
        }),
        ..Stage2Params::default()
    }
}

fn solve(scene: &Scene, start: &Intrinsics, params: &Stage2Params) -> Stage2Result {
    solver::solve(&scene.points_3d, &scene.points_2d, start, params).expect("solvable")
}

/// A permutation of `0..n` drawn by Fisher-Yates.
fn permutation(rng: &mut ChaCha8Rng, n: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    order
}

/// The same correspondences in another order give the same pose and focal length (1e-9
/// relative) and the same inliers: box corners with 2 moved corners (40 objects) and dense
/// points with 20% moved (6 objects), the initial focal length 15% off.
#[test]
fn ransac_does_not_depend_on_the_order_of_the_correspondences() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let cases = [(Shape::BoxCorners, 40, 2), (Shape::Dense, 6, 157)];
    for (shape, objects, moved) in cases {
        for trial in 0..objects {
            let mut scene = random_scene(&mut rng, shape, Range::Near);
            add_noise(&mut rng, &mut scene.points_2d, 1.0);
            move_points(&mut rng, &mut scene.points_2d, moved);
            let factor = if trial % 2 == 0 { 0.85 } else { 1.15 };
            let start = with_focal(&scene.intrinsics, factor);
            let params = ransac_params(3);
            let a = solve(&scene, &start, &params);
            let order = permutation(&mut rng, scene.points_3d.len());
            let shuffled = Scene {
                points_3d: order.iter().map(|&i| scene.points_3d[i]).collect(),
                points_2d: order.iter().map(|&i| scene.points_2d[i]).collect(),
                ..scene.clone()
            };
            let b = solve(&shuffled, &start, &params);
            let rotation = rotation_error_rad(&a.rotation, &b.rotation);
            let translation = (a.translation - b.translation).norm() / a.translation.norm();
            let focal = (a.f_px - b.f_px).abs() / a.f_px;
            assert!(
                rotation < 1e-9 && translation < 1e-9 && focal < 1e-9,
                "{shape:?} {trial}: {rotation:e} rad, {translation:e}, {focal:e}"
            );
            let used_b: Vec<bool> = {
                let mut v = vec![false; order.len()];
                for (k, &i) in order.iter().enumerate() {
                    v[i] = b.used[k];
                }
                v
            };
            assert_eq!(a.used, used_b, "{shape:?} {trial}: inliers differ");
            assert_eq!(a.ransac.map(|r| r.choice), b.ransac.map(|r| r.choice));
        }
    }
}

/// Without outliers (1 px noise, the initial focal length 15% off), RANSAC keeps the all-points
/// solution: on 40 box-corner and 40 dense objects its rotation error is never above that of
/// Stage 2 without RANSAC (1e-9 rad), nor its focal error (1e-6 relative: the refinement's
/// stopping precision along the flat focal / depth valley of a far object, met from the
/// points in another order).
#[test]
fn ransac_without_outliers_is_never_worse_than_no_ransac() {
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    for shape in [Shape::BoxCorners, Shape::Dense] {
        let mut kept_all = 0;
        for trial in 0..40 {
            let range = if trial % 4 == 3 {
                Range::Far
            } else {
                Range::Near
            };
            let mut scene = random_scene(&mut rng, shape, range);
            add_noise(&mut rng, &mut scene.points_2d, 1.0);
            let factor = if trial % 2 == 0 { 0.85 } else { 1.15 };
            let start = with_focal(&scene.intrinsics, factor);
            let plain = solve(&scene, &start, &Stage2Params::default());
            let with_ransac = solve(&scene, &start, &ransac_params(trial));
            let [r_plain, _, f_plain] = relative_errors(&scene, &plain.pose(), plain.f_px);
            let [r_ransac, _, f_ransac] =
                relative_errors(&scene, &with_ransac.pose(), with_ransac.f_px);
            assert!(
                r_ransac <= r_plain + 1e-9 && f_ransac <= f_plain + 1e-6,
                "{shape:?} {trial}: RANSAC {r_ransac:e} rad, {f_ransac:e} against {r_plain:e}, \
                 {f_plain:e} ({:?})",
                with_ransac.ransac
            );
            let outcome = with_ransac.ransac.expect("RANSAC ran");
            kept_all += usize::from(outcome.choice == RansacChoice::AllInliers);
        }
        eprintln!("{shape:?} without outliers: {kept_all} of 40 kept every point as an inlier");
        assert!(kept_all >= 38, "{shape:?}: {kept_all} of 40");
    }
}

/// A clean chair-sized box (1 px noise) with the initial focal length 15% low solves with
/// RANSAC: every one of 20 views, rotation within 1 degree.
#[test]
fn ransac_solves_clean_box_corners_with_the_focal_length_fifteen_percent_low() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    for trial in 0..20 {
        let mut scene = random_scene(&mut rng, Shape::BoxCorners, Range::Near);
        add_noise(&mut rng, &mut scene.points_2d, 1.0);
        let start = with_focal(&scene.intrinsics, 0.85);
        let sol = solver::solve(
            &scene.points_3d,
            &scene.points_2d,
            &start,
            &ransac_params(0),
        )
        .unwrap_or_else(|e| panic!("view {trial}: {e}"));
        let [r, _, _] = relative_errors(&scene, &sol.pose(), sol.f_px);
        assert!(r.to_degrees() < 1.0, "view {trial}: {} deg", r.to_degrees());
    }
}

/// Two of the 8 box corners moved 30 to 60 px, the initial focal length 15% off, 1 px noise:
/// the consensus leaves both out in at least 18 of 20 views (a corner moved 30 px on a large
/// box is within the default threshold, 4% of its diagonal) and the median rotation error stays
/// below 1 degree, against several degrees without RANSAC. The same with 20% of dense points
/// moved (LO-RANSAC, 6 views). Also with a fixed threshold in pixels.
#[test]
fn ransac_with_outliers_finds_the_pose() {
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    for (shape, objects, moved) in [(Shape::BoxCorners, 20, 2), (Shape::Dense, 6, 157)] {
        let (mut plain_errors, mut ransac_errors, mut px_errors) = (vec![], vec![], vec![]);
        let mut flagged = 0;
        for trial in 0..objects {
            let mut scene = random_scene(&mut rng, shape, Range::Near);
            add_noise(&mut rng, &mut scene.points_2d, 1.0);
            move_points(&mut rng, &mut scene.points_2d, moved);
            let factor = if trial % 2 == 0 { 0.85 } else { 1.15 };
            let start = with_focal(&scene.intrinsics, factor);
            let plain = solve(&scene, &start, &Stage2Params::default());
            let sol = solve(&scene, &start, &ransac_params(5));
            let px = solve(
                &scene,
                &start,
                &Stage2Params {
                    ransac: Some(RansacParams {
                        threshold: RansacThreshold::Px(8.0),
                        ..RansacParams::default()
                    }),
                    ..Stage2Params::default()
                },
            );
            let left_out = sol.used[..moved].iter().all(|u| !u);
            flagged += usize::from(left_out);
            plain_errors.push(relative_errors(&scene, &plain.pose(), plain.f_px)[0]);
            ransac_errors.push(relative_errors(&scene, &sol.pose(), sol.f_px)[0]);
            px_errors.push(relative_errors(&scene, &px.pose(), px.f_px)[0]);
        }
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2].to_degrees()
        };
        let (m_plain, m_ransac, m_px) = (
            median(plain_errors),
            median(ransac_errors),
            median(px_errors),
        );
        eprintln!(
            "{shape:?} with outliers: RANSAC {m_ransac:.3} deg ({flagged} of {objects} with \
             every moved point left out), 8 px threshold {m_px:.3} deg, no RANSAC {m_plain:.3} deg"
        );
        assert!(flagged + objects / 10 >= objects, "{flagged} of {objects}");
        assert!(m_ransac < 1.0 && m_px < 1.0, "{m_ransac} {m_px}");
        assert!(m_ransac < m_plain, "{m_ransac} against {m_plain}");
    }
}

/// The robust refinement converges (never the iteration cap) with the default Cauchy scale
/// (1 px) in both forms, on 40 box-corner objects with 1.5 px noise and the initial focal
/// length 15% off, and ends no higher than it started. (The cost against scipy's TRF from the
/// same start is checked in tests/python/test_crosscheck.py.)
#[test]
fn cauchy_refinement_converges_on_noisy_box_corners() {
    use synth::solver::{Loss, RefineParams, RobustForm};
    let mut rng = ChaCha8Rng::seed_from_u64(25);
    let mut scenes = Vec::new();
    for trial in 0..40 {
        let mut scene = random_scene(&mut rng, Shape::BoxCorners, Range::Near);
        add_noise(&mut rng, &mut scene.points_2d, 1.5);
        let factor = if trial % 2 == 0 { 0.85 } else { 1.15 };
        scenes.push((scene.clone(), with_focal(&scene.intrinsics, factor)));
    }
    for form in [RobustForm::ResidualNorm, RobustForm::PerCoordinate] {
        let params = Stage2Params {
            refine: RefineParams {
                loss: Loss::Cauchy {
                    scale_px: 1.0,
                    form,
                },
                ..RefineParams::default()
            },
            ..Stage2Params::default()
        };
        for (i, (scene, start)) in scenes.iter().enumerate() {
            let sol = solve(scene, start, &params);
            let r = sol.refinement.expect("refined");
            assert!(r.status.is_converged(), "{form:?} {i}: {:?}", r.status);
            assert!(r.final_cost <= r.initial_cost, "{form:?} {i}");
        }
    }
}
