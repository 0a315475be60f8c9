//! Anti-aliased RGB and mipmapped textures ([`RenderOptions`]): edge pixels carry the covered
//! fraction of the pixel while the mask, location field and depth stay those of the pixel-centre
//! pass, and a fine texture seen at a grazing angle filters to its mean instead of aliasing.

use nalgebra::{Rotation3, Vector3};
use synth::camera::{Intrinsics, Pose};
use synth::mesh::{Material, Mesh, Texture};
use synth::render::{
    BackendChoice, FrameSpec, Lighting, ObjectInstance, RenderOptions, RenderedFrame, Renderer,
    Shading, srgb_decode_table,
};

/// Flat colour: unit ambient, no directional light.
const UNLIT: Lighting = Lighting {
    direction_in_camera: [0.0, 0.0, -1.0],
    radiance: [0.0; 3],
    ambient: [1.0; 3],
};

const ANTIALIAS: RenderOptions = RenderOptions {
    antialias_samples: 4,
    mipmaps: false,
    shadows: false,
    shading: Shading::Lambert,
};

const MIPMAPS: RenderOptions = RenderOptions {
    antialias_samples: 1,
    mipmaps: true,
    shadows: false,
    shading: Shading::Lambert,
};

/// Renderers with `options` on every CPU backend present.
fn backends(options: RenderOptions) -> Vec<(BackendChoice, Renderer)> {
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

/// A quad in the object's z = 0 plane over `[x0, x1] x [y0, y1]`, facing -z, with UVs
/// `uv_per_m` per metre from (x0, y0). A small triangle 5 cm behind its centre, hidden by it,
/// gives the mesh depth.
fn quad(x: [f32; 2], y: [f32; 2], uv_per_m: f32, texture: Option<image::RgbaImage>) -> Mesh {
    let corners = [[x[0], y[0]], [x[1], y[0]], [x[1], y[1]], [x[0], y[1]]];
    let (mx, my) = ((x[0] + x[1]) / 2.0, (y[0] + y[1]) / 2.0);
    let mut positions: Vec<[f32; 3]> = corners.iter().map(|c| [c[0], c[1], 0.0]).collect();
    positions.extend([
        [mx - 0.01, my - 0.01, 0.05],
        [mx + 0.01, my - 0.01, 0.05],
        [mx, my + 0.01, 0.05],
    ]);
    let mut uvs: Vec<[f32; 2]> = corners
        .iter()
        .map(|c| [(c[0] - x[0]) * uv_per_m, (c[1] - y[0]) * uv_per_m])
        .collect();
    uvs.extend([[0.0; 2]; 3]);
    Mesh {
        positions,
        normals: vec![[0.0, 0.0, -1.0]; 7],
        uvs,
        triangles: vec![[0, 1, 2], [0, 2, 3], [4, 5, 6]],
        triangle_materials: vec![0, 0, 0],
        materials: vec![Material {
            name: "white".into(),
            base_color: [1.0; 3],
            base_color_texture: texture.map(|image| Texture {
                name: "texture.png".into(),
                image: std::sync::Arc::new(image),
            }),
            ..Default::default()
        }],
    }
}

fn render(
    renderer: &mut Renderer,
    mesh: &Mesh,
    intrinsics: Intrinsics,
    pose: Pose,
) -> RenderedFrame {
    let model = renderer.upload(mesh).expect("upload");
    let frame = renderer
        .render(&FrameSpec {
            intrinsics,
            lighting: UNLIT,
            objects: &[ObjectInstance::new(model, pose, 1)],
        })
        .expect("render");
    renderer.remove(model);
    frame
}

/// Overlap of pixel `[i, i + 1)` with `[from, inf)`.
fn overlap_above(i: usize, from: f64) -> f64 {
    (i as f64 + 1.0 - from).clamp(0.0, 1.0)
}

/// The straight-edge frame: a white quad, fronto-parallel 2 m away, covering `u > edge_u` and
/// `v < edge_v` of a 64 x 64 image (f = 64 px). Returns the frame and the exact covered area of
/// each pixel.
fn edge_frame(renderer: &mut Renderer, edge_u: f64, edge_v: f64) -> (RenderedFrame, Vec<f64>) {
    const SIDE: u32 = 64;
    let intrinsics = Intrinsics::centred(64.0, SIDE, SIDE);
    let depth_m = 2.0;
    let to_m = |px: f64| ((px - 32.0) * depth_m / 64.0) as f32;
    let mesh = quad([to_m(edge_u), 4.0], [-4.0, to_m(edge_v)], 1.0, None);
    let pose = Pose::new(Rotation3::identity(), Vector3::new(0.0, 0.0, depth_m));
    let frame = render(renderer, &mesh, intrinsics, pose);
    let side = SIDE as usize;
    let area = (0..side * side)
        .map(|p| {
            let (i, j) = (p % side, p / side);
            // Rows above edge_v: the overlap of [j, j + 1) with (-inf, edge_v].
            let rows = (edge_v - j as f64).clamp(0.0, 1.0);
            overlap_above(i, edge_u) * rows
        })
        .collect();
    (frame, area)
}

/// Sub-pixel positions of the edges: away from multiples of 1/8, where a 4-sample estimate is
/// off by exactly 1/8 and 8-bit rounding could tip it over.
const EDGE_FRACTIONS: [f64; 5] = [0.06, 0.3, 0.45, 0.6, 0.81];

/// Largest |linear value - covered area| over the pixels, for each of R, G, B and alpha; the
/// corner pixel, where the two edges meet, is left out.
fn worst_coverage_error(frame: &RenderedFrame, area: &[f64], corner: usize) -> f64 {
    let decode = srgb_decode_table();
    let mut worst = 0.0f64;
    for (p, (rgba, &a)) in frame.color_srgb.chunks_exact(4).zip(area).enumerate() {
        if p == corner {
            continue;
        }
        for &c in &rgba[..3] {
            worst = worst.max((f64::from(decode[usize::from(c)]) - a).abs());
        }
        worst = worst.max((f64::from(rgba[3]) / 255.0 - a).abs());
    }
    worst
}

#[test]
fn edge_pixels_carry_the_covered_area_and_the_mask_stays_the_centre_test() {
    let mut plain = backends(RenderOptions::default());
    for (k, (choice, mut renderer)) in backends(ANTIALIAS).into_iter().enumerate() {
        let (plain_choice, plain_renderer) = &mut plain[k];
        assert_eq!(choice, *plain_choice);
        let (mut worst, mut worst_plain, mut edge_pixels) = (0.0f64, 0.0f64, 0usize);
        for fu in EDGE_FRACTIONS {
            for fv in EDGE_FRACTIONS {
                let (edge_u, edge_v) = (20.0 + fu, 41.0 + fv);
                let (frame, area) = edge_frame(&mut renderer, edge_u, edge_v);
                let corner = 41 * 64 + 20;
                edge_pixels += area.iter().filter(|&&a| a > 0.0 && a < 1.0).count();
                worst = worst.max(worst_coverage_error(&frame, &area, corner));
                // The mask is binary and is the pixel-centre test.
                for (p, &id) in frame.instance_ids.iter().enumerate() {
                    let (i, j) = ((p % 64) as f64 + 0.5, (p / 64) as f64 + 0.5);
                    let inside = i > edge_u && j < edge_v;
                    assert_eq!(
                        id,
                        u32::from(inside),
                        "{choice}: pixel {p} of edge {edge_u}"
                    );
                }
                // Mask and location field are those of the single-sample render, bit for bit.
                let (reference, _) = edge_frame(plain_renderer, edge_u, edge_v);
                assert_eq!(frame.instance_ids, reference.instance_ids, "{choice}");
                let bits = |f: &RenderedFrame| -> Vec<[u32; 3]> {
                    f.points_in_object
                        .iter()
                        .map(|p| p.map(f32::to_bits))
                        .collect()
                };
                assert_eq!(bits(&frame), bits(&reference), "{choice}");
                assert_eq!(frame.px_count_all, reference.px_count_all, "{choice}");
                worst_plain = worst_plain.max(worst_coverage_error(&reference, &area, corner));
            }
        }
        eprintln!(
            "{choice}: {edge_pixels} edge pixels, worst coverage error {worst:.3} with 4 samples, \
             {worst_plain:.3} with one"
        );
        assert!(worst <= 1.0 / 8.0, "{choice}: coverage off by {worst}");
        // One sample per pixel puts edge pixels at 0 or 1: the bound above would fail.
        assert!(
            worst_plain > 0.25,
            "{choice}: single-sample error {worst_plain}"
        );
    }
}

#[test]
fn antialiased_and_mipmapped_frames_are_deterministic() {
    let options = RenderOptions {
        antialias_samples: 4,
        mipmaps: true,
        shadows: false,
        shading: Shading::Lambert,
    };
    let texture = checker(64, 1);
    let mesh = quad([-1.0, 1.0], [-1.0, 1.0], 8.0, Some(texture));
    let intrinsics = Intrinsics::centred(90.0, 96, 80);
    let pose = Pose::new(
        Rotation3::from_euler_angles(1.1, 0.3, 0.2),
        Vector3::new(0.05, 0.1, 2.0),
    );
    for (choice, mut renderer) in backends(options) {
        let first = render(&mut renderer, &mesh, intrinsics, pose);
        let again = render(&mut renderer, &mesh, intrinsics, pose);
        let (_, mut fresh) = backends(options)
            .into_iter()
            .find(|(c, _)| *c == choice)
            .expect("the same backend again");
        let fresh = render(&mut fresh, &mesh, intrinsics, pose);
        assert!(first.instance_ids.iter().filter(|&&id| id != 0).count() > 500);
        for other in [&again, &fresh] {
            assert_eq!(first.color_srgb, other.color_srgb, "{choice}");
            assert_eq!(first.instance_ids, other.instance_ids, "{choice}");
            assert_eq!(first.points_in_object, other.points_in_object, "{choice}");
        }
    }
}

/// A `side` x `side` black and white checker of `cell`-texel cells; mean linear 0.5.
fn checker(side: u32, cell: u32) -> image::RgbaImage {
    image::RgbaImage::from_fn(side, side, |x, y| {
        image::Rgba(if (x / cell + y / cell).is_multiple_of(2) {
            [255; 4]
        } else {
            [0, 0, 0, 255]
        })
    })
}

/// The grazing checker: a floor 0.5 m below the camera, from 0.5 m to 10 m ahead, textured with
/// a 1-texel checker of 128 texels per metre. Returns the linear values of the
/// pixels whose footprint's long axis spans at least `min_texels` texels (measured from the
/// location field).
fn grazing_checker_values(renderer: &mut Renderer, min_texels: f64) -> Vec<f64> {
    const TEXELS: u32 = 64;
    const UV_PER_M: f32 = 2.0;
    let (width, height) = (128u32, 96u32);
    let intrinsics = Intrinsics::centred(110.0, width, height);
    let mesh = quad(
        [-6.0, 6.0],
        [-10.0, -0.5],
        UV_PER_M,
        Some(checker(TEXELS, 1)),
    );
    // Object y runs away from the camera, object -z (the quad's normal) points up.
    let pose = Pose::new(
        Rotation3::from_euler_angles(-std::f64::consts::FRAC_PI_2, 0.0, 0.0),
        Vector3::new(0.0, 0.5, 0.0),
    );
    let frame = render(renderer, &mesh, intrinsics, pose);
    let decode = srgb_decode_table();
    let texels_per_m = f64::from(UV_PER_M) * f64::from(TEXELS);
    let (w, h) = (width as usize, height as usize);
    let point = |p: usize| {
        let q = frame.points_in_object[p];
        [f64::from(q[0]), f64::from(q[1])]
    };
    let mut values = Vec::new();
    for j in 0..h - 1 {
        for i in 0..w - 1 {
            let p = j * w + i;
            let (right, below) = (p + 1, p + w);
            if [p, right, below]
                .iter()
                .any(|&q| frame.instance_ids[q] == 0)
            {
                continue;
            }
            let (a, b, c) = (point(p), point(right), point(below));
            let along_x = (b[0] - a[0]).hypot(b[1] - a[1]) * texels_per_m;
            let along_y = (c[0] - a[0]).hypot(c[1] - a[1]) * texels_per_m;
            if along_x.max(along_y) >= min_texels {
                values.push(f64::from(decode[usize::from(frame.color_srgb[4 * p])]));
            }
        }
    }
    values
}

#[test]
fn mipmaps_filter_a_fine_checker_at_a_grazing_angle_to_its_mean() {
    // Pixels whose footprint spans 4 texels or more along its long axis: one bilinear lookup of
    // the full-size texture there lands on an arbitrary texel pair (moire); the mip chain
    // averages them.
    const MIN_TEXELS: f64 = 4.0;
    const MEAN: f64 = 0.5;
    let mut plain = backends(RenderOptions::default());
    for (k, (choice, mut renderer)) in backends(MIPMAPS).into_iter().enumerate() {
        let values = grazing_checker_values(&mut renderer, MIN_TEXELS);
        let plain_values = grazing_checker_values(&mut plain[k].1, MIN_TEXELS);
        let worst = |v: &[f64]| v.iter().map(|x| (x - MEAN).abs()).fold(0.0, f64::max);
        let rms =
            |v: &[f64]| (v.iter().map(|x| (x - MEAN).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        eprintln!(
            "{choice} (anisotropic: {}): {} pixels; with mipmaps worst {:.3}, rms {:.3}; \
             without worst {:.3}, rms {:.3}",
            renderer.anisotropic_filtering(),
            values.len(),
            worst(&values),
            rms(&values),
            worst(&plain_values),
            rms(&plain_values)
        );
        assert!(
            values.len() > 1000,
            "{choice}: only {} pixels",
            values.len()
        );
        assert!(rms(&values) < 0.02, "{choice}: rms {}", rms(&values));
        assert!(worst(&values) < 0.1, "{choice}: worst {}", worst(&values));
        // Without the mip chain the same pixels alias: the bounds above would fail.
        assert!(rms(&plain_values) > 0.1, "{choice}: {}", rms(&plain_values));
    }
}

#[test]
fn unsupported_sample_counts_are_refused() {
    for samples in [0, 2, 3, 8, 16] {
        let options = RenderOptions {
            antialias_samples: samples,
            mipmaps: false,
            shadows: false,
            shading: Shading::Lambert,
        };
        let error = Renderer::with_options(BackendChoice::Auto, options)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert_eq!(
            error,
            format!("antialias = {samples} is not supported (1 = off, or 4)")
        );
    }
}
