//! Scene sampling and CPU backgrounds: the cost of drawing one view and of rendering each
//! background kind at 512 x 512 (the target is below 2 ms per background in release).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use synth::scene::{Background, SceneSpec};
use synth::seed::{rng_from_seed, sample_seed};

/// The benchmarked image side, pixels.
const SIDE_PX: u32 = 512;

fn backgrounds(c: &mut Criterion) {
    let cases = [
        (
            "solid",
            Background::Solid {
                color: [40, 90, 160],
            },
        ),
        (
            "gradient",
            Background::Gradient {
                from: [10, 20, 30],
                to: [220, 200, 90],
                angle_rad: 0.7,
            },
        ),
        (
            "noise",
            Background::Noise {
                low: [10, 20, 30],
                high: [220, 200, 90],
                cell_px: 0.5 * f64::from(SIDE_PX),
                octaves: 5,
                seed: 3,
            },
        ),
    ];
    let mut group = c.benchmark_group("background_512");
    for (name, background) in cases {
        group.bench_function(name, |b| {
            b.iter(|| black_box(background).render(SIDE_PX, SIDE_PX));
        });
    }
    group.finish();
}

fn sample_view(c: &mut Criterion) {
    let spec = SceneSpec::default();
    let dims = Vector3::new(0.55, 0.9, 0.6);
    let mut index = 0;
    c.bench_function("sample_view", |b| {
        b.iter(|| {
            index += 1;
            let mut rng = rng_from_seed(sample_seed(1, 0, index));
            black_box(spec.sample_view(&mut rng, dims))
        });
    });
}

criterion_group!(benches, backgrounds, sample_view);
criterion_main!(benches);
