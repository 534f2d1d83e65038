//! Turning a rendered view into a picture a person can read: its colours (grey where the
//! reconstruction has none) lit by a light at the camera, and depth as a colour ramp.

use glam::Vec3;
use rayon::prelude::*;

use crate::geometry::render::{NO_FACE, RenderedView};
use crate::model::{Reconstruction, ReconstructionKind};

/// Background of pixels that see nothing.
pub const BACKGROUND_RGB: [u8; 3] = [32, 34, 38];

/// Grey of surfaces without colours.
const UNCOLOURED_RGB: [u8; 3] = [200, 200, 200];

/// The view as RGB pixels: each surface's colour times `0.3 + 0.7·|n·z|`, the cosine
/// between its normal and the viewing direction (both sides lit: reconstructions have
/// walls seen from behind). Needs the view rendered with normals.
#[must_use]
pub fn shaded_rgb(view: &RenderedView) -> Vec<[u8; 3]> {
    let normals = view.normals.as_deref();
    (0..view.depth_m.len())
        .map(|i| {
            if view.face_ids[i] == NO_FACE {
                return BACKGROUND_RGB;
            }
            let cosine = normals.map_or(1.0, |n| n[i].dot(Vec3::Z).abs());
            let light = 0.3 + 0.7 * cosine;
            let base = view.colors.as_ref().map_or(UNCOLOURED_RGB, |c| c[i]);
            base.map(|v| (f32::from(v) * light).round().clamp(0.0, 255.0) as u8)
        })
        .collect()
}

/// One colour per face (the mean of a triangle's vertex colours; a surfel's own), so a
/// view can be shaded flat with one lookup per pixel. `None` without colours.
#[must_use]
pub fn face_colors(reconstruction: &Reconstruction) -> Option<Vec<[u8; 3]>> {
    let colors = reconstruction.colors_rgb.as_ref()?;
    Some(match reconstruction.kind {
        ReconstructionKind::Mesh => reconstruction
            .triangles
            .iter()
            .map(|t| {
                let sum = t.iter().fold([0u32; 3], |mut sum, &i| {
                    for (s, c) in sum.iter_mut().zip(colors[i as usize]) {
                        *s += u32::from(c);
                    }
                    sum
                });
                sum.map(|s| ((s + 1) / 3) as u8)
            })
            .collect(),
        ReconstructionKind::Surfels | ReconstructionKind::PointCloud => colors.clone(),
    })
}

/// Like [`shaded_rgb`] for a view rendered with depth and faces only: each face lit by
/// its own normal (`face_normals`, world frame) against the camera's viewing direction
/// `forward_world`, with its colour from [`face_colors`]. Faceted, but three times
/// cheaper than interpolating vertex normals and colours per pixel.
#[must_use]
pub fn flat_shaded_rgb(
    view: &RenderedView,
    face_normals: &[Vec3],
    face_colors: Option<&[[u8; 3]]>,
    forward_world: Vec3,
) -> Vec<[u8; 3]> {
    view.face_ids
        .par_iter()
        .with_min_len(4096)
        .map(|&face| {
            if face == NO_FACE {
                return BACKGROUND_RGB;
            }
            let cosine = face_normals[face as usize].dot(forward_world).abs();
            let light = 0.3 + 0.7 * cosine;
            let base = face_colors.map_or(UNCOLOURED_RGB, |c| c[face as usize]);
            base.map(|v| (f32::from(v) * light).round().clamp(0.0, 255.0) as u8)
        })
        .collect()
}

/// Depth as colours from near (warm) to far (cool) over `near_m..far_m`; black where
/// there is no depth.
#[must_use]
pub fn depth_rgb(depth_m: &[f32], near_m: f32, far_m: f32) -> Vec<[u8; 3]> {
    let span = (far_m - near_m).max(1e-6);
    depth_m
        .iter()
        .map(|&d| {
            if d <= 0.0 {
                return [0, 0, 0];
            }
            ramp(((d - near_m) / span).clamp(0.0, 1.0))
        })
        .collect()
}

/// A perceptually ordered ramp: yellow, orange, red, purple, blue as `t` goes 0 → 1.
fn ramp(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [253.0, 231.0, 37.0],
        [245.0, 135.0, 48.0],
        [204.0, 71.0, 120.0],
        [126.0, 3.0, 168.0],
        [13.0, 8.0, 135.0],
    ];
    let x = t * (STOPS.len() - 1) as f32;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f32;
    let mut rgb = [0u8; 3];
    for (c, value) in rgb.iter_mut().enumerate() {
        *value = (STOPS[i][c] * (1.0 - f) + STOPS[i + 1][c] * f).round() as u8;
    }
    rgb
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::render::PixelWindow;

    #[test]
    fn facing_surfaces_keep_their_colour_and_grazing_ones_darken() {
        let view = RenderedView {
            window: PixelWindow {
                u0: 0,
                v0: 0,
                width: 3,
                height: 1,
            },
            depth_m: vec![1.0, 1.0, 0.0],
            face_ids: vec![0, 1, NO_FACE],
            normals: Some(vec![Vec3::NEG_Z, Vec3::X, Vec3::ZERO]),
            colors: Some(vec![[100, 200, 50], [100, 200, 50], [0; 3]]),
        };
        let rgb = shaded_rgb(&view);
        assert_eq!(rgb[0], [100, 200, 50]);
        assert_eq!(rgb[1], [30, 60, 15]);
        assert_eq!(rgb[2], BACKGROUND_RGB);
    }

    #[test]
    fn flat_shading_lights_each_face_by_its_normal() {
        let view = RenderedView {
            window: PixelWindow {
                u0: 0,
                v0: 0,
                width: 3,
                height: 1,
            },
            depth_m: vec![1.0, 1.0, 0.0],
            face_ids: vec![0, 1, NO_FACE],
            normals: None,
            colors: None,
        };
        let normals = [Vec3::NEG_Z, Vec3::X];
        let colors = [[100, 200, 50], [100, 200, 50]];
        let rgb = flat_shaded_rgb(&view, &normals, Some(&colors), Vec3::Z);
        assert_eq!(rgb, vec![[100, 200, 50], [30, 60, 15], BACKGROUND_RGB]);
    }

    #[test]
    fn depth_ramp_runs_from_yellow_to_blue() {
        let rgb = depth_rgb(&[0.5, 2.0, 0.0, 9.0], 0.5, 2.0);
        assert_eq!(rgb[0], [253, 231, 37]);
        assert_eq!(rgb[1], [13, 8, 135]);
        assert_eq!(rgb[2], [0, 0, 0]);
        assert_eq!(rgb[3], [13, 8, 135]);
    }
}
