//! NOCS-style images (hughw19/NOCS_CVPR2019 `dataset.py`, CAMERA layout): per image
//! `_color.png`, `_coord.png`, `_mask.png`, `_depth.png` and `_meta.txt`, ten images per
//! folder as `load_camera_scenes` expects (`<out>/train/{image_id / 10:05}/{image_id % 10:04}_*`).
//!
//! Coordinates: the location field divided by the box diagonal `|dims|` and shifted by 0.5,
//! so the box fits the unit cube centred at (0.5, 0.5, 0.5) with diagonal 1, in synth's object
//! axes. NOCS's loader reads `value / 255` and then flips z (`z = 1 - z`), so the PNG stores
//! `R = 255 x`, `G = 255 y`, `B = 255 (1 - z)`. Masks hold instance ids with 255 for background.

use std::fmt::Write as _;
use std::path::Path;

use super::{ExportError, IfExists, MM_PER_M};
use crate::dataset::{Dataset, ImageAnnotation, outputs};

/// Default output folder, inside the dataset root.
pub const DEFAULT_FOLDER: &str = outputs::NOCS_FOLDER;
/// The subset folder (`NOCSDataset(subset="train")`).
pub const SUBSET: &str = "train";
/// Images per folder in NOCS's CAMERA layout.
pub const IMAGES_PER_FOLDER: u64 = 10;
/// The mask value of background pixels.
pub const BACKGROUND_ID: u8 = 255;
/// Largest value of an 8-bit channel.
const CHANNEL_MAX: f64 = 255.0;

/// The file stem of an image, relative to the output folder: `train/00001/0003`.
pub fn stem(image_id: u64) -> String {
    format!(
        "{SUBSET}/{:05}/{:04}",
        image_id / IMAGES_PER_FOLDER,
        image_id % IMAGES_PER_FOLDER
    )
}

/// A location-field point (metres, object frame) as NOCS's stored RGB bytes for an object of
/// dimensions `dims`.
pub fn encode_coordinate(point_m: [f32; 3], dims: [f64; 3]) -> [u8; 3] {
    let diagonal = (dims[0] * dims[0] + dims[1] * dims[1] + dims[2] * dims[2]).sqrt();
    let n = |k: usize| f64::from(point_m[k]) / diagonal + 0.5;
    let byte = |v: f64| (v * CHANNEL_MAX).round().clamp(0.0, CHANNEL_MAX) as u8;
    [byte(n(0)), byte(n(1)), byte(1.0 - n(2))]
}

/// The `_meta.txt` text: `inst_id cls_id category model_id` per object, each line ending in a
/// newline (the loader strips one character per line). `cls_id` is [`crate::Category::id`].
pub fn meta_text(image: &ImageAnnotation) -> String {
    let mut out = String::new();
    for o in &image.objects {
        let _ = writeln!(
            out,
            "{} {} {} {}",
            o.instance_id,
            o.category.id(),
            o.category.name(),
            o.model.id
        );
    }
    out
}

/// What an export wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NocsSummary {
    /// Images.
    pub images: usize,
    /// Models with a `bbox.txt`.
    pub models: usize,
}

/// Exports a dataset as NOCS-style images into `out`, with `obj_models/train/<category>/<model>/bbox.txt`
/// giving each model's box in NOCS units (first row the maximum corner, second the minimum).
/// The folder is built aside and renamed into place at the end; an existing `out` is replaced
/// only with [`IfExists::Replace`] and if synth wrote it.
pub fn export(
    dataset: &Dataset,
    out: &Path,
    if_exists: IfExists,
) -> Result<NocsSummary, ExportError> {
    let staged = super::stage_folder(dataset.root(), out, "nocs", if_exists)?;
    // Every file goes into the staged folder, which becomes `out` at the end.
    let out = staged.path();
    let mut models = std::collections::BTreeMap::new();
    for image in dataset.images() {
        let base = out.join(stem(image.image_id));
        let file = |suffix: &str| {
            let mut name = base.as_os_str().to_owned();
            name.push(suffix);
            std::path::PathBuf::from(name)
        };
        let (w, h) = (image.width, image.height);
        let pixels = w as usize * h as usize;
        super::write_file(&file("_color.png"), &dataset.rgb_png_bytes(image)?)?;

        let mut coord = vec![0u8; 3 * pixels];
        let mut ids = vec![BACKGROUND_ID; pixels];
        if !image.objects.is_empty() {
            let mask = dataset.mask(image)?;
            let lf = dataset.location_field(image)?;
            for object in &image.objects {
                let id = u8::try_from(object.instance_id)
                    .ok()
                    .filter(|&id| id != BACKGROUND_ID)
                    .ok_or_else(|| ExportError::Unsupported {
                        format: "NOCS",
                        image_id: image.image_id,
                        reason: format!(
                            "instance id {} does not fit an 8-bit mask with 255 as background",
                            object.instance_id
                        ),
                    })?;
                for (i, _) in mask
                    .ids
                    .iter()
                    .enumerate()
                    .filter(|&(_, &m)| m == object.instance_id)
                {
                    ids[i] = id;
                    coord[3 * i..3 * i + 3].copy_from_slice(&encode_coordinate(lf[i], object.dims));
                }
                models
                    .entry(object.model.id.clone())
                    .or_insert((object.category, object.dims));
            }
        }
        let coord_file = file("_coord.png");
        super::write_file(&coord_file, &super::encode_rgb8(&coord_file, w, h, &coord)?)?;
        let mask_file = file("_mask.png");
        super::write_file(&mask_file, &super::encode_gray8(&mask_file, w, h, &ids)?)?;
        let depth_m = dataset.depth(image)?;
        let depth_mm: Vec<u16> = depth_m
            .iter()
            .map(|&d| {
                (f64::from(d.max(0.0)) * MM_PER_M)
                    .round()
                    .min(f64::from(u16::MAX)) as u16
            })
            .collect();
        let depth_file = file("_depth.png");
        super::write_file(
            &depth_file,
            &super::encode_gray16(&depth_file, w, h, &depth_mm)?,
        )?;
        super::write_file(&file("_meta.txt"), meta_text(image).as_bytes())?;
    }
    for (id, (category, dims)) in &models {
        let diagonal = (dims[0] * dims[0] + dims[1] * dims[1] + dims[2] * dims[2]).sqrt();
        let half: Vec<f64> = dims.iter().map(|d| d / diagonal / 2.0).collect();
        let text = format!(
            "{} {} {}\n{} {} {}\n",
            half[0], half[1], half[2], -half[0], -half[1], -half[2]
        );
        super::write_file(
            &out.join(format!(
                "obj_models/{SUBSET}/{}/{id}/bbox.txt",
                category.name()
            )),
            text.as_bytes(),
        )?;
    }
    staged.commit()?;
    Ok(NocsSummary {
        images: dataset.images().len(),
        models: models.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::coco::tests::fixture;

    #[test]
    fn coordinates_fill_the_unit_cube_with_the_z_flip() {
        let dims = [2.0, 1.0, 2.0]; // diagonal 3
        // The box centre is the cube centre; 127.5 rounds to 128.
        assert_eq!(encode_coordinate([0.0, 0.0, 0.0], dims), [128, 128, 128]);
        // The corner (+1, +0.5, +1) m is at (1/3 + 0.5, 1/6 + 0.5, 1/3 + 0.5) in NOCS units;
        // z is stored flipped.
        let [r, g, b] = encode_coordinate([1.0, 0.5, 1.0], dims);
        let loaded = |v: u8| f64::from(v) / 255.0;
        assert!((loaded(r) - (1.0 / 3.0 + 0.5)).abs() <= 0.5 / 255.0);
        assert!((loaded(g) - (1.0 / 6.0 + 0.5)).abs() <= 0.5 / 255.0);
        assert!(((1.0 - loaded(b)) - (1.0 / 3.0 + 0.5)).abs() <= 0.5 / 255.0);
    }

    #[test]
    fn stems_put_ten_images_per_folder() {
        assert_eq!(stem(0), "train/00000/0000");
        assert_eq!(stem(9), "train/00000/0009");
        assert_eq!(stem(123), "train/00012/0003");
    }

    #[test]
    fn meta_lines_end_in_newlines() {
        let (image, _, _) = fixture();
        assert_eq!(meta_text(&image), "1 1 chair chair-0000\n");
    }
}
