//! Decoded frames: depth in metres and 8-bit RGB.

/// A depth image in metres, row-major; 0 means no measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// Width in pixels.
    pub width_px: u32,
    /// Height in pixels.
    pub height_px: u32,
    /// Depth along the camera's z axis, metres, `width_px * height_px` values; 0 = invalid.
    pub depth_m: Vec<f32>,
}

impl DepthImage {
    /// Depth at a pixel, or `None` outside the image or where there is no measurement.
    #[must_use]
    pub fn at(&self, u: u32, v: u32) -> Option<f32> {
        if u >= self.width_px || v >= self.height_px {
            return None;
        }
        let depth = self.depth_m[(v as usize) * (self.width_px as usize) + u as usize];
        (depth > 0.0).then_some(depth)
    }

    /// Median of the valid depths, metres; `None` when no pixel has a measurement.
    #[must_use]
    pub fn median_valid_depth_m(&self) -> Option<f32> {
        let mut valid: Vec<f32> = self.depth_m.iter().copied().filter(|d| *d > 0.0).collect();
        if valid.is_empty() {
            return None;
        }
        let middle = valid.len() / 2;
        let (_, median, _) = valid.select_nth_unstable_by(middle, f32::total_cmp);
        Some(*median)
    }

    /// Fraction of pixels with a measurement.
    #[must_use]
    pub fn valid_fraction(&self) -> f64 {
        if self.depth_m.is_empty() {
            return 0.0;
        }
        self.depth_m.iter().filter(|d| **d > 0.0).count() as f64 / self.depth_m.len() as f64
    }
}

/// An 8-bit RGB image, row-major, 3 bytes per pixel in R, G, B order.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width_px: u32,
    /// Height in pixels.
    pub height_px: u32,
    /// `3 * width_px * height_px` bytes.
    pub rgb: Vec<u8>,
}
