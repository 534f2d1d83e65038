//! The annotation being edited: every change goes through [`Document::edit`], which keeps
//! an undo history and saves the file atomically at once, so that closing or crashing
//! loses at most the edit in progress (a drag not yet released).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::io::annotation::{AnnotationError, read_annotation, write_annotation};
use crate::model::annotation::Annotation;

/// Gaps between two inputs longer than this are not counted as annotation time.
pub const IDLE_CUTOFF: Duration = Duration::from_secs(30);

/// Undo steps kept.
const UNDO_LIMIT: usize = 500;

/// An annotation file open for editing.
#[derive(Debug)]
pub struct Document {
    path: PathBuf,
    annotation: Annotation,
    undo: Vec<Annotation>,
    redo: Vec<Annotation>,
    /// The state before a gesture (a drag) that is still going on.
    gesture_start: Option<Annotation>,
    /// Counts edits, so that views know when to recompute.
    revision: u64,
    /// Active seconds recorded in the file when it was opened, plus this session's.
    active_time_s: f64,
    last_input: Option<Instant>,
    last_save_error: Option<String>,
}

impl Document {
    /// Opens `path`, or starts an empty annotation when the file does not exist yet (it
    /// is written at the first edit).
    pub fn open(path: &Path) -> Result<Self, AnnotationError> {
        let annotation = if path.exists() {
            read_annotation(path)?
        } else {
            Annotation::default()
        };
        Ok(Self {
            path: path.to_owned(),
            active_time_s: annotation.annotation_time_s.unwrap_or(0.0),
            annotation,
            undo: Vec::new(),
            redo: Vec::new(),
            gesture_start: None,
            revision: 0,
            last_input: None,
            last_save_error: None,
        })
    }

    /// The file.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The annotation as it is now.
    #[must_use]
    pub fn annotation(&self) -> &Annotation {
        &self.annotation
    }

    /// Increases with every change, undo and redo included.
    #[must_use]
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// Why the last save failed, if it did (the edit is kept in memory and saved again
    /// with the next one).
    #[must_use]
    pub fn save_error(&self) -> Option<&str> {
        self.last_save_error.as_deref()
    }

    /// Active annotation time so far, seconds.
    #[must_use]
    pub fn active_time_s(&self) -> f64 {
        self.active_time_s
    }

    /// Counts the time since the previous input as active, unless the user was idle
    /// longer than [`IDLE_CUTOFF`]. Call on every frame with user input.
    pub fn note_input(&mut self, now: Instant) {
        if let Some(last) = self.last_input {
            let gap = now.saturating_duration_since(last);
            if gap <= IDLE_CUTOFF {
                self.active_time_s += gap.as_secs_f64();
            }
        }
        self.last_input = Some(now);
    }

    /// Applies one edit as one undo step and saves. Edits that change nothing leave no
    /// step behind.
    pub fn edit(&mut self, change: impl FnOnce(&mut Annotation)) {
        let before = self.annotation.clone();
        change(&mut self.annotation);
        if self.annotation != before {
            self.push_undo(before);
            self.changed();
        }
    }

    /// Starts a gesture whose intermediate states are not undo steps (dragging a
    /// keypoint along the surface).
    pub fn begin_gesture(&mut self) {
        if self.gesture_start.is_none() {
            self.gesture_start = Some(self.annotation.clone());
        }
    }

    /// Changes the annotation during a gesture, without saving.
    pub fn update_gesture(&mut self, change: impl FnOnce(&mut Annotation)) {
        self.begin_gesture();
        change(&mut self.annotation);
        self.revision += 1;
    }

    /// Ends the gesture: one undo step for all of it, and a save.
    pub fn end_gesture(&mut self) {
        if let Some(before) = self.gesture_start.take()
            && before != self.annotation
        {
            self.push_undo(before);
            self.changed();
        }
    }

    /// Whether there is something to undo.
    #[must_use]
    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty()
    }

    /// Whether there is something to redo.
    #[must_use]
    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }

    /// Undoes the last edit; false when there is none.
    pub fn undo(&mut self) -> bool {
        self.end_gesture();
        let Some(previous) = self.undo.pop() else {
            return false;
        };
        self.redo
            .push(std::mem::replace(&mut self.annotation, previous));
        self.changed();
        true
    }

    /// Redoes the last undone edit; false when there is none.
    pub fn redo(&mut self) -> bool {
        self.end_gesture();
        let Some(next) = self.redo.pop() else {
            return false;
        };
        self.undo
            .push(std::mem::replace(&mut self.annotation, next));
        self.changed();
        true
    }

    /// Writes the file now (atomically), with the active time; false when it failed, and
    /// [`Document::save_error`] says why.
    pub fn save(&mut self) -> bool {
        let mut stored = self.annotation.clone();
        stored.annotation_time_s = (self.active_time_s > 0.0).then_some(self.active_time_s);
        match write_annotation(&self.path, &stored) {
            Ok(()) => {
                self.last_save_error = None;
                true
            }
            Err(error) => {
                self.last_save_error = Some(error.to_string());
                false
            }
        }
    }

    fn push_undo(&mut self, before: Annotation) {
        self.undo.push(before);
        if self.undo.len() > UNDO_LIMIT {
            self.undo.remove(0);
        }
        self.redo.clear();
    }

    fn changed(&mut self) {
        self.revision += 1;
        self.save();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::annotation::AnnotatedObject;

    fn object(instance: &str) -> AnnotatedObject {
        AnnotatedObject {
            class: "crate".to_owned(),
            instance: instance.to_owned(),
            keypoints: Vec::new(),
            extra: serde_json::Map::new(),
        }
    }

    #[test]
    fn every_edit_is_saved_and_undo_redo_restore_the_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("annotation.json");
        let mut document = Document::open(&path).expect("open");
        assert!(!path.exists(), "nothing is written before the first edit");
        document.edit(|a| a.objects.push(object("a")));
        document.edit(|a| a.objects.push(object("b")));
        assert_eq!(read_annotation(&path).expect("saved").objects.len(), 2);
        assert!(document.undo());
        assert_eq!(read_annotation(&path).expect("saved").objects.len(), 1);
        assert!(document.redo());
        assert_eq!(read_annotation(&path).expect("saved").objects.len(), 2);
        document.edit(|_| {});
        assert!(document.undo() && document.undo() && !document.undo());
        assert!(read_annotation(&path).expect("saved").objects.is_empty());
    }

    #[test]
    fn a_gesture_is_one_undo_step_saved_when_it_ends() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("annotation.json");
        let mut document = Document::open(&path).expect("open");
        document.edit(|a| a.objects.push(object("a")));
        for step in 0..5 {
            document.update_gesture(|a| a.objects[0].instance = format!("a{step}"));
        }
        assert_eq!(
            read_annotation(&path).expect("saved").objects[0].instance,
            "a"
        );
        document.end_gesture();
        assert_eq!(
            read_annotation(&path).expect("saved").objects[0].instance,
            "a4"
        );
        assert!(document.undo());
        assert_eq!(document.annotation().objects[0].instance, "a");
    }

    #[test]
    fn active_time_skips_idle_gaps_and_survives_undo() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("annotation.json");
        let mut document = Document::open(&path).expect("open");
        let start = Instant::now();
        document.note_input(start);
        document.note_input(start + Duration::from_secs(10));
        document.note_input(start + Duration::from_secs(200)); // idle: not counted
        document.note_input(start + Duration::from_secs(205));
        assert!((document.active_time_s() - 15.0).abs() < 1e-9);
        document.edit(|a| a.skip = true);
        document.undo();
        let saved = read_annotation(&path).expect("saved");
        assert!((saved.annotation_time_s.expect("time") - 15.0).abs() < 1e-9);
        let reopened = Document::open(&path).expect("reopen");
        assert!((reopened.active_time_s() - 15.0).abs() < 1e-9);
    }
}
