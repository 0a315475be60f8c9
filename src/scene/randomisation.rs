//! Per-sample draws of `[randomisation]`: whether and how a sample's background is a photo crop,
//! its sensor noise and blur, and each object's albedo factors.
//!
//! # Draw order
//!
//! [`RandomisationSpec::sample`] runs after every other draw of a sample and consumes a fixed
//! number of values whatever the settings, so that switching an effect on or off never shifts
//! another: photo yes/no, photo index, zoom, crop x, crop y, mirror, noise yes/no, noise sigma,
//! noise seed, blur yes/no, blur sigma ([`RANDOMISATION_DRAWS_PER_SAMPLE`]); then red, green, blue albedo
//! factors per object ([`RANDOMISATION_DRAWS_PER_OBJECT`] each).

use rand::Rng;

use crate::scene::distribution::unit;
use crate::scene::spec::RandomisationSpec;
use crate::seed::{Stream, derive_seed};

/// Draws of [`RandomisationSpec::sample`] per sample, before the per-object ones.
pub const RANDOMISATION_DRAWS_PER_SAMPLE: usize = 11;
/// Draws of [`RandomisationSpec::sample`] per object (albedo factors r, g, b).
pub const RANDOMISATION_DRAWS_PER_OBJECT: usize = 3;

/// Which background photo a sample shows and which part of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhotoCrop {
    /// Index of the photo in the sorted `--backgrounds` file list.
    pub index: usize,
    /// The largest rectangle of the output's aspect inside the photo is divided by this (>= 1).
    pub zoom: f64,
    /// Where the crop lies: 0 puts it at the photo's left (top) edge, 1 at its right (bottom).
    pub position: [f64; 2],
    /// Whether the crop is mirrored left to right.
    pub mirrored: bool,
}

/// Additive Gaussian sensor noise of one sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorNoise {
    /// Standard deviation, a fraction of the 8-bit full scale (255).
    pub sigma: f64,
    /// Seed of the noise's own RNG (derived, so the noise never shares the sample's stream).
    pub seed: u64,
}

/// What one sample draws from `[sensor]`; `None` fields are off.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorEffects {
    /// Factor on linear light, `2^ev`, with its `ev`.
    pub exposure_ev: Option<f64>,
    /// Per-channel gains on linear light (mean 1).
    pub white_balance: Option<[f64; 3]>,
    /// Fraction of light lost in the corners.
    pub vignetting: Option<f64>,
    /// JPEG quality of the round trip.
    pub jpeg_quality: Option<u8>,
}

impl SensorEffects {
    /// Whether any effect is on.
    pub fn any(&self) -> bool {
        self.exposure_ev.is_some()
            || self.white_balance.is_some()
            || self.vignetting.is_some()
            || self.jpeg_quality.is_some()
    }
}

impl crate::scene::spec::SensorSpec {
    /// Draws one sample's camera response from its own stream, keyed by the sample's seed: 7
    /// values, always, in the order exposure, three white-balance gains, vignetting, the JPEG
    /// coin, the JPEG quality. Keys at their defaults give effects that are off.
    pub fn sample(&self, sample_seed: u64) -> SensorEffects {
        let mut rng = crate::seed::rng_from_seed(derive_seed(sample_seed, Stream::Sensor, &[]));
        let ev = self.exposure_ev.sample(&mut rng);
        let gains: [f64; 3] =
            std::array::from_fn(|_| 1.0 + self.white_balance_jitter * (2.0 * unit(&mut rng) - 1.0));
        let vignetting = self.vignetting.sample(&mut rng);
        let jpeg_u = unit(&mut rng);
        let quality = self.jpeg_quality.sample(&mut rng).round().clamp(1.0, 100.0) as u8;
        let mean = gains.iter().sum::<f64>() / 3.0;
        let is_off = |i: &crate::scene::Interval| i.min == 0.0 && i.max == 0.0;
        SensorEffects {
            exposure_ev: (!is_off(&self.exposure_ev)).then_some(ev),
            white_balance: (self.white_balance_jitter > 0.0).then(|| gains.map(|g| g / mean)),
            vignetting: (!is_off(&self.vignetting)).then_some(vignetting),
            jpeg_quality: (jpeg_u < self.jpeg_probability).then_some(quality),
        }
    }
}

/// Everything one sample draws from `[randomisation]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SampledRandomisation {
    /// The background photo crop; `None` keeps the scene's `[background]` kind.
    pub photo: Option<PhotoCrop>,
    /// Sensor noise, where the sample has it.
    pub noise: Option<SensorNoise>,
    /// Gaussian blur standard deviation in pixels, where the sample is blurred.
    pub blur_sigma_px: Option<f64>,
    /// Per object (instance-id order): its factors on the material colours, `None` when
    /// `albedo_jitter` is 0.
    pub albedo_scales: Vec<Option<[f64; 3]>>,
}

impl SampledRandomisation {
    /// Whether the RGB image differs from the one without randomisation in more than the
    /// object colours (photo, noise or blur).
    pub fn changes_rgb(&self) -> bool {
        self.photo.is_some() || self.noise.is_some() || self.blur_sigma_px.is_some()
    }
}

impl RandomisationSpec {
    /// Draws one sample's randomisation: `photo_count` is the number of `--backgrounds` images
    /// (0 without them: no photo), `object_count` the objects of the sample. Always consumes
    /// `RANDOMISATION_DRAWS_PER_SAMPLE + RANDOMISATION_DRAWS_PER_OBJECT * object_count` values.
    pub fn sample(
        &self,
        rng: &mut (impl Rng + ?Sized),
        photo_count: usize,
        object_count: usize,
    ) -> SampledRandomisation {
        let photo_u = unit(rng);
        let index_u = unit(rng);
        let zoom = self.background_zoom.sample(rng);
        let position = [unit(rng), unit(rng)];
        let mirrored = unit(rng) < 0.5;
        let noise_u = unit(rng);
        let noise_sigma = self.noise_sigma.sample(rng);
        let noise_key = rng.next_u64();
        let blur_u = unit(rng);
        let blur_sigma_px = self.blur_sigma_px.sample(rng);
        let albedo: Vec<[f64; 3]> = (0..object_count)
            .map(|_| std::array::from_fn(|_| 1.0 + self.albedo_jitter * (2.0 * unit(rng) - 1.0)))
            .collect();

        let photo = (photo_count > 0 && photo_u < self.background_images).then(|| PhotoCrop {
            index: ((index_u * photo_count as f64) as usize).min(photo_count - 1),
            zoom,
            position,
            mirrored,
        });
        let noise = (noise_u < self.noise_probability).then(|| SensorNoise {
            sigma: noise_sigma,
            seed: derive_seed(noise_key, Stream::SensorNoise, &[]),
        });
        SampledRandomisation {
            photo,
            noise,
            blur_sigma_px: (blur_u < self.blur_probability).then_some(blur_sigma_px),
            albedo_scales: albedo
                .into_iter()
                .map(|a| (self.albedo_jitter > 0.0).then_some(a))
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::RngExt as _;

    use super::*;
    use crate::scene::Interval;
    use crate::seed::rng_from_seed;

    fn all_on() -> RandomisationSpec {
        RandomisationSpec {
            albedo_jitter: 0.3,
            background_images: 1.0,
            background_zoom: Interval::new(1.0, 3.0),
            noise_probability: 1.0,
            noise_sigma: Interval::new(0.01, 0.02),
            blur_probability: 1.0,
            blur_sigma_px: Interval::new(0.5, 1.0),
        }
    }

    #[test]
    fn draw_count_does_not_depend_on_the_settings() {
        for spec in [RandomisationSpec::default(), all_on()] {
            for (photos, objects) in [(0, 1), (5, 3)] {
                let mut a = rng_from_seed(7);
                let mut b = rng_from_seed(7);
                spec.sample(&mut a, photos, objects);
                for _ in
                    0..RANDOMISATION_DRAWS_PER_SAMPLE + RANDOMISATION_DRAWS_PER_OBJECT * objects
                {
                    b.next_u64();
                }
                assert_eq!(a.random::<u64>(), b.random::<u64>());
            }
        }
    }

    #[test]
    fn defaults_change_nothing() {
        let mut rng = rng_from_seed(1);
        for _ in 0..100 {
            let s = RandomisationSpec::default().sample(&mut rng, 0, 2);
            assert!(!s.changes_rgb());
            assert_eq!(s.albedo_scales, vec![None, None]);
        }
    }

    #[test]
    fn draws_lie_in_their_ranges() {
        let spec = all_on();
        let mut rng = rng_from_seed(2);
        for _ in 0..200 {
            let s = spec.sample(&mut rng, 4, 2);
            let photo = s.photo.expect("probability 1");
            assert!(photo.index < 4);
            assert!((1.0..=3.0).contains(&photo.zoom));
            assert!(photo.position.iter().all(|p| (0.0..1.0).contains(p)));
            let noise = s.noise.expect("probability 1");
            assert!((0.01..=0.02).contains(&noise.sigma));
            assert!((0.5..=1.0).contains(&s.blur_sigma_px.expect("probability 1")));
            for scale in s.albedo_scales.iter().flatten().flatten() {
                assert!((0.7..=1.3).contains(scale), "{scale}");
            }
        }
    }
}
