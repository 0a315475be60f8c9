//! The `synth` command line: flags as typed by clap, validated into configurations, one file per
//! subcommand. The only module that uses `anyhow`.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub mod ablate;
pub mod ambiguity;
pub mod args;
pub mod check;
pub mod eval;
pub mod export;
pub mod generate;
pub mod merge;
pub mod models;
pub mod preview;
pub mod scene;
pub mod simulate;
pub mod solve;

/// synth: synthetic data, Stage 2 and focal-length ablations for 3D pose and focal-length
/// estimation in the wild.
#[derive(Debug, Parser)]
#[command(name = "synth", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Render a dataset: RGB images, location fields, masks, depth and annotations.
    Generate(Box<generate::GenerateArgs>),
    /// Combine shard datasets into the dataset one run would have written.
    Merge(merge::MergeArgs),
    /// Export or inspect models (built-in procedural families, OBJ and glTF files).
    Models(models::ModelsArgs),
    /// Stage 2: pose and focal length from predicted correspondences and focal length.
    Solve(solve::SolveArgs),
    /// Score predictions against a dataset's ground truth with the paper's metrics.
    Eval(eval::EvalArgs),
    /// Write a dataset in an external format: COCO, Pix3D, BOP or NOCS.
    Export(export::ExportArgs),
    /// Draw a contact sheet of a dataset's samples with their annotations.
    Preview(preview::PreviewArgs),
    /// Write one sample's scene (camera, models, room, light) as glTF for Blender or a viewer.
    Scene(scene::SceneArgs),
    /// Verify every sample of a dataset, Stage 2 from its own ground truth included.
    Check(check::CheckArgs),
    /// Simulated Stage 1 (a noise preset), Stage 2 and the paper's metrics table.
    Simulate(simulate::SimulateArgs),
    /// The paper's focal-length experiments on simulated Stage-1 predictions.
    Ablate(ablate::AblateArgs),
    /// Render one object at focal lengths and distances that keep its apparent size.
    Ambiguity(ambiguity::AmbiguityArgs),
}

/// Exit code when the command could not run.
const EXIT_ERROR: u8 = 2;

/// Parses the process arguments and runs the command; errors print as one line on stderr, each
/// reason once ([`crate::message::one_line`]). A reader closing standard output (`synth check
/// ... | head`) ends the command quietly.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(err) if err.is::<args::StdoutClosed>() => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("synth: error: {}", crate::message::one_line(err.as_ref()));
            ExitCode::from(EXIT_ERROR)
        }
    }
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Generate(args) => generate::run(*args),
        Command::Merge(args) => merge::run(args),
        Command::Models(args) => models::run(args),
        Command::Solve(args) => solve::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Export(args) => export::run(args),
        Command::Preview(args) => preview::run(args),
        Command::Scene(args) => scene::run(args),
        Command::Check(args) => check::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Ablate(args) => ablate::run(args),
        Command::Ambiguity(args) => ambiguity::run(args),
    }
}
