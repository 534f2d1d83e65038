//! The annotator window: the app state, its keyboard shortcuts and the one place where
//! commands ([`Command`]) are applied, once per frame: those of the window and the
//! project here, those of the open sequence in `session_commands.rs` (the document, the
//! selection, the frame shown and the jobs). The panels live in files of their own:
//! [`crate::gui::menu_bar`], [`crate::gui::side_panel`], [`crate::gui::scene_tab`],
//! [`crate::gui::frame_tab`] and [`crate::gui::review_tab`]; what shows around the open
//! sequence in `welcome.rs`, screenshots in [`crate::gui::screenshot`].

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egui::{Color32, Key, KeyboardShortcut, Modifiers, RichText};

use crate::export::run::ExportOptions;
use crate::gui::command::{Command, Commands, Tab};
use crate::gui::dialogs::{NO_DIALOG, PathKind, Picked, pick};
use crate::gui::jobs::{ExportJob, ReconstructJob};
use crate::gui::open_prompt::OpenPrompt;
use crate::gui::project_memory::RememberedProject;
use crate::gui::project_panel::ProjectState;
use crate::gui::recent::RecentSequences;
use crate::gui::screenshot::{ScreenshotPlan, take_screenshot};
use crate::gui::session::{Session, default_reference};
use crate::gui::session_commands::{apply_to_session, poll_jobs};
use crate::gui::welcome::{
    ReconstructionState, export_all_words, lacks_reconstruction, reconstruction_ui, welcome_ui,
};
use crate::gui::widgets::WidgetState;
use crate::io::class_schema::{ClassLibrary, ClassSchemaError};
use crate::io::sequence::{OpenOptions, Sequence};
use crate::model::class_schema::ClassSchema;

/// Undo.
pub const UNDO: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::Z);
/// Redo.
pub const REDO: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::Y);
/// Redo, the other common binding.
pub const REDO_SHIFT: KeyboardShortcut =
    KeyboardShortcut::new(Modifiers::COMMAND.plus(Modifiers::SHIFT), Key::Z);
/// Open a sequence.
pub const OPEN: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::O);
/// Start the export.
pub const EXPORT: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::E);
/// Open the project's next unfinished sequence.
pub const NEXT_UNFINISHED: KeyboardShortcut =
    KeyboardShortcut::new(Modifiers::COMMAND, Key::PageDown);
/// Open the project's previous unfinished sequence.
pub const PREVIOUS_UNFINISHED: KeyboardShortcut =
    KeyboardShortcut::new(Modifiers::COMMAND, Key::PageUp);

/// Frames per second of playback.
const PLAYBACK_FPS: f64 = 30.0;

/// What the 3D view says when a click meets no surface.
pub const MISSED_CLICK: &str =
    "The click missed the surface: nothing placed (a hole in the reconstruction, or background)";

/// Object colours, by object index.
pub const OBJECT_COLORS: [Color32; 6] = [
    Color32::from_rgb(255, 200, 40),
    Color32::from_rgb(80, 200, 255),
    Color32::from_rgb(255, 100, 180),
    Color32::from_rgb(140, 255, 120),
    Color32::from_rgb(200, 140, 255),
    Color32::from_rgb(255, 140, 80),
];

/// What draws the 3D view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewDrawing {
    /// The GPU through wgpu, unless the wgpu adapter is a software rasteriser (lavapipe,
    /// llvmpipe), on which the CPU renderer was as fast at 371k triangles and faster at
    /// 1M triangles and at a 1M-surfel map (`cargo bench --bench window`).
    Auto,
    /// The GPU through wgpu, wherever the window has a wgpu device.
    Gpu,
    /// The CPU renderer the labels are computed with.
    Cpu,
}

impl ViewDrawing {
    /// Whether the GPU draws the view in a window whose wgpu state is `state`.
    #[must_use]
    pub fn uses_gpu(self, state: &eframe::egui_wgpu::RenderState) -> bool {
        match self {
            Self::Gpu => true,
            Self::Cpu => false,
            Self::Auto => state.adapter.get_info().device_type != eframe::wgpu::DeviceType::Cpu,
        }
    }
}

/// The application.
pub struct KpaApp {
    /// Classes offered.
    pub library: ClassLibrary,
    /// Recently opened sequences.
    pub recent: RecentSequences,
    /// The open sequence.
    pub session: Option<Session>,
    /// The panels' text fields and choices.
    pub widgets: WidgetState,
    /// Why the last open failed.
    pub open_error: Option<String>,
    /// A sequence that failed to open for want of a reconstruction: the window offers to
    /// make one.
    pub reconstruct_offer: Option<PathBuf>,
    /// The reconstruction in progress.
    pub reconstruct_job: Option<ReconstructJob>,
    /// What the last reconstruction did, in words.
    pub reconstruct_message: Option<String>,
    /// The tab shown.
    pub tab: Tab,
    /// Actions queued this frame, applied after the UI is drawn.
    commands: Commands,
    /// Document revision the pipeline's objects were last prepared for.
    synced_revision: u64,
    /// Time of the previous frame, for playback.
    last_frame: Option<Instant>,
    /// A screenshot to take once everything is shown, then close.
    pub screenshot: Option<ScreenshotPlan>,
    /// Show render and preparation times and the active time (off for image snapshots,
    /// whose pixels must not depend on the machine's speed).
    pub show_timings: bool,
    /// Use the system's file dialogs (off in tests, which must not open one).
    pub native_dialogs: bool,
    /// The typed-path prompt for opening a sequence, while shown.
    pub open_prompt: Option<OpenPrompt>,
    /// The user's classes folder, where new classes are saved (`classes/` in the settings
    /// folder).
    pub user_classes_dir: Option<PathBuf>,
    /// Class schema files of the user's folder that could not be read, in words.
    pub class_problems: Vec<String>,
    /// The folder of sequences open as a project, if any.
    pub project: Option<ProjectState>,
    /// What draws the 3D view.
    pub view_drawing: ViewDrawing,
    /// kpa's settings folder (the recent list, the project to open again, classes).
    settings_dir: Option<PathBuf>,
    /// The open document's revision and whether its export ran, when the project's state
    /// of it was last read.
    project_seen: Option<(u64, bool)>,
}

impl KpaApp {
    /// A window with `sequence` open, if given, keeping its settings (the recent list) in
    /// `settings_dir`.
    #[must_use]
    pub fn new(ctx: &egui::Context, sequence: Option<&Path>, settings_dir: Option<&Path>) -> Self {
        let user_classes_dir = settings_dir.map(|d| d.join("classes"));
        let (library, skipped) = ClassLibrary::load(user_classes_dir.as_deref(), &[])
            .unwrap_or_else(|error| (ClassLibrary::built_in(), vec![error]));
        let mut app = Self {
            library,
            user_classes_dir,
            class_problems: skipped.iter().map(ToString::to_string).collect(),
            recent: RecentSequences::load(settings_dir),
            session: None,
            widgets: WidgetState::default(),
            open_error: None,
            reconstruct_offer: None,
            reconstruct_job: None,
            reconstruct_message: None,
            tab: Tab::Scene,
            commands: Commands::default(),
            synced_revision: 0,
            last_frame: None,
            screenshot: None,
            show_timings: true,
            native_dialogs: true,
            open_prompt: None,
            project: None,
            view_drawing: ViewDrawing::Auto,
            settings_dir: settings_dir.map(Path::to_path_buf),
            project_seen: None,
        };
        if let Some(path) = sequence {
            app.open(ctx, path);
        }
        app
    }

    /// Saves the class `class` typed in for an object of the open annotation (its keypoint
    /// names) to the user's classes folder, so that every sequence offers it.
    fn save_class(&mut self, class: &str) {
        let Some(session) = self.session.as_mut() else {
            return;
        };
        let Some(names) = session
            .document
            .annotation()
            .objects
            .iter()
            .find(|o| o.class == class)
            .map(|o| crate::model::keypoint_list::KeypointList::of(o, None).names)
            .filter(|names| !names.is_empty())
        else {
            return;
        };
        let Some(dir) = self.user_classes_dir.as_deref() else {
            session.class_message =
                Some("no settings folder (set KPA_CONFIG_DIR or HOME) to save classes in".into());
            return;
        };
        let schema = ClassSchema {
            name: class.to_owned(),
            description: String::new(),
            keypoints: names,
            skeleton: Vec::new(),
            flip_pairs: Vec::new(),
        };
        session.class_message = Some(match self.library.save_user_class(dir, &schema) {
            Ok(path) => format!("saved to {}: offered in every sequence", path.display()),
            Err(error) => format!("not saved: {error}"),
        });
    }

    /// Adds the classes of `folders` (`--classes`), replacing those of the same name.
    pub fn add_class_folders(&mut self, folders: &[PathBuf]) -> Result<(), ClassSchemaError> {
        for folder in folders {
            self.library.add_folder(folder)?;
        }
        Ok(())
    }

    /// The typed-path prompt, starting from the folder of the last sequence opened.
    fn new_open_prompt(&self, note: Option<String>) -> OpenPrompt {
        let start = self
            .recent
            .existing()
            .next()
            .and_then(|p| p.parent().map(Path::to_path_buf));
        OpenPrompt::new(start, note)
    }

    /// Opens a sequence folder, replacing the open one; problems go to `open_error`.
    pub fn open(&mut self, ctx: &egui::Context, path: &Path) {
        // A folder that is no recording but holds some is a project (listed once).
        if path.is_dir()
            && !crate::io::sequence::looks_like_sequence(path)
            && let Ok(project) = ProjectState::open(path, None, &self.library)
        {
            self.enter_project(ctx, project, None);
            return;
        }
        match Session::open(path, &self.library, ctx) {
            Ok(session) => {
                self.close_session();
                self.recent.add(path);
                self.open_prompt = None;
                self.widgets = WidgetState::for_sequence(
                    session.document.annotation(),
                    &self.library,
                    default_reference(path).as_deref(),
                );
                self.session = Some(session);
                self.open_error = None;
                self.reconstruct_offer = None;
                self.synced_revision = 0;
                if let Some(project) = self.project.as_mut() {
                    project.current = project.index_of(path);
                    // The sequences of a project share its labels folder.
                    if let Some(root) = &project.project.labels_root {
                        self.widgets.export_out_text = root.display().to_string();
                    }
                }
                self.remember_project();
            }
            Err(error) => {
                self.open_error = Some(format!("{error:#}"));
                self.reconstruct_offer = lacks_reconstruction(path).then(|| path.to_owned());
            }
        }
    }

    /// Opens the folder of sequences `root` as a project with labels in `labels_root`,
    /// and in it the sequence `current` if given and still there, else the first one
    /// with keypoints to place (else the first).
    pub fn open_project(
        &mut self,
        ctx: &egui::Context,
        root: &Path,
        labels_root: Option<PathBuf>,
        current: Option<&Path>,
    ) {
        match ProjectState::open(root, labels_root, &self.library) {
            Ok(project) => self.enter_project(ctx, project, current),
            Err(error) => self.open_error = Some(error.to_string()),
        }
    }

    /// Makes `project` the open one and opens in it the sequence `current` if given and
    /// still there, else the first one with keypoints to place (else the first).
    fn enter_project(
        &mut self,
        ctx: &egui::Context,
        project: ProjectState,
        current: Option<&Path>,
    ) {
        let wanted = current
            .and_then(|c| project.index_of(c))
            .or_else(|| crate::project::next_unfinished(&project.statuses, None, true))
            .unwrap_or(0);
        let sequence = project.project.sequences[wanted].clone();
        self.project = Some(project);
        self.open_error = None;
        self.open_prompt = None;
        self.open(ctx, &sequence);
        self.remember_project();
    }

    /// Opens the project that was open when the window last closed, at the sequence
    /// that was open in it (nothing when none was, or its folder is gone).
    pub fn restore_project(&mut self, ctx: &egui::Context) {
        let Some(memory) = self
            .settings_dir
            .as_deref()
            .and_then(RememberedProject::load)
        else {
            return;
        };
        if memory.root.is_dir() {
            self.open_project(
                ctx,
                &memory.root,
                memory.labels_root.clone(),
                memory.current.as_deref(),
            );
        }
    }

    /// Keeps the open project (and its open sequence) for the next start.
    fn remember_project(&self) {
        let (Some(project), Some(dir)) = (self.project.as_ref(), self.settings_dir.as_deref())
        else {
            return;
        };
        RememberedProject {
            root: std::path::absolute(&project.project.root)
                .unwrap_or_else(|_| project.project.root.clone()),
            labels_root: project.project.labels_root.clone(),
            current: project
                .current
                .map(|i| project.project.sequences[i].clone())
                .map(|p| std::path::absolute(&p).unwrap_or(p)),
        }
        .save(dir);
    }

    /// Ends the open sequence's gesture and saves it with its active time, before another
    /// one replaces it or the window closes (a sequence only looked at writes nothing).
    fn close_session(&mut self) {
        if let Some(session) = self.session.as_mut() {
            session.document.end_gesture();
            if session.document.can_undo() || session.document.can_redo() {
                session.document.save();
            }
        }
    }

    /// Reads the open sequence's state in the project again when its annotation changed
    /// or its export ended; takes the result of the export of all.
    fn poll_project(&mut self) {
        let Some(project) = self.project.as_mut() else {
            return;
        };
        if let Some(job) = project.export.take_if(|job| job.finished_all().is_some()) {
            let results = job.finished_all().unwrap_or_default();
            project.message = Some(export_all_words(&job.sequences, &results));
            project.refresh(&self.library);
        }
        let seen = self
            .session
            .as_ref()
            .map(|s| (s.document.revision(), s.export.is_some()));
        if seen != self.project_seen {
            self.project_seen = seen;
            project.refresh_current(&self.library);
        }
    }

    /// Applies a command on the project.
    fn apply_to_project(&mut self, ctx: &egui::Context, command: &Command) {
        let export_out = self.widgets.export_out();
        let method = self.widgets.export_method;
        let Some(project) = self.project.as_mut() else {
            return;
        };
        match *command {
            Command::OpenProjectSequence(i) => {
                if let Some(sequence) = project.project.sequences.get(i).cloned() {
                    self.open(ctx, &sequence);
                }
            }
            Command::NextUnfinished { forward } => {
                match crate::project::next_unfinished(&project.statuses, project.current, forward) {
                    Some(i) => {
                        let sequence = project.project.sequences[i].clone();
                        project.message = None;
                        self.open(ctx, &sequence);
                    }
                    None => {
                        project.message =
                            Some("every other sequence is finished (complete or skipped)".into());
                    }
                }
            }
            Command::ExportAll { confirmed } => {
                if project.export.is_some() {
                    return;
                }
                // The labels folder typed in the export section is the project's.
                if project.project.labels_root != export_out {
                    project.project.labels_root = export_out;
                    project.refresh(&self.library);
                }
                if !confirmed {
                    project.confirming_export = true;
                    project.message = None;
                    return;
                }
                project.confirming_export = false;
                let sequences = project.to_export();
                // Replacing was agreed to when the confirmation said which labels are old.
                let force = project
                    .statuses
                    .iter()
                    .any(|s| s.wants_export() && s.labels != crate::project::status::Labels::None);
                if let Some(session) = self.session.as_mut() {
                    session.document.save();
                }
                let options = ExportOptions {
                    refine: method,
                    force,
                    out: project.project.labels_root.clone(),
                    classes: self.library.clone(),
                    ..ExportOptions::default()
                };
                project.export = Some(ExportJob::start_many(sequences, options, ctx.clone()));
            }
            Command::DismissExportAll => project.confirming_export = false,
            Command::CancelProjectExport => {
                if let Some(job) = &project.export {
                    job.cancel();
                }
            }
            // Not while its export runs: the job lives in the project.
            Command::CloseProject if project.export.is_none() => {
                self.project = None;
                if let Some(dir) = self.settings_dir.as_deref() {
                    let _ = std::fs::remove_file(dir.join("project.json"));
                }
            }
            _ => {}
        }
    }

    /// Takes the finished reconstruction's result: opens the sequence, or says why not.
    fn poll_reconstruction(&mut self, ctx: &egui::Context) {
        let Some(job) = self.reconstruct_job.as_ref() else {
            return;
        };
        let Some(result) = job.finished() else {
            ctx.request_repaint_after(Duration::from_millis(100));
            return;
        };
        let root = job.root.clone();
        self.reconstruct_job = None;
        match result {
            Ok(words) => {
                self.reconstruct_message = Some(words);
                self.open(ctx, &root);
            }
            Err(error) => {
                self.reconstruct_message = None;
                self.open_error = Some(error);
            }
        }
    }

    /// Whether the BVH for picking is ready (it is built in the background).
    #[must_use]
    pub fn picker_ready(&self) -> bool {
        self.session
            .as_ref()
            .is_some_and(|s| s.picker.get().is_some())
    }

    /// Queues the commands of this frame's keyboard shortcuts.
    fn shortcuts(&mut self, ctx: &egui::Context) {
        let commands = &mut self.commands;
        if ctx.input_mut(|i| i.consume_shortcut(&OPEN)) {
            commands.push(Command::PickAndOpen);
        }
        if self.project.is_some() {
            if ctx.input_mut(|i| i.consume_shortcut(&NEXT_UNFINISHED)) {
                commands.push(Command::NextUnfinished { forward: true });
            }
            if ctx.input_mut(|i| i.consume_shortcut(&PREVIOUS_UNFINISHED)) {
                commands.push(Command::NextUnfinished { forward: false });
            }
        }
        if self.session.is_none() {
            return;
        }
        if ctx.input_mut(|i| i.consume_shortcut(&REDO_SHIFT) || i.consume_shortcut(&REDO)) {
            commands.push(Command::Redo);
        }
        if ctx.input_mut(|i| i.consume_shortcut(&UNDO)) {
            commands.push(Command::Undo);
        }
        if ctx.input_mut(|i| i.consume_shortcut(&EXPORT)) {
            commands.push(Command::StartExport {
                method: self.widgets.export_method,
                force: self.widgets.export_force,
                out: self.widgets.export_out(),
                anyway: false,
            });
        }
        if ctx.egui_wants_keyboard_input() {
            return;
        }
        // Ten frames at a time: before the plain arrows, which would take Shift+arrow too.
        let jumps = [
            (Modifiers::SHIFT, Key::ArrowRight, 10),
            (Modifiers::SHIFT, Key::ArrowLeft, -10),
            (Modifiers::NONE, Key::PageDown, 10),
            (Modifiers::NONE, Key::PageUp, -10),
        ];
        ctx.input_mut(|i| {
            for (modifiers, key, step) in jumps {
                if i.consume_key(modifiers, key) {
                    commands.push(Command::StepFrames(step));
                }
            }
        });
        let keys = [
            (Key::ArrowRight, Command::NextFrame),
            (Key::ArrowLeft, Command::PreviousFrame),
            (Key::Space, Command::TogglePlay),
            (Key::Delete, Command::DeleteSelected),
            (Key::R, Command::ResetView),
            (Key::C, Command::ViewFromFrameCamera),
            (Key::F1, Command::ShowTab(Tab::Scene)),
            (Key::F2, Command::ShowTab(Tab::Frame)),
            (Key::F3, Command::ShowTab(Tab::Review)),
        ];
        ctx.input_mut(|i| {
            for (key, command) in keys {
                if i.consume_key(Modifiers::NONE, key) {
                    commands.push(command);
                }
            }
        });
    }

    /// Applies the commands queued this frame, in order.
    fn apply_commands(&mut self, ctx: &egui::Context) {
        let commands = self.commands.take();
        if commands.is_empty() {
            return;
        }
        for command in commands {
            self.apply(ctx, command);
        }
        ctx.request_repaint();
    }

    /// Applies one command: the only place the document, the selection, the frame shown
    /// and the jobs change.
    fn apply(&mut self, ctx: &egui::Context, command: Command) {
        match command {
            Command::Open(path) => self.open(ctx, &path),
            Command::PickAndOpen => {
                match pick(
                    PathKind::Folder,
                    "Open a sequence folder",
                    self.native_dialogs,
                ) {
                    Picked::Path(folder) => self.open(ctx, &folder),
                    Picked::Cancelled => {}
                    Picked::Unavailable => {
                        // From the prompt's own Browse, what was typed stays.
                        let note = Some(NO_DIALOG.to_owned());
                        match self.open_prompt.as_mut() {
                            Some(prompt) => prompt.note = note,
                            None => self.open_prompt = Some(self.new_open_prompt(note)),
                        }
                    }
                }
            }
            Command::ShowOpenPrompt => self.open_prompt = Some(self.new_open_prompt(None)),
            Command::SaveClass(class) => self.save_class(&class),
            Command::CloseOpenPrompt => self.open_prompt = None,
            Command::DismissOpenError => {
                self.open_error = None;
                self.reconstruct_offer = None;
            }
            Command::Reconstruct(root) => {
                if self.reconstruct_job.is_none() {
                    match Sequence::open(&root, &OpenOptions::default()) {
                        Ok(sequence) => {
                            self.open_error = None;
                            self.reconstruct_message = None;
                            self.reconstruct_job =
                                Some(ReconstructJob::start(sequence, ctx.clone()));
                        }
                        Err(error) => self.open_error = Some(format!("{error:#}")),
                    }
                }
            }
            Command::CancelReconstruct => {
                if let Some(job) = &self.reconstruct_job {
                    job.cancel();
                }
            }
            Command::Quit => ctx.send_viewport_cmd(egui::ViewportCommand::Close),
            command @ (Command::OpenProjectSequence(_)
            | Command::NextUnfinished { .. }
            | Command::ExportAll { .. }
            | Command::DismissExportAll
            | Command::CancelProjectExport
            | Command::CloseProject) => {
                self.apply_to_project(ctx, &command);
                self.remember_project();
            }
            Command::ShowTab(tab) => self.tab = tab,
            command => {
                // The labels folder an export of a project's sequence writes into is the
                // project's.
                if let (Command::StartExport { out, .. }, Some(project)) =
                    (&command, self.project.as_mut())
                    && project.current.is_some()
                    && &project.project.labels_root != out
                {
                    project.project.labels_root.clone_from(out);
                    project.refresh(&self.library);
                }
                let Some(session) = self.session.as_mut() else {
                    return;
                };
                if let Some(tab) = apply_to_session(session, &self.library, ctx, command) {
                    self.tab = tab;
                }
            }
        }
    }
}

/// Applies a command that acts on the open sequence; returns the tab to show, when it
/// asks for one.
impl eframe::App for KpaApp {
    fn logic(&mut self, ctx: &egui::Context, _frame: &mut eframe::Frame) {
        let dropped: Vec<PathBuf> = ctx.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .filter(|p| !p.as_os_str().is_empty())
                .collect()
        });
        if let Some(path) = dropped.first() {
            let folder = if path.is_dir() {
                path.clone()
            } else {
                path.parent().map(Path::to_path_buf).unwrap_or_default()
            };
            self.commands.push(Command::Open(folder));
        }
        self.shortcuts(ctx);
        // Opening and shortcuts act before this frame's UI is drawn.
        self.apply_commands(ctx);
        self.poll_reconstruction(ctx);
        self.poll_project();
        if self.project.as_ref().is_some_and(|p| p.export.is_some()) {
            ctx.request_repaint_after(Duration::from_millis(100));
        }
        let now = Instant::now();
        let dt = self
            .last_frame
            .map_or(0.0, |t| now.duration_since(t).as_secs_f64());
        self.last_frame = Some(now);
        let Some(session) = self.session.as_mut() else {
            return;
        };
        let input = ctx.input(|i| !i.events.is_empty() || i.pointer.is_decidedly_dragging());
        if input {
            session.document.note_input(now);
        }
        // Only frames that answer the user (input, playback) say how fast the window
        // follows; idle repaints (a background job polling) come at their own pace, and
        // frames further apart than a second were not drawn back to back.
        if (input || session.playing) && dt > 0.0 && dt < 1.0 {
            session.frame_interval_ms = Some(dt * 1e3);
        }
        if session.playing {
            session.play_accumulator_s += dt;
            let step = (session.play_accumulator_s * PLAYBACK_FPS).floor();
            if step >= 1.0 {
                session.play_accumulator_s -= step / PLAYBACK_FPS;
                session.frame = (session.frame + step as usize) % session.frame_count().max(1);
            }
            ctx.request_repaint();
        }
        session.sync_scene(&self.library, &mut self.synced_revision);
        if let Some(plan) = self.screenshot.as_mut() {
            take_screenshot(ctx, plan, session, &self.widgets, &mut self.tab);
        }
        poll_jobs(session, &mut self.widgets);
        if session.export.is_some() || session.drift.is_some() || session.review.is_some() {
            ctx.request_repaint_after(Duration::from_millis(100));
        }
        if session.picker.get().is_none() {
            ctx.request_repaint_after(Duration::from_millis(50));
        }
    }

    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        let Self {
            library,
            recent,
            session,
            widgets,
            open_error,
            reconstruct_offer,
            reconstruct_job,
            reconstruct_message,
            tab,
            commands,
            show_timings,
            native_dialogs,
            open_prompt,
            class_problems,
            project,
            view_drawing,
            ..
        } = self;
        widgets.native_dialogs = *native_dialogs;
        if let Some(prompt) = open_prompt.as_mut() {
            crate::gui::open_prompt::open_prompt_ui(ui.ctx(), prompt, commands);
        }
        let reconstruction = ReconstructionState {
            offer: reconstruct_offer.as_deref(),
            job: reconstruct_job.as_ref(),
            message: reconstruct_message.as_deref(),
        };
        egui::Panel::top("menu").show(ui, |ui| {
            crate::gui::menu_bar::menu_bar_ui(ui, recent, session.as_ref(), *tab, commands);
        });
        if let Some(project) = project.as_ref() {
            egui::Panel::left("project")
                .default_size(220.0)
                .resizable(true)
                .show(ui, |ui| {
                    crate::gui::project_panel::project_panel_ui(ui, project, commands);
                });
        }
        if let Some(session) = session.as_ref() {
            egui::Panel::left("side")
                .default_size(300.0)
                .resizable(true)
                .show(ui, |ui| {
                    crate::gui::side_panel::side_panel_ui(
                        ui,
                        session,
                        widgets,
                        library,
                        *show_timings,
                        commands,
                    );
                });
        }
        egui::CentralPanel::default().show(ui, |ui| {
            for problem in class_problems.iter() {
                ui.label(
                    RichText::new(format!("class schema left out: {problem}"))
                        .color(Color32::from_rgb(255, 170, 60)),
                );
            }
            let Some(session) = session.as_mut() else {
                welcome_ui(ui, recent, open_error.as_deref(), &reconstruction, commands);
                return;
            };
            // A failed open keeps the open sequence; say why.
            if let Some(error) = open_error.as_deref() {
                ui.horizontal(|ui| {
                    ui.label(RichText::new(error).color(Color32::RED));
                    if ui.button("Dismiss").clicked() {
                        commands.push(Command::DismissOpenError);
                    }
                });
            }
            reconstruction_ui(ui, &reconstruction, commands);
            match tab {
                Tab::Scene => crate::gui::scene_tab::scene_tab_ui(
                    ui,
                    session,
                    library,
                    *show_timings,
                    frame
                        .wgpu_render_state()
                        .filter(|state| view_drawing.uses_gpu(state)),
                    commands,
                ),
                Tab::Frame => {
                    crate::gui::frame_tab::frame_tab_ui(
                        ui,
                        session,
                        library,
                        *show_timings,
                        commands,
                    );
                }
                Tab::Review => {
                    crate::gui::review_tab::review_tab_ui(ui, session, widgets, commands);
                }
            }
        });
        self.apply_commands(ui.ctx());
    }

    fn on_exit(&mut self) {
        self.close_session();
        self.remember_project();
    }
}
