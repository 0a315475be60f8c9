//! Procedural models: the cost of building one model per category (seeds vary per iteration,
//! so the figure averages over variants) and of encoding one as OBJ and as GLB. A dataset builds
//! each pool model once, before rendering it many times.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use synth::category::Category;
use synth::mesh::glb::{GlbMetadata, glb_bytes};
use synth::mesh::obj::obj_text;
use synth::procedural;

fn generate(c: &mut Criterion) {
    let mut group = c.benchmark_group("generate");
    for category in Category::ALL {
        let mut seed = 0u64;
        group.bench_function(category.name(), |b| {
            b.iter(|| {
                seed += 1;
                black_box(procedural::build_model(category, seed))
            })
        });
    }
    group.finish();
}

fn encode(c: &mut Criterion) {
    // A three-seat sofa: the largest family (about 5,000 triangles).
    let model = procedural::build_model(Category::Sofa, 0);
    let metadata = GlbMetadata {
        node_name: "sofa-0000".into(),
        mesh_name: model.variant.clone(),
        extras: None,
    };
    let mut group = c.benchmark_group("encode");
    group.bench_function("obj", |b| {
        b.iter(|| black_box(obj_text(&model.mesh, "sofa-0000", "sofa-0000.mtl", "")))
    });
    group.bench_function("glb", |b| {
        b.iter(|| black_box(glb_bytes(&model.mesh, &metadata)))
    });
    group.finish();
}

criterion_group!(benches, generate, encode);
criterion_main!(benches);
