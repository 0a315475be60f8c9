//! Throughput and memory of `synth generate`: samples/s end to end at 512x512 with all outputs
//! and one object, the per-sample render / readback / encode split, how close the run comes to
//! the bound its stage costs set on this machine's cores, and peak RSS, per backend and per n
//! (memory must not grow with n). Stage times are per sample: render and readback on the render
//! thread (wall clock), encode summed over encoder threads; "CPU ms" is the whole process's CPU
//! time per sample (driver threads included), so "limit/s" = cores / CPU ms is the most this
//! machine can do at that cost, and "of limit" says how close the run comes.
//!
//! `cargo bench --bench generate`; env `SYNTH_BENCH_NS` (default `1000,10000`),
//! `SYNTH_BENCH_RUNS` (default 1; the median run is reported), `SYNTH_BENCH_BACKENDS`
//! (default `vulkan,gl`), `SYNTH_BENCH_RENDER` (default `plain`; `aa` = `[render] antialias =
//! 4`, `mip` = `mipmaps = true`, `aa+mip` both; `phone` adds the camera of
//! `scenes/phone.toml` (standard distortion), `fisheye` the one of
//! `scenes/action-camera.toml`, `crop` the one of `scenes/crop.toml`, e.g. `plain,phone,fisheye`
//! for docs/cameras.md; `pretrain`, `indoor` and `street` run those presets whole, at 512x512,
//! for docs/realism.md: several are run interleaved, run by run, so that they are paired under
//! the same load). Each run is a child process, so that its peak RSS is its own.

use std::process::Command;
use std::sync::atomic::AtomicBool;

use synth::generate::{GenerateConfig, generate};
use synth::render::BackendChoice;
use synth::scene::SceneSpec;

const CHILD_ENV: &str = "SYNTH_BENCH_CHILD";

/// The `[camera]` of `scenes/phone.toml`.
const PHONE_CAMERA: &str = "[camera]\nfocal_mm = { distribution = \"log-uniform\", min = 22.0, max = 30.0 }\nprincipal_offset = [-0.02, 0.02]\n[camera.distortion]\nmodel = \"standard\"\nk1 = [-0.1, 0.0]\nk2 = [0.0, 0.05]\np1 = [-0.002, 0.002]\np2 = [-0.002, 0.002]\n";
/// The `[camera]` of `scenes/action-camera.toml`.
const FISHEYE_CAMERA: &str = "[camera]\nfocal_mm = { distribution = \"log-uniform\", min = 20.0, max = 24.0 }\n[camera.distortion]\nmodel = \"fisheye\"\nk1 = [-0.02, 0.06]\nk2 = [-0.01, 0.01]\n";
/// The realism presets, read as `--scene` reads them.
const PRETRAIN_SCENE: &str = include_str!("../scenes/pretrain.toml");
const INDOOR_SCENE: &str = include_str!("../scenes/indoor.toml");
const STREET_SCENE: &str = include_str!("../scenes/street.toml");
/// The `[camera]` of `scenes/crop.toml`.
const CROP_CAMERA: &str = "[camera.crop]\nframe_scale = [1.0, 2.0]\n";

fn list(name: &str, default: &str) -> Vec<String> {
    std::env::var(name)
        .unwrap_or_else(|_| default.to_owned())
        .split(',')
        .map(|s| s.trim().to_owned())
        .filter(|s| !s.is_empty())
        .collect()
}

/// Runs one configuration in this process and prints its figures as one tab-separated line.
fn child(spec: &str) {
    let mut parts = spec.split(':');
    let backend: BackendChoice = parts.next().unwrap_or("vulkan").parse().expect("backend");
    let n: u64 = parts.next().and_then(|v| v.parse().ok()).expect("n");
    let seed: u64 = parts.next().and_then(|v| v.parse().ok()).unwrap_or(0);
    let render = parts.next().unwrap_or("plain");
    // The chair preset is the default scene: only `[render]` and `[camera]` differ.
    let camera = [
        ("phone", PHONE_CAMERA),
        ("fisheye", FISHEYE_CAMERA),
        ("crop", CROP_CAMERA),
    ]
    .iter()
    .find(|(name, _)| render.contains(name))
    .map_or("", |(_, camera)| camera);
    let toml = match render {
        // The realism presets as they ship (room or street, pbr, shadows, distractors, sensor).
        "pretrain" => PRETRAIN_SCENE.to_owned(),
        "indoor" => INDOOR_SCENE.to_owned(),
        "street" => STREET_SCENE.to_owned(),
        _ => format!(
            "[render]\nantialias = {}\nmipmaps = {}\n{camera}",
            if render.contains("aa") { 4 } else { 1 },
            render.contains("mip")
        ),
    };
    let scene = SceneSpec::from_toml_str(&toml, "bench")
        .and_then(|s| s.with_image_size(512, 512, "bench"))
        .expect("chair preset");
    let out = std::env::temp_dir().join(format!("synth-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let mut config = GenerateConfig::new(scene, n, seed, out.clone());
    config.backend = backend;
    let result = generate(&config, &|_| {}, &AtomicBool::new(false));
    let _ = std::fs::remove_dir_all(&out);
    match result {
        Ok(s) => {
            let per = |d: std::time::Duration| d.as_secs_f64() * 1e3 / s.samples.max(1) as f64;
            println!(
                "ok\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}",
                s.samples as f64 / s.elapsed.as_secs_f64(),
                per(s.render),
                per(s.readback),
                per(s.encode),
                s.bytes_written as f64 / 1e6 / s.samples.max(1) as f64,
                s.peak_rss_bytes.unwrap_or(0) as f64 / 1e6,
                s.encoder_threads,
                s.cpu_time.map_or(f64::NAN, per),
                s.adapter
            );
        }
        Err(e) => println!("err\t{e}"),
    }
}

fn main() {
    if let Ok(spec) = std::env::var(CHILD_ENV) {
        child(&spec);
        return;
    }
    let ns = list("SYNTH_BENCH_NS", "1000,10000");
    let runs: usize = std::env::var("SYNTH_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1)
        .max(1);
    let backends = list("SYNTH_BENCH_BACKENDS", "vulkan,gl");
    let renders = list("SYNTH_BENCH_RENDER", "plain");
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let exe = std::env::current_exe().expect("bench executable");
    println!(
        "synth generate benchmark: 512x512 (plain .. crop: the chair preset, one object; pretrain, indoor, street: those presets), {cores} cores, {runs} run(s) each"
    );
    println!(
        "{:<7} {:<7} {:>6} {:>9} {:>9} {:>11} {:>9} {:>8} {:>8} {:>8} {:>9} {:>7}  adapter",
        "backend",
        "render",
        "n",
        "samples/s",
        "render ms",
        "readback ms",
        "encode ms",
        "CPU ms",
        "limit/s",
        "of limit",
        "MB/sample",
        "RSS MB"
    );
    for backend in &backends {
        for n in &ns {
            let mut all_rows: Vec<Vec<Vec<String>>> = vec![Vec::new(); renders.len()];
            for run in 0..runs {
                for (render, rows) in renders.iter().zip(&mut all_rows) {
                    let output = Command::new(&exe)
                        .env(CHILD_ENV, format!("{backend}:{n}:{run}:{render}"))
                        .env("NODEVICE_SELECT", "1")
                        .output()
                        .expect("run bench child");
                    let line = String::from_utf8_lossy(&output.stdout)
                        .lines()
                        .find(|l| l.starts_with("ok\t") || l.starts_with("err\t"))
                        .unwrap_or("err\tno output")
                        .to_owned();
                    let fields: Vec<String> = line.split('\t').map(str::to_owned).collect();
                    if fields[0] != "ok" {
                        println!(
                            "{backend:<7} {render:<7} {n:>6} unavailable: {}",
                            fields.get(1).cloned().unwrap_or_default()
                        );
                        continue;
                    }
                    rows.push(fields);
                }
            }
            for (render, mut rows) in renders.iter().zip(all_rows) {
                if rows.is_empty() {
                    continue;
                }
                let rate = |r: &Vec<String>| r[1].parse::<f64>().unwrap_or(0.0);
                rows.sort_by(|a, b| rate(a).total_cmp(&rate(b)));
                let r = &rows[rows.len() / 2];
                let f = |k: usize| r[k].parse::<f64>().unwrap_or(f64::NAN);
                // The limit: every core busy at the run's CPU cost per sample (all threads).
                let cpu_ms = f(8);
                let limit = cores as f64 * 1e3 / cpu_ms;
                println!(
                    "{backend:<7} {render:<7} {n:>6} {:>9.1} {:>9.2} {:>11.2} {:>9.2} {cpu_ms:>8.2} {limit:>8.1} {:>7.0}% {:>9.2} {:>7.0}  {}",
                    f(1),
                    f(2),
                    f(3),
                    f(4),
                    100.0 * f(1) / limit,
                    f(5),
                    f(6),
                    r[9]
                );
            }
        }
    }
}
