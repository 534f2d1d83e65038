//! One sequence open in the window: the recording, the annotation document, the
//! selection, the views' state and the background jobs working on it. (The panels' text
//! fields live apart, in [`crate::gui::widgets::WidgetState`].)

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use glam::DVec3;

use crate::gui::document::Document;
use crate::gui::frame_view::{FrameRequest, FrameWorker, PreparedFrame};
use crate::gui::jobs::{DriftJob, DriftSample, ExportJob, ReviewJob};
use crate::gui::picking::SurfacePicker;
use crate::gui::scene_view::{HomeView, SceneView, Trajectory};
use crate::io::annotation::ANNOTATION_FILE;
use crate::io::class_schema::ClassLibrary;
use crate::io::sequence::{OpenOptions, Sequence};
use crate::model::annotation::{AnnotatedKeypoint, AnnotatedObject, Annotation};
use crate::pipeline::{LabellingScene, PipelineParams};
use crate::pipeline::{OpenedSequence, prepare_for_labelling};
use crate::refine::RefineMethod;
use crate::review::Review;

pub use crate::model::keypoint_list::KEYPOINT_NAMES_KEY;

/// Textures of the frame shown.
#[derive(Default)]
pub struct FrameTextures {
    /// Colour image.
    pub rgb: Option<egui::TextureHandle>,
    /// Reconstruction rendered at the frame's pose.
    pub rendered: Option<egui::TextureHandle>,
    /// Measured depth.
    pub depth: Option<egui::TextureHandle>,
}

/// An open sequence.
pub struct Session {
    /// Its folder.
    pub root: PathBuf,
    /// The recording.
    pub sequence: Arc<Sequence>,
    /// Reconstruction and objects as the pipeline sees them.
    pub scene: LabellingScene,
    /// The annotation being edited.
    pub document: Document,
    /// Colour of each face, for flat shading.
    pub face_colors: Option<Vec<[u8; 3]>>,
    /// Ray casting on the reconstruction, once its BVH is built.
    pub picker: Arc<OnceLock<SurfacePicker>>,
    /// The 3D view.
    pub scene_view: SceneView,
    /// The trajectory drawn in the 3D view.
    pub trajectory: Trajectory,
    /// Prepares frames.
    pub frame_worker: FrameWorker,
    /// Frame shown in the frame view.
    pub frame: usize,
    /// Whether frames advance by themselves.
    pub playing: bool,
    /// Seconds of playback not yet turned into frames.
    pub play_accumulator_s: f64,
    /// Time between the last two frames the window drew back to back, ms: how often the
    /// picture really changes while the user drags, scrubs or plays (input to pixels,
    /// whatever part is slow). `None` until two frames came within a second.
    pub frame_interval_ms: Option<f64>,
    /// Show the surface a transfer found, from the other recording, over the 3D view.
    pub show_transfer_surface: bool,
    /// Refinement shown in the frame view.
    pub method: RefineMethod,
    /// The latest prepared frame.
    pub prepared: Option<PreparedFrame>,
    /// Its textures.
    pub textures: FrameTextures,
    /// The object keypoints are placed on.
    pub active_object: Option<usize>,
    /// Selected keypoint: (object, index in its keypoint list).
    pub selected: Option<(usize, usize)>,
    /// The keypoint (object, index) whose last rename was refused, and why (shown under
    /// the rename field while it is selected, until the next rename).
    pub rename_problem: Option<((usize, usize), String)>,
    /// The keypoint to place next when the user picked one out of order.
    pub armed: Option<String>,
    /// What the last click in the 3D view did, in words: what a Shift+click snapped to, or
    /// that a click missed the surface.
    pub click_note: Option<String>,
    /// What the last "Save class" did, in words.
    pub class_message: Option<String>,
    /// Draw the classes' skeletons and the keypoints' names in both views.
    pub show_skeleton: bool,
    /// The keypoint being dragged: (object, keypoint, where, the surface normal there).
    pub dragged: Option<(usize, usize, DVec3, DVec3)>,
    /// Export in progress.
    pub export: Option<ExportJob>,
    /// What the last export did, in words.
    pub export_message: Option<String>,
    /// Objects that lack keypoints, in words, when an export was asked for: the panel
    /// asks whether to export anyway.
    pub export_warning: Option<String>,
    /// Drift analysis in progress or done.
    pub drift: Option<DriftJob>,
    /// Its result.
    pub drift_samples: Option<Vec<DriftSample>>,
    /// Review in progress.
    pub review: Option<ReviewJob>,
    /// Its result.
    pub review_result: Option<Arc<Review>>,
    /// Why it failed.
    pub review_error: Option<String>,
    /// Keypoints being looked for in another recording.
    pub transfer: Option<crate::gui::jobs::TransferJob>,
    /// What that found.
    pub transfer_offer: Option<Arc<crate::gui::jobs::TransferOffer>>,
    /// The placement of the offer in the annotation now, if one is.
    pub transfer_used: Option<usize>,
    /// What the last transfer did or why it failed, in words.
    pub transfer_message: Option<String>,
    /// Points being matched by hand on both surfaces to place the transferred object.
    pub point_fix: Option<crate::gui::point_fix::PointFix>,
    /// Reference keypoints to draw on a frame opened from the review: (frame, pixels).
    pub reference_overlay: Option<(usize, crate::gui::frame_view::NamedPixels)>,
    /// Problems found while opening, in words.
    pub problems: Vec<String>,
}

impl Session {
    /// Opens the sequence in `root` with its `annotation.json`, as the export opens it.
    pub fn open(root: &Path, library: &ClassLibrary, ctx: &egui::Context) -> anyhow::Result<Self> {
        let document = Document::open(&root.join(ANNOTATION_FILE))?;
        let OpenedSequence {
            sequence, scene, ..
        } = prepare_for_labelling(
            root,
            document.annotation().clone(),
            &OpenOptions::default(),
            library,
            PipelineParams::default(),
        )?;
        let picker = Arc::new(OnceLock::new());
        {
            let picker = Arc::clone(&picker);
            let reconstruction = Arc::clone(&scene.reconstruction);
            let ctx = ctx.clone();
            std::thread::Builder::new()
                .name("kpa-bvh".to_owned())
                .spawn(move || {
                    let _ = picker.set(SurfacePicker::new(&reconstruction));
                    ctx.request_repaint();
                })?;
        }
        let poses: Vec<glam::DAffine3> = sequence
            .frames
            .iter()
            .filter_map(|f| f.world_from_camera)
            .collect();
        let first_camera = sequence
            .labelable_frames()
            .next()
            .and_then(|(_, frame)| frame.world_from_camera)
            .or_else(|| poses.first().copied())
            .map(|pose| {
                (
                    pose,
                    scene_distance_m(&sequence, &scene.reconstruction, &pose),
                )
            });
        let scene_view = SceneView::new(
            &scene.reconstruction,
            HomeView {
                focus_m: document.annotation().keypoint_bounds_m(),
                up: scene_up(&poses),
                first_camera,
            },
        );
        let trajectory = Trajectory {
            stride: (poses.len() / 40).max(1),
            poses,
            current: None,
            intrinsics: Some(sequence.intrinsics.value),
        };
        let mut problems: Vec<String> = sequence.problems.iter().map(ToString::to_string).collect();
        if sequence.labelable_frames().next().is_none() {
            problems.push("no frame has both images and a pose: nothing to label".to_owned());
        }
        let sequence = Arc::new(sequence);
        let frame_worker = FrameWorker::start(
            Arc::clone(&sequence),
            scene.clone(),
            library.clone(),
            ctx.clone(),
        );
        let first_frame = sequence.labelable_frames().next().map_or(0, |(i, _)| i);
        let annotation = document.annotation().clone();
        let face_colors = crate::gui::shading::face_colors(&scene.reconstruction);
        Ok(Self {
            root: root.to_owned(),
            sequence,
            scene,
            face_colors,
            document,
            picker,
            scene_view,
            trajectory,
            frame_worker,
            frame: first_frame,
            playing: false,
            play_accumulator_s: 0.0,
            method: RefineMethod::Icp,
            prepared: None,
            textures: FrameTextures::default(),
            active_object: (!annotation.objects.is_empty()).then_some(0),
            selected: None,
            rename_problem: None,
            armed: None,
            click_note: None,
            class_message: None,
            show_skeleton: true,
            dragged: None,
            export: None,
            export_message: None,
            export_warning: None,
            frame_interval_ms: None,
            show_transfer_surface: true,
            drift: None,
            drift_samples: None,
            review: None,
            review_result: None,
            review_error: None,
            transfer: None,
            transfer_offer: None,
            transfer_used: None,
            transfer_message: None,
            point_fix: None,
            reference_overlay: None,
            problems,
        })
    }

    /// Puts the 3D view at the camera of the frame shown, if it has a pose.
    pub fn view_from_frame_camera(&mut self) {
        let Some(pose) = self
            .sequence
            .frames
            .get(self.frame)
            .and_then(|f| f.world_from_camera)
        else {
            return;
        };
        let distance_m = scene_distance_m(&self.sequence, &self.scene.reconstruction, &pose);
        self.scene_view.view_from(&pose, distance_m);
    }

    /// Asks the worker for the frame shown, if it is not what it has.
    pub fn request_frame(&mut self) {
        if self.frame_worker.last_request()
            == Some((self.frame, self.method, self.document.revision()))
        {
            return;
        }
        self.frame_worker.request(FrameRequest {
            frame: self.frame,
            method: self.method,
            annotation: Arc::new(self.document.annotation().clone()),
            revision: self.document.revision(),
        });
    }

    /// Keeps the pipeline's objects in step with the document.
    pub fn sync_scene(&mut self, library: &ClassLibrary, synced_revision: &mut u64) {
        if *synced_revision != self.document.revision() {
            self.scene
                .set_annotation(self.document.annotation(), library);
            *synced_revision = self.document.revision();
        }
    }

    /// Keypoint names of object `object`: its schema's, the ones typed in for a user
    /// class, then any placed keypoint not among them.
    #[must_use]
    pub fn keypoint_names(&self, library: &ClassLibrary, object: usize) -> Vec<String> {
        let Some(o) = self.document.annotation().objects.get(object) else {
            return Vec::new();
        };
        keypoint_names_of(o, library)
    }

    /// The name the next click places on the active object.
    #[must_use]
    pub fn next_keypoint(&self, library: &ClassLibrary) -> Option<String> {
        let object = self.active_object?;
        let o = self.document.annotation().objects.get(object)?;
        let placed = |name: &str| o.keypoints.iter().any(|k| k.name == name);
        if let Some(armed) = &self.armed
            && !placed(armed)
        {
            return Some(armed.clone());
        }
        self.keypoint_names(library, object)
            .into_iter()
            .find(|n| !placed(n))
    }

    /// Places the next keypoint at `position_m` with outward `normal`; false when there
    /// is nothing to place.
    pub fn place_keypoint(
        &mut self,
        library: &ClassLibrary,
        position_m: DVec3,
        normal: DVec3,
    ) -> bool {
        let (Some(object), Some(name)) = (self.active_object, self.next_keypoint(library)) else {
            return false;
        };
        let normal = self.keypoint_normal(position_m, normal);
        self.document.edit(|a| {
            a.objects[object].keypoints.push(AnnotatedKeypoint {
                name,
                position_m: position_m.to_array(),
                normal,
                extra: serde_json::Map::new(),
            });
        });
        self.armed = None;
        self.selected = Some((
            object,
            self.document.annotation().objects[object].keypoints.len() - 1,
        ));
        true
    }

    /// The normal to save for a keypoint placed at `position_m` on a face with normal
    /// `hit_normal`: that normal where the surface around the point (the radius of the
    /// visibility's normal test) is flat, nothing at an edge or a corner, where one face's
    /// normal would not describe the keypoint (the labels then read every face there).
    #[must_use]
    pub fn keypoint_normal(&self, position_m: DVec3, hit_normal: DVec3) -> Option<[f64; 3]> {
        let surface = crate::geometry::keypoint_normals::keypoint_surface(
            &self.scene.reconstruction,
            position_m,
            self.scene.params.visibility.min_normal_radius_m,
        );
        (surface.directions.len() <= 1).then(|| hit_normal.to_array())
    }

    /// Moves the keypoint being dragged to `position_m` with `normal`, within the drag's
    /// undo step.
    pub fn move_dragged(&mut self, position_m: DVec3, normal: Option<[f64; 3]>) {
        let Some((object, keypoint, ..)) = self.dragged else {
            return;
        };
        self.document.update_gesture(|a| {
            if let Some(k) = a
                .objects
                .get_mut(object)
                .and_then(|o| o.keypoints.get_mut(keypoint))
            {
                k.position_m = position_m.to_array();
                k.normal = normal;
            }
        });
    }

    /// The feature a Shift+click at `position_m` snaps to (within twice the normal test's
    /// radius), saying what it found in `click_note`; the click itself when nothing is near.
    pub fn snap(&mut self, position_m: DVec3) -> DVec3 {
        use crate::geometry::snapping::snap_to_feature;
        let radius_m = 2.0 * self.scene.params.visibility.min_normal_radius_m;
        if let Some(snap) = snap_to_feature(&self.scene.reconstruction, position_m, radius_m) {
            self.click_note = Some(format!(
                "snapped to the {} {:.1} mm from the click",
                snap.kind.words(),
                1000.0 * snap.distance_m
            ));
            snap.position_m
        } else {
            self.click_note = Some(format!(
                "nothing to snap to within {:.0} mm",
                1000.0 * radius_m
            ));
            position_m
        }
    }

    /// Adds an object of `class` with a fresh instance name; returns its index.
    pub fn add_object(&mut self, class: &str, keypoint_names: Option<Vec<String>>) -> usize {
        let annotation = self.document.annotation();
        let instance = unique_instance(annotation, class);
        self.document.edit(|a| {
            let mut extra = serde_json::Map::new();
            if let Some(names) = keypoint_names {
                extra.insert(KEYPOINT_NAMES_KEY.to_owned(), serde_json::json!(names));
            }
            a.objects.push(AnnotatedObject {
                class: class.to_owned(),
                instance,
                keypoints: Vec::new(),
                extra,
            });
        });
        let index = self.document.annotation().objects.len() - 1;
        self.active_object = Some(index);
        self.selected = None;
        index
    }

    /// Deletes the selected keypoint.
    pub fn delete_selected(&mut self) {
        if let Some((object, keypoint)) = self.selected.take() {
            self.document.edit(|a| {
                if let Some(o) = a.objects.get_mut(object)
                    && keypoint < o.keypoints.len()
                {
                    o.keypoints.remove(keypoint);
                }
            });
        }
    }

    /// Drops selections that an undo or redo left pointing at nothing.
    pub fn fix_selection(&mut self) {
        let annotation = self.document.annotation();
        if self
            .active_object
            .is_some_and(|o| o >= annotation.objects.len())
        {
            self.active_object = annotation.objects.len().checked_sub(1);
        }
        if let Some((o, k)) = self.selected
            && annotation
                .objects
                .get(o)
                .is_none_or(|ob| k >= ob.keypoints.len())
        {
            self.selected = None;
        }
    }

    /// Frames of the recording.
    #[must_use]
    pub fn frame_count(&self) -> usize {
        self.sequence.frames.len()
    }
}

/// Keypoint names of an annotated object (see [`Session::keypoint_names`]).
#[must_use]
pub fn keypoint_names_of(object: &AnnotatedObject, library: &ClassLibrary) -> Vec<String> {
    crate::model::keypoint_list::KeypointList::of(object, library.get(&object.class)).shown()
}

/// `class-1`, `class-2`, … whichever is free.
fn unique_instance(annotation: &Annotation, class: &str) -> String {
    // One of the first n + 1 names is free when there are n objects.
    (1..=annotation.objects.len() + 1)
        .map(|i| format!("{class}-{i}"))
        .find(|name| annotation.objects.iter().all(|o| &o.instance != name))
        .unwrap_or_else(|| class.to_owned())
}

/// How far in front of a camera at `world_from_camera` the recorded scene lies, metres:
/// the recording's median depth, else the depth of the reconstruction's centre.
fn scene_distance_m(
    sequence: &Sequence,
    reconstruction: &crate::model::Reconstruction,
    world_from_camera: &glam::DAffine3,
) -> f64 {
    sequence.median_depth_m.unwrap_or_else(|| {
        reconstruction.bounding_box_m().map_or(1.0, |(lo, hi)| {
            let centre = (lo.as_dvec3() + hi.as_dvec3()) * 0.5;
            world_from_camera
                .inverse()
                .transform_point3(centre)
                .z
                .max(0.3)
        })
    })
}

/// The scene's up direction: the mean of the cameras' "up" (−y) axes, as people hold
/// cameras upright; world z when there are no poses.
#[must_use]
pub fn scene_up(poses: &[glam::DAffine3]) -> DVec3 {
    let sum: DVec3 = poses.iter().map(|p| -(p.matrix3 * DVec3::Y)).sum();
    sum.try_normalize().unwrap_or(DVec3::Z)
}

/// A reference labels file that comes with the sequence (synthetic sequences have manual
/// labels), to offer in the review panel.
#[must_use]
pub fn default_reference(root: &Path) -> Option<PathBuf> {
    [
        "synthetic/manual_labels.coco.json",
        "manual_labels.coco.json",
    ]
    .iter()
    .map(|p| root.join(p))
    .find(|p| p.is_file())
}
