//! The dataset as the simulator reads it: annotations, each image's camera, model points for
//! the metrics, and the location field and mask of one image at a time (fields are large, so
//! they are loaded by the worker that needs them and dropped after).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::SimulateError;
use super::stage1::{ImageCamera, ObjectTruth};
use crate::camera::CameraError;
use crate::dataset::{
    Dataset, ImageAnnotation, ObjectAnnotation, SampleFile, read_location_field_exr, read_mask_png,
    sample_path,
};
use crate::geometry::box_corners;
use crate::seed::{Stream, derive_seed};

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
    /// For each image, its camera: the pinhole of [`ImageAnnotation::intrinsics`] for a
    /// square-pixel pinhole image, the full [`ImageAnnotation::camera`] otherwise.
    pub cameras: Vec<ImageCamera>,
    /// Model points (every `v` line of the model's OBJ) by dataset and model id.
    pub models: BTreeMap<(usize, String), Vec<Vector3<f64>>>,
    /// Models scored with their 8 box corners instead, with the reason (as `synth eval` does),
    /// by `<root>/<model id>`.
    pub model_fallbacks: BTreeMap<String, String>,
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
            cameras: Vec::new(),
            models: BTreeMap::new(),
            model_fallbacks: BTreeMap::new(),
        };
        for (source, root) in roots.iter().enumerate() {
            let opened = Dataset::open(root)?;
            if opened.images().iter().all(|i| i.objects.is_empty()) {
                return Err(SimulateError::EmptyDataset { root: root.clone() });
            }
            for image in opened.images() {
                dataset.cameras.push(image_camera(image).map_err(|source| {
                    SimulateError::InvalidCamera {
                        root: root.clone(),
                        image_id: image.image_id,
                        source,
                    }
                })?);
            }
            for image in opened.images() {
                for object in &image.objects {
                    let key = (source, object.model.id.clone());
                    if dataset.models.contains_key(&key) {
                        continue;
                    }
                    let fallback = |reason: String, d: &mut Self| {
                        d.model_fallbacks
                            .insert(format!("{}/{}", root.display(), object.model.id), reason);
                        box_corners(&Vector3::from(object.dims)).to_vec()
                    };
                    let points = match opened.model_points(image.image_id, &object.model.id) {
                        Ok(points) if !points.is_empty() => points,
                        Ok(_) => {
                            let path = opened
                                .model_path(image.image_id, &object.model.id)
                                .unwrap_or_default();
                            fallback(format!("{} has no vertices", path.display()), &mut dataset)
                        }
                        Err(reason) => fallback(reason.to_string(), &mut dataset),
                    };
                    dataset.models.insert(key, points);
                }
            }
            let images = opened.images().to_vec();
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
            camera: self.cameras[image_index],
            pose: object.pose(),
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

/// The camera the simulator projects an image through: the pinhole (bit for bit the
/// arithmetic of [`ImageAnnotation::intrinsics`]) when the image has square pixels, no skew
/// and no distortion, its full camera otherwise.
pub fn image_camera(image: &ImageAnnotation) -> Result<ImageCamera, CameraError> {
    if image.is_square_pinhole() {
        Ok(ImageCamera::Pinhole(image.intrinsics()))
    } else {
        image.camera().map(ImageCamera::Full)
    }
}

pub use crate::predictions::LoadedField;

/// Reads an image's location field and mask (paths resolved inside `root`), checking that
/// their sizes agree with the annotation.
pub fn load_field(root: &Path, image: &ImageAnnotation) -> Result<LoadedField, SimulateError> {
    let (w, h) = (image.width, image.height);
    let xyz = read_location_field_exr(&sample_path(root, image, SampleFile::LocationField)?, w, h)?;
    let mask = read_mask_png(&sample_path(root, image, SampleFile::Mask)?, w, h)?;
    Ok(LoadedField::from_read(w, h, xyz, mask))
}
