//! `stats.json` of a merged dataset: per split and class, the images and objects, and
//! the fraction of objects in which each keypoint is visible and labelled at all.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::dataset::PlannedImage;
use crate::dataset::source::ExportSource;
use crate::export::layout::ClassLayout;
use crate::export::split::Split;
use crate::io::coco::CocoVisibility;

/// One class in one split.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ClassStats {
    /// Images with at least one object of the class.
    pub images: usize,
    /// Objects of the class.
    pub objects: usize,
    /// Per keypoint (the class's order), the fraction of objects in which it is visible.
    pub visible_fraction: BTreeMap<String, f64>,
    /// Per keypoint, the fraction of objects in which it is in the image at all (visible
    /// or occluded).
    pub labelled_fraction: BTreeMap<String, f64>,
}

/// Counts of one class in one split: images, objects, and per keypoint the objects in
/// which it is visible and in which it is labelled.
#[derive(Debug, Default)]
struct Tally {
    images: usize,
    objects: usize,
    visible: Vec<usize>,
    labelled: Vec<usize>,
}

/// The whole dataset's statistics.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DatasetStats {
    /// Images per split.
    pub images: BTreeMap<Split, usize>,
    /// Per split, per class.
    pub classes: BTreeMap<Split, BTreeMap<String, ClassStats>>,
}

impl DatasetStats {
    /// Counts `images` of `sources`.
    #[must_use]
    pub fn of(sources: &[ExportSource], layout: &ClassLayout, images: &[PlannedImage]) -> Self {
        let mut stats = Self::default();
        let mut counts: BTreeMap<(Split, String), Tally> = BTreeMap::new();
        for planned in images {
            let source = &sources[planned.source];
            let image = &source.coco.images[planned.image];
            *stats.images.entry(planned.split).or_default() += 1;
            let mut seen_classes: Vec<&str> = Vec::new();
            for annotation in source.annotations_of(image.id) {
                let Some(category) = source
                    .coco
                    .categories
                    .iter()
                    .find(|c| c.id == annotation.category_id)
                else {
                    continue;
                };
                let Some(class) = layout.get(&category.name) else {
                    continue;
                };
                let entry = counts
                    .entry((planned.split, class.name.clone()))
                    .or_insert_with(|| Tally {
                        visible: vec![0; class.keypoints.len()],
                        labelled: vec![0; class.keypoints.len()],
                        ..Tally::default()
                    });
                if !seen_classes.contains(&class.name.as_str()) {
                    seen_classes.push(&class.name);
                    entry.images += 1;
                }
                entry.objects += 1;
                let keypoints = entry.visible.len();
                for (j, keypoint) in annotation.keypoints.iter().enumerate().take(keypoints) {
                    entry.visible[j] += usize::from(keypoint.visibility == CocoVisibility::Visible);
                    entry.labelled[j] += usize::from(keypoint.visibility.labelled());
                }
            }
        }
        for ((split, class_name), tally) in counts {
            let Tally {
                images,
                objects,
                visible,
                labelled,
            } = tally;
            let Some(class) = layout.get(&class_name) else {
                continue;
            };
            let fraction = |n: usize| n as f64 / objects.max(1) as f64;
            let by_name = |per: &[usize]| {
                class
                    .keypoints
                    .iter()
                    .zip(per)
                    .map(|(name, n)| (name.clone(), fraction(*n)))
                    .collect()
            };
            stats.classes.entry(split).or_default().insert(
                class_name.clone(),
                ClassStats {
                    images,
                    objects,
                    visible_fraction: by_name(&visible),
                    labelled_fraction: by_name(&labelled),
                },
            );
        }
        stats
    }
}

impl DatasetStats {
    /// Per split and class, the mean over the class's keypoints of their visible
    /// fractions.
    #[must_use]
    pub fn mean_visible_fraction(&self) -> BTreeMap<Split, BTreeMap<String, f64>> {
        self.classes
            .iter()
            .map(|(split, classes)| {
                let means = classes
                    .iter()
                    .map(|(name, c)| {
                        let n = c.visible_fraction.len().max(1) as f64;
                        (name.clone(), c.visible_fraction.values().sum::<f64>() / n)
                    })
                    .collect();
                (*split, means)
            })
            .collect()
    }
}
