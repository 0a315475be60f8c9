//! Scale-out and crash safety: shards merge into the single run's bytes, a run killed at any
//! moment resumes into the uninterrupted run's bytes, SIGINT stops cleanly, and a full disk
//! stops with a clear error and a resumable dataset.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::util::{
    TempDir, TestCommand, assert_same_tree, edit_manifest, interrupt_after, stderr, synth,
    synth_ok, tree,
};

const RUN: [&str; 6] = ["--n", "12", "--size", "96x72", "--seed", "21"];

fn generate_into(out: &Path, extra: &[&str]) {
    let mut args = vec!["generate", "--quiet", "--out", out.to_str().expect("utf-8")];
    args.extend_from_slice(&RUN);
    args.extend_from_slice(extra);
    synth_ok(&args);
}

fn spawn_generate(out: &Path) -> std::process::Child {
    TestCommand::new(&["generate", "--quiet", "--out"])
        .arg(out)
        .args(&RUN)
        .spawn()
}

#[test]
fn three_shards_merge_into_the_single_run() {
    let dir = TempDir::new("shards");
    let single = dir.path().join("single");
    generate_into(&single, &[]);
    let mut shard_dirs = Vec::new();
    for k in 0..3 {
        let out = dir.path().join(format!("shard{k}"));
        generate_into(&out, &["--shard", &format!("{k}/3")]);
        shard_dirs.push(out);
    }
    let merged = dir.path().join("merged");
    let mut args = vec!["merge", "--quiet", "--out", merged.to_str().expect("utf-8")];
    // Any order on the command line.
    for d in shard_dirs.iter().rev() {
        args.push(d.to_str().expect("utf-8"));
    }
    synth_ok(&args);
    assert_same_tree(&single, &merged);

    // A missing shard is refused, naming what is missing.
    let partial = dir.path().join("partial");
    let output = synth(&[
        "merge",
        "--out",
        partial.to_str().expect("utf-8"),
        shard_dirs[0].to_str().expect("utf-8"),
        shard_dirs[2].to_str().expect("utf-8"),
    ]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("missing shards [1]"),
        "{}",
        stderr(&output)
    );
}

#[test]
fn shards_from_the_environment() {
    let dir = TempDir::new("shard-env");
    let direct = dir.path().join("direct");
    generate_into(&direct, &["--shard", "2/4"]);
    for (vars, extra) in [
        (vec![("JOB_COMPLETION_INDEX", "2")], vec!["--shards", "4"]),
        (
            vec![
                ("SLURM_ARRAY_TASK_ID", "3"),
                ("SLURM_ARRAY_TASK_MIN", "1"),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
            ],
            vec![],
        ),
    ] {
        let out = dir.path().join(vars[0].0);
        let mut args = vec!["generate", "--quiet", "--shard-from-env"];
        args.extend(["--out", out.to_str().expect("utf-8")]);
        args.extend_from_slice(&RUN);
        args.extend(extra);
        let mut command = TestCommand::new(&args).env_remove("JOB_COMPLETION_INDEX");
        for (key, value) in vars.iter().copied() {
            command = command.env(key, value);
        }
        let output = command.output();
        assert!(output.status.success(), "{}", stderr(&output));
        assert_same_tree(&direct, &out);
    }
    let output = synth(&["generate", "--shard", "4/4", "--out", "/nonexistent-x"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).contains("0..N"), "{}", stderr(&output));
}

#[test]
fn killed_runs_resume_into_the_uninterrupted_bytes() {
    let dir = TempDir::new("resume");
    let full = dir.path().join("full");
    generate_into(&full, &[]);
    // Kill moments spread from device start-up to the last samples.
    for (k, delay_ms) in [40u64, 350, 900, 1600].into_iter().enumerate() {
        let out = dir.path().join(format!("killed{k}"));
        let mut child = spawn_generate(&out);
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill(); // SIGKILL; the run may already have finished.
        let _ = child.wait();
        if !out.join("manifest.json").exists() {
            // Killed before the run had begun writing: start it again from scratch.
            generate_into(&out, &["--overwrite"]);
        } else {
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
}

#[test]
fn a_torn_annotation_line_and_temporary_files_are_repaired() {
    let dir = TempDir::new("torn");
    let full = dir.path().join("full");
    generate_into(&full, &[]);
    let out = dir.path().join("torn");
    generate_into(&out, &[]);
    // Simulate a crash mid-write: keep 5 lines and half of the 6th, drop a sample file, and
    // leave a temporary file behind; mark the manifest unfinished.
    let annotations = std::fs::read_to_string(out.join("annotations.jsonl")).expect("read");
    let lines: Vec<&str> = annotations.lines().collect();
    let mut torn = lines[..5].join("\n");
    torn.push('\n');
    torn.push_str(&lines[5][..lines[5].len() / 2]);
    std::fs::write(out.join("annotations.jsonl"), torn).expect("write");
    std::fs::remove_file(out.join("lf/000004.exr")).expect("remove");
    std::fs::write(out.join("rgb/000007.png.partial"), b"half").expect("write");
    let manifest = std::fs::read_to_string(out.join("manifest.json")).expect("read");
    std::fs::write(
        out.join("manifest.json"),
        manifest.replace("\"complete\": true", "\"complete\": false"),
    )
    .expect("write");
    synth_ok(&[
        "generate",
        "--quiet",
        "--resume",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_same_tree(&full, &out);
}

#[test]
fn sigint_stops_cleanly_and_resumes() {
    let dir = TempDir::new("sigint");
    let full = dir.path().join("full");
    generate_into(&full, &[]);
    let out = dir.path().join("interrupted");
    let child = spawn_generate(&out);
    // Wait until the first samples are written, then interrupt.
    for _ in 0..200 {
        let lines = std::fs::read_to_string(out.join("annotations.jsonl")).unwrap_or_default();
        if lines.lines().count() >= 2 {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill -INT");
    assert!(status.success());
    let output = child.wait_with_output().expect("wait");
    // 130 when interrupted; 0 if the run had already finished.
    assert!(
        matches!(output.status.code(), Some(130) | Some(0)),
        "exit {:?}",
        output.status.code()
    );
    if output.status.code() == Some(130) {
        let manifest = std::fs::read_to_string(out.join("manifest.json")).expect("manifest");
        assert!(manifest.contains("\"complete\": false"));
        assert!(tree(&out).iter().all(|(p, _)| !p.ends_with(".partial")));
    }
    synth_ok(&[
        "generate",
        "--quiet",
        "--resume",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_same_tree(&full, &out);
}

#[test]
fn a_full_disk_stops_with_a_clear_error_and_a_resumable_dataset() {
    let dir = TempDir::new("enospc");
    let mount = dir.path().join("small");
    std::fs::create_dir_all(&mount).expect("mkdir");
    let mounted = Command::new("mount")
        .args([
            "-t",
            "tmpfs",
            "-o",
            "size=400k",
            "tmpfs",
            mount.to_str().expect("utf-8"),
        ])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        eprintln!("skipping the full-disk test: cannot mount a small tmpfs here (needs root)");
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
        "400",
        "--size",
        "96x72",
        "--seed",
        "21",
    ]);
    assert_eq!(output.status.code(), Some(2));
    let err = stderr(&output);
    assert!(err.contains("No space left on device"), "{err}");
    assert!(err.contains("--resume"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    // What is there is a consistent prefix: every complete annotation line names a sample whose
    // files decode (the disk may have filled in the middle of the last line, which --resume cuts).
    let text = std::fs::read_to_string(out.join("annotations.jsonl")).unwrap_or_default();
    let complete_lines = text.split_inclusive('\n').filter(|l| l.ends_with('\n'));
    for line in complete_lines {
        let a: synth::dataset::ImageAnnotation = serde_json::from_str(line).expect("record");
        synth::verify::check_sample(&out, &a).expect("annotated samples are complete");
    }
}

fn resume_args(out: &Path) -> Vec<&str> {
    vec![
        "generate",
        "--quiet",
        "--resume",
        "--out",
        out.to_str().expect("utf-8"),
    ]
}

fn spawn_resume(out: &Path) -> std::process::Child {
    TestCommand::new(&resume_args(out)).spawn()
}

/// Waits until `pid` holds the lock of `out` (its lock file names it); false if it exits first.
fn wait_for_lock(out: &Path, child: &mut std::process::Child) -> bool {
    let holder = format!("pid {}:", child.id());
    for _ in 0..1000 {
        let text = std::fs::read_to_string(out.join(".synth-lock")).unwrap_or_default();
        if text.starts_with(&holder) {
            return true;
        }
        if child.try_wait().expect("try_wait").is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

#[test]
fn a_second_writer_fails_at_once_naming_the_holder() {
    let dir = TempDir::new("lock");
    let full = dir.path().join("full");
    generate_into(&full, &[]);
    let out = dir.path().join("out");
    generate_into(&out, &[]);
    interrupt_after(&out, 2);
    let before = tree(&out);

    // A holder that never lets go: this test process.
    let lock_path = out.join(".synth-lock");
    let mut lock = std::fs::File::create(&lock_path).expect("create lock");
    lock.try_lock().expect("lock");
    std::io::Write::write_all(&mut lock, b"pid 4242: synth generate --resume (holder)\n")
        .expect("write");
    for args in [
        resume_args(&out),
        vec![
            "generate",
            "--out",
            out.to_str().expect("utf-8"),
            "--overwrite",
            "--n",
            "2",
        ],
    ] {
        let started = std::time::Instant::now();
        let output = synth(&args);
        let err = stderr(&output);
        assert_eq!(output.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("in use by pid 4242: synth generate --resume"),
            "{err}"
        );
        assert_eq!(err.trim().lines().count(), 1, "not one line: {err}");
        // Without waiting for the device: the lock comes first.
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{:?}",
            started.elapsed()
        );
        let now: Vec<_> = tree(&out)
            .into_iter()
            .filter(|(p, _)| p != ".synth-lock")
            .collect();
        assert!(now == before, "{args:?}: the locked dataset changed");
    }
    drop(lock);
    std::fs::remove_file(&lock_path).expect("remove");

    // Two real resumes at once: the second fails naming the first, which finishes exactly.
    let mut conclusive = false;
    for _ in 0..3 {
        let mut first = spawn_resume(&out);
        if wait_for_lock(&out, &mut first) {
            let output = synth(&resume_args(&out));
            let still_running = first.try_wait().expect("try_wait").is_none();
            if still_running || output.status.code() == Some(2) {
                let err = stderr(&output);
                assert_eq!(output.status.code(), Some(2), "{err}");
                assert!(
                    err.contains(&format!("in use by pid {}:", first.id())),
                    "{err}"
                );
                assert!(err.contains("--resume"), "{err}");
                conclusive = true;
            }
        }
        assert!(first.wait().expect("wait").success());
        assert_same_tree(&full, &out);
        if conclusive {
            break;
        }
        interrupt_after(&out, 2);
    }
    assert!(
        conclusive,
        "the first resume never held the lock while the second ran"
    );
}

#[test]
fn a_killed_holder_leaves_no_lock() {
    let dir = TempDir::new("lock-kill");
    let full = dir.path().join("full");
    generate_into(&full, &[]);
    let out = dir.path().join("out");
    generate_into(&out, &[]);
    interrupt_after(&out, 1);
    let mut holder = spawn_resume(&out);
    let held = wait_for_lock(&out, &mut holder);
    let _ = holder.kill(); // SIGKILL: the lock file may stay, the OS lock does not.
    let _ = holder.wait();
    if held {
        assert!(out.join(".synth-lock").exists() || out.join("manifest.json").exists());
    }
    synth_ok(&resume_args(&out));
    assert_same_tree(&full, &out);
}

#[test]
fn an_interrupted_merge_is_replaced_with_overwrite() {
    let dir = TempDir::new("merge-again");
    let single = dir.path().join("single");
    generate_into(&single, &[]);
    let mut shards = Vec::new();
    for k in 0..2 {
        let out = dir.path().join(format!("shard{k}"));
        generate_into(&out, &["--shard", &format!("{k}/2")]);
        shards.push(out.to_str().expect("utf-8").to_owned());
    }
    let merged = dir.path().join("merged");
    let merge = |extra: &[&str]| {
        let mut args = vec!["merge", "--quiet", "--out", merged.to_str().expect("utf-8")];
        args.extend_from_slice(extra);
        args.extend(shards.iter().map(String::as_str));
        synth(&args)
    };
    assert!(merge(&[]).status.success());
    // As a merge killed part way leaves it: the manifest unfinished, lines and files missing,
    // a torn copy.
    interrupt_after(&merged, 5);
    std::fs::remove_file(merged.join("rgb/000009.png")).expect("remove");
    std::fs::write(merged.join("lf/000008.exr"), b"torn").expect("write");
    let output = merge(&[]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("--overwrite"),
        "{}",
        stderr(&output)
    );
    assert!(merge(&["--overwrite"]).status.success());
    assert_same_tree(&single, &merged);
    // A file synth did not write stops the merge before anything is removed.
    std::fs::write(merged.join("rgb/holiday.jpg"), b"mine").expect("write");
    let before = tree(&merged);
    let output = merge(&["--overwrite"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("rgb/holiday.jpg"),
        "{}",
        stderr(&output)
    );
    assert!(tree(&merged) == before);
}

#[test]
fn resume_accepts_the_runs_own_flags_and_refuses_others_with_a_diff() {
    let dir = TempDir::new("resume-flags");
    let full = dir.path().join("full");
    generate_into(&full, &[]);
    let out = dir.path().join("out");
    generate_into(&out, &[]);
    interrupt_after(&out, 4);
    let before = tree(&out);
    let out_str = out.to_str().expect("utf-8");
    let mut differing = vec!["generate", "--resume", "--out", out_str];
    differing.extend([
        "--n",
        "13",
        "--seed",
        "21",
        "--size",
        "96x72",
        "--lf-precision",
        "f16",
    ]);
    let output = synth(&differing);
    let err = stderr(&output);
    assert_eq!(output.status.code(), Some(2), "{err}");
    assert!(err.contains("--n (manifest 12, given 13)"), "{err}");
    assert!(
        err.contains("--lf-precision (manifest f32, given f16)"),
        "{err}"
    );
    assert!(
        !err.contains("--seed") && !err.contains("--size"),
        "equal flags are no difference: {err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(tree(&out) == before);
    // The original command line with --resume added continues the run.
    let mut same = vec![
        "generate",
        "--quiet",
        "--resume",
        "--out",
        out_str,
        "--category",
        "chair",
    ];
    same.extend_from_slice(&RUN);
    synth_ok(&same);
    assert_same_tree(&full, &out);
}

#[test]
fn merging_a_folder_that_is_not_a_shard_says_so() {
    let dir = TempDir::new("merge-not-a-dataset");
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    let output = synth(&[
        "merge",
        "--out",
        dir.path().join("merged").to_str().expect("utf-8"),
        empty.to_str().expect("utf-8"),
    ]);
    assert_eq!(output.status.code(), Some(2));
    let err = stderr(&output);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("not a synth dataset (no manifest.json)"),
        "{err}"
    );
    assert!(
        !dir.path().join("merged").exists(),
        "nothing written: {err}"
    );
}

#[test]
fn a_format_1_dataset_is_not_resumed_with_other_samples() {
    // Format 1 seeded its samples by the run seed and the index alone; continuing it with
    // draw-keyed seeds would mix two runs in one dataset, so resume refuses, touching nothing.
    let dir = TempDir::new("resume-format-1");
    let out = dir.path().join("out");
    generate_into(&out, &[]);
    interrupt_after(&out, 4);
    edit_manifest(&out, |manifest| {
        manifest["format_version"] = 1.into();
        manifest.as_object_mut().expect("object").remove("draw_key");
    });
    let before = tree(&out);
    let output = synth(&resume_args(&out));
    let err = stderr(&output);
    assert_eq!(output.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("format_version 1"), "{err}");
    assert!(err.contains("manifest.json"), "{err}");
    assert!(tree(&out) == before);
}

#[test]
fn a_changed_draw_key_is_not_resumed() {
    let dir = TempDir::new("resume-draw-key");
    let out = dir.path().join("out");
    generate_into(&out, &[]);
    interrupt_after(&out, 4);
    edit_manifest(&out, |manifest| {
        manifest["draw_key"] = "0123456789abcdef".into();
    });
    let before = tree(&out);
    let output = synth(&resume_args(&out));
    let err = stderr(&output);
    assert_eq!(output.status.code(), Some(2), "{err}");
    assert!(err.contains("draw key is 0123456789abcdef"), "{err}");
    assert!(tree(&out) == before);
}
