//! A folder of input files a run draws from (background photos, environment maps): which
//! files it holds, and the record the manifest keeps of them ([`FileSetRecord`]), so that a
//! resumed run or a shard can tell whether it sees the same files.
//!
//! Listing rules, shared by every such folder: every file under it (recursively, at most
//! `max_depth` levels, which also ends symlink cycles) whose extension is one of the folder
//! kind's (case insensitive); hidden files and folders (names starting with `.`) left out;
//! sorted by the relative path with `/` separators. A sample's index into the folder points
//! into that list, and the record holds each file's relative path and size.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use super::fingerprint::Fingerprint;
use crate::dataset::manifest::{FileRecord, FileSetRecord};

/// Why a folder cannot be listed.
#[derive(Debug, thiserror::Error)]
pub(super) enum ListError {
    /// A folder or file could not be read.
    #[error("{}: {error}", path.display())]
    Io {
        /// The folder or file.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The path is not a folder.
    #[error("{}: not a directory", path.display())]
    NotADirectory {
        /// The path given.
        path: PathBuf,
    },
    /// No file of the kind lies in the folder or below.
    #[error("{}: no file of the kind in the directory or below", dir.display())]
    Empty {
        /// The folder.
        dir: PathBuf,
    },
}

/// The files under `dir` whose extension is in `extensions` (lower case), with their sizes,
/// sorted by relative path, and each one's full path.
pub(super) fn list(
    dir: &Path,
    extensions: &[&str],
    max_depth: usize,
) -> Result<Vec<(FileRecord, PathBuf)>, ListError> {
    let meta = fs::metadata(dir).map_err(|error| ListError::Io {
        path: dir.to_owned(),
        error,
    })?;
    if !meta.is_dir() {
        return Err(ListError::NotADirectory {
            path: dir.to_owned(),
        });
    }
    let mut found = Vec::new();
    walk(dir, dir, extensions, max_depth, 0, &mut found)?;
    found.sort_by(|a, b| a.0.path.cmp(&b.0.path));
    if found.is_empty() {
        return Err(ListError::Empty {
            dir: dir.to_owned(),
        });
    }
    Ok(found)
}

fn walk(
    root: &Path,
    dir: &Path,
    extensions: &[&str],
    max_depth: usize,
    depth: usize,
    out: &mut Vec<(FileRecord, PathBuf)>,
) -> Result<(), ListError> {
    if depth > max_depth {
        return Ok(());
    }
    let io = |path: &Path| {
        let path = path.to_owned();
        move |error| ListError::Io { path, error }
    };
    for entry in fs::read_dir(dir).map_err(io(dir))? {
        let entry = entry.map_err(io(dir))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        let path = entry.path();
        let meta = fs::metadata(&path).map_err(io(&path))?;
        if meta.is_dir() {
            walk(root, &path, extensions, max_depth, depth + 1, out)?;
            continue;
        }
        if meta.is_file() && has_extension(&name, extensions) {
            let relative = path
                .strip_prefix(root)
                .unwrap_or(&path)
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect::<Vec<_>>()
                .join("/");
            out.push((
                FileRecord {
                    path: relative,
                    bytes: meta.len(),
                },
                path,
            ));
        }
    }
    Ok(())
}

/// Whether a file name ends in `.` and one of `extensions`, ignoring case.
pub(super) fn has_extension(name: &str, extensions: &[&str]) -> bool {
    name.rsplit_once('.')
        .is_some_and(|(_, ext)| extensions.iter().any(|e| e.eq_ignore_ascii_case(ext)))
}

/// The record of the listed files of `dir`.
pub(super) fn record(dir: &Path, files: Vec<FileRecord>) -> FileSetRecord {
    FileSetRecord {
        dir: dir.display().to_string(),
        fingerprint: fingerprint(&files),
        files,
    }
}

/// The fingerprint of a file list: every relative path and size, in order.
fn fingerprint(files: &[FileRecord]) -> String {
    let mut h = Fingerprint::new();
    h.word(files.len() as u64);
    for f in files {
        h.bytes(f.path.as_bytes());
        h.word(f.bytes);
    }
    h.hex()
}

/// What differs between the files a run began with (`then`) and those there now, as one
/// phrase (a file gone, a file new, a size changed); `None` when they are the same.
pub(super) fn difference(now: &FileSetRecord, then: &FileSetRecord) -> Option<String> {
    if now.fingerprint == then.fingerprint {
        return None;
    }
    let by_path = |r: &FileSetRecord| -> BTreeMap<String, u64> {
        r.files.iter().map(|f| (f.path.clone(), f.bytes)).collect()
    };
    let (now_files, then_files) = (by_path(now), by_path(then));
    if let Some(gone) = then_files.keys().find(|p| !now_files.contains_key(*p)) {
        return Some(format!("{gone} is gone"));
    }
    if let Some(new) = now_files.keys().find(|p| !then_files.contains_key(*p)) {
        return Some(format!("{new} is new"));
    }
    if let Some((path, bytes)) = now_files.iter().find(|(p, b)| then_files[*p] != **b) {
        return Some(format!(
            "{path} has {bytes} bytes now, {} then",
            then_files[path]
        ));
    }
    Some(format!(
        "fingerprint {} then, {} now",
        then.fingerprint, now.fingerprint
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn files(path: &str, bytes: u64) -> Vec<FileRecord> {
        vec![FileRecord {
            path: path.to_owned(),
            bytes,
        }]
    }

    #[test]
    fn fingerprint_sees_paths_and_sizes() {
        let base = fingerprint(&files("a/b.png", 10));
        assert_eq!(base, fingerprint(&files("a/b.png", 10)));
        assert_ne!(base, fingerprint(&files("a/c.png", 10)));
        assert_ne!(base, fingerprint(&files("a/b.png", 11)));
    }

    #[test]
    fn difference_names_the_file() {
        let dir = Path::new("d");
        let then = record(dir, files("a.hdr", 10));
        assert_eq!(difference(&then, &then), None);
        let gone = record(dir, files("b.hdr", 10));
        assert_eq!(difference(&gone, &then).as_deref(), Some("a.hdr is gone"));
        let resized = record(dir, files("a.hdr", 12));
        assert_eq!(
            difference(&resized, &then).as_deref(),
            Some("a.hdr has 12 bytes now, 10 then")
        );
    }

    #[test]
    fn listing_filters_sorts_and_skips_hidden_entries() {
        let root = &std::env::temp_dir().join(format!("synth-file-set-{}", std::process::id()));
        let _ = fs::remove_dir_all(root);
        fs::create_dir_all(root.join("sub/.hidden")).expect("dirs");
        for name in [
            "b.HDR",
            "a.exr",
            "sub/c.hdr",
            "sub/.hidden/d.hdr",
            ".e.hdr",
            "f.png",
        ] {
            fs::write(root.join(name), b"xyz").expect("write");
        }
        let listed = list(root, &["hdr", "exr"], 16).expect("list");
        let names: Vec<&str> = listed.iter().map(|(r, _)| r.path.as_str()).collect();
        assert_eq!(names, ["a.exr", "b.HDR", "sub/c.hdr"]);
        assert!(listed.iter().all(|(r, _)| r.bytes == 3));
        assert!(matches!(
            list(root, &["tga"], 16),
            Err(ListError::Empty { .. })
        ));
        assert!(matches!(
            list(&root.join("a.exr"), &["hdr"], 16),
            Err(ListError::NotADirectory { .. })
        ));
        let _ = fs::remove_dir_all(root);
    }
}
