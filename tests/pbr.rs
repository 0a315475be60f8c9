//! Physically based shading (`[render] shading = "pbr"`): the shader's BRDF against its CPU
//! reference on a lit sphere, Fresnel at grazing angles, glTF and MTL materials read into the
//! metallic-roughness fields, and the location field, mask and depth untouched by shading.

use std::path::Path;

use nalgebra::{Rotation3, Vector3};
use synth::camera::{Intrinsics, Pose};
use synth::mesh::{Material, Mesh};
use synth::render::brdf;
use synth::render::{
    BackendChoice, FrameSpec, Lighting, ObjectInstance, RenderOptions, RenderedFrame, Renderer,
    Shading, srgb_decode_table,
};

use crate::util::{TempDir, generate, tree, uv_sphere};

fn renderers(shading: Shading) -> Vec<(BackendChoice, Renderer)> {
    let options = RenderOptions {
        shading,
        ..Default::default()
    };
    let mut out = Vec::new();
    for choice in [BackendChoice::Vulkan, BackendChoice::Gl] {
        match Renderer::with_options(choice, options) {
            Ok(r) => out.push((choice, r)),
            Err(e) => eprintln!("skipping backend {choice}: {e}"),
        }
    }
    assert!(!out.is_empty(), "no CPU backend available");
    out
}

const SPHERE_DISTANCE_M: f64 = 3.0;

fn render_sphere(renderer: &mut Renderer, mesh: &Mesh, lighting: Lighting) -> RenderedFrame {
    let model = renderer.upload(mesh).expect("upload");
    let pose = Pose::new(
        Rotation3::identity(),
        Vector3::new(0.0, 0.0, SPHERE_DISTANCE_M),
    );
    let objects = [ObjectInstance::new(model, pose, 1)];
    let frame = renderer
        .render(&FrameSpec {
            intrinsics: Intrinsics::centred(500.0, 160, 160),
            lighting,
            objects: &objects,
        })
        .expect("render");
    renderer.remove(model);
    frame
}

/// Per foreground pixel: the unit normal and view vector at its surface point (camera
/// coordinates; the sphere's centre is at (0, 0, 3)), and the rendered linear RGB.
fn sphere_pixels(frame: &RenderedFrame) -> Vec<(Vector3<f64>, Vector3<f64>, Vector3<f64>)> {
    let decode = srgb_decode_table();
    frame
        .instance_ids
        .iter()
        .zip(&frame.points_in_object)
        .enumerate()
        .filter(|(_, (id, _))| **id == 1)
        .map(|(i, (_, p))| {
            let p = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let n = p.normalize();
            let v = -(p + Vector3::new(0.0, 0.0, SPHERE_DISTANCE_M)).normalize();
            let c = &frame.color_srgb[4 * i..4 * i + 3];
            let rgb = Vector3::from_fn(|k, _| f64::from(decode[usize::from(c[k])]));
            (n, v, rgb)
        })
        .collect()
}

/// The shaded colour the CPU reference gives a surface point.
fn reference(
    lighting: &Lighting,
    n: Vector3<f64>,
    v: Vector3<f64>,
    material: &Material,
) -> Vector3<f64> {
    let base = Vector3::from_fn(|k, _| f64::from(material.base_color[k]));
    let l = Vector3::from_fn(|k, _| f64::from(lighting.direction_in_camera[k])).normalize();
    let radiance = Vector3::from_fn(|k, _| f64::from(lighting.radiance[k]));
    let ambient = Vector3::from_fn(|k, _| f64::from(lighting.ambient[k]));
    let (m, r) = (f64::from(material.metallic), f64::from(material.roughness));
    let direct = brdf::brdf_punctual(n, v, l, base, m, r) * std::f64::consts::PI;
    direct.component_mul(&radiance)
        + brdf::brdf_uniform_ambient(n, v, base, m, r).component_mul(&ambient)
}

#[test]
fn a_lit_sphere_matches_the_cpu_brdf() {
    // One light from the upper left front; dielectric and metal at two roughnesses. Pixels away
    // from the silhouette (n.v > 0.3) are compared; the tolerance covers the sRGB target's
    // 8-bit rounding (under 0.003 linear below 0.5) and the tessellation's normals (the
    // sphere's 256 x 256 quads put interpolated normals within 0.1° of the true ones, which
    // moves a roughness-0.35 highlight by up to 2 %).
    let lighting = Lighting {
        direction_in_camera: {
            let l = Vector3::new(-0.4f32, -0.5, -0.77).normalize();
            [l.x, l.y, l.z]
        },
        radiance: [0.9, 0.85, 0.8],
        ambient: [0.15, 0.16, 0.2],
    };
    for (choice, mut renderer) in renderers(Shading::Pbr) {
        for (metallic, roughness) in [(0.0, 0.35), (0.0, 0.8), (1.0, 0.35), (1.0, 0.8)] {
            let material = Material {
                name: "ball".into(),
                base_color: [0.8, 0.45, 0.2],
                metallic,
                roughness,
                ..Default::default()
            };
            let frame = render_sphere(
                &mut renderer,
                &uv_sphere(0.5, 256, 256, material.clone()),
                lighting,
            );
            let mut compared = 0;
            let mut worst = 0.0f64;
            for (n, v, rgb) in sphere_pixels(&frame) {
                if n.dot(&v) < 0.3 {
                    continue;
                }
                let expected = reference(&lighting, n, v, &material);
                for k in 0..3 {
                    let error = (rgb[k] - expected[k].min(1.0)).abs();
                    let tolerance = 0.006 + 0.02 * expected[k];
                    worst = worst.max(error / tolerance);
                    assert!(
                        error <= tolerance,
                        "{choice} metallic {metallic} roughness {roughness}: channel {k} at \
                         n.v {:.3}: rendered {:.4}, reference {:.4}",
                        n.dot(&v),
                        rgb[k],
                        expected[k]
                    );
                }
                compared += 1;
            }
            assert!(compared > 5000, "{choice}: only {compared} pixels compared");
            eprintln!(
                "{choice} m {metallic} r {roughness}: {compared} px, worst error {worst:.2} of the tolerance"
            );
        }
    }
}

#[test]
fn fresnel_brightens_grazing_dielectrics_and_whitens_grazing_metals() {
    // Ambient light only: the reflectance itself. A dark dielectric reflects 4 % at normal
    // incidence and far more at grazing; a gold-coloured metal reflects its colour at normal
    // incidence and turns white towards grazing.
    let lighting = Lighting {
        direction_in_camera: [0.0, 0.0, 1.0],
        radiance: [0.0; 3],
        ambient: [0.8; 3],
    };
    for (choice, mut renderer) in renderers(Shading::Pbr) {
        let measure = |renderer: &mut Renderer, material: Material| {
            let frame = render_sphere(renderer, &uv_sphere(0.5, 128, 128, material), lighting);
            let mut centre = (Vector3::zeros(), 0);
            let mut rim = (Vector3::zeros(), 0);
            for (n, v, rgb) in sphere_pixels(&frame) {
                let n_dot_v = n.dot(&v);
                if n_dot_v > 0.95 {
                    centre = (centre.0 + rgb, centre.1 + 1);
                } else if (0.08..0.2).contains(&n_dot_v) {
                    rim = (rim.0 + rgb, rim.1 + 1);
                }
            }
            assert!(
                centre.1 > 20 && rim.1 > 20,
                "{choice}: {} / {}",
                centre.1,
                rim.1
            );
            (centre.0 / centre.1 as f64, rim.0 / rim.1 as f64)
        };
        let dielectric = Material {
            base_color: [0.02; 3],
            metallic: 0.0,
            roughness: 0.3,
            ..Default::default()
        };
        let (centre, rim) = measure(&mut renderer, dielectric);
        assert!(
            rim.x > 2.0 * centre.x,
            "{choice}: dielectric rim {rim} against centre {centre}"
        );
        let gold = Material {
            base_color: [1.0, 0.71, 0.29],
            metallic: 1.0,
            roughness: 0.3,
            ..Default::default()
        };
        let (centre, rim) = measure(&mut renderer, gold);
        let blue_over_red = |c: Vector3<f64>| c.z / c.x;
        assert!(
            blue_over_red(centre) < 0.45,
            "{choice}: a gold centre reflects its colour: {centre}"
        );
        assert!(
            blue_over_red(rim) > blue_over_red(centre) + 0.1,
            "{choice}: a gold rim whitens: {rim} against {centre}"
        );
    }
}

/// A 2x2 PNG of one colour.
fn write_png(path: &Path, rgba: [u8; 4]) {
    image::RgbaImage::from_pixel(2, 2, image::Rgba(rgba))
        .save(path)
        .expect("png");
}

#[test]
fn gltf_metallic_roughness_materials_are_read_with_their_maps() {
    let dir = TempDir::new("pbr-gltf");
    // One triangle with UVs; positions, normals and UVs in one external buffer.
    let mut bin = Vec::new();
    for p in [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.2]] {
        bin.extend(p.iter().flat_map(|v| v.to_le_bytes()));
    }
    for _ in 0..3 {
        bin.extend([0.0f32, 0.0, 1.0].iter().flat_map(|v| v.to_le_bytes()));
    }
    for uv in [[0.0f32, 0.0], [1.0, 0.0], [0.0, 1.0]] {
        bin.extend(uv.iter().flat_map(|v| v.to_le_bytes()));
    }
    std::fs::write(dir.path().join("tri.bin"), &bin).expect("bin");
    write_png(&dir.path().join("colour.png"), [200, 100, 50, 255]);
    write_png(&dir.path().join("mr.png"), [0, 128, 255, 255]);
    write_png(&dir.path().join("normal.png"), [128, 128, 255, 255]);
    write_png(&dir.path().join("ao.png"), [100, 100, 100, 255]);
    let json = serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{
            "attributes": {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2},
            "material": 0
        }]}],
        "materials": [{
            "name": "painted metal",
            "pbrMetallicRoughness": {
                "baseColorFactor": [0.5, 0.25, 1.0, 1.0],
                "baseColorTexture": {"index": 0},
                "metallicFactor": 0.3,
                "roughnessFactor": 0.6,
                "metallicRoughnessTexture": {"index": 1}
            },
            "normalTexture": {"index": 2, "scale": 0.5},
            "occlusionTexture": {"index": 3, "strength": 0.7}
        }],
        "textures": [{"source": 0}, {"source": 1}, {"source": 2}, {"source": 3}],
        "images": [
            {"uri": "colour.png"}, {"uri": "mr.png"}, {"uri": "normal.png"}, {"uri": "ao.png"}
        ],
        "buffers": [{"uri": "tri.bin", "byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 36},
            {"buffer": 0, "byteOffset": 36, "byteLength": 36},
            {"buffer": 0, "byteOffset": 72, "byteLength": 24}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 0.2]},
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC2"}
        ]
    });
    let path = dir.path().join("tri.gltf");
    std::fs::write(&path, serde_json::to_vec(&json).expect("json")).expect("gltf");
    let model = synth::mesh::gltf::read_gltf(&path, None).expect("read");
    let m = &model.mesh.materials[0];
    assert_eq!(m.name, "painted metal");
    assert_eq!(m.base_color, [0.5, 0.25, 1.0]);
    assert_eq!((m.metallic, m.roughness), (0.3, 0.6));
    assert_eq!((m.normal_scale, m.occlusion_strength), (0.5, 0.7));
    let texel = |t: &Option<synth::mesh::Texture>| t.as_ref().expect("map").image.get_pixel(0, 0).0;
    assert_eq!(texel(&m.base_color_texture), [200, 100, 50, 255]);
    assert_eq!(texel(&m.metallic_roughness_texture), [0, 128, 255, 255]);
    assert_eq!(texel(&m.normal_texture), [128, 128, 255, 255]);
    assert_eq!(texel(&m.occlusion_texture), [100, 100, 100, 255]);
    assert!(m.procedural.is_none());

    // A broken map is a warning naming the file; the material goes without it.
    std::fs::write(dir.path().join("mr.png"), b"not a png").expect("corrupt");
    let model = synth::mesh::gltf::read_gltf(&path, None).expect("read");
    let m = &model.mesh.materials[0];
    assert!(m.metallic_roughness_texture.is_none());
    assert!(m.normal_texture.is_some());
    assert!(
        model.warnings.iter().any(|w| w.contains("mr.png")),
        "{:?}",
        model.warnings
    );
    assert!(model.textures_missing.iter().any(|t| t.contains("mr.png")));
}

#[test]
fn mtl_statements_map_to_metallic_roughness() {
    let dir = TempDir::new("pbr-mtl");
    let obj = "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0.2\nvt 0 0\nvt 1 0\nvt 0 1\n\
               usemtl phong\nf 1/1 2/2 3/3\nusemtl gold\nf 1/1 3/3 2/2\n\
               usemtl extension\nf 2/2 1/1 3/3\nusemtl matte\nf 3/3 2/2 1/1\n";
    std::fs::write(dir.path().join("m.obj"), obj).expect("obj");
    // A grey height map with a step, a coloured normal map, roughness and metallic maps.
    image::RgbaImage::from_fn(4, 4, |x, _| {
        let v = if x < 2 { 40 } else { 200 };
        image::Rgba([v, v, v, 255])
    })
    .save(dir.path().join("height.png"))
    .expect("png");
    write_png(&dir.path().join("normal.png"), [150, 120, 240, 255]);
    write_png(&dir.path().join("rough.png"), [64, 64, 64, 255]);
    write_png(&dir.path().join("metal.png"), [192, 192, 192, 255]);
    let mtl = "newmtl phong\nKd 0.6 0.6 0.6\nKs 0.5 0.5 0.5\nNs 30\nbump -bm 0.5 height.png\n\
               newmtl gold\nKd 0.8 0.6 0.2\nKs 0.9 0.7 0.3\nNs 200\nnorm normal.png\n\
               newmtl extension\nKd 0.5 0.5 0.5\nKs 0.5 0.5 0.5\nNs 30\nPr 0.25\nPm 0.75\n\
               map_Pr rough.png\nmap_Pm metal.png\n\
               newmtl matte\nKd 0.3 0.3 0.3\nKs 0 0 0\nNs 500\nmap_Bump missing.png\n";
    std::fs::write(dir.path().join("m.mtl"), mtl).expect("mtl");
    let model = synth::mesh::obj::read_obj(&dir.path().join("m.obj"), None).expect("read");
    let by_name = |name: &str| {
        model
            .mesh
            .materials
            .iter()
            .find(|m| m.name == name)
            .unwrap_or_else(|| panic!("{name}"))
    };
    let roughness_30 = (2.0f32 / 32.0).sqrt();

    let phong = by_name("phong");
    assert_eq!(phong.metallic, 0.0, "a grey Ks is no metal");
    assert!((phong.roughness - roughness_30).abs() < 1e-6);
    assert_eq!(phong.base_color, [0.6; 3]);
    // The height step along x became a normal map leaning against it at the step, flat
    // elsewhere along y.
    let normals = phong
        .normal_texture
        .as_ref()
        .expect("converted")
        .image
        .clone();
    let at_step = normals.get_pixel(1, 0).0;
    assert!(
        at_step[0] < 100,
        "leans to -x at the rising step: {at_step:?}"
    );
    assert!(at_step[1].abs_diff(128) <= 1, "{at_step:?}");

    let gold = by_name("gold");
    assert_eq!(gold.metallic, 1.0, "a bright tinted Ks is a metal");
    assert!((gold.roughness - (2.0f32 / 202.0).sqrt()).abs() < 1e-6);
    assert_eq!(gold.base_color, [0.8, 0.6, 0.2]);
    let n = gold
        .normal_texture
        .as_ref()
        .expect("norm")
        .image
        .get_pixel(0, 0)
        .0;
    assert_eq!(n, [150, 120, 240, 255], "norm is used as it is");

    let extension = by_name("extension");
    assert_eq!((extension.roughness, extension.metallic), (0.25, 0.75));
    let mr = extension
        .metallic_roughness_texture
        .as_ref()
        .expect("merged")
        .image
        .get_pixel(0, 0)
        .0;
    assert_eq!(mr, [255, 64, 192, 255], "G roughness, B metallic");

    let matte = by_name("matte");
    assert_eq!((matte.metallic, matte.roughness), (0.0, 1.0));
    assert!(matte.normal_texture.is_none());
    assert!(
        model.warnings.iter().any(|w| w.contains("missing.png")),
        "{:?}",
        model.warnings
    );
}

/// A two-object scene of built-in models with PBR textures on, under `shading`.
fn scene(dir: &Path, shading: &str) -> String {
    let path = dir.join(format!("{shading}.toml"));
    let text = format!(
        "[objects]\ncategory = \"chair\"\nmin = 2\nmax = 2\n\
         [objects.mix]\nchair = 1.0\ntable = 1.0\n[render]\nshading = \"{shading}\"\n"
    );
    std::fs::write(&path, text).expect("write");
    path.to_str().expect("utf-8").to_owned()
}

#[test]
fn shading_changes_the_rgb_image_only() {
    let dir = TempDir::new("pbr-bytes");
    let mut trees = Vec::new();
    for shading in ["lambert", "pbr"] {
        let out = dir.path().join(shading);
        let s = scene(dir.path(), shading);
        generate(&out, &["--scene", &s, "--n", "3", "--size", "128x96"]);
        trees.push(tree(&out));
    }
    let pick = |t: &[(String, Vec<u8>)], sub: &str| -> Vec<(String, Vec<u8>)> {
        t.iter()
            .filter(|(p, _)| p.starts_with(sub))
            .cloned()
            .collect()
    };
    for sub in ["lf/", "mask/", "depth/", "models/"] {
        let a = pick(&trees[0], sub);
        assert!(!a.is_empty(), "{sub} written");
        assert_eq!(a, pick(&trees[1], sub), "{sub} changed with shading");
    }
    let (a, b) = (pick(&trees[0], "rgb/"), pick(&trees[1], "rgb/"));
    assert_eq!(a.len(), b.len());
    assert!(
        a.iter().zip(&b).all(|(x, y)| x.1 != y.1),
        "every RGB image changes with shading"
    );
    let annotations = |i: usize| {
        synth::dataset::read_annotations(&dir.path().join(["lambert", "pbr"][i]))
            .expect("annotations")
    };
    let (a, b) = (annotations(0), annotations(1));
    for (p, q) in a.iter().zip(&b) {
        assert_eq!(p.objects, q.objects, "the annotations changed");
    }
}

#[test]
fn the_brdf_file_declares_the_functions_other_passes_call() {
    let source = synth::render::shaders::module_source(&["brdf.wgsl"]).expect("brdf");
    let module = naga::front::wgsl::parse_str(&source).expect("parses");
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .expect("validates alone");
    let arguments = |name: &str| {
        module
            .functions
            .iter()
            .find(|(_, f)| f.name.as_deref() == Some(name))
            .map(|(_, f)| f.arguments.len())
    };
    assert_eq!(arguments("brdf_punctual"), Some(6));
    assert_eq!(arguments("brdf_uniform_ambient"), Some(5));
    assert_eq!(arguments("fresnel_schlick"), Some(2));
    assert!(
        module.global_variables.is_empty(),
        "brdf.wgsl binds nothing"
    );
    let object = synth::render::shaders::object_module();
    assert!(object.contains("fn material_surface("));
}
