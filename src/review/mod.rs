//! Review of kpa's labels against reference labels (manual clicks, or kpa's synthetic
//! ground truth): per class and overall, for every refinement method side by side, the
//! L2 pixel distance to the reference for all, visible and occluded keypoints (visibility
//! as kpa decided it) as mean ± standard error, median and 95th percentile, and the
//! agreement of kpa's visibility flags with the reference's.
//!
//! Matching: a reference image is a frame whose RGB path (relative to the sequence
//! folder) equals its `file_name`; a reference annotation is the object of the same class
//! (and the same instance, when the reference names one). Only keypoints the reference
//! labels (v > 0) and kpa places in the image are compared.

pub mod accuracy;
pub mod draw;
pub mod reference_check;
pub mod report;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::io::coco::{CocoDataset, CocoKeypoint, CocoVisibility, read_coco};
use crate::io::sequence::{ImageSource, OpenOptions};
use crate::model::labels::Visibility;
use crate::pipeline::run::{FrameOutcome, label_frames, runs_holding, select_frames};
use crate::pipeline::setup::LabellingSetup;
use crate::pipeline::{
    ObjectResult, OpenedSequence, PipelineParams, open_for_labelling, prepare_for_labelling,
};
use crate::refine::RefineMethod;

/// Distance statistics, pixels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct DistanceStats {
    /// Keypoints compared.
    pub count: usize,
    /// Mean distance.
    pub mean_px: f64,
    /// Standard error of the mean (sample standard deviation / √n).
    pub standard_error_px: f64,
    /// Median (the mean of the two middle values when the count is even).
    pub median_px: f64,
    /// 95th percentile by the nearest-rank rule: the smallest distance that at least 95%
    /// of the distances do not exceed.
    pub p95_px: f64,
}

impl DistanceStats {
    /// Statistics of a list of distances.
    #[must_use]
    pub fn of(distances: &[f64]) -> Self {
        let n = distances.len();
        if n == 0 {
            return Self::default();
        }
        let mut sorted = distances.to_vec();
        sorted.sort_by(f64::total_cmp);
        let mean = sorted.iter().sum::<f64>() / n as f64;
        let variance = if n > 1 {
            sorted.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1) as f64
        } else {
            0.0
        };
        let median = if n % 2 == 1 {
            sorted[n / 2]
        } else {
            0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
        };
        let rank = ((0.95 * n as f64).ceil() as usize).clamp(1, n);
        Self {
            count: n,
            mean_px: mean,
            standard_error_px: (variance / n as f64).sqrt(),
            median_px: median,
            p95_px: sorted[rank - 1],
        }
    }
}

/// One method's comparison for one class (or all).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodReview {
    /// The method.
    pub method: RefineMethod,
    /// All compared keypoints.
    pub all: DistanceStats,
    /// Keypoints kpa calls visible.
    pub visible: DistanceStats,
    /// Keypoints kpa calls occluded.
    pub occluded: DistanceStats,
    /// Fraction of reference-labelled keypoints whose visibility (visible / not) kpa
    /// decided as the reference flags it (v = 2 / v = 1).
    pub visibility_agreement: f64,
}

/// The review of one class (or `"all"`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassReview {
    /// Class name, or `all`.
    pub class: String,
    /// One row per method.
    pub methods: Vec<MethodReview>,
}

/// One frame compared: where the reference, the projection and the default refinement
/// (ICP) put each keypoint of its first matched object.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameComparison {
    /// 0-based frame.
    pub frame: usize,
    /// RGB image, relative to the sequence folder.
    pub rgb: String,
    /// Mean distance of ICP's labels to the reference, pixels.
    pub mean_distance_px: f64,
    /// The object's keypoint names, in the order of the lists below.
    pub keypoint_names: Vec<String>,
    /// Per keypoint the reference's pixel, when it labels it.
    pub reference: Vec<Option<[f64; 2]>>,
    /// Per keypoint the projected pixel (no refinement), when in the image.
    pub projected: Vec<Option<[f64; 2]>>,
    /// Per keypoint ICP's pixel, when in the image.
    pub refined: Vec<Option<[f64; 2]>>,
}

/// Each keypoint's pixel where it is in the image.
fn in_image_pixels(labels: &crate::model::labels::ObjectLabel) -> Vec<Option<[f64; 2]>> {
    labels
        .keypoints
        .iter()
        .map(|k| k.and_then(|k| k.pixel.filter(|_| k.visibility.in_image())))
        .collect()
}

/// Frames kept as the worst, for the report's tiles.
pub const WORST_FRAMES: usize = 6;

/// A whole review.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Review {
    /// The sequence reviewed.
    pub sequence: PathBuf,
    /// The reference file.
    pub reference: PathBuf,
    /// Reference images matched to frames.
    pub matched_images: usize,
    /// Reference images with no frame of that name.
    pub unmatched_images: usize,
    /// Per class, then `all`.
    pub classes: Vec<ClassReview>,
    /// Per method and class (or `all`), every compared distance, for histograms.
    #[serde(skip)]
    pub distances: BTreeMap<(String, RefineMethod), Vec<f64>>,
    /// The frames where ICP's labels are farthest from the reference, worst first.
    pub worst_frames: Vec<FrameComparison>,
    /// Active annotation minutes, when the annotation records them.
    pub annotation_minutes: Option<f64>,
    /// Frames labelled per minute of human work.
    pub frames_per_annotation_minute: Option<f64>,
}

/// The review could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReviewError {
    /// An export folder's `summary.json` is unreadable or names no sequence.
    #[error("{}: {message}", path.display())]
    Summary {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// The reference labels.
    #[error(transparent)]
    Reference(#[from] crate::io::coco::CocoError),
    /// The sequence.
    #[error(transparent)]
    Open(#[from] crate::pipeline::OpenError),
    /// An annotation of the reference does not fit its category.
    #[error("{}: annotation {index} (image {image_id}): {message}", reference.display())]
    Malformed {
        /// The reference file.
        reference: PathBuf,
        /// The annotation's index in the file.
        index: usize,
        /// Its image.
        image_id: u64,
        /// What is wrong.
        message: String,
    },
    /// Nothing of the reference matched the sequence: no distance could be measured.
    #[error("{}: nothing to compare with {}: {why}", reference.display(), sequence.display())]
    NothingMatched {
        /// The reference file.
        reference: PathBuf,
        /// The sequence.
        sequence: PathBuf,
        /// What did not match.
        why: String,
    },
}

/// Distances and visibility agreement collected for one class and method.
#[derive(Default)]
struct Tally {
    all: Vec<f64>,
    visible: Vec<f64>,
    occluded: Vec<f64>,
    agree: usize,
    flagged: usize,
}

impl Tally {
    /// Adds the keypoints of `labels` that `reference` labels.
    fn add(&mut self, labels: &crate::model::labels::ObjectLabel, reference: &[CocoKeypoint]) {
        for (keypoint, reference_keypoint) in labels.keypoints.iter().zip(reference) {
            let (Some(keypoint), Some(reference_point)) =
                (keypoint, reference_keypoint.labelled_pixel())
            else {
                continue;
            };
            let visible = keypoint.visibility == Visibility::Visible;
            self.agree +=
                usize::from(visible == (reference_keypoint.visibility == CocoVisibility::Visible));
            self.flagged += 1;
            let Some(pixel) = keypoint.pixel.filter(|_| keypoint.visibility.in_image()) else {
                continue;
            };
            let distance = (pixel[0] - reference_point[0]).hypot(pixel[1] - reference_point[1]);
            self.all.push(distance);
            if visible {
                self.visible.push(distance);
            } else {
                self.occluded.push(distance);
            }
        }
    }
}

/// What a review labels: a sequence as it is, or the sequence of an export as the export
/// labelled it.
enum Target {
    /// A sequence folder: its annotation, the classes known, the defaults.
    Sequence(PathBuf),
    /// An export folder's sequence and the setup its `summary.json` records.
    Export {
        /// The sequence folder.
        sequence: PathBuf,
        /// What the export labelled with (`None` for an export that records none).
        setup: Option<Box<LabellingSetup>>,
    },
}

/// The review target `target` is: an export folder (one with `summary.json`), or a
/// sequence.
fn target_of(target: &Path) -> Result<Target, ReviewError> {
    let summary = target.join("summary.json");
    if !summary.is_file() {
        return Ok(Target::Sequence(target.to_owned()));
    }
    let error = |message: String| ReviewError::Summary {
        path: summary.clone(),
        message,
    };
    let text = std::fs::read_to_string(&summary).map_err(|e| error(e.to_string()))?;
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| error(e.to_string()))?;
    let sequence = value["sequence"]
        .as_str()
        .map(PathBuf::from)
        .ok_or_else(|| error("no `sequence`".to_owned()))?;
    let setup = match value.get("setup") {
        None | Some(serde_json::Value::Null) => None,
        Some(setup) => Some(Box::new(
            serde_json::from_value(setup.clone()).map_err(|e| error(format!("`setup`: {e}")))?,
        )),
    };
    Ok(Target::Export { sequence, setup })
}

/// The target opened for labelling, with the frames a run over it labels (all, for a
/// sequence; the export's, for an export).
fn open_target(
    target: Target,
    params: &PipelineParams,
) -> Result<(PathBuf, OpenedSequence, Vec<usize>), ReviewError> {
    let (root, opened, every) = match target {
        Target::Export {
            sequence,
            setup: Some(setup),
        } => {
            let opened = prepare_for_labelling(
                &sequence,
                setup.annotation.clone(),
                &setup.open_options(),
                &setup.class_library(),
                setup.params,
            )?;
            (sequence, opened, setup.every)
        }
        Target::Export {
            sequence: root,
            setup: None,
        }
        | Target::Sequence(root) => {
            let opened = open_for_labelling(&root, None, &OpenOptions::default(), *params)?;
            (root, opened, 1)
        }
    };
    let frames = select_frames(&opened.sequence, every).frames;
    Ok((root, opened, frames))
}

/// Every method's labels of the frames of `selection` that `wanted` names, as a run over
/// the whole selection gives them: per method, per frame, the objects' labels.
fn label_wanted(
    opened: &OpenedSequence,
    selection: &[usize],
    wanted: &std::collections::BTreeSet<usize>,
) -> Vec<BTreeMap<usize, Vec<ObjectResult>>> {
    RefineMethod::ALL
        .iter()
        .map(|method| {
            // Only ICP starts from the frame before; the other methods label a frame
            // alone.
            let frames = if method.level() == crate::refine::RefineLevel::Object {
                runs_holding(selection, |f| wanted.contains(&f))
            } else {
                selection
                    .iter()
                    .copied()
                    .filter(|f| wanted.contains(f))
                    .collect()
            };
            label_frames(&opened.sequence, &opened.scene, &frames, *method)
                .into_iter()
                .filter_map(|outcome| match outcome {
                    FrameOutcome::Labelled(labels) if wanted.contains(&labels.frame) => {
                        Some((labels.frame, labels.objects))
                    }
                    _ => None,
                })
                .collect()
        })
        .collect()
}

/// A review that compared nothing is an error, saying what did not match.
fn check_matched(
    reference: &Path,
    root: &Path,
    images: usize,
    matched: usize,
    tallies: &BTreeMap<(String, usize), Tally>,
) -> Result<(), ReviewError> {
    if tallies.values().any(|t| t.flagged > 0) {
        return Ok(());
    }
    let why = if matched == 0 {
        format!(
            "none of its {images} images is a frame of the sequence with a pose (file names are relative to the sequence folder)"
        )
    } else {
        format!(
            "{matched} images matched, but no annotation's category (and instance) is an object of the annotation, or none labels a keypoint kpa places"
        )
    };
    Err(ReviewError::NothingMatched {
        reference: reference.to_owned(),
        sequence: root.to_owned(),
        why,
    })
}

/// Every annotation must name a category of the file and hold one keypoint per name of
/// that category.
fn check_reference(reference: &Path, coco: &CocoDataset) -> Result<(), ReviewError> {
    for (index, annotation) in coco.annotations.iter().enumerate() {
        let malformed = |message: String| ReviewError::Malformed {
            reference: reference.to_owned(),
            index,
            image_id: annotation.image_id,
            message,
        };
        let Some(category) = coco
            .categories
            .iter()
            .find(|c| c.id == annotation.category_id)
        else {
            return Err(malformed(format!(
                "category {} is not among the file's categories",
                annotation.category_id
            )));
        };
        if annotation.keypoints.len() != category.keypoints.len() {
            return Err(malformed(format!(
                "{} keypoints, but category {:?} has {}",
                annotation.keypoints.len(),
                category.name,
                category.keypoints.len()
            )));
        }
    }
    Ok(())
}

/// Reviews the labels of `target` (a sequence, or an export folder of one) against
/// `reference`, computing every refinement method through the labelling run. A sequence
/// is labelled with `params`; an export with the setup its `summary.json` records (its
/// own parameters, frames, classes and trajectory), so that the review measures the
/// labels the export wrote.
pub fn review(
    target: &Path,
    reference: &Path,
    params: PipelineParams,
) -> Result<Review, ReviewError> {
    let target = target_of(target)?;
    let coco: CocoDataset = read_coco(reference)?;
    check_reference(reference, &coco)?;
    let (root, opened, selection) = open_target(target, &params)?;
    let sequence = &opened.sequence;
    let frame_of: BTreeMap<String, usize> = sequence
        .frames
        .iter()
        .enumerate()
        .filter_map(|(i, f)| match &f.rgb {
            Some(ImageSource::File(p)) => Some((p.to_string_lossy().replace('\\', "/"), i)),
            _ => None,
        })
        .collect();
    let wanted: std::collections::BTreeSet<usize> = coco
        .images
        .iter()
        .filter_map(|image| frame_of.get(&image.file_name).copied())
        .collect();
    let labelled = label_wanted(&opened, &selection, &wanted);
    let category_names: BTreeMap<u64, String> = coco
        .categories
        .iter()
        .map(|c| (c.id, c.name.clone()))
        .collect();
    let mut tallies: BTreeMap<(String, usize), Tally> = BTreeMap::new();
    let (mut matched, mut unmatched) = (0, 0);
    let mut comparisons: Vec<FrameComparison> = Vec::new();
    for image in &coco.images {
        // A frame the run did not label (no pose, an unreadable image, not among the
        // export's frames) has nothing to compare.
        let Some(&index) = frame_of.get(&image.file_name) else {
            unmatched += 1;
            continue;
        };
        if labelled
            .iter()
            .any(|per_frame| !per_frame.contains_key(&index))
        {
            unmatched += 1;
            continue;
        }
        matched += 1;
        let mut comparison = FrameComparison {
            frame: index,
            rgb: image.file_name.clone(),
            mean_distance_px: 0.0,
            keypoint_names: Vec::new(),
            reference: Vec::new(),
            projected: Vec::new(),
            refined: Vec::new(),
        };
        for (m, method) in RefineMethod::ALL.iter().enumerate() {
            // The labels are the colour image's, as the reference was clicked on it.
            let results = &labelled[m][&index];
            for reference_object in coco.annotations.iter().filter(|a| a.image_id == image.id) {
                let Some(class) = category_names.get(&reference_object.category_id) else {
                    continue;
                };
                let Some(result) = results.iter().find(|r| {
                    &r.refined.class == class
                        && reference_object
                            .instance
                            .as_ref()
                            .is_none_or(|i| *i == r.refined.instance)
                }) else {
                    continue;
                };
                if comparison.reference.is_empty() {
                    comparison
                        .keypoint_names
                        .clone_from(&result.refined.keypoint_names);
                    comparison.reference = reference_object
                        .keypoints
                        .iter()
                        .map(CocoKeypoint::labelled_pixel)
                        .collect();
                }
                match method {
                    RefineMethod::None if comparison.projected.is_empty() => {
                        comparison.projected = in_image_pixels(&result.refined);
                    }
                    RefineMethod::Icp if comparison.refined.is_empty() => {
                        comparison.refined = in_image_pixels(&result.refined);
                    }
                    _ => {}
                }
                for key in [class.clone(), "all".to_owned()] {
                    tallies
                        .entry((key, m))
                        .or_default()
                        .add(&result.refined, &reference_object.keypoints);
                }
            }
        }
        let distances: Vec<f64> = comparison
            .refined
            .iter()
            .zip(&comparison.reference)
            .filter_map(|(a, b)| Some((a.as_ref()?, b.as_ref()?)))
            .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
            .collect();
        if !distances.is_empty() {
            comparison.mean_distance_px = distances.iter().sum::<f64>() / distances.len() as f64;
            comparisons.push(comparison);
        }
    }
    check_matched(reference, &root, coco.images.len(), matched, &tallies)?;
    comparisons.sort_by(|a, b| {
        b.mean_distance_px
            .total_cmp(&a.mean_distance_px)
            .then(a.frame.cmp(&b.frame))
    });
    comparisons.truncate(WORST_FRAMES);
    let distances = tallies
        .iter()
        .map(|((class, m), tally)| ((class.clone(), RefineMethod::ALL[*m]), tally.all.clone()))
        .collect();
    let classes = class_reviews(&tallies);
    let annotation_minutes = opened.annotation.annotation_time_s.map(|s| s / 60.0);
    Ok(Review {
        distances,
        worst_frames: comparisons,
        sequence: root,
        reference: reference.to_owned(),
        matched_images: matched,
        unmatched_images: unmatched,
        classes,
        annotation_minutes,
        frames_per_annotation_minute: annotation_minutes
            .filter(|m| *m > 0.0)
            .map(|m| sequence.labelable_frames().count() as f64 / m),
    })
}

/// The review of each class, then of all, from the tallies per (class, method index).
fn class_reviews(tallies: &BTreeMap<(String, usize), Tally>) -> Vec<ClassReview> {
    let mut classes: Vec<String> = tallies
        .keys()
        .map(|(c, _)| c.clone())
        .filter(|c| c != "all")
        .collect();
    classes.dedup();
    classes.push("all".to_owned());
    classes
        .into_iter()
        .map(|class| ClassReview {
            methods: RefineMethod::ALL
                .iter()
                .enumerate()
                .map(|(m, method)| {
                    let empty = Tally::default();
                    let t = tallies.get(&(class.clone(), m)).unwrap_or(&empty);
                    MethodReview {
                        method: *method,
                        all: DistanceStats::of(&t.all),
                        visible: DistanceStats::of(&t.visible),
                        occluded: DistanceStats::of(&t.occluded),
                        visibility_agreement: t.agree as f64 / t.flagged.max(1) as f64,
                    }
                })
                .collect(),
            class,
        })
        .collect()
}

/// The headers of the review's tables, one per cell of [`TableRow::cells`].
pub const TABLE_HEADERS: [&str; 8] = [
    "class",
    "method",
    "subset",
    "n",
    "mean ± s.e. px",
    "median px",
    "p95 px",
    "visibility agreement",
];

/// One row of the review's tables.
#[derive(Debug, Clone, Copy)]
pub struct TableRow<'a> {
    /// Class name, or `all`.
    pub class: &'a str,
    /// The method.
    pub method: RefineMethod,
    /// `all`, `visible` or `occluded`.
    pub subset: &'static str,
    /// Its statistics.
    pub stats: &'a DistanceStats,
    /// The method's visibility agreement.
    pub visibility_agreement: f64,
}

impl TableRow<'_> {
    /// The row as the tables show it: class, method, subset, n, mean ± s.e., median, p95
    /// (pixels, two decimals) and visibility agreement (percent, one decimal).
    #[must_use]
    pub fn cells(&self) -> [String; 8] {
        let s = self.stats;
        [
            self.class.to_owned(),
            self.method.name().to_owned(),
            self.subset.to_owned(),
            s.count.to_string(),
            format!("{:.2} ± {:.2}", s.mean_px, s.standard_error_px),
            format!("{:.2}", s.median_px),
            format!("{:.2}", s.p95_px),
            format!("{:.1}%", 100.0 * self.visibility_agreement),
        ]
    }
}

/// Every row of the tables: per class, method and subset.
#[must_use]
pub fn table_rows(review: &Review) -> Vec<TableRow<'_>> {
    let mut rows = Vec::new();
    for class in &review.classes {
        for m in &class.methods {
            for (subset, stats) in [
                ("all", &m.all),
                ("visible", &m.visible),
                ("occluded", &m.occluded),
            ] {
                rows.push(TableRow {
                    class: &class.class,
                    method: m.method,
                    subset,
                    stats,
                    visibility_agreement: m.visibility_agreement,
                });
            }
        }
    }
    rows
}

/// The review as a Markdown table (one row per class, method and subset).
#[must_use]
pub fn to_markdown(review: &Review) -> String {
    // The level of the method ("keypoints") goes after the method.
    let mut headers = TABLE_HEADERS.to_vec();
    headers.insert(2, "keypoints");
    let mut out = format!(
        "Review of {} against {} ({} images matched, {} not).\n\n| {} |\n|---|---|---|---|---:|---:|---:|---:|---:|\n",
        review.sequence.display(),
        review.reference.display(),
        review.matched_images,
        review.unmatched_images,
        headers.join(" | ")
    );
    for row in table_rows(review) {
        let level = match row.method {
            RefineMethod::None => "projected",
            RefineMethod::Icp => "object level",
            RefineMethod::JumpEdge | RefineMethod::Fpfh => "keypoint level",
        };
        let [class, method, subset, rest @ ..] = row.cells();
        let _ = writeln!(
            out,
            "| {class} | {method} | {level} | {subset} | {} |",
            rest.join(" | ")
        );
    }
    if let (Some(minutes), Some(rate)) = (
        review.annotation_minutes,
        review.frames_per_annotation_minute,
    ) {
        let _ = write!(
            out,
            "\nEffort: {minutes:.1} active minutes of annotation, {rate:.0} labelled frames per minute of human work.\n"
        );
    }
    out
}

/// The review as CSV.
#[must_use]
pub fn to_csv(review: &Review) -> String {
    let mut out = String::from(
        "class,method,subset,n,mean_px,standard_error_px,median_px,p95_px,visibility_agreement\n",
    );
    for row in table_rows(review) {
        let s = row.stats;
        let _ = writeln!(
            out,
            "{},{},{},{},{:.6},{:.6},{:.6},{:.6},{:.6}",
            row.class,
            row.method.name(),
            row.subset,
            s.count,
            s.mean_px,
            s.standard_error_px,
            s.median_px,
            s.p95_px,
            row.visibility_agreement
        );
    }
    out
}
