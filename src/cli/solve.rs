//! `synth solve`.

use std::process::ExitCode;

/// Arguments of `synth solve`.
#[derive(Debug, clap::Args)]
pub struct SolveArgs {}

/// Runs `synth solve`.
pub fn run(_args: SolveArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`synth solve` is not available yet")
}
