//! Pix3D (`pix3d.json`, masks and models as Pix3D lays them out) and the COCO-style file Mesh
//! R-CNN's `load_pix3d_json` reads.
//!
//! Frames. Pix3D's model frame is +x left, +y up, +z inward (away from a viewer facing the
//! front); synth's is +x right, +y up, +z towards that viewer, so `X_pix3d = M X_synth` with
//! `M = diag(-1, 1, -1)`, a half turn about y. Pix3D's camera looks down +z with +x left and
//! +y up: `X_pix3d_cam = C X_opencv` with `C = diag(-1, -1, 1)`. So, with synth's
//! `X_opencv = R X_synth + t`: `rot_mat = C R M`, `trans_mat = C t`, and the models are written
//! with their vertices mapped by `M`. Mesh R-CNN's projection
//! `u = -f Xc/Zc + w/2, v = -f Yc/Zc + h/2` with `f = focal_length * w / 32` then lands on
//! synth's pixels.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use super::{ExportError, IfExists, model, rows};
use crate::category::Category;
use crate::dataset::atomic::{self, StagedFile};
use crate::dataset::{Dataset, DatasetModel, ImageAnnotation, ObjectAnnotation, outputs};
use crate::geometry::visible_box;

/// Default file name of the export, inside the dataset root.
pub const DEFAULT_FILE: &str = outputs::PIX3D_FILE;
/// File name of the Mesh R-CNN (COCO-style) file, beside the export.
pub const MESHRCNN_FILE: &str = outputs::PIX3D_MESHRCNN_FILE;
/// Folder, inside the dataset root, of the masks and models the export writes.
pub const FOLDER: &str = outputs::PIX3D_FOLDER;

/// An object whose visible fraction is below this, but not occluded, is `slightly_occluded`.
pub const SLIGHTLY_OCCLUDED_BELOW_VISIB_FRACT: f64 = 0.99;

/// Largest distance of the principal point from the image centre, in pixels, that Pix3D (which
/// has no principal point) can represent.
pub const PRINCIPAL_POINT_TOLERANCE_PX: f64 = 1e-6;

/// `M`: synth object frame to Pix3D model frame.
pub fn pix3d_from_synth_object() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, -1.0))
}

/// `C`: OpenCV camera frame to Pix3D camera frame.
pub fn pix3d_from_opencv_camera() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0))
}

/// `(rot_mat, trans_mat)` of an object: Pix3D model frame to Pix3D camera frame.
pub fn pix3d_pose(object: &ObjectAnnotation) -> (Matrix3<f64>, Vector3<f64>) {
    let pose = object.pose();
    let c = pix3d_from_opencv_camera();
    (
        c * pose.rotation.matrix() * pix3d_from_synth_object(),
        c * pose.translation,
    )
}

/// The roll of the camera in radians: the angle from the image's up direction to the image of
/// the model's up axis (+y), positive clockwise as seen in the image.
pub fn inplane_rotation_rad(rot_mat: &Matrix3<f64>) -> f64 {
    let up_in_camera = rot_mat * Vector3::y();
    // Pix3D camera: +x left, +y up; image right is -x.
    (-up_in_camera.x).atan2(up_in_camera.y)
}

/// One entry of `pix3d.json`: an image-object pair, with Pix3D's keys.
#[derive(Clone, Debug, Serialize)]
pub struct Pix3dEntry {
    /// The RGB image, relative to the dataset root.
    pub img: String,
    /// Category name.
    pub category: String,
    /// `[w, h]`.
    pub img_size: [u32; 2],
    /// One annotator's list: the 8 projected box corners `[u, v]`, corner order.
    #[serde(rename = "2d_keypoints")]
    pub keypoints_2d: Vec<Vec<[f64; 2]>>,
    /// The 0/255 visible mask, relative to the dataset root.
    pub mask: String,
    /// Always `synth`.
    pub img_source: String,
    /// The model OBJ in Pix3D's model frame, relative to the dataset root.
    pub model: String,
    /// The same file (synth has no separate raw model).
    pub model_raw: String,
    /// The model's source in the manifest (`procedural` or a file).
    pub model_source: String,
    /// The 8 box corners in Pix3D's model frame (text, `x y z` per line).
    #[serde(rename = "3d_keypoints")]
    pub keypoints_3d: String,
    /// Always `null`: synth writes no voxel grids.
    pub voxel: Option<String>,
    /// Model to camera rotation, rows.
    pub rot_mat: [[f64; 3]; 3],
    /// Model to camera translation (metres: the models are at real scale).
    pub trans_mat: [f64; 3],
    /// Focal length in mm on a 32 mm wide sensor.
    pub focal_length: f64,
    /// The camera centre in the model frame.
    pub cam_position: [f64; 3],
    /// Camera roll, radians ([`inplane_rotation_rad`]).
    pub inplane_rotation: f64,
    /// JSON boolean.
    pub truncated: bool,
    /// JSON boolean.
    pub occluded: bool,
    /// JSON boolean.
    pub slightly_occluded: bool,
    /// `[x_min, y_min, x_max, y_max]` of the visible mask, pixel edges.
    pub bbox: [f64; 4],
    /// synth's extra key for a camera Pix3D's keys cannot hold (`fx != fy`, skew, a principal
    /// point off the image centre or a lens distortion): the full `K` of the annotations,
    /// `[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]` in OpenCV's pixel frame. Absent for the
    /// ideal camera, which `focal_length` alone describes.
    #[serde(rename = "K", skip_serializing_if = "Option::is_none")]
    pub k: Option<[[f64; 3]; 3]>,
    /// synth's extra key: the lens distortion of the annotations; absent without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distortion: Option<crate::camera::Distortion>,
}

/// Whether `image`'s camera is the one `focal_length` describes: square pixels, no skew, the
/// principal point at the image centre and no distortion.
fn is_centred_pinhole(image: &ImageAnnotation) -> bool {
    image.is_square_pinhole()
        && image.k[0][2] == f64::from(image.width) / 2.0
        && image.k[1][2] == f64::from(image.height) / 2.0
}

/// Mesh R-CNN's COCO-style file (`load_pix3d_json`).
#[derive(Clone, Debug, Serialize)]
pub struct MeshRcnnFile {
    /// Images.
    pub images: Vec<MeshRcnnImage>,
    /// Annotations.
    pub annotations: Vec<MeshRcnnAnnotation>,
    /// Categories present.
    pub categories: Vec<MeshRcnnCategory>,
}

/// An image of [`MeshRcnnFile`].
#[derive(Clone, Debug, Serialize)]
pub struct MeshRcnnImage {
    /// `image_id`.
    pub id: u64,
    /// Relative to the dataset root (Mesh R-CNN's `image_root`).
    pub file_name: String,
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
}

/// An annotation of [`MeshRcnnFile`].
#[derive(Clone, Debug, Serialize)]
pub struct MeshRcnnAnnotation {
    /// 1-based.
    pub id: u64,
    /// The image.
    pub image_id: u64,
    /// [`Category::id`].
    pub category_id: u32,
    /// `[x, y, w, h]` of the visible mask.
    pub bbox: [f64; 4],
    /// Visible pixels.
    pub area: u64,
    /// Always 0.
    pub iscrowd: u8,
    /// The mask PNG path (Mesh R-CNN's convention), relative to the dataset root.
    pub segmentation: String,
    /// The model OBJ, relative to the dataset root.
    pub model: String,
    /// `[f_px, cx, cy]`.
    #[serde(rename = "K")]
    pub k: [f64; 3],
    /// As in `pix3d.json`.
    pub rot_mat: [[f64; 3]; 3],
    /// As in `pix3d.json`.
    pub trans_mat: [f64; 3],
}

/// A category of [`MeshRcnnFile`].
#[derive(Clone, Debug, Serialize)]
pub struct MeshRcnnCategory {
    /// [`Category::id`].
    pub id: u32,
    /// [`Category::name`].
    pub name: String,
}

/// Where a model goes, relative to the dataset root: Pix3D's `model/<category>/<id>/model.obj`.
pub fn model_path(category: Category, model_id: &str) -> String {
    format!("{FOLDER}/model/{}/{model_id}/model.obj", category.name())
}

/// Where a model's 3D keypoints go, relative to the dataset root.
pub fn keypoints_3d_path(category: Category, model_id: &str) -> String {
    format!(
        "{FOLDER}/model/{}/{model_id}/3d_keypoints.txt",
        category.name()
    )
}

/// Where an object's mask goes, relative to the dataset root.
pub fn mask_path(category: Category, image_id: u64, instance_id: u32) -> String {
    format!(
        "{FOLDER}/mask/{}/{image_id:06}_{instance_id:03}.png",
        category.name()
    )
}

/// The `pix3d.json` entry of an object; `bbox` is the visible mask's box `[x0, y0, x1, y1]`.
pub fn entry(
    image: &ImageAnnotation,
    object: &ObjectAnnotation,
    model_source: &str,
    bbox: [f64; 4],
) -> Pix3dEntry {
    let (rot_mat, trans_mat) = pix3d_pose(object);
    let cam_position = -(rot_mat.transpose() * trans_mat);
    let id = &object.model.id;
    Pix3dEntry {
        img: image.rgb.clone(),
        category: object.category.name().to_owned(),
        img_size: [image.width, image.height],
        keypoints_2d: vec![object.box_corners_2d.to_vec()],
        mask: mask_path(object.category, image.image_id, object.instance_id),
        img_source: "synth".into(),
        model: model_path(object.category, id),
        model_raw: model_path(object.category, id),
        model_source: model_source.to_owned(),
        keypoints_3d: keypoints_3d_path(object.category, id),
        voxel: None,
        rot_mat: rows(&rot_mat),
        trans_mat: [trans_mat.x, trans_mat.y, trans_mat.z],
        focal_length: image.f_mm,
        cam_position: [cam_position.x, cam_position.y, cam_position.z],
        inplane_rotation: inplane_rotation_rad(&rot_mat),
        truncated: object.truncated,
        occluded: object.occluded,
        slightly_occluded: !object.occluded
            && object.visib_fract < SLIGHTLY_OCCLUDED_BELOW_VISIB_FRACT,
        bbox,
        k: (!is_centred_pinhole(image)).then_some(image.k),
        distortion: image.distortion.filter(|d| !d.is_none()),
    }
}

/// What an export wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pix3dSummary {
    /// Entries (image-object pairs).
    pub entries: usize,
    /// Model files.
    pub models: usize,
    /// Objects left out because none of their pixels is visible.
    pub skipped_invisible: usize,
}

/// Exports `pix3d.json` to `out`, the Mesh R-CNN file beside it, and masks and models under
/// `<dataset>/pix3d/`. All three are checked before any work (an existing one is replaced only
/// with [`IfExists::Replace`], the folder only if synth wrote it), written aside, and renamed
/// into place together at the end, `out` last.
pub fn export(
    dataset: &Dataset,
    out: &Path,
    if_exists: IfExists,
) -> Result<Pix3dSummary, ExportError> {
    let root = dataset.root();
    let meshrcnn_path = out.with_file_name(MESHRCNN_FILE);
    let folder = root.join(FOLDER);
    let out_at = atomic::location(out)?;
    for (other, inside) in [(&meshrcnn_path, false), (&folder, true)] {
        let other_at = atomic::location(other)?;
        if out_at == other_at || (inside && out_at.starts_with(&other_at)) {
            return Err(ExportError::OutputClash {
                path: out.to_owned(),
                other: other.clone(),
            });
        }
    }
    super::check_file_output(root, out, if_exists)?;
    super::check_file_output(root, &meshrcnn_path, if_exists)?;
    let staged = super::stage_folder(root, &folder, "pix3d", if_exists)?;
    // Masks and models go into the staged folder, which becomes `<dataset>/pix3d` at the end.
    let in_folder = |rel: &str| {
        let below = rel.strip_prefix(FOLDER).unwrap_or(rel);
        staged.path().join(below.trim_start_matches('/'))
    };
    let models = dataset.models()?;
    let m = pix3d_from_synth_object();
    for (id, DatasetModel { info, mesh }) in &models {
        let converted = model::rotated(mesh, &m);
        let header = format!(
            "synth model {id} ({}), Pix3D model frame: +x left, +y up, +z inward; metres",
            info.source
        );
        let obj = in_folder(&model_path(info.category, id));
        super::create_dir(obj.parent().unwrap_or(staged.path()))?;
        crate::mesh::obj::write_obj(&converted, &obj, &header)?;
        let dims = Vector3::from(info.dims);
        let corners: String = crate::geometry::box_corners(&dims)
            .iter()
            .map(|c| {
                let p = m * c;
                format!("{} {} {}\n", p.x, p.y, p.z)
            })
            .collect();
        super::write_file(
            &in_folder(&keypoints_3d_path(info.category, id)),
            corners.as_bytes(),
        )?;
    }

    let mut entries = Vec::new();
    let mut meshrcnn = MeshRcnnFile {
        images: Vec::new(),
        annotations: Vec::new(),
        categories: Vec::new(),
    };
    let mut categories: Vec<Category> = Vec::new();
    let mut skipped_invisible = 0;
    for image in dataset.images() {
        meshrcnn.images.push(MeshRcnnImage {
            id: image.image_id,
            file_name: image.rgb.clone(),
            width: image.width,
            height: image.height,
        });
        if image.objects.is_empty() {
            continue;
        }
        let centre = (f64::from(image.width) / 2.0, f64::from(image.height) / 2.0);
        let (cx, cy) = (image.k[0][2], image.k[1][2]);
        if (cx - centre.0).abs() > PRINCIPAL_POINT_TOLERANCE_PX
            || (cy - centre.1).abs() > PRINCIPAL_POINT_TOLERANCE_PX
        {
            return Err(ExportError::Unsupported {
                format: "Pix3D",
                image_id: image.image_id,
                reason: format!(
                    "principal point ({cx}, {cy}) is not the image centre ({}, {}); Pix3D \
                     cameras have none",
                    centre.0, centre.1
                ),
            });
        }
        let mask = dataset.mask(image)?;
        for object in &image.objects {
            let Some(visible) = visible_box(&mask.ids, mask.width, object.instance_id) else {
                skipped_invisible += 1;
                continue;
            };
            let selected = mask.select(object.instance_id);
            if !categories.contains(&object.category) {
                categories.push(object.category);
            }
            let source = &dataset.model_info(image.image_id, &object.model.id)?.source;
            let e = entry(image, object, source, visible.into());
            let mask_file = in_folder(&e.mask);
            let png = super::encode_gray8(
                &mask_file,
                mask.width,
                mask.height,
                &super::mask_to_gray(&selected),
            )?;
            super::write_file(&mask_file, &png)?;
            meshrcnn.annotations.push(MeshRcnnAnnotation {
                id: meshrcnn.annotations.len() as u64 + 1,
                image_id: image.image_id,
                category_id: object.category.id(),
                bbox: [
                    visible.x_min,
                    visible.y_min,
                    visible.width(),
                    visible.height(),
                ],
                area: selected.iter().filter(|&&s| s).count() as u64,
                iscrowd: 0,
                segmentation: e.mask.clone(),
                model: e.model.clone(),
                k: [image.f_px, cx, cy],
                rot_mat: e.rot_mat,
                trans_mat: e.trans_mat,
            });
            entries.push(e);
        }
    }
    categories.sort_by_key(|c| c.id());
    meshrcnn.categories = categories
        .into_iter()
        .map(|c| MeshRcnnCategory {
            id: c.id(),
            name: c.name().to_owned(),
        })
        .collect();
    let entries_file = StagedFile::write(out, &super::json_bytes(out, &entries)?, if_exists)?;
    let meshrcnn_file = StagedFile::write(
        &meshrcnn_path,
        &super::json_bytes(&meshrcnn_path, &meshrcnn)?,
        if_exists,
    )?;
    staged.commit()?;
    meshrcnn_file.commit()?;
    entries_file.commit()?;
    Ok(Pix3dSummary {
        entries: entries.len(),
        models: models.len(),
        skipped_invisible,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::coco::tests::fixture;
    use nalgebra::Rotation3;

    /// Projects a synth object point with Mesh R-CNN's Pix3D formula.
    fn meshrcnn_project(
        image: &ImageAnnotation,
        object: &ObjectAnnotation,
        p: &Vector3<f64>,
    ) -> [f64; 2] {
        let (r, t) = pix3d_pose(object);
        let xc = r * (pix3d_from_synth_object() * p) + t;
        let f = image.f_mm * f64::from(image.width) / 32.0;
        [
            -f * xc.x / xc.z + f64::from(image.width) / 2.0,
            -f * xc.y / xc.z + f64::from(image.height) / 2.0,
        ]
    }

    #[test]
    fn meshrcnn_projection_of_converted_points_matches_synth() {
        let (image, _, _) = fixture();
        let mut object = image.objects[0].clone();
        let r = Rotation3::from_euler_angles(0.3, -1.1, 0.25);
        object.rotation = rows(r.matrix());
        object.t = [0.2, -0.1, 4.0];
        let pose = object.pose();
        let k = image.intrinsics();
        for p in [Vector3::new(0.4, -0.3, 0.2), Vector3::new(-0.5, 0.5, -0.5)] {
            let expected = crate::camera::project_object_point(&k, &pose, &p).expect("in front");
            let got = meshrcnn_project(&image, &object, &p);
            assert!((got[0] - expected.x).abs() < 1e-9 && (got[1] - expected.y).abs() < 1e-9);
        }
        let (rot, _) = pix3d_pose(&object);
        assert!((rot.determinant() - 1.0).abs() < 1e-12, "a proper rotation");
    }

    #[test]
    fn cam_position_is_the_camera_centre_in_the_model_frame() {
        let (image, _, _) = fixture();
        let mut object = image.objects[0].clone();
        // synth's front view (camera on the object's +z side, image up = object +y):
        // R0 = diag(1, -1, -1), 5 m away. Pix3D's +z points away from that viewer.
        object.rotation = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
        let e = entry(&image, &object, "procedural", [0.0; 4]);
        let c = e.cam_position;
        assert!(
            c[0].abs() < 1e-12 && c[1].abs() < 1e-12 && (c[2] + 5.0).abs() < 1e-12,
            "{c:?}"
        );
        assert!(e.inplane_rotation.abs() < 1e-12);
        assert!(!e.slightly_occluded);
        // The identity pose looks at the object's back: the camera is on Pix3D's +z side.
        let e = entry(&image, &image.objects[0], "procedural", [0.0; 4]);
        assert!((e.cam_position[2] - 5.0).abs() < 1e-12);
    }

    #[test]
    fn inplane_rotation_is_positive_for_clockwise_rolls() {
        // Upright model, camera rolled so the image content turns clockwise by 0.2 rad:
        // in OpenCV coordinates the model's up (-y on screen) tilts towards +x.
        let (image, _, _) = fixture();
        let mut object = image.objects[0].clone();
        let roll = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.2);
        // OpenCV: front view R0 = diag(1, -1, -1) (camera y down), then roll.
        let r0 = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        object.rotation = rows(&(roll.matrix() * r0));
        let (rot, _) = pix3d_pose(&object);
        assert!((inplane_rotation_rad(&rot) - 0.2).abs() < 1e-12);
    }
}
