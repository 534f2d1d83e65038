//! `kpa reconstruct`: a synthetic recording's noisy depth fused at its true trajectory
//! lands on the true surface (parry's point projection onto the scene's true triangles,
//! not kpa's own code), the sequence then opens with it, and existing files are never
//! overwritten without --force.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use common::{fails_saying, kpa, said};

/// What a run that must succeed printed.
fn ok(output: &std::process::Output) -> String {
    let text = said(output);
    assert!(output.status.success(), "{text}");
    text
}
use parry3d::query::PointQuery as _;
use parry3d::shape::TriMesh;

fn synth(dir: &std::path::Path, class: &str) -> std::path::PathBuf {
    let folder = dir.join(class);
    // Colour and depth taken at once: tracking's photometric term compares them as one
    // image (the loop test below measures a recording whose colour lags).
    ok(&kpa(&[
        "synth",
        folder.to_str().unwrap(),
        "--class",
        class,
        "--frames",
        "40",
        "--seed",
        "3",
        "--resolution",
        "320x240",
        "--colour-lag-ms",
        "0",
    ]));
    folder
}

#[test]
fn fused_depth_lies_on_the_true_surface_and_the_sequence_opens_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let folder = synth(dir.path(), "crate");
    let truth = kpa::io::ply::read_ply(&folder.join("mesh.ply")).unwrap().0;
    // The sequence's own reconstruction goes; kpa's takes its place.
    std::fs::remove_file(folder.join("mesh.ply")).unwrap();
    let line = ok(&kpa(&[
        "reconstruct",
        folder.to_str().unwrap(),
        "--trajectory",
        folder.join("groundtruth.txt").to_str().unwrap(),
        "--voxel-m",
        "0.005",
        "--quiet",
    ]));
    assert!(line.contains("fused 40 frames"), "{line}");
    let path = folder.join("reconstruction.ply");
    let (mesh, problems) = kpa::io::ply::read_ply(&path).unwrap();
    assert!(problems.is_empty(), "{problems:?}");
    assert!(mesh.triangles.len() > 5000, "{}", mesh.triangles.len());
    assert!(mesh.colors_rgb.is_some());
    let true_surface = TriMesh::new(truth.positions_m.clone(), truth.triangles.clone()).unwrap();
    // The table and what stands on it (the floor, 0.75 m below and up to 3 m from the
    // camera, carries the sensor's noise at that range).
    let mut distances: Vec<f64> = mesh
        .positions_m
        .iter()
        .filter(|p| p.z > -0.1)
        .step_by(7)
        .map(|p| {
            let projected = true_surface.project_local_point(*p, false);
            f64::from((projected.point - *p).length())
        })
        .collect();
    distances.sort_by(f64::total_cmp);
    let at = |q: f64| distances[((distances.len() - 1) as f64 * q) as usize];
    println!(
        "fused mesh to the true surface: median {:.2} mm, p90 {:.2} mm, p99 {:.2} mm",
        at(0.5) * 1e3,
        at(0.9) * 1e3,
        at(0.99) * 1e3
    );
    assert!(at(0.5) < 1e-3 && at(0.9) < 3e-3, "{:?}", (at(0.5), at(0.9)));
    // Normals face the cameras: the table's point up.
    let up = mesh
        .normals
        .iter()
        .zip(&mesh.positions_m)
        .filter(|(_, p)| p.z.abs() < 0.002)
        .filter(|(n, _)| n.z > 0.9)
        .count();
    let on_table = mesh
        .positions_m
        .iter()
        .filter(|p| p.z.abs() < 0.002)
        .count();
    assert!(up * 10 > on_table * 9, "{up} of {on_table}");
    // The sequence now opens with it.
    let info = ok(&kpa(&["info", folder.to_str().unwrap()]));
    assert!(info.contains("reconstruction.ply"), "{info}");
    // A second run refuses to overwrite; --force replaces.
    fails_saying(
        &kpa(&["reconstruct", folder.to_str().unwrap(), "--quiet"]),
        &["exists: pass --force"],
    );
    let before = std::fs::metadata(&path).unwrap().len();
    ok(&kpa(&[
        "reconstruct",
        folder.to_str().unwrap(),
        "--quiet",
        "--force",
        "--voxel-m",
        "0.01",
    ]));
    assert_ne!(std::fs::metadata(&path).unwrap().len(), before);
}

#[test]
fn a_recording_tracking_loses_or_with_bad_options_is_refused_in_words() {
    let dir = tempfile::tempdir().unwrap();
    // A whole loop in 40 frames, 9° between frames: too far for tracking to follow.
    let folder = synth(dir.path(), "barrel");
    std::fs::remove_file(folder.join("recording.freiburg")).unwrap();
    std::fs::remove_file(folder.join("groundtruth.txt")).unwrap();
    fails_saying(
        &kpa(&["reconstruct", folder.to_str().unwrap(), "--quiet"]),
        &["tracking kept only", "give a trajectory with --trajectory"],
    );
    assert!(!folder.join("reconstruction.ply").exists());
    let out = dir.path().join("out");
    fails_saying(
        &kpa(&[
            "reconstruct",
            folder.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--voxel-m",
            "0",
        ]),
        &["--voxel-m 0"],
    );
}

/// The first `frames` frames of a sequence opened with `trajectory` as its reference.
fn first_frames(folder: &std::path::Path, frames: usize) -> kpa::io::sequence::Sequence {
    let mut sequence = kpa::io::sequence::Sequence::open(
        folder,
        &kpa::io::sequence::OpenOptions {
            trajectory: Some(folder.join("groundtruth.txt")),
            ..Default::default()
        },
    )
    .unwrap();
    sequence.frames.truncate(frames);
    sequence
}

/// The frames' own poses (the reference) at their depth timestamps.
fn reference(sequence: &kpa::io::sequence::Sequence) -> kpa::io::trajectory::Trajectory {
    kpa::reconstruct::trajectory_error::frame_poses(sequence, "reference")
}

#[test]
fn tracking_a_synthetic_loop_follows_its_true_trajectory() {
    use kpa::reconstruct::trajectory_error::absolute_trajectory_error;
    let dir = tempfile::tempdir().unwrap();
    // 320×240: the first 100 frames of a 120-frame loop, the hand in front of the camera
    // in frames 66–84 included; 160×120 (where the coarse levels' steps shrink so that
    // they keep enough points): the first 60.
    for (resolution, frames) in [("320x240", 100), ("160x120", 60)] {
        let folder = dir.path().join(resolution);
        ok(&kpa(&[
            "synth",
            folder.to_str().unwrap(),
            "--class",
            "crate",
            "--frames",
            "120",
            "--seed",
            "4",
            "--resolution",
            resolution,
        ]));
        let sequence = first_frames(&folder, frames);
        let options = kpa::reconstruct::ReconstructOptions {
            voxel_m: 0.006,
            ..kpa::reconstruct::ReconstructOptions::default()
        };
        let params = kpa::reconstruct::track::TrackParams::default();
        let (_, summary, tracked) =
            kpa::reconstruct::reconstruct_tracking(&sequence, &options, &params, |_, _| {
                std::ops::ControlFlow::Continue(())
            })
            .unwrap();
        assert_eq!(summary.fused_frames, frames, "{:?}", tracked.failures);
        assert!(tracked.failures.is_empty());
        // World = the first camera.
        assert!(
            tracked.poses[0]
                .world_from_camera
                .abs_diff_eq(glam::DAffine3::IDENTITY, 1e-12)
        );
        let error = absolute_trajectory_error(&tracked.poses, &reference(&sequence), 1e-6).unwrap();
        println!(
            "synthetic loop at {resolution}, {frames} frames: ATE {:.2} mm rms, {:.2} mm at most",
            error.rmse_m * 1e3,
            error.max_m * 1e3
        );
        assert_eq!(error.pairs, frames);
        // The goal on synthetic sequences: 1 cm.
        assert!(error.rmse_m < 0.01 && error.max_m < 0.03, "{error:?}");
    }
}

#[test]
fn kpa_reconstruct_tracks_a_recording_without_a_trajectory_and_writes_it() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("barrel");
    ok(&kpa(&[
        "synth",
        folder.to_str().unwrap(),
        "--class",
        "barrel",
        "--frames",
        "60",
        "--seed",
        "3",
        "--resolution",
        "320x240",
    ]));
    // The first 30 frames of a 60-frame loop (6° between frames), and no trajectory at
    // all: tracking is the only way.
    for list in ["depth.txt", "rgb.txt"] {
        let text = std::fs::read_to_string(folder.join(list)).unwrap();
        let kept: String = text.lines().take(32).flat_map(|l| [l, "\n"]).collect();
        std::fs::write(folder.join(list), kept).unwrap();
    }
    std::fs::remove_file(folder.join("groundtruth.txt")).unwrap();
    std::fs::remove_file(folder.join("recording.freiburg")).unwrap();
    std::fs::remove_file(folder.join("mesh.ply")).unwrap();
    let line = ok(&kpa(&["reconstruct", folder.to_str().unwrap(), "--quiet"]));
    assert!(line.contains("tracked"), "{line}");
    let written =
        kpa::io::trajectory::read_tum_trajectory(&folder.join("reconstruction.freiburg")).unwrap();
    assert!(written.problems.is_empty());
    assert_eq!(written.poses.len(), 30, "{line}");
    // The sequence now opens with the tracked trajectory and the mesh.
    let info = ok(&kpa(&["info", folder.to_str().unwrap()]));
    assert!(
        info.contains("reconstruction.freiburg") && info.contains("reconstruction.ply"),
        "{info}"
    );
    // Never overwritten without --force.
    fails_saying(
        &kpa(&["reconstruct", folder.to_str().unwrap(), "--quiet"]),
        &["exists", "--force"],
    );
}

#[test]
fn tracking_the_real_tum_frames_stays_near_the_motion_capture() {
    use kpa::reconstruct::trajectory_error::absolute_trajectory_error;
    let Some(path) = common::shared_data("tum-fr1-rpy-first200") else {
        return;
    };
    let mut sequence =
        kpa::io::sequence::Sequence::open(&path, &kpa::io::sequence::OpenOptions::default())
            .unwrap();
    sequence.frames.truncate(20);
    let options = kpa::reconstruct::ReconstructOptions {
        voxel_m: 0.008,
        max_depth_m: 2.5,
        ..kpa::reconstruct::ReconstructOptions::default()
    };
    let params = kpa::reconstruct::track::TrackParams::default();
    let (_, _, tracked) =
        kpa::reconstruct::reconstruct_tracking(&sequence, &options, &params, |_, _| {
            std::ops::ControlFlow::Continue(())
        })
        .unwrap();
    let error = absolute_trajectory_error(&tracked.poses, &reference(&sequence), 1e-6).unwrap();
    println!(
        "TUM fr1/rpy, 20 frames: {} tracked, ATE {:.1} mm rms, {:.1} mm at most",
        tracked.poses.len(),
        error.rmse_m * 1e3,
        error.max_m * 1e3
    );
    assert_eq!(tracked.poses.len(), 20, "{:?}", tracked.failures);
    assert!(error.rmse_m < 0.02, "{error:?}");
}

/// End to end: a synthetic recording with its reconstruction and
/// trajectory removed is reconstructed with tracking, its true keypoints are carried into
/// the tracked world (the first camera's frame) by the first camera's true pose, and the
/// export with ICP lands on the true labels.
#[test]
fn labels_from_a_tracked_reconstruction_land_on_the_true_labels() {
    use kpa::io::coco::read_coco;
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("crate");
    // The first 60 frames of a 120-frame loop (3° between frames), before the hand.
    ok(&kpa(&[
        "synth",
        folder.to_str().unwrap(),
        "--class",
        "crate",
        "--frames",
        "120",
        "--seed",
        "4",
        "--resolution",
        "320x240",
    ]));
    for list in ["depth.txt", "rgb.txt"] {
        let text = std::fs::read_to_string(folder.join(list)).unwrap();
        let kept: String = text.lines().take(62).flat_map(|l| [l, "\n"]).collect();
        std::fs::write(folder.join(list), kept).unwrap();
    }
    let truth_poses =
        kpa::io::trajectory::read_tum_trajectory(&folder.join("groundtruth.txt")).unwrap();
    let first_camera_from_world = truth_poses.poses[0].world_from_camera.inverse();
    for file in ["groundtruth.txt", "recording.freiburg", "mesh.ply"] {
        std::fs::remove_file(folder.join(file)).unwrap();
    }
    let line = ok(&kpa(&["reconstruct", folder.to_str().unwrap(), "--quiet"]));
    assert!(line.contains("fused 60 frames"), "{line}");

    // The user's clicks: the true keypoints, in the tracked world.
    let annotation_path = folder.join("annotation.json");
    let mut annotation = kpa::io::annotation::read_annotation(&annotation_path).unwrap();
    for keypoint in &mut annotation.objects[0].keypoints {
        let p = glam::DVec3::from_array(keypoint.position_m);
        keypoint.position_m = first_camera_from_world.transform_point3(p).to_array();
        keypoint.normal = keypoint.normal.map(|n| {
            first_camera_from_world
                .transform_vector3(glam::DVec3::from_array(n))
                .to_array()
        });
    }
    kpa::io::annotation::write_annotation(&annotation_path, &annotation).unwrap();

    let exported = ok(&kpa(&[
        "--export",
        folder.to_str().unwrap(),
        "--refine",
        "icp",
        "--formats",
        "coco",
        "--quiet",
    ]));
    assert!(exported.contains("labelled 60 of 60 frames"), "{exported}");
    let labels = read_coco(&folder.join("labels/coco.json")).unwrap();
    let truth = read_coco(&folder.join("synthetic/true_labels.coco.json")).unwrap();
    let mut errors_px = Vec::new();
    for annotation in &labels.annotations {
        let file = &labels
            .images
            .iter()
            .find(|i| i.id == annotation.image_id)
            .unwrap()
            .file_name;
        let true_image = truth.images.iter().find(|i| &i.file_name == file).unwrap();
        let expected = truth
            .annotations
            .iter()
            .find(|a| a.image_id == true_image.id)
            .unwrap();
        for (k, t) in annotation.keypoints.iter().zip(&expected.keypoints) {
            if let (Some(k), Some(t)) = (k.labelled_pixel(), t.labelled_pixel()) {
                errors_px.push((k[0] - t[0]).hypot(k[1] - t[1]));
            }
        }
    }
    let median_px = common::median(&errors_px);
    println!(
        "tracked reconstruction, 60 frames: median label error {median_px:.2} px over {}",
        errors_px.len()
    );
    assert!(errors_px.len() > 300, "{}", errors_px.len());
    assert!(median_px < 1.0, "median {median_px} px");
}

#[test]
fn the_tracked_trajectory_is_the_same_on_one_thread_and_on_several() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("crate");
    ok(&kpa(&[
        "synth",
        folder.to_str().unwrap(),
        "--class",
        "crate",
        "--frames",
        "120",
        "--seed",
        "5",
        "--resolution",
        "160x120",
    ]));
    let sequence = first_frames(&folder, 20);
    let track = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                kpa::reconstruct::reconstruct_tracking(
                    &sequence,
                    &kpa::reconstruct::ReconstructOptions::default(),
                    &kpa::reconstruct::track::TrackParams::default(),
                    |_, _| std::ops::ControlFlow::Continue(()),
                )
                .unwrap()
                .2
            })
    };
    let one = track(1);
    assert_eq!(one.poses.len(), 20, "{:?}", one.failures);
    assert_eq!(one, track(3));
}

#[test]
fn no_calibration_for_the_image_size_or_no_depth_is_refused_in_words() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("small");
    ok(&kpa(&[
        "synth",
        folder.to_str().unwrap(),
        "--frames",
        "5",
        "--resolution",
        "160x120",
    ]));
    std::fs::remove_file(folder.join("mesh.ply")).unwrap();
    let calibration = std::fs::read(folder.join("calibration.txt")).unwrap();
    // ElasticFusion's 640×480 defaults would bend a 160×120 recording's surface.
    std::fs::remove_file(folder.join("calibration.txt")).unwrap();
    fails_saying(
        &kpa(&["reconstruct", folder.to_str().unwrap(), "--quiet"]),
        &["no calibration for 160×120 images", "calibration.txt"],
    );
    // No depth image can be read: the first one is named.
    std::fs::write(folder.join("calibration.txt"), calibration).unwrap();
    std::fs::remove_dir_all(folder.join("depth")).unwrap();
    fails_saying(
        &kpa(&["reconstruct", folder.to_str().unwrap(), "--quiet"]),
        &["no frame could be fused", "depth/"],
    );
    assert!(!folder.join("reconstruction.ply").exists());
}
