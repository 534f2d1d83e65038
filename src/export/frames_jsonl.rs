//! The per-frame JSON Lines record, `frames.jsonl`: every object's projected and refined
//! labels and what refinement did, one frame per line.

use crate::export::frame::FrameRecords;
use crate::export::streamed::StreamedFile;
use crate::export::writer::{LabelWriter, WriteError, WriterSetup};

/// Writes `frames.jsonl`.
pub struct FramesWriter {
    out: StreamedFile,
}

impl FramesWriter {
    /// Creates the file in the staging folder.
    pub fn open(setup: &WriterSetup<'_>) -> Result<Self, WriteError> {
        Ok(Self {
            out: StreamedFile::create(&setup.paths.staging.join("frames.jsonl"))?,
        })
    }
}

impl LabelWriter for FramesWriter {
    fn add(&mut self, records: &FrameRecords<'_>) -> Result<(), WriteError> {
        let mut line = serde_json::to_vec(records.frame).unwrap_or_default();
        line.push(b'\n');
        self.out.write(&line)?;
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<(), WriteError> {
        self.out.finish()?;
        Ok(())
    }
}
