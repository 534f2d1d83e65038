//! What the window's widgets hold between frames (text fields and choices), apart from
//! the document and the session they act on.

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
    /// Reference file text field.
    pub review_reference_text: String,
    /// Class whose histogram is shown.
    pub review_class: Option<String>,
    /// The recording to bring keypoints from, as typed.
    pub transfer_source_text: String,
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
