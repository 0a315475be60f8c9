//! Writing dataset files so that a reader never sees a half-written one.

use std::fs;
use std::io::Write as _;
use std::path::Path;

use super::DatasetError;

/// Suffix of the temporary file a write goes to before it is renamed into place.
pub const TEMP_SUFFIX: &str = ".partial";

/// Writes `bytes` to `path` atomically: into `path.partial` first, then renamed over `path`.
/// On failure the temporary file is removed and `path` is untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    let mut temp = path.as_os_str().to_owned();
    temp.push(TEMP_SUFFIX);
    let temp = Path::new(&temp);
    let result = (|| {
        let mut file = fs::File::create(temp)?;
        file.write_all(bytes)?;
        file.flush()?;
        fs::rename(temp, path)
    })();
    result.map_err(|source| {
        let _ = fs::remove_file(temp);
        DatasetError::Io {
            path: path.to_owned(),
            source,
        }
    })
}
