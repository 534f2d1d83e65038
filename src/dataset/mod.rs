//! One training dataset from many sequences' exports, split without leakage
//! (`kpa dataset`, and `kpa --export … --merge`). Each sequence's export is read back
//! ([`source::ExportSource`]); its images get a split (whole sequences by a seeded draw or
//! a list file; a single sequence by contiguous blocks with gaps, see
//! [`crate::export::split`]); and [`mod@write`] writes COCO, YOLO-pose, the hourglass
//! trainer's layout, BOP scenes and per-class shape models for the whole, with
//! `splits.json`, `stats.json` and `summary.json`, atomically like an export.

pub mod source;
pub mod stats;
pub mod write;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::export::layout::{ClassLayout, ExportClass};
use crate::export::split::{
    FrameBlocks, Split, SplitFractions, default_gap_frames, sequence_splits,
};
use crate::export::staging::{Staging, StagingError};
use crate::export::writer::WriteError;
use crate::io::coco::CocoCategory;
use crate::model::class_schema::ClassSchema;
use source::ExportSource;

/// A merged dataset could not be made.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A folder is not a kpa export.
    #[error("{}: not a kpa export (no summary.json in it or in its labels/); run `kpa --export` on the sequence first", .0.display())]
    NotAnExport(PathBuf),
    /// A file of an export is unreadable or malformed.
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Two exports are of sequences with the same folder name.
    #[error("two exports are of sequences named {name:?} ({} and {}): names must be unique in a dataset", first.display(), second.display())]
    DuplicateName {
        /// The name.
        name: String,
        /// One export.
        first: PathBuf,
        /// The other.
        second: PathBuf,
    },
    /// One class name with two keypoint lists.
    #[error("class {class:?} has keypoints {first:?} in {} but {second:?} in {}", first_export.display(), second_export.display())]
    ClassMismatch {
        /// The class.
        class: String,
        /// Its keypoints in the first export.
        first: Vec<String>,
        /// That export.
        first_export: PathBuf,
        /// Its keypoints in the other.
        second: Vec<String>,
        /// The other export.
        second_export: PathBuf,
    },
    /// The split list file is wrong.
    #[error("{}{}: {message}", path.display(), line.map(|l| format!(", line {l}")).unwrap_or_default())]
    SplitFile {
        /// The list file.
        path: PathBuf,
        /// The line, when one is at fault.
        line: Option<usize>,
        /// What is wrong.
        message: String,
    },
    /// Nothing to put in the dataset.
    #[error("the exports hold no labelled image")]
    Empty,
    /// Staging the output.
    #[error(transparent)]
    Staging(#[from] StagingError),
    /// Writing the output.
    #[error(transparent)]
    Write(#[from] WriteError),
}

impl From<crate::io::FileError> for DatasetError {
    fn from(e: crate::io::FileError) -> Self {
        Self::Write(WriteError::File(e))
    }
}

/// How a dataset is split and written.
#[derive(Debug, Clone)]
pub struct DatasetOptions {
    /// Validation and test fractions (of sequences; of frames for a single sequence).
    pub fractions: SplitFractions,
    /// Seed of the draw of sequences.
    pub seed: u64,
    /// A list file (`SEQUENCE SPLIT` per line, `#` comments) that fixes every
    /// sequence's split instead of the draw.
    pub split_file: Option<PathBuf>,
    /// Frames left out between blocks of a single sequence (default
    /// [`default_gap_frames`]).
    pub gap_frames: Option<usize>,
    /// Replace an existing dataset folder (kpa's only).
    pub force: bool,
}

impl Default for DatasetOptions {
    fn default() -> Self {
        Self {
            fractions: SplitFractions::DATASET_DEFAULT,
            seed: 0,
            split_file: None,
            gap_frames: None,
            force: false,
        }
    }
}

/// How one sequence was split: whole, or in blocks of its images.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum SequenceSplit {
    /// The whole sequence is in one split.
    Whole {
        /// Its name.
        sequence: String,
        /// Its export.
        export: PathBuf,
        /// The split.
        split: Split,
        /// Its images.
        images: usize,
    },
    /// Contiguous blocks of its images (a single-sequence dataset).
    Blocks {
        /// Its name.
        sequence: String,
        /// Its export.
        export: PathBuf,
        /// Each block: first and last frame (0-based, of the sequence) and split;
        /// frames between blocks are in none.
        blocks: Vec<FrameBlock>,
    },
}

/// A contiguous block of one sequence's frames in one split.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameBlock {
    /// Its split.
    pub split: Split,
    /// First frame of the sequence in it.
    pub first_frame: u64,
    /// Last frame.
    pub last_frame: u64,
    /// Images in it.
    pub images: usize,
}

/// One image of the dataset, before writing.
#[derive(Debug, Clone)]
pub struct PlannedImage {
    /// Index of its export among the sources.
    pub source: usize,
    /// Index of the image in its export's COCO file.
    pub image: usize,
    /// Its split.
    pub split: Split,
}

/// What a merge made.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetSummary {
    /// The dataset folder (absolute).
    pub output: PathBuf,
    /// Sequences merged.
    pub sequences: usize,
    /// Images per split.
    pub images: BTreeMap<Split, usize>,
    /// Objects per split.
    pub objects: BTreeMap<Split, usize>,
    /// Classes.
    pub classes: Vec<String>,
    /// `sequence` when whole sequences were split, `frames` for one sequence's blocks.
    pub split_by: &'static str,
    /// Per split and class, the mean over its keypoints of the fraction of objects in
    /// which each is visible (`stats.json` has each keypoint's).
    pub mean_visible_fraction: BTreeMap<Split, BTreeMap<String, f64>>,
}

impl DatasetSummary {
    /// The summary line.
    #[must_use]
    pub fn line(&self) -> String {
        let count = |m: &BTreeMap<Split, usize>, s: Split| m.get(&s).copied().unwrap_or(0);
        let total: usize = self.images.values().sum();
        let objects: usize = self.objects.values().sum();
        let visible: Vec<String> = self
            .mean_visible_fraction
            .iter()
            .flat_map(|(split, classes)| {
                classes
                    .iter()
                    .map(move |(class, f)| format!("{split} {class} {:.0}%", 100.0 * f))
            })
            .collect();
        format!(
            "dataset of {} sequence{} (split by {}): {total} images (train {}, val {}, test {}), {objects} objects, classes {}; keypoints visible on average: {}; in {}",
            self.sequences,
            if self.sequences == 1 { "" } else { "s" },
            self.split_by,
            count(&self.images, Split::Train),
            count(&self.images, Split::Val),
            count(&self.images, Split::Test),
            self.classes.join(", "),
            visible.join(", "),
            self.output.display()
        )
    }
}

/// Merges the exports at `exports` into one dataset at `destination`.
pub fn merge_exports(
    exports: &[PathBuf],
    destination: &Path,
    options: &DatasetOptions,
) -> Result<DatasetSummary, DatasetError> {
    let sources = exports
        .iter()
        .map(|e| ExportSource::read(e))
        .collect::<Result<Vec<_>, _>>()?;
    for (i, a) in sources.iter().enumerate() {
        if let Some(b) = sources[i + 1..].iter().find(|b| b.name == a.name) {
            return Err(DatasetError::DuplicateName {
                name: a.name.clone(),
                first: a.export.clone(),
                second: b.export.clone(),
            });
        }
    }
    let layout = merged_layout(&sources)?;
    let (images, splits) = plan(&sources, options)?;
    if images.is_empty() {
        return Err(DatasetError::Empty);
    }
    let staging = Staging::new(destination, options.force)?;
    let absolute = std::path::absolute(destination).unwrap_or_else(|_| destination.to_owned());
    let written = write::write_dataset(&staging.path, &absolute, &sources, &layout, &images)?;
    let stats = stats::DatasetStats::of(&sources, &layout, &images);
    crate::io::write_atomically(
        &staging.path.join("splits.json"),
        pretty_json(&splits).as_bytes(),
    )?;
    crate::io::write_atomically(
        &staging.path.join("stats.json"),
        pretty_json(&stats).as_bytes(),
    )?;
    let summary = DatasetSummary {
        output: absolute,
        sequences: sources.len(),
        images: written.images,
        objects: written.objects,
        classes: layout.classes.iter().map(|c| c.name.clone()).collect(),
        split_by: if sources.len() == 1 {
            "frames"
        } else {
            "sequence"
        },
        mean_visible_fraction: stats.mean_visible_fraction(),
    };
    crate::io::write_atomically(
        &staging.path.join("summary.json"),
        pretty_json(&summary).as_bytes(),
    )?;
    staging.commit()?;
    Ok(summary)
}

/// `value` as pretty JSON with a final newline.
fn pretty_json<T: Serialize>(value: &T) -> String {
    serde_json::to_string_pretty(value).unwrap_or_default() + "\n"
}

/// The classes of all exports by name (ids from 1 in name order, each class's block of
/// the shared hourglass channels), refusing a class whose keypoints differ between
/// exports.
fn merged_layout(sources: &[ExportSource]) -> Result<ClassLayout, DatasetError> {
    let mut by_name: BTreeMap<String, (&CocoCategory, &Path)> = BTreeMap::new();
    for source in sources {
        for category in &source.coco.categories {
            match by_name.get(&category.name) {
                Some((known, export)) if known.keypoints != category.keypoints => {
                    return Err(DatasetError::ClassMismatch {
                        class: category.name.clone(),
                        first: known.keypoints.clone(),
                        first_export: export.to_path_buf(),
                        second: category.keypoints.clone(),
                        second_export: source.export.clone(),
                    });
                }
                Some(_) => {}
                None => {
                    by_name.insert(category.name.clone(), (category, &source.export));
                }
            }
        }
    }
    let mut channels = 0;
    let classes = by_name
        .values()
        .enumerate()
        .map(|(i, (category, _))| {
            let names = |pairs: &[[usize; 2]]| -> Vec<[String; 2]> {
                pairs
                    .iter()
                    .filter_map(|[a, b]| {
                        Some([
                            category.keypoints.get(a.checked_sub(1)?)?.clone(),
                            category.keypoints.get(b.checked_sub(1)?)?.clone(),
                        ])
                    })
                    .collect()
            };
            let schema = ClassSchema {
                name: category.name.clone(),
                description: String::new(),
                keypoints: category.keypoints.clone(),
                skeleton: names(&category.skeleton),
                flip_pairs: names(&category.flip_pairs),
            };
            let class = ExportClass {
                id: i as u64 + 1,
                name: category.name.clone(),
                keypoints: category.keypoints.clone(),
                channel_offset: channels,
                schema,
            };
            channels += class.keypoints.len();
            class
        })
        .collect();
    Ok(ClassLayout { classes, channels })
}

/// Every image's split, and how each sequence was split.
fn plan(
    sources: &[ExportSource],
    options: &DatasetOptions,
) -> Result<(Vec<PlannedImage>, Vec<SequenceSplit>), DatasetError> {
    let mut images = Vec::new();
    let mut splits = Vec::new();
    if let ([only], None) = (sources, &options.split_file) {
        {
            let count = only.coco.images.len();
            let gap = options
                .gap_frames
                .unwrap_or_else(|| default_gap_frames(count));
            let blocks = FrameBlocks::new(count, options.fractions, gap);
            let mut described: Vec<FrameBlock> = Vec::new();
            for (position, image) in only.coco.images.iter().enumerate() {
                let Some(split) = blocks.split_of(position) else {
                    continue;
                };
                images.push(PlannedImage {
                    source: 0,
                    image: position,
                    split,
                });
                let frame = image.id.saturating_sub(1);
                match described.last_mut() {
                    Some(block) if block.split == split => {
                        block.last_frame = frame;
                        block.images += 1;
                    }
                    _ => described.push(FrameBlock {
                        split,
                        first_frame: frame,
                        last_frame: frame,
                        images: 1,
                    }),
                }
            }
            splits.push(SequenceSplit::Blocks {
                sequence: only.name.clone(),
                export: only.export.clone(),
                blocks: described,
            });
            return Ok((images, splits));
        }
    }
    let assigned = match &options.split_file {
        Some(path) => read_split_file(path, sources)?,
        None => sequence_splits(sources.len(), options.fractions, options.seed),
    };
    for (index, (source, split)) in sources.iter().zip(assigned).enumerate() {
        for image in 0..source.coco.images.len() {
            images.push(PlannedImage {
                source: index,
                image,
                split,
            });
        }
        splits.push(SequenceSplit::Whole {
            sequence: source.name.clone(),
            export: source.export.clone(),
            split,
            images: source.coco.images.len(),
        });
    }
    Ok((images, splits))
}

/// Reads a split list: `SEQUENCE SPLIT` per line (the sequence's folder name, then
/// `train`, `val` or `test`), `#` starting a comment; every sequence must be listed once
/// and only those.
fn read_split_file(path: &Path, sources: &[ExportSource]) -> Result<Vec<Split>, DatasetError> {
    let error = |line: Option<usize>, message: String| DatasetError::SplitFile {
        path: path.to_owned(),
        line,
        message,
    };
    let text = crate::io::read_text(path).map_err(|e| error(None, e.source.to_string()))?;
    let mut assigned: Vec<Option<Split>> = vec![None; sources.len()];
    for (number, line) in text.lines().enumerate().map(|(i, l)| (i + 1, l)) {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        let [name, split] = fields.as_slice() else {
            return Err(error(
                Some(number),
                format!("expected `SEQUENCE SPLIT`, found {line:?}"),
            ));
        };
        let split: Split = split.parse().map_err(|e| error(Some(number), e))?;
        let Some(index) = sources.iter().position(|s| s.name == *name) else {
            return Err(error(
                Some(number),
                format!("no sequence named {name:?} among the exports"),
            ));
        };
        if assigned[index].replace(split).is_some() {
            return Err(error(Some(number), format!("{name:?} is listed twice")));
        }
    }
    sources
        .iter()
        .zip(&assigned)
        .map(|(source, split)| {
            split.ok_or_else(|| error(None, format!("sequence {:?} is not listed", source.name)))
        })
        .collect()
}
