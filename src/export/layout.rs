//! The classes of an export and their keypoint channels: category ids (from 1, by class
//! name), and for formats that put every class in one channel range (the hourglass
//! trainer), each class's contiguous block.

use serde::Serialize;

use crate::io::class_schema::ClassLibrary;
use crate::model::annotation::Annotation;
use crate::model::class_schema::ClassSchema;

/// One class of the export.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExportClass {
    /// COCO category id and BOP object id, from 1.
    pub id: u64,
    /// Class name.
    pub name: String,
    /// Its keypoints in output order.
    pub keypoints: Vec<String>,
    /// First channel of its block in the shared channel range.
    pub channel_offset: usize,
    /// The schema (a user's class without one gets the annotation's keypoint order).
    #[serde(skip)]
    pub schema: ClassSchema,
}

/// All classes of an export.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassLayout {
    /// Classes sorted by name.
    pub classes: Vec<ExportClass>,
    /// Channels in all.
    pub channels: usize,
}

impl ClassLayout {
    /// The classes of the given annotations.
    #[must_use]
    pub fn of(annotations: &[&Annotation], library: &ClassLibrary) -> Self {
        let mut schemas: Vec<ClassSchema> = Vec::new();
        for annotation in annotations {
            for object in &annotation.objects {
                if schemas.iter().any(|s| s.name == object.class) {
                    continue;
                }
                schemas.push(
                    library
                        .get(&object.class)
                        .cloned()
                        .unwrap_or_else(|| ClassSchema {
                            name: object.class.clone(),
                            description: String::new(),
                            keypoints: object.keypoints.iter().map(|k| k.name.clone()).collect(),
                            skeleton: Vec::new(),
                            flip_pairs: Vec::new(),
                        }),
                );
            }
        }
        schemas.sort_by(|a, b| a.name.cmp(&b.name));
        let mut channels = 0;
        let classes = schemas
            .into_iter()
            .enumerate()
            .map(|(i, schema)| {
                let class = ExportClass {
                    id: i as u64 + 1,
                    name: schema.name.clone(),
                    keypoints: schema.keypoints.clone(),
                    channel_offset: channels,
                    schema,
                };
                channels += class.keypoints.len();
                class
            })
            .collect();
        Self { classes, channels }
    }

    /// The class named `name`.
    #[must_use]
    pub fn get(&self, name: &str) -> Option<&ExportClass> {
        self.classes.iter().find(|c| c.name == name)
    }

    /// The largest keypoint count of any class.
    #[must_use]
    pub fn max_keypoints(&self) -> usize {
        self.classes
            .iter()
            .map(|c| c.keypoints.len())
            .max()
            .unwrap_or(0)
    }
}
