//! Helpers shared by the integration tests: temporary directories and `synth` invocations.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU64, Ordering};

/// A directory removed when dropped.
pub struct TempDir(PathBuf);

impl TempDir {
    /// A fresh, empty directory named after the test.
    pub fn new(name: &str) -> Self {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let n = COUNTER.fetch_add(1, Ordering::SeqCst);
        let path =
            std::env::temp_dir().join(format!("synth-test-{name}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("create temp dir");
        Self(path)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A `synth` invocation under construction: arguments, environment, and the assertions a test
/// makes on how it ends. Every integration test starts synth through it.
pub struct TestCommand {
    command: Command,
    shown: Vec<String>,
}

impl TestCommand {
    /// `synth ARGS...`, with Mesa's device-select layer silenced.
    pub fn new(args: &[&str]) -> Self {
        let mut command = Command::new(env!("CARGO_BIN_EXE_synth"));
        command.args(args).env("NODEVICE_SELECT", "1");
        Self {
            command,
            shown: args.iter().map(|a| (*a).to_owned()).collect(),
        }
    }

    /// One more argument (a path, a number, a flag).
    pub fn arg(mut self, arg: impl AsRef<std::ffi::OsStr>) -> Self {
        self.shown.push(arg.as_ref().to_string_lossy().into_owned());
        self.command.arg(arg);
        self
    }

    /// More arguments.
    pub fn args(mut self, args: &[&str]) -> Self {
        for arg in args {
            self = self.arg(arg);
        }
        self
    }

    /// An environment variable for the run.
    pub fn env(mut self, key: &str, value: &str) -> Self {
        self.command.env(key, value);
        self
    }

    /// A variable removed from the run's environment.
    pub fn env_remove(mut self, key: &str) -> Self {
        self.command.env_remove(key);
        self
    }

    /// Starts it in the background, output discarded, for a test that stops it mid-way.
    pub fn spawn(mut self) -> std::process::Child {
        self.command
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("start synth")
    }

    /// Runs to the end and returns what happened, whatever it was.
    pub fn output(mut self) -> Output {
        self.command.output().expect("run synth")
    }

    /// Runs to the end, asserting success; returns the output.
    pub fn ok(self) -> Output {
        let shown = self.shown.join(" ");
        let output = self.output();
        assert!(
            output.status.success(),
            "synth {shown}: {}",
            stderr(&output)
        );
        output
    }
}

/// Runs the `synth` binary with arguments.
pub fn synth(args: &[&str]) -> Output {
    TestCommand::new(args).output()
}

/// Runs the `synth` binary with arguments, asserting success; returns the output.
pub fn synth_ok(args: &[&str]) -> Output {
    TestCommand::new(args).ok()
}

/// Stderr as text.
pub fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// Every file under `root` with its bytes, sorted by relative path.
pub fn tree(root: &Path) -> Vec<(String, Vec<u8>)> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<(String, Vec<u8>)>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir)
            .expect("read dir")
            .map(|e| e.expect("entry").path())
            .collect();
        entries.sort();
        for path in entries {
            if path.is_dir() {
                walk(root, &path, out);
            } else {
                let rel = path
                    .strip_prefix(root)
                    .expect("under root")
                    .to_string_lossy()
                    .into_owned();
                out.push((rel, std::fs::read(&path).expect("read file")));
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out
}

/// Runs `synth generate --out OUT --quiet EXTRA...`, asserting success.
pub fn generate(out: &Path, extra: &[&str]) {
    TestCommand::new(&["generate", "--quiet", "--out"])
        .arg(out)
        .args(extra)
        .ok();
}

/// Copies a file tree.
pub fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for entry in std::fs::read_dir(from).expect("read dir") {
        let path = entry.expect("entry").path();
        let target = to.join(path.file_name().expect("name"));
        if path.is_dir() {
            copy_tree(&path, &target);
        } else {
            std::fs::copy(&path, &target).expect("copy");
        }
    }
}

/// Asserts that two trees hold the same files with the same bytes.
pub fn assert_same_tree(expected: &Path, actual: &Path) {
    let (a, b) = (tree(expected), tree(actual));
    let names = |t: &[(String, Vec<u8>)]| t.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b), "different files");
    for ((path, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{path} differs");
    }
}
