//! synth integration tests: one binary.

mod solve_cli;
mod solver;
