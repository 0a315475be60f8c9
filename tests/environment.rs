//! `[environment]`: the room or street around the objects. It changes the RGB image only (the
//! location field, mask and depth keep their bytes), its floor lies under the objects at the
//! camera height the annotation records, and the context pass draws it in the sample's true
//! perspective.

use std::path::Path;

use nalgebra::{Point2, Vector3};
use synth::camera::{Intrinsics, Pose};
use synth::category::Category;
use synth::dataset::manifest::Manifest;
use synth::dataset::read_annotations;
use synth::mesh::{Material, Mesh};
use synth::render::{
    BackendChoice, CONTEXT_NEAR_M, ContextInstance, FrameSpec, Lighting, ObjectInstance, Renderer,
};
use synth::scene::{SceneSpec, centred_rotation, pose_through_pixel};

use crate::util::{TempDir, generate, stderr, synth, tree};

/// Tolerance of the recorded camera height against the pose: both come from the same f64s.
const HEIGHT_TOLERANCE_M: f64 = 1e-9;

fn write_scene(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write scene");
    path.to_str().expect("utf-8").to_owned()
}

fn scene_text(category: &str, environment: &str) -> String {
    format!(
        "[objects]\ncategory = \"{category}\"\nmin = 1\nmax = 2\n\
         [pose]\nelevation_deg = [5.0, 35.0]\n\
         [camera]\nfocal_mm = {{ distribution = \"log-uniform\", min = 20.0, max = 60.0 }}\n\
         {environment}"
    )
}

fn files_under<'a>(files: &'a [(String, Vec<u8>)], dir: &str) -> Vec<&'a (String, Vec<u8>)> {
    files.iter().filter(|(p, _)| p.starts_with(dir)).collect()
}

#[test]
fn an_environment_changes_the_rgb_image_and_nothing_else() {
    let dir = TempDir::new("environment-rgb-only");
    for (category, kind) in [("chair", "room"), ("car", "ground")] {
        let plain = write_scene(dir.path(), "plain.toml", &scene_text(category, ""));
        let plain_out = dir.path().join(format!("{kind}-plain"));
        generate(
            &plain_out,
            &["--scene", &plain, "--n", "4", "--size", "96x72"],
        );
        let with = write_scene(
            dir.path(),
            "with.toml",
            &scene_text(category, &format!("[environment]\nkind = \"{kind}\"\n")),
        );
        let with_out = dir.path().join(kind);
        generate(
            &with_out,
            &["--scene", &with, "--n", "4", "--size", "96x72"],
        );
        let (a, b) = (tree(&plain_out), tree(&with_out));
        for sub in ["lf/", "mask/", "depth/", "models/"] {
            assert_eq!(
                files_under(&a, sub),
                files_under(&b, sub),
                "{kind}: {sub} changed"
            );
        }
        let rgb_a = files_under(&a, "rgb/");
        let rgb_b = files_under(&b, "rgb/");
        assert_eq!(rgb_a.len(), 4);
        assert!(
            rgb_a.iter().zip(&rgb_b).all(|(x, y)| x.1 != y.1),
            "{kind}: every RGB image shows the environment"
        );
        let plain_lines = read_annotations(&plain_out).expect("annotations");
        let lines = read_annotations(&with_out).expect("annotations");
        for (p, mut w) in plain_lines.into_iter().zip(lines) {
            let record = w.environment.take().expect("the environment is recorded");
            assert_eq!(format!("{:?}", record.kind).to_lowercase(), kind);
            assert_eq!(p, w, "{kind}: annotations differ beyond the environment");
        }
    }
}

#[test]
fn the_floor_lies_under_the_objects_at_the_recorded_camera_height() {
    let dir = TempDir::new("environment-height");
    let scene = write_scene(
        dir.path(),
        "room.toml",
        "[objects]\ncategory = \"sofa\"\n[pose]\nelevation_deg = [0.0, 40.0]\n\
         [environment]\nkind = \"room\"\n",
    );
    let out = dir.path().join("d");
    generate(&out, &["--scene", &scene, "--n", "12", "--size", "64x48"]);
    let manifest: Manifest =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).expect("read"))
            .expect("manifest");
    for a in read_annotations(&out).expect("annotations") {
        let object = &a.objects[0];
        let dims = manifest
            .models
            .iter()
            .find(|m| m.id == object.model.id)
            .expect("model")
            .dims;
        let pose = object.pose();
        // The camera centre in the object frame, above the floor plane y = -dims.y / 2.
        let centre = -(pose.rotation.inverse() * pose.translation);
        let height = centre.y + dims[1] / 2.0;
        let record = a.environment.expect("room");
        assert!(
            (record.camera_height_m - height).abs() < HEIGHT_TOLERANCE_M,
            "image {}: recorded {} m, pose gives {height} m",
            a.image_id,
            record.camera_height_m
        );
        assert!(height >= synth::scene::MIN_CAMERA_HEIGHT_M);
        assert!(
            record.wall_height_m > height,
            "the camera is below the wall tops"
        );
        assert!(record.size_m[0] > dims[0] && record.size_m[1] > dims[2]);
    }
}

/// A `side_m` square floor of one flat red, centred below the origin at height `floor_y`.
fn red_floor(side_m: f32, floor_y: f32) -> Mesh {
    let h = side_m / 2.0;
    Mesh {
        positions: vec![
            [-h, floor_y, -h],
            [-h, floor_y, h],
            [h, floor_y, h],
            [h, floor_y, -h],
        ],
        normals: vec![[0.0, 1.0, 0.0]; 4],
        uvs: Vec::new(),
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        triangle_materials: vec![0, 0],
        materials: vec![Material {
            name: "red".into(),
            base_color: [1.0, 0.0, 0.0],
            ..Default::default()
        }],
    }
}

/// Whether the ray through image point `(u, v)` meets the floor square in front of the camera
/// beyond the context pass's near plane.
fn ray_hits_floor(
    intrinsics: &Intrinsics,
    pose: &Pose,
    u: f64,
    v: f64,
    floor_y: f64,
    half_side_m: f64,
) -> bool {
    let ray_camera = Vector3::new(
        (u - intrinsics.cx) / intrinsics.f_px,
        (v - intrinsics.cy) / intrinsics.f_px,
        1.0,
    );
    let object_from_camera = pose.rotation.inverse();
    let origin = -(object_from_camera * pose.translation);
    let direction = object_from_camera * ray_camera;
    if direction.y >= 0.0 {
        return false;
    }
    let s = (floor_y - origin.y) / direction.y;
    let hit = origin + direction * s;
    // `s` scales a ray of unit camera z: it is the hit's depth.
    s > CONTEXT_NEAR_M && hit.x.abs() < half_side_m && hit.z.abs() < half_side_m
}

#[test]
fn the_context_pass_draws_the_floor_in_true_perspective_and_leaves_the_location_field_alone() {
    let model = synth::procedural::pool_model(Category::Chair, 0, 0).mesh;
    let dims = model.dims();
    let floor_y = -dims.y / 2.0;
    let half_side_m = 6.0;
    let floor = red_floor(2.0 * half_side_m as f32, floor_y as f32);
    let lighting = Lighting {
        direction_in_camera: [0.0, 0.0, -1.0],
        radiance: [0.0; 3],
        ambient: [1.0; 3],
    };
    let mut renderer = Renderer::new(BackendChoice::Auto).expect("renderer");
    let object = renderer.upload(&model).expect("upload");
    let context = renderer.upload_context(&floor).expect("upload floor");
    let intrinsics = Intrinsics::from_f_mm(28.0, 160, 120);
    let mut disagreements = 0;
    let mut checked = 0;
    for (azimuth_deg, elevation_deg, inplane_deg) in
        [(30.0, 10.0, 0.0), (200.0, 25.0, 8.0), (95.0, 3.0, -6.0)]
    {
        let rotation = centred_rotation(
            f64::to_radians(azimuth_deg),
            f64::to_radians(elevation_deg),
            f64::to_radians(inplane_deg),
        );
        let centre = Point2::new(intrinsics.cx + 10.0, intrinsics.cy - 5.0);
        let pose = pose_through_pixel(&intrinsics, &rotation, 3.0, centre);
        let instances = [ObjectInstance::new(object, pose, 1)];
        let spec = FrameSpec {
            intrinsics,
            lighting,
            objects: &instances,
        };
        let alone = renderer.render(&spec).expect("render");
        let with = renderer
            .render_in(
                &spec,
                Some(&ContextInstance {
                    model: context,
                    camera_from_context: pose,
                }),
            )
            .expect("render with floor");
        assert_eq!(alone.instance_ids, with.instance_ids, "the mask changed");
        assert_eq!(
            alone.points_in_object, with.points_in_object,
            "the location field changed"
        );
        assert_eq!(alone.px_count_all, with.px_count_all);
        for row in 0..intrinsics.height {
            for col in 0..intrinsics.width {
                let i = (row * intrinsics.width + col) as usize;
                let rgba = &with.color_srgb[4 * i..4 * i + 4];
                if with.instance_ids[i] != 0 {
                    assert_eq!(
                        rgba,
                        &alone.color_srgb[4 * i..4 * i + 4],
                        "object pixel changed"
                    );
                    continue;
                }
                // Classify only pixels whose four corners agree: the floor's edges and the
                // horizon may cut the others.
                let corners = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)].map(|(du, dv)| {
                    ray_hits_floor(
                        &intrinsics,
                        &pose,
                        f64::from(col) + du,
                        f64::from(row) + dv,
                        floor_y,
                        half_side_m,
                    )
                });
                if corners.iter().any(|&c| c != corners[0]) {
                    continue;
                }
                checked += 1;
                let drawn = rgba[3] == 255 && rgba[0] == 255 && rgba[1] == 0 && rgba[2] == 0;
                let empty = rgba[3] == 0;
                if !(if corners[0] { drawn } else { empty }) {
                    disagreements += 1;
                }
            }
        }
    }
    assert!(checked > 30_000, "{checked} pixels checked");
    assert_eq!(
        disagreements, 0,
        "{disagreements} of {checked} pixels disagree with the floor's projection"
    );
}

#[test]
fn environment_keys_are_range_checked_by_name() {
    for (text, expected) in [
        ("margin_m = [0.05, 1.0]", "environment.margin_m[0] = 0.05"),
        ("wall_height_m = [3.0, 2.5]", "environment.wall_height_m"),
        (
            "ceiling_probability = 1.5",
            "environment.ceiling_probability = 1.5",
        ),
        ("kind = \"moon\"", "kind"),
        ("doors = 2", "doors"),
    ] {
        let err = SceneSpec::from_toml_str(&format!("[environment]\n{text}\n"), "e.toml")
            .expect_err(text)
            .to_string();
        assert!(err.contains("e.toml"), "{err}");
        assert!(err.contains(expected), "{text}: {err}");
    }
    let dir = TempDir::new("environment-cli");
    let scene = write_scene(
        dir.path(),
        "bad.toml",
        "[environment]\nkind = \"room\"\nmargin_m = [0.0, 1.0]\n",
    );
    let out = dir.path().join("d");
    let output = synth(&[
        "generate",
        "--scene",
        &scene,
        "--n",
        "1",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("environment.margin_m[0]"),
        "{}",
        stderr(&output)
    );
    assert!(!out.exists(), "nothing written");
}

#[test]
fn the_environment_is_left_out_of_the_manifest_at_its_default() {
    let plain = SceneSpec::from_toml_str("[environment]\nkind = \"none\"\n", "s.toml").expect("ok");
    assert!(
        !plain
            .to_toml_string()
            .expect("toml")
            .contains("[environment]")
    );
    for preset in ["indoor", "street"] {
        let scene = SceneSpec::preset(preset).expect("preset");
        assert_ne!(
            scene.environment().kind,
            synth::scene::EnvironmentKind::None
        );
        let text = scene.to_toml_string().expect("toml");
        assert_eq!(
            SceneSpec::from_toml_str(&text, "round trip").expect("parses"),
            scene
        );
    }
}

/// `model` at `pose` over `floor` (its context, at the same pose), rendered once with
/// `shadows` on or off.
fn render_on_floor(
    model: &Mesh,
    floor: &Mesh,
    intrinsics: Intrinsics,
    pose: Pose,
    lighting: Lighting,
    shadows: bool,
) -> synth::render::RenderedFrame {
    let options = synth::render::RenderOptions {
        shadows,
        ..Default::default()
    };
    let mut renderer = Renderer::with_options(BackendChoice::Auto, options).expect("renderer");
    let object = renderer.upload(model).expect("upload");
    let context = renderer.upload_context(floor).expect("floor");
    let instances = [ObjectInstance::new(object, pose, 1)];
    renderer
        .render_in(
            &FrameSpec {
                intrinsics,
                lighting,
                objects: &instances,
            },
            Some(&ContextInstance {
                model: context,
                camera_from_context: pose,
            }),
        )
        .expect("render")
}

#[test]
fn objects_cast_shadows_on_the_floor_when_shadows_are_on() {
    // A chair on a red floor, lit from straight above: with shadows on, the floor right below
    // its seat is darker than the floor beside it; with them off the two are equal.
    let model = synth::procedural::pool_model(Category::Chair, 0, 0).mesh;
    let dims = model.dims();
    let floor_y = -dims.y / 2.0;
    let floor = red_floor(12.0, floor_y as f32);
    let intrinsics = Intrinsics::from_f_mm(28.0, 160, 120);
    let rotation = centred_rotation(f64::to_radians(20.0), f64::to_radians(50.0), 0.0);
    let pose = pose_through_pixel(
        &intrinsics,
        &rotation,
        3.0,
        Point2::new(intrinsics.cx, intrinsics.cy),
    );
    // Towards the light: the object's +y in camera coordinates.
    let up = pose.rotation * Vector3::y();
    let lighting = Lighting {
        direction_in_camera: [up.x as f32, up.y as f32, up.z as f32],
        radiance: [0.8; 3],
        ambient: [0.2; 3],
    };
    let floor_pixel = |x: f64, z: f64| {
        let p = pose.transform(&Vector3::new(x, floor_y, z));
        let q = intrinsics.project(&p).expect("in front");
        (q.x as u32, q.y as u32)
    };
    // Below the seat's centre, and 1.5 m to the side.
    let (under, beside) = (floor_pixel(0.0, 0.0), floor_pixel(1.5, 0.0));
    let red_at = |shadows: bool| {
        let frame = render_on_floor(&model, &floor, intrinsics, pose, lighting, shadows);
        let red = |(col, row): (u32, u32)| {
            let i = (row * intrinsics.width + col) as usize;
            assert_eq!(frame.instance_ids[i], 0, "({col}, {row}) shows the floor");
            frame.color_srgb[4 * i]
        };
        (red(under), red(beside))
    };
    let (under_lit, beside_lit) = red_at(false);
    assert_eq!(
        under_lit, beside_lit,
        "without shadows the floor is evenly lit"
    );
    assert_eq!(
        beside_lit, 255,
        "a light from straight above lights the floor fully"
    );
    let (under_shadowed, beside) = red_at(true);
    assert_eq!(
        beside, beside_lit,
        "the floor beside the chair is lit as before"
    );
    // Lit: 0.2 + 0.8 = 1 (sRGB 255); in the seat's shadow at most the ambient 0.2 plus a
    // filtered edge, sRGB 124 for 0.2.
    assert!(
        under_shadowed < 160,
        "under the seat: red {under_shadowed}, lit {beside}"
    );
}

#[test]
fn shadows_fall_away_from_the_light_and_only_with_shadows_on() {
    // Oblique lights from several sides: with shadows on some floor pixels darken (the chair's
    // shadow); with them off none differ from the unshadowed Lambert floor.
    let model = synth::procedural::pool_model(Category::Chair, 0, 0).mesh;
    let dims = model.dims();
    let floor = red_floor(12.0, (-dims.y / 2.0) as f32);
    let intrinsics = Intrinsics::from_f_mm(28.0, 160, 120);
    let rotation = centred_rotation(f64::to_radians(20.0), f64::to_radians(50.0), 0.0);
    let pose = pose_through_pixel(
        &intrinsics,
        &rotation,
        3.0,
        Point2::new(intrinsics.cx, intrinsics.cy),
    );
    let render = |shadows: bool, lighting: Lighting| {
        render_on_floor(&model, &floor, intrinsics, pose, lighting, shadows)
    };
    for (elevation_deg, azimuth_deg) in [(60.0f64, 0.0f64), (45.0, 90.0), (35.0, 200.0)] {
        let (e, a) = (elevation_deg.to_radians(), azimuth_deg.to_radians());
        let towards_light =
            pose.rotation * Vector3::new(e.cos() * a.sin(), e.sin(), e.cos() * a.cos());
        let lighting = Lighting {
            direction_in_camera: [
                towards_light.x as f32,
                towards_light.y as f32,
                towards_light.z as f32,
            ],
            radiance: [0.8; 3],
            ambient: [0.2; 3],
        };
        let plain = render(false, lighting);
        let shadowed = render(true, lighting);
        let floor_pixels: Vec<usize> = (0..plain.instance_ids.len())
            .filter(|&i| plain.instance_ids[i] == 0 && plain.color_srgb[4 * i + 3] == 255)
            .collect();
        // Lit floor: 0.2 + 0.8 sin(elevation) in linear light, well above the ambient's 124.
        let lit = plain.color_srgb[4 * floor_pixels[0]];
        assert!(floor_pixels.iter().all(|&i| plain.color_srgb[4 * i] == lit));
        assert!(lit > 200, "the floor is lit from above: red {lit}");
        let darkened = floor_pixels
            .iter()
            .filter(|&&i| shadowed.color_srgb[4 * i] < lit.saturating_sub(40))
            .count();
        assert!(
            darkened > 50,
            "elevation {elevation_deg}, azimuth {azimuth_deg}: {darkened} floor pixels in shadow"
        );
        assert!(
            darkened < floor_pixels.len() / 4,
            "{darkened} of {} shadowed",
            floor_pixels.len()
        );
    }
}

#[test]
fn a_light_from_above_lights_the_faces_that_look_up() {
    // A chair seen from 60 degrees above shows mostly faces that look up: a light from above
    // makes it brighter than the same light from below (two-sided shading must not turn the
    // visible faces' normals away from the camera).
    let model = synth::procedural::pool_model(Category::Chair, 0, 0).mesh;
    let intrinsics = Intrinsics::from_f_mm(28.0, 160, 120);
    let rotation = centred_rotation(f64::to_radians(20.0), f64::to_radians(60.0), 0.0);
    let pose = pose_through_pixel(
        &intrinsics,
        &rotation,
        3.0,
        Point2::new(intrinsics.cx, intrinsics.cy),
    );
    let mut renderer = Renderer::new(BackendChoice::Auto).expect("renderer");
    let object = renderer.upload(&model).expect("upload");
    let mut brightness = |sign: f64| {
        let l = pose.rotation * (Vector3::y() * sign);
        let lighting = Lighting {
            direction_in_camera: [l.x as f32, l.y as f32, l.z as f32],
            radiance: [0.8; 3],
            ambient: [0.2; 3],
        };
        let instances = [ObjectInstance::new(object, pose, 1)];
        let f = renderer
            .render(&FrameSpec {
                intrinsics,
                lighting,
                objects: &instances,
            })
            .expect("render");
        let object_pixels: Vec<usize> = (0..f.instance_ids.len())
            .filter(|&i| f.instance_ids[i] != 0)
            .collect();
        let sum: u64 = object_pixels
            .iter()
            .map(|&i| {
                f.color_srgb[4 * i..4 * i + 3]
                    .iter()
                    .map(|&c| u64::from(c))
                    .sum::<u64>()
            })
            .sum();
        sum as f64 / object_pixels.len() as f64
    };
    let (from_above, from_below) = (brightness(1.0), brightness(-1.0));
    assert!(
        from_above > 1.2 * from_below,
        "mean RGB sum {from_above} lit from above, {from_below} from below"
    );
}
