//! Jump-edge adjustment (the paper's keypoint-level refinement for keypoints that jumped
//! past their object): a visible keypoint whose measured depth is farther than its own
//! depth by more than `jump_tolerance_m` has landed on the background; it moves to the
//! projection of the measured point nearest to its 3D position, searched within
//! `search_radius_m`.

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

use crate::model::{DepthImage, Intrinsics};

/// Jump-edge parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JumpEdgeParams {
    /// Measured depth this much beyond the keypoint marks a jump edge, metres.
    pub jump_tolerance_m: f64,
    /// The nearest measured point is searched within this distance, metres.
    pub search_radius_m: f64,
}

impl Default for JumpEdgeParams {
    fn default() -> Self {
        Self {
            jump_tolerance_m: 0.02,
            search_radius_m: 0.05,
        }
    }
}

/// The measured depth at the pixel nearest to `pixel`, or at the nearest valid pixel of
/// its 3×3 neighbourhood.
#[must_use]
pub fn measured_depth_near(measured: &DepthImage, pixel: DVec2) -> Option<f64> {
    let (u, v) = (pixel.x.round() as i64, pixel.y.round() as i64);
    let at = |du: i64, dv: i64| {
        let (uu, vv) = (u + du, v + dv);
        (uu >= 0 && vv >= 0)
            .then(|| measured.at(uu as u32, vv as u32))
            .flatten()
    };
    at(0, 0)
        .or_else(|| {
            [
                (1, 0),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (-1, -1),
                (1, -1),
                (-1, 1),
            ]
            .iter()
            .find_map(|&(du, dv)| at(du, dv))
        })
        .map(f64::from)
}

/// Whether a keypoint at `keypoint_in_camera` is a jump edge in `measured`.
#[must_use]
pub fn is_jump_edge(
    keypoint_in_camera: DVec3,
    pixel: DVec2,
    measured: &DepthImage,
    params: &JumpEdgeParams,
) -> bool {
    measured_depth_near(measured, pixel)
        .is_some_and(|d| d > keypoint_in_camera.z + params.jump_tolerance_m)
}

/// The pixel of the measured point nearest to the keypoint, with that point; `None` when
/// no measured point lies within the search radius.
#[must_use]
pub fn nearest_measured_point(
    keypoint_in_camera: DVec3,
    measured: &DepthImage,
    intrinsics: &Intrinsics,
    params: &JumpEdgeParams,
) -> Option<(DVec2, DVec3)> {
    let pixel = intrinsics.project(keypoint_in_camera)?;
    let reach = (intrinsics.fx_px * params.search_radius_m
        / (keypoint_in_camera.z - params.search_radius_m).max(0.05))
    .ceil()
    .min(200.0) as i64;
    let (cu, cv) = (pixel.x.round() as i64, pixel.y.round() as i64);
    let mut best: Option<(f64, DVec2, DVec3)> = None;
    for v in (cv - reach).max(0)..=(cv + reach).min(i64::from(measured.height_px) - 1) {
        for u in (cu - reach).max(0)..=(cu + reach).min(i64::from(measured.width_px) - 1) {
            let Some(d) = measured.at(u as u32, v as u32) else {
                continue;
            };
            let at = DVec2::new(u as f64, v as f64);
            let point = intrinsics.unproject(at, f64::from(d));
            let distance = point.distance(keypoint_in_camera);
            if distance <= params.search_radius_m && best.is_none_or(|b| distance < b.0) {
                best = Some((distance, at, point));
            }
        }
    }
    best.map(|(_, pixel, point)| (pixel, point))
}
