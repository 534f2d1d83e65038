//! "Open a sequence folder" by typing its path (with completion): File → Open by path, and
//! the fallback where the system's folder dialog cannot be shown.

use std::path::PathBuf;

use crate::gui::command::{Command, Commands};
use crate::gui::dialogs::PathKind;
use crate::gui::path_field::path_field;

/// The prompt's state while it is shown.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct OpenPrompt {
    /// The path typed so far.
    pub text: String,
    /// Why the prompt is shown instead of a dialog, or what was wrong with the last path.
    pub note: Option<String>,
}

impl OpenPrompt {
    /// A prompt starting from `folder` (the last opened sequence's parent, say), with
    /// `note` shown above the field.
    #[must_use]
    pub fn new(folder: Option<PathBuf>, note: Option<String>) -> Self {
        let text = folder.map_or_else(String::new, |f| {
            let text = f.display().to_string();
            if text.ends_with('/') {
                text
            } else {
                text + "/"
            }
        });
        Self { text, note }
    }
}

/// Draws the prompt as a window over the others.
pub fn open_prompt_ui(ctx: &egui::Context, prompt: &mut OpenPrompt, commands: &mut Commands) {
    egui::Window::new("Open a sequence folder")
        .collapsible(false)
        .resizable(false)
        .anchor(egui::Align2::CENTER_TOP, egui::vec2(0.0, 80.0))
        .show(ctx, |ui| {
            if let Some(note) = &prompt.note {
                ui.label(egui::RichText::new(note).color(egui::Color32::from_rgb(255, 190, 80)));
            }
            let field = path_field(ui, "folder", &mut prompt.text, PathKind::Folder, 420.0);
            let typed = prompt.text.trim();
            let entered = field.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
            ui.horizontal(|ui| {
                let open = ui.add_enabled(!typed.is_empty(), egui::Button::new("Open"));
                if (open.clicked() || entered) && !typed.is_empty() {
                    let path = PathBuf::from(crate::gui::path_field::expand_home(typed));
                    if path.is_dir() {
                        commands.push(Command::Open(path));
                    } else {
                        prompt.note = Some(format!("{typed} is not a folder"));
                    }
                }
                if ui.button("Browse...").clicked() {
                    commands.push(Command::PickAndOpen);
                }
                if ui.button("Cancel").clicked() {
                    commands.push(Command::CloseOpenPrompt);
                }
            });
        });
}
