//! The files of a merged dataset, in its staging folder:
//! - `images/{split}/NAME`: links to the sequences' images, `NAME` =
//!   `<sequence>_<frame:06>.<ext>`, unique across the dataset;
//! - `coco/{split}.json`: image and annotation ids unique across the dataset, one
//!   category list (ids from 1 by class name), `file_name` = `images/{split}/NAME`;
//! - `yolo/dataset.yaml` with `train: images/train`, `val: images/val` (and `test`),
//!   `yolo/images/{split}/NAME` and `yolo/labels/{split}/<stem>.txt`, as Ultralytics
//!   finds a label (`/images/` → `/labels/`, extension `.txt`);
//! - `hourglass/annot/{train,valid,test}.h5` with their image lists and `classes.json`,
//!   `hourglass/images/NAME`;
//! - `bop/{split}/{scene:06}/scene_camera.json`, `scene_gt.json`, `objects.json`: each
//!   sequence's BOP files (object ids remapped) as one scene of its split, scenes
//!   numbered over the dataset;
//! - `shape_models/<class>.json`, `.dat`: each class's model from all its instances in
//!   the dataset (with modes when there are several).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::dataset::PlannedImage;
use crate::dataset::source::ExportSource;
use crate::export::hourglass::{HourglassSplit, hourglass_row};
use crate::export::layout::ClassLayout;
use crate::export::split::Split;
use crate::export::staging::link_file;
use crate::export::writer::{PARTS, WriteError, create_dir, write_text};
use crate::export::yolo::{dataset_yaml, yolo_row};
use crate::io::FileError;
use crate::io::coco::{CocoDataset, CocoImage, write_coco};
use crate::pose::shape_model::{ShapeModel, instance_file_stem};

/// The most deformation modes a class's merged shape model gets.
pub const MAX_SHAPE_MODES: usize = 3;

/// What was written.
#[derive(Debug, Clone, Default)]
pub struct Written {
    /// Images per split.
    pub images: BTreeMap<Split, usize>,
    /// Objects per split.
    pub objects: BTreeMap<Split, usize>,
}

fn hourglass_name(split: Split) -> &'static str {
    match split {
        Split::Train => "train",
        Split::Val => "valid",
        Split::Test => "test",
    }
}

/// The dataset's name of an image: `<sequence>_<frame:06>.<ext>`, the sequence's name
/// with characters other than letters, digits, `-`, `_` and `.` replaced by `_`.
#[must_use]
pub fn image_name(sequence: &str, frame: u64, file_name: &str) -> String {
    let stem = instance_file_stem(sequence);
    let extension = Path::new(file_name)
        .extension()
        .map_or_else(|| "png".to_owned(), |e| e.to_string_lossy().into_owned());
    format!("{stem}_{frame:06}.{extension}")
}

/// Writes every file of the dataset into `staging` (which becomes `destination`).
pub fn write_dataset(
    staging: &Path,
    destination: &Path,
    sources: &[ExportSource],
    layout: &ClassLayout,
    images: &[PlannedImage],
) -> Result<Written, WriteError> {
    let splits: Vec<Split> = Split::ALL
        .into_iter()
        .filter(|s| images.iter().any(|i| i.split == *s))
        .collect();
    let parts = staging.join(PARTS);
    let annot = staging.join("hourglass/annot");
    for folder in [&parts, &annot, &staging.join("hourglass/images")] {
        create_dir(folder)?;
    }
    for split in &splits {
        for folder in ["images", "yolo/images", "yolo/labels"] {
            create_dir(&staging.join(folder).join(split.name()))?;
        }
    }
    create_dir(&staging.join("coco"))?;
    let mut coco: BTreeMap<Split, CocoDataset> = BTreeMap::new();
    let mut hourglass: BTreeMap<Split, HourglassSplit> = BTreeMap::new();
    for split in &splits {
        coco.insert(
            *split,
            CocoDataset {
                categories: layout
                    .classes
                    .iter()
                    .map(|c| crate::io::coco::CocoCategory::from_schema(c.id, &c.schema))
                    .collect(),
                ..CocoDataset::default()
            },
        );
        hourglass.insert(
            *split,
            HourglassSplit::create(&annot, &parts, hourglass_name(*split))?,
        );
    }
    let mut written = Written::default();
    let (mut next_image_id, mut next_annotation_id) = (1u64, 1u64);
    for planned in images {
        let source = &sources[planned.source];
        let image = &source.coco.images[planned.image];
        let split = planned.split;
        let name = image_name(&source.name, image.id.saturating_sub(1), &image.file_name);
        let target = source.image_path(&image.file_name);
        link_file(
            &target,
            &staging.join("images").join(split.name()).join(&name),
        )?;
        link_file(
            &target,
            &staging.join("yolo/images").join(split.name()).join(&name),
        )?;
        link_file(&target, &staging.join("hourglass/images").join(&name))?;
        let image_id = next_image_id;
        next_image_id += 1;
        let dataset = coco.get_mut(&split).ok_or_else(|| missing(staging))?;
        dataset.images.push(CocoImage {
            id: image_id,
            file_name: format!("images/{}/{name}", split.name()),
            width: image.width,
            height: image.height,
        });
        let mut rows = String::new();
        for annotation in source.annotations_of(image.id) {
            let Some(class) = source
                .coco
                .categories
                .iter()
                .find(|c| c.id == annotation.category_id)
                .and_then(|c| layout.get(&c.name))
            else {
                continue;
            };
            let mut merged = annotation.clone();
            merged.id = next_annotation_id;
            next_annotation_id += 1;
            merged.image_id = image_id;
            merged.category_id = class.id;
            rows.push_str(&yolo_row(
                class.id as usize - 1,
                &merged,
                layout.max_keypoints(),
                (image.width, image.height),
            ));
            hourglass
                .get_mut(&split)
                .ok_or_else(|| missing(staging))?
                .push(&hourglass_row(
                    &name,
                    class.channel_offset,
                    layout.channels,
                    &merged,
                ))?;
            dataset.annotations.push(merged);
            *written.objects.entry(split).or_default() += 1;
        }
        let stem = Path::new(&name)
            .file_stem()
            .map_or_else(|| name.clone(), |s| s.to_string_lossy().into_owned());
        write_text(
            &staging
                .join("yolo/labels")
                .join(split.name())
                .join(format!("{stem}.txt")),
            &rows,
        )?;
        *written.images.entry(split).or_default() += 1;
    }
    for (split, dataset) in &coco {
        let path = staging.join("coco").join(format!("{}.json", split.name()));
        write_coco(&path, dataset).map_err(|e| FileError {
            path: path.clone(),
            source: std::io::Error::other(e.to_string()),
        })?;
    }
    for split in hourglass.into_values() {
        split.finish(&annot, layout.channels)?;
    }
    write_text(
        &annot.join("classes.json"),
        &(serde_json::to_string_pretty(layout).unwrap_or_default() + "\n"),
    )?;
    let yolo_splits: Vec<(Split, String)> = splits
        .iter()
        .map(|s| (*s, format!("images/{}", s.name())))
        .collect();
    let listed: Vec<(Split, &str)> = yolo_splits.iter().map(|(s, p)| (*s, p.as_str())).collect();
    write_text(
        &staging.join("yolo/dataset.yaml"),
        &dataset_yaml(&destination.join("yolo"), &listed, layout),
    )?;
    write_bop(staging, sources, layout, images)?;
    write_shape_models(&staging.join("shape_models"), sources, layout)?;
    std::fs::remove_dir_all(&parts).map_err(|source| FileError {
        path: parts.clone(),
        source,
    })?;
    Ok(written)
}

fn missing(staging: &Path) -> FileError {
    FileError {
        path: staging.to_owned(),
        source: std::io::Error::other("a split's writer is missing"),
    }
}

/// Each sequence's BOP files as one scene per split it has images in, holding those
/// images' frames, object ids remapped to the dataset's.
fn write_bop(
    staging: &Path,
    sources: &[ExportSource],
    layout: &ClassLayout,
    images: &[PlannedImage],
) -> Result<(), WriteError> {
    let mut scene = 0usize;
    for (index, source) in sources.iter().enumerate() {
        let Some([camera, gt, objects]) = &source.bop else {
            continue;
        };
        let new_id = |old: &serde_json::Value| -> Option<u64> {
            let old = old.as_u64()?;
            let name = &source.coco.categories.iter().find(|c| c.id == old)?.name;
            Some(layout.get(name)?.id)
        };
        for split in Split::ALL {
            let frames: Vec<String> = images
                .iter()
                .filter(|i| i.source == index && i.split == split)
                .map(|i| source.coco.images[i.image].id.saturating_sub(1).to_string())
                .collect();
            if frames.is_empty() {
                continue;
            }
            let folder: PathBuf = staging
                .join("bop")
                .join(split.name())
                .join(format!("{scene:06}"));
            scene += 1;
            create_dir(&folder)?;
            let pick = |all: &serde_json::Value, remap: bool| {
                let mut out = serde_json::Map::new();
                for frame in &frames {
                    let Some(mut entry) = all.get(frame).cloned() else {
                        continue;
                    };
                    if remap {
                        for object in entry.as_array_mut().into_iter().flatten() {
                            if let Some(id) = object.get("obj_id").and_then(new_id) {
                                object["obj_id"] = id.into();
                            }
                        }
                    }
                    out.insert(frame.clone(), entry);
                }
                serde_json::Value::Object(out)
            };
            let mut objects = objects.clone();
            for object in objects.as_array_mut().into_iter().flatten() {
                if let Some(id) = object.get("obj_id").and_then(new_id) {
                    object["obj_id"] = id.into();
                }
                object["sequence"] = source.name.clone().into();
            }
            for (file, value) in [
                ("scene_camera.json", pick(camera, false)),
                ("scene_gt.json", pick(gt, true)),
                ("objects.json", objects),
            ] {
                write_text(
                    &folder.join(file),
                    &(serde_json::to_string(&value).unwrap_or_default() + "\n"),
                )?;
            }
        }
    }
    Ok(())
}

/// Each class's shape model from every instance of it in the sources that has all its
/// keypoints, with up to [`MAX_SHAPE_MODES`] modes (one fewer than the instances).
fn write_shape_models(
    folder: &Path,
    sources: &[ExportSource],
    layout: &ClassLayout,
) -> Result<(), WriteError> {
    create_dir(folder)?;
    for class in &layout.classes {
        let instances: Vec<(String, Vec<DVec3>)> = sources
            .iter()
            .flat_map(|s| s.shape_models.iter().map(move |m| (s, m)))
            .filter(|(_, m)| m.class == class.name && m.keypoint_names == class.keypoints)
            .map(|(s, m)| {
                (
                    format!(
                        "{}/{}",
                        s.name,
                        m.instances.first().cloned().unwrap_or_default()
                    ),
                    m.mean_shape_m
                        .iter()
                        .map(|p| DVec3::from_array(*p))
                        .collect(),
                )
            })
            .collect();
        if instances.is_empty() {
            continue;
        }
        let modes = (instances.len() - 1).min(MAX_SHAPE_MODES);
        let Ok(model) =
            ShapeModel::from_instances(&class.name, &class.keypoints, &instances, modes)
        else {
            continue;
        };
        model.write(folder, &instance_file_stem(&class.name))?;
    }
    Ok(())
}
