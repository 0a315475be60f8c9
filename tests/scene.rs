//! Scene files: presets, rejection of unknown keys and out-of-range values, and the properties
//! of the per-sample draws (determinism, exact placement, viewpoint, focal/distance coupling,
//! focal bounds and median) and of the backgrounds.

use nalgebra::Vector3;
use rand::{Rng as _, SeedableRng as _};
use synth::camera::project_object_point;
use synth::scene::{
    Background, BackgroundSpec, DRAWS_PER_VIEW, FocalDistribution, PRESET_NAMES, SceneError,
    SceneSpec, view_direction,
};
use synth::seed::{SynthRng, rng_from_seed, sample_seed};

/// A chair-sized box, metres.
const CHAIR_DIMS_M: [f64; 3] = [0.55, 0.9, 0.6];
/// How exactly the box centre must land on the placement pixel.
const PLACEMENT_TOLERANCE_PX: f64 = 1e-9;

fn chair_dims() -> Vector3<f64> {
    Vector3::from(CHAIR_DIMS_M)
}

fn default_table() -> toml::Table {
    let text = SceneSpec::default().to_toml_string().expect("serialise");
    text.parse::<toml::Table>().expect("valid TOML")
}

/// The default scene with `section.key` (or `section.key.sub`) replaced by `value`.
fn with_value(path: &str, value: toml::Value) -> String {
    let mut table = default_table();
    let parts: Vec<&str> = path.split('.').collect();
    let mut node = &mut table;
    for part in &parts[..parts.len() - 1] {
        node = node
            .get_mut(*part)
            .and_then(toml::Value::as_table_mut)
            .unwrap_or_else(|| panic!("no table {part} in {path}"));
    }
    node.insert(parts[parts.len() - 1].to_owned(), value);
    toml::to_string(&table).expect("serialise")
}

fn pair(min: f64, max: f64) -> toml::Value {
    toml::Value::Array(vec![min.into(), max.into()])
}

#[test]
fn every_preset_loads_with_its_category() {
    for name in PRESET_NAMES {
        let spec = SceneSpec::preset(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        // Category presets are named after their category; `default` and `multi` are not.
        if let Ok(category) = name.parse::<synth::Category>() {
            assert_eq!(spec.objects().category, category);
        }
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenes")
            .join(format!("{name}.toml"));
        assert_eq!(SceneSpec::load(&path).expect("load from disk"), spec);
    }
    let err = SceneSpec::preset("lamp").expect_err("unknown preset");
    assert!(err.to_string().contains("lamp") && err.to_string().contains("chair"));
}

#[test]
fn unknown_keys_are_rejected_by_name() {
    let cases = [
        ("bogus_section_key = 1\n", "bogus_section_key", 1),
        ("[image]\nwidth = 512\nwidht = 3\n", "widht", 3),
        ("[pose]\nazimuth = [0.0, 1.0]\n", "azimuth", 2),
        ("[lighting]\n\ncolour_jitter = 0.1\n", "colour_jitter", 3),
        (
            "[camera]\nfocal_mm = { distribution = \"log-uniform\", min = 18.0, max = 50.0, mean = 3.0 }\n",
            "mean",
            2,
        ),
        (
            "[camera]\nfocal_mm = { distribution = \"gaussian\", value = 3.0 }\n",
            "gaussian",
            2,
        ),
    ];
    for (text, key, line) in cases {
        let err = SceneSpec::from_toml_str(text, "test.toml").expect_err(text);
        let message = err.to_string();
        assert!(message.contains(key), "{message}");
        assert!(
            message.starts_with(&format!("test.toml:{line}:")),
            "{message}"
        );
        assert!(!message.contains('\n'), "one line: {message}");
        assert!(matches!(err, SceneError::Parse { .. }));
    }
}

#[test]
fn out_of_range_values_are_rejected_naming_key_and_range() {
    let cases: Vec<(&str, toml::Value, &str, &str)> = vec![
        (
            "image.width",
            8193.into(),
            "image.width = 8193",
            "[16, 8192]",
        ),
        ("image.height", 15.into(), "image.height = 15", "[16, 8192]"),
        (
            "objects.procedural_models",
            0.into(),
            "objects.procedural_models = 0",
            "[1, 100000]",
        ),
        (
            "camera.focal_mm.min",
            0.5.into(),
            "camera.focal_mm.min = 0.5",
            "[1, 5000]",
        ),
        (
            "camera.focal_mm.max",
            6000.0.into(),
            "camera.focal_mm.max = 6000",
            "[1, 5000]",
        ),
        (
            "pose.azimuth_deg",
            pair(0.0, 400.0),
            "pose.azimuth_deg[1] = 400",
            "[-360, 360]",
        ),
        (
            "pose.elevation_deg",
            pair(-95.0, 10.0),
            "pose.elevation_deg[0] = -95",
            "[-90, 90]",
        ),
        (
            "pose.inplane_deg",
            pair(-10.0, 190.0),
            "pose.inplane_deg[1] = 190",
            "[-180, 180]",
        ),
        (
            "pose.apparent_size",
            pair(0.0, 0.5),
            "pose.apparent_size[0] = 0",
            "[0.01, 2]",
        ),
        (
            "pose.placement",
            pair(-0.6, 0.1),
            "pose.placement[0] = -0.6",
            "[-0.5, 0.5]",
        ),
        (
            "pose.truncation_probability",
            1.5.into(),
            "pose.truncation_probability = 1.5",
            "[0, 1]",
        ),
        (
            "pose.truncation_placement",
            pair(0.3, 2.5),
            "pose.truncation_placement[1] = 2.5",
            "[0, 2]",
        ),
        (
            "pose.near_clearance",
            (-0.1).into(),
            "pose.near_clearance = -0.1",
            "[0, 10]",
        ),
        (
            "lighting.ambient",
            pair(0.1, 2.5),
            "lighting.ambient[1] = 2.5",
            "[0, 2]",
        ),
        (
            "lighting.intensity",
            pair(-1.0, 1.0),
            "lighting.intensity[0] = -1",
            "[0, 10]",
        ),
        (
            "lighting.azimuth_deg",
            pair(-400.0, 0.0),
            "lighting.azimuth_deg[0] = -400",
            "[-360, 360]",
        ),
        (
            "lighting.elevation_deg",
            pair(10.0, 91.0),
            "lighting.elevation_deg[1] = 91",
            "[-90, 90]",
        ),
        (
            "lighting.color_jitter",
            0.6.into(),
            "lighting.color_jitter = 0.6",
            "[0, 0.5]",
        ),
        (
            "background.solid",
            (-1.0).into(),
            "background.solid = -1",
            "[0, 1000000]",
        ),
        (
            "background.gradient",
            2e6.into(),
            "background.gradient = 2000000",
            "[0, 1000000]",
        ),
        (
            "background.noise",
            f64::NAN.into(),
            "background.noise = NaN",
            "[0, 1000000]",
        ),
    ];
    for (path, value, named, range) in cases {
        let text = with_value(path, value);
        let err = SceneSpec::from_toml_str(&text, "scene.toml").expect_err(path);
        let message = err.to_string();
        assert!(
            matches!(err, SceneError::OutOfRange { .. }),
            "{path}: {message}"
        );
        assert!(message.starts_with("scene.toml: "), "{message}");
        assert!(message.contains(named), "{path}: {message}");
        assert!(message.contains(range), "{path}: {message}");
    }
}

#[test]
fn distribution_specific_values_are_checked() {
    let log_normal = |median: f64, sigma: f64, min: f64, max: f64| {
        format!(
            "[camera]\nfocal_mm = {{ distribution = \"log-normal\", median = {median:?}, \
             sigma = {sigma:?}, min = {min:?}, max = {max:?} }}\n"
        )
    };
    let cases = [
        (
            log_normal(200.0, 0.5, 18.0, 135.0),
            "camera.focal_mm.median = 200",
            "[18, 135]",
        ),
        (
            log_normal(50.0, 0.0, 18.0, 135.0),
            "camera.focal_mm.sigma = 0",
            "[0.001, 5]",
        ),
        (
            log_normal(50.0, 0.5, 0.1, 135.0),
            "camera.focal_mm.min = 0.1",
            "[1, 5000]",
        ),
        (
            "[camera]\nfocal_mm = { distribution = \"constant\", value = 0.0 }\n".to_owned(),
            "camera.focal_mm.value = 0",
            "[1, 5000]",
        ),
    ];
    for (text, named, range) in cases {
        let message = SceneSpec::from_toml_str(&text, "f.toml")
            .expect_err(&text)
            .to_string();
        assert!(
            message.contains(named) && message.contains(range),
            "{message}"
        );
    }
    let ok = log_normal(50.0, 0.5, 18.0, 135.0);
    assert!(SceneSpec::from_toml_str(&ok, "f.toml").is_ok());
}

#[test]
fn inverted_ranges_and_empty_backgrounds_are_rejected() {
    let text = with_value("pose.elevation_deg", pair(30.0, 10.0));
    let err = SceneSpec::from_toml_str(&text, "s.toml").expect_err("inverted");
    assert!(matches!(err, SceneError::InvertedRange { .. }));
    assert!(
        err.to_string().contains("pose.elevation_deg = [30, 10]"),
        "{err}"
    );

    let text = with_value("camera.focal_mm.min", 200.0.into());
    let err = SceneSpec::from_toml_str(&text, "s.toml").expect_err("inverted focal");
    assert!(
        err.to_string().contains("camera.focal_mm = [200, 135]"),
        "{err}"
    );

    let text = "[background]\nsolid = 0.0\ngradient = 0.0\nnoise = 0.0\n";
    let err = SceneSpec::from_toml_str(text, "s.toml").expect_err("no background");
    assert!(matches!(err, SceneError::NoBackground { .. }), "{err}");
}

#[test]
fn overrides_are_validated() {
    let spec = SceneSpec::default();
    let bigger = spec
        .clone()
        .with_image_size(640, 480, "--size")
        .expect("valid size");
    assert_eq!((bigger.image().width, bigger.image().height), (640, 480));
    let err = spec
        .clone()
        .with_image_size(8, 480, "--size")
        .expect_err("too small");
    assert!(err.to_string().contains("--size: image.width = 8"), "{err}");
    assert!(spec.with_procedural_models(0, "--models").is_err());
}

#[test]
fn sampling_is_deterministic_for_a_seed() {
    let spec = SceneSpec::preset("chair").expect("preset");
    let draw =
        |seed: u64| spec.sample_view(&mut rng_from_seed(sample_seed(seed, 0, 5)), chair_dims());
    assert_eq!(draw(1), draw(1));
    assert_ne!(draw(1), draw(2));
}

#[test]
fn every_view_consumes_the_same_number_of_draws() {
    // Whatever the branch (truncation or not, any background kind, any focal distribution),
    // the RNG advances by DRAWS_PER_VIEW values.
    let truncating = SceneSpec::from_toml_str(
        "[pose]\ntruncation_probability = 1.0\n[camera]\nfocal_mm = { distribution = \"constant\", value = 50.0 }\n",
        "t",
    )
    .expect("scene");
    let noise_only = SceneSpec::from_toml_str("[background]\nsolid = 0.0\ngradient = 0.0\n", "n")
        .expect("scene");
    for spec in [SceneSpec::default(), truncating, noise_only] {
        for seed in 0..20 {
            let mut rng = SynthRng::seed_from_u64(seed);
            let mut reference = SynthRng::seed_from_u64(seed);
            let _ = spec.sample_view(&mut rng, chair_dims());
            for _ in 0..DRAWS_PER_VIEW {
                reference.next_u64();
            }
            assert_eq!(rng.next_u64(), reference.next_u64());
        }
    }
}

#[test]
fn box_centre_projects_onto_the_placement_pixel_and_the_view_matches() {
    let spec =
        SceneSpec::from_toml_str("[pose]\ntruncation_probability = 0.5\n", "t").expect("scene");
    for name in PRESET_NAMES {
        let preset = SceneSpec::preset(name).expect("preset");
        for (which, scene) in [(name, &preset), ("truncating", &spec)] {
            for i in 0..200 {
                let view =
                    scene.sample_view(&mut rng_from_seed(sample_seed(11, 0, i)), chair_dims());
                let centre = project_object_point(&view.intrinsics, &view.pose, &Vector3::zeros())
                    .expect("centre in front of the camera");
                assert!(
                    (centre - view.centre_px).norm() < PLACEMENT_TOLERANCE_PX,
                    "{which} #{i}: {centre} vs {}",
                    view.centre_px
                );
                // The camera centre in object coordinates is -R^T t: along the view direction.
                let camera_in_object = -(view.pose.rotation.inverse() * view.pose.translation);
                let expected = view_direction(view.azimuth_rad, view.elevation_rad);
                assert!(
                    (camera_in_object.normalize() - expected).norm() < 1e-9,
                    "{which} #{i}: {camera_in_object} vs {expected}"
                );
                assert!((camera_in_object.norm() - view.distance_m).abs() < 1e-9);
                assert!((view.light.direction_in_camera.norm() - 1.0).abs() < 1e-9);
            }
        }
    }
}

#[test]
fn distance_times_apparent_size_over_focal_is_constant() {
    // D * s / f_px = |dims| / image_diagonal_px for every sample of a model: the focal
    // length and the distance vary together.
    let spec = SceneSpec::preset("default").expect("preset");
    let dims = chair_dims();
    let mut focal_px = Vec::new();
    for i in 0..500 {
        let view = spec.sample_view(&mut rng_from_seed(sample_seed(3, 0, i)), dims);
        let ratio = view.distance_m * view.apparent_size / view.intrinsics.f_px;
        let expected = dims.norm() / view.intrinsics.diagonal_px();
        assert!(
            (ratio / expected - 1.0).abs() < 1e-12,
            "#{i}: {ratio} vs {expected}"
        );
        let s = spec.pose().apparent_size;
        assert!(
            view.apparent_size <= s.max + 1e-12,
            "#{i}: {}",
            view.apparent_size
        );
        focal_px.push(view.intrinsics.f_px);
    }
    // The draws span the focal range, so the coupling is exercised, not a constant camera.
    let (lo, hi) = focal_px
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), &f| (lo.min(f), hi.max(f)));
    assert!(hi / lo > 4.0, "{lo} .. {hi}");
}

#[test]
fn near_clearance_keeps_the_box_in_front_of_the_camera() {
    // The shortest lens and the largest size: the drawn distance would put the camera
    // inside the box's bounding sphere; the clearance pushes it back.
    let text = "[camera]\nfocal_mm = { distribution = \"constant\", value = 18.0 }\n\
                [pose]\napparent_size = [1.5, 1.5]\nnear_clearance = 0.1\n";
    let spec = SceneSpec::from_toml_str(text, "near").expect("scene");
    let dims = chair_dims();
    for i in 0..200 {
        let view = spec.sample_view(&mut rng_from_seed(sample_seed(9, 0, i)), dims);
        let depth = view.pose.translation.z - dims.norm() / 2.0;
        assert!(
            depth >= 0.1 * dims.norm() - 1e-9,
            "#{i}: nearest depth {depth}"
        );
        assert!(view.apparent_size < 1.5);
        for corner in synth::geometry::box_corners(&dims) {
            assert!(view.pose.transform(&corner).z > 0.0);
        }
    }
}

#[test]
fn focal_samples_stay_in_bounds_and_the_log_uniform_median_is_the_geometric_mean() {
    const DRAWS: u64 = 10_000;
    const MEDIAN_TOLERANCE: f64 = 0.03;
    let spec = SceneSpec::default();
    let FocalDistribution::LogUniform { min, max } = spec.camera().focal_mm else {
        panic!("the default focal distribution is log-uniform");
    };
    let mut f_mm: Vec<f64> = (0..DRAWS)
        .map(|i| {
            spec.sample_view(&mut rng_from_seed(sample_seed(21, 0, i)), chair_dims())
                .intrinsics
                .f_mm()
        })
        .collect();
    assert!(f_mm.iter().all(|&f| f >= min - 1e-9 && f <= max + 1e-9));
    f_mm.sort_by(f64::total_cmp);
    let median = f_mm[f_mm.len() / 2];
    let expected = (min * max).sqrt();
    assert!(
        (median / expected - 1.0).abs() < MEDIAN_TOLERANCE,
        "{median} vs {expected}"
    );

    let log_normal = SceneSpec::from_toml_str(
        "[camera]\nfocal_mm = { distribution = \"log-normal\", median = 45.0, sigma = 0.6, min = 20.0, max = 100.0 }\n",
        "ln",
    )
    .expect("scene");
    let mut rng = SynthRng::seed_from_u64(4);
    for _ in 0..DRAWS {
        let f = log_normal.camera().focal_mm.sample_mm(&mut rng);
        assert!((20.0..=100.0).contains(&f), "{f}");
    }
}

#[test]
fn backgrounds_are_deterministic_and_vary_with_the_seed() {
    let spec = SceneSpec::default();
    let mut kinds = [0usize; 3];
    let mut images = Vec::new();
    for i in 0..60 {
        let background = spec
            .sample_view(&mut rng_from_seed(sample_seed(8, 0, i)), chair_dims())
            .background;
        let again = spec
            .sample_view(&mut rng_from_seed(sample_seed(8, 0, i)), chair_dims())
            .background;
        assert_eq!(background, again);
        let image = background.render(96, 64);
        assert_eq!(image, again.render(96, 64));
        kinds[match background {
            Background::Solid { .. } => 0,
            Background::Gradient { .. } => 1,
            _ => 2,
        }] += 1;
        images.push(image);
    }
    // Equal weights: every kind appears, and the images differ between samples.
    assert!(kinds.iter().all(|&k| k > 5), "{kinds:?}");
    images.dedup();
    assert!(images.len() > 50);

    // Weights select kinds: only noise when the others weigh 0.
    let weights = BackgroundSpec {
        solid: 0.0,
        gradient: 0.0,
        noise: 1.0,
    };
    let mut rng = SynthRng::seed_from_u64(1);
    for _ in 0..50 {
        assert!(matches!(
            Background::sample(&weights, &mut rng, 64, 64),
            Background::Noise { .. }
        ));
    }
}

#[test]
fn arrays_of_the_wrong_length_are_rejected_naming_the_key() {
    for (text, key, count) in [
        (
            "[pose]\nazimuth_deg = [1, 2, 3]\n",
            "pose.azimuth_deg",
            "3 numbers",
        ),
        (
            "[lighting]\nambient = [0.2]\n",
            "lighting.ambient",
            "1 number",
        ),
        (
            "[randomisation]\nnoise_sigma = []\n",
            "randomisation.noise_sigma",
            "0 numbers",
        ),
    ] {
        let err = SceneSpec::from_toml_str(text, "scene.toml").expect_err(text);
        let message = err.to_string();
        assert!(
            matches!(err, SceneError::Parse { line: 2, .. }),
            "{message}"
        );
        assert!(message.starts_with("scene.toml:2:"), "{message}");
        assert!(
            message.contains(key) && message.contains(count) && message.contains("[min, max]"),
            "{message}"
        );
    }
}
