//! The scene around an object as a check of its ICP correction. A trajectory's error is an
//! error of the camera's pose: it moves the whole image alike, so the measured surfaces
//! around the object must fit the model at the corrected pose and, aligned on their own,
//! agree with it. Where they do not, the correction fits a difference between the
//! object's measured surface and the model that no camera pose explains (a model smeared
//! over several poses, distorted depth, poses taken at another time than the depth), and
//! the frame is flagged. Where the object's surface leaves free what the scene around
//! constrains, the scene's pose completes the correction.

use glam::{DAffine3, DVec3};

use crate::geometry::render::{PixelWindow, RenderOutputs, RenderedView, Renderer};
use crate::refine::context::RefineContext;
use crate::refine::icp::{
    IcpFailure, IcpResult, IcpTarget, NeighbourhoodVerdict, align_from, source_points,
    truncated_cost,
};
use crate::refine::object_level::{keypoint_pixels, mean_distance_px};

/// The scene around the object is rendered with one pixel per this many² image pixels:
/// its surfaces only check a correction, and a point-to-plane residual hardly changes
/// when its partner moves along the surface.
const NEIGHBOURHOOD_PIXEL_STEP: u32 = 4;

/// At most about this many measured points around the object are compared: half ICP's
/// own, enough to judge a pose it found with them.
const NEIGHBOURHOOD_POINTS: usize = 2000;

/// Checks the object's correction `whole` against the measured points between the
/// object's region grown by ICP's crop margin and the region grown by
/// `neighbourhood_reach_m` (see [`crate::refine::icp::IcpParams::neighbourhood_reach_m`]).
/// It is refused when those points fit the model worse at the corrected pose than at the
/// trajectory's (truncated cost, beyond `neighbourhood_tolerance`), or when, aligned on
/// their own from the correction, they put the keypoints elsewhere by more than the
/// halves' rule allows, each side's points rejecting the other's pose by more than the
/// same tolerance (`object_cost` is the truncated cost of the object's measured points
/// at a pose, as ICP's own answer was judged). Where the scene's points reject the
/// correction but the object's fit the scene's pose as well (and better than the
/// trajectory's), the scene's pose completes the correction. The correction the scene
/// bore out (its `neighbourhood` verdict set) is returned; `None` where nothing was
/// judged: corrections of at most `max_half_spread_px`, and neighbourhoods with fewer
/// points than `min_correspondences` (nothing there says otherwise).
pub(crate) fn check_neighbourhood(
    context: &RefineContext<'_>,
    renderer: &mut Renderer,
    whole: &IcpResult,
    object_cost: &dyn Fn(&DAffine3) -> f64,
) -> Result<Option<IcpResult>, IcpFailure> {
    let params = context.params.icp;
    if params.neighbourhood_reach_m <= params.crop_margin_m {
        return Ok(None);
    }
    let start = keypoint_pixels(context, &DAffine3::IDENTITY);
    let corrected = keypoint_pixels(context, &whole.estimated_from_true);
    let correction_px = mean_distance_px(&start, &corrected);
    if correction_px <= params.max_half_spread_px {
        return Ok(None);
    }
    let k = context.intrinsics;
    let coarse = k.coarser(NEIGHBOURHOOD_PIXEL_STEP);
    let mut view = RenderedView {
        window: PixelWindow::full(&coarse),
        depth_m: Vec::new(),
        face_ids: Vec::new(),
        normals: None,
        colors: None,
    };
    renderer.render_indexed_into(
        context.reconstruction,
        context.neighbourhood,
        &coarse,
        context.camera_from_world,
        // Compared with measured depth: only what a sensor can see from here.
        RenderOutputs {
            front_faces_only: true,
            ..RenderOutputs::default()
        },
        &mut view,
    );
    let rotation = context.camera_from_world.matrix3;
    let normals = context.face_normals;
    let face_normal = |face: u32| (rotation * normals[face as usize].as_dvec3()).as_vec3();
    // Measured points are taken between the two boxes; their partners may lie a crop
    // margin beyond either (outside the object's region itself), so that a correction
    // within the margin moves no point out of reach of its partner, which would count
    // against it.
    let (margin, reach) = (params.crop_margin_m, params.neighbourhood_reach_m);
    let measured_around = |p: DVec3| !context.in_region(p, margin) && context.in_region(p, reach);
    let model_around =
        |p: DVec3| !context.in_region(p, 0.0) && context.in_region(p, reach + margin);
    let target = IcpTarget {
        view: &view,
        face_normals_in_camera: &face_normal,
        in_region: &model_around,
        in_dilated_region: &measured_around,
    };
    // Every fourth measured pixel around the object in each direction, then an even
    // subset: the neighbourhood may cover a small part of the image (around an object
    // that fills most of it), and a grid as coarse as ICP's over the whole image would
    // leave it few points.
    let image = PixelWindow::full(k);
    let around_points = source_points(context.measured, k, &target, image, image.len() / 16);
    let keep_every = around_points.len().div_ceil(NEIGHBOURHOOD_POINTS).max(1);
    let source: Vec<DVec3> = around_points.into_iter().step_by(keep_every).collect();
    if source.len() < params.min_correspondences {
        return Ok(None); // Too little around the object to judge.
    }
    let cost =
        |t: &DAffine3| truncated_cost(&source, &coarse, &target, t, params.min_correspondence_m);
    let (at_start, at_correction) = (cost(&DAffine3::IDENTITY), cost(&whole.estimated_from_true));
    let tolerance = 1.0 + params.neighbourhood_tolerance;
    if at_correction > tolerance * at_start {
        return Err(IcpFailure::NeighbourhoodFitsWorse {
            start_rms_m: at_start.sqrt(),
            corrected_rms_m: at_correction.sqrt(),
        });
    }
    let mut tight = *params;
    tight.max_correspondence_m = params.min_correspondence_m;
    let Ok(aligned) = align_from(&source, &coarse, &target, &tight, whole.estimated_from_true)
    else {
        // The scene's points fit the correction no worse, and cannot be aligned on
        // their own: borne out as far as they can tell.
        return Ok(Some(IcpResult {
            neighbourhood: NeighbourhoodVerdict::BorneOut,
            ..*whole
        }));
    };
    let spread_px = mean_distance_px(
        &corrected,
        &keypoint_pixels(context, &aligned.estimated_from_true),
    );
    // The two disagree only where each one's measured points reject the other's pose:
    // the scene's optimum fits the scene clearly better than the correction does, and
    // the object's measured surface fits the scene's optimum clearly worse than the
    // correction. Around an object that fills most of the image the scene may be a few
    // hundred points at the image's edge, whose optimum wanders far for a few percent;
    // and where the object leaves a direction unconstrained (a box seen face-on), the
    // scene may complete its correction along it at no cost to the object.
    let scene_rejects = at_correction > tolerance * cost(&aligned.estimated_from_true);
    if !scene_rejects
        || spread_px <= params.max_half_spread_px
        || spread_px <= params.max_half_disagreement * correction_px
    {
        return Ok(Some(IcpResult {
            neighbourhood: NeighbourhoodVerdict::BorneOut,
            ..*whole
        }));
    }
    let at_scene_pose = object_cost(&aligned.estimated_from_true);
    let object_rejects = at_scene_pose > tolerance * object_cost(&whole.estimated_from_true)
        || at_scene_pose >= object_cost(&DAffine3::IDENTITY);
    if object_rejects {
        return Err(IcpFailure::NeighbourhoodDisagrees {
            spread_px,
            correction_px,
        });
    }
    // The object's surface fits the scene's pose as well: the two agree where the
    // object constrains the pose, and the scene settles what the object leaves open.
    Ok(Some(IcpResult {
        estimated_from_true: aligned.estimated_from_true,
        neighbourhood: NeighbourhoodVerdict::Completed,
        ..*whole
    }))
}
