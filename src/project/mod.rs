//! A project: a folder whose subfolders are sequences of one labelling job, gone through
//! one after another ([`status`] says where each one stands) and exported together.

pub mod status;

use std::path::{Path, PathBuf};

use crate::io::class_schema::ClassLibrary;
use crate::project::status::SequenceStatus;

/// A folder of sequences.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Project {
    /// The folder.
    pub root: PathBuf,
    /// Its sequence folders (the subfolders kpa recognises as recordings), by name.
    pub sequences: Vec<PathBuf>,
    /// Where labels go: `<labels_root>/<sequence folder name>`; `None`:
    /// `<sequence>/labels` (as `kpa --export --out`).
    pub labels_root: Option<PathBuf>,
}

/// A folder that cannot be opened as a project.
#[derive(Debug, thiserror::Error)]
pub enum ProjectError {
    /// The folder cannot be listed.
    #[error("{}: cannot list the folder: {source}", path.display())]
    Unreadable {
        /// The folder.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// No subfolder holds a recording.
    #[error(
        "{}: no subfolder is a sequence (TUM lists, a .klg log or frame-NNNNNN.depth.png images, or a sequence.toml)",
        path.display()
    )]
    NoSequences {
        /// The folder.
        path: PathBuf,
    },
}

impl Project {
    /// The project of the sequences directly inside `root`, labelled into `labels_root`.
    pub fn discover(root: &Path, labels_root: Option<PathBuf>) -> Result<Self, ProjectError> {
        let entries = std::fs::read_dir(root).map_err(|source| ProjectError::Unreadable {
            path: root.to_owned(),
            source,
        })?;
        let mut sequences: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.is_dir() && crate::io::sequence::looks_like_sequence(p))
            .collect();
        if sequences.is_empty() {
            return Err(ProjectError::NoSequences {
                path: root.to_owned(),
            });
        }
        sequences.sort();
        Ok(Self {
            root: root.to_owned(),
            sequences,
            labels_root,
        })
    }

    /// Where the export writes `sequence`'s labels.
    #[must_use]
    pub fn labels_folder(&self, sequence: &Path) -> PathBuf {
        crate::export::run::output_folder(sequence, self.labels_root.as_deref())
    }

    /// Where each sequence stands, in the project's order.
    #[must_use]
    pub fn statuses(&self, library: &ClassLibrary) -> Vec<SequenceStatus> {
        self.sequences
            .iter()
            .map(|s| SequenceStatus::read(s, &self.labels_folder(s), library))
            .collect()
    }
}

/// The next sequence after `from` (or the first, with `None`) that still needs keypoints
/// placed ([`SequenceStatus::unfinished`]), going `forward` or back and wrapping around;
/// `None` when every other one is finished.
#[must_use]
pub fn next_unfinished(
    statuses: &[SequenceStatus],
    from: Option<usize>,
    forward: bool,
) -> Option<usize> {
    let n = statuses.len();
    if n == 0 {
        return None;
    }
    let start = from.unwrap_or(if forward { n - 1 } else { 0 });
    let order = (1..=n).map(|step| {
        if forward {
            (start + step) % n
        } else {
            (start + n - step % n) % n
        }
    });
    order
        .filter(|&i| Some(i) != from)
        .find(|&i| statuses[i].unfinished())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::project::status::Labels;
    use crate::project::status::Progress;

    fn status(progress: Progress) -> SequenceStatus {
        SequenceStatus {
            sequence: PathBuf::from("s"),
            progress,
            labels: Labels::None,
        }
    }

    #[test]
    fn next_unfinished_wraps_around_both_ways_and_skips_finished_ones() {
        let statuses = vec![
            status(Progress::NotStarted),
            status(Progress::Complete { placed: 8 }),
            status(Progress::InProgress {
                placed: 3,
                expected: 8,
            }),
            status(Progress::Skipped { reason: None }),
        ];
        assert_eq!(next_unfinished(&statuses, None, true), Some(0));
        assert_eq!(next_unfinished(&statuses, Some(0), true), Some(2));
        assert_eq!(next_unfinished(&statuses, Some(2), true), Some(0));
        assert_eq!(next_unfinished(&statuses, Some(1), false), Some(0));
        assert_eq!(next_unfinished(&statuses, Some(0), false), Some(2));
        assert_eq!(next_unfinished(&statuses, None, false), Some(2));
        let done = vec![
            status(Progress::Complete { placed: 8 }),
            status(Progress::NotStarted),
        ];
        assert_eq!(next_unfinished(&done, Some(1), true), None);
        assert_eq!(next_unfinished(&[], None, true), None);
    }
}
