//! Reading the files a model consists of without trusting their paths: the model file, its
//! MTL libraries and textures, glTF buffers and images, sidecars and catalogs.
//!
//! [`read_confined`] reads a file only when it is a regular file (never a FIFO, a device
//! such as `/dev/zero`, a socket or a directory: the type is checked with `stat` before the
//! file is opened, so a FIFO never blocks), when it resolves (symlinks followed) inside the
//! given root directory, and when it holds at most [`MAX_INPUT_FILE_BYTES`] bytes (checked
//! before reading, and enforced while reading in case the file grows). Errors never quote the
//! file's contents.

use std::fs;
use std::io::Read as _;
use std::path::{Path, PathBuf};

/// The largest file the model readers read, bytes (1 GiB): far above real models (a
/// 2-million-vertex OBJ is about 100 MB), far below what would exhaust memory.
pub const MAX_INPUT_FILE_BYTES: u64 = 1 << 30;

/// Most characters of a file's text (a name, a URI) an error message quotes.
pub const MAX_QUOTED_CHARS: usize = 120;

/// `text` as an error message may quote it: at most [`MAX_QUOTED_CHARS`] characters, an
/// ellipsis marking the cut.
pub fn excerpt(text: &str) -> String {
    match text.char_indices().nth(MAX_QUOTED_CHARS) {
        None => text.to_owned(),
        Some((cut, _)) => format!("{}...", &text[..cut]),
    }
}

/// Why a file was not read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FileError {
    /// The path names something other than a regular file.
    #[error("not a regular file ({kind})")]
    NotRegular {
        /// What it is: `a directory`, `a FIFO`, `a device`, `a socket`.
        kind: &'static str,
    },
    /// The path resolves outside the directory reads are confined to.
    #[error("resolves outside {} (symlinks and `..` may not leave it)", root.display())]
    OutsideRoot {
        /// The directory.
        root: PathBuf,
    },
    /// The file is larger than [`MAX_INPUT_FILE_BYTES`].
    #[error("{bytes} bytes, more than the {max_bytes}-byte limit")]
    TooLarge {
        /// Its size (at least).
        bytes: u64,
        /// The limit.
        max_bytes: u64,
    },
    /// The file could not be read.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// What a non-regular file is, for error messages.
fn kind_of(file_type: fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt as _;
    if file_type.is_dir() {
        "a directory"
    } else if file_type.is_fifo() {
        "a FIFO"
    } else if file_type.is_block_device() || file_type.is_char_device() {
        "a device"
    } else if file_type.is_socket() {
        "a socket"
    } else {
        "not a file"
    }
}

/// Fails unless `path` (symlinks followed) is a regular file inside `root` (when given).
/// Returns the file's size.
pub fn check_confined(path: &Path, root: Option<&Path>) -> Result<u64, FileError> {
    let meta = fs::metadata(path)?;
    if !meta.is_file() {
        return Err(FileError::NotRegular {
            kind: kind_of(meta.file_type()),
        });
    }
    if let Some(root) = root
        && !is_inside(path, root)
    {
        return Err(FileError::OutsideRoot {
            root: root.to_owned(),
        });
    }
    Ok(meta.len())
}

/// Whether `path` resolves (symlinks and `..` followed) to a place inside `root`.
pub fn is_inside(path: &Path, root: &Path) -> bool {
    match (fs::canonicalize(path), fs::canonicalize(root)) {
        (Ok(path), Ok(root)) => path.starts_with(root),
        _ => false,
    }
}

/// Whether `path` is a regular file inside `root` (when given): [`check_confined`] as a test.
pub fn is_confined_file(path: &Path, root: Option<&Path>) -> bool {
    check_confined(path, root).is_ok()
}

/// Reads a regular file inside `root` (when given) of at most `max_bytes` bytes.
pub fn read_confined(
    path: &Path,
    root: Option<&Path>,
    max_bytes: u64,
) -> Result<Vec<u8>, FileError> {
    let bytes = check_confined(path, root)?;
    if bytes > max_bytes {
        return Err(FileError::TooLarge { bytes, max_bytes });
    }
    let file = fs::File::open(path)?;
    // The type checked above may have changed since (a file swapped for a FIFO after the
    // check would have blocked in `open` already, so this guards against devices).
    let meta = file.metadata()?;
    if !meta.is_file() {
        return Err(FileError::NotRegular {
            kind: kind_of(meta.file_type()),
        });
    }
    let mut data = Vec::with_capacity(usize::try_from(meta.len().min(max_bytes)).unwrap_or(0));
    file.take(max_bytes.saturating_add(1))
        .read_to_end(&mut data)?;
    if data.len() as u64 > max_bytes {
        return Err(FileError::TooLarge {
            bytes: data.len() as u64,
            max_bytes,
        });
    }
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_directories_and_escapes_are_refused() {
        let dir = std::env::temp_dir().join(format!("synth-files-{}", std::process::id()));
        let inner = dir.join("inner");
        fs::create_dir_all(&inner).expect("mkdir");
        fs::write(inner.join("a.bin"), b"abc").expect("write");
        fs::write(dir.join("outside.bin"), b"secret").expect("write");
        assert_eq!(
            read_confined(&inner.join("a.bin"), Some(&inner), 10).expect("reads"),
            b"abc"
        );
        assert!(matches!(
            read_confined(Path::new("/dev/zero"), None, 10),
            Err(FileError::NotRegular { kind: "a device" })
        ));
        assert!(matches!(
            read_confined(&inner, None, 10),
            Err(FileError::NotRegular { .. })
        ));
        assert!(matches!(
            read_confined(&inner.join("../outside.bin"), Some(&inner), 10),
            Err(FileError::OutsideRoot { .. })
        ));
        let err = read_confined(&inner.join("a.bin"), Some(&inner), 2).expect_err("too large");
        assert!(matches!(
            err,
            FileError::TooLarge {
                bytes: 3,
                max_bytes: 2
            }
        ));
        let _ = fs::remove_dir_all(&dir);
    }
}
