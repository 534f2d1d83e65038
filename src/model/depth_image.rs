//! Decoded frames: depth in metres and 8-bit RGB.

use glam::{DVec2, DVec3};

use crate::model::Intrinsics;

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

    /// The measured point at pixel (u, v), camera frame, with its unit normal facing the
    /// camera: the cross product of the horizontal and vertical differences between the
    /// nearest valid neighbours on each side (within 3 pixels, and within 3 cm of depth per
    /// pixel of distance, so that jumps to the background do not count). `None` without
    /// a measurement or where no normal follows.
    #[must_use]
    pub fn oriented_point(
        &self,
        intrinsics: &Intrinsics,
        u: i64,
        v: i64,
    ) -> Option<(DVec3, DVec3)> {
        let point = |u: i64, v: i64| -> Option<DVec3> {
            let (uu, vv) = (u32::try_from(u).ok()?, u32::try_from(v).ok()?);
            let d = self.at(uu, vv)?;
            Some(intrinsics.unproject(DVec2::new(u as f64, v as f64), f64::from(d)))
        };
        let centre = point(u, v)?;
        let neighbour = |du: i64, dv: i64| {
            (1..=3)
                .find_map(|k| {
                    point(u + k * du, v + k * dv)
                        .filter(|p| (p.z - centre.z).abs() < 0.03 * k as f64)
                })
                .unwrap_or(centre)
        };
        let (right, left) = (neighbour(1, 0), neighbour(-1, 0));
        let (down, up) = (neighbour(0, 1), neighbour(0, -1));
        let normal = (right - left).cross(down - up).normalize_or_zero();
        if normal == DVec3::ZERO {
            return None;
        }
        let facing = if normal.dot(centre) > 0.0 {
            -normal
        } else {
            normal
        };
        Some((centre, facing))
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
