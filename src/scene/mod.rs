//! Scene files (TOML): validated scene specifications and the samplers that draw from them.
//!
//! A scene file says what a dataset looks like: image size, object category and model pool,
//! the focal-length distribution, the viewpoint / size / placement distribution, lighting and
//! background weights. [`SceneSpec`] parses one (unknown keys rejected), validates every range
//! (errors name the key path and the allowed range) and draws per-sample views with
//! [`SceneSpec::sample_view`]; [`Background::render`] draws the sampled background on the CPU.
//! Every key is documented in `docs/scene.md`.
//!
//! Split: `spec` (the file's structure, data only), `load` (TOML in and out, presets and
//! validated overrides, on top of `spec` and `validate`), `validate` (ranges),
//! `distribution` (intervals and focal distributions), `sample` (the per-sample draws and the
//! pose construction), `layout` (several objects on one ground plane), `background` (CPU
//! backgrounds), `randomisation` (the per-sample domain-randomisation draws), `environment`
//! (the room or street around the objects: its draws, its mesh and the sky), `lens` (the
//! per-image camera beyond the focal length: aspect, principal point, skew, distortion, crop),
//! `lighting` (the light rig's draws and the procedural sky and indoor environments), `error`.

mod background;
mod distribution;
mod environment;
mod error;
pub mod layout;

mod lens;
mod lighting;
mod load;
mod randomisation;
mod sample;
mod spec;
pub mod validate;

pub use background::{
    Background, NOISE_CELL_FRACTION, NOISE_CONTRAST, NOISE_GRID_STEP_PX, NOISE_MAX_OCTAVES,
    NOISE_MIN_CELL_PX, NOISE_PERSISTENCE,
};
pub use distribution::{
    FocalDistribution, Interval, IntervalLengthError, normal_cdf, normal_quantile,
};
pub use environment::{
    ENVIRONMENT_DRAWS, Environment, EnvironmentRecord, MAX_INSET_M, MIN_CAMERA_HEIGHT_M,
    MIN_MARGIN_M, Sky, sky_background,
};
pub use error::SceneError;

pub use lens::CAMERA_DRAWS;
pub use lighting::{
    INDOOR_PANEL_DEG, INDOOR_WINDOW_HALF_DEG, IndoorRig, LIGHTING_DRAWS, ProceduralSky, RigLight,
    SKY_GROUND_ALBEDO, SampledEnvironment, SampledLighting, temperature_rgb,
};
pub use load::PRESET_NAMES;
pub use randomisation::{
    PhotoCrop, RANDOMISATION_DRAWS_PER_OBJECT, RANDOMISATION_DRAWS_PER_SAMPLE,
    SampledRandomisation, SensorEffects, SensorNoise,
};
pub use sample::{
    DRAWS_PER_VIEW, Light, SampledView, centred_rotation, pose_through_pixel, view_direction,
};
pub use spec::{
    BackgroundSpec, CameraSpec, CategoryMix, CropSpec, DistortionModelName, DistortionSpec,
    DistractorsSpec, EnvironmentKind, EnvironmentSpec, ImageSpec, LightEnvironment, LightingSpec,
    ObjectsSpec, PoseSpec, RandomisationSpec, RenderSpec, SceneSpec, SensorSpec, ShadingModel,
};
