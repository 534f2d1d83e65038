//! What the window's widgets hold between frames (text fields and choices), apart from
//! the document and the session they act on.

use std::path::PathBuf;

use crate::gui::dialogs::{NO_DIALOG, PathKind, Picked, pick};
use crate::io::class_schema::ClassLibrary;
use crate::model::annotation::Annotation;
use crate::refine::RefineMethod;

/// Text fields and choices of the panels.
#[derive(Debug, Clone, Default)]
pub struct WidgetState {
    /// Text of the rename field.
    pub rename_text: String,
    /// The keypoint (object, index) the rename field's text was filled for: another
    /// selection refills it with that keypoint's name.
    pub rename_target: Option<(usize, usize)>,
    /// Class chosen for a new object.
    pub new_object_class: String,
    /// Name of a class typed in.
    pub custom_class_name: String,
    /// Its keypoint names, comma separated.
    pub custom_class_keypoints: String,
    /// Text of the skip reason field.
    pub skip_reason_text: String,
    /// Replace an existing export.
    pub export_force: bool,
    /// Refinement of the export.
    pub export_method: RefineMethod,
    /// The export's output folder, as typed (empty: `<sequence>/labels`).
    pub export_out_text: String,
    /// Reference file text field.
    pub review_reference_text: String,
    /// Class whose histogram is shown.
    pub review_class: Option<String>,
    /// The recording to bring keypoints from, as typed.
    pub transfer_source_text: String,
    /// Whether Browse buttons may show the system's dialog (the app sets it each frame).
    pub native_dialogs: bool,
    /// The label of the path field whose Browse found no dialog to show.
    pub no_dialog_for: Option<&'static str>,
}

impl WidgetState {
    /// The export's output folder: the typed one (a leading `~` is the home folder), or
    /// `None` for `<sequence>/labels`.
    #[must_use]
    pub fn export_out(&self) -> Option<PathBuf> {
        let typed = self.export_out_text.trim();
        (!typed.is_empty()).then(|| PathBuf::from(crate::gui::path_field::expand_home(typed)))
    }

    /// Browse for the path field labelled `label` holding `text`: the system's dialog,
    /// or, where none can be shown, a note under the field (see [`Self::no_dialog_for`]).
    pub fn browse(&mut self, label: &'static str, kind: PathKind, title: &str) -> Option<PathBuf> {
        match pick(kind, title, self.native_dialogs) {
            Picked::Path(path) => {
                self.no_dialog_for = None;
                Some(path)
            }
            Picked::Cancelled => None,
            Picked::Unavailable => {
                self.no_dialog_for = Some(label);
                None
            }
        }
    }

    /// Says under the field labelled `label` that its Browse found no dialog, if it did.
    pub fn no_dialog_note(&self, ui: &mut egui::Ui, label: &str) {
        if self.no_dialog_for == Some(label) {
            ui.label(egui::RichText::new(NO_DIALOG).color(egui::Color32::from_rgb(255, 190, 80)));
        }
    }
}

impl WidgetState {
    /// The fields for a sequence just opened: its skip reason, the first class and the
    /// reference file that came with it.
    #[must_use]
    pub fn for_sequence(
        annotation: &Annotation,
        library: &ClassLibrary,
        reference: Option<&std::path::Path>,
    ) -> Self {
        Self {
            skip_reason_text: annotation.skip_reason.clone().unwrap_or_default(),
            new_object_class: library
                .iter()
                .next()
                .map(|c| c.name.clone())
                .unwrap_or_default(),
            export_method: RefineMethod::Icp,
            review_reference_text: reference
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
            ..Self::default()
        }
    }
}
