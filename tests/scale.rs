//! Scale-out and crash safety: shards merge into the single run's bytes, a run killed at any
//! moment resumes into the uninterrupted run's bytes, SIGINT stops cleanly, and a full disk
//! stops with a clear error and a resumable dataset.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::util::{TempDir, stderr, synth, tree};

const RUN: [&str; 6] = ["--n", "12", "--size", "96x72", "--seed", "21"];

fn run_ok(args: &[&str]) {
    let output = synth(args);
    assert!(
        output.status.success(),
        "synth {args:?}: {}",
        stderr(&output)
    );
}

fn generate_into(out: &Path, extra: &[&str]) {
    let mut args = vec!["generate", "--quiet", "--out", out.to_str().expect("utf-8")];
    args.extend_from_slice(&RUN);
    args.extend_from_slice(extra);
    run_ok(&args);
}

fn assert_same_tree(expected: &Path, actual: &Path) {
    let (a, b) = (tree(expected), tree(actual));
    let names = |t: &[(String, Vec<u8>)]| t.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b), "different files");
    for ((path, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{path} differs");
    }
}

fn spawn_generate(out: &Path) -> std::process::Child {
    let mut args = vec!["generate", "--quiet", "--out", out.to_str().expect("utf-8")];
    args.extend_from_slice(&RUN);
    Command::new(env!("CARGO_BIN_EXE_synth"))
        .args(&args)
        .env("NODEVICE_SELECT", "1")
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn synth")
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
    run_ok(&args);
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
        let output = Command::new(env!("CARGO_BIN_EXE_synth"))
            .args(&args)
            .envs(vars.iter().copied())
            .env_remove("JOB_COMPLETION_INDEX")
            .env("NODEVICE_SELECT", "1")
            .envs(vars.iter().copied())
            .output()
            .expect("run");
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
            run_ok(&[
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
    run_ok(&[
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
    run_ok(&[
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
