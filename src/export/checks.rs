//! What the export checks before and while it labels, so that a user's files are never
//! touched and no label is silently wrong: where the output goes, instance file names,
//! keypoint lists, intrinsics and the colour images the labels refer to.

use std::path::{Path, PathBuf};

use crate::export::error::ExportError;
use crate::export::summary::SequenceSummary;
use crate::io::class_schema::ClassLibrary;
use crate::io::sequence::Sequence;
use crate::model::annotation::Annotation;

/// `path` made absolute, with the part that exists resolved (symbolic links, `..`).
pub(crate) fn resolved(path: &Path) -> PathBuf {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_owned());
    let mut existing = absolute.as_path();
    let mut rest = Vec::new();
    loop {
        if let Ok(canonical) = std::fs::canonicalize(existing) {
            let mut out = canonical;
            for part in rest.iter().rev() {
                if *part == std::ffi::OsStr::new("..") {
                    out.pop();
                } else if *part != std::ffi::OsStr::new(".") {
                    out.push(part);
                }
            }
            return out;
        }
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_owned());
                existing = parent;
            }
            _ => return absolute,
        }
    }
}

/// The output of `sequence` must not be, hold or lie inside any sequence of the run,
/// except in a sequence's own `labels/` folder.
pub(crate) fn check_output_location(
    sequence: &Path,
    destination: &Path,
    sequences: &[PathBuf],
) -> Result<(), ExportError> {
    for other in sequences.iter().filter(|s| s.is_dir()) {
        let root = resolved(other);
        let relation = if root == destination {
            Some("is")
        } else if root.starts_with(destination) {
            Some("holds")
        } else if destination.starts_with(&root) && !destination.starts_with(root.join("labels")) {
            Some("lies inside")
        } else {
            None
        };
        if let Some(relation) = relation {
            return Err(ExportError::OutputOverlapsSequence {
                sequence: sequence.to_owned(),
                destination: destination.to_owned(),
                relation,
                other: other.clone(),
            });
        }
    }
    Ok(())
}

/// Instances must write distinct shape model files (`a/b` and `a_b` would not).
pub(crate) fn check_instance_files(
    root: &Path,
    objects: &[crate::geometry::visibility::PreparedObject],
) -> Result<(), ExportError> {
    let mut seen: std::collections::BTreeMap<String, &str> = std::collections::BTreeMap::new();
    for object in objects {
        let stem = crate::pose::shape_model::instance_file_stem(&object.instance);
        if let Some(first) = seen.insert(stem.clone(), &object.instance) {
            return Err(ExportError::SameShapeModelFile {
                sequence: root.to_owned(),
                first: first.to_owned(),
                second: object.instance.clone(),
                file: format!("{stem}.json"),
            });
        }
    }
    Ok(())
}

/// Keeps the objects whose keypoints match their class's list; the others are refused
/// (or, with `allow_unknown_keypoints`, labelled without the keypoints that do not fit),
/// and the summary says so. Refusing every object is an error.
pub(crate) fn check_keypoint_lists(
    root: &Path,
    mut annotation: Annotation,
    library: &ClassLibrary,
    allow_unknown_keypoints: bool,
    summary: &mut SequenceSummary,
) -> Result<Annotation, ExportError> {
    annotation.objects.retain(|object| {
        let list =
            crate::model::keypoint_list::KeypointList::of(object, library.get(&object.class));
        let source = library
            .source_of(&object.class)
            .map(|p| p.display().to_string());
        let problems = list.problems(object, source.as_deref());
        let refuse = !list.is_labelable() && !allow_unknown_keypoints;
        for (error, words) in problems {
            if error && refuse {
                summary.refused_objects.push(words);
            } else {
                summary.keypoint_warnings.push(words);
            }
        }
        !refuse
    });
    if annotation.objects.is_empty() && !summary.refused_objects.is_empty() {
        return Err(ExportError::NoLabelableObject {
            sequence: root.to_owned(),
            reasons: summary.refused_objects.clone(),
        });
    }
    Ok(annotation)
}

/// Notes the input's errors in the summary; labels made with fallback intrinsics would be
/// wrong, so what `kpa info` reports about them stops the export.
pub(crate) fn check_input(
    root: &Path,
    sequence: &Sequence,
    summary: &mut SequenceSummary,
) -> Result<(), ExportError> {
    summary.input_errors = sequence
        .problems
        .iter()
        .filter(|p| p.severity == crate::model::Severity::Error)
        .map(ToString::to_string)
        .collect();
    if sequence.intrinsics_errors.is_empty() {
        return Ok(());
    }
    let words: Vec<String> = sequence
        .intrinsics_errors
        .iter()
        .map(ToString::to_string)
        .collect();
    Err(ExportError::Intrinsics {
        sequence: root.to_owned(),
        problems: words.join("; "),
    })
}
