//! synth integration tests: one binary.
