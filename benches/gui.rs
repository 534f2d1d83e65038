//! The window's speed on this machine, end to end as the user sees it: the frame time of
//! the 3D view while the pointer orbits it (UI pass, the view drawn by the GPU through
//! wgpu, or by the CPU renderer for comparison, egui's paint, and the pixels read back
//! from the wgpu adapter: lavapipe without a GPU), at 371k and 1M triangles and at a 1M
//! surfel map; whether every drag event turned the camera; picking latency on the BVH;
//! and scrubbing a 640×480 recording with the frame worker alone (the real window's
//! scrubbing, end to end, is `benches/window.rs`'s). `cargo bench --bench gui`.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

use std::time::{Duration, Instant};

use egui_kittest::Harness;
use kpa::geometry::render::Renderer;
use kpa::gui::app::KpaApp;
use kpa::gui::frame_view::{FrameRequest, prepare};
use kpa::gui::picking::SurfacePicker;
use kpa::refine::RefineMethod;
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};
use rand::{Rng as _, SeedableRng as _};

const FRAMES: usize = 30;

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

#[expect(
    clippy::too_many_lines,
    reason = "The bench's rows, measured in turn on one window."
)]
fn main() {
    let dir = std::env::temp_dir().join(format!("kpa-gui-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "{} threads; window 1400×900; the 3D view fills about 1100×850 of it",
        rayon::current_num_threads()
    );
    for (surfels, subdivision) in [(false, 6), (false, 10), (true, 3)] {
        let folder = dir.join(format!(
            "s{subdivision}{}",
            if surfels { "-surfels" } else { "" }
        ));
        let options = SynthOptions {
            class: "crate".to_owned(),
            frames: FRAMES,
            seed: 5,
            subdivision,
            surfels,
            ..SynthOptions::default()
        };
        write_synthetic_sequence(&folder, &options, false).unwrap();
        let settings = dir.join("settings");
        let path = folder.clone();
        let mut harness = Harness::builder()
            .with_size([1400.0, 900.0])
            .with_max_steps(100_000)
            .wgpu()
            .build_eframe(move |cc| KpaApp::new(&cc.egui_ctx, Some(&path), Some(&settings)));
        while !harness.state().picker_ready() {
            harness.step();
            std::thread::sleep(Duration::from_millis(5));
        }
        let start = Instant::now();
        let _ = SurfacePicker::new(
            &harness
                .state()
                .session
                .as_ref()
                .unwrap()
                .scene
                .reconstruction,
        );
        let bvh_s = start.elapsed().as_secs_f64();
        let reconstruction = &harness
            .state()
            .session
            .as_ref()
            .unwrap()
            .scene
            .reconstruction;
        let primitives = if surfels {
            format!("{} surfels", reconstruction.positions_m.len())
        } else {
            format!("{} triangles", reconstruction.triangles.len())
        };
        let (gpu_ms, gpu_applied) = orbit_frames(&mut harness, true);
        let (cpu_ms, cpu_applied) = orbit_frames(&mut harness, false);
        println!(
            "{primitives}: 3D view frame while orbiting, end to end: drawn by the GPU {gpu_ms:.1} ms ({}), by the CPU renderer {cpu_ms:.1} ms ({})",
            applied_words(gpu_applied),
            applied_words(cpu_applied)
        );
        if surfels {
            continue;
        }
        harness.run_steps(3);
        let _ = harness.render().unwrap();

        // A still view, rendered at full resolution.
        harness
            .state_mut()
            .session
            .as_mut()
            .unwrap()
            .scene_view
            .camera
            .orbit(glam::DVec2::new(80.0, 0.0), 480.0);
        harness.step();
        let still_ms = harness
            .state()
            .session
            .as_ref()
            .unwrap()
            .scene_view
            .last_render_ms;
        // Nothing changes: the UI pass alone.
        let mut idle_ms = Vec::new();
        for _ in 0..10 {
            let t = Instant::now();
            harness.step();
            idle_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let idle_ms = median(idle_ms);
        // Orbit, the camera moved directly: every frame the view is rendered again.
        let (mut ui_ms, mut paint_ms) = (Vec::new(), Vec::new());
        for _ in 0..20 {
            harness
                .state_mut()
                .session
                .as_mut()
                .unwrap()
                .scene_view
                .camera
                .orbit(glam::DVec2::new(3.0, 0.0), 480.0);
            let t = Instant::now();
            harness.step();
            ui_ms.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            let _ = harness.render().unwrap();
            paint_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }

        // Picking: rays through random pixels of the view.
        let session = harness.state().session.as_ref().unwrap();
        let view = &session.scene_view;
        let picker = session.picker.get().unwrap();
        let rect = view.rect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut pick_us = Vec::new();
        let mut hits = 0;
        for _ in 0..2000 {
            let pos = rect.min
                + egui::vec2(
                    rng.random::<f32>() * rect.width(),
                    rng.random::<f32>() * rect.height(),
                );
            let (origin, direction) = view.ray_at(pos);
            let t = Instant::now();
            hits += usize::from(picker.cast(origin, direction).is_some());
            pick_us.push(t.elapsed().as_secs_f64() * 1e6);
        }
        let worst_us = pick_us.iter().copied().fold(0.0, f64::max);

        // Scrubbing: the frame worker's work per frame, on one thread as in the window.
        let sequence = session.sequence.clone();
        let scene = session.scene.clone();
        let annotation = std::sync::Arc::new(session.document.annotation().clone());
        let colors = kpa::gui::shading::face_colors(&scene.reconstruction);
        let rows: Vec<(RefineMethod, f64)> = [RefineMethod::None, RefineMethod::Icp]
            .into_iter()
            .map(|method| {
                let fps = scrub(&sequence, &scene, colors.as_deref(), &annotation, method);
                (method, fps)
            })
            .collect();
        println!(
            "  (CPU renderer) {primitives}: BVH built in {bvh_s:.2} s; 3D view: UI pass alone {idle_ms:.1} ms, full-resolution render {still_ms:.1} ms, frame while orbiting {:.1} ms (UI + CPU render + upload) + {:.1} ms paint and read-back on the wgpu adapter; picking median {:.0} µs, worst {:.0} µs ({hits} of 2000 rays hit)",
            median(ui_ms),
            median(paint_ms),
            median(pick_us),
            worst_us
        );
        for (method, fps) in rows {
            println!(
                "  scrubbing 640×480 frames, refinement {}: {fps:.1} frames/s",
                method.name()
            );
        }
    }
    real_recording_scrubbing(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Median end-to-end frame time, ms, while the pointer drags across the 3D view 3 px per
/// frame (UI pass, the view drawn by the GPU or the CPU, egui's paint, read-back), and
/// whether every move turned the camera.
fn orbit_frames(harness: &mut Harness<'static, KpaApp>, gpu: bool) -> (f64, bool) {
    use egui::{Event, Modifiers, PointerButton};
    harness.state_mut().view_drawing = if gpu {
        kpa::gui::app::ViewDrawing::Gpu
    } else {
        kpa::gui::app::ViewDrawing::Cpu
    };
    harness.run_steps(2);
    let _ = harness.render().unwrap();
    let camera = |h: &Harness<'static, KpaApp>| {
        h.state()
            .session
            .as_ref()
            .unwrap()
            .scene_view
            .camera
            .world_from_camera()
    };
    let rect = harness.state().session.as_ref().unwrap().scene_view.rect();
    let mut pos = rect.center() - egui::vec2(60.0, 0.0);
    harness.event(Event::PointerMoved(pos));
    harness.step();
    let button = |pos, pressed| Event::PointerButton {
        pos,
        button: PointerButton::Primary,
        pressed,
        modifiers: Modifiers::NONE,
    };
    harness.event(button(pos, true));
    harness.step();
    let mut times = Vec::new();
    let mut all_applied = true;
    // The first moves pass egui's drag threshold; then each frame is measured.
    for i in 0..25 {
        let before = camera(harness);
        pos.x += 3.0;
        let t = Instant::now();
        harness.event(Event::PointerMoved(pos));
        harness.step();
        let _ = harness.render().unwrap();
        if i >= 5 {
            times.push(t.elapsed().as_secs_f64() * 1e3);
            all_applied &= camera(harness) != before;
        }
    }
    harness.event(button(pos, false));
    harness.step();
    (median(times), all_applied)
}

fn applied_words(all: bool) -> &'static str {
    if all {
        "every drag event applied"
    } else {
        "SOME DRAG EVENTS LOST"
    }
}

/// Frames per second of the frame worker's work (decode, label with `method`, render the
/// side view) over every frame of `sequence`, on a pool of the machine's threads as in
/// the window.
fn scrub(
    sequence: &kpa::io::sequence::Sequence,
    scene: &kpa::pipeline::LabellingScene,
    colors: Option<&[[u8; 3]]>,
    annotation: &std::sync::Arc<kpa::model::annotation::Annotation>,
    method: RefineMethod,
) -> f64 {
    let mut renderer = Renderer::new();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(rayon::current_num_threads())
        .build()
        .unwrap();
    let frames = sequence.frames.len();
    let t = Instant::now();
    pool.install(|| {
        for frame in 0..frames {
            let request = FrameRequest {
                frame,
                method,
                annotation: annotation.clone(),
                revision: 0,
            };
            let prepared = prepare(sequence, scene, colors, &mut renderer, &request);
            assert!(prepared.problem.is_none(), "{:?}", prepared.problem);
        }
    });
    frames as f64 / t.elapsed().as_secs_f64()
}

/// Scrubbing the real RealSense tabletop recording in ../shared/data (when present) with
/// an object as big as the open box in it (the export bench's annotation).
fn real_recording_scrubbing(dir: &std::path::Path) {
    use kpa::io::sequence::{OpenOptions, Sequence};
    use kpa::review::reference_check::{region_annotation, region_seen_m};
    let tabletop = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/apc-tabletop-realsense");
    if !tabletop.is_dir() {
        return;
    }
    let sequence = Sequence::open(&tabletop, &OpenOptions::default()).unwrap();
    // The open box's pixels in the first frame (tests/common/real_regions.rs).
    let (lo, hi) = region_seen_m(&sequence, 0, [0, 500, 40, 470]).unwrap();
    let annotation_path = dir.join("tabletop-open-box.json");
    kpa::io::annotation::write_annotation(&annotation_path, &region_annotation("open_box", lo, hi))
        .unwrap();
    let opened = kpa::pipeline::open_for_labelling(
        &tabletop,
        Some(&annotation_path),
        &OpenOptions::default(),
        kpa::pipeline::PipelineParams::default(),
    )
    .unwrap();
    let colors = kpa::gui::shading::face_colors(&opened.scene.reconstruction);
    let annotation = std::sync::Arc::new(opened.annotation.clone());
    println!(
        "real RealSense tabletop ({} frames, {} triangles, the open box annotated):",
        opened.sequence.frames.len(),
        opened.scene.reconstruction.triangles.len()
    );
    for method in [RefineMethod::None, RefineMethod::Icp] {
        let fps = scrub(
            &opened.sequence,
            &opened.scene,
            colors.as_deref(),
            &annotation,
            method,
        );
        println!(
            "  scrubbing 640×480 frames, refinement {}: {fps:.1} frames/s (the frame worker)",
            method.name()
        );
    }
}
