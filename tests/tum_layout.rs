//! The TUM RGB-D layout: lists, association, trajectories, calibration, overrides.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use std::path::Path;

use common::{SMALL_CAMERA, median, reprojection_depth_errors_m};
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::io::sequence_config::Layout;
use kpa::model::{Location, Severity};
use kpa::synth::SyntheticRecording;

fn tum_folder(frames: usize) -> (tempfile::TempDir, SyntheticRecording) {
    let dir = tempfile::tempdir().unwrap();
    let recording = SyntheticRecording::box_orbit(SMALL_CAMERA, frames);
    recording.write_tum(dir.path()).unwrap();
    (dir, recording)
}

fn open(path: &Path) -> Sequence {
    Sequence::open(path, &OpenOptions::default()).unwrap()
}

#[test]
fn a_written_tum_folder_loads_with_exact_poses_depth_and_intrinsics() {
    let (dir, recording) = tum_folder(6);
    let sequence = open(dir.path());
    assert_eq!(sequence.layout, Layout::Tum);
    assert_eq!(sequence.frames.len(), 6);
    assert!(sequence.problems.is_empty(), "{:?}", sequence.problems);
    assert_eq!(sequence.intrinsics.value, SMALL_CAMERA);
    assert!(sequence.intrinsics.source.ends_with("calibration.txt"));
    assert!((sequence.depth_units_per_m.value - 5000.0).abs() < 1e-12);
    let trajectory = sequence.trajectory.as_ref().unwrap();
    assert_eq!((trajectory.frames_with_pose, trajectory.frames), (6, 6));
    for (frame, truth) in sequence.frames.iter().zip(&recording.frames) {
        assert!((frame.depth_timestamp_s - truth.timestamp_s).abs() < 1e-6);
        assert!(
            frame
                .world_from_camera
                .unwrap()
                .abs_diff_eq(truth.world_from_camera, 1e-8)
        );
    }
    let depth = sequence.load_depth(2).unwrap();
    for (measured, exact) in depth.depth_m.iter().zip(&recording.frames[2].depth_m) {
        // 5000 units per metre: quantised to 0.2 mm.
        assert!(
            (measured - exact).abs() <= 1.0e-4 + 1e-6,
            "{measured} vs {exact}"
        );
    }
    let rgb = sequence.load_rgb(2).unwrap().unwrap();
    assert_eq!(rgb.rgb, recording.frames[2].rgb);
}

#[test]
fn reprojecting_one_frame_into_the_next_agrees_with_its_depth() {
    let (dir, _) = tum_folder(4);
    let sequence = open(dir.path());
    for i in 0..3 {
        let errors = reprojection_depth_errors_m(&sequence, i, i + 1);
        assert!(
            errors.len() > 5000,
            "too few overlapping pixels: {}",
            errors.len()
        );
        // Only quantisation and pixel rounding at depth edges remain.
        assert!(median(&errors) < 0.5e-3, "median {} m", median(&errors));
    }
}

#[test]
fn association_is_greedy_one_to_one_and_unpaired_images_are_reported() {
    let (dir, _) = tum_folder(5);
    // Drop one RGB image from the list and add an RGB entry far from any depth time.
    let rgb_path = dir.path().join("rgb.txt");
    let text = std::fs::read_to_string(&rgb_path).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.remove(4);
    let far = "1305031200.000000, rgb/far.png";
    lines.push(far);
    std::fs::write(&rgb_path, lines.join("\n")).unwrap();
    let sequence = open(dir.path());
    assert_eq!(sequence.frames.len(), 4);
    let association = sequence.association.as_ref().unwrap();
    assert_eq!(
        (
            association.rgb_images,
            association.depth_images,
            association.pairs
        ),
        (5, 5, 4)
    );
    assert!(
        sequence.problems.iter().any(|p| p
            .message
            .contains("1 depth and 1 RGB images have no partner")),
        "{:?}",
        sequence.problems
    );
}

#[test]
fn bad_trajectory_lines_are_named_and_their_frames_counted_not_guessed() {
    let (dir, _) = tum_folder(5);
    let path = dir.path().join("groundtruth.txt");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    // Line 3 is frame 1: make it non-finite; line 4 (frame 2): a quaternion of norm 2.
    let fields: Vec<&str> = lines[2].split(' ').collect();
    lines[2] = format!("{} nan {}", fields[0], fields[2..].join(" "));
    lines[3] = format!("{} 0 0 0 0 0 0 2", lines[3].split(' ').next().unwrap());
    std::fs::write(&path, lines.join("\n")).unwrap();
    let sequence = open(dir.path());
    let trajectory = sequence.trajectory.as_ref().unwrap();
    assert_eq!(
        (
            trajectory.poses,
            trajectory.frames_with_pose,
            trajectory.frames
        ),
        (3, 3, 5)
    );
    assert!(sequence.frames[1].world_from_camera.is_none());
    assert!(sequence.frames[2].world_from_camera.is_none());
    let lines_named: Vec<_> = sequence
        .problems
        .iter()
        .filter(|p| p.file.as_deref() == Some(path.as_path()))
        .map(|p| p.location)
        .collect();
    assert_eq!(
        lines_named,
        vec![Some(Location::Line(3)), Some(Location::Line(4))]
    );
    assert!(
        sequence
            .problems
            .iter()
            .any(|p| p.message.contains("2 of 5 frames have no pose"))
    );
    assert_eq!(sequence.labelable_frames().count(), 3);
}

#[test]
fn the_freiburg_estimate_is_the_default_and_trajectory_selects_another() {
    let (dir, recording) = tum_folder(3);
    // An estimate shifted 1 cm in x, as a reconstruction would have written.
    let shifted: String = std::fs::read_to_string(dir.path().join("groundtruth.txt"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let mut f: Vec<String> = l.split(' ').map(str::to_owned).collect();
            f[1] = format!("{}", f[1].parse::<f64>().unwrap() + 0.01);
            f.join(" ") + "\n"
        })
        .collect();
    std::fs::write(dir.path().join("run.freiburg"), shifted).unwrap();
    let sequence = open(dir.path());
    let x0 = sequence.frames[0].world_from_camera.unwrap().translation.x;
    assert!((x0 - recording.frames[0].world_from_camera.translation.x - 0.01).abs() < 1e-8);
    assert!(
        sequence
            .trajectory
            .as_ref()
            .unwrap()
            .source
            .contains("run.freiburg")
    );

    let options = OpenOptions {
        trajectory: Some(dir.path().join("groundtruth.txt")),
        ..Default::default()
    };
    let sequence = Sequence::open(dir.path(), &options).unwrap();
    let x0 = sequence.frames[0].world_from_camera.unwrap().translation.x;
    assert!((x0 - recording.frames[0].world_from_camera.translation.x).abs() < 1e-8);
    assert!(
        sequence
            .trajectory
            .as_ref()
            .unwrap()
            .source
            .contains("--trajectory")
    );
}

#[test]
fn missing_images_are_named_counted_and_their_frames_skipped() {
    let (dir, _) = tum_folder(4);
    let depth_list = std::fs::read_to_string(dir.path().join("depth.txt")).unwrap();
    let second = depth_list
        .lines()
        .filter(|l| !l.starts_with('#'))
        .nth(1)
        .unwrap();
    let name = second.split(' ').nth(1).unwrap();
    std::fs::remove_file(dir.path().join(name)).unwrap();
    let sequence = open(dir.path());
    assert!(sequence.frames[1].unusable.is_some());
    let problem = sequence
        .problems
        .iter()
        .find(|p| p.location == Some(Location::Frame(1)))
        .unwrap();
    assert_eq!(problem.severity, Severity::Error);
    assert!(problem.file.as_ref().unwrap().ends_with(name));
    assert_eq!(sequence.labelable_frames().count(), 3);
}

#[test]
fn a_corrupt_image_is_an_error_naming_the_file_and_frame() {
    let (dir, _) = tum_folder(3);
    let rgb_list = std::fs::read_to_string(dir.path().join("rgb.txt")).unwrap();
    let name = rgb_list
        .lines()
        .filter(|l| !l.starts_with('#'))
        .nth(2)
        .unwrap()
        .split(' ')
        .nth(1)
        .unwrap()
        .to_owned();
    let path = dir.path().join(&name);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 3]).unwrap();
    let sequence = open(dir.path());
    let error = sequence.load_rgb(2).unwrap_err().to_string();
    assert!(
        error.contains("frame 2") && error.contains(&name),
        "{error}"
    );
    let verified = sequence.verify_frames();
    assert_eq!(verified.len(), 1, "{verified:?}");
    assert_eq!(verified[0].location, Some(Location::Frame(2)));
}

#[test]
fn sequence_toml_overrides_and_a_wrong_depth_scale_is_flagged() {
    let (dir, _) = tum_folder(3);
    std::fs::write(
        dir.path().join("sequence.toml"),
        "depth_units_per_m = 1000.0\n[intrinsics]\nfx = 100.0\nfy = 101.0\ncx = 80.0\ncy = 60.0\n",
    )
    .unwrap();
    let sequence = open(dir.path());
    assert!((sequence.intrinsics.value.fy_px - 101.0).abs() < 1e-12);
    assert_eq!(sequence.intrinsics.source, "sequence.toml [intrinsics]");
    assert_eq!(sequence.depth_units_per_m.source, "sequence.toml");
    // The images are 5000 units/m: read as millimetres the box is 4 m away. Fine;
    // but at 100 units per metre it would be 40 m: the scale check must say so.
    std::fs::write(
        dir.path().join("sequence.toml"),
        "depth_units_per_m = 100.0\n",
    )
    .unwrap();
    let sequence = open(dir.path());
    assert!(sequence.median_depth_m.unwrap() > 20.0);
    assert!(
        sequence
            .problems
            .iter()
            .any(|p| p.message.contains("depth scale looks wrong")),
        "{:?}",
        sequence.problems
    );
}

#[test]
fn without_calibration_the_elastic_fusion_defaults_are_used_with_a_warning() {
    let (dir, _) = tum_folder(2);
    std::fs::remove_file(dir.path().join("calibration.txt")).unwrap();
    let sequence = open(dir.path());
    assert!((sequence.intrinsics.value.fx_px - 528.0).abs() < 1e-12);
    assert_eq!(
        (
            sequence.intrinsics.value.width_px,
            sequence.intrinsics.value.height_px
        ),
        (160, 120)
    );
    let warnings: Vec<_> = sequence
        .problems
        .iter()
        .filter(|p| p.severity == Severity::Warning)
        .collect();
    assert!(
        warnings
            .iter()
            .any(|p| p.message.contains("ElasticFusion's defaults"))
    );
    assert!(
        warnings
            .iter()
            .any(|p| p.message.contains("are for 640×480"))
    );
}

#[test]
fn without_calibration_the_camera_named_in_the_lists_header_gives_the_intrinsics() {
    let (dir, _) = tum_folder(2);
    std::fs::remove_file(dir.path().join("calibration.txt")).unwrap();
    let depth_list = dir.path().join("depth.txt");
    let text = std::fs::read_to_string(&depth_list).unwrap();
    let header = "# depth maps\n# file: 'rgbd_dataset_freiburg3_long_office_household.bag'\n";
    std::fs::write(&depth_list, format!("{header}{text}")).unwrap();
    let sequence = open(dir.path());
    let k = sequence.intrinsics.value;
    assert_eq!(
        (k.fx_px, k.fy_px, k.cx_px, k.cy_px),
        (535.4, 539.2, 320.1, 247.6)
    );
    assert_eq!((k.width_px, k.height_px), (160, 120));
    assert!(sequence.intrinsics.source.contains("freiburg3"));
    let messages: Vec<&str> = sequence
        .problems
        .iter()
        .map(|p| p.message.as_str())
        .collect();
    assert!(
        messages
            .iter()
            .any(|m| m.contains("benchmark's freiburg3 camera")),
        "{messages:?}"
    );
    assert!(messages.iter().any(|m| m.contains("are for 640×480")));
    assert!(
        !messages
            .iter()
            .any(|m| m.contains("ElasticFusion's defaults"))
    );
}

#[test]
fn the_shared_tum_frames_open_with_the_freiburg1_intrinsics() {
    let Some(path) = common::shared_data("tum-fr1-rpy-first200") else {
        return;
    };
    let sequence = open(&path);
    let k = sequence.intrinsics.value;
    assert_eq!(
        (k.fx_px, k.fy_px, k.cx_px, k.cy_px, k.width_px, k.height_px),
        (517.3, 516.5, 318.6, 255.3, 640, 480)
    );
}

#[test]
fn a_folder_without_a_recording_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let error = Sequence::open(dir.path(), &OpenOptions::default())
        .unwrap_err()
        .to_string();
    assert!(error.contains("no recording found"), "{error}");
    let error = Sequence::open(&dir.path().join("nope"), &OpenOptions::default())
        .unwrap_err()
        .to_string();
    assert!(error.contains("not a folder"), "{error}");
}
