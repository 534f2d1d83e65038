//! Keypoints brought from another recording, and placements fixed by clicked points.

use egui::{Key, Modifiers};
use egui_kittest::kittest::{NodeT as _, Queryable as _};
use glam::DVec3;
use kpa::io::annotation::read_annotation;

use super::{
    annotation_of, click_fix_point, find_object_from, frame_keypoints, harness, synth_into,
};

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
