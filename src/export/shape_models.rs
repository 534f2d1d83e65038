//! The shape model writer: each annotated instance's 3D keypoint model in
//! `shape_model/`, for the pose estimator.

use std::path::PathBuf;

use crate::export::frame::FrameRecords;
use crate::export::writer::{LabelWriter, WriteError, WriterSetup, create_dir};
use crate::geometry::visibility::PreparedObject;

/// Writes `shape_model/` at the end.
pub struct ShapeModelWriter<'a> {
    folder: PathBuf,
    objects: &'a [PreparedObject],
}

impl<'a> ShapeModelWriter<'a> {
    /// Remembers the objects; nothing is written before the end.
    #[must_use]
    pub fn open(setup: &WriterSetup<'a>) -> Self {
        Self {
            folder: setup.paths.staging.join("shape_model"),
            objects: setup.objects,
        }
    }
}

impl LabelWriter for ShapeModelWriter<'_> {
    fn add(&mut self, _: &FrameRecords<'_>) -> Result<(), WriteError> {
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<(), WriteError> {
        create_dir(&self.folder)?;
        for object in self.objects {
            crate::pose::shape_model::write_instance_model(&self.folder, object)?;
        }
        Ok(())
    }
}
