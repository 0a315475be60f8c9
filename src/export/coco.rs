//! COCO instances with keypoints, as pycocotools and detectron2 load them.
//!
//! One COCO image per dataset image (`id` = `image_id`), one annotation per object with at
//! least one visible pixel (`id` from 1). Masks are compressed RLE of the visible mask; `bbox`
//! is `[x, y, w, h]` of that mask in pixel edges, `area` its pixel count. The 8 box corners are
//! keypoints in the documented corner order, written as `u - 0.5, v - 0.5` because detectron2
//! adds 0.5 on load. Visibility: 0 when the corner's projection is outside `[0, W) x [0, H)`
//! (then x = y = 0, COCO's rule for unlabelled points), 1 when the pixel it falls in shows a
//! surface more than [`HIDDEN_CORNER_TOLERANCE_M`] in front of the corner, else 2. The exact
//! corners of every annotation, inside the image or not, are in its `box_corners_2d` key.

use std::path::Path;

use serde::Serialize;

use super::rle::Rle;
use super::{ExportError, IfExists, InstanceMask};
use crate::category::Category;
use crate::dataset::{Dataset, ImageAnnotation, ObjectAnnotation, atomic, outputs};
use crate::geometry::BOX_EDGES;
use crate::geometry::visible_box;

/// Default file name of the export, inside the dataset root.
pub const DEFAULT_FILE: &str = outputs::COCO_FILE;

/// A corner counts as hidden when the surface seen at its pixel is this much closer than it.
pub const HIDDEN_CORNER_TOLERANCE_M: f64 = 0.01;

/// What detectron2 adds to keypoint coordinates when it loads a COCO file.
pub const DETECTRON2_KEYPOINT_OFFSET_PX: f64 = 0.5;

/// COCO keypoint visibility: not labelled (here: outside the image).
pub const VISIBILITY_OUTSIDE: u8 = 0;
/// COCO keypoint visibility: labelled, not visible (here: behind a rendered surface).
pub const VISIBILITY_HIDDEN: u8 = 1;
/// COCO keypoint visibility: labelled and visible.
pub const VISIBILITY_VISIBLE: u8 = 2;

/// Keypoint names of the 8 box corners, in corner order: the signs of x, y, z in the object
/// frame (`x-y-z-` is corner 0 at `(-dx/2, -dy/2, -dz/2)`).
pub const KEYPOINT_NAMES: [&str; 8] = [
    "x-y-z-", "x+y-z-", "x-y+z-", "x+y+z-", "x-y-z+", "x+y-z+", "x-y+z+", "x+y+z+",
];

/// The skeleton: the 12 box edges as 1-based keypoint pairs, as COCO numbers keypoints.
pub fn skeleton() -> Vec<[u32; 2]> {
    BOX_EDGES
        .iter()
        .map(|&[a, b]| [a as u32 + 1, b as u32 + 1])
        .collect()
}

/// The whole COCO file.
#[derive(Clone, Debug, Serialize)]
pub struct CocoFile {
    /// Free-form description of the dataset.
    pub info: CocoInfo,
    /// Licences (one entry, id 1).
    pub licenses: Vec<CocoLicense>,
    /// One per dataset image.
    pub images: Vec<CocoImage>,
    /// One per visible object.
    pub annotations: Vec<CocoAnnotation>,
    /// The categories present, by id.
    pub categories: Vec<CocoCategory>,
}

/// COCO's `info` block.
#[derive(Clone, Debug, Serialize)]
pub struct CocoInfo {
    /// What the file holds.
    pub description: String,
    /// synth's version.
    pub version: String,
    /// Who made it.
    pub contributor: String,
}

/// A licence entry.
#[derive(Clone, Debug, Serialize)]
pub struct CocoLicense {
    /// Its id.
    pub id: u32,
    /// Its name.
    pub name: String,
    /// Where to read it; empty when there is no page.
    pub url: String,
}

/// A COCO image.
#[derive(Clone, Debug, Serialize)]
pub struct CocoImage {
    /// The dataset's `image_id`.
    pub id: u64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The RGB image, relative to the dataset root.
    pub file_name: String,
    /// Licence id.
    pub license: u32,
}

/// A compressed RLE segmentation.
#[derive(Clone, Debug, Serialize)]
pub struct CocoRle {
    /// `[height, width]`.
    pub size: [u32; 2],
    /// The `rleToString` counts.
    pub counts: String,
}

/// A COCO annotation with synth's extra keys (pass them to detectron2 as
/// `extra_annotation_keys`).
#[derive(Clone, Debug, Serialize)]
pub struct CocoAnnotation {
    /// 1-based, unique in the file.
    pub id: u64,
    /// The image.
    pub image_id: u64,
    /// [`Category::id`].
    pub category_id: u32,
    /// The visible mask.
    pub segmentation: CocoRle,
    /// Pixels in the visible mask.
    pub area: u64,
    /// `[x, y, w, h]` of the visible mask, pixel edges.
    pub bbox: [f64; 4],
    /// Always 0.
    pub iscrowd: u8,
    /// `[x, y, v] * 8`, detectron2 convention (`x = u - 0.5`).
    pub keypoints: Vec<f64>,
    /// Keypoints with `v > 0`.
    pub num_keypoints: u32,
    /// Focal length in pixels.
    pub f_px: f64,
    /// Calibration matrix, rows (`[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`).
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// The lens distortion, as in the annotations; absent without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distortion: Option<crate::camera::Distortion>,
    /// Rotation object to camera, rows.
    #[serde(rename = "R")]
    pub rotation: [[f64; 3]; 3],
    /// Translation in metres.
    pub t: [f64; 3],
    /// Box dimensions in metres.
    pub dims: [f64; 3],
    /// The 8 projected corners in synth's continuous pixel coordinates (no 0.5 shift), also
    /// those outside the image.
    pub box_corners_2d: [[f64; 2]; 8],
    /// The object's instance id in the mask.
    pub instance_id: u32,
    /// The model id (manifest).
    pub model_id: String,
    /// Visible fraction.
    pub visib_fract: f64,
    /// Whether the amodal box leaves the image.
    pub truncated: bool,
    /// Whether the object counts as occluded.
    pub occluded: bool,
}

/// A COCO category with keypoint names and skeleton.
#[derive(Clone, Debug, Serialize)]
pub struct CocoCategory {
    /// [`Category::id`].
    pub id: u32,
    /// [`Category::name`].
    pub name: String,
    /// `furniture` or `vehicle`.
    pub supercategory: String,
    /// [`KEYPOINT_NAMES`].
    pub keypoints: Vec<String>,
    /// [`skeleton`].
    pub skeleton: Vec<[u32; 2]>,
}

/// COCO's supercategory of a category.
pub fn supercategory(category: Category) -> &'static str {
    match category {
        Category::Car => "vehicle",
        Category::Chair | Category::Table | Category::Sofa | Category::Bed => "furniture",
    }
}

/// The category entry of a category.
pub fn category_entry(category: Category) -> CocoCategory {
    CocoCategory {
        id: category.id(),
        name: category.name().to_owned(),
        supercategory: supercategory(category).to_owned(),
        keypoints: KEYPOINT_NAMES.iter().map(|&s| s.to_owned()).collect(),
        skeleton: skeleton(),
    }
}

/// The COCO visibility of box corner `k` of an object (see the module doc for the rule).
pub fn corner_visibility(
    image: &ImageAnnotation,
    object: &ObjectAnnotation,
    corner: usize,
    mask: &InstanceMask,
    depth_m: &[f32],
) -> u8 {
    let [u, v] = object.box_corners_2d[corner];
    let inside = u.is_finite()
        && v.is_finite()
        && u >= 0.0
        && v >= 0.0
        && u < f64::from(image.width)
        && v < f64::from(image.height);
    if !inside {
        return VISIBILITY_OUTSIDE;
    }
    let (x, y) = (u.floor() as i64, v.floor() as i64);
    if mask.id_at(x, y) == 0 {
        return VISIBILITY_VISIBLE;
    }
    let c = object.box_corners_3d[corner];
    let corner_in_camera = object
        .pose()
        .transform(&nalgebra::Vector3::new(c[0], c[1], c[2]));
    let surface_z = depth_m
        .get(y as usize * image.width as usize + x as usize)
        .copied()
        .map_or(f64::INFINITY, f64::from);
    if surface_z > 0.0 && surface_z < corner_in_camera.z - HIDDEN_CORNER_TOLERANCE_M {
        VISIBILITY_HIDDEN
    } else {
        VISIBILITY_VISIBLE
    }
}

/// The annotation of one object, or `None` when none of its pixels is visible.
pub fn annotation(
    id: u64,
    image: &ImageAnnotation,
    object: &ObjectAnnotation,
    mask: &InstanceMask,
    depth_m: &[f32],
) -> Option<CocoAnnotation> {
    let visible = visible_box(&mask.ids, mask.width, object.instance_id)?;
    let selected = mask.select(object.instance_id);
    let rle = Rle::from_row_major(mask.width, mask.height, &selected);
    let mut keypoints = Vec::with_capacity(3 * 8);
    let mut num_keypoints = 0;
    for k in 0..8 {
        let v = corner_visibility(image, object, k, mask, depth_m);
        if v == VISIBILITY_OUTSIDE {
            keypoints.extend([0.0, 0.0, 0.0]);
        } else {
            let [u, w] = object.box_corners_2d[k];
            keypoints.extend([
                u - DETECTRON2_KEYPOINT_OFFSET_PX,
                w - DETECTRON2_KEYPOINT_OFFSET_PX,
                f64::from(v),
            ]);
            num_keypoints += 1;
        }
    }
    Some(CocoAnnotation {
        id,
        image_id: image.image_id,
        category_id: object.category.id(),
        segmentation: CocoRle {
            size: [mask.height, mask.width],
            counts: rle.to_compressed_string(),
        },
        area: rle.area(),
        bbox: [
            visible.x_min,
            visible.y_min,
            visible.width(),
            visible.height(),
        ],
        iscrowd: 0,
        keypoints,
        num_keypoints,
        f_px: image.f_px,
        k: image.k,
        distortion: image.distortion,
        rotation: object.rotation,
        t: object.t,
        dims: object.dims,
        box_corners_2d: object.box_corners_2d,
        instance_id: object.instance_id,
        model_id: object.model.id.clone(),
        visib_fract: object.visib_fract,
        truncated: object.truncated,
        occluded: object.occluded,
    })
}

/// What an export wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CocoSummary {
    /// Images in the file.
    pub images: usize,
    /// Annotations in the file.
    pub annotations: usize,
    /// Objects left out because none of their pixels is visible.
    pub skipped_invisible: usize,
}

/// Builds the COCO file of a dataset.
pub fn build(dataset: &Dataset) -> Result<(CocoFile, CocoSummary), ExportError> {
    let mut images = Vec::with_capacity(dataset.images().len());
    let mut annotations = Vec::new();
    let mut categories: Vec<Category> = Vec::new();
    let mut skipped_invisible = 0;
    for image in dataset.images() {
        images.push(CocoImage {
            id: image.image_id,
            width: image.width,
            height: image.height,
            file_name: image.rgb.clone(),
            license: 1,
        });
        if image.objects.is_empty() {
            continue;
        }
        let mask = dataset.mask(image)?;
        let depth = dataset.depth(image)?;
        for object in &image.objects {
            if !categories.contains(&object.category) {
                categories.push(object.category);
            }
            let id = annotations.len() as u64 + 1;
            match annotation(id, image, object, &mask, &depth) {
                Some(a) => annotations.push(a),
                None => skipped_invisible += 1,
            }
        }
    }
    categories.sort_by_key(|c| c.id());
    let summary = CocoSummary {
        images: images.len(),
        annotations: annotations.len(),
        skipped_invisible,
    };
    let file = CocoFile {
        info: CocoInfo {
            description: format!(
                "synth dataset {} (seed {}): instances, box-corner keypoints, camera and pose",
                dataset.root().display(),
                dataset.manifest().seed
            ),
            version: dataset.manifest().synth_version.clone(),
            contributor: dataset.manifest().generator.clone(),
        },
        licenses: vec![CocoLicense {
            id: 1,
            name: "as the dataset's models (see manifest.json)".into(),
            url: String::new(),
        }],
        images,
        annotations,
        categories: categories.into_iter().map(category_entry).collect(),
    };
    Ok((file, summary))
}

/// Exports a dataset as one COCO file `out`, written atomically; an existing `out` is replaced
/// only with [`IfExists::Replace`], and never one of the dataset's own files.
pub fn export(
    dataset: &Dataset,
    out: &Path,
    if_exists: IfExists,
) -> Result<CocoSummary, ExportError> {
    super::check_file_output(dataset.root(), out, if_exists)?;
    let (file, summary) = build(dataset)?;
    atomic::write_file(out, &super::json_bytes(out, &file)?, if_exists)?;
    Ok(summary)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::dataset::ModelRef;
    use crate::geometry::{Box2, box_corners};
    use nalgebra::Vector3;

    /// A 20x10 image with one 1x1x1 box 5 m in front of a 10 px focal camera, its 2x2-pixel
    /// visible blob hand-placed in the mask.
    pub(crate) fn fixture() -> (ImageAnnotation, InstanceMask, Vec<f32>) {
        let (width, height) = (20u32, 10u32);
        let f_px = 10.0;
        let dims = Vector3::new(1.0, 1.0, 1.0);
        let t = [0.0, 0.0, 5.0];
        let corners_3d = box_corners(&dims);
        let corners_2d: [[f64; 2]; 8] = std::array::from_fn(|k| {
            let c = corners_3d[k];
            let z = c.z + t[2];
            [f_px * c.x / z + 10.0, f_px * c.y / z + 5.0]
        });
        let object = ObjectAnnotation {
            instance_id: 1,
            category: Category::Chair,
            model: ModelRef {
                id: "chair-0000".into(),
                source: "procedural".into(),
            },
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            t,
            dims: [1.0; 3],
            box_corners_3d: std::array::from_fn(|k| {
                let c = corners_3d[k];
                [c.x, c.y, c.z]
            }),
            box_corners_2d: corners_2d,
            vector19: vec![],
            bbox_visible: Some(Box2::from([9.0, 4.0, 11.0, 6.0])),
            bbox_amodal: Box2::from([8.0, 3.0, 12.0, 7.0]),
            px_count_all: 4,
            px_count_visib: 4,
            visib_fract: 1.0,
            truncated: false,
            occluded: false,
            albedo_scale: None,
        };
        let image = ImageAnnotation {
            image_id: 3,
            rgb: "rgb/000003.png".into(),
            lf: "lf/000003.exr".into(),
            mask: "mask/000003.png".into(),
            depth: "depth/000003.exr".into(),
            width,
            height,
            f_px,
            f_mm: f_px * 32.0 / f64::from(width),
            k: [[f_px, 0.0, 10.0], [0.0, f_px, 5.0], [0.0, 0.0, 1.0]],
            distortion: None,
            seed: 0,
            objects: vec![object],
            distractors: Vec::new(),
            randomisation: None,
            environment: None,
        };
        let mut ids = vec![0u32; (width * height) as usize];
        let mut depth = vec![0f32; (width * height) as usize];
        for (x, y) in [(9, 4), (10, 4), (9, 5), (10, 5)] {
            ids[y * width as usize + x] = 1;
            depth[y * width as usize + x] = 4.5;
        }
        (image, InstanceMask { width, height, ids }, depth)
    }

    #[test]
    fn skeleton_is_the_twelve_box_edges_one_based() {
        let s = skeleton();
        assert_eq!(s.len(), 12);
        assert!(
            s.iter()
                .all(|&[a, b]| (1..=8).contains(&a) && (1..=8).contains(&b))
        );
        assert!(s.contains(&[1, 2]) && s.contains(&[4, 8]));
    }

    #[test]
    fn annotation_matches_the_mask_and_corners() {
        let (image, mask, depth) = fixture();
        let a = annotation(1, &image, &image.objects[0], &mask, &depth).expect("visible");
        assert_eq!(a.bbox, [9.0, 4.0, 2.0, 2.0]);
        assert_eq!(a.area, 4);
        assert_eq!(a.segmentation.size, [10, 20]);
        let decoded = Rle::from_compressed_string(10, 20, &a.segmentation.counts).expect("valid");
        assert_eq!(decoded.to_row_major(), mask.select(1));
        // Near face (z = 4.5): corners project at 10 +- 10 * 0.5 / 4.5 = 8.89 / 11.11 px.
        for k in 0..8 {
            let [u, v] = image.objects[0].box_corners_2d[k];
            assert!((a.keypoints[3 * k] - (u - 0.5)).abs() < 1e-12);
            assert!((a.keypoints[3 * k + 1] - (v - 0.5)).abs() < 1e-12);
        }
        assert_eq!(a.num_keypoints, 8);
        // The far face's corners (z = +0.5) fall on the blob, whose surface is 1 m nearer:
        // hidden. The near face's corners fall on background: visible.
        for k in 0..8 {
            let expected = if k & 4 != 0 {
                VISIBILITY_HIDDEN
            } else {
                VISIBILITY_VISIBLE
            };
            assert_eq!(a.keypoints[3 * k + 2], f64::from(expected), "corner {k}");
        }
    }

    #[test]
    fn visibility_follows_the_documented_rule() {
        let (mut image, mut mask, mut depth) = fixture();
        // Corner 4 (x-y-z+) is on the far face, at camera z = 5.5; the surface at its pixel
        // is at 4.5: hidden.
        let far = 4;
        let [u, v] = image.objects[0].box_corners_2d[far];
        let i = v.floor() as usize * 20 + u.floor() as usize;
        assert_eq!((mask.ids[i], depth[i]), (1, 4.5));
        let object = image.objects[0].clone();
        assert_eq!(
            corner_visibility(&image, &object, far, &mask, &depth),
            VISIBILITY_HIDDEN
        );
        // Within the tolerance of the corner's own depth: visible.
        depth[i] = 5.5 - 0.5 * HIDDEN_CORNER_TOLERANCE_M as f32;
        assert_eq!(
            corner_visibility(&image, &object, far, &mask, &depth),
            VISIBILITY_VISIBLE
        );
        // Over background: visible.
        mask.ids[i] = 0;
        assert_eq!(
            corner_visibility(&image, &object, far, &mask, &depth),
            VISIBILITY_VISIBLE
        );
        // Projected past the right edge (u = W is outside [0, W)): unlabelled, zeroed.
        image.objects[0].box_corners_2d[far] = [20.0, 5.0];
        let object = image.objects[0].clone();
        assert_eq!(
            corner_visibility(&image, &object, far, &mask, &depth),
            VISIBILITY_OUTSIDE
        );
        let a = annotation(1, &image, &object, &mask, &depth).expect("visible");
        assert_eq!(&a.keypoints[3 * far..3 * far + 3], &[0.0, 0.0, 0.0]);
        assert_eq!(a.num_keypoints, 7);
        assert_eq!(a.box_corners_2d[far], [20.0, 5.0]);
    }

    #[test]
    fn an_object_without_visible_pixels_has_no_annotation() {
        let (image, mut mask, depth) = fixture();
        mask.ids.iter_mut().for_each(|id| *id = 0);
        assert!(annotation(1, &image, &image.objects[0], &mask, &depth).is_none());
    }
}
