//! The per-image annotation record: one JSON object per line of `annotations.jsonl`.
//!
//! Field names and units are binding (README, "Dataset layout"). Matrices are rows; `R` maps
//! object to camera coordinates; `t` is in metres; boxes are `[x_min, y_min, x_max, y_max]` in
//! continuous pixel coordinates.

use serde::{Deserialize, Serialize};

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::camera::{CameraError, CameraModel, CameraParams, Distortion, Intrinsics, Pose};
use crate::category::Category;
use crate::geometry::Box2;

/// An object is `occluded` when less than this fraction of its pixels is visible
/// (`visib_fract`); the manifest records the threshold a dataset was written with.
pub const OCCLUDED_BELOW_VISIB_FRACT: f64 = 0.9;

/// The occlusion rule: `visib_fract < occluded_below_visib_fract`.
pub fn is_occluded(visib_fract: f64, occluded_below_visib_fract: f64) -> bool {
    visib_fract < occluded_below_visib_fract
}

/// Which model an object instance was rendered from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelRef {
    /// The model's id, unique within the dataset's manifest (e.g. `chair-0007`).
    pub id: String,
    /// Where it came from: `procedural` for built-in generators, otherwise the file path.
    pub source: String,
}

/// One object instance in an image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectAnnotation {
    /// 1-based id of the instance within its image; its value in the instance mask.
    pub instance_id: u32,
    /// The object's category.
    pub category: Category,
    /// The model it was rendered from.
    pub model: ModelRef,
    /// Rotation, object to camera, as three rows.
    #[serde(rename = "R")]
    pub rotation: [[f64; 3]; 3],
    /// Translation in metres: the object's box centre in camera coordinates.
    pub t: [f64; 3],
    /// The 3D box dimensions `(dx, dy, dz)` in metres.
    pub dims: [f64; 3],
    /// The 8 box corners in object coordinates (metres), in the documented corner order.
    pub box_corners_3d: [[f64; 3]; 8],
    /// The projections of `box_corners_3d` in pixels (may lie outside the image).
    pub box_corners_2d: [[f64; 2]; 8],
    /// The GP2C 19-vector: `box_corners_2d` flattened, then `dims`.
    pub vector19: Vec<f64>,
    /// The visible 2D box from the instance mask; `null` when no pixel is visible.
    pub bbox_visible: Option<Box2>,
    /// The amodal 2D box of the projected mesh (may extend past the image).
    pub bbox_amodal: Box2,
    /// Pixels of the object rendered alone, inside the image.
    pub px_count_all: u64,
    /// Pixels of the object in the instance mask.
    pub px_count_visib: u64,
    /// `px_count_visib / px_count_all`; 0 when `px_count_all` is 0.
    pub visib_fract: f64,
    /// Whether the amodal box leaves the image.
    pub truncated: bool,
    /// Whether `visib_fract` is below the occlusion threshold (see the manifest's conventions).
    pub occluded: bool,
    /// The factors (r, g, b) the object's material colours were multiplied by
    /// (`randomisation.albedo_jitter`); absent when they were not jittered.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub albedo_scale: Option<[f64; 3]>,
}

/// One distractor in an image (`[distractors]`): clutter rendered into every output like a
/// target (its own value in the mask, its own object coordinates in the location field, its
/// depth), but not a target: no box corners, no 19-vector, not in `objects`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DistractorAnnotation {
    /// Its value in the instance mask: above every target's `instance_id`.
    pub instance_id: u32,
    /// Always true: tells a distractor record from a target's where both are mixed.
    pub distractor: bool,
    /// `procedural` (another category's procedural model), `primitive`, or `file` (one of the
    /// run's distractor model files, `distractors.files_dir`).
    pub kind: String,
    /// The category of a procedural distractor; absent for primitives.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub category: Option<Category>,
    /// The shape of a primitive (`box`, `cylinder`, `sphere`); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shape: Option<String>,
    /// The model: `{id, source}`, e.g. `{car-0003, procedural}`, `{box-0012, primitive}`,
    /// `{shelf/lamp.obj, file}` (the file's path relative to `distractors.files_dir`). Not
    /// written to `models/`: rebuilt from the run seed and the scene, or read from the file
    /// again (`synth scene export`).
    pub model: ModelRef,
    /// Rotation, object to camera, as three rows.
    #[serde(rename = "R")]
    pub rotation: [[f64; 3]; 3],
    /// Translation in metres: its box centre in camera coordinates.
    pub t: [f64; 3],
    /// Its 3D box dimensions `(dx, dy, dz)` in metres.
    pub dims: [f64; 3],
    /// Whether it was placed between the camera and the targets.
    pub in_front: bool,
    /// The visible 2D box from the instance mask; `null` when no pixel is visible.
    pub bbox_visible: Option<Box2>,
    /// Pixels of the distractor rendered alone, inside the image.
    pub px_count_all: u64,
    /// Pixels of the distractor in the instance mask.
    pub px_count_visib: u64,
    /// `px_count_visib / px_count_all`; 0 when `px_count_all` is 0.
    pub visib_fract: f64,
}

impl DistractorAnnotation {
    /// The pose (`camera_from_object`) the record holds; `R` is taken as written.
    pub fn pose(&self) -> Pose {
        let m = Matrix3::from_fn(|r, c| self.rotation[r][c]);
        Pose::new(Rotation3::from_matrix_unchecked(m), Vector3::from(self.t))
    }
}

/// What domain randomisation did to an image's RGB (never to its location field, mask or
/// depth). Each field is absent when its effect was not used.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RandomisationRecord {
    /// The background photo, relative to the run's `--backgrounds` directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub background_image: Option<String>,
    /// The part of the photo shown, `[x_min, y_min, x_max, y_max]` in the photo's pixel
    /// coordinates (continuous, pixel edges), before mirroring.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub background_crop_px: Option<[f64; 4]>,
    /// Whether the crop is shown mirrored left to right.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub background_mirrored: Option<bool>,
    /// Standard deviation of the blur, pixels (applied before the noise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blur_sigma_px: Option<f64>,
    /// Standard deviation of the additive Gaussian noise, a fraction of the 8-bit full scale.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_sigma: Option<f64>,
    /// Exposure change in stops (`[sensor]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exposure_ev: Option<f64>,
    /// White-balance gains on linear R, G, B (mean 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub white_balance: Option<[f64; 3]>,
    /// Fraction of light lost in the image corners.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vignetting: Option<f64>,
    /// Quality of the JPEG round trip the stored RGB went through.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jpeg_quality: Option<u8>,
    /// The light rig's environment (`[lighting] environment`): `uniform`, `sky`, `indoor`,
    /// or the map's path relative to `lighting.environments`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub environment_light: Option<String>,
    /// The environment's turn about the up axis, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub environment_rotation_deg: Option<f64>,
    /// Factor on the environment's radiance.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub environment_intensity: Option<f64>,
    /// The light rig's directional lights: the view's own first, then the fill lights.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub lights: Vec<LightRecord>,
}

/// One directional light of the light rig.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LightRecord {
    /// Unit vector from the surface towards the light, camera coordinates (OpenCV axes).
    pub direction_in_camera: [f64; 3],
    /// Colour times intensity, linear RGB: a white Lambertian surface facing the light
    /// reflects this radiance.
    pub radiance: [f32; 3],
}

/// One image and the objects in it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageAnnotation {
    /// Index of the sample in its run, 0-based.
    pub image_id: u64,
    /// The RGB image, relative to the dataset root.
    pub rgb: String,
    /// The location field EXR, relative to the dataset root.
    pub lf: String,
    /// The instance mask PNG, relative to the dataset root.
    pub mask: String,
    /// The depth EXR, relative to the dataset root.
    pub depth: String,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length in pixels.
    pub f_px: f64,
    /// Focal length in millimetres on the 32 mm sensor.
    pub f_mm: f64,
    /// Calibration matrix as three rows: `[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`.
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// The lens distortion `{model, coefficients}` in OpenCV's conventions (docs/cameras.md);
    /// absent for a camera without distortion.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<Distortion>,
    /// The seed the sample's RNG was seeded with (derived from the run seed and `image_id`).
    pub seed: u64,
    /// The objects in the image, by `instance_id`.
    pub objects: Vec<ObjectAnnotation>,
    /// The distractors in the image (`[distractors]`), by `instance_id`; absent when none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub distractors: Vec<DistractorAnnotation>,
    /// What domain randomisation changed in the RGB image; absent when nothing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub randomisation: Option<RandomisationRecord>,
    /// The room or street around the objects (`[environment]`); absent without one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub environment: Option<crate::scene::EnvironmentRecord>,
}

impl ObjectAnnotation {
    /// The pose (`camera_from_object`) the record holds; `R` is taken as written.
    pub fn pose(&self) -> Pose {
        let m = Matrix3::from_fn(|r, c| self.rotation[r][c]);
        Pose::new(Rotation3::from_matrix_unchecked(m), Vector3::from(self.t))
    }
}

impl ImageAnnotation {
    /// Whether the record's camera is a pinhole with square pixels, no skew and no
    /// distortion (its principal point anywhere): what [`Self::intrinsics`] describes fully.
    pub fn is_square_pinhole(&self) -> bool {
        self.distortion.is_none_or(|d| d.is_none())
            && self.k[0][0] == self.k[1][1]
            && self.k[0][1] == 0.0
    }

    /// The full camera the record holds: `fx`, `fy`, `cx`, `cy` and skew from `K`, and the
    /// distortion. Errors when it has no inverse over the image.
    pub fn camera(&self) -> Result<CameraModel, CameraError> {
        CameraModel::new(CameraParams {
            fx: self.k[0][0],
            fy: self.k[1][1],
            cx: self.k[0][2],
            cy: self.k[1][2],
            skew: self.k[0][1],
            width: self.width,
            height: self.height,
            distortion: self.distortion.unwrap_or_default(),
        })
    }

    /// The intrinsics the record holds: the focal length from `f_px`, the principal point from
    /// `K` (synth writes `K[0][0] = K[1][1] = f_px`; `synth check` verifies they agree).
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            f_px: self.f_px,
            cx: self.k[0][2],
            cy: self.k[1][2],
            width: self.width,
            height: self.height,
        }
    }
}
