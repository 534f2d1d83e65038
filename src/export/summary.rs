//! What a labelling run did with one sequence: the summary line's facts and
//! `summary.json`.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::pipeline::skip::{SkipCounts, serialize_counts};

/// What a run did with one sequence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceSummary {
    /// The sequence folder, as given (`summary.json` stores it absolute, so that a
    /// review of the labels finds it from any folder).
    #[serde(serialize_with = "serialize_absolute")]
    pub sequence: PathBuf,
    /// Where its labels went (`None` when skipped; not written to `summary.json`, which
    /// lies in that folder).
    #[serde(skip)]
    pub output: Option<PathBuf>,
    /// Why the whole sequence was passed over, if it was.
    pub skipped_because: Option<String>,
    /// Frames in the sequence.
    pub frames: usize,
    /// Frames labelled.
    pub labelled: usize,
    /// Frames not labelled, by reason.
    #[serde(serialize_with = "serialize_counts")]
    pub skipped: SkipCounts,
    /// Objects not labelled, with why (unknown or duplicated keypoint names).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub refused_objects: Vec<String>,
    /// Errors found in the input while opening it (a damaged log, missing images), as
    /// `kpa info` words them: the run went on without what they concern.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub input_errors: Vec<String>,
    /// Keypoint problems labelled anyway (unplaced keypoints; with
    /// `allow_unknown_keypoints`, the dropped ones), in words.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub keypoint_warnings: Vec<String>,
    /// The trajectory's clock, when the depth images fit another `trajectory_offset_s`
    /// clearly better ([`crate::io::trajectory_clock`]): the labels then sit where the camera
    /// was a moment before or after each image.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clock_warning: Option<String>,
    /// Object-frames whose refinement was flagged (left as projected).
    pub flagged: usize,
    /// Mean ICP fitness of the refined object-frames.
    pub mean_fitness: Option<f64>,
    /// What the sequence was labelled with, so that a review of the labels labels as the
    /// run did (`None` for a sequence passed over).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub setup: Option<crate::pipeline::setup::LabellingSetup>,
    /// Frames per second of the labelling (not written to `summary.json`, which must not
    /// depend on the machine).
    #[serde(skip)]
    pub frames_per_second: f64,
}

fn serialize_absolute<S: serde::Serializer>(path: &Path, serializer: S) -> Result<S::Ok, S::Error> {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_owned());
    serializer.collect_str(&absolute.display())
}

impl SequenceSummary {
    /// The summary of `sequence` before anything is labelled.
    #[must_use]
    pub fn empty(sequence: &Path) -> Self {
        Self {
            sequence: sequence.to_owned(),
            output: None,
            skipped_because: None,
            frames: 0,
            labelled: 0,
            skipped: SkipCounts::new(),
            refused_objects: Vec::new(),
            input_errors: Vec::new(),
            keypoint_warnings: Vec::new(),
            clock_warning: None,
            flagged: 0,
            mean_fitness: None,
            setup: None,
            frames_per_second: 0.0,
        }
    }
}

/// Skip counts as the summary line lists them (`3 missing image, 25 no pose`), or
/// `none`.
#[must_use]
pub fn skip_list(skipped: &SkipCounts) -> String {
    if skipped.is_empty() {
        return "none".to_owned();
    }
    let reasons: Vec<String> = skipped
        .iter()
        .map(|(why, n)| format!("{n} {}", why.words()))
        .collect();
    reasons.join(", ")
}

/// Why a run labelled nothing, in words (`skipped: 25 no pose`), or that there was
/// nothing to label.
#[must_use]
pub fn describe_skips(skipped: &SkipCounts, frames: usize) -> String {
    if frames == 0 {
        return "the sequence has no frames".to_owned();
    }
    format!("skipped: {}", skip_list(skipped))
}
