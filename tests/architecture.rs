//! The module map in `src/lib.rs` is true: it names every module of the crate, each with a layer,
//! and no module imports one of a higher layer; inside a module, no two files import each other
//! in a circle.
//!
//! Imports are read as text: every `crate::NAME` path outside comments (grouped `use crate::{a,
//! b::c}` included) is an import of module NAME; `super::NAME` and `crate::MODULE::NAME` inside
//! MODULE, where NAME is a sibling file, are imports between files.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The rows of the module table in `src/lib.rs`: `//! | [`name`] | layer | what it owns |`.
fn documented_layers() -> BTreeMap<String, u32> {
    let lib = std::fs::read_to_string(src().join("lib.rs")).expect("read src/lib.rs");
    lib.lines()
        .filter_map(|line| line.strip_prefix("//! | [`"))
        .map(|row| {
            let (name, rest) = row.split_once("`]").expect("a module link");
            let layer = rest
                .trim_start_matches([' ', '|'])
                .split('|')
                .next()
                .expect("a layer column")
                .trim()
                .parse()
                .unwrap_or_else(|_| panic!("src/lib.rs: module {name}: the layer is not a number"));
            (name.to_owned(), layer)
        })
        .collect()
}

/// `pub mod NAME;` lines of `src/lib.rs`.
fn declared_modules() -> BTreeSet<String> {
    let lib = std::fs::read_to_string(src().join("lib.rs")).expect("read src/lib.rs");
    lib.lines()
        .filter_map(|line| {
            let line = line.trim();
            line.strip_prefix("pub mod ")
                .or_else(|| line.strip_prefix("mod "))
                .and_then(|rest| rest.strip_suffix(';'))
                .map(str::to_owned)
        })
        .collect()
}

/// Top-level modules as files: `src/NAME.rs` and `src/NAME/mod.rs`.
fn module_files() -> BTreeMap<String, Vec<PathBuf>> {
    let mut modules = BTreeMap::new();
    for entry in std::fs::read_dir(src()).expect("read src") {
        let path = entry.expect("entry").path();
        let name = path
            .file_stem()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        if path.is_dir() {
            let mut files = Vec::new();
            collect_rs(&path, &mut files);
            modules.insert(name, files);
        } else if path.extension().is_some_and(|e| e == "rs") && name != "lib" && name != "main" {
            modules.insert(name, vec![path]);
        }
    }
    modules
}

fn collect_rs(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("read dir")
        .map(|e| e.expect("entry").path())
        .collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            collect_rs(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The code of a file without its comments.
fn code_of(path: &Path) -> String {
    strip_comments(&std::fs::read_to_string(path).expect("read source"))
}

/// Source text without its comments (line comments, doc comments and block comments).
fn strip_comments(text: &str) -> String {
    let mut code = String::with_capacity(text.len());
    let mut in_block = 0usize;
    for line in text.lines() {
        let mut rest = line;
        let mut kept = String::new();
        loop {
            if in_block > 0 {
                match (rest.find("*/"), rest.find("/*")) {
                    (Some(end), Some(start)) if start < end => {
                        in_block += 1;
                        rest = &rest[start + 2..];
                    }
                    (Some(end), _) => {
                        in_block -= 1;
                        rest = &rest[end + 2..];
                    }
                    (None, _) => break,
                }
            } else {
                match (rest.find("//"), rest.find("/*")) {
                    (Some(line_comment), block) if block.is_none_or(|b| line_comment < b) => {
                        kept.push_str(&rest[..line_comment]);
                        break;
                    }
                    (_, Some(start)) => {
                        kept.push_str(&rest[..start]);
                        in_block += 1;
                        rest = &rest[start + 2..];
                    }
                    _ => {
                        kept.push_str(rest);
                        break;
                    }
                }
            }
        }
        code.push_str(&kept);
        code.push('\n');
    }
    code
}

fn identifier_at(text: &str) -> &str {
    let end = text
        .find(|c: char| !(c.is_alphanumeric() || c == '_'))
        .unwrap_or(text.len());
    &text[..end]
}

/// The first path segments after each occurrence of `prefix` (`prefix{a::x, b}` gives a and b).
fn segments_after<'a>(code: &'a str, prefix: &str) -> Vec<&'a str> {
    let mut found = Vec::new();
    let mut rest = code;
    while let Some(at) = rest.find(prefix) {
        let preceded_by_ident = rest[..at]
            .chars()
            .next_back()
            .is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':');
        rest = &rest[at + prefix.len()..];
        if preceded_by_ident {
            continue;
        }
        if let Some(group) = rest.strip_prefix('{') {
            let mut depth = 1usize;
            let mut start = 0usize;
            for (i, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' => {
                        depth -= 1;
                        if depth == 0 {
                            found.push(identifier_at(group[start..].trim_start()));
                            break;
                        }
                    }
                    ',' if depth == 1 => {
                        found.push(identifier_at(group[start..].trim_start()));
                        start = i + 1;
                    }
                    _ => {}
                }
            }
        } else {
            found.push(identifier_at(rest));
        }
    }
    found.retain(|s| !s.is_empty() && *s != "self");
    found
}

#[test]
fn the_module_map_in_lib_rs_names_every_module() {
    let documented: BTreeSet<String> = documented_layers().into_keys().collect();
    let declared = declared_modules();
    let on_disk: BTreeSet<String> = module_files().into_keys().collect();
    assert_eq!(
        documented, declared,
        "src/lib.rs: the module table and the `mod` lines differ"
    );
    assert_eq!(
        declared, on_disk,
        "src/lib.rs: the `mod` lines and the files under src/ differ"
    );
}

#[test]
fn no_module_imports_a_higher_layer() {
    let layers = documented_layers();
    let mut violations = Vec::new();
    for (module, files) in module_files() {
        let Some(&layer) = layers.get(&module) else {
            continue; // reported by the_module_map_in_lib_rs_names_every_module
        };
        for file in files {
            for used in segments_after(&code_of(&file), "crate::") {
                if used == module {
                    continue;
                }
                match layers.get(used) {
                    Some(&used_layer) if used_layer < layer => {}
                    Some(&used_layer) => violations.push(format!(
                        "{}: {module} (layer {layer}) imports {used} (layer {used_layer})",
                        file.display()
                    )),
                    None => {}
                }
            }
        }
    }
    assert!(
        violations.is_empty(),
        "imports that do not go down the layers of src/lib.rs:\n{}",
        violations.join("\n")
    );
}

/// Files of one module importing each other: `super::SIBLING` or `crate::MODULE::SIBLING`.
#[test]
fn no_circle_between_the_files_of_a_module() {
    let mut circles = Vec::new();
    for (module, files) in module_files() {
        let dir = src().join(&module);
        let siblings: BTreeSet<String> = files
            .iter()
            .filter(|f| f.parent() == Some(dir.as_path()))
            .map(|f| f.file_stem().expect("stem").to_string_lossy().into_owned())
            .filter(|stem| stem != "mod")
            .collect();
        let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for file in files.iter().filter(|f| f.parent() == Some(dir.as_path())) {
            let stem = file
                .file_stem()
                .expect("stem")
                .to_string_lossy()
                .into_owned();
            if stem == "mod" {
                continue;
            }
            let code = code_of(file);
            let prefix = format!("crate::{module}::");
            let mut used = segments_after(&code, "super::");
            used.extend(segments_after(&code, &prefix));
            for name in used {
                if name != stem && siblings.contains(name) {
                    edges
                        .entry(stem.clone())
                        .or_default()
                        .insert(name.to_owned());
                }
            }
        }
        if let Some(cycle) = find_cycle(&edges) {
            circles.push(format!("src/{module}/: {}", cycle.join(" -> ")));
        }
    }
    assert!(
        circles.is_empty(),
        "files that import each other in a circle:\n{}",
        circles.join("\n")
    );
}

/// A cycle of the graph, as its nodes with the first repeated at the end, if there is one.
fn find_cycle(edges: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        node: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, bool>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        match state.get(node) {
            Some(true) => {
                let start = path.iter().position(|n| n == node).expect("on the path");
                let mut cycle = path[start..].to_vec();
                cycle.push(node.to_owned());
                return Some(cycle);
            }
            Some(false) => return None,
            None => {}
        }
        state.insert(node.to_owned(), true);
        path.push(node.to_owned());
        for next in edges.get(node).into_iter().flatten() {
            if let Some(cycle) = visit(next, edges, state, path) {
                return Some(cycle);
            }
        }
        path.pop();
        state.insert(node.to_owned(), false);
        None
    }
    let mut state = BTreeMap::new();
    edges
        .keys()
        .find_map(|node| visit(node, edges, &mut state, &mut Vec::new()))
}

#[test]
fn the_import_reader_sees_grouped_and_nested_paths() {
    let code = strip_comments(
        "use crate::{camera::Pose, mesh::{obj, gltf}};\n// crate::cli\nlet x = crate::solver::solve(super::ransac::run());",
    );
    assert_eq!(
        segments_after(&code, "crate::"),
        vec!["camera", "mesh", "solver"]
    );
    assert_eq!(segments_after(&code, "super::"), vec!["ransac"]);
    let mut edges = BTreeMap::new();
    edges.insert("a".to_owned(), BTreeSet::from(["b".to_owned()]));
    edges.insert("b".to_owned(), BTreeSet::from(["a".to_owned()]));
    assert_eq!(
        find_cycle(&edges),
        Some(vec!["a".to_owned(), "b".to_owned(), "a".to_owned()])
    );
    edges.remove("b");
    assert_eq!(find_cycle(&edges), None);
}
