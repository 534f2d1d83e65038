//! What a labelling run labels with besides the recording itself: the objects, their
//! classes, the trajectory and its clock, the method and its parameters. An export records
//! its setup in `summary.json`, so that a review of the export labels exactly as the
//! export did, whatever the folder's files or the user's classes say by then.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::io::class_schema::ClassLibrary;
use crate::io::sequence::{OpenOptions, Sequence};
use crate::model::annotation::Annotation;
use crate::model::class_schema::ClassSchema;
use crate::pipeline::PipelineParams;
use crate::refine::RefineMethod;

/// Everything a labelling run labels a sequence with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabellingSetup {
    /// The annotation file the objects were read from (absolute).
    pub annotation_file: PathBuf,
    /// The objects labelled, as the run took them from that file (after the keypoint
    /// lists were checked against the classes).
    pub annotation: Annotation,
    /// The schemas of the objects' classes, as the run knew them.
    pub classes: Vec<ClassSchema>,
    /// The trajectory file the poses came from (absolute), when they came from a file.
    pub trajectory: Option<PathBuf>,
    /// Seconds added to each image's timestamp to find its pose (`trajectory_offset_s`).
    pub trajectory_offset_s: f64,
    /// The refinement method.
    pub method: RefineMethod,
    /// Every how many frames one was labelled.
    pub every: usize,
    /// The pipeline's parameters.
    pub params: PipelineParams,
}

impl LabellingSetup {
    /// The setup a run over `sequence` labels with: `annotation` (read from
    /// `annotation_file`) with the classes of `library` its objects use.
    #[must_use]
    pub fn new(
        sequence: &Sequence,
        annotation_file: &Path,
        annotation: Annotation,
        library: &ClassLibrary,
        method: RefineMethod,
        every: usize,
        params: PipelineParams,
    ) -> Self {
        let mut classes: Vec<ClassSchema> = annotation
            .objects
            .iter()
            .filter_map(|o| library.get(&o.class).cloned())
            .collect();
        classes.sort_by(|a, b| a.name.cmp(&b.name));
        classes.dedup_by(|a, b| a.name == b.name);
        let trajectory = sequence.trajectory.as_ref();
        Self {
            annotation_file: absolute(annotation_file),
            annotation,
            classes,
            trajectory: trajectory.and_then(|t| t.path.as_deref()).map(absolute),
            trajectory_offset_s: trajectory.map_or(0.0, |t| t.offset_s),
            method,
            every: every.max(1),
            params,
        }
    }

    /// How to open the sequence to find the poses the run used.
    #[must_use]
    pub fn open_options(&self) -> OpenOptions {
        OpenOptions {
            trajectory: self.trajectory.clone(),
            trajectory_offset_s: Some(self.trajectory_offset_s),
        }
    }

    /// The built-in classes with the run's own schemas in place of those of their names.
    #[must_use]
    pub fn class_library(&self) -> ClassLibrary {
        let mut library = ClassLibrary::built_in();
        for schema in &self.classes {
            library.insert(schema.clone());
        }
        library
    }
}

fn absolute(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_owned())
}
