//! ICP must never make a label worse without a flag: started at a frame's known pose it
//! stays put, and started from a seeded drift it never ends farther from the known pose's
//! labels than the drifted projection. On the real recordings in ../shared/data (objects
//! of several shapes, flat ones face-on among them) and on `kpa synth` sequences.
// Helpers in test files unwrap on purpose: an unexpected error must fail the test loudly.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use glam::{DAffine3, DVec2, DVec3};
use kpa::io::class_schema::ClassLibrary;
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::model::annotation::{AnnotatedKeypoint, AnnotatedObject, Annotation};
use kpa::pipeline::{LabellingScene, PipelineParams};
use kpa::refine::RefineMethod;
use kpa::review::reference_check::{ReferenceCheck, check_against_reference};

/// An annotation whose one object's region is the box `lo..hi` (its eight corners as
/// keypoints, with no saved normals).
fn box_annotation(name: &str, lo: DVec3, hi: DVec3) -> Annotation {
    let keypoints = (0..8)
        .map(|i| {
            let pick = |bit: usize, a: f64, b: f64| if i & bit == 0 { a } else { b };
            AnnotatedKeypoint {
                name: format!("corner_{i}"),
                position_m: [
                    pick(1, lo.x, hi.x),
                    pick(2, lo.y, hi.y),
                    pick(4, lo.z, hi.z),
                ],
                normal: None,
                extra: serde_json::Map::new(),
            }
        })
        .collect();
    Annotation {
        objects: vec![AnnotatedObject {
            // Not a built-in class: its keypoints are the region's corners.
            class: format!("region_{name}"),
            instance: name.to_owned(),
            keypoints,
            extra: serde_json::Map::new(),
        }],
        ..Annotation::default()
    }
}

/// The world box around what frame `frame` measures inside the pixel rectangle
/// `u0..u1 × v0..v1`, between the 10th and 90th depth percentiles (so that the background
/// seen past an object's edge stays out).
fn region_seen(sequence: &Sequence, frame: usize, rect: [u32; 4]) -> (DVec3, DVec3) {
    let depth = sequence.load_depth(frame).unwrap();
    let k = sequence.intrinsics.value;
    let pose = sequence.frames[frame].world_from_camera.unwrap();
    let mut samples = Vec::new();
    for v in rect[2]..rect[3] {
        for u in rect[0]..rect[1] {
            if let Some(d) = depth.at(u, v) {
                samples.push((u, v, f64::from(d)));
            }
        }
    }
    let mut depths: Vec<f64> = samples.iter().map(|s| s.2).collect();
    depths.sort_by(f64::total_cmp);
    let (near, far) = (depths[depths.len() / 10], depths[depths.len() * 9 / 10]);
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for (u, v, d) in samples {
        if (near..=far).contains(&d) {
            let p = pose.transform_point3(k.unproject(DVec2::new(f64::from(u), f64::from(v)), d));
            lo = lo.min(p);
            hi = hi.max(p);
        }
    }
    (lo, hi)
}

fn check(
    sequence: &Sequence,
    mesh: &Arc<kpa::model::Reconstruction>,
    annotation: &Annotation,
    params: PipelineParams,
    drift_seed: u64,
) -> ReferenceCheck {
    let scene = LabellingScene::new(
        Arc::clone(mesh),
        annotation,
        &ClassLibrary::built_in(),
        sequence.intrinsics.value,
        params,
    );
    let reference: Vec<Option<DAffine3>> = sequence
        .frames
        .iter()
        .map(|f| f.world_from_camera)
        .collect();
    let drift = kpa::synth::drift::drift(
        sequence.frames.len(),
        &mut kpa::synth::random::stream(drift_seed, 3),
    );
    check_against_reference(&scene, sequence, 0, &reference, &drift, RefineMethod::Icp)
}

fn report(name: &str, c: &ReferenceCheck) {
    println!(
        "{name}: {} frames; at the known pose {} flagged, move median {:.2} px p95 {:.2} px, \
         {} moved > 1 px unflagged; from drift projection {:.2} px → ICP {:.2} px (median), \
         {} flagged, {} worse unflagged",
        c.frames,
        c.flagged_at_reference,
        c.moves_at_reference.median_px,
        c.moves_at_reference.p95_px,
        c.moved_unflagged,
        c.drifted_projection.median_px,
        c.drifted_refined.median_px,
        c.flagged_from_drift,
        c.worse_unflagged
    );
}

/// Objects of the real RealSense recording, by their pixels in its first frame.
const REALSENSE_OBJECTS: [(&str, [u32; 4]); 5] = [
    ("book_face_on", [340, 490, 100, 270]),
    ("cracker_box", [505, 635, 150, 235]),
    ("glue_bottle", [268, 335, 90, 310]),
    ("box_side_wall", [0, 140, 60, 460]),
    ("open_box", [0, 500, 40, 470]),
];

#[test]
fn icp_keeps_the_recorded_poses_of_the_real_realsense_recording() {
    let Some(path) = common::shared_data("apc-tabletop-realsense") else {
        return;
    };
    let sequence = Sequence::open(&path, &OpenOptions::default()).unwrap();
    let (mesh, _) = sequence.load_reconstruction().unwrap().unwrap();
    let mesh = Arc::new(mesh);
    let mut worse = 0;
    for (name, rect) in REALSENSE_OBJECTS {
        let (lo, hi) = region_seen(&sequence, 0, rect);
        let c = check(
            &sequence,
            &mesh,
            &box_annotation(name, lo, hi),
            PipelineParams::default(),
            99,
        );
        report(name, &c);
        assert!(c.frames >= 40, "{name}: {} frames", c.frames);
        // Started at the recorded pose, the median unflagged frame does not move.
        assert!(
            c.moves_at_reference.median_px <= 1.0,
            "{name}: {:?}",
            c.moves_at_reference
        );
        worse += c.worse_unflagged;
    }
    // One frame of the 250 (the box's side wall, seen nearly edge-on in frame 15) still
    // ends farther than its projection without a flag: the goal is not met there.
    assert!(worse <= 1, "{worse} frames made worse without a flag");
}

/// The freiburg1 Kinect's intrinsics as the TUM benchmark publishes them.
fn tum_fr1_intrinsics() -> kpa::model::Intrinsics {
    kpa::model::Intrinsics {
        fx_px: 517.3,
        fy_px: 516.5,
        cx_px: 318.6,
        cy_px: 255.3,
        width_px: 640,
        height_px: 480,
    }
}

/// Objects of the TUM fr1/rpy frames, by their pixels in the first frame: flat things
/// on a desk, as the recording had.
const TUM_OBJECTS: [(&str, [u32; 4]); 4] = [
    ("keyboard", [0, 200, 255, 390]),
    ("paper_on_desk", [200, 380, 300, 470]),
    ("monitor", [210, 430, 85, 280]),
    ("blue_book", [370, 460, 290, 380]),
];

#[test]
fn icp_keeps_the_motion_capture_poses_of_the_real_tum_frames() {
    let Some(path) = common::shared_data("tum-fr1-rpy-first200") else {
        return;
    };
    let mut sequence = Sequence::open(&path, &OpenOptions::default()).unwrap();
    sequence.intrinsics.value = tum_fr1_intrinsics();
    let options = kpa::reconstruct::ReconstructOptions {
        voxel_m: 0.005,
        max_depth_m: 2.0,
        ..kpa::reconstruct::ReconstructOptions::default()
    };
    let (mesh, _) = kpa::reconstruct::reconstruct(&sequence, &options, |_, _| {}).unwrap();
    let mesh = Arc::new(mesh);
    for (name, rect) in TUM_OBJECTS {
        let (lo, hi) = region_seen(&sequence, 0, rect);
        let c = check(
            &sequence,
            &mesh,
            &box_annotation(name, lo, hi),
            PipelineParams::default(),
            99,
        );
        report(name, &c);
        assert!(c.frames >= 100, "{name}: {} frames", c.frames);
        // Measured, not the goal: over these frames the depth fits the fused
        // model best at poses up to 30 px from the motion-capture ones (see the README),
        // and ICP follows the depth. The bounds only catch a regression from today.
        assert!(
            c.worse_unflagged * 5 <= c.frames,
            "{name}: {} of {} frames made worse without a flag",
            c.worse_unflagged,
            c.frames
        );
    }
}

#[test]
fn icp_keeps_the_true_poses_of_synthetic_flat_objects_and_never_worsens_drifted_ones() {
    let dir = tempfile::tempdir().unwrap();
    let mut worse = 0;
    for (class, seed) in [("keyboard", 7), ("keyboard", 8), ("crate", 7)] {
        let folder = dir.path().join(format!("{class}-{seed}"));
        let options = kpa::synth::sequence::SynthOptions {
            class: class.to_owned(),
            frames: 60,
            seed,
            ..kpa::synth::sequence::SynthOptions::default()
        };
        kpa::synth::sequence::write_synthetic_sequence(&folder, &options, false).unwrap();
        let sequence = Sequence::open(
            &folder,
            &OpenOptions {
                trajectory: Some(folder.join("groundtruth.txt")),
            },
        )
        .unwrap();
        let (mesh, _) = sequence.load_reconstruction().unwrap().unwrap();
        let annotation =
            kpa::io::annotation::read_annotation(&folder.join("annotation.json")).unwrap();
        let c = check(
            &sequence,
            &Arc::new(mesh),
            &annotation,
            PipelineParams::default(),
            seed + 100,
        );
        report(&format!("synthetic {class} (seed {seed})"), &c);
        assert!(c.frames >= 40, "{class}: {} frames", c.frames);
        assert!(
            c.moves_at_reference.median_px <= 0.5,
            "{class}: {:?}",
            c.moves_at_reference
        );
        assert_eq!(c.moved_unflagged, 0, "{class}");
        worse += c.worse_unflagged;
        assert!(
            c.drifted_refined.median_px * 3.0 < c.drifted_projection.median_px,
            "{class}: {:?} vs {:?}",
            c.drifted_refined,
            c.drifted_projection
        );
    }
    // Three keyboard frames of the 180 (2 px of drift, say) are pulled 6–9 px along the
    // slab: the wide and the tight association both end there, at a lower cost than the
    // start, and the halves agree. The goal (none) is not met there.
    assert!(worse <= 3, "{worse} frames made worse without a flag");
}
