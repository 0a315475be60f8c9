//! [`Dataset`]: the one reader of a synth dataset. Opening one reads and validates
//! `manifest.json` (typed, the occlusion threshold as a number) and `annotations.jsonl`, and
//! checks that every path they name stays inside the root and every model an annotation uses
//! is listed. The sample files are read on demand, each decode bounded by the annotated image
//! size before anything is allocated; the models are read through the one OBJ reader in
//! [`crate::mesh::obj`].
//!
//! The path-level readers ([`read_rgb_png`], [`read_mask_png`], [`read_location_field_exr`],
//! [`read_depth_exr`]) are public for callers that hold a path and an expected size but no
//! dataset (a run being resumed, a predictions file).

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use image::RgbImage;
use nalgebra::Vector3;

use super::manifest::{MANIFEST_FORMAT_VERSION, Manifest, ModelInfo};
use super::paths::{UnsafePath, resolve_inside_real};
use super::{
    ANNOTATIONS_FILE, DatasetError, ImageAnnotation, MANIFEST_FILE, read_annotation_lines,
    read_manifest,
};
use crate::mesh::Mesh;

/// The EXR channel depth maps are stored in.
pub const DEPTH_CHANNEL: &str = "Y";

/// Bytes per pixel a bounded PNG decode may allocate: 16-bit RGBA, the widest colour type.
const PNG_MAX_BYTES_PER_PX: u64 = 8;

/// Slack on a bounded decode's allocation limit, for the decoder's own buffers.
const DECODE_SLACK_BYTES: u64 = 1 << 20;

/// One of the four files of a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleFile {
    /// `rgb`: the 8-bit RGB PNG.
    Rgb,
    /// `lf`: the location-field EXR.
    LocationField,
    /// `mask`: the instance-mask PNG.
    Mask,
    /// `depth`: the depth EXR.
    Depth,
}

impl SampleFile {
    /// All four, in annotation field order.
    pub const ALL: [SampleFile; 4] = [
        SampleFile::Rgb,
        SampleFile::LocationField,
        SampleFile::Mask,
        SampleFile::Depth,
    ];

    /// The annotation field that names the file.
    pub fn field(self) -> &'static str {
        match self {
            SampleFile::Rgb => "rgb",
            SampleFile::LocationField => "lf",
            SampleFile::Mask => "mask",
            SampleFile::Depth => "depth",
        }
    }

    /// The file's path relative to the dataset root, as the annotation writes it.
    pub fn of(self, image: &ImageAnnotation) -> &str {
        match self {
            SampleFile::Rgb => &image.rgb,
            SampleFile::LocationField => &image.lf,
            SampleFile::Mask => &image.mask,
            SampleFile::Depth => &image.depth,
        }
    }
}

/// An instance mask: per pixel the `instance_id` of the object seen there, 0 for background.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InstanceMask {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Ids, row-major.
    pub ids: Vec<u32>,
}

impl InstanceMask {
    /// The id at column `x`, row `y`; 0 outside the image.
    pub fn id_at(&self, x: i64, y: i64) -> u32 {
        if x < 0 || y < 0 || x >= i64::from(self.width) || y >= i64::from(self.height) {
            return 0;
        }
        self.ids[y as usize * self.width as usize + x as usize]
    }

    /// Row-major membership of one instance.
    pub fn select(&self, instance_id: u32) -> Vec<bool> {
        self.ids.iter().map(|&id| id == instance_id).collect()
    }
}

/// Every file of one sample, decoded and checked against the annotated size.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleFiles {
    /// The RGB image.
    pub rgb: RgbImage,
    /// The instance mask.
    pub mask: InstanceMask,
    /// Object-frame XYZ per pixel (metres), row-major.
    pub location_field: Vec<[f32; 3]>,
    /// Camera z per pixel (metres), 0 for background, row-major.
    pub depth: Vec<f32>,
}

/// One model of a dataset: its manifest entry and its mesh.
#[derive(Clone, Debug)]
pub struct DatasetModel {
    /// The manifest's entry.
    pub info: ModelInfo,
    /// The mesh of `info.file` (canonical object frame, metres). Where the file has no normals,
    /// each vertex gets the area-weighted average of its faces' normals (vertices are never
    /// split, so the exports keep the file's vertices).
    pub mesh: Mesh,
}

/// A dataset opened for reading (see the module docs).
#[derive(Clone, Debug)]
pub struct Dataset {
    root: PathBuf,
    real_root: PathBuf,
    manifest: Manifest,
    occluded_below_visib_fract: f64,
    images: Vec<ImageAnnotation>,
    lines: Vec<usize>,
}

impl Dataset {
    /// Opens the dataset at `root`: reads and validates `manifest.json` and every line of
    /// `annotations.jsonl`, checks that every path they name stays inside `root` and that
    /// every model an annotation uses is in the manifest.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let manifest = read_manifest(root)?;
        let real_root = fs::canonicalize(root).map_err(|source| DatasetError::Io {
            path: root.to_owned(),
            source,
        })?;
        let occluded_below_visib_fract = validate_manifest(root, &manifest)?;
        let (lines, images): (Vec<usize>, Vec<ImageAnnotation>) =
            read_annotation_lines(root)?.into_iter().unzip();
        let dataset = Self {
            root: root.to_owned(),
            real_root,
            manifest,
            occluded_below_visib_fract,
            images,
            lines,
        };
        for (index, image) in dataset.images.iter().enumerate() {
            for file in SampleFile::ALL {
                dataset.resolve_sample(index, file)?;
            }
            for object in &image.objects {
                dataset.model_info(image.image_id, &object.model.id)?;
            }
        }
        for model in &dataset.manifest.models {
            dataset.resolve_manifest_path(&model.file, "models[].file")?;
            for texture in &model.textures {
                dataset.resolve_manifest_path(texture, "models[].textures")?;
            }
        }
        Ok(dataset)
    }

    /// The dataset root, as given.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The occlusion threshold the manifest records: an object is `occluded` when its
    /// `visib_fract` is below it.
    pub fn occluded_below_visib_fract(&self) -> f64 {
        self.occluded_below_visib_fract
    }

    /// Every image record of `annotations.jsonl`, in file order.
    pub fn images(&self) -> &[ImageAnnotation] {
        &self.images
    }

    /// The 1-based line of `annotations.jsonl` that holds image record `index`.
    pub fn line_of(&self, index: usize) -> Option<usize> {
        self.lines.get(index).copied()
    }

    /// The manifest's entry for a model an image uses.
    pub fn model_info(&self, image_id: u64, model_id: &str) -> Result<&ModelInfo, DatasetError> {
        self.manifest
            .models
            .iter()
            .find(|m| m.id == model_id)
            .ok_or_else(|| DatasetError::UnknownModel {
                manifest: self.root.join(MANIFEST_FILE),
                image_id,
                model_id: model_id.to_owned(),
            })
    }

    /// The path of one file of image record `index`, resolved inside the root.
    pub fn sample_path(&self, index: usize, file: SampleFile) -> Result<PathBuf, DatasetError> {
        self.resolve_sample(index, file)
    }

    /// The path of one file of `image` (a record of this dataset), resolved inside the root
    /// (again: [`Dataset::open`] checked every path, this catches a symlink changed since).
    pub fn file_path(
        &self,
        image: &ImageAnnotation,
        file: SampleFile,
    ) -> Result<PathBuf, DatasetError> {
        resolve_inside_real(&self.root, &self.real_root, file.of(image)).map_err(|reason| {
            DatasetError::UnsafePath {
                file: self.root.join(ANNOTATIONS_FILE),
                line: None,
                field: format!("image {}: {}", image.image_id, file.field()),
                reason,
            }
        })
    }

    /// The RGB image of `image`, checked against the recorded size.
    pub fn rgb(&self, image: &ImageAnnotation) -> Result<RgbImage, DatasetError> {
        let path = self.file_path(image, SampleFile::Rgb)?;
        read_rgb_png(&path, image.width, image.height)
    }

    /// The bytes of `image`'s RGB PNG as stored (for exports that copy it): a regular file
    /// inside the root whose header has the recorded size, of at most what a PNG of that size
    /// can take.
    pub fn rgb_png_bytes(&self, image: &ImageAnnotation) -> Result<Vec<u8>, DatasetError> {
        let path = self.file_path(image, SampleFile::Rgb)?;
        read_png_bytes_sized(&path, image.width, image.height)
    }

    /// The instance mask of `image`, checked against the recorded size.
    pub fn mask(&self, image: &ImageAnnotation) -> Result<InstanceMask, DatasetError> {
        let path = self.file_path(image, SampleFile::Mask)?;
        read_mask_png(&path, image.width, image.height)
    }

    /// The location field of `image`: per pixel object XYZ in metres, row-major.
    pub fn location_field(&self, image: &ImageAnnotation) -> Result<Vec<[f32; 3]>, DatasetError> {
        let path = self.file_path(image, SampleFile::LocationField)?;
        read_location_field_exr(&path, image.width, image.height)
    }

    /// The depth map of `image`: camera z in metres per pixel, 0 for background, row-major.
    pub fn depth(&self, image: &ImageAnnotation) -> Result<Vec<f32>, DatasetError> {
        let path = self.file_path(image, SampleFile::Depth)?;
        read_depth_exr(&path, image.width, image.height)
    }

    /// Every file of `image`: RGB, location field, mask and depth, each size-checked.
    pub fn sample_files(&self, image: &ImageAnnotation) -> Result<SampleFiles, DatasetError> {
        Ok(SampleFiles {
            rgb: self.rgb(image)?,
            mask: self.mask(image)?,
            location_field: self.location_field(image)?,
            depth: self.depth(image)?,
        })
    }

    /// The models the annotations use, by id (sorted), each read once through
    /// [`crate::mesh::obj::read_obj`].
    pub fn models(&self) -> Result<BTreeMap<String, DatasetModel>, DatasetError> {
        let mut models = BTreeMap::new();
        for image in &self.images {
            for object in &image.objects {
                if models.contains_key(&object.model.id) {
                    continue;
                }
                let info = self.model_info(image.image_id, &object.model.id)?.clone();
                let mesh = self.read_model_mesh(&info)?;
                models.insert(object.model.id.clone(), DatasetModel { info, mesh });
            }
        }
        Ok(models)
    }

    /// The model file of a model id, resolved inside the root.
    pub fn model_path(&self, image_id: u64, model_id: &str) -> Result<PathBuf, DatasetError> {
        let info = self.model_info(image_id, model_id)?;
        self.resolve_manifest_path(&info.file, "models[].file")
    }

    /// The points of every `v` line of a model's OBJ, in file order: the points the pose
    /// metrics score with ([`crate::mesh::obj::read_obj_vertices`]).
    pub fn model_points(
        &self,
        image_id: u64,
        model_id: &str,
    ) -> Result<Vec<Vector3<f64>>, DatasetError> {
        let path = self.model_path(image_id, model_id)?;
        check_regular_file(&path)?;
        crate::mesh::obj::read_obj_vertices(&path, Some(&self.root))
            .map_err(|e| DatasetError::Model(Box::new(e)))
    }

    fn read_model_mesh(&self, info: &ModelInfo) -> Result<Mesh, DatasetError> {
        let path = self.resolve_manifest_path(&info.file, "models[].file")?;
        check_regular_file(&path)?;
        let mut mesh = crate::mesh::obj::read_obj(&path, Some(&self.root))
            .map_err(|e| DatasetError::Model(Box::new(e)))?
            .mesh;
        if mesh.normals.len() != mesh.positions.len() {
            mesh.normals = smooth_vertex_normals(&mesh);
        }
        mesh.validate()
            .map_err(|source| DatasetError::InvalidModel { path, source })?;
        Ok(mesh)
    }

    fn resolve_sample(&self, index: usize, file: SampleFile) -> Result<PathBuf, DatasetError> {
        let image = &self.images[index];
        resolve_inside_real(&self.root, &self.real_root, file.of(image)).map_err(|reason| {
            DatasetError::UnsafePath {
                file: self.root.join(ANNOTATIONS_FILE),
                line: self.line_of(index),
                field: file.field().to_owned(),
                reason,
            }
        })
    }

    fn resolve_manifest_path(&self, relative: &str, field: &str) -> Result<PathBuf, DatasetError> {
        resolve_inside_real(&self.root, &self.real_root, relative).map_err(|reason| {
            DatasetError::UnsafePath {
                file: self.root.join(MANIFEST_FILE),
                line: None,
                field: field.to_owned(),
                reason,
            }
        })
    }
}

/// Area-weighted vertex normals (unit; `+z` for vertices no face with area touches).
fn smooth_vertex_normals(mesh: &Mesh) -> Vec<[f32; 3]> {
    let point = |i: u32| {
        let p = mesh.positions[i as usize];
        Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
    };
    let mut sums = vec![Vector3::<f64>::zeros(); mesh.positions.len()];
    for tri in &mesh.triangles {
        if tri.iter().any(|&i| i as usize >= mesh.positions.len()) {
            continue;
        }
        let (a, b, c) = (point(tri[0]), point(tri[1]), point(tri[2]));
        // The cross product's length is twice the area: the weighting comes for free.
        let n = (b - a).cross(&(c - a));
        for &i in tri {
            sums[i as usize] += n;
        }
    }
    sums.into_iter()
        .map(|n| {
            let n = n.try_normalize(0.0).unwrap_or(Vector3::z());
            [n.x as f32, n.y as f32, n.z as f32]
        })
        .collect()
}

/// Checks what a dataset's readers rely on in a parsed manifest; returns the occlusion
/// threshold.
pub fn validate_manifest(root: &Path, manifest: &Manifest) -> Result<f64, DatasetError> {
    let invalid = |problem: String| DatasetError::InvalidManifest {
        path: root.join(MANIFEST_FILE),
        problem,
    };
    if manifest.webdataset.is_some() {
        return Err(invalid(
            "a webdataset run (its samples are in samples-*.tar shards, see \
             docs/webdataset.md); synth reads back the directory layout only: generate the \
             run without --format webdataset to check, export or preview it"
                .to_owned(),
        ));
    }
    if manifest.format_version > MANIFEST_FORMAT_VERSION {
        return Err(invalid(format!(
            "format_version {} is newer than the {MANIFEST_FORMAT_VERSION} this synth reads",
            manifest.format_version
        )));
    }
    manifest
        .conventions
        .occluded_below_visib_fract()
        .ok_or_else(|| {
            invalid(format!(
                "conventions.occluded is {:?}, not \"visib_fract < X\" with X in [0, 1]",
                manifest.conventions.occluded
            ))
        })
}

/// The path of one file of `image` under `root`, resolved inside it (for a record read
/// without a [`Dataset`]; the error names the field, not the line).
pub fn sample_path(
    root: &Path,
    image: &ImageAnnotation,
    file: SampleFile,
) -> Result<PathBuf, DatasetError> {
    super::resolve_inside(root, file.of(image)).map_err(|reason: UnsafePath| {
        DatasetError::UnsafePath {
            file: root.join(ANNOTATIONS_FILE),
            line: None,
            field: format!("image {}: {}", image.image_id, file.field()),
            reason,
        }
    })
}

/// Every file of `image` under `root` (see [`Dataset::sample_files`]), for a record read
/// without a [`Dataset`].
pub fn read_sample_files(
    root: &Path,
    image: &ImageAnnotation,
) -> Result<SampleFiles, DatasetError> {
    let (w, h) = (image.width, image.height);
    Ok(SampleFiles {
        rgb: read_rgb_png(&sample_path(root, image, SampleFile::Rgb)?, w, h)?,
        mask: read_mask_png(&sample_path(root, image, SampleFile::Mask)?, w, h)?,
        location_field: read_location_field_exr(
            &sample_path(root, image, SampleFile::LocationField)?,
            w,
            h,
        )?,
        depth: read_depth_exr(&sample_path(root, image, SampleFile::Depth)?, w, h)?,
    })
}

/// Refuses what is not a regular file (after symlinks): a directory, a device, a FIFO.
fn check_regular_file(path: &Path) -> Result<(), DatasetError> {
    let metadata = fs::metadata(path).map_err(|source| DatasetError::Io {
        path: path.to_owned(),
        source,
    })?;
    if metadata.is_file() {
        Ok(())
    } else {
        Err(DatasetError::NotAFile {
            path: path.to_owned(),
        })
    }
}

/// Decodes a PNG that must be `width` x `height`: the header is read first and a different
/// size is an error before any pixel is decoded; the decode may allocate no more than the
/// widest pixel format at that size needs.
fn decode_png_sized(
    path: &Path,
    width: u32,
    height: u32,
) -> Result<image::DynamicImage, DatasetError> {
    check_regular_file(path)?;
    let open = || {
        let mut reader = image::ImageReader::open(path).map_err(|source| DatasetError::Io {
            path: path.to_owned(),
            source,
        })?;
        reader.set_format(image::ImageFormat::Png);
        Ok::<_, DatasetError>(reader)
    };
    let decode_error = |e: image::ImageError| DatasetError::Decode {
        path: path.to_owned(),
        detail: e.to_string(),
    };
    let (actual_width, actual_height) = open()?.into_dimensions().map_err(decode_error)?;
    if (actual_width, actual_height) != (width, height) {
        return Err(DatasetError::SizeMismatch {
            path: path.to_owned(),
            width,
            height,
            actual_width,
            actual_height,
        });
    }
    let mut reader = open()?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(width);
    limits.max_image_height = Some(height);
    limits.max_alloc =
        Some(u64::from(width) * u64::from(height) * PNG_MAX_BYTES_PER_PX + DECODE_SLACK_BYTES);
    reader.limits(limits);
    reader.decode().map_err(decode_error)
}

/// The bytes of a PNG file whose header says `width` x `height`, refused unread when the file is
/// not regular or larger than an uncompressed PNG of that size in the widest pixel format.
pub fn read_png_bytes_sized(path: &Path, width: u32, height: u32) -> Result<Vec<u8>, DatasetError> {
    check_regular_file(path)?;
    let limit = u64::from(width) * u64::from(height) * PNG_MAX_BYTES_PER_PX
        + u64::from(height)
        + DECODE_SLACK_BYTES;
    let io = |source| DatasetError::Io {
        path: path.to_owned(),
        source,
    };
    let file = fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut std::io::Read::take(file, limit + 1), &mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > limit {
        return Err(DatasetError::Decode {
            path: path.to_owned(),
            detail: format!("larger than {limit} bytes, more than a {width}x{height} PNG can take"),
        });
    }
    let mut reader = image::ImageReader::new(std::io::Cursor::new(&bytes));
    reader.set_format(image::ImageFormat::Png);
    let (actual_width, actual_height) =
        reader.into_dimensions().map_err(|e| DatasetError::Decode {
            path: path.to_owned(),
            detail: e.to_string(),
        })?;
    if (actual_width, actual_height) != (width, height) {
        return Err(DatasetError::SizeMismatch {
            path: path.to_owned(),
            width,
            height,
            actual_width,
            actual_height,
        });
    }
    Ok(bytes)
}

/// Reads an 8-bit RGB PNG of the given size (an RGBA or grey file is converted to RGB).
pub fn read_rgb_png(path: &Path, width: u32, height: u32) -> Result<RgbImage, DatasetError> {
    Ok(decode_png_sized(path, width, height)?.into_rgb8())
}

/// Reads an instance-mask PNG (8- or 16-bit grey) of the given size.
pub fn read_mask_png(path: &Path, width: u32, height: u32) -> Result<InstanceMask, DatasetError> {
    let ids = super::png::mask_ids(path, decode_png_sized(path, width, height)?)?;
    Ok(InstanceMask { width, height, ids })
}

/// Reads a location-field EXR of the given size: per pixel object XYZ (channels R, G, B).
pub fn read_location_field_exr(
    path: &Path,
    width: u32,
    height: u32,
) -> Result<Vec<[f32; 3]>, DatasetError> {
    check_regular_file(path)?;
    let exr = super::exr::read_exr_sized(path, width, height)?;
    let get = |channel: &'static str| {
        exr.channels
            .get(channel)
            .ok_or_else(|| DatasetError::MissingChannel {
                path: path.to_owned(),
                channel,
                what: "a location field has channels R, G, B",
            })
    };
    let (r, g, b) = (get("R")?, get("G")?, get("B")?);
    Ok(r.iter()
        .zip(g)
        .zip(b)
        .map(|((&x, &y), &z)| [x, y, z])
        .collect())
}

/// Reads a depth EXR of the given size: camera z in metres (channel [`DEPTH_CHANNEL`]).
pub fn read_depth_exr(path: &Path, width: u32, height: u32) -> Result<Vec<f32>, DatasetError> {
    check_regular_file(path)?;
    let mut exr = super::exr::read_exr_sized(path, width, height)?;
    exr.channels
        .remove(DEPTH_CHANNEL)
        .ok_or_else(|| DatasetError::MissingChannel {
            path: path.to_owned(),
            channel: DEPTH_CHANNEL,
            what: "depth is stored as channel Y",
        })
}
