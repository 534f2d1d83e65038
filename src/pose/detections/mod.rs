//! Detected keypoints for the pose estimator, as keypoint detectors write them: COCO-style
//! keypoints (a dataset's `annotations` or a results list, `coco.rs`) and Ultralytics
//! YOLO-pose `save_txt` label files (`yolo.rs`); `dataset.rs` reads what the detector was
//! trained on (class names, keypoint slots, image files).
//!
//! A detection's third value per keypoint is a confidence, or, when every one in the
//! input is 0, 1 or 2, a COCO/YOLO visibility flag (kpa's own labels): weight 1 for v > 0,
//! 0 otherwise. A box score multiplies all of an object's weights.

pub mod coco;
pub mod dataset;
pub mod yolo;

use std::path::PathBuf;

use nalgebra::Vector2;

pub use coco::read_coco_detections;
pub use dataset::{DetectorDataset, read_detector_dataset};
pub use yolo::{YoloOptions, read_yolo_detections};

/// One object detected in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// The image's id: COCO's `image_id`; for YOLO label files, the file's rank in name
    /// order, from 1.
    pub image_id: u64,
    /// The image's name (COCO `file_name`, or the YOLO label file's stem), when known.
    pub image_name: Option<String>,
    /// The image file, when found.
    pub image_path: Option<PathBuf>,
    /// The detector's class id (COCO `category_id`, YOLO's class), when given.
    pub class_id: Option<u64>,
    /// The box score, when given.
    pub score: Option<f64>,
    /// Detected pixels, one per keypoint slot (a class may use the first slots only).
    pub pixels: Vec<Vector2<f64>>,
    /// Weight of each: its confidence (or flag) times the box score.
    pub weights: Vec<f64>,
    /// Where it was read, for messages (`file`, `file:line` or `file, annotation i`).
    pub origin: String,
}

/// The detections are unusable.
#[derive(Debug, thiserror::Error)]
pub enum DetectionsError {
    /// Unreadable.
    #[error(transparent)]
    File(#[from] crate::io::FileError),
    /// Not detections.
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Whether every third value (the keypoints' confidences) is a visibility flag 0, 1 or 2.
#[must_use]
pub fn are_flags<'a>(confidences: impl IntoIterator<Item = &'a f64>) -> bool {
    confidences.into_iter().all(|c| [0.0, 1.0, 2.0].contains(c))
}

/// A keypoint's weight from its third value.
#[must_use]
pub fn weight_of(value: f64, flags: bool) -> f64 {
    if flags {
        f64::from(u8::from(value > 0.0))
    } else if value.is_finite() {
        value.clamp(0.0, 1.0)
    } else {
        0.0
    }
}
