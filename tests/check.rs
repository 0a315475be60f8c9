//! `synth check` on a generated dataset and on corrupted copies of it: the clean dataset
//! passes (exit 0), and a moved corner, a shifted mask, an altered R and an altered f are each
//! reported (exit 1) with the sample and the check that caught them.

use std::fs;
use std::path::Path;

use serde_json::Value;

use synth::check::{CheckOptions, check_dataset};

use crate::util::{TempDir, stderr, synth};

/// Samples of the test dataset.
const SAMPLES: &str = "6";

fn generate(out: &Path) {
    generate_with(out, &[]);
}

/// The test dataset with further `generate` flags.
fn generate_with(out: &Path, flags: &[&str]) {
    let mut args = vec![
        "generate",
        "--n",
        SAMPLES,
        "--size",
        "128x96",
        "--seed",
        "4",
        "--out",
        out.to_str().expect("utf-8 path"),
        "--quiet",
    ];
    args.extend_from_slice(flags);
    let output = synth(&args);
    assert!(output.status.success(), "generate: {}", stderr(&output));
}

/// A copy of a dataset folder (files only, one level of subfolders).
fn copy_dataset(from: &Path, to: &Path) {
    fs::create_dir_all(to).expect("create copy");
    for entry in fs::read_dir(from).expect("read dataset") {
        let entry = entry.expect("entry");
        let target = to.join(entry.file_name());
        if entry.path().is_dir() {
            copy_dataset(&entry.path(), &target);
        } else {
            fs::copy(entry.path(), &target).expect("copy file");
        }
    }
}

/// Rewrites sample `image_id`'s annotation line with `edit`.
fn edit_annotation(root: &Path, image_id: u64, edit: impl Fn(&mut Value)) {
    let path = root.join("annotations.jsonl");
    let text = fs::read_to_string(&path).expect("annotations");
    let lines: Vec<String> = text
        .lines()
        .map(|line| {
            let mut v: Value = serde_json::from_str(line).expect("record");
            if v["image_id"].as_u64() == Some(image_id) {
                edit(&mut v);
            }
            serde_json::to_string(&v).expect("encode")
        })
        .collect();
    fs::write(&path, lines.join("\n") + "\n").expect("write annotations");
}

/// Runs `synth check` with a JSON report; returns the exit code and the report.
fn check(root: &Path, dir: &Path) -> (i32, Value) {
    let json = dir.join(format!(
        "{}.json",
        root.file_name().expect("name").to_string_lossy()
    ));
    let output = synth(&[
        "check",
        root.to_str().expect("utf-8"),
        "--json",
        json.to_str().expect("utf-8"),
    ]);
    let code = output.status.code().expect("exit code");
    let report: Value =
        serde_json::from_str(&fs::read_to_string(&json).expect("report written")).expect("json");
    (code, report)
}

/// The failure messages of sample `image_id` in a report (it must be among the worst).
fn failures_of(report: &Value, image_id: u64) -> Vec<String> {
    report["worst"]
        .as_array()
        .expect("worst")
        .iter()
        .find(|s| s["image_id"].as_u64() == Some(image_id))
        .map(|s| {
            s["failures"]
                .as_array()
                .expect("failures")
                .iter()
                .map(|f| f.as_str().expect("text").to_owned())
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn clean_dataset_passes_and_corruptions_are_caught() {
    let dir = TempDir::new("check");
    let clean = dir.path().join("clean");
    generate(&clean);

    let (code, report) = check(&clean, dir.path());
    assert_eq!(code, 0, "clean dataset: {report:#}");
    assert_eq!(report["failed"], 0);
    // Stage 2 from the ground truth's own correspondences recovers the annotation closely.
    let maxima: Vec<(String, f64)> = report["maxima"]
        .as_array()
        .expect("maxima")
        .iter()
        .map(|m| {
            (
                m[0].as_str().expect("name").to_owned(),
                m[1].as_f64().expect("value"),
            )
        })
        .collect();
    let max = |name: &str| maxima.iter().find(|(n, _)| n == name).expect("measure").1;
    assert!(
        max("bb_focal_rel") < 1e-9,
        "BB focal {}",
        max("bb_focal_rel")
    );
    assert!(
        max("lf_focal_rel") < 1e-4,
        "LF focal {}",
        max("lf_focal_rel")
    );

    // A moved corner (sample 1): the 2D corner no longer matches its projection.
    let moved = dir.path().join("moved-corner");
    copy_dataset(&clean, &moved);
    edit_annotation(&moved, 1, |v| {
        let c = &mut v["objects"][0]["box_corners_2d"][3][0];
        *c = Value::from(c.as_f64().expect("u") + 4.0);
    });
    let (code, report) = check(&moved, dir.path());
    assert_eq!(code, 1);
    assert_eq!(report["failed_ids"], serde_json::json!([1]));
    let f = failures_of(&report, 1);
    assert!(
        f.iter()
            .any(|m| m.contains("2D corner against its projection")),
        "{f:?}"
    );
    assert!(
        f.iter().any(|m| m.contains("Stage 2 from the box corners")),
        "{f:?}"
    );

    // A shifted mask (sample 2): two pixels to the right.
    let shifted = dir.path().join("shifted-mask");
    copy_dataset(&clean, &shifted);
    let mask_path = shifted.join("mask/000002.png");
    let mask = image::open(&mask_path).expect("mask").to_luma8();
    let (w, h) = mask.dimensions();
    let moved_mask = image::GrayImage::from_fn(w, h, |x, y| {
        if x >= 2 {
            *mask.get_pixel(x - 2, y)
        } else {
            image::Luma([0])
        }
    });
    moved_mask.save(&mask_path).expect("write mask");
    let (code, report) = check(&shifted, dir.path());
    assert_eq!(code, 1);
    assert_eq!(report["failed_ids"], serde_json::json!([2]));
    let f = failures_of(&report, 2);
    assert!(
        f.iter().any(|m| m.contains("bbox_visible differs")),
        "{f:?}"
    );
    assert!(
        f.iter().any(|m| m.contains("location-field reprojection")),
        "{f:?}"
    );

    // An altered R (sample 3): turned by 3 degrees about the optical axis, still a rotation.
    let turned = dir.path().join("altered-r");
    copy_dataset(&clean, &turned);
    edit_annotation(&turned, 3, |v| {
        let r: Vec<Vec<f64>> = serde_json::from_value(v["objects"][0]["R"].clone()).expect("R");
        let (s, c) = 3f64.to_radians().sin_cos();
        let rz = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
        let product: Vec<Vec<f64>> = (0..3)
            .map(|i| {
                (0..3)
                    .map(|j| (0..3).map(|k| rz[i][k] * r[k][j]).sum())
                    .collect()
            })
            .collect();
        v["objects"][0]["R"] = serde_json::to_value(product).expect("encode");
    });
    let (code, report) = check(&turned, dir.path());
    assert_eq!(code, 1);
    assert_eq!(report["failed_ids"], serde_json::json!([3]));
    let f = failures_of(&report, 3);
    assert!(
        f.iter()
            .any(|m| m.contains("Stage 2 from the location field: R error")),
        "{f:?}"
    );
    assert!(
        f.iter()
            .any(|m| m.contains("Stage 2 from the box corners: R error")),
        "{f:?}"
    );

    // An altered f (sample 4): 5% longer, written consistently in f_px, f_mm and K.
    let refocused = dir.path().join("altered-f");
    copy_dataset(&clean, &refocused);
    edit_annotation(&refocused, 4, |v| {
        let f = v["f_px"].as_f64().expect("f") * 1.05;
        let width = v["width"].as_f64().expect("width");
        v["f_px"] = Value::from(f);
        v["f_mm"] = Value::from(f * 32.0 / width);
        v["K"][0][0] = Value::from(f);
        v["K"][1][1] = Value::from(f);
    });
    let (code, report) = check(&refocused, dir.path());
    assert_eq!(code, 1);
    assert_eq!(report["failed_ids"], serde_json::json!([4]));
    let f = failures_of(&report, 4);
    assert!(f.iter().any(|m| m.contains("f error")), "{f:?}");
    assert!(
        f.iter().any(|m| m.contains("location-field reprojection")),
        "{f:?}"
    );
}

#[test]
fn library_check_agrees_with_the_thread_count() {
    let dir = TempDir::new("check-threads");
    let root = dir.path().join("d");
    generate(&root);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool")
        .install(|| check_dataset(&root, &CheckOptions::default()))
        .expect("check");
    let many = check_dataset(&root, &CheckOptions::default()).expect("check");
    assert_eq!(one, many);
    assert_eq!(one.samples, 6);
    assert!(check_dataset(&dir.path().join("missing"), &CheckOptions::default()).is_err());
}

#[test]
fn half_precision_location_fields_pass_within_their_rounding_and_errors_still_fail() {
    let dir = TempDir::new("check-f16");
    let root = dir.path().join("f16");
    generate_with(&root, &["--lf-precision", "f16"]);
    let (code, report) = check(&root, dir.path());
    assert_eq!(code, 0, "f16 dataset: {report:#}");
    assert_eq!(report["lf_precision"], "f16");
    // The rounding is really there: the f32 bound alone would not hold.
    let reprojection = report["maxima"]
        .as_array()
        .expect("maxima")
        .iter()
        .find(|m| m[0] == "lf_reprojection_px")
        .and_then(|m| m[1].as_f64())
        .expect("lf_reprojection_px");
    assert!(
        reprojection
            > report["tolerances"]["lf_reprojection_px"]
                .as_f64()
                .expect("tol"),
        "f16 rounding moved no point by more than the f32 tolerance: {reprojection}"
    );

    // A focal length 1% off, written consistently, is still caught.
    let broken = dir.path().join("broken");
    copy_dataset(&root, &broken);
    edit_annotation(&broken, 2, |v| {
        let f = v["f_px"].as_f64().expect("f_px") * 1.01;
        let width = v["width"].as_f64().expect("width");
        v["f_px"] = Value::from(f);
        v["f_mm"] = Value::from(f * 32.0 / width);
        v["K"][0][0] = Value::from(f);
        v["K"][1][1] = Value::from(f);
    });
    let (code, report) = check(&broken, dir.path());
    assert_eq!(code, 1, "a 1% focal error passed: {report:#}");
    assert_eq!(report["failed_ids"], serde_json::json!([2]));
}
