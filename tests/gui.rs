//! The annotator window driven the way a user drives it: egui_kittest clicks widgets by
//! label and the 3D view at screen positions computed from known 3D points, on a copy of
//! the bundled crate sample. Two wgpu image snapshots (lavapipe on machines without a
//! GPU) pin down what the views look like.
#![cfg(feature = "gui")]
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egui::{Event, Key, Modifiers, PointerButton, Pos2};
use egui_kittest::Harness;
use egui_kittest::kittest::{NodeT as _, Queryable as _};
use glam::DVec3;
use kpa::geometry::render::{PixelWindow, RenderOutputs, Renderer};
use kpa::gui::app::KpaApp;
use kpa::gui::frame_view::OverlayCounts;
use kpa::gui::orbit::OrbitCamera;
use kpa::io::annotation::read_annotation;
use kpa::io::sequence::OpenOptions;
use kpa::model::annotation::Annotation;
use kpa::pipeline::{PipelineParams, label_frame, open_for_labelling};
use kpa::refine::RefineMethod;

const WINDOW: [f32; 2] = [1400.0, 900.0];

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_sequences/crate-mesh")
}

/// A copy of the crate sample (without exported labels) in `dir`.
fn copy_sample(dir: &Path) -> PathBuf {
    copy_sample_as(dir, "crate-mesh")
}

/// A copy of the crate sample (without exported labels) in `dir/name`.
fn copy_sample_as(dir: &Path, name: &str) -> PathBuf {
    let to = dir.join(name);
    common::copy_dir(&sample(), &to);
    to
}

fn harness(sequence: &Path, settings: &Path, wgpu: bool) -> Harness<'static, KpaApp> {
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
fn wait_until(harness: &mut Harness<'static, KpaApp>, condition: impl Fn(&KpaApp) -> bool) {
    let start = Instant::now();
    while !condition(harness.state()) {
        assert!(start.elapsed() < Duration::from_mins(2), "timed out");
        harness.step();
        std::thread::sleep(Duration::from_millis(5));
    }
    harness.run_steps(3);
}

fn click_at(harness: &mut Harness<'static, KpaApp>, pos: Pos2) {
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
fn add_crate(harness: &mut Harness<'static, KpaApp>) {
    harness.get_by_label("class").click();
    harness.run_steps(3);
    harness.get_by_label("crate").click();
    harness.run_steps(3);
    harness.get_by_label("Add object").click();
    harness.run_steps(3);
}

/// Points the 3D view at the keypoints of `truth`.
fn frame_keypoints(harness: &mut Harness<'static, KpaApp>, truth: &Annotation) {
    let (lo, hi) = truth.keypoint_bounds_m().unwrap();
    {
        let view = &mut harness.state_mut().session.as_mut().unwrap().scene_view;
        view.camera = OrbitCamera::framing(lo, hi, view.camera.up);
    }
    harness.run_steps(2);
}

fn annotation_of(harness: &Harness<'static, KpaApp>) -> Annotation {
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
fn visible_from(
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

#[test]
fn keypoints_clicked_on_the_reconstruction_land_where_the_cursor_ray_meets_it() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let truth = read_annotation(&sequence.join("annotation.json")).unwrap();
    std::fs::remove_file(sequence.join("annotation.json")).unwrap();
    let opened = open_for_labelling(
        &sample(),
        None,
        &OpenOptions::default(),
        PipelineParams::default(),
    )
    .unwrap();

    let mut harness = harness(&sequence, dir.path(), false);
    add_crate(&mut harness);
    assert_eq!(annotation_of(&harness).objects.len(), 1);

    // Zoom onto the object, as a user would before clicking.
    frame_keypoints(&mut harness, &truth);
    let camera = harness.state().session.as_ref().unwrap().scene_view.camera;
    let scene_size = scene_view_size(&harness);
    // Known surface points: for each true keypoint, the centroid of the nearest
    // triangle within 3 cm that the view sees away from any edge, by an independent
    // render (keypoints themselves sit on mesh vertices, where a ray may slip between
    // triangles).
    let mesh = &opened.scene.reconstruction;
    let targets: Vec<(String, DVec3)> = truth.objects[0]
        .keypoints
        .iter()
        .filter_map(|k| {
            let keypoint = DVec3::from_array(k.position_m);
            mesh.triangles
                .iter()
                .map(|t| t.map(|i| mesh.positions_m[i as usize].as_dvec3()))
                .map(|[a, b, c]| (a + b + c) / 3.0)
                .filter(|centroid| (*centroid - keypoint).length() < 0.03)
                .filter(|centroid| visible_from(&camera, scene_size, &opened.scene, *centroid))
                .min_by(|a, b| {
                    (*a - keypoint)
                        .length()
                        .total_cmp(&(*b - keypoint).length())
                })
                .map(|centroid| (k.name.clone(), centroid))
        })
        .collect();
    assert!(targets.len() >= 4, "the view sees {} points", targets.len());
    for (name, point) in &targets {
        harness.get_by_label_contains(&format!(" {name}")).click();
        harness.run_steps(2);
        let pos = harness
            .state()
            .session
            .as_ref()
            .unwrap()
            .scene_view
            .screen_position(*point)
            .unwrap();
        click_at(&mut harness, pos);
    }
    let placed = annotation_of(&harness);
    for (name, point) in &targets {
        let k = placed.objects[0]
            .keypoints
            .iter()
            .find(|k| &k.name == name)
            .unwrap();
        let error_m = (DVec3::from_array(k.position_m) - *point).length();
        assert!(
            error_m < 1e-3,
            "{name}: {:.2} mm from the clicked point",
            error_m * 1e3
        );
    }
    let saved = read_annotation(&sequence.join("annotation.json")).unwrap();
    assert_eq!(saved.objects, placed.objects, "every edit is saved");

    // Undo removes the last keypoint, redo brings it back, both on disk.
    harness.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    harness.run_steps(2);
    let undone = read_annotation(&sequence.join("annotation.json")).unwrap();
    assert_eq!(undone.objects[0].keypoints.len(), targets.len() - 1);
    harness.key_press_modifiers(Modifiers::COMMAND, Key::Y);
    harness.run_steps(2);
    let redone = read_annotation(&sequence.join("annotation.json")).unwrap();
    assert_eq!(redone.objects, placed.objects);
    drop(harness);

    // Reloading shows the saved work.
    let mut again = crate::harness(&sequence, dir.path(), false);
    assert_eq!(annotation_of(&again).objects, placed.objects);
    again
        .get_by_label_contains(&format!("crate-1 (crate, {}/12 keypoints)", targets.len()))
        .click();
    again.run_steps(2);
}

/// Size in pixels of the 3D view.
fn scene_view_size(harness: &Harness<'static, KpaApp>) -> [u32; 2] {
    let view = &harness.state().session.as_ref().unwrap().scene_view;
    let rect = view.rect();
    [rect.width().round() as u32, rect.height().round() as u32]
}

#[test]
fn the_frame_view_shows_the_pipelines_labels_and_skip_is_one_click() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let opened = open_for_labelling(
        &sequence,
        None,
        &OpenOptions::default(),
        PipelineParams::default(),
    )
    .unwrap();
    let mut harness = harness(&sequence, dir.path(), false);
    harness.get_by_label("Frame view").click();
    for frame in [0usize, 1] {
        if frame > 0 {
            harness.key_press(Key::ArrowRight);
        }
        wait_until(&mut harness, |app| {
            app.session
                .as_ref()
                .and_then(|s| s.prepared.as_ref())
                .is_some_and(|p| p.frame == frame)
        });
        let pose = opened.sequence.frames[frame].world_from_camera.unwrap();
        let depth = opened.sequence.load_depth(frame).unwrap();
        let mut renderer = Renderer::new();
        let mut expected = label_frame(
            &opened.scene,
            &mut renderer,
            &pose,
            Some(&depth),
            RefineMethod::Icp,
        );
        kpa::pipeline::colour_image::move_to_colour_image(
            &opened.scene,
            &mut renderer,
            &mut expected,
            &pose,
            &opened.sequence.frames[frame].colour_from_depth_camera,
        );
        let counts = OverlayCounts::of(&expected);
        assert_eq!(
            counts.visible
                + counts.occluded_by_model
                + counts.occluded_by_normal
                + counts.occluded_by_unmodelled
                + counts.outside,
            12
        );
        harness.get_by_label_contains(&format!("frame {frame}: {}", counts.describe()));
    }

    harness.state_mut().widgets.skip_reason_text = "reconstruction torn".to_owned();
    harness.get_by_label("Skip this reconstruction").click();
    harness.run_steps(2);
    let saved = read_annotation(&sequence.join("annotation.json")).unwrap();
    assert!(saved.skip);
    assert_eq!(saved.skip_reason.as_deref(), Some("reconstruction torn"));
    harness
        .get_by_label("Skipped: use this reconstruction again")
        .click();
    harness.run_steps(2);
    assert!(
        !read_annotation(&sequence.join("annotation.json"))
            .unwrap()
            .skip
    );
}

#[test]
fn snapshots_of_the_3d_view_and_the_frame_view() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let mut harness = harness(&sequence, dir.path(), true);
    harness.state_mut().show_timings = false;
    harness.run_steps(3);
    harness.snapshot("scene_view");
    harness.get_by_label("Frame view").click();
    wait_until(&mut harness, |app| {
        app.session.as_ref().is_some_and(|s| s.prepared.is_some())
    });
    harness.snapshot("frame_view");
}

/// The 3D view's pixels (RGB) as the wgpu harness renders the window.
fn scene_view_pixels(harness: &mut Harness<'static, KpaApp>) -> Vec<[u8; 3]> {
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

#[test]
fn the_gpu_draws_meshes_and_surfel_maps_as_the_cpu_renderer_does() {
    // The two samples, and the real RealSense recording's TSDF mesh where ../shared has it
    // (opened in place: nothing is written without an edit).
    let dir = tempfile::tempdir().unwrap();
    let mut sequences = vec![
        ("crate", common::sample(dir.path(), "crate-mesh")),
        ("gas can", common::sample(dir.path(), "gas-can-surfels")),
    ];
    if let Some(tabletop) = common::shared_data("apc-tabletop-realsense") {
        sequences.push(("real tabletop", tabletop));
    }
    for (name, sequence) in sequences {
        let mut harness = harness(&sequence, dir.path(), true);
        harness.state_mut().show_timings = false;
        // Markers and frusta are drawn by egui over either; only the surface differs.
        harness.get_by_label("skeleton").click();
        harness.run_steps(3);
        let gpu = scene_view_pixels(&mut harness);
        let render_ms = |h: &Harness<'static, KpaApp>| {
            h.state()
                .session
                .as_ref()
                .unwrap()
                .scene_view
                .last_render_ms
        };
        assert!(render_ms(&harness) == 0.0, "the CPU renderer drew the view");
        harness.state_mut().view_drawing = kpa::gui::app::ViewDrawing::Cpu;
        harness.run_steps(3);
        assert!(
            render_ms(&harness) > 0.0,
            "the CPU renderer did not draw the view"
        );
        let cpu = scene_view_pixels(&mut harness);
        let background = kpa::geometry::shading::BACKGROUND_RGB;
        let drawn = gpu.iter().filter(|p| **p != background).count();
        let differing = gpu
            .iter()
            .zip(&cpu)
            .filter(|(g, c)| g.iter().zip(c.iter()).any(|(a, b)| a.abs_diff(*b) > 24))
            .count();
        let share = |n: usize| n as f64 / gpu.len() as f64;
        println!(
            "{name}: {:.1}% of the view drawn, {:.2}% differing by more than 24 levels",
            100.0 * share(drawn),
            100.0 * share(differing)
        );
        assert!(share(drawn) > 0.3, "{name}: the GPU drew {drawn} pixels");
        // Triangle and disc edges may fall on the other side of a pixel centre.
        assert!(
            share(differing) < 0.02,
            "{name}: {differing} of {} pixels differ",
            gpu.len()
        );
        if name == "gas can" {
            harness.state_mut().view_drawing = kpa::gui::app::ViewDrawing::Gpu;
            harness.get_by_label("skeleton").click();
            harness.run_steps(3);
            harness.snapshot("scene_view_surfels_gpu");
        }
    }
}

fn zoom_onto_object(harness: &mut Harness<'static, KpaApp>) {
    let (lo, hi) = annotation_of(harness).keypoint_bounds_m().unwrap();
    let view = &mut harness.state_mut().session.as_mut().unwrap().scene_view;
    view.camera = OrbitCamera::framing(lo, hi, view.camera.up);
    harness.run_steps(2);
}

fn screen_position(harness: &Harness<'static, KpaApp>, point: DVec3) -> Pos2 {
    harness
        .state()
        .session
        .as_ref()
        .unwrap()
        .scene_view
        .screen_position(point)
        .unwrap()
}

#[test]
fn a_selected_keypoint_dragged_along_the_surface_follows_the_cursor_in_one_undo_step() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let opened = open_for_labelling(
        &sequence,
        None,
        &OpenOptions::default(),
        PipelineParams::default(),
    )
    .unwrap();
    let mut harness = harness(&sequence, dir.path(), false);
    zoom_onto_object(&mut harness);
    let camera = harness.state().session.as_ref().unwrap().scene_view.camera;
    let size = scene_view_size(&harness);
    let before = annotation_of(&harness);
    // A keypoint the view sees, and a surface point (a triangle centroid) 1–3 cm away.
    let mesh = &opened.scene.reconstruction;
    let (index, start, target) = before.objects[0]
        .keypoints
        .iter()
        .enumerate()
        .find_map(|(i, k)| {
            let p = DVec3::from_array(k.position_m);
            let centroid = mesh
                .triangles
                .iter()
                .map(|t| t.map(|i| mesh.positions_m[i as usize].as_dvec3()))
                .map(|[a, b, c]| (a + b + c) / 3.0)
                .filter(|c| (0.01..0.03).contains(&(*c - p).length()))
                .find(|c| visible_from(&camera, size, &opened.scene, *c))?;
            Some((i, p, centroid))
        })
        .unwrap();

    // Select by clicking the marker, then drag it.
    let from = screen_position(&harness, start);
    click_at(&mut harness, from);
    assert_eq!(
        harness.state().session.as_ref().unwrap().selected,
        Some((0, index))
    );
    // Where the marker is now (selecting it may have reflowed the side panel).
    let from = screen_position(&harness, start);
    let to = screen_position(&harness, target);
    harness.event(Event::PointerButton {
        pos: from,
        button: PointerButton::Primary,
        pressed: true,
        modifiers: Modifiers::NONE,
    });
    harness.step();
    for step in 1..=10 {
        let t = step as f32 / 10.0;
        harness.event(Event::PointerMoved(from + (to - from) * t));
        harness.step();
    }
    harness.event(Event::PointerButton {
        pos: to,
        button: PointerButton::Primary,
        pressed: false,
        modifiers: Modifiers::NONE,
    });
    harness.run_steps(3);
    let moved = DVec3::from_array(annotation_of(&harness).objects[0].keypoints[index].position_m);
    assert!(
        (moved - target).length() < 1e-3,
        "{:.2} mm from the cursor's surface point",
        (moved - target).length() * 1e3
    );
    let saved = read_annotation(&sequence.join("annotation.json")).unwrap();
    assert_eq!(
        DVec3::from_array(saved.objects[0].keypoints[index].position_m),
        moved
    );
    // The camera did not orbit while the marker was dragged.
    assert_eq!(
        harness.state().session.as_ref().unwrap().scene_view.camera,
        camera
    );

    harness.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    harness.run_steps(2);
    assert_eq!(annotation_of(&harness), before);
}

/// Replaces the rename field's text with `name` and presses Enter.
fn rename_with_enter(harness: &mut Harness<'static, KpaApp>, name: &str) {
    harness.get_by_label("name").focus();
    harness.key_press_modifiers(Modifiers::COMMAND, Key::A);
    harness.get_by_label("name").type_text(name);
    harness.run_steps(1);
    harness.key_press(Key::Enter);
    harness.run_steps(2);
}

#[test]
fn the_rename_field_follows_the_selection_commits_on_enter_and_says_why_it_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let mut harness = harness(&sequence, dir.path(), false);
    let field_text =
        |harness: &Harness<'static, KpaApp>| harness.state().widgets.rename_text.clone();
    harness.get_by_label("[x] top_front_left").click();
    harness.run_steps(2);
    assert_eq!(field_text(&harness), "top_front_left");
    // Typing into it, then selecting another keypoint: the field shows that one's name.
    harness.get_by_label("name").focus();
    harness.get_by_label("name").type_text("_x");
    harness.run_steps(1);
    harness.get_by_label("[x] top_back_right").click();
    harness.run_steps(2);
    assert_eq!(field_text(&harness), "top_back_right");
    // A name another keypoint has is refused, in words.
    rename_with_enter(&mut harness, "top_front_left");
    harness.get_by_label_contains("is named top_front_left already: not renamed");
    assert_eq!(
        annotation_of(&harness).objects[0]
            .keypoints
            .iter()
            .filter(|k| k.name == "top_front_left")
            .count(),
        1
    );
    // Enter commits a free name.
    rename_with_enter(&mut harness, "lid_back_right");
    let names: Vec<String> = annotation_of(&harness).objects[0]
        .keypoints
        .iter()
        .map(|k| k.name.clone())
        .collect();
    assert!(
        names.contains(&"lid_back_right".to_owned())
            && !names.contains(&"top_back_right".to_owned()),
        "{names:?}"
    );
    assert!(harness.query_by_label_contains("not renamed").is_none());
}

#[test]
fn keypoints_are_renamed_and_deleted_from_the_list_and_new_classes_take_typed_names() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let mut harness = harness(&sequence, dir.path(), false);
    harness.get_by_label("[x] top_front_left").click();
    harness.run_steps(2);
    harness.get_by_label("name").focus();
    harness.key_press_modifiers(Modifiers::COMMAND, Key::A);
    harness.get_by_label("name").type_text("lid_corner");
    harness.run_steps(1);
    harness.get_by_label("Rename").click();
    harness.run_steps(2);
    let renamed = read_annotation(&sequence.join("annotation.json")).unwrap();
    assert!(
        renamed.objects[0]
            .keypoints
            .iter()
            .any(|k| k.name == "lid_corner")
    );
    assert!(
        renamed.objects[0]
            .keypoints
            .iter()
            .all(|k| k.name != "top_front_left")
    );
    harness.get_by_label("Delete").click();
    harness.run_steps(2);
    let deleted = read_annotation(&sequence.join("annotation.json")).unwrap();
    assert_eq!(deleted.objects[0].keypoints.len(), 11);
    harness.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    harness.run_steps(2);
    assert_eq!(
        read_annotation(&sequence.join("annotation.json"))
            .unwrap()
            .objects,
        renamed.objects
    );

    harness.get_by_label("New class").click();
    harness.run_steps(2);
    for (field, text) in [
        ("class name", "mug"),
        ("keypoints, comma separated", "rim_front, rim_back, handle"),
    ] {
        harness
            .get_by_role_and_label(egui::accesskit::Role::TextInput, field)
            .focus();
        harness.run_steps(1);
        harness
            .get_by_role_and_label(egui::accesskit::Role::TextInput, field)
            .type_text(text);
        harness.run_steps(1);
    }
    harness.get_by_label("Add object of new class").click();
    harness.run_steps(2);
    let annotation = read_annotation(&sequence.join("annotation.json")).unwrap();
    let mug = annotation
        .objects
        .iter()
        .find(|o| o.class == "mug")
        .unwrap();
    assert_eq!(mug.instance, "mug-1");
    assert_eq!(
        mug.extra["keypoint_names"],
        serde_json::json!(["rim_front", "rim_back", "handle"])
    );
    harness.get_by_label("[>] rim_front");
    harness.get_by_label("[ ] handle");
}

fn wait_for_export(harness: &mut Harness<'static, KpaApp>) -> String {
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

#[test]
fn export_runs_in_the_background_never_overwrites_and_cancel_leaves_the_old_labels() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let mut harness = harness(&sequence, dir.path(), false);
    harness.get_by_label("Export labels").click();
    harness.run_steps(2);
    assert!(harness.state().session.as_ref().unwrap().export.is_some());
    let message = wait_for_export(&mut harness);
    assert!(message.starts_with("labelled 50 of 50 frames"), "{message}");
    let summary = sequence.join("labels/summary.json");
    let first = std::fs::read(&summary).unwrap();

    harness.get_by_label("Export labels").click();
    harness.run_steps(2);
    let message = wait_for_export(&mut harness);
    assert!(
        message.contains("labels exist already")
            && message.contains("tick \"replace\"")
            && !message.contains("--force"),
        "{message}"
    );

    harness.get_by_label("replace").click();
    harness.get_by_label("Export labels").click();
    harness.run_steps(2);
    harness.get_by_label("Cancel export").click();
    let message = wait_for_export(&mut harness);
    assert!(message.contains("cancelled"), "{message}");
    assert_eq!(
        std::fs::read(&summary).unwrap(),
        first,
        "the old labels stay"
    );
    // A cancelled export replaced nothing, so "replace" stays ticked; one that replaced
    // the labels unticks it, and the next export refuses again.
    assert!(harness.state().widgets.export_force);
    harness.get_by_label("Export labels").click();
    harness.run_steps(2);
    let message = wait_for_export(&mut harness);
    assert!(message.starts_with("labelled 50 of 50 frames"), "{message}");
    assert!(!harness.state().widgets.export_force);
    harness.get_by_label("Export labels").click();
    harness.run_steps(2);
    let message = wait_for_export(&mut harness);
    assert!(message.contains("labels exist already"), "{message}");
}

#[test]
fn the_export_writes_into_the_folder_typed_or_browsed_for() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let mut harness = harness(&sequence, dir.path(), false);
    let out = dir.path().join("all-labels");
    harness
        .get_by_role_and_label(egui::accesskit::Role::TextInput, "labels to")
        .focus();
    harness.run_steps(1);
    harness
        .get_by_role_and_label(egui::accesskit::Role::TextInput, "labels to")
        .type_text(&out.display().to_string());
    harness.run_steps(1);
    // Browse has no dialog here: it says so under the field and keeps what was typed.
    harness.get_by_label("Browse...").click();
    harness.run_steps(2);
    assert!(harness.query_by_label_contains("No file dialog").is_some());
    assert_eq!(
        harness.state().widgets.export_out_text,
        out.display().to_string()
    );
    harness.get_by_label("Export labels").click();
    harness.run_steps(2);
    let message = wait_for_export(&mut harness);
    assert!(message.starts_with("labelled 50 of 50 frames"), "{message}");
    assert!(message.contains("all-labels"), "{message}");
    assert!(out.join("crate-mesh/summary.json").is_file());
    assert!(out.join("crate-mesh/coco.json").is_file());
    assert!(
        !sequence.join("labels").exists(),
        "nothing in <sequence>/labels"
    );
}

#[test]
fn the_review_panel_opens_the_worst_frame_with_the_reference_keypoints() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let mut harness = harness(&sequence, dir.path(), true);
    harness.state_mut().show_timings = false;
    harness.get_by_label("Review").click();
    harness.run_steps(2);
    harness.get_by_label("Run review").click();
    wait_until(&mut harness, |app| {
        app.session
            .as_ref()
            .is_some_and(|s| s.review_result.is_some())
    });
    let review = harness
        .state()
        .session
        .as_ref()
        .unwrap()
        .review_result
        .clone()
        .unwrap();
    let expected = kpa::review::review(
        &sequence,
        &sequence.join("synthetic/manual_labels.coco.json"),
        PipelineParams::default(),
    )
    .unwrap();
    assert_eq!(*review, expected);
    // In a short window the table's rows scroll; its header stays in place above them.
    harness.set_size(egui::vec2(WINDOW[0], 560.0));
    harness.run_steps(3);
    let header_before = harness.get_by_label("visibility agreement").rect();
    let first_row_before = harness.get_all_by_label("visible").next().unwrap().rect();
    harness
        .get_all_by_label("visible")
        .next()
        .unwrap()
        .scroll_down();
    harness.run_steps(3);
    let first_row_after = harness.get_all_by_label("visible").next().unwrap().rect();
    assert!(
        first_row_after.top() < first_row_before.top() - 50.0,
        "the rows scrolled: {first_row_before:?} -> {first_row_after:?}"
    );
    assert_eq!(
        harness.get_by_label("visibility agreement").rect(),
        header_before
    );
    harness.set_size(egui::vec2(WINDOW[0], WINDOW[1]));
    harness.run_steps(3);
    let worst = &review.worst_frames[0];
    harness
        .get_by_label(&format!(
            "frame {}: {:.1} px mean",
            worst.frame, worst.mean_distance_px
        ))
        .click();
    wait_until(&mut harness, |app| {
        app.session
            .as_ref()
            .and_then(|s| s.prepared.as_ref())
            .is_some_and(|p| p.frame == worst.frame)
    });
    let app = harness.state();
    assert_eq!(app.tab, kpa::gui::command::Tab::Frame);
    let session = app.session.as_ref().unwrap();
    assert_eq!(
        session.reference_overlay,
        Some((worst.frame, kpa::gui::review_tab::named_reference(worst)))
    );
    // Each cross is named after its keypoint.
    let named = kpa::gui::review_tab::named_reference(worst);
    let schema = app.library.get("crate").unwrap();
    assert!(!named.is_empty());
    assert!(
        named
            .iter()
            .all(|(name, _)| schema.keypoints.contains(name)),
        "{named:?}"
    );
    harness.snapshot("frame_view_with_reference");
}

/// A folder dropped on the window.
#[derive(Debug)]
struct DroppedFolder(PathBuf);

impl egui::DroppedFile for DroppedFolder {
    fn path(&self) -> &Path {
        &self.0
    }

    fn bytes(&self) -> Result<Vec<u8>, String> {
        Err("a folder".to_owned())
    }
}

#[test]
fn a_folder_that_is_no_sequence_is_explained_in_words_and_the_open_one_stays() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let mut harness = harness(&sequence, dir.path(), false);
    let broken = dir.path().join("not-a-sequence");
    std::fs::create_dir_all(&broken).unwrap();
    std::fs::write(broken.join("notes.txt"), "no images here").unwrap();
    harness
        .input_mut()
        .dropped_files
        .push(std::sync::Arc::new(DroppedFolder(broken.clone())));
    harness.run_steps(2);
    let app = harness.state();
    let error = app.open_error.clone().unwrap();
    assert!(error.contains("not-a-sequence"), "{error}");
    assert_eq!(
        app.session.as_ref().unwrap().root,
        sequence,
        "the open sequence stays"
    );
    harness.get_by_label(&error);

    // Dropping a sequence folder opens it and remembers it.
    let other = dir.path().join("second");
    std::fs::rename(&sequence, &other).unwrap();
    harness
        .input_mut()
        .dropped_files
        .push(std::sync::Arc::new(DroppedFolder(other.clone())));
    harness.run_steps(2);
    assert_eq!(harness.state().session.as_ref().unwrap().root, other);
    assert_eq!(
        harness.state().recent.paths[0],
        std::path::absolute(&other).unwrap()
    );
}

#[test]
fn a_shift_click_near_a_corner_places_the_keypoint_on_the_corner_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let truth = read_annotation(&sequence.join("annotation.json")).unwrap();
    std::fs::remove_file(sequence.join("annotation.json")).unwrap();
    let opened = open_for_labelling(
        &sample(),
        None,
        &OpenOptions::default(),
        PipelineParams::default(),
    )
    .unwrap();
    let mut harness = harness(&sequence, dir.path(), false);
    add_crate(&mut harness);
    wait_until(&mut harness, KpaApp::picker_ready);
    frame_keypoints(&mut harness, &truth);
    let camera = harness.state().session.as_ref().unwrap().scene_view.camera;
    let size = scene_view_size(&harness);
    let mesh = &opened.scene.reconstruction;
    // A visible point of the surface 5–15 mm from each box corner (not the corner).
    let mut placed_near = Vec::new();
    for k in truth.objects[0]
        .keypoints
        .iter()
        .filter(|k| k.name.starts_with("top_") || k.name.starts_with("bottom_"))
    {
        let corner = DVec3::from_array(k.position_m);
        let near = mesh
            .triangles
            .iter()
            .map(|t| t.map(|i| mesh.positions_m[i as usize].as_dvec3()))
            .flat_map(|[a, b, c]| {
                [0.2, 0.5, 0.8].map(|w| corner + (a + b + c - 3.0 * corner) / 3.0 * w)
            })
            .filter(|p| (0.005..0.015).contains(&(*p - corner).length()))
            .find(|p| visible_from(&camera, size, &opened.scene, *p));
        if let Some(point) = near {
            placed_near.push((k.name.clone(), corner, point));
        }
        if placed_near.len() == 3 {
            break;
        }
    }
    assert!(!placed_near.is_empty(), "no corner is seen");
    for (name, _, point) in &placed_near {
        harness.get_by_label_contains(&format!(" {name}")).click();
        harness.run_steps(2);
        let pos = harness
            .state()
            .session
            .as_ref()
            .unwrap()
            .scene_view
            .screen_position(*point)
            .unwrap();
        harness.event(Event::ModifiersChanged(Modifiers::SHIFT));
        click_at(&mut harness, pos);
        harness.event(Event::ModifiersChanged(Modifiers::NONE));
        harness.run_steps(2);
        harness.get_by_label_contains("snapped to the corner");
    }
    let placed = annotation_of(&harness);
    for (name, corner, _) in &placed_near {
        let k = placed.objects[0]
            .keypoints
            .iter()
            .find(|k| &k.name == name)
            .unwrap();
        let error_m = (DVec3::from_array(k.position_m) - *corner).length();
        assert!(
            error_m < 1e-3,
            "{name}: {:.2} mm from the corner",
            1e3 * error_m
        );
        // At a corner the window saves no one-face normal.
        assert_eq!(k.normal, None, "{name}");
    }
}

#[test]
fn a_sequence_without_a_reconstruction_is_reconstructed_from_the_window_and_opens() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    std::fs::remove_file(sequence.join("mesh.ply")).unwrap();
    let (opened, settings) = (sequence.clone(), dir.path().to_owned());
    let mut harness = Harness::builder()
        .with_size(WINDOW)
        .with_max_steps(1000)
        .build_eframe(move |cc| KpaApp::new(&cc.egui_ctx, Some(&opened), Some(&settings)));
    harness.run_steps(2);
    assert!(harness.state().session.is_none());
    assert_eq!(
        harness.state().reconstruct_offer.as_deref(),
        Some(sequence.as_path())
    );
    // Cancelled, it writes nothing and offers the run again.
    harness.get_by_label("Reconstruct").click();
    harness.run_steps(2);
    assert!(harness.state().reconstruct_job.is_some());
    harness.get_by_label("Cancel reconstruction").click();
    wait_until(&mut harness, |app| app.reconstruct_job.is_none());
    let error = harness.state().open_error.clone().unwrap();
    assert!(error.contains("cancelled"), "{error}");
    assert!(!sequence.join("reconstruction.ply").exists());

    harness.get_by_label("Reconstruct").click();
    wait_until(&mut harness, |app| app.session.is_some());
    assert!(sequence.join("reconstruction.ply").is_file());
    let app = harness.state();
    assert!(app.open_error.is_none(), "{:?}", app.open_error);
    let message = app.reconstruct_message.clone().unwrap();
    assert!(message.contains("50 frames fused"), "{message}");
    harness.get_by_label(&message);
}

/// Writes a `kpa synth` sequence of `class` from `seed` into `dir/name`.
fn synth_into(dir: &Path, name: &str, class: &str, seed: u64, random_world_frame: bool) -> PathBuf {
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
fn type_into(harness: &mut Harness<'static, KpaApp>, label: &str, text: &str) {
    harness.get_by_label(label).click();
    harness.run_steps(2);
    harness.key_press_modifiers(Modifiers::COMMAND, Key::A);
    harness.get_by_label(label).type_text(text);
    harness.run_steps(2);
}

/// Opens the transfer section, types `source`, starts the search and waits for it.
fn find_object_from(harness: &mut Harness<'static, KpaApp>, source: &Path) {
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

#[test]
fn keypoints_from_another_recording_are_brought_in_when_trusted_and_offered_when_not() {
    let dir = tempfile::tempdir().unwrap();
    // The same gas can in another scene, its world moved; its own annotation set aside.
    let source = synth_into(dir.path(), "can-a", "gas_can", 3, false);
    let here = synth_into(dir.path(), "can-b", "gas_can", 1003, true);
    std::fs::rename(here.join("annotation.json"), here.join("truth.json")).unwrap();
    let truth = read_annotation(&here.join("truth.json")).unwrap();
    let mut harness = harness(&here, dir.path(), false);
    assert!(annotation_of(&harness).objects.is_empty());
    find_object_from(&mut harness, &source);
    // Trusted: in the annotation at once, where the true keypoints are, one undo step.
    let brought = annotation_of(&harness);
    assert_eq!(
        brought.objects.len(),
        1,
        "{:?}",
        harness.state().session.as_ref().unwrap().transfer_message
    );
    for (k, t) in brought.objects[0]
        .keypoints
        .iter()
        .zip(&truth.objects[0].keypoints)
    {
        let error = DVec3::from_array(k.position_m).distance(DVec3::from_array(t.position_m));
        assert!(error < 0.003, "{}: {error} m", k.name);
    }
    harness.get_by_label_contains("placement 1 of");
    // The other recording's surface is drawn where the placement puts it: on this one's.
    frame_keypoints(&mut harness, &truth);
    harness.run_steps(2);
    let drawn = harness
        .state()
        .session
        .as_ref()
        .unwrap()
        .scene_view
        .surface_points_drawn;
    assert!(drawn > 100, "{drawn} surface points drawn");
    {
        let session = harness.state().session.as_ref().unwrap();
        let offer = session.transfer_offer.as_ref().unwrap();
        let placement = &offer.transfer.placements[0];
        let here = &session.scene.reconstruction;
        let surface =
            parry3d::shape::TriMesh::new(here.positions_m.clone(), here.triangles.clone()).unwrap();
        let mut distances: Vec<f64> = offer
            .transfer
            .object_surface_m
            .iter()
            .step_by(20)
            .map(|p| {
                use parry3d::query::PointQuery as _;
                let q = placement.scene_from_object.transform_point3(*p).as_vec3();
                f64::from((surface.project_local_point(q, false).point - q).length())
            })
            .collect();
        distances.sort_by(f64::total_cmp);
        let median = distances[distances.len() / 2];
        assert!(
            median < 0.003,
            "the shown surface lies {median} m from this one"
        );
    }
    harness.get_by_label("show its surface from there").click();
    harness.run_steps(2);
    assert_eq!(
        harness
            .state()
            .session
            .as_ref()
            .unwrap()
            .scene_view
            .surface_points_drawn,
        0
    );
    harness.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    harness.run_steps(2);
    assert!(annotation_of(&harness).objects.is_empty());
}

#[test]
fn a_symmetric_object_from_another_recording_waits_for_a_placement_to_be_chosen() {
    let dir = tempfile::tempdir().unwrap();

    // A symmetric crate: nothing is put in until a placement is chosen, and choosing
    // another replaces it.
    let source = synth_into(dir.path(), "crate-a", "crate", 1, false);
    let here = synth_into(dir.path(), "crate-b", "crate", 1001, true);
    std::fs::remove_file(here.join("annotation.json")).unwrap();
    let mut harness = harness(&here, dir.path(), false);
    find_object_from(&mut harness, &source);
    harness.get_by_label_contains("not trusted");
    harness.get_by_label_contains("symmetric");
    assert!(annotation_of(&harness).objects.is_empty());
    harness.get_by_label("Use 2").click();
    harness.run_steps(3);
    let second = annotation_of(&harness);
    assert_eq!(second.objects.len(), 1);
    assert_eq!(second.objects[0].extra["transfer"]["placement"], 2);
    harness.get_by_label("Use 1").click();
    harness.run_steps(3);
    let first = annotation_of(&harness);
    assert_eq!(first.objects.len(), 1);
    assert_ne!(first.objects[0].keypoints, second.objects[0].keypoints);
    let record = &first.objects[0].extra["transfer"];
    assert_eq!(record["confident"], serde_json::Value::Bool(false));
}

/// Clicks at `point`'s place in this recording's view (`here`) or the other recording's
/// view of the placement by hand; keeps the click when it landed within 1.5 cm of
/// `point`, else takes it back. Whether it was kept.
fn click_fix_point(harness: &mut Harness<'static, KpaApp>, here: bool, point: DVec3) -> bool {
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

#[test]
fn a_placement_the_search_leaves_unsure_is_fixed_by_three_points_clicked_on_both_surfaces() {
    let dir = tempfile::tempdir().unwrap();
    // A symmetric crate: the search offers its turned twins.
    let source = synth_into(dir.path(), "crate-a", "crate", 1, false);
    let here = synth_into(dir.path(), "crate-b", "crate", 1001, true);
    std::fs::rename(here.join("annotation.json"), here.join("truth.json")).unwrap();
    let truth = read_annotation(&here.join("truth.json")).unwrap();
    let source_truth = read_annotation(&source.join("annotation.json")).unwrap();
    let mut harness = harness(&here, dir.path(), false);
    find_object_from(&mut harness, &source);
    harness.get_by_label_contains("not trusted");
    harness
        .get_by_label("Place it by three points...")
        .scroll_to_me();
    harness.get_by_label("Place it by three points...").click();
    harness.run_steps(3);
    harness.get_by_label_contains("The other recording: crate-a");
    assert!(
        harness
            .get_by_label("Align by these points")
            .accesskit_node()
            .is_disabled()
    );
    // Each pair: a corner where this view shows it, then the same corner where the other
    // view does; corners hidden in either view are passed over.
    let mut pairs = 0;
    for (mine, theirs) in truth.objects[0]
        .keypoints
        .iter()
        .zip(&source_truth.objects[0].keypoints)
    {
        if pairs == 3 {
            break;
        }
        let (mine, theirs) = (
            DVec3::from_array(mine.position_m),
            DVec3::from_array(theirs.position_m),
        );
        if !click_fix_point(&mut harness, true, mine) {
            continue;
        }
        if click_fix_point(&mut harness, false, theirs) {
            pairs += 1;
        } else {
            harness.get_by_label("Undo point").click();
            harness.run_steps(2);
        }
    }
    assert_eq!(pairs, 3, "three corners seen in both views");
    harness.get_by_label("Align by these points").click();
    harness.run_steps(3);
    let message = harness
        .state()
        .session
        .as_ref()
        .unwrap()
        .transfer_message
        .clone()
        .unwrap_or_default();
    assert!(message.contains("from your 3 point pairs"), "{message}");
    assert!(
        harness
            .state()
            .session
            .as_ref()
            .unwrap()
            .point_fix
            .is_none()
    );
    harness.get_by_label_contains("(your points)");
    let placed = annotation_of(&harness);
    assert_eq!(placed.objects.len(), 1, "{message}");
    for (k, t) in placed.objects[0]
        .keypoints
        .iter()
        .zip(&truth.objects[0].keypoints)
    {
        let error = DVec3::from_array(k.position_m).distance(DVec3::from_array(t.position_m));
        assert!(error < 0.005, "{}: {error} m ({message})", k.name);
    }
    let record = &placed.objects[0].extra["transfer"];
    assert_eq!(record["point_pairs"], 3);
    assert_eq!(record["confident"], serde_json::Value::Bool(false));
    // One undo step takes it back.
    harness.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    harness.run_steps(2);
    assert!(annotation_of(&harness).objects.is_empty());
}

/// The world point that pixel `pixel` of frame `frame` sees on the reconstruction, by the
/// z-buffer renderer at the frame's pose and intrinsics.
fn seen_by_frame(harness: &Harness<'static, KpaApp>, frame: usize, pixel: [u32; 2]) -> DVec3 {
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

fn assert_view_is_frame_camera(harness: &Harness<'static, KpaApp>, frame: usize) {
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

#[test]
fn the_3d_view_starts_at_the_first_camera_and_views_from_the_frame_camera_in_a_tilted_world() {
    let dir = tempfile::tempdir().unwrap();
    // A world frame that is not z-up (as a SLAM system's first camera frame is not), and no
    // annotation yet: the view must start from the first frame's own viewpoint.
    let sequence = synth_into(dir.path(), "tilted", "gas_can", 5, true);
    std::fs::remove_file(sequence.join("annotation.json")).unwrap();
    let mut harness = harness(&sequence, &dir.path().join("settings.json"), false);
    harness.run_steps(3);
    assert_view_is_frame_camera(&harness, 0);

    // Another frame, then "View from frame camera".
    for _ in 0..3 {
        harness.key_press(Key::ArrowRight);
        harness.run_steps(2);
    }
    let frame = harness.state().session.as_ref().unwrap().frame;
    assert_eq!(frame, 3);
    harness.get_by_label("View from frame camera").click();
    harness.run_steps(3);
    assert_view_is_frame_camera(&harness, 3);

    // Look up, away from the scene, and click where the view shows nothing: it says so
    // and places nothing.
    {
        let session = harness.state_mut().session.as_mut().unwrap();
        let pose = session.sequence.frames[3].world_from_camera.unwrap();
        let looking_up = pose * glam::DAffine3::from_rotation_x(1.3);
        session.scene_view.view_from(&looking_up, 1.0);
    }
    harness.run_steps(3);
    let session = harness.state().session.as_ref().unwrap();
    let size = scene_view_size(&harness);
    let camera = session.scene_view.camera;
    let k = OrbitCamera::intrinsics(size[0], size[1]);
    let render = Renderer::new().render(
        &session.scene.reconstruction,
        &k,
        &camera.world_from_camera().inverse(),
        PixelWindow::full(&k),
        RenderOutputs::default(),
    );
    let empty = (0..size[1])
        .step_by(10)
        .flat_map(|v| (0..size[0]).step_by(10).map(move |u| (u, v)))
        .find(|&(u, v)| render.depth_at(u, v).is_none())
        .expect("some of the view shows no surface");
    let at = session.scene_view.rect().min + egui::vec2(empty.0 as f32 + 0.5, empty.1 as f32 + 0.5);
    let keypoints_before: usize = annotation_of(&harness)
        .objects
        .iter()
        .map(|o| o.keypoints.len())
        .sum();
    click_at(&mut harness, at);
    harness.get_by_label(kpa::gui::app::MISSED_CLICK);
    let keypoints_after: usize = annotation_of(&harness)
        .objects
        .iter()
        .map(|o| o.keypoints.len())
        .sum();
    assert_eq!(keypoints_after, keypoints_before);
}

#[test]
fn without_a_file_dialog_the_window_says_so_and_opens_a_typed_path_with_completion() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let settings = dir.path().join("settings");
    std::fs::create_dir(&settings).unwrap();
    // The recent list names a folder that has been deleted since.
    let gone = dir.path().join("gone-sequence");
    std::fs::write(
        settings.join("recent.json"),
        serde_json::to_string(&[&gone]).unwrap(),
    )
    .unwrap();
    let mut harness = Harness::builder()
        .with_size(WINDOW)
        .with_max_steps(1000)
        .build_eframe(move |cc| KpaApp::new(&cc.egui_ctx, None, Some(&settings)));
    harness.state_mut().native_dialogs = false;
    harness.run_steps(2);
    assert!(
        harness
            .query_by_label(&gone.display().to_string())
            .is_none()
    );

    // Ctrl+O finds no dialog: the prompt says so and takes a typed path.
    harness.key_press_modifiers(Modifiers::COMMAND, Key::O);
    harness.run_steps(3);
    harness.get_by_label(kpa::gui::dialogs::NO_DIALOG);
    let root = format!("{}/", dir.path().display());
    type_into(&mut harness, "folder", &format!("{root}cra"));
    // Tab completes as far as the folders agree (one here), the cursor at the end.
    harness.key_press(Key::Tab);
    harness.run_steps(2);
    assert_eq!(
        harness.state().open_prompt.as_ref().unwrap().text,
        format!("{root}crate-mesh/")
    );
    // A completion is listed for what is typed and fills the field when clicked.
    type_into(&mut harness, "folder", &format!("{root}crate-mesh/synth"));
    harness
        .get_by_label(&format!("{root}crate-mesh/synthetic/"))
        .click();
    harness.run_steps(2);
    assert_eq!(
        harness.state().open_prompt.as_ref().unwrap().text,
        format!("{root}crate-mesh/synthetic/")
    );
    // A path that is no folder is refused in words; the right one opens.
    type_into(
        &mut harness,
        "folder",
        &format!("{root}crate-mesh/nothing-here"),
    );
    harness.get_by_label("Open").click();
    harness.run_steps(2);
    harness.get_by_label_contains("is not a folder");
    type_into(&mut harness, "folder", &format!("{root}crate-mesh"));
    harness.get_by_label("Open").click();
    harness.run_steps(3);
    let app = harness.state();
    assert!(app.open_prompt.is_none());
    assert_eq!(app.session.as_ref().unwrap().root, sequence);

    // A Browse button without a dialog says so under its field.
    harness
        .get_by_label("Bring keypoints from another recording")
        .click();
    harness.run_steps(2);
    // The section's Browse comes before the export's.
    harness
        .get_all_by_label("Browse...")
        .next()
        .unwrap()
        .click();
    harness.run_steps(2);
    harness.get_by_label(kpa::gui::dialogs::NO_DIALOG);
}

#[test]
fn a_class_typed_in_one_sequence_is_saved_and_offered_in_the_next() {
    let dir = tempfile::tempdir().unwrap();
    let first = copy_sample(dir.path());
    let second = synth_into(dir.path(), "second", "gas_can", 2, false);
    let settings = dir.path().join("settings");
    let mut window = harness(&first, &settings, false);
    window.get_by_label("New class").click();
    window.run_steps(2);
    type_into(&mut window, "class name", "mug");
    type_into(
        &mut window,
        "keypoints, comma separated",
        "rim_front, handle_top, base",
    );
    window.get_by_label("Add object of new class").click();
    window.run_steps(3);
    window
        .get_by_label("Save class \"mug\" for other sequences")
        .click();
    window.run_steps(3);
    let saved = settings.join("classes/mug.toml");
    window.get_by_label_contains("offered in every sequence");
    let schema = kpa::io::class_schema::parse_class_schema(
        &saved,
        &std::fs::read_to_string(&saved).unwrap(),
    )
    .unwrap();
    assert_eq!(schema.keypoints, ["rim_front", "handle_top", "base"]);
    // Saved once; the button is gone since the class is now known.
    assert!(
        window
            .query_by_label("Save class \"mug\" for other sequences")
            .is_none()
    );

    // A new window on another sequence offers it, with its keypoints.
    drop(window);
    let mut window = harness(&second, &settings, false);
    window.get_by_label("class").click();
    window.run_steps(3);
    window.get_by_label("mug").click();
    window.run_steps(3);
    window.get_by_label("Add object").click();
    window.run_steps(3);
    let annotation = annotation_of(&window);
    let mug = annotation
        .objects
        .iter()
        .find(|o| o.class == "mug")
        .unwrap();
    let library = &window.state().library;
    assert_eq!(
        kpa::model::keypoint_list::KeypointList::of(mug, library.get("mug")).names,
        ["rim_front", "handle_top", "base"]
    );
    // The 3D view asks for its first keypoint.
    window.get_by_label_contains("place “rim_front”");
    // The window's export lists the saved class's keypoints in its order (after a
    // warning that none is placed yet).
    window.get_by_label("Export labels").click();
    window.run_steps(2);
    window
        .get_by_label_contains("lacks rim_front, handle_top, base")
        .scroll_to_me();
    window.run_steps(2);
    window.get_by_label("Export anyway").click();
    window.run_steps(2);
    let message = wait_for_export(&mut window);
    let coco: serde_json::Value = serde_json::from_slice(
        &std::fs::read(second.join("labels/coco.json"))
            .unwrap_or_else(|e| panic!("{message}: {e}")),
    )
    .unwrap();
    let category = coco["categories"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == "mug")
        .unwrap_or_else(|| panic!("{coco}"));
    assert_eq!(
        category["keypoints"],
        serde_json::json!(["rim_front", "handle_top", "base"])
    );
}

#[test]
fn the_class_sketch_names_the_next_keypoint_and_the_skeleton_can_be_hidden() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let mut harness = harness(&sequence, &dir.path().join("settings"), false);
    add_crate(&mut harness);
    // The new crate's first keypoint is next, and the sketch says which it is.
    harness.get_by_label("sketch of crate: next is “bottom_front_left”");
    // Picking another keypoint in the list moves the highlight to it.
    harness.get_by_label("[ ] top_back_right").click();
    harness.run_steps(3);
    harness.get_by_label("sketch of crate: next is “top_back_right”");
    assert!(
        harness
            .query_by_label("sketch of crate: next is “bottom_front_left”")
            .is_none()
    );

    // Skeleton and names are on by default in both views, and one box turns them off.
    assert!(harness.state().session.as_ref().unwrap().show_skeleton);
    harness.get_by_label("skeleton").click();
    harness.run_steps(2);
    assert!(!harness.state().session.as_ref().unwrap().show_skeleton);
    harness.key_press(Key::F2);
    harness.run_steps(2);
    harness.get_by_label("skeleton").click();
    harness.run_steps(2);
    assert!(harness.state().session.as_ref().unwrap().show_skeleton);
}

#[test]
fn frames_jump_by_ten_and_are_named_by_their_file() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let mut harness = harness(&sequence, &dir.path().join("settings"), false);
    harness.key_press(Key::F2);
    harness.run_steps(2);
    let frame = |h: &Harness<'static, KpaApp>| h.state().session.as_ref().unwrap().frame;
    harness.key_press(Key::PageDown);
    harness.run_steps(2);
    assert_eq!(frame(&harness), 10);
    harness.key_press_modifiers(Modifiers::SHIFT, Key::ArrowRight);
    harness.run_steps(2);
    assert_eq!(frame(&harness), 20);
    harness.key_press_modifiers(Modifiers::SHIFT, Key::ArrowLeft);
    harness.key_press(Key::ArrowLeft);
    harness.run_steps(2);
    assert_eq!(frame(&harness), 9);
    for _ in 0..3 {
        harness.key_press(Key::PageUp);
    }
    harness.run_steps(2);
    assert_eq!(frame(&harness), 0);
    wait_until(&mut harness, |app| {
        app.session
            .as_ref()
            .and_then(|s| s.prepared.as_ref())
            .is_some_and(|p| p.frame == 0)
    });
    let session = harness.state().session.as_ref().unwrap();
    let Some(kpa::io::sequence::ImageSource::File(rgb)) = &session.sequence.frames[0].rgb else {
        panic!("the sample's frames are files");
    };
    let name = rgb.file_name().unwrap().to_string_lossy().into_owned();
    harness.get_by_label(&name);
}

/// The words the project list shows for the sequence in folder `name`.
fn project_words(harness: &Harness<'static, KpaApp>, name: &str) -> String {
    let project = harness.state().project.as_ref().unwrap();
    let i = project
        .project
        .sequences
        .iter()
        .position(|s| s.file_name().unwrap() == name)
        .unwrap();
    project.statuses[i].words()
}

fn open_sequence_name(harness: &Harness<'static, KpaApp>) -> String {
    let session = harness.state().session.as_ref().unwrap();
    session
        .root
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned()
}

#[test]
fn a_folder_of_sequences_opens_as_a_project_with_states_next_unfinished_and_export_all() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("project");
    let settings = dir.path().join("settings");
    // a: complete; b: not started; c: skipped; d: 4 of its 12 keypoints missing.
    copy_sample_as(&root, "a");
    let b = copy_sample_as(&root, "b");
    std::fs::remove_file(b.join("annotation.json")).unwrap();
    let c = copy_sample_as(&root, "c");
    let mut skipped = read_annotation(&c.join("annotation.json")).unwrap();
    skipped.skip = true;
    skipped.skip_reason = Some("motion blur".into());
    kpa::io::annotation::write_annotation(&c.join("annotation.json"), &skipped).unwrap();
    let d = copy_sample_as(&root, "d");
    let mut partial = read_annotation(&d.join("annotation.json")).unwrap();
    partial.objects[0].keypoints.truncate(8);
    kpa::io::annotation::write_annotation(&d.join("annotation.json"), &partial).unwrap();

    let mut harness = harness(&root, &settings, false);
    assert_eq!(project_words(&harness, "a"), "12 keypoints placed");
    assert_eq!(project_words(&harness, "b"), "not started");
    assert_eq!(project_words(&harness, "c"), "skipped: motion blur");
    assert_eq!(
        project_words(&harness, "d"),
        "in progress, 8 of 12 keypoints"
    );
    harness.get_by_label("in progress, 8 of 12 keypoints");
    // The project opens at its first unfinished sequence.
    assert_eq!(open_sequence_name(&harness), "b");

    // An object added here shows in the list at once.
    add_crate(&mut harness);
    assert_eq!(
        project_words(&harness, "b"),
        "in progress, 0 of 12 keypoints"
    );

    harness.get_by_label("Next unfinished >").click();
    wait_until(&mut harness, KpaApp::picker_ready);
    assert_eq!(open_sequence_name(&harness), "d");
    harness.get_by_label("Next unfinished >").click();
    wait_until(&mut harness, KpaApp::picker_ready);
    assert_eq!(
        open_sequence_name(&harness),
        "b",
        "wraps around, past a and c"
    );
    harness.get_by_label("< Previous unfinished").click();
    wait_until(&mut harness, KpaApp::picker_ready);
    assert_eq!(open_sequence_name(&harness), "d");

    // Exporting an object with keypoints missing asks first.
    harness.get_by_label("Export labels").click();
    harness.run_steps(3);
    let warning = harness
        .state()
        .session
        .as_ref()
        .unwrap()
        .export_warning
        .clone()
        .unwrap();
    assert!(warning.contains("lacks"), "{warning}");
    assert!(harness.state().session.as_ref().unwrap().export.is_none());
    // The side panel scrolls, as a user would, to the answer.
    harness.get_by_label("Place them first").scroll_to_me();
    harness.run_steps(3);
    harness.get_by_label("Place them first").click();
    harness.run_steps(3);
    assert!(
        harness
            .state()
            .session
            .as_ref()
            .unwrap()
            .export_warning
            .is_none()
    );
    assert!(!d.join("labels").exists());

    // Export all labels the complete sequence only, after saying what it will do.
    harness.get_by_label("Export all (1)...").click();
    harness.run_steps(3);
    harness.get_by_label(
        "Export 1 complete sequences; 2 with keypoints missing are left out (finish or skip them)",
    );
    harness.get_by_label("Export these").click();
    harness.run_steps(3);
    let start = Instant::now();
    while harness.state().project.as_ref().unwrap().export.is_some() {
        assert!(start.elapsed() < Duration::from_mins(3), "timed out");
        harness.step();
        std::thread::sleep(Duration::from_millis(20));
    }
    harness.run_steps(3);
    let message = harness
        .state()
        .project
        .as_ref()
        .unwrap()
        .message
        .clone()
        .unwrap();
    assert_eq!(message, "exported 1 of 1 sequences");
    assert!(root.join("a/labels/summary.json").is_file());
    assert!(!root.join("c/labels").exists() && !root.join("d/labels").exists());
    assert_eq!(
        project_words(&harness, "a"),
        "12 keypoints placed, exported"
    );

    // Remembered: a new window without a sequence goes on at d, and sees a's labels as
    // older than an annotation edited since.
    drop(harness);
    std::thread::sleep(Duration::from_millis(20));
    let annotation = read_annotation(&root.join("a/annotation.json")).unwrap();
    kpa::io::annotation::write_annotation(&root.join("a/annotation.json"), &annotation).unwrap();
    let settings_again = settings.clone();
    let mut again = Harness::builder()
        .with_size(WINDOW)
        .with_max_steps(1000)
        .build_eframe(move |cc| {
            let mut app = KpaApp::new(&cc.egui_ctx, None, Some(&settings_again));
            app.restore_project(&cc.egui_ctx);
            app
        });
    wait_until(&mut again, KpaApp::picker_ready);
    assert_eq!(open_sequence_name(&again), "d");
    assert_eq!(
        project_words(&again, "a"),
        "12 keypoints placed, labels older than the annotation"
    );
    again.get_by_label("Export all (1)...").click();
    again.run_steps(3);
    again.get_by_label(
        "Export 1 complete sequences, replacing the labels of 1 that are older than their annotation; 2 with keypoints missing are left out (finish or skip them)",
    );
}

/// Hovers `label` until its hint `hint` shows; returns the widget's and the hint's rects.
fn hover_for_hint(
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

#[test]
fn hints_show_above_the_frame_toolbar_and_beside_the_drift_button_hiding_neither_status_nor_plot() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = copy_sample(dir.path());
    let mut harness = harness(&sequence, dir.path(), false);
    harness.get_by_label("Frame view").click();
    wait_until(&mut harness, |app| {
        app.session
            .as_ref()
            .and_then(|s| s.prepared.as_ref())
            .is_some_and(|p| p.frame == 0)
    });
    let status = harness.get_by_label_contains("frame 0: visible").rect();
    for (label, hint) in [
        (
            "Previous",
            "previous frame (Left arrow; Shift+Left or Page Up: 10 back)",
        ),
        (
            "Next",
            "next frame (Right arrow; Shift+Right or Page Down: 10 on)",
        ),
        ("Play", "Space"),
    ] {
        let (widget, shown) = hover_for_hint(&mut harness, label, hint);
        assert!(
            shown.bottom() <= widget.top() + 1.0,
            "{label}: {shown:?} over {widget:?}"
        );
        assert!(
            !shown.intersects(status),
            "{label}: {shown:?} hides the status line {status:?}"
        );
    }
    let (button, shown) = hover_for_hint(
        &mut harness,
        "Analyse drift",
        "runs ICP on every frame: fitness and correction size per frame",
    );
    assert!(
        shown.left() >= button.right() - 1.0,
        "{shown:?} beside {button:?}"
    );
    assert!(
        shown.top() >= button.top() - 1.0 && shown.top() < button.bottom(),
        "{shown:?}"
    );
}
