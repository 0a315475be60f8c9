//! synth integration tests: one binary.
mod scene;
