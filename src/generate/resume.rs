//! Continuing an interrupted run: check that the run's models, background photos and
//! environment maps are the ones its manifest records, find the samples that are done, cut a
//! torn annotation line, re-verify the last samples' files and clear temporary files.
//!
//! Invariant that makes this sound: a sample's files are renamed into place before its
//! annotation line is appended, and lines are appended in index order. So every complete line
//! names a complete sample, and the samples after the last line are redone from scratch (their
//! bytes depend only on the seed, the draw key and the index).

use std::collections::BTreeSet;
use std::fs;
use std::io::{BufRead as _, BufReader};
use std::ops::Range;
use std::path::Path;

use super::{DATASET_DIRS, GenerateConfig, GenerateError};
use crate::dataset::files::TEMP_SUFFIX;
use crate::dataset::manifest::FileSetRecord;
use crate::dataset::{
    ANNOTATIONS_FILE, DatasetError, ImageAnnotation, MANIFEST_FILE, read_manifest,
    read_sample_files,
};

/// How many of the last done samples a resume decodes again before trusting them.
pub const RESUME_REVERIFY_SAMPLES: usize = 4;

/// What a resume found.
pub(super) struct Recovered {
    /// Samples of the range already done.
    pub done: u64,
    /// Ids of the models the done samples use.
    pub model_ids: BTreeSet<String>,
}

fn io_error(path: &Path) -> impl Fn(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Refuses to resume a dataset begun with another model source or library, or other
/// background photos or environment maps.
pub(super) fn check_sources(config: &GenerateConfig) -> Result<(), GenerateError> {
    let path = config.out_dir.join(MANIFEST_FILE);
    let manifest = read_manifest(&config.out_dir).map_err(|e| match e {
        DatasetError::BadManifest { path, source } => GenerateError::ResumeMismatch {
            path,
            detail: format!("not a synth manifest: {source}"),
        },
        other => GenerateError::Dataset(other),
    })?;
    let mismatch = |detail: String| GenerateError::ResumeMismatch {
        path: path.clone(),
        detail,
    };
    check_presence(
        "background photos",
        manifest.backgrounds.as_ref(),
        config.backgrounds.as_ref().map(|b| b.record()),
        &mismatch,
    )?;
    if let (Some(recorded), Some(photos)) = (&manifest.backgrounds, &config.backgrounds) {
        photos.check_matches(recorded)?;
    }
    check_presence(
        "environment maps",
        manifest.environments.as_ref(),
        config.environments.as_ref().map(|e| e.record()),
        &mismatch,
    )?;
    if let (Some(recorded), Some(maps)) = (&manifest.environments, &config.environments) {
        maps.check_matches(recorded)?;
    }
    check_presence(
        "distractor model files",
        manifest.distractor_files.as_ref(),
        config.distractor_files.as_ref().map(|d| d.record()),
        &mismatch,
    )?;
    if let (Some(recorded), Some(files)) = (&manifest.distractor_files, &config.distractor_files) {
        files.check_matches(recorded)?;
    }
    match (&manifest.library, config.models.library()) {
        (None, None) => {}
        (Some(recorded), Some(library)) => library.check_matches(recorded)?,
        (Some(recorded), None) => {
            let dir = &recorded.dir;
            return Err(mismatch(format!(
                "the run draws from the model library {dir}, not procedural models"
            )));
        }
        (None, Some(library)) => {
            let dir = &library.record().dir;
            return Err(mismatch(format!(
                "the run draws procedural models, not the library {dir}"
            )));
        }
    }
    let draw_key = format!("{:016x}", config.draw_key());
    if manifest.draw_key.as_deref() != Some(draw_key.as_str()) {
        let recorded = manifest.draw_key.as_deref().unwrap_or("absent");
        return Err(mismatch(format!(
            "the run's draw key is {recorded}, and these settings give {draw_key}"
        )));
    }
    Ok(())
}

/// Refuses a folder of inputs (`what`, as the messages name it) that the run drew from and is
/// not given now, or the other way round.
fn check_presence(
    what: &str,
    recorded: Option<&FileSetRecord>,
    given: Option<&FileSetRecord>,
    mismatch: &dyn Fn(String) -> GenerateError,
) -> Result<(), GenerateError> {
    match (recorded, given) {
        (Some(recorded), None) => Err(mismatch(format!(
            "the run draws {what} from {}, and none are given",
            recorded.dir
        ))),
        (None, Some(given)) => Err(mismatch(format!(
            "the run has no {what}, not those in {}",
            given.dir
        ))),
        _ => Ok(()),
    }
}

/// Whether every file of a sample exists, decodes and has the annotated size.
fn sample_files_decode(root: &Path, record: &ImageAnnotation) -> bool {
    read_sample_files(root, record).is_ok()
}

/// Scans `root` for the done samples of `range` and leaves it ready to append the rest.
pub(super) fn recover(root: &Path, range: Range<u64>) -> Result<Recovered, GenerateError> {
    let path = root.join(ANNOTATIONS_FILE);
    // (byte offset of the line's start, record) for the last few lines.
    let mut tail: Vec<(u64, ImageAnnotation)> = Vec::new();
    let mut model_ids = BTreeSet::new();
    let mut done = 0u64;
    let mut good_bytes = 0u64;
    if path.exists() {
        let file = fs::File::open(&path).map_err(io_error(&path))?;
        let mut reader = BufReader::new(file);
        let mut line = String::new();
        loop {
            line.clear();
            let read = reader.read_line(&mut line).map_err(io_error(&path))?;
            if read == 0 || !line.ends_with('\n') {
                break;
            }
            let Ok(record) = serde_json::from_str::<ImageAnnotation>(&line) else {
                break;
            };
            if record.image_id != range.start + done || record.image_id >= range.end {
                break;
            }
            let line_start = good_bytes;
            good_bytes += read as u64;
            done += 1;
            for object in &record.objects {
                model_ids.insert(object.model.id.clone());
            }
            tail.push((line_start, record));
            if tail.len() > RESUME_REVERIFY_SAMPLES {
                tail.remove(0);
            }
        }
    }
    // Keep the samples up to the first of the last few whose files do not decode.
    let mut cut = None;
    for (k, (_, record)) in tail.iter().enumerate() {
        if !sample_files_decode(root, record) {
            cut = Some(k);
            break;
        }
    }
    if let Some(k) = cut {
        done -= (tail.len() - k) as u64;
        good_bytes = tail[k].0;
    }
    if path.exists() {
        let file = fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .map_err(io_error(&path))?;
        file.set_len(good_bytes).map_err(io_error(&path))?;
    }
    for dir in DATASET_DIRS {
        let dir = root.join(dir);
        let Ok(entries) = fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().ends_with(TEMP_SUFFIX) {
                let p = entry.path();
                fs::remove_file(&p).map_err(io_error(&p))?;
            }
        }
    }
    Ok(Recovered { done, model_ids })
}
