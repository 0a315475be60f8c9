//! `synth models export`, run as a binary: the files it writes read back through tobj and
//! gltf as the pool models of the run seed, and bad input fails with one line, a non-zero exit
//! code and no files.

use std::fs;
use std::path::Path;
use std::process::Output;

use synth::category::Category;
use synth::mesh::obj::obj_material_name;
use synth::procedural;

use crate::util::{TempDir, synth};

/// Largest allowed difference of a position read back from a file, metres.
const POSITION_TOLERANCE_M: f32 = 1e-6;

fn export(out: &Path, extra: &[&str]) -> Output {
    let out = out.to_str().expect("utf-8 path");
    let mut args = vec!["models", "export", "--out", out, "--quiet"];
    args.extend_from_slice(extra);
    synth(&args)
}

/// Sorted names of the entries of `dir`.
fn listing(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = fs::read_dir(dir)
        .expect("read the directory")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// Asserts a failed run: non-zero exit, one line on stderr containing `needle`.
fn assert_fails_with(output: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !output.status.success(),
        "expected failure, stderr: {stderr}"
    );
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    assert!(stderr.contains(needle), "'{needle}' not in: {stderr}");
}

#[test]
fn obj_export_reads_back_through_tobj_as_the_pool_models() {
    let tmp = TempDir::new("models-obj");
    let dir = tmp.path();
    let out = dir.join("chairs");
    let output = export(&out, &["--category", "chair", "--n", "3", "--seed", "9"]);
    assert!(output.status.success(), "{output:?}");
    assert_eq!(
        listing(&out),
        [
            "chair-0000.mtl",
            "chair-0000.obj",
            "chair-0001.mtl",
            "chair-0001.obj",
            "chair-0002.mtl",
            "chair-0002.obj"
        ]
    );
    for index in 0..3 {
        let model = procedural::pool_model(Category::Chair, 9, index);
        let path = out.join(format!(
            "{}.obj",
            procedural::model_id(Category::Chair, index)
        ));
        let (models, materials) = tobj::load_obj(
            &path,
            &tobj::LoadOptions {
                single_index: true,
                ..Default::default()
            },
        )
        .expect("tobj reads the export");
        let materials = materials.expect("tobj reads the MTL next to it");
        let names: Vec<String> = materials.iter().map(|m| m.name.clone()).collect();
        let expected: Vec<String> = model
            .mesh
            .materials
            .iter()
            .map(|m| obj_material_name(&m.name))
            .collect();
        assert_eq!(names, expected);
        let triangles: usize = models.iter().map(|m| m.mesh.indices.len() / 3).sum();
        assert_eq!(triangles, model.mesh.triangle_count());
        // Every position read back is one of the model's, to within the tolerance.
        for piece in &models {
            for p in piece.mesh.positions.chunks(3) {
                assert!(
                    model
                        .mesh
                        .positions
                        .iter()
                        .any(|q| (0..3).all(|a| (p[a] - q[a]).abs() <= POSITION_TOLERANCE_M)),
                    "position {p:?} is not in the model"
                );
            }
        }
    }
}

#[test]
fn glb_export_reads_back_through_gltf_for_every_category() {
    let tmp = TempDir::new("models-glb");
    let dir = tmp.path();
    for category in Category::ALL {
        let out = dir.join(category.name());
        let output = export(
            &out,
            &[
                "--category",
                category.name(),
                "--n",
                "2",
                "--format",
                "glb",
                "--seed",
                "5",
            ],
        );
        assert!(output.status.success(), "{output:?}");
        for index in 0..2 {
            let id = procedural::model_id(category, index);
            let model = procedural::pool_model(category, 5, index);
            let (document, buffers, _) =
                gltf::import(out.join(format!("{id}.glb"))).expect("gltf imports the export");
            assert_eq!(
                document.nodes().next().and_then(|n| n.name()),
                Some(id.as_str())
            );
            let mesh = document.meshes().next().expect("one mesh");
            assert_eq!(mesh.name(), Some(model.variant.as_str()));
            let mut triangles = 0;
            for primitive in mesh.primitives() {
                let reader = primitive.reader(|b| Some(&buffers[b.index()]));
                let positions: Vec<[f32; 3]> =
                    reader.read_positions().expect("positions").collect();
                assert_eq!(positions, model.mesh.positions);
                triangles += reader.read_indices().expect("indices").into_u32().count() / 3;
            }
            assert_eq!(triangles, model.mesh.triangle_count(), "{id}");
        }
    }
}

#[test]
fn exports_repeat_byte_for_byte_and_follow_the_seed() {
    let tmp = TempDir::new("models-repeat");
    let dir = tmp.path();
    let read = |out: &Path| fs::read(out.join("bed-0001.glb")).expect("the export");
    for (name, seed) in [("a", "3"), ("b", "3"), ("c", "4")] {
        let output = export(
            &dir.join(name),
            &[
                "--category",
                "bed",
                "--n",
                "2",
                "--format",
                "glb",
                "--seed",
                seed,
            ],
        );
        assert!(output.status.success(), "{output:?}");
    }
    assert_eq!(read(&dir.join("a")), read(&dir.join("b")));
    assert_ne!(read(&dir.join("a")), read(&dir.join("c")));
}

#[test]
fn a_summary_line_is_printed_unless_quiet() {
    let tmp = TempDir::new("models-summary");
    let dir = tmp.path();
    let out = dir.join("sofas");
    let output = synth(&[
        "models",
        "export",
        "--category",
        "sofa",
        "--n",
        "2",
        "--out",
        out.to_str().expect("utf-8 path"),
    ]);
    assert!(output.status.success(), "{output:?}");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    assert!(
        stdout.starts_with("wrote 2 sofa models (OBJ + MTL)"),
        "{stdout}"
    );
}

#[test]
fn an_unknown_category_fails_and_writes_nothing() {
    let tmp = TempDir::new("models-unknown");
    let dir = tmp.path();
    let out = dir.join("out");
    let output = export(&out, &["--category", "lamp", "--n", "2"]);
    assert_fails_with(&output, "unknown category 'lamp'");
    assert!(!out.exists());
}

#[test]
fn zero_models_fails_and_writes_nothing() {
    let tmp = TempDir::new("models-zero");
    let dir = tmp.path();
    let out = dir.join("out");
    let output = export(&out, &["--category", "table", "--n", "0"]);
    assert_fails_with(&output, "--n must be at least 1");
    assert!(!out.exists());
}

#[test]
fn an_uncreatable_directory_fails_and_writes_nothing() {
    let tmp = TempDir::new("models-uncreatable");
    let dir = tmp.path();
    let file = dir.join("a-file");
    fs::write(&file, b"not a directory").expect("write a file");
    let output = export(&file.join("models"), &["--category", "car", "--n", "2"]);
    assert_fails_with(&output, "cannot create output directory");
    assert_eq!(listing(dir), ["a-file"]);

    let output = export(&file, &["--category", "car", "--n", "2"]);
    assert_fails_with(&output, "is not a directory");
    assert_eq!(fs::read(&file).expect("the file"), b"not a directory");
}

#[test]
fn existing_files_are_kept_unless_overwrite() {
    let tmp = TempDir::new("models-existing");
    let dir = tmp.path();
    let out = dir.join("out");
    fs::create_dir_all(&out).expect("create out");
    let existing = out.join("table-0001.glb");
    fs::write(&existing, b"keep me").expect("write a file");
    let args = ["--category", "table", "--n", "3", "--format", "glb"];
    let output = export(&out, &args);
    assert_fails_with(&output, "table-0001.glb already exists");
    assert_eq!(listing(&out), ["table-0001.glb"], "nothing else written");
    assert_eq!(fs::read(&existing).expect("the file"), b"keep me");

    let mut with_overwrite = args.to_vec();
    with_overwrite.push("--overwrite");
    let output = export(&out, &with_overwrite);
    assert!(output.status.success(), "{output:?}");
    assert_eq!(
        listing(&out),
        ["table-0000.glb", "table-0001.glb", "table-0002.glb"],
        "no staging directory left behind"
    );
    assert_ne!(fs::read(&existing).expect("the file"), b"keep me");
}

#[test]
fn export_help_documents_every_flag() {
    let output = synth(&["models", "export", "--help"]);
    assert!(output.status.success());
    let help = String::from_utf8_lossy(&output.stdout);
    for flag in [
        "--category",
        "--n",
        "--out",
        "--format",
        "--seed",
        "--overwrite",
        "--quiet",
    ] {
        assert!(help.contains(flag), "{flag} missing from:\n{help}");
    }
}

#[test]
fn inspect_counts_faces_repaired_for_an_out_of_range_texture_coordinate() {
    let tmp = TempDir::new("models-repaired-faces");
    let dir = tmp.path();
    // A quad split in two; the second face names texture coordinate 5 of 4, as one real
    // Sweet Home 3D model does.
    fs::write(
        dir.join("m.obj"),
        "v 0 0 0\nv 1 0 0\nv 1 1 0.5\nv 0 1 1\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n\
         f 1/1 2/2 3/3\nf 1/1 3/3 4/5\n",
    )
    .expect("write");
    let path = dir.join("m.obj");
    let output = synth(&[
        "models",
        "inspect",
        path.to_str().expect("utf-8"),
        "--scale-from",
        "file",
    ]);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains("faces repaired") && stdout.contains(": 1\n"),
        "{stdout}"
    );
    assert_eq!(
        stdout.matches("texture coordinate 5 of 4").count(),
        1,
        "one warning: {stdout}"
    );
    let json = synth(&[
        "models",
        "inspect",
        path.to_str().expect("utf-8"),
        "--scale-from",
        "file",
        "--json",
    ]);
    let value: serde_json::Value = serde_json::from_slice(&json.stdout).expect("json");
    assert_eq!(value["models"][0]["report"]["repaired_faces"], 1);
}
