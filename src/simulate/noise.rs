//! Stage-1 noise presets: the TOML files under `scenes/noise/` that say how far a simulated
//! network's outputs stray from the ground truth. Types, parsing, validation and the scalings the
//! ablation sweeps use; drawing and applying the noise is `stage1.rs`.
//!
//! Every parameter is dimensionless: focal and dimension errors are log-ratios, box-corner noise
//! is relative to the size of the projected box, location-field errors are relative to the
//! object's 3D box diagonal `|dims|`, and grid distances are in cells of the location-field grid.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::predictions::LOCATION_FIELD_GRID;

/// Folder of the built-in presets, relative to the repository root.
pub const NOISE_PRESET_DIR: &str = "scenes/noise";

/// The built-in presets, by name, compiled into the binary so that `--noise NAME` works from
/// any directory.
const BUILT_IN_PRESETS: [(&str, &str); 3] = [
    ("none", include_str!("../../scenes/noise/none.toml")),
    ("pix3d", include_str!("../../scenes/noise/pix3d.toml")),
    ("outliers", include_str!("../../scenes/noise/outliers.toml")),
];

/// The smallest and largest location-field grid side a preset may ask for.
const GRID_RANGE: (usize, usize) = (2, 256);

/// Why a noise preset could not be loaded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NoiseError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not a valid preset.
    #[error("{origin}: {detail}")]
    Parse {
        /// The file, or the built-in preset's name.
        origin: String,
        /// The TOML parser's message.
        detail: String,
    },
    /// A value is out of its range.
    #[error("{origin}: {key} = {value} is out of range: {reason}")]
    OutOfRange {
        /// The file, or the built-in preset's name.
        origin: String,
        /// The `section.key`.
        key: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range.
        reason: &'static str,
    },
    /// A name that is neither a built-in preset nor a file.
    #[error("unknown noise preset '{name}' (built in: {known}; or give a .toml file)")]
    Unknown {
        /// The name given.
        name: String,
        /// The built-in names.
        known: String,
    },
}

/// `[focal]`: the predicted focal length is `f_gt * exp(log_bias + log_sigma * z)`, `z ~ N(0, 1)`
/// (a multiplicative log-normal error, the error of a network regressing `ln f`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FocalNoise {
    /// Mean of `ln(f_pred / f_gt)`.
    pub log_bias: f64,
    /// Standard deviation of `ln(f_pred / f_gt)`.
    pub log_sigma: f64,
}

/// `[viewpoint]`: the network's viewpoint error, shared by both methods. The prediction is the
/// one for the object turned by a random rotation `dR = exp([w]x)` about its centre, each
/// component of `w` drawn from `N(0, rotation_sigma_deg^2)`: LF points are `dR^T X`, box corners
/// are the projections of `dR c_k`. Such an error is consistent with the true focal length,
/// so it moves the rotation and leaves the focal length to the other errors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ViewpointNoise {
    /// Standard deviation of each component of the rotation vector, degrees.
    pub rotation_sigma_deg: f64,
}

/// `[perspective]`: how the predicted correspondences are foreshortened. A network predicts
/// the focal length and the correspondences from the same image features, so it sees the
/// object through one believed camera: the correspondences are the ones the object would give
/// seen through the focal length `f_c` from the distance that keeps its apparent size
/// (`t * f_c / f_gt`, a dolly zoom), with
///
/// `ln(f_c / f_gt) = focal_coupling * ln(f_pred / f_gt) + log_sigma * z`,
///
/// `z ~ N(0, 1)` the object's own draw. `focal_coupling = 1` foreshortens them exactly as the
/// predicted focal length says (the joint refinement then has no perspective cue that
/// contradicts the prediction); 0 makes their perspective independent of it. Box corners are
/// projected through that camera; location-field points keep their 3D point and move to
/// where that camera sees it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerspectiveNoise {
    /// Standard deviation of the object's own part of `ln(f_c / f_gt)`.
    pub log_sigma: f64,
    /// The share in `[0, 1]` of the focal prediction's log error that the correspondences'
    /// perspective carries.
    pub focal_coupling: f64,
}

impl PerspectiveNoise {
    /// `ln(f_c / f_gt)` for the focal prediction's log error `focal_log_error` and the
    /// object's own standard normal `own`.
    pub fn log_ratio(&self, focal_log_error: f64, own: f64) -> f64 {
        self.focal_coupling * focal_log_error + self.log_sigma * own
    }
}

/// `[box_corners]`: noise on the 8 projected box corners (the BB method's 16 values). Each
/// coordinate of corner `k` moves by `s * (sqrt(rho) * a + sqrt(1 - rho) * b_k)` pixels, with
/// `a` one 2D draw shared by all corners, `b_k` one per corner, and `s = sigma_rel * diagonal`
/// of the 2D box around the true projected corners.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoxCornerNoise {
    /// Standard deviation of each coordinate, relative to the projected box's diagonal.
    pub sigma_rel: f64,
    /// Correlation `rho` in `[0, 1]` between the errors of different corners.
    pub correlation: f64,
}

/// `[dims]`: the predicted dimensions are `d_gt * exp(sigma * (sqrt(rho) * a + sqrt(1 - rho) * b))`
/// per axis, with `a` shared by the three axes (an overall scale error) and `b` per axis.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DimsNoise {
    /// Standard deviation of `ln(d_pred / d_gt)` per axis.
    pub log_sigma: f64,
    /// Correlation `rho` in `[0, 1]` between the axes.
    pub correlation: f64,
}

/// `[location_field]`: the LF method's predicted low-resolution location field. The field is
/// sampled on a `grid x grid` lattice inside the predicted 2D box (the paper's 28 x 28 mask
/// head); the predicted mask is the true one eroded by `erosion_cells` (thin parts vanish); each
/// 3D point then gets a smooth, spatially correlated error (a Gaussian random field over the
/// grid), an independent error, and, in a corrupted region, one large shared offset; finally
/// every point is scaled about the object's centre by one factor (the object's size misjudged,
/// which moves the distance and nothing else).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocationFieldNoise {
    /// Side of the sampling grid (28 in the paper).
    pub grid: usize,
    /// Standard deviation of `ln` of the factor that scales every predicted point.
    pub scale_log_sigma: f64,
    /// Standard deviation of each coordinate of the smooth error, relative to `|dims|`.
    pub smooth_sigma_rel: f64,
    /// Correlation length of the smooth error in grid cells (the Gaussian kernel's sigma).
    pub smooth_length_cells: f64,
    /// Standard deviation of each coordinate of the independent error, relative to `|dims|`.
    pub point_sigma_rel: f64,
    /// Probability that an object has a corrupted region.
    pub corrupted_probability: f64,
    /// Radius of the corrupted disc, as a fraction of the grid side.
    pub corrupted_radius_rel: f64,
    /// Standard deviation of each coordinate of the region's shared offset, relative to `|dims|`.
    pub corrupted_sigma_rel: f64,
    /// Binary erosion steps (4-neighbour) applied to the mask on the grid.
    pub erosion_cells: u32,
}

impl Default for LocationFieldNoise {
    fn default() -> Self {
        Self {
            grid: LOCATION_FIELD_GRID,
            scale_log_sigma: 0.0,
            smooth_sigma_rel: 0.0,
            smooth_length_cells: 0.0,
            point_sigma_rel: 0.0,
            corrupted_probability: 0.0,
            corrupted_radius_rel: 0.0,
            corrupted_sigma_rel: 0.0,
            erosion_cells: 0,
        }
    }
}

/// `[detection]`: missed objects and the predicted 2D box.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectionNoise {
    /// Probability that an object is not detected (no prediction: it fails every metric).
    pub miss_probability: f64,
    /// Standard deviation of each box edge, relative to the box's width (x edges) or height.
    pub box_jitter_rel: f64,
}

/// `[outliers]`: gross errors, independent of everything else.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutlierNoise {
    /// Probability that the prediction is made for the object turned half a turn about its up
    /// axis (front and back confused, as with symmetric tables): LF points get `x` and `z`
    /// negated, box corners are matched to the corners a half turn away.
    pub flip_probability: f64,
    /// Fraction of location-field points whose 3D point is replaced by one drawn uniformly in
    /// the object's 3D box.
    pub lf_fraction: f64,
    /// Fraction of box corners whose 2D position is replaced by one drawn uniformly in the 2D
    /// box around the true corners, enlarged by half its size on every side.
    pub bb_fraction: f64,
}

/// A Stage-1 noise preset.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoisePreset {
    /// A short name (the file name for the built-in presets).
    pub name: String,
    /// What the preset mimics and how its values were chosen.
    pub description: String,
    /// Focal-length prediction.
    pub focal: FocalNoise,
    /// Viewpoint error (both methods).
    pub viewpoint: ViewpointNoise,
    /// Perspective error (both methods).
    pub perspective: PerspectiveNoise,
    /// Box-corner projections (BB).
    pub box_corners: BoxCornerNoise,
    /// 3D dimensions (BB).
    pub dims: DimsNoise,
    /// Location field (LF).
    pub location_field: LocationFieldNoise,
    /// Detection.
    pub detection: DetectionNoise,
    /// Outliers.
    pub outliers: OutlierNoise,
}

impl NoisePreset {
    /// The preset without any noise: every simulated prediction is the ground truth.
    pub fn noise_free() -> Self {
        Self {
            name: "none".to_owned(),
            description: "no noise".to_owned(),
            ..Self::default()
        }
    }

    /// Parses and validates a preset; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, NoiseError> {
        let preset: Self = toml::from_str(text).map_err(|e| NoiseError::Parse {
            origin: origin.to_owned(),
            detail: e.to_string(),
        })?;
        preset.validate(origin)?;
        Ok(preset)
    }

    /// Loads a preset file; its name defaults to the file stem.
    pub fn load(path: &Path) -> Result<Self, NoiseError> {
        let text = std::fs::read_to_string(path).map_err(|source| NoiseError::Io {
            path: path.to_owned(),
            source,
        })?;
        let mut preset = Self::from_toml_str(&text, &path.display().to_string())?;
        if preset.name.is_empty() {
            preset.name = path
                .file_stem()
                .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        }
        Ok(preset)
    }

    /// The names of the built-in presets.
    pub fn built_in_names() -> Vec<&'static str> {
        BUILT_IN_PRESETS.iter().map(|(n, _)| *n).collect()
    }

    /// A built-in preset by name, or else a preset file at that path.
    pub fn resolve(name_or_path: &str) -> Result<Self, NoiseError> {
        if let Some((name, text)) = BUILT_IN_PRESETS.iter().find(|(n, _)| *n == name_or_path) {
            let mut preset = Self::from_toml_str(text, &format!("built-in preset '{name}'"))?;
            if preset.name.is_empty() {
                preset.name = (*name).to_owned();
            }
            return Ok(preset);
        }
        let path = Path::new(name_or_path);
        if path.is_file() {
            return Self::load(path);
        }
        Err(NoiseError::Unknown {
            name: name_or_path.to_owned(),
            known: Self::built_in_names().join(", "),
        })
    }

    /// Checks every value against its range.
    pub fn validate(&self, origin: &str) -> Result<(), NoiseError> {
        let err = |key: &'static str, value: f64, reason: &'static str| NoiseError::OutOfRange {
            origin: origin.to_owned(),
            key,
            value,
            reason,
        };
        let non_negative: [(&'static str, f64); 12] = [
            ("focal.log_sigma", self.focal.log_sigma),
            ("perspective.log_sigma", self.perspective.log_sigma),
            (
                "viewpoint.rotation_sigma_deg",
                self.viewpoint.rotation_sigma_deg,
            ),
            ("box_corners.sigma_rel", self.box_corners.sigma_rel),
            ("dims.log_sigma", self.dims.log_sigma),
            (
                "location_field.scale_log_sigma",
                self.location_field.scale_log_sigma,
            ),
            (
                "location_field.smooth_sigma_rel",
                self.location_field.smooth_sigma_rel,
            ),
            (
                "location_field.smooth_length_cells",
                self.location_field.smooth_length_cells,
            ),
            (
                "location_field.point_sigma_rel",
                self.location_field.point_sigma_rel,
            ),
            (
                "location_field.corrupted_radius_rel",
                self.location_field.corrupted_radius_rel,
            ),
            (
                "location_field.corrupted_sigma_rel",
                self.location_field.corrupted_sigma_rel,
            ),
            ("detection.box_jitter_rel", self.detection.box_jitter_rel),
        ];
        for (key, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(err(key, value, "must be a finite number >= 0"));
            }
        }
        if !self.focal.log_bias.is_finite() {
            return Err(err("focal.log_bias", self.focal.log_bias, "must be finite"));
        }
        let unit: [(&'static str, f64); 8] = [
            (
                "perspective.focal_coupling",
                self.perspective.focal_coupling,
            ),
            ("outliers.flip_probability", self.outliers.flip_probability),
            ("box_corners.correlation", self.box_corners.correlation),
            ("dims.correlation", self.dims.correlation),
            (
                "location_field.corrupted_probability",
                self.location_field.corrupted_probability,
            ),
            (
                "detection.miss_probability",
                self.detection.miss_probability,
            ),
            ("outliers.lf_fraction", self.outliers.lf_fraction),
            ("outliers.bb_fraction", self.outliers.bb_fraction),
        ];
        for (key, value) in unit {
            if !(0.0..=1.0).contains(&value) {
                return Err(err(key, value, "must lie in [0, 1]"));
            }
        }
        let grid = self.location_field.grid;
        if !(GRID_RANGE.0..=GRID_RANGE.1).contains(&grid) {
            return Err(err(
                "location_field.grid",
                grid as f64,
                "must lie in 2..=256",
            ));
        }
        Ok(())
    }

    /// The preset with every correspondence error (viewpoint, the perspective's own part, box
    /// corners, dimensions, location-field scale and errors, corrupted-region offsets) multiplied by
    /// `factor`; probabilities, erosion, the focal length, the perspective's coupling to it and
    /// detection are unchanged.
    pub fn with_correspondence_scale(&self, factor: f64) -> Self {
        let mut p = self.clone();
        p.viewpoint.rotation_sigma_deg *= factor;
        p.perspective.log_sigma *= factor;
        p.box_corners.sigma_rel *= factor;
        p.dims.log_sigma *= factor;
        p.location_field.scale_log_sigma *= factor;
        p.location_field.smooth_sigma_rel *= factor;
        p.location_field.point_sigma_rel *= factor;
        p.location_field.corrupted_sigma_rel *= factor;
        p
    }

    /// The preset with the focal spread `log_sigma` replaced (the bias is kept). The
    /// correspondences' perspective follows the new focal error by `perspective.focal_coupling`,
    /// as a network's would.
    pub fn with_focal_sigma(&self, log_sigma: f64) -> Self {
        let mut p = self.clone();
        p.focal.log_sigma = log_sigma;
        p
    }

    /// The preset as TOML, for reports.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot encode the preset: {e}\n"))
    }
}

/// The median of `|exp(bias + sigma z) - 1|` for `z ~ N(0, 1)`: the `MedErr_f` that the focal
/// noise alone gives, by bisection on the error (the probability is monotone in it).
pub fn focal_median_error(log_bias: f64, log_sigma: f64) -> f64 {
    if log_sigma <= 0.0 {
        return (log_bias.exp() - 1.0).abs();
    }
    let probability_below = |m: f64| {
        let upper = (1.0 + m).ln();
        let lower = if m < 1.0 {
            (1.0 - m).ln()
        } else {
            f64::NEG_INFINITY
        };
        crate::scene::normal_cdf((upper - log_bias) / log_sigma)
            - crate::scene::normal_cdf((lower - log_bias) / log_sigma)
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    while probability_below(hi) < 0.5 {
        hi *= 2.0;
    }
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if probability_below(mid) < 0.5 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The `log_sigma` whose unbiased focal noise gives the median relative error `median_error`.
pub fn focal_sigma_for_median_error(median_error: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 1.0);
    while focal_median_error(0.0, hi) < median_error {
        hi *= 2.0;
    }
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if focal_median_error(0.0, mid) < median_error {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_presets_parse_and_validate() {
        for name in NoisePreset::built_in_names() {
            let p = NoisePreset::resolve(name).expect("valid preset");
            assert_eq!(p.name, name);
            // A round trip through TOML keeps every value.
            let back = NoisePreset::from_toml_str(&p.to_toml_string(), "round trip")
                .expect("round trip parses");
            assert_eq!(back, p);
        }
        assert_eq!(
            NoisePreset::resolve("none").expect("none"),
            NoisePreset::noise_free()
        );
    }

    #[test]
    fn bad_values_are_named() {
        let e = NoisePreset::from_toml_str("[focal]\nlog_sigma = -1.0\n", "x.toml")
            .expect_err("negative sigma");
        assert!(e.to_string().contains("focal.log_sigma"), "{e}");
        let e = NoisePreset::from_toml_str("[detection]\nmiss_probability = 1.5\n", "x.toml")
            .expect_err("probability above 1");
        assert!(e.to_string().contains("miss_probability"), "{e}");
        let e = NoisePreset::from_toml_str("[focal]\nsigma = 0.1\n", "x.toml")
            .expect_err("unknown key");
        assert!(e.to_string().contains("x.toml"), "{e}");
        assert!(NoisePreset::resolve("no-such-preset").is_err());
    }

    #[test]
    fn focal_median_error_inverts() {
        // Unbiased, small sigma: the median of |e^(sigma z) - 1| is close to 0.6745 sigma.
        let m = focal_median_error(0.0, 0.01);
        assert!((m / 0.01 - 0.6745).abs() < 0.01, "{m}");
        for target in [0.05, 0.173, 0.4] {
            let sigma = focal_sigma_for_median_error(target);
            assert!((focal_median_error(0.0, sigma) - target).abs() < 1e-9);
        }
        assert!((focal_median_error(0.1, 0.0) - (0.1f64.exp() - 1.0)).abs() < 1e-15);
    }
}
