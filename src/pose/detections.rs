//! Detected keypoints for the pose estimator, from a COCO-style keypoints file: each
//! annotation (or detection result) gives `keypoints: [x, y, v, …]` in the model's keypoint
//! order. When every third value is 0, 1 or 2 they are COCO visibility flags (kpa's own
//! labels): weight 1 for v > 0, 0 otherwise. Otherwise they are a detector's confidences
//! and are the weights. A `score` per annotation multiplies all its weights.

use std::path::Path;

use nalgebra::Vector2;
use serde::Deserialize;

/// One image's detections of one object.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// COCO image id.
    pub image_id: u64,
    /// Detected pixels, one per model keypoint.
    pub pixels: Vec<Vector2<f64>>,
    /// Confidence of each.
    pub weights: Vec<f64>,
}

#[derive(Deserialize)]
struct Entry {
    image_id: u64,
    keypoints: Vec<f64>,
    #[serde(default)]
    score: Option<f64>,
}

/// The detections file is unusable.
#[derive(Debug, thiserror::Error)]
pub enum DetectionsError {
    /// Unreadable.
    #[error(transparent)]
    File(#[from] crate::io::FileError),
    /// Not COCO keypoints.
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Reads detections with `keypoints` keypoints each.
pub fn read_detections(path: &Path, keypoints: usize) -> Result<Vec<Detection>, DetectionsError> {
    let text = crate::io::read_text(path)?;
    let invalid = |message: String| DetectionsError::Invalid {
        path: path.to_owned(),
        message,
    };
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        invalid(format!(
            "line {}, column {}: not JSON: {e}",
            e.line(),
            e.column()
        ))
    })?;
    // A COCO dataset (an object with `annotations`) or a results list (an array).
    let list = match &value {
        serde_json::Value::Array(list) => list,
        serde_json::Value::Object(object) => match object.get("annotations") {
            Some(serde_json::Value::Array(list)) => list,
            _ => {
                return Err(invalid(
                    "a COCO dataset needs an `annotations` list".to_owned(),
                ));
            }
        },
        _ => {
            return Err(invalid(
                "expected a COCO dataset (an object with `annotations`) or a results list (an array)"
                    .to_owned(),
            ));
        }
    };
    let entries: Vec<Entry> = list
        .iter()
        .enumerate()
        .map(|(i, entry)| {
            Entry::deserialize(entry).map_err(|e| invalid(format!("annotation {i}: {e}")))
        })
        .collect::<Result<_, _>>()?;
    let flags = entries.iter().all(|e| {
        e.keypoints
            .chunks(3)
            .all(|k| k.len() == 3 && [0.0, 1.0, 2.0].contains(&k[2]))
    });
    entries
        .iter()
        .enumerate()
        .map(|(i, entry)| {
            if entry.keypoints.len() != 3 * keypoints {
                return Err(invalid(format!(
                    "annotation {i} (image {}) has {} keypoint values, the model needs {}",
                    entry.image_id,
                    entry.keypoints.len(),
                    3 * keypoints
                )));
            }
            let score = entry.score.unwrap_or(1.0);
            let (pixels, weights) = entry
                .keypoints
                .chunks_exact(3)
                .map(|k| {
                    let weight = if flags {
                        f64::from(u8::from(k[2] > 0.0))
                    } else {
                        k[2].clamp(0.0, 1.0)
                    };
                    (Vector2::new(k[0], k[1]), weight * score)
                })
                .unzip();
            Ok(Detection {
                image_id: entry.image_id,
                pixels,
                weights,
            })
        })
        .collect()
}
