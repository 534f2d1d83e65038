//! Problems found while loading input: each names the file and the place in it.

use std::fmt;
use std::path::PathBuf;

use serde::Serialize;

/// How bad a problem is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    /// Something was assumed or left out; the rest is usable.
    Warning,
    /// Part of the input is unusable (a frame, a pose, the reconstruction).
    Error,
}

/// Where in a file a problem is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Location {
    /// 1-based line of a text file.
    Line(usize),
    /// Byte offset from the start of a binary file.
    ByteOffset(u64),
    /// 0-based frame of the sequence.
    Frame(usize),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Line(line) => write!(f, "line {line}"),
            Self::ByteOffset(offset) => write!(f, "byte offset {offset}"),
            Self::Frame(frame) => write!(f, "frame {frame}"),
        }
    }
}

/// One problem in the input.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Problem {
    /// Warning or error.
    pub severity: Severity,
    /// The file it is in, if it concerns one file.
    pub file: Option<PathBuf>,
    /// The place in that file.
    pub location: Option<Location>,
    /// What is wrong, in words.
    pub message: String,
}

impl Problem {
    /// A warning about a file (or the sequence, with `file = None`).
    #[must_use]
    pub fn warning(
        file: Option<PathBuf>,
        location: Option<Location>,
        message: impl Into<String>,
    ) -> Self {
        Self {
            severity: Severity::Warning,
            file,
            location,
            message: message.into(),
        }
    }

    /// An error about a file.
    #[must_use]
    pub fn error(
        file: Option<PathBuf>,
        location: Option<Location>,
        message: impl Into<String>,
    ) -> Self {
        Self {
            severity: Severity::Error,
            file,
            location,
            message: message.into(),
        }
    }
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let severity = match self.severity {
            Severity::Warning => "warning",
            Severity::Error => "error",
        };
        write!(f, "{severity}: ")?;
        if let Some(file) = &self.file {
            write!(f, "{}", file.display())?;
            if let Some(location) = &self.location {
                write!(f, ", {location}")?;
            }
            write!(f, ": ")?;
        } else if let Some(location) = &self.location {
            write!(f, "{location}: ")?;
        }
        write!(f, "{}", self.message)
    }
}
