//! How synth words a problem for people: an error and its causes as one line, and quotes of
//! user input capped so that a huge field in a file never floods a terminal or a report.
//!
//! Library errors embed their cause's text in their own message *and* return it as
//! `source()` (thiserror does both for a field named `source`); printing every element of the
//! chain would then say each reason twice. [`one_line`] prints the chain once, skipping a cause
//! whose text the message before it already contains.

use std::borrow::Cow;
use std::error::Error;

/// The most characters of user input an error message quotes.
pub const MAX_QUOTE_CHARS: usize = 200;

/// The most characters one element of an error chain keeps in [`one_line`]: a backstop for
/// messages that quote input without capping it themselves.
pub const MAX_MESSAGE_CHARS: usize = 1000;

/// `text` if it has at most `max_chars` characters; otherwise its start and end with the number
/// of characters left out between them.
pub fn capped(text: &str, max_chars: usize) -> Cow<'_, str> {
    let count = text.chars().count();
    if count <= max_chars {
        return Cow::Borrowed(text);
    }
    let head = max_chars / 2;
    let tail = max_chars - head;
    let start: String = text.chars().take(head).collect();
    let end: String = text.chars().skip(count - tail).collect();
    Cow::Owned(format!(
        "{start}[... {} characters ...]{end}",
        count - head - tail
    ))
}

/// User input quoted in a message, capped at [`MAX_QUOTE_CHARS`].
pub fn quote(text: &str) -> Cow<'_, str> {
    capped(text, MAX_QUOTE_CHARS)
}

/// An error and its causes as one line, `outer: cause: cause`, each reason once and each element
/// capped at [`MAX_MESSAGE_CHARS`].
pub fn one_line(error: &(dyn Error + 'static)) -> String {
    let mut line = String::new();
    let mut previous = String::new();
    let mut current: Option<&(dyn Error + 'static)> = Some(error);
    while let Some(e) = current {
        let text = capped(&e.to_string(), MAX_MESSAGE_CHARS).into_owned();
        if !(text.is_empty() || previous.contains(&text)) {
            if !line.is_empty() {
                line.push_str(": ");
            }
            line.push_str(&text);
            previous = text;
        }
        current = e.source();
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read {path}: {source}")]
    struct Embedding {
        path: &'static str,
        source: std::io::Error,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("cannot load the scene")]
    struct Wrapping {
        #[source]
        source: Embedding,
    }

    #[test]
    fn each_reason_is_said_once() {
        let inner = || Embedding {
            path: "a.toml",
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        };
        assert_eq!(one_line(&inner()), "cannot read a.toml: no such file");
        assert_eq!(
            one_line(&Wrapping { source: inner() }),
            "cannot load the scene: cannot read a.toml: no such file"
        );
        // anyhow contexts are chain elements too.
        let wrapped = anyhow::Error::new(inner()).context("cannot start");
        assert_eq!(
            one_line(wrapped.as_ref()),
            "cannot start: cannot read a.toml: no such file"
        );
    }

    #[test]
    fn long_quotes_keep_their_ends() {
        assert_eq!(capped("short", 10), "short");
        let long = format!("start{}end", "x".repeat(10_000));
        let c = quote(&long);
        assert!(c.chars().count() < MAX_QUOTE_CHARS + 40, "{c}");
        assert!(c.starts_with("startxx") && c.ends_with("xxend"));
        assert!(c.contains("[... 9808 characters ...]"), "{c}");
        // Multi-byte characters are counted, never split.
        let wide = "é".repeat(500);
        assert_eq!(
            capped(&wide, 100).chars().filter(|&ch| ch == 'é').count(),
            100
        );
    }
}
