//! synth integration tests: one binary.

mod solver;
