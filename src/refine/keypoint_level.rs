//! Keypoint-level refinement: jump-edge adjustment of keypoints that fell off their
//! object, and FPFH matching of the other visible keypoints against the measured depth
//! (the two are exclusive per keypoint, as in the paper); moves that disagree with the
//! others are undone by a consensus check.

use glam::{DVec2, DVec3, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::geometry::render::Renderer;
use crate::model::labels::{KeypointLabel, ObjectLabel, Visibility};
use crate::model::{DepthImage, Intrinsics};
use crate::refine::RefineMethod;
use crate::refine::context::{ObjectWindow, RefineContext};
use crate::refine::flag::RefineFlag;
use crate::refine::fpfh::{DescriptorCache, FpfhMatch, OrientedImage, match_keypoint};
use crate::refine::jump_edge::{is_jump_edge, nearest_measured_point};

/// How one keypoint's refined position was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KeypointRefinement {
    /// Not moved.
    Unchanged,
    /// Moved to the nearest measured point (it had jumped past its object).
    JumpEdge,
    /// Moved to the best FPFH match.
    Fpfh,
    /// Moved rigidly with the ICP-corrected pose.
    Icp,
}

/// What keypoint-level refinement did to an object's labels.
#[derive(Debug, Clone, PartialEq)]
pub struct KeypointOutcome {
    /// The labels after refinement.
    pub refined: ObjectLabel,
    /// Per keypoint, how its refined label was found.
    pub keypoint_refinements: Vec<KeypointRefinement>,
    /// Why part of it did not apply.
    pub flags: Vec<RefineFlag>,
}

/// Refines the keypoints of `projected` with `method` (jump-edge, or jump-edge and FPFH);
/// a flag alone when the object is not in view.
pub fn refine_keypoints(
    context: &RefineContext<'_>,
    renderer: &mut Renderer,
    method: RefineMethod,
    projected: &ObjectLabel,
) -> Result<KeypointOutcome, RefineFlag> {
    // FPFH compares with the surroundings rendered, each at its own pixel step: its
    // descriptors sample the surface on a grid several pixels apart. Jump-edge reads
    // only the measured depth.
    let window = match method {
        RefineMethod::Fpfh => Some(
            context
                .render_window(renderer, context.params.fpfh.rendered_pixel_step)
                .filter(|w| !w.view.window.is_empty())
                .ok_or(RefineFlag::NotInView)?,
        ),
        RefineMethod::None | RefineMethod::JumpEdge | RefineMethod::Icp => {
            if context
                .object
                .window_px(context.intrinsics, context.camera_from_world)
                .is_none()
            {
                return Err(RefineFlag::NotInView);
            }
            None
        }
    };
    let mut outcome = KeypointOutcome {
        refined: projected.clone(),
        keypoint_refinements: vec![KeypointRefinement::Unchanged; projected.keypoints.len()],
        flags: Vec::new(),
    };
    adjust_keypoints(context, window.as_ref(), projected, &mut outcome);
    Ok(outcome)
}

/// Rendered surface with face normals, as FPFH reads it.
struct RenderedSurface<'a> {
    /// The render, one pixel per `pixel_step`² image pixels.
    window: &'a ObjectWindow,
    normals: &'a [Vec3],
    rotation: glam::DMat3,
}

impl OrientedImage for RenderedSurface<'_> {
    /// The surface seen by the render's pixel holding image pixel (u, v), at that
    /// pixel's centre.
    fn oriented_point(&self, u: i64, v: i64) -> Option<(DVec3, DVec3)> {
        if u < 0 || v < 0 {
            return None;
        }
        let step = i64::from(self.window.pixel_step);
        let (u, v) = ((u / step) as u32, (v / step) as u32);
        let view = &self.window.view;
        let w = view.window;
        let depth = view.depth_at(u, v)?;
        let face = view.face_ids[((v - w.v0) * w.width + (u - w.u0)) as usize];
        let point = self
            .window
            .intrinsics
            .unproject(DVec2::new(f64::from(u), f64::from(v)), f64::from(depth));
        let normal = self.rotation * self.normals[face as usize].as_dvec3();
        // Face the camera: FPFH compares surfaces as seen.
        let normal = if normal.dot(point) > 0.0 {
            -normal
        } else {
            normal
        };
        Some((point, normal))
    }
}

/// Measured depth with normals from the nearest valid neighbours.
struct MeasuredSurface<'a> {
    depth: &'a DepthImage,
    intrinsics: Intrinsics,
}

impl OrientedImage for MeasuredSurface<'_> {
    fn oriented_point(&self, u: i64, v: i64) -> Option<(DVec3, DVec3)> {
        self.depth.oriented_point(&self.intrinsics, u, v)
    }
}

/// Jump-edge adjustment, and FPFH matching of the other visible keypoints when `view`
/// (the rendered object window) is given.
fn adjust_keypoints(
    context: &RefineContext<'_>,
    window: Option<&ObjectWindow>,
    projected: &ObjectLabel,
    result: &mut KeypointOutcome,
) {
    let k = *context.intrinsics;
    let params = context.params;
    let (object, camera_from_world, measured) =
        (context.object, context.camera_from_world, context.measured);
    let rendered_surface = window.map(|window| RenderedSurface {
        window,
        normals: context.face_normals,
        rotation: camera_from_world.matrix3,
    });
    let measured_surface = MeasuredSurface {
        depth: measured,
        intrinsics: k,
    };
    let radius = params
        .fpfh
        .feature_radius_m
        .unwrap_or_else(|| 0.1 * (object.region_max_m - object.region_min_m).length());
    let mut unmatched = 0;
    // Keypoints a method judged, with their image displacement (zero when FPFH kept
    // them): jump-edge moves, and FPFH's moves and keeps.
    let mut judged: Vec<(usize, DVec2)> = Vec::new();
    // Visible keypoints that did not jump, for FPFH: (index, pixel, point, normal).
    let mut for_fpfh: Vec<(usize, DVec2, DVec3, DVec3)> = Vec::new();
    for (index, keypoint) in object.keypoints.iter().enumerate() {
        let (Some(keypoint), Some(label)) = (keypoint, projected.keypoints[index]) else {
            continue;
        };
        if label.visibility != Visibility::Visible {
            continue;
        }
        let Some(pixel) = label.pixel.map(DVec2::from_array) else {
            continue;
        };
        let in_camera = camera_from_world.transform_point3(keypoint.position_m);
        let normal = camera_from_world.transform_vector3(keypoint.normal);
        if !is_jump_edge(in_camera, pixel, measured, params.jump_edge) {
            for_fpfh.push((index, pixel, in_camera, normal));
            continue;
        }
        match nearest_measured_point(in_camera, normal, measured, &k, params.jump_edge) {
            Some((moved_to, point)) => {
                judged.push((index, moved_to - pixel));
                move_keypoint(result, index, moved_to, point, KeypointRefinement::JumpEdge);
            }
            None => unmatched += 1,
        }
    }
    if let Some(rendered) = &rendered_surface {
        // Keypoints are matched independently (each with its own descriptor caches), on
        // rayon's threads; the results are the same as one after another.
        let matches: Vec<FpfhMatch> = for_fpfh
            .par_iter()
            .map(|&(_, _, in_camera, normal)| {
                match_keypoint(
                    in_camera,
                    normal,
                    &mut DescriptorCache::new(rendered, k, radius),
                    &mut DescriptorCache::new(&measured_surface, k, radius),
                    params.fpfh,
                )
            })
            .collect();
        for (&(index, pixel, ..), matched) in for_fpfh.iter().zip(matches) {
            match matched {
                FpfhMatch::Moved {
                    pixel: moved_to,
                    point,
                } => {
                    judged.push((index, moved_to - pixel));
                    move_keypoint(result, index, moved_to, point, KeypointRefinement::Fpfh);
                }
                FpfhMatch::Kept => judged.push((index, DVec2::ZERO)),
                FpfhMatch::NoCandidate => unmatched += 1,
            }
        }
    }
    if unmatched > 0 {
        result.flags.push(RefineFlag::KeypointsUnmatched(unmatched));
    }
    check_keypoint_moves(&judged, projected, result);
}

/// Moves keypoint `index` of the refined labels to a measured point at `pixel`.
fn move_keypoint(
    result: &mut KeypointOutcome,
    index: usize,
    pixel: DVec2,
    point: DVec3,
    how: KeypointRefinement,
) {
    result.refined.keypoints[index] = Some(KeypointLabel {
        pixel: Some(pixel.to_array()),
        depth_m: point.z,
        visibility: Visibility::Visible,
    });
    result.keypoint_refinements[index] = how;
}

/// Drift moves an object's keypoints in the image by about the same amount: jump-edge
/// and FPFH moves that disagree with the median displacement of the keypoints the
/// methods judged (those FPFH kept count as zero) are undone; with fewer than three
/// judged keypoints a move cannot be checked, and the object is flagged.
fn check_keypoint_moves(
    judged: &[(usize, DVec2)],
    projected: &ObjectLabel,
    result: &mut KeypointOutcome,
) {
    let moved = judged.iter().filter(|(_, d)| *d != DVec2::ZERO).count();
    if moved == 0 {
        return;
    }
    if judged.len() < 3 {
        result.flags.push(RefineFlag::MovesUnchecked(moved));
        return;
    }
    let median = |mut values: Vec<f64>| {
        values.sort_by(f64::total_cmp);
        let n = values.len();
        if n % 2 == 1 {
            values[n / 2]
        } else {
            0.5 * (values[n / 2 - 1] + values[n / 2])
        }
    };
    let consensus = DVec2::new(
        median(judged.iter().map(|(_, d)| d.x).collect()),
        median(judged.iter().map(|(_, d)| d.y).collect()),
    );
    let tolerance_px = (0.5 * consensus.length()).max(MOVE_CONSENSUS_PX);
    for &(index, displacement) in judged {
        if displacement != DVec2::ZERO && (displacement - consensus).length() > tolerance_px {
            result.refined.keypoints[index] = projected.keypoints[index];
            result.keypoint_refinements[index] = KeypointRefinement::Unchanged;
        }
    }
}

/// FPFH moves within this many pixels of the keypoints' median displacement agree.
const MOVE_CONSENSUS_PX: f64 = 3.0;

#[cfg(test)]
mod tests {
    use super::*;

    fn result_with(pixels: &[[f64; 2]], moved: &[[f64; 2]]) -> (ObjectLabel, KeypointOutcome) {
        let label = |p: &[f64; 2]| {
            Some(KeypointLabel {
                pixel: Some(*p),
                depth_m: 1.0,
                visibility: Visibility::Visible,
            })
        };
        let projected = ObjectLabel {
            instance: "a".to_owned(),
            class: "crate".to_owned(),
            keypoint_names: (0..pixels.len()).map(|i| i.to_string()).collect(),
            keypoints: pixels.iter().map(label).collect(),
            bbox_px: None,
        };
        let mut refined = projected.clone();
        refined.keypoints = moved.iter().map(label).collect();
        let outcome = KeypointOutcome {
            refined,
            keypoint_refinements: vec![KeypointRefinement::Fpfh; pixels.len()],
            flags: Vec::new(),
        };
        (projected, outcome)
    }

    #[test]
    fn moves_against_the_consensus_are_undone_and_lone_moves_flagged() {
        let projected = [[10.0, 10.0], [50.0, 10.0], [10.0, 50.0], [50.0, 50.0]];
        let moved = [[15.0, 10.0], [55.0, 11.0], [16.0, 50.0], [44.0, 54.0]];
        let (projected_label, mut result) = result_with(&projected, &moved);
        let judged: Vec<(usize, DVec2)> = (0..4)
            .map(|i| {
                (
                    i,
                    DVec2::from_array(moved[i]) - DVec2::from_array(projected[i]),
                )
            })
            .collect();
        check_keypoint_moves(&judged, &projected_label, &mut result);
        assert_eq!(result.refined.keypoints[0].unwrap().pixel, Some(moved[0]));
        assert_eq!(result.refined.keypoints[2].unwrap().pixel, Some(moved[2]));
        // (−6, 4) against a consensus of about (5, 0.5): undone.
        assert_eq!(
            result.refined.keypoints[3].unwrap().pixel,
            Some(projected[3])
        );
        assert_eq!(
            result.keypoint_refinements[3],
            KeypointRefinement::Unchanged
        );
        assert!(result.flags.is_empty());

        let (lone_projected, mut lone) = result_with(&projected[..2], &moved[..2]);
        check_keypoint_moves(
            &[(0, DVec2::new(5.0, 0.0)), (1, DVec2::ZERO)],
            &lone_projected,
            &mut lone,
        );
        assert_eq!(
            lone.flags.len(),
            1,
            "two judged keypoints cannot check a move"
        );
        assert_eq!(lone.refined.keypoints[0].unwrap().pixel, Some(moved[0]));
    }
}
