//! The annotator window driven the way a user drives it: egui_kittest clicks widgets by
//! label and the 3D view at screen positions computed from known 3D points, on a copy of
//! the bundled crate sample. Two wgpu image snapshots (lavapipe on machines without a
//! GPU) pin down what the views look like.
#![cfg(feature = "gui")]
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

#[path = "../common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egui::{Event, Key, Modifiers, PointerButton, Pos2};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable as _;
use glam::DVec3;
use kpa::geometry::render::{PixelWindow, RenderOutputs, Renderer};
use kpa::gui::app::KpaApp;
use kpa::gui::orbit::OrbitCamera;
use kpa::model::annotation::Annotation;

mod export;
mod frame;
mod open;
mod review;
mod scene;
mod transfer;

pub(crate) const WINDOW: [f32; 2] = [1400.0, 900.0];

pub(crate) fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_sequences/crate-mesh")
}

/// A copy of the crate sample (without exported labels) in `dir`.
pub(crate) fn copy_sample(dir: &Path) -> PathBuf {
    copy_sample_as(dir, "crate-mesh")
}

/// A copy of the crate sample (without exported labels) in `dir/name`.
pub(crate) fn copy_sample_as(dir: &Path, name: &str) -> PathBuf {
    let to = dir.join(name);
    common::copy_dir(&sample(), &to);
    to
}

pub(crate) fn harness(sequence: &Path, settings: &Path, wgpu: bool) -> Harness<'static, KpaApp> {
    let sequence = sequence.to_owned();
    let settings = settings.to_owned();
    let builder = Harness::builder().with_size(WINDOW).with_max_steps(1000);
    let builder = if wgpu { builder.wgpu() } else { builder };
    let mut harness = builder.build_eframe(move |cc| {
        let mut app = KpaApp::new(&cc.egui_ctx, Some(&sequence), Some(&settings));
        // lavapipe is a software adapter, where the window would draw with the CPU: the
        // image tests pin down the GPU's drawing.
        if wgpu {
            app.view_drawing = kpa::gui::app::ViewDrawing::Gpu;
        }
        app
    });
    let app = harness.state();
    assert!(app.open_error.is_none(), "{:?}", app.open_error);
    wait_until(&mut harness, KpaApp::picker_ready);
    harness
}

/// Steps the window until `condition` holds (background work finishes on its threads).
pub(crate) fn wait_until(
    harness: &mut Harness<'static, KpaApp>,
    condition: impl Fn(&KpaApp) -> bool,
) {
    let start = Instant::now();
    while !condition(harness.state()) {
        assert!(start.elapsed() < Duration::from_mins(2), "timed out");
        harness.step();
        std::thread::sleep(Duration::from_millis(5));
    }
    harness.run_steps(3);
}

pub(crate) fn click_at(harness: &mut Harness<'static, KpaApp>, pos: Pos2) {
    harness.hover_at(pos);
    harness.step();
    for pressed in [true, false] {
        harness.event(Event::PointerButton {
            pos,
            button: PointerButton::Primary,
            pressed,
            modifiers: Modifiers::NONE,
        });
        harness.step();
    }
    harness.run_steps(2);
}

/// Adds an object of class crate from the side panel, as a user does.
pub(crate) fn add_crate(harness: &mut Harness<'static, KpaApp>) {
    harness.get_by_label("class").click();
    harness.run_steps(3);
    harness.get_by_label("crate").click();
    harness.run_steps(3);
    harness.get_by_label("Add object").click();
    harness.run_steps(3);
}

/// Points the 3D view at the keypoints of `truth`.
pub(crate) fn frame_keypoints(harness: &mut Harness<'static, KpaApp>, truth: &Annotation) {
    let (lo, hi) = truth.keypoint_bounds_m().unwrap();
    {
        let view = &mut harness.state_mut().session.as_mut().unwrap().scene_view;
        view.camera = OrbitCamera::framing(lo, hi, view.camera.up);
    }
    harness.run_steps(2);
}

pub(crate) fn annotation_of(harness: &Harness<'static, KpaApp>) -> Annotation {
    harness
        .state()
        .session
        .as_ref()
        .unwrap()
        .document
        .annotation()
        .clone()
}

/// Whether `point` is the nearest surface along its pixel's ray from the view's camera,
/// by the z-buffer renderer (not the BVH the window picks with).
pub(crate) fn visible_from(
    camera: &OrbitCamera,
    size: [u32; 2],
    scene: &kpa::pipeline::LabellingScene,
    point: DVec3,
) -> bool {
    let k = OrbitCamera::intrinsics(size[0], size[1]);
    let camera_from_world = camera.world_from_camera().inverse();
    let view = Renderer::new().render(
        &scene.reconstruction,
        &k,
        &camera_from_world,
        PixelWindow::full(&k),
        RenderOutputs::default(),
    );
    let in_camera = camera_from_world.transform_point3(point);
    let Some(pixel) = k.project(in_camera) else {
        return false;
    };
    let (u, v) = (pixel.x.round() as i64, pixel.y.round() as i64);
    // The point's pixel and its neighbours see it (not an edge, where the exact ray may
    // pass to the surface behind).
    (-1..=1).all(|dv| {
        (-1..=1).all(|du| {
            let (x, y) = (u + du, v + dv);
            x >= 0
                && y >= 0
                && view.depth_at(x as u32, y as u32).is_some_and(|d| {
                    let tolerance_m = if du == 0 && dv == 0 { 0.002 } else { 0.01 };
                    (f64::from(d) - in_camera.z).abs() < tolerance_m
                })
        })
    })
}

/// Size in pixels of the 3D view.
pub(crate) fn scene_view_size(harness: &Harness<'static, KpaApp>) -> [u32; 2] {
    let view = &harness.state().session.as_ref().unwrap().scene_view;
    let rect = view.rect();
    [rect.width().round() as u32, rect.height().round() as u32]
}

/// The 3D view's pixels (RGB) as the wgpu harness renders the window.
pub(crate) fn scene_view_pixels(harness: &mut Harness<'static, KpaApp>) -> Vec<[u8; 3]> {
    let rect = harness.state().session.as_ref().unwrap().scene_view.rect();
    let image = harness.render().unwrap();
    let mut pixels = Vec::new();
    // One pixel in from the rectangle's edges, which blend with the panel's.
    for y in (rect.top() as u32 + 1)..(rect.bottom() as u32 - 1) {
        for x in (rect.left() as u32 + 1)..(rect.right() as u32 - 1) {
            let p = image.get_pixel(x, y).0;
            pixels.push([p[0], p[1], p[2]]);
        }
    }
    pixels
}

pub(crate) fn zoom_onto_object(harness: &mut Harness<'static, KpaApp>) {
    let (lo, hi) = annotation_of(harness).keypoint_bounds_m().unwrap();
    let view = &mut harness.state_mut().session.as_mut().unwrap().scene_view;
    view.camera = OrbitCamera::framing(lo, hi, view.camera.up);
    harness.run_steps(2);
}

pub(crate) fn screen_position(harness: &Harness<'static, KpaApp>, point: DVec3) -> Pos2 {
    harness
        .state()
        .session
        .as_ref()
        .unwrap()
        .scene_view
        .screen_position(point)
        .unwrap()
}

/// Replaces the rename field's text with `name` and presses Enter.
pub(crate) fn rename_with_enter(harness: &mut Harness<'static, KpaApp>, name: &str) {
    harness.get_by_label("name").focus();
    harness.key_press_modifiers(Modifiers::COMMAND, Key::A);
    harness.get_by_label("name").type_text(name);
    harness.run_steps(1);
    harness.key_press(Key::Enter);
    harness.run_steps(2);
}

pub(crate) fn wait_for_export(harness: &mut Harness<'static, KpaApp>) -> String {
    let start = Instant::now();
    loop {
        let session = harness.state().session.as_ref().unwrap();
        if session.export.is_none()
            && let Some(message) = &session.export_message
        {
            return message.clone();
        }
        assert!(start.elapsed() < Duration::from_mins(2), "timed out");
        harness.step();
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A folder dropped on the window.
#[derive(Debug)]
pub(crate) struct DroppedFolder(PathBuf);

impl egui::DroppedFile for DroppedFolder {
    fn path(&self) -> &Path {
        &self.0
    }

    fn bytes(&self) -> Result<Vec<u8>, String> {
        Err("a folder".to_owned())
    }
}

/// Writes a `kpa synth` sequence of `class` from `seed` into `dir/name`.
pub(crate) fn synth_into(
    dir: &Path,
    name: &str,
    class: &str,
    seed: u64,
    random_world_frame: bool,
) -> PathBuf {
    let folder = dir.join(name);
    let options = kpa::synth::sequence::SynthOptions {
        class: class.to_owned(),
        frames: 4,
        seed,
        width_px: 160,
        height_px: 120,
        random_world_frame,
        ..kpa::synth::sequence::SynthOptions::default()
    };
    kpa::synth::sequence::write_synthetic_sequence(&folder, &options, false).unwrap();
    folder
}

/// Types `text` into the field labelled `label`, replacing what it held.
pub(crate) fn type_into(harness: &mut Harness<'static, KpaApp>, label: &str, text: &str) {
    harness.get_by_label(label).click();
    harness.run_steps(2);
    harness.key_press_modifiers(Modifiers::COMMAND, Key::A);
    harness.get_by_label(label).type_text(text);
    harness.run_steps(2);
}

/// Opens the transfer section, types `source`, starts the search and waits for it.
pub(crate) fn find_object_from(harness: &mut Harness<'static, KpaApp>, source: &Path) {
    harness
        .get_by_label("Bring keypoints from another recording")
        .click();
    harness.run_steps(2);
    type_into(harness, "from", source.to_str().unwrap());
    harness.get_by_label("Find the object here").click();
    harness.run_steps(2);
    wait_until(harness, |app| {
        app.session.as_ref().is_some_and(|s| s.transfer.is_none())
    });
}

/// Clicks at `point`'s place in this recording's view (`here`) or the other recording's
/// view of the placement by hand; keeps the click when it landed within 1.5 cm of
/// `point`, else takes it back. Whether it was kept.
pub(crate) fn click_fix_point(
    harness: &mut Harness<'static, KpaApp>,
    here: bool,
    point: DVec3,
) -> bool {
    let position = {
        let session = harness.state().session.as_ref().unwrap();
        let view = if here {
            &session.scene_view
        } else {
            &session.point_fix.as_ref().unwrap().view
        };
        match view.screen_position(point) {
            Some(p) if view.rect().shrink(4.0).contains(p) => p,
            _ => return false,
        }
    };
    let clicked_of = |harness: &Harness<'static, KpaApp>| {
        let fix = harness
            .state()
            .session
            .as_ref()
            .unwrap()
            .point_fix
            .as_ref()
            .unwrap();
        if here {
            fix.here_m.clone()
        } else {
            fix.there_m.clone()
        }
    };
    let before = clicked_of(harness).len();
    click_at(harness, position);
    let clicked = clicked_of(harness);
    if clicked.len() == before {
        return false;
    }
    if clicked.last().is_some_and(|c| c.distance(point) < 0.015) {
        return true;
    }
    {
        harness.get_by_label("Undo point").click();
        harness.run_steps(2);
    }
    false
}

/// The world point that pixel `pixel` of frame `frame` sees on the reconstruction, by the
/// z-buffer renderer at the frame's pose and intrinsics.
pub(crate) fn seen_by_frame(
    harness: &Harness<'static, KpaApp>,
    frame: usize,
    pixel: [u32; 2],
) -> DVec3 {
    let session = harness.state().session.as_ref().unwrap();
    let k = session.sequence.intrinsics.value;
    let pose = session.sequence.frames[frame].world_from_camera.unwrap();
    let view = Renderer::new().render(
        &session.scene.reconstruction,
        &k,
        &pose.inverse(),
        PixelWindow::full(&k),
        RenderOutputs::default(),
    );
    let depth = view
        .depth_at(pixel[0], pixel[1])
        .unwrap_or_else(|| panic!("frame {frame} sees no surface at pixel {pixel:?}"));
    pose.transform_point3(k.unproject(
        glam::DVec2::new(f64::from(pixel[0]), f64::from(pixel[1])),
        f64::from(depth),
    ))
}

pub(crate) fn assert_view_is_frame_camera(harness: &Harness<'static, KpaApp>, frame: usize) {
    let session = harness.state().session.as_ref().unwrap();
    let pose = session.sequence.frames[frame].world_from_camera.unwrap();
    let view = session.scene_view.camera.world_from_camera();
    assert!(
        view.matrix3.abs_diff_eq(pose.matrix3, 1e-9),
        "{view:?} vs {pose:?}"
    );
    assert!(view.translation.abs_diff_eq(pose.translation, 1e-9));
    // On screen: what a pixel of the frame sees lies in the view along the same ray (the
    // view's field of view is its own), and what the frame sees below its centre is below
    // it there too (the view is not upside down).
    let k = session.sequence.intrinsics.value;
    let (cu, cv) = (k.cx_px.round() as u32, k.cy_px.round() as u32);
    let rect = session.scene_view.rect();
    let view_k = OrbitCamera::intrinsics(rect.width().round() as u32, rect.height().round() as u32);
    let expected = |pixel: [u32; 2]| {
        let ray = k.unproject(
            glam::DVec2::new(f64::from(pixel[0]), f64::from(pixel[1])),
            1.0,
        );
        let p = view_k.project(ray).unwrap();
        rect.min + egui::vec2(p.x as f32 + 0.5, p.y as f32 + 0.5)
    };
    let centre = screen_position(harness, seen_by_frame(harness, frame, [cu, cv]));
    assert!(
        (centre - expected([cu, cv])).length() < 0.5,
        "{centre:?} vs {:?}",
        expected([cu, cv])
    );
    assert!(
        (centre - rect.center()).length() < 10.0,
        "{centre:?} vs {:?}",
        rect.center()
    );
    let below = screen_position(harness, seen_by_frame(harness, frame, [cu, cv + 20]));
    assert!(
        (below - expected([cu, cv + 20])).length() < 0.5,
        "{below:?}"
    );
    assert!(
        below.y > centre.y + 50.0 && (below.x - centre.x).abs() < 1.0,
        "{below:?}"
    );
}

/// The words the project list shows for the sequence in folder `name`.
pub(crate) fn project_words(harness: &Harness<'static, KpaApp>, name: &str) -> String {
    let project = harness.state().project.as_ref().unwrap();
    let i = project
        .project
        .sequences
        .iter()
        .position(|s| s.file_name().unwrap() == name)
        .unwrap();
    project.statuses[i].words()
}

pub(crate) fn open_sequence_name(harness: &Harness<'static, KpaApp>) -> String {
    let session = harness.state().session.as_ref().unwrap();
    session
        .root
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned()
}

/// Hovers `label` until its hint `hint` shows; returns the widget's and the hint's rects.
pub(crate) fn hover_for_hint(
    harness: &mut Harness<'static, KpaApp>,
    label: &str,
    hint: &str,
) -> (egui::Rect, egui::Rect) {
    let widget = harness.get_by_label(label).rect();
    harness.hover_at(widget.center());
    for _ in 0..200 {
        harness.step();
        if let Some(node) = harness.query_by_label(hint) {
            return (widget, node.rect());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("no hint {hint:?} over {label:?}");
}
