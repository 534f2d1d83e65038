//! The frame view: labels, navigation, hints and the class sketch.

use egui::{Key, Modifiers};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable as _;
use kpa::geometry::render::Renderer;
use kpa::gui::app::KpaApp;
use kpa::gui::frame_view::OverlayCounts;
use kpa::io::annotation::read_annotation;
use kpa::io::sequence::OpenOptions;
use kpa::pipeline::{PipelineParams, label_frame, open_for_labelling};
use kpa::refine::RefineMethod;

use super::{add_crate, copy_sample, harness, hover_for_hint, wait_until};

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
