//! Throughput of `synth generate` per backend: samples/s end to end at 512x512 with all outputs
//! and one object, and the per-sample render / readback / encode split.
//!
//! `cargo bench --bench generate` (env `SYNTH_BENCH_N`, default 300 samples; `SYNTH_BENCH_RUNS`,
//! default 3 runs per backend; the median run is reported).

use std::time::Duration;

use synth::dataset::exr::ExrCompression;
use synth::generate::{GenerateConfig, GenerateSummary, generate};
use synth::render::BackendChoice;
use synth::scene::SceneSpec;

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn per_sample_ms(total: Duration, n: u64) -> f64 {
    total.as_secs_f64() * 1e3 / n.max(1) as f64
}

fn main() {
    let n = env_u64("SYNTH_BENCH_N", 300);
    let runs = env_u64("SYNTH_BENCH_RUNS", 3).max(1);
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let scene = SceneSpec::preset("chair")
        .and_then(|s| s.with_image_size(512, 512, "bench"))
        .expect("chair preset");
    println!("synth generate benchmark: {n} samples x {runs} runs, 512x512, chair, {cores} cores");
    println!(
        "{:<8} {:>10} {:>10} {:>11} {:>10} {:>12} {:>9}  adapter",
        "backend",
        "samples/s",
        "render ms",
        "readback ms",
        "encode ms",
        "bound samp/s",
        "MB/sample"
    );
    for backend in [BackendChoice::Vulkan, BackendChoice::Gl] {
        let mut results: Vec<GenerateSummary> = Vec::new();
        for run in 0..runs {
            let out = std::env::temp_dir().join(format!(
                "synth-bench-{}-{backend}-{run}",
                std::process::id()
            ));
            let _ = std::fs::remove_dir_all(&out);
            let config = GenerateConfig {
                scene: scene.clone(),
                n,
                seed: run,
                out_dir: out.clone(),
                backend,
                exr_compression: ExrCompression::default(),
                encoder_threads: None,
            };
            match generate(&config, &|_| {}) {
                Ok(summary) => results.push(summary),
                Err(e) => {
                    println!("{backend:<8} unavailable: {e}");
                    break;
                }
            }
            let _ = std::fs::remove_dir_all(&out);
        }
        if results.is_empty() {
            continue;
        }
        results.sort_by_key(|s| s.elapsed);
        let s = &results[results.len() / 2];
        let rate = s.samples as f64 / s.elapsed.as_secs_f64();
        let (render, readback, encode) = (
            per_sample_ms(s.render, s.samples),
            per_sample_ms(s.readback, s.samples),
            per_sample_ms(s.encode, s.samples),
        );
        // If every stage ran on all cores with no stalls: cores / (sum of stage costs).
        let bound = cores as f64 * 1e3 / (render + readback + encode);
        println!(
            "{:<8} {rate:>10.1} {render:>10.2} {readback:>11.2} {encode:>10.2} {bound:>12.1} {:>9.2}  {}",
            backend.to_string(),
            s.bytes_written as f64 / 1e6 / s.samples as f64,
            s.adapter
        );
    }
}
