//! Jump-edge adjustment (the paper's keypoint-level refinement for keypoints that jumped
//! past their object): a visible keypoint whose measured depth is farther than its own
//! depth by more than `jump_tolerance_m` has landed on the background; it moves to the
//! projection of the measured point nearest to its 3D position, searched within
//! `search_radius_m`, among the points whose surface faces like the keypoint's (so that a
//! keypoint at an object's foot does not move onto the floor it stands on).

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
    /// The measured surface at the new position must face like the keypoint: the dot
    /// product of their unit normals at least this (0.5: within 60°; −1 accepts any).
    pub min_normal_agreement: f64,
}

impl Default for JumpEdgeParams {
    fn default() -> Self {
        Self {
            jump_tolerance_m: 0.02,
            search_radius_m: 0.05,
            min_normal_agreement: 0.5,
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

/// The pixel of the measured point nearest to the keypoint whose surface faces like the
/// keypoint's outward normal (both in the camera frame), with that point; `None` when no
/// such point lies within the search radius. A keypoint without a normal (zero) takes the
/// nearest point.
#[must_use]
pub fn nearest_measured_point(
    keypoint_in_camera: DVec3,
    keypoint_normal_in_camera: DVec3,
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
    let mut candidates: Vec<(f64, i64, i64, DVec3)> = Vec::new();
    for v in (cv - reach).max(0)..=(cv + reach).min(i64::from(measured.height_px) - 1) {
        for u in (cu - reach).max(0)..=(cu + reach).min(i64::from(measured.width_px) - 1) {
            let Some(d) = measured.at(u as u32, v as u32) else {
                continue;
            };
            let point = intrinsics.unproject(DVec2::new(u as f64, v as f64), f64::from(d));
            let distance = point.distance(keypoint_in_camera);
            if distance <= params.search_radius_m {
                candidates.push((distance, v, u, point));
            }
        }
    }
    // Nearest first; ties in raster order, so the choice does not depend on the scan.
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))));
    let wanted = keypoint_normal_in_camera.normalize_or_zero();
    candidates
        .into_iter()
        .find(|&(_, v, u, _)| {
            wanted == DVec3::ZERO
                || measured
                    .oriented_point(intrinsics, u, v)
                    .is_some_and(|(_, n)| n.dot(wanted) >= params.min_normal_agreement)
        })
        .map(|(_, v, u, point)| (DVec2::new(u as f64, v as f64), point))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A level camera 0.3 m above a floor, and a wall facing it at 1 m (x from −0.2 to
    /// 0.1 m) standing on the floor.
    fn wall_on_floor() -> (DepthImage, Intrinsics) {
        let k = Intrinsics {
            fx_px: 400.0,
            fy_px: 400.0,
            cx_px: 319.5,
            cy_px: 239.5,
            width_px: 640,
            height_px: 480,
        };
        let mut depth_m = Vec::new();
        for v in 0..k.height_px {
            for u in 0..k.width_px {
                let x = (f64::from(u) - k.cx_px) / k.fx_px;
                let y = (f64::from(v) - k.cy_px) / k.fy_px;
                let on_wall = (-0.2..=0.1).contains(&x) && (-0.2..=0.3).contains(&y);
                let depth = if y > 0.3 || (!on_wall && y > 0.0) {
                    0.3 / y
                } else if on_wall {
                    1.0
                } else {
                    0.0
                };
                depth_m.push(depth as f32);
            }
        }
        let image = DepthImage {
            width_px: k.width_px,
            height_px: k.height_px,
            depth_m,
        };
        (image, k)
    }

    #[test]
    fn a_keypoint_at_a_walls_foot_moves_onto_the_wall_not_the_floor() {
        let (measured, k) = wall_on_floor();
        // Just past the wall's edge, 2 mm above the floor, facing the camera.
        let keypoint = DVec3::new(0.11, 0.298, 1.0);
        let facing_camera = DVec3::new(0.0, 0.0, -1.0);
        let params = JumpEdgeParams::default();
        let (_, on_wall) =
            nearest_measured_point(keypoint, facing_camera, &measured, &k, &params).unwrap();
        assert!(on_wall.x <= 0.1 + 1e-9, "{on_wall}");
        assert!((on_wall.z - 1.0).abs() < 1e-6, "{on_wall}");
        assert!(on_wall.distance(keypoint) > 0.009);
        // Any surface accepted: the floor right below is nearer.
        let any = JumpEdgeParams {
            min_normal_agreement: -1.0,
            ..params
        };
        let (_, on_floor) =
            nearest_measured_point(keypoint, facing_camera, &measured, &k, &any).unwrap();
        assert!(on_floor.x > 0.1, "{on_floor}");
        assert!(on_floor.distance(keypoint) < 0.005, "{on_floor}");
        // The floor's measured normal points up (−y in the camera frame).
        let (u, v) = (363, 360);
        let (_, normal) = measured.oriented_point(&k, u, v).unwrap();
        assert!(normal.dot(DVec3::NEG_Y) > 0.999, "{normal}");
    }
}
