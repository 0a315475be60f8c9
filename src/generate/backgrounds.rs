//! Background photos for domain randomisation (`--backgrounds DIR`): the directory's image
//! files, what the manifest records of them, and the crops samples show.
//!
//! Every PNG, JPEG, BMP and TGA file under the directory (recursively, at most
//! [`MAX_BACKGROUND_DEPTH`] levels; by extension, case insensitive; hidden files and
//! directories, whose names start with `.`, are left out) is one
//! photo; they are sorted by relative path, and a sample's photo index points into that list.
//! Each file's header is read when the directory is opened, so an unreadable file stops the run
//! before anything is written. Photos are decoded on the encoder threads and kept in a small
//! shared cache, downscaled once (a box average by the whole factor, then a triangle filter)
//! to the resolution the largest zoom needs:
//! the cached copy depends only on the file, the output size and the largest zoom, so the
//! output bytes do not depend on the cache or the thread count.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use image::RgbImage;
use image::imageops::FilterType;

use super::effects::{crop_fractions, resample_crop};
use super::file_set::{self, ListError};
use crate::dataset::manifest::FileSetRecord;
use crate::mesh::image_decode::{self, RGB8_BYTES_PER_PIXEL};
use crate::scene::PhotoCrop;

/// File extensions (lower case) taken as background photos.
pub const BACKGROUND_EXTENSIONS: [&str; 5] = ["png", "jpg", "jpeg", "bmp", "tga"];
/// Deepest directory nesting the photo listing descends into (it also ends symlink cycles).
pub const MAX_BACKGROUND_DEPTH: usize = 16;
/// Memory budget of the decoded, downscaled photos kept between samples, bytes.
pub const DEFAULT_BACKGROUND_CACHE_BYTES: u64 = 128 << 20;

/// Why the background photos cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BackgroundError {
    /// A directory or file could not be read.
    #[error("{}: {error}", path.display())]
    Io {
        /// The directory or file.
        path: PathBuf,
        /// The I/O error (part of the message, so not also a `source`).
        error: std::io::Error,
    },
    /// The path is not a directory.
    #[error("{}: not a directory", path.display())]
    NotADirectory {
        /// The path given.
        path: PathBuf,
    },
    /// The directory holds no image file.
    #[error("{}: no image file (png, jpg, jpeg, bmp, tga) in the directory or below", dir.display())]
    NoImages {
        /// The directory.
        dir: PathBuf,
    },
    /// An image file's header cannot be read.
    #[error("{}: not a readable image: {detail}", path.display())]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        detail: String,
    },
    /// An image file cannot be decoded.
    #[error("{}: cannot decode the background image: {detail}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        detail: String,
    },
    /// The photos are not the ones a run began with.
    #[error(
        "{}: the background images changed since the run began: {detail}; restore them, or \
         start a new run",
        dir.display()
    )]
    Changed {
        /// The directory.
        dir: PathBuf,
        /// What differs.
        detail: String,
    },
    /// A sample asks for a photo the list lacks.
    #[error("background photo {index} of {count} does not exist")]
    NoSuchPhoto {
        /// The index asked for.
        index: usize,
        /// The number of photos.
        count: usize,
    },
}

/// One photo file.
struct PhotoFile {
    relative: String,
    path: PathBuf,
    width: u32,
    height: u32,
}

/// Key of a cached photo: file index, output width and height, bits of the largest zoom.
type CacheKey = (usize, u32, u32, u64);

#[derive(Default)]
struct PhotoCache {
    used_bytes: u64,
    tick: u64,
    entries: BTreeMap<CacheKey, (Arc<RgbImage>, u64)>,
}

/// The background photos of a run.
pub struct BackgroundPhotos {
    dir: PathBuf,
    files: Vec<PhotoFile>,
    record: FileSetRecord,
    cache_budget_bytes: u64,
    cache: Mutex<PhotoCache>,
}

impl fmt::Debug for BackgroundPhotos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("BackgroundPhotos")
            .field("dir", &self.dir)
            .field("files", &self.files.len())
            .field("fingerprint", &self.record.fingerprint)
            .finish()
    }
}

impl From<ListError> for BackgroundError {
    fn from(error: ListError) -> Self {
        match error {
            ListError::Io { path, error } => Self::Io { path, error },
            ListError::NotADirectory { path } => Self::NotADirectory { path },
            ListError::Empty { dir } => Self::NoImages { dir },
        }
    }
}

/// The largest decoded background photo, bytes (1 GiB: about 350 megapixels of RGB8, or the
/// decoder's own buffer of a 16-bit photo half that size). Checked from the header when the
/// directory is opened, so a larger photo stops the run before anything is written.
pub const MAX_BACKGROUND_DECODE_BYTES: u64 = 1 << 30;

/// The dimensions from an image file's header, after checking that decoding it stays within
/// [`MAX_BACKGROUND_DECODE_BYTES`].
fn read_dimensions(path: &Path) -> Result<(u32, u32), BackgroundError> {
    let unreadable = |detail: String| BackgroundError::Unreadable {
        path: path.to_owned(),
        detail,
    };
    let reader = image::ImageReader::open(path).map_err(|e| unreadable(e.to_string()))?;
    let (width, height) =
        image_decode::check_header(reader, RGB8_BYTES_PER_PIXEL, MAX_BACKGROUND_DECODE_BYTES)
            .map_err(|e| unreadable(e.to_string()))?;
    if width == 0 || height == 0 {
        return Err(unreadable(format!("{width} x {height} pixels")));
    }
    Ok((width, height))
}

impl BackgroundPhotos {
    /// Lists the photos under `dir` and reads every file's header; `cache_budget_bytes` bounds
    /// the decoded photos kept between samples.
    pub fn open(dir: &Path, cache_budget_bytes: u64) -> Result<Self, BackgroundError> {
        let scanned = file_set::list(dir, &BACKGROUND_EXTENSIONS, MAX_BACKGROUND_DEPTH)?;
        let mut files = Vec::with_capacity(scanned.len());
        let mut records = Vec::with_capacity(scanned.len());
        for (record, path) in scanned {
            let (width, height) = read_dimensions(&path)?;
            files.push(PhotoFile {
                relative: record.path.clone(),
                path,
                width,
                height,
            });
            records.push(record);
        }
        Ok(Self {
            dir: dir.to_owned(),
            record: file_set::record(dir, records),
            files,
            cache_budget_bytes,
            cache: Mutex::new(PhotoCache::default()),
        })
    }

    /// What the manifest records.
    pub fn record(&self) -> &FileSetRecord {
        &self.record
    }

    /// Number of photos.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    /// Whether there is no photo (never, for an opened directory).
    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }

    /// The relative path of photo `index`, if there is one.
    pub fn relative_path(&self, index: usize) -> Option<&str> {
        self.files.get(index).map(|f| f.relative.as_str())
    }

    /// Checks that these are the photos `recorded` describes (a resumed run): the same
    /// relative paths and sizes.
    pub fn check_matches(&self, recorded: &FileSetRecord) -> Result<(), BackgroundError> {
        match file_set::difference(&self.record, recorded) {
            None => Ok(()),
            Some(detail) => Err(BackgroundError::Changed {
                dir: self.dir.clone(),
                detail,
            }),
        }
    }

    /// The background of a sample: `crop` of its photo resampled to `width x height`;
    /// `max_zoom` is the scene's largest zoom (it sets the resolution the photo is cached at).
    /// Also returns the crop in the photo's pixel coordinates, `[x_min, y_min, x_max, y_max]`.
    pub fn render(
        &self,
        crop: &PhotoCrop,
        width: u32,
        height: u32,
        max_zoom: f64,
    ) -> Result<(RgbImage, [f64; 4]), BackgroundError> {
        let file = self
            .files
            .get(crop.index)
            .ok_or(BackgroundError::NoSuchPhoto {
                index: crop.index,
                count: self.files.len(),
            })?;
        let photo = self.photo(crop.index, width, height, max_zoom)?;
        let fractions = crop_fractions(
            file.width,
            file.height,
            width,
            height,
            crop.zoom,
            crop.position,
        );
        let image = resample_crop(&photo, fractions, crop.mirrored, width, height);
        let (w, h) = (f64::from(file.width), f64::from(file.height));
        let [x0, y0, x1, y1] = fractions;
        Ok((image, [x0 * w, y0 * h, x1 * w, y1 * h]))
    }

    /// Photo `index`, decoded and downscaled for `width x height` at zoom up to `max_zoom`:
    /// from the cache, or decoded now.
    fn photo(
        &self,
        index: usize,
        width: u32,
        height: u32,
        max_zoom: f64,
    ) -> Result<Arc<RgbImage>, BackgroundError> {
        let key = (index, width, height, max_zoom.to_bits());
        {
            let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
            cache.tick += 1;
            let tick = cache.tick;
            if let Some((image, used)) = cache.entries.get_mut(&key) {
                *used = tick;
                return Ok(Arc::clone(image));
            }
        }
        let image = Arc::new(self.decode(index, width, height, max_zoom)?);
        let bytes = image.as_raw().len() as u64;
        if bytes <= self.cache_budget_bytes {
            let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
            while cache.used_bytes + bytes > self.cache_budget_bytes {
                let Some((&oldest, _)) = cache.entries.iter().min_by_key(|(_, (_, used))| *used)
                else {
                    break;
                };
                if let Some((evicted, _)) = cache.entries.remove(&oldest) {
                    cache.used_bytes -= evicted.as_raw().len() as u64;
                }
            }
            cache.tick += 1;
            let tick = cache.tick;
            if cache
                .entries
                .insert(key, (Arc::clone(&image), tick))
                .is_none()
            {
                cache.used_bytes += bytes;
            }
        }
        Ok(image)
    }

    /// Decodes photo `index` and downscales it so that the crop at `max_zoom` still has at
    /// least `width x height` pixels (never upscales).
    fn decode(
        &self,
        index: usize,
        width: u32,
        height: u32,
        max_zoom: f64,
    ) -> Result<RgbImage, BackgroundError> {
        let file = &self.files[index];
        let fail = |detail: String| BackgroundError::Decode {
            path: file.path.clone(),
            detail,
        };
        let reader = image::ImageReader::open(&file.path).map_err(|e| fail(e.to_string()))?;
        let decoded =
            image_decode::decode_bounded(reader, RGB8_BYTES_PER_PIXEL, MAX_BACKGROUND_DECODE_BYTES)
                .map_err(|e| fail(e.to_string()))?
                .into_rgb8();
        if (decoded.width(), decoded.height()) != (file.width, file.height) {
            return Err(fail(format!(
                "{} x {} pixels now, {} x {} when the run began",
                decoded.width(),
                decoded.height(),
                file.width,
                file.height
            )));
        }
        let [x0, _, x1, _] = crop_fractions(file.width, file.height, width, height, 1.0, [0.0; 2]);
        let crop_width_px = (x1 - x0) * f64::from(file.width);
        let scale = f64::from(width) * max_zoom.max(1.0) / crop_width_px;
        if scale >= 1.0 {
            return Ok(decoded);
        }
        let scaled = |size: u32| ((f64::from(size) * scale).ceil() as u32).clamp(1, size);
        // Box-average by the whole factor first (linear time), so the triangle filter, whose
        // cost grows with its source and its support, runs on the smaller image.
        let factor = (1.0 / scale).floor() as u32;
        let reduced = if factor >= 2 {
            box_reduce(&decoded, factor)
        } else {
            decoded
        };
        Ok(image::imageops::resize(
            &reduced,
            scaled(file.width),
            scaled(file.height),
            FilterType::Triangle,
        ))
    }
}

/// `image` reduced by `factor` per axis: each output pixel is the mean of its `factor x factor`
/// block (of the pixels there are, in the last row and column of blocks), rounded.
fn box_reduce(image: &RgbImage, factor: u32) -> RgbImage {
    let (w, h) = image.dimensions();
    let (out_w, out_h) = (w.div_ceil(factor), h.div_ceil(factor));
    let src = image.as_raw();
    let mut sums = vec![0u32; out_w as usize * out_h as usize * 3];
    let mut counts = vec![0u32; out_w as usize * out_h as usize];
    for y in 0..h as usize {
        let row_out = (y / factor as usize) * out_w as usize;
        for x in 0..w as usize {
            let o = row_out + x / factor as usize;
            counts[o] += 1;
            for c in 0..3 {
                sums[o * 3 + c] += u32::from(src[(y * w as usize + x) * 3 + c]);
            }
        }
    }
    let data = sums
        .iter()
        .enumerate()
        .map(|(i, &sum)| {
            let n = counts[i / 3].max(1);
            ((sum + n / 2) / n) as u8
        })
        .collect();
    RgbImage::from_raw(out_w, out_h, data).unwrap_or_else(|| RgbImage::new(0, 0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;

    #[test]
    fn image_names_by_extension_ignoring_case() {
        for name in ["a.png", "b.JPG", "c.jpeg", "d.Bmp", "e.tga", "x.y.PNG"] {
            assert!(
                file_set::has_extension(name, &BACKGROUND_EXTENSIONS),
                "{name}"
            );
        }
        for name in ["png", "a.gif", "a.png.txt", "notes"] {
            assert!(
                !file_set::has_extension(name, &BACKGROUND_EXTENSIONS),
                "{name}"
            );
        }
    }

    #[test]
    fn a_photo_that_stops_decoding_is_an_error_naming_it() {
        let dir = std::env::temp_dir().join(format!("synth-backgrounds-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).expect("mkdir");
        let path = dir.join("p.png");
        RgbImage::from_pixel(30, 20, image::Rgb([9, 8, 7]))
            .save(&path)
            .expect("save");
        let photos = BackgroundPhotos::open(&dir, 0).expect("opens");
        let crop = PhotoCrop {
            index: 0,
            zoom: 1.0,
            position: [0.5, 0.5],
            mirrored: false,
        };
        let (image, crop_px) = photos.render(&crop, 12, 8, 1.0).expect("renders");
        assert!(image.pixels().all(|p| p.0 == [9, 8, 7]));
        assert_eq!(crop_px, [0.0, 0.0, 30.0, 20.0]);
        // With a cache budget of 0 every render decodes the file again.
        fs::write(&path, b"garbage now").expect("overwrite");
        let err = photos.render(&crop, 12, 8, 1.0).expect_err("fails");
        assert!(matches!(err, BackgroundError::Decode { .. }), "{err}");
        assert!(err.to_string().contains("p.png"), "{err}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn box_reduce_averages_blocks_and_keeps_partial_ones() {
        let image = RgbImage::from_fn(5, 3, |x, y| image::Rgb([(10 * x + y) as u8, 7, 255]));
        let reduced = box_reduce(&image, 2);
        assert_eq!(reduced.dimensions(), (3, 2));
        // Block (0, 0): x 0..2, y 0..2: red 0, 1, 10, 11 -> 5.5, rounded half up.
        assert_eq!(reduced.get_pixel(0, 0).0, [6, 7, 255]);
        // The last column and row hold partial blocks: x = 4, y = 2 alone.
        assert_eq!(reduced.get_pixel(2, 1).0, [42, 7, 255]);
    }
}
