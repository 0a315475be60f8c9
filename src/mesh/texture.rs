//! Colour textures of imported models: finding the file a material names, decoding it to
//! sRGB8 RGBA, and sharing one decoded image between the materials that use it.
//!
//! Model files name textures in many ways that do not resolve as written: absolute paths from
//! the author's machine (`C:\Users\...\wood.jpg`), backslashes, a different letter case.
//! [`resolve_texture_path`] tries the path as written, then its file name next to the model,
//! then that file name in any letter case, and only ever a regular file inside the directory
//! reads are confined to (the library, or the model's folder). Formats: PNG, JPEG, BMP and TGA.
//!
//! A texture is decoded only when its RGBA8 image fits in [`MAX_TEXTURE_BYTES`] (256 MiB,
//! e.g. 8192 x 8192), checked from the header before decoding (`image_decode`); a larger one
//! is refused like an unreadable one: a warning naming the file, and its material keeps its
//! colour.

use std::collections::HashMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::Texture;
use super::files::{self, MAX_INPUT_FILE_BYTES};
use super::image_decode::{self, RGBA8_BYTES_PER_PIXEL};

/// The largest decoded texture, bytes of RGBA8 (256 MiB: 8192 x 8192).
pub const MAX_TEXTURE_BYTES: u64 = 256 << 20;

/// Why a texture could not be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum TextureError {
    /// No file matches the reference.
    #[error("texture {reference:?} not found (looked in {dir})")]
    NotFound {
        /// The reference as the model file writes it.
        reference: String,
        /// The directory searched.
        dir: PathBuf,
    },
    /// The file could not be read.
    #[error("cannot read texture {path}: {reason}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        reason: String,
    },
    /// The bytes are not an image synth can decode.
    #[error("cannot decode texture {name}: {reason}")]
    Decode {
        /// The file or image name.
        name: String,
        /// The decoder's message.
        reason: String,
    },
}

/// Decodes an encoded image (format from its content) into a texture named `name`, refusing
/// one whose RGBA8 image would exceed [`MAX_TEXTURE_BYTES`].
pub fn decode_texture(name: &str, bytes: &[u8]) -> Result<Texture, TextureError> {
    let reader = image::ImageReader::new(Cursor::new(bytes));
    let image = image_decode::decode_bounded(reader, RGBA8_BYTES_PER_PIXEL, MAX_TEXTURE_BYTES)
        .map_err(|e| TextureError::Decode {
            name: name.to_owned(),
            reason: e.to_string(),
        })?;
    Ok(Texture {
        name: name.to_owned(),
        image: Arc::new(image.to_rgba8()),
    })
}

/// The file a texture reference points to, relative to `base_dir` (the directory of the file
/// that names it), or `None`: only a regular file inside `root`. See the module docs for the
/// order of attempts.
pub fn resolve_texture_path(base_dir: &Path, reference: &str, root: &Path) -> Option<PathBuf> {
    let usable = |p: &Path| files::is_confined_file(p, Some(root));
    let cleaned = reference.trim().trim_matches('"').replace('\\', "/");
    if cleaned.is_empty() {
        return None;
    }
    let as_written = base_dir.join(&cleaned);
    if usable(&as_written) {
        return Some(as_written);
    }
    let file_name = cleaned.rsplit('/').next()?;
    let beside = base_dir.join(file_name);
    if usable(&beside) {
        return Some(beside);
    }
    let wanted = file_name.to_lowercase();
    let mut matches: Vec<PathBuf> = std::fs::read_dir(base_dir)
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().to_lowercase() == wanted)
                && usable(p)
        })
        .collect();
    matches.sort();
    matches.into_iter().next()
}

/// Decoded textures by file, so that materials sharing a file share one image.
#[derive(Debug)]
pub struct TextureCache {
    root: PathBuf,
    by_path: HashMap<PathBuf, Result<Texture, TextureError>>,
}

impl TextureCache {
    /// An empty cache reading only files inside `root`.
    pub fn new(root: &Path) -> Self {
        Self {
            root: root.to_owned(),
            by_path: HashMap::new(),
        }
    }

    /// The texture a reference in a file in `base_dir` names, decoded once per file.
    pub fn load(&mut self, base_dir: &Path, reference: &str) -> Result<Texture, TextureError> {
        let Some(path) = resolve_texture_path(base_dir, reference, &self.root) else {
            return Err(TextureError::NotFound {
                reference: reference.to_owned(),
                dir: base_dir.to_owned(),
            });
        };
        self.by_path
            .entry(path.clone())
            .or_insert_with(|| {
                let bytes = files::read_confined(&path, Some(&self.root), MAX_INPUT_FILE_BYTES)
                    .map_err(|e| TextureError::Read {
                        path: path.clone(),
                        reason: e.to_string(),
                    })?;
                let name = path
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| reference.to_owned());
                decode_texture(&name, &bytes)
            })
            .clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png_bytes(width: u32, height: u32) -> Vec<u8> {
        let image = image::RgbaImage::from_fn(width, height, |x, y| {
            image::Rgba([x as u8 * 40, y as u8 * 40, 7, 255])
        });
        let mut bytes = Vec::new();
        image
            .write_to(&mut Cursor::new(&mut bytes), image::ImageFormat::Png)
            .expect("encode png");
        bytes
    }

    #[test]
    fn png_decodes_to_the_same_texels() {
        let texture = decode_texture("t.png", &png_bytes(3, 2)).expect("decodes");
        assert_eq!(texture.image.dimensions(), (3, 2));
        assert_eq!(texture.image.get_pixel(2, 1).0, [80, 40, 7, 255]);
    }

    #[test]
    fn garbage_is_a_decode_error() {
        let err = decode_texture("x.jpg", b"not an image").expect_err("garbage");
        assert!(matches!(err, TextureError::Decode { .. }));
    }

    #[test]
    fn foreign_paths_resolve_to_the_file_beside_the_model() {
        let dir = std::env::temp_dir().join(format!("synth-texture-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        std::fs::write(dir.join("Wood.PNG"), png_bytes(1, 1)).expect("write");
        let want = Some(dir.join("Wood.PNG"));
        assert_eq!(resolve_texture_path(&dir, "Wood.PNG", &dir), want);
        assert_eq!(
            resolve_texture_path(&dir, r"C:\Users\someone\textures\wood.png", &dir),
            want
        );
        assert_eq!(resolve_texture_path(&dir, "missing.png", &dir), None);
        assert_eq!(resolve_texture_path(&dir, "/dev/zero", &dir), None);
        let mut cache = TextureCache::new(&dir);
        let a = cache.load(&dir, "wood.png").expect("found");
        let b = cache.load(&dir, "WOOD.png").expect("found");
        assert!(Arc::ptr_eq(&a.image, &b.image), "one decode per file");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
