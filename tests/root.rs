//! synth integration tests: one binary.
mod procedural;
