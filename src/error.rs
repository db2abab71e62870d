//! Error type shared by the library and the command-line program.
//!
//! Every error a user can cause (a bad file, a bad field, a bad option) is an
//! [`Error::Input`] or an [`Error::Io`]: the CLI prints it on one line and exits
//! with status 2. A run stopped by SIGINT or SIGTERM is an [`Error::Interrupted`]
//! (status 130 or 143). Everything else is a failure of the machine (a lost GPU
//! device, for example) and exits with status 1.

use std::path::{Path, PathBuf};

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What went wrong, with enough context for a one-line message.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad user input: `where` names the file (and line, column or field), `what` says what is wrong.
    #[error("{place}: {what}")]
    Input {
        /// File, and line/column or field, the problem was found in.
        place: String,
        /// What is wrong with it.
        what: String,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: std::io::Error,
    },
    /// A GPU was asked for but cannot be used as asked (no adapter, a missing feature).
    #[error("{0}")]
    GpuUnavailable(String),
    /// The GPU failed during a run (device lost, out of memory, validation error).
    #[error("GPU failure: {0}")]
    Gpu(String),
    /// A numerical failure that is not the user's input (should not happen; reported, not panicked).
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// The run was asked to stop by a signal ([`crate::cancel`]): the work in flight was dropped.
    #[error("interrupted by {}: the work in flight was dropped", crate::cancel::signal_name(*signal))]
    Interrupted {
        /// The signal's number (2 = SIGINT, 15 = SIGTERM).
        signal: i32,
    },
}

impl Error {
    /// A bad-input error found in `place` (a file, `file: field`, `file:line:col`, or an option name).
    ///
    /// Both parts are made one line ([`one_line`]): a message that quotes the input (a CSV
    /// field holding line breaks) or a parser's own report (a multi-line syntax error) still
    /// prints as the single line the CLI promises.
    pub fn input(place: impl Into<String>, what: impl Into<String>) -> Self {
        Error::Input {
            place: one_line(place.into()),
            what: one_line(what.into()),
        }
    }

    /// A bad-input error in field `field` of file `file`.
    pub fn field(file: &Path, field: &str, what: impl Into<String>) -> Self {
        Error::input(format!("{}: {field}", file.display()), what)
    }

    /// An I/O error on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// The process exit status this error maps to: 2 for anything the user can fix,
    /// 128 + the signal's number for an interrupted run (130 for SIGINT, 143 for SIGTERM, as
    /// a shell reports a process the signal killed), 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input { .. } | Error::Io { .. } | Error::GpuUnavailable(_) => 2,
            Error::Gpu(_) | Error::Numerical(_) => 1,
            Error::Interrupted { signal } => 128 + signal,
        }
    }
}

/// `s` on one line: unchanged if it has no line break or other control character; else its
/// lines, trimmed and without the empty ones, joined by a space, and any other control
/// character written as an escape (`\u{1}`).
pub fn one_line(s: String) -> String {
    if !s.chars().any(char::is_control) {
        return s;
    }
    let joined = s
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ");
    joined
        .chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_input_error_is_one_line_whatever_it_quotes() {
        let e = Error::input(
            "f.csv:3:3",
            "`\".0,0\n0.03,0.B\r\n\n0.04` is not a number: \u{1}x\ty",
        );
        assert_eq!(
            e.to_string(),
            "f.csv:3:3: `\".0,0 0.03,0.B 0.04` is not a number: \\u{1}x\\ty"
        );
        // Already one line: unchanged.
        let e = Error::input("a.toml: dt", "must be positive, got -1");
        assert_eq!(e.to_string(), "a.toml: dt: must be positive, got -1");
    }
}
