//! Reading and atomically writing the annotation file (`<SEQ>/annotation.json` by default).

use std::path::{Path, PathBuf};

use crate::model::annotation::Annotation;

/// The annotation file's default name in a sequence folder.
pub const ANNOTATION_FILE: &str = "annotation.json";

/// The annotation file is unusable.
#[derive(Debug, thiserror::Error)]
pub enum AnnotationError {
    /// Unreadable or unwritable.
    #[error(transparent)]
    File(#[from] crate::io::FileError),
    /// Not JSON of the documented shape.
    #[error("{}, line {line}, column {column}: {message}", path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What the parser said.
        message: String,
    },
    /// Well-formed but inconsistent.
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Reads and validates an annotation file.
pub fn read_annotation(path: &Path) -> Result<Annotation, AnnotationError> {
    let text = crate::io::read_text(path)?;
    parse_annotation(path, &text)
}

/// Parses annotation text named `path`.
pub fn parse_annotation(path: &Path, text: &str) -> Result<Annotation, AnnotationError> {
    let annotation: Annotation =
        serde_json::from_str(text).map_err(|e| AnnotationError::Syntax {
            path: path.to_owned(),
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        })?;
    annotation
        .validate()
        .map_err(|problem| AnnotationError::Invalid {
            path: path.to_owned(),
            message: problem.to_string(),
        })?;
    Ok(annotation)
}

/// Writes an annotation atomically (temporary file, then rename): a crash leaves the old
/// file or the new one, never half of one.
pub fn write_annotation(path: &Path, annotation: &Annotation) -> Result<(), AnnotationError> {
    annotation
        .validate()
        .map_err(|problem| AnnotationError::Invalid {
            path: path.to_owned(),
            message: problem.to_string(),
        })?;
    let mut text =
        serde_json::to_string_pretty(annotation).map_err(|e| AnnotationError::Invalid {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
    text.push('\n');
    crate::io::write_atomically(path, text.as_bytes())?;
    Ok(())
}
