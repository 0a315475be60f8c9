//! Loading scenes: TOML text or a file parsed with serde (unknown keys rejected) and then
//! validated (every range checked, errors naming the full key path), the built-in presets,
//! the validated overrides (`with_*`), and serialisation of the resolved scene back to TOML
//! for the dataset manifest.
//!
//! Depends on `spec` (the data) and `validate` (the ranges); neither depends on it.

use std::path::Path;

use crate::category::Category;
use crate::scene::error::SceneError;
use crate::scene::spec::{ImageSpec, SceneSpec};
use crate::scene::validate;

/// Names of the built-in presets, each embedded from `scenes/<name>.toml`.
pub const PRESET_NAMES: [&str; 10] = [
    "default", "chair", "table", "sofa", "bed", "car", "multi", "pretrain", "indoor", "street",
];

/// The text of a built-in preset.
fn preset_text(name: &str) -> Option<&'static str> {
    Some(match name {
        "default" => include_str!("../../scenes/default.toml"),
        "chair" => include_str!("../../scenes/chair.toml"),
        "table" => include_str!("../../scenes/table.toml"),
        "sofa" => include_str!("../../scenes/sofa.toml"),
        "bed" => include_str!("../../scenes/bed.toml"),
        "car" => include_str!("../../scenes/car.toml"),
        "indoor" => include_str!("../../scenes/indoor.toml"),
        "street" => include_str!("../../scenes/street.toml"),
        "multi" => include_str!("../../scenes/multi.toml"),
        "pretrain" => include_str!("../../scenes/pretrain.toml"),
        _ => return None,
    })
}

impl SceneSpec {
    /// Parses and validates a scene from TOML text; `origin` (a path, or `preset:<name>`)
    /// prefixes every error message.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, SceneError> {
        let spec: Self = toml::from_str(text).map_err(|err| parse_error(&err, text, origin))?;
        validate::validate(&spec, origin)?;
        Ok(spec)
    }

    /// Reads, parses and validates a scene file.
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// A built-in preset by name: `default` or a category name (see [`PRESET_NAMES`]).
    pub fn preset(name: &str) -> Result<Self, SceneError> {
        let text = preset_text(name).ok_or_else(|| SceneError::UnknownPreset {
            name: name.to_owned(),
            known: PRESET_NAMES.join(", "),
        })?;
        Self::from_toml_str(text, &format!("preset:{name}"))
    }

    /// The resolved scene, every key included, as TOML (it parses back to an equal scene);
    /// `[randomisation]` is left out while it holds only defaults.
    pub fn to_toml_string(&self) -> Result<String, SceneError> {
        Ok(toml::to_string(self)?)
    }

    /// The scene with another image size (e.g. from `--size WxH`), validated like a file value;
    /// `origin` names where the override came from in errors.
    pub fn with_image_size(
        mut self,
        width: u32,
        height: u32,
        origin: &str,
    ) -> Result<Self, SceneError> {
        self.image = ImageSpec { width, height };
        validate::validate(&self, origin)?;
        Ok(self)
    }

    /// The scene with another category (e.g. from `--category`).
    pub fn with_category(mut self, category: Category) -> Self {
        self.objects.category = category;
        self
    }

    /// The scene with another number of objects per image (e.g. from `--objects MIN..MAX`),
    /// validated like a file value; `origin` names where the override came from in errors.
    pub fn with_objects_per_image(
        mut self,
        min: u32,
        max: u32,
        origin: &str,
    ) -> Result<Self, SceneError> {
        self.objects.min = min;
        self.objects.max = max;
        validate::validate(&self, origin)?;
        Ok(self)
    }

    /// The scene lit by the environment maps under `dir` (e.g. from `--environments DIR`):
    /// `lighting.environment = "maps"`, `lighting.environments = dir`.
    pub fn with_environments(mut self, dir: &str) -> Self {
        self.lighting.environment = crate::scene::LightEnvironment::Maps;
        self.lighting.environments = dir.to_owned();
        self
    }

    /// The scene whose file distractors come from the models under `dir` (e.g. from
    /// `--distractor-models DIR`): `distractors.files_dir = dir`.
    pub fn with_distractor_files(mut self, dir: &str) -> Self {
        self.distractors.files_dir = dir.to_owned();
        self
    }

    /// The scene with another model pool size, validated like a file value.
    pub fn with_procedural_models(mut self, count: u32, origin: &str) -> Result<Self, SceneError> {
        self.objects.procedural_models = count;
        validate::validate(&self, origin)?;
        Ok(self)
    }
}

/// Turns a TOML/serde error into a one-line [`SceneError::Parse`] with line and column.
fn parse_error(err: &toml::de::Error, text: &str, origin: &str) -> SceneError {
    let (line, column) = err
        .span()
        .map(|span| line_column(text, span.start))
        .unwrap_or((0, 0));
    let message = err.message().trim().replace('\n', "; ");
    let message = match err.span().and_then(|span| key_at(text, span.start)) {
        Some(key) if !message.starts_with(&key) => format!("{key}: {message}"),
        _ => message,
    };
    SceneError::Parse {
        origin: origin.to_owned(),
        line,
        column,
        message,
    }
}

/// The dotted key path (`pose.azimuth_deg`) of the `key = value` line holding byte `offset`,
/// with the `[section]` above it; `None` where the line is no assignment.
fn key_at(text: &str, offset: usize) -> Option<String> {
    let before = text.get(..offset)?;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line = text[line_start..].lines().next()?;
    let (key, _) = line.split_once('=')?;
    let key = key.trim();
    if key.is_empty() || key.starts_with('[') || key.starts_with('#') {
        return None;
    }
    let section = before[..line_start].lines().rev().find_map(|l| {
        let l = l.trim();
        (l.starts_with('[') && !l.starts_with("[[")).then(|| l.trim_matches(['[', ']']).trim())
    });
    Some(match section {
        Some(section) if !section.is_empty() => format!("{section}.{key}"),
        _ => key.to_owned(),
    })
}

/// 1-based line and column (in characters) of a byte offset.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Interval;

    #[test]
    fn default_preset_equals_default() {
        let preset = SceneSpec::preset("default").expect("default preset");
        assert_eq!(preset, SceneSpec::default());
    }

    #[test]
    fn toml_round_trip() {
        for name in PRESET_NAMES {
            let spec = SceneSpec::preset(name).expect("preset");
            let text = spec.to_toml_string().expect("serialise");
            let back = SceneSpec::from_toml_str(&text, "round-trip").expect("parse back");
            assert_eq!(back, spec, "{name}:\n{text}");
        }
    }

    #[test]
    fn line_column_counts_from_one() {
        let text = "a = 1\nbb = 2\n";
        assert_eq!(line_column(text, 0), (1, 1));
        assert_eq!(line_column(text, 6), (2, 1));
        assert_eq!(line_column(text, 8), (2, 3));
    }

    #[test]
    fn empty_file_is_the_default_scene() {
        let spec = SceneSpec::from_toml_str("", "empty").expect("empty scene");
        assert_eq!(spec, SceneSpec::default());
    }

    #[test]
    fn integers_are_accepted_for_real_values() {
        let spec = SceneSpec::from_toml_str("[lighting]\nazimuth_deg = [-90, 90]\n", "ints")
            .expect("integer bounds");
        assert_eq!(spec.lighting().azimuth_deg, Interval::new(-90.0, 90.0));
    }
}
