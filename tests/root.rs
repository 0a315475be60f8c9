//! synth integration tests: one binary.

mod render;
mod scene;
