//! Helpers shared by the integration tests: temporary directories and `synth` invocations.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU64, Ordering};
use synth::mesh::{Material, Mesh};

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

/// The file set `root`'s manifest records under `key` (`environments`, `distractor_files`):
/// the record itself and the relative paths of its files, in the recorded order.
pub fn recorded_file_set(root: &Path, key: &str) -> (serde_json::Value, Vec<String>) {
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(root.join("manifest.json")).expect("manifest"))
            .expect("json");
    let recorded = manifest[key].clone();
    let files = recorded["files"]
        .as_array()
        .expect("files")
        .iter()
        .map(|f| f["path"].as_str().expect("path").to_owned())
        .collect();
    (recorded, files)
}

/// Rewrites `root`'s manifest through `edit`.
pub fn edit_manifest(root: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = root.join("manifest.json");
    let mut manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).expect("manifest")).expect("json");
    edit(&mut manifest);
    std::fs::write(&path, serde_json::to_vec_pretty(&manifest).expect("json")).expect("write");
}

/// Turns the finished run in `out` into one interrupted after `done` samples: the later
/// annotation lines cut, the manifest provisional (`complete: false`, no models yet).
pub fn interrupt_after(out: &Path, done: usize) {
    let annotations = std::fs::read_to_string(out.join("annotations.jsonl")).expect("read");
    let kept: String = annotations
        .lines()
        .take(done)
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(out.join("annotations.jsonl"), kept).expect("write");
    edit_manifest(out, |manifest| {
        manifest["complete"] = false.into();
        manifest["models"] = serde_json::Value::Array(Vec::new());
    });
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

/// CRC-32 (IEEE) of a PNG chunk's type and data.
fn png_crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// A PNG that claims `width x height` pixels (bit depth and colour type as given) with a few
/// bytes of image data: under 100 bytes, whatever it claims. Decoding it would fail on the
/// data, so only a bound checked from the header refuses it with the size in the message.
pub fn png_bomb(width: u32, height: u32, bit_depth: u8, color_type: u8) -> Vec<u8> {
    let mut bytes = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8; 4], data: &[u8]| {
        bytes.extend((data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend(data);
        bytes.extend(&body);
        bytes.extend(png_crc32(&body).to_be_bytes());
    };
    let mut header = Vec::new();
    header.extend(width.to_be_bytes());
    header.extend(height.to_be_bytes());
    header.extend([bit_depth, color_type, 0, 0, 0]);
    chunk(b"IHDR", &header);
    chunk(b"IDAT", &[0x78, 0x9C, 0x03, 0x00]);
    chunk(b"IEND", &[]);
    bytes
}

/// A UV sphere of radius `r` with `rings x segments` quads (2 triangles each, outward winding,
/// analytic normals) in one material.
pub fn uv_sphere(r: f32, rings: u32, segments: u32, material: Material) -> Mesh {
    let mut mesh = Mesh {
        materials: vec![material],
        ..Default::default()
    };
    for i in 0..=rings {
        let theta = std::f32::consts::PI * i as f32 / rings as f32;
        for j in 0..=segments {
            let phi = std::f32::consts::TAU * j as f32 / segments as f32;
            let n = [
                theta.sin() * phi.cos(),
                theta.cos(),
                theta.sin() * phi.sin(),
            ];
            mesh.positions.push(n.map(|c| c * r));
            mesh.normals.push(n);
        }
    }
    let row = segments + 1;
    for i in 0..rings {
        for j in 0..segments {
            let (a, b, c, d) = (
                i * row + j,
                i * row + j + 1,
                (i + 1) * row + j,
                (i + 1) * row + j + 1,
            );
            for t in [[a, b, c], [b, d, c]] {
                mesh.triangles.push(t);
                mesh.triangle_materials.push(0);
            }
        }
    }
    mesh
}
