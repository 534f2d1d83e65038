//! Object class schemas: the ordered keypoint names of a class, its skeleton edges and
//! left/right flip pairs (for mirrored training augmentation).

use serde::{Deserialize, Serialize};

/// What makes a class schema unusable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SchemaProblem {
    /// The class has no name.
    #[error("class name is empty")]
    EmptyName,
    /// The class lists no keypoints.
    #[error("class {class:?} has no keypoints")]
    NoKeypoints {
        /// The class.
        class: String,
    },
    /// A keypoint name appears twice in the class's list.
    #[error("class {class:?}: keypoint {keypoint:?} is listed twice")]
    KeypointTwice {
        /// The class.
        class: String,
        /// The name.
        keypoint: String,
    },
    /// A skeleton edge or flip pair names a keypoint the class does not list.
    #[error("class {class:?}: {list} names {keypoint:?}, which is not one of its keypoints")]
    UnknownKeypoint {
        /// The class.
        class: String,
        /// `skeleton` or `flip_pairs`.
        list: &'static str,
        /// The name.
        keypoint: String,
    },
}

/// A class of objects and its keypoints.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassSchema {
    /// Class name, as written in annotations (`crate`, `gas_can`, …).
    pub name: String,
    /// One line for people.
    #[serde(default)]
    pub description: String,
    /// Keypoint names; their order is the order of every exported keypoint list.
    pub keypoints: Vec<String>,
    /// Pairs of keypoint names joined in drawings.
    #[serde(default)]
    pub skeleton: Vec<[String; 2]>,
    /// Pairs of keypoint names that swap when the image is mirrored.
    #[serde(default)]
    pub flip_pairs: Vec<[String; 2]>,
}

impl ClassSchema {
    /// Index of a keypoint name in the class order.
    #[must_use]
    pub fn index_of(&self, keypoint: &str) -> Option<usize> {
        self.keypoints.iter().position(|k| k == keypoint)
    }

    /// Checks names are unique and that edges and pairs name keypoints of the class.
    pub fn validate(&self) -> Result<(), SchemaProblem> {
        if self.name.trim().is_empty() {
            return Err(SchemaProblem::EmptyName);
        }
        let class = || self.name.clone();
        if self.keypoints.is_empty() {
            return Err(SchemaProblem::NoKeypoints { class: class() });
        }
        for (i, name) in self.keypoints.iter().enumerate() {
            if self.keypoints[..i].contains(name) {
                return Err(SchemaProblem::KeypointTwice {
                    class: class(),
                    keypoint: name.clone(),
                });
            }
        }
        for (list, pairs) in [
            ("skeleton", &self.skeleton),
            ("flip_pairs", &self.flip_pairs),
        ] {
            for pair in pairs {
                for name in pair {
                    if self.index_of(name).is_none() {
                        return Err(SchemaProblem::UnknownKeypoint {
                            class: class(),
                            list,
                            keypoint: name.clone(),
                        });
                    }
                }
            }
        }
        Ok(())
    }

    /// Index of each keypoint's mirror partner (itself when it has none), as YOLO's
    /// `flip_idx` wants it.
    #[must_use]
    pub fn flip_indices(&self) -> Vec<usize> {
        let mut flip: Vec<usize> = (0..self.keypoints.len()).collect();
        for [a, b] in &self.flip_pairs {
            if let (Some(i), Some(j)) = (self.index_of(a), self.index_of(b)) {
                flip[i] = j;
                flip[j] = i;
            }
        }
        flip
    }
}
