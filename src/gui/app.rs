//! The annotator window: menus, the side panel (objects, keypoints, skip, export), and
//! three tabs: the 3D view, the frame view and the review.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use egui::{Color32, Key, KeyboardShortcut, Modifiers, RichText};
use glam::DVec3;

use crate::export::run::ExportOptions;
use crate::gui::frame_view::{ImageToScreen, OverlayCounts, paint_image, paint_overlay};
use crate::gui::jobs::{DriftJob, ExportJob, ReviewJob};
use crate::gui::recent::RecentSequences;
use crate::gui::scene_view::Marker;
use crate::gui::session::{Session, keypoint_names_of};
use crate::io::class_schema::ClassLibrary;
use crate::refine::RefineMethod;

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

/// Frames per second of playback.
const PLAYBACK_FPS: f64 = 30.0;

/// Object colours, by object index.
const OBJECT_COLORS: [Color32; 6] = [
    Color32::from_rgb(255, 200, 40),
    Color32::from_rgb(80, 200, 255),
    Color32::from_rgb(255, 100, 180),
    Color32::from_rgb(140, 255, 120),
    Color32::from_rgb(200, 140, 255),
    Color32::from_rgb(255, 140, 80),
];

/// The main tabs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tab {
    /// The reconstruction, where keypoints are placed.
    Scene,
    /// One recorded frame with its labels.
    Frame,
    /// Comparison with reference labels.
    Review,
}

/// The application.
pub struct KpaApp {
    /// Classes offered.
    pub library: ClassLibrary,
    /// Recently opened sequences.
    pub recent: RecentSequences,
    /// The open sequence.
    pub session: Option<Session>,
    /// Why the last open failed.
    pub open_error: Option<String>,
    /// The tab shown.
    pub tab: Tab,
    /// Document revision the pipeline's objects were last prepared for.
    synced_revision: u64,
    /// Time of the previous frame, for playback.
    last_frame: Option<Instant>,
    /// A screenshot to take once everything is shown, then close.
    pub screenshot: Option<ScreenshotPlan>,
    /// Show render and preparation times and the active time (off for image snapshots,
    /// whose pixels must not depend on the machine's speed).
    pub show_timings: bool,
}

/// Take a screenshot of the window once the sequence is open and its views are ready,
/// save it and close (for documentation, under Xvfb).
#[derive(Debug, Clone)]
pub struct ScreenshotPlan {
    /// PNG to write.
    pub path: PathBuf,
    /// Tab to show.
    pub tab: Tab,
    /// Frames drawn with everything ready, before the shot.
    settled_frames: u32,
    requested: bool,
    done: Arc<std::sync::atomic::AtomicBool>,
}

impl ScreenshotPlan {
    /// A plan to shoot `tab` into `path`.
    #[must_use]
    pub fn new(path: PathBuf, tab: Tab) -> Self {
        Self {
            path,
            tab,
            settled_frames: 0,
            requested: false,
            done: Arc::default(),
        }
    }
}

impl KpaApp {
    /// A window with `sequence` open, if given, keeping its settings (the recent list) in
    /// `settings_dir`.
    #[must_use]
    pub fn new(ctx: &egui::Context, sequence: Option<&Path>, settings_dir: Option<&Path>) -> Self {
        let mut app = Self {
            library: ClassLibrary::built_in(),
            recent: RecentSequences::load(settings_dir),
            session: None,
            open_error: None,
            tab: Tab::Scene,
            synced_revision: 0,
            last_frame: None,
            screenshot: None,
            show_timings: true,
        };
        if let Some(path) = sequence {
            app.open(ctx, path);
        }
        app
    }

    /// Opens a sequence folder, replacing the open one; problems go to `open_error`.
    pub fn open(&mut self, ctx: &egui::Context, path: &Path) {
        match Session::open(path, &self.library, ctx) {
            Ok(session) => {
                self.recent.add(path);
                self.session = Some(session);
                self.open_error = None;
                self.synced_revision = 0;
            }
            Err(error) => self.open_error = Some(format!("{error:#}")),
        }
    }

    /// Whether the BVH for picking is ready (it is built in the background).
    #[must_use]
    pub fn picker_ready(&self) -> bool {
        self.session
            .as_ref()
            .is_some_and(|s| s.picker.get().is_some())
    }

    fn handle_shortcuts(&mut self, ctx: &egui::Context) {
        if ctx.input_mut(|i| i.consume_shortcut(&OPEN)) {
            self.pick_and_open(ctx);
        }
        let Some(session) = self.session.as_mut() else {
            return;
        };
        let typing = ctx.egui_wants_keyboard_input();
        if ctx.input_mut(|i| i.consume_shortcut(&REDO_SHIFT) || i.consume_shortcut(&REDO)) {
            session.document.redo();
            session.fix_selection();
        }
        if ctx.input_mut(|i| i.consume_shortcut(&UNDO)) {
            session.document.undo();
            session.fix_selection();
        }
        if ctx.input_mut(|i| i.consume_shortcut(&EXPORT)) {
            start_export(session, ctx);
        }
        if typing {
            return;
        }
        let last = session.frame_count().saturating_sub(1);
        ctx.input_mut(|i| {
            if i.consume_key(Modifiers::NONE, Key::ArrowRight) {
                session.frame = (session.frame + 1).min(last);
            }
            if i.consume_key(Modifiers::NONE, Key::ArrowLeft) {
                session.frame = session.frame.saturating_sub(1);
            }
            if i.consume_key(Modifiers::NONE, Key::Space) {
                session.playing = !session.playing;
            }
            if i.consume_key(Modifiers::NONE, Key::Delete) {
                session.delete_selected();
            }
            if i.consume_key(Modifiers::NONE, Key::R) {
                session.scene_view.reset();
            }
            if i.consume_key(Modifiers::NONE, Key::F1) {
                self.tab = Tab::Scene;
            }
            if i.consume_key(Modifiers::NONE, Key::F2) {
                self.tab = Tab::Frame;
            }
            if i.consume_key(Modifiers::NONE, Key::F3) {
                self.tab = Tab::Review;
            }
        });
    }

    fn pick_and_open(&mut self, ctx: &egui::Context) {
        if let Some(folder) = rfd::FileDialog::new()
            .set_title("Open a sequence folder")
            .pick_folder()
        {
            self.open(ctx, &folder);
        }
    }

    fn menu_bar(&mut self, ui: &mut egui::Ui) {
        egui::MenuBar::new().ui(ui, |ui| {
            ui.menu_button("File", |ui| {
                if ui
                    .add(
                        egui::Button::new("Open sequence...")
                            .shortcut_text(ui.ctx().format_shortcut(&OPEN)),
                    )
                    .clicked()
                {
                    self.pick_and_open(ui.ctx());
                }
                ui.menu_button("Recent", |ui| {
                    let mut chosen = None;
                    for path in &self.recent.paths {
                        if ui.button(path.display().to_string()).clicked() {
                            chosen = Some(path.clone());
                        }
                    }
                    if self.recent.paths.is_empty() {
                        ui.label("none yet");
                    }
                    if let Some(path) = chosen {
                        self.open(ui.ctx(), &path);
                    }
                });
                if ui.button("Quit").clicked() {
                    ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
                }
            });
            if let Some(session) = self.session.as_mut() {
                ui.menu_button("Edit", |ui| {
                    if ui
                        .add_enabled(
                            session.document.can_undo(),
                            egui::Button::new("Undo")
                                .shortcut_text(ui.ctx().format_shortcut(&UNDO)),
                        )
                        .clicked()
                    {
                        session.document.undo();
                        session.fix_selection();
                    }
                    if ui
                        .add_enabled(
                            session.document.can_redo(),
                            egui::Button::new("Redo")
                                .shortcut_text(ui.ctx().format_shortcut(&REDO)),
                        )
                        .clicked()
                    {
                        session.document.redo();
                        session.fix_selection();
                    }
                });
            }
            ui.separator();
            for (tab, label, key) in [
                (Tab::Scene, "3D view", "F1"),
                (Tab::Frame, "Frame view", "F2"),
                (Tab::Review, "Review", "F3"),
            ] {
                if ui
                    .selectable_label(self.tab == tab, label)
                    .on_hover_text(key)
                    .clicked()
                {
                    self.tab = tab;
                }
            }
        });
    }

    fn side_panel(&mut self, ui: &mut egui::Ui) {
        let Some(session) = self.session.as_mut() else {
            return;
        };
        let library = &self.library;
        let show_timings = self.show_timings;
        egui::ScrollArea::vertical().show(ui, |ui| {
            ui.heading(session.root.file_name().map_or_else(
                || session.root.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            ));
            ui.label(format!(
                "{} frames, {} with pose · {}",
                session.frame_count(),
                session.sequence.labelable_frames().count(),
                session
                    .sequence
                    .reconstruction
                    .as_ref()
                    .map_or_else(String::new, |r| r
                        .value
                        .strip_prefix(&session.root)
                        .unwrap_or(&r.value)
                        .display()
                        .to_string())
            ));
            if !session.problems.is_empty() {
                egui::CollapsingHeader::new(format!("{} problems", session.problems.len())).show(
                    ui,
                    |ui| {
                        for p in &session.problems {
                            ui.label(RichText::new(p).color(Color32::from_rgb(255, 170, 60)));
                        }
                    },
                );
            }
            if let Some(error) = session.document.save_error() {
                ui.label(RichText::new(format!("not saved: {error}")).color(Color32::RED));
            }
            ui.separator();
            objects_section(ui, session, library);
            ui.separator();
            skip_section(ui, session);
            ui.separator();
            export_section(ui, session);
            if show_timings {
                ui.separator();
                ui.label(format!(
                    "active annotation time {:.1} min",
                    session.document.active_time_s() / 60.0
                ));
            }
        });
    }

    fn scene_tab(&mut self, ui: &mut egui::Ui) {
        let Some(session) = self.session.as_mut() else {
            return;
        };
        let library = &self.library;
        let show_timings = self.show_timings;
        let next = session.next_keypoint(library);
        ui.horizontal(|ui| {
            match (&next, session.active_object) {
                (Some(name), Some(_)) => ui.label(format!("Click the surface to place “{name}”")),
                (None, Some(_)) => ui.label("All keypoints of this object are placed"),
                _ => ui.label("Add an object to place keypoints"),
            };
            if ui.button("Reset view").on_hover_text("R").clicked() {
                session.scene_view.reset();
            }
            if session.picker.get().is_none() {
                ui.spinner();
                ui.label("building the picking BVH...");
            }
            if show_timings {
                ui.label(format!(
                    "render {:.1} ms",
                    session.scene_view.last_render_ms
                ));
            }
        });
        let markers = markers(session);
        let current_pose = session
            .sequence
            .frames
            .get(session.frame)
            .and_then(|f| f.world_from_camera);
        session.trajectory.current =
            current_pose.and_then(|p| session.trajectory.poses.iter().position(|q| *q == p));
        let geometry = crate::gui::scene_view::SceneGeometry {
            reconstruction: &session.scene.reconstruction,
            face_normals: &session.scene.face_normals,
            face_colors: session.face_colors.as_deref(),
        };
        let response = session.scene_view.show(
            ui,
            geometry,
            session.picker.get(),
            &markers,
            &session.trajectory,
        );
        if let Some(marker) = response.clicked_marker {
            session.selected = Some(marker);
            session.active_object = Some(marker.0);
        }
        if let Some(hit) = response.clicked_surface {
            session.place_keypoint(library, hit.position_m, hit.normal);
        }
        if let Some(((object, keypoint), hit)) = response.dragged_marker {
            session.document.update_gesture(|a| {
                if let Some(k) = a
                    .objects
                    .get_mut(object)
                    .and_then(|o| o.keypoints.get_mut(keypoint))
                {
                    k.position_m = hit.position_m.to_array();
                    k.normal = Some(hit.normal.to_array());
                }
            });
        }
        if response.drag_finished {
            session.document.end_gesture();
        }
    }

    fn frame_tab(&mut self, ui: &mut egui::Ui) {
        let Some(session) = self.session.as_mut() else {
            return;
        };
        frame_controls(ui, session);
        session.request_frame();
        if let Some(prepared) = session.frame_worker.take() {
            let ctx = ui.ctx();
            set_texture(
                ctx,
                &mut session.textures.rgb,
                "kpa-rgb",
                prepared.rgb.clone(),
            );
            set_texture(
                ctx,
                &mut session.textures.rendered,
                "kpa-rendered",
                prepared.rendered.clone(),
            );
            set_texture(
                ctx,
                &mut session.textures.depth,
                "kpa-depth",
                prepared.depth.clone(),
            );
            session.prepared = Some(prepared);
        }
        let Some(prepared) = &session.prepared else {
            ui.spinner();
            return;
        };
        let counts = OverlayCounts::of(&prepared.objects);
        ui.horizontal(|ui| {
            ui.label(format!("frame {}: {}", prepared.frame, counts.describe()));
            if self.show_timings {
                ui.label(format!("({:.0} ms)", prepared.prepare_ms));
            }
        });
        for object in &prepared.objects {
            if !object.flags.is_empty() {
                ui.label(
                    RichText::new(format!(
                        "{}: {}",
                        object.refined.instance,
                        object.flags.join("; ")
                    ))
                    .color(Color32::from_rgb(255, 170, 60)),
                );
            }
        }
        if let Some(problem) = &prepared.problem {
            ui.label(RichText::new(problem).color(Color32::from_rgb(255, 170, 60)));
        }
        let plot_height = 150.0;
        let available = ui.available_rect_before_wrap();
        let images = egui::Rect::from_min_max(
            available.min,
            egui::pos2(available.max.x, available.max.y - plot_height),
        );
        let (left, right) = images.split_left_right_at_fraction(0.62);
        let (right_top, right_bottom) = right.split_top_bottom_at_fraction(0.5);
        let painter = ui.painter_at(images);
        if let Some(texture) = &session.textures.rgb {
            let shown = paint_image(&painter, texture, left.shrink(4.0));
            let reference = session
                .reference_overlay
                .as_ref()
                .filter(|(f, _)| *f == prepared.frame)
                .map(|(_, r)| r.as_slice())
                .unwrap_or_default();
            paint_overlay(
                &painter,
                ImageToScreen {
                    shown,
                    size_px: texture.size_vec2(),
                },
                &prepared.objects,
                reference,
            );
        }
        for (texture, rect, caption) in [
            (
                &session.textures.rendered,
                right_top,
                "reconstruction at this pose",
            ),
            (&session.textures.depth, right_bottom, "measured depth"),
        ] {
            if let Some(texture) = texture {
                let shown = paint_image(&painter, texture, rect.shrink(4.0));
                painter.text(
                    shown.left_top() + egui::vec2(4.0, 4.0),
                    egui::Align2::LEFT_TOP,
                    caption,
                    egui::FontId::proportional(12.0),
                    Color32::WHITE,
                );
            }
        }
        ui.allocate_rect(images, egui::Sense::hover());
        drift_plot(ui, session);
    }

    fn review_tab(&mut self, ui: &mut egui::Ui) {
        let Some(session) = self.session.as_mut() else {
            return;
        };
        if let Some(frame) = review_panel(ui, session) {
            session.frame = frame;
            self.tab = Tab::Frame;
        }
    }

    fn welcome(&mut self, ui: &mut egui::Ui) {
        ui.vertical_centered(|ui| {
            ui.add_space(40.0);
            ui.heading("kpa: keypoint annotation of RGB-D sequences");
            ui.label("Open a sequence folder (File → Open, or drop it on the window).");
            if let Some(error) = &self.open_error {
                ui.label(RichText::new(error).color(Color32::RED));
            }
            let mut chosen = None;
            for path in &self.recent.paths {
                if ui.link(path.display().to_string()).clicked() {
                    chosen = Some(path.clone());
                }
            }
            if let Some(path) = chosen {
                self.open(ui.ctx(), &path);
            }
        });
    }
}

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
            self.open(ctx, &folder);
        }
        self.handle_shortcuts(ctx);
        let now = Instant::now();
        let dt = self
            .last_frame
            .map_or(0.0, |t| now.duration_since(t).as_secs_f64());
        self.last_frame = Some(now);
        let Some(session) = self.session.as_mut() else {
            return;
        };
        if ctx.input(|i| !i.events.is_empty() || i.pointer.is_decidedly_dragging()) {
            session.document.note_input(now);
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
            take_screenshot(ctx, plan, session, &mut self.tab);
        }
        poll_jobs(session);
        if session.export.is_some() || session.drift.is_some() || session.review.is_some() {
            ctx.request_repaint_after(Duration::from_millis(100));
        }
        if session.picker.get().is_none() {
            ctx.request_repaint_after(Duration::from_millis(50));
        }
    }

    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        egui::Panel::top("menu").show(ui, |ui| self.menu_bar(ui));
        if self.session.is_some() {
            egui::Panel::left("side")
                .default_size(300.0)
                .resizable(true)
                .show(ui, |ui| self.side_panel(ui));
        }
        egui::CentralPanel::default().show(ui, |ui| {
            if self.session.is_none() {
                self.welcome(ui);
                return;
            }
            // A failed open keeps the open sequence; say why.
            let mut dismiss = false;
            if let Some(error) = &self.open_error {
                ui.horizontal(|ui| {
                    ui.label(RichText::new(error).color(Color32::RED));
                    dismiss = ui.button("Dismiss").clicked();
                });
            }
            if dismiss {
                self.open_error = None;
            }
            match self.tab {
                Tab::Scene => self.scene_tab(ui),
                Tab::Frame => self.frame_tab(ui),
                Tab::Review => self.review_tab(ui),
            }
        });
    }

    fn on_exit(&mut self) {
        if let Some(session) = self.session.as_mut() {
            session.document.end_gesture();
            // With the active time of this session; a window only looked at writes nothing.
            if session.document.can_undo() || session.document.can_redo() {
                session.document.save();
            }
        }
    }
}

fn take_screenshot(
    ctx: &egui::Context,
    plan: &mut ScreenshotPlan,
    session: &mut Session,
    tab: &mut Tab,
) {
    *tab = plan.tab;
    if plan.tab == Tab::Frame && session.drift.is_none() && session.drift_samples.is_none() {
        session.drift = Some(DriftJob::start(
            Arc::clone(&session.sequence),
            session.scene.clone(),
            session.document.revision(),
            ctx.clone(),
        ));
    }
    if plan.tab == Tab::Review
        && session.review.is_none()
        && session.review_result.is_none()
        && session.review_error.is_none()
    {
        session.review = Some(ReviewJob::start(
            session.root.clone(),
            PathBuf::from(session.review_reference_text.trim()),
            ctx.clone(),
        ));
    }
    let ready = session.picker.get().is_some()
        && match plan.tab {
            Tab::Scene => true,
            Tab::Frame => session.prepared.is_some() && session.drift_samples.is_some(),
            Tab::Review => session.review_result.is_some() || session.review_error.is_some(),
        };
    if ready {
        plan.settled_frames += 1;
    }
    ctx.request_repaint();
    if plan.settled_frames > 10 && !plan.requested {
        plan.requested = true;
        let path = plan.path.clone();
        let done = Arc::clone(&plan.done);
        let repaint = ctx.clone();
        ctx.request_screenshot(move |image| {
            let [w, h] = image.size;
            let rgba: Vec<u8> = image
                .pixels
                .iter()
                .flat_map(egui::Color32::to_array)
                .collect();
            match image::RgbaImage::from_raw(w as u32, h as u32, rgba).map(|img| img.save(&path)) {
                Some(Ok(())) => eprintln!("screenshot written to {}", path.display()),
                _ => eprintln!("{}: the screenshot could not be written", path.display()),
            }
            done.store(true, std::sync::atomic::Ordering::Relaxed);
            repaint.request_repaint();
        });
    }
    if plan.done.load(std::sync::atomic::Ordering::Relaxed) {
        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
    }
}

fn set_texture(
    ctx: &egui::Context,
    slot: &mut Option<egui::TextureHandle>,
    name: &str,
    image: Option<egui::ColorImage>,
) {
    match (image, slot.as_mut()) {
        (Some(image), Some(texture)) => texture.set(image, egui::TextureOptions::LINEAR),
        (Some(image), None) => {
            *slot = Some(ctx.load_texture(name, image, egui::TextureOptions::LINEAR));
        }
        (None, _) => *slot = None,
    }
}

/// Markers of every placed keypoint.
fn markers(session: &Session) -> Vec<Marker> {
    let mut out = Vec::new();
    for (o, object) in session.document.annotation().objects.iter().enumerate() {
        for (k, keypoint) in object.keypoints.iter().enumerate() {
            out.push(Marker {
                object: o,
                keypoint: k,
                name: keypoint.name.clone(),
                position_m: DVec3::from_array(keypoint.position_m),
                color: OBJECT_COLORS[o % OBJECT_COLORS.len()],
                selected: session.selected == Some((o, k)),
            });
        }
    }
    out
}

fn objects_section(ui: &mut egui::Ui, session: &mut Session, library: &ClassLibrary) {
    ui.strong("Objects");
    let annotation = session.document.annotation().clone();
    for (o, object) in annotation.objects.iter().enumerate() {
        let active = session.active_object == Some(o);
        let names = keypoint_names_of(object, library);
        let header = format!(
            "{} ({}, {}/{} keypoints)",
            object.instance,
            object.class,
            object.keypoints.len(),
            names.len()
        );
        if ui
            .selectable_label(
                active,
                RichText::new(header).color(OBJECT_COLORS[o % OBJECT_COLORS.len()]),
            )
            .clicked()
        {
            session.active_object = Some(o);
        }
        if !active {
            continue;
        }
        let next = session.next_keypoint(library);
        ui.indent(("keypoints", o), |ui| {
            for name in &names {
                let placed = object.keypoints.iter().position(|k| &k.name == name);
                let marker = match (placed, next.as_deref() == Some(name)) {
                    (Some(_), _) => "[x]",
                    (None, true) => "[>]",
                    (None, false) => "[ ]",
                };
                let selected = placed.is_some_and(|k| session.selected == Some((o, k)));
                let response = ui.selectable_label(selected, format!("{marker} {name}"));
                if response.clicked() {
                    match placed {
                        Some(k) => {
                            session.selected = Some((o, k));
                            session.rename_text.clone_from(name);
                        }
                        None => session.armed = Some(name.clone()),
                    }
                }
            }
            if let Some((so, sk)) = session.selected
                && so == o
                && sk < object.keypoints.len()
            {
                ui.horizontal(|ui| {
                    let label = ui.label("name");
                    ui.add(
                        egui::TextEdit::singleline(&mut session.rename_text).desired_width(90.0),
                    )
                    .labelled_by(label.id);
                    if ui.button("Rename").clicked() {
                        let new_name = session.rename_text.trim().to_owned();
                        if !new_name.is_empty()
                            && object.keypoints.iter().all(|k| k.name != new_name)
                        {
                            session
                                .document
                                .edit(|a| a.objects[o].keypoints[sk].name = new_name);
                        }
                    }
                    if ui.button("Delete").on_hover_text("Delete").clicked() {
                        session.delete_selected();
                    }
                });
            }
            if ui.button("Remove object").clicked() {
                session.document.edit(|a| {
                    a.objects.remove(o);
                });
                session.fix_selection();
            }
        });
    }
    ui.add_space(4.0);
    ui.horizontal(|ui| {
        egui::ComboBox::from_label("class")
            .selected_text(session.new_object_class.clone())
            .show_ui(ui, |ui| {
                for class in library.iter() {
                    ui.selectable_value(
                        &mut session.new_object_class,
                        class.name.clone(),
                        &class.name,
                    )
                    .on_hover_text(&class.description);
                }
            });
        if ui.button("Add object").clicked() && !session.new_object_class.is_empty() {
            let class = session.new_object_class.clone();
            session.add_object(&class, None);
        }
    });
    egui::CollapsingHeader::new("New class").show(ui, |ui| {
        ui.horizontal(|ui| {
            let label = ui.label("class name");
            ui.text_edit_singleline(&mut session.custom_class_name)
                .labelled_by(label.id);
        });
        let label = ui.label("keypoints, comma separated");
        ui.text_edit_singleline(&mut session.custom_class_keypoints)
            .labelled_by(label.id);
        let names: Vec<String> = session
            .custom_class_keypoints
            .split(',')
            .map(|s| s.trim().to_owned())
            .filter(|s| !s.is_empty())
            .collect();
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        let class = session.custom_class_name.trim().to_owned();
        let valid = !class.is_empty() && !names.is_empty() && unique.len() == names.len();
        if ui
            .add_enabled(valid, egui::Button::new("Add object of new class"))
            .clicked()
        {
            session.add_object(&class, Some(names));
        }
    });
}

fn skip_section(ui: &mut egui::Ui, session: &mut Session) {
    let skipped = session.document.annotation().skip;
    let label = if skipped {
        "Skipped: use this reconstruction again"
    } else {
        "Skip this reconstruction"
    };
    if ui
        .button(label)
        .on_hover_text("Marks the sequence as unusable; exports pass it over")
        .clicked()
    {
        let reason = session.skip_reason_text.trim().to_owned();
        session.document.edit(|a| {
            a.skip = !skipped;
            a.skip_reason = (!skipped && !reason.is_empty()).then_some(reason);
        });
    }
    ui.horizontal(|ui| {
        let label = ui.label("reason");
        let response = ui
            .text_edit_singleline(&mut session.skip_reason_text)
            .labelled_by(label.id);
        if response.lost_focus() && session.document.annotation().skip {
            let reason = session.skip_reason_text.trim().to_owned();
            session
                .document
                .edit(|a| a.skip_reason = (!reason.is_empty()).then_some(reason));
        }
    });
}

fn method_combo(ui: &mut egui::Ui, id: &str, method: &mut RefineMethod) {
    egui::ComboBox::new(id, "refinement")
        .selected_text(method.name())
        .show_ui(ui, |ui| {
            for m in RefineMethod::ALL {
                ui.selectable_value(method, m, m.name());
            }
        });
}

fn start_export(session: &mut Session, ctx: &egui::Context) {
    if session.export.is_some() {
        return;
    }
    session.document.save();
    let options = ExportOptions {
        refine: session.export_method,
        force: session.export_force,
        ..ExportOptions::default()
    };
    session.export_message = None;
    session.export = Some(ExportJob::start(session.root.clone(), options, ctx.clone()));
}

fn export_section(ui: &mut egui::Ui, session: &mut Session) {
    ui.strong("Export");
    ui.horizontal(|ui| {
        method_combo(ui, "export-method", &mut session.export_method);
        ui.checkbox(&mut session.export_force, "replace");
    });
    if let Some(job) = &session.export {
        ui.add(egui::ProgressBar::new(job.fraction()).show_percentage());
        if ui.button("Cancel export").clicked() {
            job.cancel();
        }
    } else if ui
        .button("Export labels")
        .on_hover_text(format!(
            "{} · writes to <sequence>/labels",
            ui.ctx().format_shortcut(&EXPORT)
        ))
        .clicked()
    {
        start_export(session, ui.ctx());
    }
    if let Some(message) = &session.export_message {
        ui.label(message);
    }
}

fn poll_jobs(session: &mut Session) {
    if let Some(result) = session.export.as_ref().and_then(ExportJob::finished) {
        session.export = None;
        session.export_message = Some(match result {
            Ok(summary) => match (&summary.output, &summary.skipped_because) {
                (_, Some(why)) => format!("not exported: {why}"),
                (Some(out), None) => format!(
                    "labelled {} of {} frames ({} flagged) into {}",
                    summary.labelled,
                    summary.frames,
                    summary.flagged,
                    out.display()
                ),
                (None, None) => "nothing written".to_owned(),
            },
            Err(error) => error,
        });
    }
    if let Some(samples) = session.drift.as_ref().and_then(DriftJob::samples) {
        session.drift = None;
        session.drift_samples = Some(samples);
    }
    if let Some(result) = session.review.as_ref().and_then(ReviewJob::finished) {
        session.review = None;
        match result {
            Ok(review) => {
                session.review_class = review.classes.first().map(|c| c.class.clone());
                session.review_result = Some(review);
                session.review_error = None;
            }
            Err(error) => session.review_error = Some(error),
        }
    }
}

fn frame_controls(ui: &mut egui::Ui, session: &mut Session) {
    let last = session.frame_count().saturating_sub(1);
    ui.horizontal(|ui| {
        if ui
            .button("Previous")
            .on_hover_text("previous frame (Left arrow)")
            .clicked()
        {
            session.frame = session.frame.saturating_sub(1);
        }
        ui.add(egui::Slider::new(&mut session.frame, 0..=last).text("frame"));
        if ui
            .button("Next")
            .on_hover_text("next frame (Right arrow)")
            .clicked()
        {
            session.frame = (session.frame + 1).min(last);
        }
        let play = if session.playing { "Pause" } else { "Play" };
        if ui.button(play).on_hover_text("Space").clicked() {
            session.playing = !session.playing;
        }
        method_combo(ui, "frame-method", &mut session.method);
    });
}

fn drift_plot(ui: &mut egui::Ui, session: &mut Session) {
    ui.horizontal(|ui| {
        if let Some(job) = &session.drift {
            ui.add(
                egui::ProgressBar::new(job.fraction())
                    .desired_width(200.0)
                    .text("analysing drift"),
            );
        } else {
            let label = if session.drift_samples.is_some() {
                "Analyse drift again"
            } else {
                "Analyse drift"
            };
            if ui
                .button(label)
                .on_hover_text("runs ICP on every frame: fitness and correction size per frame")
                .clicked()
            {
                session.drift = Some(DriftJob::start(
                    Arc::clone(&session.sequence),
                    session.scene.clone(),
                    session.document.revision(),
                    ui.ctx().clone(),
                ));
            }
        }
        if session.drift_samples.as_ref().is_some() {
            ui.label("click the plot to open a frame");
        }
    });
    let Some(samples) = &session.drift_samples else {
        return;
    };
    let fitness: Vec<[f64; 2]> = samples
        .iter()
        .map(|s| [s.frame as f64, s.fitness])
        .collect();
    let max_mm = samples.iter().map(|s| s.correction_mm).fold(1.0, f64::max);
    let correction: Vec<[f64; 2]> = samples
        .iter()
        .map(|s| [s.frame as f64, s.correction_mm / max_mm])
        .collect();
    let flagged: Vec<[f64; 2]> = samples
        .iter()
        .filter(|s| s.flagged)
        .map(|s| [s.frame as f64, 0.0])
        .collect();
    let current = session.frame as f64;
    let response = egui_plot::Plot::new("drift")
        .height(ui.available_height().max(80.0))
        .include_y(0.0)
        .include_y(1.05)
        .legend(egui_plot::Legend::default())
        .allow_drag(false)
        .allow_zoom(false)
        .allow_scroll(false)
        .show(ui, |plot| {
            plot.line(egui_plot::Line::new(
                "ICP fitness",
                egui_plot::PlotPoints::new(fitness),
            ));
            plot.line(egui_plot::Line::new(
                format!("correction (1 = {max_mm:.1} mm)"),
                egui_plot::PlotPoints::new(correction),
            ));
            plot.points(
                egui_plot::Points::new("flagged", egui_plot::PlotPoints::new(flagged))
                    .radius(3.0)
                    .color(Color32::from_rgb(255, 120, 40)),
            );
            plot.vline(egui_plot::VLine::new("frame", current));
            plot.pointer_coordinate()
        });
    if response.response.clicked()
        && let Some(point) = response.inner
    {
        session.frame =
            (point.x.round().max(0.0) as usize).min(session.frame_count().saturating_sub(1));
    }
}

/// The review panel; returns a frame to open in the frame view.
fn review_panel(ui: &mut egui::Ui, session: &mut Session) -> Option<usize> {
    let mut open_frame = None;
    ui.horizontal(|ui| {
        let label = ui.label("reference (COCO keypoints)");
        ui.add(egui::TextEdit::singleline(&mut session.review_reference_text).desired_width(360.0))
            .labelled_by(label.id);
        if ui.button("Browse...").clicked()
            && let Some(file) = rfd::FileDialog::new()
                .add_filter("COCO JSON", &["json"])
                .pick_file()
        {
            session.review_reference_text = file.display().to_string();
        }
        let ready = session.review.is_none() && !session.review_reference_text.trim().is_empty();
        if ui
            .add_enabled(ready, egui::Button::new("Run review"))
            .clicked()
        {
            session.review = Some(ReviewJob::start(
                session.root.clone(),
                PathBuf::from(session.review_reference_text.trim()),
                ui.ctx().clone(),
            ));
        }
        if session.review.is_some() {
            ui.spinner();
        }
    });
    if let Some(error) = &session.review_error {
        ui.label(RichText::new(error).color(Color32::RED));
    }
    let review = session.review_result.clone()?;
    ui.label(format!(
        "{} images matched, {} not{}",
        review.matched_images,
        review.unmatched_images,
        review
            .annotation_minutes
            .map(|m| format!(" · {m:.1} active minutes of annotation"))
            .unwrap_or_default()
    ));
    egui::ScrollArea::vertical()
        .max_height(ui.available_height() * 0.45)
        .id_salt("review-table")
        .show(ui, |ui| {
            egui::Grid::new("review-grid").striped(true).show(ui, |ui| {
                for h in [
                    "class",
                    "method",
                    "subset",
                    "n",
                    "mean ± s.e. px",
                    "median px",
                    "p95 px",
                    "visibility agreement",
                ] {
                    ui.strong(h);
                }
                ui.end_row();
                for row in crate::review::table_rows(&review) {
                    for cell in row.cells() {
                        ui.label(cell);
                    }
                    ui.end_row();
                }
            });
        });
    ui.columns(2, |columns| {
        let ui = &mut columns[0];
        ui.horizontal(|ui| {
            ui.label("histogram of");
            egui::ComboBox::new("review-class", "class")
                .selected_text(session.review_class.clone().unwrap_or_default())
                .show_ui(ui, |ui| {
                    for c in &review.classes {
                        ui.selectable_value(
                            &mut session.review_class,
                            Some(c.class.clone()),
                            &c.class,
                        );
                    }
                });
        });
        if let Some(class) = &session.review_class {
            let mut charts = Vec::new();
            for (method, color) in [
                (RefineMethod::None, Color32::from_rgb(150, 150, 150)),
                (RefineMethod::Icp, Color32::from_rgb(60, 200, 120)),
            ] {
                if let Some(distances) = review.distances.get(&(class.clone(), method)) {
                    charts.push(
                        egui_plot::BarChart::new(method.name(), histogram_bars(distances))
                            .color(color),
                    );
                }
            }
            egui_plot::Plot::new("review-histogram")
                .height(ui.available_height().max(120.0))
                .legend(egui_plot::Legend::default())
                .x_axis_label("distance to reference, px")
                .show(ui, |plot| {
                    for chart in charts {
                        plot.bar_chart(chart);
                    }
                });
        }
        let ui = &mut columns[1];
        ui.strong("worst frames (ICP)");
        for frame in &review.worst_frames {
            if ui
                .button(format!(
                    "frame {}: {:.1} px mean",
                    frame.frame, frame.mean_distance_px
                ))
                .clicked()
            {
                session.reference_overlay = Some((frame.frame, frame.reference.clone()));
                open_frame = Some(frame.frame);
            }
        }
    });
    open_frame
}

/// Bars of 1-pixel bins up to the 99th percentile.
fn histogram_bars(distances: &[f64]) -> Vec<egui_plot::Bar> {
    if distances.is_empty() {
        return Vec::new();
    }
    let mut sorted = distances.to_vec();
    sorted.sort_by(f64::total_cmp);
    let top = sorted[(sorted.len() * 99 / 100).min(sorted.len() - 1)].max(1.0);
    let bin = (top / 30.0).max(0.25);
    let bins = (top / bin).ceil() as usize + 1;
    let mut counts = vec![0usize; bins];
    for d in distances {
        counts[((d / bin) as usize).min(bins - 1)] += 1;
    }
    counts
        .iter()
        .enumerate()
        .map(|(i, &c)| egui_plot::Bar::new((i as f64 + 0.5) * bin, c as f64).width(bin * 0.9))
        .collect()
}
