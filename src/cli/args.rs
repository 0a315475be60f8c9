//! Flag types more than one subcommand takes, defined once: the refinement's loss and robust
//! form, RANSAC's threshold, `synth generate`'s output format, the model-library policies (bad models, scale source), the axis
//! and image-size parsers, the worker thread count and `-q/--quiet`; and the one way commands
//! write their results to stdout.

use std::fmt::Display;
use std::io::Write as _;

use anyhow::Context as _;

use crate::mesh::normalise::Axis;
use crate::solver::{DEFAULT_RANSAC_THRESHOLD_FRACTION, Loss, RansacThreshold, RobustForm};

/// How `synth generate` stores the samples (`--format`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OutputFormatArg {
    /// The directory layout: rgb/, lf/, mask/, depth/ and annotations.jsonl.
    Directory,
    /// webdataset .tar shards (samples-000000.tar, ...) of --shard-size samples each.
    Webdataset,
}

/// The loss of the refinement.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LossArg {
    /// Least squares (Levenberg-Marquardt).
    Squared,
    /// Cauchy, `s^2 ln(1 + r^2 / s^2)` (the paper's robust loss for s = 1 px).
    Cauchy,
    /// Huber, quadratic up to `s`, linear beyond.
    Huber,
}

impl LossArg {
    /// The loss with scale `scale_px` applied in `form`; `None` unless the scale is a positive
    /// number of pixels.
    pub fn loss(self, scale_px: f64, form: RobustForm) -> Option<Loss> {
        let loss = match self {
            LossArg::Squared => Loss::Squared,
            LossArg::Cauchy => Loss::Cauchy { scale_px, form },
            LossArg::Huber => Loss::Huber { scale_px, form },
        };
        loss.is_valid().then_some(loss)
    }

    /// The flag's value.
    pub fn name(self) -> &'static str {
        match self {
            LossArg::Squared => "squared",
            LossArg::Cauchy => "cauchy",
            LossArg::Huber => "huber",
        }
    }
}

/// What a robust loss is applied to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RobustFormArg {
    /// The norm of each correspondence's 2D residual (as PoseLib; the paper's formula).
    Norm,
    /// Each pixel coordinate separately (as scipy `least_squares(loss=...)`).
    Coordinate,
}

impl From<RobustFormArg> for RobustForm {
    fn from(form: RobustFormArg) -> Self {
        match form {
            RobustFormArg::Norm => RobustForm::ResidualNorm,
            RobustFormArg::Coordinate => RobustForm::PerCoordinate,
        }
    }
}

/// RANSAC's inlier threshold, the same on `synth solve`, `synth simulate` and `synth ablate`.
#[derive(Clone, Copy, Debug, clap::Args)]
pub struct RansacThresholdArgs {
    /// RANSAC inlier threshold as a fraction of the diagonal of the 2D box of an object's
    /// observed points (its box corners or location-field pixels).
    #[arg(long, default_value_t = DEFAULT_RANSAC_THRESHOLD_FRACTION)]
    pub ransac_threshold: f64,
    /// RANSAC inlier threshold in pixels, for every object; replaces --ransac-threshold.
    #[arg(long)]
    pub ransac_threshold_px: Option<f64>,
}

impl RansacThresholdArgs {
    /// The threshold the flags ask for; an error naming the flag unless it is a positive number.
    pub fn threshold(&self) -> anyhow::Result<RansacThreshold> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        match self.ransac_threshold_px {
            Some(px) if positive(px) => Ok(RansacThreshold::Px(px)),
            Some(px) => {
                anyhow::bail!("--ransac-threshold-px must be a positive number of pixels, got {px}")
            }
            None if positive(self.ransac_threshold) => {
                Ok(RansacThreshold::BoxFraction(self.ransac_threshold))
            }
            None => anyhow::bail!(
                "--ransac-threshold must be a positive fraction of the box diagonal, got {}",
                self.ransac_threshold
            ),
        }
    }
}

/// `--ransac` and its threshold (`synth solve`, `synth simulate`).
#[derive(Clone, Copy, Debug, clap::Args)]
pub struct RansacArgs {
    /// Initial pose by RANSAC (exhaustive over small sets such as the 8 box corners,
    /// LO-RANSAC otherwise; local optimisation refines the focal length), refined on its
    /// inliers; the all-points solution is kept when the consensus does not beat it.
    #[arg(long)]
    pub ransac: bool,
    /// The threshold.
    #[command(flatten)]
    pub threshold: RansacThresholdArgs,
}

/// What Stage 2 refines beside the pose and focal length (`synth solve`).
#[derive(Clone, Copy, Debug, Default, clap::Args)]
pub struct CameraRefineArgs {
    /// Also refine the first radial distortion coefficient k1 (from the predicted camera's,
    /// or from 0 on the standard model when it has no distortion).
    #[arg(long)]
    pub refine_k1: bool,
    /// Also refine the principal point (cx, cy). Ill-conditioned from one object: a shift of
    /// the principal point is nearly a small rotation (docs/solver.md).
    #[arg(long)]
    pub refine_principal_point: bool,
}

impl CameraRefineArgs {
    /// The refinement these flags ask for.
    pub fn refinement(&self) -> crate::solver::CameraRefinement {
        crate::solver::CameraRefinement {
            k1: self.refine_k1,
            principal_point: self.refine_principal_point,
        }
    }
}

/// Where the models' real-world scale comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ScaleFromArg {
    /// The sidecar or catalog size, else the category's size prior (with --category), else
    /// the file's units.
    Auto,
    /// The sidecar `<model>.json` or `catalog.json` size; an error where there is none.
    Catalog,
    /// The category's size range (needs --category).
    Prior,
    /// The file's own units times --unit-m.
    File,
}

/// What to do with a model file that fails to load.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OnBadModelArg {
    /// Stop with the first error, naming the file.
    Fail,
    /// Report the file as skipped and go on.
    Skip,
}

/// The axis an `--up` / `--front` flag names, if given; errors name the flag.
pub fn parse_axis(flag: &str, text: &Option<String>) -> anyhow::Result<Option<Axis>> {
    text.as_deref()
        .map(|t| t.parse::<Axis>().with_context(|| format!("--{flag}")))
        .transpose()
}

/// `--size WIDTHxHEIGHT` (an upper- or lower-case x, spaces around the numbers allowed).
pub fn parse_size(text: &str) -> anyhow::Result<(u32, u32)> {
    let parse = || -> Option<(u32, u32)> {
        let (w, h) = text.split_once(['x', 'X'])?;
        Some((w.trim().parse().ok()?, h.trim().parse().ok()?))
    };
    parse().with_context(|| format!("--size {text}: expected WIDTHxHEIGHT, e.g. 512x512"))
}

/// `--threads N`: the size of the worker pool.
#[derive(Clone, Copy, Debug, Default, clap::Args)]
pub struct ThreadsArg {
    /// Worker threads (default: one per core); the result does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

impl ThreadsArg {
    /// Runs `f` on a pool of `--threads` workers, or on rayon's global pool.
    pub fn install<T: Send>(self, f: impl FnOnce() -> T + Send) -> anyhow::Result<T> {
        match self.threads {
            Some(0) => anyhow::bail!("--threads must be at least 1"),
            Some(n) => Ok(rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .context("cannot start the worker threads")?
                .install(f)),
            None => Ok(f()),
        }
    }
}

/// `-q/--quiet`, the same on every subcommand that prints.
#[derive(Clone, Copy, Debug, Default, clap::Args)]
pub struct QuietArg {
    /// Print nothing but errors (`synth check`: only its one-line verdict).
    #[arg(long, short)]
    pub quiet: bool,
}

/// Standard output was closed by its reader (`synth check ... | head`): the command stops and
/// synth exits quietly.
#[derive(Debug, thiserror::Error)]
#[error("standard output is closed")]
pub struct StdoutClosed;

/// Writes a command's result to standard output, flushed. A closed pipe is [`StdoutClosed`].
pub fn print(text: impl Display) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    match write!(out, "{text}").and_then(|()| out.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(StdoutClosed.into()),
        Err(e) => Err(anyhow::Error::new(e).context("cannot write to standard output")),
    }
}
