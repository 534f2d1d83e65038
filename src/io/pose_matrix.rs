//! Text matrices: 4×4 `world_from_camera` pose files (7-Scenes / 3DMatch
//! `frame-XXXXXX.pose.txt`) and 3×3 intrinsics matrices (`camera-intrinsics.txt`,
//! `intrinsics.K.txt`).

use std::fmt::Write as _;
use std::path::Path;

use glam::DAffine3;

use crate::io::text_table;
use crate::model::{Intrinsics, pose_from_matrix_rows};

/// A matrix file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum MatrixFileError {
    /// The file could not be read.
    #[error(transparent)]
    File(#[from] crate::io::FileError),
    /// The text is not a matrix of the expected shape, or its values are not usable.
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong (with the line where it applies).
        message: String,
    },
}

fn read_matrix<const N: usize>(path: &Path) -> Result<[[f64; N]; N], MatrixFileError> {
    let text = crate::io::read_text(path)?;
    parse_matrix::<N>(&text).map_err(|problem| MatrixFileError::Invalid {
        path: path.to_owned(),
        message: problem.to_string(),
    })
}

/// Parses an N×N matrix written as N rows of N numbers (extra blank or comment lines allowed).
pub fn parse_matrix<const N: usize>(text: &str) -> Result<[[f64; N]; N], MatrixProblem> {
    let rows = text_table::rows(text);
    if rows.len() != N {
        return Err(MatrixProblem::RowCount {
            expected: N,
            found: rows.len(),
        });
    }
    let mut matrix = [[0.0; N]; N];
    for (r, row) in rows.iter().enumerate() {
        let values = text_table::parse_floats(row).map_err(|source| MatrixProblem::NotANumber {
            line: row.line,
            source,
        })?;
        if values.len() != N {
            return Err(MatrixProblem::RowLength {
                line: row.line,
                expected: N,
                found: values.len(),
            });
        }
        matrix[r].copy_from_slice(&values);
    }
    Ok(matrix)
}

/// Why text is not an N×N matrix.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MatrixProblem {
    /// Not N non-empty rows.
    #[error("expected {expected} rows of {expected} numbers, found {found} non-empty rows")]
    RowCount {
        /// N.
        expected: usize,
        /// Rows found.
        found: usize,
    },
    /// A field is not a number.
    #[error("line {line}: {source}")]
    NotANumber {
        /// The line.
        line: usize,
        /// The field.
        source: text_table::NotANumber,
    },
    /// A row has not N numbers.
    #[error("line {line}: expected {expected} numbers, found {found}")]
    RowLength {
        /// The line.
        line: usize,
        /// N.
        expected: usize,
        /// Numbers found.
        found: usize,
    },
}

/// Reads a row-major 4×4 `world_from_camera` pose file and checks it is rigid.
pub fn read_pose_matrix(path: &Path) -> Result<DAffine3, MatrixFileError> {
    let rows = read_matrix::<4>(path)?;
    pose_from_matrix_rows(rows).map_err(|e| MatrixFileError::Invalid {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

/// Formats a pose as a row-major 4×4 matrix file.
#[must_use]
pub fn format_pose_matrix(pose: &DAffine3) -> String {
    let m = glam::DMat4::from(*pose);
    let mut text = String::new();
    for r in 0..4 {
        let row = m.row(r);
        let _ = writeln!(
            text,
            "{:.9e} {:.9e} {:.9e} {:.9e}",
            row.x, row.y, row.z, row.w
        );
    }
    text
}

/// Reads a 3×3 intrinsics matrix `[fx s cx; 0 fy cy; 0 0 1]`. The image size is not in the
/// file: it is set from `width_px`, `height_px`. Returns a warning text when the skew is not
/// zero (it is ignored).
pub fn read_intrinsics_matrix(
    path: &Path,
    width_px: u32,
    height_px: u32,
) -> Result<(Intrinsics, Option<String>), MatrixFileError> {
    let k = read_matrix::<3>(path)?;
    let invalid = |message: String| MatrixFileError::Invalid {
        path: path.to_owned(),
        message,
    };
    if k[1][0] != 0.0 || k[2][0] != 0.0 || k[2][1] != 0.0 || (k[2][2] - 1.0).abs() > 1e-9 {
        return Err(invalid(format!(
            "not an intrinsics matrix: expected rows 2 and 3 to be [0 fy cy] and [0 0 1], found {:?} and {:?}",
            k[1], k[2]
        )));
    }
    let intrinsics = Intrinsics {
        fx_px: k[0][0],
        fy_px: k[1][1],
        cx_px: k[0][2],
        cy_px: k[1][2],
        width_px,
        height_px,
    };
    intrinsics.validate().map_err(|e| invalid(e.to_string()))?;
    let warning = (k[0][1] != 0.0).then(|| format!("skew {} ignored", k[0][1]));
    Ok((intrinsics, warning))
}
