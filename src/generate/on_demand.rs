//! Single samples on demand, in any order: [`SampleGenerator`] keeps one renderer and one model
//! cache open and renders the sample a caller names, on the calling thread, into a
//! [`SampleSink`]. It is the random-access form of [`super::generate_into`] (which streams a
//! range through encoder threads): the same draws, the same rendering and the same assembly,
//! so sample `i` is byte for byte the sample a run writes as its `i`-th.

use super::model_cache::ModelCache;
use super::{
    GenerateConfig, GenerateError, ModelSampler, SampleSink, assemble_and_sink, open_renderer,
    render_sample,
};
use crate::render::Renderer;

/// Renders samples of one run configuration one at a time, in any order.
///
/// Only what draws a sample matters: the scene, the seed, the model source, the background
/// photos, the environment maps, the distractor model files and the backend. `config.n`, `shard`, `out_dir`, `resume`, `overwrite` and the
/// encodings are not used (a sink decides what to store), and no file is written unless the
/// sink writes it.
///
/// ```
/// use std::sync::Mutex;
/// use synth::generate::{GenerateConfig, GenerateError, Sample, SampleGenerator, SampleSink};
/// use synth::scene::SceneSpec;
///
/// struct Keep(Mutex<Vec<(u64, usize)>>);
///
/// impl SampleSink for Keep {
///     type Receipt = ();
///     fn sample(&self, sample: Sample<'_>) -> Result<(), GenerateError> {
///         let visible = sample.instance_ids.iter().filter(|&&id| id != 0).count();
///         let mut kept = self.0.lock().expect("not poisoned");
///         kept.push((sample.annotation.image_id, visible));
///         Ok(())
///     }
/// }
///
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// let scene = SceneSpec::preset("default")?.with_image_size(32, 24, "size")?;
/// let mut generator = SampleGenerator::new(GenerateConfig::new(scene, 1, 7, "unused"))?;
/// let sink = Keep(Mutex::new(Vec::new()));
/// generator.sample(5, &sink)?;
/// generator.sample(2, &sink)?;
/// let kept = sink.0.into_inner()?;
/// assert_eq!(kept.iter().map(|k| k.0).collect::<Vec<_>>(), [5, 2]);
/// assert!(kept.iter().all(|k| k.1 > 0));
/// # Ok(())
/// # }
/// ```
pub struct SampleGenerator {
    config: GenerateConfig,
    renderer: Renderer,
    pool: ModelCache,
    distractor_pool: super::distractors::DistractorCache,
    sampler: ModelSampler,
    adapter: String,
}

impl SampleGenerator {
    /// Opens the graphics device `config.backend` names and an empty model cache.
    pub fn new(config: GenerateConfig) -> Result<Self, GenerateError> {
        let renderer = open_renderer(&config)?;
        let adapter = renderer.adapter().to_string();
        let sampler = config
            .models
            .sampler(config.scene.objects().procedural_models);
        let pool = ModelCache::new(config.model_cache_bytes);
        let distractor_pool = super::distractors::DistractorCache::new(
            config.model_cache_bytes / super::DISTRACTOR_CACHE_SHARE,
        );
        Ok(Self {
            config,
            renderer,
            pool,
            distractor_pool,
            sampler,
            adapter,
        })
    }

    /// The run configuration.
    pub fn config(&self) -> &GenerateConfig {
        &self.config
    }

    /// The graphics adapter rendering the samples, as the manifest's `adapter` names it.
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    /// Renders and assembles sample `image_id` and hands it to `sink` (its `model` hook first
    /// receives every model this generator draws for the first time); returns what the sink
    /// made of it. `commit` is not called: the caller has the receipt.
    pub fn sample<S: SampleSink>(
        &mut self,
        image_id: u64,
        sink: &S,
    ) -> Result<S::Receipt, GenerateError> {
        let Self {
            config,
            renderer,
            pool,
            distractor_pool,
            sampler,
            ..
        } = self;
        let pools = (pool, distractor_pool);
        let (job, frame, _, _) = render_sample(config, renderer, pools, image_id, sampler, sink)?;
        Ok(assemble_and_sink(config, &job, &frame.finish(), sink)?.receipt)
    }
}
