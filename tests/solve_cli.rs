//! `synth solve` and `synth eval` run as a user runs them, on a tiny hand-made dataset.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use nalgebra::{Rotation3, Vector3};
use serde_json::{Value, json};

use synth::camera::{Intrinsics, Pose};
use synth::category::Category;
use synth::dataset::manifest::Conventions;
use synth::dataset::{ImageAnnotation, ModelRef, ObjectAnnotation};
use synth::geometry::{Box2, box_corners, project_box_corners, vector19};

use crate::util::{stderr, synth};

/// A fresh, empty folder for one test.
fn test_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("solve_cli")
        .join(name);
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn read_lines(path: &Path) -> Vec<Value> {
    fs::read_to_string(path)
        .expect("output written")
        .lines()
        .map(|l| serde_json::from_str(l).expect("valid JSON line"))
        .collect()
}

/// One ground-truth object: its annotation and the true projection.
struct GtObject {
    annotation: ObjectAnnotation,
    pose: Pose,
    dims: Vector3<f64>,
}

fn gt_object(
    instance_id: u32,
    category: Category,
    model: &str,
    k: &Intrinsics,
    pose: Pose,
    dims: Vector3<f64>,
) -> GtObject {
    let corners_3d = box_corners(&dims);
    let corners_2d = project_box_corners(k, &pose, &dims).expect("in front");
    let amodal = Box2::from_points(corners_2d).expect("corners");
    GtObject {
        annotation: ObjectAnnotation {
            instance_id,
            category,
            model: ModelRef {
                id: model.to_owned(),
                source: "procedural".to_owned(),
            },
            rotation: pose.rotation_rows(),
            t: [pose.translation.x, pose.translation.y, pose.translation.z],
            dims: [dims.x, dims.y, dims.z],
            box_corners_3d: corners_3d.map(|c| [c.x, c.y, c.z]),
            box_corners_2d: corners_2d,
            vector19: vector19(&corners_2d, &dims).to_vec(),
            bbox_visible: Some(amodal),
            bbox_amodal: amodal,
            px_count_all: 1000,
            px_count_visib: 1000,
            visib_fract: 1.0,
            truncated: false,
            occluded: false,
            albedo_scale: None,
        },
        pose,
        dims,
    }
}

fn image_annotation(image_id: u64, k: &Intrinsics, objects: &[GtObject]) -> ImageAnnotation {
    ImageAnnotation {
        image_id,
        rgb: format!("rgb/{image_id:06}.png"),
        lf: format!("lf/{image_id:06}.exr"),
        mask: format!("mask/{image_id:06}.png"),
        depth: format!("depth/{image_id:06}.exr"),
        width: k.width,
        height: k.height,
        f_px: k.f_px,
        f_mm: k.f_mm(),
        k: k.k_rows(),
        distortion: None,
        seed: image_id,
        objects: objects.iter().map(|o| o.annotation.clone()).collect(),
        distractors: Vec::new(),
        randomisation: None,
        environment: None,
    }
}

/// A dataset of two images: a chair and a table in image 0 (the chair's model on disk as OBJ),
/// a car in image 1 (no model file: scored with box corners).
fn write_dataset(root: &Path) -> Vec<(Intrinsics, Vec<GtObject>)> {
    let k0 = Intrinsics::centred(800.0, 640, 480);
    let k1 = Intrinsics::centred(1500.0, 640, 480);
    let images = vec![
        (
            k0,
            vec![
                gt_object(
                    1,
                    Category::Chair,
                    "chair-0001",
                    &k0,
                    Pose::new(
                        Rotation3::from_euler_angles(0.2, 0.6, -0.1),
                        Vector3::new(-0.3, 0.1, 3.0),
                    ),
                    Vector3::new(0.5, 0.9, 0.55),
                ),
                gt_object(
                    2,
                    Category::Table,
                    "table-0001",
                    &k0,
                    Pose::new(
                        Rotation3::from_euler_angles(-0.4, -0.8, 0.05),
                        Vector3::new(0.5, 0.2, 4.0),
                    ),
                    Vector3::new(1.2, 0.75, 0.8),
                ),
            ],
        ),
        (
            k1,
            vec![gt_object(
                1,
                Category::Car,
                "car-0001",
                &k1,
                Pose::new(
                    Rotation3::from_euler_angles(0.1, 2.0, 0.0),
                    Vector3::new(0.4, 0.3, 12.0),
                ),
                Vector3::new(1.8, 1.5, 4.4),
            )],
        ),
    ];
    let lines: Vec<String> = images
        .iter()
        .enumerate()
        .map(|(i, (k, objects))| {
            serde_json::to_string(&image_annotation(i as u64, k, objects)).expect("serialise")
        })
        .collect();
    fs::write(root.join("annotations.jsonl"), lines.join("\n") + "\n").expect("write gt");
    fs::create_dir_all(root.join("models")).expect("models dir");
    // The chair model: its box corners plus the face centres.
    let dims = images[0].1[0].dims;
    let mut obj = String::from("# chair\n");
    for c in box_corners(&dims) {
        obj += &format!("v {} {} {}\n", c.x, c.y, c.z);
    }
    for axis in 0..3 {
        for sign in [-0.5, 0.5] {
            let mut p = Vector3::zeros();
            p[axis] = sign * dims[axis];
            obj += &format!("v {} {} {}\n", p.x, p.y, p.z);
        }
    }
    obj += "f 1 2 3\n";
    fs::write(root.join("models/chair-0001.obj"), obj).expect("write obj");
    fs::write(root.join("models/table-0001.obj"), "v 0 0 0\nv 1 2 3\n").expect("write obj");
    write_manifest(root, &images);
    images
}

/// The manifest `synth eval` reads the ground truth's model list from: every model the
/// images use (only chair-0001 and table-0001 have files).
fn write_manifest(root: &Path, images: &[(Intrinsics, Vec<GtObject>)]) {
    let model = |id: &str, category: &str| {
        json!({
            "id": id, "source": "procedural", "category": category, "variant": "test",
            "triangles": 1, "dims": [1.0, 1.0, 1.0], "file": format!("models/{id}.obj"),
            "pool_index": 0,
        })
    };
    let mut ids = std::collections::BTreeMap::new();
    for object in images.iter().flat_map(|(_, objects)| objects) {
        let annotation = &object.annotation;
        ids.insert(annotation.model.id.clone(), annotation.category.to_string());
    }
    let models: Vec<Value> = ids.iter().map(|(id, c)| model(id, c)).collect();
    let n = images.len();
    let manifest = json!({
        "generator": "synth", "synth_version": "0.1.0", "format_version": 1, "complete": true,
        "seed": 0, "n": n, "adapter": "none", "exr_compression": "rle", "scene": {},
        "conventions": serde_json::to_value(Conventions::current(0.9)).expect("conventions"),
        "models": models,
    });
    fs::write(root.join("manifest.json"), manifest.to_string()).expect("write manifest");
}

/// Predictions from the ground truth: exact correspondences and a focal length 15% off.
fn exact_predictions(images: &[(Intrinsics, Vec<GtObject>)]) -> Vec<Value> {
    images
        .iter()
        .enumerate()
        .map(|(i, (k, objects))| {
            let objs: Vec<Value> = objects
                .iter()
                .map(|o| {
                    let bbox: [f64; 4] = o.annotation.bbox_amodal.into();
                    if o.annotation.category == Category::Table {
                        // LF-style points: corners and face centres with their projections.
                        let mut points = Vec::new();
                        for c in box_corners(&o.dims).iter().chain(&[
                            Vector3::new(0.0, o.dims.y / 2.0, 0.0),
                            Vector3::new(o.dims.x / 2.0, 0.0, 0.0),
                        ]) {
                            let p = k.project(&o.pose.transform(c)).expect("in front");
                            points.push(json!([p.x, p.y, c.x, c.y, c.z]));
                        }
                        json!({"instance_id": o.annotation.instance_id, "bbox": bbox, "points": points})
                    } else {
                        json!({"instance_id": o.annotation.instance_id, "bbox": bbox,
                               "vector19": o.annotation.vector19})
                    }
                })
                .collect();
            json!({"image_id": i, "width": k.width, "height": k.height,
                   "f_px": k.f_px * 1.15, "objects": objs})
        })
        .collect()
}

fn write_jsonl(path: &Path, lines: &[Value]) {
    let text: Vec<String> = lines.iter().map(Value::to_string).collect();
    fs::write(path, text.join("\n") + "\n").expect("write predictions");
}

/// Exact correspondences, focal length 15% off: solve recovers every pose and focal length,
/// and eval reports zero errors and full accuracies, as table, JSON and CSV.
#[test]
fn solve_then_eval_recovers_exact_predictions() {
    let dir = test_dir("exact");
    let gt = dir.join("gt");
    fs::create_dir_all(&gt).expect("gt dir");
    let images = write_dataset(&gt);
    let pred = dir.join("pred.jsonl");
    let sol = dir.join("sol.jsonl");
    write_jsonl(&pred, &exact_predictions(&images));

    let out = synth(&[
        "solve",
        "--pred",
        pred.to_str().expect("utf-8"),
        "--out",
        sol.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "solve failed: {}", stderr(&out));
    let solutions = read_lines(&sol);
    assert_eq!(solutions.len(), 2);
    for (line, (k, objects)) in solutions.iter().zip(&images) {
        for (o, gt_o) in line["objects"]
            .as_array()
            .expect("objects")
            .iter()
            .zip(objects)
        {
            assert_eq!(o["solver"]["status"], "solved", "{o}");
            assert_eq!(o["solver"]["method"], "epnp+refine");
            let f = o["f_px"].as_f64().expect("f_px");
            assert!((f - k.f_px).abs() < 1e-6 * k.f_px, "f {f} vs {}", k.f_px);
            let t: Vec<f64> = serde_json::from_value(o["pose"]["t"].clone()).expect("t");
            let t = Vector3::new(t[0], t[1], t[2]);
            assert!((t - gt_o.pose.translation).norm() < 1e-6 * gt_o.pose.translation.norm());
        }
    }

    let json_path = dir.join("eval.json");
    let csv_path = dir.join("eval.csv");
    let out = synth(&[
        "eval",
        "--gt",
        gt.to_str().expect("utf-8"),
        "--pred",
        sol.to_str().expect("utf-8"),
        "--json",
        json_path.to_str().expect("utf-8"),
        "--csv",
        csv_path.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "eval failed: {}", stderr(&out));
    let table = String::from_utf8_lossy(&out.stdout);
    for column in [
        "Acc_D0.5",
        "MedErr_R",
        "MedErr_Rt",
        "MedErr_P",
        "x100",
        "chair",
        "table",
        "car",
        "mean",
    ] {
        assert!(table.contains(column), "table lacks {column}:\n{table}");
    }
    // The car's model is not on disk, the table's has too few vertices to matter but loads.
    assert!(
        stderr(&out).contains("car-0001: scored with its 8 box corners"),
        "{}",
        stderr(&out)
    );

    let report: Value =
        serde_json::from_str(&fs::read_to_string(&json_path).expect("json")).expect("parse");
    let rows = report["table"]["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 4, "three categories and the mean");
    for row in rows {
        let s = &row["summary"];
        for key in [
            "med_err_r_deg",
            "med_err_t",
            "med_err_rt",
            "med_err_f",
            "med_err_p",
        ] {
            assert!(s[key].as_f64().expect("number") < 1e-6, "{key}: {s}");
        }
        assert_eq!(s["acc_p_01"], 1.0);
        assert_eq!(s["acc_r_pi6"], 1.0);
        assert_eq!(s["acc_d_05"], 1.0);
    }
    assert_eq!(report["unscored"].as_array().map(Vec::len), Some(0));
    assert_eq!(report["missed"].as_array().map(Vec::len), Some(0));
    assert_eq!(report["model_fallbacks"], json!(["car-0001"]));
    assert_eq!(report["paper_scale_factors"]["med_err_p"], 100.0);
    let curve = report["acc_rt_curves"]["all"].as_array().expect("curve");
    assert_eq!(curve.len(), 21);
    assert_eq!(curve[20], json!([1.0, 1.0]));

    let csv = fs::read_to_string(&csv_path).expect("csv");
    let mut lines = csv.lines();
    assert!(
        lines
            .next()
            .is_some_and(|h| h.starts_with("class,count,acc_d_05,med_err_r_deg"))
    );
    assert_eq!(lines.count(), 4);
}

/// `--no-refine` keeps the predicted focal length (EPnP only); `--fixed-focal` too, and
/// `--joint` gives every object of an image the same focal length.
#[test]
fn solve_modes_change_what_is_refined() {
    let dir = test_dir("modes");
    let gt = dir.join("gt");
    fs::create_dir_all(&gt).expect("gt dir");
    let images = write_dataset(&gt);
    let pred = dir.join("pred.jsonl");
    write_jsonl(&pred, &exact_predictions(&images));
    let run = |extra: &[&str], name: &str| {
        let sol = dir.join(name);
        let mut args = vec![
            "solve",
            "--pred",
            pred.to_str().expect("utf-8"),
            "--out",
            sol.to_str().expect("utf-8"),
        ];
        args.extend_from_slice(extra);
        let out = synth(&args);
        assert!(out.status.success(), "{extra:?}: {}", stderr(&out));
        read_lines(&sol)
    };
    let predicted = images[0].0.f_px * 1.15;
    for (extra, name) in [
        (&["--no-refine"][..], "epnp.jsonl"),
        (&["--fixed-focal"][..], "fixed.jsonl"),
    ] {
        let lines = run(extra, name);
        for o in lines[0]["objects"].as_array().expect("objects") {
            let f = o["f_px"].as_f64().expect("f_px");
            assert!((f - predicted).abs() < 1e-12 * predicted, "{extra:?}: {f}");
        }
    }
    let joint = run(
        &["--joint", "--loss", "cauchy", "--loss-scale-px", "2"],
        "joint.jsonl",
    );
    let objects = joint[0]["objects"].as_array().expect("objects");
    assert_eq!(objects[0]["solver"]["method"], "epnp+joint");
    assert_eq!(objects[0]["f_px"], objects[1]["f_px"]);
    let f = objects[0]["f_px"].as_f64().expect("f");
    assert!((f - images[0].0.f_px).abs() < 1e-6 * images[0].0.f_px);
    let ransac = run(&["--ransac", "--loss", "huber"], "ransac.jsonl");
    assert_eq!(ransac[1]["objects"][0]["solver"]["method"], "ransac+refine");
}

/// A refinement stopped at its iteration cap (`--max-iterations 1`, the initial focal length
/// 15% off) is `not_converged`: its pose is written, stderr names the object, and the exit
/// status is 1 as the docs say (0 only when everything was solved); with the default cap the
/// same predictions converge and exit 0.
#[test]
fn not_converged_objects_make_the_exit_status_one() {
    let dir = test_dir("not-converged");
    let gt = dir.join("gt");
    fs::create_dir_all(&gt).expect("gt dir");
    let images = write_dataset(&gt);
    let pred = dir.join("pred.jsonl");
    write_jsonl(&pred, &exact_predictions(&images));
    let sol = dir.join("sol.jsonl");
    let args = |extra: &[&'static str]| {
        let mut a = vec![
            "solve".to_owned(),
            "--pred".to_owned(),
            pred.to_str().expect("utf-8").to_owned(),
            "--out".to_owned(),
            sol.to_str().expect("utf-8").to_owned(),
        ];
        a.extend(extra.iter().map(|s| (*s).to_owned()));
        a
    };
    let capped = args(&["--max-iterations", "1"]);
    let out = synth(&capped.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("iteration cap"),
        "stderr names the object: {}",
        stderr(&out)
    );
    let lines = read_lines(&sol);
    let first = &lines[0]["objects"][0];
    assert_eq!(first["solver"]["status"], "not_converged", "{first}");
    assert_eq!(first["solver"]["stop"], "max_iterations");
    assert!(first["pose"].is_object(), "the pose is written: {first}");
    let converged = args(&[]);
    let out = synth(&converged.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
}

/// Bad input: every problem is reported per item with a reason, the good items are still
/// solved, nothing panics, and both commands exit with 1.
#[test]
fn bad_input_is_reported_per_item() {
    let dir = test_dir("bad");
    let gt = dir.join("gt");
    fs::create_dir_all(&gt).expect("gt dir");
    let images = write_dataset(&gt);
    let mut lines = exact_predictions(&images);
    let good = lines[0]["objects"][0].clone();
    let collinear: Vec<Value> = (0..6)
        .map(|i| {
            json!([
                100.0 + 10.0 * f64::from(i),
                200.0,
                0.1 * f64::from(i),
                0.0,
                0.0
            ])
        })
        .collect();
    lines[0] = json!({"image_id": 0, "width": 640, "height": 480, "f_px": 800.0, "objects": [
        {"instance_id": 1, "points": [[1.0, 2.0, 0.0, 0.0, 0.0], [3.0, 4.0, 1.0, 0.0, 0.0]]},
        {"instance_id": 2, "points": collinear},
    ]});
    lines
        .push(json!({"image_id": 1, "width": 640, "height": 480, "f_px": -5.0, "objects": [good]}));
    lines.push(
        json!({"image_id": 99, "width": 640, "height": 480, "f_px": 800.0, "objects": [good]}),
    );
    lines.push(
        json!({"image_id": 1, "width": 640, "height": 480, "f_px": 800.0, "objects": [
            {"instance_id": 7, "vector19": good["vector19"]},
            {"instance_id": 1},
        ]}),
    );
    let pred = dir.join("pred.jsonl");
    write_jsonl(&pred, &lines);
    // Python's json.dumps writes NaN for a NaN float, which is not JSON.
    let mut text = fs::read_to_string(&pred).expect("read");
    text += "{\"image_id\": 0, \"width\": 640, \"height\": 480, \"f_px\": NaN, \"objects\": []}\n";
    text += "not json at all\n";
    fs::write(&pred, text).expect("write");

    let sol = dir.join("sol.jsonl");
    let out = synth(&[
        "solve",
        "--pred",
        pred.to_str().expect("utf-8"),
        "--out",
        sol.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("pred.jsonl:6:") && err.contains("pred.jsonl:7:"),
        "{err}"
    );
    assert!(err.contains("2 unreadable lines"), "{err}");
    let solutions = read_lines(&sol);
    assert_eq!(solutions.len(), 5, "every readable line is written back");
    let message = |line: usize, object: usize| {
        solutions[line]["objects"][object]["solver"]["message"]
            .as_str()
            .unwrap_or_default()
            .to_owned()
    };
    assert_eq!(solutions[1]["objects"][0]["solver"]["status"], "solved");
    assert!(
        message(0, 0).contains("2 correspondences given, at least 4 needed"),
        "{}",
        message(0, 0)
    );
    assert!(message(0, 1).contains("collinear"), "{}", message(0, 1));
    assert!(
        message(2, 0).contains("not a positive finite focal length"),
        "{}",
        message(2, 0)
    );
    assert!(
        message(4, 1).contains("no vector19, points, location_field or pose"),
        "{}",
        message(4, 1)
    );
    assert!(solutions[0]["objects"][0].get("pose").is_none());

    let json_path = dir.join("eval.json");
    let out = synth(&[
        "eval",
        "--gt",
        gt.to_str().expect("utf-8"),
        "--pred",
        sol.to_str().expect("utf-8"),
        "--json",
        json_path.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let report: Value =
        serde_json::from_str(&fs::read_to_string(&json_path).expect("json")).expect("parse");
    let reasons: Vec<String> = report["unscored"]
        .as_array()
        .expect("unscored")
        .iter()
        .map(|u| u["reason"].as_str().unwrap_or_default().to_owned())
        .collect();
    let has = |needle: &str| reasons.iter().any(|r| r.contains(needle));
    assert!(has("image 99 is not in the ground truth"), "{reasons:?}");
    assert!(has("image 1 has no object 7"), "{reasons:?}");
    assert!(has("a second prediction for this object"), "{reasons:?}");
    assert!(has("no pose: 2 correspondences given"), "{reasons:?}");
    // The good predictions are still scored.
    assert_eq!(report["objects"].as_array().map(Vec::len), Some(1));

    // A missing dataset or predictions file is a plain error with exit code 2.
    let out = synth(&[
        "eval",
        "--gt",
        dir.join("nowhere").to_str().expect("utf-8"),
        "--pred",
        sol.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("not a synth dataset (no manifest.json)"),
        "{}",
        stderr(&out)
    );
    let out = synth(&[
        "solve",
        "--pred",
        dir.join("missing.jsonl").to_str().expect("utf-8"),
        "--out",
        sol.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("missing.jsonl"), "{}", stderr(&out));
    let out = synth(&[
        "solve",
        "--pred",
        pred.to_str().expect("utf-8"),
        "--out",
        sol.to_str().expect("utf-8"),
        "--loss",
        "cauchy",
        "--loss-scale-px",
        "0",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("--loss-scale-px"), "{}", stderr(&out));
    // Writing the solutions over the predictions is refused before anything is touched.
    let before = fs::read_to_string(&pred).expect("read");
    let out = synth(&[
        "solve",
        "--pred",
        pred.to_str().expect("utf-8"),
        "--out",
        pred.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("destroy the input"),
        "{}",
        stderr(&out)
    );
    assert_eq!(fs::read_to_string(&pred).expect("read"), before);
}

/// Ray-casts the box `[-d/2, d/2]` through every pixel centre: the object-frame point hit, or
/// `None` for background.
fn ray_cast_box(
    k: &Intrinsics,
    pose: &Pose,
    dims: &Vector3<f64>,
    col: u32,
    row: u32,
) -> Option<Vector3<f64>> {
    let ray_camera = k.ray(f64::from(col) + 0.5, f64::from(row) + 0.5);
    let origin = pose.rotation.inverse() * -pose.translation;
    let direction = pose.rotation.inverse() * ray_camera;
    let (mut t_near, mut t_far) = (f64::NEG_INFINITY, f64::INFINITY);
    for axis in 0..3 {
        let half = dims[axis] / 2.0;
        if direction[axis].abs() < 1e-15 {
            if origin[axis].abs() > half {
                return None;
            }
            continue;
        }
        let a = (-half - origin[axis]) / direction[axis];
        let b = (half - origin[axis]) / direction[axis];
        t_near = t_near.max(a.min(b));
        t_far = t_far.min(a.max(b));
    }
    (t_near <= t_far && t_near > 0.0).then(|| origin + direction * t_near)
}

/// A location field EXR and mask written as the generator writes them: solve samples the 28 x 28
/// grid inside the box and recovers the pose to float32 precision.
#[test]
fn location_field_predictions_are_sampled_and_solved() {
    let dir = test_dir("lf");
    let k = Intrinsics::centred(300.0, 160, 120);
    let pose = Pose::new(
        Rotation3::from_euler_angles(0.5, 0.7, -0.2),
        Vector3::new(0.05, -0.02, 2.2),
    );
    let dims = Vector3::new(0.8, 0.6, 0.7);
    let (w, h) = (k.width, k.height);
    let hits: Vec<Option<Vector3<f64>>> = (0..h)
        .flat_map(|row| (0..w).map(move |col| (col, row)))
        .map(|(col, row)| ray_cast_box(&k, &pose, &dims, col, row))
        .collect();
    let lf_path = dir.join("lf.exr");
    let hits_for_exr = hits.clone();
    exr::prelude::write_rgb_file(&lf_path, w as usize, h as usize, move |x, y| {
        let p = hits_for_exr[y * w as usize + x].unwrap_or_else(Vector3::zeros);
        (p.x as f32, p.y as f32, p.z as f32)
    })
    .expect("write exr");
    let mask = image::GrayImage::from_fn(w, h, |x, y| {
        image::Luma([u8::from(hits[(y * w + x) as usize].is_some()) * 3])
    });
    mask.save(dir.join("mask.png")).expect("write mask");
    let bbox =
        Box2::from_points(project_box_corners(&k, &pose, &dims).expect("in front")).expect("box");
    let bbox: [f64; 4] = bbox.into();
    let pred = dir.join("pred.jsonl");
    write_jsonl(
        &pred,
        &[
            json!({"image_id": 0, "width": w, "height": h, "f_px": k.f_px * 0.9, "objects": [
            {"instance_id": 3, "bbox": bbox,
             "location_field": {"exr": "lf.exr", "mask": "mask.png"}}]}),
        ],
    );
    let sol = dir.join("sol.jsonl");
    let out = synth(&[
        "solve",
        "--pred",
        pred.to_str().expect("utf-8"),
        "--out",
        sol.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let o = &read_lines(&sol)[0]["objects"][0];
    let used = o["solver"]["correspondences"].as_u64().expect("count");
    assert!(used > 200 && used <= 784, "{used} samples");
    let f = o["f_px"].as_f64().expect("f");
    assert!((f - k.f_px).abs() < 1e-4 * k.f_px, "f {f}");
    let t: Vec<f64> = serde_json::from_value(o["pose"]["t"].clone()).expect("t");
    assert!(
        (Vector3::new(t[0], t[1], t[2]) - pose.translation).norm() < 1e-4 * pose.translation.norm()
    );

    // A mask of the wrong size is an error naming the file.
    image::GrayImage::new(10, 10)
        .save(dir.join("small.png"))
        .expect("write");
    write_jsonl(
        &pred,
        &[
            json!({"image_id": 0, "width": w, "height": h, "f_px": k.f_px, "objects": [
            {"instance_id": 3, "bbox": bbox, "location_field": {"exr": "lf.exr", "mask": "small.png"}}]}),
        ],
    );
    let out = synth(&[
        "solve",
        "--pred",
        pred.to_str().expect("utf-8"),
        "--out",
        sol.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("small.png is 10 x 10"),
        "{}",
        stderr(&out)
    );

    // Paths climbing out of the predictions file's folder, absolute or through a symlink, are
    // refused before anything is read: the object fails, naming the image, object and path.
    #[cfg(unix)]
    std::os::unix::fs::symlink("/etc/passwd", dir.join("out.exr")).expect("symlink");
    let mut escapes = vec![
        ("../../etc/passwd", "contains '..'"),
        ("/etc/passwd", "is absolute"),
    ];
    if cfg!(unix) {
        escapes.push(("out.exr", "resolves to /etc/passwd, outside the folder"));
    }
    for (exr, reason) in escapes {
        write_jsonl(
            &pred,
            &[
                json!({"image_id": 0, "width": w, "height": h, "f_px": k.f_px, "objects": [
                {"instance_id": 3, "bbox": bbox, "location_field": {"exr": exr, "mask": "mask.png"}}]}),
            ],
        );
        let out = synth(&[
            "solve",
            "--pred",
            pred.to_str().expect("utf-8"),
            "--out",
            sol.to_str().expect("utf-8"),
        ]);
        assert_eq!(out.status.code(), Some(1), "{exr}: {}", stderr(&out));
        let message = stderr(&out);
        let expected = format!("image 0 object 3: location_field exr {exr:?} {reason}");
        assert!(message.contains(&expected), "{exr}: {message}");
        let o = &read_lines(&sol)[0]["objects"][0];
        assert!(o["pose"].is_null(), "{exr}: {o}");
    }
}

/// Runs synth with its standard output on a pipe whose reader is already gone.
fn synth_into_closed_pipe(args: &[&str]) -> Output {
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let child = Command::new(env!("CARGO_BIN_EXE_synth"))
        .args(args)
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run synth");
    child.wait_with_output().expect("wait for synth")
}

/// `synth eval ... | head` that stops reading: synth exits quietly, without a panic.
#[test]
fn a_closed_stdout_ends_the_command_quietly() {
    let dir = test_dir("epipe");
    let gt = dir.join("gt");
    fs::create_dir_all(&gt).expect("gt dir");
    let images = write_dataset(&gt);
    let pred = dir.join("pred.jsonl");
    let mut lines = exact_predictions(&images);
    for line in &mut lines {
        for object in line["objects"].as_array_mut().expect("objects") {
            object["pose"] = json!({"R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, 5]});
            object.as_object_mut().expect("object").remove("vector19");
            object.as_object_mut().expect("object").remove("points");
        }
    }
    write_jsonl(&pred, &lines);
    let out = synth_into_closed_pipe(&[
        "eval",
        "--gt",
        gt.to_str().expect("utf-8"),
        "--pred",
        pred.to_str().expect("utf-8"),
    ]);
    let err = stderr(&out);
    assert!(!err.contains("panicked"), "{err}");
    assert!(!err.contains("Broken pipe"), "{err}");
    assert_eq!(out.status.code(), Some(0), "{err}");
}

/// `-q` is the same flag on every subcommand that prints, and silences what is not an error.
#[test]
fn quiet_is_accepted_by_every_printing_subcommand() {
    for command in [
        &["generate"][..],
        &["merge"],
        &["solve"],
        &["eval"],
        &["export", "coco"],
        &["preview"],
        &["check"],
        &["simulate"],
        &["ablate", "focal"],
        &["ambiguity"],
        &["models", "export"],
    ] {
        for flag in ["-q", "--quiet"] {
            let mut args = command.to_vec();
            args.extend([flag, "--help"]);
            let out = synth(&args);
            assert_eq!(out.status.code(), Some(0), "{args:?}: {}", stderr(&out));
        }
    }
    let dir = test_dir("quiet");
    let gt = dir.join("gt");
    fs::create_dir_all(&gt).expect("gt dir");
    let images = write_dataset(&gt);
    let pred = dir.join("pred.jsonl");
    write_jsonl(&pred, &exact_predictions(&images));
    let sol = dir.join("sol.jsonl");
    let (pred_arg, sol_arg, gt_arg) = (
        pred.to_str().expect("utf-8"),
        sol.to_str().expect("utf-8"),
        gt.to_str().expect("utf-8"),
    );
    let out = synth(&["solve", "-q", "--pred", pred_arg, "--out", sol_arg]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(
        out.stdout.is_empty() && out.stderr.is_empty(),
        "{}",
        stderr(&out)
    );
    let out = synth(&["eval", "-q", "--gt", gt_arg, "--pred", sol_arg]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(
        out.stdout.is_empty() && out.stderr.is_empty(),
        "{}",
        stderr(&out)
    );
    // Without -q both report.
    let out = synth(&["eval", "--gt", gt_arg, "--pred", sol_arg]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("scored 3 objects"));
}

/// A predictions line with a huge string: the error names the line and quotes a capped part.
#[test]
fn errors_quote_huge_input_capped() {
    let dir = test_dir("huge");
    let pred = dir.join("pred.jsonl");
    let huge = "A".repeat(1 << 20);
    fs::write(
        &pred,
        format!("{{\"image_id\": \"{huge}\", \"width\": 640, \"height\": 480}}\n"),
    )
    .expect("write");
    let sol = dir.join("sol.jsonl");
    let out = synth(&[
        "solve",
        "--pred",
        pred.to_str().expect("utf-8"),
        "--out",
        sol.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.len() < 2000, "{} bytes of stderr", err.len());
    assert!(err.contains("pred.jsonl:1: invalid type: string"), "{err}");
    assert!(err.contains("characters ...]"), "{err}");
}

/// `synth eval` on predictions that were never solved says to run `synth solve`.
#[test]
fn eval_of_unsolved_predictions_suggests_solve() {
    let dir = test_dir("unsolved");
    let gt = dir.join("gt");
    fs::create_dir_all(&gt).expect("gt dir");
    let images = write_dataset(&gt);
    let pred = dir.join("pred.jsonl");
    write_jsonl(&pred, &exact_predictions(&images));
    let out = synth(&[
        "eval",
        "--gt",
        gt.to_str().expect("utf-8"),
        "--pred",
        pred.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("3 objects have correspondences but no pose: run `synth solve"),
        "{err}"
    );
}

/// Errors say each reason once: a library error that quotes its cause, wrapped in a context,
/// used to print "X: Y: Y".
#[test]
fn errors_say_their_reason_once() {
    let dir = test_dir("once");
    let pred = dir.join("pred.jsonl");
    fs::write(&pred, "").expect("write");
    let out = synth(&[
        "eval",
        "--gt",
        dir.join("nowhere").to_str().expect("utf-8"),
        "--pred",
        pred.to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert_eq!(
        err.matches("not a synth dataset (no manifest.json)")
            .count(),
        1,
        "{err}"
    );
    assert_eq!(err.matches("nowhere").count(), 1, "{err}");

    let gt = dir.join("gt");
    fs::create_dir_all(&gt).expect("gt dir");
    write_dataset(&gt);
    let out = synth(&[
        "eval",
        "--gt",
        gt.to_str().expect("utf-8"),
        "--pred",
        dir.join("missing.jsonl").to_str().expect("utf-8"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert_eq!(err.lines().count(), 1, "{err}");
    let reason = std::io::Error::from_raw_os_error(2).to_string();
    assert_eq!(err.matches(&reason).count(), 1, "{err}");
    assert_eq!(err.matches("missing.jsonl").count(), 1, "{err}");
}

/// `--backend metal` on a system without Metal says so instead of suggesting a driver; the
/// category is accepted in any case (`Chair`).
#[test]
fn a_foreign_backend_is_named_as_such() {
    if cfg!(any(target_os = "macos", target_os = "ios")) {
        return;
    }
    let out = synth(&["ambiguity", "--category", "Chair", "--backend", "metal"]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(err.contains("'metal' is not available on"), "{err}");
    assert!(!err.contains("Mesa") && !err.contains("apt-get"), "{err}");
}
