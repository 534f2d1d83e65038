//! Every frame the export passes over is counted under the reason it was passed over,
//! in the summary line and in `summary.json`.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use kpa::export::run::{ExportError, ExportOptions, export_sequences};
use kpa::pipeline::skip::SkipReason;

/// Frame `index`'s line of a TUM list or trajectory (comments skipped).
fn data_line(text: &str, index: usize) -> &str {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .nth(index)
        .unwrap()
}

#[test]
fn each_kind_of_frame_failure_is_counted_under_its_own_reason() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = common::sample(dir.path(), "crate-mesh");
    let rgb_list = std::fs::read_to_string(sequence.join("rgb.txt")).unwrap();
    let depth_list = std::fs::read_to_string(sequence.join("depth.txt")).unwrap();
    let file_of = |line: &str| line.split_whitespace().nth(1).unwrap().to_owned();
    // Frame 3: its colour image is gone.
    std::fs::remove_file(sequence.join(file_of(data_line(&rgb_list, 3)))).unwrap();
    // Frame 5: the trajectory has no pose near its time.
    let trajectory_path = sequence.join("recording.freiburg");
    let trajectory = std::fs::read_to_string(&trajectory_path).unwrap();
    let dropped = data_line(&trajectory, 5).to_owned();
    let kept: Vec<&str> = trajectory.lines().filter(|l| *l != dropped).collect();
    let kept = kept.join("\n") + "\n";
    std::fs::write(&trajectory_path, kept).unwrap();
    // Frames 7 and 10: depth images that do not decode (10 is among the frames opening
    // samples for the depth scale, 7 is found by the export).
    for frame in [7, 10] {
        std::fs::write(
            sequence.join(file_of(data_line(&depth_list, frame))),
            b"\x89PNG\r\n\x1a\nnot a png",
        )
        .unwrap();
    }

    let options = ExportOptions {
        out: Some(dir.path().join("out")),
        quiet: true,
        ..ExportOptions::default()
    };
    let summary = export_sequences(std::slice::from_ref(&sequence), &options)
        .pop()
        .unwrap()
        .unwrap();
    let counts: Vec<(SkipReason, usize)> = summary.skipped.iter().map(|(r, n)| (*r, *n)).collect();
    assert_eq!(
        counts,
        [
            (SkipReason::MissingImage, 1),
            (SkipReason::NoPose, 1),
            (SkipReason::UnreadableDepth, 2),
        ]
    );
    assert_eq!(summary.labelled, 46);
    let line = kpa::cli::export::describe(&summary);
    assert!(
        line.contains("skipped: 1 missing image, 1 no pose, 2 unreadable depth image;"),
        "{line}"
    );
    let written: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.path().join("out/crate-mesh/summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        written["skipped"],
        serde_json::json!({"missing image": 1, "no pose": 1, "unreadable depth image": 2})
    );

    // Without rgb.txt no frame has colour: every frame is counted so, and a run that
    // labels nothing fails.
    std::fs::remove_file(sequence.join("rgb.txt")).unwrap();
    let options = ExportOptions {
        out: Some(dir.path().join("out-depth-only")),
        ..options
    };
    let error = export_sequences(std::slice::from_ref(&sequence), &options)
        .pop()
        .unwrap()
        .unwrap_err();
    let ExportError::NothingLabelled { skipped, .. } = &error else {
        panic!("{error}");
    };
    assert_eq!(skipped.get(&SkipReason::NoColourImage), Some(&48));
    assert!(
        error
            .to_string()
            .contains("48 no colour image, 1 no pose, 1 unreadable depth image"),
        "{error}"
    );
}
