//! Why a sequence could not be exported, in words that name the sequence and the file.

use std::path::PathBuf;

use crate::export::staging::StagingError;
use crate::export::summary::describe_skips;
use crate::export::writer::WriteError;
use crate::pipeline::OpenError;
use crate::pipeline::skip::SkipCounts;

/// A sequence could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// No annotation.
    #[error(transparent)]
    Annotation(#[from] crate::io::annotation::AnnotationError),
    /// The sequence or its reconstruction could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The output folder.
    #[error(transparent)]
    Staging(#[from] StagingError),
    /// A writer.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The run was cancelled; nothing was written.
    #[error("{0}: export cancelled, nothing written")]
    Cancelled(PathBuf),
    /// No frame could be labelled: the run failed, and labels already there are kept.
    #[error("{}: no frame was labelled ({}); nothing written, existing labels kept", sequence.display(), describe_skips(skipped, *frames))]
    NothingLabelled {
        /// The sequence.
        sequence: PathBuf,
        /// Frames in it.
        frames: usize,
        /// Why each frame was passed over.
        skipped: SkipCounts,
    },
    /// The output folder would replace, hold or lie among a sequence's own files.
    #[error("{}: the output folder {} {relation} the sequence {}; choose another --out", sequence.display(), destination.display(), other.display())]
    OutputOverlapsSequence {
        /// The sequence exported.
        sequence: PathBuf,
        /// Its output folder.
        destination: PathBuf,
        /// How they overlap, in words.
        relation: &'static str,
        /// The sequence it overlaps (this one or another of the run).
        other: PathBuf,
    },
    /// The intrinsics the sequence asks for are unusable: labels would be wrong.
    #[error("{}: {problems}; fix the calibration (kpa info lists it), nothing written", sequence.display())]
    Intrinsics {
        /// The sequence.
        sequence: PathBuf,
        /// What is wrong, as `kpa info` says it.
        problems: String,
    },
    /// Every annotated object was refused (see [`crate::export::summary::SequenceSummary::refused_objects`]).
    #[error("{}: no object can be labelled: {}; rename the keypoints (the window lists them), or pass --allow-unknown-keypoints to drop them", sequence.display(), reasons.join("; "))]
    NoLabelableObject {
        /// The sequence.
        sequence: PathBuf,
        /// Why each object was refused.
        reasons: Vec<String>,
    },
    /// Two sequences of the run would write the same output folder.
    #[error("{}: its output folder {} is also that of {}; export them to different --out folders", sequence.display(), destination.display(), other.display())]
    SameOutput {
        /// The sequence.
        sequence: PathBuf,
        /// The shared output folder.
        destination: PathBuf,
        /// The other sequence.
        other: PathBuf,
    },
    /// Two objects would write the same shape model file.
    #[error("{}: instances {first:?} and {second:?} would both write shape_model/{file}; rename one in the annotation", sequence.display())]
    SameShapeModelFile {
        /// The sequence.
        sequence: PathBuf,
        /// One instance.
        first: String,
        /// The other.
        second: String,
        /// The file both would write.
        file: String,
    },
    /// kpa hit a bug while exporting this sequence; the other sequences go on.
    #[error("{}: internal error, nothing written for this sequence (please report it): {message}", sequence.display())]
    Panicked {
        /// The sequence.
        sequence: PathBuf,
        /// The panic's message.
        message: String,
    },
}
