//! Combining shard datasets into the dataset one run would have written, byte for byte.
//!
//! Shards of a run hold contiguous blocks of its samples (`synth generate --shard K/N`). The
//! merge copies (or hard-links) every sample file, concatenates the annotation lines in shard
//! order and unites the models; shards of a webdataset run (`--format webdataset`) hold whole
//! `.tar` shards, which the merge copies (or links) as they are. The manifest of the whole run is written first marked
//! unfinished (`complete: false`) and last as it is, so an interrupted merge is recognisable,
//! and a rerun with `overwrite` replaces it. The merge holds the output's lock throughout.

use std::collections::BTreeMap;
use std::fs;
use std::io::{BufRead as _, BufReader, Write as _};
use std::path::{Path, PathBuf};

use super::files::{OverwriteError, check_new_dataset, prepare_new_dataset, write_atomic};
use super::lock::{LockError, OutputLock};
use super::manifest::{Manifest, ModelInfo, WebdatasetInfo};
use super::webdataset::shard_file_name;
use super::{ANNOTATIONS_FILE, DatasetError, ImageAnnotation, MANIFEST_FILE, SAMPLE_DIRS};

/// Why shards cannot be merged.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MergeError {
    /// A file could not be read or written.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// A shard's manifest is not a finished shard's.
    #[error("{path}: {problem}")]
    BadShard {
        /// The shard's manifest.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The shards do not belong to one run or do not cover it.
    #[error("shards do not form one run: {0}")]
    Mismatch(String),
    /// The output directory cannot take the merged dataset.
    #[error(transparent)]
    Output(#[from] OverwriteError),
    /// The output directory is locked by another process.
    #[error(transparent)]
    Lock(#[from] LockError),
}

/// How sample files reach the merged dataset.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Transfer {
    /// Copy every file.
    #[default]
    Copy,
    /// Hard-link every file (same file system only); falls back to copying per file.
    HardLink,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_owned(),
        source,
    }
}

/// A shard's manifest, through the dataset reader (a folder without one is "not a synth
/// dataset"); an unreadable manifest is a bad shard.
fn read_manifest(root: &Path) -> Result<Manifest, MergeError> {
    super::read_manifest(root).map_err(|e| match e {
        DatasetError::BadManifest { path, source } => MergeError::BadShard {
            path,
            problem: format!("not a synth manifest: {source}"),
        },
        other => other.into(),
    })
}

/// The manifest of the whole run that `shards` (dataset roots) are parts of; checks that they
/// are finished, belong to one run and cover it exactly once.
pub fn merged_manifest(shards: &[PathBuf]) -> Result<Manifest, MergeError> {
    let mut by_index: BTreeMap<u64, (PathBuf, Manifest)> = BTreeMap::new();
    for root in shards {
        let manifest = read_manifest(root)?;
        let path = root.join(MANIFEST_FILE);
        let Some(shard) = manifest.shard else {
            return Err(MergeError::BadShard {
                path,
                problem: "not a shard (no \"shard\" entry)".into(),
            });
        };
        if !manifest.complete {
            return Err(MergeError::BadShard {
                path,
                problem: format!(
                    "shard {} of {} is unfinished; run synth generate --resume --out {}",
                    shard.index,
                    shard.count,
                    root.display()
                ),
            });
        }
        if let Some((other, _)) = by_index.get(&shard.index) {
            return Err(MergeError::Mismatch(format!(
                "shard {} appears twice ({} and {})",
                shard.index,
                other.display(),
                root.display()
            )));
        }
        by_index.insert(shard.index, (root.clone(), manifest));
    }
    let Some((_, (_, first))) = by_index.iter().next() else {
        return Err(MergeError::Mismatch("no shards given".into()));
    };
    let first = first.clone();
    let count = first.shard.map_or(0, |s| s.count);
    let mut models: BTreeMap<String, ModelInfo> = BTreeMap::new();
    let mut adapters: Vec<String> = Vec::new();
    for (index, (root, m)) in &by_index {
        let same_run = m.seed == first.seed
            && m.draw_key == first.draw_key
            && m.format_version == first.format_version
            && m.n == first.n
            && m.scene == first.scene
            && m.exr_compression == first.exr_compression
            && m.lf_precision == first.lf_precision
            && m.lf_crop == first.lf_crop
            && m.synth_version == first.synth_version
            && m.shard.map(|s| s.count) == Some(count)
            && m.library.as_ref().map(|l| &l.fingerprint)
                == first.library.as_ref().map(|l| &l.fingerprint)
            && m.backgrounds.as_ref().map(|b| &b.fingerprint)
                == first.backgrounds.as_ref().map(|b| &b.fingerprint)
            && m.environments.as_ref().map(|e| &e.fingerprint)
                == first.environments.as_ref().map(|e| &e.fingerprint)
            && m.distractor_files.as_ref().map(|d| &d.fingerprint)
                == first.distractor_files.as_ref().map(|d| &d.fingerprint)
            && m.webdataset.as_ref().map(|w| w.shard_size)
                == first.webdataset.as_ref().map(|w| w.shard_size);
        if !same_run {
            return Err(MergeError::Mismatch(format!(
                "{} is shard {index} of another run (seed, n, scene, compression, synth \
                 version, shard count, model library, background photos, environment maps, \
                 distractor files and format must agree)",
                root.display()
            )));
        }
        for info in &m.models {
            if let Some(existing) = models.get(&info.id)
                && existing != info
            {
                return Err(MergeError::Mismatch(format!(
                    "model {} differs between shards",
                    info.id
                )));
            }
            models.insert(info.id.clone(), info.clone());
        }
        if !adapters.contains(&m.adapter) {
            adapters.push(m.adapter.clone());
        }
    }
    let missing: Vec<u64> = (0..count).filter(|k| !by_index.contains_key(k)).collect();
    if !missing.is_empty() {
        return Err(MergeError::Mismatch(format!(
            "missing shards {missing:?} of {count}"
        )));
    }
    adapters.sort();
    let webdataset = first.webdataset.as_ref().map(|w| WebdatasetInfo {
        shard_size: w.shard_size,
        shards: by_index
            .values()
            .flat_map(|(_, m)| m.webdataset.iter().flat_map(|w| w.shards.iter().cloned()))
            .collect(),
    });
    if let Some(webdataset) = &webdataset {
        check_tar_shards(webdataset, first.n)?;
    }
    Ok(Manifest {
        shard: None,
        adapter: adapters.join(" | "),
        models: models.into_values().collect(),
        webdataset,
        ..first
    })
}

fn transfer_file(from: &Path, to: &Path, how: Transfer) -> Result<u64, DatasetError> {
    if how == Transfer::HardLink && fs::hard_link(from, to).is_ok() {
        return Ok(0);
    }
    fs::copy(from, to).map_err(io(to))
}

fn manifest_bytes(manifest: &Manifest) -> Result<Vec<u8>, DatasetError> {
    let mut bytes = serde_json::to_vec_pretty(manifest).map_err(|e| DatasetError::Encode {
        what: "manifest",
        detail: e.to_string(),
    })?;
    bytes.push(b'\n');
    Ok(bytes)
}

/// Merges shard datasets into `out`, which must be absent or empty; with `overwrite`, `out`
/// may hold a synth dataset (an interrupted merge, say), whose files are removed first (it is
/// refused, untouched, when it holds anything synth did not write). Returns the bytes copied.
pub fn merge_shards(
    out: &Path,
    shards: &[PathBuf],
    how: Transfer,
    overwrite: bool,
) -> Result<u64, MergeError> {
    let manifest = merged_manifest(shards)?;
    if out.is_dir() {
        check_new_dataset(out, overwrite)?;
    }
    fs::create_dir_all(out).map_err(io(out))?;
    let _lock = OutputLock::acquire(out)?;
    prepare_new_dataset(out, overwrite)?;
    write_atomic(
        &out.join(MANIFEST_FILE),
        &manifest_bytes(&Manifest {
            complete: false,
            ..manifest.clone()
        })?,
    )?;
    for dir in SAMPLE_DIRS {
        if manifest.webdataset.is_some() && dir != MODELS_DIR {
            continue;
        }
        let path = out.join(dir);
        fs::create_dir_all(&path).map_err(io(&path))?;
    }
    let mut ordered: Vec<(u64, &PathBuf)> = Vec::new();
    for root in shards {
        let index = read_manifest(root)?.shard.map_or(0, |s| s.index);
        ordered.push((index, root));
    }
    ordered.sort();

    if manifest.webdataset.is_some() {
        let bytes = merge_tar_shards(out, &ordered, how)?;
        write_atomic(&out.join(MANIFEST_FILE), &manifest_bytes(&manifest)?)?;
        return Ok(bytes);
    }
    let annotations_path = out.join(ANNOTATIONS_FILE);
    let mut annotations = std::io::BufWriter::new(
        fs::File::create(&annotations_path).map_err(io(&annotations_path))?,
    );
    let mut bytes = 0u64;
    let mut next_id = 0u64;
    for (_, root) in ordered {
        let path = root.join(ANNOTATIONS_FILE);
        let reader = BufReader::new(fs::File::open(&path).map_err(io(&path))?);
        for (line_no, line) in reader.lines().enumerate() {
            let line = line.map_err(io(&path))?;
            let record: ImageAnnotation =
                serde_json::from_str(&line).map_err(|source| DatasetError::BadRecord {
                    path: path.clone(),
                    line: line_no + 1,
                    source,
                })?;
            if record.image_id != next_id {
                return Err(MergeError::Mismatch(format!(
                    "{}:{}: image {} where {next_id} was expected",
                    path.display(),
                    line_no + 1,
                    record.image_id
                )));
            }
            for relative in [&record.rgb, &record.lf, &record.mask, &record.depth] {
                bytes += transfer_file(&root.join(relative), &out.join(relative), how)?;
            }
            annotations
                .write_all(line.as_bytes())
                .and_then(|()| annotations.write_all(b"\n"))
                .map_err(io(&annotations_path))?;
            next_id += 1;
        }
        bytes += unite_models(out, root, how)?;
    }
    annotations.flush().map_err(io(&annotations_path))?;
    if next_id != manifest.n {
        return Err(MergeError::Mismatch(format!(
            "the shards hold {next_id} samples, the run has {}",
            manifest.n
        )));
    }
    write_atomic(&out.join(MANIFEST_FILE), &manifest_bytes(&manifest)?)?;
    Ok(bytes)
}

/// Where a dataset's models are.
const MODELS_DIR: &str = "models";

/// Copies (or links) the model files of the shard `root` that `out` lacks.
fn unite_models(out: &Path, root: &Path, how: Transfer) -> Result<u64, DatasetError> {
    let models = root.join(MODELS_DIR);
    let mut entries: Vec<PathBuf> = fs::read_dir(&models)
        .map_err(io(&models))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    let mut bytes = 0;
    for from in entries {
        let Some(name) = from.file_name() else {
            continue;
        };
        let to = out.join(MODELS_DIR).join(name);
        if !to.exists() {
            bytes += transfer_file(&from, &to, how)?;
        }
    }
    Ok(bytes)
}

/// Checks that the `.tar` shards of a merged webdataset run cover its `n` samples in order,
/// each under its layout name.
fn check_tar_shards(webdataset: &WebdatasetInfo, n: u64) -> Result<(), MergeError> {
    let mut next = 0u64;
    for shard in &webdataset.shards {
        let expected = shard_file_name(next / webdataset.shard_size.max(1));
        if shard.first != next || shard.end <= shard.first || shard.file != expected {
            return Err(MergeError::Mismatch(format!(
                "{} holds samples {}..{} where {expected} with sample {next} was expected next",
                shard.file, shard.first, shard.end
            )));
        }
        next = shard.end;
    }
    if next != n {
        return Err(MergeError::Mismatch(format!(
            "the .tar shards hold {next} samples, the run has {n}"
        )));
    }
    Ok(())
}

/// Merges the `.tar` shards of webdataset shard datasets (`ordered` by shard index): checks
/// that every file is the size its shard's manifest records, then copies (or links) the
/// files and the models.
fn merge_tar_shards(
    out: &Path,
    ordered: &[(u64, &PathBuf)],
    how: Transfer,
) -> Result<u64, MergeError> {
    let mut bytes = 0u64;
    for (_, root) in ordered {
        let manifest = read_manifest(root)?;
        for shard in manifest.webdataset.iter().flat_map(|w| &w.shards) {
            let from =
                super::resolve_inside(root, &shard.file).map_err(|e| MergeError::BadShard {
                    path: root.join(MANIFEST_FILE),
                    problem: e.to_string(),
                })?;
            let size = fs::metadata(&from).map_err(io(&from))?.len();
            if size != shard.bytes {
                return Err(MergeError::BadShard {
                    path: from,
                    problem: format!(
                        "is {size} bytes, the shard's manifest records {}",
                        shard.bytes
                    ),
                });
            }
            let to = out.join(&shard.file);
            bytes += transfer_file(&from, &to, how)?;
        }
        bytes += unite_models(out, root, how)?;
    }
    Ok(bytes)
}
