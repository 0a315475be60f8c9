//! `synth generate --format webdataset`: `.tar` shards with the directory layout's bytes as
//! members, split across processes into the same files as one run, resumed after a kill into
//! the same bytes, merged, and never left damaged by a full disk or bad flags.

use std::io::Read as _;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::util::{
    TempDir, TestCommand, assert_same_tree, edit_manifest, stderr, synth, synth_ok, tree,
};

const RUN: [&str; 10] = [
    "--n",
    "10",
    "--size",
    "80x60",
    "--seed",
    "8",
    "--format",
    "webdataset",
    "--shard-size",
    "3",
];

fn generate_into(out: &Path, extra: &[&str]) {
    let mut args = vec!["generate", "--quiet", "--out", out.to_str().expect("utf-8")];
    args.extend_from_slice(&RUN);
    args.extend_from_slice(extra);
    synth_ok(&args);
}

/// The members of a tar file as (name, bytes), read by the format's own rules (ustar headers,
/// 512-byte blocks), independently of synth's reader.
fn tar_members(path: &Path) -> Vec<(String, Vec<u8>)> {
    let bytes = std::fs::read(path).expect("read tar");
    let mut members = Vec::new();
    let mut at = 0;
    while at + 512 <= bytes.len() && bytes[at..at + 512].iter().any(|&b| b != 0) {
        let header = &bytes[at..at + 512];
        let name_len = header[..100].iter().position(|&b| b == 0).unwrap_or(100);
        let name = String::from_utf8(header[..name_len].to_vec()).expect("name");
        let size_text = std::str::from_utf8(&header[124..135]).expect("size");
        let size = usize::from_str_radix(size_text, 8).expect("octal size");
        assert_eq!(&header[257..263], b"ustar\0", "{name}: ustar magic");
        let data = at + 512;
        members.push((name, bytes[data..data + size].to_vec()));
        at = data + size.div_ceil(512) * 512;
    }
    assert_eq!(bytes.len(), at + 1024, "{}: two end blocks", path.display());
    assert!(bytes[at..].iter().all(|&b| b == 0));
    members
}

#[test]
fn members_are_the_directory_layouts_files_and_lines() {
    let dir = TempDir::new("wds-members");
    let wds = dir.path().join("wds");
    let plain = dir.path().join("plain");
    generate_into(&wds, &[]);
    synth_ok(&[
        "generate",
        "--quiet",
        "--out",
        plain.to_str().expect("utf-8"),
        "--n",
        "10",
        "--size",
        "80x60",
        "--seed",
        "8",
    ]);
    let names: Vec<String> = tree(&wds)
        .into_iter()
        .map(|(p, _)| p)
        .filter(|p| !p.starts_with("models/"))
        .collect();
    assert_eq!(
        names,
        [
            "manifest.json",
            "samples-000000.tar",
            "samples-000001.tar",
            "samples-000002.tar",
            "samples-000003.tar"
        ]
    );
    assert_same_tree(&plain.join("models"), &wds.join("models"));
    let lines = std::fs::read_to_string(plain.join("annotations.jsonl")).expect("lines");
    let lines: Vec<&str> = lines.split_inclusive('\n').collect();
    let mut image_id = 0usize;
    for t in 0..4 {
        let members = tar_members(&wds.join(format!("samples-{t:06}.tar")));
        let per_sample = 5;
        assert!(members.len().is_multiple_of(per_sample));
        for sample in members.chunks(per_sample) {
            let key = format!("{image_id:06}");
            let expected = [
                (format!("{key}.rgb.png"), format!("rgb/{key}.png")),
                (format!("{key}.lf.exr"), format!("lf/{key}.exr")),
                (format!("{key}.mask.png"), format!("mask/{key}.png")),
                (format!("{key}.depth.exr"), format!("depth/{key}.exr")),
            ];
            for ((name, data), (want, file)) in sample.iter().zip(&expected) {
                assert_eq!(name, want);
                assert!(
                    *data == std::fs::read(plain.join(file)).expect("file"),
                    "{name} differs from {file}"
                );
            }
            assert_eq!(sample[4].0, format!("{key}.json"));
            assert_eq!(sample[4].1, lines[image_id].as_bytes());
            image_id += 1;
        }
    }
    assert_eq!(image_id, 10);

    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(wds.join("manifest.json")).expect("manifest"))
            .expect("json");
    assert_eq!(manifest["complete"], true);
    let shards = manifest["webdataset"]["shards"].as_array().expect("shards");
    let ranges: Vec<(u64, u64)> = shards
        .iter()
        .map(|s| {
            (
                s["first"].as_u64().expect("first"),
                s["end"].as_u64().expect("end"),
            )
        })
        .collect();
    assert_eq!(ranges, [(0, 3), (3, 6), (6, 9), (9, 10)]);
    for s in shards {
        let file = wds.join(s["file"].as_str().expect("file"));
        assert_eq!(
            std::fs::metadata(file).expect("shard").len(),
            s["bytes"].as_u64().expect("bytes")
        );
    }
    // The same run again: the same bytes.
    let again = dir.path().join("again");
    generate_into(&again, &["--threads", "1"]);
    assert_same_tree(&wds, &again);

    // The dataset reader says what the folder is rather than failing on missing files.
    let output = synth(&["check", wds.to_str().expect("utf-8")]);
    assert_eq!(output.status.code(), Some(1));
    let report = String::from_utf8_lossy(&output.stdout);
    assert!(report.contains("a webdataset run"), "{report}");
}

#[test]
fn process_shards_write_the_single_runs_tar_files_and_merge_into_it() {
    let dir = TempDir::new("wds-shards");
    let single = dir.path().join("single");
    generate_into(&single, &[]);
    // 4 .tar shards over 3 processes: 1, 1 and 2 of them.
    let mut parts = Vec::new();
    for k in 0..3 {
        let out = dir.path().join(format!("part{k}"));
        generate_into(&out, &["--shard", &format!("{k}/3")]);
        parts.push(out);
    }
    let tars_of = |root: &Path| -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(root)
            .expect("dir")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tar"))
            .collect();
        names.sort();
        names
    };
    let mut all = Vec::new();
    for part in &parts {
        for name in tars_of(part) {
            let bytes = std::fs::read(part.join(&name)).expect("part tar");
            assert!(
                bytes == std::fs::read(single.join(&name)).expect("single tar"),
                "{name} of {} differs from the single run's",
                part.display()
            );
            all.push(name);
        }
    }
    all.sort();
    assert_eq!(all, tars_of(&single));

    let merged = dir.path().join("merged");
    let mut args = vec!["merge", "--quiet", "--out", merged.to_str().expect("utf-8")];
    for part in parts.iter().rev() {
        args.push(part.to_str().expect("utf-8"));
    }
    synth_ok(&args);
    assert_same_tree(&single, &merged);

    // A directory-layout shard does not merge with webdataset shards.
    let other = dir.path().join("other");
    synth_ok(&[
        "generate",
        "--quiet",
        "--out",
        other.to_str().expect("utf-8"),
        "--n",
        "10",
        "--size",
        "80x60",
        "--seed",
        "8",
        "--shard",
        "1/3",
    ]);
    let output = synth(&[
        "merge",
        "--out",
        dir.path().join("mixed").to_str().expect("utf-8"),
        parts[0].to_str().expect("utf-8"),
        other.to_str().expect("utf-8"),
        parts[2].to_str().expect("utf-8"),
    ]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    assert!(stderr(&output).contains("format"), "{}", stderr(&output));

    // More processes than .tar shards leaves one empty: refused before anything is written.
    let empty = dir.path().join("empty");
    let mut args = vec!["generate", "--out", empty.to_str().expect("utf-8")];
    args.extend_from_slice(&RUN);
    // 4 .tar shards over 5 processes: process 0's block [0 * 4 / 5, 1 * 4 / 5) is empty.
    args.extend(["--shard", "0/5"]);
    let output = synth(&args);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("4 .tar shards"),
        "{}",
        stderr(&output)
    );
    assert!(!empty.exists());
}

#[test]
fn killed_runs_resume_at_the_first_incomplete_shard_into_the_same_bytes() {
    let dir = TempDir::new("wds-resume");
    let full = dir.path().join("full");
    generate_into(&full, &[]);
    let mut resumed_mid_run = 0;
    for (k, delay_ms) in [60u64, 500, 1000, 1700].into_iter().enumerate() {
        let out = dir.path().join(format!("killed{k}"));
        let mut child = TestCommand::new(&["generate", "--quiet", "--out"])
            .arg(&out)
            .args(&RUN)
            .spawn();
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill(); // SIGKILL; the run may already have finished.
        let _ = child.wait();
        if !out.join("manifest.json").exists() {
            generate_into(&out, &["--overwrite"]);
        } else {
            let finished = std::fs::read_dir(&out)
                .expect("dir")
                .filter(|e| {
                    e.as_ref()
                        .is_ok_and(|e| e.file_name().to_string_lossy().ends_with(".tar"))
                })
                .count();
            if finished < 4 {
                resumed_mid_run += 1;
            }
            // Every finished shard is whole: its bytes are the full run's.
            for entry in std::fs::read_dir(&out).expect("dir") {
                let name = entry.expect("entry").file_name();
                let name = name.to_string_lossy();
                if name.ends_with(".tar") {
                    assert!(
                        std::fs::read(out.join(&*name)).expect("tar")
                            == std::fs::read(full.join(&*name)).expect("full tar"),
                        "{name} was renamed into place incomplete"
                    );
                }
            }
            synth_ok(&[
                "generate",
                "--quiet",
                "--resume",
                "--out",
                out.to_str().expect("utf-8"),
            ]);
        }
        assert_same_tree(&full, &out);
    }
    eprintln!("{resumed_mid_run} of 4 kills fell before the last shard");

    // A damaged shard (cut short) is redone, and so is everything after it.
    let out = dir.path().join("damaged");
    crate::util::copy_tree(&full, &out);
    let shard = out.join("samples-000001.tar");
    let bytes = std::fs::read(&shard).expect("tar");
    std::fs::write(shard, &bytes[..bytes.len() - 700]).expect("cut");
    std::fs::write(out.join("samples-000002.tar.partial"), b"torn").expect("partial");
    edit_manifest(&out, |m| {
        m["complete"] = false.into();
        m["models"] = serde_json::Value::Array(Vec::new());
        m["webdataset"]["shards"] = serde_json::Value::Array(Vec::new());
    });
    std::fs::remove_file(out.join("samples-000003.tar")).expect("rm");
    synth_ok(&[
        "generate",
        "--quiet",
        "--resume",
        "--out",
        out.to_str().expect("utf-8"),
        "--format",
        "webdataset",
        "--shard-size",
        "3",
    ]);
    assert_same_tree(&full, &out);

    // The run's own --shard-size is accepted with --resume, another is refused with a diff.
    let output = synth(&[
        "generate",
        "--resume",
        "--out",
        out.to_str().expect("utf-8"),
        "--shard-size",
        "4",
    ]);
    assert_eq!(output.status.code(), Some(2));
    let err = stderr(&output);
    assert!(
        err.contains(
            "--format (manifest webdataset --shard-size 3, given webdataset --shard-size 4)"
        ),
        "{err}"
    );
}

#[test]
fn bad_flags_stop_before_anything_is_written() {
    let dir = TempDir::new("wds-flags");
    let out = dir.path().join("out");
    let out_s = out.to_str().expect("utf-8");
    for (args, words) in [
        (vec!["--shard-size", "4"], "only with --format webdataset"),
        (
            vec!["--format", "webdataset", "--shard-size", "0"],
            "must be a positive integer",
        ),
        (
            vec!["--format", "webdataset", "--shard-size", "-3"],
            "must be a positive integer",
        ),
        (
            vec!["--format", "webdataset", "--shard-size", "1000001"],
            "at most 1000000 samples",
        ),
        (vec!["--format", "zip"], "invalid value 'zip'"),
    ] {
        let mut all = vec!["generate", "--n", "2", "--out", out_s];
        all.extend(&args);
        let output = synth(&all);
        assert_eq!(output.status.code(), Some(2), "{args:?}");
        let err = stderr(&output);
        assert!(err.contains(words), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
}

#[test]
fn overwrite_replaces_a_webdataset_run_and_refuses_foreign_files() {
    let dir = TempDir::new("wds-overwrite");
    let out = dir.path().join("out");
    generate_into(&out, &[]);
    let before = tree(&out);
    std::fs::write(out.join("notes.txt"), b"mine").expect("write");
    let mut args = vec![
        "generate",
        "--out",
        out.to_str().expect("utf-8"),
        "--overwrite",
    ];
    args.extend_from_slice(&RUN);
    let output = synth(&args);
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).contains("notes.txt"), "{}", stderr(&output));
    std::fs::remove_file(out.join("notes.txt")).expect("rm");
    assert_eq!(tree(&out), before, "a refused overwrite touched the run");
    // A directory-layout run replaces the webdataset one, every .tar removed.
    synth_ok(&[
        "generate",
        "--quiet",
        "--out",
        out.to_str().expect("utf-8"),
        "--overwrite",
        "--n",
        "2",
        "--size",
        "32x24",
    ]);
    assert!(!out.join("samples-000000.tar").exists());
    assert!(out.join("annotations.jsonl").exists());
}

#[test]
fn a_full_disk_or_unwritable_folder_leaves_only_whole_shards() {
    let dir = TempDir::new("wds-enospc");
    // An unwritable output: one line, exit 2, nothing written. (Root ignores permissions,
    // so this half runs only as another user.)
    let locked = dir.path().join("locked");
    std::fs::create_dir_all(&locked).expect("mkdir");
    let mut perms = std::fs::metadata(&locked).expect("meta").permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perms, 0o555);
    std::fs::set_permissions(&locked, perms).expect("chmod");
    if std::fs::write(locked.join("probe"), b"").is_err() {
        let out = locked.join("ds");
        let mut args = vec!["generate", "--out", out.to_str().expect("utf-8")];
        args.extend_from_slice(&RUN);
        let output = synth(&args);
        assert_eq!(output.status.code(), Some(2));
        assert!(
            stderr(&output).contains("not writable"),
            "{}",
            stderr(&output)
        );
        assert!(!out.exists());
    } else {
        let _ = std::fs::remove_file(locked.join("probe"));
    }

    let mount = dir.path().join("small");
    std::fs::create_dir_all(&mount).expect("mkdir");
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=600k", "tmpfs"])
        .arg(&mount)
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        eprintln!("skipping the full-disk half: cannot mount a small tmpfs here (needs root)");
        return;
    }
    struct Unmount<'a>(&'a Path);
    impl Drop for Unmount<'_> {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg(self.0).status();
        }
    }
    let _unmount = Unmount(&mount);
    let out = mount.join("ds");
    let output = synth(&[
        "generate",
        "--quiet",
        "--out",
        out.to_str().expect("utf-8"),
        "--n",
        "200",
        "--size",
        "96x72",
        "--seed",
        "21",
        "--format",
        "webdataset",
        "--shard-size",
        "4",
    ]);
    assert_eq!(output.status.code(), Some(2));
    let err = stderr(&output);
    assert!(err.contains("No space left on device"), "{err}");
    assert!(err.contains("--resume"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    // No temporary file stays, and every shard there is whole: it lists exactly its 4 samples,
    // each ending in its annotation line.
    let mut whole = 0;
    for entry in std::fs::read_dir(&out).expect("dir") {
        let name = entry
            .expect("entry")
            .file_name()
            .to_string_lossy()
            .into_owned();
        assert!(!name.ends_with(".partial"), "{name} left behind");
        if let Some(index) = name
            .strip_prefix("samples-")
            .and_then(|n| n.strip_suffix(".tar"))
        {
            let index: usize = index.parse().expect("index");
            let members = tar_members(&out.join(&name));
            assert_eq!(members.len(), 4 * 5, "{name}");
            for (k, sample) in members.chunks(5).enumerate() {
                let mut line = String::new();
                sample[4]
                    .1
                    .as_slice()
                    .read_to_string(&mut line)
                    .expect("utf-8");
                let record: serde_json::Value = serde_json::from_str(&line).expect("json");
                assert_eq!(record["image_id"], index * 4 + k);
            }
            whole += 1;
        }
    }
    eprintln!("{whole} whole shards before the disk filled");
}
