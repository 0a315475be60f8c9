//! synth: synthetic training data, Stage-2 solvers and focal-length ablations for 3D object pose
//! and focal-length estimation in the wild, after GP2C (Grabner, Roth, Lepetit, ICCV 2019).
//!
//! The crate is split by domain concept. Each module has a layer, and a module imports only
//! modules of lower layers (tests/architecture.rs holds the code to this table, and to its
//! completeness). Conventions (axes, units, corner order, pixel centres) are in
//! `docs/conventions.md` and bind every module.
//! `docs/architecture.md` follows a sample through the modules and says where moved code went.
//!
//! | module | layer | what it owns |
//! |---|---|---|
//! | [`message`] | 0 | errors as one line, each reason once; quotes of user input capped |
//! | [`camera`] | 1 | the camera: pinhole intrinsics, the full model (fx, fy, principal point, skew, lens distortion and its exact inverse), the object-to-camera pose, projection |
//! | [`category`] | 1 | the object categories synth knows by name |
//! | [`seed`] | 1 | seed derivation: how every random stream is keyed |
//! | [`geometry`] | 2 | the 3D box and its corner order, rotations, 2D boxes |
//! | [`mesh`] | 3 | triangle meshes in the canonical frame; OBJ and glTF reading and writing; model libraries |
//! | [`procedural`] | 4 | the built-in parametric model families, one file per category |
//! | [`scene`] | 4 | scene files (TOML): validated specifications and the samplers that draw from them |
//! | [`render`] | 4 | headless rendering with wgpu: the only module that knows the GPU |
//! | [`metrics`] | 4 | the paper's pose and focal-length metrics; no GPU, no I/O |
//! | [`solver`] | 5 | Stage 2: pose and focal length from 2D-3D correspondences; no GPU, no I/O |
//! | [`dataset`] | 5 | the on-disk dataset: layout, annotations, manifest, the one reader, merge |
//! | [`predictions`] | 6 | predictions and solutions files, Stage 2 over a file, matching them to the ground truth, the 28 x 28 location-field grid |
//! | [`generate`] | 7 | rendering samples and handing them to a sample sink |
//! | [`export`] | 7 | the dataset in the field's formats (COCO, Pix3D, BOP, NOCS) and a sample's scene as glTF, one file each |
//! | [`verify`] | 7 | geometric self-checks of a written sample |
//! | [`simulate`] | 7 | simulated Stage 1, the experiment runner, reports and plots |
//! | [`check`] | 8 | `synth check`: the whole dataset and every sample verified |
//! | [`preview`] | 8 | contact sheets of samples with their annotations |
//! | [`cli`] | 9 | the command line: flags, validation, printing; the only user of `anyhow` |

pub mod camera;
pub mod category;
pub mod check;
pub mod cli;
pub mod dataset;
pub mod export;
pub mod generate;
pub mod geometry;
pub mod mesh;
pub mod message;
pub mod metrics;
pub mod predictions;
pub mod preview;
pub mod procedural;
pub mod render;
pub mod scene;
pub mod seed;
pub mod simulate;
pub mod solver;
pub mod verify;

pub use camera::{CameraModel, Distortion, Intrinsics, Pose};
pub use category::Category;
