//! The paper's metrics: identities, invariances and hand-computed cases on whole objects.

use nalgebra::{Rotation3, Vector3};
use rand::RngExt as _;
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;

use synth::camera::{Intrinsics, Pose};
use synth::geometry::{Box2, box_corners};
use synth::metrics::{
    self, ObjectErrors, ProjectionParams, Summary, Table, acc_rt_curve, curve_thresholds,
    object_errors, pose_error, rotation_error_rad, translation_error,
};

fn random_pose(rng: &mut ChaCha8Rng) -> Pose {
    Pose::new(
        Rotation3::from_euler_angles(
            rng.random_range(-3.0..3.0),
            rng.random_range(-1.5..1.5),
            rng.random_range(-3.0..3.0),
        ),
        Vector3::new(
            rng.random_range(-0.5..0.5),
            rng.random_range(-0.5..0.5),
            rng.random_range(2.0..8.0),
        ),
    )
}

/// e_R is a metric on rotations: zero on the diagonal, symmetric, within [0, pi], and it obeys
/// the triangle inequality (1e-12).
#[test]
fn rotation_error_is_a_metric() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..500 {
        let [a, b, c] = [0; 3].map(|_| random_pose(&mut rng).rotation);
        let ab = rotation_error_rad(&a, &b);
        assert!(rotation_error_rad(&a, &a) < 1e-12);
        assert!((ab - rotation_error_rad(&b, &a)).abs() < 1e-12);
        assert!((0.0..=std::f64::consts::PI + 1e-12).contains(&ab));
        assert!(ab <= rotation_error_rad(&a, &c) + rotation_error_rad(&c, &b) + 1e-12);
        // Left-invariance: a common rotation in front changes nothing.
        let g = random_pose(&mut rng).rotation;
        assert!((rotation_error_rad(&(g * a), &(g * b)) - ab).abs() < 1e-12);
    }
}

/// A rotation by theta about the object origin moves a point at distance r by
/// 2 r sin(theta / 2): e_Rt of a pure rotation error by hand.
#[test]
fn pose_error_of_a_rotation_by_hand() {
    let theta: f64 = 0.3;
    let gt = Pose::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 4.0));
    let pred = Pose::new(
        Rotation3::from_axis_angle(&Vector3::z_axis(), theta),
        gt.translation,
    );
    // Points on a circle of radius 0.5 about the z axis.
    let model: Vec<_> = (0..12)
        .map(|i| {
            let a = f64::from(i) * std::f64::consts::TAU / 12.0;
            Vector3::new(0.5 * a.cos(), 0.5 * a.sin(), 0.1)
        })
        .collect();
    let k = Intrinsics::centred(500.0, 640, 480); // diagonal 800
    let b = Box2::from([0.0, 0.0, 120.0, 160.0]); // diagonal 200
    let e = pose_error(&model, &gt, &pred, &b, &k).expect("defined");
    let expected = 200.0 / 800.0 * (2.0 * 0.5 * (theta / 2.0).sin()) / 4.0;
    assert!((e - expected).abs() < 1e-15, "{e} vs {expected}");
}

/// Scaling the whole scene (model, translations) by s leaves e_t, e_Rt and e_P unchanged and
/// e_R, e_f untouched: the metrics are scale-free as the paper intends (1e-12).
#[test]
fn metrics_are_invariant_to_scene_scale() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let k = Intrinsics::centred(700.0, 640, 480);
    let k_pred = Intrinsics { f_px: 760.0, ..k };
    for _ in 0..50 {
        let gt = random_pose(&mut rng);
        let pred = Pose::new(
            gt.rotation * Rotation3::new(Vector3::new(0.05, -0.02, 0.03)),
            gt.translation + Vector3::new(0.1, -0.05, 0.4),
        );
        let model = box_corners(&Vector3::new(0.6, 0.8, 0.5));
        let b = Box2::from([100.0, 80.0, 300.0, 260.0]);
        let errors_at = |s: f64| {
            let scale = |p: &Pose| Pose::new(p.rotation, p.translation * s);
            let model: Vec<_> = model.iter().map(|x| x * s).collect();
            object_errors(
                &model,
                &ProjectionParams {
                    pose: scale(&gt),
                    intrinsics: k,
                },
                &b,
                &ProjectionParams {
                    pose: scale(&pred),
                    intrinsics: k_pred,
                },
                Some(&b),
            )
            .expect("defined")
        };
        let (one, ten) = (errors_at(1.0), errors_at(10.0));
        for (a, b) in [
            (one.translation, ten.translation),
            (one.pose, ten.pose),
            (one.projection, ten.projection),
            (one.rotation_rad, ten.rotation_rad),
            (one.focal, ten.focal),
        ] {
            assert!((a - b).abs() <= 1e-12 * a.abs().max(1.0), "{a} vs {b}");
        }
        assert!((one.focal - 60.0 / 700.0).abs() < 1e-15);
    }
}

/// The focal ambiguity: multiplying f and the depth of an object far away by the same factor
/// keeps its projection nearly (e_P small) while e_t and e_f see the full error.
#[test]
fn projection_error_sees_through_the_focal_ambiguity() {
    let k = Intrinsics::centred(800.0, 640, 480);
    let gt = Pose::new(
        Rotation3::from_euler_angles(0.2, 0.7, 0.0),
        Vector3::new(0.0, 0.0, 40.0),
    );
    let factor = 1.5;
    let pred = Pose::new(gt.rotation, gt.translation * factor);
    let k_pred = Intrinsics {
        f_px: k.f_px * factor,
        ..k
    };
    let model = box_corners(&Vector3::new(1.0, 1.0, 1.0));
    let b = Box2::from([300.0, 220.0, 340.0, 260.0]);
    let e = object_errors(
        &model,
        &ProjectionParams {
            pose: gt,
            intrinsics: k,
        },
        &b,
        &ProjectionParams {
            pose: pred,
            intrinsics: k_pred,
        },
        None,
    )
    .expect("defined");
    assert!((e.translation - 0.5).abs() < 1e-12);
    assert!((e.focal - 0.5).abs() < 1e-12);
    assert!(e.projection < 0.02, "e_P {}", e.projection);
    assert!(e.projection > 0.0);
    assert_eq!(e.iou, None);
    assert_eq!(
        translation_error(&Vector3::zeros(), &gt.translation),
        Err(metrics::MetricsError::ZeroTranslation)
    );
}

/// Acc_Rt curves rise monotonically from Acc_Rt(0) = 0 to the fraction below 1, and the table's
/// mean row averages its category rows.
#[test]
fn curves_and_tables_aggregate_consistently() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let errors: Vec<ObjectErrors> = (0..101)
        .map(|_| ObjectErrors {
            iou: Some(rng.random_range(0.0..1.0)),
            rotation_rad: rng.random_range(0.0..1.0),
            translation: rng.random_range(0.0..0.5),
            pose: rng.random_range(0.0..1.2),
            focal: rng.random_range(0.0..0.5),
            projection: rng.random_range(0.0..0.3),
        })
        .collect();
    let pose: Vec<f64> = errors.iter().map(|e| e.pose).collect();
    let curve = acc_rt_curve(&pose, &curve_thresholds(20));
    assert_eq!(curve[0][1], 0.0);
    assert!(
        curve
            .windows(2)
            .all(|w| w[1][1] >= w[0][1] && w[1][0] > w[0][0])
    );
    let below_one = pose.iter().filter(|p| **p < 1.0).count() as f64 / pose.len() as f64;
    assert_eq!(curve[20][1], below_one);

    let (a, b) = errors.split_at(40);
    let table = Table::from_groups([("bed".to_owned(), a), ("sofa".to_owned(), b)]);
    let [sa, sb, mean] = [0, 1, 2].map(|i| &table.rows[i].summary);
    assert!((mean.med_err_p - (sa.med_err_p + sb.med_err_p) / 2.0).abs() < 1e-15);
    assert!((mean.acc_r_pi6 - (sa.acc_r_pi6 + sb.acc_r_pi6) / 2.0).abs() < 1e-15);
    assert_eq!(mean.count, 101);
    // The median of an odd count is an element.
    let all = Summary::of(&errors).expect("non-empty");
    assert!(errors.iter().any(|e| e.projection == all.med_err_p));
}
