//! synth integration tests: one binary.

mod util;

mod export;
mod generate;
mod loaders;
mod metrics;
mod models_cli;
mod procedural;
mod python_clients;
mod render;
mod scale;
mod scene;
mod shaders;
mod solve_cli;
mod solver;
