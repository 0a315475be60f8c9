//! `synth scene export`: one sample's scene as glTF 2.0 binary. The file parses with the `gltf`
//! crate; the exported camera (yfov, aspect ratio and the principal point in `extras`) and node
//! matrices project every target's box corners onto the annotated `box_corners_2d`; the
//! materials carry the models' colours; distractors and the room are there; bad input is
//! refused naming it, with nothing written.

use std::path::Path;

use nalgebra::{Matrix4, Vector3, Vector4};
use serde_json::Value;
use synth::dataset::Dataset;

use crate::util::{TempDir, generate, stderr, synth};

/// The exported matrices are f32: at these image sizes (f below 250 px) their rounding moves a
/// projected corner by well under this, pixels.
const CORNER_TOLERANCE_PX: f64 = 1e-4;
/// Material factors are f32 copies of the models' f32 colours.
const COLOUR_TOLERANCE: f64 = 1e-6;

fn write_scene(dir: &Path, text: &str) -> String {
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).expect("write scene");
    path.to_str().expect("utf-8").to_owned()
}

/// The JSON chunk of a GLB, parsed.
fn glb_json(bytes: &[u8]) -> Value {
    let len = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")) as usize;
    serde_json::from_slice(&bytes[20..20 + len]).expect("json chunk")
}

#[test]
fn an_exported_scene_reprojects_the_annotated_corners_and_carries_the_models() {
    let dir = TempDir::new("scene-export");
    let scene = write_scene(
        dir.path(),
        "[objects]\ncategory = \"chair\"\nmin = 1\nmax = 3\n\
         [objects.mix]\ntable = 1.0\n\
         [pose]\nelevation_deg = [5.0, 35.0]\n\
         [camera]\nfocal_mm = { distribution = \"log-uniform\", min = 20.0, max = 60.0 }\n\
         [environment]\nkind = \"room\"\n\
         [distractors]\nmin = 1\nmax = 3\n",
    );
    let data = dir.path().join("data");
    generate(&data, &["--scene", &scene, "--n", "4", "--size", "128x96"]);
    let dataset = Dataset::open(&data).expect("open");
    let models = dataset.models().expect("models");
    for image in dataset.images() {
        let out = dir.path().join(format!("scene-{}.glb", image.image_id));
        let output = synth(&[
            "scene",
            "export",
            data.to_str().expect("utf-8"),
            "--image",
            &image.image_id.to_string(),
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        assert!(output.status.success(), "{}", stderr(&output));
        let bytes = std::fs::read(&out).expect("read glb");
        let gltf = gltf::Gltf::from_slice(&bytes).expect("a valid glTF");
        let raw = glb_json(&bytes);

        // The camera: the focal length from yfov, the principal point from extras.
        let camera = gltf.cameras().next().expect("a camera");
        let gltf::camera::Projection::Perspective(p) = camera.projection() else {
            panic!("perspective camera");
        };
        let f_px = f64::from(image.height) / 2.0 / (f64::from(p.yfov()) / 2.0).tan();
        assert!(
            (f_px - image.f_px).abs() / image.f_px < 1e-6,
            "f {f_px} vs {}",
            image.f_px
        );
        let aspect = f64::from(p.aspect_ratio().expect("aspect"));
        assert!((aspect - f64::from(image.width) / f64::from(image.height)).abs() < 1e-6);
        let nodes = raw["nodes"].as_array().expect("nodes");
        let camera_node = &nodes[0];
        assert_eq!(camera_node["camera"], 0);
        assert!(
            camera_node.get("matrix").is_none(),
            "camera at the world origin"
        );
        let k = &camera_node["extras"]["K"];
        let (cx, cy) = (k[0][2].as_f64().expect("cx"), k[1][2].as_f64().expect("cy"));
        assert_eq!((cx, cy), (image.k[0][2], image.k[1][2]));

        // Every target's corners, through the exported node matrix and camera.
        let by_name: Vec<gltf::Node> = gltf.nodes().collect();
        for object in &image.objects {
            let node = by_name
                .iter()
                .find(|n| {
                    n.name() == Some(object.model.id.as_str()) && {
                        let extras = &nodes[n.index()]["extras"];
                        extras["instance_id"] == object.instance_id
                    }
                })
                .expect("a node per target");
            let m = node.transform().matrix();
            let world_from_object = Matrix4::from_fn(|r, c| f64::from(m[c][r]));
            for (corner, annotated) in object.box_corners_3d.iter().zip(&object.box_corners_2d) {
                let p = world_from_object * Vector4::new(corner[0], corner[1], corner[2], 1.0);
                // glTF camera (y up, looking down -z) to synth's (y down, looking down +z).
                let x = Vector3::new(p.x, -p.y, -p.z);
                let (u, v) = (f_px * x.x / x.z + cx, f_px * x.y / x.z + cy);
                let err = (u - annotated[0]).hypot(v - annotated[1]);
                assert!(
                    err < CORNER_TOLERANCE_PX,
                    "image {} object {}: corner off by {err} px",
                    image.image_id,
                    object.instance_id
                );
            }
            // Its materials: the model's colours.
            let mesh = gltf
                .meshes()
                .nth(node.mesh().expect("mesh").index())
                .expect("mesh");
            let model = &models[&object.model.id].mesh;
            for primitive in mesh.primitives() {
                let factor = primitive
                    .material()
                    .pbr_metallic_roughness()
                    .base_color_factor();
                let name = primitive.material().name().expect("named material");
                let source = model
                    .materials
                    .iter()
                    .find(|m| m.name == name)
                    .expect("the model's material");
                for (f, c) in factor.iter().zip(source.base_color) {
                    assert!((f64::from(*f) - f64::from(c)).abs() < COLOUR_TOLERANCE);
                }
                let pbr = primitive.material().pbr_metallic_roughness();
                assert!(
                    (pbr.metallic_factor() - source.metallic).abs() < 1e-6
                        && (pbr.roughness_factor() - source.roughness).abs() < 1e-6,
                    "{name}: metallic {} roughness {} vs the model's {} {}",
                    pbr.metallic_factor(),
                    pbr.roughness_factor(),
                    source.metallic,
                    source.roughness
                );
            }
        }
        let distractor_nodes = nodes
            .iter()
            .filter(|n| n["extras"]["distractor"] == Value::Bool(true))
            .count();
        assert_eq!(distractor_nodes, image.distractors.len());
        assert!(nodes.iter().any(|n| n["name"] == "environment"), "the room");
        assert_eq!(
            raw["extensions"]["KHR_lights_punctual"]["lights"][0]["type"],
            "directional"
        );
        assert!(
            nodes
                .iter()
                .any(|n| n["extensions"]["KHR_lights_punctual"]["light"] == 0)
        );
    }
}

#[test]
fn bad_input_is_refused_naming_it_and_nothing_is_written() {
    let dir = TempDir::new("scene-export-bad");
    let data = dir.path().join("data");
    generate(&data, &["--n", "2", "--size", "64x48"]);
    let out = dir.path().join("scene.glb");
    let out_arg = out.to_str().expect("utf-8");
    let missing = dir.path().join("nowhere");
    for (dataset, image, needle) in [
        (missing.to_str().expect("utf-8"), "0", "nowhere"),
        (
            data.to_str().expect("utf-8"),
            "7",
            "no sample with image_id 7",
        ),
    ] {
        let output = synth(&[
            "scene", "export", dataset, "--image", image, "--out", out_arg,
        ]);
        let message = stderr(&output);
        assert_eq!(output.status.code(), Some(2), "{message}");
        assert!(message.contains(needle), "{message}");
        assert_eq!(message.trim().lines().count(), 1, "{message}");
        assert!(!out.exists(), "nothing written");
    }
}
