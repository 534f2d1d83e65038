//! Which shape model poses which detected class: models given one by one (`ID=FILE` or
//! `FILE`) or as a folder of an export's models, matched to the detector's class ids by
//! an explicit id or by their class name among the detector dataset's names. A single
//! model without an id whose class is not among the names (a `.dat` model has none)
//! poses every class.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::pose::ShapeModel;
use crate::pose::shape_model::ShapeModelError;

/// A shape model and the file it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedModel {
    /// The model.
    pub model: ShapeModel,
    /// Its file.
    pub path: PathBuf,
}

/// The models by class id.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassModels {
    by_id: BTreeMap<u64, LoadedModel>,
    /// The model for every class when only one was given, without an id.
    for_all: Option<LoadedModel>,
}

/// The models cannot be matched to the classes.
#[derive(Debug, thiserror::Error)]
pub enum ClassModelsError {
    /// A model file is unusable.
    #[error(transparent)]
    Model(#[from] ShapeModelError),
    /// A folder of models is unreadable or holds none.
    #[error("{}: {message}", path.display())]
    Folder {
        /// The folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The mapping is ambiguous or incomplete.
    #[error("{0}")]
    Mapping(String),
}

/// A `--model` argument: `FILE` or `ID=FILE`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelArgument {
    /// The class id, when given.
    pub class_id: Option<u64>,
    /// The model file.
    pub path: PathBuf,
}

impl std::str::FromStr for ModelArgument {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        if let Some((id, path)) = text.split_once('=')
            && let Ok(class_id) = id.trim().parse::<u64>()
        {
            return Ok(Self {
                class_id: Some(class_id),
                path: PathBuf::from(path),
            });
        }
        Ok(Self {
            class_id: None,
            path: PathBuf::from(text),
        })
    }
}

impl ClassModels {
    /// Loads `models` and every `.json` model in `folders`, and matches them to class ids
    /// through `class_names` (id to name), when given.
    pub fn load(
        models: &[ModelArgument],
        folders: &[PathBuf],
        class_names: Option<&BTreeMap<u64, String>>,
    ) -> Result<Self, ClassModelsError> {
        let mut loaded: Vec<(Option<u64>, LoadedModel)> = Vec::new();
        for argument in models {
            loaded.push((argument.class_id, load(&argument.path)?));
        }
        for folder in folders {
            let entries = std::fs::read_dir(folder).map_err(|e| ClassModelsError::Folder {
                path: folder.clone(),
                message: e.to_string(),
            })?;
            let mut paths: Vec<PathBuf> = entries
                .filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|e| e == "json"))
                .collect();
            paths.sort();
            if paths.is_empty() {
                return Err(ClassModelsError::Folder {
                    path: folder.clone(),
                    message: "no shape models (*.json) in this folder".to_owned(),
                });
            }
            for path in paths {
                loaded.push((None, load(&path)?));
            }
        }
        let named = |model: &LoadedModel| {
            class_names.is_some_and(|names| names.values().any(|n| *n == model.model.class))
        };
        if loaded.len() == 1 && loaded[0].0.is_none() && !named(&loaded[0].1) {
            return Ok(Self {
                by_id: BTreeMap::new(),
                for_all: loaded.pop().map(|(_, m)| m),
            });
        }
        let mut by_id: BTreeMap<u64, LoadedModel> = BTreeMap::new();
        for (id, model) in loaded {
            let id = match (id, class_names) {
                (Some(id), _) => id,
                (None, Some(names)) => names
                    .iter()
                    .find(|(_, name)| **name == model.model.class)
                    .map(|(id, _)| *id)
                    .ok_or_else(|| {
                        ClassModelsError::Mapping(format!(
                            "{}: class {:?} is not among the detector's classes ({}); give its id as --model ID=FILE",
                            model.path.display(),
                            model.model.class,
                            names
                                .iter()
                                .map(|(id, name)| format!("{id}: {name}"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ))
                    })?,
                (None, None) => {
                    return Err(ClassModelsError::Mapping(format!(
                        "{}: several models need the detector's class ids: give --dataset (its dataset.yaml or COCO file) or --model ID=FILE",
                        model.path.display()
                    )));
                }
            };
            if let Some(other) = by_id.get(&id) {
                return Err(ClassModelsError::Mapping(format!(
                    "class {id} has two models, {} and {}; keep one (a dataset's shape_models/ holds one per class)",
                    other.path.display(),
                    model.path.display()
                )));
            }
            by_id.insert(id, model);
        }
        Ok(Self {
            by_id,
            for_all: None,
        })
    }

    /// The model for a detected class.
    #[must_use]
    pub fn get(&self, class_id: Option<u64>) -> Option<&LoadedModel> {
        self.for_all
            .as_ref()
            .or_else(|| class_id.and_then(|id| self.by_id.get(&id)))
    }

    /// Every model.
    pub fn iter(&self) -> impl Iterator<Item = &LoadedModel> {
        self.for_all.iter().chain(self.by_id.values())
    }

    /// The class ids with a model (none when one model poses every class).
    #[must_use]
    pub fn class_ids(&self) -> Vec<u64> {
        self.by_id.keys().copied().collect()
    }
}

fn load(path: &Path) -> Result<LoadedModel, ClassModelsError> {
    let model = ShapeModel::read(path)?;
    if let Some(problem) = model.problem() {
        return Err(ClassModelsError::Mapping(format!(
            "{}: {problem}",
            path.display()
        )));
    }
    Ok(LoadedModel {
        model,
        path: path.to_owned(),
    })
}
