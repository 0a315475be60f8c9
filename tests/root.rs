//! synth integration tests: one binary.

mod models_cli;
mod procedural;
mod render;
mod scene;
