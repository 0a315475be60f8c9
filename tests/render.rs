//! Renderer round trips on every CPU backend present: the location field reprojects onto pixel
//! centres and the mask covers exactly the rendered object.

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
            base_color_texture: None,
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
    let objects = [ObjectInstance {
        model,
        camera_from_object: pose,
        instance_id: 1,
    }];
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
    let mut mesh = Mesh {
        materials: vec![Material {
            name: "sphere".into(),
            base_color: [0.5, 0.6, 0.7],
            base_color_texture: None,
        }],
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
