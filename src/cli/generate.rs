//! `synth generate`.

use std::process::ExitCode;

/// Arguments of `synth generate`.
#[derive(Debug, clap::Args)]
pub struct GenerateArgs {}

/// Runs `synth generate`.
pub fn run(_args: GenerateArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`synth generate` is not available yet")
}
