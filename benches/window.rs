//! The real window's frame time as the user sees it: kpa's app in an eframe window on
//! wgpu (lavapipe without a GPU), presented to the X display, with pointer drags and key
//! presses injected into its input each frame as a user's would arrive. Measured: the
//! time between frames while the pointer orbits the 3D view (the view drawn by the GPU,
//! and by the CPU renderer for comparison) at 371k and 1M triangles and at a 1M-surfel
//! map, whether every drag event turned the camera, and the frames per second of
//! scrubbing the real RealSense recording with the Right arrow (each press once the
//! frame before is on screen).
//!
//! Needs an X display: `xvfb-run -a -s "-screen 0 1600x1000x24" cargo bench --bench window`.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egui::{Event, Key, Modifiers, PointerButton, Pos2};
use kpa::gui::app::{KpaApp, ViewDrawing};
use kpa::gui::command::Tab;
use kpa::refine::RefineMethod;
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};

/// Frames measured per row, after the warm-up ones.
const MEASURED_FRAMES: usize = 30;
/// Frames of each drag not measured (egui's drag threshold, first uploads).
const WARM_UP_FRAMES: usize = 5;

/// One row to measure.
#[derive(Debug, Clone)]
enum Job {
    /// The window with no sequence open: egui's own frame on this adapter.
    Empty,
    /// Orbit the 3D view of a sequence, drawn by the GPU or not.
    Orbit {
        sequence: PathBuf,
        what: String,
        gpu: bool,
    },
    /// Scrub a sequence's frames with the Right arrow, with a refinement.
    Scrub {
        sequence: PathBuf,
        what: String,
        method: RefineMethod,
    },
}

/// Where a job is.
#[derive(Debug, Default)]
struct Progress {
    /// Frames into the job.
    frames: usize,
    /// The pointer's position during a drag.
    pointer: Option<Pos2>,
    /// Frame intervals measured, ms.
    intervals_ms: Vec<f64>,
    /// Moves injected while measuring, and frames whose camera changed after one.
    moves: usize,
    applied: usize,
    /// The camera last frame.
    camera: Option<glam::DAffine3>,
    /// When scrubbing started, and the frame asked for.
    scrub_start: Option<Instant>,
    asked: usize,
}

/// Drives kpa's app through the jobs, one after another, then closes the window.
struct Driver {
    app: KpaApp,
    jobs: Vec<Job>,
    current: usize,
    progress: Progress,
    last_frame: Option<Instant>,
    /// Events to inject into the next frame's input.
    pending: Vec<Event>,
}

impl Driver {
    fn job_done(&mut self, line: &str) {
        println!("{line}");
        self.current += 1;
        self.progress = Progress::default();
    }

    fn ready(&self, sequence: &Path) -> bool {
        self.app
            .session
            .as_ref()
            .is_some_and(|s| s.root == sequence && self.app.picker_ready())
    }

    fn step(&mut self, ctx: &egui::Context) {
        let Some(job) = self.jobs.get(self.current).cloned() else {
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            return;
        };
        let now = Instant::now();
        let interval_ms = self
            .last_frame
            .map(|t| now.duration_since(t).as_secs_f64() * 1e3);
        self.last_frame = Some(now);
        match job {
            Job::Empty => {
                let p = &mut self.progress;
                p.frames += 1;
                if p.frames > WARM_UP_FRAMES
                    && let Some(ms) = interval_ms
                {
                    p.intervals_ms.push(ms);
                }
                if p.intervals_ms.len() >= MEASURED_FRAMES {
                    let median = median(std::mem::take(&mut p.intervals_ms));
                    self.job_done(&format!(
                        "no sequence open (egui's frame alone): {median:.1} ms per frame"
                    ));
                }
            }
            Job::Orbit {
                sequence,
                what,
                gpu,
            } => {
                if !self.ready(&sequence) {
                    if self.app.session.as_ref().is_none_or(|s| s.root != sequence) {
                        self.app.open(ctx, &sequence);
                    }
                    return;
                }
                self.app.tab = Tab::Scene;
                self.app.view_drawing = if gpu {
                    ViewDrawing::Gpu
                } else {
                    ViewDrawing::Cpu
                };
                let session = self.app.session.as_ref().unwrap();
                let camera = session.scene_view.camera.world_from_camera();
                let rect = session.scene_view.rect();
                let p = &mut self.progress;
                p.frames += 1;
                if p.frames < 3 || rect.width() < 10.0 {
                    return;
                }
                let Some(pointer) = p.pointer else {
                    let start = rect.center() - egui::vec2(60.0, 0.0);
                    p.pointer = Some(start);
                    self.pending.push(Event::PointerMoved(start));
                    self.pending.push(button(start, true));
                    return;
                };
                let measuring = p.frames > 3 + WARM_UP_FRAMES;
                // A frame measured shows the move injected into the frame before.
                if measuring && p.camera.is_some() {
                    if let Some(ms) = interval_ms {
                        p.intervals_ms.push(ms);
                    }
                    p.applied += usize::from(p.camera != Some(camera));
                    p.moves += 1;
                }
                p.camera = Some(camera);
                if p.intervals_ms.len() >= MEASURED_FRAMES {
                    self.pending.push(button(pointer, false));
                    let applied = p.applied;
                    let moves = p.moves;
                    let median = median(std::mem::take(&mut p.intervals_ms));
                    self.job_done(&format!(
                        "{what}, drawn by {}: {median:.1} ms per frame while orbiting ({applied} of {moves} drag events turned the camera)",
                        if gpu { "the GPU" } else { "the CPU renderer" },
                    ));
                    return;
                }
                // Back and forth, so that the pointer stays over the view.
                let step = if (p.frames / 40).is_multiple_of(2) {
                    3.0
                } else {
                    -3.0
                };
                let next = pointer + egui::vec2(step, 0.0);
                p.pointer = Some(next);
                self.pending.push(Event::PointerMoved(next));
            }
            Job::Scrub {
                sequence,
                what,
                method,
            } => {
                if !self.ready(&sequence) {
                    if self.app.session.as_ref().is_none_or(|s| s.root != sequence) {
                        self.app.open(ctx, &sequence);
                    }
                    return;
                }
                self.app.tab = Tab::Frame;
                let session = self.app.session.as_mut().unwrap();
                let p = &mut self.progress;
                if p.scrub_start.is_none() {
                    session.method = method;
                    session.frame = 0;
                    p.scrub_start = Some(Instant::now());
                    p.asked = 0;
                }
                let shown = session
                    .prepared
                    .as_ref()
                    .is_some_and(|f| f.frame == p.asked && f.method == method);
                if !shown {
                    return;
                }
                if p.asked == 0 {
                    // Timing starts once the first frame is on screen.
                    p.scrub_start = Some(Instant::now());
                }
                let last = session.frame_count() - 1;
                if p.asked == last {
                    let seconds = p.scrub_start.unwrap().elapsed().as_secs_f64();
                    let fps = last as f64 / seconds;
                    self.job_done(&format!(
                        "{what}: scrubbing with the Right arrow, refinement {}: {fps:.1} frames/s on screen",
                        method.name()
                    ));
                    return;
                }
                p.asked += 1;
                press(&mut self.pending, Key::ArrowRight);
            }
        }
    }
}

/// A key pressed and released.
fn press(events: &mut Vec<Event>, key: Key) {
    for pressed in [true, false] {
        events.push(Event::Key {
            key,
            physical_key: None,
            pressed,
            repeat: false,
            modifiers: Modifiers::NONE,
        });
    }
}

fn button(pos: Pos2, pressed: bool) -> Event {
    Event::PointerButton {
        pos,
        button: PointerButton::Primary,
        pressed,
        modifiers: Modifiers::NONE,
    }
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

impl eframe::App for Driver {
    fn raw_input_hook(&mut self, _ctx: &egui::Context, raw_input: &mut egui::RawInput) {
        raw_input.events.append(&mut self.pending);
    }

    fn logic(&mut self, ctx: &egui::Context, frame: &mut eframe::Frame) {
        self.step(ctx);
        self.app.logic(ctx, frame);
        ctx.request_repaint();
    }

    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        self.app.ui(ui, frame);
    }
}

fn main() {
    if std::env::var_os("DISPLAY").is_none() {
        println!(
            "SKIPPED: no X display; run under xvfb-run -a -s \"-screen 0 1600x1000x24\" cargo bench --bench window"
        );
        return;
    }
    let dir = std::env::temp_dir().join(format!("kpa-window-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut jobs = vec![Job::Empty];
    for (surfels, subdivision) in [(false, 6), (false, 10), (true, 3)] {
        let folder = dir.join(format!(
            "s{subdivision}{}",
            if surfels { "-surfels" } else { "" }
        ));
        let options = SynthOptions {
            class: "crate".to_owned(),
            frames: 30,
            seed: 5,
            subdivision,
            surfels,
            ..SynthOptions::default()
        };
        write_synthetic_sequence(&folder, &options, false).unwrap();
        let reconstruction =
            kpa::io::sequence::Sequence::open(&folder, &kpa::io::sequence::OpenOptions::default())
                .unwrap()
                .load_reconstruction()
                .unwrap()
                .unwrap()
                .0;
        let what = if surfels {
            format!("{} surfels", reconstruction.positions_m.len())
        } else {
            format!("{} triangles", reconstruction.triangles.len())
        };
        for gpu in [true, false] {
            jobs.push(Job::Orbit {
                sequence: folder.clone(),
                what: what.clone(),
                gpu,
            });
        }
    }
    if let Some(tabletop) = tabletop_copy(&dir) {
        for method in [RefineMethod::None, RefineMethod::Icp] {
            jobs.push(Job::Scrub {
                sequence: tabletop.clone(),
                what: "real RealSense tabletop, the open box annotated".to_owned(),
                method,
            });
        }
    }
    let settings = dir.join("settings");
    println!(
        "{} threads; a 1400×900 eframe window on wgpu; frame time = time between frames drawn back to back",
        rayon::current_num_threads()
    );
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default().with_inner_size([1400.0, 900.0]),
        ..eframe::NativeOptions::default()
    };
    eframe::run_native(
        "kpa window bench",
        options,
        Box::new(move |cc| {
            if let Some(state) = &cc.wgpu_render_state {
                println!("wgpu adapter: {:?}", state.adapter.get_info().name);
            }
            let mut app = KpaApp::new(&cc.egui_ctx, None, Some(&settings));
            app.show_timings = true;
            Ok(Box::new(Driver {
                app,
                jobs,
                current: 0,
                progress: Progress::default(),
                last_frame: None,
                pending: Vec::new(),
            }))
        }),
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    std::thread::sleep(Duration::from_millis(10));
}

/// A copy of the shared RealSense tabletop recording with the open box annotated (as the
/// export bench writes it), if `../shared/data` has it.
fn tabletop_copy(dir: &Path) -> Option<PathBuf> {
    use kpa::io::sequence::{OpenOptions, Sequence};
    use kpa::review::reference_check::{region_annotation, region_seen_m};
    let tabletop =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/apc-tabletop-realsense");
    if !tabletop.is_dir() {
        return None;
    }
    let copy = dir.join("tabletop");
    copy_folder(&tabletop, &copy);
    let sequence = Sequence::open(&copy, &OpenOptions::default()).unwrap();
    let (lo, hi) = region_seen_m(&sequence, 0, [0, 500, 40, 470]).unwrap();
    kpa::io::annotation::write_annotation(
        &copy.join("annotation.json"),
        &region_annotation("open_box", lo, hi),
    )
    .unwrap();
    Some(copy)
}

/// Copies a folder's files and subfolders.
fn copy_folder(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        if entry.file_type().unwrap().is_dir() {
            copy_folder(&entry.path(), &to.join(entry.file_name()));
        } else {
            std::fs::copy(entry.path(), to.join(entry.file_name())).unwrap();
        }
    }
}
