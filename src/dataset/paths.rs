//! Paths read from a dataset (or from any file that names files relative to a root): they must
//! stay inside that root. A relative path without `..`, resolved through every symlink, has to
//! land inside the root; anything else is refused before a byte is read.

use std::fs;
use std::path::{Component, Path, PathBuf};

/// Why a path read from a file may not be followed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum UnsafePath {
    /// The path is empty.
    #[error("the path is empty")]
    Empty,
    /// The path is absolute (or names a drive).
    #[error("{path:?} is absolute; paths are relative to the dataset root")]
    Absolute {
        /// The path as written.
        path: String,
    },
    /// The path climbs out with `..`.
    #[error("{path:?} contains '..'; paths must stay inside the dataset root")]
    ParentDir {
        /// The path as written.
        path: String,
    },
    /// The path leads out of the root through a symlink.
    #[error("{path:?} resolves to {target}, outside the dataset root")]
    Escapes {
        /// The path as written.
        path: String,
        /// Where it leads.
        target: PathBuf,
    },
}

/// `root.join(relative)` where `relative` is a plain relative path (no `..`, not absolute, not
/// empty) that, if it exists, resolves through its symlinks to a place inside `root`. A path
/// that does not exist is returned as joined (reading it then fails as a missing file). The
/// check follows symlinks at the time of the call.
pub fn resolve_inside(root: &Path, relative: &str) -> Result<PathBuf, UnsafePath> {
    let joined = join_checked(root, relative)?;
    let Ok(target) = fs::canonicalize(&joined) else {
        return Ok(joined);
    };
    let real_root = fs::canonicalize(root).unwrap_or_else(|_| root.to_owned());
    if target.starts_with(&real_root) {
        Ok(joined)
    } else {
        Err(UnsafePath::Escapes {
            path: relative.to_owned(),
            target,
        })
    }
}

/// [`resolve_inside`] with the root already canonical (`fs::canonicalize`): for many paths
/// under one root.
pub(crate) fn resolve_inside_real(
    root: &Path,
    real_root: &Path,
    relative: &str,
) -> Result<PathBuf, UnsafePath> {
    let joined = join_checked(root, relative)?;
    match fs::canonicalize(&joined) {
        Ok(target) if !target.starts_with(real_root) => Err(UnsafePath::Escapes {
            path: relative.to_owned(),
            target,
        }),
        _ => Ok(joined),
    }
}

/// The lexical part of the rule: a non-empty relative path of plain names.
fn join_checked(root: &Path, relative: &str) -> Result<PathBuf, UnsafePath> {
    if relative.is_empty() {
        return Err(UnsafePath::Empty);
    }
    for component in Path::new(relative).components() {
        match component {
            Component::Normal(_) | Component::CurDir => {}
            Component::ParentDir => {
                return Err(UnsafePath::ParentDir {
                    path: relative.to_owned(),
                });
            }
            Component::RootDir | Component::Prefix(_) => {
                return Err(UnsafePath::Absolute {
                    path: relative.to_owned(),
                });
            }
        }
    }
    Ok(root.join(relative))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_relative_paths_resolve_and_escapes_are_refused() {
        let dir = std::env::temp_dir().join(format!("synth-paths-{}", std::process::id()));
        let root = dir.join("root");
        fs::create_dir_all(root.join("rgb")).expect("mkdir");
        fs::write(root.join("rgb/000000.png"), b"x").expect("write");
        fs::write(dir.join("outside.png"), b"x").expect("write");
        assert_eq!(
            resolve_inside(&root, "rgb/000000.png"),
            Ok(root.join("rgb/000000.png"))
        );
        // A missing file is the reader's to report.
        assert_eq!(
            resolve_inside(&root, "rgb/missing.png"),
            Ok(root.join("rgb/missing.png"))
        );
        assert_eq!(resolve_inside(&root, ""), Err(UnsafePath::Empty));
        assert!(matches!(
            resolve_inside(&root, "../../../../etc/passwd"),
            Err(UnsafePath::ParentDir { .. })
        ));
        assert!(matches!(
            resolve_inside(&root, "rgb/../rgb/000000.png"),
            Err(UnsafePath::ParentDir { .. })
        ));
        assert!(matches!(
            resolve_inside(&root, "/etc/passwd"),
            Err(UnsafePath::Absolute { .. })
        ));
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(dir.join("outside.png"), root.join("rgb/link.png"))
                .expect("symlink");
            std::os::unix::fs::symlink("/dev/zero", root.join("rgb/zero.png")).expect("symlink");
            std::os::unix::fs::symlink("000000.png", root.join("rgb/inside.png")).expect("symlink");
            for name in ["rgb/link.png", "rgb/zero.png"] {
                assert!(
                    matches!(resolve_inside(&root, name), Err(UnsafePath::Escapes { .. })),
                    "{name}"
                );
            }
            assert_eq!(
                resolve_inside(&root, "rgb/inside.png"),
                Ok(root.join("rgb/inside.png"))
            );
        }
        fs::remove_dir_all(&dir).ok();
    }
}
