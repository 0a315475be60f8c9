//! Turning a rendered frame into one dataset sample: the annotation record, the composited RGB
//! image, the depth map and the encoded files. Pure CPU, no GPU and no file system.

use std::sync::Arc;

use nalgebra::Vector3;

use crate::camera::{CameraModel, Pose};
use crate::category::Category;
use crate::dataset::annotation::is_occluded;
use crate::dataset::exr::{self, LfEncoding};
use crate::dataset::{
    DatasetError, DistractorAnnotation, ImageAnnotation, ModelRef, ObjectAnnotation,
    RandomisationRecord, png,
};
use crate::generate::effects::{apply_camera_response, blur_and_noise, jpeg_round_trip};
use crate::geometry::{Box2, box_corners, project_box_corners_through, vector19};
use crate::mesh::Mesh;
use crate::render::RenderedFrame;
use crate::scene::{SensorEffects, SensorNoise};

pub use crate::dataset::annotation::OCCLUDED_BELOW_VISIB_FRACT;
pub use crate::geometry::visible_box;

/// One object of a sample as it was placed.
#[derive(Clone, Debug)]
pub struct PlacedObject {
    /// 1-based id in the instance mask.
    pub instance_id: u32,
    /// Category.
    pub category: Category,
    /// Model id and source.
    pub model: ModelRef,
    /// The model's mesh (canonical frame).
    pub mesh: Arc<Mesh>,
    /// The model's 3D box dimensions in metres.
    pub dims: Vector3<f64>,
    /// Object to camera.
    pub camera_from_object: Pose,
}

/// One distractor of a sample as it was placed (`[distractors]`).
#[derive(Clone, Debug)]
pub struct PlacedDistractor {
    /// Its value in the instance mask, above every target's.
    pub instance_id: u32,
    /// `procedural` or `primitive`.
    pub kind: &'static str,
    /// The category of a procedural distractor.
    pub category: Option<Category>,
    /// The shape name of a primitive.
    pub shape: Option<&'static str>,
    /// Model id and source.
    pub model: ModelRef,
    /// The 3D box dimensions in metres.
    pub dims: Vector3<f64>,
    /// Object to camera.
    pub camera_from_object: Pose,
    /// Whether it was placed between the camera and the targets.
    pub in_front: bool,
}

/// Relative paths of a sample's files inside the dataset root.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SamplePaths {
    /// `rgb/{i:06}.png`
    pub rgb: String,
    /// `lf/{i:06}.exr`
    pub lf: String,
    /// `mask/{i:06}.png`
    pub mask: String,
    /// `depth/{i:06}.exr`
    pub depth: String,
}

impl SamplePaths {
    /// The paths of sample `image_id`.
    pub fn of(image_id: u64) -> Self {
        Self {
            rgb: format!("rgb/{image_id:06}.png"),
            lf: format!("lf/{image_id:06}.exr"),
            mask: format!("mask/{image_id:06}.png"),
            depth: format!("depth/{image_id:06}.exr"),
        }
    }
}

/// A sample's encoded files and its annotation.
#[derive(Clone, Debug)]
pub struct EncodedSample {
    /// The annotation record.
    pub annotation: ImageAnnotation,
    /// `(relative path, bytes)` of each file.
    pub files: Vec<(String, Vec<u8>)>,
}

/// Everything needed to assemble a sample from its frame.
pub struct SampleInput<'a> {
    /// Index of the sample in its run.
    pub image_id: u64,
    /// The sample's RNG seed.
    pub seed: u64,
    /// The camera.
    pub camera: CameraModel,
    /// The rendered frame.
    pub frame: &'a RenderedFrame,
    /// The background image, sRGB8 RGB, `width * height * 3` bytes.
    pub background_rgb: &'a [u8],
    /// The objects, in instance-id order.
    pub objects: &'a [PlacedObject],
    /// The distractors, in instance-id order after the objects; empty without `[distractors]`.
    pub distractors: &'a [PlacedDistractor],
}

/// What domain randomisation does to a sample besides its background: blur and noise on the
/// RGB image, and the records its annotation carries. [`Default`] changes nothing.
#[derive(Clone, Debug, Default)]
pub struct SampleRandomisation<'a> {
    /// Gaussian blur of the composited RGB image, standard deviation in pixels.
    pub blur_sigma_px: Option<f64>,
    /// Sensor noise added after the blur.
    pub noise: Option<SensorNoise>,
    /// The image-level record (background photo, blur, noise); `None` when nothing was used.
    pub record: Option<RandomisationRecord>,
    /// Per object (instance-id order): the albedo factors it was rendered with, if jittered.
    pub albedo_scales: &'a [Option<[f64; 3]>],
    /// The camera response (`[sensor]`): exposure, white balance and vignetting before the
    /// blur, the JPEG round trip after the noise.
    pub sensor: SensorEffects,
}

/// Depth per pixel, exact from the location field and the pose of the pixel's object or
/// distractor: `(R X + t).z` in f64, stored as f32; 0 on the background (and the environment).
pub fn depth_from_location_field(
    frame: &RenderedFrame,
    objects: &[PlacedObject],
    distractors: &[PlacedDistractor],
) -> Vec<f32> {
    let poses: Vec<(u32, &Pose)> = objects
        .iter()
        .map(|o| (o.instance_id, &o.camera_from_object))
        .chain(
            distractors
                .iter()
                .map(|d| (d.instance_id, &d.camera_from_object)),
        )
        .collect();
    frame
        .instance_ids
        .iter()
        .zip(&frame.points_in_object)
        .map(|(&id, p)| {
            poses
                .iter()
                .find(|(k, _)| *k == id && id != 0)
                .map_or(0.0, |(_, pose)| {
                    let x = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                    pose.transform(&x).z as f32
                })
        })
        .collect()
}

/// Pixels of `instance_id` in the mask, its count rendered alone (`frame.px_count_all[slot]`,
/// the mask count where the frame has none) and their ratio (0 when none is rendered).
fn visibility(frame: &RenderedFrame, slot: usize, instance_id: u32) -> (u64, u64, f64) {
    let px_count_visib = frame
        .instance_ids
        .iter()
        .filter(|&&id| id == instance_id)
        .count() as u64;
    let px_count_all = frame
        .px_count_all
        .get(slot)
        .copied()
        .unwrap_or(px_count_visib);
    let visib_fract = if px_count_all > 0 {
        px_count_visib as f64 / px_count_all as f64
    } else {
        0.0
    };
    (px_count_visib, px_count_all, visib_fract)
}

/// The annotation records of a sample's distractors; `first_slot` is the first distractor's
/// index among the frame's objects (the number of targets).
pub fn annotate_distractors(
    frame: &RenderedFrame,
    distractors: &[PlacedDistractor],
    first_slot: usize,
) -> Vec<DistractorAnnotation> {
    distractors
        .iter()
        .enumerate()
        .map(|(k, d)| {
            let (px_count_visib, px_count_all, visib_fract) =
                visibility(frame, first_slot + k, d.instance_id);
            DistractorAnnotation {
                instance_id: d.instance_id,
                distractor: true,
                kind: d.kind.to_owned(),
                category: d.category,
                shape: d.shape.map(str::to_owned),
                model: d.model.clone(),
                rotation: d.camera_from_object.rotation_rows(),
                t: d.camera_from_object.translation.into(),
                dims: d.dims.into(),
                in_front: d.in_front,
                bbox_visible: visible_box(&frame.instance_ids, frame.width, d.instance_id),
                px_count_all,
                px_count_visib,
                visib_fract,
            }
        })
        .collect()
}

/// The amodal box: the extent of the projected mesh vertices in front of the camera (and
/// inside its lens's valid field).
pub fn amodal_box(camera: &CameraModel, pose: &Pose, mesh: &Mesh) -> Option<Box2> {
    Box2::from_points(mesh.positions.iter().filter_map(|p| {
        let x = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        camera.project(&pose.transform(&x)).map(|uv| [uv.x, uv.y])
    }))
}

/// Why a sample could not be assembled.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SampleError {
    /// A box corner lies behind the camera (or beyond its lens's valid field), so the
    /// 19-vector is undefined.
    #[error(
        "sample {image_id}: a 3D box corner of object {instance_id} is behind the camera or \
         outside its lens's field"
    )]
    CornerBehindCamera {
        /// The sample.
        image_id: u64,
        /// The object.
        instance_id: u32,
    },
    /// Encoding failed.
    #[error(transparent)]
    Encode(#[from] DatasetError),
    /// The JPEG round trip of `[sensor]` failed.
    #[error("sample {image_id}: JPEG round trip: {detail}")]
    Jpeg {
        /// The sample.
        image_id: u64,
        /// The codec's message.
        detail: String,
    },
}

/// Builds the annotation record of a sample.
pub fn annotate(
    input: &SampleInput<'_>,
    paths: &SamplePaths,
) -> Result<ImageAnnotation, SampleError> {
    let SampleInput {
        image_id,
        seed,
        camera,
        frame,
        objects,
        distractors,
        ..
    } = input;
    let mut annotations = Vec::with_capacity(objects.len());
    for (k, object) in objects.iter().enumerate() {
        let pose = &object.camera_from_object;
        let corners_3d = box_corners(&object.dims);
        let corners_2d = project_box_corners_through(camera, pose, &object.dims).ok_or(
            SampleError::CornerBehindCamera {
                image_id: *image_id,
                instance_id: object.instance_id,
            },
        )?;
        let (px_count_visib, px_count_all, visib_fract) = visibility(frame, k, object.instance_id);
        let bbox_amodal = amodal_box(camera, pose, &object.mesh)
            .or_else(|| Box2::from_points(corners_2d))
            .unwrap_or(Box2::from([0.0; 4]));
        annotations.push(ObjectAnnotation {
            instance_id: object.instance_id,
            category: object.category,
            model: object.model.clone(),
            rotation: pose.rotation_rows(),
            t: pose.translation.into(),
            dims: object.dims.into(),
            box_corners_3d: corners_3d.map(Into::into),
            box_corners_2d: corners_2d,
            vector19: vector19(&corners_2d, &object.dims).to_vec(),
            bbox_visible: visible_box(&frame.instance_ids, frame.width, object.instance_id),
            bbox_amodal,
            px_count_all,
            px_count_visib,
            visib_fract,
            truncated: !bbox_amodal.is_inside_image(camera.width(), camera.height()),
            occluded: is_occluded(visib_fract, OCCLUDED_BELOW_VISIB_FRACT),
            albedo_scale: None,
        });
    }
    Ok(ImageAnnotation {
        image_id: *image_id,
        rgb: paths.rgb.clone(),
        lf: paths.lf.clone(),
        mask: paths.mask.clone(),
        depth: paths.depth.clone(),
        width: camera.width(),
        height: camera.height(),
        f_px: camera.f_px(),
        f_mm: camera.f_mm(),
        k: camera.k_rows(),
        distortion: Some(*camera.distortion()).filter(|d| !d.is_none()),
        seed: *seed,
        objects: annotations,
        distractors: annotate_distractors(frame, distractors, objects.len()),
        randomisation: None,
        environment: None,
    })
}

/// The RGB image: rendered objects over the background, by the rendered alpha (the fraction of
/// the pixel the objects cover). Without anti-aliasing the alpha is 1 exactly where the mask
/// is set and 0 elsewhere, so the objects' pixels replace the background's; with it, edge
/// pixels blend the premultiplied object colour over the background in linear light.
pub fn composite_rgb(frame: &RenderedFrame, background_rgb: &[u8]) -> Vec<u8> {
    let mut rgb = background_rgb.to_vec();
    let decode = crate::render::srgb_decode_table();
    for (i, rendered) in frame.color_srgb.chunks_exact(4).enumerate() {
        match rendered[3] {
            0 => {}
            255 => rgb[3 * i..3 * i + 3].copy_from_slice(&rendered[..3]),
            alpha => {
                let behind = 1.0 - f32::from(alpha) / 255.0;
                for c in 0..3 {
                    let linear = decode[usize::from(rendered[c])]
                        + behind * decode[usize::from(rgb[3 * i + c])];
                    rgb[3 * i + c] = crate::render::srgb_encode(linear);
                }
            }
        }
    }
    rgb
}

/// A sample assembled from its frame, before encoding: the annotation (with randomisation
/// records and albedo factors), the composited RGB image and the depth map.
#[derive(Clone, Debug)]
pub struct AssembledSample {
    /// The annotation record.
    pub annotation: ImageAnnotation,
    /// The RGB image, sRGB8, `width * height * 3` bytes, blurred and noised as drawn.
    pub rgb: Vec<u8>,
    /// Depth in metres per pixel, 0 on the background (see [`depth_from_location_field`]).
    pub depth_m: Vec<f32>,
}

/// Assembles a sample from its frame. `randomisation` changes the RGB image (blur, then noise,
/// after compositing) and adds its records to the annotation; the location field, mask and
/// depth never depend on it.
pub fn assemble_sample(
    input: &SampleInput<'_>,
    randomisation: &SampleRandomisation<'_>,
) -> Result<AssembledSample, SampleError> {
    let paths = SamplePaths::of(input.image_id);
    let mut annotation = annotate(input, &paths)?;
    annotation.randomisation = randomisation.record.clone();
    for (object, scale) in annotation
        .objects
        .iter_mut()
        .zip(randomisation.albedo_scales)
    {
        object.albedo_scale = *scale;
    }
    let frame = input.frame;
    let (w, h) = (frame.width, frame.height);
    let mut rgb = composite_rgb(frame, input.background_rgb);
    apply_camera_response(&mut rgb, w, h, &randomisation.sensor);
    blur_and_noise(
        &mut rgb,
        w,
        h,
        randomisation.blur_sigma_px,
        randomisation.noise,
    );
    if let Some(quality) = randomisation.sensor.jpeg_quality {
        rgb = jpeg_round_trip(&rgb, w, h, quality).map_err(|e| SampleError::Jpeg {
            image_id: input.image_id,
            detail: e.to_string(),
        })?;
    }
    let depth_m = depth_from_location_field(frame, input.objects, input.distractors);
    Ok(AssembledSample {
        annotation,
        rgb,
        depth_m,
    })
}

/// Encodes a sample's four files as the on-disk layout stores them: `(relative path, bytes)`
/// of the RGB PNG, location-field EXR, mask PNG and depth EXR of a `(width, height)` image, at
/// the paths its annotation names. `points_in_object` and `instance_ids` are the frame's, row-major `width * height`.
pub fn encode_files(
    (w, h): (u32, u32),
    annotation: &ImageAnnotation,
    rgb: &[u8],
    points_in_object: &[[f32; 3]],
    instance_ids: &[u32],
    depth_m: Vec<f32>,
    lf_encoding: LfEncoding,
) -> Result<Vec<(String, Vec<u8>)>, DatasetError> {
    Ok(vec![
        (annotation.rgb.clone(), png::encode_rgb(w, h, rgb)?),
        (
            annotation.lf.clone(),
            exr::encode_location_field_with(
                w,
                h,
                points_in_object,
                &instance_ids.iter().map(|&id| id != 0).collect::<Vec<_>>(),
                lf_encoding,
            )?,
        ),
        (
            annotation.mask.clone(),
            png::encode_mask(w, h, instance_ids)?,
        ),
        (
            annotation.depth.clone(),
            exr::encode_depth(w, h, depth_m, lf_encoding.compression)?,
        ),
    ])
}

/// Assembles and encodes a sample ([`assemble_sample`], then [`encode_files`]).
pub fn encode_sample(
    input: &SampleInput<'_>,
    lf_encoding: LfEncoding,
    randomisation: &SampleRandomisation<'_>,
) -> Result<EncodedSample, SampleError> {
    let AssembledSample {
        annotation,
        rgb,
        depth_m,
    } = assemble_sample(input, randomisation)?;
    let frame = input.frame;
    let files = encode_files(
        (frame.width, frame.height),
        &annotation,
        &rgb,
        &frame.points_in_object,
        &frame.instance_ids,
        depth_m,
        lf_encoding,
    )?;
    Ok(EncodedSample { annotation, files })
}
