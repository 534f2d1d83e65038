//! ElasticFusion's `-cal` calibration file: first line `fx fy cx cy` (some tools append
//! `width height`).

use std::path::Path;

use crate::io::pose_matrix::MatrixFileError;
use crate::io::text_table;
use crate::model::Intrinsics;

/// Reads a calibration file. The image size comes from the file when it has six numbers,
/// otherwise from `width_px`, `height_px` (the images).
pub fn read_calibration(
    path: &Path,
    width_px: u32,
    height_px: u32,
) -> Result<Intrinsics, MatrixFileError> {
    let text = crate::io::read_text(path)?;
    parse_calibration(&text, width_px, height_px).map_err(|problem| MatrixFileError::Invalid {
        path: path.to_owned(),
        message: problem.to_string(),
    })
}

/// Parses calibration text; see [`read_calibration`].
pub fn parse_calibration(
    text: &str,
    width_px: u32,
    height_px: u32,
) -> Result<Intrinsics, CalibrationProblem> {
    let rows = text_table::rows(text);
    let row = rows.first().ok_or(CalibrationProblem::Empty)?;
    let values =
        text_table::parse_floats(row).map_err(|source| CalibrationProblem::NotANumber {
            line: row.line,
            source,
        })?;
    let (width_px, height_px) = match values.len() {
        4 => (width_px, height_px),
        6 if values[4] >= 1.0 && values[5] >= 1.0 && values[4] < 1e5 && values[5] < 1e5 => {
            (values[4] as u32, values[5] as u32)
        }
        found => {
            return Err(CalibrationProblem::ValueCount {
                line: row.line,
                found,
            });
        }
    };
    let intrinsics = Intrinsics {
        fx_px: values[0],
        fy_px: values[1],
        cx_px: values[2],
        cy_px: values[3],
        width_px,
        height_px,
    };
    intrinsics
        .validate()
        .map_err(|source| CalibrationProblem::Camera {
            line: row.line,
            source,
        })?;
    Ok(intrinsics)
}

/// Why text is not a calibration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationProblem {
    /// No line with values.
    #[error("empty file: expected `fx fy cx cy`")]
    Empty,
    /// A field is not a number.
    #[error("line {line}: {source}")]
    NotANumber {
        /// The line.
        line: usize,
        /// The field.
        source: text_table::NotANumber,
    },
    /// Not 4 (or 6, with a plausible size) numbers.
    #[error(
        "line {line}: expected `fx fy cx cy` (4 numbers, optionally followed by width height), found {found}"
    )]
    ValueCount {
        /// The line.
        line: usize,
        /// Numbers found.
        found: usize,
    },
    /// The numbers describe no usable camera.
    #[error("line {line}: {source}")]
    Camera {
        /// The line.
        line: usize,
        /// What is wrong with the camera.
        source: crate::model::camera::CameraError,
    },
}

/// Formats intrinsics as an ElasticFusion calibration file.
#[must_use]
pub fn format_calibration(intrinsics: &Intrinsics) -> String {
    format!(
        "{} {} {} {}\n",
        intrinsics.fx_px, intrinsics.fy_px, intrinsics.cx_px, intrinsics.cy_px
    )
}
