//! Byte identity of every output synth writes, against checksums recorded in
//! `tests/golden/outputs.txt`.
//!
//! One small run of each kind (every category, a multi-object scene, a randomised scene with photo
//! backgrounds, a real-model library when `../shared/models` exists), every export, the preview,
//! `synth check --json`, `synth simulate`, `synth ablate focal`, `synth solve` / `synth eval` and
//! `synth models export`. A change that is meant to alter bytes re-records the file with
//! `SYNTH_GOLDEN_RECORD=1 cargo test --test integration golden::` and says why in its commit.
//!
//! Rendered bytes depend on the rasteriser, so the comparison runs where the recorded adapter
//! (Mesa's llvmpipe, the CI machine's) renders; elsewhere the test says so and returns.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::util::{TempDir, copy_tree, synth_ok, tree};

/// The recorded checksums, one `HASH PATH` line per output file after an `adapter:` line.
const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/outputs.txt");
const RECORD_VAR: &str = "SYNTH_GOLDEN_RECORD";
/// Stands for the run's temporary root in every output, so absolute paths do not count.
const ROOT_PLACEHOLDER: &[u8] = b"<ROOT>";
const SIZE: &str = "96x72";
const SEED: &str = "5";
const N: &str = "3";

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn s(path: &Path) -> &str {
    path.to_str().expect("utf-8 path")
}

/// Runs synth, asserting success; returns stdout.
fn run(args: &[&str]) -> Vec<u8> {
    synth_ok(args).stdout
}

fn generate(out: &Path, extra: &[&str]) {
    let mut args = vec![
        "generate",
        "--out",
        s(out),
        "--quiet",
        "--size",
        SIZE,
        "--seed",
        SEED,
        "--n",
        N,
    ];
    args.extend_from_slice(extra);
    run(&args);
}

/// FNV-1a, 64 bits: enough to notice a changed byte; not a security hash.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |hash, &b| {
        (hash ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn replace_all(bytes: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i..].starts_with(from) {
            out.extend_from_slice(to);
            i += from.len();
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    out
}

/// A small photo for `--backgrounds`, made here so that its bytes depend on nothing else.
fn write_photo(path: &Path) {
    let photo = image::RgbImage::from_fn(64, 48, |x, y| {
        image::Rgb([(x * 4) as u8, (y * 5) as u8, ((x + y) * 2) as u8])
    });
    photo.save(path).expect("write photo");
}

/// Predictions for `synth solve`: the dataset's own location fields with a focal length 10%
/// high, and its box corners, for every visible object.
fn write_predictions(dataset: &Path, dataset_name: &str, path: &Path) {
    let text = std::fs::read_to_string(dataset.join("annotations.jsonl")).expect("annotations");
    let mut lines = String::new();
    for line in text.lines() {
        let image: serde_json::Value = serde_json::from_str(line).expect("annotation line");
        let objects: Vec<serde_json::Value> = image["objects"]
            .as_array()
            .expect("objects")
            .iter()
            .filter(|object| !object["bbox_visible"].is_null())
            .map(|object| {
                if object["instance_id"] == 1 {
                    serde_json::json!({
                        "instance_id": object["instance_id"],
                        "bbox": object["bbox_visible"],
                        "location_field": {
                            "exr": format!("{dataset_name}/{}", image["lf"].as_str().expect("lf")),
                            "mask": format!("{dataset_name}/{}", image["mask"].as_str().expect("mask")),
                        },
                    })
                } else {
                    serde_json::json!({
                        "instance_id": object["instance_id"],
                        "bbox": object["bbox_visible"],
                        "vector19": object["vector19"],
                    })
                }
            })
            .collect();
        let record = serde_json::json!({
            "image_id": image["image_id"],
            "width": image["width"],
            "height": image["height"],
            "f_px": image["f_px"].as_f64().expect("f_px") * 1.1,
            "objects": objects,
        });
        lines.push_str(&record.to_string());
        lines.push('\n');
    }
    std::fs::write(path, lines).expect("write predictions");
}

/// Runs every kind of output into `root`; stdout of the reporting commands goes into files.
fn run_everything(root: &Path) {
    for category in ["chair", "table", "sofa", "bed", "car"] {
        generate(&root.join(category), &["--category", category]);
    }
    generate(
        &root.join("multi"),
        &["--scene", s(&repo("scenes/multi.toml"))],
    );
    for preset in ["indoor", "street"] {
        generate(
            &root.join(preset),
            &["--scene", s(&repo(&format!("scenes/{preset}.toml")))],
        );
    }
    let photos = root.join("photos");
    std::fs::create_dir_all(&photos).expect("mkdir photos");
    write_photo(&photos.join("a.png"));
    generate(
        &root.join("pretrain"),
        &[
            "--scene",
            s(&repo("scenes/pretrain.toml")),
            "--backgrounds",
            s(&photos),
        ],
    );
    let shared = repo("../shared/models");
    if shared.join("catalog.json").is_file() {
        let lib = root.join("lib");
        for sub in ["chair", "thonet"] {
            copy_tree(&shared.join(sub), &lib.join(sub));
        }
        std::fs::copy(shared.join("catalog.json"), lib.join("catalog.json")).expect("catalog");
        generate(
            &root.join("library"),
            &["--category", "chair", "--models", s(&lib)],
        );
    }

    let x = root.join("x");
    std::fs::create_dir_all(&x).expect("mkdir x");
    for name in ["chair", "multi"] {
        let dataset = root.join(name);
        for format in ["coco", "pix3d"] {
            let out = x.join(format!("{format}-{name}.json"));
            // pix3d writes pix3d_meshrcnn.json beside --out: the second dataset's replaces the
            // first's.
            run(&[
                "export",
                format,
                s(&dataset),
                "--out",
                s(&out),
                "--quiet",
                "--overwrite",
            ]);
        }
        for format in ["bop", "nocs"] {
            let out = x.join(format!("{format}-{name}"));
            run(&["export", format, s(&dataset), "--out", s(&out), "--quiet"]);
        }
        let check = x.join(format!("check-{name}.json"));
        run(&["check", s(&dataset), "--json", s(&check), "--quiet"]);
    }
    run(&[
        "preview",
        s(&root.join("chair")),
        "--out",
        s(&x.join("preview.png")),
    ]);
    let table = run(&[
        "simulate",
        s(&root.join("chair")),
        "--noise",
        "pix3d",
        "--json",
        s(&x.join("simulate.json")),
        "--csv",
        s(&x.join("simulate.csv")),
    ]);
    std::fs::write(x.join("simulate.txt"), table).expect("write");
    let report = run(&[
        "ablate",
        "focal",
        s(&root.join("chair")),
        "--noise",
        "pix3d",
        "--out",
        s(&x.join("ablate")),
        "--curve-steps",
        "5",
    ]);
    std::fs::write(x.join("ablate.txt"), report).expect("write");

    let predictions = root.join("predictions.jsonl");
    write_predictions(&root.join("multi"), "multi", &predictions);
    let solved = root.join("solved.jsonl");
    run(&["solve", "--pred", s(&predictions), "--out", s(&solved)]);
    let table = run(&[
        "eval",
        "--gt",
        s(&root.join("multi")),
        "--pred",
        s(&solved),
        "--json",
        s(&x.join("eval.json")),
        "--csv",
        s(&x.join("eval.csv")),
    ]);
    std::fs::write(x.join("eval.txt"), table).expect("write");

    for format in ["obj", "glb"] {
        let out = x.join(format!("models-{format}"));
        run(&[
            "models",
            "export",
            "--category",
            "chair",
            "--n",
            "2",
            "--seed",
            SEED,
            "--out",
            s(&out),
            "--format",
            format,
        ]);
    }
}

/// The adapter a dataset was rendered with, from its manifest.
fn adapter(dataset: &Path) -> String {
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dataset.join("manifest.json")).expect("manifest"))
            .expect("manifest json");
    manifest["adapter"].as_str().expect("adapter").to_owned()
}

fn checksums(root: &Path) -> BTreeMap<String, u64> {
    let root_bytes = s(root).as_bytes().to_vec();
    tree(root)
        .into_iter()
        .map(|(rel, bytes)| {
            let normalised = replace_all(&bytes, &root_bytes, ROOT_PLACEHOLDER);
            (rel, fnv1a(&normalised))
        })
        .collect()
}

fn parse_golden(text: &str) -> (String, BTreeMap<String, u64>) {
    let mut lines = text.lines();
    let adapter = lines
        .next()
        .and_then(|line| line.strip_prefix("adapter: "))
        .expect("golden file starts with an adapter line")
        .to_owned();
    let sums = lines
        .filter(|line| !line.is_empty())
        .map(|line| {
            let (hash, rel) = line.split_once(' ').expect("HASH PATH");
            let hash = u64::from_str_radix(hash, 16).expect("hex hash");
            (rel.to_owned(), hash)
        })
        .collect();
    (adapter, sums)
}

#[test]
fn every_output_keeps_its_recorded_bytes() {
    let dir = TempDir::new("golden");
    run_everything(dir.path());
    let rendered_with = adapter(&dir.path().join("chair"));
    let actual = checksums(dir.path());

    if std::env::var_os(RECORD_VAR).is_some() {
        let mut text = format!("adapter: {rendered_with}\n");
        for (rel, hash) in &actual {
            text.push_str(&format!("{hash:016x} {rel}\n"));
        }
        std::fs::create_dir_all(repo("tests/golden")).expect("mkdir golden");
        std::fs::write(GOLDEN, text).expect("write golden");
        eprintln!("recorded {} checksums in {GOLDEN}", actual.len());
        return;
    }

    let text = std::fs::read_to_string(GOLDEN)
        .unwrap_or_else(|e| panic!("{GOLDEN}: {e}; record it with {RECORD_VAR}=1"));
    let (recorded_with, expected) = parse_golden(&text);
    if rendered_with != recorded_with {
        eprintln!(
            "skipping the byte comparison: rendered with {rendered_with:?}, recorded with \
             {recorded_with:?}"
        );
        return;
    }
    let library_ran = actual.keys().any(|rel| rel.starts_with("library/"));
    let mut problems = Vec::new();
    for (rel, hash) in &expected {
        if rel.starts_with("library/") && !library_ran {
            continue;
        }
        match actual.get(rel) {
            None => problems.push(format!("missing: {rel}")),
            Some(h) if h != hash => problems.push(format!("changed: {rel}")),
            Some(_) => {}
        }
    }
    for rel in actual.keys() {
        if !expected.contains_key(rel) {
            problems.push(format!("new: {rel}"));
        }
    }
    assert!(
        problems.is_empty(),
        "{} of {} outputs differ from {GOLDEN}:\n{}",
        problems.len(),
        expected.len(),
        problems.join("\n")
    );
}
