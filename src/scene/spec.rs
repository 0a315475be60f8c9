//! `SceneSpec`: the structure of a scene file, data only. Parsing, the built-in presets and
//! the validated overrides live in `load`, the ranges in `validate`.
//!
//! The struct mirrors the file: one struct per `[section]`, field names equal to the keys,
//! angles in degrees (`*_deg`) as written. Samplers convert to radians.

use serde::{Deserialize, Serialize};

use crate::category::Category;
use crate::scene::distribution::{FocalDistribution, Interval};

/// A validated scene: image size, object source, and the distributions of camera, pose,
/// lighting and background that every sample is drawn from.
///
/// Obtain one from [`SceneSpec::from_toml_str`], [`SceneSpec::load`], [`SceneSpec::preset`] or
/// [`Default`] (equal to the `default` preset); all of them validate, and the `with_*`
/// overrides re-validate, so a `SceneSpec` always holds values inside the documented ranges.
/// Missing keys and sections take their defaults (see `docs/scene.md`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneSpec {
    pub(super) image: ImageSpec,
    pub(super) objects: ObjectsSpec,
    pub(super) camera: CameraSpec,
    pub(super) pose: PoseSpec,
    pub(super) lighting: LightingSpec,
    pub(super) background: BackgroundSpec,
    /// Left out of the serialised scene while every key is at its default, so that scenes
    /// without randomisation keep the manifest bytes they had before the section existed.
    #[serde(skip_serializing_if = "RandomisationSpec::is_default")]
    pub(super) randomisation: RandomisationSpec,
    /// Left out of the serialised scene while every key is at its default, like
    /// `randomisation`.
    #[serde(skip_serializing_if = "RenderSpec::is_default")]
    pub(super) render: RenderSpec,
    /// Left out of the serialised scene while every key is at its default (no environment),
    /// like `randomisation`.
    #[serde(skip_serializing_if = "EnvironmentSpec::is_default")]
    pub(super) environment: EnvironmentSpec,
    /// Left out of the serialised scene while every key is at its default (no effect), like
    /// `randomisation`.
    #[serde(skip_serializing_if = "SensorSpec::is_default")]
    pub(super) sensor: SensorSpec,
    /// Left out of the serialised scene while every key is at its default (no distractors),
    /// like `randomisation`.
    #[serde(skip_serializing_if = "DistractorsSpec::is_default")]
    pub(super) distractors: DistractorsSpec,
}

/// `[image]`: the size of the rendered images.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImageSpec {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

impl Default for ImageSpec {
    fn default() -> Self {
        Self {
            width: 512,
            height: 512,
        }
    }
}

/// `[objects]`: what is rendered.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObjectsSpec {
    /// The object category.
    pub category: Category,
    /// How many procedural models the run generates; each object of a sample picks one of them.
    pub procedural_models: u32,
    /// The fewest objects per image.
    pub min: u32,
    /// The most objects per image; each sample draws its count uniformly from `min..=max`.
    pub max: u32,
    /// Relative weights of the categories each object is drawn from (`[objects.mix]`); empty
    /// (the default): every object is of `category`.
    #[serde(skip_serializing_if = "CategoryMix::is_empty")]
    pub mix: CategoryMix,
}

/// `[objects.mix]`: relative weights of the categories of a scene's objects. When any weight is
/// set, each object draws its category in proportion to them, `category` weighing its own
/// entry, or 1 when it has none; a category of weight 0 is never drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CategoryMix {
    /// Weight of chairs.
    pub chair: f64,
    /// Weight of tables.
    pub table: f64,
    /// Weight of sofas.
    pub sofa: f64,
    /// Weight of beds.
    pub bed: f64,
    /// Weight of cars.
    pub car: f64,
}

impl CategoryMix {
    /// Whether no weight is set: every object is of the scene's category.
    pub fn is_empty(&self) -> bool {
        Category::ALL.iter().all(|&c| self.weight(c) == 0.0)
    }

    /// The weight given to `category`.
    pub fn weight(&self, category: Category) -> f64 {
        match category {
            Category::Chair => self.chair,
            Category::Table => self.table,
            Category::Sofa => self.sofa,
            Category::Bed => self.bed,
            Category::Car => self.car,
        }
    }

    /// The categories drawn and their weights for a scene of `category`, in
    /// [`Category::ALL`] order; just `category` when the mix is empty.
    pub fn weights(&self, category: Category) -> Vec<(Category, f64)> {
        if self.is_empty() {
            return vec![(category, 1.0)];
        }
        Category::ALL
            .into_iter()
            .map(|c| {
                let w = self.weight(c);
                (c, if c == category && w == 0.0 { 1.0 } else { w })
            })
            .filter(|&(_, w)| w > 0.0)
            .collect()
    }
}

impl Default for ObjectsSpec {
    fn default() -> Self {
        Self {
            category: Category::Chair,
            procedural_models: 64,
            min: 1,
            max: 1,
            mix: CategoryMix::default(),
        }
    }
}

/// `[camera]`: the intrinsics distribution. Every key but `focal_mm` defaults to the ideal
/// camera (square pixels, centred principal point, no skew, no distortion, no crop) and is
/// left out of the serialised scene while at its default, so that ideal scenes keep their
/// manifest bytes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSpec {
    /// Focal length in millimetres on the 32 mm sensor: `f_px = f_mm * width / 32` (`fx`; the
    /// width is the virtual frame's when `crop` is set).
    pub focal_mm: FocalDistribution,
    /// The aspect ratio `fy / fx`, drawn uniformly; `[1, 1]`: square pixels.
    #[serde(skip_serializing_if = "is_unit")]
    pub aspect: Interval,
    /// The principal point's offset from the frame centre, as a fraction of the frame width
    /// (x) and height (y), drawn uniformly per axis; `[0, 0]`: centred.
    #[serde(skip_serializing_if = "is_zero")]
    pub principal_offset: Interval,
    /// The skew `K[0][1] / fx`, drawn uniformly; `[0, 0]`: none.
    #[serde(skip_serializing_if = "is_zero")]
    pub skew: Interval,
    /// `[camera.distortion]`: the lens distortion model and its coefficient ranges.
    #[serde(skip_serializing_if = "DistortionSpec::is_none")]
    pub distortion: DistortionSpec,
    /// `[camera.crop]`: images as random crops of a larger virtual frame.
    #[serde(skip_serializing_if = "CropSpec::is_none")]
    pub crop: CropSpec,
}

impl Default for CameraSpec {
    fn default() -> Self {
        Self {
            focal_mm: FocalDistribution::default(),
            aspect: Interval::new(1.0, 1.0),
            principal_offset: Interval::new(0.0, 0.0),
            skew: Interval::new(0.0, 0.0),
            distortion: DistortionSpec::default(),
            crop: CropSpec::default(),
        }
    }
}

impl CameraSpec {
    /// Whether every sample gets the ideal camera of today's datasets: square pixels, centred
    /// principal point, no skew, no distortion, no crop.
    pub fn is_ideal(&self) -> bool {
        is_unit(&self.aspect)
            && is_zero(&self.principal_offset)
            && is_zero(&self.skew)
            && self.distortion.is_none()
            && self.crop.is_none()
    }
}

fn is_unit(interval: &Interval) -> bool {
    interval.min == 1.0 && interval.max == 1.0
}

fn is_zero(interval: &Interval) -> bool {
    interval.min == 0.0 && interval.max == 0.0
}

/// A lens distortion model as scene files name it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DistortionModelName {
    /// No distortion.
    #[default]
    None,
    /// OpenCV's standard model: `k1, k2, p1, p2, k3`.
    Standard,
    /// OpenCV's rational model: the standard model and `k4, k5, k6` in the denominator.
    Rational,
    /// OpenCV's fisheye model (`cv2.fisheye`): `k1..k4` in the ray angle.
    Fisheye,
}

/// `[camera.distortion]`: a model and one uniform range per coefficient, each drawn
/// independently per image (`[0, 0]`, the default, for a coefficient the scene leaves out).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DistortionSpec {
    /// The model.
    pub model: DistortionModelName,
    /// Radial `k1` (standard, rational, fisheye).
    #[serde(skip_serializing_if = "is_zero")]
    pub k1: Interval,
    /// Radial `k2` (standard, rational, fisheye).
    #[serde(skip_serializing_if = "is_zero")]
    pub k2: Interval,
    /// Tangential `p1` (standard, rational).
    #[serde(skip_serializing_if = "is_zero")]
    pub p1: Interval,
    /// Tangential `p2` (standard, rational).
    #[serde(skip_serializing_if = "is_zero")]
    pub p2: Interval,
    /// Radial `k3` (standard, rational, fisheye).
    #[serde(skip_serializing_if = "is_zero")]
    pub k3: Interval,
    /// `k4`: the rational denominator's `r^2` term, or the fisheye `theta^9` term.
    #[serde(skip_serializing_if = "is_zero")]
    pub k4: Interval,
    /// The rational denominator's `r^4` term.
    #[serde(skip_serializing_if = "is_zero")]
    pub k5: Interval,
    /// The rational denominator's `r^6` term.
    #[serde(skip_serializing_if = "is_zero")]
    pub k6: Interval,
}

impl Default for DistortionSpec {
    fn default() -> Self {
        let zero = Interval::new(0.0, 0.0);
        Self {
            model: DistortionModelName::None,
            k1: zero,
            k2: zero,
            p1: zero,
            p2: zero,
            k3: zero,
            k4: zero,
            k5: zero,
            k6: zero,
        }
    }
}

impl DistortionSpec {
    /// Whether the scene has no distortion.
    pub fn is_none(&self) -> bool {
        *self == Self::default()
    }

    /// Every coefficient key with its range, in OpenCV's order.
    pub fn coefficients(&self) -> [(&'static str, Interval); 8] {
        [
            ("k1", self.k1),
            ("k2", self.k2),
            ("p1", self.p1),
            ("p2", self.p2),
            ("k3", self.k3),
            ("k4", self.k4),
            ("k5", self.k5),
            ("k6", self.k6),
        ]
    }

    /// The keys the model uses (the others must stay `[0, 0]`).
    pub fn used_keys(&self) -> &'static [&'static str] {
        match self.model {
            DistortionModelName::None => &[],
            DistortionModelName::Standard => &["k1", "k2", "p1", "p2", "k3"],
            DistortionModelName::Rational => &["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"],
            DistortionModelName::Fisheye => &["k1", "k2", "k3", "k4"],
        }
    }
}

/// `[camera.crop]`: each image is a random window of a larger virtual frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CropSpec {
    /// The virtual frame's size over the image's, drawn uniformly (the same on both axes);
    /// `[1, 1]`: no crop.
    pub frame_scale: Interval,
}

impl Default for CropSpec {
    fn default() -> Self {
        Self {
            frame_scale: Interval::new(1.0, 1.0),
        }
    }
}

impl CropSpec {
    /// Whether images are the whole frame.
    pub fn is_none(&self) -> bool {
        is_unit(&self.frame_scale)
    }
}

/// `[pose]`: the viewpoint, the object's size and position in the image.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseSpec {
    /// Azimuth of the viewing direction about the object's +y axis, degrees; 0 looks at the
    /// front (from +z), 90 from the object's right (+x).
    pub azimuth_deg: Interval,
    /// Elevation of the viewing direction above the object's xz plane, degrees; positive looks
    /// down from above.
    pub elevation_deg: Interval,
    /// Roll of the camera about its optical axis, degrees.
    pub inplane_deg: Interval,
    /// Projected length of the 3D box diagonal over the image diagonal (dimensionless).
    pub apparent_size: Interval,
    /// Offset of the box centre's projection from the principal point, as a fraction of the
    /// image width (x) and height (y); drawn independently per axis.
    pub placement: Interval,
    /// Probability that a sample is placed for truncation instead of by `placement`.
    pub truncation_probability: f64,
    /// For truncation samples: the distance of the box centre's projection from the principal
    /// point, as a fraction of half the image size, in a uniformly random direction.
    pub truncation_placement: Interval,
    /// Minimum camera depth of the box's bounding sphere, as a fraction of the box diagonal.
    /// A view that would come closer is moved back along the same ray, which lowers its
    /// apparent size; it keeps the whole object in front of the camera at short focal lengths.
    pub near_clearance: f64,
}

impl Default for PoseSpec {
    fn default() -> Self {
        Self {
            azimuth_deg: Interval::new(0.0, 360.0),
            elevation_deg: Interval::new(-5.0, 45.0),
            inplane_deg: Interval::new(-10.0, 10.0),
            apparent_size: Interval::new(0.35, 0.75),
            placement: Interval::new(-0.15, 0.15),
            truncation_probability: 0.1,
            truncation_placement: Interval::new(0.35, 0.6),
            near_clearance: 0.1,
        }
    }
}

/// Where a sample's environment light comes from (`lighting.environment`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LightEnvironment {
    /// No environment: the white `ambient` term (and, with any other light-rig key set, the
    /// same ambient as a uniform environment).
    #[default]
    None,
    /// The same radiance from every direction (`environment_intensity`, white).
    Uniform,
    /// The procedural sky: a gradient from horizon to zenith over a darker ground; the
    /// `[environment]` street's own sky colours when it has one.
    Sky,
    /// The procedural indoor rig: walls, a bright ceiling panel, a window, a dark floor.
    Indoor,
    /// Equirectangular `.hdr` / `.exr` files of `environments` (or `--environments DIR`).
    Maps,
}

/// `[lighting]`: an ambient term plus one directional light fixed in the object frame; with the
/// light-rig keys (`environment`, `lights`, `light_temperature_k`, `ambient_occlusion`) an
/// environment, up to three lights and ambient occlusion instead (`docs/realism.md`). Every
/// light-rig key is left out of the serialised scene at its default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LightingSpec {
    /// Ambient intensity (linear, multiplies the albedo).
    pub ambient: Interval,
    /// Directional light intensity (linear, multiplies the albedo and `max(0, n . l)`).
    pub intensity: Interval,
    /// Azimuth of the light about the object's +y axis relative to the camera's azimuth,
    /// degrees; 0 lights the side the camera sees, +-180 lights it from behind.
    pub azimuth_deg: Interval,
    /// Elevation of the light above the object's xz plane, degrees.
    pub elevation_deg: Interval,
    /// Per-channel relative jitter of the light colour around white (0 = always white).
    pub color_jitter: f64,
    /// The environment light: `none` (default), `uniform`, `sky`, `indoor` or `maps`.
    #[serde(skip_serializing_if = "LightingSpec::is_default_environment")]
    pub environment: LightEnvironment,
    /// The folder of `.hdr` / `.exr` maps for `environment = "maps"` (relative paths from the
    /// working directory); `--environments DIR` overrides it.
    #[serde(skip_serializing_if = "String::is_empty")]
    pub environments: String,
    /// Factor on the environment's radiance, drawn per sample.
    #[serde(skip_serializing_if = "LightingSpec::is_default_environment_intensity")]
    pub environment_intensity: Interval,
    /// Rotation of the environment about the up axis, degrees, drawn per sample.
    #[serde(skip_serializing_if = "LightingSpec::is_default_environment_rotation")]
    pub environment_rotation_deg: Interval,
    /// Directional lights per sample, 1 to 3: the first as `intensity`, `azimuth_deg`,
    /// `elevation_deg` say, the others with `fill_intensity`.
    #[serde(skip_serializing_if = "LightingSpec::is_default_lights")]
    pub lights: u32,
    /// Intensity of the second and third lights.
    #[serde(skip_serializing_if = "LightingSpec::is_default_fill_intensity")]
    pub fill_intensity: Interval,
    /// Colour temperature of each light, kelvin, drawn per light; `[0, 0]` (default) keeps
    /// white lights (with `color_jitter`).
    #[serde(skip_serializing_if = "LightingSpec::is_default_temperature")]
    pub light_temperature_k: Interval,
    /// Radius of the soft shadows' filter, shadow-map texels (light-rig frames only).
    #[serde(skip_serializing_if = "LightingSpec::is_default_shadow_softness")]
    pub shadow_softness_texels: f64,
    /// Strength of the screen-space ambient occlusion of the environment light, 0 (off) to 1.
    #[serde(skip_serializing_if = "LightingSpec::is_default_ambient_occlusion")]
    pub ambient_occlusion: f64,
    /// Radius of the ambient occlusion's neighbourhood, metres.
    #[serde(skip_serializing_if = "LightingSpec::is_default_ambient_occlusion_radius")]
    pub ambient_occlusion_radius_m: f64,
}

impl Default for LightingSpec {
    fn default() -> Self {
        Self {
            ambient: Interval::new(0.15, 0.45),
            intensity: Interval::new(0.6, 1.3),
            azimuth_deg: Interval::new(-180.0, 180.0),
            elevation_deg: Interval::new(10.0, 80.0),
            color_jitter: 0.1,
            environment: LightEnvironment::None,
            environments: String::new(),
            environment_intensity: Self::DEFAULT_ENVIRONMENT_INTENSITY,
            environment_rotation_deg: Self::DEFAULT_ENVIRONMENT_ROTATION_DEG,
            lights: 1,
            fill_intensity: Self::DEFAULT_FILL_INTENSITY,
            light_temperature_k: Interval::new(0.0, 0.0),
            shadow_softness_texels: Self::DEFAULT_SHADOW_SOFTNESS_TEXELS,
            ambient_occlusion: 0.0,
            ambient_occlusion_radius_m: Self::DEFAULT_AMBIENT_OCCLUSION_RADIUS_M,
        }
    }
}

impl LightingSpec {
    const DEFAULT_ENVIRONMENT_INTENSITY: Interval = Interval::new(1.0, 1.0);
    const DEFAULT_ENVIRONMENT_ROTATION_DEG: Interval = Interval::new(-180.0, 180.0);
    const DEFAULT_FILL_INTENSITY: Interval = Interval::new(0.2, 0.6);
    const DEFAULT_SHADOW_SOFTNESS_TEXELS: f64 = 2.0;
    const DEFAULT_AMBIENT_OCCLUSION_RADIUS_M: f64 = 0.5;

    /// Whether a sample is lit by the light rig (an environment, several or tinted lights,
    /// ambient occlusion) rather than by the ambient term and one light alone.
    pub fn uses_rig(&self) -> bool {
        self.environment != LightEnvironment::None
            || self.lights > 1
            || self.light_temperature_k.max > 0.0
            || self.ambient_occlusion > 0.0
    }

    fn is_default_environment(value: &LightEnvironment) -> bool {
        *value == LightEnvironment::None
    }

    fn is_default_environment_intensity(value: &Interval) -> bool {
        *value == Self::DEFAULT_ENVIRONMENT_INTENSITY
    }

    fn is_default_environment_rotation(value: &Interval) -> bool {
        *value == Self::DEFAULT_ENVIRONMENT_ROTATION_DEG
    }

    fn is_default_lights(value: &u32) -> bool {
        *value == 1
    }

    fn is_default_fill_intensity(value: &Interval) -> bool {
        *value == Self::DEFAULT_FILL_INTENSITY
    }

    fn is_default_temperature(value: &Interval) -> bool {
        value.min == 0.0 && value.max == 0.0
    }

    fn is_default_shadow_softness(value: &f64) -> bool {
        *value == Self::DEFAULT_SHADOW_SOFTNESS_TEXELS
    }

    fn is_default_ambient_occlusion(value: &f64) -> bool {
        *value == 0.0
    }

    fn is_default_ambient_occlusion_radius(value: &f64) -> bool {
        *value == Self::DEFAULT_AMBIENT_OCCLUSION_RADIUS_M
    }
}

/// `[background]`: relative weights of the background kinds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BackgroundSpec {
    /// Weight of a solid random colour.
    pub solid: f64,
    /// Weight of a linear gradient between two random colours at a random angle.
    pub gradient: f64,
    /// Weight of a procedural fBm value-noise texture between two random colours.
    pub noise: f64,
}

impl Default for BackgroundSpec {
    fn default() -> Self {
        Self {
            solid: 1.0,
            gradient: 1.0,
            noise: 1.0,
        }
    }
}

/// `[randomisation]`: domain randomisation for pretraining, every effect off by default. The
/// effects change the RGB image (and the object colours) only, never the location field, the
/// mask or the depth.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomisationSpec {
    /// Per object and channel, its material colours are multiplied by a factor uniform in
    /// `[1 - albedo_jitter, 1 + albedo_jitter]`; 0 leaves them as they are.
    pub albedo_jitter: f64,
    /// Probability that a sample's background is a crop of a `--backgrounds` image instead of
    /// the `[background]` kinds (ignored without `--backgrounds`).
    pub background_images: f64,
    /// Zoom of the photo crop: the largest rectangle of the output's aspect inside the image,
    /// divided by the zoom (>= 1).
    pub background_zoom: Interval,
    /// Probability that a sample gets additive Gaussian sensor noise.
    pub noise_probability: f64,
    /// Standard deviation of the noise, a fraction of the full 8-bit sRGB scale.
    pub noise_sigma: Interval,
    /// Probability that a sample's RGB image is blurred (before the noise).
    pub blur_probability: f64,
    /// Standard deviation of the Gaussian blur, pixels.
    pub blur_sigma_px: Interval,
}

impl Default for RandomisationSpec {
    fn default() -> Self {
        Self {
            albedo_jitter: 0.0,
            background_images: 0.5,
            background_zoom: Interval::new(1.0, 2.0),
            noise_probability: 0.0,
            noise_sigma: Interval::new(0.005, 0.03),
            blur_probability: 0.0,
            blur_sigma_px: Interval::new(0.4, 1.2),
        }
    }
}

impl RandomisationSpec {
    /// Whether every key holds its default.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// `[render]`: how the RGB image is rendered, every option off by default. Neither option
/// changes the location field, the mask or the depth (`docs/realism.md`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderSpec {
    /// Samples per pixel of the RGB image: 1 (off) or 4 (4x multisampling).
    pub antialias: u32,
    /// Mip chains for model textures, sampled trilinearly and anisotropically.
    pub mipmaps: bool,
    /// Shadows of the directional light, cast by the objects on each other and on the
    /// `[environment]`. Left out of the serialised scene while off, so that scenes with the
    /// other options keep their manifest bytes.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub shadows: bool,
    /// The shading model: `"lambert"` (the default) or `"pbr"`. Left out of the serialised
    /// scene while Lambert, so that existing scenes keep their manifest bytes.
    #[serde(skip_serializing_if = "ShadingModel::is_lambert")]
    pub shading: ShadingModel,
}

/// `[render] shading`: how surfaces reflect light (docs/realism.md).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShadingModel {
    /// Lambert diffuse on the base colour plus a uniform ambient: every material field but the
    /// base colour and its texture ignored.
    #[default]
    Lambert,
    /// glTF's metallic-roughness model with normal, metallic-roughness and occlusion maps and
    /// the procedural families' material classes.
    Pbr,
}

impl ShadingModel {
    /// Whether this is the default, Lambert.
    pub fn is_lambert(&self) -> bool {
        *self == Self::Lambert
    }
}

impl Default for RenderSpec {
    fn default() -> Self {
        Self {
            antialias: 1,
            mipmaps: false,
            shadows: false,
            shading: ShadingModel::Lambert,
        }
    }
}

impl RenderSpec {
    /// The accepted values of `antialias`.
    pub const ANTIALIAS: [u32; 2] = [1, 4];

    /// Whether every key holds its default.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// What surrounds the objects in the RGB image (`[environment]`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EnvironmentKind {
    /// Nothing: the objects over the `[background]` (and photo) backgrounds.
    #[default]
    None,
    /// A room: floor, four walls with baseboards, a door and windows, and a ceiling.
    Room,
    /// Open ground: a road with sidewalks and verges under a sky.
    Ground,
}

/// `[environment]`: scene context rendered with the sample's camera, so that floor lines, wall
/// edges and the horizon carry the sample's true perspective (`docs/realism.md`). It changes the
/// RGB image only: the objects rest on its floor and nothing of it ever lies between the camera
/// and an object, so the location field, mask and depth are those of the objects alone.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvironmentSpec {
    /// `none` (default), `room` or `ground`.
    pub kind: EnvironmentKind,
    /// How far each wall (room) or road edge (ground) lies beyond the nearest of the objects'
    /// footprints and the camera, metres, drawn per side.
    pub margin_m: Interval,
    /// Height of the room's walls, metres; raised above the camera when it is higher.
    pub wall_height_m: Interval,
    /// Probability that the room has a ceiling (it has none when the camera is above the
    /// drawn wall height).
    pub ceiling_probability: f64,
    /// Rotation of the room or road about the vertical axis against the objects' group, degrees.
    pub yaw_deg: Interval,
    /// Probability of each of the room's walls holding a window.
    pub window_probability: f64,
    /// Probability that one wall of the room holds a door.
    pub door_probability: f64,
}

impl Default for EnvironmentSpec {
    fn default() -> Self {
        Self {
            kind: EnvironmentKind::None,
            margin_m: Interval::new(0.4, 3.0),
            wall_height_m: Interval::new(2.5, 3.2),
            ceiling_probability: 0.7,
            yaw_deg: Interval::new(-20.0, 20.0),
            window_probability: 0.5,
            door_probability: 0.6,
        }
    }
}

impl EnvironmentSpec {
    /// Whether every key holds its default.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// `[sensor]`: how the camera turns the rendered light into the stored image, drawn per sample
/// from a stream of its own (`synth::seed::Stream::Sensor`), so that it leaves every other draw
/// alone. Every effect is off by default.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorSpec {
    /// Exposure change in stops: linear light is multiplied by `2^ev`, `ev` uniform in it.
    pub exposure_ev: Interval,
    /// White balance error: each channel's gain is `1 + j U(-1, 1)`, the three divided by their
    /// mean.
    pub white_balance_jitter: f64,
    /// Vignetting: the fraction of light lost in the image's corners, drawn uniformly; the
    /// falloff is `1 - v (r / r_corner)^2` in linear light.
    pub vignetting: Interval,
    /// Share of samples stored after a JPEG round trip (compressed and decoded again).
    pub jpeg_probability: f64,
    /// JPEG quality of that round trip, uniform (rounded to an integer).
    pub jpeg_quality: Interval,
}

impl Default for SensorSpec {
    fn default() -> Self {
        Self {
            exposure_ev: Interval::new(0.0, 0.0),
            white_balance_jitter: 0.0,
            vignetting: Interval::new(0.0, 0.0),
            jpeg_probability: 0.0,
            jpeg_quality: Interval::new(70.0, 95.0),
        }
    }
}

impl SensorSpec {
    /// Whether every key holds its default.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// `[distractors]`: unannotated clutter placed around (and in front of) the targets, drawn per
/// sample from a stream of its own (`synth::seed::Stream::Distractors`), so that it leaves
/// every other draw alone. None by default (`min = max = 0`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DistractorsSpec {
    /// The fewest distractors per image.
    pub min: u32,
    /// The most distractors per image; each sample draws its count uniformly from `min..=max`.
    pub max: u32,
    /// Relative weight of procedural models of `categories`.
    pub procedural: f64,
    /// Relative weight of primitives (box, cylinder, sphere).
    pub primitives: f64,
    /// Relative weight of the model files under `files_dir` (`--distractor-models DIR`); 0
    /// (the default) draws none.
    #[serde(skip_serializing_if = "DistractorsSpec::is_zero")]
    pub files: f64,
    /// The folder of OBJ / glTF / GLB distractor models (searched like `--models`; relative
    /// paths from the working directory); `--distractor-models DIR` overrides it.
    #[serde(skip_serializing_if = "String::is_empty")]
    pub files_dir: String,
    /// The categories procedural distractors are drawn from; empty (the default): every
    /// category the targets are not drawn from. A target category is refused.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub categories: Vec<Category>,
    /// Longest side of a primitive, metres (each primitive of the pool draws its own).
    pub primitive_size_m: Interval,
    /// Probability that a distractor stands between the camera and the targets, so that it
    /// may occlude them.
    pub in_front_probability: f64,
    /// How far beyond the targets' footprints the other distractors may stand, metres.
    pub spread_m: Interval,
}

impl Default for DistractorsSpec {
    fn default() -> Self {
        Self {
            min: 0,
            max: 0,
            procedural: 1.0,
            primitives: 1.0,
            files: 0.0,
            files_dir: String::new(),
            categories: Vec::new(),
            primitive_size_m: Interval::new(0.15, 0.6),
            in_front_probability: 0.3,
            spread_m: Interval::new(0.2, 1.5),
        }
    }
}

impl DistractorsSpec {
    /// Whether every key holds its default.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    fn is_zero(weight: &f64) -> bool {
        *weight == 0.0
    }

    /// Whether samples may show distractors from model files (`max > 0`, `files > 0`).
    pub fn draws_files(&self) -> bool {
        self.max > 0 && self.files > 0.0
    }

    /// The categories procedural distractors of a scene whose targets are drawn from
    /// `targets` come from, in [`Category::ALL`] order.
    pub fn categories_for(&self, targets: &[Category]) -> Vec<Category> {
        Category::ALL
            .into_iter()
            .filter(|c| {
                if self.categories.is_empty() {
                    !targets.contains(c)
                } else {
                    self.categories.contains(c)
                }
            })
            .collect()
    }
}

impl SceneSpec {
    /// `[distractors]`.
    pub fn distractors(&self) -> &DistractorsSpec {
        &self.distractors
    }

    /// The categories the scene's targets are drawn from (`objects.category` and every
    /// category of positive weight in `[objects.mix]`).
    pub fn target_categories(&self) -> Vec<Category> {
        self.objects
            .mix
            .weights(self.objects.category)
            .into_iter()
            .map(|(c, _)| c)
            .collect()
    }

    /// `[sensor]`.
    pub fn sensor(&self) -> &SensorSpec {
        &self.sensor
    }

    /// `[environment]`.
    pub fn environment(&self) -> &EnvironmentSpec {
        &self.environment
    }

    /// `[render]`.
    pub fn render(&self) -> &RenderSpec {
        &self.render
    }

    /// `[image]`.
    pub fn image(&self) -> &ImageSpec {
        &self.image
    }

    /// `[objects]`.
    pub fn objects(&self) -> &ObjectsSpec {
        &self.objects
    }

    /// `[camera]`.
    pub fn camera(&self) -> &CameraSpec {
        &self.camera
    }

    /// `[pose]`.
    pub fn pose(&self) -> &PoseSpec {
        &self.pose
    }

    /// `[lighting]`.
    pub fn lighting(&self) -> &LightingSpec {
        &self.lighting
    }

    /// `[background]`.
    pub fn background(&self) -> &BackgroundSpec {
        &self.background
    }

    /// `[randomisation]`.
    pub fn randomisation(&self) -> &RandomisationSpec {
        &self.randomisation
    }
}
