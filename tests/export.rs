//! Exports of a small dataset built here without a GPU: boxes ray-cast exactly (mask, location
//! field, depth), written with synth's own dataset encoders. The exports must agree with that
//! ground truth: COCO masks and keypoints, BOP silhouettes and units, Pix3D projections, NOCS
//! coordinates; and bad input must fail with one line naming the file, exit code 2.

use std::path::Path;

use nalgebra::{Rotation3, Vector3};
use synth::camera::{Intrinsics, Pose};
use synth::category::Category;
use synth::dataset::Dataset;
use synth::dataset::exr::{ExrCompression, encode_depth, encode_location_field};
use synth::dataset::manifest::{Conventions, MANIFEST_FORMAT_VERSION, Manifest, ModelInfo};
use synth::dataset::png::{encode_mask, encode_rgb};
use synth::dataset::{ImageAnnotation, ModelRef, ObjectAnnotation};
use synth::export::{IfExists, bop, coco, nocs, pix3d, rle::Rle};
use synth::geometry::{Box2, box_corners, project_box_corners, vector19};

use crate::util::{TempDir, stderr, synth};

const WIDTH: u32 = 64;
const HEIGHT: u32 = 48;
const OCCLUDED_BELOW: f64 = 0.5;

/// A box model: its dims and its OBJ text (8 vertices, 12 outward counter-clockwise triangles).
struct BoxModel {
    id: &'static str,
    dims: Vector3<f64>,
}

impl BoxModel {
    fn obj(&self) -> String {
        let c = box_corners(&self.dims);
        let mut s = String::new();
        for p in &c {
            s.push_str(&format!("v {} {} {}\n", p.x, p.y, p.z));
        }
        // Faces by corner bits (1-based): -x, +x, -y, +y, -z, +z, each as two triangles.
        for f in [
            [0, 4, 6, 2],
            [1, 3, 7, 5],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 2, 3, 1],
            [4, 5, 7, 6],
        ] {
            let [a, b, c2, d] = f.map(|i| i + 1);
            s.push_str(&format!("f {a} {b} {c2}\nf {a} {c2} {d}\n"));
        }
        s
    }
}

/// Where a ray from the camera centre through pixel `(u, v)` first hits a box:
/// `(ray parameter = camera z, point in object coordinates)`.
fn ray_box(
    k: &Intrinsics,
    pose: &Pose,
    dims: &Vector3<f64>,
    u: f64,
    v: f64,
) -> Option<(f64, Vector3<f64>)> {
    let r = Vector3::new((u - k.cx) / k.f_px, (v - k.cy) / k.f_px, 1.0);
    let inverse = pose.rotation.inverse();
    let origin = inverse * (-pose.translation);
    let dir = inverse * r;
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for a in 0..3 {
        let half = dims[a] / 2.0;
        if dir[a].abs() < 1e-15 {
            if origin[a].abs() > half {
                return None;
            }
            continue;
        }
        let (mut near, mut far) = ((-half - origin[a]) / dir[a], (half - origin[a]) / dir[a]);
        if near > far {
            std::mem::swap(&mut near, &mut far);
        }
        t0 = t0.max(near);
        t1 = t1.min(far);
    }
    (t0 <= t1 && t0 > 0.0).then(|| (t0, origin + dir * t0))
}

struct Placed {
    model: usize,
    pose: Pose,
}

/// Writes a dataset of `scenes` (each a list of placed boxes) into `root`.
fn write_dataset(root: &Path, models: &[BoxModel], scenes: &[(f64, Vec<Placed>)]) {
    for dir in ["rgb", "lf", "mask", "depth", "models"] {
        std::fs::create_dir_all(root.join(dir)).expect("mkdir");
    }
    let mut lines = String::new();
    for (image_id, (f_px, objects)) in scenes.iter().enumerate() {
        let k = Intrinsics::centred(*f_px, WIDTH, HEIGHT);
        let n = (WIDTH * HEIGHT) as usize;
        let (mut ids, mut lf, mut depth, mut rgb) = (
            vec![0u32; n],
            vec![[0f32; 3]; n],
            vec![0f32; n],
            vec![40u8; 3 * n],
        );
        let mut alone = vec![0u64; objects.len()];
        for y in 0..HEIGHT {
            for x in 0..WIDTH {
                let i = (y * WIDTH + x) as usize;
                let (u, v) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
                let mut best: Option<(f64, usize, Vector3<f64>)> = None;
                for (o, placed) in objects.iter().enumerate() {
                    if let Some((z, p)) =
                        ray_box(&k, &placed.pose, &models[placed.model].dims, u, v)
                    {
                        alone[o] += 1;
                        if best.is_none_or(|b| z < b.0) {
                            best = Some((z, o, p));
                        }
                    }
                }
                if let Some((z, o, p)) = best {
                    ids[i] = o as u32 + 1;
                    lf[i] = [p.x as f32, p.y as f32, p.z as f32];
                    depth[i] = z as f32;
                    rgb[3 * i..3 * i + 3].copy_from_slice(&[200, 120 + 40 * o as u8, 60]);
                }
            }
        }
        let name = format!("{image_id:06}");
        let write =
            |rel: String, bytes: Vec<u8>| std::fs::write(root.join(rel), bytes).expect("write");
        write(
            format!("rgb/{name}.png"),
            encode_rgb(WIDTH, HEIGHT, &rgb).expect("png"),
        );
        write(
            format!("mask/{name}.png"),
            encode_mask(WIDTH, HEIGHT, &ids).expect("png"),
        );
        write(
            format!("lf/{name}.exr"),
            encode_location_field(WIDTH, HEIGHT, &lf, ExrCompression::Rle).expect("exr"),
        );
        write(
            format!("depth/{name}.exr"),
            encode_depth(WIDTH, HEIGHT, depth, ExrCompression::Rle).expect("exr"),
        );
        let annotations: Vec<ObjectAnnotation> = objects
            .iter()
            .enumerate()
            .map(|(o, placed)| {
                let model = &models[placed.model];
                let corners_2d =
                    project_box_corners(&k, &placed.pose, &model.dims).expect("in front");
                let visible =
                    Box2::from_points((0..n).filter(|&i| ids[i] == o as u32 + 1).flat_map(|i| {
                        let (x, y) = ((i as u32 % WIDTH) as f64, (i as u32 / WIDTH) as f64);
                        [[x, y], [x + 1.0, y + 1.0]]
                    }));
                let amodal = Box2::from_points(corners_2d).expect("8 corners");
                let px_count_visib = ids.iter().filter(|&&id| id == o as u32 + 1).count() as u64;
                let visib_fract = px_count_visib as f64 / alone[o].max(1) as f64;
                ObjectAnnotation {
                    instance_id: o as u32 + 1,
                    category: Category::Chair,
                    model: ModelRef {
                        id: model.id.into(),
                        source: "procedural".into(),
                    },
                    rotation: placed.pose.rotation_rows(),
                    t: placed.pose.translation.into(),
                    dims: model.dims.into(),
                    box_corners_3d: box_corners(&model.dims).map(|c| c.into()),
                    box_corners_2d: corners_2d,
                    vector19: vector19(&corners_2d, &model.dims).to_vec(),
                    bbox_visible: visible,
                    bbox_amodal: amodal,
                    px_count_all: alone[o],
                    px_count_visib,
                    visib_fract,
                    truncated: !amodal.is_inside_image(WIDTH, HEIGHT),
                    occluded: visib_fract < OCCLUDED_BELOW,
                    albedo_scale: None,
                }
            })
            .collect();
        let record = ImageAnnotation {
            image_id: image_id as u64,
            rgb: format!("rgb/{name}.png"),
            lf: format!("lf/{name}.exr"),
            mask: format!("mask/{name}.png"),
            depth: format!("depth/{name}.exr"),
            width: WIDTH,
            height: HEIGHT,
            f_px: *f_px,
            f_mm: k.f_mm(),
            k: k.k_rows(),
            distortion: None,
            seed: image_id as u64,
            objects: annotations,
            distractors: Vec::new(),
            randomisation: None,
            environment: None,
        };
        lines.push_str(&serde_json::to_string(&record).expect("json"));
        lines.push('\n');
    }
    std::fs::write(root.join("annotations.jsonl"), lines).expect("write");
    for m in models {
        std::fs::write(root.join(format!("models/{}.obj", m.id)), m.obj()).expect("write");
    }
    let manifest = Manifest {
        generator: "synth tests".into(),
        synth_version: env!("CARGO_PKG_VERSION").into(),
        format_version: MANIFEST_FORMAT_VERSION,
        complete: true,
        seed: 7,
        draw_key: None,
        n: scenes.len() as u64,
        shard: None,
        adapter: "ray casting".into(),
        exr_compression: ExrCompression::Rle,
        lf_precision: Default::default(),
        lf_crop: false,
        scene: serde_json::Value::Null,
        conventions: Conventions::current(OCCLUDED_BELOW),
        models: models
            .iter()
            .enumerate()
            .map(|(pool_index, m)| ModelInfo {
                pool_index: pool_index as u64,
                id: m.id.into(),
                source: "procedural".into(),
                category: Category::Chair,
                variant: "box".into(),
                triangles: 12,
                dims: m.dims.into(),
                file: format!("models/{}.obj", m.id),
                scale: None,
                scale_source: None,
                textures: Vec::new(),
            })
            .collect(),
        library: None,
        backgrounds: None,
        environments: None,
        distractor_files: None,
        webdataset: None,
    };
    std::fs::write(
        root.join("manifest.json"),
        serde_json::to_vec(&manifest).expect("json"),
    )
    .expect("write");
}

fn pose(yaw: f64, pitch: f64, t: [f64; 3]) -> Pose {
    // Seen from the front and a little above: a front view R0 = diag(1, -1, -1), then turns.
    let front = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_diagonal(&Vector3::new(
        1.0, -1.0, -1.0,
    )));
    let r = Rotation3::from_axis_angle(&Vector3::x_axis(), pitch)
        * front
        * Rotation3::from_axis_angle(&Vector3::y_axis(), yaw);
    Pose::new(r, Vector3::from(t))
}

/// Three images: one box; a box truncated by the left edge; two boxes, one hiding part of the
/// other.
pub(crate) fn box_dataset(dir: &TempDir) -> Dataset {
    let models = [
        BoxModel {
            id: "box-a",
            dims: Vector3::new(0.6, 0.9, 0.5),
        },
        BoxModel {
            id: "box-b",
            dims: Vector3::new(0.4, 0.4, 0.8),
        },
    ];
    let scenes = vec![
        (
            60.0,
            vec![Placed {
                model: 0,
                pose: pose(0.6, 0.3, [0.05, 0.0, 3.0]),
            }],
        ),
        (
            80.0,
            vec![Placed {
                model: 1,
                pose: pose(-0.4, 0.2, [-1.3, 0.1, 3.5]),
            }],
        ),
        (
            70.0,
            vec![
                Placed {
                    model: 0,
                    pose: pose(0.3, 0.25, [0.0, 0.0, 4.0]),
                },
                Placed {
                    model: 1,
                    pose: pose(1.1, 0.1, [0.3, 0.2, 2.5]),
                },
            ],
        ),
    ];
    write_dataset(dir.path(), &models, &scenes);
    Dataset::open(dir.path()).expect("open the fixture")
}

#[test]
fn coco_masks_boxes_and_keypoints_match_the_dataset() {
    let dir = TempDir::new("export-coco");
    let ds = box_dataset(&dir);
    let out = dir.path().join("coco.json");
    let summary = coco::export(&ds, &out, IfExists::Refuse).expect("export");
    assert_eq!((summary.images, summary.annotations), (3, 4));
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out).expect("read")).expect("json");
    let categories = json["categories"].as_array().expect("list");
    assert_eq!(categories.len(), 1);
    assert_eq!(categories[0]["id"], 1);
    assert_eq!(
        categories[0]["skeleton"].as_array().expect("list").len(),
        12
    );
    for a in json["annotations"].as_array().expect("list") {
        let image = &ds.images()[a["image_id"].as_u64().expect("id") as usize];
        let object = image
            .objects
            .iter()
            .find(|o| u64::from(o.instance_id) == a["instance_id"].as_u64().expect("id"))
            .expect("object");
        let mask = ds.mask(image).expect("mask");
        let rle = Rle::from_compressed_string(
            HEIGHT,
            WIDTH,
            a["segmentation"]["counts"].as_str().expect("string"),
        )
        .expect("valid RLE");
        assert_eq!(rle.to_row_major(), mask.select(object.instance_id));
        assert_eq!(a["area"].as_u64(), Some(object.px_count_visib));
        let b = object.bbox_visible.expect("visible");
        let bbox: Vec<f64> = serde_json::from_value(a["bbox"].clone()).expect("bbox");
        assert_eq!(bbox, vec![b.x_min, b.y_min, b.width(), b.height()]);
        let kp: Vec<f64> = serde_json::from_value(a["keypoints"].clone()).expect("keypoints");
        for (k, corner) in object.box_corners_2d.iter().enumerate() {
            if kp[3 * k + 2] > 0.0 {
                assert!((kp[3 * k] + 0.5 - corner[0]).abs() < 1e-9);
                assert!((kp[3 * k + 1] + 0.5 - corner[1]).abs() < 1e-9);
            } else {
                assert!(
                    corner[0] < 0.0
                        || corner[1] < 0.0
                        || corner[0] >= f64::from(WIDTH)
                        || corner[1] >= f64::from(HEIGHT)
                );
            }
        }
    }
    // The truncated box has corners left of the image: unlabelled.
    let truncated = &json["annotations"][1];
    assert!(truncated["num_keypoints"].as_u64().expect("n") < 8);
}

#[test]
fn bop_silhouettes_units_and_boxes_follow_the_rules() {
    let dir = TempDir::new("export-bop");
    let ds = box_dataset(&dir);
    let out = dir.path().join("bop");
    let summary = bop::export(&ds, &out, IfExists::Refuse).expect("export");
    assert_eq!(
        (
            summary.scenes,
            summary.images,
            summary.poses,
            summary.models
        ),
        (1, 3, 4, 2)
    );
    let scene = out.join("train/000000");
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(p).expect("read")).expect("json")
    };
    let gt = read(&scene.join("scene_gt.json"));
    let info = read(&scene.join("scene_gt_info.json"));
    let cams = read(&scene.join("scene_camera.json"));
    for image in ds.images() {
        let key = image.image_id.to_string();
        let scale = cams[&key]["depth_scale"].as_f64().expect("scale");
        let depth_png =
            image::open(scene.join(format!("depth/{:06}.png", image.image_id))).expect("png");
        let depth_png = depth_png.as_luma16().expect("16-bit grey").clone();
        let depth = ds.depth(image).expect("depth");
        for (i, p) in depth_png.pixels().enumerate() {
            let mm = f64::from(p.0[0]) * scale;
            assert!(
                (mm - f64::from(depth[i]) * 1000.0).abs() <= scale / 2.0 + 1e-6,
                "depth at {i}: {mm} mm, {} m",
                depth[i]
            );
        }
        for (gt_id, object) in image.objects.iter().enumerate() {
            let g = &gt[&key][gt_id];
            let t: Vec<f64> = serde_json::from_value(g["cam_t_m2c"].clone()).expect("t");
            assert!((t[2] - object.t[2] * 1000.0).abs() < 1e-9, "mm");
            let e = &info[&key][gt_id];
            // The ray-cast counts are exact: the silhouette rasteriser must agree to the pixel
            // (or nearly: ties on exact edges) inside the image.
            let mask_png =
                image::open(scene.join(format!("mask/{:06}_{gt_id:06}.png", image.image_id)))
                    .expect("mask");
            let silhouette: Vec<bool> = mask_png
                .to_luma8()
                .pixels()
                .map(|p| p.0[0] == 255)
                .collect();
            let visib_png =
                image::open(scene.join(format!("mask_visib/{:06}_{gt_id:06}.png", image.image_id)))
                    .expect("mask");
            let visible: Vec<bool> = visib_png
                .to_luma8()
                .pixels()
                .map(|p| p.0[0] == 255)
                .collect();
            assert_eq!(
                visible,
                ds.mask(image).expect("mask").select(object.instance_id)
            );
            assert!(
                silhouette.iter().zip(&visible).all(|(&s, &v)| s || !v),
                "mask contains mask_visib"
            );
            let inside = silhouette.iter().filter(|&&s| s).count() as i64;
            assert!(
                (inside - object.px_count_all as i64).abs() <= 2,
                "{inside} vs {}",
                object.px_count_all
            );
            assert_eq!(e["px_count_visib"].as_u64(), Some(object.px_count_visib));
            let all = e["px_count_all"].as_u64().expect("count");
            if object.truncated {
                assert!(
                    all > object.px_count_all + 10,
                    "counts past the image edge: {all}"
                );
            } else {
                assert!((all as i64 - inside).abs() == 0);
            }
            // bbox_visib: pixel indices, w = max - min.
            let b = object.bbox_visible.expect("visible");
            let bv: Vec<i64> = serde_json::from_value(e["bbox_visib"].clone()).expect("box");
            assert_eq!(
                bv,
                vec![
                    b.x_min as i64,
                    b.y_min as i64,
                    (b.width() - 1.0) as i64,
                    (b.height() - 1.0) as i64
                ]
            );
        }
    }
    let models_info = read(&out.join("models/models_info.json"));
    let a = &models_info["1"];
    let diagonal = (0.6f64.powi(2) + 0.9f64.powi(2) + 0.5f64.powi(2)).sqrt() * 1000.0;
    assert!((a["diameter"].as_f64().expect("d") - diagonal).abs() < 1e-3);
    assert!((a["size_y"].as_f64().expect("y") - 900.0).abs() < 1e-3);
    assert!((a["min_x"].as_f64().expect("x") + 300.0).abs() < 1e-3);
    assert_eq!(read(&out.join("obj_ids.json"))["2"]["model"], "box-b");
}

#[test]
fn pix3d_models_project_onto_the_masks() {
    let dir = TempDir::new("export-pix3d");
    let ds = box_dataset(&dir);
    let out = dir.path().join("pix3d.json");
    let summary = pix3d::export(&ds, &out, IfExists::Refuse).expect("export");
    assert_eq!((summary.entries, summary.models), (4, 2));
    let entries: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(&out).expect("read")).expect("json");
    for e in &entries {
        let model =
            synth::mesh::obj::read_obj(&dir.path().join(e["model"].as_str().expect("path")), None)
                .expect("obj")
                .mesh;
        let r: [[f64; 3]; 3] = serde_json::from_value(e["rot_mat"].clone()).expect("R");
        let t: [f64; 3] = serde_json::from_value(e["trans_mat"].clone()).expect("t");
        let f = e["focal_length"].as_f64().expect("f") * f64::from(WIDTH) / 32.0;
        // Mesh R-CNN's formula, Pix3D camera (+x left, +y up).
        let projected: Vec<Option<[f64; 2]>> = model
            .positions
            .iter()
            .map(|p| {
                let p = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                let c: Vec<f64> = (0..3)
                    .map(|i| r[i][0] * p.x + r[i][1] * p.y + r[i][2] * p.z + t[i])
                    .collect();
                Some([
                    -f * c[0] / c[2] + f64::from(WIDTH) / 2.0,
                    -f * c[1] / c[2] + f64::from(HEIGHT) / 2.0,
                ])
            })
            .collect();
        let silhouette = synth::export::raster::rasterise_silhouette(
            &projected,
            &model.triangles,
            synth::export::raster::PixelWindow::image(WIDTH, HEIGHT),
        );
        let mask = image::open(dir.path().join(e["mask"].as_str().expect("path")))
            .expect("mask")
            .to_luma8();
        let visible: Vec<bool> = mask.pixels().map(|p| p.0[0] == 255).collect();
        let inter = silhouette
            .iter()
            .zip(&visible)
            .filter(|&(&a, &b)| a && b)
            .count() as f64;
        let union = silhouette
            .iter()
            .zip(&visible)
            .filter(|&(&a, &b)| a || b)
            .count() as f64;
        if !e["occluded"].as_bool().expect("bool") && e["category"] == "chair" {
            let image_id: usize = e["img"].as_str().expect("img")[4..10].parse().expect("id");
            let occluders = ds.images()[image_id].objects.len() > 1;
            if !occluders {
                assert!(inter / union > 0.98, "IoU {}", inter / union);
            } else {
                assert!(
                    inter / visible.iter().filter(|&&v| v).count() as f64 > 0.98,
                    "visible part inside the silhouette"
                );
            }
        }
    }
}

#[test]
fn nocs_coordinates_decode_to_the_location_field() {
    let dir = TempDir::new("export-nocs");
    let ds = box_dataset(&dir);
    let out = dir.path().join("nocs");
    nocs::export(&ds, &out, IfExists::Refuse).expect("export");
    let image = &ds.images()[2];
    let coord = image::open(out.join("train/00000/0002_coord.png"))
        .expect("png")
        .to_rgb8();
    let mask = image::open(out.join("train/00000/0002_mask.png"))
        .expect("png")
        .to_luma8();
    let lf = ds.location_field(image).expect("lf");
    let ids = ds.mask(image).expect("mask");
    for (i, (c, m)) in coord.pixels().zip(mask.pixels()).enumerate() {
        let id = ids.ids[i];
        if id == 0 {
            assert_eq!(m.0[0], 255);
            continue;
        }
        assert_eq!(u32::from(m.0[0]), id);
        let dims = Vector3::from(image.objects[id as usize - 1].dims);
        // NOCS's loader: value / 255, then z = 1 - z; back to metres with the box diagonal.
        let loaded = [
            f64::from(c.0[0]) / 255.0,
            f64::from(c.0[1]) / 255.0,
            1.0 - f64::from(c.0[2]) / 255.0,
        ];
        for k in 0..3 {
            let metres = (loaded[k] - 0.5) * dims.norm();
            assert!((metres - f64::from(lf[i][k])).abs() <= 0.5 / 255.0 * dims.norm() + 1e-6);
        }
    }
    let meta = std::fs::read_to_string(out.join("train/00000/0002_meta.txt")).expect("meta");
    assert_eq!(meta, "1 1 chair box-a\n2 1 chair box-b\n");
}

#[test]
fn preview_draws_a_sheet() {
    let dir = TempDir::new("export-preview");
    box_dataset(&dir);
    let out = dir.path().join("sheet.png");
    let output = synth(&[
        "preview",
        dir.path().to_str().expect("utf-8"),
        "--n",
        "3",
        "--out",
        out.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let sheet = image::open(&out).expect("png").to_rgb8();
    assert!(sheet.width() > 2 * WIDTH && sheet.height() > HEIGHT);
    // The x edges of the projected box are drawn in red somewhere.
    assert!(sheet.pixels().any(|p| p.0 == [240, 60, 60]));
    // Each tile's caption (image id, f_mm) puts light ink in the strip under its panels (the
    // sheet's gap is 4 px; panels are the images' size), and different images read differently.
    let strip = |tile: u32| -> Vec<u8> {
        let x0 = 4 + tile * (2 * WIDTH + 2 + 4);
        (4 + HEIGHT..4 + HEIGHT + 16)
            .flat_map(|y| (x0..x0 + 2 * WIDTH).map(move |x| (x, y)))
            .map(|(x, y)| sheet.get_pixel(x, y).0[0])
            .collect()
    };
    for tile in 0..2 {
        let lit = strip(tile).iter().filter(|&&v| v > 150).count();
        assert!(lit > 30, "tile {tile}: {lit} caption pixels");
    }
    assert_ne!(strip(0), strip(1));
}

#[test]
fn bad_datasets_fail_with_one_line_naming_the_file() {
    let dir = TempDir::new("export-bad");
    let missing = dir.path().join("nothing-here");
    let output = synth(&["export", "coco", missing.to_str().expect("utf-8")]);
    assert_eq!(output.status.code(), Some(2));
    let message = stderr(&output);
    assert_eq!(message.trim_end().lines().count(), 1, "{message}");
    assert!(message.contains("manifest.json"), "{message}");

    box_dataset(&dir);
    let annotations = dir.path().join("annotations.jsonl");
    let mut text = std::fs::read_to_string(&annotations).expect("read");
    text.push_str("{\"image_id\": 3, \"rgb\": \n");
    std::fs::write(&annotations, text).expect("write");
    for format in ["coco", "pix3d", "bop", "nocs"] {
        let output = synth(&["export", format, dir.path().to_str().expect("utf-8")]);
        assert_eq!(output.status.code(), Some(2), "{format}");
        let message = stderr(&output);
        assert_eq!(message.trim_end().lines().count(), 1, "{message}");
        assert!(message.contains("annotations.jsonl:4"), "{message}");
    }
    let output = synth(&["preview", dir.path().to_str().expect("utf-8")]);
    assert_eq!(output.status.code(), Some(2));
}

/// Rewrites one field of image `image_id`'s annotation line.
fn set_field(root: &Path, image_id: u64, field: &str, value: &str) {
    let path = root.join("annotations.jsonl");
    let text = std::fs::read_to_string(&path).expect("read");
    let lines: Vec<String> = text
        .lines()
        .map(|line| {
            let mut v: serde_json::Value = serde_json::from_str(line).expect("record");
            if v["image_id"].as_u64() == Some(image_id) {
                v[field] = serde_json::Value::from(value);
            }
            v.to_string()
        })
        .collect();
    std::fs::write(&path, lines.join("\n") + "\n").expect("write");
}

#[cfg(unix)]
#[test]
fn paths_leaving_the_dataset_fail_naming_the_line_and_nothing_is_copied() {
    let outside = TempDir::new("export-outside-secret");
    let secret = outside.path().join("secret.png");
    std::fs::write(&secret, b"not for export").expect("write");
    let cases: Vec<(&str, String, &str)> = vec![
        ("rgb", "../../../../etc/passwd".to_owned(), "contains '..'"),
        ("rgb", "/etc/passwd".to_owned(), "is absolute"),
        (
            "mask",
            "mask/link.png".to_owned(),
            "outside the dataset root",
        ),
    ];
    for (field, value, reason) in cases {
        let dir = TempDir::new("export-escape");
        box_dataset(&dir);
        std::os::unix::fs::symlink(&secret, dir.path().join("mask/link.png")).expect("symlink");
        set_field(dir.path(), 1, field, &value);
        let out = dir.path().join("bop-out");
        let output = synth(&[
            "export",
            "bop",
            dir.path().to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        assert_eq!(output.status.code(), Some(2), "{field} = {value}");
        let message = stderr(&output);
        assert_eq!(message.trim_end().lines().count(), 1, "{message}");
        assert!(
            message.contains(&format!("annotations.jsonl:2: {field}:")) && message.contains(reason),
            "{message}"
        );
        assert!(!out.exists(), "{field} = {value}: an export was written");
        // Nothing the dataset did not hold before was written into it.
        let names: Vec<String> = std::fs::read_dir(dir.path())
            .expect("read dir")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        assert!(
            names.iter().all(|n| [
                "rgb",
                "lf",
                "mask",
                "depth",
                "models",
                "annotations.jsonl",
                "manifest.json"
            ]
            .contains(&n.as_str())),
            "{names:?}"
        );
    }
}

#[cfg(unix)]
#[test]
fn an_rgb_that_is_a_fifo_or_of_the_wrong_size_fails_the_copy() {
    for damage in ["fifo", "size"] {
        let dir = TempDir::new("export-rgb-damage");
        box_dataset(&dir);
        let rgb = dir.path().join("rgb/000001.png");
        std::fs::remove_file(&rgb).expect("remove");
        let expected = if damage == "fifo" {
            let status = std::process::Command::new("mkfifo")
                .arg(&rgb)
                .status()
                .expect("mkfifo");
            assert!(status.success());
            "not a regular file"
        } else {
            image::RgbImage::new(WIDTH / 2, HEIGHT)
                .save(&rgb)
                .expect("write");
            "but annotations.jsonl says"
        };
        let out = dir.path().join("bop-out");
        let output = synth(&[
            "export",
            "bop",
            dir.path().to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        assert_eq!(output.status.code(), Some(2), "{damage}");
        let message = stderr(&output);
        assert!(
            message.contains("rgb/000001.png") && message.contains(expected),
            "{damage}: {message}"
        );
        assert!(!out.exists(), "{damage}: an export was written");
    }
}
