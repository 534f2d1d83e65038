//! What a refinement of one object in one frame reads: the reconstruction near the
//! object, the camera, the frame's pose and its measured depth. The pipeline builds one
//! per object and frame; the refinements render from it what they compare.

use glam::{DAffine3, DVec3, Vec3};

use crate::geometry::render::{ClusterIndex, PixelWindow, RenderOutputs, RenderedView, Renderer};
use crate::geometry::visibility::PreparedObject;
use crate::model::{DepthImage, Intrinsics, Reconstruction};
use crate::refine::fpfh::FpfhParams;
use crate::refine::icp::IcpParams;
use crate::refine::jump_edge::JumpEdgeParams;

/// The parameters of every refinement.
#[derive(Debug, Clone, Copy)]
pub struct RefineParams<'a> {
    /// Object-level ICP.
    pub icp: &'a IcpParams,
    /// Jump-edge adjustment.
    pub jump_edge: &'a JumpEdgeParams,
    /// FPFH matching.
    pub fpfh: &'a FpfhParams,
}

/// One object in one frame, as a refinement sees it.
#[derive(Clone, Copy)]
pub struct RefineContext<'a> {
    /// The reconstruction, world frame.
    pub reconstruction: &'a Reconstruction,
    /// Unit normal of each face (meshes) or surfel/point, world frame.
    pub face_normals: &'a [Vec3],
    /// The primitives reaching into the object's region grown by ICP's crop margin: all
    /// that refinement compares with the measured depth.
    pub surroundings: &'a ClusterIndex,
    /// The primitives within ICP's `neighbourhood_reach_m` of the object's region: the
    /// scene around the object, whose fit checks a correction
    /// ([`crate::refine::neighbourhood`]).
    pub neighbourhood: &'a ClusterIndex,
    /// The camera.
    pub intrinsics: &'a Intrinsics,
    /// The object.
    pub object: &'a PreparedObject,
    /// The trajectory's pose of the frame.
    pub world_from_camera: &'a DAffine3,
    /// Its inverse.
    pub camera_from_world: &'a DAffine3,
    /// The frame's measured depth.
    pub measured: &'a DepthImage,
    /// Parameters.
    pub params: RefineParams<'a>,
}

impl RefineContext<'_> {
    /// ICP's crop margin in pixels at the depth of the object's centre: how far drift may
    /// have moved the object in the image.
    #[must_use]
    pub fn margin_px(&self) -> u32 {
        let object = self.object;
        let centre = (object.region_min_m + object.region_max_m) / 2.0;
        let centre_depth = self.camera_from_world.transform_point3(centre).z.max(0.1);
        (self.intrinsics.fx_px * self.params.icp.crop_margin_m / centre_depth).ceil() as u32
    }

    /// The object's surroundings rendered over its box grown by [`Self::margin_px`], with
    /// one pixel per `pixel_step`² image pixels; `None` when the object has no box in the
    /// image.
    #[must_use]
    pub fn render_window(&self, renderer: &mut Renderer, pixel_step: u32) -> Option<ObjectWindow> {
        let k = self.intrinsics;
        let image_window = grown(
            self.object.window_px(k, self.camera_from_world)?,
            self.margin_px(),
            k,
        );
        let step = pixel_step.max(1);
        let intrinsics = k.coarser(step);
        let (u0, v0) = (image_window.u0 / step, image_window.v0 / step);
        let u1 = (image_window.u0 + image_window.width)
            .div_ceil(step)
            .min(intrinsics.width_px);
        let v1 = (image_window.v0 + image_window.height)
            .div_ceil(step)
            .min(intrinsics.height_px);
        let mut view = RenderedView {
            window: PixelWindow {
                u0,
                v0,
                width: u1.saturating_sub(u0),
                height: v1.saturating_sub(v0),
            },
            depth_m: Vec::new(),
            face_ids: Vec::new(),
            normals: None,
            colors: None,
        };
        renderer.render_indexed_into(
            self.reconstruction,
            self.surroundings,
            &intrinsics,
            self.camera_from_world,
            // Compared with measured depth: only what a sensor can see from here.
            RenderOutputs {
                front_faces_only: true,
                ..RenderOutputs::default()
            },
            &mut view,
        );
        Some(ObjectWindow {
            image_window,
            intrinsics,
            pixel_step: step,
            view,
        })
    }

    /// Whether world point `p` lies in the object's region grown by `margin_m`.
    #[must_use]
    pub fn in_region(&self, p_in_camera: DVec3, margin_m: f64) -> bool {
        let w = self.world_from_camera.transform_point3(p_in_camera);
        let margin = DVec3::splat(margin_m);
        w.cmpge(self.object.region_min_m - margin).all()
            && w.cmple(self.object.region_max_m + margin).all()
    }
}

/// An object's surroundings rendered over its window.
pub struct ObjectWindow {
    /// The window, image pixels.
    pub image_window: PixelWindow,
    /// The camera the view was rendered with (the image's, or a coarser one).
    pub intrinsics: Intrinsics,
    /// Image pixels per render pixel along each axis.
    pub pixel_step: u32,
    /// The render, in `intrinsics`' pixels.
    pub view: RenderedView,
}

/// `window` grown by `margin` pixels on every side, within the image.
fn grown(window: PixelWindow, margin: u32, k: &Intrinsics) -> PixelWindow {
    let u0 = window.u0.saturating_sub(margin);
    let v0 = window.v0.saturating_sub(margin);
    let u1 = (window.u0 + window.width + margin).min(k.width_px);
    let v1 = (window.v0 + window.height + margin).min(k.height_px);
    PixelWindow {
        u0,
        v0,
        width: u1 - u0,
        height: v1 - v0,
    }
}
