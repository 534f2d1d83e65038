//! The Ultralytics YOLO-pose writer: `yolo/images/` (links to the frames' images),
//! `yolo/labels/` with one row per object (class, box, then `x y v` per keypoint, all
//! normalised by the image size), `yolo/dataset.yaml` and the image lists `train.txt` and
//! `val.txt` of the sequence's training and validation blocks
//! ([`crate::export::split`]).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::export::frame::FrameRecords;
use crate::export::layout::ClassLayout;
use crate::export::split::Split;
use crate::export::streamed::StreamedFile;
use crate::export::writer::{LabelWriter, WriteError, WriterSetup, create_dir, write_text};
use crate::io::coco::CocoAnnotation;
use crate::model::Intrinsics;

/// Writes `yolo/`.
pub struct YoloWriter<'a> {
    folder: PathBuf,
    destination: PathBuf,
    layout: &'a ClassLayout,
    intrinsics: Intrinsics,
    /// `train.txt` and `val.txt`: the images of each block, as Ultralytics reads an
    /// image list (`./` lines are relative to the list's folder).
    lists: [StreamedFile; 2],
}

impl<'a> YoloWriter<'a> {
    /// Creates `yolo/images` and `yolo/labels` in the staging folder.
    pub fn open(setup: &WriterSetup<'a>) -> Result<Self, WriteError> {
        let folder = setup.paths.staging.join("yolo");
        create_dir(&folder.join("images"))?;
        create_dir(&folder.join("labels"))?;
        Ok(Self {
            lists: [
                StreamedFile::create(&folder.join("train.txt"))?,
                StreamedFile::create(&folder.join("val.txt"))?,
            ],
            folder,
            destination: setup.paths.destination.join("yolo"),
            layout: setup.layout,
            intrinsics: setup.intrinsics,
        })
    }

    fn dataset_yaml(&self) -> String {
        dataset_yaml(
            &self.destination,
            &[(Split::Train, "train.txt"), (Split::Val, "val.txt")],
            self.layout,
        )
    }
}

/// An Ultralytics `dataset.yaml`: `path` (quoted), the folder or image list of each split
/// relative to it, `kpt_shape`, `flip_idx` (the class's; the identity with several
/// classes, since Ultralytics has one) and the class names.
#[must_use]
pub fn dataset_yaml(path: &Path, splits: &[(Split, &str)], layout: &ClassLayout) -> String {
    let k = layout.max_keypoints();
    let flip: Vec<usize> = match layout.classes.as_slice() {
        [only] => only.schema.flip_indices(),
        _ => (0..k).collect(),
    };
    let mut yaml = String::from("# Ultralytics YOLO-pose dataset written by kpa.\n");
    let _ = writeln!(yaml, "path: {}", yaml_string(&path.display().to_string()));
    for (split, location) in splits {
        let _ = writeln!(yaml, "{}: {}", split.name(), yaml_string(location));
    }
    let _ = writeln!(yaml, "kpt_shape: [{k}, 3]");
    let _ = writeln!(
        yaml,
        "flip_idx: [{}]",
        flip.iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join(", ")
    );
    yaml.push_str("names:\n");
    for class in &layout.classes {
        let _ = writeln!(yaml, "  {}: {}", class.id - 1, yaml_string(&class.name));
    }
    yaml
}

impl LabelWriter for YoloWriter<'_> {
    fn add(&mut self, records: &FrameRecords<'_>) -> Result<(), WriteError> {
        if records.objects.is_empty() {
            return Ok(());
        }
        let list = match records.split {
            Some(Split::Train) => Some(&mut self.lists[0]),
            Some(Split::Val) => Some(&mut self.lists[1]),
            Some(Split::Test) | None => None,
        };
        if let Some(list) = list {
            list.write(format!("./images/{}\n", records.flat_name).as_bytes())?;
        }
        let rows: String = records
            .objects
            .iter()
            .map(|o| {
                yolo_row(
                    o.class.id as usize - 1,
                    &o.annotation,
                    self.layout.max_keypoints(),
                    (self.intrinsics.width_px, self.intrinsics.height_px),
                )
            })
            .collect();
        let name = &records.flat_name;
        let stem = Path::new(name)
            .file_stem()
            .map_or_else(|| name.clone(), |s| s.to_string_lossy().into_owned());
        write_text(
            &self.folder.join("labels").join(format!("{stem}.txt")),
            &rows,
        )?;
        records
            .source
            .link(&self.folder.join("images").join(name))?;
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<(), WriteError> {
        let yaml = self.dataset_yaml();
        let [train, val] = self.lists;
        train.finish()?;
        val.finish()?;
        write_text(&self.folder.join("dataset.yaml"), &yaml)?;
        Ok(())
    }
}

/// `text` as a YAML double-quoted string (`"`, `\\` and control characters escaped), so
/// that a path like `run #3` or `a: b` stays one string.
#[must_use]
pub fn yaml_string(text: &str) -> String {
    let mut out = String::from("\"");
    for c in text.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => {
                let _ = write!(out, "\\u{:04x}", u32::from(c));
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// One YOLO-pose row: class, box centre and size, then `x y v` per keypoint, all
/// normalised by the image size (pixel-index coordinates, as Ultralytics converts COCO);
/// classes with fewer keypoints than `keypoints` are padded with `0 0 0`.
#[must_use]
pub fn yolo_row(
    class: usize,
    annotation: &CocoAnnotation,
    keypoints: usize,
    (width_px, height_px): (u32, u32),
) -> String {
    let (w, h) = (f64::from(width_px), f64::from(height_px));
    let [x, y, bw, bh] = annotation.bbox;
    let unit = |v: f64| v.clamp(0.0, 1.0);
    let mut row = format!(
        "{class} {:.6} {:.6} {:.6} {:.6}",
        unit((x + bw / 2.0) / w),
        unit((y + bh / 2.0) / h),
        unit(bw / w),
        unit(bh / h)
    );
    for j in 0..keypoints {
        match annotation.keypoints.get(j) {
            Some(k) if k.visibility.labelled() => {
                let _ = write!(
                    row,
                    " {:.6} {:.6} {}",
                    unit(k.x_px / w),
                    unit(k.y_px / h),
                    k.visibility.flag()
                );
            }
            _ => row.push_str(" 0.000000 0.000000 0"),
        }
    }
    row.push('\n');
    row
}
