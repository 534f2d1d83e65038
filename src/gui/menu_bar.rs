//! The menu bar: File (open, recent, quit), Edit (undo, redo) and the tab switches.

use crate::gui::app::{OPEN, REDO, UNDO};
use crate::gui::command::Tab;
use crate::gui::command::{Command, Commands};
use crate::gui::recent::RecentSequences;
use crate::gui::session::Session;

/// Draws the menu bar.
pub fn menu_bar_ui(
    ui: &mut egui::Ui,
    recent: &RecentSequences,
    session: Option<&Session>,
    tab: Tab,
    commands: &mut Commands,
) {
    egui::MenuBar::new().ui(ui, |ui| {
        ui.menu_button("File", |ui| {
            if ui
                .add(
                    egui::Button::new("Open sequence...")
                        .shortcut_text(ui.ctx().format_shortcut(&OPEN)),
                )
                .clicked()
            {
                commands.push(Command::PickAndOpen);
            }
            if ui.button("Open by path...").clicked() {
                commands.push(Command::ShowOpenPrompt);
            }
            ui.menu_button("Recent", |ui| {
                let mut any = false;
                for path in recent.existing() {
                    any = true;
                    if ui.button(path.display().to_string()).clicked() {
                        commands.push(Command::Open(path.clone()));
                    }
                }
                if !any {
                    ui.label("none yet");
                }
            });
            if ui.button("Quit").clicked() {
                commands.push(Command::Quit);
            }
        });
        if let Some(session) = session {
            ui.menu_button("Edit", |ui| {
                if ui
                    .add_enabled(
                        session.document.can_undo(),
                        egui::Button::new("Undo").shortcut_text(ui.ctx().format_shortcut(&UNDO)),
                    )
                    .clicked()
                {
                    commands.push(Command::Undo);
                }
                if ui
                    .add_enabled(
                        session.document.can_redo(),
                        egui::Button::new("Redo").shortcut_text(ui.ctx().format_shortcut(&REDO)),
                    )
                    .clicked()
                {
                    commands.push(Command::Redo);
                }
            });
        }
        ui.separator();
        for (shown, label, key) in [
            (Tab::Scene, "3D view", "F1"),
            (Tab::Frame, "Frame view", "F2"),
            (Tab::Review, "Review", "F3"),
        ] {
            if ui
                .selectable_label(tab == shown, label)
                .on_hover_text(key)
                .clicked()
            {
                commands.push(Command::ShowTab(shown));
            }
        }
    });
}
