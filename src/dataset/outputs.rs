//! The names of what `synth export` and `synth preview` write, and how to tell those outputs
//! from a user's files: the one list that `synth generate --overwrite` consults before it
//! removes anything from a dataset root besides the dataset itself.
//!
//! What counts as synth's, relative to a dataset root ([`is_synth_output`]):
//! - the default output files at the top level ([`DEFAULT_OUTPUT_FILES`]: `coco.json`,
//!   `pix3d.json`, `pix3d_meshrcnn.json`, `preview.png`), when they are regular files;
//! - any top-level folder that holds the marker [`EXPORT_MARKER_FILE`] (the default `bop/`,
//!   `nocs/` and `pix3d/` and exports to other names alike), with everything under it that is a
//!   regular file or a folder (synth writes no symbolic links);
//! - the temporaries an interrupted write leaves at the top level: `.NAME.synth-partial`
//!   (a file, or a folder with the marker or empty) and `.NAME.synth-replaced` (a folder with the
//!   marker), see [`crate::dataset::atomic`].
//!
//! A file exported under a name of the user's choosing (`--out DATASET/mine.json`) carries no
//! mark and is not recognised.

use std::ffi::{OsStr, OsString};
use std::fs;
use std::path::{Component, Path};

/// `synth export coco`'s default file, in the dataset root.
pub const COCO_FILE: &str = "coco.json";
/// `synth export pix3d`'s default file, in the dataset root.
pub const PIX3D_FILE: &str = "pix3d.json";
/// The Mesh R-CNN file `synth export pix3d` writes beside its output.
pub const PIX3D_MESHRCNN_FILE: &str = "pix3d_meshrcnn.json";
/// `synth preview`'s default file, in the dataset root.
pub const PREVIEW_FILE: &str = "preview.png";
/// The folder of masks and models `synth export pix3d` writes, always in the dataset root.
pub const PIX3D_FOLDER: &str = "pix3d";
/// `synth export bop`'s default folder, in the dataset root.
pub const BOP_FOLDER: &str = "bop";
/// `synth export nocs`'s default folder, in the dataset root.
pub const NOCS_FOLDER: &str = "nocs";

/// Every file an export or preview writes into a dataset root by default.
pub const DEFAULT_OUTPUT_FILES: [&str; 4] =
    [COCO_FILE, PIX3D_FILE, PIX3D_MESHRCNN_FILE, PREVIEW_FILE];
/// Every folder an export writes into a dataset root by default; each holds
/// [`EXPORT_MARKER_FILE`].
pub const DEFAULT_OUTPUT_FOLDERS: [&str; 3] = [PIX3D_FOLDER, BOP_FOLDER, NOCS_FOLDER];

/// The file at the top of every folder an export writes, so that synth can tell its own
/// folders from a user's: `--overwrite` replaces a folder only if it holds this file.
pub const EXPORT_MARKER_FILE: &str = ".synth-export";

/// Suffix of the temporary an output is written to before it is renamed into place.
pub const PARTIAL_SUFFIX: &str = ".synth-partial";
/// Suffix a replaced folder output has between the two renames of a replacement.
pub const REPLACED_SUFFIX: &str = ".synth-replaced";

/// The temporary name of an output called `name`: `.NAME.synth-partial`.
pub fn partial_name(name: &OsStr) -> OsString {
    hidden_with_suffix(name, PARTIAL_SUFFIX)
}

/// The name a replaced folder output called `name` has for a moment: `.NAME.synth-replaced`.
pub fn replaced_name(name: &OsStr) -> OsString {
    hidden_with_suffix(name, REPLACED_SUFFIX)
}

fn hidden_with_suffix(name: &OsStr, suffix: &str) -> OsString {
    let mut s = OsString::from(".");
    s.push(name);
    s.push(suffix);
    s
}

/// Whether `path` is a folder (not a symbolic link) holding [`EXPORT_MARKER_FILE`] as a
/// regular file: a folder an export wrote.
pub fn is_synth_folder(path: &Path) -> bool {
    is_real_dir(path)
        && fs::symlink_metadata(path.join(EXPORT_MARKER_FILE)).is_ok_and(|m| m.is_file())
}

/// Whether `rel_path` (relative to the dataset root `root`, a file or a folder) is something
/// `synth export` or `synth preview` wrote, or a temporary they left; see the module docs for
/// the rules. Paths that leave the root (`..`, absolute) and symbolic links are never synth's.
pub fn is_synth_output(root: &Path, rel_path: &Path) -> bool {
    let mut names = Vec::new();
    for component in rel_path.components() {
        match component {
            Component::Normal(name) => names.push(name),
            Component::CurDir => {}
            Component::ParentDir | Component::RootDir | Component::Prefix(_) => return false,
        }
    }
    let Some((&top, below)) = names.split_first() else {
        return false;
    };
    let top_path = root.join(top);
    let Ok(top_meta) = fs::symlink_metadata(&top_path) else {
        return false;
    };
    if below.is_empty() && top_meta.is_file() {
        let top = top.to_string_lossy();
        return DEFAULT_OUTPUT_FILES.contains(&top.as_ref()) || is_partial_name(&top);
    }
    let is_temporary_folder = is_partial_name(&top.to_string_lossy());
    let owned = is_synth_folder(&top_path) || (is_temporary_folder && is_empty_dir(&top_path));
    if !owned {
        return false;
    }
    // Every step below the marked folder must be a real folder or, at the end, a regular file.
    let mut path = top_path;
    for (i, name) in below.iter().enumerate() {
        path.push(name);
        let Ok(meta) = fs::symlink_metadata(&path) else {
            return false;
        };
        let last = i + 1 == below.len();
        if !(meta.is_dir() || (last && meta.is_file())) {
            return false;
        }
    }
    true
}

fn is_partial_name(name: &str) -> bool {
    name.starts_with('.') && name.ends_with(PARTIAL_SUFFIX)
}

fn is_real_dir(path: &Path) -> bool {
    fs::symlink_metadata(path).is_ok_and(|m| m.is_dir())
}

fn is_empty_dir(path: &Path) -> bool {
    is_real_dir(path) && fs::read_dir(path).is_ok_and(|mut entries| entries.next().is_none())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::TestDir as Dir;

    fn touch(path: &Path) {
        fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
        fs::write(path, b"x").expect("write");
    }

    #[test]
    fn default_files_and_marked_folders_are_synth_outputs() {
        let dir = Dir::new("outputs-marked");
        let root = &dir.0;
        for name in DEFAULT_OUTPUT_FILES {
            touch(&root.join(name));
        }
        touch(&root.join("bop/train/000000/rgb/000000.png"));
        touch(&root.join("bop").join(EXPORT_MARKER_FILE));
        touch(&root.join("mine/bop/camera.json"));
        touch(&root.join("mine").join(EXPORT_MARKER_FILE));
        for rel in [
            "coco.json",
            "pix3d.json",
            "pix3d_meshrcnn.json",
            "preview.png",
            "bop",
            "bop/.synth-export",
            "bop/train/000000",
            "bop/train/000000/rgb/000000.png",
            "./mine/bop/camera.json",
        ] {
            assert!(is_synth_output(root, Path::new(rel)), "{rel}");
        }
    }

    #[test]
    fn user_files_links_and_escapes_are_not() {
        let dir = Dir::new("outputs-foreign");
        let root = &dir.0;
        touch(&root.join("notes.txt"));
        touch(&root.join("nocs/0000_color.png"));
        touch(&root.join("sub/coco.json"));
        touch(&root.join("bop").join(EXPORT_MARKER_FILE));
        fs::create_dir_all(root.join("preview.png/inner")).expect("mkdir");
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink("/etc", root.join("bop/etc")).expect("link");
            std::os::unix::fs::symlink("notes.txt", root.join("coco.json")).expect("link");
        }
        for rel in [
            "notes.txt",
            "nocs",
            "nocs/0000_color.png",
            "sub/coco.json",
            "preview.png",
            "missing.json",
            "../bop/.synth-export",
            "/etc/passwd",
            "",
            "bop/etc",
            "bop/etc/passwd",
            "coco.json",
        ] {
            assert!(!is_synth_output(root, Path::new(rel)), "{rel}");
        }
    }

    #[test]
    fn temporaries_of_interrupted_writes_are_synth_outputs() {
        let dir = Dir::new("outputs-partial");
        let root = &dir.0;
        let partial_file = partial_name(OsStr::new("coco.json"));
        touch(&root.join(&partial_file));
        let partial_folder = Path::new(".bop.synth-partial");
        assert_eq!(partial_name(OsStr::new("bop")), partial_folder.as_os_str());
        fs::create_dir_all(root.join(partial_folder)).expect("mkdir");
        assert!(is_synth_output(root, Path::new(&partial_file)));
        // An empty temporary folder is synth's (killed before the marker was written) ...
        assert!(is_synth_output(root, partial_folder));
        // ... a non-empty one only with the marker.
        touch(&root.join(partial_folder).join("camera.json"));
        assert!(!is_synth_output(root, partial_folder));
        touch(&root.join(partial_folder).join(EXPORT_MARKER_FILE));
        assert!(is_synth_output(root, &partial_folder.join("camera.json")));
        let replaced = root.join(replaced_name(OsStr::new("nocs")));
        touch(&replaced.join(EXPORT_MARKER_FILE));
        assert!(is_synth_output(root, Path::new(".nocs.synth-replaced")));
    }
}
