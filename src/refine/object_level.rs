//! Object-level refinement: point-to-plane ICP of the object's region in the frame's
//! measured depth against its surroundings rendered at the trajectory's pose. All
//! keypoints then move rigidly with the corrected pose (the pipeline labels them there).

use glam::{DAffine3, DVec3};

use crate::geometry::render::Renderer;
use crate::refine::context::RefineContext;
use crate::refine::flag::RefineFlag;
use crate::refine::icp::{IcpResult, IcpTarget, align, source_points};

/// A frame's pose corrected by ICP for one object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectCorrection {
    /// The corrected pose of the frame.
    pub world_from_camera: DAffine3,
    /// ICP's outcome.
    pub icp: IcpResult,
}

/// Aligns the object's region of the measured depth with its rendered surroundings;
/// a flag says why the frame keeps its pose.
pub fn refine_object(
    context: &RefineContext<'_>,
    renderer: &mut Renderer,
) -> Result<ObjectCorrection, RefineFlag> {
    let params = context.params.icp;
    let window = context
        .render_window(renderer, params.target_pixel_step)
        .filter(|w| !w.view.window.is_empty())
        .ok_or(RefineFlag::NotInView)?;
    let rotation = context.camera_from_world.matrix3;
    let normals = context.face_normals;
    let face_normal = |face: u32| (rotation * normals[face as usize].as_dvec3()).as_vec3();
    let in_region = |p: DVec3| context.in_region(p, 0.0);
    let in_dilated = |p: DVec3| context.in_region(p, params.crop_margin_m);
    let target = IcpTarget {
        view: &window.view,
        face_normals_in_camera: &face_normal,
        in_region: &in_region,
        in_dilated_region: &in_dilated,
    };
    let source = source_points(
        context.measured,
        context.intrinsics,
        &target,
        window.image_window,
        params.max_source_points,
    );
    let icp = align(&source, &window.intrinsics, &target, params).map_err(RefineFlag::IcpFailed)?;
    Ok(ObjectCorrection {
        world_from_camera: *context.world_from_camera * icp.estimated_from_true,
        icp,
    })
}
