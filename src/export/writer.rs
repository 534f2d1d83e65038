//! The label writers of a run: one per format behind [`LabelWriter`], opened in the
//! staging folder, fed frame by frame in order, finished at the end. Every record goes to
//! a file as its frame arrives, so memory does not grow with the sequence; single-file
//! formats are assembled from those files at the end.

use std::path::Path;

use crate::export::format::{Format, Formats};
use crate::export::frame::{FrameRecords, OutputPaths};
use crate::export::hdf5::Hdf5Error;
use crate::export::layout::ClassLayout;
use crate::export::split::{FrameBlocks, Split, SplitFractions, default_gap_frames};
use crate::geometry::visibility::PreparedObject;
use crate::io::FileError;
use crate::model::Intrinsics;

/// Writing labels failed.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// A file.
    #[error(transparent)]
    File(#[from] FileError),
    /// HDF5.
    #[error(transparent)]
    Hdf5(#[from] Hdf5Error),
}

/// What every writer of one sequence's export knows from the start.
#[derive(Clone, Copy)]
pub struct WriterSetup<'a> {
    /// Where it writes.
    pub paths: OutputPaths<'a>,
    /// The classes of the run.
    pub layout: &'a ClassLayout,
    /// The camera.
    pub intrinsics: Intrinsics,
    /// Depth image units per metre.
    pub depth_units_per_m: f64,
    /// The annotated objects.
    pub objects: &'a [PreparedObject],
    /// The split of each frame to be labelled.
    pub splits: &'a FrameSplits,
}

/// The split of each frame of one sequence's export: the frames to be labelled, in
/// order, cut into contiguous blocks ([`FrameBlocks`]).
#[derive(Debug, Clone)]
pub struct FrameSplits {
    /// The frames to be labelled, ascending.
    pub frames: Vec<usize>,
    /// Their blocks, by position in `frames`.
    pub blocks: FrameBlocks,
}

impl FrameSplits {
    /// [`SplitFractions::SEQUENCE_EXPORT`]'s blocks of `frames`, with the default gap.
    #[must_use]
    pub fn for_export(frames: Vec<usize>) -> Self {
        let n = frames.len();
        Self {
            frames,
            blocks: FrameBlocks::new(n, SplitFractions::SEQUENCE_EXPORT, default_gap_frames(n)),
        }
    }

    /// The split of sequence frame `frame`, `None` in a gap or for a frame not listed.
    #[must_use]
    pub fn split_of_frame(&self, frame: usize) -> Option<Split> {
        let position = self.frames.binary_search(&frame).ok()?;
        self.blocks.split_of(position)
    }
}

/// One format's writer.
pub trait LabelWriter {
    /// Writes one frame's records.
    fn add(&mut self, records: &FrameRecords<'_>) -> Result<(), WriteError>;
    /// Writes what needs every frame.
    fn finish(self: Box<Self>) -> Result<(), WriteError>;
}

/// The staging folder's subfolder for records that are assembled into their files at
/// the end; removed then.
pub const PARTS: &str = ".parts";

/// Opens the writers of `formats`, in [`Format::ALL`]'s order.
pub fn open_writers<'a>(
    formats: Formats,
    setup: &WriterSetup<'a>,
) -> Result<Vec<Box<dyn LabelWriter + 'a>>, WriteError> {
    let mut writers: Vec<Box<dyn LabelWriter + 'a>> = Vec::new();
    for format in Format::ALL.into_iter().filter(|f| formats.contains(*f)) {
        writers.push(match format {
            Format::Coco => Box::new(crate::export::coco::CocoWriter::open(setup)?),
            Format::Yolo => Box::new(crate::export::yolo::YoloWriter::open(setup)?),
            Format::Hourglass => Box::new(crate::export::hourglass::HourglassWriter::open(setup)?),
            Format::Bop => Box::new(crate::export::bop::BopWriter::open(setup)?),
            Format::Frames => Box::new(crate::export::frames_jsonl::FramesWriter::open(setup)?),
            Format::ShapeModel => {
                Box::new(crate::export::shape_models::ShapeModelWriter::open(setup))
            }
        });
    }
    Ok(writers)
}

/// Finishes every writer, then removes the staging folder's [`PARTS`].
pub fn finish_writers(
    writers: Vec<Box<dyn LabelWriter + '_>>,
    staging: &Path,
) -> Result<(), WriteError> {
    for writer in writers {
        writer.finish()?;
    }
    let parts = staging.join(PARTS);
    if parts.exists() {
        std::fs::remove_dir(&parts).map_err(|source| FileError {
            path: parts.clone(),
            source,
        })?;
    }
    Ok(())
}

/// Creates a folder and its parents.
pub fn create_dir(path: &Path) -> Result<(), FileError> {
    std::fs::create_dir_all(path).map_err(|source| FileError {
        path: path.to_owned(),
        source,
    })
}

/// Writes a whole text file of the staging folder.
pub fn write_text(path: &Path, text: &str) -> Result<(), FileError> {
    std::fs::write(path, text).map_err(|source| FileError {
        path: path.to_owned(),
        source,
    })
}

/// Millimetres per metre: BOP stores translations and depth scales in millimetres.
pub const MM_PER_M: f64 = 1000.0;
