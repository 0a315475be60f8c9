//! Model loading: reading, cleaning and normalising real CAD models (OBJ with JPEG textures from
//! ../shared/models, when present) and procedural models written as OBJ and GLB. A dataset loads
//! each library model once, before rendering it many times.

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use synth::category::Category;
use synth::mesh::glb::{GlbMetadata, write_glb};
use synth::mesh::library::{
    CatalogChoice, LibraryOptions, LoadOptions, ScaleFrom, load_model, load_models,
};
use synth::mesh::obj::write_obj;
use synth::procedural;

fn real_models(c: &mut Criterion) {
    let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/models"));
    if !dir.is_dir() {
        eprintln!(
            "{} not found: skipping the real-model benches",
            dir.display()
        );
        return;
    }
    let mut group = c.benchmark_group("load_real");
    group.sample_size(10);
    // The largest textured chair (9,584 triangles, two JPEG textures) and the largest file.
    for file in ["chair/chair.obj", "seat_leon/seat_leon.obj"] {
        let path = dir.join(file);
        group.bench_function(file, |b| {
            b.iter(|| black_box(load_model(&path, &LoadOptions::default()).expect("loads")))
        });
    }
    group.bench_function("library (10 models)", |b| {
        b.iter(|| black_box(load_models(dir, None, &LibraryOptions::default()).expect("loads")))
    });
    group.finish();
}

fn procedural_files(c: &mut Criterion) {
    // A three-seat sofa: the largest family (about 5,000 triangles).
    let mesh = procedural::generate(Category::Sofa, 0).mesh;
    let dir = std::env::temp_dir().join(format!("synth-bench-loaders-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let obj = dir.join("sofa.obj");
    let glb = dir.join("sofa.glb");
    write_obj(&mesh, &obj, "").expect("write obj");
    write_glb(&mesh, &glb, &GlbMetadata::default()).expect("write glb");
    let options = LoadOptions {
        scale_from: ScaleFrom::File,
        catalog: CatalogChoice::Ignore,
        ..LoadOptions::default()
    };
    let mut group = c.benchmark_group("load_procedural");
    for path in [&obj, &glb] {
        let name = path
            .file_name()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        group.bench_function(name, |b| {
            b.iter(|| black_box(load_model(path, &options).expect("loads")))
        });
    }
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, real_models, procedural_files);
criterion_main!(benches);
