//! COCO-style detections: each annotation (or detection result) gives
//! `keypoints: [x, y, v, …]` in the model's keypoint order, an `image_id`, and optionally
//! a `category_id` and a `score`. A dataset's `images` give each image's `file_name`.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::Vector2;
use serde::Deserialize;

use crate::pose::detections::{Detection, DetectionsError, are_flags, weight_of};

#[derive(Deserialize)]
struct Entry {
    image_id: u64,
    keypoints: Vec<f64>,
    #[serde(default)]
    category_id: Option<u64>,
    #[serde(default)]
    score: Option<f64>,
}

#[derive(Deserialize)]
struct Image {
    id: u64,
    file_name: String,
}

/// Reads a COCO dataset (its `annotations`, and its `images` for the file names) or a
/// results list (an array of detections).
pub fn read_coco_detections(path: &Path) -> Result<Vec<Detection>, DetectionsError> {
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
    let mut names: HashMap<u64, String> = HashMap::new();
    let list = match &value {
        serde_json::Value::Array(list) => list,
        serde_json::Value::Object(object) => {
            if let Some(serde_json::Value::Array(images)) = object.get("images") {
                for (i, image) in images.iter().enumerate() {
                    let image = Image::deserialize(image)
                        .map_err(|e| invalid(format!("image {i}: {e}")))?;
                    names.insert(image.id, image.file_name);
                }
            }
            match object.get("annotations") {
                Some(serde_json::Value::Array(list)) => list,
                _ => {
                    return Err(invalid(
                        "a COCO dataset needs an `annotations` list".to_owned(),
                    ));
                }
            }
        }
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
    if let Some((i, entry)) = entries
        .iter()
        .enumerate()
        .find(|(_, e)| e.keypoints.len() % 3 != 0)
    {
        return Err(invalid(format!(
            "annotation {i} (image {}) has {} keypoint values, not a multiple of 3 (x, y, v)",
            entry.image_id,
            entry.keypoints.len()
        )));
    }
    let flags = are_flags(
        entries
            .iter()
            .flat_map(|e| e.keypoints.iter().skip(2).step_by(3)),
    );
    Ok(entries
        .iter()
        .enumerate()
        .map(|(i, entry)| {
            let score = entry.score.unwrap_or(1.0);
            let (pixels, weights) = entry
                .keypoints
                .chunks_exact(3)
                .map(|k| (Vector2::new(k[0], k[1]), weight_of(k[2], flags) * score))
                .unzip();
            Detection {
                image_id: entry.image_id,
                image_name: names.get(&entry.image_id).cloned(),
                image_path: None,
                class_id: entry.category_id,
                score: entry.score,
                pixels,
                weights,
                origin: format!("{}, annotation {i}", path.display()),
            }
        })
        .collect())
}
