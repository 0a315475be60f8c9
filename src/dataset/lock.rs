//! The exclusive lock a writer holds on a dataset root, so that two processes never write one
//! dataset at once.
//!
//! The lock is an OS file lock ([`std::fs::File::try_lock`]) on [`LOCK_FILE`] inside the root.
//! The OS drops it with the process, so a killed writer (even by SIGKILL) never leaves a stale
//! lock: the file may stay behind, but the next writer takes its lock at once. The file holds
//! the holder's pid and command line, which a second writer quotes in its error.
//!
//! The holder removes the file when it lets go. A writer that opened the file just before it
//! was removed would lock a file no longer in the root; so a writer that got the lock checks
//! that the root's [`LOCK_FILE`] is still the file it locked, and tries again if not.

use std::fs;
use std::io::{Read as _, Seek as _, Write as _};
use std::path::{Path, PathBuf};

/// File name of the lock inside a dataset root.
pub const LOCK_FILE: &str = ".synth-lock";

/// How many times [`OutputLock::acquire`] reopens a lock file that was removed under it.
const MAX_ACQUIRE_ATTEMPTS: u32 = 16;

/// Why a dataset root could not be locked.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LockError {
    /// Another process holds the lock.
    #[error("{}: in use by {holder}; wait for it to finish or stop it", dir.display())]
    Busy {
        /// The dataset root.
        dir: PathBuf,
        /// Who holds it, as its lock file says (`pid 1234: synth generate ...`).
        holder: String,
    },
    /// The lock file could not be opened, locked or written.
    #[error("{}: cannot lock: {source}", path.display())]
    Io {
        /// The lock file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

/// An exclusive lock on a dataset root, held until dropped.
#[derive(Debug)]
pub struct OutputLock {
    file: fs::File,
    path: PathBuf,
}

impl OutputLock {
    /// Takes the lock of the existing directory `dir` without waiting; fails with
    /// [`LockError::Busy`] naming the holder when another process has it.
    pub fn acquire(dir: &Path) -> Result<Self, LockError> {
        let path = dir.join(LOCK_FILE);
        let io = |source| LockError::Io {
            path: path.clone(),
            source,
        };
        for _ in 0..MAX_ACQUIRE_ATTEMPTS {
            let mut file = fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(io)?;
            match file.try_lock() {
                Ok(()) => {}
                Err(fs::TryLockError::WouldBlock) => {
                    return Err(LockError::Busy {
                        dir: dir.to_owned(),
                        holder: holder_of(&mut file),
                    });
                }
                Err(fs::TryLockError::Error(source)) => return Err(io(source)),
            }
            if !still_in_place(&file, &path) {
                continue;
            }
            file.set_len(0).map_err(io)?;
            file.rewind().map_err(io)?;
            file.write_all(this_process().as_bytes()).map_err(io)?;
            file.flush().map_err(io)?;
            return Ok(Self { file, path });
        }
        Err(io(std::io::Error::other(
            "the lock file keeps being replaced",
        )))
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // Removed while still locked (see the module docs); the lock goes with the handle.
        let _ = fs::remove_file(&self.path);
        let _ = self.file.unlock();
    }
}

/// `pid N: COMMAND LINE`, what the holder writes into its lock file.
fn this_process() -> String {
    let command: Vec<String> = std::env::args_os()
        .map(|a| a.to_string_lossy().into_owned())
        .collect();
    format!("pid {}: {}\n", std::process::id(), command.join(" "))
}

/// The longest holder description quoted in an error.
const MAX_HOLDER_CHARS: usize = 300;

/// What the lock file says of its holder, one line, capped.
fn holder_of(file: &mut fs::File) -> String {
    let mut text = String::new();
    let _ = std::io::Read::by_ref(file)
        .take(MAX_HOLDER_CHARS as u64 * 4)
        .read_to_string(&mut text);
    let line: String = text
        .lines()
        .next()
        .unwrap_or("")
        .chars()
        .take(MAX_HOLDER_CHARS)
        .collect();
    if line.trim().is_empty() {
        "another synth process".to_owned()
    } else {
        line.trim().to_owned()
    }
}

/// Whether `path` still names the file `file` is open on.
#[cfg(unix)]
fn still_in_place(file: &fs::File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt as _;
    match (file.metadata(), fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// Whether `path` still names the file `file` is open on (Windows does not remove an open
/// file, so it always does).
#[cfg(not(unix))]
fn still_in_place(_file: &fs::File, path: &Path) -> bool {
    path.exists()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("synth-lock-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).expect("mkdir");
        dir
    }

    #[test]
    fn a_second_lock_fails_naming_the_holder_and_the_first_lets_go() {
        let dir = temp_dir("twice");
        let first = OutputLock::acquire(&dir).expect("first lock");
        let err = OutputLock::acquire(&dir).expect_err("second lock must fail");
        let LockError::Busy { holder, .. } = &err else {
            panic!("expected Busy, got {err}");
        };
        assert!(
            holder.starts_with(&format!("pid {}:", std::process::id())),
            "{holder}"
        );
        assert_eq!(err.to_string().lines().count(), 1, "{err}");
        drop(first);
        assert!(!dir.join(LOCK_FILE).exists(), "the holder removes its file");
        let again = OutputLock::acquire(&dir).expect("lock after release");
        drop(again);
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_left_over_lock_file_does_not_block() {
        let dir = temp_dir("stale");
        fs::write(dir.join(LOCK_FILE), "pid 1: synth generate (killed)\n").expect("write");
        let lock = OutputLock::acquire(&dir).expect("a file without a lock is no lock");
        let text = fs::read_to_string(lock.path()).expect("read");
        assert!(text.starts_with(&format!("pid {}:", std::process::id())));
        drop(lock);
        let _ = fs::remove_dir_all(&dir);
    }
}
