//! Writing an output so that it appears whole or not at all, replaces an existing output only
//! when asked, and never lands on the source dataset. Every export and `synth preview` write
//! their outputs through this module.
//!
//! - [`StagedFile`] and [`write_file`]: the bytes go to `.NAME.synth-partial` in the output's
//!   folder, are flushed to disk, and are renamed over `NAME`.
//! - [`StagedDir`]: a folder output is built in `.NAME.synth-partial/` beside it, marked with
//!   [`EXPORT_MARKER_FILE`], and renamed into place by [`StagedDir::commit`]. An existing output
//!   is first renamed to `.NAME.synth-replaced` and removed once the new one is in place.
//! - [`check_outside_dataset`]: refuses an output that is, or lies inside, a file of the source
//!   dataset (`annotations.jsonl`, `manifest.json`, anything under `rgb/`, `lf/`, `mask/`,
//!   `depth/`, `models/`), or is the dataset root or a folder holding it. Paths are compared
//!   canonical, so neither `..` nor a symbolic link gets around the check.
//!
//! A temporary dropped on an error path removes itself. One left by a killed process is cleared
//! by the next write of the same output, and [`super::outputs::is_synth_output`] recognises it.
//! A folder is replaced only if it holds the marker or is empty; a file is replaced whatever it
//! holds (the rename replaces the directory entry, so a hard or symbolic link at the output's
//! name never carries the write through to another file).

use std::fs;
use std::io::Write as _;
use std::path::{Component, Path, PathBuf};

use super::outputs::{EXPORT_MARKER_FILE, is_synth_folder, partial_name, replaced_name};
use super::{ANNOTATIONS_FILE, MANIFEST_FILE, SAMPLE_DIRS};

/// What to do when an output already exists.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum IfExists {
    /// An existing output is an error (an empty folder does not count).
    #[default]
    Refuse,
    /// An existing file is replaced; an existing folder only if synth wrote it.
    Replace,
}

impl IfExists {
    /// `Replace` when `overwrite` (the `--overwrite` flag) is set, `Refuse` otherwise.
    pub fn from_overwrite(overwrite: bool) -> Self {
        if overwrite {
            Self::Replace
        } else {
            Self::Refuse
        }
    }
}

/// Why an output could not be written. Every variant names the output as the caller gave it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    /// The output exists and replacing it was not asked for.
    #[error("{path}: already exists; pass --overwrite to replace it")]
    Exists {
        /// The output.
        path: PathBuf,
    },
    /// A folder output exists and synth did not write it.
    #[error(
        "{path}: exists and is not a folder synth wrote (it has no {EXPORT_MARKER_FILE}); \
         refusing to replace it"
    )]
    NotSynthFolder {
        /// The output.
        path: PathBuf,
    },
    /// A file output is an existing folder.
    #[error("{path}: is a folder; refusing to replace it with a file")]
    IsAFolder {
        /// The output.
        path: PathBuf,
    },
    /// The output is, or lies inside, a file or folder of the source dataset.
    #[error("{path}: is {dataset_path}, part of the source dataset; refusing to write over it")]
    DatasetFile {
        /// The output.
        path: PathBuf,
        /// The dataset's file or folder it would land on, canonical.
        dataset_path: PathBuf,
    },
    /// The output is the dataset root or a folder holding it.
    #[error("{path}: holds the source dataset {root}; refusing to write over it")]
    HoldsDataset {
        /// The output.
        path: PathBuf,
        /// The dataset root, canonical.
        root: PathBuf,
    },
    /// The path has no last component to write (such as `/` or `..`).
    #[error("{path}: names no file or folder to write")]
    NoName {
        /// The output.
        path: PathBuf,
    },
    /// A file or folder could not be read, written, renamed or removed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Where writing to `path` lands: an absolute path whose folders are canonical (symbolic links
/// and `..` resolved as far as the folders exist). The last component is kept as it is, since
/// a rename onto it replaces that entry, link or not.
pub fn location(path: &Path) -> Result<PathBuf, OutputError> {
    let absolute = std::path::absolute(path).map_err(io_error(path))?;
    let components: Vec<Component> = absolute.components().collect();
    let mut current = PathBuf::new();
    let mut exists = true;
    for (i, component) in components.iter().enumerate() {
        match component {
            Component::Prefix(_) | Component::RootDir => current.push(component.as_os_str()),
            Component::CurDir => {}
            // `current` is canonical (or below a missing folder), so `..` is its parent.
            Component::ParentDir => {
                current.pop();
            }
            Component::Normal(name) => {
                current.push(name);
                if exists && i + 1 < components.len() {
                    match fs::canonicalize(&current) {
                        Ok(canonical) => current = canonical,
                        Err(e) if e.kind() == std::io::ErrorKind::NotFound => exists = false,
                        Err(e) => return Err(io_error(path)(e)),
                    }
                }
            }
        }
    }
    Ok(current)
}

/// Refuses an output `out` that would write over the dataset at `dataset_root`: one that is, or
/// lies inside, a dataset file or sample folder, or is the root or a folder holding it. Both
/// where the write lands and, for a symbolic link, what it points to are checked.
pub fn check_outside_dataset(dataset_root: &Path, out: &Path) -> Result<(), OutputError> {
    let root = fs::canonicalize(dataset_root).map_err(io_error(dataset_root))?;
    let at = location(out)?;
    let mut candidates = vec![at.clone()];
    if fs::symlink_metadata(&at).is_ok_and(|m| m.file_type().is_symlink())
        && let Ok(target) = fs::canonicalize(&at)
    {
        candidates.push(target);
    }
    let dataset_paths: Vec<PathBuf> = [ANNOTATIONS_FILE, MANIFEST_FILE]
        .into_iter()
        .chain(SAMPLE_DIRS)
        .map(|name| root.join(name))
        .collect();
    for candidate in &candidates {
        if root.starts_with(candidate) {
            return Err(OutputError::HoldsDataset {
                path: out.to_owned(),
                root,
            });
        }
        if let Some(dataset_path) = dataset_paths.iter().find(|p| candidate.starts_with(p)) {
            return Err(OutputError::DatasetFile {
                path: out.to_owned(),
                dataset_path: dataset_path.clone(),
            });
        }
    }
    Ok(())
}

fn parent_and_temporary(path: &Path, at: &Path) -> Result<(PathBuf, PathBuf), OutputError> {
    match (at.parent(), at.file_name()) {
        (Some(parent), Some(name)) => Ok((parent.to_owned(), parent.join(partial_name(name)))),
        _ => Err(OutputError::NoName {
            path: path.to_owned(),
        }),
    }
}

/// Checks that a file may be written at `path`: nothing is there, or `if_exists` is `Replace`
/// and it is not a folder. Touches nothing; call it before the work that produces the bytes.
pub fn check_file(path: &Path, if_exists: IfExists) -> Result<(), OutputError> {
    check_file_at(path, &location(path)?, if_exists)
}

fn check_file_at(path: &Path, at: &Path, if_exists: IfExists) -> Result<(), OutputError> {
    match fs::symlink_metadata(at) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(io_error(path)(e)),
        Ok(meta) if meta.is_dir() => Err(OutputError::IsAFolder {
            path: path.to_owned(),
        }),
        Ok(_) if if_exists == IfExists::Replace => Ok(()),
        Ok(_) => Err(OutputError::Exists {
            path: path.to_owned(),
        }),
    }
}

/// Checks that a folder output may be built at `path`: nothing is there, an empty folder is,
/// or `if_exists` is `Replace` and synth wrote the folder. Touches nothing.
pub fn check_dir(path: &Path, if_exists: IfExists) -> Result<(), OutputError> {
    check_dir_at(path, &location(path)?, if_exists)
}

fn check_dir_at(path: &Path, at: &Path, if_exists: IfExists) -> Result<(), OutputError> {
    match fs::symlink_metadata(at) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(io_error(path)(e)),
        Ok(meta) if meta.is_dir() && is_empty(at) => Ok(()),
        Ok(_) if !is_synth_folder(at) => Err(OutputError::NotSynthFolder {
            path: path.to_owned(),
        }),
        Ok(_) if if_exists == IfExists::Replace => Ok(()),
        Ok(_) => Err(OutputError::Exists {
            path: path.to_owned(),
        }),
    }
}

fn is_empty(dir: &Path) -> bool {
    fs::read_dir(dir).is_ok_and(|mut entries| entries.next().is_none())
}

/// Removes a temporary a killed run left: a file or link of that name, or a folder synth
/// marked (or an empty one). Anything else under a synth temporary name is refused.
fn clear_temporary(temp: &Path) -> Result<(), OutputError> {
    match fs::symlink_metadata(temp) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(io_error(temp)(e)),
        Ok(meta) if !meta.is_dir() => fs::remove_file(temp).map_err(io_error(temp)),
        Ok(_) if is_empty(temp) || is_synth_folder(temp) => {
            fs::remove_dir_all(temp).map_err(io_error(temp))
        }
        Ok(_) => Err(OutputError::NotSynthFolder {
            path: temp.to_owned(),
        }),
    }
}

/// A file output written to its temporary, waiting for [`StagedFile::commit`]; dropped
/// uncommitted, it removes the temporary.
#[derive(Debug)]
pub struct StagedFile {
    output: PathBuf,
    at: PathBuf,
    temp: PathBuf,
    if_exists: IfExists,
    committed: bool,
}

impl StagedFile {
    /// Checks `path` as [`check_file`] does, creates its folder, and writes `bytes` to
    /// `.NAME.synth-partial` beside it (replacing a stale one), flushed to disk.
    pub fn write(path: &Path, bytes: &[u8], if_exists: IfExists) -> Result<Self, OutputError> {
        let at = location(path)?;
        check_file_at(path, &at, if_exists)?;
        let (parent, temp) = parent_and_temporary(path, &at)?;
        fs::create_dir_all(&parent).map_err(io_error(&parent))?;
        if fs::symlink_metadata(&temp).is_ok_and(|m| m.is_dir()) {
            clear_temporary(&temp)?;
        }
        let staged = Self {
            output: path.to_owned(),
            at,
            temp,
            if_exists,
            committed: false,
        };
        let written = fs::File::create(&staged.temp).and_then(|mut file| {
            file.write_all(bytes)?;
            file.sync_all()
        });
        written.map_err(io_error(&staged.temp))?;
        Ok(staged)
    }

    /// Renames the temporary over the output, checking once more that it may be replaced.
    pub fn commit(mut self) -> Result<(), OutputError> {
        check_file_at(&self.output, &self.at, self.if_exists)?;
        fs::rename(&self.temp, &self.at).map_err(io_error(&self.output))?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for StagedFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_file(&self.temp);
        }
    }
}

/// Writes `bytes` to the file `path` atomically: [`StagedFile::write`], then
/// [`StagedFile::commit`].
pub fn write_file(path: &Path, bytes: &[u8], if_exists: IfExists) -> Result<(), OutputError> {
    StagedFile::write(path, bytes, if_exists)?.commit()
}

/// A folder output being built in its temporary `.NAME.synth-partial/`, which holds
/// [`EXPORT_MARKER_FILE`] from the start; [`StagedDir::commit`] renames it into place, and
/// dropping it uncommitted removes it.
#[derive(Debug)]
pub struct StagedDir {
    output: PathBuf,
    at: PathBuf,
    temp: PathBuf,
    replaced: PathBuf,
    if_exists: IfExists,
    committed: bool,
}

impl StagedDir {
    /// Checks `path` as [`check_dir`] does, clears temporaries a killed run left beside it, and
    /// creates the temporary folder with the marker (holding `marker_text`).
    pub fn create(
        path: &Path,
        marker_text: &str,
        if_exists: IfExists,
    ) -> Result<Self, OutputError> {
        let at = location(path)?;
        check_dir_at(path, &at, if_exists)?;
        let (parent, temp) = parent_and_temporary(path, &at)?;
        let replaced = parent.join(replaced_name(at.file_name().unwrap_or_default()));
        clear_temporary(&temp)?;
        clear_temporary(&replaced)?;
        fs::create_dir_all(&parent).map_err(io_error(&parent))?;
        fs::create_dir(&temp).map_err(io_error(&temp))?;
        let staged = Self {
            output: path.to_owned(),
            at,
            temp,
            replaced,
            if_exists,
            committed: false,
        };
        let marker = staged.temp.join(EXPORT_MARKER_FILE);
        fs::write(&marker, marker_text).map_err(io_error(&marker))?;
        Ok(staged)
    }

    /// The temporary folder to write the output's files into.
    pub fn path(&self) -> &Path {
        &self.temp
    }

    /// Puts the folder in place of the output, replacing an existing one (checked once more).
    pub fn commit(mut self) -> Result<(), OutputError> {
        check_dir_at(&self.output, &self.at, self.if_exists)?;
        let replacing = fs::symlink_metadata(&self.at).is_ok();
        if replacing {
            fs::rename(&self.at, &self.replaced).map_err(io_error(&self.output))?;
        }
        if let Err(source) = fs::rename(&self.temp, &self.at) {
            if replacing {
                let _ = fs::rename(&self.replaced, &self.at);
            }
            return Err(io_error(&self.output)(source));
        }
        self.committed = true;
        if replacing {
            fs::remove_dir_all(&self.replaced).map_err(io_error(&self.replaced))?;
        }
        Ok(())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_dir_all(&self.temp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::TestDir as Dir;

    fn names(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = fs::read_dir(dir)
            .expect("list")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    /// A dataset root with its files, and the bytes of its annotations.
    fn dataset(dir: &Path) -> PathBuf {
        let root = dir.join("ds");
        for sub in SAMPLE_DIRS {
            fs::create_dir_all(root.join(sub)).expect("mkdir");
        }
        fs::write(root.join(ANNOTATIONS_FILE), b"{}\n").expect("write");
        fs::write(root.join(MANIFEST_FILE), b"{}").expect("write");
        fs::write(root.join("rgb/000000.png"), b"png").expect("write");
        root
    }

    #[test]
    fn files_are_refused_replaced_and_never_left_half_written() {
        let dir = Dir::new("atomic-file");
        let out = dir.0.join("sub/out.json");
        write_file(&out, b"one", IfExists::Refuse).expect("fresh write");
        assert_eq!(fs::read(&out).expect("read"), b"one");
        let refused = write_file(&out, b"two", IfExists::Refuse).expect_err("exists");
        assert!(matches!(refused, OutputError::Exists { .. }), "{refused}");
        assert!(refused.to_string().contains("--overwrite"), "{refused}");
        assert_eq!(fs::read(&out).expect("read"), b"one");
        write_file(&out, b"two", IfExists::Replace).expect("replace");
        assert_eq!(fs::read(&out).expect("read"), b"two");
        assert_eq!(names(&dir.0.join("sub")), ["out.json"]);

        // A stale temporary from a killed run is overwritten, and a staged file dropped
        // before its commit leaves nothing.
        let temp = dir.0.join("sub/.next.json.synth-partial");
        fs::write(&temp, b"half").expect("write");
        let next = dir.0.join("sub/next.json");
        drop(StagedFile::write(&next, b"whole", IfExists::Refuse).expect("stage"));
        assert_eq!(names(&dir.0.join("sub")), ["out.json"]);
        write_file(&next, b"whole", IfExists::Refuse).expect("write");
        assert_eq!(fs::read(&next).expect("read"), b"whole");
        assert_eq!(names(&dir.0.join("sub")), ["next.json", "out.json"]);

        // A folder is never replaced by a file.
        let folder = dir.0.join("folder");
        fs::create_dir_all(&folder).expect("mkdir");
        let refused = write_file(&folder, b"x", IfExists::Replace).expect_err("folder");
        assert!(
            matches!(refused, OutputError::IsAFolder { .. }),
            "{refused}"
        );
    }

    #[test]
    fn folders_are_built_aside_and_replaced_only_if_synth_wrote_them() {
        let dir = Dir::new("atomic-folder");
        let out = dir.0.join("bop");
        let staged = StagedDir::create(&out, "synth export bop\n", IfExists::Refuse).expect("new");
        fs::write(staged.path().join("camera.json"), b"{}").expect("write");
        assert!(
            !out.exists(),
            "nothing under the final name before the commit"
        );
        staged.commit().expect("commit");
        assert_eq!(names(&out), [".synth-export", "camera.json"]);
        assert_eq!(names(&dir.0), ["bop"]);

        let refused = StagedDir::create(&out, "", IfExists::Refuse).expect_err("exists");
        assert!(matches!(refused, OutputError::Exists { .. }), "{refused}");
        let staged = StagedDir::create(&out, "marker", IfExists::Replace).expect("replace");
        fs::write(staged.path().join("scene_gt.json"), b"[]").expect("write");
        staged.commit().expect("commit");
        assert_eq!(names(&out), [".synth-export", "scene_gt.json"]);
        assert_eq!(names(&dir.0), ["bop"]);

        // Dropped before its commit, a staged folder removes itself.
        let staged = StagedDir::create(&out, "", IfExists::Replace).expect("replace");
        fs::write(staged.path().join("half.png"), b"x").expect("write");
        drop(staged);
        assert_eq!(names(&dir.0), ["bop"]);
        assert_eq!(names(&out), [".synth-export", "scene_gt.json"]);

        // A user's folder is kept even with Replace; an empty one is taken.
        let mine = dir.0.join("mine");
        fs::create_dir_all(&mine).expect("mkdir");
        fs::write(mine.join("notes.txt"), b"mine").expect("write");
        for if_exists in [IfExists::Refuse, IfExists::Replace] {
            let refused = StagedDir::create(&mine, "", if_exists).expect_err("not synth's");
            assert!(
                matches!(refused, OutputError::NotSynthFolder { .. }),
                "{refused}"
            );
        }
        assert_eq!(names(&mine), ["notes.txt"]);
        let empty = dir.0.join("empty");
        fs::create_dir_all(&empty).expect("mkdir");
        StagedDir::create(&empty, "", IfExists::Refuse)
            .expect("empty folder")
            .commit()
            .expect("commit");
        assert_eq!(names(&empty), [".synth-export"]);
    }

    #[test]
    fn temporaries_of_a_killed_run_are_cleared_unless_they_are_not_synths() {
        let dir = Dir::new("atomic-stale");
        let out = dir.0.join("nocs");
        let stale = dir.0.join(".nocs.synth-partial");
        fs::create_dir_all(stale.join("train/00000")).expect("mkdir");
        fs::write(stale.join(EXPORT_MARKER_FILE), b"").expect("write");
        fs::write(stale.join("train/00000/0000_color.png"), b"half").expect("write");
        let replaced = dir.0.join(".nocs.synth-replaced");
        fs::create_dir_all(&replaced).expect("mkdir");
        let staged = StagedDir::create(&out, "", IfExists::Refuse).expect("stale cleared");
        assert_eq!(names(staged.path()), [".synth-export"]);
        staged.commit().expect("commit");
        assert_eq!(names(&dir.0), ["nocs"]);

        fs::create_dir_all(&stale).expect("mkdir");
        fs::write(stale.join("keep.txt"), b"mine").expect("write");
        let refused = StagedDir::create(&out, "", IfExists::Replace).expect_err("foreign");
        assert!(
            matches!(refused, OutputError::NotSynthFolder { .. }),
            "{refused}"
        );
        assert_eq!(fs::read(stale.join("keep.txt")).expect("kept"), b"mine");
    }

    #[test]
    fn outputs_on_the_dataset_are_refused_however_they_are_named() {
        let dir = Dir::new("atomic-guard");
        let root = dataset(&dir.0);
        let ok = |out: &Path| check_outside_dataset(&root, out);
        ok(&root.join("coco.json")).expect("an export beside the dataset");
        ok(&root.join("bop")).expect("a folder export beside the dataset");
        ok(&dir.0.join("elsewhere/new/out.json")).expect("outside");
        ok(&root.join("new/../pix3d.json")).expect("beside, through a missing folder");
        for rel in [
            "annotations.jsonl",
            "manifest.json",
            "rgb",
            "rgb/000000.png",
            "models/new/x.json",
            "depth/../annotations.jsonl",
            "lf/missing/../../manifest.json",
            "./mask/.",
        ] {
            let refused = ok(&root.join(rel)).expect_err(rel);
            assert!(
                matches!(refused, OutputError::DatasetFile { .. }),
                "{rel}: {refused}"
            );
            assert!(refused.to_string().contains("source dataset"), "{refused}");
        }
        for held in [root.clone(), root.join("rgb/.."), dir.0.clone()] {
            let refused = ok(&held).expect_err("holds the dataset");
            assert!(
                matches!(refused, OutputError::HoldsDataset { .. }),
                "{refused}"
            );
        }
        #[cfg(unix)]
        {
            let link_dir = dir.0.join("link-to-ds");
            std::os::unix::fs::symlink(&root, &link_dir).expect("link");
            let link_file = dir.0.join("link.json");
            std::os::unix::fs::symlink(root.join(ANNOTATIONS_FILE), &link_file).expect("link");
            for out in [
                link_dir.join("annotations.jsonl"),
                link_dir.join("rgb/x"),
                link_file,
            ] {
                let refused = ok(&out).expect_err("through a link");
                assert!(
                    matches!(refused, OutputError::DatasetFile { .. }),
                    "{refused}"
                );
            }
            ok(&link_dir.join("coco.json")).expect("beside, through a link");
        }
    }
}
