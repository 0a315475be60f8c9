//! synth integration tests: one binary.

mod util;

mod export;
mod generate;
mod loaders;
mod models_cli;
mod procedural;
mod python_clients;
mod render;
mod scale;
mod scene;
mod shaders;
