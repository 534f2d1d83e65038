//! What the window shows around the open sequence: the welcome screen with nothing open,
//! the reconstruction prompt, and the words after exporting a project.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use egui::{Color32, RichText};

use crate::export::run::SequenceSummary;
use crate::gui::command::{Command, Commands};
use crate::gui::jobs::ReconstructJob;
use crate::gui::recent::RecentSequences;
use crate::io::sequence::{OpenOptions, Sequence};

/// The window with no sequence open: how to open one, the recent ones, and why the last
/// open failed.
pub(super) fn welcome_ui(
    ui: &mut egui::Ui,
    recent: &RecentSequences,
    open_error: Option<&str>,
    reconstruction: &ReconstructionState<'_>,
    commands: &mut Commands,
) {
    ui.vertical_centered(|ui| {
        ui.add_space(40.0);
        ui.heading("kpa: keypoint annotation of RGB-D sequences");
        ui.label(
            "Open a sequence folder, or a folder of sequences as a project (File > Open, or drop it on the window).",
        );
        if let Some(error) = open_error {
            ui.label(RichText::new(error).color(Color32::RED));
        }
        reconstruction_ui(ui, reconstruction, commands);
        if ui.button("Open by path...").clicked() {
            commands.push(Command::ShowOpenPrompt);
        }
        for path in recent.existing() {
            if ui.link(path.display().to_string()).clicked() {
                commands.push(Command::Open(path.clone()));
            }
        }
    });
}

/// What an export of all did, in words: how many were labelled, and each failure.
pub(super) fn export_all_words(
    sequences: &[PathBuf],
    results: &[Result<SequenceSummary, String>],
) -> String {
    let labelled = results
        .iter()
        .filter(|r| matches!(r, Ok(s) if s.output.is_some()))
        .count();
    let mut words = format!("exported {labelled} of {} sequences", results.len());
    for (sequence, result) in sequences.iter().zip(results) {
        let name = sequence
            .file_name()
            .unwrap_or(sequence.as_os_str())
            .to_string_lossy();
        match result {
            Ok(summary) => {
                if let Some(why) = &summary.skipped_because {
                    let _ = write!(words, "; {name}: not exported: {why}");
                }
            }
            Err(error) => {
                let _ = write!(words, "; {name}: {error}");
            }
        }
    }
    words
}

/// The reconstruction's offer, progress and outcome, for the panels.
pub(super) struct ReconstructionState<'a> {
    pub(super) offer: Option<&'a Path>,
    pub(super) job: Option<&'a ReconstructJob>,
    pub(super) message: Option<&'a str>,
}

/// Whether the folder holds a recording kpa can read but no reconstruction of it.
pub(super) fn lacks_reconstruction(root: &Path) -> bool {
    crate::io::reconstruction::find_reconstructions(root)
        .0
        .is_empty()
        && Sequence::open(root, &OpenOptions::default()).is_ok_and(|s| !s.frames.is_empty())
}

/// "Reconstruct" for a sequence without a reconstruction; the run's progress with
/// Cancel; what the last run did.
pub(super) fn reconstruction_ui(
    ui: &mut egui::Ui,
    state: &ReconstructionState<'_>,
    commands: &mut Commands,
) {
    if let Some(job) = state.job {
        let (done, total) = job.progress();
        ui.label(format!(
            "{} {}",
            if job.tracking {
                "Tracking the camera and fusing"
            } else {
                "Fusing"
            },
            job.root.display()
        ));
        ui.add(
            egui::ProgressBar::new(done as f32 / total.max(1) as f32)
                .desired_width(320.0)
                .text(format!("frame {done} of {total}")),
        );
        if job.cancelling() {
            ui.label("cancelling");
        } else if ui.button("Cancel reconstruction").clicked() {
            commands.push(Command::CancelReconstruct);
        }
    } else if state.offer.is_some() {
        ui.label(
            "kpa can make a reconstruction from the depth frames (as `kpa reconstruct` \
             does: at the trajectory's poses, or tracking the camera when there is none), \
             then open the sequence with it.",
        );
        if let Some(root) = state.offer
            && ui.button("Reconstruct").clicked()
        {
            commands.push(Command::Reconstruct(root.to_owned()));
        }
    }
    if let Some(message) = state.message {
        ui.label(message);
    }
}
