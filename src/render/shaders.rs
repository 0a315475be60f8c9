//! Every WGSL shader synth uses, loaded in this one place from `shaders/`.
//!
//! A shader module can be made of several files, concatenated in the order [`MODULES`] lists
//! them. The object pass is the BRDF (`brdf.wgsl`, pure functions), the material bind group
//! and surface sampling (`material.wgsl`), the light rig (`lighting.wgsl`: environment and
//! punctual lights, shadows, ambient occlusion, bind group 3), then the pass itself
//! (`object.wgsl`). WGSL
//! declarations are visible across a whole module whatever their order, so each file may use
//! the others'.

/// The metallic-roughness BRDF functions (`shaders/brdf.wgsl`).
pub const BRDF_WGSL: &str = include_str!("../../shaders/brdf.wgsl");

/// The material bind group and the surface a fragment reads from it (`shaders/material.wgsl`).
pub const MATERIAL_WGSL: &str = include_str!("../../shaders/material.wgsl");

/// Environment and punctual light, shadows and ambient occlusion (group 3)
/// (`shaders/lighting.wgsl`).
pub const LIGHTING_WGSL: &str = include_str!("../../shaders/lighting.wgsl");

/// The object pass's own file: shaded colour plus object XYZ and instance id
/// (`shaders/object.wgsl`).
pub const OBJECT_WGSL: &str = include_str!("../../shaders/object.wgsl");

/// Every file of `shaders/` by file name.
pub const ALL: &[(&str, &str)] = &[
    ("brdf.wgsl", BRDF_WGSL),
    ("material.wgsl", MATERIAL_WGSL),
    ("lighting.wgsl", LIGHTING_WGSL),
    ("object.wgsl", OBJECT_WGSL),
];

/// Every module by name with its files in concatenation order; each must validate. `brdf`
/// alone checks that the BRDF file stays free of bindings, so any pass can include it.
pub const MODULES: &[(&str, &[&str])] = &[
    ("brdf", &["brdf.wgsl"]),
    (
        "object",
        &["brdf.wgsl", "material.wgsl", "lighting.wgsl", "object.wgsl"],
    ),
];

/// The source of a module made of `files` (names from [`ALL`]), joined in that order; `None`
/// when a name is not in [`ALL`].
pub fn module_source(files: &[&str]) -> Option<String> {
    let texts: Option<Vec<&str>> = files
        .iter()
        .map(|name| ALL.iter().find(|(n, _)| n == name).map(|(_, text)| *text))
        .collect();
    texts.map(|texts| texts.join("\n"))
}

/// The object pass's module source, with the material parameters in a uniform buffer.
pub fn object_module() -> String {
    let files = MODULES
        .iter()
        .find(|(name, _)| *name == "object")
        .map_or(&[][..], |(_, files)| *files);
    module_source(files).unwrap_or_default()
}

/// `material.wgsl`'s declaration of the material parameters (group 2, binding 0).
pub const MATERIAL_UNIFORM_DECLARATION: &str =
    "@group(2) @binding(0) var<uniform> material: Material;";
/// The same parameters read from a read-only storage buffer.
pub const MATERIAL_STORAGE_DECLARATION: &str =
    "@group(2) @binding(0) var<storage, read> material: Material;";

/// The object pass's module source with the material parameters declared as `buffer` says.
/// The storage form is for lavapipe, Mesa's Vulkan rasteriser, which folds the values of
/// uniform buffers that branches read into the shader and compiles (and keeps) one variant
/// per set of values it meets: every new material cost it a compilation and about 60 MB.
/// Storage buffers it leaves alone; elsewhere the uniform form is as fast or faster.
pub fn object_module_for(buffer: MaterialBuffer) -> String {
    let source = object_module();
    match buffer {
        MaterialBuffer::Uniform => source,
        MaterialBuffer::Storage => source.replacen(
            MATERIAL_UNIFORM_DECLARATION,
            MATERIAL_STORAGE_DECLARATION,
            1,
        ),
    }
}

/// Where the object pass reads the material parameters from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MaterialBuffer {
    /// A uniform buffer (every adapter but lavapipe).
    Uniform,
    /// A read-only storage buffer (lavapipe).
    Storage,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_module_names_known_files_and_every_file_is_in_a_module() {
        for (name, files) in MODULES {
            assert!(module_source(files).is_some(), "{name}");
        }
        for (file, _) in ALL {
            assert!(
                MODULES.iter().any(|(_, files)| files.contains(file)),
                "{file} is in no module"
            );
        }
        assert!(object_module().contains("fn brdf_punctual"));
    }

    #[test]
    fn the_storage_form_replaces_exactly_the_material_declaration() {
        let uniform = object_module();
        assert_eq!(uniform.matches(MATERIAL_UNIFORM_DECLARATION).count(), 1);
        let storage = object_module_for(MaterialBuffer::Storage);
        assert!(!storage.contains(MATERIAL_UNIFORM_DECLARATION));
        assert_eq!(storage.matches(MATERIAL_STORAGE_DECLARATION).count(), 1);
        assert_eq!(
            storage.replace(MATERIAL_STORAGE_DECLARATION, MATERIAL_UNIFORM_DECLARATION),
            uniform
        );
        assert_eq!(object_module_for(MaterialBuffer::Uniform), uniform);
    }
}
