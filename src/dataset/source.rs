//! One sequence's export as a merged dataset reads it: `summary.json` (which sequence),
//! `coco.json` (every labelled image and object), the instances' shape models and the
//! BOP files when the export wrote them.

use std::path::{Path, PathBuf};

use crate::dataset::DatasetError;
use crate::export::staging::is_kpa_output;
use crate::io::coco::{CocoDataset, read_coco};
use crate::pose::shape_model::ShapeModel;

/// One sequence's export.
#[derive(Debug, Clone)]
pub struct ExportSource {
    /// The export folder.
    pub export: PathBuf,
    /// The sequence it labelled (absolute, from `summary.json`).
    pub sequence: PathBuf,
    /// The sequence's folder name: its name in the dataset.
    pub name: String,
    /// Its COCO file, images in frame order.
    pub coco: CocoDataset,
    /// The instances' shape models (`shape_model/*.json`), if written.
    pub shape_models: Vec<ShapeModel>,
    /// `bop/scene_camera.json`, `bop/scene_gt.json` and `bop/objects.json`, if written.
    pub bop: Option<[serde_json::Value; 3]>,
    /// Per COCO image id, the indices of its annotations.
    pub annotations_of_image: std::collections::HashMap<u64, Vec<usize>>,
}

impl ExportSource {
    /// Reads the export at `path`: an export folder, or a sequence folder whose
    /// `labels/` is one.
    pub fn read(path: &Path) -> Result<Self, DatasetError> {
        let export = if is_kpa_output(path) {
            path.to_owned()
        } else if is_kpa_output(&path.join("labels")) {
            path.join("labels")
        } else {
            return Err(DatasetError::NotAnExport(path.to_owned()));
        };
        let summary = read_json(&export.join("summary.json"))?;
        let sequence = summary
            .get("sequence")
            .and_then(serde_json::Value::as_str)
            .map(PathBuf::from)
            .ok_or_else(|| DatasetError::Invalid {
                path: export.join("summary.json"),
                message: "no \"sequence\" string".to_owned(),
            })?;
        let name = sequence.file_name().map_or_else(
            || sequence.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        let coco_path = export.join("coco.json");
        if !coco_path.is_file() {
            return Err(DatasetError::Invalid {
                path: export.clone(),
                message: "no coco.json: export the sequence with the coco format (the default `all` has it)".to_owned(),
            });
        }
        let mut coco = read_coco(&coco_path).map_err(|e| DatasetError::Invalid {
            path: coco_path.clone(),
            message: e.to_string(),
        })?;
        coco.images.sort_by_key(|i| i.id);
        let shape_models = read_shape_models(&export.join("shape_model"))?;
        let bop_folder = export.join("bop");
        let bop = if bop_folder.join("scene_gt.json").is_file() {
            Some([
                read_json(&bop_folder.join("scene_camera.json"))?,
                read_json(&bop_folder.join("scene_gt.json"))?,
                read_json(&bop_folder.join("objects.json"))?,
            ])
        } else {
            None
        };
        let mut annotations_of_image: std::collections::HashMap<u64, Vec<usize>> =
            std::collections::HashMap::new();
        for (index, annotation) in coco.annotations.iter().enumerate() {
            annotations_of_image
                .entry(annotation.image_id)
                .or_default()
                .push(index);
        }
        Ok(Self {
            export,
            sequence,
            name,
            coco,
            shape_models,
            bop,
            annotations_of_image,
        })
    }

    /// The annotations of the COCO image with id `image_id`.
    pub fn annotations_of(
        &self,
        image_id: u64,
    ) -> impl Iterator<Item = &crate::io::coco::CocoAnnotation> {
        self.annotations_of_image
            .get(&image_id)
            .into_iter()
            .flatten()
            .map(|&i| &self.coco.annotations[i])
    }

    /// Where the image named `file_name` in the COCO file lies: relative to the
    /// sequence folder (or absolute).
    #[must_use]
    pub fn image_path(&self, file_name: &str) -> PathBuf {
        self.sequence.join(file_name)
    }
}

fn read_json(path: &Path) -> Result<serde_json::Value, DatasetError> {
    let text = crate::io::read_text(path).map_err(|e| DatasetError::Invalid {
        path: path.to_owned(),
        message: e.source.to_string(),
    })?;
    serde_json::from_str(&text).map_err(|e| DatasetError::Invalid {
        path: path.to_owned(),
        message: format!("line {}: {e}", e.line()),
    })
}

fn read_shape_models(folder: &Path) -> Result<Vec<ShapeModel>, DatasetError> {
    let Ok(entries) = std::fs::read_dir(folder) else {
        return Ok(Vec::new());
    };
    let mut paths: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|path| {
            ShapeModel::read(path).map_err(|e| DatasetError::Invalid {
                path: path.clone(),
                message: e.to_string(),
            })
        })
        .collect()
}
