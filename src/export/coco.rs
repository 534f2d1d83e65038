//! The COCO keypoints writer: `coco.json`, its images and annotations streamed to the
//! staging folder's parts as frames arrive and spliced into one file at the end.

use crate::export::frame::FrameRecords;
use crate::export::streamed::{JsonElements, StreamedFile};
use crate::export::writer::{LabelWriter, PARTS, WriteError, WriterSetup, create_dir};
use crate::io::FileError;
use crate::io::coco::CocoCategory;

/// Writes `coco.json`.
pub struct CocoWriter {
    path: std::path::PathBuf,
    images: JsonElements,
    annotations: JsonElements,
    categories: Vec<CocoCategory>,
}

impl CocoWriter {
    /// Opens the parts in the staging folder.
    pub fn open(setup: &WriterSetup<'_>) -> Result<Self, WriteError> {
        let parts = setup.paths.staging.join(PARTS);
        create_dir(&parts)?;
        Ok(Self {
            path: setup.paths.staging.join("coco.json"),
            images: JsonElements::create(&parts.join("coco.images"))?,
            annotations: JsonElements::create(&parts.join("coco.annotations"))?,
            categories: setup
                .layout
                .classes
                .iter()
                .map(|c| CocoCategory::from_schema(c.id, &c.schema))
                .collect(),
        })
    }
}

impl LabelWriter for CocoWriter {
    fn add(&mut self, records: &FrameRecords<'_>) -> Result<(), WriteError> {
        for object in &records.objects {
            self.annotations.push(&object.annotation)?;
        }
        if !records.objects.is_empty() {
            self.images.push(&records.image)?;
        }
        Ok(())
    }

    /// Writes `coco.json`: the same bytes as serialising the whole dataset at once.
    fn finish(self: Box<Self>) -> Result<(), WriteError> {
        let path = &self.path;
        let images = self.images.finish()?;
        let annotations = self.annotations.finish()?;
        let categories = serde_json::to_vec(&self.categories).map_err(|e| FileError {
            path: path.clone(),
            source: std::io::Error::other(e),
        })?;
        let mut out = StreamedFile::create(path)?;
        out.write(b"{\"images\":[")?;
        out.append_file(&images)?;
        out.write(b"],\"annotations\":[")?;
        out.append_file(&annotations)?;
        out.write(b"],\"categories\":")?;
        out.write(&categories)?;
        out.write(b"}")?;
        out.finish()?;
        for part in [images, annotations] {
            std::fs::remove_file(&part).map_err(|source| FileError { path: part, source })?;
        }
        Ok(())
    }
}
