//! The stacked-hourglass trainer's layout: `hourglass/images/` (links to the frames'
//! images), `hourglass/annot/{train,valid}.h5` with one row per object (`part`,
//! `visible`, `center`, `scale`), the image lists beside them, and `classes.json` with the
//! channel block of each class. Frames of the training block go to `train`, those of the
//! validation block to `valid` ([`crate::export::split`]), the gap between them to
//! neither.

use std::path::{Path, PathBuf};

use crate::export::frame::FrameRecords;
use crate::export::hdf5::{Dataset, Element, write_hdf5};
use crate::export::layout::ClassLayout;
use crate::export::split::Split;
use crate::export::streamed::StreamedFile;
use crate::export::writer::{LabelWriter, PARTS, WriteError, WriterSetup, create_dir, write_text};
use crate::io::FileError;
use crate::io::coco::{CocoAnnotation, CocoVisibility};

/// The trainer's unit of `scale`: a box side of 200 pixels is scale 1 (from the MPII
/// person scale the trainer was written for).
pub const SCALE_UNIT_PX: f64 = 200.0;

/// The trainer's crop is this many times the object box's larger side.
pub const BOX_MARGIN: f64 = 1.25;

/// One row of the hourglass trainer's annotation.
pub struct HourglassRow {
    name: String,
    part: Vec<[f64; 2]>,
    visible: Vec<u8>,
    center: [f64; 2],
    scale: f64,
}

/// Where the hourglass annotation of one split goes while frames arrive: the image list
/// in place, each array's bytes in a file of the staging folder's `.parts/`, turned into
/// `{split}.h5` at the end.
pub struct HourglassSplit {
    name: &'static str,
    images: StreamedFile,
    part: StreamedFile,
    visible: StreamedFile,
    center: StreamedFile,
    scale: StreamedFile,
    rows: u64,
}

impl HourglassSplit {
    /// Starts split `name`: `annot/{name}_images.txt` and its arrays in `parts`.
    pub fn create(annot: &Path, parts: &Path, name: &'static str) -> Result<Self, FileError> {
        let part_file = |array: &str| StreamedFile::create(&parts.join(format!("{name}.{array}")));
        Ok(Self {
            name,
            images: StreamedFile::create(&annot.join(format!("{name}_images.txt")))?,
            part: part_file("part")?,
            visible: part_file("visible")?,
            center: part_file("center")?,
            scale: part_file("scale")?,
            rows: 0,
        })
    }

    /// Adds one row.
    pub fn push(&mut self, row: &HourglassRow) -> Result<(), FileError> {
        self.images.write(row.name.as_bytes())?;
        self.images.write(b"\n")?;
        for point in &row.part {
            self.part.write_f64(point)?;
        }
        self.visible.write(&row.visible)?;
        self.center.write_f64(&row.center)?;
        self.scale.write_f64(&[row.scale])?;
        self.rows += 1;
        Ok(())
    }

    /// Writes `{split}.h5` beside the image list and removes the array files.
    pub fn finish(self, annot: &Path, channels: usize) -> Result<(), WriteError> {
        let (n, k) = (self.rows, channels as u64);
        self.images.finish()?;
        let datasets = [
            ("part", Element::F64, vec![n, k, 2], self.part.finish()?),
            ("visible", Element::U8, vec![n, k], self.visible.finish()?),
            ("center", Element::F64, vec![n, 2], self.center.finish()?),
            ("scale", Element::F64, vec![n], self.scale.finish()?),
        ]
        .map(|(name, element, shape, data)| Dataset {
            name: name.to_owned(),
            element,
            shape,
            data,
        });
        write_hdf5(&annot.join(format!("{}.h5", self.name)), &datasets)?;
        for dataset in &datasets {
            std::fs::remove_file(&dataset.data).map_err(|source| FileError {
                path: dataset.data.clone(),
                source,
            })?;
        }
        Ok(())
    }
}

/// Writes `hourglass/`.
pub struct HourglassWriter<'a> {
    folder: PathBuf,
    layout: &'a ClassLayout,
    /// Train and valid.
    splits: [HourglassSplit; 2],
}

impl<'a> HourglassWriter<'a> {
    /// Creates the folders and the streamed parts of both splits.
    pub fn open(setup: &WriterSetup<'a>) -> Result<Self, WriteError> {
        let staging = setup.paths.staging;
        let parts = staging.join(PARTS);
        create_dir(&parts)?;
        let folder = staging.join("hourglass");
        let annot = folder.join("annot");
        create_dir(&annot)?;
        create_dir(&folder.join("images"))?;
        Ok(Self {
            splits: [
                HourglassSplit::create(&annot, &parts, "train")?,
                HourglassSplit::create(&annot, &parts, "valid")?,
            ],
            folder,
            layout: setup.layout,
        })
    }
}

impl LabelWriter for HourglassWriter<'_> {
    fn add(&mut self, records: &FrameRecords<'_>) -> Result<(), WriteError> {
        // Frames in a gap between the splits are in neither list.
        let split = match records.split {
            Some(Split::Train) => &mut self.splits[0],
            Some(Split::Val) => &mut self.splits[1],
            Some(Split::Test) | None => return Ok(()),
        };
        for object in &records.objects {
            split.push(&hourglass_row(
                &records.flat_name,
                object.class.channel_offset,
                self.layout.channels,
                &object.annotation,
            ))?;
        }
        if !records.objects.is_empty() {
            records
                .source
                .link(&self.folder.join("images").join(&records.flat_name))?;
        }
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<(), WriteError> {
        let annot = self.folder.join("annot");
        for split in self.splits {
            split.finish(&annot, self.layout.channels)?;
        }
        write_text(
            &annot.join("classes.json"),
            &(serde_json::to_string_pretty(self.layout).unwrap_or_default() + "\n"),
        )?;
        Ok(())
    }
}

/// One hourglass row: every keypoint in the image (visible or occluded; the method's
/// detector learns occluded keypoints too) at its pixel, (0, 0) otherwise; the class's
/// block of the shared channels; centre of the box, box side =
/// [`SCALE_UNIT_PX`] × scale = [`BOX_MARGIN`] × the box's larger side.
#[must_use]
pub fn hourglass_row(
    name: &str,
    offset: usize,
    channels: usize,
    annotation: &CocoAnnotation,
) -> HourglassRow {
    let mut part = vec![[0.0; 2]; channels];
    let mut visible = vec![0u8; channels];
    for (j, keypoint) in annotation.keypoints.iter().enumerate() {
        if let Some([x, y]) = keypoint.labelled_pixel() {
            // The trainer reads x > 0 as "present": keep a keypoint at column 0 present.
            part[offset + j] = [x.max(1e-3), y];
            visible[offset + j] = u8::from(keypoint.visibility == CocoVisibility::Visible);
        }
    }
    let [x, y, w, h] = annotation.bbox;
    HourglassRow {
        name: name.to_owned(),
        part,
        visible,
        center: [x + w / 2.0, y + h / 2.0],
        scale: BOX_MARGIN * w.max(h) / SCALE_UNIT_PX,
    }
}
