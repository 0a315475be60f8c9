//! synth integration tests: one binary.

mod util;

mod export;
mod models_cli;
mod procedural;
mod render;
mod scene;
