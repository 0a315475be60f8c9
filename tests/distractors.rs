//! `[distractors]`: unannotated clutter around and in front of the targets. Distractors never
//! interpenetrate the targets or each other and stand on the targets' floor; a target pixel a
//! distractor hides is the distractor's (compared with the same samples rendered without
//! distractors), and the targets' `visib_fract` counts only what is still seen; the records
//! read back through the one reader and `synth check` passes; bad keys are refused.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use synth::dataset::{Dataset, DistractorAnnotation, ImageAnnotation, ObjectAnnotation};

use crate::util::{TempDir, generate, stderr, synth};

/// Rounding of poses composed in f64 and written as JSON, metres.
pub(crate) const POSE_TOLERANCE_M: f64 = 1e-9;
/// Two footprints keep 5 cm (`FOOTPRINT_GAP_M`); boxes are therefore at least this far apart
/// along some separating axis, metres.
pub(crate) const MIN_SEPARATION_M: f64 = 0.049;

fn write_scene(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write scene");
    path.to_str().expect("utf-8").to_owned()
}

const TARGETS: &str = "[objects]\ncategory = \"chair\"\nmin = 1\nmax = 2\n\
     [pose]\nelevation_deg = [5.0, 35.0]\n\
     [camera]\nfocal_mm = { distribution = \"log-uniform\", min = 20.0, max = 60.0 }\n";

/// A box: centre, rotation (columns: its axes in camera coordinates), half sizes.
pub(crate) struct Obb {
    centre: Vector3<f64>,
    axes: Matrix3<f64>,
    half: Vector3<f64>,
}

impl Obb {
    fn of(rotation: &[[f64; 3]; 3], t: &[f64; 3], dims: &[f64; 3]) -> Self {
        Self {
            centre: Vector3::from(*t),
            axes: Matrix3::from_fn(|r, c| rotation[r][c]),
            half: Vector3::from(*dims) / 2.0,
        }
    }

    fn radius_along(&self, axis: &Vector3<f64>) -> f64 {
        (0..3)
            .map(|k| self.half[k] * self.axes.column(k).dot(axis).abs())
            .sum()
    }

    /// The largest gap between the two boxes' projections over the 15 separating axes of the
    /// separating-axis theorem (negative when they intersect).
    pub(crate) fn separation(&self, other: &Self) -> f64 {
        let mut axes: Vec<Vector3<f64>> = Vec::new();
        for k in 0..3 {
            axes.push(self.axes.column(k).into());
            axes.push(other.axes.column(k).into());
            for j in 0..3 {
                let c = self.axes.column(k).cross(&other.axes.column(j));
                if c.norm() > 1e-9 {
                    axes.push(c.normalize());
                }
            }
        }
        let offset = other.centre - self.centre;
        axes.iter()
            .map(|a| offset.dot(a).abs() - self.radius_along(a) - other.radius_along(a))
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

pub(crate) fn target_box(o: &ObjectAnnotation) -> Obb {
    Obb::of(&o.rotation, &o.t, &o.dims)
}

pub(crate) fn distractor_box(d: &DistractorAnnotation) -> Obb {
    Obb::of(&d.rotation, &d.t, &d.dims)
}

/// Up in camera coordinates and the floor's offset along it, from the first target.
pub(crate) fn floor_of(image: &ImageAnnotation) -> (Vector3<f64>, f64) {
    let o = &image.objects[0];
    let up: Vector3<f64> = Matrix3::from_fn(|r, c| o.rotation[r][c]).column(1).into();
    (up, up.dot(&Vector3::from(o.t)) - o.dims[1] / 2.0)
}

#[test]
fn distractors_stand_on_the_floor_apart_from_the_targets_and_each_other() {
    let dir = TempDir::new("distractors-layout");
    for environment in ["", "[environment]\nkind = \"room\"\n"] {
        let scene = write_scene(
            dir.path(),
            "scene.toml",
            &format!(
                "{TARGETS}[distractors]\nmin = 2\nmax = 4\nin_front_probability = 0.5\n\
                 {environment}"
            ),
        );
        let out = dir.path().join(if environment.is_empty() {
            "plain"
        } else {
            "room"
        });
        generate(&out, &["--scene", &scene, "--n", "12", "--size", "96x72"]);
        let dataset = Dataset::open(&out).expect("open");
        let mut distractors = 0;
        let mut kinds = std::collections::BTreeSet::new();
        for image in dataset.images() {
            let (up, floor) = floor_of(image);
            let mut boxes: Vec<Obb> = image.objects.iter().map(target_box).collect();
            let first_distractor = boxes.len();
            for (k, d) in image.distractors.iter().enumerate() {
                distractors += 1;
                kinds.insert(d.kind.clone());
                assert!(d.distractor);
                assert_eq!(
                    d.instance_id as usize,
                    image.objects.len() + k + 1,
                    "image {}: distractor ids follow the targets'",
                    image.image_id
                );
                let d_up: Vector3<f64> = Matrix3::from_fn(|r, c| d.rotation[r][c]).column(1).into();
                assert!((d_up - up).norm() < POSE_TOLERANCE_M, "upright");
                let base = up.dot(&Vector3::from(d.t)) - d.dims[1] / 2.0;
                assert!(
                    (base - floor).abs() < POSE_TOLERANCE_M,
                    "image {}: distractor {} base {base} vs floor {floor}",
                    image.image_id,
                    d.instance_id
                );
                boxes.push(distractor_box(d));
            }
            for a in 0..boxes.len() {
                for b in a + 1..boxes.len() {
                    if b < first_distractor {
                        continue; // two targets: the layout's own tests
                    }
                    let gap = boxes[a].separation(&boxes[b]);
                    assert!(
                        gap >= MIN_SEPARATION_M,
                        "image {}: boxes {a} and {b} only {gap} m apart",
                        image.image_id
                    );
                }
            }
        }
        assert!(distractors >= 24, "{distractors} distractors in 12 images");
        assert_eq!(
            kinds.into_iter().collect::<Vec<_>>(),
            ["primitive", "procedural"],
            "both kinds drawn"
        );
        let check = synth(&["check", out.to_str().expect("utf-8")]);
        assert!(
            check.status.success(),
            "synth check: {}{}",
            String::from_utf8_lossy(&check.stdout),
            stderr(&check)
        );
    }
}

#[test]
fn a_target_pixel_a_distractor_hides_is_the_distractors_and_visib_fract_counts_it() {
    let dir = TempDir::new("distractors-occlusion");
    let plain = write_scene(dir.path(), "plain.toml", TARGETS);
    let with = write_scene(
        dir.path(),
        "with.toml",
        &format!("{TARGETS}[distractors]\nmin = 3\nmax = 3\nin_front_probability = 1.0\n"),
    );
    let (plain_out, with_out) = (dir.path().join("plain"), dir.path().join("with"));
    let args = ["--n", "10", "--size", "128x96"];
    generate(
        &plain_out,
        &[&["--scene", plain.as_str()][..], &args].concat(),
    );
    generate(
        &with_out,
        &[&["--scene", with.as_str()][..], &args].concat(),
    );
    let (a, b) = (
        Dataset::open(&plain_out).expect("open"),
        Dataset::open(&with_out).expect("open"),
    );
    let mut hidden_px = 0u64;
    let mut occluded_targets = 0;
    for (alone, cluttered) in a.images().iter().zip(b.images()) {
        assert!(alone.distractors.is_empty());
        assert_eq!(alone.objects.len(), cluttered.objects.len());
        let (mask_a, mask_b) = (
            a.mask(alone).expect("mask"),
            b.mask(cluttered).expect("mask"),
        );
        let distractor_ids: Vec<u32> = cluttered
            .distractors
            .iter()
            .map(|d| d.instance_id)
            .collect();
        for (o, p) in alone.objects.iter().zip(&cluttered.objects) {
            // The targets, their view and their own-render counts are those drawn without
            // distractors.
            assert_eq!((o.rotation, o.t, o.dims), (p.rotation, p.t, p.dims));
            assert_eq!(o.px_count_all, p.px_count_all, "rendered alone: unchanged");
            let id = o.instance_id;
            for (i, (&x, &y)) in mask_a.ids.iter().zip(&mask_b.ids).enumerate() {
                if y == id {
                    assert_eq!(
                        x, id,
                        "image {} px {i}: target pixel appeared",
                        alone.image_id
                    );
                }
                if x == id && y != id {
                    assert!(
                        distractor_ids.contains(&y),
                        "image {} px {i}: a target pixel lost to {y}, not a distractor",
                        alone.image_id
                    );
                    hidden_px += 1;
                }
            }
            let visible = mask_b.ids.iter().filter(|&&v| v == id).count() as u64;
            assert_eq!(p.px_count_visib, visible);
            let expected = visible as f64 / p.px_count_all.max(1) as f64;
            assert!((p.visib_fract - expected).abs() < 1e-12);
            assert_eq!(p.occluded, p.visib_fract < 0.9);
            assert!(p.px_count_visib <= o.px_count_visib);
            if p.px_count_visib < o.px_count_visib {
                occluded_targets += 1;
                assert!(p.visib_fract < o.visib_fract);
            }
        }
    }
    assert!(
        hidden_px > 100 && occluded_targets >= 3,
        "in-front distractors hide targets: {hidden_px} px of {occluded_targets} targets"
    );
}

#[test]
fn distractor_records_round_trip_and_change_nothing_without_the_section() {
    let dir = TempDir::new("distractors-records");
    let scene = write_scene(
        dir.path(),
        "scene.toml",
        &format!("{TARGETS}[distractors]\nmin = 1\nmax = 2\nprocedural = 0.0\n"),
    );
    let out = dir.path().join("out");
    generate(&out, &["--scene", &scene, "--n", "4", "--size", "64x48"]);
    let text = std::fs::read_to_string(out.join("annotations.jsonl")).expect("annotations");
    for line in text.lines() {
        let record: ImageAnnotation = serde_json::from_str(line).expect("parse");
        assert!(!record.distractors.is_empty());
        assert!(record.distractors.iter().all(|d| d.kind == "primitive"
            && d.category.is_none()
            && d.shape.is_some()
            && d.model.source == "primitive"));
        assert_eq!(
            serde_json::to_string(&record).expect("write"),
            line,
            "round trip"
        );
        let raw: serde_json::Value = serde_json::from_str(line).expect("json");
        assert_eq!(
            raw["distractors"][0]["distractor"],
            serde_json::Value::Bool(true)
        );
    }
    // Distractor models are rebuilt, not written: models/ and the manifest list targets only.
    let dataset = Dataset::open(&out).expect("open");
    assert!(
        dataset
            .manifest()
            .models
            .iter()
            .all(|m| m.id.starts_with("chair-"))
    );
    let plain = write_scene(dir.path(), "plain.toml", TARGETS);
    let zero = write_scene(
        dir.path(),
        "zero.toml",
        &format!("{TARGETS}[distractors]\nmax = 0\nprimitives = 3.0\n"),
    );
    let (plain_out, zero_out) = (dir.path().join("plain"), dir.path().join("zero"));
    generate(
        &plain_out,
        &["--scene", &plain, "--n", "2", "--size", "64x48"],
    );
    generate(
        &zero_out,
        &["--scene", &zero, "--n", "2", "--size", "64x48"],
    );
    for sub in ["rgb/000001.png", "mask/000001.png", "annotations.jsonl"] {
        assert_eq!(
            std::fs::read(plain_out.join(sub)).expect("read"),
            std::fs::read(zero_out.join(sub)).expect("read"),
            "{sub}: max = 0 draws no distractor"
        );
    }
}

#[test]
fn bad_distractor_keys_are_refused_naming_the_file_and_key() {
    let dir = TempDir::new("distractors-bad");
    for (section, needle) in [
        ("[distractors]\nmax = 17\n", "distractors.max"),
        ("[distractors]\nmin = 3\nmax = 2\n", "distractors"),
        (
            "[distractors]\nmax = 2\ncategories = [\"chair\"]\n",
            "chair is a target category",
        ),
        (
            "[distractors]\nmax = 2\nprocedural = 0.0\nprimitives = 0.0\n",
            "at least one of procedural, primitives",
        ),
        (
            "[distractors]\nprimitive_size_m = [0.0, 1.0]\n",
            "distractors.primitive_size_m[0]",
        ),
        (
            "[distractors]\nin_front_probability = 1.5\n",
            "distractors.in_front_probability",
        ),
        ("[distractors]\ncategories = [\"lamp\"]\n", "lamp"),
        ("[distractors]\nfiles = -1.0\n", "distractors.files"),
    ] {
        let scene = write_scene(dir.path(), "bad.toml", &format!("{TARGETS}{section}"));
        let out = dir.path().join("out");
        let output = synth(&[
            "generate",
            "--scene",
            &scene,
            "--n",
            "1",
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        let message = stderr(&output);
        assert_eq!(output.status.code(), Some(2), "{section}: {message}");
        assert!(
            message.contains("bad.toml"),
            "{section}: names the file: {message}"
        );
        assert!(message.contains(needle), "{section}: {message}");
        assert_eq!(
            message.trim().lines().count(),
            1,
            "{section}: one line: {message}"
        );
        assert!(!out.exists(), "{section}: nothing written");
    }
}
