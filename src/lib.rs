//! synth: synthetic training data, Stage-2 solvers and focal-length ablations for 3D object pose
//! and focal-length estimation in the wild, after GP2C (Grabner, Roth, Lepetit, ICCV 2019).
//!
//! The crate is split by domain concept; dependencies go one way:
//! `cli -> dataset -> {render, solver, metrics, scene} -> {camera, geometry, mesh, procedural}`.
//! Conventions (axes, units, corner order, pixel centres) are in `docs/conventions.md` and bind
//! every module.

pub mod camera;
pub mod category;
pub mod check;
pub mod cli;
pub mod dataset;
pub mod export;
pub mod generate;
pub mod geometry;
pub mod mesh;
pub mod metrics;
pub mod preview;
pub mod procedural;
pub mod render;
pub mod scene;
pub mod seed;
pub mod simulate;
pub mod solver;
pub mod verify;

pub use camera::{Intrinsics, Pose};
pub use category::Category;
