//! `synth models`.

use std::process::ExitCode;

/// Arguments of `synth models`.
#[derive(Debug, clap::Args)]
pub struct ModelsArgs {}

/// Runs `synth models`.
pub fn run(_args: ModelsArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`synth models` is not available yet")
}
