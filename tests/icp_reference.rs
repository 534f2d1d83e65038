//! ICP must never make a label worse without a flag: started at a frame's known pose it
//! stays put, and started from a seeded drift it never ends farther from the known pose's
//! labels than the drifted projection. On the real recordings in ../shared/data (objects
//! of several shapes, flat ones face-on among them) and on `kpa synth` sequences.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;
#[path = "common/real_regions.rs"]
mod real_regions;

use std::sync::Arc;

use kpa::io::class_schema::ClassLibrary;
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::model::annotation::Annotation;
use kpa::pipeline::{LabellingScene, PipelineParams};
use kpa::refine::RefineMethod;
use kpa::review::reference_check::{
    FrameOrder, ReferenceCheck, check_with_seeded_drift, region_annotation, region_seen_m,
};

fn check(
    sequence: &Sequence,
    mesh: &Arc<kpa::model::Reconstruction>,
    annotation: &Annotation,
    drift_seed: u64,
    order: FrameOrder,
) -> ReferenceCheck {
    let scene = LabellingScene::new(
        Arc::clone(mesh),
        annotation,
        &ClassLibrary::built_in(),
        sequence.intrinsics.value,
        PipelineParams::default(),
    );
    check_with_seeded_drift(&scene, sequence, 0, drift_seed, RefineMethod::Icp, order)
}

/// Writes a `kpa synth` sequence into `folder` and opens it at its true poses: the
/// sequence, its reconstruction and its annotation.
fn synthetic_at_true_poses(
    folder: &std::path::Path,
    options: &kpa::synth::sequence::SynthOptions,
) -> (Sequence, kpa::model::Reconstruction, Annotation) {
    kpa::synth::sequence::write_synthetic_sequence(folder, options, false).unwrap();
    let sequence = Sequence::open(
        folder,
        &OpenOptions {
            trajectory: Some(folder.join("groundtruth.txt")),
            ..Default::default()
        },
    )
    .unwrap();
    let (mesh, _) = sequence.load_reconstruction().unwrap().unwrap();
    let annotation = kpa::io::annotation::read_annotation(&folder.join("annotation.json")).unwrap();
    (sequence, mesh, annotation)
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

#[test]
fn icp_keeps_the_recorded_poses_of_the_real_realsense_recording() {
    let Some(path) = common::shared_data("apc-tabletop-realsense") else {
        return;
    };
    let sequence = Sequence::open(&path, &OpenOptions::default()).unwrap();
    let (mesh, _) = sequence.load_reconstruction().unwrap().unwrap();
    let mesh = Arc::new(mesh);
    // Labelled one by one (the window) and in the export's warm-started runs.
    for order in [FrameOrder::OneByOne, FrameOrder::InRuns] {
        let mut worse = 0;
        for (name, rect) in real_regions::REALSENSE_OBJECTS {
            let (lo, hi) = region_seen_m(&sequence, 0, rect).unwrap();
            let c = check(
                &sequence,
                &mesh,
                &region_annotation(name, lo, hi),
                99,
                order,
            );
            report(&format!("{name} ({order:?})"), &c);
            assert!(c.frames >= 40, "{name}: {} frames", c.frames);
            // Started at the recorded pose, the median unflagged frame does not move.
            assert!(
                c.moves_at_reference.median_px <= 1.0,
                "{name} ({order:?}): {:?}",
                c.moves_at_reference
            );
            worse += c.worse_unflagged;
        }
        // None of the 250 ends farther than its projection without a flag (one of the
        // box_side_wall region did before the scene-around check).
        assert_eq!(
            worse, 0,
            "{order:?}: {worse} frames made worse without a flag"
        );
    }
}

/// ICP's check of each TUM region of the first frame, frames labelled one by one (the
/// window), from the seeded drift 99; each reported under its name and `tag`.
fn tum_region_checks(
    sequence: &Sequence,
    mesh: &Arc<kpa::model::Reconstruction>,
    tag: &str,
) -> Vec<(&'static str, ReferenceCheck)> {
    real_regions::TUM_OBJECTS
        .iter()
        .map(|&(name, rect)| {
            let (lo, hi) = region_seen_m(sequence, 0, rect).unwrap();
            let c = check(
                sequence,
                mesh,
                &region_annotation(name, lo, hi),
                99,
                FrameOrder::OneByOne,
            );
            report(&format!("{name}{tag}"), &c);
            (name, c)
        })
        .collect()
}

#[test]
fn icp_keeps_the_motion_capture_poses_of_the_real_tum_frames() {
    let Some(path) = common::shared_data("tum-fr1-rpy-first200") else {
        return;
    };
    let (sequence, mesh) = real_regions::tum_with_reconstruction(&path);
    for (name, c) in tum_region_checks(&sequence, &mesh, "") {
        assert!(c.frames >= 100, "{name}: {} frames", c.frames);
        // Measured, not the goal: over these frames the depth fits the fused
        // model best at poses 4–25 px (median) from the motion-capture ones (docs/drift-refinement.md).
        // The scene around the object now flags nearly every such correction; 2–8
        // frames per region remain (in those the surfaces around agree with ICP that
        // the motion-capture pose is off). The bounds catch a regression from today.
        assert!(
            c.worse_unflagged * 20 <= c.frames,
            "{name}: {} of {} frames made worse without a flag",
            c.worse_unflagged,
            c.frames
        );
        assert!(
            c.moved_unflagged * 20 <= c.frames,
            "{name}: {} of {} frames moved at the motion-capture pose without a flag",
            c.moved_unflagged,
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
        let (sequence, mesh, annotation) = synthetic_at_true_poses(&folder, &options);
        let c = check(
            &sequence,
            &Arc::new(mesh),
            &annotation,
            seed + 100,
            FrameOrder::OneByOne,
        );
        report(&format!("synthetic {class} (seed {seed})"), &c);
        assert!(c.frames >= 40, "{class}: {} frames", c.frames);
        assert!(
            c.moves_at_reference.median_px <= 0.5,
            "{class}: {:?}",
            c.moves_at_reference
        );
        assert_eq!(c.moved_unflagged, 0, "{class}");
        if class == "keyboard" {
            worse += c.worse_unflagged;
        } else {
            assert_eq!(c.worse_unflagged, 0, "{class}");
        }
        assert!(
            c.drifted_refined.median_px * 3.0 < c.drifted_projection.median_px,
            "{class}: {:?} vs {:?}",
            c.drifted_refined,
            c.drifted_projection
        );
    }
    // Where the keyboards' drift (11–13 mm) is more than half the keys' 19 mm pitch, ICP
    // lands one pitch over at a lower cost than the start and the halves agree; the
    // table and clutter around do not, and flag it (6 of these 120 frames ended more than
    // 1 px farther than their projection without a flag before that check).
    assert_eq!(
        worse, 0,
        "{worse} keyboard frames made worse without a flag"
    );
}

#[test]
fn the_tum_motion_capture_poses_agree_with_the_depth_to_millimetres_only() {
    let Some(path) = common::shared_data("tum-fr1-rpy-first200") else {
        return;
    };
    let sequence = Sequence::open(&path, &OpenOptions::default()).unwrap();
    // Each sampled frame's depth reprojected into the frame `gap` later with the
    // motion-capture poses (docs/benchmarks.md quotes these two medians).
    let mut medians_mm = Vec::new();
    for gap in [1, 10] {
        let mut medians = Vec::new();
        for i in (0..sequence.frames.len() - gap).step_by(10) {
            let errors = common::reprojection_depth_errors_m(&sequence, i, i + gap);
            if errors.len() > 1000 {
                medians.push(common::median(&errors));
            }
        }
        let m = common::median(&medians) * 1e3;
        println!("motion-capture poses, frames {gap} apart: median depth disagreement {m:.1} mm");
        medians_mm.push(m);
    }
    // The conventions agree (a wrong quaternion order or depth scale gives centimetres
    // between neighbours), yet the disagreement grows with the gap, unlike the RealSense
    // recording's 1.5 mm.
    assert!(medians_mm[0] < 6.0, "{medians_mm:?}");
    assert!(medians_mm[1] > medians_mm[0], "{medians_mm:?}");
}

/// A reconstruction whose object stands 12 mm higher and 8 mm along the table than the
/// object the camera measured (a model fused while the object moved, or from depth that
/// smeared it), labelled at the true poses: the object's own ICP follows its measured
/// surface, but the table and clutter around it, rendered from the same model, sit where
/// they were. A camera pose error would move them too, so each such correction must be
/// flagged, never applied.
#[test]
fn a_correction_the_scene_around_does_not_bear_out_is_flagged() {
    use kpa::geometry::render::Renderer;
    use kpa::pipeline::label_frame;
    use kpa::refine::flag::RefineFlag;
    use kpa::refine::icp::IcpFailure;

    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("crate");
    let options = kpa::synth::sequence::SynthOptions {
        class: "crate".to_owned(),
        frames: 24,
        seed: 3,
        ..kpa::synth::sequence::SynthOptions::default()
    };
    let (sequence, mut mesh, annotation) = synthetic_at_true_poses(&folder, &options);
    let plain = LabellingScene::new(
        mesh.clone(),
        &annotation,
        &ClassLibrary::built_in(),
        sequence.intrinsics.value,
        PipelineParams::default(),
    );
    // The object's vertices: those inside its region (the table's and the clutter's
    // corners lie outside it). World z is up in `kpa synth` scenes.
    let object = &plain.objects[0];
    let (lo, hi) = (object.region_min_m.as_vec3(), object.region_max_m.as_vec3());
    let shift = glam::Vec3::new(0.008, 0.0, 0.012);
    let mut moved = 0;
    for p in &mut mesh.positions_m {
        if p.cmpge(lo).all() && p.cmple(hi).all() {
            *p += shift;
            moved += 1;
        }
    }
    assert!(moved > 8, "{moved} object vertices");
    let (mut corrected_without_check, mut applied, mut flagged_by_scene) = (0, 0, 0);
    for reach_m in [0.0, PipelineParams::default().icp.neighbourhood_reach_m] {
        let mut params = PipelineParams::default();
        params.icp.neighbourhood_reach_m = reach_m;
        let scene = LabellingScene::new(
            mesh.clone(),
            &annotation,
            &ClassLibrary::built_in(),
            sequence.intrinsics.value,
            params,
        );
        let mut renderer = Renderer::new();
        for i in 0..sequence.frames.len() {
            let pose = sequence.frames[i].world_from_camera.unwrap();
            let depth = sequence.load_depth(i).unwrap();
            let result = &label_frame(
                &scene,
                &mut renderer,
                &pose,
                Some(&depth),
                RefineMethod::Icp,
            )[0];
            let moved_px = result
                .refined
                .keypoints
                .iter()
                .zip(&result.projected.keypoints)
                .filter_map(|(a, b)| {
                    let (a, b) = (a.as_ref()?.pixel?, b.as_ref()?.pixel?);
                    Some((a[0] - b[0]).hypot(a[1] - b[1]))
                })
                .fold(0.0, f64::max);
            let by_scene = result.flags.iter().any(|f| {
                matches!(
                    f,
                    RefineFlag::IcpFailed(
                        IcpFailure::NeighbourhoodFitsWorse { .. }
                            | IcpFailure::NeighbourhoodDisagrees { .. }
                    )
                )
            });
            if reach_m == 0.0 {
                corrected_without_check += usize::from(result.flags.is_empty() && moved_px > 3.0);
            } else {
                applied += usize::from(result.flags.is_empty() && moved_px > 1.0);
                flagged_by_scene += usize::from(by_scene);
            }
        }
    }
    println!(
        "object moved in the model: without the check {corrected_without_check} of {} frames \
         corrected by > 3 px; with it {applied} corrected by > 1 px, {flagged_by_scene} flagged \
         by the scene around",
        sequence.frames.len()
    );
    // Without the check ICP follows the moved object in a third of the frames or more
    // (11 of 24 when written; the halves flag most others): the test can fail.
    assert!(
        corrected_without_check * 3 > sequence.frames.len(),
        "{corrected_without_check}"
    );
    assert_eq!(applied, 0);
    assert!(
        flagged_by_scene >= corrected_without_check,
        "{flagged_by_scene}"
    );
}

/// The TUM motion-capture poses, looked up at the clock offset `kpa info` estimates from
/// the depth alone (`trajectory_offset_s`: 16.9 ms early) with the model fused there: the
/// depth agrees with them better, and ICP corrects far fewer frames without a flag than
/// at the recorded timestamps (5 moved by more than a pixel and 5 made worse, against 14
/// and 19; fixed offsets between 16 and 18 ms early give the fewest).
#[test]
fn at_the_estimated_clock_offset_icp_moves_fewer_tum_frames_unflagged() {
    let Some(path) = common::shared_data("tum-fr1-rpy-first200") else {
        return;
    };
    let plain = Sequence::open(&path, &OpenOptions::default()).unwrap();
    let estimate = kpa::io::trajectory_clock::estimate_trajectory_offset(
        &plain,
        &kpa::io::trajectory_clock::ClockParams::default(),
    )
    .unwrap()
    .unwrap();
    println!("{estimate:?}");
    assert!(estimate.suggests_change, "{estimate:?}");
    // Frames moved by more than a pixel and made worse, without a flag, over the four
    // regions, with the poses looked up at `offset_s`; of the moved frames, those whose
    // neighbours' depth sides with the motion capture; and how the moved frames of one
    // region within three frames of each other agree in pairs.
    let mut pairs = Pairs::default();
    let mut unflagged = |offset_s: Option<f64>| {
        let (sequence, mesh) = real_regions::tum_with_reconstruction_at(&path, offset_s);
        let checks = tum_region_checks(&sequence, &mesh, &format!(" at {offset_s:?} s"));
        let moved: usize = checks.iter().map(|(_, c)| c.moved_unflagged).sum();
        let worse: usize = checks.iter().map(|(_, c)| c.worse_unflagged).sum();
        let with_reference = checks
            .iter()
            .flat_map(|(_, c)| &c.moved_frames)
            .filter(|m| neighbours_side_with_the_known_pose(&sequence, m))
            .count();
        for (_, c) in &checks {
            pairs.add_moved_together(&sequence, &c.moved_frames);
        }
        (moved, worse, with_reference)
    };
    let recorded = unflagged(None);
    let estimated = unflagged(Some(estimate.best_offset_s));
    println!(
        "moved, worse unflagged, and moved frames whose neighbours side with the motion \
         capture: {recorded:?} at the recorded timestamps, {estimated:?} at the estimated offset"
    );
    assert!(
        estimated.0 * 2 <= recorded.0 && estimated.1 * 2 <= recorded.1,
        "{estimated:?} against {recorded:?}"
    );
    // What the depth can say about the frames ICP still moves. The depth of the frames
    // around each, at their motion-capture poses, fits the frame's depth better at its
    // motion-capture pose than at ICP's (14 of 14 at the recorded timestamps, 5 of 5 at
    // the estimated offset): ICP's move is not one its neighbours' reference poses share.
    for (moved, _, with_reference) in [recorded, estimated] {
        assert!(
            with_reference * 10 >= moved * 9,
            "{with_reference} of {moved} moved frames side with the motion capture"
        );
    }
    // But where ICP moves frames a few apart, it moves them together: two such frames'
    // depth agrees at both of ICP's poses about as well as at both reference poses, and
    // far worse with one of each (50 mm against 51 and 106, summed over 8 pairs). So these moves are a common offset of runs of frames, which the relative
    // poses the depth fixes cannot tell from an error the reference's poses share; only
    // the model, fused at those same poses, places them absolutely.
    println!("{pairs:?}");
    assert!(pairs.count >= 3, "{pairs:?}");
    assert!(
        pairs.both_moved_m * 3.0 < pairs.one_moved_m * 2.0,
        "ICP's moves of nearby frames do not agree with each other: {pairs:?}"
    );
}

/// Pairs of frames ICP moved, within three frames of each other: the sums of their
/// median depth disagreements at both reference poses, at both of ICP's poses, and at
/// ICP's pose for the first and the reference pose for the second.
#[derive(Debug, Default)]
struct Pairs {
    count: usize,
    at_reference_m: f64,
    both_moved_m: f64,
    one_moved_m: f64,
}

impl Pairs {
    fn add_moved_together(
        &mut self,
        sequence: &Sequence,
        moved: &[kpa::review::reference_check::MovedFrame],
    ) {
        for a in moved {
            for b in moved
                .iter()
                .filter(|b| b.frame > a.frame && b.frame <= a.frame + 3)
            {
                let known = |i: usize| sequence.frames[i].world_from_camera.unwrap();
                let (depth_a, depth_b) = (
                    sequence.load_depth(a.frame).unwrap(),
                    sequence.load_depth(b.frame).unwrap(),
                );
                let disagreement_m = |pose_a, pose_b| {
                    common::median(&common::reprojection_depth_errors_at_m(
                        &sequence.intrinsics.value,
                        (&depth_a, pose_a),
                        (&depth_b, pose_b),
                    ))
                };
                let at_reference = disagreement_m(known(a.frame), known(b.frame));
                let both_moved = disagreement_m(a.world_from_camera, b.world_from_camera);
                let one_moved = disagreement_m(a.world_from_camera, known(b.frame));
                println!(
                    "frames {} and {}: {:.1} mm at the motion-capture poses, {:.1} mm at \
                     ICP's, {:.1} mm with the first at ICP's",
                    a.frame,
                    b.frame,
                    at_reference * 1e3,
                    both_moved * 1e3,
                    one_moved * 1e3
                );
                self.count += 1;
                self.at_reference_m += at_reference;
                self.both_moved_m += both_moved;
                self.one_moved_m += one_moved;
            }
        }
    }
}

/// Whether the measured depth of the frames up to two before and after `moved` (each at
/// its motion-capture pose) fits `moved`'s depth better at its motion-capture pose than
/// at the pose ICP moved it to: the sum of the four median depth disagreements.
fn neighbours_side_with_the_known_pose(
    sequence: &Sequence,
    moved: &kpa::review::reference_check::MovedFrame,
) -> bool {
    let i = moved.frame;
    let known = sequence.frames[i].world_from_camera.unwrap();
    let depth_i = sequence.load_depth(i).unwrap();
    let (mut at_known_m, mut at_moved_m) = (0.0, 0.0);
    for j in [i.wrapping_sub(2), i.wrapping_sub(1), i + 1, i + 2] {
        let Some(world_from_j) = sequence.frames.get(j).and_then(|f| f.world_from_camera) else {
            continue;
        };
        let depth_j = sequence.load_depth(j).unwrap();
        let disagreement_m = |world_from_i| {
            common::median(&common::reprojection_depth_errors_at_m(
                &sequence.intrinsics.value,
                (&depth_i, world_from_i),
                (&depth_j, world_from_j),
            ))
        };
        at_known_m += disagreement_m(known);
        at_moved_m += disagreement_m(moved.world_from_camera);
    }
    println!(
        "frame {i}, moved {:.1} px: the neighbours' median depth disagreements sum to {:.1} mm \
         at the motion-capture pose, {:.1} mm at ICP's",
        moved.move_px,
        at_known_m * 1e3,
        at_moved_m * 1e3
    );
    at_known_m < at_moved_m
}
