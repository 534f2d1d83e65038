//! COCO keypoints JSON (cocodataset.org data format, as pycocotools reads it):
//! `images`, `annotations` with `keypoints: [x1, y1, v1, …]` (v = 0 not labelled with
//! x = y = 0, 1 labelled but not visible, 2 visible), `categories` with keypoint names and a
//! 1-based skeleton. kpa adds `flip_pairs` (1-based) to each category, which COCO tools
//! ignore.
//!
//! The COCO data model of kpa: the export writes it, the review and the synthetic
//! sequences read it. Keypoints are typed ([`CocoKeypoint`]) and travel as COCO's flat
//! triples only in the file.

use std::path::Path;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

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
    /// The keypoints in the category's keypoint order, stored as `[x1, y1, v1, …]`. COCO
    /// keypoints are pixel indices (the centre of the top-left pixel is (0, 0)), as in kpa.
    #[serde(serialize_with = "write_triples", deserialize_with = "read_triples")]
    pub keypoints: Vec<CocoKeypoint>,
    /// Keypoints with v > 0.
    pub num_keypoints: usize,
    /// Object instance name (kpa's extension).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instance: Option<String>,
}

/// COCO's visibility flag of one keypoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum CocoVisibility {
    /// v = 0: not labelled (x = y = 0).
    NotLabelled,
    /// v = 1: labelled, in the image, but not visible.
    Occluded,
    /// v = 2: labelled and visible.
    Visible,
}

impl CocoVisibility {
    /// The flag as COCO writes it.
    #[must_use]
    pub fn flag(self) -> u8 {
        match self {
            Self::NotLabelled => 0,
            Self::Occluded => 1,
            Self::Visible => 2,
        }
    }

    /// The visibility of COCO flag `v`, if it is one.
    #[must_use]
    pub fn from_flag(v: u8) -> Option<Self> {
        match v {
            0 => Some(Self::NotLabelled),
            1 => Some(Self::Occluded),
            2 => Some(Self::Visible),
            _ => None,
        }
    }

    /// Whether the keypoint is labelled (v > 0).
    #[must_use]
    pub fn labelled(self) -> bool {
        self != Self::NotLabelled
    }
}

/// One keypoint of a COCO annotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CocoKeypoint {
    /// Column, pixels (pixel-centre origin).
    pub x_px: f64,
    /// Row, pixels (pixel-centre origin).
    pub y_px: f64,
    /// COCO's flag.
    pub visibility: CocoVisibility,
}

impl CocoKeypoint {
    /// An unlabelled keypoint, as COCO writes it: (0, 0, 0).
    pub const NOT_LABELLED: Self = Self {
        x_px: 0.0,
        y_px: 0.0,
        visibility: CocoVisibility::NotLabelled,
    };

    /// The pixel, when the keypoint is labelled.
    #[must_use]
    pub fn labelled_pixel(&self) -> Option<[f64; 2]> {
        self.visibility.labelled().then_some([self.x_px, self.y_px])
    }
}

/// Writes keypoints as COCO's flat `[x, y, v, …]` numbers (v as a JSON number such as
/// `2.0`, as kpa has always written it).
fn write_triples<S: Serializer>(
    keypoints: &[CocoKeypoint],
    serializer: S,
) -> Result<S::Ok, S::Error> {
    use serde::ser::SerializeSeq as _;
    let mut seq = serializer.serialize_seq(Some(3 * keypoints.len()))?;
    for k in keypoints {
        seq.serialize_element(&k.x_px)?;
        seq.serialize_element(&k.y_px)?;
        seq.serialize_element(&f64::from(k.visibility.flag()))?;
    }
    seq.end()
}

/// Reads COCO's flat `[x, y, v, …]`: a multiple of three numbers, each v 0, 1 or 2.
fn read_triples<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<CocoKeypoint>, D::Error> {
    let values = Vec::<f64>::deserialize(deserializer)?;
    if values.len() % 3 != 0 {
        return Err(serde::de::Error::custom(format!(
            "`keypoints` holds {} numbers, not x, y, v triples (a multiple of 3)",
            values.len()
        )));
    }
    values
        .chunks_exact(3)
        .enumerate()
        .map(|(j, triple)| {
            let v = triple[2];
            let visibility = (v.fract() == 0.0 && (0.0..=2.0).contains(&v))
                .then(|| CocoVisibility::from_flag(v as u8))
                .flatten()
                .ok_or_else(|| {
                    serde::de::Error::custom(format!(
                        "keypoint {j}: visibility flag {v} is not 0, 1 or 2"
                    ))
                })?;
            if !(triple[0].is_finite() && triple[1].is_finite()) {
                return Err(serde::de::Error::custom(format!(
                    "keypoint {j}: pixel ({}, {}) is not finite",
                    triple[0], triple[1]
                )));
            }
            Ok(CocoKeypoint {
                x_px: triple[0],
                y_px: triple[1],
                visibility,
            })
        })
        .collect()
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
        let keypoints: Vec<CocoKeypoint> = label
            .keypoints
            .iter()
            .map(|keypoint| {
                keypoint
                    .and_then(|k| {
                        let visibility = CocoVisibility::from_flag(k.visibility.coco_flag())?;
                        let [x_px, y_px] = k.pixel?;
                        visibility.labelled().then_some(CocoKeypoint {
                            x_px,
                            y_px,
                            visibility,
                        })
                    })
                    .unwrap_or(CocoKeypoint::NOT_LABELLED)
            })
            .collect();
        Some(Self {
            id,
            image_id,
            category_id,
            bbox,
            area: bbox[2] * bbox[3],
            iscrowd: 0,
            num_keypoints: keypoints.iter().filter(|k| k.visibility.labelled()).count(),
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
