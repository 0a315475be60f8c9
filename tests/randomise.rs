//! Domain randomisation end to end (`[randomisation]`, `--backgrounds`): the effects change
//! the RGB image only, photo backgrounds show their photo, noise and blur have the annotated
//! strength, albedo jitter recolours objects without moving them, and bad input, determinism,
//! resume and merge behave as for every other run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};
use synth::dataset::png::decode_mask;
use synth::dataset::{ImageAnnotation, read_annotations};

use crate::util::{TempDir, stderr, synth, tree};

/// Image size of every run here: small, so that a debug build stays fast.
const SIZE: &str = "96x72";
/// Samples per run.
const N: &str = "4";
/// Relative tolerance of the measured noise standard deviation against the annotated one.
const NOISE_SIGMA_TOLERANCE_REL: f64 = 0.10;
/// The 8-bit full scale noise sigmas are fractions of.
const FULL_SCALE: f64 = 255.0;
/// Standard deviation of a uniform rounding error of one level: sqrt(1/12).
const ROUNDING_STD: f64 = 0.288_675_134_594_812_9;

fn s(path: &Path) -> &str {
    path.to_str().expect("utf-8 path")
}

/// Writes a scene file: the default scene, 1 to 2 objects, plus `randomisation` (TOML lines).
fn scene(dir: &Path, name: &str, randomisation: &str) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    let text = format!(
        "[objects]\nmin = 1\nmax = 2\n[pose]\napparent_size = [0.4, 0.6]\n\
         [randomisation]\n{randomisation}\n"
    );
    std::fs::write(&path, text).expect("write scene");
    path
}

/// Runs `synth generate` of [`N`] samples and asserts success.
fn generate(out: &Path, scene: &Path, extra: &[&str]) {
    generate_n(out, scene, N, extra);
}

/// Runs `synth generate` of `n` samples and asserts success.
fn generate_n(out: &Path, scene: &Path, n: &str, extra: &[&str]) {
    let mut args = vec![
        "generate",
        "--quiet",
        "--out",
        s(out),
        "--scene",
        s(scene),
        "--size",
        SIZE,
        "--n",
        n,
        "--seed",
        "21",
    ];
    args.extend_from_slice(extra);
    let output = synth(&args);
    assert!(output.status.success(), "generate: {}", stderr(&output));
}

/// A directory of background photos: `(relative path, image)`.
fn photos(dir: &Path, files: &[(&str, RgbImage)]) -> PathBuf {
    for (relative, image) in files {
        let path = dir.join(relative);
        std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
        image.save(&path).expect("save photo");
    }
    dir.to_owned()
}

fn rgb_of(root: &Path, a: &ImageAnnotation) -> RgbImage {
    image::open(root.join(&a.rgb)).expect("rgb").to_rgb8()
}

fn mask_of(root: &Path, a: &ImageAnnotation) -> Vec<u32> {
    decode_mask(&root.join(&a.mask)).expect("mask").2
}

/// An annotation as JSON without the randomisation fields.
fn without_randomisation(a: &ImageAnnotation) -> serde_json::Value {
    let mut a = a.clone();
    a.randomisation = None;
    for o in &mut a.objects {
        o.albedo_scale = None;
    }
    serde_json::to_value(&a).expect("json")
}

fn files_under<'a>(tree: &'a [(String, Vec<u8>)], dir: &str) -> BTreeMap<&'a str, &'a Vec<u8>> {
    tree.iter()
        .filter(|(p, _)| p.starts_with(dir))
        .map(|(p, b)| (p.as_str(), b))
        .collect()
}

/// Sum of absolute differences between horizontally and vertically adjacent values.
fn total_variation(image: &RgbImage) -> u64 {
    let (w, h) = image.dimensions();
    let mut tv = 0u64;
    for y in 0..h {
        for x in 0..w {
            let p = image.get_pixel(x, y);
            for q in [(x + 1, y), (x, y + 1)]
                .into_iter()
                .filter(|&(qx, qy)| qx < w && qy < h)
                .map(|(qx, qy)| image.get_pixel(qx, qy))
            {
                tv += (0..3).map(|c| u64::from(p[c].abs_diff(q[c]))).sum::<u64>();
            }
        }
    }
    tv
}

const ALL_ON: &str = "albedo_jitter = 0.3\nbackground_images = 0.75\nbackground_zoom = [1.0, 2.0]\n\
                      noise_probability = 1.0\nnoise_sigma = [0.01, 0.03]\n\
                      blur_probability = 0.5\nblur_sigma_px = [0.5, 1.5]";

#[test]
fn effects_change_the_rgb_image_only() {
    let dir = TempDir::new("randomise-rgb-only");
    let bg = photos(
        &dir.path().join("bg"),
        &[
            (
                "a.png",
                RgbImage::from_fn(120, 80, |x, y| Rgb([x as u8, y as u8, 90])),
            ),
            (
                "sub/b.jpg",
                RgbImage::from_pixel(50, 70, Rgb([20, 140, 60])),
            ),
        ],
    );
    let on = scene(dir.path(), "on", ALL_ON);
    let off = scene(dir.path(), "off", "");
    let (a, b) = (dir.path().join("on"), dir.path().join("off"));
    generate(&a, &on, &["--backgrounds", s(&bg)]);
    generate(&b, &off, &[]);
    let (ta, tb) = (tree(&a), tree(&b));
    for sub in ["lf/", "mask/", "depth/"] {
        let (fa, fb) = (files_under(&ta, sub), files_under(&tb, sub));
        assert_eq!(fa.len(), 4, "{sub}");
        assert!(fa == fb, "{sub} files differ between the runs");
    }
    let (ra, rb) = (files_under(&ta, "rgb/"), files_under(&tb, "rgb/"));
    assert_eq!(ra.len(), 4);
    for (path, bytes) in &ra {
        assert!(rb[path] != *bytes, "{path}: noise is on for every sample");
    }
    let (aa, ab) = (
        read_annotations(&a).expect("on"),
        read_annotations(&b).expect("off"),
    );
    assert_eq!(aa.len(), ab.len());
    for (x, y) in aa.iter().zip(&ab) {
        assert_eq!(without_randomisation(x), without_randomisation(y));
        assert!(y.randomisation.is_none());
        assert!(y.objects.iter().all(|o| o.albedo_scale.is_none()));
        let record = x
            .randomisation
            .as_ref()
            .expect("noise is on for every sample");
        assert!(record.noise_sigma.is_some());
        assert!(x.objects.iter().all(|o| o.albedo_scale.is_some()));
    }
    // The procedural run's annotation lines carry none of the new keys.
    let lines = std::fs::read_to_string(b.join("annotations.jsonl")).expect("lines");
    assert!(!lines.contains("randomisation") && !lines.contains("albedo_scale"));
    let manifest = std::fs::read_to_string(b.join("manifest.json")).expect("manifest");
    assert!(!manifest.contains("backgrounds") && !manifest.contains("randomisation"));
}

#[test]
fn photo_backgrounds_show_their_photo() {
    let dir = TempDir::new("randomise-photo");
    let colour = [12u8, 200, 99];
    let solid = photos(
        &dir.path().join("solid"),
        &[("only.png", RgbImage::from_pixel(40, 30, Rgb(colour)))],
    );
    let always = scene(dir.path(), "always", "background_images = 1.0");
    let out = dir.path().join("solid-out");
    generate(&out, &always, &["--backgrounds", s(&solid)]);
    for a in read_annotations(&out).expect("annotations") {
        let record = a.randomisation.as_ref().expect("photo on every sample");
        assert_eq!(record.background_image.as_deref(), Some("only.png"));
        assert!(record.noise_sigma.is_none() && record.blur_sigma_px.is_none());
        let (rgb, mask) = (rgb_of(&out, &a), mask_of(&out, &a));
        let background = mask.iter().filter(|&&id| id == 0).count();
        assert!(background > 0);
        for (pixel, &id) in rgb.pixels().zip(&mask) {
            if id == 0 {
                assert_eq!(pixel.0, colour, "image {}", a.image_id);
            }
        }
    }

    // Left half red, right half blue, of the output's aspect: at zoom 1 the crop is the whole
    // photo, so the image's left edge is red and its right edge blue, or the reverse when
    // mirrored.
    let (red, blue) = ([220u8, 10, 10], [10u8, 10, 220]);
    let halves = photos(
        &dir.path().join("halves"),
        &[(
            "halves.png",
            RgbImage::from_fn(64, 48, |x, _| Rgb(if x < 32 { red } else { blue })),
        )],
    );
    let zoom_one = scene(
        dir.path(),
        "zoom-one",
        "background_images = 1.0\nbackground_zoom = [1.0, 1.0]",
    );
    let out = dir.path().join("halves-out");
    generate_n(&out, &zoom_one, "8", &["--backgrounds", s(&halves)]);
    let mut mirrored_seen = [false; 2];
    for a in read_annotations(&out).expect("annotations") {
        let record = a.randomisation.as_ref().expect("photo on every sample");
        assert_eq!(record.background_crop_px, Some([0.0, 0.0, 64.0, 48.0]));
        let mirrored = record.background_mirrored.expect("recorded with the photo");
        mirrored_seen[usize::from(mirrored)] = true;
        let (left, right) = if mirrored { (blue, red) } else { (red, blue) };
        let (rgb, mask) = (rgb_of(&out, &a), mask_of(&out, &a));
        let w = rgb.width();
        for y in 0..rgb.height() {
            for (x, expected) in [(0, left), (w - 1, right)] {
                if mask[(y * w + x) as usize] == 0 {
                    assert_eq!(rgb.get_pixel(x, y).0, expected, "image {}", a.image_id);
                }
            }
        }
    }
    assert!(
        mirrored_seen[0] && mirrored_seen[1],
        "8 samples show both orientations"
    );
}

#[test]
fn noise_and_blur_have_the_annotated_strength() {
    let dir = TempDir::new("randomise-noise");
    let grey = photos(
        &dir.path().join("grey"),
        &[(
            "grey.png",
            RgbImage::from_pixel(48, 36, Rgb([128, 120, 136])),
        )],
    );
    let noisy = scene(
        dir.path(),
        "noisy",
        "background_images = 1.0\nnoise_probability = 1.0\nnoise_sigma = [0.01, 0.04]",
    );
    let out = dir.path().join("noisy");
    generate(&out, &noisy, &["--backgrounds", s(&grey)]);
    for a in read_annotations(&out).expect("annotations") {
        let sigma = a
            .randomisation
            .as_ref()
            .and_then(|r| r.noise_sigma)
            .expect("noise on every sample");
        let (rgb, mask) = (rgb_of(&out, &a), mask_of(&out, &a));
        // Noise sigma and the rounding to 8 bits add in quadrature.
        let expected = ((sigma * FULL_SCALE).powi(2) + ROUNDING_STD.powi(2)).sqrt();
        for c in 0..3 {
            let values: Vec<f64> = rgb
                .pixels()
                .zip(&mask)
                .filter(|(_, id)| **id == 0)
                .map(|(p, _)| f64::from(p[c]))
                .collect();
            assert!(values.len() > 1000, "{} background pixels", values.len());
            let n = values.len() as f64;
            let mean = values.iter().sum::<f64>() / n;
            let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
            assert!(
                (std / expected - 1.0).abs() < NOISE_SIGMA_TOLERANCE_REL,
                "image {} channel {c}: std {std}, annotated sigma {sigma} -> {expected}",
                a.image_id
            );
        }
    }

    // The same samples with and without blur: the other draws do not depend on it.
    let blurred = scene(
        dir.path(),
        "blurred",
        "blur_probability = 1.0\nblur_sigma_px = [0.6, 1.5]",
    );
    let sharp = scene(dir.path(), "sharp", "blur_sigma_px = [0.6, 1.5]");
    let (b, c) = (dir.path().join("blurred"), dir.path().join("sharp"));
    generate(&b, &blurred, &[]);
    generate(&c, &sharp, &[]);
    for (x, y) in read_annotations(&b)
        .expect("blurred")
        .iter()
        .zip(&read_annotations(&c).expect("sharp"))
    {
        let sigma = x.randomisation.as_ref().and_then(|r| r.blur_sigma_px);
        assert!(sigma.is_some_and(|s| (0.6..=1.5).contains(&s)));
        let (tb, tc) = (
            total_variation(&rgb_of(&b, x)),
            total_variation(&rgb_of(&c, y)),
        );
        assert!(
            tb < tc,
            "image {}: total variation {tb} blurred, {tc} sharp",
            x.image_id
        );
    }
}

#[test]
fn albedo_jitter_recolours_objects_without_moving_them() {
    let dir = TempDir::new("randomise-albedo");
    let jitter = 0.4;
    let jittered = scene(dir.path(), "jittered", &format!("albedo_jitter = {jitter}"));
    let plain = scene(dir.path(), "plain", "");
    let (a, b) = (dir.path().join("jittered"), dir.path().join("plain"));
    generate(&a, &jittered, &[]);
    generate(&b, &plain, &[]);
    for (x, y) in read_annotations(&a)
        .expect("jittered")
        .iter()
        .zip(&read_annotations(&b).expect("plain"))
    {
        assert!(
            x.randomisation.is_none(),
            "albedo alone is a per-object record"
        );
        let (mask, plain_mask) = (mask_of(&a, x), mask_of(&b, y));
        assert_eq!(mask, plain_mask, "image {}", x.image_id);
        let (rgb, plain_rgb) = (rgb_of(&a, x), rgb_of(&b, y));
        for object in &x.objects {
            let scale = object.albedo_scale.expect("jittered");
            for f in scale {
                assert!(
                    (1.0 - jitter..=1.0 + jitter).contains(&f),
                    "factor {f} outside 1 +- {jitter}"
                );
            }
            let mean = |image: &RgbImage| -> [f64; 3] {
                let mut sum = [0.0; 3];
                let mut count = 0.0_f64;
                for (p, &id) in image.pixels().zip(&mask) {
                    if id == object.instance_id {
                        count += 1.0;
                        for c in 0..3 {
                            sum[c] += f64::from(p[c]);
                        }
                    }
                }
                sum.map(|v| v / count.max(1.0))
            };
            if object.px_count_visib == 0 {
                continue;
            }
            let (m, m0) = (mean(&rgb), mean(&plain_rgb));
            // Shading is monotone in the albedo: a factor above 1 never darkens a channel, one
            // below 1 never brightens it (clamping and black channels may leave it equal).
            for c in 0..3 {
                assert!(
                    (m[c] - m0[c]) * (scale[c] - 1.0) >= 0.0,
                    "image {} object {} channel {c}: mean {} -> {} with factor {}",
                    x.image_id,
                    object.instance_id,
                    m0[c],
                    m[c],
                    scale[c]
                );
            }
            assert!(
                (0..3).any(|c| (m[c] - m0[c]).abs() > 0.5),
                "image {} object {}: colour unchanged {m:?}",
                x.image_id,
                object.instance_id
            );
        }
    }
}

#[test]
fn bad_backgrounds_fail_in_one_line_and_write_nothing() {
    let dir = TempDir::new("randomise-bad");
    let plain = scene(dir.path(), "plain", "background_images = 1.0");
    let empty = dir.path().join("no-images");
    std::fs::create_dir_all(&empty).expect("mkdir");
    std::fs::write(empty.join("notes.txt"), "no photos here").expect("write");
    let garbage = dir.path().join("garbage");
    photos(
        &garbage,
        &[("good.png", RgbImage::from_pixel(8, 8, Rgb([1, 2, 3])))],
    );
    std::fs::write(garbage.join("broken.png"), b"this is not a png file").expect("write");
    let missing = dir.path().join("missing");
    for (backgrounds, needle) in [
        (missing.clone(), s(&missing).to_owned()),
        (empty.clone(), format!("{}: no image file", s(&empty))),
        (
            garbage.clone(),
            format!("{}: not a readable image", s(&garbage.join("broken.png"))),
        ),
    ] {
        let out = dir.path().join("out");
        let output = synth(&[
            "generate",
            "--out",
            s(&out),
            "--scene",
            s(&plain),
            "--size",
            SIZE,
            "--n",
            N,
            "--backgrounds",
            s(&backgrounds),
        ]);
        let err = stderr(&output);
        assert!(!output.status.success(), "{needle}: succeeded");
        assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
        assert!(err.contains(&needle), "'{needle}' not in: {err}");
        assert!(!out.exists(), "{needle}: the output directory was created");
    }
}

#[test]
fn photo_runs_are_deterministic_resumable_and_merge() {
    let dir = TempDir::new("randomise-determinism");
    let bg = photos(
        &dir.path().join("bg"),
        &[
            (
                "x.png",
                RgbImage::from_fn(200, 90, |x, y| Rgb([x as u8, (x + y) as u8, y as u8])),
            ),
            (
                "y.bmp",
                RgbImage::from_fn(60, 60, |x, _| Rgb([(4 * x) as u8, 30, 70])),
            ),
        ],
    );
    let on = scene(dir.path(), "on", ALL_ON);
    let (one, two) = (dir.path().join("one"), dir.path().join("two"));
    generate(&one, &on, &["--backgrounds", s(&bg), "--threads", "1"]);
    generate(&two, &on, &["--backgrounds", s(&bg), "--threads", "2"]);
    let reference = tree(&one);
    assert!(reference == tree(&two), "1 and 2 encoder threads differ");
    let lines = std::fs::read_to_string(one.join("annotations.jsonl")).expect("lines");
    assert!(
        lines.contains("background_image"),
        "some sample shows a photo"
    );

    // Shards merge into the single run's bytes (the manifest's backgrounds record included).
    let mut shards = Vec::new();
    for k in 0..2 {
        let out = dir.path().join(format!("shard{k}"));
        generate(
            &out,
            &on,
            &["--backgrounds", s(&bg), "--shard", &format!("{k}/2")],
        );
        shards.push(out);
    }
    let merged = dir.path().join("merged");
    let output = synth(&[
        "merge",
        "--quiet",
        "--out",
        s(&merged),
        s(&shards[0]),
        s(&shards[1]),
    ]);
    assert!(output.status.success(), "merge: {}", stderr(&output));
    assert!(
        reference == tree(&merged),
        "merged shards differ from one run"
    );

    // Resume finds the photos from the manifest, and from --backgrounds when they moved.
    let output = synth(&["generate", "--quiet", "--resume", "--out", s(&one)]);
    assert!(output.status.success(), "resume: {}", stderr(&output));
    let moved = dir.path().join("moved");
    std::fs::rename(&bg, &moved).expect("move the photos");
    let output = synth(&["generate", "--quiet", "--resume", "--out", s(&two)]);
    assert!(
        !output.status.success(),
        "resume without the photos succeeded"
    );
    let err = stderr(&output);
    assert!(
        err.contains("pass --backgrounds DIR if they moved") && err.contains(s(&bg)),
        "{err}"
    );
    let output = synth(&[
        "generate",
        "--quiet",
        "--resume",
        "--out",
        s(&two),
        "--backgrounds",
        s(&moved),
    ]);
    assert!(
        output.status.success(),
        "resume from moved photos: {}",
        stderr(&output)
    );

    // A changed directory is refused, naming the change.
    RgbImage::from_pixel(10, 10, Rgb([0, 0, 0]))
        .save(moved.join("z.png"))
        .expect("add a photo");
    let output = synth(&[
        "generate",
        "--resume",
        "--out",
        s(&two),
        "--backgrounds",
        s(&moved),
    ]);
    assert_eq!(output.status.code(), Some(2));
    let err = stderr(&output);
    assert!(
        err.contains("background images changed since the run began") && err.contains("z.png"),
        "{err}"
    );
}
