//! synth integration tests: one binary.

mod util;

mod antialias;
mod architecture;
mod camera_solver;
mod cameras;
mod check;
mod distractors;
mod environment;
mod export;
mod export_safety;
mod file_distractors;
mod generate;
mod golden;
mod library_generate;
mod lighting;
mod loaders;
mod metrics;
mod models_cli;
mod multi_object;
mod pbr;
mod procedural;
mod python_clients;
mod randomise;
mod ransac;
mod render;
mod scale;
mod scene;
mod scene_export;
mod sensor;
mod shaders;
mod simulate;
mod solve_cli;
mod solver;
mod webdataset;
mod writers;
