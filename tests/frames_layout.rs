//! The 7-Scenes / 3DMatch frame layout: numbered files, per-frame 4×4 poses, 3×3 intrinsics.

mod common;

use common::{SMALL_CAMERA, median, reprojection_depth_errors_m};
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::io::sequence_config::Layout;
use kpa::model::Location;
use kpa::synth::SyntheticRecording;

#[test]
fn numbered_frames_load_with_their_pose_files_and_intrinsics_matrix() {
    let dir = tempfile::tempdir().unwrap();
    let recording = SyntheticRecording::box_orbit(SMALL_CAMERA, 4);
    recording.write_frames(dir.path()).unwrap();
    let sequence = Sequence::open(dir.path(), &OpenOptions::default()).unwrap();
    assert_eq!(sequence.layout, Layout::Frames);
    assert!(sequence.problems.is_empty(), "{:?}", sequence.problems);
    assert_eq!(sequence.intrinsics.value, SMALL_CAMERA);
    assert!(
        sequence
            .intrinsics
            .source
            .ends_with("camera-intrinsics.txt")
    );
    for (frame, truth) in sequence.frames.iter().zip(&recording.frames) {
        assert!(
            frame
                .world_from_camera
                .unwrap()
                .abs_diff_eq(truth.world_from_camera, 1e-8)
        );
    }
    let errors = reprojection_depth_errors_m(&sequence, 1, 2);
    assert!(median(&errors) < 1e-3, "median {}", median(&errors));
}

#[test]
fn saturated_depth_is_no_measurement_and_bad_pose_files_are_rejected_with_their_frame() {
    let dir = tempfile::tempdir().unwrap();
    SyntheticRecording::box_orbit(SMALL_CAMERA, 3)
        .write_frames(dir.path())
        .unwrap();
    // Frame 1: a tracker that lost track writes -inf.
    std::fs::write(
        dir.path().join("frame-000001.pose.txt"),
        "-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n",
    )
    .unwrap();
    // Frame 2: a scaled rotation is not a pose.
    std::fs::write(
        dir.path().join("frame-000002.pose.txt"),
        "2 0 0 0\n0 2 0 0\n0 0 2 0\n0 0 0 1\n",
    )
    .unwrap();
    let raw: Vec<u16> = vec![65535; 160 * 120];
    kpa::io::depth_png::write_depth_png(&dir.path().join("frame-000000.depth.png"), 160, 120, &raw)
        .unwrap();
    let sequence = Sequence::open(dir.path(), &OpenOptions::default()).unwrap();
    assert!(
        sequence
            .load_depth(0)
            .unwrap()
            .depth_m
            .iter()
            .all(|d| *d == 0.0)
    );
    assert!(
        sequence.frames[1].world_from_camera.is_none()
            && sequence.frames[2].world_from_camera.is_none()
    );
    let rejected: Vec<_> = sequence
        .problems
        .iter()
        .filter(|p| p.message.starts_with("pose rejected"))
        .collect();
    assert_eq!(rejected.len(), 2);
    assert_eq!(rejected[0].location, Some(Location::Frame(1)));
    assert!(
        rejected[0].message.contains("non-finite"),
        "{}",
        rejected[0].message
    );
    assert!(
        rejected[1].message.contains("not orthonormal"),
        "{}",
        rejected[1].message
    );
    assert_eq!(sequence.trajectory.as_ref().unwrap().frames_with_pose, 1);
}
