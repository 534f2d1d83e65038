//! The project list: every sequence of a folder of sequences with where it stands, the
//! next and previous unfinished one, and the export of all complete ones in one run.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use egui::{Color32, RichText};

use crate::gui::command::{Command, Commands};
use crate::gui::jobs::ExportJob;
use crate::io::class_schema::ClassLibrary;
use crate::project::status::{Labels, Progress, SequenceStatus};
use crate::project::{Project, ProjectError};

/// An open project and what the window knows of it.
#[derive(Debug)]
pub struct ProjectState {
    /// The folder and its sequences.
    pub project: Project,
    /// Each sequence's state, in the project's order.
    pub statuses: Vec<SequenceStatus>,
    /// The sequence open in the window, if it is one of the project's.
    pub current: Option<usize>,
    /// The export of all, while it runs.
    pub export: Option<ExportJob>,
    /// "Export all" was clicked: the panel says what it will do and waits for a yes.
    pub confirming_export: bool,
    /// What the last export of all did, in words.
    pub message: Option<String>,
}

impl ProjectState {
    /// Opens the project in `root` with labels in `labels_root`.
    pub fn open(
        root: &Path,
        labels_root: Option<PathBuf>,
        library: &ClassLibrary,
    ) -> Result<Self, ProjectError> {
        let project = Project::discover(root, labels_root)?;
        let statuses = project.statuses(library);
        Ok(Self {
            project,
            statuses,
            current: None,
            export: None,
            confirming_export: false,
            message: None,
        })
    }

    /// Reads every state again.
    pub fn refresh(&mut self, library: &ClassLibrary) {
        self.statuses = self.project.statuses(library);
    }

    /// Reads the open sequence's state again.
    pub fn refresh_current(&mut self, library: &ClassLibrary) {
        if let Some(i) = self.current {
            let sequence = &self.project.sequences[i];
            self.statuses[i] =
                SequenceStatus::read(sequence, &self.project.labels_folder(sequence), library);
        }
    }

    /// The index of the sequence in folder `path`, if it is one of the project's.
    #[must_use]
    pub fn index_of(&self, path: &Path) -> Option<usize> {
        let wanted = comparable(path);
        self.project
            .sequences
            .iter()
            .position(|s| comparable(s) == wanted)
    }

    /// The sequences "Export all" labels.
    #[must_use]
    pub fn to_export(&self) -> Vec<PathBuf> {
        self.statuses
            .iter()
            .filter(|s| s.wants_export())
            .map(|s| s.sequence.clone())
            .collect()
    }
}

fn comparable(path: &Path) -> PathBuf {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned())
}

fn color_of(status: &SequenceStatus) -> Color32 {
    match (&status.progress, status.labels) {
        (Progress::Unreadable(_), _) => Color32::from_rgb(255, 90, 90),
        (Progress::Skipped { .. }, _) => Color32::GRAY,
        (Progress::NotStarted, _) => Color32::LIGHT_GRAY,
        (Progress::InProgress { .. }, _) => Color32::from_rgb(255, 170, 60),
        (Progress::Complete { .. }, Labels::UpToDate) => Color32::from_rgb(120, 220, 120),
        (Progress::Complete { .. }, Labels::Outdated) => Color32::from_rgb(230, 220, 90),
        (Progress::Complete { .. }, Labels::None) => Color32::from_rgb(150, 200, 255),
    }
}

/// The project panel.
pub fn project_panel_ui(ui: &mut egui::Ui, state: &ProjectState, commands: &mut Commands) {
    let name = state.project.root.file_name().map_or_else(
        || state.project.root.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    ui.horizontal(|ui| {
        ui.strong(format!("Project {name}"));
        if ui
            .small_button("Close project")
            .on_hover_text("Hide this list (the open sequence stays)")
            .clicked()
        {
            commands.push(Command::CloseProject);
        }
    });
    let unfinished = state.statuses.iter().filter(|s| s.unfinished()).count();
    ui.label(format!(
        "{} sequences, {unfinished} to annotate",
        state.statuses.len()
    ));
    ui.horizontal(|ui| {
        if ui
            .button("< Previous unfinished")
            .on_hover_text("Ctrl+Page Up")
            .clicked()
        {
            commands.push(Command::NextUnfinished { forward: false });
        }
        if ui
            .button("Next unfinished >")
            .on_hover_text("Ctrl+Page Down")
            .clicked()
        {
            commands.push(Command::NextUnfinished { forward: true });
        }
    });
    export_all_ui(ui, state, commands);
    ui.separator();
    egui::ScrollArea::vertical()
        .id_salt("project-list")
        .show(ui, |ui| {
            for (i, status) in state.statuses.iter().enumerate() {
                let folder = status.sequence.file_name().map_or_else(
                    || status.sequence.display().to_string(),
                    |n| n.to_string_lossy().into_owned(),
                );
                let open = state.current == Some(i);
                if ui
                    .selectable_label(open, RichText::new(&folder).strong())
                    .on_hover_text(status.sequence.display().to_string())
                    .clicked()
                    && !open
                {
                    commands.push(Command::OpenProjectSequence(i));
                }
                ui.label(
                    RichText::new(status.words())
                        .color(color_of(status))
                        .small(),
                );
            }
        });
}

/// "Export all", its confirmation (what it will label, replace and leave out), progress
/// and outcome.
fn export_all_ui(ui: &mut egui::Ui, state: &ProjectState, commands: &mut Commands) {
    if let Some(job) = &state.export {
        ui.add(egui::ProgressBar::new(job.fraction()).show_percentage());
        if ui.button("Cancel export of all").clicked() {
            commands.push(Command::CancelProjectExport);
        }
        return;
    }
    let to_export = state.to_export();
    if state.confirming_export {
        let replaced = state
            .statuses
            .iter()
            .filter(|s| s.wants_export() && s.labels == Labels::Outdated)
            .count();
        let incomplete = state
            .statuses
            .iter()
            .filter(|s| matches!(s.progress, Progress::InProgress { .. }))
            .count();
        let mut words = format!("Export {} complete sequences", to_export.len());
        if replaced > 0 {
            let _ = write!(
                words,
                ", replacing the labels of {replaced} that are older than their annotation"
            );
        }
        if incomplete > 0 {
            let _ = write!(
                words,
                "; {incomplete} with keypoints missing are left out (finish or skip them)"
            );
        }
        ui.label(words);
        ui.horizontal(|ui| {
            if !to_export.is_empty() && ui.button("Export these").clicked() {
                commands.push(Command::ExportAll { confirmed: true });
            }
            if ui.button("Cancel").clicked() {
                commands.push(Command::DismissExportAll);
            }
        });
    } else if ui
        .add_enabled(
            !to_export.is_empty(),
            egui::Button::new(format!("Export all ({})...", to_export.len())),
        )
        .on_hover_text(
            "Label every complete sequence whose labels are missing or older than its annotation, in one run",
        )
        .on_disabled_hover_text("No complete sequence needs labels")
        .clicked()
    {
        commands.push(Command::ExportAll { confirmed: false });
    }
    if let Some(message) = &state.message {
        ui.label(message);
    }
}
