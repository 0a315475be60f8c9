//! The webdataset layout of a run (`synth generate --format webdataset`): samples in `.tar`
//! shards that `webdataset.WebDataset` reads unchanged, beside `manifest.json` and `models/`.
//!
//! Shard `t` is `samples-TTTTTT.tar` and holds samples `[t S, min((t + 1) S, n))` for shard
//! size `S`, each as consecutive members `KEY.rgb.png`, `KEY.lf.exr`, `KEY.mask.png`,
//! `KEY.depth.exr` and `KEY.json`, `KEY` the image id as the directory layout numbers its
//! files (`000012`). A sample file `DIR/KEY.EXT` of the directory layout becomes the member
//! `KEY.DIR.EXT` with the same bytes, and `KEY.json` holds the sample's line of
//! `annotations.jsonl`, newline included, byte for byte. The tar bytes are fixed by the
//! members ([`super::tar`]), so a shard's file depends only on the run and its index.
//!
//! [`scan_shards`] is how a resumed run or a merge finds the shards that are complete.

use std::collections::BTreeSet;
use std::fs;
use std::io::{Read as _, Seek as _, SeekFrom};
use std::ops::Range;
use std::path::{Path, PathBuf};

use super::tar::{MemberEntry, TarError, list_members};
use super::{DatasetError, ImageAnnotation};

/// What a shard's file name starts with.
pub const SHARD_FILE_PREFIX: &str = "samples-";
/// What a shard's file name ends with.
pub const SHARD_FILE_EXTENSION: &str = "tar";
/// Samples per shard unless `--shard-size` says otherwise: about 0.7 GB of 512 x 512 samples.
pub const DEFAULT_SHARD_SIZE: u64 = 1000;
/// The largest `--shard-size` accepted.
pub const MAX_SHARD_SIZE: u64 = 1_000_000;
/// The extension of the member holding a sample's annotation line.
pub const ANNOTATION_MEMBER_EXTENSION: &str = "json";

/// The file name of shard `index` (`samples-000003.tar`).
pub fn shard_file_name(index: u64) -> String {
    format!("{SHARD_FILE_PREFIX}{index:06}.{SHARD_FILE_EXTENSION}")
}

/// The shard index a file name names, if it is a shard's name.
pub fn shard_index_of(name: &str) -> Option<u64> {
    let digits = name
        .strip_prefix(SHARD_FILE_PREFIX)?
        .strip_suffix(SHARD_FILE_EXTENSION)?
        .strip_suffix('.')?;
    let index: u64 = digits.parse().ok()?;
    (digits.bytes().all(|b| b.is_ascii_digit()) && shard_file_name(index) == name).then_some(index)
}

/// Number of shards of a run of `n` samples, `shard_size` per shard.
pub fn shard_count(n: u64, shard_size: u64) -> u64 {
    n.div_ceil(shard_size.max(1))
}

/// The samples shard `index` holds.
pub fn shard_samples(index: u64, n: u64, shard_size: u64) -> Range<u64> {
    let start = index.saturating_mul(shard_size).min(n);
    start..index.saturating_add(1).saturating_mul(shard_size).min(n)
}

/// The sample key of image `image_id`: the stem of its files in the directory layout.
pub fn sample_key(image_id: u64) -> String {
    format!("{image_id:06}")
}

/// The member a sample file of the directory layout becomes: `rgb/000012.png` ->
/// `000012.rgb.png`. A path without a folder keeps its name.
pub fn member_name(relative: &str) -> String {
    let Some((dir, file)) = relative.rsplit_once('/') else {
        return relative.to_owned();
    };
    match file.split_once('.') {
        Some((stem, extension)) => format!("{stem}.{dir}.{extension}"),
        None => format!("{file}.{dir}"),
    }
}

/// The member holding image `image_id`'s annotation line (`000012.json`).
pub fn annotation_member_name(image_id: u64) -> String {
    format!("{}.{ANNOTATION_MEMBER_EXTENSION}", sample_key(image_id))
}

/// What [`scan_shards`] found: the leading shards that are complete.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ScannedShards {
    /// How many shards, from the first asked for, are complete.
    pub complete: u64,
    /// The ids of the models their samples use.
    pub model_ids: BTreeSet<String>,
    /// Their files' sizes in bytes, in order.
    pub bytes: Vec<u64>,
}

/// Reads the annotation lines of a shard file and checks that it holds exactly the samples
/// `samples`, each as a run of members of its key ending in its annotation line, whose
/// `image_id` is the sample's. Returns the annotations and the file's size.
pub fn read_shard_annotations(
    path: &Path,
    samples: Range<u64>,
) -> Result<(Vec<ImageAnnotation>, u64), DatasetError> {
    let io = |source| DatasetError::Io {
        path: path.to_owned(),
        source,
    };
    let mut file = fs::File::open(path).map_err(io)?;
    let (members, end) = list_members(path, &mut file)?;
    let length = file.metadata().map_err(io)?.len();
    let invalid = |problem: String| DatasetError::InvalidManifest {
        path: path.to_owned(),
        problem,
    };
    if end != length {
        return Err(invalid(format!(
            "{} bytes after the archive's end blocks",
            length - end
        )));
    }
    let mut annotations = Vec::new();
    let mut members = members.iter().peekable();
    for image_id in samples.clone() {
        let key = sample_key(image_id);
        let belongs = |m: &&MemberEntry| m.name.split_once('.').is_some_and(|(k, _)| k == key);
        let mut json: Option<&MemberEntry> = None;
        while let Some(member) = members.next_if(belongs) {
            json = (member.name == annotation_member_name(image_id)).then_some(member);
        }
        let Some(json) = json else {
            return Err(invalid(format!(
                "sample {image_id} is missing or does not end with {}",
                annotation_member_name(image_id)
            )));
        };
        let mut line = vec![0u8; json.size as usize];
        file.seek(SeekFrom::Start(json.offset)).map_err(io)?;
        file.read_exact(&mut line).map_err(io)?;
        let record: ImageAnnotation =
            serde_json::from_slice(&line).map_err(|source| DatasetError::BadRecord {
                path: path.to_owned(),
                line: annotations.len() + 1,
                source,
            })?;
        if record.image_id != image_id {
            return Err(invalid(format!(
                "{} holds image {}",
                json.name, record.image_id
            )));
        }
        annotations.push(record);
    }
    if let Some(extra) = members.next() {
        return Err(invalid(format!(
            "member {} lies outside samples {}..{}",
            extra.name, samples.start, samples.end
        )));
    }
    Ok((annotations, length))
}

/// Finds how many of the shards `shards` of a run of `n` samples (`shard_size` per shard) are
/// complete in `root`, in order: a shard counts when its file exists and
/// [`read_shard_annotations`] accepts it; the scan stops at the first that does not.
pub fn scan_shards(
    root: &Path,
    shards: Range<u64>,
    n: u64,
    shard_size: u64,
) -> Result<ScannedShards, DatasetError> {
    let mut scanned = ScannedShards::default();
    for index in shards {
        let path = root.join(shard_file_name(index));
        if !path.is_file() {
            break;
        }
        match read_shard_annotations(&path, shard_samples(index, n, shard_size)) {
            Ok((annotations, bytes)) => {
                for record in &annotations {
                    for object in &record.objects {
                        scanned.model_ids.insert(object.model.id.clone());
                    }
                }
                scanned.bytes.push(bytes);
                scanned.complete += 1;
            }
            Err(DatasetError::Io { path, source }) => {
                return Err(DatasetError::Io { path, source });
            }
            Err(_) => break,
        }
    }
    Ok(scanned)
}

/// The shard files of `root` whose names [`shard_index_of`] reads, sorted by index.
pub fn shard_files(root: &Path) -> Result<Vec<(u64, PathBuf)>, DatasetError> {
    let entries = fs::read_dir(root).map_err(|source| DatasetError::Io {
        path: root.to_owned(),
        source,
    })?;
    let mut files: Vec<(u64, PathBuf)> = entries
        .flatten()
        .filter_map(|e| {
            let index = shard_index_of(&e.file_name().to_string_lossy())?;
            Some((index, e.path()))
        })
        .collect();
    files.sort();
    Ok(files)
}

impl From<TarError> for DatasetError {
    fn from(error: TarError) -> Self {
        match error {
            TarError::Io { path, source } => DatasetError::Io { path, source },
            TarError::Corrupt {
                path,
                offset,
                problem,
            } => DatasetError::Decode {
                path,
                detail: format!("not a complete tar archive: {problem} at byte {offset}"),
            },
            other => DatasetError::Encode {
                what: "tar member",
                detail: other.to_string(),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_the_layout() {
        assert_eq!(shard_file_name(3), "samples-000003.tar");
        assert_eq!(shard_index_of("samples-000003.tar"), Some(3));
        assert_eq!(shard_index_of("samples-3.tar"), None);
        assert_eq!(shard_index_of("samples-000003.tar.partial"), None);
        assert_eq!(shard_index_of("samples-+00003.tar"), None);
        assert_eq!(member_name("rgb/000012.png"), "000012.rgb.png");
        assert_eq!(member_name("lf/000012.exr"), "000012.lf.exr");
        assert_eq!(member_name("depth/1234567.exr"), "1234567.depth.exr");
        assert_eq!(annotation_member_name(12), "000012.json");
    }

    #[test]
    fn shards_cover_the_run_once() {
        for (n, size) in [(1u64, 1u64), (7, 3), (9, 3), (10, 1000)] {
            let count = shard_count(n, size);
            let mut next = 0;
            for t in 0..count {
                let samples = shard_samples(t, n, size);
                assert_eq!(samples.start, next);
                assert!(!samples.is_empty() && samples.end - samples.start <= size);
                next = samples.end;
            }
            assert_eq!(next, n, "n {n}, size {size}");
        }
    }
}
