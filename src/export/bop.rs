//! BOP (bop_toolkit `docs/bop_datasets_format.md`, `bop_toolkit_lib/inout.py`): scenes of
//! `rgb/`, `depth/`, `mask/`, `mask_visib/` and the three scene JSON files, `models/` as PLY in
//! millimetres with `models_info.json`, and `camera.json`.
//!
//! Layout: `<out>/train/{scene:06}/` with [`IMAGES_PER_SCENE`] images per scene; `im_id` is the
//! dataset's `image_id` (so `scene_id = image_id / 1000`), `gt_id` the object's position in the
//! image's object list. Object ids are 1-based over the used models sorted by model id;
//! `obj_ids.json` maps them back. Integer keys are JSON strings; lengths are millimetres.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Vector3;
use serde::{Serialize, Serializer, ser::SerializeMap as _};

use super::raster::{PixelWindow, project_vertices, rasterise_silhouette, ray_cast_silhouette};
use super::{ExportError, IfExists, MM_PER_M};
use crate::category::Category;
use crate::dataset::{Dataset, DatasetModel, outputs};
use crate::mesh::Mesh;

/// Default output folder, inside the dataset root.
pub const DEFAULT_FOLDER: &str = outputs::BOP_FOLDER;
/// The split folder the scenes go in.
pub const SPLIT: &str = "train";
/// Images per scene folder, as in BOP's PBR training sets.
pub const IMAGES_PER_SCENE: u64 = 1000;
/// The depth scales tried, smallest first: `depth_png * depth_scale` = mm. 0.1 is what BOP's
/// PBR sets use (0.1 mm steps up to 6.5 m); farther scenes take the next that fits.
pub const DEPTH_SCALES: [f64; 3] = [0.1, 1.0, 10.0];
/// BOP's box of nothing: `[-1, -1, -1, -1]`.
pub const NO_BOX: [i64; 4] = [-1, -1, -1, -1];

/// A map with integer keys written as JSON strings, in increasing key order.
#[derive(Clone, Debug)]
pub struct IntKeyed<T>(pub BTreeMap<u64, T>);

impl<T> Default for IntKeyed<T> {
    fn default() -> Self {
        Self(BTreeMap::new())
    }
}

impl<T: Serialize> Serialize for IntKeyed<T> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            map.serialize_entry(&k.to_string(), v)?;
        }
        map.end()
    }
}

/// `scene_camera.json` entry.
#[derive(Clone, Debug, Serialize)]
#[allow(non_snake_case)]
pub struct SceneCamera {
    /// `K`, 9 floats row-major.
    pub cam_K: [f64; 9],
    /// `depth_png * depth_scale` = mm.
    pub depth_scale: f64,
    /// synth's extra key: the lens distortion `{model, coefficients}` (OpenCV conventions),
    /// which BOP's format has no field for; absent without distortion.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distortion: Option<crate::camera::Distortion>,
}

/// `scene_gt.json` entry.
#[derive(Clone, Debug, Serialize)]
#[allow(non_snake_case)]
pub struct SceneGt {
    /// `R`, model to camera, 9 floats row-major.
    pub cam_R_m2c: [f64; 9],
    /// `t` in mm.
    pub cam_t_m2c: [f64; 3],
    /// Object id (1-based, per model).
    pub obj_id: u32,
}

/// `scene_gt_info.json` entry.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneGtInfo {
    /// `[x, y, w, h]` of the whole silhouette (also past the image), pixel indices, `w = max - min`.
    pub bbox_obj: [i64; 4],
    /// `[x, y, w, h]` of the visible mask.
    pub bbox_visib: [i64; 4],
    /// Silhouette pixels on the 3x canvas around the image.
    pub px_count_all: u64,
    /// Silhouette pixels inside the image with a depth value.
    pub px_count_valid: u64,
    /// Visible pixels.
    pub px_count_visib: u64,
    /// `px_count_visib / px_count_all`, 0 when nothing is visible.
    pub visib_fract: f64,
}

/// `models_info.json` entry (mm).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelsInfoEntry {
    /// Largest distance between two vertices.
    pub diameter: f64,
    /// Smallest x.
    pub min_x: f64,
    /// Smallest y.
    pub min_y: f64,
    /// Smallest z.
    pub min_z: f64,
    /// Extent along x.
    pub size_x: f64,
    /// Extent along y.
    pub size_y: f64,
    /// Extent along z.
    pub size_z: f64,
}

/// An entry of `obj_ids.json`: which synth model an object id is.
#[derive(Clone, Debug, Serialize)]
pub struct ObjIdEntry {
    /// The model id in the manifest.
    pub model: String,
    /// Its category.
    pub category: Category,
}

/// `camera.json`.
#[derive(Clone, Debug, Serialize)]
pub struct CameraFile {
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// Depth scale of the first image.
    pub depth_scale: f64,
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Height.
    pub height: u32,
    /// Width.
    pub width: u32,
}

/// BOP's `calc_2d_bbox` of pixel indices: `[x_min, y_min, x_max - x_min, y_max - y_min]`.
pub fn bbox_of_pixels(pixels: impl IntoIterator<Item = (i64, i64)>) -> [i64; 4] {
    let mut it = pixels.into_iter();
    let Some((x, y)) = it.next() else {
        return NO_BOX;
    };
    let (mut x0, mut y0, mut x1, mut y1) = (x, y, x, y);
    for (x, y) in it {
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    [x0, y0, x1 - x0, y1 - y0]
}

/// The pixels set in a row-major buffer of `window`, in image coordinates.
fn set_pixels(window: PixelWindow, mask: &[bool]) -> impl Iterator<Item = (i64, i64)> + '_ {
    let w = window.width as usize;
    mask.iter()
        .enumerate()
        .filter(|(_, m)| **m)
        .map(move |(i, _)| (window.x0 + (i % w) as i64, window.y0 + (i / w) as i64))
}

/// The smallest of [`DEPTH_SCALES`] that stores `max_depth_mm` in 16 bits; `None` if none does.
pub fn depth_scale_for(max_depth_mm: f64) -> Option<f64> {
    DEPTH_SCALES
        .into_iter()
        .find(|&s| (max_depth_mm / s).round() <= f64::from(u16::MAX))
}

/// The largest distance between two of the points: exact, with candidates pruned by a lower
/// bound so that only points near the hull's far side are compared pairwise.
pub fn diameter(points: &[Vector3<f64>]) -> f64 {
    let Some(first) = points.first() else {
        return 0.0;
    };
    // Lower bound: a double sweep (farthest from a point, then farthest from that).
    let farthest = |from: &Vector3<f64>| {
        points
            .iter()
            .map(|p| ((p - from).norm(), p))
            .fold((0.0, first), |a, b| if b.0 > a.0 { b } else { a })
    };
    let (_, a) = farthest(first);
    let (lower, _) = farthest(a);
    let centre = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let radius = points
        .iter()
        .map(|p| (p - centre).norm())
        .fold(0.0, f64::max);
    // |p - q| <= |p - c| + radius: only points with |p - c| >= lower - radius can be an end of a
    // pair longer than the lower bound.
    let candidates: Vec<&Vector3<f64>> = points
        .iter()
        .filter(|p| (*p - centre).norm() >= lower - radius)
        .collect();
    let mut best = lower;
    for (i, p) in candidates.iter().enumerate() {
        for q in &candidates[i + 1..] {
            best = best.max((*p - *q).norm());
        }
    }
    best
}

/// The `models_info.json` entry of a mesh given in millimetres.
pub fn model_info(mesh_mm: &Mesh) -> ModelsInfoEntry {
    let points: Vec<Vector3<f64>> = mesh_mm
        .positions
        .iter()
        .map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect();
    let (min, max) = mesh_mm.aabb();
    let size = max - min;
    ModelsInfoEntry {
        diameter: diameter(&points),
        min_x: min.x,
        min_y: min.y,
        min_z: min.z,
        size_x: size.x,
        size_y: size.y,
        size_z: size.z,
    }
}

/// A mesh scaled from metres to millimetres.
pub fn mesh_in_mm(mesh: &Mesh) -> Mesh {
    let scale = MM_PER_M as f32;
    Mesh {
        positions: mesh
            .positions
            .iter()
            .map(|p| [p[0] * scale, p[1] * scale, p[2] * scale])
            .collect(),
        ..mesh.clone()
    }
}

/// What an export wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BopSummary {
    /// Scene folders.
    pub scenes: usize,
    /// Images.
    pub images: usize,
    /// Ground-truth poses.
    pub poses: usize,
    /// Object models.
    pub models: usize,
}

#[derive(Default)]
struct Scene {
    camera: IntKeyed<SceneCamera>,
    gt: IntKeyed<Vec<SceneGt>>,
    gt_info: IntKeyed<Vec<SceneGtInfo>>,
}

/// Exports a dataset into a BOP dataset folder `out`, built aside and renamed into place at the
/// end; an existing `out` is replaced only with [`IfExists::Replace`] and if synth wrote it.
pub fn export(
    dataset: &Dataset,
    out: &Path,
    if_exists: IfExists,
) -> Result<BopSummary, ExportError> {
    let staged = super::stage_folder(dataset.root(), out, "bop", if_exists)?;
    // Every file goes into the staged folder, which becomes `out` at the end.
    let out = staged.path();
    let models = dataset.models()?;
    let mut obj_ids: BTreeMap<String, u32> = BTreeMap::new();
    let mut info = IntKeyed::default();
    let mut id_entries = IntKeyed::default();
    for (index, (id, DatasetModel { info: model, mesh })) in models.iter().enumerate() {
        let obj_id = index as u32 + 1;
        obj_ids.insert(id.clone(), obj_id);
        let mm = mesh_in_mm(mesh);
        let ply = super::ply::encode_ply(
            &mm.positions,
            &mm.normals,
            &mm.triangles,
            &format!("synth model {id}, object frame, millimetres"),
        );
        super::write_file(&out.join(format!("models/obj_{obj_id:06}.ply")), &ply)?;
        info.0.insert(u64::from(obj_id), model_info(&mm));
        id_entries.0.insert(
            u64::from(obj_id),
            ObjIdEntry {
                model: id.clone(),
                category: model.category,
            },
        );
    }
    super::write_json(&out.join("models/models_info.json"), &info)?;
    super::write_json(&out.join("obj_ids.json"), &id_entries)?;

    let mut scenes: BTreeMap<u64, Scene> = BTreeMap::new();
    let mut camera: Option<CameraFile> = None;
    let mut poses = 0;
    for image in dataset.images() {
        let scene_id = image.image_id / IMAGES_PER_SCENE;
        let im_id = image.image_id;
        let scene_dir = out.join(SPLIT).join(format!("{scene_id:06}"));
        let (w, h) = (image.width, image.height);
        let intrinsics = image.intrinsics();
        // Square pixels without skew or distortion project triangles as triangles; any other
        // camera's silhouettes are ray cast.
        let full_camera = if image.is_square_pinhole() {
            None
        } else {
            Some(image.camera().map_err(|e| ExportError::Unsupported {
                format: "BOP",
                image_id: im_id,
                reason: format!("its camera: {e}"),
            })?)
        };

        super::write_file(
            &scene_dir.join(format!("rgb/{im_id:06}.png")),
            &dataset.rgb_png_bytes(image)?,
        )?;
        let depth_m = dataset.depth(image)?;
        let max_mm = depth_m.iter().fold(0.0f64, |m, &d| m.max(f64::from(d))) * MM_PER_M;
        let depth_scale = depth_scale_for(max_mm).ok_or_else(|| ExportError::Unsupported {
            format: "BOP",
            image_id: im_id,
            reason: format!(
                "depth {max_mm} mm does not fit a 16-bit PNG at any of {DEPTH_SCALES:?}"
            ),
        })?;
        let depth_png: Vec<u16> = depth_m
            .iter()
            .map(|&d| (f64::from(d.max(0.0)) * MM_PER_M / depth_scale).round() as u16)
            .collect();
        let depth_file = scene_dir.join(format!("depth/{im_id:06}.png"));
        let png = super::encode_gray16(&depth_file, w, h, &depth_png)?;
        super::write_file(&depth_file, &png)?;

        let mask = if image.objects.is_empty() {
            None
        } else {
            Some(dataset.mask(image)?)
        };
        let scene = scenes.entry(scene_id).or_default();
        let k = image.k;
        scene.camera.0.insert(
            im_id,
            SceneCamera {
                cam_K: [
                    k[0][0], k[0][1], k[0][2], k[1][0], k[1][1], k[1][2], k[2][0], k[2][1], k[2][2],
                ],
                depth_scale,
                distortion: image.distortion,
            },
        );
        camera.get_or_insert(CameraFile {
            cx: intrinsics.cx,
            cy: intrinsics.cy,
            depth_scale,
            fx: k[0][0],
            fy: k[1][1],
            height: h,
            width: w,
        });
        let mut gts = Vec::new();
        let mut infos = Vec::new();
        for (gt_id, object) in image.objects.iter().enumerate() {
            let mask = mask.as_ref().ok_or_else(|| ExportError::BadFile {
                path: dataset.root().join(&image.mask),
                problem: "missing".into(),
            })?;
            let mesh = &models[&object.model.id].mesh;
            let pose = object.pose();
            let visible = mask.select(object.instance_id);
            // One rasterisation on the 3x canvas; the image's part of it is `mask/`. Through a
            // full camera, exact ray casts over the image alone. The stored mask is the truth
            // for visible pixels: the silhouette contains it.
            let image_window = PixelWindow::image(w, h);
            let (margin, mut all) = match &full_camera {
                None => {
                    let margin = PixelWindow::image_with_margin(w, h);
                    let points = project_vertices(mesh, &intrinsics, &pose);
                    (
                        margin,
                        rasterise_silhouette(&points, &mesh.triangles, margin),
                    )
                }
                Some(camera) => (image_window, ray_cast_silhouette(camera, mesh, &pose)),
            };
            for (x, y) in set_pixels(image_window, &visible) {
                if let Some(i) = margin.index(x, y) {
                    all[i] = true;
                }
            }
            let silhouette: Vec<bool> = (0..i64::from(h))
                .flat_map(|y| (0..i64::from(w)).map(move |x| (x, y)))
                .map(|(x, y)| margin.index(x, y).is_some_and(|i| all[i]))
                .collect();
            let px_count_all = all.iter().filter(|&&a| a).count() as u64;
            let px_count_visib = visible.iter().filter(|&&v| v).count() as u64;
            let px_count_valid = silhouette
                .iter()
                .zip(&depth_m)
                .filter(|&(&s, &d)| s && d > 0.0)
                .count() as u64;
            let has_visible = px_count_visib > 0;
            infos.push(SceneGtInfo {
                bbox_obj: if has_visible {
                    bbox_of_pixels(set_pixels(margin, &all))
                } else {
                    NO_BOX
                },
                bbox_visib: bbox_of_pixels(set_pixels(image_window, &visible)),
                px_count_all,
                px_count_valid,
                px_count_visib,
                visib_fract: if px_count_all > 0 {
                    px_count_visib as f64 / px_count_all as f64
                } else {
                    0.0
                },
            });
            for (folder, bits) in [("mask", &silhouette), ("mask_visib", &visible)] {
                let file = scene_dir.join(format!("{folder}/{im_id:06}_{gt_id:06}.png"));
                let png = super::encode_gray8(&file, w, h, &super::mask_to_gray(bits))?;
                super::write_file(&file, &png)?;
            }
            let r = &object.rotation;
            let t = object.t;
            gts.push(SceneGt {
                cam_R_m2c: [
                    r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
                ],
                cam_t_m2c: [t[0] * MM_PER_M, t[1] * MM_PER_M, t[2] * MM_PER_M],
                obj_id: obj_ids[&object.model.id],
            });
            poses += 1;
        }
        scene.gt.0.insert(im_id, gts);
        scene.gt_info.0.insert(im_id, infos);
    }
    for (scene_id, scene) in &scenes {
        let dir = out.join(SPLIT).join(format!("{scene_id:06}"));
        super::write_json(&dir.join("scene_camera.json"), &scene.camera)?;
        super::write_json(&dir.join("scene_gt.json"), &scene.gt)?;
        super::write_json(&dir.join("scene_gt_info.json"), &scene.gt_info)?;
    }
    if let Some(camera) = camera {
        super::write_json(&out.join("camera.json"), &camera)?;
    }
    staged.commit()?;
    Ok(BopSummary {
        scenes: scenes.len(),
        images: dataset.images().len(),
        poses,
        models: models.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_follow_bop_calc_2d_bbox() {
        // A single pixel has w = h = 0 (max - min, no +1).
        assert_eq!(bbox_of_pixels([(3, 4)]), [3, 4, 0, 0]);
        assert_eq!(bbox_of_pixels([(3, 4), (7, 2), (-2, 9)]), [-2, 2, 9, 7]);
        assert_eq!(bbox_of_pixels(std::iter::empty()), NO_BOX);
    }

    #[test]
    fn depth_scale_is_the_finest_that_fits() {
        assert_eq!(depth_scale_for(6553.0), Some(0.1));
        assert_eq!(depth_scale_for(6554.0), Some(1.0));
        assert_eq!(depth_scale_for(65_535.0), Some(1.0));
        assert_eq!(depth_scale_for(100_000.0), Some(10.0));
        assert_eq!(depth_scale_for(1e7), None);
    }

    #[test]
    fn diameter_is_exact() {
        // Points on a sphere-ish cloud plus two far ends: the diameter is their distance.
        let mut points: Vec<Vector3<f64>> = (0..500)
            .map(|i| {
                let a = i as f64 * 0.37;
                let b = i as f64 * 0.11;
                Vector3::new(a.cos() * b.sin(), a.sin() * b.sin(), b.cos())
            })
            .collect();
        points.push(Vector3::new(3.0, 0.1, 0.0));
        points.push(Vector3::new(-2.0, -0.2, 0.5));
        let brute = points
            .iter()
            .flat_map(|p| points.iter().map(move |q| (p - q).norm()))
            .fold(0.0, f64::max);
        assert!((diameter(&points) - brute).abs() < 1e-12);
        assert_eq!(diameter(&[]), 0.0);
    }

    #[test]
    fn integer_keys_are_strings_in_numeric_order() {
        let mut m = IntKeyed::default();
        m.0.insert(10, 1);
        m.0.insert(2, 2);
        assert_eq!(
            serde_json::to_string(&m).expect("json"),
            r#"{"2":2,"10":1}"#
        );
    }
}
