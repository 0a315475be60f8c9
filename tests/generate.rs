//! `synth generate` end to end: geometric consistency of every written sample, determinism, and
//! the command-line errors.

use synth::dataset::read_annotations;
use synth::verify::check_sample;

use crate::util::{TempDir, generate, stderr, synth, tree};

/// Pixel tolerance of the location-field round trip.
const LF_TOLERANCE_PX: f64 = 0.01;
/// Relative tolerance of depth against `(R X + t).z`.
const DEPTH_TOLERANCE_REL: f64 = 1e-5;
/// Corner projections are computed in f64 from the same numbers: only rounding remains.
const CORNER_TOLERANCE_PX: f64 = 1e-9;

#[test]
fn every_category_writes_self_consistent_samples() {
    let dir = TempDir::new("consistency");
    for category in ["chair", "table", "sofa", "bed", "car"] {
        let out = dir.path().join(category);
        generate(
            &out,
            &[
                "--category",
                category,
                "--n",
                "4",
                "--size",
                "160x120",
                "--seed",
                "3",
            ],
        );
        let annotations = read_annotations(&out).expect("annotations");
        assert_eq!(annotations.len(), 4);
        for (i, a) in annotations.iter().enumerate() {
            assert_eq!(a.image_id, i as u64);
            assert_eq!((a.width, a.height), (160, 120));
            assert_eq!(a.objects.len(), 1);
            assert_eq!(a.objects[0].category.name(), category);
            let c = check_sample(&out, a).expect("check");
            assert!(c.foreground_px > 0, "{category} {i}: empty mask");
            assert!(
                c.lf_reprojection_max_px < LF_TOLERANCE_PX,
                "{category} {i}: LF reprojection {} px",
                c.lf_reprojection_max_px
            );
            assert!(
                c.depth_max_rel < DEPTH_TOLERANCE_REL,
                "{category} {i}: depth {}",
                c.depth_max_rel
            );
            assert!(
                c.corner_max_px < CORNER_TOLERANCE_PX,
                "{category} {i}: corners {}",
                c.corner_max_px
            );
            assert!(c.corner_3d_max_m < 1e-12 && c.vector19_max < 1e-12);
            assert!(c.rotation_orthonormality_max < 1e-12);
            assert!(c.intrinsics_max < 1e-9);
            assert!(
                c.bbox_mismatches.is_empty(),
                "{category} {i}: visible box differs from mask"
            );
            assert!(
                c.count_mismatches.is_empty(),
                "{category} {i}: pixel count differs from mask"
            );
            assert_eq!(c.unknown_mask_px, 0);
            let o = &a.objects[0];
            assert_eq!(
                o.px_count_all, o.px_count_visib,
                "one object is never occluded"
            );
            assert!((a.f_mm - a.f_px * 32.0 / 160.0).abs() < 1e-9);
            assert!(out.join("manifest.json").is_file());
            assert!(out.join(format!("models/{}.obj", o.model.id)).is_file());
        }
    }
}

#[test]
fn same_seed_same_bytes_whatever_the_thread_count_and_cache_size() {
    let dir = TempDir::new("determinism");
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    let common = ["--n", "6", "--size", "96x80", "--seed", "11"];
    generate(&a, &[&common[..], &["--threads", "1"]].concat());
    // Three encoders, and a model cache too small to keep any model between samples.
    generate(
        &b,
        &[&common[..], &["--threads", "3", "--model-cache-mb", "0"]].concat(),
    );
    let (ta, tb) = (tree(&a), tree(&b));
    assert!(ta.len() > 6 * 4);
    assert_eq!(
        ta.iter().map(|(p, _)| p).collect::<Vec<_>>(),
        tb.iter().map(|(p, _)| p).collect::<Vec<_>>()
    );
    for ((path, x), (_, y)) in ta.iter().zip(&tb) {
        assert!(x == y, "{path} differs between runs with the same seed");
    }
    generate(&c, &["--n", "6", "--size", "96x80", "--seed", "12"]);
    let tc = tree(&c);
    let rgb_differs = ta
        .iter()
        .zip(&tc)
        .filter(|((p, _), _)| p.starts_with("rgb/"))
        .all(|((_, x), (_, y))| x != y);
    assert!(rgb_differs, "a different seed must give different images");
}

#[test]
fn command_line_errors_are_one_line_and_touch_nothing() {
    let dir = TempDir::new("errors");
    let out = dir.path().join("out");
    let out_str = out.to_str().expect("utf-8");
    let bad_scene = dir.path().join("bad.toml");
    std::fs::write(
        &bad_scene,
        "[image]\nwidth = 512\nheight = 512\ncolour = 3\n",
    )
    .expect("write");
    let range_scene = dir.path().join("range.toml");
    std::fs::write(
        &range_scene,
        "[image]\nwidth = 512\nheight = 512\n[pose]\nelevation_deg = [0.0, 120.0]\n",
    )
    .expect("write");
    let not_toml = dir.path().join("broken.toml");
    std::fs::write(&not_toml, "[image\nwidth = ").expect("write");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--category", "lamp"], "unknown category 'lamp'"),
        (vec!["--n", "0"], "--n must be at least 1"),
        (vec!["--n", "-5"], "--n -5: must be a positive integer"),
        (vec!["--n", "many"], "--n many: must be a positive integer"),
        (
            vec!["--seed", "-1"],
            "--seed -1: must be an integer in 0..2^64",
        ),
        (vec!["--size", "0x0"], "image.width"),
        (vec!["--size", "100000x64"], "image.width"),
        (vec!["--size", "big"], "expected WIDTHxHEIGHT"),
        (vec!["--backend", "directx9"], "unknown backend"),
        // Metal does not exist on Linux: the error says so and names the backends that do.
        #[cfg(target_os = "linux")]
        (
            vec!["--backend", "metal"],
            "not available on linux (Metal runs on macOS and iOS, DX12 on Windows); use auto, vulkan or gl",
        ),
        (
            vec!["--scene", bad_scene.to_str().expect("utf-8")],
            "colour",
        ),
        (
            vec!["--scene", range_scene.to_str().expect("utf-8")],
            "pose.elevation_deg",
        ),
        (
            vec!["--scene", not_toml.to_str().expect("utf-8")],
            "broken.toml",
        ),
        (
            vec!["--scene", "/nonexistent/scene.toml"],
            "/nonexistent/scene.toml",
        ),
    ];
    for (extra, expected) in cases {
        let mut args = vec!["generate", "--out", out_str];
        args.extend(extra.iter());
        if !extra.contains(&"--n") {
            args.extend(["--n", "2"]);
        }
        let output = synth(&args);
        let err = stderr(&output);
        assert_eq!(output.status.code(), Some(2), "{extra:?}: {err}");
        assert!(
            err.contains(expected),
            "{extra:?}: expected '{expected}' in: {err}"
        );
        assert_eq!(
            err.trim().lines().count(),
            1,
            "{extra:?}: not one line: {err}"
        );
        assert!(!err.contains("panicked"), "{extra:?}: {err}");
        assert!(!out.exists(), "{extra:?}: created {out_str}");
    }

    // An output path below a regular file, and a file system that refuses writes.
    let file = dir.path().join("file");
    std::fs::write(&file, b"x").expect("write");
    for target in [file.join("sub"), "/proc/synth-out".into()] {
        let output = synth(&[
            "generate",
            "--out",
            target.to_str().expect("utf-8"),
            "--n",
            "1",
        ]);
        assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
        assert!(stderr(&output).contains("--out"), "{}", stderr(&output));
    }

    // A non-empty directory is refused without --overwrite and left as it was.
    let busy = dir.path().join("busy");
    std::fs::create_dir_all(&busy).expect("mkdir");
    std::fs::write(busy.join("notes.txt"), b"keep me").expect("write");
    let busy_str = busy.to_str().expect("utf-8");
    for extra in [&[][..], &["--overwrite"][..]] {
        let mut args = vec!["generate", "--out", busy_str, "--n", "1"];
        args.extend_from_slice(extra);
        let output = synth(&args);
        assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
        assert_eq!(
            tree(&busy),
            vec![("notes.txt".to_owned(), b"keep me".to_vec())]
        );
    }
}

#[test]
fn overwrite_replaces_a_dataset() {
    let dir = TempDir::new("overwrite");
    let out = dir.path().join("ds");
    generate(&out, &["--n", "3", "--size", "64x48"]);
    let output = synth(&[
        "generate",
        "--out",
        out.to_str().expect("utf-8"),
        "--n",
        "1",
        "--size",
        "64x48",
        "--quiet",
    ]);
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).contains("--overwrite"));
    generate(&out, &["--n", "2", "--size", "64x48", "--overwrite"]);
    let annotations = read_annotations(&out).expect("annotations");
    assert_eq!(annotations.len(), 2);
    assert!(
        !out.join("rgb/000002.png").exists(),
        "old samples must be gone"
    );
}

#[test]
fn cropped_and_half_precision_location_fields() {
    let dir = TempDir::new("lf-options");
    let common = [
        "--n",
        "3",
        "--size",
        "128x96",
        "--seed",
        "5",
        "--category",
        "car",
    ];
    let (full, cropped, half) = (
        dir.path().join("full"),
        dir.path().join("cropped"),
        dir.path().join("half"),
    );
    generate(&full, &common);
    generate(&cropped, &[&common[..], &["--lf-crop"]].concat());
    generate(&half, &[&common[..], &["--lf-precision", "f16"]].concat());
    let annotations = read_annotations(&cropped).expect("annotations");
    for a in &annotations {
        // Cropping changes nothing a reader sees: same values, smaller files.
        let c = check_sample(&cropped, a).expect("check cropped");
        assert!(
            c.lf_reprojection_max_px < LF_TOLERANCE_PX && c.depth_max_rel < DEPTH_TOLERANCE_REL
        );
        let (_, _, lf_full) =
            synth::dataset::exr::read_location_field(&full.join(&a.lf)).expect("lf");
        let (_, _, lf_crop) =
            synth::dataset::exr::read_location_field(&cropped.join(&a.lf)).expect("lf");
        assert_eq!(lf_full, lf_crop);
        let size =
            |root: &std::path::Path| std::fs::metadata(root.join(&a.lf)).expect("meta").len();
        assert!(size(&cropped) < size(&full));
        for file in [&a.rgb, &a.mask, &a.depth] {
            assert_eq!(
                std::fs::read(full.join(file)).expect("read"),
                std::fs::read(cropped.join(file)).expect("read")
            );
        }
        // Half floats keep 11 bits: the error scales with the object's size in pixels.
        let h = check_sample(&half, a).expect("check half");
        let diagonal_px = a.objects[0].bbox_visible.expect("visible").diagonal();
        assert!(
            h.lf_reprojection_max_px < 2e-3 * diagonal_px,
            "f16: {} px for an object of {diagonal_px} px",
            h.lf_reprojection_max_px
        );
    }
    let manifest = std::fs::read_to_string(half.join("manifest.json")).expect("manifest");
    assert!(manifest.contains("\"lf_precision\": \"f16\""));
}

/// Runs `synth generate --overwrite` into `out` and asserts that it refuses, naming `entry`
/// on one line, and leaves `out` as it was.
fn assert_overwrite_refused(out: &std::path::Path, entry: &str) {
    let before = tree(out);
    let output = synth(&[
        "generate",
        "--out",
        out.to_str().expect("utf-8"),
        "--n",
        "1",
        "--size",
        "64x48",
        "--overwrite",
    ]);
    let err = stderr(&output);
    assert_eq!(output.status.code(), Some(2), "{entry}: {err}");
    assert!(err.contains(entry), "expected '{entry}' in: {err}");
    assert!(err.contains("synth did not write"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "not one line: {err}");
    assert!(tree(out) == before, "{entry}: the directory changed");
}

#[test]
fn overwrite_refuses_files_synth_did_not_write_at_any_depth() {
    let dir = TempDir::new("overwrite-foreign");
    let out = dir.path().join("ds");
    generate(&out, &["--n", "2", "--size", "64x48"]);
    for entry in [
        "rgb/IMG_0001.jpg",
        "models/sofa_final_v7.obj",
        "lf/archive/old.exr",
        "depth/000002.exr", // the layout's name, but past the run's 2 samples
        "bop/notes.txt",    // named like an export folder, without its marker
        "notes.txt",
    ] {
        let path = out.join(entry);
        std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
        std::fs::write(&path, b"keep me").expect("write");
        assert_overwrite_refused(&out, entry);
        std::fs::remove_file(&path).expect("remove");
        for made in ["lf/archive", "bop"] {
            if entry.starts_with(made) {
                std::fs::remove_dir(out.join(made)).expect("rmdir");
            }
        }
    }
    // An empty folder of the user's, and symbolic links (synth writes none; following one
    // would delete outside the dataset).
    std::fs::create_dir(out.join("mask/mine")).expect("mkdir");
    assert_overwrite_refused(&out, "mask/mine");
    std::fs::remove_dir(out.join("mask/mine")).expect("rmdir");
    let outside = dir.path().join("outside");
    std::fs::create_dir(&outside).expect("mkdir");
    std::fs::write(outside.join("000000.png"), b"precious").expect("write");
    #[cfg(unix)]
    {
        let rgb = out.join("rgb");
        let saved = dir.path().join("saved-rgb");
        std::fs::rename(&rgb, &saved).expect("move rgb");
        std::os::unix::fs::symlink(&outside, &rgb).expect("symlink");
        assert_overwrite_refused(&out, "rgb");
        std::fs::remove_file(&rgb).expect("unlink");
        std::fs::rename(&saved, &rgb).expect("restore rgb");
        assert_eq!(
            std::fs::read(outside.join("000000.png")).expect("read"),
            b"precious"
        );
    }

    // Without a manifest nothing is synth's but empty layout folders.
    std::fs::remove_file(out.join("manifest.json")).expect("remove manifest");
    assert_overwrite_refused(&out, "annotations.jsonl");

    // A manifest.json that is not synth's.
    let web = dir.path().join("web");
    std::fs::create_dir_all(web.join("rgb")).expect("mkdir");
    std::fs::write(web.join("manifest.json"), br#"{"name": "my app"}"#).expect("write");
    let before = tree(&web);
    let output = synth(&[
        "generate",
        "--out",
        web.to_str().expect("utf-8"),
        "--n",
        "1",
        "--overwrite",
    ]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("not a synth manifest"),
        "{}",
        stderr(&output)
    );
    assert!(tree(&web) == before);
}

#[test]
fn overwrite_removes_an_unfinished_run_and_synths_own_exports() {
    let dir = TempDir::new("overwrite-own");
    let out = dir.path().join("ds");
    let out_str = out.to_str().expect("utf-8");
    generate(&out, &["--n", "2", "--size", "64x48", "--seed", "3"]);
    for format in ["coco", "pix3d", "bop", "nocs"] {
        let output = synth(&["export", format, out_str, "--quiet"]);
        assert!(
            output.status.success(),
            "export {format}: {}",
            stderr(&output)
        );
    }
    let output = synth(&["preview", out_str]);
    assert!(output.status.success(), "preview: {}", stderr(&output));
    generate(
        &out,
        &["--n", "2", "--size", "64x48", "--seed", "3", "--overwrite"],
    );
    let fresh = dir.path().join("fresh");
    generate(&fresh, &["--n", "2", "--size", "64x48", "--seed", "3"]);
    assert!(
        tree(&out) == tree(&fresh),
        "overwrite must leave exactly a new dataset"
    );

    // An interrupted run: the manifest is provisional and lists no models yet, and a
    // temporary file is left.
    let manifest_path = out.join("manifest.json");
    let mut manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest_path).expect("read"))
            .expect("json");
    manifest["complete"] = false.into();
    manifest["models"] = serde_json::Value::Array(Vec::new());
    std::fs::write(&manifest_path, manifest.to_string()).expect("write");
    std::fs::write(out.join("rgb/000001.png.partial"), b"torn").expect("write");
    generate(
        &out,
        &["--n", "2", "--size", "64x48", "--seed", "3", "--overwrite"],
    );
    assert!(tree(&out) == tree(&fresh));
}

#[test]
#[cfg(unix)]
fn a_dangling_out_symlink_is_a_clear_error() {
    let dir = TempDir::new("dangling");
    let link = dir.path().join("link");
    let target = dir.path().join("nowhere");
    std::os::unix::fs::symlink(&target, &link).expect("symlink");
    for extra in [&[][..], &["--overwrite"][..], &["--resume"][..]] {
        let mut args = vec!["generate", "--out", link.to_str().expect("utf-8")];
        args.extend_from_slice(extra);
        if extra.is_empty() {
            args.extend(["--n", "1"]);
        }
        let output = synth(&args);
        let err = stderr(&output);
        assert_eq!(output.status.code(), Some(2), "{extra:?}: {err}");
        assert!(
            err.contains("symbolic link") && err.contains("nowhere"),
            "{extra:?}: {err}"
        );
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(!target.exists());
    }
}

#[test]
fn runs_of_different_categories_draw_different_views_for_one_seed() {
    // Sample i's seed is keyed by what the run draws from, so per-category datasets made with
    // the same run seed are not copies of one another's focal lengths and poses when merged.
    let dir = TempDir::new("draw-key");
    let mut f_mm_by_category: Vec<Vec<f64>> = Vec::new();
    let mut keys = Vec::new();
    for category in ["chair", "table", "sofa", "bed", "car"] {
        let out = dir.path().join(category);
        let args = ["--category", category, "--n", "6", "--size", "64x48"];
        generate(&out, &args);
        let manifest: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("manifest.json")).expect("read"))
                .expect("json");
        keys.push(manifest["draw_key"].as_str().expect("draw key").to_owned());
        f_mm_by_category.push(
            read_annotations(&out)
                .expect("annotations")
                .iter()
                .map(|a| a.f_mm)
                .collect(),
        );
        // The key is a function of the settings: a second run has the same one.
        let again = dir.path().join(format!("{category}-again"));
        generate(&again, &args);
        assert!(
            tree(&out) == tree(&again),
            "{category}: same seed, same bytes"
        );
    }
    for a in 0..keys.len() {
        for b in a + 1..keys.len() {
            assert_ne!(keys[a], keys[b]);
            let shared = f_mm_by_category[a]
                .iter()
                .zip(&f_mm_by_category[b])
                .filter(|(x, y)| x == y)
                .count();
            assert_eq!(shared, 0, "categories {a} and {b} share focal lengths");
        }
    }
}
