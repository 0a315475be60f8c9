//! The error type of scene files: reading, parsing, validating and serialising them.

use std::path::PathBuf;

/// Why a scene file could not be read, parsed, validated or written.
///
/// Every variant names where the scene came from (`origin`: a file path, or `preset:<name>`
/// for the built-in presets) so that a one-line message is enough to find the problem.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    /// The scene file could not be read.
    #[error("{}: cannot read scene file: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The text is not valid TOML, has an unknown key, or a value of the wrong type.
    #[error("{origin}:{line}:{column}: {message}")]
    Parse {
        /// Where the scene came from.
        origin: String,
        /// 1-based line of the offending item (0 when the parser gave no position).
        line: usize,
        /// 1-based column of the offending item (0 when the parser gave no position).
        column: usize,
        /// The parser's message, e.g. "unknown field `foo`, expected one of ...".
        message: String,
    },
    /// A value lies outside its allowed range.
    #[error("{origin}: {key} = {value} is outside the allowed range [{min}, {max}]")]
    OutOfRange {
        /// Where the scene came from.
        origin: String,
        /// The full key path, e.g. `camera.focal_mm.min` or `pose.azimuth_deg[1]`.
        key: String,
        /// The offending value.
        value: f64,
        /// The smallest allowed value.
        min: f64,
        /// The largest allowed value.
        max: f64,
    },
    /// A value lies outside an allowed range with an open end, e.g. `[0, 1)`.
    #[error("{origin}: {key} = {value} is outside the allowed range {allowed}")]
    OutsideBounds {
        /// Where the scene came from.
        origin: String,
        /// The full key path, e.g. `randomisation.albedo_jitter`.
        key: String,
        /// The offending value.
        value: f64,
        /// The allowed range as written in `docs/scene.md`, e.g. `[0, 1)` or `(0, 10]`.
        allowed: String,
    },
    /// A `[min, max]` pair whose minimum exceeds its maximum.
    #[error("{origin}: {key} = [{min}, {max}] has its minimum above its maximum")]
    InvertedRange {
        /// Where the scene came from.
        origin: String,
        /// The full key path, e.g. `pose.elevation_deg`.
        key: String,
        /// The first (minimum) entry.
        min: f64,
        /// The second (maximum) entry.
        max: f64,
    },
    /// A camera the scene can draw has no inverse over the image (its distortion folds over,
    /// or its principal point leaves the allowed range).
    #[error("{origin}: camera: the camera at {at} is invalid: {problem}")]
    CameraFoldsOver {
        /// Where the scene came from.
        origin: String,
        /// The drawn values of the failing camera.
        at: String,
        /// What is wrong, and the valid range of a coefficient where there is one.
        problem: String,
    },
    /// Every background weight is zero, so no background kind can be drawn.
    #[error("{origin}: background: at least one of solid, gradient, noise must be above 0")]
    NoBackground {
        /// Where the scene came from.
        origin: String,
    },
    /// `[distractors]` cannot draw anything, or names a target category.
    #[error("{origin}: distractors: {detail}")]
    DistractorCategory {
        /// Where the scene came from.
        origin: String,
        /// What is wrong, and the valid choices.
        detail: String,
    },
    /// No built-in preset has this name.
    #[error("unknown scene preset '{name}' (known: {known})")]
    UnknownPreset {
        /// The name that was asked for.
        name: String,
        /// The known names, comma separated.
        known: String,
    },
    /// The scene could not be serialised to TOML.
    #[error("cannot serialise the scene to TOML: {source}")]
    Serialize {
        /// The underlying error.
        #[from]
        source: toml::ser::Error,
    },
}
