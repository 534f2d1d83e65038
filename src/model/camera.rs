//! Pinhole camera intrinsics.
//!
//! Convention (FORMATS.md): camera frame x right, y down, z forward; pixel (u, v) has its
//! origin at the centre of the top-left pixel, so `u = fx·x/z + cx`, `v = fy·y/z + cy`.
//!
//! ```
//! use kpa::model::Intrinsics;
//! let k = Intrinsics { fx_px: 500.0, fy_px: 500.0, cx_px: 320.0, cy_px: 240.0, width_px: 640, height_px: 480 };
//! // A point straight ahead lands on the principal point; x to the right increases u.
//! assert_eq!(k.project(glam::DVec3::new(0.0, 0.0, 2.0)), Some(glam::DVec2::new(320.0, 240.0)));
//! assert!(k.project(glam::DVec3::new(0.1, 0.0, 1.0)).unwrap().x > 320.0);
//! // Behind the camera there is no pixel.
//! assert_eq!(k.project(glam::DVec3::new(0.0, 0.0, -1.0)), None);
//! ```

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics in pixels, with the image size they belong to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx_px: f64,
    /// Focal length along y, pixels.
    pub fy_px: f64,
    /// Principal point x, pixels (origin at the centre of the top-left pixel).
    pub cx_px: f64,
    /// Principal point y, pixels.
    pub cy_px: f64,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
}

impl Intrinsics {
    /// ElasticFusion's defaults (528, 528, 320, 240) at 640×480.
    pub const ELASTIC_FUSION_DEFAULT: Self = Self {
        fx_px: 528.0,
        fy_px: 528.0,
        cx_px: 320.0,
        cy_px: 240.0,
        width_px: 640,
        height_px: 480,
    };

    /// Projects a point in the camera frame to a pixel; `None` when it is not in front of
    /// the camera (z ≤ 0 or not finite). The pixel may lie outside the image.
    #[must_use]
    pub fn project(&self, point_in_camera: DVec3) -> Option<DVec2> {
        if point_in_camera.z <= 0.0 || !point_in_camera.is_finite() {
            return None;
        }
        Some(DVec2::new(
            self.fx_px * point_in_camera.x / point_in_camera.z + self.cx_px,
            self.fy_px * point_in_camera.y / point_in_camera.z + self.cy_px,
        ))
    }

    /// The point in the camera frame at pixel (u, v) and depth z (metres along the axis).
    #[must_use]
    pub fn unproject(&self, pixel: DVec2, depth_m: f64) -> DVec3 {
        DVec3::new(
            (pixel.x - self.cx_px) / self.fx_px * depth_m,
            (pixel.y - self.cy_px) / self.fy_px * depth_m,
            depth_m,
        )
    }

    /// The camera with one pixel per `step`×`step` block of this one's pixels, each
    /// centred on its block (pixel centres at integer coordinates): image position x
    /// becomes (x + ½)/step − ½. The image keeps its whole blocks.
    #[must_use]
    pub fn coarser(&self, step: u32) -> Self {
        let s = f64::from(step.max(1));
        Self {
            fx_px: self.fx_px / s,
            fy_px: self.fy_px / s,
            cx_px: (self.cx_px + 0.5) / s - 0.5,
            cy_px: (self.cy_px + 0.5) / s - 0.5,
            width_px: self.width_px / step.max(1),
            height_px: self.height_px / step.max(1),
        }
    }

    /// Whether a pixel position lies on the image (within half a pixel of the outer pixel
    /// centres).
    #[must_use]
    pub fn contains(&self, pixel: DVec2) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x < f64::from(self.width_px) - 0.5
            && pixel.y < f64::from(self.height_px) - 0.5
    }

    /// Checks that the numbers describe a usable camera; says what is wrong otherwise.
    pub fn validate(&self) -> Result<(), CameraError> {
        let values = [self.fx_px, self.fy_px, self.cx_px, self.cy_px];
        if values.iter().any(|v| !v.is_finite()) {
            return Err(CameraError::NotFinite(values));
        }
        if self.fx_px <= 0.0 || self.fy_px <= 0.0 {
            return Err(CameraError::FocalLengthNotPositive {
                fx_px: self.fx_px,
                fy_px: self.fy_px,
            });
        }
        check_image_size(self.width_px, self.height_px)?;
        Ok(())
    }
}

/// What makes a camera unusable.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// A focal length or the principal point is NaN or infinite.
    #[error("intrinsics are not finite: {0:?}")]
    NotFinite([f64; 4]),
    /// A focal length is zero or negative.
    #[error("focal lengths must be positive (fx {fx_px}, fy {fy_px})")]
    FocalLengthNotPositive {
        /// Horizontal focal length, pixels.
        fx_px: f64,
        /// Vertical focal length, pixels.
        fy_px: f64,
    },
    /// The image has no pixels.
    #[error("image size {width_px}×{height_px} is empty")]
    EmptyImage {
        /// Width, pixels.
        width_px: u32,
        /// Height, pixels.
        height_px: u32,
    },
    /// The image is larger than kpa holds.
    #[error(
        "image size {width_px}×{height_px} is beyond kpa's limit of {MAX_IMAGE_SIDE_PX} px a side"
    )]
    ImageTooLarge {
        /// Width, pixels.
        width_px: u32,
        /// Height, pixels.
        height_px: u32,
    },
}

/// The largest image side kpa reads or writes, pixels (beyond any depth camera's).
pub const MAX_IMAGE_SIDE_PX: u32 = 16_384;

/// Whether an image of `width_px` × `height_px` is one kpa can hold: neither side zero
/// nor above [`MAX_IMAGE_SIDE_PX`].
pub fn check_image_size(width_px: u32, height_px: u32) -> Result<(), CameraError> {
    if width_px == 0 || height_px == 0 {
        return Err(CameraError::EmptyImage {
            width_px,
            height_px,
        });
    }
    if width_px > MAX_IMAGE_SIDE_PX || height_px > MAX_IMAGE_SIDE_PX {
        return Err(CameraError::ImageTooLarge {
            width_px,
            height_px,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_coarser_camera_sees_each_point_in_the_block_of_its_pixel() {
        let fine = Intrinsics::ELASTIC_FUSION_DEFAULT;
        let coarse = fine.coarser(2);
        assert_eq!((coarse.width_px, coarse.height_px), (320, 240));
        let point = DVec3::new(0.13, -0.07, 0.9);
        let (x, c) = (
            fine.project(point).unwrap_or_default(),
            coarse.project(point).unwrap_or_default(),
        );
        assert!((c - ((x + 0.5) / 2.0 - 0.5)).length() < 1e-12);
        // Fine pixels 4 and 5 make coarse pixel 2, centred between them.
        let centre = coarse.unproject(DVec2::new(2.0, 2.0), 1.0);
        let between = fine.unproject(DVec2::new(4.5, 4.5), 1.0);
        assert!((centre - between).length() < 1e-12);
    }
}
