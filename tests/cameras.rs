//! Frames through cameras a pinhole rasteriser cannot place (`Renderer::render_rays`): the
//! location field lies on each pixel's own ray and on the surface, and the mask is exactly
//! the pixels whose ray hits the object.

use nalgebra::{Rotation3, Vector3};
use synth::camera::{Intrinsics, Pose};
use synth::render::{
    BackendChoice, FrameSpec, Lighting, ObjectInstance, PixelRays, RenderedFrame, Renderer,
};

use crate::render::cuboid;

fn lighting() -> Lighting {
    Lighting {
        direction_in_camera: [0.0, -0.6, -0.8],
        radiance: [0.8; 3],
        ambient: [0.2; 3],
    }
}

fn renderer() -> Renderer {
    Renderer::new(BackendChoice::Auto).expect("a CPU adapter")
}

/// Where the ray `s * (x, y, 1)` (camera coordinates) first enters the box of half extents
/// `h` seen through `pose`: the slab test in `f64`, `None` when it misses.
fn ray_box(pose: &Pose, h: &Vector3<f64>, ray: [f64; 2]) -> Option<f64> {
    let inverse = pose.rotation.inverse();
    let origin = -(inverse * pose.translation);
    let direction = inverse * Vector3::new(ray[0], ray[1], 1.0);
    let (mut near, mut far) = (0.0f64, f64::INFINITY);
    for i in 0..3 {
        let (a, b) = (
            (-h[i] - origin[i]) / direction[i],
            (h[i] - origin[i]) / direction[i],
        );
        near = near.max(a.min(b));
        far = far.min(a.max(b));
    }
    (near <= far).then_some(near)
}

/// A strong barrel map: the pixel at distorted normalised radius `r_d` sees the undistorted
/// radius `r_d * (1 + 0.35 r_d^2)` (a division-style model, defined here only for the test),
/// with `fx != fy` and an off-centre principal point.
fn barrel_rays(width: u32, height: u32) -> PixelRays {
    let (fx, fy) = (0.9 * f64::from(width), 0.8 * f64::from(width));
    let (cx, cy) = (0.55 * f64::from(width), 0.45 * f64::from(height));
    PixelRays::from_fn(width, height, |u, v| {
        let (xd, yd) = ((u - cx) / fx, (v - cy) / fy);
        let stretch = 1.0 + 0.35 * (xd * xd + yd * yd);
        [xd * stretch, yd * stretch]
    })
}

fn render_rays(renderer: &mut Renderer, pose: Pose, rays: &PixelRays) -> RenderedFrame {
    let model = renderer.upload(&cuboid([0.5, 0.8, 0.4])).expect("upload");
    let objects = [ObjectInstance::new(model, pose, 1)];
    let spec = FrameSpec {
        intrinsics: Intrinsics::centred(100.0, rays.width, rays.height),
        lighting: lighting(),
        objects: &objects,
    };
    renderer.render_rays(&spec, None, rays).expect("render")
}

#[test]
fn distorted_frames_are_exact_ray_casts() {
    let (width, height) = (160u32, 120u32);
    let pose = Pose::new(
        Rotation3::from_euler_angles(0.4, -0.7, 0.2),
        Vector3::new(0.1, -0.05, 2.2),
    );
    let rays = barrel_rays(width, height);
    let mut renderer = renderer();
    let frame = render_rays(&mut renderer, pose, &rays);
    assert_eq!((frame.width, frame.height), (width, height));
    let h = Vector3::new(0.25, 0.4, 0.2);
    let (mut foreground, mut mask_mismatches, mut max_ray_error, mut max_surface_m) =
        (0usize, 0usize, 0.0f64, 0.0f64);
    for (k, ray) in rays.rays.iter().enumerate() {
        let expected = ray_box(&pose, &h, *ray).is_some();
        let got = frame.instance_ids[k] != 0;
        if expected != got {
            mask_mismatches += 1;
        }
        if !got {
            continue;
        }
        foreground += 1;
        let p = frame.points_in_object[k].map(f64::from);
        let point = Vector3::new(p[0], p[1], p[2]);
        let in_camera = pose.transform(&point);
        // The point's own normalised ray against the pixel's, in units of the pixel spacing.
        let error = (in_camera.x / in_camera.z - ray[0]).hypot(in_camera.y / in_camera.z - ray[1]);
        max_ray_error = max_ray_error.max(error * 0.9 * f64::from(width));
        let outside = Vector3::from_fn(|i, _| (point[i].abs() - h[i]).max(0.0)).norm();
        let inside = (0..3)
            .map(|i| h[i] - point[i].abs())
            .fold(f64::INFINITY, f64::min);
        max_surface_m = max_surface_m.max(if outside > 0.0 { outside } else { inside });
    }
    eprintln!(
        "{foreground} px, {mask_mismatches} mask mismatches, max ray error {max_ray_error:.2e} px, \
         max distance from the surface {max_surface_m:.2e} m"
    );
    assert!(foreground > 2000, "only {foreground} foreground pixels");
    // The mask is the exact hit test: only rays through an edge to within rounding may differ.
    assert!(mask_mismatches <= 2, "{mask_mismatches} mask mismatches");
    // f32 storage of the point: ~1e-7 relative.
    assert!(max_ray_error < 0.01, "max ray error {max_ray_error} px");
    assert!(
        max_surface_m < 1e-5,
        "max distance from the surface {max_surface_m} m"
    );
    assert_eq!(frame.px_count_all, vec![foreground as u64]);
    // The colour covers the object: every foreground pixel is opaque or nearly so.
    let transparent = (0..frame.instance_ids.len())
        .filter(|&k| frame.instance_ids[k] != 0 && frame.color_srgb[4 * k + 3] < 128)
        .count();
    assert!(
        transparent <= foreground / 100,
        "{transparent} transparent foreground pixels"
    );
}

#[test]
fn pinhole_rays_reproduce_the_pinhole_render() {
    let (width, height) = (128u32, 96u32);
    let intrinsics = Intrinsics::centred(1.3 * f64::from(width), width, height);
    let pose = Pose::new(
        Rotation3::from_euler_angles(0.4, -0.7, 0.2),
        Vector3::new(0.1, -0.05, 3.0),
    );
    let rays = PixelRays::from_fn(width, height, |u, v| {
        [
            (u - intrinsics.cx) / intrinsics.f_px,
            (v - intrinsics.cy) / intrinsics.f_px,
        ]
    });
    let mut renderer = renderer();
    let through_rays = render_rays(&mut renderer, pose, &rays);
    let model = renderer.upload(&cuboid([0.5, 0.8, 0.4])).expect("upload");
    let objects = [ObjectInstance::new(model, pose, 1)];
    let pinhole = renderer
        .render(&FrameSpec {
            intrinsics,
            lighting: lighting(),
            objects: &objects,
        })
        .expect("render");
    let differing = (0..pinhole.instance_ids.len())
        .filter(|&k| pinhole.instance_ids[k] != through_rays.instance_ids[k])
        .count();
    // The rasteriser's coverage rule and the exact hit test differ only on edge pixels.
    let edge_budget = (2 * (width + height) / 10) as usize;
    assert!(differing <= edge_budget, "{differing} pixels differ");
    let mut max_m = 0.0f32;
    for k in 0..pinhole.instance_ids.len() {
        if pinhole.instance_ids[k] != 0 && through_rays.instance_ids[k] != 0 {
            for c in 0..3 {
                let d =
                    (pinhole.points_in_object[k][c] - through_rays.points_in_object[k][c]).abs();
                max_m = max_m.max(d);
            }
        }
    }
    assert!(max_m < 1e-4, "location fields differ by {max_m} m");
}

/// Every foreground location-field point of every sample of `root` projects through the
/// annotated camera onto its pixel centre; returns the largest distance (px) and the count.
fn dataset_reprojection(root: &std::path::Path) -> (f64, usize) {
    let dataset = synth::dataset::Dataset::open(root).expect("open");
    let (mut max_px, mut count) = (0.0f64, 0usize);
    for image in dataset.images() {
        let camera = image.camera().expect("a valid camera");
        let mask = dataset.mask(image).expect("mask");
        let field = dataset.location_field(image).expect("lf");
        let w = image.width as usize;
        for (k, (&id, p)) in mask.ids.iter().zip(&field).enumerate() {
            if id == 0 {
                continue;
            }
            let object = image
                .objects
                .iter()
                .find(|o| o.instance_id == id)
                .expect("object");
            let x = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let uv = camera
                .project(&object.pose().transform(&x))
                .expect("projects");
            let (col, row) = ((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
            max_px = max_px.max((uv.x - col).hypot(uv.y - row));
            count += 1;
        }
        for object in &image.objects {
            let pose = object.pose();
            for (corner, annotated) in object.box_corners_3d.iter().zip(&object.box_corners_2d) {
                let uv = camera
                    .project(&pose.transform(&Vector3::from(*corner)))
                    .expect("corner projects");
                assert!(
                    (uv.x - annotated[0]).abs() < 1e-9 && (uv.y - annotated[1]).abs() < 1e-9,
                    "corner {annotated:?} against {uv:?}"
                );
            }
        }
    }
    (max_px, count)
}

#[test]
fn camera_presets_generate_exact_samples_that_synth_check_passes() {
    for (preset, distortion) in [
        ("phone", Some("standard")),
        ("crop", None),
        ("action-camera", Some("fisheye")),
    ] {
        let dir = crate::util::TempDir::new(&format!("camera-{preset}"));
        let out = dir.path().join("data");
        let scene = format!("{}/scenes/{preset}.toml", env!("CARGO_MANIFEST_DIR"));
        crate::util::generate(&out, &["--scene", &scene, "--n", "3", "--size", "160x120"]);
        let (max_px, count) = dataset_reprojection(&out);
        eprintln!("{preset}: {count} foreground px, max reprojection {max_px:.2e} px");
        assert!(count > 500, "{preset}: only {count} foreground pixels");
        assert!(
            max_px < 0.01,
            "{preset}: location field reprojects {max_px} px off"
        );
        let lines = std::fs::read_to_string(out.join("annotations.jsonl")).expect("annotations");
        let first: serde_json::Value =
            serde_json::from_str(lines.lines().next().expect("a line")).expect("json");
        assert_eq!(
            first["distortion"]["model"].as_str(),
            distortion,
            "{preset}: {}",
            first["distortion"]
        );
        let output = crate::util::synth(&["check", out.to_str().expect("utf-8")]);
        assert!(
            output.status.success(),
            "{preset}: synth check failed: {}{}",
            String::from_utf8_lossy(&output.stdout),
            crate::util::stderr(&output)
        );
        exports_carry_the_camera(preset, &out, &first);
        // The simulated Stage 1 and Stage 2 run through the full camera (tests/simulate.rs
        // checks their accuracy).
        let output =
            crate::util::synth(&["simulate", "--noise", "none", out.to_str().expect("utf-8")]);
        assert!(
            output.status.success(),
            "{preset}: {}",
            crate::util::stderr(&output)
        );
        eval_scores_through_the_full_camera(preset, &out, distortion.is_some());
    }
}

/// `synth eval` of the true poses with the image's own camera scores zero e_P: the ground
/// truth is projected through the same full camera. The same poses stated with the lens left
/// out score above zero.
fn eval_scores_through_the_full_camera(preset: &str, root: &std::path::Path, lens: bool) {
    let lines = std::fs::read_to_string(root.join("annotations.jsonl")).expect("annotations");
    let predictions = |with_lens: bool| -> String {
        lines
            .lines()
            .map(|line| {
                let a: serde_json::Value = serde_json::from_str(line).expect("json");
                let k = &a["K"];
                let objects: Vec<serde_json::Value> = a["objects"]
                    .as_array()
                    .expect("objects")
                    .iter()
                    .map(|o| {
                        serde_json::json!({
                            "instance_id": o["instance_id"],
                            "bbox": o["bbox_amodal"],
                            "pose": {"R": o["R"], "t": o["t"]},
                        })
                    })
                    .collect();
                let mut p = serde_json::json!({
                    "image_id": a["image_id"],
                    "width": a["width"],
                    "height": a["height"],
                    "f_px": k[0][0],
                    "fy": k[1][1],
                    "skew": k[0][1],
                    "cx": k[0][2],
                    "cy": k[1][2],
                    "objects": objects,
                });
                if with_lens && !a["distortion"].is_null() {
                    p["distortion"] = a["distortion"].clone();
                }
                p.to_string() + "\n"
            })
            .collect()
    };
    let med_err_p = |with_lens: bool| -> f64 {
        let pred = root.join(format!("pred-{with_lens}.jsonl"));
        std::fs::write(&pred, predictions(with_lens)).expect("write predictions");
        let json = root.join(format!("eval-{with_lens}.json"));
        let output = crate::util::synth(&[
            "eval",
            "--gt",
            root.to_str().expect("utf-8"),
            "--pred",
            pred.to_str().expect("utf-8"),
            "--json",
            json.to_str().expect("utf-8"),
        ]);
        assert!(
            output.status.success(),
            "{preset}: eval: {}",
            crate::util::stderr(&output)
        );
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("parse");
        let rows = report["table"]["rows"].as_array().expect("rows");
        let mean = rows.last().expect("the mean row");
        mean["summary"]["med_err_p"].as_f64().expect("med_err_p")
    };
    let exact = med_err_p(true);
    eprintln!("{preset}: eval of the true poses, MedErr_P {exact:.2e}");
    assert!(
        exact < 1e-9,
        "{preset}: MedErr_P {exact} for the true poses"
    );
    if lens {
        let without = med_err_p(false);
        eprintln!("{preset}: the same poses without the lens, MedErr_P {without:.2e}");
        assert!(
            without > 1e-4,
            "{preset}: leaving the lens out scores {without}"
        );
    }
}

/// COCO's annotations, Pix3D's entries and BOP's `scene_camera.json` hold the annotation's full `K`
/// and its distortion.
fn exports_carry_the_camera(preset: &str, root: &std::path::Path, first: &serde_json::Value) {
    let read_json = |path: std::path::PathBuf| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(&path).expect("export written")).expect("json")
    };
    let export =
        |format: &str| crate::util::synth(&["export", format, root.to_str().expect("utf-8")]);
    for format in ["coco", "bop"] {
        let output = export(format);
        assert!(
            output.status.success(),
            "{preset}: export {format}: {}",
            crate::util::stderr(&output)
        );
    }
    let coco = read_json(root.join("coco.json"));
    let annotation = &coco["annotations"][0];
    assert_eq!(annotation["K"], first["K"], "{preset}: COCO K");
    assert_eq!(
        annotation["distortion"], first["distortion"],
        "{preset}: COCO distortion"
    );
    // Pix3D has no principal point: an image whose principal point is off the centre is refused
    // with a message naming it; otherwise the extra keys carry the camera.
    let output = export("pix3d");
    let any_off_centre = std::fs::read_to_string(root.join("annotations.jsonl"))
        .expect("annotations")
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).expect("json"))
        .any(|r| {
            let k = |i: usize, j: usize| r["K"][i][j].as_f64().expect("K");
            let (w, h) = (
                r["width"].as_f64().expect("w"),
                r["height"].as_f64().expect("h"),
            );
            k(0, 2) != w / 2.0 || k(1, 2) != h / 2.0
        });
    if any_off_centre {
        assert_eq!(
            output.status.code(),
            Some(2),
            "{preset}: Pix3D accepted an offset"
        );
        assert!(
            crate::util::stderr(&output).contains("principal point"),
            "{preset}: {}",
            crate::util::stderr(&output)
        );
    } else {
        assert!(
            output.status.success(),
            "{preset}: {}",
            crate::util::stderr(&output)
        );
        let entry = &read_json(root.join("pix3d.json"))[0];
        assert_eq!(entry["K"], first["K"], "{preset}: Pix3D K");
        assert_eq!(
            entry["distortion"], first["distortion"],
            "{preset}: Pix3D distortion"
        );
    }
    let scene_camera = read_json(root.join("bop/train/000000/scene_camera.json"));
    let camera = scene_camera
        .as_object()
        .and_then(|m| m.values().next())
        .expect("a camera");
    let k: Vec<f64> = first["K"]
        .as_array()
        .expect("K rows")
        .iter()
        .flat_map(|row| row.as_array().expect("a row").iter())
        .map(|v| v.as_f64().expect("a number"))
        .collect();
    let cam_k: Vec<f64> = camera["cam_K"]
        .as_array()
        .expect("cam_K")
        .iter()
        .map(|v| v.as_f64().expect("a number"))
        .collect();
    assert_eq!(cam_k, k, "{preset}: BOP cam_K");
    assert_eq!(
        camera["distortion"], first["distortion"],
        "{preset}: BOP distortion"
    );
    // One object and nothing in front of it: its full silhouette (`mask/`, ray cast through the
    // camera for a lens) is its visible mask, pixel for pixel but for rays that graze an edge
    // within rounding.
    let scene = root.join("bop/train/000000");
    let info = read_json(scene.join("scene_gt_info.json"));
    let mut images = 0;
    for (im_id, objects) in info.as_object().expect("images") {
        if objects.as_array().map(Vec::len) != Some(1) {
            continue;
        }
        let name = format!("{:06}_000000.png", im_id.parse::<u64>().expect("im_id"));
        let read = |folder: &str| {
            image::open(scene.join(folder).join(&name))
                .expect("mask")
                .to_luma8()
        };
        let (full, visible) = (read("mask"), read("mask_visib"));
        let differ = full
            .pixels()
            .zip(visible.pixels())
            .filter(|(a, b)| a != b)
            .count();
        let covered = visible.pixels().filter(|p| p.0[0] > 0).count();
        eprintln!(
            "{preset}: image {im_id}: mask/ and mask_visib/ differ at {differ} of {covered} px"
        );
        assert!(covered > 50, "{preset}: image {im_id} shows {covered} px");
        assert!(
            differ <= 2,
            "{preset}: image {im_id}: mask/ and mask_visib/ differ at {differ} px"
        );
        images += 1;
    }
    assert!(images > 0, "{preset}: no single-object image");
}

#[test]
fn folding_lenses_and_bad_camera_keys_are_refused_naming_the_key() {
    let dir = crate::util::TempDir::new("camera-bad-keys");
    for (body, needle) in [
        (
            "[camera.distortion]\nmodel = \"standard\"\nk1 = [-0.9, 0.0]\n",
            "camera.distortion.k1 is valid in",
        ),
        (
            "[camera]\naspect = [0.0, 1.0]\n",
            "camera.aspect[0] = 0 is outside the allowed range [0.5, 2]",
        ),
        (
            "[camera.distortion]\nmodel = \"fisheye\"\np1 = [0.0, 0.01]\n",
            "camera.distortion.p1 = 0.01 is outside the allowed range [0, 0]: the fisheye model",
        ),
        (
            "[camera]\nprincipal_offset = [-0.5, 0.5]\n[camera.crop]\nframe_scale = [1.0, 2.0]\n",
            "camera.principal_offset = 0.5 is outside",
        ),
    ] {
        let scene = dir.path().join("bad.toml");
        std::fs::write(&scene, body).expect("write scene");
        let out = dir.path().join("out");
        let output = crate::util::synth(&[
            "generate",
            "--scene",
            scene.to_str().expect("utf-8"),
            "--n",
            "1",
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        let err = crate::util::stderr(&output);
        assert_eq!(output.status.code(), Some(2), "{body}: {err}");
        assert!(err.contains(needle), "{body}: {err}");
        assert!(err.contains("bad.toml"), "{err}");
        assert!(!out.exists(), "{body}: wrote {}", out.display());
    }
}

/// Casting only the pixels near an object ([`RayCasts::NearObjects`], what `synth generate`
/// does) gives the same location field, mask and pixel counts, bit for bit, as casting every
/// pixel's exact ray, through a barrel lens and a fisheye, with two overlapping objects.
#[test]
fn casting_near_objects_only_changes_no_bit_of_the_location_field_mask_or_counts() {
    use synth::camera::{CameraModel, CameraParams, Distortion};
    use synth::render::RayCasts;
    let (width, height) = (200u32, 150u32);
    let lenses = [
        Distortion::standard(-0.1, 0.05, 0.002, -0.002, 0.0),
        Distortion::fisheye(0.06, -0.01, 0.0, 0.0),
    ];
    let mut renderer = renderer();
    let near_box = renderer.upload(&cuboid([0.5, 0.8, 0.4])).expect("upload");
    let far_box = renderer.upload(&cuboid([0.9, 0.3, 0.6])).expect("upload");
    let objects = [
        ObjectInstance::new(
            near_box,
            Pose::new(
                Rotation3::from_euler_angles(0.4, -0.7, 0.2),
                Vector3::new(0.2, -0.05, 2.2),
            ),
            1,
        ),
        ObjectInstance::new(
            far_box,
            Pose::new(
                Rotation3::from_euler_angles(-0.2, 0.5, 0.1),
                Vector3::new(-0.45, 0.35, 2.8),
            ),
            2,
        ),
    ];
    for distortion in lenses {
        let camera = CameraModel::new(CameraParams {
            fx: f64::from(width),
            fy: f64::from(width),
            cx: 0.52 * f64::from(width),
            cy: 0.48 * f64::from(height),
            skew: 0.0,
            width,
            height,
            distortion,
        })
        .expect("a valid camera");
        for count in [1, 2] {
            let spec = FrameSpec {
                intrinsics: Intrinsics::centred(100.0, width, height),
                lighting: lighting(),
                objects: &objects[..count],
            };
            let mut render = |casts| {
                renderer
                    .render_camera_lit(&spec, None, &camera, None, casts)
                    .expect("render")
            };
            let near = render(RayCasts::NearObjects);
            let every = render(RayCasts::Everywhere);
            let name = format!("{} with {count} object(s)", distortion.model_name());
            let foreground = every.instance_ids.iter().filter(|&&id| id != 0).count();
            assert!(
                foreground > 3000,
                "{name}: only {foreground} foreground pixels"
            );
            let mask_differs = (0..every.instance_ids.len())
                .filter(|&k| near.instance_ids[k] != every.instance_ids[k])
                .count();
            assert_eq!(mask_differs, 0, "{name}: {mask_differs} mask pixels differ");
            let bits = |f: &RenderedFrame| -> Vec<u32> {
                f.points_in_object
                    .iter()
                    .flatten()
                    .map(|c| c.to_bits())
                    .collect()
            };
            assert!(
                bits(&near) == bits(&every),
                "{name}: location fields differ"
            );
            assert_eq!(
                near.px_count_all, every.px_count_all,
                "{name}: pixel counts"
            );
            assert_eq!(near.px_count_all.len(), count);
            // The colour of pixels left uncast is resampled at their approximate ray (within
            // 0.01 px of the exact one): at most a rounding step apart.
            let most = near
                .color_srgb
                .iter()
                .zip(&every.color_srgb)
                .map(|(a, b)| a.abs_diff(*b))
                .max()
                .unwrap_or(0);
            assert!(most <= 1, "{name}: colours differ by {most} levels");
        }
    }
}

#[test]
fn frames_through_a_lens_give_the_same_bytes_whatever_the_encoder_count() {
    // One encoder casts each frame's rays on every core; several cast frames side by side, each
    // on a thread of its own, while the next frame renders. Two to three objects, so that the
    // pixel counts come from each object's own buffer as well.
    let dir = crate::util::TempDir::new("camera-encoders");
    let phone =
        std::fs::read_to_string(format!("{}/scenes/phone.toml", env!("CARGO_MANIFEST_DIR")))
            .expect("the phone preset");
    let several = phone.replace("min = 1\nmax = 1\n", "min = 2\nmax = 3\n");
    assert_ne!(several, phone, "the preset draws one object");
    let scene = dir.path().join("scene.toml");
    std::fs::write(&scene, several).expect("scene");
    let scene = scene.to_str().expect("utf-8");
    let common = [
        "--scene", scene, "--n", "5", "--size", "128x96", "--seed", "5",
    ];
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    crate::util::generate(&a, &[&common[..], &["--threads", "1"]].concat());
    crate::util::generate(&b, &[&common[..], &["--threads", "3"]].concat());
    let lines = std::fs::read_to_string(a.join("annotations.jsonl")).expect("annotations");
    assert!(lines.contains("\"standard\""), "the lens is drawn");
    assert!(
        lines
            .lines()
            .any(|l| l.matches("\"px_count_all\"").count() > 1),
        "some image holds several objects"
    );
    crate::util::assert_same_tree(&a, &b);
}
