//! `kpa synth` sequences: deterministic, loadable, and their ground truth is what kpa's
//! projection reproduces from the files.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]
// COCO visibility flags are the integers 0, 1, 2 stored as JSON numbers: exact compares.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use kpa::geometry::render::{PixelWindow, RenderOutputs, render};
use kpa::geometry::visibility::{PreparedObject, VisibilityParams, label_object};
use kpa::io::annotation::read_annotation;
use kpa::io::class_schema::ClassLibrary;
use kpa::io::coco::{CocoVisibility, read_coco};
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::model::ReconstructionKind;
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};

fn synth(folder: &Path, class: &str, frames: usize, surfels: bool) {
    let options = SynthOptions {
        class: class.to_owned(),
        frames,
        seed: 11,
        surfels,
        width_px: 320,
        height_px: 240,
        subdivision: 1,
        camera_distance_m: kpa::synth::sequence::DEFAULT_CAMERA_DISTANCE_M,
        random_world_frame: false,
        colour_lag_s: kpa::synth::sequence::DEFAULT_COLOUR_LAG_S,
    };
    write_synthetic_sequence(folder, &options, false).unwrap();
}

fn files(folder: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![folder.to_owned()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.insert(
                    path.strip_prefix(folder).unwrap().display().to_string(),
                    std::fs::read(&path).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn the_same_seed_writes_the_same_bytes_and_existing_folders_are_not_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    synth(&dir.path().join("a"), "barrel", 6, false);
    synth(&dir.path().join("b"), "barrel", 6, false);
    let (a, b) = (files(&dir.path().join("a")), files(&dir.path().join("b")));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, bytes) in &a {
        assert!(bytes == &b[name], "{name} differs");
    }
    let options = SynthOptions {
        frames: 6,
        width_px: 320,
        height_px: 240,
        ..SynthOptions::default()
    };
    let error = write_synthetic_sequence(&dir.path().join("a"), &options, false)
        .unwrap_err()
        .to_string();
    assert!(error.contains("exists and is not empty"), "{error}");
}

#[test]
fn true_keypoints_projected_with_the_true_trajectory_reproduce_the_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("crate");
    synth(&folder, "crate", 40, false);
    let options = OpenOptions {
        trajectory: Some(folder.join("groundtruth.txt")),
        ..Default::default()
    };
    let sequence = Sequence::open(&folder, &options).unwrap();
    assert!(sequence.problems.is_empty(), "{:?}", sequence.problems);
    let (mesh, _) = sequence.load_reconstruction().unwrap().unwrap();
    let annotation = read_annotation(&folder.join("annotation.json")).unwrap();
    let library = ClassLibrary::built_in();
    let params = VisibilityParams::default();
    let object = PreparedObject::new(&annotation.objects[0], library.get("crate"), &mesh, &params);
    let truth = read_coco(&folder.join("synthetic/true_labels.coco.json")).unwrap();
    let k = sequence.intrinsics.value;
    let (mut compared, mut flags_agree, mut worst_px) = (0usize, 0usize, 0.0f64);
    for (i, frame) in sequence.frames.iter().enumerate() {
        let camera_from_world = frame.world_from_camera.unwrap().inverse();
        let view = render(
            &mesh,
            &k,
            &camera_from_world,
            PixelWindow::full(&k),
            RenderOutputs::default(),
        );
        let measured = sequence.load_depth(i).unwrap();
        let label = label_object(
            &object,
            &k,
            &camera_from_world,
            &view,
            Some(&measured),
            &params,
        );
        // The truth is the colour image's, taken 4 ms after the depth image: its pixels
        // at the colour camera's pose, which the true trajectory holds too.
        let colour_from_world = frame.colour_from_depth_camera * camera_from_world;
        assert!(frame.colour_from_depth_camera != glam::DAffine3::IDENTITY);
        let in_colour = label_object(&object, &k, &colour_from_world, &view, None, &params);
        let Some(expected) = truth
            .annotations
            .iter()
            .find(|a| a.image_id == i as u64 + 1)
        else {
            continue;
        };
        for (j, keypoint) in label.keypoints.iter().enumerate() {
            let keypoint = keypoint.unwrap();
            let expected = expected.keypoints[j];
            if let Some([x, y]) = expected.labelled_pixel() {
                let [u, w] = in_colour.keypoints[j].unwrap().pixel.unwrap();
                let error = (u - x).hypot(w - y);
                worst_px = worst_px.max(error);
                compared += 1;
            }
            flags_agree +=
                usize::from(keypoint.visibility.coco_flag() == expected.visibility.flag());
        }
    }
    println!("{compared} keypoints compared, worst {worst_px:.2e} px");
    assert!(compared > 200, "{compared}");
    assert!(worst_px < 0.01, "worst projection error {worst_px} px");
    let total = truth.annotations.len() * 12;
    let agreement = flags_agree as f64 / total as f64;
    println!("visibility flags agree on {:.2}%", 100.0 * agreement);
    // The truth tests visibility against exact depth; kpa against the noisy sensor.
    assert!(agreement > 0.97, "visibility agrees on {agreement}");
}

#[test]
fn the_estimated_trajectory_drifts_by_1_to_3_cm_and_half_to_2_degrees() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("s");
    synth(&folder, "gas_can", 30, false);
    let estimated = Sequence::open(&folder, &OpenOptions::default()).unwrap();
    let truth = Sequence::open(
        &folder,
        &OpenOptions {
            trajectory: Some(folder.join("groundtruth.txt")),
            ..Default::default()
        },
    )
    .unwrap();
    let (mut peak_m, mut peak_deg) = (0.0f64, 0.0f64);
    for (e, t) in estimated.frames.iter().zip(&truth.frames) {
        let drift = t.world_from_camera.unwrap().inverse() * e.world_from_camera.unwrap();
        peak_m = peak_m.max(drift.translation.length());
        let angle = glam::DQuat::from_mat3(&drift.matrix3).angle_between(glam::DQuat::IDENTITY);
        peak_deg = peak_deg.max(angle.to_degrees());
    }
    println!("peak drift {:.1} mm, {peak_deg:.2}°", peak_m * 1e3);
    assert!((0.009..0.032).contains(&peak_m), "{peak_m}");
    assert!((0.45..2.1).contains(&peak_deg), "{peak_deg}");
    assert!(
        estimated.frames[0]
            .world_from_camera
            .unwrap()
            .abs_diff_eq(truth.frames[0].world_from_camera.unwrap(), 1e-9)
    );
}

#[test]
fn sensor_depth_is_noisy_like_a_structured_light_camera() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("s");
    synth(&folder, "robot", 8, false);
    let sequence = Sequence::open(
        &folder,
        &OpenOptions {
            trajectory: Some(folder.join("groundtruth.txt")),
            ..Default::default()
        },
    )
    .unwrap();
    let (mesh, _) = sequence.load_reconstruction().unwrap().unwrap();
    let k = sequence.intrinsics.value;
    let (mut errors, mut holes, mut seen) = (Vec::new(), 0usize, 0usize);
    for (i, frame) in sequence.frames.iter().enumerate() {
        let view = render(
            &mesh,
            &k,
            &frame.world_from_camera.unwrap().inverse(),
            PixelWindow::full(&k),
            RenderOutputs::default(),
        );
        let measured = sequence.load_depth(i).unwrap();
        for (exact, noisy) in view.depth_m.iter().zip(&measured.depth_m) {
            if (0.5..1.2).contains(exact) {
                seen += 1;
                if *noisy == 0.0 {
                    holes += 1;
                } else if (noisy - exact).abs() < 0.05 {
                    errors.push(f64::from((noisy - exact).abs()));
                }
            }
        }
    }
    let median = common::median(&errors);
    println!(
        "median |error| {:.2} mm, holes {:.1}%",
        median * 1e3,
        100.0 * holes as f64 / seen as f64
    );
    // σ(z) is 1.2–2.6 mm over 0.5–1.2 m, quantisation adds 0.3–1.5 mm.
    assert!(
        (0.0008..0.003).contains(&median),
        "median |error| {median} m"
    );
    let hole_fraction = holes as f64 / seen as f64;
    assert!((0.005..0.2).contains(&hole_fraction), "{hole_fraction}");
}

#[test]
fn manual_labels_are_noisy_clicks_on_every_fifth_frame() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("s");
    synth(&folder, "car", 40, false);
    let truth = read_coco(&folder.join("synthetic/true_labels.coco.json")).unwrap();
    let manual = read_coco(&folder.join("synthetic/manual_labels.coco.json")).unwrap();
    assert!(manual.annotations.iter().all(|a| (a.image_id - 1) % 5 == 0));
    assert!(manual.annotations.len() >= 6);
    let mut visible = Vec::new();
    for clicked in &manual.annotations {
        let true_one = truth
            .annotations
            .iter()
            .find(|a| a.image_id == clicked.image_id)
            .unwrap();
        for j in 0..12 {
            let (clicked, true_one) = (clicked.keypoints[j], true_one.keypoints[j]);
            assert_eq!(clicked.visibility, true_one.visibility);
            if true_one.visibility == CocoVisibility::Visible {
                let dx = clicked.x_px - true_one.x_px;
                let dy = clicked.y_px - true_one.y_px;
                visible.push(dx.hypot(dy));
            }
        }
    }
    // Rayleigh median of σ = 1.5 px: 1.77 px.
    let median = common::median(&visible);
    assert!(
        (1.2..2.5).contains(&median),
        "{median} px over {} clicks",
        visible.len()
    );
}

#[test]
fn every_class_generates_and_a_surfel_map_renders_like_the_mesh() {
    let dir = tempfile::tempdir().unwrap();
    for class in kpa::synth::classes::SYNTHETIC_CLASSES {
        let folder = dir.path().join(class);
        synth(&folder, class, 3, class == "barrier");
        let sequence = Sequence::open(&folder, &OpenOptions::default()).unwrap();
        assert!(
            sequence.problems.is_empty(),
            "{class}: {:?}",
            sequence.problems
        );
        let truth = read_coco(&folder.join("synthetic/true_labels.coco.json")).unwrap();
        let visible: usize = truth
            .annotations
            .iter()
            .map(|a| {
                a.keypoints
                    .iter()
                    .filter(|k| k.visibility == CocoVisibility::Visible)
                    .count()
            })
            .sum();
        assert!(visible > 0, "{class}: no keypoint visible in any frame");
    }
    // The barrier was written as surfels: against a mesh of the same scene, the map's
    // rendered depth agrees within 1 cm nearly everywhere.
    let folder = dir.path().join("barrier");
    let sequence = Sequence::open(
        &folder,
        &OpenOptions {
            trajectory: Some(folder.join("groundtruth.txt")),
            ..Default::default()
        },
    )
    .unwrap();
    let (map, _) = sequence.load_reconstruction().unwrap().unwrap();
    assert_eq!(map.kind, ReconstructionKind::Surfels);
    let mesh_folder = dir.path().join("barrier-mesh");
    synth(&mesh_folder, "barrier", 3, false);
    let (mesh, _) =
        kpa::io::reconstruction::read_reconstruction(&mesh_folder.join("mesh.ply")).unwrap();
    let k = sequence.intrinsics.value;
    let camera_from_world = sequence.frames[1].world_from_camera.unwrap().inverse();
    let a = render(
        &map,
        &k,
        &camera_from_world,
        PixelWindow::full(&k),
        RenderOutputs::default(),
    );
    let b = render(
        &mesh,
        &k,
        &camera_from_world,
        PixelWindow::full(&k),
        RenderOutputs::default(),
    );
    let both: Vec<(f32, f32)> = a
        .depth_m
        .iter()
        .zip(&b.depth_m)
        .filter(|(_, m)| **m > 0.0)
        .map(|(s, m)| (*s, *m))
        .collect();
    let close = both.iter().filter(|(s, m)| (s - m).abs() < 0.01).count();
    assert!(
        close as f64 > 0.95 * both.len() as f64,
        "{close} of {}",
        both.len()
    );
}

#[test]
fn the_bundled_samples_are_what_kpa_synth_writes() {
    let dir = tempfile::tempdir().unwrap();
    let samples = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_sequences");
    for (name, class, seed, surfels) in [
        ("crate-mesh", "crate", 1, false),
        ("gas-can-surfels", "gas_can", 2, true),
    ] {
        let options = SynthOptions {
            class: class.to_owned(),
            frames: 50,
            seed,
            surfels,
            width_px: 320,
            height_px: 240,
            subdivision: 1,
            camera_distance_m: kpa::synth::sequence::DEFAULT_CAMERA_DISTANCE_M,
            random_world_frame: false,
            colour_lag_s: kpa::synth::sequence::DEFAULT_COLOUR_LAG_S,
        };
        write_synthetic_sequence(&dir.path().join(name), &options, false).unwrap();
        let (fresh, committed) = (files(&dir.path().join(name)), files(&samples.join(name)));
        assert_eq!(
            fresh.keys().collect::<Vec<_>>(),
            committed.keys().collect::<Vec<_>>(),
            "{name}"
        );
        for (file, bytes) in &fresh {
            assert!(
                bytes == &committed[file],
                "{name}/{file} differs from `kpa synth` output"
            );
        }
    }
}

/// The median area of the true keypoints' boxes, as a share of the 320×240 image.
fn median_box_share(folder: &Path) -> f64 {
    let truth = read_coco(&folder.join("synthetic/true_labels.coco.json")).unwrap();
    let shares: Vec<f64> = truth
        .annotations
        .iter()
        .map(|a| a.bbox[2] * a.bbox[3] / (320.0 * 240.0))
        .collect();
    common::median(&shares)
}

#[test]
fn a_nearer_camera_loop_films_the_object_bigger_and_a_loop_through_it_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let options = |camera_distance_m: f64, surfels: bool, subdivision: usize| SynthOptions {
        class: "crate".to_owned(),
        frames: 12,
        seed: 11,
        surfels,
        width_px: 320,
        height_px: 240,
        subdivision,
        camera_distance_m,
        random_world_frame: false,
        colour_lag_s: kpa::synth::sequence::DEFAULT_COLOUR_LAG_S,
    };
    let default = dir.path().join("default");
    let close = dir.path().join("close");
    write_synthetic_sequence(&default, &options(0.95, false, 1), false).unwrap();
    write_synthetic_sequence(&close, &options(0.58, false, 1), false).unwrap();
    let (far_share, near_share) = (median_box_share(&default), median_box_share(&close));
    // Horizontal distances 0.58/0.95 of the default's, at the same heights: the eye comes
    // about 1.4 times nearer, and the box has about twice the area (1.8 times here).
    assert!(near_share > 1.5 * far_share, "{near_share} vs {far_share}");
    let error =
        write_synthetic_sequence(&dir.path().join("inside"), &options(0.4, false, 1), false)
            .unwrap_err()
            .to_string();
    assert!(
        error.contains("camera distance of 0.4 m") && error.contains("for a crate"),
        "{error}"
    );
    // A denser surfel map: 2² times the surfels.
    let sparse = dir.path().join("sparse");
    let dense = dir.path().join("dense");
    write_synthetic_sequence(&sparse, &options(0.95, true, 1), false).unwrap();
    write_synthetic_sequence(&dense, &options(0.95, true, 2), false).unwrap();
    let count = |folder: &Path| {
        let sequence = Sequence::open(folder, &OpenOptions::default()).unwrap();
        let (map, _) = sequence.load_reconstruction().unwrap().unwrap();
        assert_eq!(map.kind, ReconstructionKind::Surfels);
        map.positions_m.len() as f64
    };
    let ratio = count(&dense) / count(&sparse);
    assert!((3.8..4.2).contains(&ratio), "{ratio}");
}

#[test]
fn a_random_world_frame_moves_the_world_and_films_the_same_pictures() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, random_world_frame: bool| {
        let options = SynthOptions {
            class: "car".to_owned(),
            frames: 12,
            seed: 5,
            width_px: 320,
            height_px: 240,
            random_world_frame,
            ..SynthOptions::default()
        };
        let facts = write_synthetic_sequence(&dir.path().join(name), &options, false).unwrap();
        (dir.path().join(name), facts)
    };
    let (table, table_facts) = write("table", false);
    let (moved, moved_facts) = write("moved", true);
    let rows = |r: [[f64; 4]; 4]| {
        glam::DAffine3::from_mat4(glam::DMat4::from_cols_array_2d(&r).transpose())
    };
    assert_eq!(rows(table_facts.world_from_table), glam::DAffine3::IDENTITY);
    let world_from_table = rows(moved_facts.world_from_table);
    let turned = glam::DQuat::from_mat3(&world_from_table.matrix3)
        .angle_between(glam::DQuat::IDENTITY)
        .to_degrees();
    assert!(
        turned > 5.0 || world_from_table.translation.length() > 0.05,
        "the world frame barely moved: {world_from_table:?}"
    );
    // The keypoints and the object's pose are moved by the world's motion.
    let (a, b) = (
        read_annotation(&table.join("annotation.json")).unwrap(),
        read_annotation(&moved.join("annotation.json")).unwrap(),
    );
    for (ka, kb) in a.objects[0].keypoints.iter().zip(&b.objects[0].keypoints) {
        let expected = world_from_table.transform_point3(glam::DVec3::from_array(ka.position_m));
        assert!(
            expected.distance(glam::DVec3::from_array(kb.position_m)) < 1e-6,
            "{}",
            ka.name
        );
    }
    let object = rows(moved_facts.world_from_object);
    assert!(object.abs_diff_eq(world_from_table * rows(table_facts.world_from_object), 1e-9));
    // The cameras moved with it: the same pictures, the same true labels.
    let (ta, tb) = (
        read_coco(&table.join("synthetic/true_labels.coco.json")).unwrap(),
        read_coco(&moved.join("synthetic/true_labels.coco.json")).unwrap(),
    );
    assert_eq!(ta.annotations.len(), tb.annotations.len());
    for (x, y) in ta.annotations.iter().zip(&tb.annotations) {
        for (u, v) in x.keypoints.iter().zip(&y.keypoints) {
            assert!(
                (u.x_px - v.x_px).abs() < 1e-3 && (u.y_px - v.y_px).abs() < 1e-3,
                "{u:?} {v:?}"
            );
            assert_eq!(u.visibility, v.visibility);
        }
    }
    // And the reconstruction is the same surface, moved.
    let open = |folder: &Path| {
        let sequence = Sequence::open(folder, &OpenOptions::default()).unwrap();
        sequence.load_reconstruction().unwrap().unwrap().0
    };
    let (ra, rb) = (open(&table), open(&moved));
    assert_eq!(ra.positions_m.len(), rb.positions_m.len());
    for (p, q) in ra.positions_m.iter().zip(&rb.positions_m).step_by(97) {
        let expected = world_from_table.transform_point3(p.as_dvec3());
        assert!(expected.distance(q.as_dvec3()) < 1e-5);
    }
}
