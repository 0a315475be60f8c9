//! synth integration tests: one binary.

mod metrics;
mod solve_cli;
mod solver;
