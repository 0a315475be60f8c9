//! Distractors from the user's model files (`distractors.files`, `--distractor-models DIR`):
//! annotated with their relative paths at the files' own size, standing on the floor apart
//! from the targets and each other, their pixels in the mask
//! under their own ids, hiding the targets they stand in front of; the same bytes on 1 and 2
//! threads and after a resume; the folder recorded in the manifest, a changed or moved
//! folder refused on resume and by `synth scene export`; bad folders and files refused
//! before anything is written.

use std::path::{Path, PathBuf};

use std::sync::{Arc, Mutex};

use synth::dataset::Dataset;
use synth::generate::{
    DistractorFiles, GenerateConfig, GenerateError, Sample, SampleGenerator, SampleSink,
};

use nalgebra::{Matrix3, Vector3};

use crate::distractors::{
    MIN_SEPARATION_M, POSE_TOLERANCE_M, distractor_box, floor_of, target_box,
};
use crate::util::{
    TempDir, assert_same_tree, generate, interrupt_after, recorded_file_set, stderr, synth,
    synth_ok, tree,
};

/// OBJ coordinates are written with 6 decimals and stored as f32, metres.
const DIMS_TOLERANCE_M: f64 = 1e-5;

const TARGETS: &str = "[objects]\ncategory = \"chair\"\nmin = 1\nmax = 1\n\
     [pose]\nelevation_deg = [5.0, 25.0]\n";

/// Three distractors per image, all from files, all in front of the targets.
const FILE_DISTRACTORS: &str = "[distractors]\nmin = 3\nmax = 3\nprocedural = 0.0\n\
     primitives = 0.0\nfiles = 1.0\nin_front_probability = 1.0\n";

/// The two distractor model files: relative path and box size (x, y, z), metres.
const FILES: [(&str, [f64; 3]); 2] = [
    ("crate.obj", [0.5, 0.4, 0.35]),
    ("shelf/post.obj", [0.2, 0.9, 0.25]),
];

/// An OBJ box of `dims` metres with its corner at `offset` (outward-facing triangles).
fn box_obj(dims: [f64; 3], offset: [f64; 3]) -> String {
    let mut text = String::from("# a box\n");
    for k in 0..8 {
        let corner: Vec<String> = (0..3)
            .map(|axis| {
                let on = k & (1 << axis) != 0;
                format!("{:.6}", offset[axis] + if on { dims[axis] } else { 0.0 })
            })
            .collect();
        text.push_str(&format!("v {}\n", corner.join(" ")));
    }
    for [a, b, c, d] in [
        [4, 5, 7, 6],
        [0, 2, 3, 1],
        [1, 3, 7, 5],
        [0, 4, 6, 2],
        [2, 6, 7, 3],
        [0, 1, 5, 4],
    ] {
        text.push_str(&format!("f {} {} {}\n", a + 1, b + 1, c + 1));
        text.push_str(&format!("f {} {} {}\n", a + 1, c + 1, d + 1));
    }
    text
}

/// A folder holding [`FILES`], each box off the origin (the loader centres it).
fn write_models(dir: &Path) -> PathBuf {
    let models = dir.join("clutter");
    std::fs::create_dir_all(models.join("shelf")).expect("mkdir");
    for (k, (path, dims)) in FILES.iter().enumerate() {
        let offset = [1.0 + k as f64, 0.25, -2.0];
        std::fs::write(models.join(path), box_obj(*dims, offset)).expect("write obj");
    }
    models
}

fn write_scene(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write scene");
    path.to_str().expect("utf-8").to_owned()
}

fn utf8(path: &Path) -> &str {
    path.to_str().expect("utf-8")
}

/// Keeps each sample's annotation line and mask.
struct Keep(Mutex<Vec<(String, Vec<u32>)>>);

impl SampleSink for Keep {
    type Receipt = ();
    fn sample(&self, sample: Sample<'_>) -> Result<(), GenerateError> {
        let line = serde_json::to_string(&sample.annotation).expect("json");
        let mut kept = self.0.lock().expect("not poisoned");
        kept.push((line, sample.instance_ids.to_vec()));
        Ok(())
    }
}

#[test]
fn file_distractors_are_annotated_masked_occlude_and_are_deterministic() {
    let dir = TempDir::new("file-distractors");
    let models = write_models(dir.path());
    let plain = write_scene(dir.path(), "plain.toml", TARGETS);
    let with = write_scene(
        dir.path(),
        "with.toml",
        &format!("{TARGETS}{FILE_DISTRACTORS}"),
    );
    let common = ["--n", "6", "--size", "128x96", "--seed", "5"];
    let plain_out = dir.path().join("plain");
    generate(
        &plain_out,
        &[&["--scene", plain.as_str()][..], &common].concat(),
    );
    let run = |name: &str, threads: &str| {
        let out = dir.path().join(name);
        let args = [
            "--scene",
            with.as_str(),
            "--distractor-models",
            utf8(&models),
            "--threads",
            threads,
        ];
        generate(&out, &[&args[..], &common].concat());
        out
    };
    let one = run("one", "1");
    let two = run("two", "2");
    assert_same_tree(&one, &two);

    let (a, b) = (
        Dataset::open(&plain_out).expect("open"),
        Dataset::open(&one).expect("open"),
    );
    let (recorded, files) = recorded_file_set(&one, "distractor_files");
    assert_eq!(files, ["crate.obj", "shelf/post.obj"], "{recorded}");
    assert_eq!(recorded["dir"].as_str(), Some(utf8(&models)));

    let mut seen = std::collections::BTreeSet::new();
    let (mut hidden_px, mut visible_distractors) = (0u64, 0);
    for (alone, cluttered) in a.images().iter().zip(b.images()) {
        assert!(!cluttered.distractors.is_empty(), "distractors placed");
        let (mask_a, mask_b) = (
            a.mask(alone).expect("mask"),
            b.mask(cluttered).expect("mask"),
        );
        let (up, floor) = floor_of(cluttered);
        let mut boxes: Vec<_> = cluttered.objects.iter().map(target_box).collect();
        for (k, d) in cluttered.distractors.iter().enumerate() {
            assert_eq!((d.kind.as_str(), d.model.source.as_str()), ("file", "file"));
            let d_up: Vector3<f64> = Matrix3::from_fn(|r, c| d.rotation[r][c]).column(1).into();
            assert!((d_up - up).norm() < POSE_TOLERANCE_M, "upright");
            let base = up.dot(&Vector3::from(d.t)) - d.dims[1] / 2.0;
            assert!(
                (base - floor).abs() < POSE_TOLERANCE_M,
                "on the floor: {base} {floor}"
            );
            let own = distractor_box(d);
            for other in &boxes {
                let gap = own.separation(other);
                assert!(
                    gap >= MIN_SEPARATION_M,
                    "{}: {gap} m from another box",
                    d.model.id
                );
            }
            boxes.push(own);
            assert!(d.distractor && d.category.is_none() && d.shape.is_none());
            assert_eq!(d.instance_id as usize, cluttered.objects.len() + k + 1);
            let (_, dims) = FILES
                .iter()
                .find(|(path, _)| *path == d.model.id)
                .unwrap_or_else(|| panic!("model id {} is not a file's path", d.model.id));
            for axis in 0..3 {
                assert!(
                    (d.dims[axis] - dims[axis]).abs() < DIMS_TOLERANCE_M,
                    "{}: dims {:?}, the file's {dims:?} (its units are metres)",
                    d.model.id,
                    d.dims
                );
            }
            seen.insert(d.model.id.clone());
            let in_mask = mask_b.ids.iter().filter(|&&v| v == d.instance_id).count() as u64;
            assert_eq!(d.px_count_visib, in_mask, "{}: mask pixels", d.model.id);
            if in_mask > 0 {
                visible_distractors += 1;
            }
        }
        let distractor_ids: Vec<u32> = cluttered
            .distractors
            .iter()
            .map(|d| d.instance_id)
            .collect();
        for (o, p) in alone.objects.iter().zip(&cluttered.objects) {
            assert_eq!((o.rotation, o.t), (p.rotation, p.t), "targets unchanged");
            assert_eq!(o.px_count_all, p.px_count_all);
            let id = o.instance_id;
            for (&x, &y) in mask_a.ids.iter().zip(&mask_b.ids) {
                if x == id && y != id {
                    assert!(distractor_ids.contains(&y), "a target pixel lost to {y}");
                    hidden_px += 1;
                }
            }
            let visible = mask_b.ids.iter().filter(|&&v| v == id).count() as u64;
            assert_eq!(p.px_count_visib, visible);
            let expected = visible as f64 / p.px_count_all.max(1) as f64;
            assert!((p.visib_fract - expected).abs() < 1e-12);
            assert!(p.visib_fract <= o.visib_fract);
        }
    }
    assert_eq!(seen.len(), FILES.len(), "both files drawn: {seen:?}");
    assert!(visible_distractors >= 6, "{visible_distractors} visible");
    assert!(
        hidden_px > 100,
        "file distractors hide targets: {hidden_px} px"
    );
    let check = synth(&["check", utf8(&one)]);
    assert!(
        check.status.success(),
        "synth check: {}{}",
        String::from_utf8_lossy(&check.stdout),
        stderr(&check)
    );

    // On demand, in another order: the run's samples.
    let mut config = GenerateConfig::from_manifest(b.manifest(), &one).expect("config");
    config.distractor_files = Some(Arc::new(DistractorFiles::open(&models).expect("open")));
    let mut generator = SampleGenerator::new(config).expect("generator");
    let sink = Keep(Mutex::new(Vec::new()));
    for image_id in [4, 1] {
        generator.sample(image_id, &sink).expect("sample");
    }
    let lines: Vec<String> = std::fs::read_to_string(one.join("annotations.jsonl"))
        .expect("annotations")
        .lines()
        .map(str::to_owned)
        .collect();
    let kept = sink.0.into_inner().expect("not poisoned");
    for ((line, ids), image_id) in kept.iter().zip([4usize, 1]) {
        assert_eq!(
            *line, lines[image_id],
            "image {image_id}: on-demand annotation"
        );
        let mask = b.mask(&b.images()[image_id]).expect("mask");
        assert!(*ids == mask.ids, "image {image_id}: on-demand mask");
    }
}

#[test]
fn a_resume_or_scene_export_needs_the_same_distractor_files() {
    let dir = TempDir::new("file-distractors-resume");
    let models = write_models(dir.path());
    let scene = write_scene(
        dir.path(),
        "scene.toml",
        &format!("{TARGETS}{FILE_DISTRACTORS}"),
    );
    let run = |name: &str| {
        let out = dir.path().join(name);
        let args = [
            "--scene",
            scene.as_str(),
            "--distractor-models",
            utf8(&models),
        ];
        generate(
            &out,
            &[&args[..], &["--n", "4", "--size", "64x48"]].concat(),
        );
        out
    };
    let full = run("full");
    let resume = |out: &Path, extra: &[&str]| {
        let mut args = vec!["generate", "--quiet", "--resume", "--out", utf8(out)];
        args.extend_from_slice(extra);
        synth(&args)
    };
    let part = run("part");
    interrupt_after(&part, 1);
    let output = resume(&part, &[]);
    assert!(output.status.success(), "resume: {}", stderr(&output));
    assert!(tree(&part) == tree(&full), "the resumed run differs");

    let export = |extra: &[&str]| {
        let glb = dir.path().join("scene.glb");
        let mut args = vec![
            "scene",
            "export",
            utf8(&full),
            "--image",
            "0",
            "--out",
            utf8(&glb),
            "--overwrite",
            "--quiet",
        ];
        args.extend_from_slice(extra);
        synth(&args)
    };
    let output = export(&[]);
    assert!(output.status.success(), "scene export: {}", stderr(&output));
    let glb = std::fs::read(dir.path().join("scene.glb")).expect("glb");
    let text = String::from_utf8_lossy(&glb);
    assert!(
        text.contains("\"kind\":\"file\"")
            && (text.contains("crate.obj") || text.contains("shelf/post.obj")),
        "the glTF names the file distractors"
    );

    // Moved: refused without --distractor-models, naming the recorded folder.
    interrupt_after(&part, 2);
    let moved = dir.path().join("moved");
    std::fs::rename(&models, &moved).expect("move the models");
    for output in [resume(&part, &[]), export(&[])] {
        assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
        let err = stderr(&output);
        assert!(
            err.contains("pass --distractor-models DIR if they moved")
                && err.contains(utf8(&models)),
            "{err}"
        );
    }
    let output = export(&["--distractor-models", utf8(&moved)]);
    assert!(output.status.success(), "{}", stderr(&output));
    let output = resume(&part, &["--distractor-models", utf8(&moved)]);
    assert!(output.status.success(), "{}", stderr(&output));
    let samples = |root: &Path| -> Vec<(String, Vec<u8>)> {
        tree(root)
            .into_iter()
            .filter(|(p, _)| p != "manifest.json")
            .collect()
    };
    assert!(samples(&part) == samples(&full), "resumed from moved files");

    // Changed: another file in the folder.
    interrupt_after(&part, 2);
    std::fs::write(moved.join("extra.obj"), box_obj([0.3, 0.3, 0.3], [0.0; 3])).expect("obj");
    let before = tree(&part);
    let output = resume(&part, &["--distractor-models", utf8(&moved)]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    let err = stderr(&output);
    assert!(
        err.contains("distractor model files changed since the run began")
            && err.contains("extra.obj is new"),
        "{err}"
    );
    assert!(
        tree(&part) == before,
        "a refused resume changed the dataset"
    );
}

#[test]
fn bad_distractor_folders_and_files_are_refused_before_anything_is_written() {
    let dir = TempDir::new("file-distractors-bad");
    let models = write_models(dir.path());
    let with = write_scene(
        dir.path(),
        "with.toml",
        &format!("{TARGETS}{FILE_DISTRACTORS}"),
    );
    let without = write_scene(
        dir.path(),
        "without.toml",
        &format!("{TARGETS}[distractors]\nmax = 2\n"),
    );
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(empty.join("sub")).expect("mkdir");
    std::fs::write(empty.join("sub/notes.txt"), "no models").expect("write");
    let broken = dir.path().join("broken");
    std::fs::create_dir_all(&broken).expect("mkdir");
    std::fs::write(broken.join("a.obj"), box_obj([0.3, 0.3, 0.3], [0.0; 3])).expect("obj");
    std::fs::write(broken.join("b.obj"), "v 0 0 0\nv 1 0 0\nf 1 2 9\n").expect("obj");
    let out = dir.path().join("out");
    for (args, needle) in [
        (
            vec!["--scene", with.as_str()],
            "distractors.files > 0 needs a folder of distractor models".to_owned(),
        ),
        (
            vec![
                "--scene",
                without.as_str(),
                "--distractor-models",
                utf8(&models),
            ],
            "the scene draws no distractors from files".to_owned(),
        ),
        (
            vec![
                "--scene",
                with.as_str(),
                "--distractor-models",
                utf8(&empty),
            ],
            format!("{}: no distractor model file", empty.display()),
        ),
        (
            vec![
                "--scene",
                with.as_str(),
                "--distractor-models",
                utf8(&broken),
            ],
            "b.obj".to_owned(),
        ),
        (
            vec![
                "--scene",
                with.as_str(),
                "--distractor-models",
                utf8(&dir.path().join("absent")),
            ],
            "absent".to_owned(),
        ),
    ] {
        let mut all = vec![
            "generate",
            "--n",
            "1",
            "--size",
            "32x24",
            "--out",
            utf8(&out),
        ];
        all.extend(args.iter().copied());
        let output = synth(&all);
        let err = stderr(&output);
        assert_eq!(output.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(&needle), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
        assert!(!out.exists(), "{args:?}: the output was created");
    }
}

/// The real models shared with the project, or `None` (with a message) where they are absent.
fn shared_models() -> Option<PathBuf> {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/models"));
    if dir.join("catalog.json").is_file() {
        Some(dir)
    } else {
        eprintln!("skipping: no real models at {}", dir.display());
        None
    }
}

#[test]
fn real_models_as_distractors_take_the_catalog_size_and_shards_merge_into_the_run() {
    let Some(models) = shared_models() else {
        return;
    };
    // The catalog's sizes, centimetres along x (width), y (height), z (depth), by path.
    let catalog: serde_json::Value =
        serde_json::from_slice(&std::fs::read(models.join("catalog.json")).expect("catalog"))
            .expect("json");
    let size_m = |path: &str| -> Option<[f64; 3]> {
        let entry = catalog["models"]
            .as_array()?
            .iter()
            .find(|m| m["path"].as_str() == Some(path))?;
        let cm = |key: &str| entry[key].as_f64().map(|v| v / 100.0);
        Some([cm("width_cm")?, cm("height_cm")?, cm("depth_cm")?])
    };
    let dir = TempDir::new("file-distractors-real");
    let scene = write_scene(
        dir.path(),
        "scene.toml",
        &format!(
            "{TARGETS}[distractors]\nmin = 3\nmax = 3\nprocedural = 0.0\nprimitives = 0.0\n\
             files = 1.0\n"
        ),
    );
    let run = |out: &Path, extra: &[&str]| {
        let args = [
            "--scene",
            scene.as_str(),
            "--distractor-models",
            utf8(&models),
            "--n",
            "6",
            "--size",
            "64x48",
        ];
        generate(out, &[&args[..], extra].concat());
    };
    let full = dir.path().join("full");
    run(&full, &[]);
    let dataset = Dataset::open(&full).expect("open");
    let mut distractors = 0;
    for image in dataset.images() {
        for d in &image.distractors {
            distractors += 1;
            let size = size_m(&d.model.id)
                .unwrap_or_else(|| panic!("{} is not in the catalog", d.model.id));
            for axis in 0..3 {
                assert!(
                    (d.dims[axis] - size[axis]).abs() < DIMS_TOLERANCE_M,
                    "{}: dims {:?}, the catalog's {size:?}",
                    d.model.id,
                    d.dims
                );
            }
        }
    }
    assert!(distractors >= 9, "{distractors} distractors in 6 images");
    let mut shards = Vec::new();
    for k in 0..2 {
        let out = dir.path().join(format!("shard{k}"));
        run(&out, &["--shard", &format!("{k}/2"), "--threads", "1"]);
        shards.push(out);
    }
    let merged = dir.path().join("merged");
    synth_ok(&[
        "merge",
        "--quiet",
        "--out",
        utf8(&merged),
        utf8(&shards[0]),
        utf8(&shards[1]),
    ]);
    assert_same_tree(&full, &merged);
}
