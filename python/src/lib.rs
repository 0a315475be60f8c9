//! `synth._native`: the synth library seen from Python. Sample rendering in memory
//! ([`Generator`]: one sample on demand, or a stream of a shard of a run), Stage 2 on arrays
//! ([`solve`]) and scoring ([`eval`]). Every entry point takes the same flags as the command
//! line, parsed and checked by the CLI's own code (`synth::cli`), so errors carry the CLI's
//! messages; the Python package (`python/synth`) turns keyword arguments into those flags.
//!
//! Rendering runs with the interpreter released (`Python::detach`). A sample's buffers are
//! copied at most once, on the library's encoder threads, and handed to numpy without another
//! copy.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, mpsc};

use clap::Parser as _;
use numpy::PyArray;
use numpy::ndarray::{Array2, Array3};
use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use synth::cli::{Cli, Command};
use synth::generate::{
    GenerateConfig, GenerateError, Sample, SampleGenerator, SampleSink, Shard, generate_into,
};

/// Samples a stream keeps rendered ahead of its reader, at most.
const STREAM_AHEAD_SAMPLES: u64 = 8;

/// The message of an error as the CLI prints it (one line, each reason once).
fn message(error: &(dyn std::error::Error + 'static)) -> String {
    synth::message::one_line(error)
}

/// Whether a missing file is among the causes of `error`.
fn is_not_found(error: &(dyn std::error::Error + 'static)) -> bool {
    let mut current = Some(error);
    while let Some(e) = current {
        if let Some(io) = e.downcast_ref::<std::io::Error>()
            && io.kind() == std::io::ErrorKind::NotFound
        {
            return true;
        }
        current = e.source();
    }
    false
}

/// Bad input: `FileNotFoundError` when a file is missing, else `ValueError`.
fn input_error(error: &anyhow::Error) -> PyErr {
    let text = message(error.as_ref());
    if is_not_found(error.as_ref()) {
        PyFileNotFoundError::new_err(text)
    } else {
        PyValueError::new_err(text)
    }
}

/// A failure while rendering: `FileNotFoundError` when a file is missing, else `RuntimeError`.
fn run_error(error: &GenerateError) -> PyErr {
    let text = message(error);
    if is_not_found(error) {
        PyFileNotFoundError::new_err(text)
    } else {
        PyRuntimeError::new_err(text)
    }
}

/// Parses a command line (without the program name) with the CLI's parser.
fn parse(argv: Vec<String>) -> PyResult<Command> {
    let full = std::iter::once("synth".to_owned()).chain(argv);
    match Cli::try_parse_from(full) {
        Ok(cli) => Ok(cli.command),
        Err(e) => {
            let text = e.to_string();
            let first = text.lines().next().unwrap_or_default();
            Err(PyValueError::new_err(
                first.trim_start_matches("error: ").to_owned(),
            ))
        }
    }
}

fn generate_args(argv: Vec<String>) -> PyResult<Box<synth::cli::generate::GenerateArgs>> {
    let mut full = vec!["generate".to_owned()];
    full.extend(argv);
    match parse(full)? {
        Command::Generate(args) => Ok(args),
        _ => Err(PyValueError::new_err("not a generate command line")),
    }
}

/// One sample's arrays, owned, as numpy will hold them.
struct ArraySample {
    width: usize,
    height: usize,
    annotation_json: String,
    rgb: Vec<u8>,
    location_field: Vec<f32>,
    mask: Mask,
    depth: Vec<f32>,
}

/// The instance mask as the PNG stores it: 8 bits while ids fit, else 16.
enum Mask {
    U8(Vec<u8>),
    U16(Vec<u16>),
}

impl ArraySample {
    /// Copies the borrowed buffers of `sample` (the one copy) and encodes its annotation line.
    fn from_sample(sample: Sample<'_>) -> Result<Self, GenerateError> {
        let annotation_json = serde_json::to_string(&sample.annotation)
            .map_err(|e| GenerateError::Sink(Box::new(e)))?;
        let max_id = sample.instance_ids.iter().copied().max().unwrap_or(0);
        let mask = if max_id <= u32::from(u8::MAX) {
            Mask::U8(sample.instance_ids.iter().map(|&id| id as u8).collect())
        } else {
            Mask::U16(sample.instance_ids.iter().map(|&id| id as u16).collect())
        };
        Ok(Self {
            width: sample.width as usize,
            height: sample.height as usize,
            annotation_json,
            rgb: sample.rgb,
            location_field: sample.points_in_object.as_flattened().to_vec(),
            mask,
            depth: sample.depth_m,
        })
    }

    /// The sample as a dict of numpy arrays and the annotation (parsed with Python's `json`,
    /// so its keys are exactly those of the annotation line).
    fn into_py(self, py: Python<'_>) -> PyResult<Py<PyDict>> {
        let (h, w) = (self.height, self.width);
        let shape_error = |e: numpy::ndarray::ShapeError| PyRuntimeError::new_err(e.to_string());
        let dict = PyDict::new(py);
        let rgb = Array3::from_shape_vec((h, w, 3), self.rgb).map_err(shape_error)?;
        dict.set_item("rgb", PyArray::from_owned_array(py, rgb))?;
        let lf = Array3::from_shape_vec((h, w, 3), self.location_field).map_err(shape_error)?;
        dict.set_item("location_field", PyArray::from_owned_array(py, lf))?;
        match self.mask {
            Mask::U8(ids) => {
                let mask = Array2::from_shape_vec((h, w), ids).map_err(shape_error)?;
                dict.set_item("mask", PyArray::from_owned_array(py, mask))?;
            }
            Mask::U16(ids) => {
                let mask = Array2::from_shape_vec((h, w), ids).map_err(shape_error)?;
                dict.set_item("mask", PyArray::from_owned_array(py, mask))?;
            }
        }
        let depth = Array2::from_shape_vec((h, w), self.depth).map_err(shape_error)?;
        dict.set_item("depth", PyArray::from_owned_array(py, depth))?;
        let json = py.import("json")?;
        let annotation = json.call_method1("loads", (self.annotation_json,))?;
        dict.set_item("annotation", annotation)?;
        Ok(dict.unbind())
    }
}

/// The sink of [`Generator::sample`]: the sample's arrays, as the receipt.
struct ArraySink;

impl SampleSink for ArraySink {
    type Receipt = ArraySample;

    fn sample(&self, sample: Sample<'_>) -> Result<ArraySample, GenerateError> {
        ArraySample::from_sample(sample)
    }
}

/// Checks the flags of `synth generate` (the scene file read and validated), loading no models
/// or photos and opening no device: safe before a process forks.
#[pyfunction]
fn check_generate(py: Python<'_>, argv: Vec<String>) -> PyResult<()> {
    let args = generate_args(argv)?;
    py.detach(|| synth::cli::generate::check(&args))
        .map_err(|e| input_error(&e))
}

/// `(start, end)`: the samples shard `index` of `count` renders in a run of `n`, as
/// `synth generate --shard index/count` does.
#[pyfunction]
fn shard_range(n: u64, index: u64, count: u64) -> PyResult<(u64, u64)> {
    if count == 0 || index >= count {
        return Err(PyValueError::new_err(format!(
            "shard {index}/{count}: the shard index must lie in 0..N"
        )));
    }
    let range = Shard { index, count }.range(n);
    Ok((range.start, range.end))
}

/// A run's configuration, its graphics device opened on the first sample.
#[pyclass(module = "synth._native")]
struct Generator {
    config: GenerateConfig,
    renderer: Option<SampleGenerator>,
}

#[pymethods]
impl Generator {
    #[new]
    fn new(py: Python<'_>, argv: Vec<String>) -> PyResult<Self> {
        let args = generate_args(argv)?;
        let config = py
            .detach(|| synth::cli::generate::configure(&args))
            .map_err(|e| input_error(&e))?;
        Ok(Self {
            config,
            renderer: None,
        })
    }

    /// Renders sample `index` (opening the device on the first call).
    fn sample(&mut self, py: Python<'_>, index: u64) -> PyResult<Py<PyDict>> {
        let Self { config, renderer } = self;
        let arrays = py
            .detach(|| -> Result<ArraySample, GenerateError> {
                if renderer.is_none() {
                    *renderer = Some(SampleGenerator::new(config.clone())?);
                }
                match renderer {
                    Some(r) => r.sample(index, &ArraySink),
                    None => Err(GenerateError::EncoderLost),
                }
            })
            .map_err(|e| run_error(&e))?;
        arrays.into_py(py)
    }

    /// Streams the samples of shard `index` of `count` of a run of `n`, in order.
    fn stream(&self, n: u64, index: u64, count: u64) -> PyResult<SampleStream> {
        shard_range(n, index, count)?;
        let mut config = self.config.clone();
        config.n = n;
        config.shard = Some(Shard { index, count });
        Ok(SampleStream::start(config))
    }

    /// The adapter rendering `sample`, once it has opened one.
    #[getter]
    fn adapter(&self) -> Option<String> {
        self.renderer.as_ref().map(|r| r.adapter().to_owned())
    }

    /// The run's draw key as the manifest writes it (16 hex digits).
    #[getter]
    fn draw_key(&self) -> String {
        format!("{:016x}", self.config.draw_key())
    }

    /// Image (width, height).
    #[getter]
    fn size(&self) -> (u32, u32) {
        let image = self.config.scene.image();
        (image.width, image.height)
    }
}

/// What the stream's reader has taken, shared with the sink.
struct Window {
    /// The next sample the reader will take.
    next: Mutex<u64>,
    moved: Condvar,
    closed: AtomicBool,
}

/// The sink of a stream: samples wait (on the encoder threads) until they are within
/// [`STREAM_AHEAD_SAMPLES`] of the reader, and are sent in order on commit.
struct ChannelSink {
    window: Arc<Window>,
    sender: mpsc::Sender<Message>,
}

enum Message {
    Sample(ArraySample),
    End(Result<(), GenerateError>),
}

impl SampleSink for ChannelSink {
    type Receipt = ArraySample;

    fn sample(&self, sample: Sample<'_>) -> Result<ArraySample, GenerateError> {
        let image_id = sample.annotation.image_id;
        let closed = || GenerateError::Sink("the stream was closed".into());
        {
            let mut next = self.window.next.lock().unwrap_or_else(|e| e.into_inner());
            // Sample `image_id` waits while the reader is more than the window behind; the
            // sample the reader waits for is always inside the window, so this cannot stall.
            while image_id >= *next + STREAM_AHEAD_SAMPLES {
                if self.window.closed.load(Ordering::SeqCst) {
                    return Err(closed());
                }
                next = self
                    .window
                    .moved
                    .wait(next)
                    .unwrap_or_else(|e| e.into_inner());
            }
        }
        if self.window.closed.load(Ordering::SeqCst) {
            return Err(closed());
        }
        ArraySample::from_sample(sample)
    }

    fn commit(&self, _image_id: u64, receipt: ArraySample) -> Result<u64, GenerateError> {
        self.sender
            .send(Message::Sample(receipt))
            .map_err(|_| GenerateError::Sink("the stream was closed".into()))?;
        Ok(0)
    }
}

/// The samples of one shard of a run, rendered by the library's pipeline (`generate_into`:
/// the render thread and the encoder threads) on a thread of its own, in order.
#[pyclass(module = "synth._native")]
struct SampleStream {
    receiver: Mutex<mpsc::Receiver<Message>>,
    window: Arc<Window>,
    cancel: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    finished: bool,
}

impl SampleStream {
    fn start(config: GenerateConfig) -> Self {
        let first = config.range().start;
        let window = Arc::new(Window {
            next: Mutex::new(first),
            moved: Condvar::new(),
            closed: AtomicBool::new(false),
        });
        let cancel = Arc::new(AtomicBool::new(false));
        let (sender, receiver) = mpsc::channel();
        let thread = {
            let (window, cancel) = (Arc::clone(&window), Arc::clone(&cancel));
            std::thread::spawn(move || {
                let mut sink = ChannelSink {
                    window,
                    sender: sender.clone(),
                };
                let result = generate_into(&config, &mut sink, &|_| {}, &cancel).map(|_| ());
                let _ = sender.send(Message::End(result));
            })
        };
        Self {
            receiver: Mutex::new(receiver),
            window,
            cancel,
            thread: Some(thread),
            finished: false,
        }
    }

    fn shut(&mut self) {
        self.cancel.store(true, Ordering::SeqCst);
        self.window.closed.store(true, Ordering::SeqCst);
        let _guard = self.window.next.lock().unwrap_or_else(|e| e.into_inner());
        self.window.moved.notify_all();
    }
}

#[pymethods]
impl SampleStream {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__(&mut self, py: Python<'_>) -> PyResult<Option<Py<PyDict>>> {
        if self.finished {
            return Ok(None);
        }
        let received = {
            let receiver = &self.receiver;
            py.detach(|| {
                receiver
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .recv()
                    .ok()
            })
        };
        match received {
            Some(Message::Sample(sample)) => {
                {
                    let mut next = self.window.next.lock().unwrap_or_else(|e| e.into_inner());
                    *next += 1;
                    self.window.moved.notify_all();
                }
                sample.into_py(py).map(Some)
            }
            Some(Message::End(Ok(()))) | None => {
                self.finished = true;
                Ok(None)
            }
            Some(Message::End(Err(e))) => {
                self.finished = true;
                Err(run_error(&e))
            }
        }
    }

    /// Stops rendering and waits for the stream's thread to end.
    fn close(&mut self, py: Python<'_>) {
        self.shut();
        self.finished = true;
        if let Some(thread) = self.thread.take() {
            py.detach(|| {
                let _ = thread.join();
            });
        }
    }
}

impl Drop for SampleStream {
    fn drop(&mut self) {
        // The thread ends by itself after the samples in flight; it is not waited for here.
        self.shut();
    }
}

/// Stage 2 on one object, as `synth solve` solves a predictions line: `argv` holds its flags
/// (`--loss`, `--ransac`, `--fixed-focal`, ...); `record` is the prediction record (JSON) of
/// one image with one object. Returns the solved record (JSON), as `synth solve` writes it.
#[pyfunction]
fn solve_record(py: Python<'_>, record: String, argv: Vec<String>) -> PyResult<String> {
    let mut full = vec![
        "solve".to_owned(),
        "--pred".to_owned(),
        "<arrays>".to_owned(),
        "--out".to_owned(),
        "<arrays>".to_owned(),
    ];
    full.extend(argv);
    let Command::Solve(args) = parse(full)? else {
        return Err(PyValueError::new_err("not a solve command line"));
    };
    let options = synth::cli::solve::options(&args).map_err(|e| input_error(&e))?;
    let mut image =
        synth::predictions::parse_line(&record).map_err(|e| PyValueError::new_err(message(&e)))?;
    py.detach(|| {
        let mut summary = synth::predictions::SolveSummary::default();
        synth::predictions::solve_image(&mut image, &options, &mut summary, &mut |_| {});
    });
    serde_json::to_string(&image).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// Scores prediction records (JSON lines, numbered from 1) against the dataset at `gt`, as
/// `synth eval --json` does; `label` stands in the report's `predictions`.
#[pyfunction]
fn eval_lines(
    py: Python<'_>,
    gt: PathBuf,
    lines: Vec<String>,
    label: String,
    curve_steps: usize,
) -> PyResult<String> {
    py.detach(|| -> anyhow::Result<String> {
        let lines = lines
            .iter()
            .enumerate()
            .map(|(i, text)| synth::predictions::PredictionLine {
                line: i + 1,
                record: synth::predictions::parse_line(text),
            })
            .collect();
        let scored = synth::cli::eval::score(&gt, lines)?;
        synth::cli::eval::report_json(&scored, &gt, &label, curve_steps)
    })
    .map_err(|e| input_error(&e))
}

/// `synth eval --json` on the predictions file `pred`.
#[pyfunction]
fn eval_file(py: Python<'_>, gt: PathBuf, pred: PathBuf, curve_steps: usize) -> PyResult<String> {
    py.detach(|| -> anyhow::Result<String> {
        let lines = synth::predictions::read_predictions(&pred)?.collect::<Result<Vec<_>, _>>()?;
        let scored = synth::cli::eval::score(&gt, lines)?;
        synth::cli::eval::report_json(&scored, &gt, &pred.display().to_string(), curve_steps)
    })
    .map_err(|e| input_error(&e))
}

/// The Python module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Generator>()?;
    m.add_class::<SampleStream>()?;
    m.add_function(wrap_pyfunction!(check_generate, m)?)?;
    m.add_function(wrap_pyfunction!(shard_range, m)?)?;
    m.add_function(wrap_pyfunction!(solve_record, m)?)?;
    m.add_function(wrap_pyfunction!(eval_lines, m)?)?;
    m.add_function(wrap_pyfunction!(eval_file, m)?)?;
    m.add("ACC_RT_CURVE_STEPS", synth::metrics::ACC_RT_CURVE_STEPS)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_file_is_found_among_the_causes() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
        let error = anyhow::Error::new(io).context("--scene x.toml");
        assert!(is_not_found(error.as_ref()));
        let other = anyhow::anyhow!("--n 0: nothing to generate");
        assert!(!is_not_found(other.as_ref()));
    }
}
