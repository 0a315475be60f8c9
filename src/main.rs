//! The `synth` binary: parse, run, exit.

fn main() -> std::process::ExitCode {
    synth::cli::main()
}
