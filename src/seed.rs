//! Seed derivation: how every random stream in synth is keyed.
//!
//! Sample `i` of a run with seed `s` draws all of its randomness from an RNG seeded by
//! `derive_seed(s, Stream::Sample, &[k, i])` alone, where `k` is the run's *draw key*: a hash of
//! what the run draws from (its categories and its model pool, see [`draw_key`]). So a sample is
//! the same whatever the shard split, thread count or resume point, and runs that draw from
//! different things (a chair run and a table run, two model libraries) draw different focal
//! lengths, poses, lights and backgrounds for the same run seed and index. Other streams (the
//! procedural model pool, ...) use their own [`Stream`] tag so that they never share numbers
//! with the samples.

use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;

/// The RNG used for every seeded stream: ChaCha8, whose output is fixed by its seed on every
/// platform and across releases of `rand_chacha`.
pub type SynthRng = ChaCha8Rng;

/// Names of the independent random streams of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// Per-sample randomness: pose, focal length, lighting, background, model choice.
    Sample = 0x5341_4d50,
    /// The pool of procedural models of a run.
    ModelPool = 0x4d4f_444c,
    /// Simulated Stage-1 noise.
    Noise = 0x4e4f_4953,
    /// Sensor noise added to a sample's RGB image (`[randomisation]`).
    SensorNoise = 0x534e_5352,
    /// The draw key of a run ([`draw_key`]).
    DrawKey = 0x4452_4157,
    /// A sample's camera response (`[sensor]`): exposure, white balance, vignetting, JPEG.
    Sensor = 0x5345_4e53,
    /// A sample's distractors (`[distractors]`): their count, models and placement.
    Distractors = 0x4453_5452,
    /// A sample's camera beyond the focal length (`[camera]`: aspect, principal point, skew,
    /// distortion, crop).
    Camera = 0x4341_4d52,
    /// A sample's light rig (`[lighting]`'s environment and fill lights).
    Lighting = 0x4c49_4748,
}

/// SplitMix64's finaliser: a bijective 64-bit mix with full avalanche.
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Hashes a run seed, a stream and further keys (sample index, model index, ...) into one seed.
pub fn derive_seed(run_seed: u64, stream: Stream, keys: &[u64]) -> u64 {
    let mut h = mix64(run_seed ^ 0x9e37_79b9_7f4a_7c15);
    h = mix64(h ^ stream as u64);
    for &k in keys {
        h = mix64(h.wrapping_add(0x9e37_79b9_7f4a_7c15) ^ k);
    }
    h
}

/// An RNG seeded from a derived seed.
pub fn rng_from_seed(seed: u64) -> SynthRng {
    SynthRng::seed_from_u64(seed)
}

/// The draw key of a run: a hash of the words that describe what it draws from (for
/// `synth generate`, its categories and model pool: `generate::GenerateConfig::draw_key`).
/// Independent of the run seed, so that a manifest's key can be checked on its own.
pub fn draw_key(parts: &[u64]) -> u64 {
    derive_seed(0, Stream::DrawKey, parts)
}

/// The seed of sample `index` of a run with seed `run_seed` and draw key `draw_key`.
pub fn sample_seed(run_seed: u64, draw_key: u64, index: u64) -> u64 {
    derive_seed(run_seed, Stream::Sample, &[draw_key, index])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_differ_by_index_stream_and_run() {
        let a = sample_seed(1, 7, 0);
        assert_ne!(a, sample_seed(1, 7, 1));
        assert_ne!(a, sample_seed(2, 7, 0));
        assert_ne!(a, sample_seed(1, 8, 0));
        assert_ne!(a, derive_seed(1, Stream::ModelPool, &[7, 0]));
        assert_eq!(a, sample_seed(1, 7, 0));
        assert_ne!(draw_key(&[1, 2]), draw_key(&[2, 1]));
        assert_ne!(draw_key(&[1]), draw_key(&[1, 0]));
    }
}
