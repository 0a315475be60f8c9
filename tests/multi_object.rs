//! Multi-object scenes: visibility against the masks, occlusion through the depth buffer, no
//! interpenetration, per-object round trips, determinism, the `--objects` errors, and the rest of
//! the pipeline (check, exports, preview) on a multi-object dataset.

use std::sync::Arc;

use nalgebra::{Rotation3, Vector3};
use rand::RngExt as _;
use synth::camera::{Intrinsics, Pose};
use synth::dataset::manifest::Manifest;
use synth::dataset::{ImageAnnotation, ModelRef, ObjectAnnotation, read_annotations};
use synth::generate::sample::{
    OCCLUDED_BELOW_VISIB_FRACT, PlacedObject, SampleInput, SamplePaths, annotate,
};
use synth::render::{BackendChoice, FrameSpec, Lighting, ObjectInstance, RenderedFrame, Renderer};
use synth::scene::SceneSpec;
use synth::seed::{rng_from_seed, sample_seed};
use synth::verify::{SampleFiles, load_sample_files};

use crate::render::cuboid;
use crate::util::{TempDir, generate, stderr, synth, tree};

/// Pixel tolerance of the location-field round trip.
const LF_TOLERANCE_PX: f64 = 0.01;
/// Relative tolerance of depth against `(R X + t).z`.
const DEPTH_TOLERANCE_REL: f64 = 1e-5;
/// `visib_fract` is a ratio of two counts: only rounding remains.
const VISIB_FRACT_TOLERANCE: f64 = 1e-12;
/// A location-field point of one object must lie this far outside every other object's box at
/// least (the layout keeps 5 cm between footprints; this only absorbs f32 rounding).
const INSIDE_OTHER_BOX_TOLERANCE_M: f64 = 1e-4;

/// A multi-object dataset of chairs, 2 to 4 per image.
fn multi_dataset(dir: &TempDir, name: &str, extra: &[&str]) -> std::path::PathBuf {
    let out = dir.path().join(name);
    let common = ["--size", "128x96", "--seed", "21", "--objects", "2..4"];
    generate(&out, &[&common[..], extra].concat());
    out
}

/// Per object with visible pixels: the largest location-field reprojection error (pixels) and
/// the largest relative depth error against `(R X + t).z`.
fn per_object_errors(a: &ImageAnnotation, files: &SampleFiles) -> Vec<(u32, f64, f64)> {
    let k = a.intrinsics();
    let w = a.width as usize;
    a.objects
        .iter()
        .map(|o| {
            let pose = o.pose();
            let (mut lf_px, mut depth_rel) = (0.0f64, 0.0f64);
            for (i, _) in files
                .ids
                .iter()
                .enumerate()
                .filter(|(_, id)| **id == o.instance_id)
            {
                let p = files.points[i];
                let x = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                let in_camera = pose.transform(&x);
                let uv = k.project(&in_camera).expect("in front of the camera");
                let (col, row) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
                lf_px = lf_px.max((uv.x - col).hypot(uv.y - row));
                let d = f64::from(files.depth[i]);
                depth_rel = depth_rel.max(((d - in_camera.z) / in_camera.z).abs());
            }
            (o.instance_id, lf_px, depth_rel)
        })
        .collect()
}

#[test]
fn visibility_agrees_with_the_masks_and_every_object_round_trips() {
    let dir = TempDir::new("multi-visibility");
    let out = multi_dataset(&dir, "d", &["--n", "8"]);
    let annotations = read_annotations(&out).expect("annotations");
    assert_eq!(annotations.len(), 8);
    let mut occluded_objects = 0;
    let mut counts = std::collections::BTreeSet::new();
    for a in &annotations {
        let n = a.objects.len();
        assert!((2..=4).contains(&n), "image {}: {n} objects", a.image_id);
        counts.insert(n);
        let ids: Vec<u32> = a.objects.iter().map(|o| o.instance_id).collect();
        assert_eq!(ids, (1..=n as u32).collect::<Vec<_>>(), "ids are 1..=k");
        let files = load_sample_files(&out, a).expect("files");
        for o in &a.objects {
            let in_mask = files.ids.iter().filter(|&&id| id == o.instance_id).count() as u64;
            let what = format!("image {} object {}", a.image_id, o.instance_id);
            assert_eq!(o.px_count_visib, in_mask, "{what}: px_count_visib");
            assert!(o.px_count_all >= o.px_count_visib, "{what}: all < visib");
            let ratio = if o.px_count_all > 0 {
                o.px_count_visib as f64 / o.px_count_all as f64
            } else {
                0.0
            };
            assert!(
                (o.visib_fract - ratio).abs() < VISIB_FRACT_TOLERANCE,
                "{what}"
            );
            assert_eq!(
                o.occluded,
                o.visib_fract < OCCLUDED_BELOW_VISIB_FRACT,
                "{what}"
            );
            assert_eq!(o.bbox_visible.is_none(), o.px_count_visib == 0, "{what}");
            occluded_objects += usize::from(o.px_count_visib < o.px_count_all);
        }
        assert!(
            files.ids.iter().all(|&id| id as usize <= n),
            "image {}: a mask id names no object",
            a.image_id
        );
        for (id, lf_px, depth_rel) in per_object_errors(a, &files) {
            let what = format!("image {} object {id}", a.image_id);
            assert!(lf_px < LF_TOLERANCE_PX, "{what}: LF round trip {lf_px} px");
            assert!(depth_rel < DEPTH_TOLERANCE_REL, "{what}: depth {depth_rel}");
        }
    }
    assert!(counts.len() > 1, "the object count varies: {counts:?}");
    assert!(
        occluded_objects > 0,
        "some object is partly hidden by another"
    );
}

/// Lighting for the constructed scenes.
fn lighting() -> Lighting {
    Lighting {
        direction_in_camera: [0.0, -0.6, -0.8],
        radiance: [0.8; 3],
        ambient: [0.2; 3],
    }
}

fn render(renderer: &mut Renderer, k: Intrinsics, objects: &[ObjectInstance]) -> RenderedFrame {
    renderer
        .render(&FrameSpec {
            intrinsics: k,
            lighting: lighting(),
            objects,
        })
        .expect("render")
}

#[test]
fn a_near_object_occludes_a_far_one() {
    let mut renderer = Renderer::new(BackendChoice::Auto).expect("renderer");
    let (near_dims, far_dims) = ([0.5f32, 0.6, 0.4], [0.8f32, 0.7, 0.5]);
    let (near_mesh, far_mesh) = (cuboid(near_dims), cuboid(far_dims));
    let near_model = renderer.upload(&near_mesh).expect("upload");
    let far_model = renderer.upload(&far_mesh).expect("upload");
    let k = Intrinsics::centred(150.0, 128, 96);
    // The far box is listed first: the depth buffer, not the draw order, decides.
    let far_pose = Pose::new(
        Rotation3::from_euler_angles(0.2, 0.5, 0.0),
        Vector3::new(0.15, 0.0, 4.0),
    );
    let near_pose = Pose::new(
        Rotation3::from_euler_angles(-0.1, -0.4, 0.1),
        Vector3::new(-0.1, 0.05, 2.5),
    );
    let (far_id, near_id) = (1u32, 2u32);
    let instances = [
        ObjectInstance::new(far_model, far_pose, far_id),
        ObjectInstance::new(near_model, near_pose, near_id),
    ];
    let both = render(&mut renderer, k, &instances);
    let far_alone = render(&mut renderer, k, &instances[..1]);
    let near_alone = render(&mut renderer, k, &instances[1..]);
    let count = |f: &RenderedFrame, id: u32| f.instance_ids.iter().filter(|&&i| i == id).count();
    let (far_all, near_all) = (count(&far_alone, far_id), count(&near_alone, near_id));
    assert_eq!(both.px_count_all, vec![far_all as u64, near_all as u64]);
    let (far_visib, near_visib) = (count(&both, far_id), count(&both, near_id));
    assert_eq!(near_visib, near_all, "the near box is unoccluded");
    assert!(
        far_visib < far_all && far_visib > 0,
        "the far box is partly hidden: {far_visib} of {far_all}"
    );

    let depth = |pose: &Pose, p: &[f32; 3]| {
        pose.transform(&Vector3::new(
            f64::from(p[0]),
            f64::from(p[1]),
            f64::from(p[2]),
        ))
        .z
    };
    let mut overlap = 0;
    for i in 0..both.instance_ids.len() {
        if far_alone.instance_ids[i] != far_id || near_alone.instance_ids[i] != near_id {
            continue;
        }
        overlap += 1;
        assert_eq!(
            both.instance_ids[i], near_id,
            "pixel {i}: id of the near box"
        );
        let (seen, near) = (&both.points_in_object[i], &near_alone.points_in_object[i]);
        assert!(
            (0..3).all(|c| (seen[c] - near[c]).abs() < 1e-6),
            "pixel {i}: the location field is the near box's: {seen:?} vs {near:?}"
        );
        let (z_seen, z_far) = (
            depth(&near_pose, seen),
            depth(&far_pose, &far_alone.points_in_object[i]),
        );
        assert!(z_seen < z_far, "pixel {i}: depth {z_seen} behind {z_far}");
    }
    assert_eq!(
        overlap,
        far_all - far_visib,
        "the hidden pixels are the overlap"
    );

    // The annotation of the constructed scene: visibility and `occluded` per object.
    let placed = |id: u32, mesh: synth::mesh::Mesh, dims: [f32; 3], pose: Pose| PlacedObject {
        instance_id: id,
        category: synth::Category::Chair,
        model: ModelRef {
            id: format!("box-{id}"),
            source: "test".into(),
        },
        mesh: Arc::new(mesh),
        dims: Vector3::from(dims.map(f64::from)),
        camera_from_object: pose,
    };
    let objects = [
        placed(far_id, far_mesh, far_dims, far_pose),
        placed(near_id, near_mesh, near_dims, near_pose),
    ];
    let background = vec![0u8; 128 * 96 * 3];
    let annotation = annotate(
        &SampleInput {
            image_id: 0,
            seed: 0,
            camera: synth::camera::CameraModel::ideal(&k),
            frame: &both,
            background_rgb: &background,
            objects: &objects,
            distractors: &[],
        },
        &SamplePaths::of(0),
    )
    .expect("annotate");
    let (far, near) = (&annotation.objects[0], &annotation.objects[1]);
    assert_eq!(
        (far.px_count_all, far.px_count_visib),
        (far_all as u64, far_visib as u64)
    );
    assert_eq!(far.occluded, far.visib_fract < OCCLUDED_BELOW_VISIB_FRACT);
    assert!((near.visib_fract - 1.0).abs() < VISIB_FRACT_TOLERANCE && !near.occluded);
}

/// The 3D box of an object in camera coordinates: centre, axes (columns), half extents.
fn camera_box(o: &ObjectAnnotation) -> (Vector3<f64>, [Vector3<f64>; 3], Vector3<f64>) {
    let pose = o.pose();
    let r = pose.rotation.matrix();
    (
        pose.translation,
        [0, 1, 2].map(|c| r.column(c).into_owned()),
        Vector3::from(o.dims) / 2.0,
    )
}

/// Whether two oriented boxes are disjoint, by the separating-axis test over the 15 candidate
/// axes (face normals of both, and the cross products of their edges).
fn boxes_disjoint(a: &ObjectAnnotation, b: &ObjectAnnotation) -> bool {
    let (ca, axes_a, ha) = camera_box(a);
    let (cb, axes_b, hb) = camera_box(b);
    let mut candidates: Vec<Vector3<f64>> = axes_a.iter().chain(&axes_b).copied().collect();
    for x in &axes_a {
        for y in &axes_b {
            let n = x.cross(y);
            if n.norm() > 1e-9 {
                candidates.push(n.normalize());
            }
        }
    }
    let radius = |axes: &[Vector3<f64>; 3], h: &Vector3<f64>, l: &Vector3<f64>| {
        (0..3).map(|i| h[i] * axes[i].dot(l).abs()).sum::<f64>()
    };
    candidates
        .iter()
        .any(|l| (cb - ca).dot(l).abs() > radius(&axes_a, &ha, l) + radius(&axes_b, &hb, l))
}

#[test]
fn generated_objects_never_interpenetrate() {
    let dir = TempDir::new("multi-disjoint");
    let out = dir.path().join("d");
    generate(
        &out,
        &[
            "--size",
            "128x96",
            "--seed",
            "4",
            "--objects",
            "5..9",
            "--n",
            "6",
        ],
    );
    let mut pairs = 0;
    let mut lf_points = 0;
    for a in read_annotations(&out).expect("annotations") {
        let files = load_sample_files(&out, &a).expect("files");
        for (i, oa) in a.objects.iter().enumerate() {
            for ob in &a.objects[i + 1..] {
                assert!(
                    boxes_disjoint(oa, ob),
                    "image {}: boxes of objects {} and {} intersect",
                    a.image_id,
                    oa.instance_id,
                    ob.instance_id
                );
                pairs += 1;
            }
        }
        // No location-field point of one object lies inside another object's box.
        for (id, p) in files.ids.iter().zip(&files.points) {
            let Some(owner) = a.objects.iter().find(|o| o.instance_id == *id) else {
                continue;
            };
            lf_points += 1;
            let x = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let in_camera = owner.pose().transform(&x);
            for other in a.objects.iter().filter(|o| o.instance_id != *id) {
                let pose = other.pose();
                let in_other = pose.rotation.inverse() * (in_camera - pose.translation);
                let half = Vector3::from(other.dims) / 2.0;
                let inside =
                    (0..3).all(|c| in_other[c].abs() < half[c] - INSIDE_OTHER_BOX_TOLERANCE_M);
                assert!(
                    !inside,
                    "image {}: a point of object {id} lies inside object {}'s box",
                    a.image_id, other.instance_id
                );
            }
        }
    }
    assert!(pairs >= 6 * 10, "{pairs} pairs checked");
    assert!(
        lf_points > 1000,
        "{lf_points} location-field points checked"
    );
}

#[test]
fn same_seed_same_bytes_for_multi_object_datasets() {
    let dir = TempDir::new("multi-determinism");
    let a = multi_dataset(&dir, "a", &["--n", "5", "--threads", "1"]);
    // Three encoders, and a model cache too small to keep a model past its own sample.
    let b = multi_dataset(
        &dir,
        "b",
        &["--n", "5", "--threads", "3", "--model-cache-mb", "0"],
    );
    let (ta, tb) = (tree(&a), tree(&b));
    assert_eq!(
        ta.iter().map(|(p, _)| p).collect::<Vec<_>>(),
        tb.iter().map(|(p, _)| p).collect::<Vec<_>>()
    );
    for ((path, x), (_, y)) in ta.iter().zip(&tb) {
        assert!(x == y, "{path} differs between runs with the same seed");
    }
    let c = dir.path().join("c");
    generate(
        &c,
        &[
            "--size",
            "128x96",
            "--seed",
            "22",
            "--objects",
            "2..4",
            "--n",
            "5",
        ],
    );
    let differs = ta
        .iter()
        .zip(&tree(&c))
        .any(|((p, x), (q, y))| p == q && p.starts_with("mask/") && x != y);
    assert!(differs, "another seed gives other masks");
}

#[test]
fn one_object_per_image_draws_the_model_index_then_the_view() {
    // The single-object path draws exactly one model index and one view, as before objects
    // per image existed, so datasets of one object per image stay byte-identical.
    let dir = TempDir::new("multi-single");
    let out = dir.path().join("d");
    generate(&out, &["--size", "96x80", "--seed", "13", "--n", "4"]);
    let scene = SceneSpec::preset("default")
        .expect("preset")
        .with_image_size(96, 80, "test")
        .expect("size");
    let manifest: Manifest =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).expect("manifest"))
            .expect("parse manifest");
    let draw_key = u64::from_str_radix(manifest.draw_key.as_deref().expect("draw key"), 16)
        .expect("16 hex digits");
    for a in read_annotations(&out).expect("annotations") {
        let seed = sample_seed(13, draw_key, a.image_id);
        assert_eq!(a.seed, seed, "the annotation records the sample's seed");
        let mut rng = rng_from_seed(seed);
        let index = rng.random_range(0..u64::from(scene.objects().procedural_models));
        let model = manifest
            .models
            .iter()
            .find(|m| m.pool_index == index)
            .expect("the drawn model is in the manifest");
        assert_eq!(a.objects.len(), 1);
        assert_eq!(a.objects[0].model.id, model.id);
        let view = scene.sample_view(&mut rng, Vector3::from(model.dims));
        assert_eq!(a.objects[0].pose(), view.pose, "image {}", a.image_id);
        assert_eq!(a.f_px, view.intrinsics.f_px);
    }
}

#[test]
fn objects_flag_errors_are_one_line() {
    let dir = TempDir::new("multi-errors");
    let out = dir.path().join("d");
    let out_str = out.to_str().expect("utf-8");
    for (value, expected) in [
        (
            "0..2",
            "objects.min = 0 is outside the allowed range [1, 16]",
        ),
        (
            "2..17",
            "objects.max = 17 is outside the allowed range [1, 16]",
        ),
        ("0", "objects.min = 0 is outside the allowed range [1, 16]"),
        ("4..2", "objects = [4, 2] has its minimum above its maximum"),
        (
            "two",
            "--objects two: expected MIN..MAX or N, e.g. 2..4 or 3",
        ),
        ("2..", "--objects 2..: expected MIN..MAX or N"),
        ("..3", "--objects ..3: expected MIN..MAX or N"),
        ("-1..3", "--objects -1..3: expected MIN..MAX or N"),
        ("2-4", "--objects 2-4: expected MIN..MAX or N"),
    ] {
        let flag = format!("--objects={value}");
        let output = synth(&["generate", "--out", out_str, "--n", "1", &flag]);
        assert!(!output.status.success(), "--objects {value} accepted");
        let err = stderr(&output);
        assert!(err.contains(expected), "--objects {value}: {err}");
        assert!(err.contains("--objects"), "--objects {value}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "--objects {value}: {err}");
        assert!(!out.exists(), "--objects {value}: wrote {}", out.display());
    }
    // --resume takes --objects only when it equals the run's; here there is no run.
    let output = synth(&["generate", "--resume", "--out", out_str, "--objects", "2"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("cannot read the run's manifest"),
        "{}",
        stderr(&output)
    );

    // The scene file: both keys, checked with their names.
    let spec = SceneSpec::from_toml_str(
        "objects = { category = \"chair\", min = 2, max = 4 }\n",
        "inline",
    )
    .expect("inline table");
    assert_eq!((spec.objects().min, spec.objects().max), (2, 4));
    let err = SceneSpec::from_toml_str("[objects]\nmin = 3\n", "m.toml").expect_err("3 > 1");
    assert_eq!(
        err.to_string(),
        "m.toml: objects = [3, 1] has its minimum above its maximum"
    );
    let err = SceneSpec::from_toml_str("[objects]\nmax = 40\n", "m.toml").expect_err("40");
    assert_eq!(
        err.to_string(),
        "m.toml: objects.max = 40 is outside the allowed range [1, 16]"
    );
}

#[test]
fn check_exports_and_preview_handle_multi_object_datasets() {
    let dir = TempDir::new("multi-pipeline");
    let out = multi_dataset(&dir, "d", &["--n", "4"]);
    let out_str = out.to_str().expect("utf-8");
    let output = synth(&["check", out_str, "--quiet"]);
    assert!(output.status.success(), "check: {}", stderr(&output));
    let annotations = read_annotations(&out).expect("annotations");
    let objects: usize = annotations.iter().map(|a| a.objects.len()).sum();
    let visible: usize = annotations
        .iter()
        .flat_map(|a| &a.objects)
        .filter(|o| o.px_count_visib > 0)
        .count();
    for format in ["coco", "pix3d", "bop", "nocs"] {
        let target = dir.path().join(format!("export-{format}"));
        let target_str = target.to_str().expect("utf-8");
        let output = synth(&["export", format, out_str, "--out", target_str]);
        assert!(
            output.status.success(),
            "export {format}: {}",
            stderr(&output)
        );
    }
    let coco: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("export-coco")).expect("coco.json"))
            .expect("parse coco");
    let coco_annotations = coco["annotations"].as_array().expect("annotations");
    assert_eq!(
        coco_annotations.len(),
        visible,
        "one COCO annotation per visible object"
    );
    let bop_gt: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.path().join("export-bop/train/000000/scene_gt.json"))
            .expect("scene_gt.json"),
    )
    .expect("parse scene_gt");
    let bop_poses: usize = bop_gt
        .as_object()
        .expect("object")
        .values()
        .map(|v| v.as_array().expect("list").len())
        .sum();
    assert_eq!(bop_poses, objects, "one BOP pose per object");
    let sheet = dir.path().join("preview.png");
    let output = synth(&[
        "preview",
        out_str,
        "--out",
        sheet.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(output.status.success(), "preview: {}", stderr(&output));
    assert!(sheet.is_file());
}

/// A scene mixing chairs, tables and sofas, 2 to 4 objects per image.
const MIXED_SCENE: &str = r#"
[image]
width = 128
height = 96

[objects]
category = "chair"
procedural_models = 6
min = 2
max = 4

[objects.mix]
chair = 2.0
table = 1.0
sofa = 1.0
"#;

#[test]
fn mixed_categories_share_images_check_and_resume_exactly() {
    let dir = TempDir::new("multi-mix");
    let scene = dir.path().join("mix.toml");
    std::fs::write(&scene, MIXED_SCENE).expect("write scene");
    let scene = scene.to_str().expect("utf-8");
    let whole = dir.path().join("whole");
    generate(&whole, &["--scene", scene, "--n", "10", "--seed", "5"]);

    let annotations = read_annotations(&whole).expect("annotations");
    let manifest: Manifest = serde_json::from_str(
        &std::fs::read_to_string(whole.join("manifest.json")).expect("manifest"),
    )
    .expect("manifest json");
    let mut categories = std::collections::BTreeSet::new();
    let mut mixed_images = 0;
    for a in &annotations {
        let in_image: std::collections::BTreeSet<_> =
            a.objects.iter().map(|o| o.category).collect();
        mixed_images += usize::from(in_image.len() > 1);
        for o in &a.objects {
            categories.insert(o.category);
            // Each object's model is a procedural model of its own category, with its dims.
            assert!(
                o.model.id.starts_with(&format!("{}-", o.category.name())),
                "{} is not a {} model",
                o.model.id,
                o.category.name()
            );
            let info = manifest
                .models
                .iter()
                .find(|m| m.id == o.model.id)
                .expect("model in the manifest");
            assert_eq!(info.category, o.category);
            assert_eq!(info.dims, o.dims);
        }
    }
    assert_eq!(categories.len(), 3, "categories drawn: {categories:?}");
    assert!(
        mixed_images >= 3,
        "only {mixed_images} images mix categories"
    );
    let output = synth(&["check", whole.to_str().expect("utf-8"), "--quiet"]);
    assert!(output.status.success(), "check: {}", stderr(&output));

    // An interrupted run (4 samples on disk, provisional manifest) resumes to the same bytes:
    // the models of the other categories are found again from their ids.
    let resumed = dir.path().join("resumed");
    generate(&resumed, &["--scene", scene, "--n", "10", "--seed", "5"]);
    let path = resumed.join("annotations.jsonl");
    let text = std::fs::read_to_string(&path).expect("annotations");
    let kept: String = text.lines().take(4).map(|l| format!("{l}\n")).collect();
    std::fs::write(&path, kept).expect("truncate");
    let manifest_path = resumed.join("manifest.json");
    let mut provisional: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest_path).expect("manifest"))
            .expect("json");
    provisional["complete"] = false.into();
    provisional["models"] = serde_json::json!([]);
    std::fs::write(
        &manifest_path,
        serde_json::to_vec_pretty(&provisional).expect("encode"),
    )
    .expect("write manifest");
    let output = synth(&[
        "generate",
        "--resume",
        "--out",
        resumed.to_str().expect("utf-8"),
    ]);
    assert!(output.status.success(), "resume: {}", stderr(&output));
    assert!(tree(&whole) == tree(&resumed), "resumed run differs");

    // A mix with --models, and a negative weight, are one-line errors.
    let models = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");
    let output = synth(&[
        "generate",
        "--scene",
        scene,
        "--models",
        models,
        "--out",
        dir.path().join("never").to_str().expect("utf-8"),
    ]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("[objects.mix]"),
        "{}",
        stderr(&output)
    );
    assert!(!dir.path().join("never").exists());
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, MIXED_SCENE.replace("table = 1.0", "table = -1.0")).expect("write");
    let output = synth(&[
        "generate",
        "--scene",
        bad.to_str().expect("utf-8"),
        "--out",
        dir.path().join("never").to_str().expect("utf-8"),
    ]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("objects.mix.table"),
        "{}",
        stderr(&output)
    );
}
