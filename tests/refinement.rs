//! Drift refinement against known truth: ICP on exact and noisy depth, jump-edge on a
//! silhouette, the accuracy targets on a synthetic sequence, and ICP on the real recording.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use glam::{DAffine3, DQuat, DVec3};
use kpa::geometry::render::{PixelWindow, RenderOutputs, Renderer, render};
use kpa::io::class_schema::ClassLibrary;
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::model::annotation::{AnnotatedKeypoint, AnnotatedObject, Annotation};
use kpa::model::labels::Visibility;
use kpa::model::{DepthImage, Intrinsics};
use kpa::pipeline::{KeypointRefinement, LabellingScene, PipelineParams, label_frame};
use kpa::refine::RefineMethod;
use kpa::review::accuracy::evaluate_synthetic;
use kpa::synth::box_scene::look_at;
use kpa::synth::scene::SyntheticScene;
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};

const CAMERA: Intrinsics = Intrinsics {
    fx_px: 528.0,
    fy_px: 528.0,
    cx_px: 319.5,
    cy_px: 239.5,
    width_px: 640,
    height_px: 480,
};

fn annotation_of(scene: &SyntheticScene) -> Annotation {
    scene.annotation("object")
}

fn pose_from_rows(rows: [[f64; 4]; 4]) -> DAffine3 {
    DAffine3::from_mat4(glam::DMat4::from_cols_array_2d(&rows).transpose())
}

fn pose_error(a: &DAffine3, b: &DAffine3) -> (f64, f64) {
    let d = a.inverse() * *b;
    (
        d.translation.length(),
        DQuat::from_mat3(&d.matrix3)
            .angle_between(DQuat::IDENTITY)
            .to_degrees(),
    )
}

/// The crate scene seen from a diagonal, with exact depth as the measurement.
fn crate_view() -> (LabellingScene, DAffine3, DepthImage) {
    let mut rng = kpa::synth::random::stream(3, 1);
    let scene = SyntheticScene::new("crate", &mut rng).unwrap();
    let world_from_camera = look_at(DVec3::new(0.55, -0.6, 0.5), scene.object_centre_m);
    let view = render(
        &scene.reconstruction,
        &CAMERA,
        &world_from_camera.inverse(),
        PixelWindow::full(&CAMERA),
        RenderOutputs::default(),
    );
    let measured = DepthImage {
        width_px: 640,
        height_px: 480,
        depth_m: view.depth_m,
    };
    let labelling = LabellingScene::new(
        scene.reconstruction.clone(),
        &annotation_of(&scene),
        &ClassLibrary::built_in(),
        CAMERA,
        PipelineParams::default(),
    );
    (labelling, world_from_camera, measured)
}

#[test]
fn icp_recovers_a_known_perturbation_of_exact_depth() {
    let (scene, truth, measured) = crate_view();
    let mut renderer = Renderer::new();
    for (axis, degrees, shift) in [
        (DVec3::Y, 1.0, DVec3::new(0.015, -0.01, 0.01)),
        (
            DVec3::new(1.0, 1.0, 0.0).normalize_or_zero(),
            -1.5,
            DVec3::new(-0.02, 0.0, 0.015),
        ),
    ] {
        let drift = DAffine3::from_rotation_translation(
            DQuat::from_axis_angle(axis, f64::to_radians(degrees)),
            shift,
        );
        let estimated = truth * drift;
        let result = &label_frame(
            &scene,
            &mut renderer,
            &estimated,
            Some(&measured),
            RefineMethod::Icp,
        )[0];
        assert!(result.flags.is_empty(), "{:?}", result.flags);
        let corrected = pose_from_rows(result.corrected_world_from_camera.unwrap());
        let (t, r) = pose_error(&truth, &corrected);
        let icp = result.icp.unwrap();
        println!(
            "exact depth: {:.3} mm, {:.4}° after {} iterations, fitness {:.2}",
            t * 1e3,
            r,
            icp.iterations,
            icp.fitness
        );
        assert!(t < 0.5e-3 && r < 0.05, "{t} m, {r}°");
    }
}

#[test]
fn icp_on_sensor_noise_gets_within_a_millimetre() {
    let (scene, truth, exact) = crate_view();
    let normals = render(
        &scene.reconstruction,
        &CAMERA,
        &truth.inverse(),
        PixelWindow::full(&CAMERA),
        RenderOutputs {
            normals: true,
            colors: false,
            ..RenderOutputs::default()
        },
    )
    .normals
    .unwrap();
    let mut rng = kpa::synth::random::stream(5, 4);
    let noisy = kpa::synth::sensor::measure(
        &exact.depth_m,
        &normals,
        640,
        CAMERA.fx_px,
        CAMERA.cx_px,
        CAMERA.cy_px,
        &mut rng,
    );
    let measured = DepthImage {
        depth_m: noisy,
        ..exact
    };
    let drift = DAffine3::from_rotation_translation(
        DQuat::from_axis_angle(DVec3::Z, 1.2_f64.to_radians()),
        DVec3::new(0.01, 0.015, -0.01),
    );
    let result = &label_frame(
        &scene,
        &mut Renderer::new(),
        &(truth * drift),
        Some(&measured),
        RefineMethod::Icp,
    )[0];
    let corrected = pose_from_rows(result.corrected_world_from_camera.unwrap());
    let (t, r) = pose_error(&truth, &corrected);
    println!("with the sensor model: {:.3} mm, {:.4}°", t * 1e3, r);
    assert!(t < 1.5e-3 && r < 0.15, "{t} m, {r}°");
}

#[test]
fn jump_edge_moves_keypoints_that_fell_off_a_silhouette_back_onto_the_object() {
    let (scene, truth, measured) = crate_view();
    let object = &scene.objects[0];
    let mut renderer = Renderer::new();
    let mut adjusted = 0;
    let (mut total_before, mut total_after) = (0.0, 0.0);
    // Drift the camera sideways so that corners on the crate's outline project beyond it,
    // onto the table or the floor behind.
    for shift in [0.01, 0.02, -0.01, -0.02] {
        for axis in [DVec3::X, DVec3::Y] {
            let estimated = truth * DAffine3::from_translation(axis * shift);
            let result = &label_frame(
                &scene,
                &mut renderer,
                &estimated,
                Some(&measured),
                RefineMethod::JumpEdge,
            )[0];
            for (index, how) in result.keypoint_refinements.iter().enumerate() {
                if *how != KeypointRefinement::JumpEdge {
                    continue;
                }
                adjusted += 1;
                let corner = object.keypoints[index].as_ref().unwrap().position_m;
                let true_pixel = CAMERA
                    .project(truth.inverse().transform_point3(corner))
                    .unwrap();
                let before = result.projected.keypoints[index].unwrap().pixel.unwrap();
                let after = result.refined.keypoints[index].unwrap().pixel.unwrap();
                let error = |p: [f64; 2]| (p[0] - true_pixel.x).hypot(p[1] - true_pixel.y);
                let name = &object.keypoint_names[index];
                assert_eq!(
                    result.refined.keypoints[index].unwrap().visibility,
                    Visibility::Visible
                );
                // Back on the object: the measured depth at the new pixel is the keypoint's.
                let in_camera = estimated.inverse().transform_point3(corner);
                let depth = f64::from(measured.at(after[0] as u32, after[1] as u32).unwrap());
                assert!(
                    (depth - in_camera.z).abs() < 0.05,
                    "{name}: measured {depth} m, keypoint {} m",
                    in_camera.z
                );
                assert!(
                    error(after) <= error(before) + 1.0,
                    "{name}, shift {shift} along {axis}: {:.1} px → {:.1} px",
                    error(before),
                    error(after)
                );
                total_before += error(before);
                total_after += error(after);
            }
        }
    }
    assert!(adjusted >= 3, "only {adjusted} keypoints were jump edges");
    println!(
        "{adjusted} jump edges: mean error {:.1} px → {:.1} px",
        total_before / adjusted as f64,
        total_after / adjusted as f64
    );
    assert!(total_after < total_before);
}

#[test]
fn icp_meets_the_accuracy_targets_on_a_drifting_synthetic_sequence() {
    let dir = tempfile::tempdir().unwrap();
    for (class, seed) in [("gas_can", 21), ("robot", 22)] {
        let folder = dir.path().join(class);
        let options = SynthOptions {
            class: class.to_owned(),
            frames: 24,
            seed,
            width_px: 320,
            height_px: 240,
            ..SynthOptions::default()
        };
        write_synthetic_sequence(&folder, &options, false).unwrap();
        // Every target pixel rendered (the default), and one per 2×2 (the fast option).
        for target_pixel_step in [1, 2] {
            let mut params = PipelineParams::default();
            params.icp.target_pixel_step = target_pixel_step;
            let results =
                evaluate_synthetic(&folder, &[RefineMethod::None, RefineMethod::Icp], params)
                    .unwrap();
            let (naive, icp) = (&results[0], &results[1]);
            println!(
                "{class}, target step {target_pixel_step}: naive median {:.2} px, ICP {:.2} px, \
                 {} flagged",
                naive.all.median_px, icp.all.median_px, icp.flagged_frames
            );
            assert!(icp.all.median_px < 1.0, "{class}: {}", icp.all.median_px);
            assert!(
                icp.all.median_px * 3.0 < naive.all.median_px,
                "{class}: {} vs {}",
                icp.all.median_px,
                naive.all.median_px
            );
            assert_eq!(icp.worse_unflagged_frames, 0, "{class}");
        }
    }
}

#[test]
fn icp_brings_drifted_real_poses_back_to_the_recorded_ones() {
    let Some(path) = common::shared_data("apc-tabletop-realsense") else {
        return;
    };
    let sequence = Sequence::open(&path, &OpenOptions::default()).unwrap();
    let (mesh, _) = sequence.load_reconstruction().unwrap().unwrap();
    // The whole reconstructed desk scene as the region, given by eight corners. (Over
    // the open box alone single frames disagree with the fused model by more than the
    // target, even started at the recorded poses.)
    let centre = DVec3::new(-0.142, -0.122, 0.625);
    let half = DVec3::new(0.45, 0.272, 0.382);
    let keypoints = (0..8)
        .map(|i| {
            let sign = DVec3::new(
                if i & 1 == 0 { -1.0 } else { 1.0 },
                if i & 2 == 0 { -1.0 } else { 1.0 },
                if i & 4 == 0 { -1.0 } else { 1.0 },
            );
            AnnotatedKeypoint {
                name: format!("corner_{i}"),
                position_m: (centre + sign * half).to_array(),
                normal: Some([0.0, 0.0, -1.0]),
                extra: serde_json::Map::new(),
            }
        })
        .collect();
    let annotation = Annotation {
        objects: vec![AnnotatedObject {
            class: "box".to_owned(),
            instance: "box".to_owned(),
            keypoints,
            extra: serde_json::Map::new(),
        }],
        ..Annotation::default()
    };
    let drifts = kpa::synth::drift::drift(
        sequence.frames.len(),
        &mut kpa::synth::random::stream(99, 3),
    );
    let mesh = std::sync::Arc::new(mesh);
    // The default renders ICP's target at every pixel; `--icp-target-step 2` at one per
    // 2×2, a little less accurately (docs/export.md quotes both lines).
    for target_pixel_step in [1, 2] {
        let mut params = PipelineParams::default();
        params.icp.target_pixel_step = target_pixel_step;
        let scene = LabellingScene::new(
            std::sync::Arc::clone(&mesh),
            &annotation,
            &ClassLibrary::built_in(),
            sequence.intrinsics.value,
            params,
        );
        let mut renderer = Renderer::new();
        let (mut translations, mut rotations, mut before) = (Vec::new(), Vec::new(), Vec::new());
        for (i, frame) in sequence.frames.iter().enumerate().skip(1) {
            let recorded = frame.world_from_camera.unwrap();
            let measured = sequence.load_depth(i).unwrap();
            let result = &label_frame(
                &scene,
                &mut renderer,
                &(recorded * drifts[i]),
                Some(&measured),
                RefineMethod::Icp,
            )[0];
            let Some(corrected) = result.corrected_world_from_camera else {
                continue;
            };
            let (t, r) = pose_error(&recorded, &pose_from_rows(corrected));
            translations.push(t);
            rotations.push(r);
            before.push(pose_error(&recorded, &(recorded * drifts[i])).0);
        }
        let (t, r) = (common::median(&translations), common::median(&rotations));
        println!(
            "real recording, target step {target_pixel_step}: {} of {} frames refined; drift \
             median {:.1} mm → {:.2} mm, {r:.3}°",
            translations.len(),
            sequence.frames.len() - 1,
            common::median(&before) * 1e3,
            t * 1e3
        );
        // Of the 48 frames ICP corrects, the halves check flags about half, where the
        // desk's two halves, aligned on their own, disagree by more than half the
        // correction (about 20 are refined on this run).
        assert!(
            translations.len() >= 15,
            "{} frames refined",
            translations.len()
        );
        // The targets hold for the default; the coarse target stays near them.
        let max_rotation_deg = if target_pixel_step == 1 { 0.3 } else { 0.5 };
        assert!(t < 3e-3 && r < max_rotation_deg, "{t} m, {r}°");
    }
}

#[test]
fn icp_started_from_the_frame_before_lands_where_the_search_from_the_trajectory_does() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("crate");
    let options = SynthOptions {
        class: "crate".to_owned(),
        frames: 16,
        seed: 23,
        width_px: 320,
        height_px: 240,
        ..SynthOptions::default()
    };
    write_synthetic_sequence(&folder, &options, false).unwrap();
    let opened = kpa::pipeline::open_for_labelling(
        &folder,
        None,
        &OpenOptions::default(),
        PipelineParams::default(),
    )
    .unwrap();
    let (sequence, scene) = (&opened.sequence, &opened.scene);
    let mut renderer = Renderer::new();
    let mut warm = kpa::pipeline::WarmStarts::new();
    let truth = kpa::io::coco::read_coco(&folder.join("synthetic/true_labels.coco.json")).unwrap();
    let (mut warm_started, mut corrected, mut moves_px) = (0, 0, Vec::new());
    // Per frame, the mean distance of each answer's keypoints to the true ones.
    let (mut warm_errors, mut searched_errors) = (Vec::new(), Vec::new());
    for (index, frame) in sequence.frames.iter().enumerate() {
        if index % kpa::pipeline::WARM_RUN_FRAMES == 0 {
            warm.clear();
        }
        let pose = frame.world_from_camera.unwrap();
        let measured = sequence.load_depth(index).unwrap();
        let from_before = warm.label_frame(
            scene,
            &mut renderer,
            &pose,
            Some(&measured),
            RefineMethod::Icp,
        );
        let searched = label_frame(
            scene,
            &mut renderer,
            &pose,
            Some(&measured),
            RefineMethod::Icp,
        );
        let (a, b) = (&from_before[0], &searched[0]);
        if let Some(icp) = a.icp {
            warm_started += usize::from(icp.warm_started);
            corrected += 1;
            assert!(
                index % kpa::pipeline::WARM_RUN_FRAMES != 0 || !icp.warm_started,
                "a run's first frame searches from the trajectory"
            );
        }
        let expected = truth
            .annotations
            .iter()
            .find(|t| t.image_id == index as u64 + 1)
            .unwrap();
        let (mut warm_sum, mut searched_sum, mut n) = (0.0, 0.0, 0.0);
        for ((p, q), t) in a
            .refined
            .keypoints
            .iter()
            .zip(&b.refined.keypoints)
            .zip(&expected.keypoints)
        {
            if let (Some(p), Some(q)) = (p.and_then(|k| k.pixel), q.and_then(|k| k.pixel)) {
                moves_px.push((p[0] - q[0]).hypot(p[1] - q[1]));
                if t.visibility.flag() > 0 {
                    warm_sum += (p[0] - t.x_px).hypot(p[1] - t.y_px);
                    searched_sum += (q[0] - t.x_px).hypot(q[1] - t.y_px);
                    n += 1.0;
                }
            }
        }
        if n > 0.0 {
            warm_errors.push(warm_sum / n);
            searched_errors.push(searched_sum / n);
        }
    }
    moves_px.sort_by(f64::total_cmp);
    let median = moves_px[moves_px.len() / 2];
    let worst = moves_px[moves_px.len() - 1];
    println!(
        "{warm_started} of {corrected} corrected frames warm-started; keypoints {median:.3} px \
         (median), {worst:.3} px (worst) from the search's"
    );
    // Every corrected frame but each run's first starts from the frame before.
    assert!(
        warm_started * 2 >= corrected,
        "{warm_started} of {corrected}"
    );
    assert!(median < 0.05, "{median}");
    // Where they differ, the warm start is no farther from the truth by more than half a
    // pixel in any frame, and by a twentieth of a pixel on average.
    // (It can settle in another minimum than the wide search from the trajectory: on
    // this sequence two frames end 0.2 and 0.35 px farther.)
    for (frame, (w, s)) in warm_errors.iter().zip(&searched_errors).enumerate() {
        println!("frame {frame}: {w:.3} px from the truth warm-started, {s:.3} px searched");
        assert!(*w <= s + 0.5, "frame {frame}: {w} against {s}");
    }
    let mean = |e: &[f64]| e.iter().sum::<f64>() / e.len() as f64;
    let (w, s) = (mean(&warm_errors), mean(&searched_errors));
    println!("mean over frames: {w:.3} px warm-started, {s:.3} px searched");
    assert!(w <= s + 0.05, "{w} against {s}");
}
