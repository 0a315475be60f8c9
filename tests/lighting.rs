//! The light rig (`[lighting]`'s environment, punctual lights, soft shadows, ambient
//! occlusion): the white furnace (Lambert and a rough PBR dielectric), environment maps read
//! from `.hdr` and `.exr`, spherical-harmonic irradiance against its analytic value, two
//! lights' shadows on a floor (Lambert and PBR), ambient occlusion in a corner and on an open
//! floor (Lambert and PBR), a corrupt map stopping the run, determinism, and resuming a run of
//! environment maps.

use std::path::Path;

use nalgebra::{Point2, Rotation3, Vector3};
use synth::camera::{Intrinsics, Pose};
use synth::mesh::{Material, Mesh};
use synth::render::brdf;
use synth::render::ibl::{EnvironmentMap, Prefiltered, prefilter};
use synth::render::{
    AmbientOcclusion, BackendChoice, ContextInstance, FrameSpec, LightRig, Lighting,
    ObjectInstance, PunctualLight, RenderOptions, RenderedFrame, Renderer, Shading,
};
use synth::scene::{centred_rotation, pose_through_pixel};

use crate::util::{TempDir, interrupt_after, recorded_file_set, stderr, synth, tree, uv_sphere};

/// One 8-bit sRGB step is at most this far apart in linear light near mid grey (0.5 linear is
/// sRGB 188; the steps there are 0.0043 apart), relative.
const SRGB_STEP_RELATIVE: f64 = 0.01;

fn srgb_to_linear(v: u8) -> f64 {
    let v = f64::from(v) / 255.0;
    if v <= 0.040_45 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

fn material(name: &str, base_color: [f32; 3]) -> Material {
    Material {
        name: name.into(),
        base_color,
        ..Material::default()
    }
}

/// An axis-aligned box of `half_m` half-sides about `centre`, flat normals.
fn cuboid(centre: [f32; 3], half_m: [f32; 3], colour: [f32; 3]) -> Mesh {
    let mut mesh = Mesh {
        materials: vec![material("box", colour)],
        ..Mesh::default()
    };
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let mut normal = [0.0; 3];
            normal[axis] = sign;
            let corner = |su: f32, sv: f32| {
                let mut p = centre;
                p[axis] += sign * half_m[axis];
                p[u] += su * half_m[u];
                p[v] += sv * half_m[v];
                p
            };
            let first = mesh.positions.len() as u32;
            for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                mesh.positions.push(corner(su, sv));
                mesh.normals.push(normal);
            }
            let (a, b, c, d) = (first, first + 1, first + 2, first + 3);
            if sign > 0.0 {
                mesh.triangles.extend([[a, b, c], [a, c, d]]);
            } else {
                mesh.triangles.extend([[a, c, b], [a, d, c]]);
            }
            mesh.triangle_materials.extend([0, 0]);
        }
    }
    mesh
}

/// A flat quad with corners `corners` (counter-clockwise seen from its front) and `normal`.
fn quad(mesh: &mut Mesh, corners: [[f32; 3]; 4], normal: [f32; 3]) {
    let first = mesh.positions.len() as u32;
    for corner in corners {
        mesh.positions.push(corner);
        mesh.normals.push(normal);
    }
    mesh.triangles
        .extend([[first, first + 1, first + 2], [first, first + 2, first + 3]]);
    mesh.triangle_materials.extend([0, 0]);
}

/// A white floor `half_m` around the origin at height `floor_y`, and, when `wall_z` is given, a
/// white wall standing on it at z = `wall_z`, facing +z, `half_m` high.
fn floor_and_wall(half_m: f32, floor_y: f32, wall_z: Option<f32>) -> Mesh {
    let mut mesh = Mesh {
        materials: vec![material("white", [1.0; 3])],
        ..Mesh::default()
    };
    let back = wall_z.unwrap_or(-half_m);
    quad(
        &mut mesh,
        [
            [-half_m, floor_y, back],
            [-half_m, floor_y, half_m],
            [half_m, floor_y, half_m],
            [half_m, floor_y, back],
        ],
        [0.0, 1.0, 0.0],
    );
    if let Some(z) = wall_z {
        quad(
            &mut mesh,
            [
                [-half_m, floor_y, z],
                [half_m, floor_y, z],
                [half_m, floor_y + half_m, z],
                [-half_m, floor_y + half_m, z],
            ],
            [0.0, 0.0, 1.0],
        );
    }
    mesh
}

/// Renders `object` at `pose` (with `context` at the same pose, if any) lit by `rig`, shaded
/// by `shading`.
fn render_rig(
    object: &Mesh,
    context: Option<&Mesh>,
    intrinsics: Intrinsics,
    pose: Pose,
    rig: &LightRig<'_>,
    shadows: bool,
    shading: Shading,
) -> RenderedFrame {
    let options = RenderOptions {
        shadows,
        shading,
        ..Default::default()
    };
    let mut renderer = Renderer::with_options(BackendChoice::Auto, options).expect("renderer");
    let handle = renderer.upload(object).expect("upload");
    let context = context.map(|mesh| ContextInstance {
        model: renderer.upload_context(mesh).expect("context"),
        camera_from_context: pose,
    });
    let instances = [ObjectInstance::new(handle, pose, 1)];
    let spec = FrameSpec {
        intrinsics,
        // Unused with a rig.
        lighting: Lighting {
            direction_in_camera: [0.0, 0.0, -1.0],
            radiance: [0.0; 3],
            ambient: [0.0; 3],
        },
        objects: &instances,
    };
    renderer
        .render_lit(&spec, context.as_ref(), Some(rig))
        .expect("render")
}

fn uniform_rig<'a>(environment: &'a Prefiltered, lights: &'a [PunctualLight]) -> LightRig<'a> {
    LightRig {
        environment,
        environment_from_camera: Rotation3::identity(),
        environment_intensity: 1.0,
        lights,
        shadow_filter_texels: 2.0,
        ambient_occlusion: None,
    }
}

/// The camera of the floor scenes: from `elevation_deg` above, at `distance_m`, aimed at the
/// origin.
fn floor_camera(elevation_deg: f64, distance_m: f64) -> (Intrinsics, Pose) {
    let intrinsics = Intrinsics::from_f_mm(24.0, 160, 120);
    let rotation = centred_rotation(30f64.to_radians(), elevation_deg.to_radians(), 0.0);
    let pose = pose_through_pixel(
        &intrinsics,
        &rotation,
        distance_m,
        Point2::new(intrinsics.cx, intrinsics.cy),
    );
    (intrinsics, pose)
}

/// The floor point (object frame) seen at pixel `(col, row)`, if the ray meets the plane.
fn floor_point(
    intrinsics: &Intrinsics,
    pose: &Pose,
    col: u32,
    row: u32,
    floor_y: f64,
) -> Option<Vector3<f64>> {
    let ray = intrinsics.ray(f64::from(col) + 0.5, f64::from(row) + 0.5);
    let object_from_camera = pose.rotation.inverse();
    let origin = -(object_from_camera * pose.translation);
    let direction = object_from_camera * ray;
    if direction.y >= 0.0 {
        return None;
    }
    let s = (floor_y - origin.y) / direction.y;
    Some(origin + direction * s)
}

/// Whether the ray from `p` along `towards` meets the axis-aligned box `lo..hi`.
fn ray_meets_box(
    p: Vector3<f64>,
    towards: Vector3<f64>,
    lo: Vector3<f64>,
    hi: Vector3<f64>,
) -> bool {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for axis in 0..3 {
        let inverse = 1.0 / towards[axis];
        let (a, b) = (
            (lo[axis] - p[axis]) * inverse,
            (hi[axis] - p[axis]) * inverse,
        );
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    t0 <= t1
}

/// The linear radiance of every pixel of instance 1, per channel.
fn object_radiance(frame: &RenderedFrame) -> Vec<[f64; 3]> {
    frame
        .instance_ids
        .iter()
        .enumerate()
        .filter(|(_, id)| **id == 1)
        .map(|(i, _)| [0, 1, 2].map(|c| srgb_to_linear(frame.color_srgb[4 * i + c])))
        .collect()
}

/// Radiance of the white furnace's uniform environment.
const FURNACE_RADIANCE: f64 = 0.5;

/// A sphere of `material` in an environment of radiance [`FURNACE_RADIANCE`] everywhere, no
/// punctual light, shaded by `shading`: its pixels' linear radiance.
fn furnace(material: Material, shading: Shading) -> Vec<[f64; 3]> {
    let environment = prefilter(&EnvironmentMap::uniform([FURNACE_RADIANCE as f32; 3]), true);
    let rig = uniform_rig(&environment, &[]);
    let intrinsics = Intrinsics::centred(120.0, 96, 96);
    let pose = Pose::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 3.0));
    let sphere = uv_sphere(0.8, 24, 48, material);
    let frame = render_rig(&sphere, None, intrinsics, pose, &rig, false, shading);
    let pixels = object_radiance(&frame);
    assert!(pixels.len() > 1000, "{} sphere pixels", pixels.len());
    let values = || pixels.iter().flatten().copied();
    eprintln!(
        "white furnace ({shading:?}): {} pixels, radiance {:.4} to {:.4}, mean {:.4}, against {FURNACE_RADIANCE}",
        pixels.len(),
        values().fold(f64::INFINITY, f64::min),
        values().fold(0.0, f64::max),
        values().sum::<f64>() / (3 * pixels.len()) as f64,
    );
    pixels
}

#[test]
fn white_furnace_a_white_lambertian_sphere_reflects_the_environment() {
    // Every pixel is 0.5 (irradiance pi * 0.5 times albedo 1 over pi). Tolerance 1 %: one
    // sRGB step there is 0.9 %, and the harmonics of a uniform map are exact.
    let pixels = furnace(material("white", [1.0; 3]), Shading::Lambert);
    for (i, pixel) in pixels.iter().enumerate() {
        for (c, value) in pixel.iter().enumerate() {
            assert!(
                (value - FURNACE_RADIANCE).abs() <= SRGB_STEP_RELATIVE * FURNACE_RADIANCE,
                "pixel {i} channel {c}: {value} against {FURNACE_RADIANCE}"
            );
        }
    }
}

/// Directional albedo of the CPU reference BRDF (`brdf::brdf_punctual`, the punctual lights'
/// model) of a white surface at view angle `view_rad`, by the midpoint rule over the
/// hemisphere.
fn punctual_model_albedo(view_rad: f64, metallic: f64, roughness: f64) -> f64 {
    let n = Vector3::z();
    let v = Vector3::new(view_rad.sin(), 0.0, view_rad.cos());
    let (rings, segments) = (200u32, 100u32);
    let mut sum = 0.0;
    for i in 0..rings {
        let cos_t = (f64::from(i) + 0.5) / f64::from(rings);
        let sin_t = (1.0 - cos_t * cos_t).sqrt();
        for j in 0..segments {
            let phi = std::f64::consts::TAU * (f64::from(j) + 0.5) / f64::from(segments);
            let l = Vector3::new(sin_t * phi.cos(), sin_t * phi.sin(), cos_t);
            sum += brdf::brdf_punctual(n, v, l, Vector3::repeat(1.0), metallic, roughness).x;
        }
    }
    sum * std::f64::consts::TAU / f64::from(rings * segments)
}

#[test]
fn white_furnace_a_rough_white_dielectric_sphere_reflects_the_environment() {
    // PBR shading, roughness 1, metallic 0, base colour 1. The rig's environment term is the
    // split sum: the specular lobe's directional albedo s (the table) times the prefiltered
    // environment plus (1 - s) times the diffuse light, so a white dielectric in a uniform
    // environment reflects the environment's radiance exactly. Tolerance 2 %: one sRGB step
    // (0.9 %) plus the half-float chain's rounding (the table's own error cancels between
    // the two terms).
    let rough = Material {
        roughness: 1.0,
        metallic: 0.0,
        ..material("rough white", [1.0; 3])
    };
    let pixels = furnace(rough, Shading::Pbr);
    for (i, pixel) in pixels.iter().enumerate() {
        for (c, value) in pixel.iter().enumerate() {
            assert!(
                (value - FURNACE_RADIANCE).abs() <= 0.02 * FURNACE_RADIANCE,
                "pixel {i} channel {c}: {value} against {FURNACE_RADIANCE}"
            );
        }
    }
    // The punctual model integrated over the hemisphere (brdf.rs) keeps less: its diffuse
    // lobe's (1 - F) is taken per half-vector and the single-scattering GGX lobe loses energy
    // at roughness 1: 0.972 head-on, 0.993 at 84 degrees (this integration). The split sum's
    // complement gives that loss back, so the sphere is no darker than the punctual model's
    // albedo (less an sRGB step) and, above, no brighter than the environment.
    let head_on = punctual_model_albedo(0.0, 0.0, 1.0);
    let grazing = punctual_model_albedo(84f64.to_radians(), 0.0, 1.0);
    assert!(
        (head_on - 0.972).abs() < 0.003 && (grazing - 0.993).abs() < 0.005,
        "{head_on} {grazing}"
    );
    let mean = pixels.iter().map(|p| p[0]).sum::<f64>() / pixels.len() as f64;
    assert!(
        mean >= (head_on - SRGB_STEP_RELATIVE) * FURNACE_RADIANCE,
        "mean {mean} against the punctual model's {}",
        head_on * FURNACE_RADIANCE
    );
}

/// The split-sum table's `(scale, bias)` at `(n_dot_v, roughness)`, bilinear between texel
/// centres and clamped to the outer ones, as `environment_brdf` in lighting.wgsl reads it.
fn table_lookup(table: &[[f32; 2]], n_dot_v: f64, roughness: f64) -> (f64, f64) {
    let side = synth::render::ibl::BRDF_LUT_PX as usize;
    let coordinate = |t: f64| {
        let x = (t * side as f64 - 0.5).clamp(0.0, (side - 1) as f64);
        let i = (x.floor() as usize).min(side - 2);
        (i, x - i as f64)
    };
    let ((i, fx), (j, fy)) = (coordinate(n_dot_v), coordinate(roughness));
    let at = |i: usize, j: usize, k: usize| f64::from(table[j * side + i][k]);
    let mix = |k: usize| {
        let low = at(i, j, k) * (1.0 - fx) + at(i + 1, j, k) * fx;
        let high = at(i, j + 1, k) * (1.0 - fx) + at(i + 1, j + 1, k) * fx;
        low * (1.0 - fy) + high * fy
    };
    (mix(0), mix(1))
}

#[test]
fn the_rig_shades_pbr_materials_through_the_split_sum() {
    // Grey spheres (base colour 0.5) in the uniform environment of radiance 0.5 under PBR
    // shading: a dielectric and a metal at roughness 0.5. Every pixel against the split sum
    // on the CPU, `L ((1 - s) (1 - metallic) base + s)` with `s = f0 scale + bias` from the
    // table at the pixel's n . v: within 2 % plus one sRGB step (the shader interpolates the
    // sphere's vertex normals, the reference takes the exact normal; pixels with n . v below
    // 0.2, where that difference moves the table's value fastest, are left out). Lambert
    // shading would give both `L base` = 0.25 everywhere; the metal's reference lies outside
    // the tolerance of that on most of its pixels, so the check tells the two apart.
    let table = synth::render::ibl::brdf_lut();
    let base = 0.5;
    for metallic in [0.0f64, 1.0] {
        let grey = Material {
            roughness: 0.5,
            metallic: metallic as f32,
            ..material("grey", [base as f32; 3])
        };
        let environment = prefilter(&EnvironmentMap::uniform([FURNACE_RADIANCE as f32; 3]), true);
        let rig = uniform_rig(&environment, &[]);
        let intrinsics = Intrinsics::centred(120.0, 96, 96);
        let distance_m = 3.0;
        let pose = Pose::new(Rotation3::identity(), Vector3::new(0.0, 0.0, distance_m));
        let sphere = uv_sphere(0.8, 24, 48, grey);
        let frame = render_rig(&sphere, None, intrinsics, pose, &rig, false, Shading::Pbr);
        let (mut checked, mut unlike_lambert) = (0, 0);
        for (i, (&id, p)) in frame
            .instance_ids
            .iter()
            .zip(&frame.points_in_object)
            .enumerate()
        {
            if id != 1 {
                continue;
            }
            let p = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let n = p.normalize();
            let v = -(p + Vector3::new(0.0, 0.0, distance_m)).normalize();
            let n_dot_v = n.dot(&v);
            if n_dot_v < 0.2 {
                continue;
            }
            let (scale, bias) = table_lookup(&table, n_dot_v, 0.5);
            let f0 = 0.04 * (1.0 - metallic) + base * metallic;
            let s = f0 * scale + bias;
            let want = FURNACE_RADIANCE * ((1.0 - s) * (1.0 - metallic) * base + s);
            let lambert = FURNACE_RADIANCE * base;
            if (lambert - want).abs() > 2.0 * (0.02 + SRGB_STEP_RELATIVE) * want {
                unlike_lambert += 1;
            }
            let got = srgb_to_linear(frame.color_srgb[4 * i]);
            assert!(
                (got - want).abs() <= (0.02 + SRGB_STEP_RELATIVE) * want,
                "metallic {metallic}, n.v {n_dot_v:.3}: {got} against {want}"
            );
            checked += 1;
        }
        assert!(checked > 1000, "{checked} pixels");
        if metallic == 1.0 {
            assert!(
                2 * unlike_lambert > checked,
                "{unlike_lambert} of {checked} metal pixels unlike Lambert"
            );
        }
    }
}

#[test]
fn environment_maps_are_read_from_hdr_and_exr_files() {
    let dir = TempDir::new("lighting-maps");
    let (width, height) = (32u32, 16u32);
    let value = |x: u32, y: u32| [0.1 + x as f32 * 0.05, 2.0 + y as f32 * 0.25, 0.75];
    let image = image::Rgb32FImage::from_fn(width, height, |x, y| image::Rgb(value(x, y)));
    let hdr = dir.path().join("b.hdr");
    image.save(&hdr).expect("write .hdr");
    let exr = dir.path().join("sub/a.exr");
    std::fs::create_dir_all(exr.parent().expect("parent")).expect("mkdir");
    image.save(&exr).expect("write .exr");
    for (path, tolerance) in [(&hdr, 1.0 / 128.0), (&exr, 1e-6)] {
        // RGBE keeps 8 bits of mantissa per channel: within 1/128 relative to the largest
        // channel; EXR stores the floats as written.
        let map = synth::generate::read_environment_map(path).expect("read map");
        assert_eq!((map.width(), map.height()), (width, height));
        for (k, texel) in map.texels().iter().enumerate() {
            let want = value(k as u32 % width, k as u32 / width);
            let largest = want.iter().fold(0f32, |a, &b| a.max(b));
            for c in 0..3 {
                assert!(
                    (texel[c] - want[c]).abs() <= tolerance * largest,
                    "{}: texel {k} channel {c}: {} against {}",
                    path.display(),
                    texel[c],
                    want[c]
                );
            }
        }
    }
    let maps = synth::generate::EnvironmentMaps::open(dir.path(), 1, true).expect("open");
    assert_eq!(maps.len(), 2);
    assert_eq!(maps.relative_path(0), Some("b.hdr"));
    assert_eq!(maps.relative_path(1), Some("sub/a.exr"));
    // The cache holds one map however many are drawn.
    for k in [0, 1, 0, 1] {
        let prefiltered = maps.prefiltered(k).expect("map");
        assert_eq!(
            prefiltered.specular.len() as u32,
            synth::render::ibl::SPECULAR_LEVELS
        );
    }
    assert_eq!(maps.cached(), 1);
}

#[test]
fn sh_irradiance_of_a_linear_map_is_the_analytic_value() {
    // L(d) = 1 + 0.6 d.x + 0.3 d.y: irradiance / pi is 1 + (2/3)(0.6 n.x + 0.3 n.y) exactly,
    // and band 1 of the harmonics holds it exactly; the numerical integration over the map's
    // texels keeps it within 0.3 %.
    let map = EnvironmentMap::from_fn(256, 128, |d| [(1.0 + 0.6 * d[0] + 0.3 * d[1]) as f32; 3]);
    let prefiltered = prefilter(&map, false);
    for n in [
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [-0.6, 0.0, 0.8],
        [0.0, -1.0, 0.0],
    ] {
        let want = 1.0 + (2.0 / 3.0) * (0.6 * n[0] + 0.3 * n[1]);
        let got = prefiltered.diffuse(n)[0];
        assert!(
            (got - want).abs() < 0.003 * want,
            "{n:?}: {got} against {want}"
        );
    }
}

/// The shadow tests' scene: a box of half-side 0.3 m on a white floor, two lights of radiance
/// 0.45 and 0.3, a uniform environment of 0.2.
struct ShadowScene {
    object: Mesh,
    floor: Mesh,
    floor_y: f32,
    half: f32,
    intrinsics: Intrinsics,
    pose: Pose,
    /// Unit directions towards the lights, object frame.
    towards: [Vector3<f64>; 2],
    radiance: [f64; 2],
    ambient: f64,
}

impl ShadowScene {
    fn new() -> Self {
        let half = 0.3f32;
        let towards = |azimuth_deg: f64, elevation_deg: f64| {
            synth::scene::view_direction(azimuth_deg.to_radians(), elevation_deg.to_radians())
        };
        let (intrinsics, pose) = floor_camera(40.0, 3.5);
        Self {
            object: cuboid([0.0, 0.0, 0.0], [half; 3], [0.5; 3]),
            floor: floor_and_wall(4.0, -half, None),
            floor_y: -half,
            half,
            intrinsics,
            pose,
            towards: [towards(210.0, 50.0), towards(120.0, 40.0)],
            radiance: [0.45, 0.3],
            ambient: 0.2,
        }
    }

    /// The rig's lights `which` (indices into `towards`), in camera coordinates.
    fn lights(&self, which: &[usize]) -> Vec<PunctualLight> {
        which
            .iter()
            .map(|&k| PunctualLight {
                direction_in_camera: (self.pose.rotation * self.towards[k])
                    .map(|c| c as f32)
                    .into(),
                radiance: [self.radiance[k] as f32; 3],
            })
            .collect()
    }

    fn render(
        &self,
        environment: &Prefiltered,
        lights: &[usize],
        shadows: bool,
        shading: Shading,
    ) -> RenderedFrame {
        let lights = self.lights(lights);
        render_rig(
            &self.object,
            Some(&self.floor),
            self.intrinsics,
            self.pose,
            &uniform_rig(environment, &lights),
            shadows,
            shading,
        )
    }

    /// The floor pixels (indices) inside the first light's geometric shadow and outside the
    /// second's, and those outside both; pixels within 6 cm of a shadow edge (the filter's
    /// reach) and the box's own pixels are left out.
    fn floor_pixels(&self, frame: &RenderedFrame) -> (Vec<usize>, Vec<usize>) {
        let margin = 0.06;
        let (lo, hi) = (
            Vector3::repeat(-f64::from(self.half)),
            Vector3::repeat(f64::from(self.half)),
        );
        let shrunk = (lo + Vector3::repeat(margin), hi - Vector3::repeat(margin));
        let grown = (lo - Vector3::repeat(margin), hi + Vector3::repeat(margin));
        let [l1, l2] = self.towards;
        let (mut shadowed, mut open) = (Vec::new(), Vec::new());
        for row in 0..self.intrinsics.height {
            for col in 0..self.intrinsics.width {
                let i = (row * self.intrinsics.width + col) as usize;
                if frame.instance_ids[i] != 0 {
                    continue;
                }
                let Some(p) = floor_point(
                    &self.intrinsics,
                    &self.pose,
                    col,
                    row,
                    f64::from(self.floor_y),
                ) else {
                    continue;
                };
                if p.x.abs() > 3.5 || p.z.abs() > 3.5 {
                    continue;
                }
                let misses = |l: Vector3<f64>| !ray_meets_box(p, l, grown.0, grown.1);
                if ray_meets_box(p, l1, shrunk.0, shrunk.1) && misses(l2) {
                    shadowed.push(i);
                } else if misses(l1) && misses(l2) {
                    open.push(i);
                }
            }
        }
        assert!(
            shadowed.len() > 30 && open.len() > 300,
            "{} shadowed, {} open",
            shadowed.len(),
            open.len()
        );
        (shadowed, open)
    }
}

/// Linear red of pixel `i`.
fn linear_at(frame: &RenderedFrame, i: usize) -> f64 {
    srgb_to_linear(frame.color_srgb[4 * i])
}

#[test]
fn two_lights_shadows_darken_the_floor_by_the_expected_ratio() {
    // Under Lambert shading, floor pixels inside the first light's geometric shadow only lose
    // exactly that light; outside both shadows the floor is fully lit.
    let scene = ShadowScene::new();
    let environment = prefilter(&EnvironmentMap::uniform([scene.ambient as f32; 3]), false);
    let frame = scene.render(&environment, &[0, 1], true, Shading::Lambert);
    let [l1, l2] = scene.towards;
    let [r1, r2] = scene.radiance;
    let lit = scene.ambient + r1 * l1.y + r2 * l2.y;
    let in_first_shadow = scene.ambient + r2 * l2.y;
    let (shadowed, open) = scene.floor_pixels(&frame);
    let shadowed: Vec<f64> = shadowed.iter().map(|&i| linear_at(&frame, i)).collect();
    let open: Vec<f64> = open.iter().map(|&i| linear_at(&frame, i)).collect();
    for (name, values, want) in [
        ("shadowed", &shadowed, in_first_shadow),
        ("open", &open, lit),
    ] {
        for &value in values.iter() {
            assert!(
                (value - want).abs() <= 0.02 * want,
                "{name} floor pixel {value} against {want}"
            );
        }
    }
    // The ratio itself: the first light's share of the lit floor.
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let ratio = mean(&shadowed) / mean(&open);
    eprintln!(
        "two lights: {} shadowed and {} open floor pixels, ratio {ratio:.4} against {:.4}",
        shadowed.len(),
        open.len(),
        in_first_shadow / lit
    );
    assert!(
        (ratio - in_first_shadow / lit).abs() < 0.015,
        "ratio {ratio} against {}",
        in_first_shadow / lit
    );
}

#[test]
fn a_shadow_under_pbr_shading_removes_exactly_the_blocked_light() {
    // The same scene shaded by the metallic-roughness BRDF, whose specular highlight varies
    // across the floor, so no single value is expected. Light adds linearly: a floor pixel in
    // the first light's shadow (outside the second's) must show what the second light and the
    // environment alone give it, a pixel outside both shadows what both lights give it; each
    // is compared with a render without shadows of just those lights, within one 8-bit step.
    let scene = ShadowScene::new();
    let environment = prefilter(&EnvironmentMap::uniform([scene.ambient as f32; 3]), true);
    let shadowed_frame = scene.render(&environment, &[0, 1], true, Shading::Pbr);
    let unshadowed_both = scene.render(&environment, &[0, 1], false, Shading::Pbr);
    let unshadowed_second = scene.render(&environment, &[1], false, Shading::Pbr);
    let (shadowed, open) = scene.floor_pixels(&shadowed_frame);
    let step = |want: f64| SRGB_STEP_RELATIVE * want.max(0.05);
    for &i in &shadowed {
        let (got, want) = (
            linear_at(&shadowed_frame, i),
            linear_at(&unshadowed_second, i),
        );
        assert!(
            (got - want).abs() <= step(want),
            "shadowed floor pixel {got} against {want}"
        );
    }
    for &i in &open {
        let (got, want) = (
            linear_at(&shadowed_frame, i),
            linear_at(&unshadowed_both, i),
        );
        assert!(
            (got - want).abs() <= step(want),
            "open floor pixel {got} against {want}"
        );
    }
    // The blocked light matters there: without the shadow those pixels are brighter.
    let mean = |frame: &RenderedFrame| {
        shadowed.iter().map(|&i| linear_at(frame, i)).sum::<f64>() / shadowed.len() as f64
    };
    let (in_shadow, unblocked) = (mean(&shadowed_frame), mean(&unshadowed_both));
    eprintln!(
        "pbr shadow: {} shadowed and {} open floor pixels; shadowed mean {in_shadow:.4}, \
         {unblocked:.4} without the shadow",
        shadowed.len(),
        open.len()
    );
    assert!(
        in_shadow < 0.8 * unblocked,
        "{in_shadow} in the shadow against {unblocked} without it"
    );
}

#[test]
fn ambient_occlusion_darkens_a_corner_and_leaves_an_open_floor() {
    ambient_occlusion_in_a_corner(Shading::Lambert);
}

#[test]
fn ambient_occlusion_darkens_a_corner_and_leaves_an_open_floor_under_pbr_shading() {
    // The white dielectric floor of the metallic-roughness BRDF reflects a uniform
    // environment as a white Lambertian does (the split sum's diffuse and specular shares add
    // to one), so the same bounds hold.
    ambient_occlusion_in_a_corner(Shading::Pbr);
}

/// A white floor meeting a white wall, a small box on the floor away from both, a uniform
/// environment of 0.5, shaded by `shading`. With ambient occlusion the floor within 8 cm of
/// the wall is darker by at least 10 %; the floor farther than the radius from the wall and the
/// box keeps 0.5 within 2 %.
fn ambient_occlusion_in_a_corner(shading: Shading) {
    let floor_y = -0.1f32;
    let wall_z = -1.0f32;
    let object = cuboid([0.8, 0.0, 0.8], [0.1; 3], [0.5; 3]);
    let context = floor_and_wall(3.0, floor_y, Some(wall_z));
    let (intrinsics, pose) = floor_camera(35.0, 3.2);
    let environment = prefilter(&EnvironmentMap::uniform([0.5; 3]), shading == Shading::Pbr);
    let radius_m = 0.4;
    let mut rig = uniform_rig(&environment, &[]);
    rig.ambient_occlusion = Some(AmbientOcclusion {
        strength: 1.0,
        radius_m,
    });
    let frame = render_rig(
        &object,
        Some(&context),
        intrinsics,
        pose,
        &rig,
        false,
        shading,
    );
    let (mut corner, mut open) = (Vec::new(), Vec::new());
    for row in 0..intrinsics.height {
        for col in 0..intrinsics.width {
            let i = (row * intrinsics.width + col) as usize;
            if frame.instance_ids[i] != 0 {
                continue;
            }
            let Some(p) = floor_point(&intrinsics, &pose, col, row, f64::from(floor_y)) else {
                continue;
            };
            if p.x.abs() > 2.5 || p.z > 2.5 || p.z < f64::from(wall_z) {
                continue;
            }
            let value = srgb_to_linear(frame.color_srgb[4 * i]);
            let from_wall = p.z - f64::from(wall_z);
            let from_box = ((p.x - 0.8).abs().max((p.z - 0.8).abs()) - 0.1).max(0.0);
            if from_wall < 0.08 {
                corner.push(value);
            } else if from_wall > 1.5 * f64::from(radius_m) && from_box > 1.5 * f64::from(radius_m)
            {
                open.push(value);
            }
        }
    }
    assert!(
        corner.len() > 10 && open.len() > 300,
        "{} corner, {} open",
        corner.len(),
        open.len()
    );
    for &value in &open {
        assert!(
            (value - 0.5).abs() <= 0.02 * 0.5,
            "{shading:?}: open floor {value}"
        );
    }
    let mean = corner.iter().sum::<f64>() / corner.len() as f64;
    eprintln!(
        "ambient occlusion ({shading:?}): {} corner pixels, mean {mean:.4}; {} open, against 0.5",
        corner.len(),
        open.len()
    );
    assert!(mean < 0.9 * 0.5, "{shading:?}: corner mean {mean}");
}

fn write_scene(dir: &Path, text: &str) -> String {
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).expect("write scene");
    path.to_str().expect("utf-8").to_owned()
}

const BASE_SCENE: &str = "[objects]\ncategory = \"chair\"\nmin = 1\nmax = 2\n\
    [render]\nshadows = true\n\
    [environment]\nkind = \"room\"\n";

const RIG_LIGHTING: &str = "[lighting]\nenvironment = \"indoor\"\nlights = 2\n\
    ambient_occlusion = 0.8\nlight_temperature_k = [2700.0, 6500.0]\n";

#[test]
fn a_corrupt_environment_map_stops_the_run_naming_the_file() {
    // A Radiance header promising 8 x 4 texels, then too few bytes; an OpenEXR magic number
    // and version, then garbage. Either stops the run before anything is written, with a
    // one-line error naming the file and exit code 2.
    let corrupt: [(&str, &[u8]); 2] = [
        (
            "broken.hdr",
            b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 4 +X 8\n\x01\x02",
        ),
        ("broken.exr", b"\x76\x2f\x31\x01\x02\x00\x00\x00garbage"),
    ];
    for (name, bytes) in corrupt {
        let dir = TempDir::new("lighting-corrupt");
        let maps = dir.path().join("maps");
        std::fs::create_dir_all(&maps).expect("mkdir");
        std::fs::write(maps.join(name), bytes).expect("write");
        let out = dir.path().join("out");
        let output = synth(&[
            "generate",
            "--n",
            "2",
            "--size",
            "64x48",
            "--quiet",
            "--environments",
            maps.to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        assert_eq!(output.status.code(), Some(2), "{name}: {}", stderr(&output));
        let message = stderr(&output);
        assert!(message.contains(name), "{message}");
        assert_eq!(message.trim().lines().count(), 1, "{message}");
        assert!(!out.exists(), "{name}: nothing written");
    }
}

#[test]
fn rig_keys_are_range_checked_by_name() {
    let dir = TempDir::new("lighting-keys");
    for (text, key) in [
        ("[lighting]\nlights = 4\n", "lighting.lights"),
        (
            "[lighting]\nambient_occlusion = 1.5\n",
            "lighting.ambient_occlusion",
        ),
        (
            "[lighting]\nlight_temperature_k = [500.0, 6500.0]\n",
            "lighting.light_temperature_k[0]",
        ),
        (
            "[lighting]\nenvironment_intensity = [1.0, 0.5]\n",
            "lighting.environment_intensity",
        ),
        (
            "[lighting]\nshadow_softness_texels = 40.0\n",
            "lighting.shadow_softness_texels",
        ),
        (
            "[lighting]\nenvironment_rotation_deg = [0.0, 400.0]\n",
            "lighting.environment_rotation_deg",
        ),
        (
            "[lighting]\nfill_intensity = [0.0, 20.0]\n",
            "lighting.fill_intensity",
        ),
        (
            "[lighting]\nambient_occlusion_radius_m = 0.0\n",
            "lighting.ambient_occlusion_radius_m",
        ),
        ("[lighting]\nenvironment = \"dome\"\n", "environment"),
    ] {
        let scene = write_scene(dir.path(), text);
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
        assert_eq!(output.status.code(), Some(2), "{text}");
        let message = stderr(&output);
        assert!(
            message.contains(key) && message.contains("scene.toml"),
            "{text}: {message}"
        );
        assert_eq!(message.trim().lines().count(), 1, "{text}: {message}");
        assert!(!out.exists());
    }
    let scene = write_scene(dir.path(), "[lighting]\nenvironment = \"maps\"\n");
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
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("lighting.environments"),
        "{}",
        stderr(&output)
    );
    assert!(!out.exists());
}

#[test]
fn rig_runs_are_deterministic_across_thread_counts_and_change_only_the_rgb() {
    let dir = TempDir::new("lighting-determinism");
    let maps = dir.path().join("maps");
    std::fs::create_dir_all(&maps).expect("mkdir");
    image::Rgb32FImage::from_fn(32, 16, |x, y| {
        image::Rgb([0.2 + x as f32 * 0.1, 1.0, 0.1 + y as f32 * 0.2])
    })
    .save(maps.join("sky.hdr"))
    .expect("write map");
    let rig = write_scene(dir.path(), &format!("{BASE_SCENE}{RIG_LIGHTING}"));
    let run = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec![
            "generate",
            "--n",
            "3",
            "--size",
            "96x72",
            "--seed",
            "3",
            "--quiet",
            "--out",
            out.to_str().expect("utf-8"),
        ];
        args.extend_from_slice(extra);
        let output = synth(&args);
        assert!(output.status.success(), "{}", stderr(&output));
        tree(&out)
    };
    let one = run("one", &["--scene", &rig, "--threads", "1"]);
    let two = run("two", &["--scene", &rig, "--threads", "2"]);
    assert_eq!(one, two, "the indoor rig: same bytes on 1 and 2 threads");
    let maps_arg = maps.to_str().expect("utf-8");
    let a = run(
        "maps-1",
        &[
            "--scene",
            &rig,
            "--environments",
            maps_arg,
            "--threads",
            "1",
        ],
    );
    let b = run(
        "maps-2",
        &[
            "--scene",
            &rig,
            "--environments",
            maps_arg,
            "--threads",
            "2",
        ],
    );
    assert_eq!(a, b, "environment maps: same bytes on 1 and 2 threads");
    // The rig changes the RGB image (and the scene in the manifest), nothing else.
    let plain_dir = dir.path().join("plain-scene");
    std::fs::create_dir_all(&plain_dir).expect("mkdir");
    let plain = write_scene(&plain_dir, BASE_SCENE);
    let without = run("plain", &["--scene", &plain]);
    let with = run("rig", &["--scene", &rig]);
    let pick = |files: &[(String, Vec<u8>)], dir: &str| -> Vec<(String, Vec<u8>)> {
        files
            .iter()
            .filter(|(p, _)| p.starts_with(dir))
            .cloned()
            .collect()
    };
    for sub in ["lf/", "mask/", "depth/"] {
        assert_eq!(
            pick(&without, sub),
            pick(&with, sub),
            "{sub} unchanged by the rig"
        );
    }
    assert_ne!(pick(&without, "rgb/"), pick(&with, "rgb/"));
}

#[test]
fn environment_map_runs_resume_from_the_recorded_or_a_moved_folder_and_refuse_changed_maps() {
    // The manifest records the maps (relative paths, sizes, fingerprint). A resumed run
    // reopens the recorded folder, or the one --environments names when the maps moved, and
    // writes the uninterrupted run's samples; a folder whose maps changed is refused, naming
    // the change, with exit code 2.
    let dir = TempDir::new("lighting-resume");
    let maps = dir.path().join("maps");
    std::fs::create_dir_all(maps.join("outdoor")).expect("mkdir");
    image::Rgb32FImage::from_fn(32, 16, |x, y| {
        image::Rgb([0.2 + x as f32 * 0.1, 1.0, 0.1 + y as f32 * 0.2])
    })
    .save(maps.join("sky.hdr"))
    .expect("write map");
    image::Rgb32FImage::from_fn(16, 8, |x, _| image::Rgb([1.0, 0.5 + x as f32 * 0.05, 0.2]))
        .save(maps.join("outdoor/dusk.hdr"))
        .expect("write map");
    let scene = write_scene(dir.path(), &format!("{BASE_SCENE}{RIG_LIGHTING}"));
    let maps_arg = maps.to_str().expect("utf-8").to_owned();
    let run = |name: &str| {
        let out = dir.path().join(name);
        let output = synth(&[
            "generate",
            "--scene",
            &scene,
            "--environments",
            &maps_arg,
            "--n",
            "4",
            "--size",
            "96x72",
            "--quiet",
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        assert!(output.status.success(), "{}", stderr(&output));
        out
    };
    let full = run("full");
    let (recorded, files) = recorded_file_set(&full, "environments");
    assert_eq!(files, ["outdoor/dusk.hdr", "sky.hdr"], "{recorded}");
    assert_eq!(recorded["dir"].as_str(), Some(maps_arg.as_str()));
    assert_eq!(recorded["fingerprint"].as_str().map(str::len), Some(16));
    let reference = tree(&full);
    let resume = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "generate",
            "--quiet",
            "--resume",
            "--out",
            out.to_str().expect("utf-8"),
        ];
        args.extend_from_slice(extra);
        synth(&args)
    };

    // From the recorded folder: the same bytes as the whole run.
    let part = run("part");
    interrupt_after(&part, 1);
    let output = resume(&part, &[]);
    assert!(output.status.success(), "resume: {}", stderr(&output));
    assert!(tree(&part) == reference, "the resumed run differs");

    // Moved: refused without --environments, naming the recorded folder; resumed with it.
    let moved_part = run("moved-part");
    interrupt_after(&moved_part, 2);
    let moved = dir.path().join("moved");
    std::fs::rename(&maps, &moved).expect("move the maps");
    let output = resume(&moved_part, &[]);
    assert!(
        !output.status.success(),
        "resume without the maps succeeded"
    );
    let err = stderr(&output);
    assert!(
        err.contains("pass --environments DIR if they moved") && err.contains(&maps_arg),
        "{err}"
    );
    let moved_arg = moved.to_str().expect("utf-8");
    let output = resume(&moved_part, &["--environments", moved_arg]);
    assert!(
        output.status.success(),
        "resume from moved maps: {}",
        stderr(&output)
    );
    let samples = |files: Vec<(String, Vec<u8>)>| -> Vec<(String, Vec<u8>)> {
        files
            .into_iter()
            .filter(|(p, _)| p != "manifest.json")
            .collect()
    };
    assert!(
        samples(tree(&moved_part)) == samples(reference.clone()),
        "the run resumed from moved maps differs"
    );

    // Changed: another map in the folder.
    interrupt_after(&moved_part, 2);
    image::Rgb32FImage::from_pixel(8, 4, image::Rgb([1.0, 1.0, 1.0]))
        .save(moved.join("extra.hdr"))
        .expect("write map");
    let output = resume(&moved_part, &["--environments", moved_arg]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    let err = stderr(&output);
    assert!(
        err.contains("environment maps changed since the run began") && err.contains("extra.hdr"),
        "{err}"
    );
}

#[test]
fn the_rig_is_recorded_per_sample_and_exported_as_punctual_lights() {
    // Three lights and the indoor environment: each annotation's randomisation record names
    // the environment, its turn and intensity and the three lights; `synth scene export`
    // writes the three as KHR_lights_punctual lights (colour times intensity as recorded) and
    // the environment's name in the scene's extras.
    let dir = TempDir::new("lighting-record");
    let scene = write_scene(
        dir.path(),
        &format!(
            "{BASE_SCENE}[lighting]\nenvironment = \"indoor\"\nlights = 3\n\
             environment_intensity = [0.5, 2.0]\n"
        ),
    );
    let data = dir.path().join("data");
    let output = synth(&[
        "generate",
        "--scene",
        &scene,
        "--n",
        "2",
        "--size",
        "64x48",
        "--quiet",
        "--out",
        data.to_str().expect("utf-8"),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let dataset = synth::dataset::Dataset::open(&data).expect("open");
    for image in dataset.images() {
        let record = image
            .randomisation
            .as_ref()
            .expect("a randomisation record");
        assert_eq!(record.environment_light.as_deref(), Some("indoor"));
        let intensity = record.environment_intensity.expect("intensity");
        assert!((0.5..=2.0).contains(&intensity), "{intensity}");
        let turn = record.environment_rotation_deg.expect("rotation");
        assert!((-360.0..=360.0).contains(&turn), "{turn}");
        assert_eq!(record.lights.len(), 3);
        for light in &record.lights {
            let d = Vector3::from(light.direction_in_camera);
            assert!((d.norm() - 1.0).abs() < 1e-9, "{d}");
        }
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
        let len = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")) as usize;
        let raw: serde_json::Value = serde_json::from_slice(&bytes[20..20 + len]).expect("json");
        let lights = raw["extensions"]["KHR_lights_punctual"]["lights"]
            .as_array()
            .expect("lights");
        assert_eq!(lights.len(), 3);
        for (light, recorded) in lights.iter().zip(&record.lights) {
            assert_eq!(light["type"], "directional");
            let intensity = light["intensity"].as_f64().expect("intensity");
            for (c, want) in recorded.radiance.iter().enumerate() {
                let got = light["color"][c].as_f64().expect("colour") * intensity;
                assert!(
                    (got - f64::from(*want)).abs() < 1e-5,
                    "{got} against {want}"
                );
            }
        }
        let nodes = raw["nodes"].as_array().expect("nodes");
        for k in 0..3 {
            assert!(
                nodes
                    .iter()
                    .any(|n| n["extensions"]["KHR_lights_punctual"]["light"] == k),
                "light {k} has a node"
            );
        }
        assert_eq!(raw["scenes"][0]["extras"]["environment_map"], "indoor");
    }
}
