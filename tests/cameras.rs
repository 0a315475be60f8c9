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
