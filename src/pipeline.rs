//! One frame in, labels out: the single path that the headless export, the GUI and the
//! review all call. For each annotated object it projects the keypoints at the frame's
//! pose and tests them against the reconstruction rendered at the 2×2 pixels around each,
//! and applies the chosen refinement against the frame's measured depth (FPFH and ICP
//! compare it with the object's surroundings rendered over its window).

use glam::{DAffine3, DVec2, DVec3, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::geometry::render::{ClusterIndex, PixelWindow, RenderOutputs, RenderedView, Renderer};
use crate::geometry::visibility::{PreparedObject, VisibilityParams, label_object};
use crate::io::class_schema::ClassLibrary;
use crate::model::annotation::Annotation;
use crate::model::labels::{KeypointLabel, ObjectLabel, Visibility};
use crate::model::{DepthImage, Intrinsics, Reconstruction, ReconstructionKind};
use crate::refine::RefineMethod;
use crate::refine::fpfh::{DescriptorCache, FpfhMatch, FpfhParams, OrientedImage, match_keypoint};
use crate::refine::icp::{IcpFailure, IcpParams, IcpResult, IcpTarget, align, source_points};
use crate::refine::jump_edge::{JumpEdgeParams, is_jump_edge, nearest_measured_point};

/// Every parameter of the labelling pipeline.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineParams {
    /// Visibility tests and object region.
    pub visibility: VisibilityParams,
    /// Object-level ICP.
    pub icp: IcpParams,
    /// Jump-edge adjustment.
    pub jump_edge: JumpEdgeParams,
    /// FPFH matching.
    pub fpfh: FpfhParams,
}

/// The reconstruction and annotated objects of a sequence, prepared once. Cloning shares
/// the reconstruction.
#[derive(Clone)]
pub struct LabellingScene {
    /// The reconstruction, world frame, shared with whoever else shows or picks on it.
    pub reconstruction: std::sync::Arc<Reconstruction>,
    /// Unit normal of each face (meshes) or surfel/point, world frame.
    pub face_normals: Vec<Vec3>,
    /// The annotated objects.
    pub objects: Vec<PreparedObject>,
    /// The camera.
    pub intrinsics: Intrinsics,
    /// Parameters.
    pub params: PipelineParams,
    /// Spatial clusters of the reconstruction, so object windows render fast.
    pub index: ClusterIndex,
    /// Per object (same order as `objects`), the primitives reaching into its region
    /// grown by ICP's crop margin: all that refinement compares with the measured depth,
    /// so its renders skip the rest of the scene.
    pub surroundings: Vec<ClusterIndex>,
}

/// The primitives of `reconstruction` near each object (see
/// [`LabellingScene::surroundings`]).
fn surroundings_of(
    reconstruction: &Reconstruction,
    objects: &[PreparedObject],
    params: &PipelineParams,
) -> Vec<ClusterIndex> {
    let margin = DVec3::splat(params.icp.crop_margin_m);
    objects
        .iter()
        .map(|o| {
            ClusterIndex::within(
                reconstruction,
                (o.region_min_m - margin).as_vec3(),
                (o.region_max_m + margin).as_vec3(),
            )
        })
        .collect()
}

/// The objects of `annotation` prepared on `reconstruction`.
fn prepare_objects(
    reconstruction: &Reconstruction,
    annotation: &Annotation,
    library: &ClassLibrary,
    params: &PipelineParams,
) -> Vec<PreparedObject> {
    annotation
        .objects
        .iter()
        .map(|o| PreparedObject::new(o, library.get(&o.class), reconstruction, &params.visibility))
        .collect()
}

impl LabellingScene {
    /// Prepares the objects of an edited annotation again, keeping the reconstruction.
    pub fn set_annotation(&mut self, annotation: &Annotation, library: &ClassLibrary) {
        self.objects = prepare_objects(&self.reconstruction, annotation, library, &self.params);
        self.surroundings = surroundings_of(&self.reconstruction, &self.objects, &self.params);
    }

    /// Prepares the objects of `annotation` on `reconstruction`.
    #[must_use]
    pub fn new(
        reconstruction: impl Into<std::sync::Arc<Reconstruction>>,
        annotation: &Annotation,
        library: &ClassLibrary,
        intrinsics: Intrinsics,
        params: PipelineParams,
    ) -> Self {
        let reconstruction = reconstruction.into();
        let objects = prepare_objects(&reconstruction, annotation, library, &params);
        let face_normals = match reconstruction.kind {
            ReconstructionKind::Mesh => reconstruction
                .triangles
                .iter()
                .map(|t| {
                    let [a, b, c] = t.map(|i| reconstruction.positions_m[i as usize]);
                    (b - a).cross(c - a).normalize_or_zero()
                })
                .collect(),
            ReconstructionKind::Surfels | ReconstructionKind::PointCloud => {
                reconstruction.normals.clone()
            }
        };
        let index = ClusterIndex::new(&reconstruction);
        let surroundings = surroundings_of(&reconstruction, &objects, &params);
        Self {
            reconstruction,
            face_normals,
            objects,
            intrinsics,
            params,
            index,
            surroundings,
        }
    }
}

/// A sequence opened for labelling: the recording, its annotation and the prepared scene.
pub struct OpenedSequence {
    /// The recording.
    pub sequence: crate::io::sequence::Sequence,
    /// Its annotation.
    pub annotation: Annotation,
    /// Reconstruction and objects, prepared.
    pub scene: LabellingScene,
}

/// Opening a sequence for labelling failed.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The recording.
    #[error(transparent)]
    Sequence(#[from] crate::io::sequence::SequenceError),
    /// The annotation.
    #[error(transparent)]
    Annotation(#[from] crate::io::annotation::AnnotationError),
    /// The reconstruction is missing or unreadable.
    #[error("{0}")]
    Reconstruction(String),
}

/// Opens `root` with its annotation (`annotation.json` in it unless given) and prepares
/// the scene with the built-in classes.
pub fn open_for_labelling(
    root: &std::path::Path,
    annotation: Option<&std::path::Path>,
    options: &crate::io::sequence::OpenOptions,
    params: PipelineParams,
) -> Result<OpenedSequence, OpenError> {
    let annotation_path = annotation.map_or_else(
        || root.join(crate::io::annotation::ANNOTATION_FILE),
        std::path::Path::to_path_buf,
    );
    let annotation = crate::io::annotation::read_annotation(&annotation_path)?;
    prepare_for_labelling(root, annotation, options, &ClassLibrary::built_in(), params)
}

/// Opens `root` for an annotation already read, with the classes of `library`.
pub fn prepare_for_labelling(
    root: &std::path::Path,
    annotation: Annotation,
    options: &crate::io::sequence::OpenOptions,
    library: &ClassLibrary,
    params: PipelineParams,
) -> Result<OpenedSequence, OpenError> {
    let sequence = crate::io::sequence::Sequence::open(root, options)?;
    let (reconstruction, _) = sequence
        .load_reconstruction()
        .ok_or_else(|| {
            OpenError::Reconstruction(format!(
                "{}: no reconstruction to label with",
                root.display()
            ))
        })?
        .map_err(|e| OpenError::Reconstruction(e.to_string()))?;
    let scene = LabellingScene::new(
        reconstruction,
        &annotation,
        library,
        sequence.intrinsics.value,
        params,
    );
    Ok(OpenedSequence {
        sequence,
        annotation,
        scene,
    })
}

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

/// One object in one frame: projected and refined labels, and what refinement did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectResult {
    /// Labels at the trajectory's pose.
    pub projected: ObjectLabel,
    /// Labels after refinement (the projected ones when it failed or was not asked for).
    pub refined: ObjectLabel,
    /// The method asked for.
    pub method: RefineMethod,
    /// Per keypoint, how its refined label was found.
    pub keypoint_refinements: Vec<KeypointRefinement>,
    /// ICP's outcome, for the ICP method.
    pub icp: Option<IcpResult>,
    /// The corrected pose, when ICP succeeded (row-major 4×4).
    pub corrected_world_from_camera: Option<[[f64; 4]; 4]>,
    /// Why refinement did not apply, if it did not: the frame is flagged.
    pub flags: Vec<String>,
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

/// Labels every object of the scene in one frame.
pub fn label_frame(
    scene: &LabellingScene,
    renderer: &mut Renderer,
    world_from_camera: &DAffine3,
    measured: Option<&DepthImage>,
    method: RefineMethod,
) -> Vec<ObjectResult> {
    scene
        .objects
        .iter()
        .zip(&scene.surroundings)
        .map(|(object, surroundings)| {
            label_one(
                scene,
                object,
                surroundings,
                renderer,
                world_from_camera,
                measured,
                method,
            )
        })
        .collect()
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

/// An object's surroundings rendered over its window.
struct ObjectWindow {
    /// The window, image pixels.
    image_window: PixelWindow,
    /// The camera the view was rendered with (the image's, or a coarser one).
    intrinsics: Intrinsics,
    /// Image pixels per render pixel along each axis.
    pixel_step: u32,
    /// The render, in `intrinsics`' pixels.
    view: RenderedView,
}

/// The object's box grown by `margin_px` on every side, showing the object's
/// `surroundings` (what refinement compares), rendered with one pixel per
/// `pixel_step`² image pixels.
fn render_object_window(
    scene: &LabellingScene,
    renderer: &mut Renderer,
    object: &PreparedObject,
    surroundings: &ClusterIndex,
    camera_from_world: &DAffine3,
    margin_px: u32,
    pixel_step: u32,
) -> Option<ObjectWindow> {
    let k = &scene.intrinsics;
    let image_window = grown(object.window_px(k, camera_from_world)?, margin_px, k);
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
        &scene.reconstruction,
        surroundings,
        &intrinsics,
        camera_from_world,
        RenderOutputs::default(),
        &mut view,
    );
    Some(ObjectWindow {
        image_window,
        intrinsics,
        pixel_step: step,
        view,
    })
}

/// The object's labels at `camera_from_world`, rendering only the pixels the visibility
/// tests read.
fn label_at(
    scene: &LabellingScene,
    renderer: &mut Renderer,
    object: &PreparedObject,
    camera_from_world: &DAffine3,
    measured: Option<&DepthImage>,
) -> ObjectLabel {
    let k = &scene.intrinsics;
    let tiles = renderer.render_tiles_indexed(
        &scene.reconstruction,
        &scene.index,
        k,
        camera_from_world,
        &object.keypoint_tiles_px(k, camera_from_world),
    );
    label_object(
        object,
        k,
        camera_from_world,
        &tiles,
        measured,
        &scene.params.visibility,
    )
}

fn label_one(
    scene: &LabellingScene,
    object: &PreparedObject,
    surroundings: &ClusterIndex,
    renderer: &mut Renderer,
    world_from_camera: &DAffine3,
    measured: Option<&DepthImage>,
    method: RefineMethod,
) -> ObjectResult {
    let k = &scene.intrinsics;
    let params = &scene.params;
    let camera_from_world = world_from_camera.inverse();
    let projected = label_at(scene, renderer, object, &camera_from_world, measured);
    let unchanged = vec![KeypointRefinement::Unchanged; projected.keypoints.len()];
    let mut result = ObjectResult {
        refined: projected.clone(),
        projected,
        method,
        keypoint_refinements: unchanged,
        icp: None,
        corrected_world_from_camera: None,
        flags: Vec::new(),
    };
    if method == RefineMethod::None {
        return result;
    }
    let Some(measured) = measured else {
        result
            .flags
            .push("no measured depth: refinement skipped".to_owned());
        return result;
    };
    let centre = (object.region_min_m + object.region_max_m) / 2.0;
    let centre_depth = camera_from_world.transform_point3(centre).z.max(0.1);
    let margin_px = (k.fx_px * params.icp.crop_margin_m / centre_depth).ceil() as u32;
    // Refinement compares the surroundings too: the drift may have moved the object by up
    // to the margin. (Rendering ICP's target without the margin is faster but let a
    // barrier frame get worse unflagged.) Jump-edge reads only the measured depth.
    let window = match method {
        RefineMethod::None | RefineMethod::JumpEdge => None,
        // Each at its own pixel step: FPFH's descriptors sample the surface on a grid
        // several pixels apart, and ICP's partners only need to lie on it.
        RefineMethod::Fpfh | RefineMethod::Icp => render_object_window(
            scene,
            renderer,
            object,
            surroundings,
            &camera_from_world,
            margin_px,
            if method == RefineMethod::Icp {
                params.icp.target_pixel_step
            } else {
                params.fpfh.rendered_pixel_step
            },
        ),
    };
    let in_view = match &window {
        Some(window) => !window.view.window.is_empty(),
        None => object.window_px(k, &camera_from_world).is_some(),
    };
    if !in_view {
        result
            .flags
            .push("object not in view: refinement skipped".to_owned());
        return result;
    }
    match (method, window) {
        (RefineMethod::JumpEdge | RefineMethod::Fpfh, window) => refine_keypoints(
            scene,
            object,
            &camera_from_world,
            window.as_ref(),
            measured,
            &mut result,
        ),
        (RefineMethod::Icp, Some(window)) => {
            let rotation = camera_from_world.matrix3;
            let normals = &scene.face_normals;
            let face_normal = |face: u32| (rotation * normals[face as usize].as_dvec3()).as_vec3();
            let world_from_camera = *world_from_camera;
            let (lo, hi) = (object.region_min_m, object.region_max_m);
            let margin = DVec3::splat(params.icp.crop_margin_m);
            let in_region = |p: DVec3| {
                let w = world_from_camera.transform_point3(p);
                w.cmpge(lo).all() && w.cmple(hi).all()
            };
            let in_dilated = |p: DVec3| {
                let w = world_from_camera.transform_point3(p);
                w.cmpge(lo - margin).all() && w.cmple(hi + margin).all()
            };
            let target = IcpTarget {
                view: &window.view,
                face_normals_in_camera: &face_normal,
                in_region: &in_region,
                in_dilated_region: &in_dilated,
            };
            let source = source_points(
                measured,
                k,
                &target,
                window.image_window,
                params.icp.max_source_points,
            );
            match align(&source, &window.intrinsics, &target, &params.icp) {
                Ok(icp) => {
                    let corrected = world_from_camera * icp.estimated_from_true;
                    let corrected_camera_from_world = corrected.inverse();
                    result.refined = label_at(
                        scene,
                        renderer,
                        object,
                        &corrected_camera_from_world,
                        Some(measured),
                    );
                    result.keypoint_refinements =
                        vec![KeypointRefinement::Icp; result.refined.keypoints.len()];
                    result.corrected_world_from_camera =
                        Some(crate::model::pose::pose_to_rows(&corrected));
                    result.icp = Some(icp);
                }
                Err(failure) => result
                    .flags
                    .push(format!("ICP failed: {}", describe(&failure))),
            }
        }
        (RefineMethod::None | RefineMethod::Icp, _) => {}
    }
    result
}

fn describe(failure: &IcpFailure) -> String {
    failure.to_string()
}

/// Jump-edge adjustment, and FPFH matching of the other visible keypoints when `view`
/// (the rendered object window) is given.
fn refine_keypoints(
    scene: &LabellingScene,
    object: &PreparedObject,
    camera_from_world: &DAffine3,
    window: Option<&ObjectWindow>,
    measured: &DepthImage,
    result: &mut ObjectResult,
) {
    let k = scene.intrinsics;
    let params = &scene.params;
    let rendered_surface = window.map(|window| RenderedSurface {
        window,
        normals: &scene.face_normals,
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
        let (Some(keypoint), Some(label)) = (keypoint, result.projected.keypoints[index]) else {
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
        if !is_jump_edge(in_camera, pixel, measured, &params.jump_edge) {
            for_fpfh.push((index, pixel, in_camera, normal));
            continue;
        }
        match nearest_measured_point(in_camera, normal, measured, &k, &params.jump_edge) {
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
                    &params.fpfh,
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
        result.flags.push(format!(
            "{unmatched} keypoints found no measured point within the search radius"
        ));
    }
    check_keypoint_moves(&judged, result);
}

/// Moves keypoint `index` of the refined labels to a measured point at `pixel`.
fn move_keypoint(
    result: &mut ObjectResult,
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
fn check_keypoint_moves(judged: &[(usize, DVec2)], result: &mut ObjectResult) {
    let moved = judged.iter().filter(|(_, d)| *d != DVec2::ZERO).count();
    if moved == 0 {
        return;
    }
    if judged.len() < 3 {
        result.flags.push(format!(
            "{moved} keypoint moves could not be checked against other keypoints"
        ));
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
            result.refined.keypoints[index] = result.projected.keypoints[index];
            result.keypoint_refinements[index] = KeypointRefinement::Unchanged;
        }
    }
}

/// FPFH moves within this many pixels of the keypoints' median displacement agree.
const MOVE_CONSENSUS_PX: f64 = 3.0;

#[cfg(test)]
mod tests {
    use super::*;

    fn result_with(pixels: &[[f64; 2]], moved: &[[f64; 2]]) -> ObjectResult {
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
        ObjectResult {
            projected,
            refined,
            method: RefineMethod::Fpfh,
            keypoint_refinements: vec![KeypointRefinement::Fpfh; pixels.len()],
            icp: None,
            corrected_world_from_camera: None,
            flags: Vec::new(),
        }
    }

    #[test]
    fn moves_against_the_consensus_are_undone_and_lone_moves_flagged() {
        let projected = [[10.0, 10.0], [50.0, 10.0], [10.0, 50.0], [50.0, 50.0]];
        let moved = [[15.0, 10.0], [55.0, 11.0], [16.0, 50.0], [44.0, 54.0]];
        let mut result = result_with(&projected, &moved);
        let judged: Vec<(usize, DVec2)> = (0..4)
            .map(|i| {
                (
                    i,
                    DVec2::from_array(moved[i]) - DVec2::from_array(projected[i]),
                )
            })
            .collect();
        check_keypoint_moves(&judged, &mut result);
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

        let mut lone = result_with(&projected[..2], &moved[..2]);
        check_keypoint_moves(&[(0, DVec2::new(5.0, 0.0)), (1, DVec2::ZERO)], &mut lone);
        assert_eq!(
            lone.flags.len(),
            1,
            "two judged keypoints cannot check a move"
        );
        assert_eq!(lone.refined.keypoints[0].unwrap().pixel, Some(moved[0]));
    }
}
