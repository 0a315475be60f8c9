//! Model loading: reading, cleaning and normalising real CAD models (OBJ with JPEG textures from
//! ../shared/models, when present) and procedural models written as OBJ and GLB. A dataset loads
//! each library model once, before rendering it many times. Also the meshes whose vertex
//! normals and triangulation once took quadratic time: a cone whose apex touches 80,000
//! triangles and one polygon of 2 million vertices, both without `vn` lines.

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
    let mesh = procedural::build_model(Category::Sofa, 0).mesh;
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

/// A cone of `segments` side triangles meeting at one apex vertex (height 3, radius 1: the
/// side faces differ by more than the crease angle around the apex), closed by a base
/// polygon, as OBJ text without normals.
fn cone_obj(segments: usize) -> String {
    let mut text = String::from("v 0 3 0\n");
    for k in 0..segments {
        let a = k as f64 / segments as f64 * std::f64::consts::TAU;
        text += &format!("v {} 0 {}\n", a.cos(), -a.sin());
    }
    for k in 0..segments {
        text += &format!("f 1 {} {}\n", 2 + k, 2 + (k + 1) % segments);
    }
    text += "f";
    for k in (0..segments).rev() {
        text += &format!(" {}", 2 + k);
    }
    text + "\n"
}

/// One convex polygon of `vertices` corners (a circle in the xz plane) and an apex above it
/// (so the model has height), as OBJ text without normals: the polygon is fan-triangulated
/// around its first corner.
fn polygon_obj(vertices: usize) -> String {
    let mut text = String::with_capacity(vertices * 40);
    for k in 0..vertices {
        let a = k as f64 / vertices as f64 * std::f64::consts::TAU;
        text += &format!("v {} 0 {}\n", a.cos(), -a.sin());
    }
    text += "v 0 1 0\nf";
    for k in 0..vertices {
        text += &format!(" {}", k + 1);
    }
    text += &format!("\nf 1 2 {}\n", vertices + 1);
    text
}

fn busy_vertices(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("synth-bench-busy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let cone = dir.join("cone.obj");
    let polygon = dir.join("polygon.obj");
    std::fs::write(&cone, cone_obj(80_000)).expect("write cone");
    std::fs::write(&polygon, polygon_obj(2_000_000)).expect("write polygon");
    let options = LoadOptions {
        scale_from: ScaleFrom::File,
        catalog: CatalogChoice::Ignore,
        ..LoadOptions::default()
    };
    let mut group = c.benchmark_group("busy_vertices");
    group.sample_size(10);
    group.bench_function("cone, 80k triangles at the apex", |b| {
        b.iter(|| black_box(load_model(&cone, &options).expect("loads")))
    });
    group.bench_function("one polygon of 2M vertices", |b| {
        b.iter(|| black_box(load_model(&polygon, &options).expect("loads")))
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, real_models, procedural_files, busy_vertices);
criterion_main!(benches);
