//! Renderer round trips on every CPU backend present: the location field reprojects onto pixel
//! centres and the mask covers exactly the rendered object.

use crate::util::uv_sphere;
use nalgebra::{Rotation3, Vector3};
use synth::camera::{Intrinsics, Pose};
use synth::mesh::{Material, Mesh};
use synth::render::{BackendChoice, FrameSpec, Lighting, ObjectInstance, RenderedFrame, Renderer};

/// An axis-aligned box with flat normals, outward CCW winding.
pub fn cuboid(dims: [f32; 3]) -> Mesh {
    let h = dims.map(|d| d / 2.0);
    let mut mesh = Mesh {
        materials: vec![Material {
            name: "box".into(),
            base_color: [0.8, 0.3, 0.2],
            ..Default::default()
        }],
        ..Default::default()
    };
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let base = mesh.positions.len() as u32;
            let mut normal = [0.0; 3];
            normal[axis] = sign;
            for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let mut p = [0.0; 3];
                p[axis] = sign * h[axis];
                p[u] = a * h[u];
                p[v] = b * h[v];
                mesh.positions.push(p);
                mesh.normals.push(normal);
            }
            let quad = if sign > 0.0 {
                [[0, 1, 2], [0, 2, 3]]
            } else {
                [[0, 2, 1], [0, 3, 2]]
            };
            for t in quad {
                mesh.triangles.push(t.map(|i| base + i));
                mesh.triangle_materials.push(0);
            }
        }
    }
    mesh
}

fn lighting() -> Lighting {
    Lighting {
        direction_in_camera: [0.0, -0.6, -0.8],
        radiance: [0.8; 3],
        ambient: [0.2; 3],
    }
}

fn backends() -> Vec<(BackendChoice, Renderer)> {
    let mut out = Vec::new();
    for choice in [BackendChoice::Vulkan, BackendChoice::Gl] {
        match Renderer::new(choice) {
            Ok(r) => out.push((choice, r)),
            Err(e) => eprintln!("skipping backend {choice}: {e}"),
        }
    }
    assert!(!out.is_empty(), "no CPU backend available");
    out
}

/// Renders one object with the test lighting.
fn render_one(
    renderer: &mut Renderer,
    model: synth::render::ModelHandle,
    intrinsics: Intrinsics,
    pose: Pose,
) -> RenderedFrame {
    let objects = [ObjectInstance::new(model, pose, 1)];
    renderer
        .render(&FrameSpec {
            intrinsics,
            lighting: lighting(),
            objects: &objects,
        })
        .expect("render")
}

/// Every foreground pixel's location-field point and the distance in pixels between its
/// projection and the pixel centre.
fn reprojections(
    frame: &RenderedFrame,
    intrinsics: &Intrinsics,
    pose: &Pose,
) -> Vec<(Vector3<f64>, f64)> {
    let width = frame.width as usize;
    frame
        .instance_ids
        .iter()
        .zip(&frame.points_in_object)
        .enumerate()
        .filter(|(_, (id, _))| **id != 0)
        .map(|(i, (_, p))| {
            let x = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let uv = intrinsics.project(&pose.transform(&x)).expect("in front");
            let (col, row) = ((i % width) as f64 + 0.5, (i / width) as f64 + 0.5);
            (x, (uv.x - col).hypot(uv.y - row))
        })
        .collect()
}

fn max_error_px(points: &[(Vector3<f64>, f64)]) -> f64 {
    points.iter().map(|(_, e)| *e).fold(0.0, f64::max)
}

#[test]
fn location_field_reprojects_onto_pixel_centres() {
    let mesh = cuboid([0.5, 0.8, 0.4]);
    for (choice, mut renderer) in backends() {
        let model = renderer.upload(&mesh).expect("upload");
        for (width, height) in [(128u32, 96u32), (333, 250)] {
            let intrinsics = Intrinsics::centred(1.3 * f64::from(width), width, height);
            let pose = Pose::new(
                Rotation3::from_euler_angles(0.4, -0.7, 0.2),
                Vector3::new(0.1, -0.05, 3.0),
            );
            let frame = render_one(&mut renderer, model, intrinsics, pose);
            let points = reprojections(&frame, &intrinsics, &pose);
            let (foreground, max_err_px) = (points.len(), max_error_px(&points));
            assert!(
                foreground > 500,
                "{choice}: only {foreground} foreground pixels"
            );
            assert!(
                max_err_px < 0.01,
                "{choice} {width}x{height}: max reprojection error {max_err_px} px"
            );
            eprintln!("{choice} {width}x{height}: {foreground} px, max error {max_err_px:.2e} px");
            assert_eq!(frame.px_count_all, vec![foreground as u64]);
        }
    }
}

/// A UV sphere of radius `r` with `rings x segments` quads (2 triangles each), outward winding.
fn sphere(r: f32, rings: u32, segments: u32) -> Mesh {
    uv_sphere(
        r,
        rings,
        segments,
        Material {
            name: "sphere".into(),
            base_color: [0.5, 0.6, 0.7],
            ..Default::default()
        },
    )
}

#[test]
fn a_million_triangles_render_exactly() {
    let mesh = sphere(0.5, 708, 708);
    assert!(mesh.triangle_count() >= 1_000_000);
    let (choice, mut renderer) = backends().remove(0);
    let model = renderer.upload(&mesh).expect("upload 1M triangles");
    let intrinsics = Intrinsics::centred(300.0, 256, 192);
    let pose = Pose::new(
        Rotation3::from_euler_angles(0.3, 0.2, 0.1),
        Vector3::new(0.0, 0.0, 2.0),
    );
    let frame = render_one(&mut renderer, model, intrinsics, pose);
    let points = reprojections(&frame, &intrinsics, &pose);
    // Every location-field point lies on the sphere (to its tessellation) ...
    for (x, _) in &points {
        assert!(
            (x.norm() - 0.5).abs() < 1e-4,
            "{choice}: |X| = {}",
            x.norm()
        );
    }
    // ... and projects onto its pixel centre.
    let max_err_px = max_error_px(&points);
    assert!(max_err_px < 0.01, "{choice}: {max_err_px} px");
    // The sphere's disc: radius f r / sqrt(z^2 - r^2) pixels.
    let disc_px = std::f64::consts::PI * (300.0f64 * 0.5 / (4.0f64 - 0.25).sqrt()).powi(2);
    let foreground = points.len() as f64;
    assert!(
        (foreground / disc_px - 1.0).abs() < 0.02,
        "{choice}: {foreground} px against a disc of {disc_px:.0}"
    );
}

/// Distance of a point from the surface of the axis-aligned box of half-extents `h`, metres.
fn distance_from_box_surface(x: &Vector3<f64>, h: &Vector3<f64>) -> f64 {
    let outside = Vector3::from_fn(|i, _| (x[i].abs() - h[i]).max(0.0));
    if outside.norm() > 0.0 {
        outside.norm()
    } else {
        (0..3)
            .map(|i| h[i] - x[i].abs())
            .fold(f64::INFINITY, f64::min)
    }
}

#[test]
fn silhouettes_of_faces_seen_edge_on_stay_on_the_surface() {
    // Faces seen edge-on put pixel centres a snapping step outside them: their location-field
    // points must still lie on the surface and on their pixel's ray.
    let dims = [0.5f32, 0.02, 0.4];
    let mesh = cuboid(dims);
    let h = Vector3::from(dims).cast::<f64>() / 2.0;
    let (width, height) = (160u32, 120u32);
    let intrinsics = Intrinsics::centred(200.0, width, height);
    for (choice, mut renderer) in backends() {
        let model = renderer.upload(&mesh).expect("upload");
        let (mut worst_surface_m, mut worst_px, mut pixels) = (0.0f64, 0.0f64, 0usize);
        // Elevations within a few milliradians of the slab's plane, and exactly in it.
        for k in 0..60 {
            let elevation = (f64::from(k) - 30.0) * 2e-4;
            let azimuth = 0.37 + 0.05 * f64::from(k);
            let pose = Pose::new(
                Rotation3::from_euler_angles(elevation, azimuth, 0.0),
                Vector3::new(0.03, 0.0, 1.2),
            );
            let frame = render_one(&mut renderer, model, intrinsics, pose);
            for (x, err) in reprojections(&frame, &intrinsics, &pose) {
                worst_surface_m = worst_surface_m.max(distance_from_box_surface(&x, &h));
                worst_px = worst_px.max(err);
                pixels += 1;
            }
        }
        eprintln!(
            "{choice}: {pixels} px, max off-surface {worst_surface_m:.2e} m, max reprojection \
             {worst_px:.2e} px"
        );
        assert!(pixels > 1000, "{choice}: only {pixels} pixels");
        assert!(worst_px < 0.01, "{choice}: {worst_px} px");
        assert!(
            worst_surface_m < 1e-4,
            "{choice}: {worst_surface_m} m off the surface"
        );
    }
}

/// sRGB8 value to linear.
fn srgb_to_linear(c: u8) -> f64 {
    let c = f64::from(c) / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear value to sRGB, 0..255 continuous.
fn linear_to_srgb(c: f64) -> f64 {
    let s = if c <= 0.003_130_8 {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    s * 255.0
}

#[test]
fn textured_pixels_show_the_texel_they_sample() {
    // A 1 m square in the object's z = 0 plane, u along +x, v down along -y, with a texture of
    // 8 x 8 cells of 8 texels in distinct colours and a base colour that halves red. A small
    // triangle hidden behind it gives the mesh depth.
    const TEXELS: u32 = 64;
    const CELL: u32 = 8;
    let cell_color = |cx: u32, cy: u32| [(cx * 30 + 20) as u8, (cy * 30 + 15) as u8, 200];
    let texture = image::RgbaImage::from_fn(TEXELS, TEXELS, |x, y| {
        let [r, g, b] = cell_color(x / CELL, y / CELL);
        image::Rgba([r, g, b, 255])
    });
    let base_color = [0.5f32, 1.0, 1.0];
    let mesh = Mesh {
        positions: vec![
            [-0.5, -0.5, 0.0],
            [0.5, -0.5, 0.0],
            [0.5, 0.5, 0.0],
            [-0.5, 0.5, 0.0],
            [-0.1, -0.1, -0.05],
            [0.1, -0.1, -0.05],
            [0.0, 0.1, -0.05],
        ],
        normals: vec![[0.0, 0.0, 1.0]; 7],
        uvs: vec![
            [0.0, 1.0],
            [1.0, 1.0],
            [1.0, 0.0],
            [0.0, 0.0],
            [0.0, 0.0],
            [0.0, 0.0],
            [0.0, 0.0],
        ],
        triangles: vec![[0, 1, 2], [0, 2, 3], [4, 5, 6]],
        triangle_materials: vec![0, 0, 0],
        materials: vec![Material {
            name: "checker".into(),
            base_color,
            base_color_texture: Some(synth::mesh::Texture {
                name: "checker.png".into(),
                image: std::sync::Arc::new(texture),
            }),
            ..Default::default()
        }],
    };
    let intrinsics = Intrinsics::centred(170.0, 128, 128);
    // The camera looks at the square's front from 2 m, tilted.
    let pose = Pose::new(
        Rotation3::from_euler_angles(0.2, std::f64::consts::PI + 0.3, 0.1),
        Vector3::new(0.0, 0.0, 2.0),
    );
    let unlit = Lighting {
        direction_in_camera: [0.0, 0.0, -1.0],
        radiance: [0.0; 3],
        ambient: [1.0; 3],
    };
    for (choice, mut renderer) in backends() {
        let model = renderer.upload(&mesh).expect("upload");
        let frame = renderer
            .render(&FrameSpec {
                intrinsics,
                lighting: unlit,
                objects: &[ObjectInstance::new(model, pose, 1)],
            })
            .expect("render");
        let (mut checked, mut worst) = (0usize, 0.0f64);
        for (i, (&id, p)) in frame
            .instance_ids
            .iter()
            .zip(&frame.points_in_object)
            .enumerate()
        {
            if id == 0 {
                continue;
            }
            // The texel under this pixel, from its location-field point.
            let (u, v) = (f64::from(p[0]) + 0.5, 0.5 - f64::from(p[1]));
            let (tx, ty) = (u * f64::from(TEXELS), v * f64::from(TEXELS));
            let cell = f64::from(CELL);
            let margin = |t: f64| (t - (t / cell).round() * cell).abs();
            // Only where bilinear filtering reads one cell's texels.
            if margin(tx) < 1.5 || margin(ty) < 1.5 {
                continue;
            }
            let texel = cell_color((tx / cell) as u32, (ty / cell) as u32);
            for c in 0..3 {
                let expected = linear_to_srgb(f64::from(base_color[c]) * srgb_to_linear(texel[c]));
                let got = f64::from(frame.color_srgb[4 * i + c]);
                worst = worst.max((got - expected).abs());
            }
            checked += 1;
        }
        eprintln!("{choice}: {checked} textured pixels, worst {worst:.2} sRGB levels");
        assert!(checked > 2000, "{choice}: only {checked} pixels checked");
        assert!(
            worst <= 1.5,
            "{choice}: a pixel is {worst} sRGB levels off its texel"
        );
    }
}

#[test]
fn generated_views_with_edge_on_silhouettes_stay_inside_the_box() {
    // Views of procedural chairs (run seed 7) where a silhouette pixel of a face seen edge-on
    // once got a location-field point centimetres outside the chair's 3D box: (pool index, f_px,
    // R rows, t) at 512 x 512.
    type View = (u64, f64, [[f64; 3]; 3], [f64; 3]);
    let views: [View; 4] = [
        (
            40,
            395.34808883298876,
            [
                [
                    0.9351582099302561,
                    -0.19135861955322284,
                    -0.29809562412541957,
                ],
                [0.014067690876993152, -0.820804160558201, 0.5710364524999573],
                [
                    -0.35395087579129947,
                    -0.5382029438167648,
                    -0.7648897755843912,
                ],
            ],
            [0.15517212365598487, 0.17330556550298337, 0.9973098879477039],
        ),
        (
            56,
            1841.682344527891,
            [
                [0.2891934138097563, 0.09358088041175713, 0.9526855662968863],
                [0.06468186810617113, -0.9948460041460465, 0.0780876685075193],
                [0.9550829416063062, 0.03903904271373408, -0.2937558983180428],
            ],
            [0.1512333881937788, 0.07074893896648317, 3.799667540299299],
        ),
        (
            13,
            380.457652852539,
            [
                [
                    0.23360064356977078,
                    -0.08672922921103424,
                    0.9684569066944841,
                ],
                [
                    0.08897766342083324,
                    -0.9899281881806671,
                    -0.1101142936112775,
                ],
                [
                    0.9682529187851476,
                    0.11189380253526826,
                    -0.22353089768137327,
                ],
            ],
            [0.10217555985578519, 0.2292348665509023, 0.9986312648898271],
        ),
        (
            20,
            328.52954674344187,
            [
                [
                    -0.3361955128347792,
                    -0.18177087934284364,
                    0.9240843709167952,
                ],
                [
                    -0.17512628870980795,
                    -0.9520190111024426,
                    -0.250979253131123,
                ],
                [0.9253666085138845, -0.24620956505070377, 0.2882316601712145],
            ],
            [
                0.10780187747670651,
                -0.08396916276683877,
                0.8930919139658932,
            ],
        ),
    ];
    for (choice, mut renderer) in backends() {
        for (index, f_px, rows, t) in views {
            let model = synth::procedural::pool_model(synth::category::Category::Chair, 7, index);
            let (min, max) = model.mesh.aabb();
            let half = (max - min).cast::<f64>() / 2.0;
            let handle = renderer.upload(&model.mesh).expect("upload");
            let intrinsics = Intrinsics::centred(f_px, 512, 512);
            let rotation =
                Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_fn(|r, c| rows[r][c]));
            let pose = Pose::new(rotation, Vector3::from(t));
            let frame = render_one(&mut renderer, handle, intrinsics, pose);
            let points = reprojections(&frame, &intrinsics, &pose);
            let outside_m = points
                .iter()
                .map(|(x, _)| Vector3::from_fn(|i, _| (x[i].abs() - half[i]).max(0.0)).norm())
                .fold(0.0, f64::max);
            let max_err_px = max_error_px(&points);
            eprintln!(
                "{choice} chair {index}: {} px, {outside_m:.2e} m outside the box, \
                 {max_err_px:.2e} px",
                points.len()
            );
            assert!(
                outside_m < 1e-4,
                "{choice} chair {index}: {outside_m} m outside"
            );
            assert!(max_err_px < 0.01, "{choice} chair {index}: {max_err_px} px");
            renderer.remove(handle);
        }
    }
}
