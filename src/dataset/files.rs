//! The names synth gives the files of a dataset root, writing them so that a reader never sees
//! a half-written one, and removing exactly those (`--overwrite`) and nothing else.
//!
//! A dataset root holds what [`crate::dataset`] lists (the sample folders, `annotations.jsonl`,
//! `manifest.json`; for a webdataset run its `samples-*.tar` shards), synth's temporary files (`*.partial`) and lock file, and what `synth
//! export` and `synth preview` write into it ([`crate::dataset::outputs::is_synth_output`]).
//! [`synth_files`] recognises these by the manifest and the layout and refuses the directory
//! when it holds anything else, at any depth.

use std::collections::BTreeSet;
use std::fs;
use std::io::{BufRead as _, Write as _};
use std::ops::Range;
use std::path::{Path, PathBuf};

use super::lock::LOCK_FILE;
use super::manifest::Manifest;
use super::outputs::is_synth_output;
use super::webdataset::shard_index_of;
use super::{
    ANNOTATIONS_FILE, DatasetError, ImageAnnotation, MANIFEST_FILE, SAMPLE_DIRS, read_manifest,
};
use crate::category::Category;

/// Suffix of the temporary file a write goes to before it is renamed into place.
pub const TEMP_SUFFIX: &str = ".partial";

/// Prefix of the probe file a writer creates and removes to learn whether a folder is writable.
pub const WRITE_PROBE_PREFIX: &str = ".synth-write-probe-";

/// The file name of sample `image_id` in sample folder `dir` (`rgb/000012.png`).
pub fn sample_file(dir: &str, image_id: u64) -> String {
    format!("{dir}/{image_id:06}.{}", sample_extension(dir))
}

/// The extension of the files in a sample folder.
fn sample_extension(dir: &str) -> &'static str {
    match dir {
        "lf" | "depth" => "exr",
        _ => "png",
    }
}

/// Writes `bytes` to `path` atomically: into `path.partial` first, then renamed over `path`.
/// On failure the temporary file is removed and `path` is untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    let mut temp = path.as_os_str().to_owned();
    temp.push(TEMP_SUFFIX);
    let temp = Path::new(&temp);
    let result = (|| {
        let mut file = fs::File::create(temp)?;
        file.write_all(bytes)?;
        file.flush()?;
        fs::rename(temp, path)
    })();
    result.map_err(|source| {
        let _ = fs::remove_file(temp);
        DatasetError::Io {
            path: path.to_owned(),
            source,
        }
    })
}

/// Why a directory cannot be overwritten.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OverwriteError {
    /// The directory holds an entry synth did not write.
    #[error(
        "{}: holds '{entry}'{}, which synth did not write; refusing to overwrite (move it \
         away or choose another output)",
        root.display(),
        if *more == 0 { String::new() } else { format!(" and {more} more") }
    )]
    Foreign {
        /// The directory.
        root: PathBuf,
        /// The first such entry, relative to `root`.
        entry: String,
        /// How many more there are.
        more: usize,
    },
    /// The directory's `manifest.json` is not a synth manifest.
    #[error(
        "{}: not a synth manifest ({detail}); refusing to overwrite the directory",
        path.display()
    )]
    NotSynthManifest {
        /// The manifest.
        path: PathBuf,
        /// Why it does not parse.
        detail: String,
    },
    /// The directory holds a dataset and overwriting was not asked for.
    #[error("{}: directory is not empty; pass --overwrite to replace the dataset in it", root.display())]
    NotEmpty {
        /// The directory.
        root: PathBuf,
    },
    /// A file could not be listed or removed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
}

/// The files and folders synth wrote into a dataset root, found by [`synth_files`].
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SynthFiles {
    /// Files, relative to the root, sorted.
    pub files: Vec<PathBuf>,
    /// Folders, relative to the root, deepest first.
    pub dirs: Vec<PathBuf>,
}

/// What a root's manifest says synth may have written into it.
struct Known {
    /// The dataset root.
    root: PathBuf,
    /// Whether the root has a synth manifest: without one, only synth's lock and temporary
    /// files and empty layout folders are recognised.
    manifest: bool,
    /// Image ids whose sample files the layout names.
    samples: Range<u64>,
    /// Sample files the annotation lines name.
    annotated: BTreeSet<String>,
    /// Model files the manifest lists (`models/...`).
    listed_models: BTreeSet<String>,
    /// File stems of models an unfinished run may have written beyond those listed.
    model_stems: BTreeSet<String>,
    /// Whether an unfinished run of procedural models may have written `CATEGORY-NNNN.*`.
    procedural_models: bool,
    /// Indices of the webdataset `.tar` shards the root may hold (empty for the directory
    /// layout).
    tars: Range<u64>,
}

impl Known {
    /// Nothing but empty layout folders: a root without a manifest.
    fn nothing(root: &Path) -> Self {
        Self {
            root: root.to_owned(),
            manifest: false,
            samples: 0..0,
            annotated: BTreeSet::new(),
            listed_models: BTreeSet::new(),
            model_stems: BTreeSet::new(),
            procedural_models: false,
            tars: 0..0,
        }
    }

    fn from_manifest(root: &Path, manifest: &Manifest) -> Self {
        let samples = manifest
            .shard
            .map_or(0..manifest.n, |s| s.first..s.end.max(s.first));
        let mut listed_models = BTreeSet::new();
        for info in &manifest.models {
            listed_models.insert(info.file.clone());
            listed_models.insert(
                Path::new(&info.file)
                    .with_extension("mtl")
                    .to_string_lossy()
                    .into_owned(),
            );
            listed_models.extend(info.textures.iter().cloned());
        }
        let unfinished = !manifest.complete;
        let model_stems = match (&manifest.library, unfinished) {
            (Some(library), true) => library.models.iter().map(|m| m.id.clone()).collect(),
            _ => BTreeSet::new(),
        };
        let tars = manifest.webdataset.as_ref().map_or(0..0, |w| {
            let size = w.shard_size.max(1);
            samples.start / size..samples.end.div_ceil(size)
        });
        Self {
            root: root.to_owned(),
            manifest: true,
            tars,
            samples,
            annotated: annotated_files(root),
            listed_models,
            model_stems,
            procedural_models: unfinished && manifest.library.is_none(),
        }
    }

    fn is_file(&self, rel: &str) -> bool {
        let rel = rel.strip_suffix(TEMP_SUFFIX).unwrap_or(rel);
        let Some((top, rest)) = rel.split_once('/') else {
            let dataset_file = rel == MANIFEST_FILE
                || rel == ANNOTATIONS_FILE
                || self.is_export_output(rel)
                || shard_index_of(rel).is_some_and(|t| self.tars.contains(&t));
            return (self.manifest && dataset_file)
                || rel == LOCK_FILE
                || rel
                    .strip_prefix(WRITE_PROBE_PREFIX)
                    .is_some_and(|pid| matches_pattern(pid, "#"));
        };
        match top {
            "models" => self.is_model_file(rel, rest),
            _ if SAMPLE_DIRS.contains(&top) => {
                self.annotated.contains(rel) || self.is_sample_file(top, rest)
            }
            _ => self.manifest && self.is_export_output(rel),
        }
    }

    /// Whether `synth export` or `synth preview` wrote `rel` (a file or a folder).
    fn is_export_output(&self, rel: &str) -> bool {
        is_synth_output(&self.root, Path::new(rel))
    }

    fn is_sample_file(&self, dir: &str, name: &str) -> bool {
        let Some(stem) = name.strip_suffix(&format!(".{}", sample_extension(dir))) else {
            return false;
        };
        matches_pattern(stem, "#")
            && stem.parse::<u64>().is_ok_and(|i| {
                self.samples.contains(&i) && sample_file(dir, i) == format!("{dir}/{name}")
            })
    }

    fn is_model_file(&self, rel: &str, name: &str) -> bool {
        if self.listed_models.contains(rel) {
            return true;
        }
        let stem = name
            .strip_suffix(".obj")
            .or_else(|| name.strip_suffix(".mtl"))
            .or_else(|| {
                let (stem, k) = name.strip_suffix(".png")?.rsplit_once("-texture")?;
                matches_pattern(k, "#").then_some(stem)
            });
        let Some(stem) = stem else {
            return false;
        };
        self.model_stems.contains(stem)
            || (self.procedural_models
                && stem.rsplit_once('-').is_some_and(|(category, index)| {
                    Category::ALL.iter().any(|c| c.name() == category)
                        && matches_pattern(index, "#")
                }))
    }

    fn is_dir(&self, rel: &str) -> bool {
        let top = rel.split_once('/').map_or(rel, |(top, _)| top);
        if SAMPLE_DIRS.contains(&top) {
            return top == rel;
        }
        self.manifest && self.is_export_output(rel)
    }
}

/// The sample files the lines of `root`'s `annotations.jsonl` name; lines that do not parse
/// (a torn last line) name none.
fn annotated_files(root: &Path) -> BTreeSet<String> {
    let mut files = BTreeSet::new();
    let Ok(file) = fs::File::open(root.join(ANNOTATIONS_FILE)) else {
        return files;
    };
    for line in std::io::BufReader::new(file).lines() {
        let Ok(line) = line else { break };
        if let Ok(record) = serde_json::from_str::<ImageAnnotation>(&line) {
            files.extend([record.rgb, record.lf, record.mask, record.depth]);
        }
    }
    files
}

/// Whether a name matches a pattern: `#` stands for one or more ASCII digits, `*` for one or
/// more characters, anything else for itself.
fn matches_pattern(name: &str, pattern: &str) -> bool {
    fn go(name: &[u8], pattern: &[u8]) -> bool {
        match pattern.split_first() {
            None => name.is_empty(),
            Some((b'#', rest)) => {
                let digits = name.iter().take_while(|b| b.is_ascii_digit()).count();
                (1..=digits).any(|k| go(&name[k..], rest))
            }
            Some((b'*', rest)) => (1..=name.len()).any(|k| go(&name[k..], rest)),
            Some((c, rest)) => name.first() == Some(c) && go(&name[1..], rest),
        }
    }
    go(name.as_bytes(), pattern.as_bytes())
}

fn io_error(path: &Path) -> impl Fn(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Everything synth wrote into the dataset root `root` (its manifest and layout name them),
/// or [`OverwriteError::Foreign`] naming the first entry it did not write, at any depth:
/// another file or folder, a symbolic link, anything that is not a regular file. Without a
/// (synth) manifest only empty layout folders and synth's temporary and lock files are
/// recognised. Reads only; [`remove_synth_files`] removes what this found.
pub fn synth_files(root: &Path) -> Result<SynthFiles, OverwriteError> {
    let manifest_path = root.join(MANIFEST_FILE);
    let known = match fs::symlink_metadata(&manifest_path) {
        Ok(meta) if meta.is_file() => {
            let manifest = read_manifest(root).map_err(|e| match e {
                DatasetError::BadManifest { path, source } => OverwriteError::NotSynthManifest {
                    path,
                    detail: source.to_string(),
                },
                other => OverwriteError::Dataset(other),
            })?;
            Known::from_manifest(root, &manifest)
        }
        _ => Known::nothing(root),
    };
    let mut found = SynthFiles::default();
    let mut foreign = Vec::new();
    walk(root, Path::new(""), &known, &mut found, &mut foreign)?;
    foreign.sort();
    if let Some(first) = foreign.first() {
        return Err(OverwriteError::Foreign {
            root: root.to_owned(),
            entry: first.clone(),
            more: foreign.len() - 1,
        });
    }
    found.files.sort();
    found
        .dirs
        .sort_by_key(|d| std::cmp::Reverse(d.components().count()));
    Ok(found)
}

fn walk(
    root: &Path,
    rel: &Path,
    known: &Known,
    found: &mut SynthFiles,
    foreign: &mut Vec<String>,
) -> Result<(), DatasetError> {
    let dir = root.join(rel);
    let entries = fs::read_dir(&dir).map_err(io_error(&dir))?;
    for entry in entries {
        let entry = entry.map_err(io_error(&dir))?;
        let rel = rel.join(entry.file_name());
        let file_type = entry.file_type().map_err(io_error(&entry.path()))?;
        let name = rel
            .to_str()
            .map(|s| s.replace(std::path::MAIN_SEPARATOR, "/"));
        match name {
            Some(name) if file_type.is_dir() && known.is_dir(&name) => {
                walk(root, &rel, known, found, foreign)?;
                found.dirs.push(rel);
            }
            Some(name) if file_type.is_file() && known.is_file(&name) => found.files.push(rel),
            _ if file_type.is_dir() => list_foreign(root, &rel, foreign)?,
            _ => foreign.push(rel.to_string_lossy().into_owned()),
        }
    }
    Ok(())
}

/// Adds every entry under the foreign folder `rel` (the folder itself when it is empty), so
/// that a refusal names a file, e.g. `lf/archive/old.exr`.
fn list_foreign(root: &Path, rel: &Path, foreign: &mut Vec<String>) -> Result<(), DatasetError> {
    let dir = root.join(rel);
    let mut empty = true;
    for entry in fs::read_dir(&dir).map_err(io_error(&dir))? {
        let entry = entry.map_err(io_error(&dir))?;
        empty = false;
        let rel = rel.join(entry.file_name());
        if entry.file_type().map_err(io_error(&entry.path()))?.is_dir() {
            list_foreign(root, &rel, foreign)?;
        } else {
            foreign.push(rel.to_string_lossy().into_owned());
        }
    }
    if empty {
        foreign.push(rel.to_string_lossy().into_owned());
    }
    Ok(())
}

/// Removes what [`synth_files`] found in `root`: the files, then the folders that are empty.
/// `root` itself stays.
pub fn remove_synth_files(root: &Path, found: &SynthFiles) -> Result<(), DatasetError> {
    for file in &found.files {
        let path = root.join(file);
        match fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(io_error(&path)(e));
            }
            _ => {}
        }
    }
    for dir in &found.dirs {
        let path = root.join(dir);
        match fs::remove_dir(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(io_error(&path)(e));
            }
            _ => {}
        }
    }
    Ok(())
}

/// Checks, reading only, that `root` can take a new dataset: with `overwrite`, that it holds
/// nothing synth did not write; without, that it holds no more than synth's lock and temporary
/// files and empty layout folders. Returns what [`prepare_new_dataset`] would remove.
pub fn check_new_dataset(root: &Path, overwrite: bool) -> Result<SynthFiles, OverwriteError> {
    let not_empty = || OverwriteError::NotEmpty {
        root: root.to_owned(),
    };
    let found = match synth_files(root) {
        Err(OverwriteError::Foreign { .. }) if !overwrite => return Err(not_empty()),
        other => other?,
    };
    let lock = Path::new(LOCK_FILE);
    let scaffolding = |f: &PathBuf| {
        let name = f.to_string_lossy();
        f == lock || name.ends_with(TEMP_SUFFIX) || name.starts_with(WRITE_PROBE_PREFIX)
    };
    if !overwrite && !found.files.iter().all(scaffolding) {
        return Err(not_empty());
    }
    Ok(SynthFiles {
        files: found.files.into_iter().filter(|f| f != lock).collect(),
        dirs: found.dirs,
    })
}

/// Makes `root` ready for a new dataset, with its lock held: [`check_new_dataset`], then
/// removes what it found (nothing is removed when a check fails). The lock file stays.
pub fn prepare_new_dataset(root: &Path, overwrite: bool) -> Result<(), OverwriteError> {
    let found = check_new_dataset(root, overwrite)?;
    Ok(remove_synth_files(root, &found)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_match_digit_runs_and_names() {
        assert!(matches_pattern("000012", "#"));
        assert!(!matches_pattern("", "#"));
        assert!(!matches_pattern("12a", "#"));
        assert!(matches_pattern("000001_000002.png", "#_#.png"));
        assert!(!matches_pattern("000001_.png", "#_#.png"));
    }

    #[test]
    fn sample_files_are_named_by_the_layout_and_the_range() {
        let known = Known {
            samples: 0..12,
            ..Known::nothing(Path::new("/nonexistent"))
        };
        assert!(known.is_file("rgb/000011.png"));
        assert!(known.is_file("lf/000003.exr.partial"));
        assert!(!known.is_file("rgb/000012.png"), "past the run");
        assert!(!known.is_file("rgb/11.png"), "not the layout's name");
        assert!(!known.is_file("rgb/000011.exr"), "wrong extension");
        assert!(!known.is_file("rgb/IMG_0001.jpg"));
        assert!(!known.is_dir("lf/archive"));
        assert!(!known.is_dir("bop/mine"), "no export marker");
    }

    #[test]
    fn model_files_are_the_listed_ones_or_an_unfinished_runs() {
        let mut known = Known {
            listed_models: ["models/chair-0001.obj".to_owned()].into(),
            ..Known::nothing(Path::new("/nonexistent"))
        };
        assert!(known.is_file("models/chair-0001.obj"));
        assert!(!known.is_file("models/chair-0002.obj"));
        assert!(!known.is_file("models/sofa_final_v7.obj"));
        known.procedural_models = true;
        assert!(known.is_file("models/chair-0002.obj"));
        assert!(known.is_file("models/chair-0002-texture3.png"));
        assert!(!known.is_file("models/lamp-0002.obj"));
        assert!(!known.is_file("models/sofa_final_v7.obj"));
    }
}
