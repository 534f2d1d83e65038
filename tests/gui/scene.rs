//! Placing, dragging, renaming and snapping keypoints in the 3D view, and how it draws.

use egui::{Event, Key, Modifiers, PointerButton};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable as _;
use glam::DVec3;
use kpa::geometry::render::{PixelWindow, RenderOutputs, Renderer};
use kpa::gui::app::KpaApp;
use kpa::gui::orbit::OrbitCamera;
use kpa::io::annotation::read_annotation;
use kpa::io::sequence::OpenOptions;
use kpa::pipeline::{PipelineParams, open_for_labelling};

use super::common;
use super::{
    add_crate, annotation_of, assert_view_is_frame_camera, click_at, copy_sample, frame_keypoints,
    harness, rename_with_enter, sample, scene_view_pixels, scene_view_size, screen_position,
    synth_into, visible_from, wait_until, zoom_onto_object,
};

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
        let background = kpa::gui::shading::BACKGROUND_RGB;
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
