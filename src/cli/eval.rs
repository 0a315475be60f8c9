//! `synth eval`.

use std::process::ExitCode;

/// Arguments of `synth eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {}

/// Runs `synth eval`.
pub fn run(_args: EvalArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`synth eval` is not available yet")
}
