//! Every WGSL shader synth uses, loaded in this one place from `shaders/`.

/// The object pass: shaded colour plus object XYZ and instance id (`shaders/object.wgsl`).
pub const OBJECT_WGSL: &str = include_str!("../../shaders/object.wgsl");

/// All shaders by file name, for validation.
pub const ALL: &[(&str, &str)] = &[("object.wgsl", OBJECT_WGSL)];
