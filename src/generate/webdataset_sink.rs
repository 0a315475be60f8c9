//! [`WebdatasetSink`]: a run's samples as webdataset `.tar` shards beside `manifest.json` and
//! `models/` (the layout is [`crate::dataset::webdataset`]).
//!
//! Encoder threads encode each sample's files as in the directory layout and pack them, with
//! the annotation line, into tar members; the collector appends them in image order to the
//! open shard's temporary file (`samples-TTTTTT.tar.partial`), and the shard's last sample
//! closes the archive, syncs it to disk and renames it into place. So a shard file is either
//! whole or absent: a killed run resumes at its first missing shard, and an error (a full
//! disk) removes the temporary file and leaves the finished shards as they were.

use std::fs;
use std::io::Write as _;
use std::path::PathBuf;
use std::sync::Mutex;

use crate::dataset::exr::LfEncoding;
use crate::dataset::files::{TEMP_SUFFIX, prepare_new_dataset, write_atomic};
use crate::dataset::lock::OutputLock;
use crate::dataset::manifest::{ModelInfo, TarShardInfo};
use crate::dataset::tar::{END_OF_ARCHIVE, append_member};
use crate::dataset::webdataset::{
    annotation_member_name, member_name, scan_shards, shard_count, shard_file_name, shard_samples,
};
use crate::dataset::{DatasetError, MANIFEST_FILE};
use crate::mesh::Mesh;

use super::sample::encode_files;
use super::sink::{Resumed, RunEnd, RunStart, Sample, SampleSink};
use super::{
    GenerateConfig, GenerateError, OutputFormat, json_bytes, lock_output, manifest_of,
    remove_empty_dirs, resume,
};

/// A sample's tar members, packed, waiting for their turn.
#[derive(Debug)]
pub struct WebdatasetReceipt {
    members: Vec<u8>,
}

/// The shard being written: its temporary file, removed on drop unless renamed into place.
struct OpenShard {
    /// One past the shard's last sample.
    end: u64,
    temp: PathBuf,
    path: PathBuf,
    file: Option<std::io::BufWriter<fs::File>>,
}

impl OpenShard {
    fn create(config: &GenerateConfig, index: u64, shard_size: u64) -> Result<Self, DatasetError> {
        let path = config.out_dir.join(shard_file_name(index));
        let mut temp = path.as_os_str().to_owned();
        temp.push(TEMP_SUFFIX);
        let temp = PathBuf::from(temp);
        let file = fs::File::create(&temp).map_err(|source| DatasetError::Io {
            path: temp.clone(),
            source,
        })?;
        Ok(Self {
            end: shard_samples(index, config.n, shard_size).end,
            temp,
            path,
            file: Some(std::io::BufWriter::new(file)),
        })
    }

    fn io(&self) -> impl Fn(std::io::Error) -> DatasetError + '_ {
        |source| DatasetError::Io {
            path: self.path.clone(),
            source,
        }
    }

    fn append(&mut self, bytes: &[u8]) -> Result<(), DatasetError> {
        let file = self.file.as_mut().ok_or_else(|| DatasetError::Io {
            path: self.path.clone(),
            source: std::io::Error::other("shard already closed"),
        })?;
        file.write_all(bytes).map_err(|source| DatasetError::Io {
            path: self.path.clone(),
            source,
        })
    }

    /// Ends the archive, syncs it and renames it into place.
    fn close(mut self) -> Result<u64, DatasetError> {
        self.append(&END_OF_ARCHIVE)?;
        let file = self.file.take().ok_or_else(|| DatasetError::Io {
            path: self.path.clone(),
            source: std::io::Error::other("shard already closed"),
        })?;
        let file = file.into_inner().map_err(|e| self.io()(e.into_error()))?;
        file.sync_all().map_err(self.io())?;
        drop(file);
        fs::rename(&self.temp, &self.path).map_err(self.io())?;
        Ok(END_OF_ARCHIVE.len() as u64)
    }
}

impl Drop for OpenShard {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = fs::remove_file(&self.temp);
        }
    }
}

/// Webdataset `.tar` shards of [`GenerateConfig::format`]'s shard size, `manifest.json`
/// (provisional until the run completes, then listing every shard) and `models/`. Opening it
/// takes the output's lock, held until it drops; a resumed run continues at the first shard
/// that is not complete.
pub struct WebdatasetSink<'a> {
    config: &'a GenerateConfig,
    shard_size: u64,
    lock: Option<OutputLock>,
    /// The outermost folder opening created, removed again if the run never begins.
    created: Option<PathBuf>,
    begun: bool,
    adapter: String,
    open: Mutex<Option<OpenShard>>,
    lf_encoding: LfEncoding,
}

impl<'a> WebdatasetSink<'a> {
    /// Checks a resumed run's models and photos against its manifest, creates
    /// `config.out_dir` if needed and locks it; nothing else is touched until
    /// [`SampleSink::begin`]. `config.format` gives the shard size (the directory layout gets
    /// [`crate::dataset::webdataset::DEFAULT_SHARD_SIZE`]).
    pub fn open(config: &'a GenerateConfig) -> Result<Self, GenerateError> {
        if config.resume {
            resume::check_sources(config)?;
        }
        let shard_size = match config.format {
            OutputFormat::Webdataset { shard_size } => shard_size.max(1),
            OutputFormat::Directory => crate::dataset::webdataset::DEFAULT_SHARD_SIZE,
        };
        let (lock, created) = lock_output(&config.out_dir)?;
        Ok(Self {
            config,
            shard_size,
            lock: Some(lock),
            created,
            begun: false,
            adapter: String::new(),
            open: Mutex::new(None),
            lf_encoding: LfEncoding {
                compression: config.exr_compression,
                precision: config.lf_precision,
                crop_to_foreground: config.lf_crop,
            },
        })
    }

    /// The `.tar` shards of the configuration's range.
    fn shards(&self) -> std::ops::Range<u64> {
        let range = self.config.range();
        let first = range.start / self.shard_size;
        first..first + shard_count(range.end - range.start, self.shard_size)
    }

    /// Removes temporary files an earlier process left in the root and `models/`.
    fn clear_temporaries(&self) -> Result<(), DatasetError> {
        for dir in [
            self.config.out_dir.clone(),
            self.config.out_dir.join("models"),
        ] {
            let Ok(entries) = fs::read_dir(dir) else {
                continue;
            };
            for entry in entries.flatten() {
                if entry.file_name().to_string_lossy().ends_with(TEMP_SUFFIX) {
                    let path = entry.path();
                    fs::remove_file(&path).map_err(|source| DatasetError::Io { path, source })?;
                }
            }
        }
        Ok(())
    }
}

impl Drop for WebdatasetSink<'_> {
    fn drop(&mut self) {
        // An open shard removes its temporary file.
        drop(self.open.lock().unwrap_or_else(|e| e.into_inner()).take());
        if !self.begun {
            drop(self.lock.take());
            if let Some(created) = &self.created {
                remove_empty_dirs(&self.config.out_dir, created);
            }
        }
    }
}

impl SampleSink for WebdatasetSink<'_> {
    type Receipt = WebdatasetReceipt;

    fn begin(&mut self, run: &RunStart<'_>) -> Result<Resumed, GenerateError> {
        self.begun = true;
        let config = self.config;
        self.adapter = run.adapter.to_owned();
        if !config.resume {
            prepare_new_dataset(&config.out_dir, config.overwrite)?;
        }
        let models = config.out_dir.join("models");
        fs::create_dir_all(&models).map_err(|source| DatasetError::Io {
            path: models,
            source,
        })?;
        if config.resume {
            self.clear_temporaries()?;
            let range = config.range();
            let scanned = scan_shards(&config.out_dir, self.shards(), config.n, self.shard_size)?;
            let done = (scanned.complete * self.shard_size).min(range.end - range.start);
            return Ok(Resumed {
                done,
                model_ids: scanned.model_ids,
            });
        }
        write_atomic(
            &config.out_dir.join(MANIFEST_FILE),
            &json_bytes(
                &manifest_of(config, &self.adapter, Vec::new(), false, Vec::new())?,
                "manifest",
            )?,
        )?;
        Ok(Resumed::default())
    }

    fn model(&self, info: &ModelInfo, mesh: &Mesh) -> Result<(), GenerateError> {
        super::model_cache::write_model(self.config, info, mesh)
    }

    fn sample(&self, sample: Sample<'_>) -> Result<WebdatasetReceipt, GenerateError> {
        let files = encode_files(
            (sample.width, sample.height),
            &sample.annotation,
            &sample.rgb,
            sample.points_in_object,
            sample.instance_ids,
            sample.depth_m,
            self.lf_encoding,
        )?;
        let mut line =
            serde_json::to_string(&sample.annotation).map_err(|e| DatasetError::Encode {
                what: "annotation",
                detail: e.to_string(),
            })?;
        line.push('\n');
        let mut members = Vec::with_capacity(
            files.iter().map(|(_, d)| d.len() + 1024).sum::<usize>() + line.len() + 1024,
        );
        for (relative, data) in &files {
            append_member(&mut members, &member_name(relative), data)
                .map_err(DatasetError::from)?;
        }
        append_member(
            &mut members,
            &annotation_member_name(sample.annotation.image_id),
            line.as_bytes(),
        )
        .map_err(DatasetError::from)?;
        Ok(WebdatasetReceipt { members })
    }

    fn commit(&self, image_id: u64, receipt: WebdatasetReceipt) -> Result<u64, GenerateError> {
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        if open.is_none() {
            *open = Some(OpenShard::create(
                self.config,
                image_id / self.shard_size,
                self.shard_size,
            )?);
        }
        let shard = open.as_mut().ok_or(GenerateError::EncoderLost)?;
        shard.append(&receipt.members)?;
        let mut bytes = receipt.members.len() as u64;
        if image_id + 1 >= shard.end {
            let shard = open.take().ok_or(GenerateError::EncoderLost)?;
            bytes += shard.close()?;
        }
        Ok(bytes)
    }

    fn finish(&mut self, end: &RunEnd<'_>) -> Result<u64, GenerateError> {
        // An unfinished shard (the run was interrupted) is redone by the resume.
        drop(self.open.lock().unwrap_or_else(|e| e.into_inner()).take());
        if end.interrupted {
            return Ok(0);
        }
        let mut shards = Vec::new();
        for index in self.shards() {
            let file = shard_file_name(index);
            let path = self.config.out_dir.join(&file);
            let bytes = fs::metadata(&path)
                .map_err(|source| DatasetError::Io { path, source })?
                .len();
            let samples = shard_samples(index, self.config.n, self.shard_size);
            shards.push(TarShardInfo {
                file,
                first: samples.start,
                end: samples.end,
                bytes,
            });
        }
        let bytes = json_bytes(
            &manifest_of(
                self.config,
                &self.adapter,
                end.models.to_vec(),
                true,
                shards,
            )?,
            "manifest",
        )?;
        write_atomic(&self.config.out_dir.join(MANIFEST_FILE), &bytes)?;
        Ok(bytes.len() as u64)
    }
}
