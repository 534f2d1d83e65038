//! How a refinement treats frames whose pose is known: a synthetic sequence's true
//! trajectory, or a real recording's motion-capture or recorded poses. Started at the known
//! pose a correction should leave the labels where they are; started from a seeded drift
//! away from it, it should never end farther from the known pose's labels than the drifted
//! projection without flagging the frame.
//!
//! Distances are between a keypoint's pixel and the same keypoint projected at the known
//! pose, over every keypoint the known pose places in the image (visible or not); a frame's
//! distance is the mean over its keypoints.

use glam::{DAffine3, DVec3};
use rayon::prelude::*;
use serde::Serialize;

use crate::geometry::render::Renderer;
use crate::io::sequence::Sequence;
use crate::model::annotation::{AnnotatedKeypoint, AnnotatedObject, Annotation};
use crate::model::labels::ObjectLabel;
use crate::pipeline::{LabellingScene, ObjectResult, WARM_RUN_FRAMES, WarmStarts, label_frame};
use crate::refine::RefineMethod;
use crate::review::DistanceStats;

/// A frame counts as made worse when it ends more than this farther from the known
/// pose's labels than its projection was, pixels (the synthetic accuracy table's rule).
pub const WORSE_MARGIN_PX: f64 = 1.0;

/// A frame started at its known pose counts as moved beyond this, pixels.
pub const MOVED_PX: f64 = 1.0;

/// One object's outcome over a sequence.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ReferenceCheck {
    /// Frames with a known pose, measured depth and the object in view.
    pub frames: usize,
    /// Started at the known pose: frames the refinement flagged.
    pub flagged_at_reference: usize,
    /// Started at the known pose: per unflagged frame, the mean keypoint move.
    pub moves_at_reference: DistanceStats,
    /// Started at the known pose: unflagged frames moved by more than [`MOVED_PX`].
    pub moved_unflagged: usize,
    /// Those frames, in frame order, with where the refinement put their camera.
    pub moved_frames: Vec<MovedFrame>,
    /// Started from the drift: the projection's per-frame distance.
    pub drifted_projection: DistanceStats,
    /// Started from the drift: the refined per-frame distance (the projection's where
    /// flagged).
    pub drifted_refined: DistanceStats,
    /// Started from the drift: frames the refinement flagged.
    pub flagged_from_drift: usize,
    /// Started from the drift: unflagged frames more than [`WORSE_MARGIN_PX`] farther
    /// than their projection.
    pub worse_unflagged: usize,
}

/// A frame that a refinement started at its known pose moved by more than [`MOVED_PX`]
/// without a flag.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MovedFrame {
    /// The frame's index in the sequence.
    pub frame: usize,
    /// The mean keypoint move, pixels.
    pub move_px: f64,
    /// The pose the refinement gave the frame (its known pose where it has none: a
    /// keypoint-level method moves keypoints, not the camera).
    #[serde(skip)]
    pub world_from_camera: DAffine3,
}

/// The mean pixel distance between the keypoints of `labels` and of `reference` that
/// both place in the image; `None` when none does.
fn mean_distance_px(labels: &ObjectLabel, reference: &ObjectLabel) -> Option<f64> {
    let distances: Vec<f64> = labels
        .keypoints
        .iter()
        .zip(&reference.keypoints)
        .filter_map(|(a, b)| {
            let (a, b) = (a.as_ref()?.pixel?, b.as_ref()?.pixel?);
            Some((a[0] - b[0]).hypot(a[1] - b[1]))
        })
        .collect();
    (!distances.is_empty()).then(|| distances.iter().sum::<f64>() / distances.len() as f64)
}

/// How the frames of a check are labelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum FrameOrder {
    /// Each frame on its own, searching from its pose (the window's frame view).
    OneByOne,
    /// In the export's runs of [`WARM_RUN_FRAMES`] frames, each frame's ICP started from
    /// the run's last correction ([`WarmStarts`]).
    InRuns,
}

/// One frame's outcome.
struct FrameOutcome {
    /// The frame's index.
    frame: usize,
    /// Started at the known pose: the labels' move, `None` when flagged.
    moved_px: Option<f64>,
    /// Started at the known pose: the refined camera pose.
    moved_to: DAffine3,
    /// Started from the drift: the projection's distance.
    projection_px: f64,
    /// Started from the drift: the refined distance.
    refined_px: f64,
    /// Started from the drift: whether the refinement flagged the frame.
    flagged_from_drift: bool,
}

fn first(results: Vec<ObjectResult>, object: usize) -> Option<ObjectResult> {
    results.into_iter().nth(object)
}

/// Checks `method` on object `object` of `scene`, labelling frames in `order`:
/// `reference[i]` is frame `i`'s known pose and `drift[i]` the camera-frame error put on
/// it (`reference · drift`).
#[must_use]
pub fn check_against_reference(
    scene: &LabellingScene,
    sequence: &Sequence,
    object: usize,
    reference: &[Option<DAffine3>],
    drift: &[DAffine3],
    method: RefineMethod,
    order: FrameOrder,
) -> ReferenceCheck {
    let frames: Vec<usize> = (0..sequence.frames.len()).collect();
    let run_frames = match order {
        FrameOrder::OneByOne => 1,
        FrameOrder::InRuns => WARM_RUN_FRAMES,
    };
    let outcomes: Vec<FrameOutcome> = frames
        .par_chunks(run_frames)
        .map_init(Renderer::new, |renderer, run| {
            // The two starts are two runs: at the known poses, and from the drift.
            let (mut at_known, mut at_drift) = (WarmStarts::new(), WarmStarts::new());
            run.iter()
                .map(|&i| {
                    let outcome = check_frame(
                        scene,
                        sequence,
                        renderer,
                        (&mut at_known, &mut at_drift),
                        i,
                        (reference, drift),
                        (object, method),
                    );
                    if outcome.is_none() {
                        // A frame passed over ends the warm start, as in the export.
                        at_known.clear();
                        at_drift.clear();
                    }
                    outcome
                })
                .collect::<Vec<_>>()
        })
        .flatten()
        .flatten()
        .collect();
    let moves: Vec<f64> = outcomes.iter().filter_map(|o| o.moved_px).collect();
    let projection: Vec<f64> = outcomes.iter().map(|o| o.projection_px).collect();
    let refined: Vec<f64> = outcomes.iter().map(|o| o.refined_px).collect();
    let moved_frames: Vec<MovedFrame> = outcomes
        .iter()
        .filter_map(|o| {
            let move_px = o.moved_px.filter(|m| *m > MOVED_PX)?;
            Some(MovedFrame {
                frame: o.frame,
                move_px,
                world_from_camera: o.moved_to,
            })
        })
        .collect();
    ReferenceCheck {
        frames: outcomes.len(),
        flagged_at_reference: outcomes.len() - moves.len(),
        moves_at_reference: DistanceStats::of(&moves),
        moved_unflagged: moved_frames.len(),
        moved_frames,
        drifted_projection: DistanceStats::of(&projection),
        drifted_refined: DistanceStats::of(&refined),
        flagged_from_drift: outcomes.iter().filter(|o| o.flagged_from_drift).count(),
        worse_unflagged: outcomes
            .iter()
            .filter(|o| !o.flagged_from_drift && o.refined_px > o.projection_px + WORSE_MARGIN_PX)
            .count(),
    }
}

/// Frame `i` of a check: its labels at the known pose without refinement (the truth),
/// refined from the known pose and from the drifted one, each start carried by its own
/// warm starts. `None` where the frame has no known pose or depth, or the object is not
/// labelled.
fn check_frame(
    scene: &LabellingScene,
    sequence: &Sequence,
    renderer: &mut Renderer,
    (at_known, at_drift): (&mut WarmStarts, &mut WarmStarts),
    i: usize,
    (reference, drift): (&[Option<DAffine3>], &[DAffine3]),
    (object, method): (usize, RefineMethod),
) -> Option<FrameOutcome> {
    let known = reference.get(i).copied().flatten()?;
    let measured = sequence.load_depth(i).ok()?;
    let truth = first(
        label_frame(scene, renderer, &known, None, RefineMethod::None),
        object,
    )?;
    let at_reference = first(
        at_known.label_frame(scene, renderer, &known, Some(&measured), method),
        object,
    )?;
    let drifted_pose = known * drift.get(i).copied().unwrap_or(DAffine3::IDENTITY);
    let drifted = first(
        at_drift.label_frame(scene, renderer, &drifted_pose, Some(&measured), method),
        object,
    )?;
    let moved = mean_distance_px(&at_reference.refined, &truth.refined);
    let projection = mean_distance_px(&drifted.projected, &truth.refined)?;
    let refined = mean_distance_px(&drifted.refined, &truth.refined)?;
    let moved_to = at_reference
        .corrected_world_from_camera
        .map_or(known, |rows| crate::model::pose::pose_from_rows(&rows));
    Some(FrameOutcome {
        frame: i,
        moved_px: moved.filter(|_| at_reference.flags.is_empty()),
        moved_to,
        projection_px: projection,
        refined_px: refined,
        flagged_from_drift: !drifted.flags.is_empty(),
    })
}

/// [`check_against_reference`] with every frame's trajectory pose as the known one and
/// the drift of [`crate::synth::drift::drift`] drawn from `drift_seed`.
#[must_use]
pub fn check_with_seeded_drift(
    scene: &LabellingScene,
    sequence: &Sequence,
    object: usize,
    drift_seed: u64,
    method: RefineMethod,
    order: FrameOrder,
) -> ReferenceCheck {
    let reference: Vec<Option<DAffine3>> = sequence
        .frames
        .iter()
        .map(|f| f.world_from_camera)
        .collect();
    let drift = crate::synth::drift::drift(
        sequence.frames.len(),
        &mut crate::synth::random::stream(drift_seed, 3),
    );
    check_against_reference(scene, sequence, object, &reference, &drift, method, order)
}

/// An annotation whose one object's region is the box `lo_m..hi_m` (world frame): its
/// eight corners as keypoints, without saved normals, in a class of its own
/// (`region_NAME`, not a built-in one). For measuring refinement on a part of a real
/// recording nobody annotated.
#[must_use]
pub fn region_annotation(name: &str, lo_m: DVec3, hi_m: DVec3) -> Annotation {
    let keypoints = (0..8)
        .map(|i| {
            let pick = |bit: usize, a: f64, b: f64| if i & bit == 0 { a } else { b };
            AnnotatedKeypoint {
                name: format!("corner_{i}"),
                position_m: [
                    pick(1, lo_m.x, hi_m.x),
                    pick(2, lo_m.y, hi_m.y),
                    pick(4, lo_m.z, hi_m.z),
                ],
                normal: None,
                extra: serde_json::Map::new(),
            }
        })
        .collect();
    Annotation {
        objects: vec![AnnotatedObject {
            class: format!("region_{name}"),
            instance: name.to_owned(),
            keypoints,
            extra: serde_json::Map::new(),
        }],
        ..Annotation::default()
    }
}

/// The world box around what frame `frame` of `sequence` measures inside the pixel
/// rectangle `[u0, u1, v0, v1]`, between the 10th and 90th depth percentiles (so that
/// the background seen past an object's edge stays out); `None` when the frame has no
/// pose, no readable depth or no measurement there.
#[must_use]
pub fn region_seen_m(sequence: &Sequence, frame: usize, rect: [u32; 4]) -> Option<(DVec3, DVec3)> {
    let depth = sequence.load_depth(frame).ok()?;
    let k = sequence.intrinsics.value;
    let pose = sequence.frames.get(frame)?.world_from_camera?;
    let mut samples = Vec::new();
    for v in rect[2]..rect[3] {
        for u in rect[0]..rect[1] {
            if let Some(d) = depth.at(u, v) {
                samples.push((u, v, f64::from(d)));
            }
        }
    }
    let mut depths: Vec<f64> = samples.iter().map(|s| s.2).collect();
    depths.sort_by(f64::total_cmp);
    let (near, far) = (
        *depths.get(depths.len() / 10)?,
        *depths.get(depths.len() * 9 / 10)?,
    );
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for (u, v, d) in samples {
        if (near..=far).contains(&d) {
            let pixel = glam::DVec2::new(f64::from(u), f64::from(v));
            let p = pose.transform_point3(k.unproject(pixel, d));
            lo = lo.min(p);
            hi = hi.max(p);
        }
    }
    Some((lo, hi))
}
