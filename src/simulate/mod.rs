//! The Stage-1 simulator and the paper's focal-length experiments: noise models that stand in
//! for the GP2C network, an experiment runner that feeds their predictions through Stage 2 and
//! the metrics, the focal ablation (Figure 6, Tables 3 and 4, multi-object refinement, sweeps),
//! the dolly-zoom ambiguity series, and the reports and plots they write.
//!
//! Split by concept: `noise.rs` (the TOML presets), `stage1.rs` (drawing and applying the noise
//! to one object), `data.rs` (the dataset as the simulator reads it), `experiment.rs` (variants
//! and the parallel runner), `multi.rs` (several objects under one camera), `ablation.rs` (the
//! experiment set of `synth ablate focal`), `paper.rs` (the paper's published numbers),
//! `calibration.rs` (the simulated numbers beside the paper's, with margins), `camera_ablation.rs` (the
//! camera ablation of `synth ablate camera`, on simulated correspondences), `report.rs`
//! (Markdown and CSV), `plot.rs` (PNG line plots), `font.rs` (text in synth's PNGs: an
//! embedded DejaVu Sans), `ambiguity.rs` (the dolly-zoom series). This module knows no file formats
//! beyond reading the dataset and no GPU details beyond the renderer's API; the CLI writes the
//! files.

pub mod ablation;
pub mod ambiguity;
pub mod calibration;
pub mod camera_ablation;
pub mod data;
pub mod experiment;
pub mod font;
pub mod multi;
pub mod noise;
pub mod paper;
pub mod plot;
pub mod report;
pub mod stage1;

use std::path::PathBuf;

pub use ablation::{AblationOptions, AblationReport, run_focal_ablation};
pub use data::SimDataset;
pub use experiment::{FocalInit, Method, Plan, PlanResult, SolveSettings, Variant, run_plan};
pub use noise::{NoiseError, NoisePreset};

/// Why a simulation could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimulateError {
    /// The dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] crate::dataset::DatasetError),
    /// The noise preset is invalid.
    #[error(transparent)]
    Noise(#[from] NoiseError),
    /// The dataset has no objects.
    #[error("{root}: the dataset has no objects")]
    EmptyDataset {
        /// The dataset root.
        root: PathBuf,
    },
    /// An image's annotated camera is invalid (its `K` and distortion have no inverse over
    /// the image).
    #[error("{root}: image {image_id}: invalid camera: {source}")]
    InvalidCamera {
        /// The dataset root.
        root: PathBuf,
        /// The image.
        image_id: u64,
        /// Why the camera is invalid.
        source: crate::camera::CameraError,
    },
    /// A file's size disagrees with the annotation.
    #[error("{path}: is {actual_width}x{actual_height}, the annotation says {width}x{height}")]
    SizeMismatch {
        /// The file.
        path: PathBuf,
        /// Its width.
        actual_width: u32,
        /// Its height.
        actual_height: u32,
        /// The annotated width.
        width: u32,
        /// The annotated height.
        height: u32,
    },
    /// The experiment plan is inconsistent.
    #[error("invalid experiment plan: {detail}")]
    BadPlan {
        /// What is wrong.
        detail: String,
    },
    /// A variant names a noise preset the plan does not have.
    #[error(
        "invalid experiment plan: variant {variant} ({label}) names preset {preset} of {presets}"
    )]
    UnknownPreset {
        /// The variant's index in the plan.
        variant: usize,
        /// Its label.
        label: String,
        /// The preset index it names.
        preset: usize,
        /// How many presets the plan has.
        presets: usize,
    },
    /// A plot could not be drawn.
    #[error("cannot draw plot {name}: {detail}")]
    Plot {
        /// The plot.
        name: String,
        /// The drawing backend's message.
        detail: String,
    },
    /// Rendering failed (the ambiguity series).
    #[error(transparent)]
    Render(#[from] crate::render::RenderError),
    /// An option is out of range.
    #[error("invalid option {name}: {reason}")]
    InvalidOption {
        /// The option.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
}
