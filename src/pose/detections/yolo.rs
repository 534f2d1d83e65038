//! Ultralytics YOLO-pose predictions as `save_txt` writes them: one `.txt` per image, one
//! row per object, `cls cx cy w h` then `x y [conf]` per keypoint slot, all normalised to
//! the image size; with `save_conf` a box confidence follows, and with tracking a track
//! id. kpa's own YOLO labels (visibility flags instead of confidences) read the same way.
//!
//! The values per slot and the slots come from the dataset's `kpt_shape` when given;
//! otherwise from the row length, preferring 3 values per slot, then fewer trailing
//! values, with at least as many slots as the largest model has keypoints. Pixels need
//! the image size: from the image with the label file's stem, looked for in the given
//! folder, beside the labels folder (`predict/NAME.jpg` for `predict/labels/NAME.txt`)
//! and in a sibling `images/` folder (a dataset's layout), or a size given for all.

use std::path::{Path, PathBuf};

use nalgebra::Vector2;

use crate::pose::detections::{Detection, DetectionsError, are_flags, weight_of};

/// How to read YOLO label files.
#[derive(Debug, Clone, Default)]
pub struct YoloOptions {
    /// `kpt_shape` (slots, values per slot), when known.
    pub keypoint_shape: Option<(usize, usize)>,
    /// Fewest keypoint slots a row can have (the largest model's keypoints).
    pub min_slots: usize,
    /// The folder of the images, when not beside the labels.
    pub images: Option<PathBuf>,
    /// The size of every image (width, height), pixels, when the images are not at hand.
    pub image_size: Option<(u32, u32)>,
}

/// Image extensions looked for, in order.
const IMAGE_EXTENSIONS: [&str; 6] = ["png", "jpg", "jpeg", "PNG", "JPG", "JPEG"];

struct Row {
    file: usize,
    line: usize,
    values: Vec<f64>,
}

/// Reads a folder of label files (or one file).
pub fn read_yolo_detections(
    path: &Path,
    options: &YoloOptions,
) -> Result<Vec<Detection>, DetectionsError> {
    let invalid = |path: &Path, message: String| DetectionsError::Invalid {
        path: path.to_owned(),
        message,
    };
    let files: Vec<PathBuf> = if path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|source| crate::io::FileError {
                path: path.to_owned(),
                source,
            })?
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e == "txt"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(invalid(
                path,
                "no YOLO label files (*.txt) in this folder".to_owned(),
            ));
        }
        files
    } else {
        vec![path.to_owned()]
    };
    let mut rows = Vec::new();
    for (file, file_path) in files.iter().enumerate() {
        let text = crate::io::read_text(file_path)?;
        for (number, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let values = line
                .split_whitespace()
                .enumerate()
                .map(|(i, token)| {
                    token
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| {
                            invalid(
                                file_path,
                                format!(
                                    "line {}: value {} {token:?} is not a number",
                                    number + 1,
                                    i + 1
                                ),
                            )
                        })
                })
                .collect::<Result<Vec<f64>, _>>()?;
            rows.push(Row {
                file,
                line: number + 1,
                values,
            });
        }
    }
    let layouts: Vec<(usize, usize, usize)> = rows
        .iter()
        .map(|row| {
            layout_of(row.values.len(), options).ok_or_else(|| {
                invalid(
                    &files[row.file],
                    format!(
                        "line {}: {} values do not make `cls cx cy w h` and {} keypoints ({})",
                        row.line,
                        row.values.len(),
                        options.min_slots,
                        options.keypoint_shape.map_or_else(
                            || "x y conf or x y per keypoint, then an optional box confidence"
                                .to_owned(),
                            |(s, d)| format!("kpt_shape [{s}, {d}] from the dataset"),
                        )
                    ),
                )
            })
        })
        .collect::<Result<_, _>>()?;
    let flags = are_flags(
        rows.iter()
            .zip(&layouts)
            .flat_map(|(row, &(slots, per_slot, _))| {
                row.values[5..5 + slots * per_slot]
                    .iter()
                    .skip(2)
                    .step_by(3)
                    .take(if per_slot == 3 { slots } else { 0 })
            }),
    );
    let mut sizes: Vec<Option<ImageOfLabels>> = vec![None; files.len()];
    let mut detections = Vec::with_capacity(rows.len());
    for (row, &(slots, per_slot, trailing)) in rows.iter().zip(&layouts) {
        let file_path = &files[row.file];
        if sizes[row.file].is_none() {
            sizes[row.file] = Some(image_of(file_path, options)?);
        }
        let Some((image_path, (width, height))) = &sizes[row.file] else {
            continue;
        };
        let class = row.values[0];
        if class < 0.0 || class.fract() != 0.0 {
            return Err(invalid(
                file_path,
                format!("line {}: class {class} is not a class id", row.line),
            ));
        }
        let score = (trailing > 0).then(|| row.values[5 + slots * per_slot]);
        let (pixels, weights) = row.values[5..5 + slots * per_slot]
            .chunks_exact(per_slot)
            .map(|k| {
                let pixel = Vector2::new(k[0] * f64::from(*width), k[1] * f64::from(*height));
                let weight = if per_slot == 3 {
                    weight_of(k[2], flags)
                } else {
                    f64::from(u8::from(k[0] != 0.0 || k[1] != 0.0))
                };
                (pixel, weight * score.unwrap_or(1.0))
            })
            .unzip();
        let stem = file_path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned());
        detections.push(Detection {
            image_id: row.file as u64 + 1,
            image_name: image_path
                .as_ref()
                .and_then(|p| p.file_name())
                .map(|n| n.to_string_lossy().into_owned())
                .or(stem),
            image_path: image_path.clone(),
            class_id: Some(class as u64),
            score,
            pixels,
            weights,
            origin: format!("{}:{}", file_path.display(), row.line),
        });
    }
    Ok(detections)
}

/// (slots, values per slot, trailing values) of a row of `length` values.
fn layout_of(length: usize, options: &YoloOptions) -> Option<(usize, usize, usize)> {
    let candidates: Vec<(usize, Option<usize>)> = match options.keypoint_shape {
        Some((slots, per_slot)) => vec![(per_slot, Some(slots))],
        None => vec![(3, None), (2, None)],
    };
    for (per_slot, slots) in candidates {
        for trailing in 0..=2 {
            let Some(rest) = length.checked_sub(5 + trailing) else {
                continue;
            };
            if rest % per_slot != 0 {
                continue;
            }
            let found = rest / per_slot;
            if slots.is_none_or(|s| s == found) && found >= options.min_slots.max(1) {
                return Some((found, per_slot, trailing));
            }
        }
    }
    None
}

/// A label file's image, when found, and the image size (width, height), pixels.
type ImageOfLabels = (Option<PathBuf>, (u32, u32));

/// The images folder that Ultralytics pairs with a labels folder: the path with its last
/// `labels` component replaced by `images`.
fn images_folder_of(labels_folder: &Path) -> Option<PathBuf> {
    let components: Vec<_> = labels_folder.components().collect();
    let last_labels = components.iter().rposition(|c| c.as_os_str() == "labels")?;
    let mut images = PathBuf::new();
    for (i, component) in components.iter().enumerate() {
        if i == last_labels {
            images.push("images");
        } else {
            images.push(component);
        }
    }
    Some(images)
}

/// The image of a label file and its size.
fn image_of(label: &Path, options: &YoloOptions) -> Result<ImageOfLabels, DetectionsError> {
    let stem = label.file_stem().unwrap_or_default();
    let labels_folder = label.parent().unwrap_or(Path::new("."));
    let mut folders: Vec<PathBuf> = Vec::new();
    if let Some(images) = &options.images {
        folders.push(images.clone());
    } else {
        // Ultralytics' own rule: a dataset's `…/labels/<split>/` belongs to
        // `…/images/<split>/`.
        if let Some(images) = images_folder_of(labels_folder) {
            folders.push(images);
        }
        if let Some(parent) = labels_folder.parent() {
            folders.push(parent.to_owned());
            folders.push(parent.join("images"));
        }
        folders.push(labels_folder.to_owned());
    }
    for folder in &folders {
        for extension in IMAGE_EXTENSIONS {
            let mut name = stem.to_owned();
            name.push(".");
            name.push(extension);
            let candidate = folder.join(name);
            if candidate.is_file() {
                let size =
                    image::image_dimensions(&candidate).map_err(|e| DetectionsError::Invalid {
                        path: candidate.clone(),
                        message: format!("cannot read the image's size: {e}"),
                    })?;
                return Ok((Some(candidate), size));
            }
        }
    }
    match options.image_size {
        Some(size) => Ok((None, size)),
        None => Err(DetectionsError::Invalid {
            path: label.to_owned(),
            message: format!(
                "YOLO coordinates are fractions of the image size, and no image {}.png or .jpg was found in {}; give --images DIR or --image-size W,H",
                stem.to_string_lossy(),
                folders
                    .iter()
                    .map(|f| f.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::images_folder_of;
    use std::path::{Path, PathBuf};

    #[test]
    fn a_labels_folder_pairs_with_the_images_folder_ultralytics_reads() {
        assert_eq!(
            images_folder_of(Path::new("ds/yolo/labels/val")),
            Some(PathBuf::from("ds/yolo/images/val"))
        );
        assert_eq!(
            images_folder_of(Path::new("labels/run/labels")),
            Some(PathBuf::from("labels/run/images"))
        );
        assert_eq!(images_folder_of(Path::new("predict/out")), None);
    }
}
