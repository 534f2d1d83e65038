//! COCO keypoints JSON (cocodataset.org data format, as pycocotools reads it):
//! `images`, `annotations` with `keypoints: [x1, y1, v1, …]` (v = 0 not labelled with
//! x = y = 0, 1 labelled but not visible, 2 visible), `categories` with keypoint names and a
//! 1-based skeleton. kpa adds `flip_pairs` (1-based) to each category, which COCO tools
//! ignore.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::model::class_schema::ClassSchema;
use crate::model::labels::{ObjectLabel, PixelBox};

/// One image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CocoImage {
    /// Unique id.
    pub id: u64,
    /// Path of the RGB image relative to the sequence folder.
    pub file_name: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
}

/// One object in one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CocoAnnotation {
    /// Unique id.
    pub id: u64,
    /// The image.
    pub image_id: u64,
    /// The category.
    pub category_id: u64,
    /// `[x, y, width, height]`, pixels, from the top-left corner of the top-left pixel.
    pub bbox: [f64; 4],
    /// Box area, pixels².
    pub area: f64,
    /// Always 0.
    pub iscrowd: u8,
    /// `[x1, y1, v1, …]` in the category's keypoint order. COCO keypoints are pixel
    /// indices (the centre of the top-left pixel is (0, 0)), as in kpa.
    pub keypoints: Vec<f64>,
    /// Keypoints with v > 0.
    pub num_keypoints: usize,
    /// Object instance name (kpa's extension).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instance: Option<String>,
}

/// One category.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CocoCategory {
    /// Unique id, from 1.
    pub id: u64,
    /// Class name.
    pub name: String,
    /// Supercategory.
    pub supercategory: String,
    /// Keypoint names.
    pub keypoints: Vec<String>,
    /// Edges, 1-based keypoint indices.
    pub skeleton: Vec<[usize; 2]>,
    /// Mirror pairs, 1-based (kpa's extension).
    #[serde(default)]
    pub flip_pairs: Vec<[usize; 2]>,
}

/// A COCO keypoints file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CocoDataset {
    /// Images.
    pub images: Vec<CocoImage>,
    /// Annotations.
    pub annotations: Vec<CocoAnnotation>,
    /// Categories.
    pub categories: Vec<CocoCategory>,
}

/// COCO boxes are measured from the image's top-left corner, kpa's from the top-left
/// pixel's centre (COCO keypoints, like kpa's, from the centre).
pub const COCO_FROM_KPA_PX: f64 = 0.5;

impl CocoCategory {
    /// The category of a class schema.
    #[must_use]
    pub fn from_schema(id: u64, schema: &ClassSchema) -> Self {
        let pairs = |pairs: &[[String; 2]]| -> Vec<[usize; 2]> {
            pairs
                .iter()
                .filter_map(|[a, b]| Some([schema.index_of(a)? + 1, schema.index_of(b)? + 1]))
                .collect()
        };
        Self {
            id,
            name: schema.name.clone(),
            supercategory: "object".to_owned(),
            keypoints: schema.keypoints.clone(),
            skeleton: pairs(&schema.skeleton),
            flip_pairs: pairs(&schema.flip_pairs),
        }
    }
}

impl CocoAnnotation {
    /// The annotation of an object label; `None` when the object has no box in the image.
    #[must_use]
    pub fn from_label(
        id: u64,
        image_id: u64,
        category_id: u64,
        label: &ObjectLabel,
    ) -> Option<Self> {
        let bbox = coco_box(label.bbox_px?);
        let mut keypoints = Vec::with_capacity(3 * label.keypoints.len());
        for keypoint in &label.keypoints {
            match keypoint.and_then(|k| Some((k.pixel?, k.visibility.coco_flag()))) {
                Some((pixel, flag)) if flag > 0 => {
                    keypoints.extend([pixel[0], pixel[1], f64::from(flag)]);
                }
                _ => keypoints.extend([0.0, 0.0, 0.0]),
            }
        }
        Some(Self {
            id,
            image_id,
            category_id,
            bbox,
            area: bbox[2] * bbox[3],
            iscrowd: 0,
            num_keypoints: keypoints.chunks_exact(3).filter(|k| k[2] > 0.0).count(),
            keypoints,
            instance: Some(label.instance.clone()),
        })
    }
}

/// A kpa pixel box (pixel-centre coordinates of its edges) as COCO's `[x, y, w, h]`.
#[must_use]
pub fn coco_box([x0, y0, x1, y1]: PixelBox) -> [f64; 4] {
    [
        x0 + COCO_FROM_KPA_PX,
        y0 + COCO_FROM_KPA_PX,
        x1 - x0,
        y1 - y0,
    ]
}

/// A COCO file is unusable.
#[derive(Debug, thiserror::Error)]
pub enum CocoError {
    /// Unreadable or unwritable.
    #[error(transparent)]
    File(#[from] crate::io::FileError),
    /// Not COCO keypoints JSON.
    #[error("{}, line {line}, column {column}: {message}", path.display())]
    Syntax {
        /// The file.
        path: std::path::PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What the parser said.
        message: String,
    },
}

/// Reads a COCO keypoints file.
pub fn read_coco(path: &Path) -> Result<CocoDataset, CocoError> {
    let text = crate::io::read_text(path)?;
    serde_json::from_str(&text).map_err(|e| CocoError::Syntax {
        path: path.to_owned(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    })
}

/// Writes a COCO keypoints file atomically.
pub fn write_coco(path: &Path, dataset: &CocoDataset) -> Result<(), CocoError> {
    let text = serde_json::to_string(dataset).map_err(|e| CocoError::Syntax {
        path: path.to_owned(),
        line: 0,
        column: 0,
        message: e.to_string(),
    })?;
    crate::io::write_atomically(path, text.as_bytes())?;
    Ok(())
}
