//! Range checks of a parsed scene: every key against its documented allowed range, with errors
//! that name the full key path, the value and the range.
//!
//! The limits are the constants below; `docs/scene.md` lists the same numbers.

use crate::category::Category;
use crate::scene::distribution::{FocalDistribution, Interval};
use crate::scene::error::SceneError;
use crate::scene::spec::{RenderSpec, SceneSpec};

/// Allowed image width and height in pixels.
pub const IMAGE_SIZE_PX: Interval = Interval::new(16.0, 8192.0);
/// Allowed size of the procedural model pool.
pub const PROCEDURAL_MODELS: Interval = Interval::new(1.0, 100_000.0);
/// The most objects one image may hold: each is rendered once more alone for its
/// `px_count_all`, so the cost of a sample grows with the count.
pub const MAX_OBJECTS_PER_IMAGE: u32 = 16;
/// Allowed objects per image (`objects.min`, `objects.max`).
pub const OBJECTS_PER_IMAGE: Interval = Interval::new(1.0, MAX_OBJECTS_PER_IMAGE as f64);
/// Allowed focal lengths in millimetres on the 32 mm sensor.
pub const FOCAL_MM: Interval = Interval::new(1.0, 5000.0);
/// Allowed `sigma` (standard deviation of `ln f`) of the log-normal focal distribution.
pub const FOCAL_LOG_SIGMA: Interval = Interval::new(0.001, 5.0);
/// Allowed azimuths (view and light), degrees.
pub const AZIMUTH_DEG: Interval = Interval::new(-360.0, 360.0);
/// Allowed elevations (view and light), degrees.
pub const ELEVATION_DEG: Interval = Interval::new(-90.0, 90.0);
/// Allowed in-plane rotations, degrees.
pub const INPLANE_DEG: Interval = Interval::new(-180.0, 180.0);
/// Allowed apparent sizes (box diagonal over image diagonal).
pub const APPARENT_SIZE: Interval = Interval::new(0.01, 2.0);
/// Allowed placement offsets, fractions of the image width / height (the centre stays inside).
pub const PLACEMENT: Interval = Interval::new(-0.5, 0.5);
/// Allowed probabilities.
pub const PROBABILITY: Interval = Interval::new(0.0, 1.0);
/// Allowed truncation placement radii, fractions of half the image size.
pub const TRUNCATION_PLACEMENT: Interval = Interval::new(0.0, 2.0);
/// Allowed near clearance, fractions of the box diagonal.
pub const NEAR_CLEARANCE: Interval = Interval::new(0.0, 10.0);
/// Allowed ambient intensities.
pub const AMBIENT: Interval = Interval::new(0.0, 2.0);
/// Allowed directional light intensities.
pub const INTENSITY: Interval = Interval::new(0.0, 10.0);
/// Allowed light colour jitter.
pub const COLOR_JITTER: Interval = Interval::new(0.0, 0.5);
/// Allowed `lighting.environment_intensity` bounds.
pub const ENVIRONMENT_INTENSITY: Interval = Interval::new(0.0, 100.0);
/// Allowed `lighting.lights`: the renderer's punctual lights.
pub const LIGHTS: Interval = Interval::new(1.0, 3.0);
/// Allowed `lighting.light_temperature_k` bounds, kelvin (or `[0, 0]`: white).
pub const LIGHT_TEMPERATURE_K: Interval = Interval::new(1667.0, 25000.0);
/// Allowed `lighting.shadow_softness_texels`.
pub const SHADOW_SOFTNESS_TEXELS: Interval = Interval::new(0.0, 16.0);
/// Allowed `lighting.ambient_occlusion_radius_m`, metres.
pub const AMBIENT_OCCLUSION_RADIUS_M: Interval = Interval::new(0.01, 5.0);
/// Allowed category weights in `[objects.mix]`.
pub const CATEGORY_WEIGHT: Interval = Interval::new(0.0, 1.0e6);
/// Allowed background weights.
pub const BACKGROUND_WEIGHT: Interval = Interval::new(0.0, 1.0e6);

/// Largest albedo jitter (exclusive): a factor `1 - jitter` must stay positive.
pub const ALBEDO_JITTER_BELOW: f64 = 1.0;
/// Allowed background photo zooms: at most this much of the largest crop is magnified.
pub const BACKGROUND_ZOOM: Interval = Interval::new(1.0, 16.0);
/// Allowed sensor noise standard deviations, fractions of the 8-bit full scale.
pub const NOISE_SIGMA: Interval = Interval::new(0.0, 0.5);
/// Largest blur standard deviation in pixels (the lower end, 0, is excluded).
pub const MAX_BLUR_SIGMA_PX: f64 = 10.0;
/// Allowed `environment.margin_m` bounds, metres: at least [`crate::scene::MIN_MARGIN_M`].
pub const ENVIRONMENT_MARGIN_M: Interval = Interval::new(crate::scene::MIN_MARGIN_M, 50.0);
/// Allowed `environment.wall_height_m` bounds, metres.
pub const WALL_HEIGHT_M: Interval = Interval::new(2.0, 20.0);
/// Allowed `sensor.exposure_ev` bounds, stops.
pub const EXPOSURE_EV: Interval = Interval::new(-4.0, 4.0);
/// Allowed `sensor.white_balance_jitter`.
pub const WHITE_BALANCE_JITTER: Interval = Interval::new(0.0, 0.5);
/// Allowed `sensor.vignetting` bounds.
pub const VIGNETTING: Interval = Interval::new(0.0, 0.9);
/// Allowed `sensor.jpeg_quality` bounds.
pub const JPEG_QUALITY: Interval = Interval::new(1.0, 100.0);
/// The most distractors one image may hold (each is rendered once more alone, like a target).
pub const MAX_DISTRACTORS_PER_IMAGE: u32 = 16;
/// Allowed distractors per image (`distractors.min`, `distractors.max`).
pub const DISTRACTORS_PER_IMAGE: Interval = Interval::new(0.0, MAX_DISTRACTORS_PER_IMAGE as f64);
/// Allowed distractor source weights (`distractors.procedural`, `distractors.primitives`,
/// `distractors.files`).
pub const DISTRACTOR_WEIGHT: Interval = Interval::new(0.0, 1.0e6);
/// Allowed `distractors.primitive_size_m` bounds, metres.
pub const PRIMITIVE_SIZE_M: Interval = Interval::new(0.02, 3.0);
/// Allowed `distractors.spread_m` bounds, metres.
pub const DISTRACTOR_SPREAD_M: Interval = Interval::new(0.0, 20.0);
/// Allowed `camera.aspect` (`fy / fx`) bounds.
pub const ASPECT: Interval = Interval::new(0.5, 2.0);
/// Allowed `camera.principal_offset` bounds, fractions of the frame size.
pub const PRINCIPAL_OFFSET: Interval = Interval::new(-0.5, 0.5);
/// Allowed `camera.skew` (`K[0][1] / fx`) bounds.
pub const SKEW: Interval = Interval::new(-0.5, 0.5);
/// Allowed radial coefficient bounds (`camera.distortion.k1` .. `k6`).
pub const RADIAL_COEFFICIENT: Interval = Interval::new(-10.0, 10.0);
/// Allowed tangential coefficient bounds (`camera.distortion.p1`, `p2`).
pub const TANGENTIAL_COEFFICIENT: Interval = Interval::new(-0.5, 0.5);
/// Allowed `camera.crop.frame_scale` bounds.
pub const FRAME_SCALE: Interval = Interval::new(1.0, 3.0);
/// The principal point of an image stays within this many image sizes of its centre:
/// `max |principal_offset| * frame_scale + (frame_scale - 1) / 2` at most this (the camera
/// model's bound, [`crate::camera::PRINCIPAL_POINT_MARGIN_FRACTION`] beyond each border).
pub const PRINCIPAL_POINT_REACH: f64 = 0.5 + crate::camera::PRINCIPAL_POINT_MARGIN_FRACTION;
/// Allowed `environment.yaw_deg` bounds.
pub const YAW_DEG: Interval = Interval::new(-180.0, 180.0);

/// Checks every value of `spec` against its allowed range.
pub fn validate(spec: &SceneSpec, origin: &str) -> Result<(), SceneError> {
    let check = Checker { origin };

    let image = spec.image();
    check.value("image.width", f64::from(image.width), IMAGE_SIZE_PX)?;
    check.value("image.height", f64::from(image.height), IMAGE_SIZE_PX)?;

    check.value(
        "objects.procedural_models",
        f64::from(spec.objects().procedural_models),
        PROCEDURAL_MODELS,
    )?;
    let objects = spec.objects();
    check.bounds(
        "objects",
        f64::from(objects.min),
        f64::from(objects.max),
        OBJECTS_PER_IMAGE,
    )?;

    for category in Category::ALL {
        check.value(
            &format!("objects.mix.{}", category.name()),
            objects.mix.weight(category),
            CATEGORY_WEIGHT,
        )?;
    }

    match spec.camera().focal_mm {
        FocalDistribution::LogUniform { min, max } => {
            check.bounds("camera.focal_mm", min, max, FOCAL_MM)?;
        }
        FocalDistribution::LogNormal {
            median,
            sigma,
            min,
            max,
        } => {
            check.bounds("camera.focal_mm", min, max, FOCAL_MM)?;
            check.value("camera.focal_mm.median", median, Interval::new(min, max))?;
            check.value("camera.focal_mm.sigma", sigma, FOCAL_LOG_SIGMA)?;
        }
        FocalDistribution::Constant { value } => {
            check.value("camera.focal_mm.value", value, FOCAL_MM)?;
        }
    }

    let camera = spec.camera();
    check.interval("camera.aspect", camera.aspect, ASPECT)?;
    check.interval(
        "camera.principal_offset",
        camera.principal_offset,
        PRINCIPAL_OFFSET,
    )?;
    check.interval("camera.skew", camera.skew, SKEW)?;
    for (key, range) in camera.distortion.coefficients() {
        let allowed = if key.starts_with('p') {
            TANGENTIAL_COEFFICIENT
        } else {
            RADIAL_COEFFICIENT
        };
        check.interval(&format!("camera.distortion.{key}"), range, allowed)?;
    }
    if let Some((key, range)) = camera.distortion.unused_key_set() {
        let value = if range.min != 0.0 {
            range.min
        } else {
            range.max
        };
        return Err(check.outside(
            &format!("camera.distortion.{key}"),
            value,
            format!(
                "[0, 0]: the {:?} model has only {}",
                camera.distortion.model,
                camera.distortion.used_keys().join(", ")
            )
            .to_lowercase(),
        ));
    }
    check.interval(
        "camera.crop.frame_scale",
        camera.crop.frame_scale,
        FRAME_SCALE,
    )?;
    let scale = camera.crop.frame_scale.max;
    let offset = camera
        .principal_offset
        .min
        .abs()
        .max(camera.principal_offset.max.abs());
    let reach = offset * scale + (scale - 1.0) / 2.0;
    if reach > PRINCIPAL_POINT_REACH {
        return Err(check.outside(
            "camera.principal_offset",
            offset,
            format!(
                "|offset| * frame_scale + (frame_scale - 1) / 2 <= {PRINCIPAL_POINT_REACH} \
                 (with camera.crop.frame_scale up to {scale}: |offset| <= {:.4})",
                ((PRINCIPAL_POINT_REACH - (scale - 1.0) / 2.0) / scale).max(0.0)
            ),
        ));
    }
    if !camera.is_ideal() {
        super::lens::check_cameras(
            camera,
            image.width,
            image.height,
            camera.focal_mm.bounds_mm().min,
            origin,
        )?;
    }

    let pose = spec.pose();
    check.interval("pose.azimuth_deg", pose.azimuth_deg, AZIMUTH_DEG)?;
    check.interval("pose.elevation_deg", pose.elevation_deg, ELEVATION_DEG)?;
    check.interval("pose.inplane_deg", pose.inplane_deg, INPLANE_DEG)?;
    check.interval("pose.apparent_size", pose.apparent_size, APPARENT_SIZE)?;
    check.interval("pose.placement", pose.placement, PLACEMENT)?;
    check.value(
        "pose.truncation_probability",
        pose.truncation_probability,
        PROBABILITY,
    )?;
    check.interval(
        "pose.truncation_placement",
        pose.truncation_placement,
        TRUNCATION_PLACEMENT,
    )?;
    check.value("pose.near_clearance", pose.near_clearance, NEAR_CLEARANCE)?;

    let lighting = spec.lighting();
    check.interval("lighting.ambient", lighting.ambient, AMBIENT)?;
    check.interval("lighting.intensity", lighting.intensity, INTENSITY)?;
    check.interval("lighting.azimuth_deg", lighting.azimuth_deg, AZIMUTH_DEG)?;
    check.interval(
        "lighting.elevation_deg",
        lighting.elevation_deg,
        ELEVATION_DEG,
    )?;
    check.value("lighting.color_jitter", lighting.color_jitter, COLOR_JITTER)?;
    check.interval(
        "lighting.environment_intensity",
        lighting.environment_intensity,
        ENVIRONMENT_INTENSITY,
    )?;
    check.interval(
        "lighting.environment_rotation_deg",
        lighting.environment_rotation_deg,
        AZIMUTH_DEG,
    )?;
    check.value("lighting.lights", f64::from(lighting.lights), LIGHTS)?;
    check.interval(
        "lighting.fill_intensity",
        lighting.fill_intensity,
        INTENSITY,
    )?;
    let temperature = lighting.light_temperature_k;
    if !(temperature.min == 0.0 && temperature.max == 0.0) {
        check.interval(
            "lighting.light_temperature_k",
            temperature,
            LIGHT_TEMPERATURE_K,
        )?;
    }
    check.value(
        "lighting.shadow_softness_texels",
        lighting.shadow_softness_texels,
        SHADOW_SOFTNESS_TEXELS,
    )?;
    check.value(
        "lighting.ambient_occlusion",
        lighting.ambient_occlusion,
        PROBABILITY,
    )?;
    check.value(
        "lighting.ambient_occlusion_radius_m",
        lighting.ambient_occlusion_radius_m,
        AMBIENT_OCCLUSION_RADIUS_M,
    )?;

    let background = spec.background();
    check.value("background.solid", background.solid, BACKGROUND_WEIGHT)?;
    check.value(
        "background.gradient",
        background.gradient,
        BACKGROUND_WEIGHT,
    )?;
    check.value("background.noise", background.noise, BACKGROUND_WEIGHT)?;
    if background.solid + background.gradient + background.noise <= 0.0 {
        return Err(SceneError::NoBackground {
            origin: origin.to_owned(),
        });
    }

    let randomisation = spec.randomisation();
    let jitter = randomisation.albedo_jitter;
    if !(0.0..ALBEDO_JITTER_BELOW).contains(&jitter) {
        return Err(check.outside(
            "randomisation.albedo_jitter",
            jitter,
            format!("[0, {ALBEDO_JITTER_BELOW})"),
        ));
    }
    check.value(
        "randomisation.background_images",
        randomisation.background_images,
        PROBABILITY,
    )?;
    check.interval(
        "randomisation.background_zoom",
        randomisation.background_zoom,
        BACKGROUND_ZOOM,
    )?;
    check.value(
        "randomisation.noise_probability",
        randomisation.noise_probability,
        PROBABILITY,
    )?;
    check.interval(
        "randomisation.noise_sigma",
        randomisation.noise_sigma,
        NOISE_SIGMA,
    )?;
    check.value(
        "randomisation.blur_probability",
        randomisation.blur_probability,
        PROBABILITY,
    )?;
    let blur = randomisation.blur_sigma_px;
    for (k, value) in [blur.min, blur.max].into_iter().enumerate() {
        if !(value > 0.0 && value <= MAX_BLUR_SIGMA_PX) {
            return Err(check.outside(
                &format!("randomisation.blur_sigma_px[{k}]"),
                value,
                format!("(0, {MAX_BLUR_SIGMA_PX}]"),
            ));
        }
    }
    check.ordered("randomisation.blur_sigma_px", blur.min, blur.max)?;

    let environment = spec.environment();
    check.interval(
        "environment.margin_m",
        environment.margin_m,
        ENVIRONMENT_MARGIN_M,
    )?;
    check.interval(
        "environment.wall_height_m",
        environment.wall_height_m,
        WALL_HEIGHT_M,
    )?;
    check.value(
        "environment.ceiling_probability",
        environment.ceiling_probability,
        PROBABILITY,
    )?;
    check.interval("environment.yaw_deg", environment.yaw_deg, YAW_DEG)?;
    check.value(
        "environment.window_probability",
        environment.window_probability,
        PROBABILITY,
    )?;
    check.value(
        "environment.door_probability",
        environment.door_probability,
        PROBABILITY,
    )?;

    let sensor = spec.sensor();
    check.interval("sensor.exposure_ev", sensor.exposure_ev, EXPOSURE_EV)?;
    check.value(
        "sensor.white_balance_jitter",
        sensor.white_balance_jitter,
        WHITE_BALANCE_JITTER,
    )?;
    check.interval("sensor.vignetting", sensor.vignetting, VIGNETTING)?;
    check.value(
        "sensor.jpeg_probability",
        sensor.jpeg_probability,
        PROBABILITY,
    )?;
    check.interval("sensor.jpeg_quality", sensor.jpeg_quality, JPEG_QUALITY)?;

    validate_distractors(spec, &check)?;

    let antialias = spec.render().antialias;
    if !RenderSpec::ANTIALIAS.contains(&antialias) {
        return Err(check.outside(
            "render.antialias",
            f64::from(antialias),
            "{1 (off), 4}".to_owned(),
        ));
    }
    Ok(())
}

/// The `[distractors]` keys: counts, weights, sizes, and categories that are not the targets'.
fn validate_distractors(spec: &SceneSpec, check: &Checker<'_>) -> Result<(), SceneError> {
    let distractors = spec.distractors();
    check.bounds(
        "distractors",
        f64::from(distractors.min),
        f64::from(distractors.max),
        DISTRACTORS_PER_IMAGE,
    )?;
    check.value(
        "distractors.procedural",
        distractors.procedural,
        DISTRACTOR_WEIGHT,
    )?;
    check.value(
        "distractors.primitives",
        distractors.primitives,
        DISTRACTOR_WEIGHT,
    )?;
    check.value("distractors.files", distractors.files, DISTRACTOR_WEIGHT)?;
    check.interval(
        "distractors.primitive_size_m",
        distractors.primitive_size_m,
        PRIMITIVE_SIZE_M,
    )?;
    check.value(
        "distractors.in_front_probability",
        distractors.in_front_probability,
        PROBABILITY,
    )?;
    check.interval(
        "distractors.spread_m",
        distractors.spread_m,
        DISTRACTOR_SPREAD_M,
    )?;
    let targets = spec.target_categories();
    if let Some(&category) = distractors.categories.iter().find(|c| targets.contains(c)) {
        return Err(SceneError::DistractorCategory {
            origin: check.origin.to_owned(),
            detail: format!(
                "{} is a target category; distractors must be of other categories",
                category.name()
            ),
        });
    }
    if distractors.max > 0 {
        if distractors.procedural + distractors.primitives + distractors.files <= 0.0 {
            return Err(SceneError::DistractorCategory {
                origin: check.origin.to_owned(),
                detail: "at least one of procedural, primitives, files must be above 0".to_owned(),
            });
        }
        if distractors.procedural > 0.0 && distractors.categories_for(&targets).is_empty() {
            return Err(SceneError::DistractorCategory {
                origin: check.origin.to_owned(),
                detail: "procedural > 0 but every category is a target category; set \
                         procedural = 0"
                    .to_owned(),
            });
        }
    }
    Ok(())
}

struct Checker<'a> {
    origin: &'a str,
}

impl Checker<'_> {
    /// `value` must lie in `allowed` (NaN never does).
    fn value(&self, key: &str, value: f64, allowed: Interval) -> Result<(), SceneError> {
        if allowed.contains(value) {
            Ok(())
        } else {
            Err(SceneError::OutOfRange {
                origin: self.origin.to_owned(),
                key: key.to_owned(),
                value,
                min: allowed.min,
                max: allowed.max,
            })
        }
    }

    /// A `[min, max]` array: both entries in `allowed` (named `key[0]`, `key[1]`), min <= max.
    fn interval(&self, key: &str, interval: Interval, allowed: Interval) -> Result<(), SceneError> {
        self.value(&format!("{key}[0]"), interval.min, allowed)?;
        self.value(&format!("{key}[1]"), interval.max, allowed)?;
        self.ordered(key, interval.min, interval.max)
    }

    /// A table with `min` and `max` keys: both in `allowed` (named `key.min`, `key.max`).
    fn bounds(&self, key: &str, min: f64, max: f64, allowed: Interval) -> Result<(), SceneError> {
        self.value(&format!("{key}.min"), min, allowed)?;
        self.value(&format!("{key}.max"), max, allowed)?;
        self.ordered(key, min, max)
    }

    /// The error for a value outside a range with an open end, written as `allowed`.
    fn outside(&self, key: &str, value: f64, allowed: String) -> SceneError {
        SceneError::OutsideBounds {
            origin: self.origin.to_owned(),
            key: key.to_owned(),
            value,
            allowed,
        }
    }

    fn ordered(&self, key: &str, min: f64, max: f64) -> Result<(), SceneError> {
        if min <= max {
            Ok(())
        } else {
            Err(SceneError::InvertedRange {
                origin: self.origin.to_owned(),
                key: key.to_owned(),
                min,
                max,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::scene::{SceneError, SceneSpec};

    fn error_of(randomisation: &str) -> String {
        let text = format!("[randomisation]\n{randomisation}\n");
        SceneSpec::from_toml_str(&text, "r.toml")
            .expect_err("invalid")
            .to_string()
    }

    #[test]
    fn randomisation_keys_are_range_checked_by_name() {
        for (line, expected) in [
            (
                "albedo_jitter = 1.0",
                "r.toml: randomisation.albedo_jitter = 1 is outside the allowed range [0, 1)",
            ),
            (
                "albedo_jitter = -0.1",
                "randomisation.albedo_jitter = -0.1 is outside the allowed range [0, 1)",
            ),
            (
                "background_images = 1.5",
                "randomisation.background_images = 1.5 is outside the allowed range [0, 1]",
            ),
            (
                "background_zoom = [0.5, 2.0]",
                "randomisation.background_zoom[0] = 0.5 is outside the allowed range [1, 16]",
            ),
            (
                "noise_sigma = [0.2, 0.1]",
                "randomisation.noise_sigma = [0.2, 0.1] has its minimum above its maximum",
            ),
            (
                "noise_probability = nan",
                "randomisation.noise_probability = NaN is outside",
            ),
            (
                "blur_sigma_px = [0.0, 1.0]",
                "randomisation.blur_sigma_px[0] = 0 is outside the allowed range (0, 10]",
            ),
            (
                "blur_sigma_px = [1.0, 11.0]",
                "randomisation.blur_sigma_px[1] = 11 is outside the allowed range (0, 10]",
            ),
            ("blur_probability = 2", "randomisation.blur_probability = 2"),
        ] {
            let err = error_of(line);
            assert!(err.contains(expected), "{line}: {err}");
        }
        let unknown = SceneSpec::from_toml_str("[randomisation]\nnoise = 0.1\n", "r.toml")
            .expect_err("unknown key");
        assert!(matches!(unknown, SceneError::Parse { .. }), "{unknown}");
        assert!(unknown.to_string().contains("noise_sigma"), "{unknown}");
    }

    #[test]
    fn render_options_are_checked_and_serialised_only_when_set() {
        for bad in [0, 2, 3, 8] {
            let text = format!("[render]\nantialias = {bad}\n");
            let error = SceneSpec::from_toml_str(&text, "s.toml")
                .expect_err("bad sample count")
                .to_string();
            assert_eq!(
                error,
                format!(
                    "s.toml: render.antialias = {bad} is outside the allowed range {{1 (off), 4}}"
                )
            );
        }
        let plain = SceneSpec::from_toml_str("[render]\nantialias = 1\n", "s.toml").expect("ok");
        assert!(!plain.to_toml_string().expect("toml").contains("[render]"));
        let set = SceneSpec::from_toml_str("[render]\nantialias = 4\nmipmaps = true\n", "s.toml")
            .expect("ok");
        let text = set.to_toml_string().expect("toml");
        assert!(
            text.contains("[render]\nantialias = 4\nmipmaps = true\n"),
            "{text}"
        );
        assert_eq!(SceneSpec::from_toml_str(&text, "again").expect("ok"), set);
    }

    #[test]
    fn shading_is_lambert_or_pbr_and_serialised_only_when_pbr() {
        let error = SceneSpec::from_toml_str("[render]\nshading = \"phong\"\n", "s.toml")
            .expect_err("unknown model")
            .to_string();
        assert!(
            error.starts_with("s.toml:2:")
                && error.contains("render.shading")
                && error.contains("`lambert`")
                && error.contains("`pbr`")
                && !error.contains('\n'),
            "{error}"
        );
        let lambert =
            SceneSpec::from_toml_str("[render]\nshading = \"lambert\"\n", "s.toml").expect("ok");
        assert_eq!(lambert, SceneSpec::default());
        assert!(!lambert.to_toml_string().expect("toml").contains("shading"));
        let pbr = SceneSpec::from_toml_str("[render]\nshading = \"pbr\"\n", "s.toml").expect("ok");
        assert_eq!(pbr.render().shading, crate::scene::ShadingModel::Pbr);
        let text = pbr.to_toml_string().expect("toml");
        assert!(text.contains("shading = \"pbr\""), "{text}");
        assert_eq!(SceneSpec::from_toml_str(&text, "again").expect("ok"), pbr);
    }

    #[test]
    fn default_randomisation_is_left_out_of_the_serialised_scene() {
        let plain = SceneSpec::default().to_toml_string().expect("toml");
        assert!(!plain.contains("randomisation"), "{plain}");
        let json = serde_json::to_string(&SceneSpec::default()).expect("json");
        assert!(!json.contains("randomisation"), "{json}");
        let jittered =
            SceneSpec::from_toml_str("[randomisation]\nalbedo_jitter = 0.2\n", "j").expect("valid");
        let text = jittered.to_toml_string().expect("toml");
        assert!(text.contains("[randomisation]"), "{text}");
        let back = SceneSpec::from_toml_str(&text, "back").expect("parses back");
        assert_eq!(back, jittered);
    }
}
