//! Reading a predictions or solutions file: JSON Lines, one [`ImagePrediction`] per non-empty
//! line. A line that is not a record is reported with its line number and the reason (quotes of
//! its content capped), and reading goes on; a file that cannot be read at all is an error.

use std::fs;
use std::io::{BufRead as _, BufReader};
use std::path::{Path, PathBuf};

use super::schema::ImagePrediction;
use crate::message;

/// Why a predictions file cannot be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PredictionsFileError {
    /// The file cannot be opened.
    #[error("cannot open predictions {}", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// The system's reason.
        #[source]
        source: std::io::Error,
    },
    /// A line cannot be read (an I/O error or invalid UTF-8).
    #[error("cannot read {}:{line}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The 1-based line number.
        line: usize,
        /// The system's reason.
        #[source]
        source: std::io::Error,
    },
}

/// A line that is not a prediction record.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{reason}{hint}")]
pub struct UnreadableLine {
    /// The parser's reason, quotes of the line capped at [`message::MAX_QUOTE_CHARS`].
    pub reason: String,
    /// A hint for a common cause, or empty.
    pub hint: &'static str,
}

/// One non-empty line of a predictions file.
#[derive(Clone, Debug, PartialEq)]
pub struct PredictionLine {
    /// The 1-based line number.
    pub line: usize,
    /// The record, or why the line is not one.
    pub record: Result<ImagePrediction, UnreadableLine>,
}

/// Parses one line of a predictions file.
pub fn parse_line(text: &str) -> Result<ImagePrediction, UnreadableLine> {
    serde_json::from_str(text).map_err(|e| UnreadableLine {
        reason: message::quote(&e.to_string()).into_owned(),
        hint: json_hint(text),
    })
}

/// The non-empty lines of a predictions file, in order.
pub fn read_predictions(
    path: &Path,
) -> Result<impl Iterator<Item = Result<PredictionLine, PredictionsFileError>>, PredictionsFileError>
{
    let file = fs::File::open(path).map_err(|source| PredictionsFileError::Open {
        path: path.to_owned(),
        source,
    })?;
    let path = path.to_owned();
    Ok(BufReader::new(file)
        .lines()
        .enumerate()
        .filter_map(move |(index, text)| {
            let line = index + 1;
            match text {
                Ok(text) if text.trim().is_empty() => None,
                Ok(text) => Some(Ok(PredictionLine {
                    line,
                    record: parse_line(&text),
                })),
                Err(source) => Some(Err(PredictionsFileError::Read {
                    path: path.clone(),
                    line,
                    source,
                })),
            }
        }))
}

/// A hint for a common cause of unparsable lines: Python's `json.dumps` writes NaN and Infinity,
/// which JSON does not have.
fn json_hint(line: &str) -> &'static str {
    if line.contains("NaN") || line.contains("Infinity") {
        " (NaN and Infinity are not JSON numbers; write null or drop the item)"
    } else {
        ""
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_huge_string_is_not_quoted_in_full() {
        let line = format!(
            r#"{{"image_id": "{}", "width": 1, "height": 1}}"#,
            "A".repeat(100_000)
        );
        let err = parse_line(&line).expect_err("image_id is a string");
        assert!(
            err.reason.len() < 2 * message::MAX_QUOTE_CHARS,
            "{}",
            err.reason
        );
        assert!(
            err.reason.starts_with("invalid type: string"),
            "{}",
            err.reason
        );
        assert!(err.reason.contains(" at line 1 column "), "{}", err.reason);
    }

    #[test]
    fn nan_gets_a_hint() {
        let err = parse_line(r#"{"image_id": 0, "width": 1, "height": 1, "f_px": NaN}"#)
            .expect_err("NaN is not JSON");
        assert!(err.to_string().contains("not JSON numbers"), "{err}");
    }
}
