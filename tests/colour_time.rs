//! Labels are written for the colour image, which a sensor may take at another time than
//! the depth image (a Kinect v1 up to 15 ms apart): `kpa synth` renders its colour image
//! where the camera is then, with ray-cast truth there, and the export's labels must
//! match that truth, not the depth image's pose.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use std::path::Path;
use std::sync::Arc;

use kpa::geometry::render::Renderer;
use kpa::io::annotation::read_annotation;
use kpa::io::class_schema::ClassLibrary;
use kpa::io::coco::{CocoDataset, CocoVisibility, read_coco};
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::model::labels::ObjectLabel;
use kpa::pipeline::colour_image::move_to_colour_image;
use kpa::pipeline::{LabellingScene, PipelineParams, label_frame};
use kpa::refine::RefineMethod;
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};

/// A crate filmed with the colour image `colour_lag_s` after the depth image (−12 ms: as
/// the TUM benchmark's Kinect v1 takes them).
fn synth_crate(folder: &Path, colour_lag_s: f64) {
    let options = SynthOptions {
        class: "crate".to_owned(),
        frames: 24,
        seed: 4,
        width_px: 320,
        height_px: 240,
        colour_lag_s,
        ..SynthOptions::default()
    };
    write_synthetic_sequence(folder, &options, false).unwrap();
}

/// `kpa --export` of the sequence `folder` (named `crate`) into `out` as COCO, with
/// `options`; the labels it wrote.
fn exported_coco(folder: &Path, out: &Path, options: &[&str]) -> CocoDataset {
    let mut args = vec![
        "--export",
        folder.to_str().unwrap(),
        "--formats",
        "coco",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(options);
    let output = common::kpa(&args);
    assert!(output.status.success(), "{}", common::said(&output));
    read_coco(&out.join("crate/coco.json")).unwrap()
}

/// Pixel distances of the visible true keypoints from the labels of the same image, and
/// how many labelled flags agree with the truth's.
fn errors_against_truth(labels: &CocoDataset, truth: &CocoDataset) -> (Vec<f64>, f64) {
    let (mut errors, mut agree, mut slots) = (Vec::new(), 0usize, 0usize);
    for expected in &truth.annotations {
        let Some(got) = labels
            .annotations
            .iter()
            .find(|a| a.image_id == expected.image_id)
        else {
            continue;
        };
        for (e, g) in expected.keypoints.iter().zip(&got.keypoints) {
            slots += 1;
            agree += usize::from(e.visibility == g.visibility);
            if e.visibility == CocoVisibility::Visible && g.visibility.labelled() {
                errors.push((e.x_px - g.x_px).hypot(e.y_px - g.y_px));
            }
        }
    }
    (errors, agree as f64 / slots.max(1) as f64)
}

fn p95(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted[(sorted.len() * 95).div_ceil(100).saturating_sub(1)]
}

#[test]
fn exported_labels_are_the_colour_images_taken_at_another_time() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("crate");
    synth_crate(&folder, -0.012);
    let truth = read_coco(&folder.join("synthetic/true_labels.coco.json")).unwrap();

    // At the true poses, without refinement: only the timing separates the labels from
    // the truth.
    let true_trajectory = folder.join("groundtruth.txt");
    let labels = exported_coco(
        &folder,
        &dir.path().join("at-truth"),
        &[
            "--trajectory",
            true_trajectory.to_str().unwrap(),
            "--refine",
            "none",
        ],
    );
    let (errors, agreement) = errors_against_truth(&labels, &truth);
    let median = common::median(&errors);
    println!(
        "at the true poses: {} visible keypoints, median {median:.4} px, p95 {:.4} px, flags agree {:.1}%",
        errors.len(),
        p95(&errors),
        100.0 * agreement
    );
    assert!(errors.len() > 100, "{}", errors.len());
    assert!(median < 0.01, "median {median} px");
    assert!(p95(&errors) < 0.05, "p95 {} px", p95(&errors));
    // Visibility by the model at the colour image's pose (98.3% when the depth image's
    // decision was kept).
    assert!(agreement > 0.99, "{agreement}");

    // The same frames labelled at the depth images' poses (what kpa wrote before) are off
    // by the camera's motion in 12 ms: the check above can fail.
    let options = OpenOptions {
        trajectory: Some(folder.join("groundtruth.txt")),
        ..Default::default()
    };
    let sequence = Sequence::open(&folder, &options).unwrap();
    let (mesh, _) = sequence.load_reconstruction().unwrap().unwrap();
    let annotation = read_annotation(&folder.join("annotation.json")).unwrap();
    let scene = LabellingScene::new(
        Arc::new(mesh),
        &annotation,
        &ClassLibrary::built_in(),
        sequence.intrinsics.value,
        PipelineParams::default(),
    );
    let mut renderer = Renderer::new();
    let (mut at_depth_time, mut moved) = (Vec::new(), Vec::new());
    for (i, frame) in sequence.frames.iter().enumerate() {
        let pose = frame.world_from_camera.unwrap();
        let measured = sequence.load_depth(i).unwrap();
        let mut results = label_frame(
            &scene,
            &mut renderer,
            &pose,
            Some(&measured),
            RefineMethod::None,
        );
        let before = results[0].refined.clone();
        move_to_colour_image(
            &scene,
            &mut renderer,
            &mut results,
            &pose,
            &frame.colour_from_depth_camera,
        );
        let expected = truth
            .annotations
            .iter()
            .find(|a| a.image_id == i as u64 + 1)
            .unwrap();
        for (j, e) in expected.keypoints.iter().enumerate() {
            if e.visibility != CocoVisibility::Visible {
                continue;
            }
            let pixel = |label: &ObjectLabel| label.keypoints[j].unwrap().pixel.unwrap();
            let [u, v] = pixel(&before);
            at_depth_time.push((e.x_px - u).hypot(e.y_px - v));
            let [u2, v2] = pixel(&results[0].refined);
            moved.push((u2 - u).hypot(v2 - v));
        }
    }
    let stale = common::median(&at_depth_time);
    println!(
        "at the depth images' poses: median {stale:.2} px from the truth; moved median {:.2} px",
        common::median(&moved)
    );
    assert!(stale > 0.5, "median {stale} px");

    // From the drifted trajectory with ICP: the depth image's pose is corrected, and the
    // camera's motion to the colour image comes from the drifted trajectory. The labels
    // land about as near the truth as where both images are taken at once (the same
    // sequence written with the colour at the depth's time).
    let labels = exported_coco(&folder, &dir.path().join("icp"), &[]);
    let (errors, _) = errors_against_truth(&labels, &truth);
    let median = common::median(&errors);
    let at_once = dir.path().join("at-once").join("crate");
    synth_crate(&at_once, 0.0);
    let at_once_labels = exported_coco(&at_once, &dir.path().join("at-once-icp"), &[]);
    let at_once_truth = read_coco(&at_once.join("synthetic/true_labels.coco.json")).unwrap();
    let at_once_median = common::median(&errors_against_truth(&at_once_labels, &at_once_truth).0);
    println!(
        "drifted trajectory, ICP: median {median:.3} px from the truth ({at_once_median:.3} px \
         with both images taken at once)"
    );
    assert!(median < 1.0 && median < stale / 5.0, "median {median} px");
}

#[test]
fn the_tum_frames_colour_images_are_taken_before_their_depth() {
    let Some(path) = common::shared_data("tum-fr1-rpy-first200") else {
        return;
    };
    let sequence = Sequence::open(&path, &OpenOptions::default()).unwrap();
    let k = sequence.intrinsics.value;
    // How far the camera's motion between the two images moves a point 1.5 m ahead on
    // the optical axis, and the time between them.
    let (mut shifts_px, mut gaps_ms) = (Vec::new(), Vec::new());
    for frame in &sequence.frames {
        let ahead = glam::DVec3::new(0.0, 0.0, 1.5);
        let centre = k.project(ahead).unwrap();
        let seen = k
            .project(frame.colour_from_depth_camera.transform_point3(ahead))
            .unwrap();
        shifts_px.push((seen - centre).length());
        gaps_ms.push((frame.rgb_timestamp_s.unwrap() - frame.depth_timestamp_s) * 1e3);
    }
    let (shift, gap) = (common::median(&shifts_px), common::median(&gaps_ms));
    let range = gaps_ms
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), g| (lo.min(*g), hi.max(*g)));
    println!(
        "TUM fr1/rpy: colour image {gap:.1} ms after the depth (median; {:.1} to {:.1} ms), \
         labels moved {shift:.2} px median, p95 {:.2} px",
        range.0,
        range.1,
        p95(&shifts_px)
    );
    assert!(gap < -1.0, "{gap} ms");
    assert!(shift > 1.0, "{shift} px");
}
