//! Which model each sample uses: a [`ModelSampler`] draws a model index from the sample's own
//! RNG, uniformly or in proportion to weights, so sample `i` depends only on `(seed, draw key,
//! i)`. [`ModelWeights`] says where a library run's weights come from, and
//! [`read_weights_file`] reads a `--model-weights` file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rand::RngExt as _;

use crate::seed::{rng_from_seed, sample_seed};

/// Draws model indices: uniformly, or in proportion to weights.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelSampler {
    /// Number of models.
    count: usize,
    /// Running sums of the weights; empty for a uniform draw.
    cumulative: Vec<f64>,
}

impl ModelSampler {
    /// Every one of `count` models equally likely.
    pub fn uniform(count: usize) -> Self {
        Self {
            count,
            cumulative: Vec::new(),
        }
    }

    /// Models drawn in proportion to `weights` (`(id, weight)`, the ids only for messages).
    /// Weights must be finite and non-negative, and at least one positive; `origin` names
    /// where they came from in the error. Equal weights draw exactly as [`Self::uniform`].
    pub fn weighted(weights: &[(String, f64)], origin: &str) -> Result<Self, WeightsError> {
        for (id, weight) in weights {
            if !(weight.is_finite() && *weight >= 0.0) {
                return Err(WeightsError::InvalidWeight {
                    origin: origin.to_owned(),
                    id: id.clone(),
                    weight: *weight,
                });
            }
        }
        if weights.is_empty() || weights.iter().all(|(_, w)| *w == 0.0) {
            return Err(WeightsError::AllWeightsZero {
                origin: origin.to_owned(),
            });
        }
        let first = weights[0].1;
        if weights.iter().all(|(_, w)| *w == first) {
            return Ok(Self::uniform(weights.len()));
        }
        let mut sum = 0.0;
        let cumulative = weights
            .iter()
            .map(|(_, w)| {
                sum += w;
                sum
            })
            .collect();
        Ok(Self {
            count: weights.len(),
            cumulative,
        })
    }

    /// The number of models.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The probability of drawing model `index`.
    pub fn probability(&self, index: usize) -> f64 {
        if index >= self.count {
            return 0.0;
        }
        match self.cumulative.last() {
            None => 1.0 / self.count as f64,
            Some(total) => {
                let before = if index == 0 {
                    0.0
                } else {
                    self.cumulative[index - 1]
                };
                (self.cumulative[index] - before) / total
            }
        }
    }

    /// Draws one model index. A uniform draw takes one `random_range(0..count)`, a weighted
    /// one a `random::<f64>()` scaled by the total weight; zero-weight models are never drawn.
    pub fn draw(&self, rng: &mut impl rand::Rng) -> usize {
        let Some(&total) = self.cumulative.last() else {
            return rng.random_range(0..self.count as u64) as usize;
        };
        let x = rng.random::<f64>() * total;
        // The first model whose running sum exceeds x; a zero weight repeats the sum before it
        // and so is never the first.
        let k = self.cumulative.partition_point(|&c| c <= x);
        if k < self.count {
            return k;
        }
        // x rounded up to the total: the last model with a positive weight.
        (1..=self.count)
            .rev()
            .find(|&k| self.probability(k - 1) > 0.0)
            .map_or(0, |k| k - 1)
    }
}

/// The model index sample `image_id` of a one-object run (`objects.min = objects.max = 1`) with
/// seed `run_seed` and draw key `draw_key` ([`super::GenerateConfig::draw_key`]) draws: the first
/// draw from the sample's RNG, exactly as `synth generate` makes it. With several objects per
/// image the count may be drawn first (see `generate::render_sample`).
pub fn draw_model_index(
    sampler: &ModelSampler,
    run_seed: u64,
    draw_key: u64,
    image_id: u64,
) -> usize {
    let mut rng = rng_from_seed(sample_seed(run_seed, draw_key, image_id));
    sampler.draw(&mut rng)
}

/// Why sampling weights cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WeightsError {
    /// The weights file cannot be read.
    #[error("{path}: cannot read the weights file: {source}")]
    Read {
        /// The weights file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A line of the weights file is malformed.
    #[error("{path}:{line}: {problem}")]
    Syntax {
        /// The weights file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        problem: String,
    },
    /// A weight is negative, NaN or infinite.
    #[error("{origin}: model {id}: weight {weight} is not a finite number >= 0")]
    InvalidWeight {
        /// Where the weights came from.
        origin: String,
        /// The model.
        id: String,
        /// The weight.
        weight: f64,
    },
    /// Every weight is zero.
    #[error("{origin}: every model's weight is zero; at least one must be positive")]
    AllWeightsZero {
        /// Where the weights came from.
        origin: String,
    },
}

/// Where a library run's sampling weights come from.
#[derive(Clone, Debug, Default, PartialEq)]
#[non_exhaustive]
pub enum ModelWeights {
    /// Every model equally likely.
    #[default]
    Uniform,
    /// A weights file (`--model-weights`): one `ID WEIGHT` per line.
    File(PathBuf),
    /// Weights by model source (library id), as a manifest recorded them; a resumed run takes
    /// them from there.
    Recorded(BTreeMap<String, f64>),
}

/// One line of a weights file.
#[derive(Clone, Debug, PartialEq)]
pub struct WeightLine {
    /// 1-based line number.
    pub line: usize,
    /// The model: its library id (path relative to the library directory) or dataset id.
    pub id: String,
    /// Its weight.
    pub weight: f64,
}

/// Reads a weights file: one `ID WEIGHT` per line, the weight the last whitespace-separated
/// field (so ids may hold spaces); blank lines and lines starting with `#` are ignored.
pub fn read_weights_file(path: &Path) -> Result<Vec<WeightLine>, WeightsError> {
    let text = std::fs::read_to_string(path).map_err(|source| WeightsError::Read {
        path: path.to_owned(),
        source,
    })?;
    let mut lines = Vec::new();
    let mut seen = BTreeMap::new();
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let syntax = |problem: String| WeightsError::Syntax {
            path: path.to_owned(),
            line,
            problem,
        };
        let Some((id, weight)) = trimmed.rsplit_once(char::is_whitespace) else {
            return Err(syntax(format!("expected `ID WEIGHT`, got {trimmed:?}")));
        };
        let id = id.trim().to_owned();
        let weight: f64 = weight
            .parse()
            .map_err(|_| syntax(format!("weight {weight:?} is not a number")))?;
        if !(weight.is_finite() && weight >= 0.0) {
            return Err(WeightsError::InvalidWeight {
                origin: format!("{}:{line}", path.display()),
                id,
                weight,
            });
        }
        if let Some(first) = seen.insert(id.clone(), line) {
            return Err(syntax(format!(
                "model {id:?} is already given on line {first}"
            )));
        }
        lines.push(WeightLine { line, id, weight });
    }
    Ok(lines)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samplers_reject_bad_weights_and_skip_zero_weights() {
        let w = |v: &[f64]| -> Vec<(String, f64)> {
            v.iter()
                .enumerate()
                .map(|(k, &w)| (format!("m{k}"), w))
                .collect()
        };
        for bad in [&[1.0, -1.0][..], &[f64::NAN, 1.0], &[f64::INFINITY]] {
            assert!(matches!(
                ModelSampler::weighted(&w(bad), "test"),
                Err(WeightsError::InvalidWeight { .. })
            ));
        }
        assert!(matches!(
            ModelSampler::weighted(&w(&[0.0, 0.0]), "test"),
            Err(WeightsError::AllWeightsZero { .. })
        ));
        assert_eq!(
            ModelSampler::weighted(&w(&[2.0, 2.0, 2.0]), "test").expect("uniform"),
            ModelSampler::uniform(3)
        );
        let sampler = ModelSampler::weighted(&w(&[0.0, 1.0, 0.0, 3.0, 0.0]), "t").expect("ok");
        assert_eq!(sampler.probability(3), 0.75);
        let mut rng = rng_from_seed(5);
        for _ in 0..2000 {
            let k = sampler.draw(&mut rng);
            assert!(k == 1 || k == 3, "drew zero-weight model {k}");
        }
    }
}
