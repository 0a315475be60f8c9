//! Where a run's samples go: the [`SampleSink`] trait and [`DiskSink`], the on-disk dataset
//! layout (`rgb/`, `lf/`, `mask/`, `depth/`, `models/`, `annotations.jsonl`, `manifest.json`).
//!
//! The pipeline renders on the calling thread and assembles samples (annotation, composited
//! RGB, depth) on encoder threads; a sink receives each assembled sample there, in any order,
//! and then once more, in image order, to commit it (see [`SampleSink`], whose docs show a
//! sink written in a few lines).

use std::collections::BTreeSet;
use std::fs;
use std::io::Write as _;
use std::path::PathBuf;
use std::sync::Mutex;

use crate::dataset::exr::LfEncoding;
use crate::dataset::files::{prepare_new_dataset, write_atomic};
use crate::dataset::lock::OutputLock;
use crate::dataset::manifest::ModelInfo;
use crate::dataset::{ANNOTATIONS_FILE, DatasetError, ImageAnnotation, MANIFEST_FILE};
use crate::mesh::Mesh;

use super::sample::encode_files;
use super::{
    GenerateConfig, GenerateError, create_layout, json_bytes, lock_output, manifest_of,
    remove_empty_dirs, resume,
};

/// One assembled sample, as the renderer and the compositor hand it over: typed buffers of a
/// `width x height` image, row-major, plus the annotation. The RGB image, depth and annotation
/// are the sink's to keep; the location field and mask are borrowed from the rendered frame.
#[derive(Debug)]
pub struct Sample<'a> {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// The annotation record (its file paths are the on-disk layout's).
    pub annotation: ImageAnnotation,
    /// sRGB8 RGB, `width * height * 3` bytes: the objects over the background, blurred and
    /// noised as the sample drew.
    pub rgb: Vec<u8>,
    /// Per pixel, the object-frame XYZ in metres of the surface seen; zero on the background.
    pub points_in_object: &'a [[f32; 3]],
    /// Per pixel, the instance id of the visible object (the mask), 0 for background.
    pub instance_ids: &'a [u32],
    /// Per pixel, depth in metres along the camera's z axis, 0 on the background.
    pub depth_m: Vec<f32>,
}

/// What a sink knows when a run begins.
#[derive(Clone, Copy, Debug)]
pub struct RunStart<'a> {
    /// The run.
    pub config: &'a GenerateConfig,
    /// The graphics adapter rendering it.
    pub adapter: &'a str,
}

/// What a sink found at the start of a run: the samples of the range an earlier, interrupted
/// process already delivered (resume). [`Default`] is a fresh run.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Resumed {
    /// Samples of `config.range()`, from its start, already done; the run renders the rest.
    pub done: u64,
    /// The model ids those samples use.
    pub model_ids: BTreeSet<String>,
}

/// How a run ended, handed to [`SampleSink::finish`].
#[derive(Clone, Debug)]
pub struct RunEnd<'a> {
    /// Whether the run stopped early because it was asked to (a later resume continues it).
    pub interrupted: bool,
    /// Every model the whole run (this process and the resumed ones) drew, sorted by id;
    /// empty when `interrupted`.
    pub models: &'a [ModelInfo],
}

/// Where generated samples go.
///
/// The pipeline calls [`begin`](SampleSink::begin) once, then, per sample,
/// [`sample`](SampleSink::sample) from one of its encoder threads (several at once, in any
/// order) and [`commit`](SampleSink::commit) from one thread in image order, then
/// [`finish`](SampleSink::finish) once. `sample` is not ordered because encoding a sample's
/// files costs more than rendering it: calling sinks in image order from one thread would cap
/// a run at one core's encoding speed. So work that is heavy and per sample (encoding,
/// compressing) belongs in `sample`, which runs on every encoder thread at once;
/// what must happen in order (appending an annotation line, sending to a queue whose reader
/// expects image order) belongs in `commit`, which should be cheap. A sample that is never
/// committed (the run failed or stopped) may have been through `sample`.
///
/// A sink that counts samples and sums their mask pixels, run on a tiny scene (it writes
/// nothing, so the configuration's `out_dir` is never touched):
///
/// ```
/// use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
/// use synth::generate::{GenerateConfig, GenerateError, Sample, SampleSink, generate_into};
/// use synth::scene::SceneSpec;
///
/// #[derive(Default)]
/// struct Count {
///     samples: AtomicU64,
///     mask_px: AtomicU64,
/// }
///
/// impl SampleSink for Count {
///     type Receipt = ();
///     fn sample(&self, sample: Sample<'_>) -> Result<(), GenerateError> {
///         let px = sample.instance_ids.iter().filter(|&&id| id != 0).count();
///         self.samples.fetch_add(1, Ordering::Relaxed);
///         self.mask_px.fetch_add(px as u64, Ordering::Relaxed);
///         Ok(())
///     }
/// }
///
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// let scene = SceneSpec::preset("default")?.with_image_size(32, 24, "size")?;
/// let config = GenerateConfig::new(scene, 3, 7, "unused");
/// let mut sink = Count::default();
/// let summary = generate_into(&config, &mut sink, &|_| {}, &AtomicBool::new(false))?;
/// assert_eq!(summary.samples, 3);
/// assert_eq!(sink.samples.load(Ordering::Relaxed), 3);
/// assert!(sink.mask_px.load(Ordering::Relaxed) > 0);
/// # Ok(())
/// # }
/// ```
pub trait SampleSink: Sync {
    /// What `sample` hands to `commit`.
    type Receipt: Send;

    /// Prepares for the run; returns what an earlier process already delivered, for a sink
    /// that resumes. The default does nothing and reports a fresh run.
    fn begin(&mut self, run: &RunStart<'_>) -> Result<Resumed, GenerateError> {
        let _ = run;
        Ok(Resumed::default())
    }

    /// Receives a model the first time this process draws it (and, at the end of a
    /// complete run, the models only earlier processes drew). The default ignores it.
    fn model(&self, info: &ModelInfo, mesh: &Mesh) -> Result<(), GenerateError> {
        let _ = (info, mesh);
        Ok(())
    }

    /// Receives one sample, on an encoder thread, in any order.
    fn sample(&self, sample: Sample<'_>) -> Result<Self::Receipt, GenerateError>;

    /// Commits sample `image_id`, in image order; returns the bytes it stored, for the
    /// summary. The default stores nothing.
    fn commit(&self, image_id: u64, receipt: Self::Receipt) -> Result<u64, GenerateError> {
        let _ = (image_id, receipt);
        Ok(0)
    }

    /// Ends the run after the last commit; returns the bytes it stored besides the
    /// committed samples. The default does nothing.
    fn finish(&mut self, end: &RunEnd<'_>) -> Result<u64, GenerateError> {
        let _ = end;
        Ok(0)
    }
}

/// A sample's encoded files, written, and its annotation line, waiting for its turn.
#[derive(Debug)]
pub struct DiskReceipt {
    line: String,
    bytes: u64,
}

/// The on-disk dataset: each sample's PNG and EXR files written atomically by the encoder
/// threads, annotation lines appended (and flushed) in image order, so every line on disk is
/// a sample whose files are complete, the manifest provisional until the run completes.
/// Opening it takes the output's lock, held until it drops; a resumed run continues after the
/// last complete line.
pub struct DiskSink<'a> {
    config: &'a GenerateConfig,
    lock: Option<OutputLock>,
    /// The outermost folder opening created, removed again if the run never begins.
    created: Option<PathBuf>,
    begun: bool,
    adapter: String,
    annotations: Mutex<Option<std::io::BufWriter<fs::File>>>,
    lf_encoding: LfEncoding,
}

impl<'a> DiskSink<'a> {
    /// Checks a resumed run's models and photos against its manifest, creates
    /// `config.out_dir` if needed and locks it. Nothing else is touched until
    /// [`SampleSink::begin`]; dropped before that, it removes the folders it created.
    pub fn open(config: &'a GenerateConfig) -> Result<Self, GenerateError> {
        if config.resume {
            resume::check_sources(config)?;
        }
        let (lock, created) = lock_output(&config.out_dir)?;
        Ok(Self {
            config,
            lock: Some(lock),
            created,
            begun: false,
            adapter: String::new(),
            annotations: Mutex::new(None),
            lf_encoding: LfEncoding {
                compression: config.exr_compression,
                precision: config.lf_precision,
                crop_to_foreground: config.lf_crop,
            },
        })
    }

    fn annotations_io(&self) -> impl Fn(std::io::Error) -> DatasetError + '_ {
        |source| DatasetError::Io {
            path: self.config.out_dir.join(ANNOTATIONS_FILE),
            source,
        }
    }
}

impl Drop for DiskSink<'_> {
    fn drop(&mut self) {
        if !self.begun {
            // Leave no trace of a run that never started.
            drop(self.lock.take());
            if let Some(created) = &self.created {
                remove_empty_dirs(&self.config.out_dir, created);
            }
        }
    }
}

impl SampleSink for DiskSink<'_> {
    type Receipt = DiskReceipt;

    fn begin(&mut self, run: &RunStart<'_>) -> Result<Resumed, GenerateError> {
        self.begun = true;
        let config = self.config;
        self.adapter = run.adapter.to_owned();
        if !config.resume {
            prepare_new_dataset(&config.out_dir, config.overwrite)?;
        }
        create_layout(&config.out_dir)?;
        let resumed = if config.resume {
            let state = resume::recover(&config.out_dir, config.range())?;
            Resumed {
                done: state.done,
                model_ids: state.model_ids,
            }
        } else {
            write_atomic(
                &config.out_dir.join(MANIFEST_FILE),
                &json_bytes(
                    &manifest_of(config, &self.adapter, Vec::new(), false, Vec::new())?,
                    "manifest",
                )?,
            )?;
            Resumed::default()
        };
        let file = fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(config.out_dir.join(ANNOTATIONS_FILE))
            .map_err(self.annotations_io())?;
        *self.annotations.lock().unwrap_or_else(|e| e.into_inner()) =
            Some(std::io::BufWriter::new(file));
        Ok(resumed)
    }

    fn model(&self, info: &ModelInfo, mesh: &Mesh) -> Result<(), GenerateError> {
        super::model_cache::write_model(self.config, info, mesh)
    }

    fn sample(&self, sample: Sample<'_>) -> Result<DiskReceipt, GenerateError> {
        let files = encode_files(
            (sample.width, sample.height),
            &sample.annotation,
            &sample.rgb,
            sample.points_in_object,
            sample.instance_ids,
            sample.depth_m,
            self.lf_encoding,
        )?;
        let mut bytes = 0;
        for (relative, data) in &files {
            write_atomic(&self.config.out_dir.join(relative), data)?;
            bytes += data.len() as u64;
        }
        let mut line =
            serde_json::to_string(&sample.annotation).map_err(|e| DatasetError::Encode {
                what: "annotation",
                detail: e.to_string(),
            })?;
        line.push('\n');
        Ok(DiskReceipt { line, bytes })
    }

    fn commit(&self, _image_id: u64, receipt: DiskReceipt) -> Result<u64, GenerateError> {
        let mut file = self.annotations.lock().unwrap_or_else(|e| e.into_inner());
        let file = file.as_mut().ok_or(GenerateError::EncoderLost)?;
        file.write_all(receipt.line.as_bytes())
            .map_err(self.annotations_io())?;
        // Every line on disk is a sample whose files are complete: flush in order.
        file.flush().map_err(self.annotations_io())?;
        Ok(receipt.bytes + receipt.line.len() as u64)
    }

    fn finish(&mut self, end: &RunEnd<'_>) -> Result<u64, GenerateError> {
        if let Some(mut file) = self
            .annotations
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
        {
            file.flush().map_err(self.annotations_io())?;
        }
        if end.interrupted {
            return Ok(0);
        }
        let bytes = json_bytes(
            &manifest_of(
                self.config,
                &self.adapter,
                end.models.to_vec(),
                true,
                Vec::new(),
            )?,
            "manifest",
        )?;
        write_atomic(&self.config.out_dir.join(MANIFEST_FILE), &bytes)?;
        Ok(bytes.len() as u64)
    }
}
