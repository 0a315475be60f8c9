//! The dataset as a whole, before any sample: the manifest is there, parses, is complete and
//! agrees with the annotation lines; the lines parse and hold image ids `first..end` once each,
//! in order; every path they name stays inside the root; every model the manifest lists (and
//! every model an annotation names) is there and reads. Each problem is one line of text; the
//! records that parsed go on to the per-sample checks.

use std::fs;
use std::io::Read as _;
use std::path::Path;

use crate::dataset::annotation::OCCLUDED_BELOW_VISIB_FRACT;
use crate::dataset::exr::LfPrecision;
use crate::dataset::manifest::Manifest;
use crate::dataset::reader::validate_manifest;
use crate::dataset::{
    ANNOTATIONS_FILE, DatasetError, ImageAnnotation, MANIFEST_FILE, SampleFile, read_manifest,
    resolve_inside,
};

/// At most this many ids are named in one problem line (missing, duplicated, out of order);
/// the rest are counted.
const IDS_LISTED: usize = 10;

/// What the structure pass found.
#[derive(Clone, Debug)]
pub struct Structure {
    /// Each problem, in words.
    pub problems: Vec<String>,
    /// The annotation records that parsed, in file order.
    pub records: Vec<ImageAnnotation>,
    /// The occlusion threshold: the manifest's, else synth's.
    pub occluded_below_visib_fract: f64,
    /// The location fields' sample type: the manifest's, else f32.
    pub lf_precision: LfPrecision,
}

/// Runs the structure pass over the dataset at `root`. It fails only when `root` is no dataset
/// at all (neither `manifest.json` nor `annotations.jsonl`) or the annotation file cannot be
/// read; everything else is a problem in the result.
pub fn check_structure(root: &Path) -> Result<Structure, DatasetError> {
    let mut problems = Vec::new();
    let annotations_path = root.join(ANNOTATIONS_FILE);
    let manifest = match read_manifest(root) {
        Ok(m) => Some(m),
        Err(DatasetError::NotADataset { .. }) if !annotations_path.exists() => {
            return Err(DatasetError::NotADataset {
                root: root.to_owned(),
            });
        }
        Err(DatasetError::NotADataset { .. }) => {
            problems.push(format!(
                "{}: missing (a dataset synth wrote has one; an interrupted merge or a copy \
                 that left it out does not)",
                root.join(MANIFEST_FILE).display()
            ));
            None
        }
        Err(e) => {
            problems.push(e.to_string());
            None
        }
    };
    let mut threshold = OCCLUDED_BELOW_VISIB_FRACT;
    if let Some(m) = &manifest {
        match validate_manifest(root, m) {
            Ok(t) => threshold = t,
            Err(e) => problems.push(e.to_string()),
        }
        if !m.complete {
            problems.push(format!(
                "{}: complete is false: the run was interrupted or is still running (synth \
                 generate --resume continues it)",
                root.join(MANIFEST_FILE).display()
            ));
        }
    }

    let records = read_records(&annotations_path, &mut problems)?;
    let ids: Vec<u64> = records.iter().map(|(_, r)| r.image_id).collect();
    let (first, end) = match &manifest {
        Some(m) => m.shard.map_or((0, m.n), |s| (s.first, s.end)),
        None => (0, ids.len() as u64),
    };
    if let Some(m) = &manifest {
        let expected = end.saturating_sub(first);
        if ids.len() as u64 != expected {
            problems.push(format!(
                "{}: {} records, but the manifest says {expected} (n = {}{})",
                annotations_path.display(),
                ids.len(),
                m.n,
                m.shard.map_or(String::new(), |s| format!(
                    ", shard {} of {}: samples {}..{}",
                    s.index, s.count, s.first, s.end
                ))
            ));
        }
    }
    check_ids(&annotations_path, &ids, first, end, &mut problems);
    for (line, record) in &records {
        for file in SampleFile::ALL {
            if let Err(reason) = resolve_inside(root, file.of(record)) {
                problems.push(format!(
                    "{}:{line}: {}: {reason}",
                    annotations_path.display(),
                    file.field()
                ));
            }
        }
    }
    if let Some(m) = &manifest {
        check_models(root, m, &records, &mut problems);
    }
    Ok(Structure {
        problems,
        records: records.into_iter().map(|(_, r)| r).collect(),
        occluded_below_visib_fract: threshold,
        lf_precision: manifest.map_or(LfPrecision::F32, |m| m.lf_precision),
    })
}

/// Every line of `annotations.jsonl` that parses, with its line number; each line that does
/// not (a torn last line, a blank line, junk) is a problem.
fn read_records(
    path: &Path,
    problems: &mut Vec<String>,
) -> Result<Vec<(usize, ImageAnnotation)>, DatasetError> {
    let mut text = String::new();
    let opened = fs::File::open(path).and_then(|mut f| f.read_to_string(&mut text));
    match opened {
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            problems.push(format!("{}: missing", path.display()));
            return Ok(Vec::new());
        }
        Err(source) => {
            return Err(DatasetError::Io {
                path: path.to_owned(),
                source,
            });
        }
    }
    if !text.is_empty() && !text.ends_with('\n') {
        problems.push(format!(
            "{}: the last line is not terminated (a write was cut short, e.g. by a full disk)",
            path.display()
        ));
    }
    let mut records = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            problems.push(format!("{}:{}: blank line", path.display(), i + 1));
            continue;
        }
        match serde_json::from_str::<ImageAnnotation>(line) {
            Ok(record) => records.push((i + 1, record)),
            Err(e) => problems.push(format!("{}:{}: {e}", path.display(), i + 1)),
        }
    }
    Ok(records)
}

/// Lists up to [`IDS_LISTED`] ids, then how many more.
fn list_ids(ids: &[u64]) -> String {
    let mut text = ids
        .iter()
        .take(IDS_LISTED)
        .map(u64::to_string)
        .collect::<Vec<_>>()
        .join(", ");
    if ids.len() > IDS_LISTED {
        text.push_str(&format!(" and {} more", ids.len() - IDS_LISTED));
    }
    text
}

/// The ids must be `first..end`, each once, in order.
fn check_ids(path: &Path, ids: &[u64], first: u64, end: u64, problems: &mut Vec<String>) {
    let mut seen = std::collections::BTreeMap::<u64, usize>::new();
    for &id in ids {
        *seen.entry(id).or_default() += 1;
    }
    let duplicated: Vec<u64> = seen
        .iter()
        .filter(|&(_, &count)| count > 1)
        .map(|(&id, _)| id)
        .collect();
    if !duplicated.is_empty() {
        problems.push(format!(
            "{}: image_id appears more than once: {}",
            path.display(),
            list_ids(&duplicated)
        ));
    }
    let outside: Vec<u64> = seen
        .keys()
        .copied()
        .filter(|&id| id < first || id >= end)
        .collect();
    if !outside.is_empty() {
        problems.push(format!(
            "{}: image_id outside {first}..{end}: {}",
            path.display(),
            list_ids(&outside)
        ));
    }
    // Bounded by the records present, so a corrupt `n` cannot make this loop for ever.
    let missing: Vec<u64> = if end.saturating_sub(first) <= 4 * ids.len() as u64 + 1024 {
        (first..end).filter(|id| !seen.contains_key(id)).collect()
    } else {
        Vec::new()
    };
    if !missing.is_empty() {
        problems.push(format!(
            "{}: no record for image_id {}",
            path.display(),
            list_ids(&missing)
        ));
    }
    let out_of_order: Vec<u64> = ids
        .windows(2)
        .filter(|w| w[1] <= w[0])
        .map(|w| w[1])
        .collect();
    if !out_of_order.is_empty() {
        problems.push(format!(
            "{}: records are not in image_id order (a record for {} follows a larger or equal \
             id)",
            path.display(),
            list_ids(&out_of_order)
        ));
    }
}

/// Every model the manifest lists is a regular file inside the root that reads as an OBJ;
/// every model an annotation names is listed.
fn check_models(
    root: &Path,
    manifest: &Manifest,
    records: &[(usize, ImageAnnotation)],
    problems: &mut Vec<String>,
) {
    let manifest_path = root.join(MANIFEST_FILE);
    for model in &manifest.models {
        let path = match resolve_inside(root, &model.file) {
            Ok(path) => path,
            Err(reason) => {
                problems.push(format!(
                    "{}: model {}: file: {reason}",
                    manifest_path.display(),
                    model.id
                ));
                continue;
            }
        };
        match fs::metadata(&path) {
            Err(e) => {
                problems.push(format!("model {}: {}: {e}", model.id, path.display()));
                continue;
            }
            Ok(m) if !m.is_file() => {
                problems.push(format!(
                    "model {}: {}: not a regular file",
                    model.id,
                    path.display()
                ));
                continue;
            }
            Ok(_) => {}
        }
        if let Err(e) = crate::mesh::obj::read_obj(&path, Some(root)) {
            problems.push(format!("model {}: {e}", model.id));
        }
    }
    let mut unknown = std::collections::BTreeSet::new();
    for (_, record) in records {
        for object in &record.objects {
            if !manifest.models.iter().any(|m| m.id == object.model.id) {
                unknown.insert(object.model.id.clone());
            }
        }
    }
    for id in unknown {
        problems.push(format!(
            "{}: annotations use model '{id}', which the manifest does not list",
            manifest_path.display()
        ));
    }
}
