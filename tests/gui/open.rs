//! Opening folders, reconstructing from the window, and classes kept between sequences.

use egui::{Key, Modifiers};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable as _;
use kpa::gui::app::KpaApp;

use super::{
    DroppedFolder, WINDOW, annotation_of, copy_sample, harness, synth_into, type_into,
    wait_for_export, wait_until,
};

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
