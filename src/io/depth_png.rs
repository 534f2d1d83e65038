//! Depth and colour image files: 16-bit PNG depth in sensor units, 8-bit colour PNG/JPEG.

use std::path::{Path, PathBuf};

use crate::model::{DepthImage, RgbImage};

/// A raw depth value that means "no measurement" besides 0 (7-Scenes, 3DMatch).
pub const INVALID_DEPTH_SATURATED: u16 = u16::MAX;

/// An image file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ImageFileError {
    /// Missing or unreadable file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The bytes are not a decodable image.
    #[error("{}: cannot decode image: {message}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        message: String,
    },
    /// The image could not be written (a full disk, a folder that is gone).
    #[error("{}: cannot write image: {message}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// What the encoder or the system said.
        message: String,
    },
    /// Decoded, but not what this kind of file must hold.
    #[error("{}: {message}", path.display())]
    Unexpected {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

fn decode(path: &Path) -> Result<image::DynamicImage, ImageFileError> {
    let bytes = std::fs::read(path).map_err(|source| ImageFileError::Io {
        path: path.to_owned(),
        source,
    })?;
    decode_bytes(path, &bytes)
}

/// Decodes image bytes (format guessed from the content), naming `path` in errors.
pub fn decode_bytes(path: &Path, bytes: &[u8]) -> Result<image::DynamicImage, ImageFileError> {
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| ImageFileError::Decode {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
    let mut reader = reader;
    reader.limits({
        let mut limits = image::Limits::default();
        // Depth cameras are far below this; the cap turns a lying header into an error
        // instead of a huge allocation.
        limits.max_image_width = Some(16_384);
        limits.max_image_height = Some(16_384);
        limits.max_alloc = Some(1 << 30);
        limits
    });
    reader.decode().map_err(|e| ImageFileError::Decode {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

/// Reads a 16-bit depth PNG and converts it to metres with `units_per_m` raw units per
/// metre (TUM: 5000, millimetre files: 1000). 0 and 65535 are "no measurement".
pub fn read_depth_png(path: &Path, units_per_m: f64) -> Result<DepthImage, ImageFileError> {
    let image = decode(path)?;
    let image::DynamicImage::ImageLuma16(gray) = image else {
        return Err(ImageFileError::Unexpected {
            path: path.to_owned(),
            message: format!(
                "a depth image must be a single-channel 16-bit PNG, this one is {:?}",
                image.color()
            ),
        });
    };
    Ok(depth_from_raw(
        gray.width(),
        gray.height(),
        gray.as_raw(),
        units_per_m,
    ))
}

/// Converts raw sensor units to a [`DepthImage`] in metres.
#[must_use]
pub fn depth_from_raw(width_px: u32, height_px: u32, raw: &[u16], units_per_m: f64) -> DepthImage {
    let metres_per_unit = (1.0 / units_per_m) as f32;
    DepthImage {
        width_px,
        height_px,
        depth_m: raw
            .iter()
            .map(|&d| {
                if d == 0 || d == INVALID_DEPTH_SATURATED {
                    0.0
                } else {
                    f32::from(d) * metres_per_unit
                }
            })
            .collect(),
    }
}

/// Writes raw depth units as a 16-bit grayscale PNG.
pub fn write_depth_png(
    path: &Path,
    width_px: u32,
    height_px: u32,
    raw: &[u16],
) -> Result<(), ImageFileError> {
    let buffer =
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width_px, height_px, raw.to_vec())
            .ok_or_else(|| ImageFileError::Unexpected {
                path: path.to_owned(),
                message: format!(
                    "{} depth values do not fill {width_px}×{height_px}",
                    raw.len()
                ),
            })?;
    buffer.save(path).map_err(|e| ImageFileError::Write {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

/// Reads a colour image (PNG or JPEG, any channel layout) as 8-bit RGB.
pub fn read_rgb(path: &Path) -> Result<RgbImage, ImageFileError> {
    let image = decode(path)?.into_rgb8();
    Ok(RgbImage {
        width_px: image.width(),
        height_px: image.height(),
        rgb: image.into_raw(),
    })
}

/// Writes 8-bit RGB as PNG or JPEG (by the extension).
pub fn write_rgb(path: &Path, image: &RgbImage) -> Result<(), ImageFileError> {
    let buffer = image::RgbImage::from_raw(image.width_px, image.height_px, image.rgb.clone())
        .ok_or_else(|| ImageFileError::Unexpected {
            path: path.to_owned(),
            message: "pixel buffer does not match the image size".to_owned(),
        })?;
    buffer.save(path).map_err(|e| ImageFileError::Write {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_write_that_fails_says_it_could_not_write_not_decode() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gone/0.png");
        let error = write_depth_png(&path, 2, 1, &[1, 2])
            .unwrap_err()
            .to_string();
        assert!(error.contains("gone/0.png: cannot write image"), "{error}");
    }
}
