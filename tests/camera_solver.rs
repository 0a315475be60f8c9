//! Stage 2 through full cameras on synthetic correspondences: noise-free round trips with
//! principal-point offsets, aspect ratios and strong distortion, 1 px noise on 784 points, the
//! shared camera of several objects, `k1` refinement, and cameras refused with their valid range.

use nalgebra::{Point2, Vector2, Vector3};
use rand::RngExt as _;
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;

use synth::camera::{CameraError, CameraModel, CameraParams, Distortion, Pose};
use synth::geometry::box_corners;
use synth::metrics::rotation_error_rad;
use synth::solver::{
    CameraRefinement, ObjectCorrespondences, RefineParams, Stage2Params, refine_multi_with_camera,
    solve_with_camera,
};

use crate::solver::{DENSE_POINTS, gaussian, random_rotation};

/// The strong lenses of the round trips.
fn lenses() -> [(&'static str, Distortion); 4] {
    [
        (
            "barrel",
            Distortion::standard(-0.32, 0.09, 1e-3, -1.5e-3, -0.005),
        ),
        (
            "pincushion",
            Distortion::standard(0.28, 0.06, -1e-3, 1e-3, 0.01),
        ),
        (
            "rational",
            Distortion::rational([1.5, 0.3, 0.0, 0.0, 0.0, 1.9, 0.5, 0.0]),
        ),
        ("fisheye", Distortion::fisheye(0.06, -0.02, 0.004, -0.0006)),
    ]
}

/// A camera on a 640 x 480 image with the principal point moved by `offset` of the image size
/// (to the right and up), `fy = aspect * fx`.
fn camera(rng: &mut ChaCha8Rng, distortion: Distortion, offset: f64, aspect: f64) -> CameraModel {
    let (width, height) = (640u32, 480u32);
    let fx = rng.random_range(1.0..2.5) * f64::from(width);
    CameraModel::new(CameraParams {
        fx,
        fy: aspect * fx,
        cx: f64::from(width) * (0.5 + offset),
        cy: f64::from(height) * (0.5 - offset),
        skew: 0.0,
        width,
        height,
        distortion,
    })
    .unwrap_or_else(|e| panic!("a valid camera: {e}"))
}

/// A view of a random box through `camera`: `dense` points on its surface (or its 8 corners),
/// seen near the image centre, every point projecting.
fn view(
    rng: &mut ChaCha8Rng,
    camera: &CameraModel,
    dense: bool,
) -> (Pose, Vec<Vector3<f64>>, Vec<Point2<f64>>) {
    let dims = Vector3::new(
        rng.random_range(0.4..2.0),
        rng.random_range(0.4..2.0),
        rng.random_range(0.4..2.0),
    );
    let points_3d: Vec<Vector3<f64>> = if dense {
        (0..DENSE_POINTS)
            .map(|_| {
                let axis = rng.random_range(0..3usize);
                let mut p = Vector3::new(
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.5..0.5),
                );
                p[axis] = if rng.random_bool(0.5) { 0.5 } else { -0.5 };
                p.component_mul(&dims)
            })
            .collect()
    } else {
        box_corners(&dims).to_vec()
    };
    let size = dims.norm();
    // The object spans about half the image width.
    let depth = (camera.fx() * size / (0.5 * f64::from(camera.width()))).max(1.5 * size);
    let u = rng.random_range(0.35..0.65) * f64::from(camera.width());
    let v = rng.random_range(0.35..0.65) * f64::from(camera.height());
    let ray = camera.ray(u, v).expect("a ray");
    let pose = Pose::new(random_rotation(rng), ray * (depth / ray.z));
    let points_2d = points_3d
        .iter()
        .map(|x| camera.project(&pose.transform(x)).expect("projects"))
        .collect();
    (pose, points_3d, points_2d)
}

fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn noise_free_round_trips_recover_r_t_f_to_1e_9() {
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let mut worst = [0.0f64; 3];
    for (name, lens) in lenses() {
        for (offset, aspect) in [(0.2, 0.8), (-0.2, 1.25), (0.1, 1.0), (0.0, 1.1)] {
            for dense in [false, true] {
                let truth = camera(&mut rng, lens, offset, aspect);
                let (pose, points_3d, points_2d) = view(&mut rng, &truth, dense);
                // Stage 1's focal length is 30% off.
                let start = truth.with_f_px(1.3 * truth.fx());
                let solved = solve_with_camera(
                    &points_3d,
                    &points_2d,
                    &start,
                    &Stage2Params::default(),
                    &CameraRefinement::default(),
                )
                .unwrap_or_else(|e| panic!("{name} {offset} {aspect}: {e}"));
                let s = &solved.stage2;
                let errors = [
                    relative(s.f_px, truth.fx()),
                    rotation_error_rad(&pose.rotation, &s.rotation),
                    (s.translation - pose.translation).norm() / pose.translation.norm(),
                ];
                for (w, e) in worst.iter_mut().zip(errors) {
                    *w = w.max(e);
                }
                assert!(
                    errors.iter().all(|e| *e < 1e-9),
                    "{name}, offset {offset}, aspect {aspect}, dense {dense}: e_f, e_R, e_t = {errors:?}"
                );
                assert!(relative(solved.camera.fy(), truth.fy()) < 1e-9);
            }
        }
    }
    println!("worst e_f, e_R (rad), e_t over the round trips: {worst:?}");
}

#[test]
fn one_pixel_noise_on_784_points_keeps_the_median_focal_error_under_1_percent() {
    let mut rng = ChaCha8Rng::seed_from_u64(784);
    let mut focal_errors = Vec::new();
    for (_, lens) in lenses() {
        for trial in 0..10 {
            let offset = 0.2 * (f64::from(trial) / 9.0 - 0.5) * 2.0;
            let aspect = 0.8 + 0.45 * f64::from(trial) / 9.0;
            let truth = camera(&mut rng, lens, offset, aspect);
            let (_, points_3d, exact) = view(&mut rng, &truth, true);
            let noisy: Vec<Point2<f64>> = exact
                .iter()
                .map(|p| p + Vector2::new(gaussian(&mut rng), gaussian(&mut rng)))
                .collect();
            let solved = solve_with_camera(
                &points_3d,
                &noisy,
                &truth.with_f_px(0.8 * truth.fx()),
                &Stage2Params::default(),
                &CameraRefinement::default(),
            )
            .expect("solves");
            focal_errors.push(relative(solved.stage2.f_px, truth.fx()));
        }
    }
    focal_errors.sort_by(f64::total_cmp);
    let median = focal_errors[focal_errors.len() / 2];
    println!("median e_f with 1 px noise, 784 points: {median:.5}");
    assert!(median < 0.01, "median e_f = {median}");
}

#[test]
fn several_objects_share_one_camera() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let truth = camera(&mut rng, lenses()[0].1, 0.15, 0.9);
    let views: Vec<_> = (0..3).map(|_| view(&mut rng, &truth, false)).collect();
    // Initial poses: each object solved alone with a focal length 20% off, then perturbed.
    let start = truth.with_f_px(0.8 * truth.fx());
    let objects: Vec<ObjectCorrespondences<'_>> = views
        .iter()
        .map(|(pose, p3, p2)| ObjectCorrespondences {
            points_3d: p3,
            points_2d: p2,
            initial: Pose::new(
                pose.rotation * nalgebra::Rotation3::new(Vector3::new(0.02, -0.01, 0.015)),
                pose.translation * 1.1,
            ),
        })
        .collect();
    let joint = refine_multi_with_camera(
        &objects,
        &start,
        &RefineParams::default(),
        &CameraRefinement::default(),
    )
    .expect("refines");
    assert!(
        relative(joint.camera.fx(), truth.fx()) < 1e-9,
        "{}",
        joint.camera.fx()
    );
    for ((pose, _, _), solved) in views.iter().zip(&joint.poses) {
        assert!(rotation_error_rad(&pose.rotation, &solved.rotation) < 1e-9);
        assert!((pose.translation - solved.translation).norm() < 1e-9 * pose.translation.norm());
    }
}

#[test]
fn refining_k1_recovers_an_unknown_barrel_distortion() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let truth = camera(
        &mut rng,
        Distortion::standard(-0.25, 0.0, 0.0, 0.0, 0.0),
        0.0,
        1.0,
    );
    let (pose, points_3d, points_2d) = view(&mut rng, &truth, true);
    let assumed = CameraModel::new(CameraParams {
        distortion: Distortion::None,
        ..*truth.params()
    })
    .expect("valid")
    .with_f_px(0.9 * truth.fx());
    let solve = |refinement| {
        solve_with_camera(
            &points_3d,
            &points_2d,
            &assumed,
            &Stage2Params::default(),
            &refinement,
        )
        .expect("solves")
    };
    let ignored = solve(CameraRefinement::default());
    let refined = solve(CameraRefinement {
        k1: true,
        principal_point: false,
    });
    let e_f_ignored = relative(ignored.stage2.f_px, truth.fx());
    let e_f_refined = relative(refined.stage2.f_px, truth.fx());
    println!("e_f assuming no distortion: {e_f_ignored:.4}; refining k1: {e_f_refined:.2e}");
    assert!(
        e_f_ignored > 1e-3,
        "ignoring k1 = -0.25 costs something: {e_f_ignored}"
    );
    assert!(e_f_refined < 1e-7, "{e_f_refined}");
    assert!((refined.camera.distortion().k1() + 0.25).abs() < 1e-7);
    assert!(rotation_error_rad(&pose.rotation, &refined.stage2.rotation) < 1e-7);
}

#[test]
fn refining_the_principal_point_recovers_it_from_a_near_object() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let truth = camera(&mut rng, lenses()[1].1, 0.12, 1.0);
    let (_, points_3d, points_2d) = view(&mut rng, &truth, true);
    let centred = CameraModel::new(CameraParams {
        cx: 320.0,
        cy: 240.0,
        ..*truth.params()
    })
    .expect("valid");
    let refined = solve_with_camera(
        &points_3d,
        &points_2d,
        &centred,
        &Stage2Params::default(),
        &CameraRefinement {
            k1: false,
            principal_point: true,
        },
    )
    .expect("solves");
    // Noise-free, the principal point is determined (if ill-conditioned): it is recovered.
    assert!(
        (refined.camera.cx() - truth.cx()).abs() < 1e-4,
        "{}",
        refined.camera.cx()
    );
    assert!(
        (refined.camera.cy() - truth.cy()).abs() < 1e-4,
        "{}",
        refined.camera.cy()
    );
}

#[test]
fn cameras_that_fold_over_are_refused_with_the_valid_range() {
    let params = CameraParams {
        fx: 500.0,
        fy: 500.0,
        cx: 320.0,
        cy: 240.0,
        skew: 0.0,
        width: 640,
        height: 480,
        distortion: Distortion::standard(-0.5, 0.0, 0.0, 0.0, 0.0),
    };
    let err = CameraModel::new(params).expect_err("k1 = -0.5 folds over before the corners");
    let message = err.to_string();
    // g(r) = r (1 - 0.5 r^2) is monotonic up to r = 1/sqrt(1.5), where g = 0.5443.
    assert!(message.contains("0.544331"), "{message}");
    assert!(message.contains("(0, 0)"), "{message}");
    let CameraError::FoldsOver { valid_px, .. } = err else {
        panic!("{err}");
    };
    assert!((valid_px - 500.0 * 0.544331).abs() < 1e-2);
    // With k1 = -0.15 it is monotonic over the whole image.
    assert!(
        CameraModel::new(CameraParams {
            distortion: Distortion::standard(-0.15, 0.0, 0.0, 0.0, 0.0),
            ..params
        })
        .is_ok()
    );
}

#[test]
fn synth_solve_reads_the_camera_of_a_predictions_file() {
    let dir = crate::util::TempDir::new("camera_solve_cli");
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let truth = camera(&mut rng, lenses()[3].1, -0.1, 1.15);
    let (pose, points_3d, points_2d) = view(&mut rng, &truth, true);
    let points: Vec<[f64; 5]> = points_3d
        .iter()
        .zip(&points_2d)
        .map(|(x, p)| [p.x, p.y, x.x, x.y, x.z])
        .collect();
    let record = serde_json::json!({
        "image_id": 0, "width": 640, "height": 480,
        "f_px": 0.85 * truth.fx(), "cx": truth.cx(), "cy": truth.cy(), "aspect": 1.15,
        "distortion": {"model": "fisheye", "coefficients": truth.distortion().coefficients()},
        "objects": [{"instance_id": 1, "points": points}],
    });
    let pred = dir.path().join("pred.jsonl");
    std::fs::write(&pred, format!("{record}\n")).expect("write");
    let out = dir.path().join("solutions.jsonl");
    let pred_arg = pred.to_str().expect("utf-8");
    let out_arg = out.to_str().expect("utf-8");
    crate::util::synth_ok(&["solve", "--pred", pred_arg, "--out", out_arg]);
    let solution: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(&out).expect("written").trim()).expect("JSON");
    let object = &solution["objects"][0];
    let f_px = object["f_px"].as_f64().expect("f_px");
    assert!(
        relative(f_px, truth.fx()) < 1e-8,
        "{f_px} vs {}",
        truth.fx()
    );
    let t: Vec<f64> = object["pose"]["t"]
        .as_array()
        .expect("t")
        .iter()
        .map(|v| v.as_f64().expect("number"))
        .collect();
    let t = Vector3::new(t[0], t[1], t[2]);
    assert!((t - pose.translation).norm() < 1e-8 * pose.translation.norm());

    // A distortion that folds over inside the image fails the object with the valid range.
    let bad = record
        .to_string()
        .replace(r#""model":"fisheye""#, r#""model":"standard""#)
        .replace(
            &serde_json::to_string(&truth.distortion().coefficients()).expect("json"),
            "[-3.0,0.0,0.0,0.0,0.0]",
        );
    std::fs::write(&pred, format!("{bad}\n")).expect("write");
    let output = crate::util::synth(&["solve", "--pred", pred_arg, "--out", out_arg]);
    assert_eq!(output.status.code(), Some(1));
    let text = std::fs::read_to_string(&out).expect("written");
    assert!(text.contains("folds over inside the image"), "{text}");
}
