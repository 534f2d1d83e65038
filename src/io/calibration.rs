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
    parse_calibration(&text, width_px, height_px).map_err(|message| MatrixFileError::Invalid {
        path: path.to_owned(),
        message,
    })
}

/// Parses calibration text; see [`read_calibration`].
pub fn parse_calibration(text: &str, width_px: u32, height_px: u32) -> Result<Intrinsics, String> {
    let rows = text_table::rows(text);
    let row = rows.first().ok_or("empty file: expected `fx fy cx cy`")?;
    let values = text_table::parse_floats(row).map_err(|m| format!("line {}: {m}", row.line))?;
    let (width_px, height_px) = match values.len() {
        4 => (width_px, height_px),
        6 if values[4] >= 1.0 && values[5] >= 1.0 && values[4] < 1e5 && values[5] < 1e5 => {
            (values[4] as u32, values[5] as u32)
        }
        n => {
            return Err(format!(
                "line {}: expected `fx fy cx cy` (4 numbers, optionally followed by width height), found {n}",
                row.line
            ));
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
        .map_err(|m| format!("line {}: {m}", row.line))?;
    Ok(intrinsics)
}

/// Formats intrinsics as an ElasticFusion calibration file.
#[must_use]
pub fn format_calibration(intrinsics: &Intrinsics) -> String {
    format!(
        "{} {} {} {}\n",
        intrinsics.fx_px, intrinsics.fy_px, intrinsics.cx_px, intrinsics.cy_px
    )
}
