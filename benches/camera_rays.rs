//! The rays of a distorted camera, per frame: [`CameraRays::new`] (every pixel's approximate
//! ray, from the grid of exact rays or, for a lens without tangential terms, the radial table)
//! at 512 x 512 for the lenses of the presets that distort (`scenes/phone.toml` at its
//! strongest barrel, `scenes/action-camera.toml` at its strongest `k1`), and the exact rays of
//! a 128 x 128 patch of them, the share the ray casts take near an object.
//!
//! `cargo bench --bench camera_rays`. Times are wall clock over the rayon pool (all cores).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use synth::camera::{CameraModel, CameraParams, Distortion};
use synth::render::CameraRays;

fn camera(f_px: f64, distortion: Distortion) -> CameraModel {
    CameraModel::new(CameraParams {
        fx: f_px,
        fy: f_px,
        cx: 258.0,
        cy: 254.0,
        skew: 0.0,
        width: 512,
        height: 512,
        distortion,
    })
    .expect("a valid camera")
}

fn cameras() -> [(&'static str, CameraModel); 3] {
    [
        // 22 mm on 32 mm across 512 px.
        (
            "phone",
            camera(352.0, Distortion::standard(-0.1, 0.05, 0.002, -0.002, 0.0)),
        ),
        (
            "phone_radial",
            camera(352.0, Distortion::standard(-0.1, 0.05, 0.0, 0.0, 0.0)),
        ),
        // 20 mm.
        (
            "fisheye",
            camera(320.0, Distortion::fisheye(0.06, 0.01, 0.0, 0.0)),
        ),
    ]
}

fn camera_rays(c: &mut Criterion) {
    let mut group = c.benchmark_group("camera_rays");
    group.sample_size(30);
    for (name, camera) in cameras() {
        group.bench_function(format!("approximate/{name}"), |b| {
            b.iter(|| black_box(CameraRays::new(black_box(&camera))))
        });
        let rays = CameraRays::new(&camera);
        group.bench_function(format!("exact_128x128/{name}"), |b| {
            b.iter(|| {
                let mut sum = 0.0;
                for row in 192..320 {
                    for col in 192..320 {
                        sum += rays.exact(row * 512 + col)[0];
                    }
                }
                black_box(sum)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, camera_rays);
criterion_main!(benches);
