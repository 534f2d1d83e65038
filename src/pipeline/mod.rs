//! The labelling pipeline: the single path that the headless export, the window and the
//! review all call. Opening a sequence for labelling prepares its scene; [`run`] selects
//! the frames and labels them in order, with skip reasons ([`skip`]) and warm starts, and
//! moves the labels to the colour image ([`colour_image`]); [`label_frame`] labels one
//! frame. For each annotated object it projects the keypoints at the frame's pose and
//! tests them against the reconstruction rendered at the 2×2 pixels around each, and
//! hands the object to the chosen refinement ([`crate::refine`]), which compares the
//! frame's measured depth with the object's surroundings.

pub mod colour_image;
pub mod run;
pub mod setup;
pub mod skip;

use glam::{DAffine3, DVec3, Vec3};
use serde::{Deserialize, Serialize};

use crate::geometry::render::{ClusterIndex, Renderer};
use crate::geometry::visibility::{PreparedObject, VisibilityParams, label_object};
use crate::io::class_schema::ClassLibrary;
use crate::model::annotation::Annotation;
use crate::model::labels::ObjectLabel;
use crate::model::{DepthImage, Intrinsics, Reconstruction, ReconstructionKind};
use crate::refine::context::{RefineContext, RefineParams};
use crate::refine::flag::RefineFlag;
use crate::refine::fpfh::FpfhParams;
use crate::refine::icp::{IcpParams, IcpResult, NeighbourhoodVerdict};
use crate::refine::jump_edge::JumpEdgeParams;
pub use crate::refine::keypoint_level::KeypointRefinement;
use crate::refine::keypoint_level::refine_keypoints;
use crate::refine::object_level::{WarmStart, refine_object};
use crate::refine::{RefineLevel, RefineMethod};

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
    /// Per object, the primitives within ICP's `neighbourhood_reach_m` of its region: the
    /// scene around it, whose fit checks each correction.
    pub neighbourhoods: Vec<ClusterIndex>,
}

/// The primitives of `reconstruction` within `margin_m` of each object's region (see
/// [`LabellingScene::surroundings`] and [`LabellingScene::neighbourhoods`]).
fn surroundings_of(
    reconstruction: &Reconstruction,
    objects: &[PreparedObject],
    margin_m: f64,
) -> Vec<ClusterIndex> {
    let margin = DVec3::splat(margin_m);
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
/// The objects of `annotation` prepared on `reconstruction`; keypoints unchanged since
/// `previous` keep what was found around them (each costs scans of the reconstruction).
fn prepare_objects(
    reconstruction: &Reconstruction,
    annotation: &Annotation,
    library: &ClassLibrary,
    params: &PipelineParams,
    previous: &[PreparedObject],
) -> Vec<PreparedObject> {
    annotation
        .objects
        .iter()
        .map(|o| {
            PreparedObject::new_reusing(
                o,
                library.get(&o.class),
                reconstruction,
                &params.visibility,
                previous,
            )
        })
        .collect()
}

/// Unit normal of each face (meshes) or surfel (the others), world frame.
#[must_use]
pub fn face_normals_of(reconstruction: &Reconstruction) -> Vec<Vec3> {
    match reconstruction.kind {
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
    }
}

impl LabellingScene {
    /// Prepares the objects of an edited annotation again, keeping the reconstruction.
    pub fn set_annotation(&mut self, annotation: &Annotation, library: &ClassLibrary) {
        self.objects = prepare_objects(
            &self.reconstruction,
            annotation,
            library,
            &self.params,
            &self.objects,
        );
        let icp = &self.params.icp;
        self.surroundings = surroundings_of(&self.reconstruction, &self.objects, icp.crop_margin_m);
        self.neighbourhoods = surroundings_of(
            &self.reconstruction,
            &self.objects,
            icp.neighbourhood_reach_m,
        );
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
        let objects = prepare_objects(&reconstruction, annotation, library, &params, &[]);
        let face_normals = face_normals_of(&reconstruction);
        let index = ClusterIndex::new(&reconstruction);
        let surroundings = surroundings_of(&reconstruction, &objects, params.icp.crop_margin_m);
        let neighbourhoods =
            surroundings_of(&reconstruction, &objects, params.icp.neighbourhood_reach_m);
        Self {
            reconstruction,
            face_normals,
            objects,
            intrinsics,
            params,
            index,
            surroundings,
            neighbourhoods,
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
    /// The sequence has no usable reconstruction.
    #[error("{}: no reconstruction to label with{}", folder.display(), if why.is_empty() { String::new() } else { format!(" ({})", why.join("; ")) })]
    NoReconstruction {
        /// The sequence folder.
        folder: std::path::PathBuf,
        /// Why the candidates found were not usable (unreadable PLY headers, a file
        /// `sequence.toml` names that does not exist).
        why: Vec<String>,
    },
    /// The reconstruction is unreadable.
    #[error(transparent)]
    Reconstruction(#[from] crate::io::reconstruction::ReconstructionError),
}

/// Opens `root` with its annotation (`annotation.json` in it unless given) and prepares
/// the scene with the built-in classes and the user's
/// ([`crate::io::settings::user_classes_dir`]).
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
    // The built-in classes and the user's (a bad file of theirs is left out here; `kpa
    // info` names it).
    let library = ClassLibrary::for_user(&[]).map_or_else(|_| ClassLibrary::built_in(), |l| l.0);
    prepare_for_labelling(root, annotation, options, &library, params)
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
    let (reconstruction, _) =
        sequence
            .load_reconstruction()
            .ok_or_else(|| OpenError::NoReconstruction {
                folder: root.to_owned(),
                why: sequence
                    .problems
                    .iter()
                    .filter(|p| {
                        p.file.as_ref().is_some_and(|f| {
                            f.extension().is_some_and(|e| {
                                e.eq_ignore_ascii_case("ply") || e.eq_ignore_ascii_case("obj")
                            })
                        })
                    })
                    .map(|p| p.message.clone())
                    .collect(),
            })??;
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

/// One object in one frame: projected and refined labels, and what refinement did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectResult {
    /// Labels at the trajectory's pose, in the depth image (in the colour image once
    /// [`crate::pipeline::colour_image::move_to_colour_image`] has moved them).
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
    pub flags: Vec<RefineFlag>,
}

/// Labels every object of the scene in one frame.
pub fn label_frame(
    scene: &LabellingScene,
    renderer: &mut Renderer,
    world_from_camera: &DAffine3,
    measured: Option<&DepthImage>,
    method: RefineMethod,
) -> Vec<ObjectResult> {
    label_frame_warm(scene, renderer, world_from_camera, measured, method, &[])
}

/// [`label_frame`] with each object's ICP started from the correction of `previous`
/// (per object, as [`WarmStarts`] keeps them), where it has one.
fn label_frame_warm(
    scene: &LabellingScene,
    renderer: &mut Renderer,
    world_from_camera: &DAffine3,
    measured: Option<&DepthImage>,
    method: RefineMethod,
    previous: &[Option<PreviousCorrection>],
) -> Vec<ObjectResult> {
    (0..scene.objects.len())
        .map(|k| {
            let warm_start = previous
                .get(k)
                .copied()
                .flatten()
                .map(|p| p.predicted_for(world_from_camera));
            label_one(
                scene,
                k,
                renderer,
                world_from_camera,
                measured,
                method,
                warm_start,
            )
        })
        .collect()
}

/// Frames labelled one after another in runs of this many: within a run, each frame's ICP
/// starts from the frame before's correction ([`WarmStarts`]); each run's first frame
/// searches from the trajectory's pose. The export's runs begin at fixed frames (every
/// this many of the frames it labels), so its labels are the same whatever the number of
/// threads.
pub const WARM_RUN_FRAMES: usize = 8;

/// A frame's ICP correction, kept to start the next frame's alignment.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PreviousCorrection {
    /// The frame's trajectory pose.
    world_from_camera: DAffine3,
    /// ICP's correction there (identity where it kept the trajectory's pose).
    estimated_from_true: DAffine3,
    /// The run's latest correction the scene around the object bore out, with its
    /// frame's trajectory pose (this frame's or an earlier one's), if any.
    borne_out: Option<(DAffine3, DAffine3)>,
}

impl PreviousCorrection {
    /// The same world-frame correction seen from the trajectory pose `world_from_camera`
    /// of the next frame: drift changes little from one frame to the next in the world,
    /// while a camera-frame correction turns with the camera.
    fn predicted_for(&self, world_from_camera: &DAffine3) -> WarmStart {
        WarmStart {
            correction: carried(
                &self.world_from_camera,
                &self.estimated_from_true,
                world_from_camera,
            ),
            borne_out: self
                .borne_out
                .map(|(before, correction)| carried(&before, &correction, world_from_camera)),
        }
    }
}

/// The world-frame correction `estimated_from_true` of a frame at `world_from_before`,
/// seen from the trajectory pose `world_from_camera` of a later frame.
fn carried(
    world_from_before: &DAffine3,
    estimated_from_true: &DAffine3,
    world_from_camera: &DAffine3,
) -> DAffine3 {
    if *estimated_from_true == DAffine3::IDENTITY {
        return DAffine3::IDENTITY; // The trajectory's pose was kept: exactly so again.
    }
    let world_correction = *world_from_before * *estimated_from_true * world_from_before.inverse();
    world_from_camera.inverse() * world_correction * *world_from_camera
}

/// The last correction of a run, per object: frames labelled through
/// [`WarmStarts::label_frame`] start each object's ICP from the latest correction of the
/// frames before them in the run (the frame before's, unless its alignment failed).
#[derive(Debug, Clone, Default)]
pub struct WarmStarts {
    previous: Vec<Option<PreviousCorrection>>,
}

impl WarmStarts {
    /// A run with no frame labelled yet.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Labels a frame as [`label_frame`] does, starting from the previous frame's
    /// corrections, and keeps this frame's for the next.
    pub fn label_frame(
        &mut self,
        scene: &LabellingScene,
        renderer: &mut Renderer,
        world_from_camera: &DAffine3,
        measured: Option<&DepthImage>,
        method: RefineMethod,
    ) -> Vec<ObjectResult> {
        let results = label_frame_warm(
            scene,
            renderer,
            world_from_camera,
            measured,
            method,
            &self.previous,
        );
        self.previous.resize(results.len(), None);
        for (kept, result) in self.previous.iter_mut().zip(&results) {
            // Only a frame whose correction passed its checks starts the next one; after
            // a flagged or failed frame the next searches from its trajectory pose.
            let borne_out_before = kept.and_then(|k| k.borne_out);
            *kept = result.icp.map(|icp| PreviousCorrection {
                world_from_camera: *world_from_camera,
                estimated_from_true: icp.estimated_from_true,
                borne_out: if icp.neighbourhood == NeighbourhoodVerdict::Unchecked {
                    borne_out_before
                } else {
                    Some((*world_from_camera, icp.estimated_from_true))
                },
            });
        }
        results
    }

    /// Forgets the frames before (a run begins, or a frame was skipped): the next frame
    /// searches from its trajectory pose.
    pub fn clear(&mut self) {
        self.previous.clear();
    }
}

/// The object's labels at `camera_from_world`, rendering only the pixels the visibility
/// tests read.
pub(crate) fn label_at(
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

/// Labels object `k` of the scene (see [`label_frame_warm`]).
fn label_one(
    scene: &LabellingScene,
    k: usize,
    renderer: &mut Renderer,
    world_from_camera: &DAffine3,
    measured: Option<&DepthImage>,
    method: RefineMethod,
    warm_start: Option<WarmStart>,
) -> ObjectResult {
    let (object, surroundings) = (&scene.objects[k], &scene.surroundings[k]);
    let neighbourhood = &scene.neighbourhoods[k];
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
        result.flags.push(RefineFlag::NoMeasuredDepth);
        return result;
    };
    let params = &scene.params;
    let context = RefineContext {
        reconstruction: &scene.reconstruction,
        face_normals: &scene.face_normals,
        surroundings,
        neighbourhood,
        intrinsics: &scene.intrinsics,
        object,
        world_from_camera,
        camera_from_world: &camera_from_world,
        measured,
        params: RefineParams {
            icp: &params.icp,
            jump_edge: &params.jump_edge,
            fpfh: &params.fpfh,
        },
    };
    match method.level() {
        RefineLevel::Projection => {}
        RefineLevel::Object => match refine_object(&context, renderer, warm_start) {
            Ok(correction) => {
                let corrected = correction.world_from_camera;
                result.refined = label_at(
                    scene,
                    renderer,
                    object,
                    &corrected.inverse(),
                    Some(measured),
                );
                result.keypoint_refinements =
                    vec![KeypointRefinement::Icp; result.refined.keypoints.len()];
                result.corrected_world_from_camera =
                    Some(crate::model::pose::pose_to_rows(&corrected));
                result.icp = Some(correction.icp);
            }
            Err(flag) => result.flags.push(flag),
        },
        RefineLevel::Keypoint => {
            match refine_keypoints(&context, renderer, method, &result.projected) {
                Ok(outcome) => {
                    result.refined = outcome.refined;
                    result.keypoint_refinements = outcome.keypoint_refinements;
                    result.flags = outcome.flags;
                }
                Err(flag) => result.flags.push(flag),
            }
        }
    }
    result
}
