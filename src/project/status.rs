//! Where one sequence of a project stands: how many of its keypoints are placed, whether
//! it is skipped, and whether its labels exist and are newer than its annotation.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use crate::io::annotation::{ANNOTATION_FILE, read_annotation};
use crate::io::class_schema::ClassLibrary;
use crate::model::keypoint_list::KeypointList;

/// How far the annotation is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Progress {
    /// No annotation file, or one without objects.
    NotStarted,
    /// Objects with keypoints still to place.
    InProgress {
        /// Keypoints placed, over all objects.
        placed: usize,
        /// Keypoints their classes list.
        expected: usize,
    },
    /// Every object has all its class's keypoints.
    Complete {
        /// Keypoints placed.
        placed: usize,
    },
    /// Marked as not to be labelled.
    Skipped {
        /// Why, as the user wrote it.
        reason: Option<String>,
    },
    /// The annotation file cannot be read (the error, naming the file).
    Unreadable(String),
}

/// Whether the sequence's labels exist where the project's export writes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Labels {
    /// Not exported (no `summary.json` there).
    None,
    /// Exported after the annotation's last change.
    UpToDate,
    /// Exported before the annotation's last change.
    Outdated,
}

/// One sequence's state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SequenceStatus {
    /// The sequence folder.
    pub sequence: PathBuf,
    /// The annotation's progress.
    pub progress: Progress,
    /// Its labels.
    pub labels: Labels,
}

impl SequenceStatus {
    /// Reads the state of `sequence` (its `annotation.json`) and of its labels in
    /// `labels_folder`; keypoint counts use `library`'s classes.
    #[must_use]
    pub fn read(sequence: &Path, labels_folder: &Path, library: &ClassLibrary) -> Self {
        let annotation_path = sequence.join(ANNOTATION_FILE);
        let progress = if annotation_path.is_file() {
            match read_annotation(&annotation_path) {
                Ok(annotation) if annotation.skip => Progress::Skipped {
                    reason: annotation.skip_reason,
                },
                Ok(annotation) => {
                    let (placed, expected) = annotation
                        .objects
                        .iter()
                        .map(|o| {
                            let list = KeypointList::of(o, library.get(&o.class));
                            (list.names.len() - list.unplaced.len(), list.names.len())
                        })
                        .fold((0, 0), |(p, e), (op, oe)| (p + op, e + oe));
                    if annotation.objects.is_empty() {
                        Progress::NotStarted
                    } else if placed < expected {
                        Progress::InProgress { placed, expected }
                    } else {
                        Progress::Complete { placed }
                    }
                }
                Err(error) => Progress::Unreadable(error.to_string()),
            }
        } else {
            Progress::NotStarted
        };
        let summary = labels_folder.join(crate::export::staging::OUTPUT_MARKER);
        let labels = match modified(&summary) {
            None => Labels::None,
            Some(exported) => match modified(&annotation_path) {
                Some(annotated) if annotated > exported => Labels::Outdated,
                _ => Labels::UpToDate,
            },
        };
        Self {
            sequence: sequence.to_owned(),
            progress,
            labels,
        }
    }

    /// Whether keypoints remain to be placed (not started or in progress; skipped and
    /// complete sequences are finished, an unreadable annotation is a problem to fix).
    #[must_use]
    pub fn unfinished(&self) -> bool {
        matches!(
            self.progress,
            Progress::NotStarted | Progress::InProgress { .. }
        )
    }

    /// Whether "export all" labels it: complete, and its labels missing or older than
    /// its annotation.
    #[must_use]
    pub fn wants_export(&self) -> bool {
        matches!(self.progress, Progress::Complete { .. }) && self.labels != Labels::UpToDate
    }

    /// The state in a few words, as the project list and `kpa project` show it.
    #[must_use]
    pub fn words(&self) -> String {
        let progress = match &self.progress {
            Progress::NotStarted => "not started".to_owned(),
            Progress::InProgress { placed, expected } => {
                format!("in progress, {placed} of {expected} keypoints")
            }
            Progress::Complete { placed } => format!("{placed} keypoints placed"),
            Progress::Skipped { reason: Some(r) } if !r.trim().is_empty() => {
                format!("skipped: {}", r.trim())
            }
            Progress::Skipped { .. } => "skipped".to_owned(),
            Progress::Unreadable(error) => format!("annotation unreadable: {error}"),
        };
        match (self.labels, &self.progress) {
            (_, Progress::Skipped { .. } | Progress::Unreadable(_)) | (Labels::None, _) => progress,
            (Labels::UpToDate, _) => format!("{progress}, exported"),
            (Labels::Outdated, _) => format!("{progress}, labels older than the annotation"),
        }
    }
}

fn modified(path: &Path) -> Option<SystemTime> {
    std::fs::metadata(path).and_then(|m| m.modified()).ok()
}
