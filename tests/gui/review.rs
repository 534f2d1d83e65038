//! The review tab.

use egui_kittest::kittest::Queryable as _;
use kpa::pipeline::PipelineParams;

use super::{WINDOW, copy_sample, harness, wait_until};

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
