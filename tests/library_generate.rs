//! `synth generate --models DIR`: real models render self-consistently at their catalog sizes,
//! the bad-model policy, weighted model sampling, determinism, resume and shards of library
//! runs, and the models a dataset ships.

use std::path::{Path, PathBuf};
use std::time::Duration;

use synth::dataset::manifest::Manifest;
use synth::dataset::read_annotations;
use synth::generate::{ModelSampler, WeightsError, draw_model_index};
use synth::mesh::library::{CatalogChoice, LoadOptions, ScaleFrom, load_model};
use synth::verify::check_sample;

use crate::util::{
    TempDir, TestCommand, assert_same_tree, copy_tree, stderr, synth, synth_ok, tree,
};

/// Pixel tolerance of the location-field round trip.
const LF_TOLERANCE_PX: f64 = 0.01;
/// Relative tolerance of depth against `(R X + t).z`.
const DEPTH_TOLERANCE_REL: f64 = 1e-5;
/// Corner projections are computed in f64 from the same numbers: only rounding remains.
const CORNER_TOLERANCE_PX: f64 = 1e-9;
/// Models must come out at their catalog sizes within 1%.
const CATALOG_SIZE_TOLERANCE_REL: f64 = 0.01;
/// An exported model reads back to the rendered mesh's box: OBJ coordinates are written in
/// the shortest form that reads back to the same f32, so only f32 rounding of the box remains.
const EXPORTED_DIMS_TOLERANCE_M: f64 = 1e-6;
/// Centimetres per metre.
const CM_PER_M: f64 = 100.0;
/// Binomial tolerance of the weighted-sampling test, in standard deviations.
const SAMPLING_TOLERANCE_SIGMAS: f64 = 4.0;

/// The real models shared with the project, or `None` (with a message) where they are absent.
fn shared_models() -> Option<PathBuf> {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/models"));
    if dir.join("catalog.json").is_file() {
        Some(dir)
    } else {
        eprintln!(
            "skipping: no real models at {} (the Sweet Home 3D set)",
            dir.display()
        );
        None
    }
}

fn bad_corpus() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/models/bad"
    ))
}

fn s(path: &Path) -> &str {
    path.to_str().expect("utf-8 path")
}

fn manifest(root: &Path) -> Manifest {
    serde_json::from_slice(&std::fs::read(root.join("manifest.json")).expect("manifest"))
        .expect("manifest json")
}

/// Catalog sizes (metres, x y z) by model path relative to the catalog.
fn catalog_sizes(models: &Path) -> Vec<(String, String, [f64; 3])> {
    let catalog: serde_json::Value =
        serde_json::from_slice(&std::fs::read(models.join("catalog.json")).expect("catalog"))
            .expect("catalog json");
    catalog["models"]
        .as_array()
        .expect("models")
        .iter()
        .map(|e| {
            let cm = |k: &str| e[k].as_f64().expect("size") / CM_PER_M;
            (
                e["path"].as_str().expect("path").to_owned(),
                e["category"].as_str().expect("category").to_owned(),
                [cm("width_cm"), cm("height_cm"), cm("depth_cm")],
            )
        })
        .collect()
}

/// A library of the two chairs `chair/` and `thonet/` with the shared catalog.
fn two_chairs(models: &Path, to: &Path) {
    for sub in ["chair", "thonet"] {
        copy_tree(&models.join(sub), &to.join(sub));
    }
    std::fs::copy(models.join("catalog.json"), to.join("catalog.json")).expect("copy catalog");
}

#[test]
fn real_models_render_self_consistently_at_catalog_size() {
    let Some(models) = shared_models() else {
        return;
    };
    let dir = TempDir::new("library-real");
    let sizes = catalog_sizes(&models);
    for category in ["chair", "table"] {
        let out = dir.path().join(category);
        synth_ok(&[
            "generate",
            "--quiet",
            "--category",
            category,
            "--models",
            s(&models),
            "--n",
            "9",
            "--size",
            "128x96",
            "--seed",
            "5",
            "--out",
            s(&out),
        ]);
        let manifest = manifest(&out);
        let library = manifest.library.as_ref().expect("library record");
        let expected: Vec<&(String, String, [f64; 3])> =
            sizes.iter().filter(|(_, c, _)| c == category).collect();
        assert_eq!(library.models.len(), expected.len(), "{category} models");
        assert!(!manifest.models.is_empty());
        for info in &manifest.models {
            assert_eq!(info.category.name(), category);
            let (_, _, size) = expected
                .iter()
                .find(|(path, _, _)| *path == info.source)
                .unwrap_or_else(|| panic!("{} is not a catalog {category}", info.source));
            for (axis, (got, want)) in info.dims.iter().zip(size).enumerate() {
                let rel = (got - want).abs() / want;
                assert!(
                    rel < CATALOG_SIZE_TOLERANCE_REL,
                    "{} axis {axis}: {got} m, catalog {want} m",
                    info.id
                );
            }
            assert!(
                !info.id.contains('/') && !info.id.contains(".."),
                "{}",
                info.id
            );
            // The shipped model reads back to the rendered mesh.
            let exported = load_model(
                &out.join(&info.file),
                &LoadOptions {
                    scale_from: ScaleFrom::File,
                    catalog: CatalogChoice::Ignore,
                    ..LoadOptions::default()
                },
            )
            .expect("exported model loads");
            let dims = exported.mesh.dims();
            for axis in 0..3 {
                assert!(
                    (dims[axis] - info.dims[axis]).abs() < EXPORTED_DIMS_TOLERANCE_M,
                    "{} exported axis {axis}: {} vs {}",
                    info.id,
                    dims[axis],
                    info.dims[axis]
                );
            }
            assert_eq!(exported.mesh.triangle_count(), info.triangles);
            assert_eq!(
                exported.report.textures_found.len(),
                info.textures.len(),
                "{}: textures written {:?}, read back {:?}",
                info.id,
                info.textures,
                exported.report.textures_found
            );
            assert!(exported.report.textures_missing.is_empty());
            for texture in &info.textures {
                image::open(out.join(texture)).expect("texture PNG decodes");
            }
        }
        if category == "chair" {
            assert!(
                manifest.models.iter().any(|m| !m.textures.is_empty()),
                "the textured chair ships its textures"
            );
        }

        let annotations = read_annotations(&out).expect("annotations");
        assert_eq!(annotations.len(), 9);
        for a in &annotations {
            let o = &a.objects[0];
            let info = manifest
                .models
                .iter()
                .find(|m| m.id == o.model.id)
                .expect("annotated model in the manifest");
            assert_eq!(o.model.source, info.source);
            assert_eq!(o.dims, info.dims);
            let c = check_sample(&out, a).expect("check");
            assert!(c.foreground_px > 0, "{category} {}: empty mask", a.image_id);
            assert!(
                c.lf_reprojection_max_px < LF_TOLERANCE_PX,
                "{category} {}: LF reprojection {} px",
                a.image_id,
                c.lf_reprojection_max_px
            );
            assert!(
                c.depth_max_rel < DEPTH_TOLERANCE_REL,
                "depth {}",
                c.depth_max_rel
            );
            assert!(
                c.corner_max_px < CORNER_TOLERANCE_PX,
                "corners {}",
                c.corner_max_px
            );
            assert!(c.corner_3d_max_m < 1e-12 && c.vector19_max < 1e-12);
            assert!(c.bbox_mismatches.is_empty() && c.count_mismatches.is_empty());
            assert_eq!(c.unknown_mask_px, 0);
        }

        // The exports that read models/ work on a library dataset.
        for format in ["coco", "pix3d", "bop", "nocs"] {
            synth_ok(&["export", format, s(&out), "--quiet"]);
        }
        assert!(out.join("bop/models/models_info.json").is_file());
    }
}

#[test]
fn bad_models_fail_by_default_and_are_skipped_on_request() {
    let Some(models) = shared_models() else {
        return;
    };
    let dir = TempDir::new("library-bad");
    let mixed = dir.path().join("mixed");
    two_chairs(&models, &mixed);
    let bad_names = [
        "obj-nan-vertex.obj",
        "gltf-node-cycle.gltf",
        "glb-truncated.glb",
    ];
    std::fs::create_dir_all(mixed.join("bad")).expect("mkdir");
    for name in bad_names {
        std::fs::copy(bad_corpus().join(name), mixed.join("bad").join(name)).expect("copy");
    }
    let common = [
        "--n",
        "3",
        "--size",
        "64x48",
        "--seed",
        "2",
        "--category",
        "chair",
    ];

    // Default policy: one line naming the first bad file (sorted), exit 2, nothing written.
    let out = dir.path().join("fail");
    let mut args = vec!["generate", "--models", s(&mixed), "--out", s(&out)];
    args.extend_from_slice(&common);
    let output = synth(&args);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    let err = stderr(&output);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("bad/glb-truncated.glb"), "{err}");
    assert!(
        !out.exists(),
        "a failed library run created {}",
        out.display()
    );

    // With --overwrite an existing dataset survives a bad library untouched.
    let kept = dir.path().join("kept");
    synth_ok(&[
        "generate",
        "--quiet",
        "--n",
        "2",
        "--size",
        "64x48",
        "--out",
        s(&kept),
    ]);
    let before = tree(&kept);
    let mut args = vec![
        "generate",
        "--models",
        s(&mixed),
        "--out",
        s(&kept),
        "--overwrite",
    ];
    args.extend_from_slice(&common);
    assert_eq!(synth(&args).status.code(), Some(2));
    assert!(
        before == tree(&kept),
        "a failed library run touched the old dataset"
    );

    // Skip: one line per bad file, counted by the summary line and the manifest.
    let out = dir.path().join("skip");
    let mut args = vec![
        "generate",
        "--models",
        s(&mixed),
        "--on-bad-model",
        "skip",
        "--out",
        s(&out),
    ];
    args.extend_from_slice(&common);
    let err = stderr(&synth_ok(&args));
    let skipped: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("synth: skipped bad model"))
        .collect();
    assert_eq!(skipped.len(), bad_names.len(), "{err}");
    for name in bad_names {
        assert!(skipped.iter().any(|l| l.contains(name)), "{name}: {err}");
    }
    assert!(
        err.contains("from 2 library models, 3 bad files skipped"),
        "{err}"
    );
    let m = manifest(&out);
    let library = m.library.expect("library");
    assert_eq!(library.skipped.len(), bad_names.len());
    assert_eq!(library.models.len(), 2);
    assert_eq!(read_annotations(&out).expect("annotations").len(), 3);

    // Bad files only: an error under both policies, nothing written.
    let only_bad = dir.path().join("only-bad");
    copy_tree(&bad_corpus(), &only_bad);
    for policy in ["fail", "skip"] {
        let out = dir.path().join(format!("only-bad-{policy}"));
        let output = synth(&[
            "generate",
            "--models",
            s(&only_bad),
            "--on-bad-model",
            policy,
            "--out",
            s(&out),
        ]);
        assert_eq!(output.status.code(), Some(2), "{policy}");
        let err = stderr(&output);
        assert!(!out.exists(), "{policy}: wrote {}", out.display());
        if policy == "skip" {
            assert!(err.contains("no usable chair model"), "{err}");
        } else {
            assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        }
    }
    // An empty directory too.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    let output = synth(&["generate", "--models", s(&empty), "--out", s(&out)]);
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).contains("no usable"), "{}", stderr(&output));
}

#[test]
fn weighted_draws_follow_the_weights() {
    let weights = |w: &[f64]| -> Vec<(String, f64)> {
        w.iter()
            .enumerate()
            .map(|(k, &w)| (format!("model-{k}"), w))
            .collect()
    };
    // 3:1 over two models: the frequency of the first is binomial(n, 3/4).
    let sampler = ModelSampler::weighted(&weights(&[3.0, 1.0]), "test").expect("valid");
    let draws: u64 = 400;
    let first = (0..draws)
        .filter(|&i| draw_model_index(&sampler, 17, 5, i) == 0)
        .count() as f64;
    let p = 0.75;
    let sigma = (p * (1.0 - p) / draws as f64).sqrt();
    let frequency = first / draws as f64;
    assert!(
        (frequency - p).abs() < SAMPLING_TOLERANCE_SIGMAS * sigma,
        "frequency {frequency}, expected {p} +- {}",
        SAMPLING_TOLERANCE_SIGMAS * sigma
    );
    // The draw is a function of (seed, i).
    for i in 0..50 {
        assert_eq!(
            draw_model_index(&sampler, 17, 5, i),
            draw_model_index(&sampler, 17, 5, i)
        );
    }
    // A zero weight is never drawn.
    let sampler = ModelSampler::weighted(&weights(&[3.0, 0.0, 1.0]), "test").expect("valid");
    assert!((0..draws).all(|i| draw_model_index(&sampler, 3, 5, i) != 1));
    // Invalid weights are rejected.
    for bad in [&[1.0, -0.5][..], &[f64::NAN, 1.0], &[0.0, 0.0]] {
        assert!(matches!(
            ModelSampler::weighted(&weights(bad), "test"),
            Err(WeightsError::InvalidWeight { .. } | WeightsError::AllWeightsZero { .. })
        ));
    }
}

#[test]
fn weights_files_steer_and_are_checked() {
    let Some(models) = shared_models() else {
        return;
    };
    let dir = TempDir::new("library-weights");
    let lib = dir.path().join("lib");
    two_chairs(&models, &lib);
    let weights = dir.path().join("weights.txt");
    let generate = |text: &str, out: &Path| {
        std::fs::write(&weights, text).expect("write weights");
        synth(&[
            "generate",
            "--quiet",
            "--models",
            s(&lib),
            "--model-weights",
            s(&weights),
            "--n",
            "8",
            "--size",
            "48x40",
            "--out",
            s(out),
        ])
    };
    // A zero weight is never drawn, end to end.
    let out = dir.path().join("zero");
    let output = generate(
        "# weights\nchair/chair.obj 0\nthonet/thonet.obj 2.5\n",
        &out,
    );
    assert!(output.status.success(), "{}", stderr(&output));
    for a in read_annotations(&out).expect("annotations") {
        assert_eq!(a.objects[0].model.source, "thonet/thonet.obj");
    }
    let recorded = manifest(&out).library.expect("library");
    assert_eq!(recorded.models[0].weight, 0.0);
    assert_eq!(recorded.models[1].weight, 2.5);

    for (text, expect) in [
        ("chair/chair.obj -1\n", "weights.txt:1"),
        (
            "chair/chair.obj 1\nthonet/thonet.obj NaN\n",
            "weights.txt:2",
        ),
        (
            "chair/chair.obj 0\nthonet/thonet.obj 0\n",
            "every model's weight is zero",
        ),
        (
            "chair/nothing.obj 1\n",
            "no model file \"chair/nothing.obj\"",
        ),
        ("chair/chair.obj\n", "expected `ID WEIGHT`"),
    ] {
        let out = dir.path().join("rejected");
        let output = generate(text, &out);
        assert_eq!(output.status.code(), Some(2), "{text}");
        let err = stderr(&output);
        assert!(err.contains(expect), "{text}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(!out.exists());
    }
}

fn library_run(lib: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = [
        "generate",
        "--quiet",
        "--models",
        s(lib),
        "--n",
        "8",
        "--size",
        "64x48",
        "--seed",
        "9",
        "--out",
        s(out),
    ]
    .iter()
    .map(|a| (*a).to_owned())
    .collect();
    args.extend(extra.iter().map(|a| (*a).to_owned()));
    args
}

#[test]
fn library_runs_are_deterministic_resumable_and_shardable() {
    let Some(models) = shared_models() else {
        return;
    };
    let dir = TempDir::new("library-determinism");
    let lib = dir.path().join("lib");
    two_chairs(&models, &lib);
    let run = |out: &Path, extra: &[&str]| {
        let args = library_run(&lib, out, extra);
        synth_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    };
    let full = dir.path().join("full");
    run(&full, &[]);
    // Same bytes again, with one encoder, and with a cache too small to keep any model (the
    // library is then read again from its files on every draw).
    let again = dir.path().join("again");
    run(&again, &["--threads", "1", "--model-cache-mb", "0"]);
    assert_same_tree(&full, &again);

    // Shards merge into the single run's bytes.
    let mut shard_dirs = Vec::new();
    for k in 0..2 {
        let out = dir.path().join(format!("shard{k}"));
        run(&out, &["--shard", &format!("{k}/2")]);
        shard_dirs.push(out);
    }
    let merged = dir.path().join("merged");
    synth_ok(&[
        "merge",
        "--quiet",
        "--out",
        s(&merged),
        s(&shard_dirs[0]),
        s(&shard_dirs[1]),
    ]);
    assert_same_tree(&full, &merged);

    // Killed runs resume into the uninterrupted bytes.
    for (k, delay_ms) in [300u64, 900, 1100].into_iter().enumerate() {
        let out = dir.path().join(format!("killed{k}"));
        let args = library_run(&lib, &out, &[]);
        let mut child =
            TestCommand::new(&args.iter().map(String::as_str).collect::<Vec<_>>()).spawn();
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill();
        let _ = child.wait();
        if out.join("manifest.json").exists() {
            synth_ok(&["generate", "--quiet", "--resume", "--out", s(&out)]);
        } else {
            let args = library_run(&lib, &out, &["--overwrite"]);
            synth_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
        }
        assert_same_tree(&full, &out);
    }

    // A changed library is refused on resume, naming the model.
    let catalog = lib.join("catalog.json");
    let text = std::fs::read_to_string(&catalog).expect("catalog");
    std::fs::write(
        &catalog,
        text.replace("\"width_cm\": 54.7", "\"width_cm\": 60.0"),
    )
    .expect("write catalog");
    let output = synth(&["generate", "--resume", "--out", s(&full)]);
    assert_eq!(output.status.code(), Some(2));
    let err = stderr(&output);
    assert!(
        err.contains("changed since the run began") && err.contains("thonet/thonet.obj"),
        "{err}"
    );
    // Loader flags cannot be changed on resume.
    let output = synth(&["generate", "--resume", "--out", s(&full), "--up", "+z"]);
    assert_eq!(output.status.code(), Some(2));
}
