//! The dataset as the simulator reads it: annotations, model points for the metrics, and the
//! location field and mask of one image at a time (fields are large, so they are loaded by the
//! worker that needs them and dropped after).

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::SimulateError;
use super::stage1::ObjectTruth;
use crate::camera::{Intrinsics, Pose};
use crate::dataset::exr::read_location_field;
use crate::dataset::png::decode_mask;
use crate::dataset::{ImageAnnotation, ObjectAnnotation, read_annotations};
use crate::geometry::box_corners;
use crate::seed::{Stream, derive_seed};
use crate::solver::predictions::LocationFieldView;

/// Folder of a dataset's models, OBJ files named `<model.id>.obj`.
pub const MODELS_DIR: &str = "models";

/// Mixes the index of a dataset into the noise seed of its images, so that two datasets given
/// together draw different noise; the first keeps the run seed itself.
const SOURCE_SEED_KEY: u64 = 0x5352_4345;

/// One or more datasets loaded for simulation, their images in order (the first dataset's,
/// then the next one's, ...).
#[derive(Clone, Debug)]
pub struct SimDataset {
    /// The dataset roots, as given.
    pub roots: Vec<PathBuf>,
    /// Every image, in file order, dataset after dataset.
    pub images: Vec<ImageAnnotation>,
    /// For each image, the index of its dataset in `roots`.
    pub image_source: Vec<usize>,
    /// Model points (every `v` line of `models/<id>.obj`) by dataset and model id.
    pub models: BTreeMap<(usize, String), Vec<Vector3<f64>>>,
    /// Models scored with their 8 box corners instead, with the reason (as `synth eval` does),
    /// by `<root>/<model id>`.
    pub model_fallbacks: BTreeMap<String, String>,
}

/// The `v x y z` lines of an OBJ file, the points `synth eval` scores with.
pub fn read_obj_vertices(path: &Path) -> Result<Vec<Vector3<f64>>, String> {
    let text = fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut points = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let mut fields = line.split_whitespace();
        if fields.next() != Some("v") {
            continue;
        }
        let coords: Vec<f64> = fields.take(3).filter_map(|f| f.parse().ok()).collect();
        match coords.as_slice() {
            [x, y, z] if x.is_finite() && y.is_finite() && z.is_finite() => {
                points.push(Vector3::new(*x, *y, *z));
            }
            _ => return Err(format!("{}:{}: bad vertex line", path.display(), i + 1)),
        }
    }
    Ok(points)
}

impl SimDataset {
    /// Reads one dataset.
    pub fn load(root: &Path) -> Result<Self, SimulateError> {
        Self::load_many(&[root.to_owned()])
    }

    /// Reads several datasets (for example one per category) as one: each one's
    /// `annotations.jsonl` and every model its objects use.
    pub fn load_many(roots: &[PathBuf]) -> Result<Self, SimulateError> {
        if roots.is_empty() {
            return Err(SimulateError::InvalidOption {
                name: "dataset",
                reason: "no dataset given".to_owned(),
            });
        }
        let mut dataset = Self {
            roots: roots.to_vec(),
            images: Vec::new(),
            image_source: Vec::new(),
            models: BTreeMap::new(),
            model_fallbacks: BTreeMap::new(),
        };
        for (source, root) in roots.iter().enumerate() {
            let images = read_annotations(root)?;
            if images.iter().all(|i| i.objects.is_empty()) {
                return Err(SimulateError::EmptyDataset { root: root.clone() });
            }
            for object in images.iter().flat_map(|i| &i.objects) {
                let key = (source, object.model.id.clone());
                if dataset.models.contains_key(&key) {
                    continue;
                }
                let path = root
                    .join(MODELS_DIR)
                    .join(format!("{}.obj", object.model.id));
                let fallback = |reason: String, d: &mut Self| {
                    d.model_fallbacks
                        .insert(format!("{}/{}", root.display(), object.model.id), reason);
                    box_corners(&Vector3::from(object.dims)).to_vec()
                };
                let points = match read_obj_vertices(&path) {
                    Ok(points) if !points.is_empty() => points,
                    Ok(_) => fallback(format!("{} has no vertices", path.display()), &mut dataset),
                    Err(reason) => fallback(reason, &mut dataset),
                };
                dataset.models.insert(key, points);
            }
            dataset
                .image_source
                .extend(std::iter::repeat_n(source, images.len()));
            dataset.images.extend(images);
        }
        Ok(dataset)
    }

    /// The roots as one line for reports.
    pub fn describe(&self) -> String {
        self.roots
            .iter()
            .map(|r| r.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Number of objects over all images.
    pub fn object_count(&self) -> usize {
        self.images.iter().map(|i| i.objects.len()).sum()
    }

    /// The root of image `image_index`'s dataset.
    pub fn root_of(&self, image_index: usize) -> &Path {
        &self.roots[self.image_source[image_index]]
    }

    /// The noise seed of image `image_index`'s dataset: the run seed for the first dataset,
    /// `derive_seed(run_seed, Stream::Noise, &[SOURCE_SEED_KEY, k])` for dataset `k > 0`.
    pub fn noise_seed(&self, run_seed: u64, image_index: usize) -> u64 {
        match self.image_source[image_index] {
            0 => run_seed,
            k => derive_seed(run_seed, Stream::Noise, &[SOURCE_SEED_KEY, k as u64]),
        }
    }

    /// The model points of an object of image `image_index`.
    pub fn model_points(&self, image_index: usize, object: &ObjectAnnotation) -> &[Vector3<f64>] {
        self.models
            .get(&(self.image_source[image_index], object.model.id.clone()))
            .map_or(&[], Vec::as_slice)
    }

    /// The ground truth of one object of image `image_index`.
    pub fn truth(&self, image_index: usize, object: &ObjectAnnotation) -> ObjectTruth<'_> {
        let image = &self.images[image_index];
        ObjectTruth {
            image_id: image.image_id,
            instance_id: object.instance_id,
            category: object.category,
            intrinsics: intrinsics_of(image),
            pose: pose_of(object),
            dims: Vector3::from(object.dims),
            gt_box: object.bbox_visible.unwrap_or(object.bbox_amodal),
            model_points: self.model_points(image_index, object),
        }
    }

    /// The median focal length over the images in millimetres on the 32 mm sensor (the paper's
    /// best constant focal length, there the training set's median).
    pub fn median_f_mm(&self) -> f64 {
        let values: Vec<f64> = self.images.iter().map(|i| i.f_mm).collect();
        crate::metrics::median(&values).unwrap_or(f64::NAN)
    }
}

/// The annotated intrinsics of an image.
pub fn intrinsics_of(image: &ImageAnnotation) -> Intrinsics {
    Intrinsics {
        f_px: image.f_px,
        cx: image.k[0][2],
        cy: image.k[1][2],
        width: image.width,
        height: image.height,
    }
}

/// The annotated pose of an object (`R` as written, not re-orthonormalised).
pub fn pose_of(object: &ObjectAnnotation) -> Pose {
    let m = Matrix3::from_fn(|r, c| object.rotation[r][c]);
    Pose::new(Rotation3::from_matrix_unchecked(m), Vector3::from(object.t))
}

/// A location field and instance mask in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadedField {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Object-frame XYZ per pixel, row-major.
    pub xyz: Vec<[f32; 3]>,
    /// Instance id per pixel, row-major.
    pub mask: Vec<u16>,
}

impl LoadedField {
    /// The view Stage-2 sampling takes.
    pub fn view(&self) -> LocationFieldView<'_> {
        LocationFieldView {
            width: self.width,
            height: self.height,
            xyz: &self.xyz,
            mask: &self.mask,
        }
    }
}

/// Reads an image's location field and mask, checking that their sizes agree with the
/// annotation.
pub fn load_field(root: &Path, image: &ImageAnnotation) -> Result<LoadedField, SimulateError> {
    let lf_path = root.join(&image.lf);
    let (lw, lh, xyz) = read_location_field(&lf_path)?;
    let mask_path = root.join(&image.mask);
    let (mw, mh, ids) = decode_mask(&mask_path)?;
    for (path, w, h) in [(&lf_path, lw, lh), (&mask_path, mw, mh)] {
        if (w, h) != (image.width, image.height) {
            return Err(SimulateError::SizeMismatch {
                path: path.clone(),
                actual_width: w,
                actual_height: h,
                width: image.width,
                height: image.height,
            });
        }
    }
    let mask = ids
        .into_iter()
        .map(|id| u16::try_from(id).unwrap_or(u16::MAX))
        .collect();
    Ok(LoadedField {
        width: lw as usize,
        height: lh as usize,
        xyz,
        mask,
    })
}
