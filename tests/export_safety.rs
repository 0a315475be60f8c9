//! Exports and previews never lose a file: they refuse to write over the source dataset (also
//! through `..` or a symbolic link), refuse an existing output without `--overwrite`, replace a
//! folder only if synth wrote it, and write atomically, so an interrupted export leaves no half
//! output under the final name. Their default outputs in a dataset root are recognised as
//! synth's by `dataset::outputs::is_synth_output`.

use std::path::Path;
use std::time::{Duration, Instant};

use synth::dataset::lock::OutputLock;
use synth::dataset::outputs::{EXPORT_MARKER_FILE, is_synth_output};
use synth::dataset::{ANNOTATIONS_FILE, MANIFEST_FILE, SAMPLE_DIRS};

use crate::export::box_dataset;
use crate::util::{TempDir, TestCommand, generate, stderr, synth, tree};

fn s(path: &Path) -> &str {
    path.to_str().expect("utf-8 path")
}

/// Runs synth, asserting it fails with one line on stderr containing `expected`; exit code 2.
fn refused(args: &[&str], expected: &str) {
    let output = synth(args);
    let message = stderr(&output);
    assert_eq!(output.status.code(), Some(2), "{args:?}: {message}");
    assert_eq!(message.trim_end().lines().count(), 1, "{message}");
    assert!(message.contains(expected), "{args:?}: {message}");
}

fn succeeded(args: &[&str]) {
    TestCommand::new(args).ok();
}

/// Names in `dir` that are temporaries of an interrupted or failed write.
fn temporaries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .expect("list")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".synth-partial") || n.contains(".synth-replaced"))
        .collect()
}

#[test]
fn outputs_on_the_dataset_are_refused_and_the_dataset_is_unchanged() {
    let dir = TempDir::new("safety-dataset");
    box_dataset(&dir);
    let root = dir.path();
    let before = tree(root);
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(root.join(ANNOTATIONS_FILE), root.join("link.json"))
            .expect("link");
        std::os::unix::fs::symlink(root.join("rgb"), root.join("alias")).expect("link");
    }
    let cases: Vec<(&str, String)> = vec![
        ("coco", "annotations.jsonl".into()),
        ("pix3d", "manifest.json".into()),
        ("coco", "rgb/000000.png".into()),
        ("coco", "depth/../annotations.jsonl".into()),
        ("pix3d", "models/new/p.json".into()),
        ("bop", "rgb".into()),
        ("nocs", "lf".into()),
        ("bop", ".".into()),
        ("nocs", "mask/..".into()),
        #[cfg(unix)]
        ("coco", "link.json".into()),
        #[cfg(unix)]
        ("nocs", "alias".into()),
        #[cfg(unix)]
        ("coco", "alias/000000.png".into()),
    ];
    for (format, rel) in &cases {
        let out = root.join(rel);
        for overwrite in [false, true] {
            let mut args = vec!["export", format, s(root), "--out", s(&out)];
            if overwrite {
                args.push("--overwrite");
            }
            refused(&args, "source dataset");
        }
    }
    for rel in ["annotations.jsonl", "mask/000001.png"] {
        let out = root.join(rel);
        refused(
            &["preview", s(root), "--out", s(&out), "--overwrite"],
            "source dataset",
        );
    }
    #[cfg(unix)]
    for link in ["link.json", "alias"] {
        std::fs::remove_file(root.join(link)).expect("unlink");
    }
    assert!(tree(root) == before, "the dataset changed");
}

#[test]
fn existing_outputs_are_refused_without_overwrite_and_replaced_with_it() {
    let dir = TempDir::new("safety-existing");
    box_dataset(&dir);
    let root = dir.path();
    // Files: the default outputs in the root.
    for (command, file) in [
        (["export", "coco"], "coco.json"),
        (["export", "pix3d"], "pix3d.json"),
        (["preview", ""], "preview.png"),
    ] {
        let mut args: Vec<&str> = command.iter().copied().filter(|a| !a.is_empty()).collect();
        args.extend([s(root), "--quiet"]);
        succeeded(&args);
        let first = std::fs::read(root.join(file)).expect("written");
        refused(&args, "already exists; pass --overwrite");
        assert_eq!(std::fs::read(root.join(file)).expect("kept"), first);
        std::fs::write(root.join(file), b"stale").expect("write");
        args.push("--overwrite");
        succeeded(&args);
        assert_eq!(std::fs::read(root.join(file)).expect("replaced"), first);
    }
    // Folders: replaced whole with --overwrite, only if synth wrote them.
    for folder in ["bop", "nocs"] {
        let args = ["export", folder, s(root), "--quiet"];
        succeeded(&args);
        let first = tree(&root.join(folder));
        assert!(root.join(folder).join(EXPORT_MARKER_FILE).is_file());
        refused(&args, "already exists; pass --overwrite");
        assert!(tree(&root.join(folder)) == first);
        std::fs::write(root.join(folder).join("stray.txt"), b"old").expect("write");
        succeeded(&["export", folder, s(root), "--quiet", "--overwrite"]);
        assert!(tree(&root.join(folder)) == first, "{folder} replaced whole");

        let mine = root.join(format!("mine-{folder}"));
        std::fs::create_dir_all(&mine).expect("mkdir");
        std::fs::write(mine.join("notes.txt"), b"mine").expect("write");
        for extra in [&[][..], &["--overwrite"][..]] {
            let mut args = vec!["export", folder, s(root), "--out", s(&mine)];
            args.extend_from_slice(extra);
            refused(&args, "is not a folder synth wrote");
        }
        assert_eq!(tree(&mine), [("notes.txt".to_owned(), b"mine".to_vec())]);
        // An empty folder holds nothing to lose and is taken as it is.
        let empty = root.join(format!("empty-{folder}"));
        std::fs::create_dir_all(&empty).expect("mkdir");
        succeeded(&["export", folder, s(root), "--out", s(&empty), "--quiet"]);
        assert!(tree(&empty) == first);
    }
    assert!(temporaries(root).is_empty(), "{:?}", temporaries(root));
}

#[test]
fn pix3d_refuses_an_existing_side_file_and_folder() {
    let dir = TempDir::new("safety-pix3d");
    box_dataset(&dir);
    let root = dir.path();
    let out_dir = root.join("out");
    std::fs::create_dir_all(&out_dir).expect("mkdir");
    let side = out_dir.join("pix3d_meshrcnn.json");
    std::fs::write(&side, b"mine").expect("write");
    let out = out_dir.join("p.json");
    let args = ["export", "pix3d", s(root), "--out", s(&out)];
    refused(&args, "pix3d_meshrcnn.json: already exists");
    assert_eq!(std::fs::read(&side).expect("kept"), b"mine");
    assert!(!out.exists() && !root.join("pix3d").exists());
    assert!(temporaries(root).is_empty() && temporaries(&out_dir).is_empty());
    refused(
        &["export", "pix3d", s(root), "--out", s(&side), "--overwrite"],
        "clashes with",
    );

    std::fs::remove_file(&side).expect("rm");
    succeeded(&args);
    assert!(side.is_file() && out.is_file());
    assert!(root.join("pix3d").join(EXPORT_MARKER_FILE).is_file());
    // The masks and models folder counts as an output too.
    std::fs::remove_file(&side).expect("rm");
    std::fs::remove_file(&out).expect("rm");
    refused(&args, "pix3d: already exists");
    let mut with = args.to_vec();
    with.push("--overwrite");
    succeeded(&with);
    assert!(side.is_file() && out.is_file());
}

/// Makes the fixture `copies` times larger by repeating its images under new ids.
fn enlarge(root: &Path, copies: u64) -> u64 {
    let text = std::fs::read_to_string(root.join(ANNOTATIONS_FILE)).expect("read");
    let records: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    let mut lines = String::new();
    let mut n = 0u64;
    for _ in 0..copies {
        for record in &records {
            let mut r = record.clone();
            let name = format!("{n:06}");
            for (key, ext) in [
                ("rgb", "png"),
                ("lf", "exr"),
                ("mask", "png"),
                ("depth", "exr"),
            ] {
                let from = root.join(record[key].as_str().expect("path"));
                let rel = format!("{key}/{name}.{ext}");
                if !root.join(&rel).exists() {
                    std::fs::copy(from, root.join(&rel)).expect("copy");
                }
                r[key] = rel.into();
            }
            r["image_id"] = n.into();
            lines.push_str(&r.to_string());
            lines.push('\n');
            n += 1;
        }
    }
    std::fs::write(root.join(ANNOTATIONS_FILE), lines).expect("write");
    let path = root.join(MANIFEST_FILE);
    let mut manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).expect("read")).expect("json");
    manifest["n"] = n.into();
    std::fs::write(&path, manifest.to_string()).expect("write");
    n
}

#[test]
fn an_interrupted_export_leaves_no_partial_output() {
    let dir = TempDir::new("safety-killed");
    box_dataset(&dir);
    let root = dir.path();
    let images = enlarge(root, 100);
    let temp = root.join(".bop.synth-partial");
    let mut child = TestCommand::new(&["export", "bop", s(root), "--quiet"]).spawn();
    let started = Instant::now();
    // Kill it once it has written images into its temporary folder.
    loop {
        let written = std::fs::read_dir(temp.join("train/000000/rgb")).map_or(0, |d| d.count());
        if written >= 5 {
            break;
        }
        assert!(
            child.try_wait().expect("wait").is_none(),
            "the export finished before it could be interrupted; enlarge the dataset"
        );
        assert!(started.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().expect("SIGKILL");
    child.wait().expect("reap");
    assert!(
        !root.join("bop").exists(),
        "a partial export under the final name"
    );
    assert!(is_synth_output(root, Path::new(".bop.synth-partial")));

    // The next run clears the temporary and writes the whole export.
    succeeded(&["export", "bop", s(root), "--quiet"]);
    assert!(temporaries(root).is_empty(), "{:?}", temporaries(root));
    let scene_gt: serde_json::Value = serde_json::from_slice(
        &std::fs::read(root.join("bop/train/000000/scene_gt.json")).expect("scene_gt"),
    )
    .expect("json");
    assert_eq!(scene_gt.as_object().expect("map").len() as u64, images);
}

#[test]
fn temporaries_left_by_a_killed_run_never_reach_the_final_name() {
    let dir = TempDir::new("safety-stale");
    box_dataset(&dir);
    let root = dir.path();
    // As a run killed mid-way leaves them: a half folder with the marker, half files.
    let stale = root.join(".nocs.synth-partial");
    std::fs::create_dir_all(stale.join("train/00000")).expect("mkdir");
    std::fs::write(stale.join(EXPORT_MARKER_FILE), b"").expect("write");
    std::fs::write(stale.join("train/00000/0000_color.png"), b"half").expect("write");
    std::fs::write(stale.join("train/00000/9999_meta.txt"), b"stale").expect("write");
    for file in [".coco.json.synth-partial", ".preview.png.synth-partial"] {
        std::fs::write(root.join(file), b"half").expect("write");
    }
    succeeded(&["export", "nocs", s(root), "--quiet"]);
    succeeded(&["export", "coco", s(root), "--quiet"]);
    succeeded(&["preview", s(root), "--quiet"]);
    assert!(!root.join("nocs/train/00000/9999_meta.txt").exists());
    assert_ne!(
        std::fs::read(root.join("nocs/train/00000/0000_color.png")).expect("png"),
        b"half"
    );
    serde_json::from_slice::<serde_json::Value>(
        &std::fs::read(root.join("coco.json")).expect("coco"),
    )
    .expect("whole JSON");
    image::open(root.join("preview.png")).expect("whole PNG");
    assert!(temporaries(root).is_empty(), "{:?}", temporaries(root));

    // A user's folder that happens to have a temporary's name is never removed.
    let foreign = root.join(".bop.synth-partial");
    std::fs::create_dir_all(&foreign).expect("mkdir");
    std::fs::write(foreign.join("notes.txt"), b"mine").expect("write");
    refused(
        &["export", "bop", s(root), "--overwrite"],
        "is not a folder synth wrote",
    );
    assert_eq!(
        std::fs::read(foreign.join("notes.txt")).expect("kept"),
        b"mine"
    );
    assert!(!root.join("bop").exists());
}

#[test]
fn exports_and_previews_in_a_dataset_root_are_recognised_as_synths() {
    let dir = TempDir::new("safety-recognised");
    box_dataset(&dir);
    let root = dir.path();
    for format in ["coco", "pix3d", "bop", "nocs"] {
        succeeded(&["export", format, s(root), "--quiet"]);
    }
    succeeded(&["preview", s(root), "--quiet"]);
    let custom = root.join("bop-copy");
    succeeded(&["export", "bop", s(root), "--out", s(&custom), "--quiet"]);
    std::fs::write(root.join("notes.txt"), b"mine").expect("write");
    let dataset_entries: Vec<&str> = [ANNOTATIONS_FILE, MANIFEST_FILE]
        .into_iter()
        .chain(SAMPLE_DIRS)
        .collect();
    let mut recognised = Vec::new();
    for (rel, _) in tree(root) {
        let top = rel.split('/').next().expect("a name").to_owned();
        let rel = Path::new(&rel);
        if dataset_entries.contains(&top.as_str()) || top == "notes.txt" {
            assert!(!is_synth_output(root, rel), "{}", rel.display());
        } else {
            assert!(is_synth_output(root, rel), "{}", rel.display());
            recognised.push(top);
        }
    }
    recognised.dedup();
    assert_eq!(
        recognised,
        [
            "bop",
            "bop-copy",
            "coco.json",
            "nocs",
            "pix3d",
            "pix3d.json",
            "pix3d_meshrcnn.json",
            "preview.png"
        ]
    );
}

#[test]
fn an_export_waits_for_no_one_while_another_writer_holds_the_folder() {
    let dir = TempDir::new("safety-lock");
    box_dataset(&dir);
    let root = dir.path();
    let before = tree(root);
    let lock = OutputLock::acquire(root).expect("lock");
    refused(&["export", "coco", s(root)], "in use by");
    refused(&["preview", s(root)], "in use by");
    drop(lock);
    assert!(tree(root) == before, "nothing written while locked");
    succeeded(&["export", "coco", s(root), "--quiet"]);
    assert!(
        !root.join(synth::dataset::lock::LOCK_FILE).exists(),
        "lock let go"
    );
}

#[test]
fn generate_overwrite_replaces_a_dataset_with_exports_and_a_preview_in_it() {
    let dir = TempDir::new("safety-generate");
    let root = dir.path().join("ds");
    let flags = [
        "--category",
        "chair",
        "--n",
        "2",
        "--size",
        "64x48",
        "--seed",
        "3",
    ];
    generate(&root, &flags);
    for format in ["coco", "pix3d", "bop", "nocs"] {
        succeeded(&["export", format, s(&root), "--quiet"]);
    }
    succeeded(&["preview", s(&root), "--quiet"]);
    let mut overwrite = flags.to_vec();
    overwrite.push("--overwrite");
    generate(&root, &overwrite);
    assert!(root.join(MANIFEST_FILE).is_file());
    // A user's file beside them is still refused.
    succeeded(&["export", "coco", s(&root), "--quiet"]);
    std::fs::write(root.join("notes.txt"), b"mine").expect("write");
    let mut args = vec!["generate", "--quiet", "--out", s(&root)];
    args.extend_from_slice(&overwrite);
    refused(&args, "notes.txt");
    assert_eq!(
        std::fs::read(root.join("notes.txt")).expect("kept"),
        b"mine"
    );
}
