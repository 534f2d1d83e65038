//! How close each refinement method comes to the true labels of a synthetic sequence:
//! pixel error statistics for all, visible and occluded keypoints (by the truth's flags),
//! visibility agreement, and frames that refinement made worse without flagging them.
//! The statistics are the review's ([`DistanceStats`]), with its percentile rule.

use crate::pipeline::colour_image::label_colour_image;
use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::geometry::render::Renderer;
use crate::io::coco::read_coco;
use crate::io::sequence::OpenOptions;
use crate::model::labels::Visibility;
use crate::pipeline::run::{FrameOutcome, label_frames, select_frames};
use crate::pipeline::{ObjectResult, OpenedSequence, PipelineParams, open_for_labelling};
use crate::refine::RefineMethod;
use crate::review::DistanceStats;

/// One method's accuracy on a sequence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodAccuracy {
    /// The method.
    pub method: RefineMethod,
    /// All keypoints in the image (truth flag 1 or 2).
    pub all: DistanceStats,
    /// Truly visible keypoints.
    pub visible: DistanceStats,
    /// Truly occluded keypoints.
    pub occluded: DistanceStats,
    /// Fraction of keypoints whose COCO flag equals the truth's.
    pub visibility_agreement: f64,
    /// Frames the method flagged (refinement not applied).
    pub flagged_frames: usize,
    /// Frames whose mean error grew by more than 1 px over plain projection without a flag.
    pub worse_unflagged_frames: usize,
    /// Frames evaluated.
    pub frames: usize,
}

/// Errors and flag agreement collected for one method.
#[derive(Debug, Clone, Default)]
struct Tally {
    visible: Vec<f64>,
    occluded: Vec<f64>,
    agree: usize,
    total: usize,
}

/// Evaluation failed to read its inputs.
#[derive(Debug, thiserror::Error)]
pub enum AccuracyError {
    /// The true labels.
    #[error(transparent)]
    Truth(#[from] crate::io::coco::CocoError),
    /// The sequence.
    #[error(transparent)]
    Open(#[from] crate::pipeline::OpenError),
}

/// Evaluates `methods` on a `kpa synth` sequence, labelling with its estimated (drifting)
/// trajectory and comparing with `synthetic/true_labels.coco.json`.
pub fn evaluate_synthetic(
    folder: &Path,
    methods: &[RefineMethod],
    params: PipelineParams,
) -> Result<Vec<MethodAccuracy>, AccuracyError> {
    let truth = read_coco(&folder.join("synthetic/true_labels.coco.json"))?;
    let OpenedSequence {
        sequence, scene, ..
    } = open_for_labelling(folder, None, &OpenOptions::default(), params)?;
    let mut per_method: Vec<Tally> = vec![Tally::default(); methods.len()];
    let mut baseline_frame_error: Vec<Option<f64>> = Vec::new();
    let mut frame_errors: Vec<Vec<Option<f64>>> = vec![Vec::new(); methods.len()];
    let mut frame_flagged: Vec<Vec<bool>> = vec![Vec::new(); methods.len()];
    // Every frame the export labels, labelled as the export labels it (its labelling run:
    // warm-started runs, labels in the colour image, as the truth is): what is measured
    // is what `kpa --export` writes.
    let selection = select_frames(&sequence, 1).frames;
    let labelled: Vec<BTreeMap<usize, Vec<ObjectResult>>> = methods
        .iter()
        .map(|method| {
            label_frames(&sequence, &scene, &selection, *method)
                .into_iter()
                .filter_map(|outcome| match outcome {
                    FrameOutcome::Labelled(labels) => Some((labels.frame, labels.objects)),
                    FrameOutcome::Skipped(_) => None,
                })
                .collect()
        })
        .collect();
    for &index in &selection {
        let Some(per_method_results) = labelled
            .iter()
            .map(|per_frame| per_frame.get(&index))
            .collect::<Option<Vec<&Vec<ObjectResult>>>>()
        else {
            continue;
        };
        let Some(expected) = truth
            .annotations
            .iter()
            .find(|a| a.image_id == index as u64 + 1)
        else {
            continue;
        };
        let mut baseline = None;
        for (m, method) in methods.iter().enumerate() {
            let Some(result) = per_method_results[m].first() else {
                continue;
            };
            let Tally {
                visible,
                occluded,
                agree,
                total,
            } = &mut per_method[m];
            let mut errors = Vec::new();
            for (j, keypoint) in result.refined.keypoints.iter().enumerate() {
                let expected_keypoint = expected.keypoints[j];
                let flag = expected_keypoint.visibility.flag();
                let kpa_flag = keypoint.map_or(0, |k| k.visibility.coco_flag());
                *total += 1;
                *agree += usize::from(kpa_flag == flag);
                let Some(pixel) = keypoint.and_then(|k| k.pixel) else {
                    continue;
                };
                if flag > 0 {
                    let e = (pixel[0] - expected_keypoint.x_px)
                        .hypot(pixel[1] - expected_keypoint.y_px);
                    errors.push(e);
                    if flag == 2 {
                        visible.push(e);
                    } else {
                        occluded.push(e);
                    }
                }
            }
            let mean =
                (!errors.is_empty()).then(|| errors.iter().sum::<f64>() / errors.len() as f64);
            if *method == RefineMethod::None {
                baseline = mean;
            }
            frame_errors[m].push(mean);
            frame_flagged[m].push(!result.flags.is_empty());
        }
        baseline_frame_error.push(baseline);
    }
    Ok(methods
        .iter()
        .enumerate()
        .map(|(m, method)| {
            let Tally {
                visible,
                occluded,
                agree,
                total,
            } = &per_method[m];
            let all: Vec<f64> = visible.iter().chain(occluded).copied().collect();
            let flagged = frame_flagged[m].iter().filter(|f| **f).count();
            let worse = frame_errors[m]
                .iter()
                .zip(&baseline_frame_error)
                .zip(&frame_flagged[m])
                .filter(|((e, b), flagged)| {
                    !**flagged && matches!((e, b), (Some(e), Some(b)) if *e > *b + crate::review::reference_check::WORSE_MARGIN_PX)
                })
                .count();
            MethodAccuracy {
                method: *method,
                all: DistanceStats::of(&all),
                visible: DistanceStats::of(visible),
                occluded: DistanceStats::of(occluded),
                visibility_agreement: *agree as f64 / (*total).max(1) as f64,
                flagged_frames: flagged,
                worse_unflagged_frames: worse,
                frames: frame_errors[m].len(),
            }
        })
        .collect())
}

/// How kpa's visibility flags compare with a synthetic sequence's truth.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct VisibilityAgreement {
    /// Keypoint slots compared (every keypoint of every frame with a truth).
    pub slots: usize,
    /// Slots whose COCO flag equals the truth's.
    pub agree: usize,
    /// Visible in truth, occluded (v = 1) in kpa's labels.
    pub visible_called_occluded: usize,
    /// Occluded in truth, visible in kpa's labels.
    pub occluded_called_visible: usize,
    /// Of the slots visible in truth that kpa called occluded, those it called occluded
    /// by the model (the z-buffer test) rather than by their own surface.
    pub visible_called_occluded_by_model: usize,
}

impl VisibilityAgreement {
    /// The fraction of slots that agree.
    #[must_use]
    pub fn fraction(&self) -> f64 {
        self.agree as f64 / self.slots.max(1) as f64
    }
}

/// Labels a `kpa synth` sequence at its true poses (`groundtruth.txt`), without
/// refinement, and compares each keypoint's visibility flag with the ray-cast truth of
/// `synthetic/true_labels.coco.json`: what the visibility tests alone get right.
pub fn evaluate_visibility(
    folder: &Path,
    params: PipelineParams,
) -> Result<VisibilityAgreement, AccuracyError> {
    let truth = read_coco(&folder.join("synthetic/true_labels.coco.json"))?;
    let options = OpenOptions {
        trajectory: Some(folder.join("groundtruth.txt")),
        ..Default::default()
    };
    let OpenedSequence {
        sequence, scene, ..
    } = open_for_labelling(folder, None, &options, params)?;
    let mut renderer = Renderer::new();
    let mut tally = VisibilityAgreement::default();
    for (index, frame) in sequence.frames.iter().enumerate() {
        let (Some(world_from_camera), Some(expected)) = (
            frame.world_from_camera,
            truth
                .annotations
                .iter()
                .find(|a| a.image_id == index as u64 + 1),
        ) else {
            continue;
        };
        let measured = sequence.load_depth(index).ok();
        let results = label_colour_image(
            &scene,
            &mut renderer,
            &world_from_camera,
            &frame.colour_from_depth_camera,
            measured.as_ref(),
            RefineMethod::None,
        );
        let Some(result) = results.first() else {
            continue;
        };
        for (keypoint, truth) in result.refined.keypoints.iter().zip(&expected.keypoints) {
            let flag = keypoint.map_or(0, |k| k.visibility.coco_flag());
            let true_flag = truth.visibility.flag();
            tally.slots += 1;
            tally.agree += usize::from(flag == true_flag);
            tally.visible_called_occluded += usize::from(true_flag == 2 && flag == 1);
            tally.visible_called_occluded_by_model += usize::from(
                true_flag == 2
                    && keypoint.is_some_and(|k| k.visibility == Visibility::OccludedByModel),
            );
            tally.occluded_called_visible += usize::from(true_flag == 1 && flag == 2);
        }
    }
    Ok(tally)
}
