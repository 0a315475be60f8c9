//! `synth generate` as a library: render samples and write them as a dataset.
//!
//! Pipeline: the calling thread owns the renderer and draws sample after sample in index order;
//! a bounded queue hands frames to encoder threads (PNG, EXR, annotations), which write their
//! files atomically; a collector appends annotation lines in index order. The queue bounds
//! memory, and rendering overlaps encoding. Sample `i` depends only on `(seed, i)`.

pub mod sample;

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use rand::RngExt as _;

use crate::dataset::exr::ExrCompression;
use crate::dataset::files::write_atomic;
use crate::dataset::manifest::{Conventions, MANIFEST_FORMAT_VERSION, Manifest, ModelInfo};
use crate::dataset::{ANNOTATIONS_FILE, DatasetError, MANIFEST_FILE, ModelRef};
use crate::mesh::Mesh;
use crate::render::{
    BackendChoice, FrameSpec, Lighting, ModelHandle, ObjectInstance, RenderError, Renderer,
};
use crate::scene::{SampledView, SceneSpec};
use crate::seed::{rng_from_seed, sample_seed};
use sample::{OCCLUDED_BELOW_VISIB_FRACT, PlacedObject, SampleError, SampleInput, encode_sample};

/// Directories a dataset root holds.
pub const DATASET_DIRS: [&str; 5] = ["rgb", "lf", "mask", "depth", "models"];
/// How many times a sample redraws its view when a box corner falls behind the camera.
pub const MAX_VIEW_ATTEMPTS: u32 = 64;
/// Frames queued between the renderer and the encoders, per encoder thread.
const QUEUE_FRAMES_PER_ENCODER: usize = 2;

/// A validated `generate` run.
#[derive(Clone, Debug)]
pub struct GenerateConfig {
    /// The resolved scene.
    pub scene: SceneSpec,
    /// Number of samples.
    pub n: u64,
    /// Run seed.
    pub seed: u64,
    /// Dataset root.
    pub out_dir: PathBuf,
    /// Graphics backend.
    pub backend: BackendChoice,
    /// EXR compression for location fields and depth.
    pub exr_compression: ExrCompression,
    /// Encoder threads; `None` for one per core.
    pub encoder_threads: Option<usize>,
}

/// What a run did and how long its stages took.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GenerateSummary {
    /// Samples written.
    pub samples: u64,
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
    /// Procedural models cannot be generated for this scene.
    #[error("procedural model {id}: {detail}")]
    Model {
        /// Model id.
        id: String,
        /// What is wrong.
        detail: String,
    },
    /// An encoder thread stopped unexpectedly.
    #[error("an encoder thread stopped unexpectedly")]
    EncoderLost,
}

/// A model of the run's pool, generated on first use.
struct PoolEntry {
    info: ModelInfo,
    mesh: Arc<Mesh>,
    handle: ModelHandle,
}

/// A rendered frame on its way to an encoder.
struct Job {
    image_id: u64,
    seed: u64,
    view: SampledView,
    frame: crate::render::RenderedFrame,
    objects: Vec<PlacedObject>,
}

/// An encoded sample on its way to the collector.
struct Done {
    image_id: u64,
    line: String,
    bytes: u64,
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

/// Whether every 3D box corner lies in front of the camera.
fn corners_in_front(view: &SampledView, dims: &nalgebra::Vector3<f64>) -> bool {
    crate::geometry::box_corners(dims)
        .iter()
        .all(|c| view.pose.transform(c).z > 0.0)
}

/// Creates the dataset directories under `out_dir` (which must exist or be creatable).
pub fn create_layout(out_dir: &Path) -> Result<(), DatasetError> {
    for dir in DATASET_DIRS {
        let path = out_dir.join(dir);
        fs::create_dir_all(&path).map_err(|source| DatasetError::Io { path, source })?;
    }
    Ok(())
}

/// Renders and writes `config.n` samples; `progress` is called with the count written so far.
pub fn generate(
    config: &GenerateConfig,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<GenerateSummary, GenerateError> {
    let start = Instant::now();
    let mut renderer = Renderer::new(config.backend)?;
    let adapter = renderer.adapter().to_string();
    create_layout(&config.out_dir)?;

    let encoder_threads = config
        .encoder_threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let pool_size = u64::from(config.scene.objects().procedural_models);

    let mut pool: HashMap<u64, PoolEntry> = HashMap::new();
    let stop = AtomicBool::new(false);
    let first_error: Mutex<Option<(u64, GenerateError)>> = Mutex::new(None);
    let record_error = |image_id: u64, error: GenerateError| {
        stop.store(true, Ordering::SeqCst);
        let mut slot = first_error.lock().unwrap_or_else(|e| e.into_inner());
        if slot.as_ref().is_none_or(|(i, _)| image_id < *i) {
            *slot = Some((image_id, error));
        }
    };

    let (job_tx, job_rx) = mpsc::sync_channel::<Job>(encoder_threads * QUEUE_FRAMES_PER_ENCODER);
    let job_rx = Mutex::new(job_rx);
    let (done_tx, done_rx) = mpsc::channel::<Done>();
    let encode_time = Mutex::new(Duration::ZERO);
    let mut render_time = Duration::ZERO;
    let mut readback_time = Duration::ZERO;
    let mut bytes_written = 0u64;
    let mut written = 0u64;

    std::thread::scope(|scope| {
        for _ in 0..encoder_threads {
            let done_tx = done_tx.clone();
            let (job_rx, stop, encode_time, record_error) =
                (&job_rx, &stop, &encode_time, &record_error);
            scope.spawn(move || {
                loop {
                    let job = {
                        let rx = job_rx.lock().unwrap_or_else(|e| e.into_inner());
                        rx.recv()
                    };
                    let Ok(job) = job else { break };
                    if stop.load(Ordering::SeqCst) {
                        continue;
                    }
                    let t0 = Instant::now();
                    match encode_and_write(config, &job) {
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
            let path = config.out_dir.join(ANNOTATIONS_FILE);
            let io = |source| DatasetError::Io {
                path: path.clone(),
                source,
            };
            let mut file = std::io::BufWriter::new(fs::File::create(&path).map_err(io)?);
            let mut pending: BTreeMap<u64, Done> = BTreeMap::new();
            let mut next = 0u64;
            let mut bytes = 0u64;
            for done in done_rx {
                pending.insert(done.image_id, done);
                while let Some(done) = pending.remove(&next) {
                    file.write_all(done.line.as_bytes()).map_err(io)?;
                    bytes += done.bytes + done.line.len() as u64;
                    next += 1;
                    progress(next);
                }
            }
            file.flush().map_err(io)?;
            Ok((next, bytes))
        });

        for image_id in 0..config.n {
            if stop.load(Ordering::SeqCst) {
                break;
            }
            match render_sample(config, &mut renderer, &mut pool, image_id, pool_size) {
                Ok((job, render, readback)) => {
                    render_time += render;
                    readback_time += readback;
                    if job_tx.send(job).is_err() {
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
    let mut models: Vec<ModelInfo> = pool.into_values().map(|e| e.info).collect();
    models.sort_by(|a, b| a.id.cmp(&b.id));
    let manifest = Manifest {
        generator: "synth".into(),
        synth_version: env!("CARGO_PKG_VERSION").into(),
        format_version: MANIFEST_FORMAT_VERSION,
        seed: config.seed,
        n: config.n,
        adapter: adapter.clone(),
        exr_compression: config.exr_compression,
        scene: serde_json::to_value(&config.scene).map_err(|e| DatasetError::Encode {
            what: "manifest",
            detail: e.to_string(),
        })?,
        conventions: Conventions::current(OCCLUDED_BELOW_VISIB_FRACT),
        models,
    };
    let mut manifest_bytes =
        serde_json::to_vec_pretty(&manifest).map_err(|e| DatasetError::Encode {
            what: "manifest",
            detail: e.to_string(),
        })?;
    manifest_bytes.push(b'\n');
    write_atomic(&config.out_dir.join(MANIFEST_FILE), &manifest_bytes)?;
    bytes_written += manifest_bytes.len() as u64;

    Ok(GenerateSummary {
        samples: written,
        elapsed: start.elapsed(),
        bytes_written,
        adapter,
        render: render_time,
        readback: readback_time,
        encode: encode_time.into_inner().unwrap_or_else(|e| e.into_inner()),
        encoder_threads,
    })
}

/// Draws sample `image_id`'s model and view and renders it.
fn render_sample(
    config: &GenerateConfig,
    renderer: &mut Renderer,
    pool: &mut HashMap<u64, PoolEntry>,
    image_id: u64,
    pool_size: u64,
) -> Result<(Job, Duration, Duration), GenerateError> {
    let seed = sample_seed(config.seed, image_id);
    let mut rng = rng_from_seed(seed);
    let category = config.scene.objects().category;
    let index = rng.random_range(0..pool_size);
    let entry = match pool.entry(index) {
        std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
        std::collections::hash_map::Entry::Vacant(e) => {
            let model = crate::procedural::pool_model(category, config.seed, index);
            let id = crate::procedural::model_id(category, index);
            let mesh = model.mesh;
            mesh.validate().map_err(|err| GenerateError::Model {
                id: id.clone(),
                detail: err.to_string(),
            })?;
            let handle = renderer.upload(&mesh)?;
            let dims = mesh.dims();
            let file = format!("models/{id}.obj");
            let comment = format!("synth procedural model {id} ({})", model.variant);
            crate::mesh::obj::write_obj(&mesh, &config.out_dir.join(&file), &comment).map_err(
                |err| GenerateError::Model {
                    id: id.clone(),
                    detail: err.to_string(),
                },
            )?;
            e.insert(PoolEntry {
                info: ModelInfo {
                    id,
                    source: "procedural".into(),
                    category,
                    variant: model.variant,
                    triangles: mesh.triangle_count(),
                    dims: dims.into(),
                    file,
                },
                mesh: Arc::new(mesh),
                handle,
            })
        }
    };
    let dims = nalgebra::Vector3::from(entry.info.dims);
    let mut view = None;
    for _ in 0..MAX_VIEW_ATTEMPTS {
        let candidate = config.scene.sample_view(&mut rng, dims);
        if corners_in_front(&candidate, &dims) {
            view = Some(candidate);
            break;
        }
    }
    let view = view.ok_or(GenerateError::NoValidView { image_id })?;
    let objects = vec![PlacedObject {
        instance_id: 1,
        category,
        model: ModelRef {
            id: entry.info.id.clone(),
            source: entry.info.source.clone(),
        },
        mesh: Arc::clone(&entry.mesh),
        dims,
        camera_from_object: view.pose,
    }];
    let instances = [ObjectInstance {
        model: entry.handle,
        camera_from_object: view.pose,
        instance_id: 1,
    }];
    let frame = renderer.render(&FrameSpec {
        intrinsics: view.intrinsics,
        lighting: lighting_of(&view),
        objects: &instances,
    })?;
    let (render, readback) = (frame.timings.render, frame.timings.readback);
    Ok((
        Job {
            image_id,
            seed,
            view,
            frame,
            objects,
        },
        render,
        readback,
    ))
}

/// Assembles, encodes and writes one sample; returns its annotation line.
fn encode_and_write(config: &GenerateConfig, job: &Job) -> Result<Done, GenerateError> {
    let background = job
        .view
        .background
        .render(job.frame.width, job.frame.height);
    let encoded = encode_sample(
        &SampleInput {
            image_id: job.image_id,
            seed: job.seed,
            intrinsics: job.view.intrinsics,
            frame: &job.frame,
            background_rgb: background.as_raw(),
            objects: &job.objects,
        },
        config.exr_compression,
    )?;
    let mut bytes = 0;
    for (relative, data) in &encoded.files {
        write_atomic(&config.out_dir.join(relative), data)?;
        bytes += data.len() as u64;
    }
    let mut line =
        serde_json::to_string(&encoded.annotation).map_err(|e| DatasetError::Encode {
            what: "annotation",
            detail: e.to_string(),
        })?;
    line.push('\n');
    Ok(Done {
        image_id: job.image_id,
        line,
        bytes,
    })
}
