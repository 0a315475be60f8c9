//! `manifest.json`: what a dataset is, how it was made, and the conventions it follows.

use serde::{Deserialize, Serialize};

use crate::camera::SENSOR_WIDTH_MM;
use crate::category::Category;

/// The manifest's format version; bumped when a key changes meaning. 2: each sample's seed is
/// keyed by the run's `draw_key` too (format 1 datasets read the same; they cannot be resumed).
pub const MANIFEST_FORMAT_VERSION: u32 = 2;

/// The words before the threshold in [`Conventions::occluded`]: `visib_fract < 0.9`.
const OCCLUDED_RULE_PREFIX: &str = "visib_fract < ";

/// The conventions every file of a dataset follows, spelled out for readers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Conventions {
    /// Camera axes.
    pub camera_axes: String,
    /// Object frame.
    pub object_frame: String,
    /// Units.
    pub units: String,
    /// Pixel coordinates.
    pub pixel_coordinates: String,
    /// Box corner order.
    pub corner_order: String,
    /// The 19-vector.
    pub vector19: String,
    /// Sensor width the `f_mm` values refer to.
    pub sensor_width_mm: f64,
    /// Location-field EXR channels.
    pub location_field: String,
    /// Depth EXR channel.
    pub depth: String,
    /// Mask values.
    pub mask: String,
    /// The `occluded` rule.
    pub occluded: String,
    /// The `truncated` rule.
    pub truncated: String,
}

impl Conventions {
    /// The conventions synth writes, with the occlusion threshold in force.
    pub fn current(occluded_below_visib_fract: f64) -> Self {
        Self {
            camera_axes: "OpenCV: x right, y down, z forward; X_cam = R X_obj + t".into(),
            object_frame: "origin at the 3D box centre; +y up; front towards +z; +x = y cross z"
                .into(),
            units: "metres; angles in radians; focal length in pixels (f_px) and mm (f_mm)".into(),
            pixel_coordinates: "continuous; pixel (i, j) covers [i, i+1) x [j, j+1), centre \
                                (i + 0.5, j + 0.5); boxes [x_min, y_min, x_max, y_max]"
                .into(),
            corner_order: "corner k = (sx dx/2, sy dy/2, sz dz/2), sx = +1 if k&1 else -1, \
                           sy = +1 if k&2 else -1, sz = +1 if k&4 else -1"
                .into(),
            vector19: "(u0, v0, ..., u7, v7) in pixels, then (dx, dy, dz) in metres".into(),
            sensor_width_mm: SENSOR_WIDTH_MM,
            location_field: "float32 EXR, channels R, G, B = object X, Y, Z (metres) of the \
                             surface seen at the pixel centre; 0 on the background"
                .into(),
            depth: "float32 EXR, channel Y = camera z (metres), not the ray length; 0 on the \
                    background"
                .into(),
            mask: "PNG, 0 = background, k = instance_id k (8-bit; 16-bit past 255 objects)".into(),
            occluded: format!("{OCCLUDED_RULE_PREFIX}{occluded_below_visib_fract}"),
            truncated: "the amodal box leaves [0, width] x [0, height]".into(),
        }
    }

    /// The occlusion threshold the `occluded` rule states (`visib_fract < X` gives X); `None`
    /// when the rule is not of that form or X is not a number in [0, 1].
    pub fn occluded_below_visib_fract(&self) -> Option<f64> {
        let value: f64 = self
            .occluded
            .strip_prefix(OCCLUDED_RULE_PREFIX)?
            .trim()
            .parse()
            .ok()?;
        (0.0..=1.0).contains(&value).then_some(value)
    }
}

/// One model a dataset uses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelInfo {
    /// Model id, as annotations refer to it.
    pub id: String,
    /// `procedural` or the source file.
    pub source: String,
    /// Category.
    pub category: Category,
    /// Variant description (procedural models).
    pub variant: String,
    /// Triangle count.
    pub triangles: usize,
    /// 3D box dimensions `(dx, dy, dz)` in metres.
    pub dims: [f64; 3],
    /// The model's mesh inside the dataset (OBJ, canonical frame, metres).
    pub file: String,
    /// The model's index in the run's procedural pool, or in the library's sorted model list.
    pub pool_index: u64,
    /// Library models: scale factors along canonical x, y, z applied to the file (metres per
    /// file unit).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<[f64; 3]>,
    /// Library models: where the scale came from (`catalog ...`, `sidecar ...`, `size prior`,
    /// `file units ...`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_source: Option<String>,
    /// Texture files written beside the model's OBJ, relative to the dataset root.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub textures: Vec<String>,
}

/// A run's model library: the directory and loader options it was generated with, the models
/// it held and a fingerprint of their contents, so a resumed run or a shard can tell whether
/// it sees the same library.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LibraryRecord {
    /// The library directory as it was given (`--models`).
    pub dir: String,
    /// The category whose models were taken.
    pub category: Category,
    /// The files' up axis, where one was given (`--up`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub up: Option<crate::mesh::normalise::Axis>,
    /// The files' front axis, where one was given (`--front`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub front: Option<crate::mesh::normalise::Axis>,
    /// Where the scale comes from: `auto`, `catalog`, `prior` or `file`.
    pub scale_from: String,
    /// Metres per file unit, where one was given (`--unit-m`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unit_m: Option<f64>,
    /// `fail` or `skip`.
    pub on_bad_model: String,
    /// The weights file as it was given (`--model-weights`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights_file: Option<String>,
    /// Fingerprint of the whole library: every model's id, weight and content fingerprint.
    pub fingerprint: String,
    /// The usable models, in library id order (their `pool_index` order).
    pub models: Vec<LibraryModelRecord>,
    /// Files left out as bad under `on_bad_model = skip`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub skipped: Vec<SkippedModelRecord>,
}

/// One usable model of a [`LibraryRecord`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LibraryModelRecord {
    /// The model id in this dataset (annotations' `model.id`).
    pub id: String,
    /// The model file, relative to the library directory.
    pub source: String,
    /// Its sampling weight (1 unless a weights file says otherwise).
    pub weight: f64,
    /// Fingerprint of the loaded, normalised mesh (geometry, materials, texels): 16 hex digits.
    pub fingerprint: String,
}

/// A model file left out of a library as bad.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SkippedModelRecord {
    /// The file, relative to the library directory.
    pub source: String,
    /// Why it could not be used.
    pub error: String,
}

/// A folder of input files a run draws from (its background photos, `--backgrounds`; its
/// environment maps, `--environments`; its distractor models, `--distractor-models`): the folder, its files and a fingerprint of their
/// relative paths and sizes, so a resumed run or a shard can tell whether it sees the same
/// files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FileSetRecord {
    /// The folder as it was given.
    pub dir: String,
    /// The files, sorted by relative path; a sample's index into the folder points into this
    /// list.
    pub files: Vec<FileRecord>,
    /// Fingerprint of every file's relative path and size: 16 hex digits.
    pub fingerprint: String,
}

/// One file of a [`FileSetRecord`].
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileRecord {
    /// The file, relative to the folder, with `/` separators.
    pub path: String,
    /// Its size in bytes.
    pub bytes: u64,
}

/// Which part of a run a shard's dataset holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardInfo {
    /// 0-based shard index.
    pub index: u64,
    /// Number of shards.
    pub count: u64,
    /// First sample of the shard.
    pub first: u64,
    /// One past its last sample.
    pub end: u64,
}

/// The contents of `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// `synth`.
    pub generator: String,
    /// The synth version that wrote the dataset.
    pub synth_version: String,
    /// [`MANIFEST_FORMAT_VERSION`].
    pub format_version: u32,
    /// Whether every sample of the run (or shard) is written; `false` while a run is in
    /// progress or was interrupted (`synth generate --resume` continues it).
    pub complete: bool,
    /// The run seed.
    pub seed: u64,
    /// The run's draw key as 16 hex digits: with `seed` and the image id, it keys each sample's
    /// seed (`synth::seed::sample_seed`), and it hashes what the run draws from (its categories
    /// and model pool; `GenerateConfig::draw_key`). Absent in format 1, whose samples were seeded
    /// by `seed` and the image id alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub draw_key: Option<String>,
    /// Number of samples of the whole run.
    pub n: u64,
    /// The shard this dataset holds; absent for a whole run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<ShardInfo>,
    /// The adapter the images were rendered with.
    pub adapter: String,
    /// EXR compression of location fields and depth.
    pub exr_compression: crate::dataset::exr::ExrCompression,
    /// Sample type of the location fields (`f32` unless `--lf-precision f16`).
    #[serde(default)]
    pub lf_precision: crate::dataset::exr::LfPrecision,
    /// Whether location fields store only their foreground rectangle (EXR data window).
    #[serde(default)]
    pub lf_crop: bool,
    /// The resolved scene.
    pub scene: serde_json::Value,
    /// The conventions.
    pub conventions: Conventions,
    /// Every model the samples use, sorted by id.
    pub models: Vec<ModelInfo>,
    /// The model library the run drew from (`--models`); absent for procedural models.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub library: Option<LibraryRecord>,
    /// The background photos the run drew from (`--backgrounds`); absent without them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backgrounds: Option<FileSetRecord>,
    /// The environment maps the run drew from (`lighting.environment = "maps"`,
    /// `--environments`); absent without them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub environments: Option<FileSetRecord>,
    /// The model files the run's distractors drew from (`distractors.files_dir`,
    /// `--distractor-models`); absent without them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distractor_files: Option<FileSetRecord>,
    /// Where the samples are when they are not in the directory layout: the `.tar` shards of
    /// `synth generate --format webdataset`; absent for the directory layout.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub webdataset: Option<WebdatasetInfo>,
}

/// The `.tar` shards of a webdataset run (see [`crate::dataset::webdataset`]).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct WebdatasetInfo {
    /// Samples per shard (the last one of the run may hold fewer).
    pub shard_size: u64,
    /// The shard files of this dataset, in order; empty until the run is complete.
    #[serde(default)]
    pub shards: Vec<TarShardInfo>,
}

/// One `.tar` shard of a webdataset run.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TarShardInfo {
    /// The file, relative to the dataset root (`samples-000000.tar`).
    pub file: String,
    /// Its first sample.
    pub first: u64,
    /// One past its last sample.
    pub end: u64,
    /// Its size in bytes.
    pub bytes: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_occlusion_threshold_reads_back_from_the_rule_written() {
        for threshold in [0.0, 0.5, 0.9, 0.95, 1.0] {
            let conventions = Conventions::current(threshold);
            assert_eq!(conventions.occluded_below_visib_fract(), Some(threshold));
        }
        let mut conventions = Conventions::current(0.9);
        for rule in [
            "visib_fract <= 0.9",
            "visib_fract < most",
            "visib_fract < 1.5",
            "",
        ] {
            conventions.occluded = rule.to_owned();
            assert_eq!(conventions.occluded_below_visib_fract(), None, "{rule}");
        }
    }
}
