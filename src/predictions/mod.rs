//! Predictions and solutions: the JSON Lines files a network's Stage 1 writes and `synth solve`
//! writes back with poses, the Stage-2 pipeline over such a file, and the one 28 x 28
//! location-field grid sampler that turns a location field into correspondences.
//!
//! Split by concept: `schema.rs` (the records and their validation, `docs/predictions.md`),
//! `read.rs` (reading the lines), `grid.rs` (the grid sampler, shared with the Stage-1
//! simulator and `synth check`), `field.rs` (the location field and mask files a prediction
//! names), `solve.rs` (Stage 2 on every object of a file), `eval.rs` (matching a file to a
//! dataset's ground truth and scoring it, `synth eval`). The solver itself knows no files.

pub mod eval;
mod field;
mod grid;
mod read;
mod schema;
mod solve;

pub use field::{FieldError, LoadedField, load_location_field};
pub use grid::{
    GridSample, LOCATION_FIELD_GRID, LocationFieldView, grid_samples, sample_location_field,
};
pub use read::{
    PredictionLine, PredictionsFileError, UnreadableLine, parse_line, read_predictions,
};
pub use schema::{
    CorrespondenceSource, Correspondences, ImagePrediction, LocationFieldRef, ObjectPrediction,
    PosePrediction, PredictionError, ROTATION_TOLERANCE, SolveStatus, SolverReport,
    box_correspondences, point_correspondences,
};
pub use solve::{
    ObjectSolveError, SolveEvent, SolveFileError, SolveOptions, SolveSummary, solve_file,
    solve_image,
};
