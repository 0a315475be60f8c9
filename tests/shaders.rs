//! Every shader module (its WGSL files from shaders/ joined), and the object pass's storage
//! form, parses and validates with naga,
//! and every file on disk is one the renderer embeds (no shader on disk that synth does not
//! use, none used that is absent).

use std::path::Path;

#[test]
fn every_shader_validates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut names = Vec::new();
    let mut failures = Vec::new();
    let mut sources: Vec<(String, String)> = synth::render::shaders::MODULES
        .iter()
        .map(|(name, files)| {
            let source = synth::render::shaders::module_source(files).expect("known files");
            ((*name).to_owned(), source)
        })
        .collect();
    // The object pass as lavapipe gets it: material parameters in a storage buffer.
    sources.push((
        "object (material in storage)".to_owned(),
        synth::render::shaders::object_module_for(synth::render::shaders::MaterialBuffer::Storage),
    ));
    for (name, source) in &sources {
        match naga::front::wgsl::parse_str(source) {
            Ok(module) => {
                let mut validator = naga::valid::Validator::new(
                    naga::valid::ValidationFlags::all(),
                    naga::valid::Capabilities::empty(),
                );
                if let Err(e) = validator.validate(&module) {
                    failures.push(format!("{name}: {e:?}"));
                }
            }
            Err(e) => failures.push(format!("{name}: {}", e.emit_to_string(source))),
        }
    }
    for entry in std::fs::read_dir(&dir).expect("shaders/") {
        let path = entry.expect("entry").path();
        if path.extension().is_none_or(|e| e != "wgsl") {
            continue;
        }
        let name = path
            .file_name()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        names.push(name);
    }
    assert!(
        failures.is_empty(),
        "invalid shaders:\n{}",
        failures.join("\n")
    );
    names.sort();
    let mut loaded: Vec<String> = synth::render::shaders::ALL
        .iter()
        .map(|(n, _)| (*n).to_owned())
        .collect();
    loaded.sort();
    assert_eq!(names, loaded);
    for (name, source) in synth::render::shaders::ALL {
        let on_disk = std::fs::read_to_string(dir.join(name)).expect("read");
        assert_eq!(
            &on_disk, source,
            "{name} differs from what the renderer embeds"
        );
    }
}
