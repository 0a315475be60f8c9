//! `synth generate` as a library: render samples and write them as a dataset.
//!
//! Pipeline: the calling thread owns the renderer and draws sample after sample in index order;
//! a bounded queue hands frames to encoder threads, which assemble each sample (annotation,
//! composited RGB, depth) and hand it to a [`SampleSink`]; a collector commits the samples to
//! the sink in index order. [`generate`] writes into a [`DiskSink`] (the dataset layout: the
//! encoder threads encode and write PNG and EXR files atomically, the collector appends the
//! annotation lines); [`generate_into`] takes any sink. The queue bounds
//! memory, and rendering overlaps encoding. Sample `i` depends only on `(seed, draw key, i)`
//! ([`GenerateConfig::draw_key`]).

mod backgrounds;
mod distractor_files;
pub mod distractors;
pub mod effects;
mod environments;
mod file_set;
mod fingerprint;
mod model_cache;
mod model_library;
mod model_sampler;
mod on_demand;
mod process;
mod resume;

use crate::camera::{CameraError, CameraModel};
use crate::category::Category;
pub use backgrounds::{
    BACKGROUND_EXTENSIONS, BackgroundError, BackgroundPhotos, DEFAULT_BACKGROUND_CACHE_BYTES,
    MAX_BACKGROUND_DEPTH,
};
pub use distractor_files::{DistractorFiles, DistractorFilesError};
pub use environments::{
    DEFAULT_ENVIRONMENT_CACHE_MAPS, ENVIRONMENT_EXTENSIONS, EnvironmentError, EnvironmentMaps,
    MAX_ENVIRONMENT_DEPTH, read_environment_map,
};
pub use model_cache::DEFAULT_MODEL_CACHE_BYTES;
pub use model_library::{LibraryError, LibrarySpec, ModelSource, RunLibrary, dataset_model_ids};
pub use model_sampler::{
    ModelSampler, ModelWeights, WeightLine, WeightsError, draw_model_index, read_weights_file,
};
pub mod sample;
pub use on_demand::SampleGenerator;
pub use process::{peak_rss_bytes, process_cpu_time};

use rand::RngExt as _;
use std::collections::BTreeMap;
use std::fs;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use crate::dataset::exr::{ExrCompression, LfPrecision};
use crate::dataset::files::OverwriteError;
use crate::dataset::lock::{LockError, OutputLock};
use crate::dataset::manifest::{
    Conventions, MANIFEST_FORMAT_VERSION, Manifest, ModelInfo, ShardInfo, TarShardInfo,
    WebdatasetInfo,
};
use crate::dataset::webdataset;
use crate::dataset::{
    ANNOTATIONS_FILE, DatasetError, LightRecord, MANIFEST_FILE, ModelRef, RandomisationRecord,
};
use crate::geometry::project_box_corners_through;
use crate::mesh::Mesh;
use crate::render::ibl::{EnvironmentMap, Prefiltered, prefilter};
use crate::render::{
    AmbientOcclusion, BackendChoice, ContextInstance, FrameSpec, LightRig, Lighting,
    ObjectInstance, PunctualLight, RayCasts, RenderError, Renderer,
};
use crate::scene::layout::{compose, layout_on_ground};
use crate::scene::{
    CameraSpec, Environment, SampledEnvironment, SampledLighting, SampledRandomisation,
    SampledView, SceneSpec, sky_background,
};
use crate::seed::{Stream, SynthRng, derive_seed, rng_from_seed, sample_seed};
use sample::{
    OCCLUDED_BELOW_VISIB_FRACT, PlacedDistractor, PlacedObject, SampleError, SampleInput,
    SampleRandomisation, assemble_sample,
};
mod sink;
mod webdataset_sink;
pub use sink::{DiskReceipt, DiskSink, Resumed, RunEnd, RunStart, Sample, SampleSink};
pub use webdataset_sink::{WebdatasetReceipt, WebdatasetSink};

/// Directories a dataset root holds.
pub use crate::dataset::SAMPLE_DIRS as DATASET_DIRS;
/// The distractor models' cache gets this fraction (1 / share) of `model_cache_bytes` on top.
const DISTRACTOR_CACHE_SHARE: u64 = 4;
/// How many times a sample redraws its view when a box corner falls behind the camera.
pub const MAX_VIEW_ATTEMPTS: u32 = 64;
/// Frames queued between the renderer and the encoders, per encoder thread.
const QUEUE_FRAMES_PER_ENCODER: usize = 2;
/// Memory the frames in flight (queued, and being encoded) may take; at large image sizes fewer
/// encoder threads and a shorter queue keep them within it (see [`frames_in_flight`]). The
/// output bytes do not depend on it.
pub const FRAME_MEMORY_BUDGET_BYTES: u64 = 2 << 30;
/// Bytes per pixel of a rendered frame: sRGB colour (4), location field (12), instance id (4).
const FRAME_BYTES_PER_PX: u64 = 20;
/// Bytes per pixel an encoder thread adds to its frame while it assembles and encodes the
/// sample: background, composite, depth and foreground mask, the encoded files and the EXR
/// encoder's working copies.
const ENCODE_BYTES_PER_PX: u64 = 64;

/// Bytes per output pixel a frame through per-pixel rays holds at most before its ray casts
/// ([`crate::render::PendingCast`]), for a `width x height` image with up to `instances`
/// objects and distractors: the visibility buffer (colour, triangle bits and ids, 20 bytes a
/// pixel, its side at most [`crate::render::MAX_PINHOLE_SCALE`] times the image's larger
/// one), each instance's own buffer when there are several (16 bytes a pixel) and the
/// approximate rays (16 bytes an output pixel).
pub fn pending_bytes_per_px(width: u32, height: u32, instances: u32) -> u64 {
    let px = (u64::from(width) * u64::from(height)).max(1);
    let side = u64::from(width.max(height));
    let scale = crate::render::MAX_PINHOLE_SCALE as u64;
    let visibility_px = (scale * side).pow(2);
    let alone = if instances > 1 {
        u64::from(instances)
    } else {
        0
    };
    (visibility_px * (20 + 16 * alone)).div_ceil(px) + 16
}

/// Encoder threads and queue length for frames of `width x height` within `budget_bytes`:
/// at most `threads` encoders, each holding a frame and its encoding; then up to
/// two queued frames per encoder in what is left. A frame through per-pixel rays reaches its
/// encoder before its ray casts, `pending_bytes_per_px` per pixel ([`pending_bytes_per_px`];
/// 0 for scenes whose frames all come ready). At least one encoder always runs (a frame
/// larger than the budget is encoded alone, the queue empty).
pub fn frames_in_flight(
    width: u32,
    height: u32,
    threads: usize,
    pending_bytes_per_px: u64,
    budget_bytes: u64,
) -> (usize, usize) {
    let px = u64::from(width) * u64::from(height);
    let per_encoder = px * (FRAME_BYTES_PER_PX + ENCODE_BYTES_PER_PX + pending_bytes_per_px);
    let per_queued = px * FRAME_BYTES_PER_PX.max(pending_bytes_per_px);
    let encoders = (budget_bytes / per_encoder.max(1)).clamp(1, threads.max(1) as u64);
    let left = budget_bytes.saturating_sub(encoders * per_encoder);
    let queue = (left / per_queued.max(1)).min(encoders * QUEUE_FRAMES_PER_ENCODER as u64);
    (encoders as usize, queue as usize)
}

/// One shard of a run: shard `index` of `count` renders a contiguous block of the run's samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    /// 0-based shard index, below `count`.
    pub index: u64,
    /// Number of shards the run is split into.
    pub count: u64,
}

impl Shard {
    /// The samples of a run of `n` this shard renders: `[n * index / count, n * (index + 1) / count)`.
    pub fn range(&self, n: u64) -> Range<u64> {
        let bound = |k: u64| (u128::from(n) * u128::from(k) / u128::from(self.count)) as u64;
        bound(self.index)..bound(self.index + 1)
    }
}

/// How a run stores its samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum OutputFormat {
    /// The directory layout: `rgb/`, `lf/`, `mask/`, `depth/` and `annotations.jsonl`
    /// ([`DiskSink`]).
    #[default]
    Directory,
    /// `.tar` shards of `shard_size` samples each, for `webdataset.WebDataset`
    /// ([`WebdatasetSink`], [`crate::dataset::webdataset`]).
    Webdataset {
        /// Samples per `.tar` shard.
        shard_size: u64,
    },
}

/// A validated `generate` run.
#[derive(Clone, Debug)]
pub struct GenerateConfig {
    /// The resolved scene.
    pub scene: SceneSpec,
    /// Number of samples of the whole run (all shards).
    pub n: u64,
    /// Run seed.
    pub seed: u64,
    /// Dataset root (of this shard, when sharded).
    pub out_dir: PathBuf,
    /// Graphics backend.
    pub backend: BackendChoice,
    /// EXR compression for location fields and depth.
    pub exr_compression: ExrCompression,
    /// Sample type of the location fields.
    pub lf_precision: LfPrecision,
    /// Store location fields cropped to the foreground (the EXR data window).
    pub lf_crop: bool,
    /// Encoder threads; `None` for one per core.
    pub encoder_threads: Option<usize>,
    /// The shard this process renders; `None` for the whole run.
    pub shard: Option<Shard>,
    /// Continue the interrupted run in `out_dir` instead of starting a new one.
    pub resume: bool,
    /// Replace the dataset in `out_dir`: remove exactly the files synth wrote there, refusing
    /// (touching nothing) when it holds anything else. Without it a new run needs `out_dir`
    /// absent or empty.
    pub overwrite: bool,
    /// Memory budget for cached models (CPU and device copies), bytes.
    pub model_cache_bytes: u64,
    /// Where the models come from: the procedural pool or a loaded library.
    pub models: ModelSource,
    /// The background photos (`--backgrounds`), if any; `[randomisation]` says how often
    /// samples show them.
    pub backgrounds: Option<Arc<BackgroundPhotos>>,
    /// How [`generate`] stores the samples.
    pub format: OutputFormat,
    /// The environment maps of `[lighting] environment = "maps"`, opened from the scene's
    /// `lighting.environments` folder (see [`EnvironmentMaps::open`]).
    pub environments: Option<Arc<EnvironmentMaps>>,
    /// The distractor model files of `distractors.files`, opened from the scene's
    /// `distractors.files_dir` folder (see [`DistractorFiles::open`]).
    pub distractor_files: Option<Arc<DistractorFiles>>,
}

impl GenerateConfig {
    /// A new run of `n` samples of `scene` with run seed `seed` into `out_dir`, everything else
    /// at its default: the first backend that works ([`BackendChoice::Auto`]), RLE-compressed
    /// f32 location fields stored whole, one encoder thread per core, the whole run (no shard),
    /// `out_dir` absent or empty (no resume, no overwrite), [`DEFAULT_MODEL_CACHE_BYTES`] of
    /// cached models, procedural models and no background photos, in the directory layout.
    pub fn new(scene: SceneSpec, n: u64, seed: u64, out_dir: impl Into<PathBuf>) -> Self {
        Self {
            scene,
            n,
            seed,
            out_dir: out_dir.into(),
            backend: BackendChoice::Auto,
            exr_compression: ExrCompression::default(),
            lf_precision: LfPrecision::default(),
            lf_crop: false,
            encoder_threads: None,
            shard: None,
            resume: false,
            overwrite: false,
            model_cache_bytes: DEFAULT_MODEL_CACHE_BYTES,
            models: ModelSource::Procedural,
            backgrounds: None,
            format: OutputFormat::Directory,
            environments: None,
            distractor_files: None,
        }
    }

    /// The configuration that resumes the run `manifest` describes in `out_dir`: its scene
    /// (validated again), n, seed, encodings and shard, with `resume` set and the other fields
    /// at [`GenerateConfig::new`]'s defaults. The run's model library, background photos and
    /// distractor model files are not loaded here: set [`GenerateConfig::models`],
    /// [`GenerateConfig::backgrounds`] and [`GenerateConfig::distractor_files`] from
    /// `manifest.library`, `manifest.backgrounds` and `manifest.distractor_files`.
    pub fn from_manifest(
        manifest: &Manifest,
        out_dir: impl Into<PathBuf>,
    ) -> Result<Self, GenerateError> {
        let out_dir = out_dir.into();
        let path = out_dir.join(MANIFEST_FILE);
        let scene: SceneSpec = serde_json::from_value(manifest.scene.clone()).map_err(|e| {
            GenerateError::ResumeMismatch {
                path: path.clone(),
                detail: format!("bad scene: {e}"),
            }
        })?;
        crate::scene::validate::validate(&scene, &path.display().to_string())?;
        if manifest.format_version < MANIFEST_FORMAT_VERSION {
            return Err(GenerateError::ResumeMismatch {
                path,
                detail: format!(
                    "format_version {} seeds its samples without a draw key, so this synth \
                     would not continue it with the same samples; resume it with the synth \
                     {} that began it, or start a new run",
                    manifest.format_version, manifest.synth_version
                ),
            });
        }
        Ok(Self {
            exr_compression: manifest.exr_compression,
            lf_precision: manifest.lf_precision,
            lf_crop: manifest.lf_crop,
            shard: manifest.shard.map(|s| Shard {
                index: s.index,
                count: s.count,
            }),
            resume: true,
            format: manifest
                .webdataset
                .as_ref()
                .map_or(OutputFormat::Directory, |w| OutputFormat::Webdataset {
                    shard_size: w.shard_size,
                }),
            ..Self::new(scene, manifest.n, manifest.seed, out_dir)
        })
    }

    /// The run's draw key ([`crate::seed::draw_key`]): a hash of what its samples draw from,
    /// which keys every sample's seed beside the run seed and the index. Its words, in order:
    /// the model source (0 for the procedural pool, 1 for a library); for the procedural pool the
    /// scene's category id, its `procedural_models` and, per category with a weight in
    /// `[objects.mix]`, the category id and the weight's bits; for a library its category id
    /// and its fingerprint (the manifest's `library.fingerprint`: every model's id, source,
    /// weight and contents). So runs of different categories or model pools draw different
    /// views for the same run seed, and the shards and resumes of one run the same.
    pub fn draw_key(&self) -> u64 {
        let objects = self.scene.objects();
        let mut words = Vec::new();
        match self.models.library() {
            None => {
                words.extend([0, u64::from(objects.category.id())]);
                words.push(u64::from(objects.procedural_models));
                for category in Category::ALL {
                    let weight = objects.mix.weight(category);
                    if weight != 0.0 {
                        words.extend([u64::from(category.id()), weight.to_bits()]);
                    }
                }
            }
            Some(library) => {
                let record = library.record();
                words.extend([1, u64::from(record.category.id())]);
                words.push(u64::from_str_radix(&record.fingerprint, 16).unwrap_or(0));
            }
        }
        crate::seed::draw_key(&words)
    }

    /// The sample indices this configuration renders: the whole run, or the shard's block.
    /// In the webdataset format a shard's block is whole `.tar` shards (`--shard K/N` takes
    /// block K of N of the run's `.tar` shards), so that the processes of a split write the
    /// `.tar` files one run writes.
    pub fn range(&self) -> Range<u64> {
        match (self.shard, self.format) {
            (None, _) => 0..self.n,
            (Some(shard), OutputFormat::Directory) => shard.range(self.n),
            (Some(shard), OutputFormat::Webdataset { shard_size }) => {
                let tars = shard.range(webdataset::shard_count(self.n, shard_size));
                let start = webdataset::shard_samples(tars.start, self.n, shard_size).start;
                start..webdataset::shard_samples(tars.end, self.n, shard_size).start
            }
        }
    }
}

/// What a run did and how long its stages took.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GenerateSummary {
    /// Samples written by this call (not counting those a resumed run found done).
    pub samples: u64,
    /// Samples a resumed run found already done.
    pub resumed_from: u64,
    /// Whether the run stopped early because it was asked to (SIGINT).
    pub interrupted: bool,
    /// Wall-clock time.
    pub elapsed: Duration,
    /// Bytes written, all files together.
    pub bytes_written: u64,
    /// The adapter used.
    pub adapter: String,
    /// Time the renderer spent drawing and waiting for the device (render thread).
    pub render: Duration,
    /// Time spent copying frames out of mapped buffers (render thread).
    pub readback: Duration,
    /// Time spent assembling, encoding and writing samples, summed over encoder threads.
    pub encode: Duration,
    /// Encoder threads used.
    pub encoder_threads: usize,
    /// Peak resident memory of the process in bytes, where the OS reports it.
    pub peak_rss_bytes: Option<u64>,
    /// CPU time the whole process (renderer, driver and encoder threads) spent on the run,
    /// where the OS reports it.
    pub cpu_time: Option<Duration>,
    /// Models of the run's library (0 for procedural models).
    pub library_models: usize,
    /// Library files left out as bad (`--on-bad-model skip`).
    pub skipped_models: usize,
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GenerateError {
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// Writing failed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// A sample could not be assembled.
    #[error(transparent)]
    Sample(#[from] SampleError),
    /// No valid view was found for a sample.
    #[error(
        "sample {image_id}: no view in {MAX_VIEW_ATTEMPTS} draws keeps every box corner in \
         front of the camera; widen pose.apparent_size or camera.focal_mm"
    )]
    NoValidView {
        /// The sample.
        image_id: u64,
    },
    /// A drawn camera has no inverse over the image (the scene check keeps the radial models
    /// valid; tangential terms can still fold a camera over).
    #[error("sample {image_id}: the drawn camera is invalid: {source}")]
    Camera {
        /// The sample.
        image_id: u64,
        /// What is wrong with it.
        source: CameraError,
    },
    /// Procedural models cannot be generated for this scene.
    #[error("procedural model {id}: {detail}")]
    Model {
        /// Model id.
        id: String,
        /// What is wrong.
        detail: String,
    },
    /// The model library cannot be used.
    #[error(transparent)]
    Library(#[from] LibraryError),
    /// The background photos cannot be used.
    #[error(transparent)]
    Backgrounds(#[from] BackgroundError),
    /// A resumed run's dataset was begun with another model source.
    #[error("{path}: {detail}")]
    ResumeMismatch {
        /// The manifest.
        path: PathBuf,
        /// What differs.
        detail: String,
    },
    /// The output is locked by another process or cannot be locked.
    #[error(transparent)]
    Lock(#[from] LockError),
    /// The output holds files that a new run may not replace.
    #[error(transparent)]
    Overwrite(#[from] OverwriteError),
    /// A resumed run's recorded scene is not valid.
    #[error(transparent)]
    Scene(#[from] crate::scene::SceneError),
    /// An environment map could not be read.
    #[error(transparent)]
    Environment(#[from] EnvironmentError),
    /// The scene lights with environment maps but none were opened.
    #[error(
        "lighting.environment = \"maps\" needs a folder of .hdr / .exr maps: set \
         lighting.environments in the scene or pass --environments DIR"
    )]
    NoEnvironmentMaps,
    /// A distractor model file could not be used.
    #[error(transparent)]
    DistractorFiles(#[from] DistractorFilesError),
    /// The scene draws distractors from model files but none were opened.
    #[error(
        "distractors.files > 0 needs a folder of distractor models: set distractors.files_dir \
         in the scene or pass --distractor-models DIR"
    )]
    NoDistractorFiles,
    /// A [`SampleSink`] could not take a sample or a model.
    #[error("sample sink: {0}")]
    Sink(Box<dyn std::error::Error + Send + Sync>),
    /// An encoder thread stopped unexpectedly.
    #[error("an encoder thread stopped unexpectedly")]
    EncoderLost,
}

/// A rendered frame on its way to an encoder.
struct Job {
    image_id: u64,
    seed: u64,
    view: SampledView,
    /// The image's camera: the view's ideal camera unless `[camera]` draws more.
    camera: CameraModel,
    objects: Vec<PlacedObject>,
    distractors: Vec<PlacedDistractor>,
    randomisation: SampledRandomisation,
    environment: Option<Environment>,
    /// The light rig drawn for the sample, if the scene has one.
    lighting: Option<SampledLighting>,
}

/// A sample's rendered frame as the render thread hands it on: ready, or through a camera
/// whose exact rays, ray casts and colour resampling the encoder thread finishes (so that the
/// render thread draws the next frame meanwhile; the bytes are the same).
enum JobFrame {
    Ready(crate::render::RenderedFrame),
    Pending(Box<crate::render::PendingCast>),
}

impl JobFrame {
    fn finish(self) -> crate::render::RenderedFrame {
        match self {
            Self::Ready(frame) => frame,
            Self::Pending(pending) => pending.finish(),
        }
    }
}

/// A sample the sink received, on its way to be committed in order.
struct Done<R> {
    image_id: u64,
    receipt: R,
}

/// The light rig of a sample: its environment prefiltered (a map from the cache, or the
/// procedural one built at [`PROCEDURAL_ENVIRONMENT_WIDTH_PX`]), the rotation into its frame.
struct SampleRig {
    sampled: SampledLighting,
    environment: Arc<Prefiltered>,
    environment_from_camera: nalgebra::Rotation3<f64>,
    lights: Vec<PunctualLight>,
}

/// Width of the map a procedural environment (sky, indoor rig, uniform) is drawn into for
/// prefiltering, texels (height: half).
pub const PROCEDURAL_ENVIRONMENT_WIDTH_PX: u32 = 64;

/// Draws sample `seed`'s light rig, if its scene has one, and prefilters its environment.
fn sample_rig(
    config: &GenerateConfig,
    seed: u64,
    view: &SampledView,
    environment: Option<&Environment>,
) -> Result<Option<SampleRig>, GenerateError> {
    let lighting = config.scene.lighting();
    let maps = config.environments.as_deref();
    let Some(sampled) = lighting.sample_rig(
        seed,
        &view.light,
        &view.pose.rotation,
        view.azimuth_rad,
        environment.and_then(|e| e.sky.as_ref()),
        maps.map_or(0, EnvironmentMaps::len),
    ) else {
        return Ok(None);
    };
    let prefiltered = match (&sampled.environment, maps) {
        (SampledEnvironment::Map { index }, Some(maps)) => maps.prefiltered(*index)?,
        (SampledEnvironment::Map { .. }, None) => return Err(GenerateError::NoEnvironmentMaps),
        (procedural, _) => {
            let width = PROCEDURAL_ENVIRONMENT_WIDTH_PX;
            let map = EnvironmentMap::from_fn(width, width / 2, |d| {
                procedural.radiance(d).unwrap_or_default().map(|c| c as f32)
            });
            // The specular chain only where a material reads it (PBR shading).
            Arc::new(prefilter(
                &map,
                config.scene.render().shading == crate::scene::ShadingModel::Pbr,
            ))
        }
    };
    let environment_from_camera =
        nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), sampled.rotation_rad)
            * view.pose.rotation.inverse();
    let lights = sampled
        .lights
        .iter()
        .map(|l| PunctualLight {
            direction_in_camera: l.direction_in_camera.map(|c| c as f32).into(),
            radiance: l.radiance,
        })
        .collect();
    Ok(Some(SampleRig {
        sampled,
        environment: prefiltered,
        environment_from_camera,
        lights,
    }))
}

impl SampleRig {
    /// The renderer's view of it.
    fn light_rig(&self, spec: &crate::scene::LightingSpec) -> LightRig<'_> {
        LightRig {
            environment: &self.environment,
            environment_from_camera: self.environment_from_camera,
            environment_intensity: self.sampled.intensity as f32,
            lights: &self.lights,
            shadow_filter_texels: spec.shadow_softness_texels as f32,
            ambient_occlusion: (spec.ambient_occlusion > 0.0).then_some(AmbientOcclusion {
                strength: spec.ambient_occlusion as f32,
                radius_m: spec.ambient_occlusion_radius_m as f32,
            }),
        }
    }
}

/// Writes the light rig a sample drew into its randomisation record.
fn record_lighting(
    record: &mut RandomisationRecord,
    lighting: &SampledLighting,
    maps: Option<&EnvironmentMaps>,
) {
    record.environment_light = Some(match lighting.environment {
        SampledEnvironment::Uniform { .. } => "uniform".to_owned(),
        SampledEnvironment::Sky(_) => "sky".to_owned(),
        SampledEnvironment::Indoor(_) => "indoor".to_owned(),
        SampledEnvironment::Map { index } => maps
            .and_then(|m| m.relative_path(index))
            .map_or_else(|| format!("map {index}"), str::to_owned),
    });
    record.environment_rotation_deg = Some(lighting.rotation_rad.to_degrees());
    record.environment_intensity = Some(lighting.intensity);
    record.lights = lighting
        .lights
        .iter()
        .map(|l| LightRecord {
            direction_in_camera: l.direction_in_camera.into(),
            radiance: l.radiance,
        })
        .collect();
}

fn lighting_of(view: &SampledView) -> Lighting {
    let l = &view.light;
    let d = l.direction_in_camera;
    Lighting {
        direction_in_camera: [d.x as f32, d.y as f32, d.z as f32],
        radiance: l.color.map(|c| c * l.intensity),
        ambient: [l.ambient; 3],
    }
}

/// Whether every 3D box corner of an object lies in front of the camera.
fn corners_in_front(
    camera_from_object: &crate::camera::Pose,
    dims: &nalgebra::Vector3<f64>,
) -> bool {
    crate::geometry::box_corners(dims)
        .iter()
        .all(|c| camera_from_object.transform(c).z > 0.0)
}

/// Creates the dataset directories under `out_dir` (which must exist or be creatable).
pub fn create_layout(out_dir: &Path) -> Result<(), DatasetError> {
    for dir in DATASET_DIRS {
        let path = out_dir.join(dir);
        fs::create_dir_all(&path).map_err(|source| DatasetError::Io { path, source })?;
    }
    Ok(())
}

/// Creates `dir` if needed and takes its lock, held until the returned guard drops; a second
/// writer fails at once. Also returns the outermost folder this created, if any.
fn lock_output(dir: &Path) -> Result<(OutputLock, Option<PathBuf>), GenerateError> {
    let created = dir
        .ancestors()
        .take_while(|a| !a.as_os_str().is_empty() && fs::symlink_metadata(a).is_err())
        .last()
        .map(Path::to_owned);
    fs::create_dir_all(dir).map_err(|source| DatasetError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let lock = match OutputLock::acquire(dir) {
        Ok(lock) => lock,
        Err(e) => {
            if let Some(created) = &created {
                remove_empty_dirs(dir, created);
            }
            return Err(e.into());
        }
    };
    Ok((lock, created))
}

/// Removes `dir` and its ancestors up to `outermost`, while they are empty.
fn remove_empty_dirs(dir: &Path, outermost: &Path) {
    for a in dir.ancestors() {
        if fs::remove_dir(a).is_err() || a == outermost {
            break;
        }
    }
}

fn json_bytes(value: &impl serde::Serialize, what: &'static str) -> Result<Vec<u8>, DatasetError> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(|e| DatasetError::Encode {
        what,
        detail: e.to_string(),
    })?;
    bytes.push(b'\n');
    Ok(bytes)
}

/// The manifest of a run, provisional (`complete: false`, no models) until the run ends.
fn manifest_of(
    config: &GenerateConfig,
    adapter: &str,
    models: Vec<ModelInfo>,
    complete: bool,
    shards: Vec<TarShardInfo>,
) -> Result<Manifest, DatasetError> {
    Ok(Manifest {
        generator: "synth".into(),
        synth_version: env!("CARGO_PKG_VERSION").into(),
        format_version: MANIFEST_FORMAT_VERSION,
        complete,
        seed: config.seed,
        draw_key: Some(format!("{:016x}", config.draw_key())),
        n: config.n,
        shard: config.shard.map(|s| ShardInfo {
            index: s.index,
            count: s.count,
            first: config.range().start,
            end: config.range().end,
        }),
        adapter: adapter.to_owned(),
        exr_compression: config.exr_compression,
        lf_precision: config.lf_precision,
        lf_crop: config.lf_crop,
        scene: serde_json::to_value(&config.scene).map_err(|e| DatasetError::Encode {
            what: "manifest",
            detail: e.to_string(),
        })?,
        conventions: Conventions::current(OCCLUDED_BELOW_VISIB_FRACT),
        models,
        library: config.models.record(),
        backgrounds: config.backgrounds.as_ref().map(|b| b.record().clone()),
        environments: config.environments.as_ref().map(|e| e.record().clone()),
        distractor_files: config.distractor_files.as_ref().map(|d| d.record().clone()),
        webdataset: match config.format {
            OutputFormat::Directory => None,
            OutputFormat::Webdataset { shard_size } => Some(WebdatasetInfo { shard_size, shards }),
        },
    })
}

/// Renders and writes the samples of `config.range()` as a dataset in `config.out_dir` (the
/// [`DiskSink`], or the [`WebdatasetSink`] for [`OutputFormat::Webdataset`]); `progress` is called with the number of samples of the range that are done.
/// When `cancel` becomes true, the run stops after the samples in flight and leaves a dataset
/// that `resume` continues.
pub fn generate(
    config: &GenerateConfig,
    progress: &(dyn Fn(u64) + Sync),
    cancel: &AtomicBool,
) -> Result<GenerateSummary, GenerateError> {
    let start = Instant::now();
    let cpu_at_start = process_cpu_time();
    match config.format {
        OutputFormat::Directory => {
            let mut sink = DiskSink::open(config)?;
            run(config, &mut sink, progress, cancel, start, cpu_at_start)
        }
        OutputFormat::Webdataset { .. } => {
            let mut sink = WebdatasetSink::open(config)?;
            run(config, &mut sink, progress, cancel, start, cpu_at_start)
        }
    }
}

/// Renders the samples of `config.range()` into `sink` (see [`SampleSink`] for the order of
/// its calls); `progress` is called with the number of samples of the range that are
/// committed. When `cancel` becomes true, the run stops after the samples in flight.
/// `config.out_dir`, `resume` and `overwrite` mean only what `sink` makes of them.
pub fn generate_into<S: SampleSink>(
    config: &GenerateConfig,
    sink: &mut S,
    progress: &(dyn Fn(u64) + Sync),
    cancel: &AtomicBool,
) -> Result<GenerateSummary, GenerateError> {
    run(
        config,
        sink,
        progress,
        cancel,
        Instant::now(),
        process_cpu_time(),
    )
}

/// Opens the renderer of a run: `config.backend` with the scene's `[render]` options.
fn open_renderer(config: &GenerateConfig) -> Result<Renderer, GenerateError> {
    let render = config.scene.render();
    let options = crate::render::RenderOptions {
        antialias_samples: render.antialias,
        mipmaps: render.mipmaps,
        shadows: render.shadows,
        shading: match render.shading {
            crate::scene::ShadingModel::Lambert => crate::render::Shading::Lambert,
            crate::scene::ShadingModel::Pbr => crate::render::Shading::Pbr,
        },
    };
    Ok(Renderer::with_options(config.backend, options)?)
}

fn run<S: SampleSink>(
    config: &GenerateConfig,
    sink: &mut S,
    progress: &(dyn Fn(u64) + Sync),
    cancel: &AtomicBool,
    start: Instant,
    cpu_at_start: Option<Duration>,
) -> Result<GenerateSummary, GenerateError> {
    let range = config.range();
    let mut renderer = open_renderer(config)?;
    let adapter = renderer.adapter().to_string();
    let resumed = sink.begin(&RunStart {
        config,
        adapter: &adapter,
    })?;
    let done_before = resumed.done;
    let category = config.scene.objects().category;
    let mut used_models = std::collections::BTreeSet::new();
    for id in &resumed.model_ids {
        let index = config
            .models
            .index_of(category, id)
            .or_else(|| mixed_model_key(config, id))
            .ok_or_else(|| GenerateError::ResumeMismatch {
                path: config.out_dir.join(ANNOTATIONS_FILE),
                detail: format!("annotations use model {id}, which the run's models lack"),
            })?;
        used_models.insert(index);
    }
    progress(done_before);

    let image = config.scene.image();
    let pending_per_px = if config.scene.camera().is_ideal() {
        0
    } else {
        let instances = config.scene.objects().max + config.scene.distractors().max;
        pending_bytes_per_px(image.width, image.height, instances)
    };
    let (encoder_threads, queue_frames) = frames_in_flight(
        image.width,
        image.height,
        config
            .encoder_threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        pending_per_px,
        FRAME_MEMORY_BUDGET_BYTES,
    );
    let sampler = config
        .models
        .sampler(config.scene.objects().procedural_models);

    let mut pool = model_cache::ModelCache::new(config.model_cache_bytes);
    let mut distractor_pool =
        distractors::DistractorCache::new(config.model_cache_bytes / DISTRACTOR_CACHE_SHARE);
    let stop = AtomicBool::new(false);
    let first_error: Mutex<Option<(u64, GenerateError)>> = Mutex::new(None);
    let record_error = |image_id: u64, error: GenerateError| {
        stop.store(true, Ordering::SeqCst);
        let mut slot = first_error.lock().unwrap_or_else(|e| e.into_inner());
        if slot.as_ref().is_none_or(|(i, _)| image_id < *i) {
            *slot = Some((image_id, error));
        }
    };

    let (job_tx, job_rx) = mpsc::sync_channel::<(Job, JobFrame)>(queue_frames);
    let job_rx = Mutex::new(job_rx);
    let (done_tx, done_rx) = mpsc::channel::<Done<S::Receipt>>();
    let encode_time = Mutex::new(Duration::ZERO);
    let mut render_time = Duration::ZERO;
    let mut readback_time = Duration::ZERO;
    let mut bytes_written = 0u64;
    let mut written = 0u64;
    let first = range.start + done_before;

    let shared = &*sink;
    std::thread::scope(|scope| {
        let sink = shared;
        for _ in 0..encoder_threads {
            let done_tx = done_tx.clone();
            let (job_rx, stop, encode_time, record_error) =
                (&job_rx, &stop, &encode_time, &record_error);
            scope.spawn(move || {
                // With several encoders each finishes its frames' ray casts on a thread of
                // its own: frames then overlap, and the render thread's pool stays free for the
                // next frame's rays. A lone encoder uses every core for them.
                let own = (encoder_threads > 1)
                    .then(|| rayon::ThreadPoolBuilder::new().num_threads(1).build().ok())
                    .flatten();
                loop {
                    let job = {
                        let rx = job_rx.lock().unwrap_or_else(|e| e.into_inner());
                        rx.recv()
                    };
                    let Ok((job, frame)) = job else { break };
                    if stop.load(Ordering::SeqCst) {
                        continue;
                    }
                    let t0 = Instant::now();
                    let frame = match &own {
                        Some(pool) => pool.install(|| frame.finish()),
                        None => frame.finish(),
                    };
                    match assemble_and_sink(config, &job, &frame, sink) {
                        Ok(done) => {
                            let _ = done_tx.send(done);
                        }
                        Err(e) => record_error(job.image_id, e),
                    }
                    *encode_time.lock().unwrap_or_else(|e| e.into_inner()) += t0.elapsed();
                }
            });
        }
        drop(done_tx);

        let collector = scope.spawn(|| -> Result<(u64, u64), GenerateError> {
            let mut pending: BTreeMap<u64, Done<S::Receipt>> = BTreeMap::new();
            let mut next = first;
            let mut bytes = 0u64;
            for done in done_rx {
                pending.insert(done.image_id, done);
                let mut advanced = false;
                while let Some(done) = pending.remove(&next) {
                    bytes += sink.commit(next, done.receipt)?;
                    next += 1;
                    advanced = true;
                }
                if advanced {
                    progress(next - range.start);
                }
            }
            Ok((next - first, bytes))
        });

        for image_id in first..range.end {
            if stop.load(Ordering::SeqCst) || cancel.load(Ordering::SeqCst) {
                break;
            }
            let pools = (&mut pool, &mut distractor_pool);
            match render_sample(config, &mut renderer, pools, image_id, &sampler, sink) {
                Ok((job, frame, render, readback)) => {
                    render_time += render;
                    readback_time += readback;
                    if job_tx.send((job, frame)).is_err() {
                        record_error(image_id, GenerateError::EncoderLost);
                        break;
                    }
                }
                Err(e) => {
                    record_error(image_id, e);
                    break;
                }
            }
        }
        drop(job_tx);
        match collector.join() {
            Ok(Ok((count, bytes))) => {
                written = count;
                bytes_written = bytes;
            }
            Ok(Err(e)) => record_error(u64::MAX, e),
            Err(_) => record_error(u64::MAX, GenerateError::EncoderLost),
        }
    });

    if let Some((_, error)) = first_error.into_inner().unwrap_or_else(|e| e.into_inner()) {
        return Err(error);
    }
    let interrupted = done_before + written < range.end - range.start;
    let mut models = Vec::new();
    if !interrupted {
        used_models.extend(pool.infos().keys().copied());
        models = pool.write_remaining(config, used_models, &|info, mesh| sink.model(info, mesh))?;
        models.sort_by(|a, b| a.id.cmp(&b.id));
    }
    bytes_written += sink.finish(&RunEnd {
        interrupted,
        models: &models,
    })?;

    Ok(GenerateSummary {
        samples: written,
        resumed_from: done_before,
        interrupted,
        elapsed: start.elapsed(),
        bytes_written,
        adapter,
        render: render_time,
        readback: readback_time,
        encode: encode_time.into_inner().unwrap_or_else(|e| e.into_inner()),
        encoder_threads,
        peak_rss_bytes: peak_rss_bytes(),
        cpu_time: process_cpu_time()
            .zip(cpu_at_start)
            .map(|(end, start)| end.saturating_sub(start)),
        library_models: config.models.library().map_or(0, RunLibrary::len),
        skipped_models: config
            .models
            .library()
            .map_or(0, |l| l.record().skipped.len()),
    })
}

/// Generates the pool model with cache key `key` (see [`model_key`]) and describes it.
fn pool_model_info(config: &GenerateConfig, key: u64) -> Result<(ModelInfo, Mesh), GenerateError> {
    let (category, index) = split_model_key(config, key);
    let model = crate::procedural::pool_model(category, config.seed, index);
    let id = crate::procedural::model_id(category, index);
    let mesh = model.mesh;
    mesh.validate().map_err(|err| GenerateError::Model {
        id: id.clone(),
        detail: err.to_string(),
    })?;
    let dims = mesh.dims();
    Ok((
        ModelInfo {
            file: format!("models/{id}.obj"),
            id,
            source: "procedural".into(),
            category,
            variant: model.variant,
            triangles: mesh.triangle_count(),
            dims: dims.into(),
            pool_index: index,
            scale: None,
            scale_source: None,
            textures: Vec::new(),
        },
        mesh,
    ))
}

/// Draws how many objects a sample's image holds: uniform in `objects.min..=objects.max`, no
/// draw when they are equal.
fn draw_object_count(config: &GenerateConfig, rng: &mut SynthRng) -> u32 {
    let objects = config.scene.objects();
    if objects.min == objects.max {
        objects.min
    } else {
        rng.random_range(objects.min..=objects.max)
    }
}

/// Bits of a model key below the category: a procedural model of the scene's own category has
/// its pool index as key; one of another `[objects.mix]` category has the category's id above
/// these bits.
const MODEL_KEY_CATEGORY_SHIFT: u32 = 32;

/// The cache key of pool model `index` of `category`.
fn model_key(config: &GenerateConfig, category: Category, index: u64) -> u64 {
    if category == config.scene.objects().category {
        index
    } else {
        (u64::from(category.id()) << MODEL_KEY_CATEGORY_SHIFT) | index
    }
}

/// The category and pool index behind a model key.
fn split_model_key(config: &GenerateConfig, key: u64) -> (Category, u64) {
    let id = key >> MODEL_KEY_CATEGORY_SHIFT;
    let index = key & ((1u64 << MODEL_KEY_CATEGORY_SHIFT) - 1);
    let category = Category::ALL
        .into_iter()
        .find(|c| u64::from(c.id()) == id)
        .unwrap_or(config.scene.objects().category);
    (category, index)
}

/// The dataset model id of target model `key` (see [`draw_scene`]): the procedural model's id,
/// or the library model's; `None` when the library has no such model.
pub fn target_model_id(config: &GenerateConfig, key: u64) -> Option<String> {
    match config.models.library() {
        None => {
            let (category, index) = split_model_key(config, key);
            Some(crate::procedural::model_id(category, index))
        }
        Some(library) => library
            .infos()
            .nth(usize::try_from(key).ok()?)
            .map(|info| info.id.clone()),
    }
}

/// The model key of a procedural model id of one of the scene's `[objects.mix]` categories.
fn mixed_model_key(config: &GenerateConfig, id: &str) -> Option<u64> {
    if config.models.library().is_some() {
        return None;
    }
    let (prefix, index) = id.rsplit_once('-')?;
    let category: Category = prefix.parse().ok()?;
    let drawn = config
        .scene
        .objects()
        .mix
        .weights(config.scene.objects().category)
        .iter()
        .any(|&(c, _)| c == category);
    drawn
        .then(|| index.parse().ok())
        .flatten()
        .map(|index| model_key(config, category, index))
}

/// Draws one object's category: no draw when `[objects.mix]` is empty.
fn draw_category(config: &GenerateConfig, rng: &mut SynthRng) -> Category {
    let objects = config.scene.objects();
    if objects.mix.is_empty() {
        return objects.category;
    }
    let weights = objects.mix.weights(objects.category);
    let total: f64 = weights.iter().map(|(_, w)| w).sum();
    let mut pick = rng.random::<f64>() * total;
    for &(category, weight) in &weights {
        if pick < weight {
            return category;
        }
        pick -= weight;
    }
    weights.last().map_or(objects.category, |&(c, _)| c)
}

/// Where a sample's models come from while its scene is drawn: the run's caches (rendering) or
/// a written dataset (`synth scene export`).
pub trait SceneModels {
    /// Target model `key` (the model cache's key: the pool index, with the category's id above
    /// bit 32 for another `[objects.mix]` category): its record, category, mesh and box
    /// dimensions.
    fn target(
        &mut self,
        key: u64,
    ) -> Result<(ModelRef, Category, Arc<Mesh>, nalgebra::Vector3<f64>), GenerateError>;
    /// A distractor's mesh.
    fn distractor(
        &mut self,
        model: crate::procedural::primitive::DistractorModel,
    ) -> Result<Arc<Mesh>, GenerateError>;
}

/// Everything sample `image_id` draws before it is rendered: its objects with their poses, the
/// view, the randomisation, the distractors and the environment.
#[derive(Clone, Debug)]
pub struct DrawnScene {
    /// The sample's seed.
    pub seed: u64,
    /// The model keys of its objects, in instance order.
    pub keys: Vec<u64>,
    /// The view of the objects' group (`view.pose` is `camera_from_group`).
    pub view: SampledView,
    /// The full camera (`[camera]`): the view's pinhole for an ideal scene.
    pub camera: CameraModel,
    /// The objects (targets), in instance order.
    pub objects: Vec<PlacedObject>,
    /// The distractors, in instance order after the objects.
    pub distractors: Vec<distractors::DrawnDistractor>,
    /// The randomisation draws.
    pub randomisation: SampledRandomisation,
    /// The room or street, if any.
    pub environment: Option<Environment>,
}

/// Draws sample `image_id`'s scene, its models from `models`, and nothing else.
///
/// Draw order: the object count (only when `objects.min < objects.max`), per object its
/// category (only when `[objects.mix]` is set) and its model index, the ground-plane layout (only for two or more objects; see
/// [`crate::scene::layout`]), then the view of the group's box, then the `[randomisation]`
/// draws (a fixed number; see [`crate::scene::RandomisationSpec::sample`]), then the
/// environment. One object is its own group, so a one-object scene draws exactly the model
/// index, the view and the randomisation. Distractors draw from a stream of their own
/// ([`distractors`]), after the view. `photo_count` is the number of background photos.
pub fn draw_scene(
    config: &GenerateConfig,
    image_id: u64,
    sampler: &ModelSampler,
    photo_count: usize,
    models: &mut dyn SceneModels,
) -> Result<DrawnScene, GenerateError> {
    let seed = sample_seed(config.seed, config.draw_key(), image_id);
    let mut rng = rng_from_seed(seed);
    let count = draw_object_count(config, &mut rng);
    let keys: Vec<u64> = (0..count)
        .map(|_| {
            let category = draw_category(config, &mut rng);
            model_key(config, category, sampler.draw(&mut rng) as u64)
        })
        .collect();
    let mut drawn = Vec::with_capacity(keys.len());
    let mut all_dims = Vec::with_capacity(keys.len());
    for &key in &keys {
        let (model, category, mesh, dims) = models.target(key)?;
        drawn.push((model, category, mesh));
        all_dims.push(dims);
    }
    let layout = (all_dims.len() > 1).then(|| layout_on_ground(&mut rng, &all_dims));
    // A validated scene has `objects.min >= 1`: there is a first object.
    let group_dims = layout.as_ref().map_or(all_dims[0], |l| l.dims);
    let poses_of = |view: &SampledView| -> Vec<crate::camera::Pose> {
        match &layout {
            None => vec![view.pose],
            Some(l) => l
                .group_from_object
                .iter()
                .map(|g| compose(&view.pose, g))
                .collect(),
        }
    };
    let camera_spec = config.scene.camera();
    let image = *config.scene.image();
    let mut camera_rng = rng_from_seed(derive_seed(
        config.seed,
        Stream::Camera,
        &[config.draw_key(), image_id],
    ));
    let frame_scale = camera_spec.sample_frame_scale(&mut camera_rng);
    let (frame_w, frame_h) = CameraSpec::frame_size(image.width, image.height, frame_scale);
    let camera_of = |view: &SampledView| -> Result<CameraModel, GenerateError> {
        if camera_spec.is_ideal() {
            return Ok(CameraModel::ideal(&view.intrinsics));
        }
        // Every attempt draws the same camera values: the stream restarts after the scale.
        camera_spec
            .sample_camera(
                &mut camera_rng.clone(),
                &view.intrinsics,
                &view.pose.translation,
                image.width,
                image.height,
            )
            .map_err(|source| GenerateError::Camera { image_id, source })
    };
    let mut view = None;
    for _ in 0..MAX_VIEW_ATTEMPTS {
        let candidate = config
            .scene
            .sample_view_in(&mut rng, group_dims, frame_w, frame_h);
        let poses = poses_of(&candidate);
        if poses
            .iter()
            .zip(&all_dims)
            .all(|(pose, dims)| corners_in_front(pose, dims))
            && Environment::camera_allowed(config.scene.environment(), &candidate.pose, &group_dims)
        {
            let camera = camera_of(&candidate)?;
            if poses
                .iter()
                .zip(&all_dims)
                .all(|(pose, dims)| project_box_corners_through(&camera, pose, dims).is_some())
            {
                view = Some((candidate, poses, camera));
                break;
            }
        }
    }
    let (view, poses, camera) = view.ok_or(GenerateError::NoValidView { image_id })?;
    let randomisation = config
        .scene
        .randomisation()
        .sample(&mut rng, photo_count, drawn.len());
    let targets_in_group: Vec<(crate::camera::Pose, nalgebra::Vector3<f64>)> = match &layout {
        None => vec![(
            crate::camera::Pose::new(nalgebra::Rotation3::identity(), nalgebra::Vector3::zeros()),
            all_dims[0],
        )],
        Some(l) => l
            .group_from_object
            .iter()
            .copied()
            .zip(all_dims.iter().copied())
            .collect(),
    };
    let drawn_distractors = distractors::draw_distractors(
        config,
        &mut |model| models.distractor(model),
        seed,
        &targets_in_group,
        &group_dims,
        &view.pose,
        drawn.len() as u32 + 1,
    )?;
    let distractor_corners: Vec<nalgebra::Vector3<f64>> = drawn_distractors
        .iter()
        .flat_map(|d| {
            crate::geometry::box_corners(&d.placed.dims).map(|c| d.group_from_object.transform(&c))
        })
        .collect();
    let environment = Environment::sample_around(
        config.scene.environment(),
        &mut rng,
        &view.pose,
        &group_dims,
        &distractor_corners,
    );
    let objects = drawn
        .into_iter()
        .zip(all_dims)
        .zip(poses)
        .enumerate()
        .map(
            |(k, (((model, category, mesh), dims), pose))| PlacedObject {
                instance_id: k as u32 + 1,
                category,
                model,
                mesh,
                dims,
                camera_from_object: pose,
            },
        )
        .collect();
    Ok(DrawnScene {
        seed,
        keys,
        view,
        camera,
        objects,
        distractors: drawn_distractors,
        randomisation,
        environment,
    })
}

/// The run's caches as a [`SceneModels`]: models are built or loaded, written through the
/// sink and uploaded on first use; their device handles are kept for the frame.
struct CachedModels<'a, S: SampleSink> {
    config: &'a GenerateConfig,
    renderer: &'a mut Renderer,
    pool: &'a mut model_cache::ModelCache,
    distractor_pool: &'a mut distractors::DistractorCache,
    sink: &'a S,
    target_handles: Vec<crate::render::ModelHandle>,
    distractor_handles: Vec<(
        crate::procedural::primitive::DistractorModel,
        crate::render::ModelHandle,
    )>,
}

impl<S: SampleSink> SceneModels for CachedModels<'_, S> {
    fn target(
        &mut self,
        key: u64,
    ) -> Result<(ModelRef, Category, Arc<Mesh>, nalgebra::Vector3<f64>), GenerateError> {
        let sink = self.sink;
        let entry = self
            .pool
            .get(self.config, self.renderer, key, &|info, mesh| {
                sink.model(info, mesh)
            })?;
        self.target_handles.push(entry.handle);
        Ok((
            ModelRef {
                id: entry.info.id.clone(),
                source: entry.info.source.clone(),
            },
            entry.info.category,
            Arc::clone(&entry.mesh),
            nalgebra::Vector3::from(entry.info.dims),
        ))
    }

    fn distractor(
        &mut self,
        model: crate::procedural::primitive::DistractorModel,
    ) -> Result<Arc<Mesh>, GenerateError> {
        let (mesh, handle) = self
            .distractor_pool
            .get(self.config, self.renderer, model)?;
        self.distractor_handles.push((model, handle));
        Ok(mesh)
    }
}

/// Draws sample `image_id`'s scene ([`draw_scene`]) and renders it.
fn render_sample(
    config: &GenerateConfig,
    renderer: &mut Renderer,
    (pool, distractor_pool): (
        &mut model_cache::ModelCache,
        &mut distractors::DistractorCache,
    ),
    image_id: u64,
    sampler: &ModelSampler,
    sink: &impl SampleSink,
) -> Result<(Job, JobFrame, Duration, Duration), GenerateError> {
    pool.begin_sample();
    distractor_pool.begin_sample();
    let photo_count = config.backgrounds.as_ref().map_or(0, |b| b.len());
    let mut models = CachedModels {
        config,
        renderer,
        pool,
        distractor_pool,
        sink,
        target_handles: Vec::new(),
        distractor_handles: Vec::new(),
    };
    let scene = draw_scene(config, image_id, sampler, photo_count, &mut models)?;
    let CachedModels {
        renderer,
        target_handles,
        distractor_handles,
        ..
    } = models;
    let DrawnScene {
        seed,
        view,
        camera,
        objects,
        distractors: drawn_distractors,
        randomisation,
        environment,
        ..
    } = scene;
    let mut instances = Vec::with_capacity(objects.len() + drawn_distractors.len());
    for (k, (object, handle)) in objects.iter().zip(target_handles).enumerate() {
        let mut instance =
            ObjectInstance::new(handle, object.camera_from_object, object.instance_id);
        if let Some(scale) = randomisation.albedo_scales[k] {
            instance.albedo_scale = scale.map(|s| s as f32);
        }
        instances.push(instance);
    }
    let mut placed_distractors = Vec::with_capacity(drawn_distractors.len());
    for drawn in drawn_distractors {
        let handle = distractor_handles
            .iter()
            .find(|(m, _)| *m == drawn.model)
            .map(|&(_, h)| h)
            .ok_or(GenerateError::EncoderLost)?;
        instances.push(ObjectInstance::new(
            handle,
            drawn.placed.camera_from_object,
            drawn.placed.instance_id,
        ));
        placed_distractors.push(drawn.placed);
    }
    let frame_spec = FrameSpec {
        intrinsics: camera.pinhole().unwrap_or(view.intrinsics),
        lighting: lighting_of(&view),
        objects: &instances,
    };
    let context_model = match &environment {
        None => None,
        Some(environment) => Some(renderer.upload_context(&environment.mesh)?),
    };
    let context = context_model.map(|model| ContextInstance {
        model,
        camera_from_context: view.pose,
    });
    let rig = sample_rig(config, seed, &view, environment.as_ref())?;
    let light_rig = rig.as_ref().map(|r| r.light_rig(config.scene.lighting()));
    // Cameras a pinhole rasteriser places exactly (the ideal one, or one with a moved
    // principal point) render as always; the others through their per-pixel rays.
    // The others through their per-pixel rays, the CPU's part left to the encoder thread.
    let frame = if camera.pinhole().is_some() {
        renderer
            .render_lit(&frame_spec, context.as_ref(), light_rig.as_ref())
            .map(JobFrame::Ready)
    } else {
        renderer
            .render_camera_pending(
                &frame_spec,
                context.as_ref(),
                &camera,
                light_rig.as_ref(),
                RayCasts::NearObjects,
            )
            .map(|pending| JobFrame::Pending(Box::new(pending)))
    };
    if let Some(model) = context_model {
        renderer.remove(model);
    }
    let frame = frame?;
    let timings = match &frame {
        JobFrame::Ready(frame) => frame.timings,
        JobFrame::Pending(pending) => pending.timings(),
    };
    Ok((
        Job {
            image_id,
            seed,
            view,
            camera,
            objects,
            distractors: placed_distractors,
            randomisation,
            environment,
            lighting: rig.map(|r| r.sampled),
        },
        frame,
        timings.render,
        timings.readback,
    ))
}

/// Assembles one sample and hands it to `sink`.
fn assemble_and_sink<S: SampleSink>(
    config: &GenerateConfig,
    job: &Job,
    frame: &crate::render::RenderedFrame,
    sink: &S,
) -> Result<Done<S::Receipt>, GenerateError> {
    let (width, height) = (frame.width, frame.height);
    let drawn = &job.randomisation;
    let mut record = RandomisationRecord {
        blur_sigma_px: drawn.blur_sigma_px,
        noise_sigma: drawn.noise.map(|n| n.sigma),
        ..RandomisationRecord::default()
    };
    let sky = job.environment.as_ref().and_then(|e| e.sky.as_ref());
    let background = match (sky, &drawn.photo, &config.backgrounds) {
        // An environment's sky replaces the background, photos included.
        (Some(sky), _, _) => {
            sky_background(sky, &job.camera.undistorted_intrinsics(), &job.view.pose)
        }
        (None, Some(crop), Some(photos)) => {
            let max_zoom = config.scene.randomisation().background_zoom.max;
            let (image, crop_px) = photos.render(crop, width, height, max_zoom)?;
            record.background_image = photos.relative_path(crop.index).map(str::to_owned);
            record.background_crop_px = Some(crop_px);
            record.background_mirrored = Some(crop.mirrored);
            image
        }
        _ => job.view.background.render(width, height),
    };
    let sensor = config.scene.sensor().sample(job.seed);
    record.exposure_ev = sensor.exposure_ev;
    record.white_balance = sensor.white_balance;
    record.vignetting = sensor.vignetting;
    record.jpeg_quality = sensor.jpeg_quality;
    if let Some(lighting) = &job.lighting {
        record_lighting(&mut record, lighting, config.environments.as_deref());
    }
    let randomisation = SampleRandomisation {
        blur_sigma_px: drawn.blur_sigma_px,
        noise: drawn.noise,
        record: (drawn.changes_rgb() || sensor.any() || job.lighting.is_some()).then_some(record),
        albedo_scales: &drawn.albedo_scales,
        sensor,
    };
    let assembled = assemble_sample(
        &SampleInput {
            image_id: job.image_id,
            seed: job.seed,
            camera: job.camera,
            frame,
            background_rgb: background.as_raw(),
            objects: &job.objects,
            distractors: &job.distractors,
        },
        &randomisation,
    )?;
    let mut annotation = assembled.annotation;
    annotation.environment = job.environment.as_ref().map(|e| e.record.clone());
    let receipt = sink.sample(Sample {
        width,
        height,
        annotation,
        rgb: assembled.rgb,
        points_in_object: &frame.points_in_object,
        instance_ids: &frame.instance_ids,
        depth_m: assembled.depth_m,
    })?;
    Ok(Done {
        image_id: job.image_id,
        receipt,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_in_flight_fit_the_budget_and_leave_small_images_alone() {
        // 512 x 512: every thread and the full queue.
        assert_eq!(
            frames_in_flight(512, 512, 16, 0, FRAME_MEMORY_BUDGET_BYTES),
            (16, 32)
        );
        for side in [2048u32, 4096, 8192] {
            for pending in [0, pending_bytes_per_px(side, side, 1)] {
                let (encoders, queue) =
                    frames_in_flight(side, side, 16, pending, FRAME_MEMORY_BUDGET_BYTES);
                let px = u64::from(side) * u64::from(side);
                let used =
                    encoders as u64 * px * (FRAME_BYTES_PER_PX + ENCODE_BYTES_PER_PX + pending)
                        + queue as u64 * px * FRAME_BYTES_PER_PX.max(pending);
                assert!(encoders >= 1);
                assert!(
                    used <= FRAME_MEMORY_BUDGET_BYTES || (encoders, queue) == (1, 0),
                    "{side}: {encoders} encoders, {queue} queued take {used} bytes"
                );
            }
        }
        // The largest image: one frame encoded at a time, none queued.
        assert_eq!(
            frames_in_flight(8192, 8192, 16, 0, FRAME_MEMORY_BUDGET_BYTES),
            (1, 0)
        );
        assert_eq!(
            frames_in_flight(64, 64, 0, 0, FRAME_MEMORY_BUDGET_BYTES).0,
            1
        );
    }

    #[test]
    fn a_pending_frame_is_bounded_by_the_largest_visibility_buffer() {
        // One object at 512 x 512: a buffer of at most 2048 x 2048 (20 bytes a pixel) and
        // the rays.
        assert_eq!(pending_bytes_per_px(512, 512, 1), 16 * 20 + 16);
        // Several instances add their own buffers; a wide image's buffer is set by its
        // larger side.
        assert_eq!(pending_bytes_per_px(512, 512, 3), 16 * (20 + 3 * 16) + 16);
        assert_eq!(pending_bytes_per_px(1024, 512, 1), 32 * 20 + 16);
        // Queued pending frames take their share of the budget: fewer fit than ready ones.
        let ready = frames_in_flight(2048, 2048, 2, 0, FRAME_MEMORY_BUDGET_BYTES);
        let pending = frames_in_flight(
            2048,
            2048,
            2,
            pending_bytes_per_px(2048, 2048, 1),
            FRAME_MEMORY_BUDGET_BYTES,
        );
        assert!(
            pending.0 + pending.1 < ready.0 + ready.1,
            "{pending:?} vs {ready:?}"
        );
    }
}
