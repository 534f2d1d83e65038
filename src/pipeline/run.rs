//! The labelling run: which frames of a sequence are labelled, why the others are not,
//! and each frame's labels in its colour image, in frame order. The export, the review,
//! the refinement's measurements and the window's frame view all label through here, so
//! that a frame gets the same labels whoever asks.
//!
//! Frames are labelled in runs of [`WARM_RUN_FRAMES`] consecutive frames of a selection:
//! within a run each frame's ICP starts from the correction of the frame before
//! ([`WarmStarts`]); each run's first frame searches from the trajectory's pose. Runs
//! begin at fixed places of the selection (every [`WARM_RUN_FRAMES`]-th frame of it), so
//! the labels are the same whatever the number of threads, and a frame's labels depend
//! only on the frames of its own run.

use std::path::{Path, PathBuf};

use glam::DAffine3;
use rayon::prelude::*;

use crate::geometry::render::Renderer;
use crate::io::sequence::{FrameUnusable, ImageSource, Sequence};
use crate::model::{Intrinsics, RgbImage};
use crate::pipeline::colour_image::move_to_colour_image;
use crate::pipeline::skip::{FrameSkip, SkipCounts, SkipReason};
use crate::pipeline::{LabellingScene, ObjectResult, WARM_RUN_FRAMES, WarmStarts};
use crate::refine::RefineMethod;

/// The frames a run labels, and how many of the others it passes over, per reason.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FrameSelection {
    /// Frames to label, in order.
    pub frames: Vec<usize>,
    /// Frames of the sequence passed over (every `every`-th considered), per reason.
    pub skipped: SkipCounts,
}

/// Every `every`-th frame of `sequence` that can be labelled: it has its image files, a
/// readable depth image as far as the listing knows, a pose and a colour image. The others
/// are counted by reason.
#[must_use]
pub fn select_frames(sequence: &Sequence, every: usize) -> FrameSelection {
    let every = every.max(1);
    let mut selection = FrameSelection::default();
    for (index, frame) in sequence.frames.iter().enumerate() {
        if index % every != 0 {
            continue;
        }
        let reason = if let Some(unusable) = &frame.unusable {
            Some(match unusable {
                FrameUnusable::MissingFile(_) => SkipReason::MissingImage,
                FrameUnusable::UnreadableDepth(_) => SkipReason::UnreadableDepth,
            })
        } else if frame.world_from_camera.is_none() {
            Some(SkipReason::NoPose)
        } else if frame.rgb.is_none() {
            Some(SkipReason::NoColourImage)
        } else {
            None
        };
        match reason {
            Some(reason) => *selection.skipped.entry(reason).or_default() += 1,
            None => selection.frames.push(index),
        }
    }
    selection
}

/// The colour image a frame's labels are for.
#[derive(Debug, Clone, PartialEq)]
pub enum ColourImage {
    /// An image file, relative to the sequence folder.
    File(PathBuf),
    /// A frame of a `.klg` log, which has no image file: its pixels, decoded.
    Decoded(RgbImage),
}

/// One frame's labels.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameLabels {
    /// 0-based frame of the sequence.
    pub frame: usize,
    /// The trajectory's pose of the frame's depth image.
    pub world_from_camera: DAffine3,
    /// Per object of the scene, in its order: projected and refined labels in the colour
    /// image, and what refinement did (the corrected pose is the depth image's).
    pub objects: Vec<ObjectResult>,
    /// The colour image the labels are for.
    pub colour: ColourImage,
}

/// What became of one frame of a run.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameOutcome {
    /// The frame was labelled.
    Labelled(FrameLabels),
    /// The frame could not be labelled.
    Skipped(FrameSkip),
}

/// Labels `frames` of `sequence` (a selection, or a whole number of its runs from the
/// start of one, in order) with `method`: runs of [`WARM_RUN_FRAMES`] frames in order,
/// the runs in parallel. One outcome per frame, in the order given.
#[must_use]
pub fn label_frames(
    sequence: &Sequence,
    scene: &LabellingScene,
    frames: &[usize],
    method: RefineMethod,
) -> Vec<FrameOutcome> {
    let runs: Vec<Vec<FrameOutcome>> = frames
        .par_chunks(WARM_RUN_FRAMES)
        .map_init(Renderer::new, |renderer, run| {
            let mut warm = WarmStarts::new();
            run.iter()
                .map(|&index| {
                    match label_sequence_frame(sequence, scene, renderer, &mut warm, index, method)
                    {
                        Ok(labels) => FrameOutcome::Labelled(labels),
                        Err(skip) => {
                            warm.clear();
                            FrameOutcome::Skipped(skip)
                        }
                    }
                })
                .collect()
        })
        .collect();
    runs.into_iter().flatten().collect()
}

/// The runs of `selection` (consecutive [`WARM_RUN_FRAMES`] of its frames from its first)
/// that hold a frame `wanted` says yes to, joined in order: labelling them with
/// [`label_frames`] gives those frames exactly the labels a run over the whole selection
/// gives them.
#[must_use]
pub fn runs_holding(selection: &[usize], wanted: impl Fn(usize) -> bool) -> Vec<usize> {
    selection
        .chunks(WARM_RUN_FRAMES)
        .filter(|run| run.iter().any(|&frame| wanted(frame)))
        .flatten()
        .copied()
        .collect()
}

/// Decodes frame `index`, labels it (warm-started from the run's frames before) and moves
/// its labels to its colour image.
fn label_sequence_frame(
    sequence: &Sequence,
    scene: &LabellingScene,
    renderer: &mut Renderer,
    warm: &mut WarmStarts,
    index: usize,
    method: RefineMethod,
) -> Result<FrameLabels, FrameSkip> {
    let skip = |reason: SkipReason, detail: String| FrameSkip { reason, detail };
    let frame = &sequence.frames[index];
    let measured = sequence
        .load_depth(index)
        .map_err(|e| skip(SkipReason::UnreadableDepth, e.to_string()))?;
    let world_from_camera = frame
        .world_from_camera
        .ok_or_else(|| skip(SkipReason::NoPose, format!("frame {index}: no pose")))?;
    let colour = match &frame.rgb {
        Some(ImageSource::File(path)) => {
            check_colour_image(&sequence.root.join(path), &scene.intrinsics)
                .map_err(|e| skip(SkipReason::UnreadableColour, e.to_string()))?;
            ColourImage::File(path.clone())
        }
        Some(ImageSource::Klg(_)) => ColourImage::Decoded(
            sequence
                .load_rgb(index)
                .map_err(|e| skip(SkipReason::UnreadableColour, e.to_string()))?
                .ok_or_else(|| {
                    skip(
                        SkipReason::NoColourImage,
                        format!("frame {index}: no colour image"),
                    )
                })?,
        ),
        None => {
            return Err(skip(
                SkipReason::NoColourImage,
                format!("frame {index}: no colour image"),
            ));
        }
    };
    let mut objects =
        warm.label_frame(scene, renderer, &world_from_camera, Some(&measured), method);
    // Labels are for the colour image, which may have been taken at another time.
    move_to_colour_image(
        scene,
        renderer,
        &mut objects,
        &world_from_camera,
        &frame.colour_from_depth_camera,
    );
    Ok(FrameLabels {
        frame: index,
        world_from_camera,
        objects,
        colour,
    })
}

/// A frame's colour image cannot carry its labels.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ColourImageError {
    /// The image's header cannot be read.
    #[error("{}: {message}", path.display())]
    Unreadable {
        /// The image.
        path: PathBuf,
        /// What the reader said.
        message: String,
    },
    /// The image is not of the depth images' size.
    #[error("{}: the colour image is {width_px}×{height_px} px, the depth images {depth_width_px}×{depth_height_px} px", path.display())]
    WrongSize {
        /// The image.
        path: PathBuf,
        /// Its width.
        width_px: u32,
        /// Its height.
        height_px: u32,
        /// The depth images' width.
        depth_width_px: u32,
        /// The depth images' height.
        depth_height_px: u32,
    },
}

/// The labels refer to the frame's colour image: it must be readable and of the depth
/// images' size (read from its header, not decoded).
pub fn check_colour_image(path: &Path, intrinsics: &Intrinsics) -> Result<(), ColourImageError> {
    let unreadable = |message: String| ColourImageError::Unreadable {
        path: path.to_owned(),
        message,
    };
    let (width_px, height_px) = image::ImageReader::open(path)
        .and_then(image::ImageReader::with_guessed_format)
        .map_err(|e| unreadable(e.to_string()))?
        .into_dimensions()
        .map_err(|e| unreadable(format!("unreadable image header: {e}")))?;
    if (width_px, height_px) != (intrinsics.width_px, intrinsics.height_px) {
        return Err(ColourImageError::WrongSize {
            path: path.to_owned(),
            width_px,
            height_px,
            depth_width_px: intrinsics.width_px,
            depth_height_px: intrinsics.height_px,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_runs_holding_a_frame_are_whole_runs_of_the_selection() {
        let selection: Vec<usize> = (0..20).map(|i| 2 * i + 1).collect();
        // Frame 17 is the 9th of the selection: the second run, its 8 frames.
        assert_eq!(runs_holding(&selection, |f| f == 17), selection[8..16]);
        // The last run is short, and comes last.
        assert_eq!(
            runs_holding(&selection, |f| f == 1 || f == 39),
            [&selection[..8], &selection[16..]].concat()
        );
        assert!(runs_holding(&selection, |f| f == 2).is_empty());
    }
}
