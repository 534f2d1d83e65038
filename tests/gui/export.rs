//! Exports from the window and projects of many sequences.

use egui_kittest::Harness;
use egui_kittest::kittest::Queryable as _;
use kpa::gui::app::KpaApp;
use kpa::io::annotation::read_annotation;
use std::time::{Duration, Instant};

use super::{
    WINDOW, add_crate, copy_sample, copy_sample_as, harness, open_sequence_name, project_words,
    wait_for_export, wait_until,
};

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
