//! Labels moved from a frame's depth image to its colour image, taken at another time.
//!
//! A frame's labels are decided in its depth image: the pose, ICP's correction and the
//! visibility tests all work on the depth measured then. Many sensors take the colour
//! image a few milliseconds before or after (a Kinect v1 up to 15 ms: the TUM benchmark's
//! lists pair them within 20 ms), and labels are drawn on and trained with the colour
//! image: in a hand-held sweep the camera turns by several pixels in that time. Each
//! keypoint is moved rigidly with the camera's motion between the two images, which the
//! trajectory gives (`Frame::colour_from_depth_camera`). Its visibility is the model's
//! tests (z-buffer, normal) at the colour image's pose, with what the sensor measured in
//! front of it at the depth image's time kept (see `colour_visibility`).

use glam::{DAffine3, DVec2};

use crate::geometry::render::Renderer;
use crate::geometry::visibility::PreparedObject;
use crate::model::DepthImage;
use crate::model::Intrinsics;
use crate::model::labels::{KeypointLabel, ObjectLabel, Visibility};
use crate::pipeline::{LabellingScene, ObjectResult, label_at, label_frame};
use crate::refine::RefineMethod;

/// Labels every object of one frame as [`crate::pipeline::label_frame`] does, for the
/// frame's colour image seen from `colour_from_depth_camera` (see
/// [`move_to_colour_image`]).
pub fn label_colour_image(
    scene: &LabellingScene,
    renderer: &mut Renderer,
    world_from_camera: &DAffine3,
    colour_from_depth_camera: &DAffine3,
    measured: Option<&DepthImage>,
    method: RefineMethod,
) -> Vec<ObjectResult> {
    let mut results = label_frame(scene, renderer, world_from_camera, measured, method);
    move_to_colour_image(
        scene,
        renderer,
        &mut results,
        world_from_camera,
        colour_from_depth_camera,
    );
    results
}

/// Moves every object's projected and refined labels of one frame (as
/// [`crate::pipeline::label_frame`] made them at the depth image's trajectory pose
/// `world_from_camera`) into the colour image, seen from `colour_from_depth_camera`.
/// Nothing changes where that is the identity (both images taken at once).
pub fn move_to_colour_image(
    scene: &LabellingScene,
    renderer: &mut Renderer,
    results: &mut [ObjectResult],
    world_from_camera: &DAffine3,
    colour_from_depth_camera: &DAffine3,
) {
    if *colour_from_depth_camera == DAffine3::IDENTITY {
        return;
    }
    let camera_from_world = world_from_camera.inverse();
    for (object, result) in scene.objects.iter().zip(results.iter_mut()) {
        let refined_camera_from_world = result
            .corrected_world_from_camera
            .map_or(camera_from_world, |rows| {
                crate::model::pose::pose_from_rows(&rows).inverse()
            });
        // Where refinement left the projection as it was (not asked for, or refused),
        // the refined label is the projected one moved.
        let unrefined =
            result.corrected_world_from_camera.is_none() && result.refined == result.projected;
        result.projected = moved_label(
            scene,
            renderer,
            object,
            &result.projected,
            &camera_from_world,
            colour_from_depth_camera,
        );
        result.refined = if unrefined {
            result.projected.clone()
        } else {
            moved_label(
                scene,
                renderer,
                object,
                &result.refined,
                &refined_camera_from_world,
                colour_from_depth_camera,
            )
        };
    }
}

/// One object's label in the depth image (decided at `camera_from_world`) moved into the
/// colour image.
fn moved_label(
    scene: &LabellingScene,
    renderer: &mut Renderer,
    object: &PreparedObject,
    label: &ObjectLabel,
    camera_from_world: &DAffine3,
    colour_from_depth_camera: &DAffine3,
) -> ObjectLabel {
    let k = &scene.intrinsics;
    let colour_from_world = *colour_from_depth_camera * *camera_from_world;
    // The model's tests (z-buffer, normal) at the colour image's pose; the measured
    // depth, taken at the other time, is not read there.
    let by_model = label_at(scene, renderer, object, &colour_from_world, None);
    let keypoints = label
        .keypoints
        .iter()
        .zip(&object.keypoints)
        .zip(&by_model.keypoints)
        .map(|((keypoint, prepared), by_model)| {
            let keypoint = keypoint.as_ref()?;
            let prepared = prepared.as_ref()?;
            let in_depth_camera = match keypoint.pixel {
                Some(pixel) if keypoint.depth_m > 0.0 => {
                    k.unproject(DVec2::from_array(pixel), keypoint.depth_m)
                }
                _ => camera_from_world.transform_point3(prepared.position_m),
            };
            let moved = moved_keypoint(k, keypoint, colour_from_depth_camera, in_depth_camera);
            if !moved.visibility.in_image() {
                return Some(moved);
            }
            Some(KeypointLabel {
                visibility: colour_visibility(
                    keypoint.visibility,
                    by_model.map(|l| l.visibility),
                    prepared.discs_overhang,
                ),
                ..moved
            })
        })
        .collect();
    ObjectLabel {
        instance: label.instance.clone(),
        class: label.class.clone(),
        keypoint_names: label.keypoint_names.clone(),
        keypoints,
        bbox_px: object.bbox_px(k, &colour_from_world),
    }
}

/// The visibility of a keypoint in the colour image, from the one the depth image decided
/// (`at_depth`) and the model's tests at the colour image's pose (`by_model`), tested in
/// the depth image's order: the model hides it first (z-buffer, then the normal test),
/// then what the sensor measured in front of it (not in the model, so not moved with
/// it). A surfel keypoint the sensor saw past a disc's overhang stays visible.
fn colour_visibility(
    at_depth: Visibility,
    by_model: Option<Visibility>,
    discs_overhang: bool,
) -> Visibility {
    match by_model.filter(|v| v.in_image()) {
        // The model's keypoint is not in the colour image where a refined one is.
        None if at_depth.in_image() => at_depth,
        None => Visibility::Visible,
        Some(Visibility::OccludedByModel) if discs_overhang && at_depth == Visibility::Visible => {
            Visibility::Visible
        }
        Some(Visibility::Visible) if at_depth == Visibility::OccludedByUnmodelled => at_depth,
        Some(by_model) => by_model,
    }
}

/// A keypoint at `in_depth_camera` (the depth image's camera frame) seen in the colour
/// image: its pixel and depth there, its visibility kept while it stays in the image,
/// `OutsideImage` or `BehindCamera` where it leaves, and `Visible` where it comes into
/// the image from outside (the caller decides both of these from the model).
fn moved_keypoint(
    intrinsics: &Intrinsics,
    keypoint: &KeypointLabel,
    colour_from_depth_camera: &DAffine3,
    in_depth_camera: glam::DVec3,
) -> KeypointLabel {
    let in_colour_camera = colour_from_depth_camera.transform_point3(in_depth_camera);
    let depth_m = in_colour_camera.z;
    let Some(pixel) = intrinsics.project(in_colour_camera) else {
        return KeypointLabel {
            pixel: None,
            depth_m,
            visibility: Visibility::BehindCamera,
        };
    };
    let visibility = if !intrinsics.contains(pixel) {
        Visibility::OutsideImage
    } else if keypoint.visibility.in_image() {
        keypoint.visibility
    } else {
        Visibility::Visible
    };
    KeypointLabel {
        pixel: Some(pixel.to_array()),
        depth_m,
        visibility,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intrinsics() -> Intrinsics {
        Intrinsics {
            fx_px: 500.0,
            fy_px: 500.0,
            cx_px: 319.5,
            cy_px: 239.5,
            width_px: 640,
            height_px: 480,
        }
    }

    fn at(pixel: [f64; 2], depth_m: f64, visibility: Visibility) -> KeypointLabel {
        KeypointLabel {
            pixel: Some(pixel),
            depth_m,
            visibility,
        }
    }

    #[test]
    fn a_keypoint_moves_with_the_camera_and_keeps_its_visibility_in_the_image() {
        let k = intrinsics();
        // The camera turned by 0.01 rad about its y axis between the two images: a point
        // on the optical axis at 2 m moves by about f·0.01 = 5 px.
        let colour_from_depth = DAffine3::from_rotation_y(-0.01);
        let keypoint = at([319.5, 239.5], 2.0, Visibility::OccludedByModel);
        let point = k.unproject(DVec2::new(319.5, 239.5), 2.0);
        let moved = moved_keypoint(&k, &keypoint, &colour_from_depth, point);
        let pixel = moved.pixel.unwrap();
        let expected_u = 319.5 + 500.0 * (-0.01_f64).tan();
        assert!((pixel[0] - expected_u).abs() < 1e-9, "{pixel:?}");
        assert!((pixel[1] - 239.5).abs() < 1e-9, "{pixel:?}");
        assert!((moved.depth_m - 2.0 * 0.01_f64.cos()).abs() < 1e-12);
        assert_eq!(moved.visibility, Visibility::OccludedByModel);
    }

    #[test]
    fn the_colour_image_takes_the_models_tests_and_keeps_what_the_sensor_saw() {
        use Visibility::{OccludedByModel, OccludedBySelf, OccludedByUnmodelled, Visible};
        // The occluder moved away, or came in front, in the time between the images.
        assert_eq!(
            colour_visibility(OccludedByModel, Some(Visible), false),
            Visible
        );
        assert_eq!(
            colour_visibility(Visible, Some(OccludedBySelf), false),
            OccludedBySelf
        );
        // Something the model does not hold stays in front, unless the model hides it.
        assert_eq!(
            colour_visibility(OccludedByUnmodelled, Some(Visible), false),
            OccludedByUnmodelled
        );
        assert_eq!(
            colour_visibility(OccludedByUnmodelled, Some(OccludedByModel), false),
            OccludedByModel
        );
        // A surfel overhang the sensor saw past is not an occluder.
        assert_eq!(
            colour_visibility(Visible, Some(OccludedByModel), true),
            Visible
        );
        assert_eq!(
            colour_visibility(Visible, Some(OccludedByModel), false),
            OccludedByModel
        );
        // Entering the image: the model decides; without it, visible.
        assert_eq!(
            colour_visibility(Visibility::OutsideImage, Some(OccludedBySelf), false),
            OccludedBySelf
        );
        assert_eq!(
            colour_visibility(Visibility::OutsideImage, None, false),
            Visible
        );
    }

    #[test]
    fn a_keypoint_leaving_or_entering_the_image_changes_its_visibility() {
        let k = intrinsics();
        // Points move 2 cm to the right in the camera frame: 10 px at 1 m.
        let shift = DAffine3::from_translation(glam::DVec3::new(0.02, 0.0, 0.0));
        let edge = at([636.0, 100.0], 1.0, Visibility::Visible);
        let point = k.unproject(DVec2::new(636.0, 100.0), 1.0);
        let left = moved_keypoint(&k, &edge, &shift, point);
        assert_eq!(left.visibility, Visibility::OutsideImage);
        let outside = at([-6.0, 100.0], 1.0, Visibility::OutsideImage);
        let point = k.unproject(DVec2::new(-6.0, 100.0), 1.0);
        let entered = moved_keypoint(&k, &outside, &shift, point);
        assert_eq!(entered.visibility, Visibility::Visible);
        assert!((entered.pixel.unwrap()[0] - 4.0).abs() < 1e-9);
    }
}
