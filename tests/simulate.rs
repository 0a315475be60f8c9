//! The Stage-1 simulator end to end on generated datasets: noise-free simulation is exact,
//! more noise never improves the medians, the ground-truth focal length beats the constant one,
//! reports are byte-deterministic for a seed, and the CLI commands run as documented.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use synth::metrics::{accuracy, median};
use synth::simulate::experiment::{Plan, Variant, VariantResult};
use synth::simulate::{FocalInit, Method, NoisePreset, SimDataset, SolveSettings, run_plan};

use crate::util::{TempDir, stderr, synth, tree};

/// Exact recovery bound of the noise-free simulation: the location field's f32 rounding (its
/// points reproject within about 1e-4 px, which moves a pose recovered from a 28 x 28 grid of a
/// 160 x 120 image by about 1e-6) is the only error left.
const NOISE_FREE_TOLERANCE: f64 = 1e-5;

/// A chair and a table dataset shared by the tests of this file (generated once).
fn datasets() -> &'static [PathBuf] {
    static DATASETS: OnceLock<(TempDir, Vec<PathBuf>)> = OnceLock::new();
    &DATASETS
        .get_or_init(|| {
            let dir = TempDir::new("simulate-data");
            let roots: Vec<PathBuf> = [("chair", "12"), ("table", "12")]
                .iter()
                .map(|(category, n)| {
                    let out = dir.path().join(category);
                    let output = synth(&[
                        "generate",
                        "--category",
                        category,
                        "--n",
                        n,
                        "--size",
                        "160x120",
                        "--seed",
                        "2",
                        "--out",
                        out.to_str().expect("utf-8"),
                        "--quiet",
                    ]);
                    assert!(output.status.success(), "generate: {}", stderr(&output));
                    out
                })
                .collect();
            (dir, roots)
        })
        .1
}

fn load() -> SimDataset {
    SimDataset::load_many(datasets()).expect("datasets load")
}

fn plan(presets: Vec<NoisePreset>, variants: Vec<(String, usize, SolveSettings)>) -> Plan {
    Plan {
        presets,
        variants: variants
            .into_iter()
            .map(|(label, preset, settings)| Variant {
                label,
                preset,
                settings,
            })
            .collect(),
        seed: 7,
        keep_predictions_for_images: 0,
    }
}

fn medians(v: &VariantResult) -> [f64; 4] {
    let col = |f: fn(&synth::metrics::ObjectErrors) -> f64| {
        let values: Vec<f64> = v.objects.iter().map(|o| f(&o.errors)).collect();
        median(&values).expect("objects")
    };
    [
        col(|e| e.rotation_rad),
        col(|e| e.translation),
        col(|e| e.pose),
        col(|e| e.projection),
    ]
}

#[test]
fn noise_free_simulation_is_exact() {
    let dataset = load();
    let variants = Method::ALL
        .iter()
        .map(|&m| (m.name().to_owned(), 0, SolveSettings::standard(m)))
        .collect();
    let result =
        run_plan(&dataset, &plan(vec![NoisePreset::noise_free()], variants)).expect("runs");
    for v in &result.variants {
        assert_eq!(v.objects.len(), 24);
        for o in &v.objects {
            let e = &o.errors;
            assert!(o.failure.is_none(), "{}: {:?}", v.variant.label, o.failure);
            for (name, value) in [
                ("e_R", e.rotation_rad),
                ("e_t", e.translation),
                ("e_Rt", e.pose),
                ("e_f", e.focal),
                ("e_P", e.projection),
            ] {
                assert!(
                    value < NOISE_FREE_TOLERANCE,
                    "{} image {} {name} = {value}",
                    v.variant.label,
                    o.image_id
                );
            }
            assert_eq!(e.iou, Some(1.0));
        }
        for row in &v.table().rows {
            let s = &row.summary;
            assert_eq!((s.acc_d_05, s.acc_r_pi6, s.acc_p_01), (Some(1.0), 1.0, 1.0));
        }
        assert_eq!(v.table().rows.len(), 3, "chair, table and their mean");
    }
}

#[test]
fn more_noise_never_improves_the_medians() {
    let dataset = load();
    let base = NoisePreset::resolve("pix3d").expect("preset");
    let factors = [0.0, 1.0, 3.0];
    let mut presets: Vec<NoisePreset> = factors
        .iter()
        .map(|&k| base.with_correspondence_scale(k))
        .collect();
    let focal_sigmas = [0.0, 0.2, 0.6];
    presets.extend(focal_sigmas.iter().map(|&s| base.with_focal_sigma(s)));
    let mut variants = Vec::new();
    for m in Method::ALL {
        for i in 0..factors.len() {
            variants.push((
                format!("{} noise {i}", m.name()),
                i,
                SolveSettings::standard(m),
            ));
        }
        // The focal spread acts on the initial pose (EPnP at the predicted focal length).
        for i in 0..focal_sigmas.len() {
            let settings = SolveSettings {
                refine: false,
                ..SolveSettings::standard(m)
            };
            variants.push((
                format!("{} focal {i}", m.name()),
                factors.len() + i,
                settings,
            ));
        }
    }
    let result = run_plan(&dataset, &plan(presets, variants)).expect("runs");
    for chunk in result.variants.chunks(3) {
        let m: Vec<[f64; 4]> = chunk.iter().map(medians).collect();
        // A wrong focal length moves the translation and the projection; the rotation of the
        // initial pose is not ordered by it.
        let checked: &[usize] = if chunk[0].variant.label.contains("focal") {
            &[1, 2, 3]
        } else {
            &[0, 1, 2, 3]
        };
        for w in m.windows(2) {
            for &k in checked {
                let name = ["R", "t", "Rt", "P"][k];
                assert!(
                    w[1][k] >= w[0][k],
                    "{}: MedErr_{name} fell from {} to {} with more noise",
                    chunk[0].variant.label,
                    w[0][k],
                    w[1][k]
                );
            }
        }
    }
}

#[test]
fn ground_truth_focal_beats_the_constant_one() {
    let dataset = load();
    let preset = NoisePreset::resolve("pix3d").expect("preset");
    let mut variants = Vec::new();
    for m in Method::ALL {
        for (refine, refine_focal) in [(false, false), (true, false)] {
            for focal_init in [FocalInit::GroundTruth, FocalInit::Constant] {
                let settings = SolveSettings {
                    focal_init,
                    refine,
                    refine_focal,
                    ..SolveSettings::standard(m)
                };
                variants.push((format!("{} {focal_init:?} {refine}", m.name()), 0, settings));
            }
        }
    }
    let result = run_plan(&dataset, &plan(vec![preset], variants)).expect("runs");
    let thresholds = synth::metrics::curve_thresholds(20);
    for pair in result.variants.chunks(2) {
        let area = |v: &VariantResult| {
            let pose: Vec<f64> = v.objects.iter().map(|o| o.errors.pose).collect();
            thresholds.iter().map(|&t| accuracy(&pose, t)).sum::<f64>()
        };
        let (gt, constant) = (area(&pair[0]), area(&pair[1]));
        assert!(
            gt > constant,
            "{}: area under Acc_Rt {gt} (f GT) is not above {constant} (f constant)",
            pair[0].variant.label
        );
    }
}

/// `synth ablate focal` on the test datasets; `noise` `None` leaves `--noise` out.
fn ablate(out: &Path, seed: &str, threads: &str, noise: Option<&str>) {
    let mut args: Vec<String> = vec!["ablate".into(), "focal".into()];
    args.extend(datasets().iter().map(|p| p.display().to_string()));
    if let Some(noise) = noise {
        args.extend(["--noise".to_owned(), noise.to_owned()]);
    }
    args.extend(
        [
            "--out",
            out.to_str().expect("utf-8"),
            "--seed",
            seed,
            "--threads",
            threads,
            "--focal-sigmas",
            "0,0.3",
            "--noise-scales",
            "0,1",
            "--multi-groups",
            "3",
            "--methods",
            "bb",
        ]
        .map(String::from),
    );
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let output = synth(&refs);
    assert!(output.status.success(), "ablate: {}", stderr(&output));
}

#[test]
fn ablation_reports_are_byte_deterministic_for_a_seed() {
    let dir = TempDir::new("ablate");
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    ablate(&a, "5", "1", Some("pix3d"));
    ablate(&b, "5", "2", Some("pix3d"));
    let (ta, tb) = (tree(&a), tree(&b));
    let names: Vec<&str> = ta.iter().map(|(n, _)| n.as_str()).collect();
    for expected in [
        "report.md",
        "report.json",
        "table_bb.csv",
        "acc_rt_curves.csv",
        "pnp.csv",
        "initial_refined.csv",
        "multi_object.csv",
        "sweep_focal.csv",
        "sweep_noise.csv",
        "acc_rt_bb.png",
        "acc_rt_bb_fixed_f.png",
        "sweep_noise.png",
    ] {
        assert!(
            names.contains(&expected),
            "{expected} missing from {names:?}"
        );
    }
    assert_eq!(ta, tb, "same seed, different thread counts: same bytes");
    // Without --noise: the pix3d preset.
    ablate(&c, "6", "2", None);
    let md = |t: &[(String, Vec<u8>)]| {
        t.iter()
            .find(|(n, _)| n == "report.md")
            .expect("md")
            .1
            .clone()
    };
    let md_c = String::from_utf8(md(&tree(&c))).expect("utf-8");
    assert!(
        md_c.contains("Noise preset `pix3d` (seed 6)"),
        "the default preset is not pix3d: {}",
        md_c.lines()
            .find(|l| l.contains("Noise preset"))
            .unwrap_or("")
    );
    assert_ne!(md(&ta), md_c.into_bytes(), "another seed draws other noise");
    let report = String::from_utf8(md(&ta)).expect("utf-8");
    for section in [
        "beside the paper's Pix3D numbers",
        "Figure 6",
        "Table 3",
        "Table 4",
        "multi-object",
        "| chair | paper |",
        "| mean | paper |",
    ] {
        assert!(report.contains(section), "report lacks '{section}'");
    }
    let png = image::open(a.join("acc_rt_bb.png")).expect("valid PNG");
    assert_eq!(
        (png.width(), png.height()),
        synth::simulate::plot::DEFAULT_PLOT_SIZE_PX
    );
}

#[test]
fn location_field_simulation_is_byte_deterministic() {
    let dir = TempDir::new("simulate-lf");
    let run = |name: &str, threads: &str| {
        let json = dir.path().join(name);
        let mut args: Vec<String> = vec!["simulate".into()];
        args.extend(datasets().iter().map(|p| p.display().to_string()));
        args.extend(
            [
                "--noise",
                "pix3d",
                "--method",
                "lf",
                "--seed",
                "3",
                "--threads",
                threads,
                "--json",
            ]
            .map(String::from),
        );
        args.push(json.display().to_string());
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let output = synth(&refs);
        assert!(output.status.success(), "simulate: {}", stderr(&output));
        (fs::read(&json).expect("json"), output.stdout)
    };
    let (a, out_a) = run("a.json", "1");
    let (b, out_b) = run("b.json", "2");
    assert!(
        a == b && out_a == out_b,
        "same seed, different thread counts: same bytes"
    );
    let text = String::from_utf8(out_a).expect("utf-8");
    assert!(text.contains("table") && text.contains("mean"), "{text}");
}

#[test]
fn simulate_cli_prints_the_table_and_rejects_bad_presets() {
    let dir = TempDir::new("simulate-cli");
    let json = dir.path().join("sim.json");
    let root = datasets()[0].to_str().expect("utf-8");
    let output = synth(&[
        "simulate",
        root,
        "--noise",
        "none",
        "--method",
        "bb",
        "--json",
        json.to_str().expect("utf-8"),
    ]);
    assert!(output.status.success(), "simulate: {}", stderr(&output));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.contains("MedErr_Rt") && stdout.contains("chair"),
        "{stdout}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(&json).expect("json")).expect("valid");
    assert_eq!(report["objects"].as_array().expect("objects").len(), 12);
    assert_eq!(report["table"]["rows"][0]["summary"]["acc_p_01"], 1.0);

    let bad = dir.path().join("bad.toml");
    fs::write(&bad, "[focal]\nlog_sigma = -0.5\n").expect("write");
    let output = synth(&["simulate", root, "--noise", bad.to_str().expect("utf-8")]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("focal.log_sigma"),
        "{}",
        stderr(&output)
    );
    let output = synth(&["simulate", root, "--noise", "no-such-preset"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(stderr(&output).contains("pix3d"), "{}", stderr(&output));
}

#[test]
fn ambiguity_series_keeps_the_silhouette_and_moves_the_object() {
    let dir = TempDir::new("ambiguity");
    let out = dir.path().join("sheet.png");
    let output = synth(&[
        "ambiguity",
        "--category",
        "chair",
        "--out",
        out.to_str().expect("utf-8"),
        "--size",
        "96x96",
        "--focals",
        "24,50,100",
    ]);
    assert!(output.status.success(), "ambiguity: {}", stderr(&output));
    let sheet = image::open(&out).expect("contact sheet");
    assert!(sheet.width() > 3 * 96 && sheet.height() > 2 * 96);
    let series: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.with_extension("json")).expect("json"))
            .expect("valid");
    let frames = series["frames"].as_array().expect("frames");
    assert_eq!(frames.len(), 3);
    let reference = series["reference"].as_u64().expect("index") as usize;
    assert_eq!(frames[reference]["f_mm"], 50.0);
    for (i, f) in frames.iter().enumerate() {
        let get = |k: &str| f[k].as_f64().expect(k);
        // f / distance is the same for every frame: the dolly zoom.
        let ratio = get("f_px") / get("distance_m");
        let ref_ratio = frames[reference]["f_px"].as_f64().expect("f")
            / frames[reference]["distance_m"].as_f64().expect("d");
        assert!((ratio / ref_ratio - 1.0).abs() < 1e-12);
        // e_t is exactly the relative change of distance along the same ray.
        let expected_t = (get("f_px") / frames[reference]["f_px"].as_f64().expect("f") - 1.0).abs();
        assert!(
            (get("translation_error") - expected_t).abs() < 1e-9,
            "frame {i}"
        );
        assert!(get("mask_iou") > 0.6, "frame {i}: IoU {}", get("mask_iou"));
        // Exact correspondences recover each frame's own focal length.
        assert!(get("refined_focal_error") < 1e-4, "frame {i}");
    }
    assert_eq!(frames[reference]["mask_iou"], 1.0);
    assert!(
        fs::read_to_string(out.with_extension("md"))
            .expect("md")
            .contains("| f [mm] |")
    );
}

#[test]
fn noise_free_multi_object_groups_are_exact_both_ways() {
    let dataset = load();
    let variants = Method::ALL
        .iter()
        .map(|&m| (m.name().to_owned(), 0, SolveSettings::standard(m)))
        .collect();
    let mut p = plan(vec![NoisePreset::noise_free()], variants);
    p.keep_predictions_for_images = dataset.images.len();
    let result = run_plan(&dataset, &p).expect("runs");
    assert_eq!(result.kept.len(), 24);
    let multi = synth::simulate::multi::run_multi(&dataset, &result.kept, &Method::ALL, 4, 7);
    // Groups of 2, 3, 4 and 2 objects from consecutive images.
    assert_eq!((multi.groups, multi.objects), (4, 11));
    assert_eq!(multi.rows.len(), 4, "per-object and joint for LF and BB");
    for row in &multi.rows {
        let s = &row.summary;
        assert_eq!(s.count, 11);
        for (name, value) in [
            ("MedErr_R", s.med_err_r_deg.to_radians()),
            ("MedErr_t", s.med_err_t),
            ("MedErr_f", s.med_err_f),
            ("MedErr_P", s.med_err_p),
        ] {
            assert!(
                value < NOISE_FREE_TOLERANCE,
                "{:?} {}: {name} = {value}",
                row.method,
                row.mode
            );
        }
        assert_eq!((s.acc_r_pi6, s.acc_p_01), (1.0, 1.0));
    }
}

/// Objects per category of the calibration test: the first images of the calibration datasets
/// of docs/simulate.md (`--size 256x256 --seed 1`), so the test is a subset of that run.
const CALIBRATION_TEST_IMAGES: &str = "25";

/// The calibration test's margins: those of the calibration report widened for 100 objects
/// instead of 800 (the binomial standard error of an accuracy near 85% is 3.6 points there, a
/// median's about 10%).
const TEST_ACCURACY_MARGIN_POINTS: f64 = 10.0;
const TEST_MEDIAN_MARGIN_REL: f64 = 0.25;
const TEST_FIGURE6_MARGIN_POINTS: f64 = 12.0;
const TEST_STRATEGY_MARGIN: f64 = 3.0;

/// The comparisons of the calibration report (docs/simulate.md, "The pix3d preset") that hold
/// on the full calibration run, as `(experiment, method, quantity)`; the test asserts them
/// within its margins. Table 1's refined rows are Table 4's refined rows; Figure 6 is checked
/// with f held, and the joint refinement's finding, below.
const CALIBRATED: &[(&str, &str, &str)] = &[
    ("Table 1", "LF", "mean Acc_D0.5"),
    ("Table 1", "LF", "mean MedErr_R"),
    ("Table 1", "LF", "mean Acc_R(pi/6)"),
    ("Table 1", "LF", "mean MedErr_t x10"),
    ("Table 1", "LF", "mean MedErr_f x10"),
    ("Table 1", "LF", "mean MedErr_P x100"),
    ("Table 1", "LF", "mean Acc_P0.1"),
    ("Table 3", "LF", "RANSAC Acc_P0.1"),
    ("Table 3", "LF", "RANSAC - standard MedErr_P x100"),
    ("Table 3", "LF", "RANSAC - standard Acc_P0.1"),
    ("Table 3", "LF", "Cauchy Acc_P0.1"),
    ("Table 3", "LF", "Cauchy - standard MedErr_P x100"),
    ("Table 3", "LF", "Cauchy - standard Acc_P0.1"),
    ("Table 4", "LF", "initial MedErr_R"),
    ("Table 4", "LF", "initial MedErr_t x10"),
    ("Table 4", "LF", "initial MedErr_f x10"),
    ("Table 4", "LF", "initial MedErr_P x100"),
    ("Table 4", "LF", "initial Acc_P0.1"),
    ("Table 1", "BB", "mean Acc_D0.5"),
    ("Table 1", "BB", "mean MedErr_R"),
    ("Table 1", "BB", "mean Acc_R(pi/6)"),
    ("Table 1", "BB", "mean MedErr_f x10"),
    ("Table 1", "BB", "mean Acc_P0.1"),
    ("Table 3", "BB", "RANSAC Acc_P0.1"),
    ("Table 3", "BB", "RANSAC - standard MedErr_P x100"),
    ("Table 3", "BB", "RANSAC - standard Acc_P0.1"),
    ("Table 3", "BB", "Cauchy Acc_P0.1"),
    ("Table 3", "BB", "Cauchy - standard MedErr_P x100"),
    ("Table 3", "BB", "Cauchy - standard Acc_P0.1"),
    ("Table 4", "BB", "initial MedErr_R"),
    ("Table 4", "BB", "initial Acc_R(pi/6)"),
    ("Table 4", "BB", "initial MedErr_f x10"),
    ("Table 4", "BB", "initial Acc_P0.1"),
];

#[test]
fn calibration_report_reproduces_the_paper_within_its_margins() {
    use synth::simulate::AblationOptions;
    use synth::simulate::calibration::{Margin, comparisons, figure6_ordering};
    let dir = TempDir::new("calibration");
    let roots: Vec<PathBuf> = ["bed", "chair", "sofa", "table"]
        .iter()
        .map(|category| {
            let out = dir.path().join(category);
            let output = synth(&[
                "generate",
                "--category",
                category,
                "--n",
                CALIBRATION_TEST_IMAGES,
                "--size",
                "256x256",
                "--seed",
                "1",
                "--out",
                out.to_str().expect("utf-8"),
                "--quiet",
            ]);
            assert!(output.status.success(), "generate: {}", stderr(&output));
            out
        })
        .collect();
    let dataset = SimDataset::load_many(&roots).expect("datasets load");
    let preset = NoisePreset::resolve("pix3d").expect("preset");
    let options = AblationOptions {
        focal_sigmas: Vec::new(),
        noise_scales: Vec::new(),
        multi_groups: 0,
        ..AblationOptions::default()
    };
    let report =
        synth::simulate::run_focal_ablation(&dataset, &preset, &options).expect("ablation runs");
    let rows = comparisons(&report);
    assert!(
        rows.iter().all(|c| !c.stage2.is_empty()),
        "every row names its Stage 2"
    );
    for &(experiment, method, quantity) in CALIBRATED {
        let c = rows
            .iter()
            .find(|c| {
                c.experiment == experiment && c.method.name() == method && c.quantity == quantity
            })
            .unwrap_or_else(|| panic!("no comparison {experiment} {method} {quantity}"));
        let margin = match c.margin {
            Margin::Absolute(_) if quantity.contains(" - standard ") => TEST_STRATEGY_MARGIN,
            Margin::Absolute(_) => TEST_ACCURACY_MARGIN_POINTS,
            Margin::Relative(_) => TEST_MEDIAN_MARGIN_REL * c.paper.abs(),
            Margin::Improves { .. } => unreachable!("changes are not listed"),
        };
        assert!(
            c.difference().abs() <= margin,
            "{experiment} {method} {quantity} ({}): simulated {:.2}, paper {:.2}, margin {margin:.2}",
            c.stage2,
            c.simulated,
            c.paper
        );
    }
    for method in Method::ALL {
        // The finding the report states: the converged joint refinement ends where the
        // correspondences say, whatever it started from, so Figure 6's ordering needs f held.
        let e = report
            .joint_endpoints
            .iter()
            .find(|e| e.method == method)
            .expect("endpoints");
        assert!(
            e.same_end * 20 >= e.solved * 19 && e.solved > 80,
            "{}: {} of {} joint refinements end at the same solution",
            method.name(),
            e.same_end,
            e.solved
        );
        assert_eq!(figure6_ordering(&report, method, true), Some(false));
        assert_eq!(figure6_ordering(&report, method, false), Some(true));
    }
    // Figure 6 with f held: every curve near the paper's at Acc_Rt(0.1).
    for c in rows
        .iter()
        .filter(|c| c.experiment == "Figure 6" && c.stage2.contains("f held"))
    {
        assert!(
            c.difference().abs() <= TEST_FIGURE6_MARGIN_POINTS,
            "{} {} ({}): simulated {:.1}, paper {:.1}",
            c.method.name(),
            c.quantity,
            c.stage2,
            c.simulated,
            c.paper
        );
    }
}

/// `synth ablate camera` writes its report, CSV and plots, repeats its bytes for a seed and
/// refuses impossible arguments with exit status 2.
#[test]
fn camera_ablation_cli_writes_a_deterministic_report() {
    let dir = TempDir::new("ablate-camera");
    let run = |out: &Path, seed: &str| {
        let output = synth(&[
            "ablate",
            "camera",
            "--out",
            out.to_str().expect("utf-8"),
            "--seed",
            seed,
            "--objects",
            "4",
            "--points",
            "40",
            "--quiet",
        ]);
        assert!(
            output.status.success(),
            "ablate camera: {}",
            stderr(&output)
        );
        tree(out)
    };
    let (a, b, c) = (
        run(&dir.path().join("a"), "2"),
        run(&dir.path().join("b"), "2"),
        run(&dir.path().join("c"), "3"),
    );
    let names: Vec<&str> = a.iter().map(|(n, _)| n.as_str()).collect();
    for expected in [
        "report.md",
        "report.json",
        "camera.csv",
        "camera_k1_f.png",
        "camera_aspect_p.png",
        "camera_principal_point_rt.png",
    ] {
        assert!(
            names.contains(&expected),
            "{expected} missing from {names:?}"
        );
    }
    assert_eq!(a, b, "same seed: same bytes");
    assert_ne!(a, c, "another seed draws other objects");
    let report: serde_json::Value =
        serde_json::from_slice(&a.iter().find(|(n, _)| n == "report.json").expect("json").1)
            .expect("report.json parses");
    assert!(report.is_object(), "report.json is an object: {report}");
    for bad in [["--points", "3"], ["--objects", "0"], ["--noise-px", "-1"]] {
        let output = synth(&[
            "ablate",
            "camera",
            "--out",
            dir.path().join("bad").to_str().expect("utf-8"),
            bad[0],
            bad[1],
        ]);
        assert_eq!(
            output.status.code(),
            Some(2),
            "{bad:?}: {}",
            stderr(&output)
        );
        assert!(
            !dir.path().join("bad").join("report.md").exists(),
            "{bad:?} wrote a report"
        );
    }
}

/// The camera datasets' noise-free bound for LF: the location field is stored as `f32` and
/// reprojects onto its pixel centres within about 1e-5 px through the full camera
/// (docs/cameras.md), which moves a pose or focal length recovered from a 160 x 120 image by
/// under 1e-7 (4e-8 measured).
const FULL_CAMERA_NOISE_FREE_TOLERANCE: f64 = 1e-6;

/// The noise-free bound for BB: corners projected and undistorted in `f64` (3e-15 measured).
const FULL_CAMERA_BOX_CORNER_TOLERANCE: f64 = 1e-12;

/// How far apart (as a ratio) the noisy medians through a lens and through the ideal camera
/// may be on the same views and noise draws (at most 1.2 measured on 8 objects).
const LENS_MEDIAN_RATIO: f64 = 1.5;

/// The datasets through full cameras, generated once (8 chairs at 160 x 120 each): the `phone`
/// preset (standard distortion, decentred principal point), `phone` with `fy != fx` and skew,
/// `action-camera` (fisheye), and `phone` and `action-camera` with the ideal camera. A scene's
/// camera draws have a stream of their own, so the ideal twin of a preset has the same views,
/// models and focal lengths, and the same noise draws (keyed by image and instance).
struct CameraDatasets {
    _dir: TempDir,
    phone: PathBuf,
    phone_skewed: PathBuf,
    action_camera: PathBuf,
    phone_ideal: PathBuf,
    action_camera_ideal: PathBuf,
}

fn camera_datasets() -> &'static CameraDatasets {
    static DATASETS: OnceLock<CameraDatasets> = OnceLock::new();
    DATASETS.get_or_init(|| {
        let dir = TempDir::new("simulate-cameras");
        let preset = |name: &str| {
            fs::read_to_string(format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR")))
                .expect("preset")
        };
        // The ideal twin: the preset without its principal offset and lens.
        let ideal = |text: &str| {
            let lens = text.find("[camera.distortion]").expect("a lens");
            let after = lens + text[lens..].find("\n\n").expect("section end");
            let text = format!("{}{}", &text[..lens], &text[after + 2..]);
            text.lines()
                .filter(|l| !l.starts_with("principal_offset"))
                .collect::<Vec<_>>()
                .join("\n")
        };
        let phone = preset("phone");
        let skewed = phone.replace(
            "principal_offset = [-0.02, 0.02]",
            "principal_offset = [-0.02, 0.02]\naspect = [0.9, 1.1]\nskew = [-0.05, 0.05]",
        );
        assert_ne!(skewed, phone, "phone.toml has its principal offset");
        let action = preset("action-camera");
        let generate = |name: &str, scene: &str| {
            let file = dir.path().join(format!("{name}.toml"));
            fs::write(&file, scene).expect("scene");
            let out = dir.path().join(name);
            let output = synth(&[
                "generate",
                "--scene",
                file.to_str().expect("utf-8"),
                "--n",
                "8",
                "--size",
                "160x120",
                "--seed",
                "4",
                "--out",
                out.to_str().expect("utf-8"),
                "--quiet",
            ]);
            assert!(
                output.status.success(),
                "generate {name}: {}",
                stderr(&output)
            );
            out
        };
        CameraDatasets {
            phone: generate("phone", &phone),
            phone_skewed: generate("phone-skewed", &skewed),
            action_camera: generate("action-camera", &action),
            phone_ideal: generate("phone-ideal", &ideal(&phone)),
            action_camera_ideal: generate("action-camera-ideal", &ideal(&action)),
            _dir: dir,
        }
    })
}

/// Stage 2 variants for each method: the standard one from f pred, f GT and f constant, and
/// from f pred with RANSAC, the Cauchy loss, f held, and no refinement (the EPnP pose).
fn stage2_variants() -> Vec<(String, usize, SolveSettings)> {
    let mut variants = Vec::new();
    for m in Method::ALL {
        let standard = SolveSettings::standard(m);
        for focal_init in [
            FocalInit::Predicted,
            FocalInit::GroundTruth,
            FocalInit::Constant,
        ] {
            let settings = SolveSettings {
                focal_init,
                ..standard
            };
            variants.push((format!("{} {}", m.name(), focal_init.label()), 0, settings));
        }
        for (label, settings) in [
            (
                "RANSAC",
                SolveSettings {
                    ransac: true,
                    ..standard
                },
            ),
            (
                "Cauchy",
                SolveSettings {
                    loss: synth::solver::Loss::cauchy(1.0),
                    loss_name: "cauchy",
                    ..standard
                },
            ),
            (
                "f held",
                SolveSettings {
                    refine_focal: false,
                    ..standard
                },
            ),
            (
                "EPnP",
                SolveSettings {
                    refine: false,
                    ..standard
                },
            ),
        ] {
            variants.push((format!("{} {label}", m.name()), 0, settings));
        }
    }
    variants
}

/// The largest of e_R, e_t, e_Rt, e_f and e_P over a variant's objects, and the variant's
/// failures.
fn largest_error(v: &VariantResult) -> f64 {
    v.objects
        .iter()
        .map(|o| {
            let e = &o.errors;
            assert!(o.failure.is_none(), "{}: {:?}", v.variant.label, o.failure);
            [e.rotation_rad, e.translation, e.pose, e.focal, e.projection]
                .into_iter()
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

#[test]
fn noise_free_simulation_is_exact_through_full_cameras() {
    let d = camera_datasets();
    for (name, root) in [
        ("phone", &d.phone),
        ("phone with aspect and skew", &d.phone_skewed),
        ("action-camera", &d.action_camera),
    ] {
        let dataset = SimDataset::load(root).expect("loads");
        assert!(
            dataset
                .cameras
                .iter()
                .all(|c| matches!(c, synth::simulate::stage1::ImageCamera::Full(_))),
            "{name}: every image has a full camera"
        );
        let mut p = plan(vec![NoisePreset::noise_free()], stage2_variants());
        p.keep_predictions_for_images = dataset.images.len();
        let result = run_plan(&dataset, &p).expect("runs");
        for v in &result.variants {
            assert_eq!(v.objects.len(), 8);
            let largest = largest_error(v);
            eprintln!("{name} {}: largest error {largest:.1e}", v.variant.label);
            let tolerance = match v.variant.settings.method {
                Method::Lf => FULL_CAMERA_NOISE_FREE_TOLERANCE,
                Method::Bb => FULL_CAMERA_BOX_CORNER_TOLERANCE,
            };
            assert!(
                largest < tolerance,
                "{name} {}: an error is {largest}",
                v.variant.label
            );
        }
        // Multi-object groups under one full camera: per object and joint, both exact.
        let multi = synth::simulate::multi::run_multi(&dataset, &result.kept, &Method::ALL, 2, 7);
        assert_eq!((multi.groups, multi.rows.len()), (2, 4), "{name}");
        for row in &multi.rows {
            let s = &row.summary;
            for value in [
                s.med_err_r_deg.to_radians(),
                s.med_err_t,
                s.med_err_f,
                s.med_err_p,
            ] {
                assert!(
                    value < FULL_CAMERA_NOISE_FREE_TOLERANCE,
                    "{name} {:?} {}: {value}",
                    row.method,
                    row.mode
                );
            }
        }
    }
}

#[test]
fn assuming_the_pinhole_on_a_lens_fails() {
    // The location field's 2D points are the observed (distorted) pixel centres; Stage 2 run
    // through the pinhole part of the camera instead of the full one mis-solves them. The
    // fisheye moves a point by pixels at the image border, so the errors grow by orders of
    // magnitude above the exact bound.
    let d = camera_datasets();
    let mut dataset = SimDataset::load(&d.action_camera).expect("loads");
    for camera in &mut dataset.cameras {
        *camera =
            synth::simulate::stage1::ImageCamera::Pinhole(camera.model().undistorted_intrinsics());
    }
    let variants = vec![("LF".to_owned(), 0, SolveSettings::standard(Method::Lf))];
    let result =
        run_plan(&dataset, &plan(vec![NoisePreset::noise_free()], variants)).expect("runs");
    let [_, _, _, e_p] = medians(&result.variants[0]);
    let focal: Vec<f64> = result.variants[0]
        .objects
        .iter()
        .map(|o| o.errors.focal)
        .collect();
    let e_f = median(&focal).expect("objects");
    eprintln!("pinhole assumed on the fisheye: MedErr_f {e_f:.2e}, MedErr_P {e_p:.2e}");
    assert!(
        e_f > 1e3 * FULL_CAMERA_NOISE_FREE_TOLERANCE
            && e_p > 1e3 * FULL_CAMERA_NOISE_FREE_TOLERANCE,
        "the wrong camera model went unnoticed: MedErr_f {e_f}, MedErr_P {e_p}"
    );
}

#[test]
fn noisy_simulation_through_full_cameras_matches_the_ideal_camera() {
    // The same views, models and noise draws through the lens and through the ideal camera:
    // the pix3d preset's medians stay of the same order (within LENS_MEDIAN_RATIO).
    let d = camera_datasets();
    let preset = NoisePreset::resolve("pix3d").expect("preset");
    let variants: Vec<(String, usize, SolveSettings)> = Method::ALL
        .iter()
        .map(|&m| (m.name().to_owned(), 0, SolveSettings::standard(m)))
        .collect();
    for (name, lens, ideal) in [
        ("phone", &d.phone, &d.phone_ideal),
        ("action-camera", &d.action_camera, &d.action_camera_ideal),
    ] {
        let run = |root: &Path| {
            let dataset = SimDataset::load(root).expect("loads");
            let pinholes = dataset
                .cameras
                .iter()
                .filter(|c| matches!(c, synth::simulate::stage1::ImageCamera::Pinhole(_)))
                .count();
            assert_eq!(
                pinholes,
                if root == ideal { 8 } else { 0 },
                "{}",
                root.display()
            );
            run_plan(&dataset, &plan(vec![preset.clone()], variants.clone())).expect("runs")
        };
        let (with_lens, without) = (run(lens), run(ideal));
        for (a, b) in with_lens.variants.iter().zip(&without.variants) {
            let (ma, mb) = (medians(a), medians(b));
            eprintln!(
                "{name} {}: e_R, e_t, e_Rt, e_P medians {ma:.3?} (lens) against {mb:.3?} (ideal)",
                a.variant.label
            );
            for ((metric, x), y) in ["e_R", "e_t", "e_Rt", "e_P"].iter().zip(ma).zip(mb) {
                assert!(
                    x.is_finite()
                        && y.is_finite()
                        && x < LENS_MEDIAN_RATIO * y
                        && y < LENS_MEDIAN_RATIO * x,
                    "{name} {} {metric}: {x} through the lens, {y} through the ideal camera",
                    a.variant.label
                );
            }
        }
    }
}

#[test]
fn simulate_and_ablate_focal_run_on_full_cameras() {
    let d = camera_datasets();
    let dir = TempDir::new("simulate-full-camera-cli");
    let json = dir.path().join("sim.json");
    let root = d.action_camera.to_str().expect("utf-8");
    let output = synth(&[
        "simulate",
        root,
        "--noise",
        "none",
        "--method",
        "lf",
        "--json",
        json.to_str().expect("utf-8"),
    ]);
    assert!(output.status.success(), "simulate: {}", stderr(&output));
    let report: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(&json).expect("json")).expect("valid");
    assert_eq!(report["objects"].as_array().expect("objects").len(), 8);
    assert_eq!(report["table"]["rows"][0]["summary"]["acc_p_01"], 1.0);
    let out = dir.path().join("ablate");
    let output = synth(&[
        "ablate",
        "focal",
        d.phone.to_str().expect("utf-8"),
        root,
        "--out",
        out.to_str().expect("utf-8"),
        "--focal-sigmas",
        "0,0.3",
        "--noise-scales",
        "0,1",
        "--multi-groups",
        "2",
        "--no-plots",
    ]);
    assert!(output.status.success(), "ablate focal: {}", stderr(&output));
    let report: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("report.json")).expect("report.json"))
            .expect("valid");
    assert_eq!(report["multi"]["groups"], 2);
    // A camera whose lens folds over inside the image is refused with the image and reason.
    let broken = dir.path().join("broken");
    crate::util::copy_tree(&d.phone, &broken);
    let annotations = broken.join("annotations.jsonl");
    let mut lines: Vec<serde_json::Value> = fs::read_to_string(&annotations)
        .expect("annotations")
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    lines[1]["distortion"]["coefficients"][0] = serde_json::json!(-5.0);
    let text: String = lines.iter().map(|l| format!("{l}\n")).collect();
    fs::write(&annotations, text).expect("write");
    let output = synth(&[
        "simulate",
        broken.to_str().expect("utf-8"),
        "--noise",
        "none",
    ]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    let image_id = &lines[1]["image_id"];
    assert!(
        stderr(&output).contains(&format!("image {image_id}: invalid camera"))
            && stderr(&output).contains("folds over"),
        "{}",
        stderr(&output)
    );
    for table in report["main"].as_array().expect("main tables") {
        let rows = table["table"]["rows"].as_array().expect("rows");
        let acc = rows.last().expect("mean")["summary"]["acc_p_01"]
            .as_f64()
            .expect("Acc_P0.1");
        assert!(acc >= 0.5, "{}: Acc_P0.1 {acc}", table["method"]);
    }
}
