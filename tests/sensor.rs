//! `[sensor]`: exposure, white balance, vignetting and a JPEG round trip change the RGB image
//! only, by the documented amounts, drawn from a stream of their own.

use synth::dataset::read_annotations;
use synth::render::srgb_decode_table;

use crate::util::{TempDir, generate, tree};

fn scene(dir: &std::path::Path, name: &str, sensor: &str) -> String {
    let path = dir.join(name);
    // A flat grey background and no light on the objects' far side: most pixels are the
    // background's one colour, 0.2 in linear light, far from clipping.
    let text = format!("[background]\nsolid = 1.0\ngradient = 0.0\nnoise = 0.0\n{sensor}");
    std::fs::write(&path, text).expect("write");
    path.to_str().expect("utf-8").to_owned()
}

fn rgb(dir: &std::path::Path, image: &str) -> image::RgbImage {
    image::open(dir.join(image)).expect("decode").to_rgb8()
}

#[test]
fn sensor_effects_change_the_rgb_image_only_and_by_their_amounts() {
    let dir = TempDir::new("sensor");
    let args = |s: &str| {
        vec![
            "--scene".to_owned(),
            s.to_owned(),
            "--n".into(),
            "3".into(),
            "--size".into(),
            "96x72".into(),
        ]
    };
    let plain = dir.path().join("plain");
    let plain_scene = scene(dir.path(), "plain.toml", "");
    let a: Vec<String> = args(&plain_scene);
    generate(&plain, &a.iter().map(String::as_str).collect::<Vec<_>>());
    let decode = srgb_decode_table();
    for (name, sensor) in [
        ("exposure", "[sensor]\nexposure_ev = [1.0, 1.0]\n"),
        ("vignetting", "[sensor]\nvignetting = [0.5, 0.5]\n"),
        (
            "jpeg",
            "[sensor]\njpeg_probability = 1.0\njpeg_quality = [50.0, 50.0]\n",
        ),
        ("balance", "[sensor]\nwhite_balance_jitter = 0.3\n"),
    ] {
        let out = dir.path().join(name);
        let s = scene(dir.path(), &format!("{name}.toml"), sensor);
        let a: Vec<String> = args(&s);
        generate(&out, &a.iter().map(String::as_str).collect::<Vec<_>>());
        let (ta, tb) = (tree(&plain), tree(&out));
        for sub in ["lf/", "mask/", "depth/"] {
            let pick = |t: &[(String, Vec<u8>)]| -> Vec<(String, Vec<u8>)> {
                t.iter()
                    .filter(|(p, _)| p.starts_with(sub))
                    .cloned()
                    .collect()
            };
            assert_eq!(pick(&ta), pick(&tb), "{name}: {sub} changed");
        }
        let before = read_annotations(&plain).expect("annotations");
        let after = read_annotations(&out).expect("annotations");
        // Channels whose ratio was measurable (not too dark, not clipped): at least one.
        let mut measured = 0;
        for (p, q) in before.iter().zip(&after) {
            assert_eq!(p.objects, q.objects, "{name}: the draws moved");
            let record = q.randomisation.as_ref().expect("recorded");
            let a = rgb(&plain, &p.rgb);
            let b = rgb(&out, &q.rgb);
            assert_ne!(a, b, "{name}: the image changed");
            // The top-left background pixel and the one at the centre of the top row.
            let (corner_a, corner_b) = (a.get_pixel(0, 0).0, b.get_pixel(0, 0).0);
            let lin = |v: u8| f64::from(decode[usize::from(v)]);
            match name {
                "exposure" => {
                    assert_eq!(record.exposure_ev, Some(1.0));
                    for c in 0..3 {
                        let ratio = lin(corner_b[c]) / lin(corner_a[c]).max(1e-6);
                        if lin(corner_a[c]) > 0.02 && lin(corner_b[c]) < 0.95 {
                            assert!((ratio - 2.0).abs() < 0.1, "one stop doubles light: {ratio}");
                            measured += 1;
                        }
                    }
                }
                "vignetting" => {
                    assert_eq!(record.vignetting, Some(0.5));
                    // Pixel (0, 0)'s centre is 99.7 % of the way to the corner: 1 - 0.5 r^2.
                    let (w, h) = (96.0f64, 72.0f64);
                    let r2 = ((0.5 - w / 2.0).powi(2) + (0.5 - h / 2.0).powi(2))
                        / ((w / 2.0).powi(2) + (h / 2.0).powi(2));
                    for c in 0..3 {
                        if lin(corner_a[c]) > 0.05 {
                            let ratio = lin(corner_b[c]) / lin(corner_a[c]);
                            assert!((ratio - (1.0 - 0.5 * r2)).abs() < 0.05, "{ratio}");
                            measured += 1;
                        }
                    }
                }
                "jpeg" => assert_eq!(record.jpeg_quality, Some(50)),
                _ => {
                    let gains = record.white_balance.expect("gains");
                    let mean = gains.iter().sum::<f64>() / 3.0;
                    assert!((mean - 1.0).abs() < 1e-12);
                    assert!(
                        gains.iter().all(|g| (0.7..=1.3 / 0.9).contains(g)),
                        "{gains:?}"
                    );
                }
            }
        }
        if matches!(name, "exposure" | "vignetting") {
            assert!(
                measured > 0,
                "{name}: no background channel could be measured"
            );
        }
    }
}
