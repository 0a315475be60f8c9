//! Render cost of the RGB options ([`RenderOptions`]) on one device, frame by frame: a
//! procedural chair at 512 x 512 rendered plain, with 4x multisampling, with mipmapped textures
//! and with both, and plain at 1024 x 1024 (the render cost of 2 x 2 supersampling before any
//! downsampling: a lower bound on it). Configurations run interleaved, frame by frame, so that
//! load from other processes falls on all of them alike; the median of each is reported.
//!
//! `cargo bench --bench render_options`; env `SYNTH_BENCH_FRAMES` (default 200),
//! `SYNTH_BENCH_BACKENDS` (default `gl,vulkan`).

use std::time::Duration;

use nalgebra::{Rotation3, Vector3};
use synth::camera::{Intrinsics, Pose};
use synth::category::Category;
use synth::render::{
    BackendChoice, FrameSpec, Lighting, ObjectInstance, RenderOptions, Renderer, Shading,
};

struct Config {
    name: &'static str,
    options: RenderOptions,
    side_px: u32,
}

const CONFIGS: [Config; 5] = [
    Config {
        name: "plain",
        options: RenderOptions {
            antialias_samples: 1,
            mipmaps: false,
            shadows: false,
            shading: Shading::Lambert,
        },
        side_px: 512,
    },
    Config {
        name: "msaa 4x",
        options: RenderOptions {
            antialias_samples: 4,
            mipmaps: false,
            shadows: false,
            shading: Shading::Lambert,
        },
        side_px: 512,
    },
    Config {
        name: "mipmaps",
        options: RenderOptions {
            antialias_samples: 1,
            mipmaps: true,
            shadows: false,
            shading: Shading::Lambert,
        },
        side_px: 512,
    },
    Config {
        name: "msaa 4x + mipmaps",
        options: RenderOptions {
            antialias_samples: 4,
            mipmaps: true,
            shadows: false,
            shading: Shading::Lambert,
        },
        side_px: 512,
    },
    Config {
        name: "plain 1024 (2x2 SSAA render)",
        options: RenderOptions {
            antialias_samples: 1,
            mipmaps: false,
            shadows: false,
            shading: Shading::Lambert,
        },
        side_px: 1024,
    },
];

fn median_ms(mut times: Vec<Duration>) -> f64 {
    times.sort();
    times[times.len() / 2].as_secs_f64() * 1e3
}

fn main() {
    let frames: usize = std::env::var("SYNTH_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(200);
    let backends = std::env::var("SYNTH_BENCH_BACKENDS").unwrap_or_else(|_| "gl,vulkan".into());
    let chair = synth::procedural::pool_model(Category::Chair, 7, 0);
    let lighting = Lighting {
        direction_in_camera: [0.0, -0.6, -0.8],
        radiance: [0.8; 3],
        ambient: [0.2; 3],
    };
    println!(
        "render options: chair of {} triangles, {frames} frames each, median ms",
        chair.mesh.triangle_count()
    );
    println!(
        "{:<8} {:<30} {:>9} {:>11}  adapter",
        "backend", "configuration", "render", "readback"
    );
    for backend in backends.split(',').map(str::trim) {
        let choice: BackendChoice = backend.parse().expect("backend");
        let mut renderers = Vec::new();
        for config in &CONFIGS {
            match Renderer::with_options(choice, config.options) {
                Ok(mut r) => {
                    let model = r.upload(&chair.mesh).expect("upload");
                    renderers.push((config, r, model, Vec::new(), Vec::new()));
                }
                Err(e) => println!("{backend:<8} unavailable: {e}"),
            }
        }
        for frame in 0..frames {
            let yaw = 0.1 * frame as f64;
            let pose = Pose::new(
                Rotation3::from_euler_angles(0.3, yaw, 0.05),
                Vector3::new(0.0, 0.0, 2.2),
            );
            for (config, renderer, model, render, readback) in &mut renderers {
                let side = config.side_px;
                let intrinsics = Intrinsics::centred(1.2 * f64::from(side), side, side);
                let objects = [ObjectInstance::new(*model, pose, 1)];
                let out = renderer
                    .render(&FrameSpec {
                        intrinsics,
                        lighting,
                        objects: &objects,
                    })
                    .expect("render");
                render.push(out.timings.render);
                readback.push(out.timings.readback);
            }
        }
        for (config, renderer, _, render, readback) in renderers {
            println!(
                "{backend:<8} {:<30} {:>9.2} {:>11.2}  {}",
                config.name,
                median_ms(render),
                median_ms(readback),
                renderer.adapter()
            );
        }
    }
}
