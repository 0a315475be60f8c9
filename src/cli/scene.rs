//! `synth scene export DATASET --image ID --out FILE.glb`: one sample's scene as glTF 2.0.
//!
//! The scene is drawn again from the dataset exactly as `synth generate` drew it
//! ([`crate::generate::draw_scene`] with the manifest's scene, seed and model source): the
//! targets' meshes from `models/`, the distractors and the room rebuilt from the run seed
//! (file distractors read again from the folder the manifest records, or
//! `--distractor-models DIR` where it moved; the files must be the ones the run used).
//! The drawn poses are compared with the annotation before anything is written.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context as _, bail};
use nalgebra::Vector3;
use serde_json::json;

use super::args::{QuietArg, print};
use crate::category::Category;
use crate::dataset::atomic::{self, IfExists};
use crate::dataset::{Dataset, DatasetModel, ModelRef};
use crate::export::scene::{FillLight, SceneDescription, SceneLight, SceneNode, scene_glb_bytes};
use crate::generate::distractors::distractor_mesh;
use crate::generate::{
    DistractorFiles, GenerateConfig, GenerateError, LibrarySpec, ModelSource, RunLibrary,
    SceneModels, draw_scene, target_model_id,
};
use crate::mesh::Mesh;
use crate::procedural::primitive::DistractorModel;

/// The largest difference between a drawn pose and the annotation's (both from the same f64s
/// through JSON, which round-trips them).
const REPLAY_TOLERANCE: f64 = 1e-9;

/// Arguments of `synth scene`.
#[derive(Debug, clap::Args)]
pub struct SceneArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: SceneCommand,
}

/// The `synth scene` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum SceneCommand {
    /// Write one sample's scene (camera, models, room, light) as glTF 2.0 binary.
    Export(SceneExportArgs),
}

/// Arguments of `synth scene export`.
#[derive(Debug, clap::Args)]
pub struct SceneExportArgs {
    /// The dataset root: a folder written by `synth generate`.
    pub dataset: PathBuf,
    /// The sample's `image_id`.
    #[arg(long)]
    pub image: u64,
    /// The `.glb` file to write (outside the dataset).
    #[arg(long)]
    pub out: PathBuf,
    /// Where the run's distractor model files are now, if they moved [default: the folder the
    /// manifest records]; they must be the files the run used.
    #[arg(long, value_name = "DIR")]
    pub distractor_models: Option<PathBuf>,
    /// Replace an existing file.
    #[arg(long)]
    pub overwrite: bool,
    /// `-q/--quiet`.
    #[command(flatten)]
    pub quiet: QuietArg,
}

/// Runs `synth scene`.
pub fn run(args: SceneArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        SceneCommand::Export(args) => export(args),
    }
}

/// Models for the replay: the targets' from the dataset, distractors rebuilt.
struct DatasetModels<'a> {
    config: &'a GenerateConfig,
    models: &'a BTreeMap<String, DatasetModel>,
    meshes: BTreeMap<String, Arc<Mesh>>,
}

impl SceneModels for DatasetModels<'_> {
    fn target(
        &mut self,
        key: u64,
    ) -> Result<(ModelRef, Category, Arc<Mesh>, Vector3<f64>), GenerateError> {
        let missing = |id: String| GenerateError::Model {
            id,
            detail: "the dataset's manifest does not list it".to_owned(),
        };
        let id = target_model_id(self.config, key).ok_or_else(|| missing(format!("#{key}")))?;
        let model = self.models.get(&id).ok_or_else(|| missing(id.clone()))?;
        let mesh = self
            .meshes
            .entry(id.clone())
            .or_insert_with(|| Arc::new(model.mesh.clone()));
        Ok((
            ModelRef {
                id,
                source: model.info.source.clone(),
            },
            model.info.category,
            Arc::clone(mesh),
            Vector3::from(model.info.dims),
        ))
    }

    fn distractor(&mut self, model: DistractorModel) -> Result<Arc<Mesh>, GenerateError> {
        distractor_mesh(self.config, model)
    }
}

fn export(args: SceneExportArgs) -> anyhow::Result<ExitCode> {
    let dataset = Dataset::open(&args.dataset)?;
    let Some(image) = dataset.images().iter().find(|i| i.image_id == args.image) else {
        bail!(
            "{}: no sample with image_id {} (the dataset holds {} samples)",
            args.dataset.display(),
            args.image,
            dataset.images().len()
        );
    };
    atomic::check_outside_dataset(&args.dataset, &args.out)?;
    let manifest = dataset.manifest();
    let mut config = GenerateConfig::from_manifest(manifest, &args.dataset)?;
    if let Some(record) = &manifest.library {
        let spec = LibrarySpec::from_record(record)?;
        let library = RunLibrary::load(&spec, config.model_cache_bytes)
            .with_context(|| format!("{}: the run's model library", args.dataset.display()))?;
        config.models = ModelSource::Library(Arc::new(library));
    }
    match (&manifest.distractor_files, &args.distractor_models) {
        (Some(record), given) => {
            let dir = given.clone().unwrap_or_else(|| PathBuf::from(&record.dir));
            let files = DistractorFiles::open(&dir)
                .and_then(|files| files.check_matches(record).map(|()| files))
                .with_context(|| {
                    format!(
                        "{}: the run's distractor model files (pass --distractor-models DIR \
                         if they moved)",
                        args.dataset.display()
                    )
                })?;
            config.distractor_files = Some(Arc::new(files));
        }
        (None, Some(_)) => bail!(
            "--distractor-models: {} has no distractors from model files",
            args.dataset.display()
        ),
        (None, None) => {}
    }
    let photo_count = manifest.backgrounds.as_ref().map_or(0, |b| b.files.len());
    let models = dataset.models()?;
    let sampler = config
        .models
        .sampler(config.scene.objects().procedural_models);
    let mut provider = DatasetModels {
        config: &config,
        models: &models,
        meshes: BTreeMap::new(),
    };
    let scene = draw_scene(
        &config,
        image.image_id,
        &sampler,
        photo_count,
        &mut provider,
    )?;
    let recorded = image
        .objects
        .iter()
        .map(|o| (o.instance_id, o.pose()))
        .chain(image.distractors.iter().map(|d| (d.instance_id, d.pose())));
    let drawn = scene
        .objects
        .iter()
        .map(|o| (o.instance_id, o.camera_from_object))
        .chain(
            scene
                .distractors
                .iter()
                .map(|d| (d.placed.instance_id, d.placed.camera_from_object)),
        );
    let (recorded, drawn): (Vec<_>, Vec<_>) = (recorded.collect(), drawn.collect());
    let k_recorded = image.k.iter().flatten();
    let k_drawn = scene.camera.k_rows();
    let matches = k_recorded
        .zip(k_drawn.iter().flatten())
        .all(|(a, b)| (a - b).abs() <= REPLAY_TOLERANCE * a.abs().max(1.0))
        && recorded.len() == drawn.len()
        && recorded.iter().zip(&drawn).all(|((a, p), (b, q))| {
            a == b
                && (p.rotation.matrix() - q.rotation.matrix()).amax() <= REPLAY_TOLERANCE
                && (p.translation - q.translation).amax() <= REPLAY_TOLERANCE
        });
    if !matches {
        bail!(
            "{}: image {}: drawing the sample again from the manifest does not give the \
             annotated poses (was the dataset made by another synth version?)",
            args.dataset.display(),
            image.image_id
        );
    }
    let distractor_meshes = scene
        .distractors
        .iter()
        .map(|d| distractor_mesh(&config, d.model))
        .collect::<Result<Vec<Arc<Mesh>>, _>>()?;
    let mut nodes = Vec::new();
    for o in &scene.objects {
        nodes.push(SceneNode {
            name: o.model.id.clone(),
            mesh: &o.mesh,
            camera_from_object: o.camera_from_object,
            extras: json!({
                "instance_id": o.instance_id, "category": o.category, "model": o.model,
                "dims": <[f64; 3]>::from(o.dims), "distractor": false,
            }),
        });
    }
    for (d, mesh) in scene.distractors.iter().zip(&distractor_meshes) {
        let p = &d.placed;
        nodes.push(SceneNode {
            name: p.model.id.clone(),
            mesh,
            camera_from_object: p.camera_from_object,
            extras: json!({
                "instance_id": p.instance_id, "kind": p.kind, "model": p.model,
                "dims": <[f64; 3]>::from(p.dims), "distractor": true,
            }),
        });
    }
    if let Some(environment) = &scene.environment {
        nodes.push(SceneNode {
            name: "environment".to_owned(),
            mesh: &environment.mesh,
            camera_from_object: scene.view.pose,
            extras: json!({ "environment": environment.record }),
        });
    }
    let light = &scene.view.light;
    // The light rig's lights and environment, as the annotation recorded them (the view's own
    // light first).
    let rig = image.randomisation.as_ref();
    let rig_lights = rig.map_or(&[][..], |r| r.lights.as_slice());
    let main_light = match rig_lights.first() {
        Some(l) => SceneLight {
            towards_light_in_camera: Vector3::from(l.direction_in_camera),
            radiance: l.radiance.map(f64::from),
            ambient: [f64::from(light.ambient); 3],
        },
        None => SceneLight {
            towards_light_in_camera: light.direction_in_camera,
            radiance: light.color.map(|c| f64::from(c * light.intensity)),
            ambient: [f64::from(light.ambient); 3],
        },
    };
    let fill_lights = rig_lights
        .iter()
        .skip(1)
        .map(|l| FillLight {
            towards_light_in_camera: Vector3::from(l.direction_in_camera),
            radiance: l.radiance.map(f64::from),
        })
        .collect();
    let description = SceneDescription {
        camera: scene.camera,
        nodes,
        light: main_light,
        fill_lights,
        environment_map: rig.and_then(|r| r.environment_light.clone()),
        extras: json!({
            "dataset": args.dataset.display().to_string(),
            "image_id": image.image_id,
            "seed": image.seed,
            "rgb": image.rgb,
        }),
    };
    let bytes = scene_glb_bytes(&description)?;
    atomic::write_file(&args.out, &bytes, IfExists::from_overwrite(args.overwrite))?;
    if !args.quiet.quiet {
        print(format_args!(
            "wrote {}: image {}, {} objects, {} distractors{}\n",
            args.out.display(),
            image.image_id,
            scene.objects.len(),
            scene.distractors.len(),
            if scene.environment.is_some() {
                ", environment"
            } else {
                ""
            }
        ))?;
    }
    Ok(ExitCode::SUCCESS)
}
