//! `kpa transfer`: an object's keypoints carried from one scene to others holding the same
//! object instance (another table grain, other clutter, the object turned, the world frame
//! anywhere), compared with the true keypoints of the other scene.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;
#[path = "common/real_regions.rs"]
#[expect(dead_code, reason = "this test uses some of the regions")]
mod real_regions;

use std::fmt::Write as _;
use std::path::PathBuf;

use glam::{DAffine3, DQuat, DVec3};

use kpa::io::annotation::read_annotation;
use kpa::model::Reconstruction;
use kpa::model::annotation::AnnotatedObject;
use kpa::synth::random::stream;
use kpa::synth::scene::SyntheticScene;
use kpa::synth::sequence::random_world_from_table;
use kpa::transfer::carry::{TransferParams, find_object};

/// A scene of `class` from `seed`, its world moved by a seeded rigid motion when `moved`,
/// as a surfel map when `surfels`.
fn scene(class: &str, seed: u64, moved: bool, surfels: bool) -> (Reconstruction, SyntheticScene) {
    let mut scene = SyntheticScene::new(class, &mut stream(seed, 1)).unwrap();
    if moved {
        scene.move_world(random_world_from_table(&mut stream(seed, 7)));
    }
    let reconstruction = if surfels {
        kpa::synth::surfels::sample_surfels(
            &scene.reconstruction,
            |_, _| Some(0.005),
            &mut stream(seed, 6),
        )
    } else {
        scene.reconstruction.clone()
    };
    (reconstruction, scene)
}

/// What one transfer gave against the truth.
struct Outcome {
    /// Mean keypoint error of the best placement, metres (infinite without one).
    best_error_m: f64,
    /// The smallest mean keypoint error among the best and the rivals the verdict names.
    offered_error_m: f64,
    /// Whether the best placement was trusted.
    confident: bool,
    /// For the failure message.
    words: String,
}

/// Carries `class`'s keypoints from scene `seed` to scene `seed + 1000` (its world moved).
fn carry(class: &str, seed: u64, surfels: bool) -> Outcome {
    let (from, a) = scene(class, seed, false, false);
    let (to, b) = scene(class, seed + 1000, true, surfels);
    let object: AnnotatedObject = a.annotation("a").objects.remove(0);
    let params = TransferParams::default();
    let transfer = find_object(&from, &object, &to, &params).unwrap();
    let error_of = |motion: &DAffine3| {
        let errors: Vec<f64> = object
            .keypoints
            .iter()
            .zip(&b.keypoints_m)
            .map(|(k, (_, truth))| {
                motion
                    .transform_point3(DVec3::from_array(k.position_m))
                    .distance(*truth)
            })
            .collect();
        errors.iter().sum::<f64>() / errors.len() as f64
    };
    let best_error_m = transfer
        .best()
        .map_or(f64::INFINITY, |p| error_of(&p.scene_from_object));
    let offered_error_m = transfer
        .placements
        .iter()
        .enumerate()
        .filter(|(i, p)| *i == 0 || p.worse_than_best_z < params.min_better_z)
        .map(|(_, p)| error_of(&p.scene_from_object))
        .fold(f64::INFINITY, f64::min);
    let words = format!(
        "{class} seed {seed}{}: best {:.1} mm, offered {:.1} mm, {} placements {}, doubt {:?}",
        if surfels { " (surfels)" } else { "" },
        best_error_m * 1e3,
        offered_error_m * 1e3,
        transfer.placements.len(),
        transfer
            .placements
            .iter()
            .fold(String::new(), |mut text, p| {
                let _ = write!(text, "[{:.3} z {:.1}]", p.fitness, p.worse_than_best_z);
                text
            }),
        transfer.doubt.as_ref().map(ToString::to_string)
    );
    Outcome {
        best_error_m,
        offered_error_m,
        confident: transfer.doubt.is_none(),
        words,
    }
}

/// Classes with no rotation that maps their shape onto itself: a transfer must be trusted.
const ASYMMETRIC: [&str; 4] = ["gas_can", "robot", "car", "keyboard"];

#[test]
fn keypoints_carried_to_other_scenes_are_right_when_trusted_and_offered_when_not() {
    // A mesh to a mesh, and a mesh to a surfel map sampled at another density.
    let mut cases: Vec<(&str, u64, bool)> = kpa::synth::classes::SYNTHETIC_CLASSES
        .iter()
        .map(|c| (*c, 1, false))
        .collect();
    cases.extend([("gas_can", 2, true), ("car", 3, true)]);
    let mut errors_mm = Vec::new();
    for (class, seed, surfels) in cases {
        let outcome = carry(class, seed, surfels);
        println!("{}", outcome.words);
        // Nothing wrong is ever reported as trusted...
        if outcome.confident {
            assert!(outcome.best_error_m < 0.005, "{}", outcome.words);
            errors_mm.push(outcome.best_error_m * 1e3);
        }
        // ...the right placement is among those offered when the verdict is unsure...
        assert!(outcome.offered_error_m < 0.005, "{}", outcome.words);
        // ...and objects without a symmetry are placed without doubt.
        if ASYMMETRIC.contains(&class) {
            assert!(outcome.confident, "{}", outcome.words);
        }
    }
    assert!(common::median(&errors_mm) < 1.0, "{errors_mm:?}");
}

/// Three keypoints spread over the object: the first, the farthest from it, and the
/// farthest from the line through those two (indices into the keypoint list).
fn spread_triple(points: &[DVec3]) -> [usize; 3] {
    let far = |from: &dyn Fn(DVec3) -> f64| {
        (0..points.len())
            .max_by(|a, b| from(points[*a]).total_cmp(&from(points[*b])))
            .unwrap()
    };
    let a = 0;
    let b = far(&|p| p.distance(points[a]));
    let axis = (points[b] - points[a]).normalize_or_zero();
    let c = far(&|p| (p - points[a]).reject_from_normalized(axis).length());
    [a, b, c]
}

/// Where a person's click lands when aiming at `point`: up to `reach_m` off it, seeded.
fn clicked_near(point: DVec3, reach_m: f64, rng: &mut impl rand::Rng) -> DVec3 {
    let offset = DVec3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    point + offset.clamp_length_max(1.0) * reach_m
}

#[test]
fn three_clicked_point_pairs_place_the_symmetric_objects_the_search_leaves_unsure() {
    use kpa::transfer::by_points::{PointFixError, place_by_points};
    let params = TransferParams::default();
    let mut lines = Vec::new();
    for (class, seed) in [
        ("crate", 11),
        ("barrier", 12),
        ("czech_hedgehog", 13),
        ("barrel", 14),
    ] {
        let (from, a) = scene(class, seed, false, false);
        let (to, b) = scene(class, seed + 1000, true, false);
        let object: AnnotatedObject = a.annotation("a").objects.remove(0);
        let there: Vec<DVec3> = a.keypoints_m.iter().map(|(_, p)| *p).collect();
        let here: Vec<DVec3> = b.keypoints_m.iter().map(|(_, p)| *p).collect();
        // Clicks a centimetre off the corners meant, on both surfaces.
        let mut rng = stream(seed, 21);
        let triple = spread_triple(&there);
        let there_clicked: Vec<DVec3> = triple
            .iter()
            .map(|i| clicked_near(there[*i], 0.01, &mut rng))
            .collect();
        let here_clicked: Vec<DVec3> = triple
            .iter()
            .map(|i| clicked_near(here[*i], 0.01, &mut rng))
            .collect();
        let started = std::time::Instant::now();
        let found =
            place_by_points(&from, &object, &to, &there_clicked, &here_clicked, &params).unwrap();
        let seconds = started.elapsed().as_secs_f64();
        let motion = found.placement.scene_from_object;
        let error_m = there
            .iter()
            .zip(&here)
            .map(|(t, h)| motion.transform_point3(*t).distance(*h))
            .sum::<f64>()
            / there.len() as f64;
        let line = format!(
            "{class}: keypoints {:.1} mm from the truth, fitness {:.2}, clicks agree {:.1} mm \
             RMS, ICP moved {:.1} mm, {seconds:.2} s",
            1e3 * error_m,
            found.placement.fitness,
            1e3 * found.pairs_rms_m,
            1e3 * found.icp_moved_m
        );
        println!("{line}");
        assert_eq!(found.placement.point_pairs, 3);
        assert!(found.placement.fitness >= params.min_fitness, "{line}");
        // A barrel turned about its axis fits as well by any angle: ICP keeps the clicks'
        // turn there, a centimetre off at most; every other class is pinned down.
        let allowed_m = if class == "barrel" { 0.012 } else { 0.005 };
        assert!(error_m < allowed_m, "{line}");
        lines.push(line);

        // Clicks that cannot place it are refused with the reason.
        let too_few = place_by_points(
            &from,
            &object,
            &to,
            &there_clicked[..2],
            &here_clicked[..2],
            &params,
        );
        assert!(
            matches!(too_few, Err(PointFixError::TooFew(2))),
            "{too_few:?}"
        );
        let unpaired = place_by_points(
            &from,
            &object,
            &to,
            &there_clicked,
            &here_clicked[..2],
            &params,
        );
        assert!(
            matches!(unpaired, Err(PointFixError::Unpaired { here: 2, there: 3 })),
            "{unpaired:?}"
        );
        let on_a_line = [
            there[triple[0]],
            there[triple[1]],
            there[triple[0]].lerp(there[triple[1]], 0.5),
        ];
        let refused = place_by_points(&from, &object, &to, &on_a_line, &here_clicked, &params);
        assert!(
            matches!(
                refused,
                Err(PointFixError::OnALine {
                    surface: "there",
                    ..
                })
            ),
            "{refused:?}"
        );
        // A third click 15 cm off, away from the others: no rigid motion fits all three.
        let centre = (here_clicked[0] + here_clicked[1] + here_clicked[2]) / 3.0;
        let mut astray = here_clicked.clone();
        let outward = (astray[2] - centre).normalize_or_zero();
        astray[2] += outward * 0.15;
        let refused = place_by_points(&from, &object, &to, &there_clicked, &astray, &params);
        assert!(
            matches!(refused, Err(PointFixError::Mismatch { .. })),
            "{class}: {refused:?}"
        );
    }
}

/// Mean distance of `from`'s keypoints moved by `motion` from `truth`, metres.
fn keypoint_error_m(motion: &DAffine3, from: &[(String, DVec3)], truth: &[(String, DVec3)]) -> f64 {
    from.iter()
        .zip(truth)
        .map(|((_, p), (_, t))| motion.transform_point3(*p).distance(*t))
        .sum::<f64>()
        / from.len() as f64
}

#[test]
fn a_second_copy_in_the_scene_is_offered_beside_the_first_and_never_trusted_away() {
    use kpa::synth::variants::add_copy;
    let params = TransferParams::default();
    for (class, seed) in [
        ("gas_can", 31),
        ("robot", 32),
        ("car", 33),
        ("keyboard", 34),
    ] {
        let (from, a) = scene(class, seed, false, false);
        let (_, mut b) = scene(class, seed + 1000, true, false);
        // The same object again, turned, standing on the floor beside the table.
        let copy = add_copy(
            &mut b,
            DAffine3::from_rotation_translation(
                DQuat::from_rotation_z(1.0),
                DVec3::new(1.2, 0.9, -f64::from(kpa::synth::scene::TABLE_HEIGHT_M)),
            ),
        );
        let object: AnnotatedObject = a.annotation("a").objects.remove(0);
        let transfer = find_object(&from, &object, &b.reconstruction, &params).unwrap();
        // Both copies are offered: each is placed by one of the well-fitting placements.
        let nearest_m = |truth: &[(String, DVec3)]| {
            transfer
                .placements
                .iter()
                .filter(|p| p.fitness >= params.min_fitness)
                .map(|p| keypoint_error_m(&p.scene_from_object, &a.keypoints_m, truth))
                .fold(f64::INFINITY, f64::min)
        };
        let (to_first, to_copy) = (nearest_m(&b.keypoints_m), nearest_m(&copy));
        let words = format!(
            "{class}: nearest fitting placement {:.1} mm from the first copy and {:.1} mm from \
             the second, fitness {:?}, doubt {:?}",
            1e3 * to_first,
            1e3 * to_copy,
            transfer
                .placements
                .iter()
                .map(|p| (p.fitness * 100.0).round())
                .collect::<Vec<_>>(),
            transfer.doubt.as_ref().map(ToString::to_string)
        );
        println!("{words}");
        for p in &transfer.placements {
            println!(
                "  fitness {:.3} rmse {:.2} mm z {:.1}: {:.1} mm from the first, {:.1} mm from the copy",
                p.fitness,
                1e3 * p.inlier_rmse_m,
                p.worse_than_best_z,
                1e3 * keypoint_error_m(&p.scene_from_object, &a.keypoints_m, &b.keypoints_m),
                1e3 * keypoint_error_m(&p.scene_from_object, &a.keypoints_m, &copy)
            );
        }
        assert!(
            matches!(
                transfer.doubt,
                Some(
                    kpa::transfer::carry::Doubt::SeveralCopies { .. }
                        | kpa::transfer::carry::Doubt::Ambiguous { .. }
                )
            ),
            "{words}"
        );
        assert!(to_first < 0.005 && to_copy < 0.005, "{words}");
    }
}

#[test]
fn an_object_reconstructed_from_one_side_only_is_still_found() {
    use kpa::synth::variants::seen_from_one_side;
    let params = TransferParams::default();
    let (mut trusted, mut found, mut cases, mut failures) = (0, 0, 0, Vec::new());
    for class in kpa::synth::classes::SYNTHETIC_CLASSES {
        for seed in [41, 42] {
            let (from, a) = scene(class, seed, false, false);
            let (_, mut b) = scene(class, seed + 1000, true, false);
            let turn = 0.7 * seed as f64;
            let kept = seen_from_one_side(&mut b, DVec3::new(turn.cos(), turn.sin(), 0.0));
            let object: AnnotatedObject = a.annotation("a").objects.remove(0);
            let transfer = find_object(&from, &object, &b.reconstruction, &params).unwrap();
            let error_of = |p: &kpa::transfer::register::Placement| {
                keypoint_error_m(&p.scene_from_object, &a.keypoints_m, &b.keypoints_m)
            };
            let best_m = transfer.best().map_or(f64::INFINITY, error_of);
            let offered_m = transfer
                .placements
                .iter()
                .enumerate()
                .filter(|(i, p)| *i == 0 || p.worse_than_best_z < params.min_better_z)
                .map(|(_, p)| error_of(p))
                .fold(f64::INFINITY, f64::min);
            let words = format!(
                "{class} seed {seed}: {:.0}% of its surface reconstructed, best {:.1} mm \
                 (fitness {:.2}), offered {:.1} mm, doubt {:?}",
                100.0 * kept,
                1e3 * best_m,
                transfer.best().map_or(0.0, |p| p.fitness),
                1e3 * offered_m,
                transfer.doubt.as_ref().map(ToString::to_string)
            );
            println!("{words}");
            cases += 1;
            if transfer.doubt.is_none() {
                trusted += 1;
                if best_m >= 0.005 {
                    failures.push(format!("trusted but wrong: {words}"));
                }
            }
            if offered_m < 0.005 {
                found += 1;
            } else if ASYMMETRIC.contains(&class) {
                failures.push(words);
            }
        }
    }
    println!(
        "{trusted} of {cases} one-sided reconstructions trusted, the right placement offered \
         in {found}"
    );
    // Nothing wrong is trusted, an object without a symmetry is always found; a symmetric
    // one may go unfound (a barrel's bung cut away leaves a circle of placements), and
    // is then placed by three points.
    assert!(failures.is_empty(), "{failures:#?}");
    assert!(
        found >= 12,
        "the right placement offered in only {found} of {cases}"
    );
}

/// Writes `kpa synth` sequences of `class`: scene `seed`, and another scene of the same
/// object in a moved world, whose own (true) annotation is set aside as `truth.json`.
fn synth_pair(dir: &std::path::Path, class: &str, seed: u64) -> (PathBuf, PathBuf) {
    let write = |name: &str, seed: u64, random_world_frame: bool| {
        let folder = dir.join(name);
        let options = kpa::synth::sequence::SynthOptions {
            class: class.to_owned(),
            frames: 2,
            seed,
            width_px: 64,
            height_px: 48,
            random_world_frame,
            ..kpa::synth::sequence::SynthOptions::default()
        };
        kpa::synth::sequence::write_synthetic_sequence(&folder, &options, false).unwrap();
        folder
    };
    let a = write(&format!("{class}-a"), seed, false);
    let b = write(&format!("{class}-b"), seed + 1000, true);
    std::fs::rename(b.join("annotation.json"), b.join("truth.json")).unwrap();
    (a, b)
}

#[test]
fn kpa_transfer_writes_trusted_placements_refuses_to_overwrite_and_holds_back_unsure_ones() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = synth_pair(dir.path(), "gas_can", 4);
    let (a_str, b_str) = (a.to_str().unwrap(), b.to_str().unwrap());
    let output = common::kpa(&["transfer", "--from", a_str, "--to", b_str]);
    let text = common::said(&output);
    assert!(output.status.success(), "{text}");
    assert!(
        text.contains("confident") && !text.contains("NOT confident"),
        "{text}"
    );
    let written = read_annotation(&b.join("annotation.json")).unwrap();
    let truth = read_annotation(&b.join("truth.json")).unwrap();
    let (carried, true_object) = (&written.objects[0], &truth.objects[0]);
    assert_eq!(carried.instance, true_object.instance);
    for (k, t) in carried.keypoints.iter().zip(&true_object.keypoints) {
        assert_eq!(k.name, t.name);
        let error = DVec3::from_array(k.position_m).distance(DVec3::from_array(t.position_m));
        assert!(error < 0.003, "{}: {error} m", k.name);
    }
    // The object says where it came from and how well it fits.
    let record = &carried.extra["transfer"];
    assert_eq!(record["confident"], serde_json::Value::Bool(true));
    assert!(record["fitness"].as_f64().unwrap() > 0.9, "{record}");
    assert!(
        record["from"].as_str().unwrap().ends_with("gas_can-a"),
        "{record}"
    );
    // A second run finds the object there and refuses; --force replaces it.
    let again = common::kpa(&["transfer", "--from", a_str, "--to", b_str]);
    common::fails_saying(&again, &["already has object", "--force"]);
    let forced = common::kpa(&["transfer", "--from", a_str, "--to", b_str, "--force"]);
    assert!(forced.status.success(), "{}", common::said(&forced));
    assert_eq!(
        read_annotation(&b.join("annotation.json"))
            .unwrap()
            .objects
            .len(),
        1
    );

    // A symmetric crate: not trusted, nothing written unless asked for.
    let (a, b) = synth_pair(dir.path(), "crate", 1);
    let (a_str, b_str) = (a.to_str().unwrap(), b.to_str().unwrap());
    let output = common::kpa(&["transfer", "--from", a_str, "--to", b_str]);
    let text = common::said(&output);
    assert!(output.status.success(), "{text}");
    assert!(
        text.contains("NOT confident") && text.contains("symmetric"),
        "{text}"
    );
    assert!(text.contains("1 of 1 need a look"), "{text}");
    assert!(!b.join("annotation.json").exists());
    let output = common::kpa(&["transfer", "--from", a_str, "--to", b_str, "--write-unsure"]);
    assert!(output.status.success(), "{}", common::said(&output));
    let written = read_annotation(&b.join("annotation.json")).unwrap();
    let record = &written.objects[0].extra["transfer"];
    assert_eq!(record["confident"], serde_json::Value::Bool(false));
    assert!(
        record["doubt"].as_str().unwrap().contains("symmetric"),
        "{record}"
    );
}

#[test]
fn kpa_transfer_names_the_file_when_the_source_has_no_annotation_or_several_objects() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = synth_pair(dir.path(), "robot", 1);
    let (a_str, b_str) = (a.to_str().unwrap(), b.to_str().unwrap());
    // The target has no annotation: carrying from it names its missing file.
    let output = common::kpa(&["transfer", "--from", b_str, "--to", a_str]);
    common::fails_saying(&output, &["robot-b", "annotation.json"]);
    // Two objects in the source: --instance chooses, and a wrong name lists them.
    let mut annotation = read_annotation(&a.join("annotation.json")).unwrap();
    let mut second = annotation.objects[0].clone();
    second.instance = "robot-2".to_owned();
    annotation.objects.push(second);
    kpa::io::annotation::write_annotation(&a.join("annotation.json"), &annotation).unwrap();
    let output = common::kpa(&["transfer", "--from", a_str, "--to", b_str]);
    common::fails_saying(&output, &["2 objects", "robot-1, robot-2", "--instance"]);
    let output = common::kpa(&[
        "transfer",
        "--from",
        a_str,
        "--instance",
        "nope",
        "--to",
        b_str,
    ]);
    common::fails_saying(&output, &["no object \"nope\"", "robot-1, robot-2"]);
}

/// The shared RealSense recording's desk regions, carried from its reconstruction to a
/// copy of it moved by a known rigid motion and cropped to another part of the desk.
#[test]
fn regions_of_the_real_tabletop_are_carried_to_a_moved_and_cropped_copy_of_it() {
    let Some(path) = common::shared_data("apc-tabletop-realsense") else {
        return;
    };
    let sequence =
        kpa::io::sequence::Sequence::open(&path, &kpa::io::sequence::OpenOptions::default())
            .unwrap();
    let (mesh, _) = sequence.load_reconstruction().unwrap().unwrap();
    let motion = DAffine3::from_rotation_translation(
        DQuat::from_euler(glam::EulerRot::ZYX, 2.4, -0.5, 0.9),
        DVec3::new(-0.7, 1.3, 0.25),
    );
    // Another part of the desk: everything left of the median vertex is cut away (x in
    // the recording's frame).
    let xs: Vec<f64> = mesh.positions_m.iter().map(|p| f64::from(p.x)).collect();
    let cut_x = common::median(&xs);
    let kept: Vec<[u32; 3]> = mesh
        .triangles
        .iter()
        .filter(|t| {
            t.iter()
                .all(|&i| f64::from(mesh.positions_m[i as usize].x) > cut_x)
        })
        .copied()
        .collect();
    println!(
        "the copy keeps {} of {} triangles",
        kept.len(),
        mesh.triangles.len()
    );
    let mut copy = mesh.clone();
    copy.triangles = kept;
    for p in &mut copy.positions_m {
        *p = motion.transform_point3(p.as_dvec3()).as_vec3();
    }
    for n in &mut copy.normals {
        *n = motion.transform_vector3(n.as_dvec3()).as_vec3();
    }
    let mut carried = 0;
    for (name, rect) in real_regions::REALSENSE_OBJECTS {
        let (region_lo, region_hi) =
            kpa::review::reference_check::region_seen_m(&sequence, 0, rect).unwrap();
        if region_lo.x < cut_x {
            println!("{name}: cut away in the copy");
            continue;
        }
        let object = kpa::review::reference_check::region_annotation(name, region_lo, region_hi)
            .objects
            .remove(0);
        let transfer = find_object(&mesh, &object, &copy, &TransferParams::default()).unwrap();
        let best = transfer.best().unwrap();
        let errors: Vec<f64> = object
            .keypoints
            .iter()
            .map(|k| {
                let p = DVec3::from_array(k.position_m);
                best.scene_from_object
                    .transform_point3(p)
                    .distance(motion.transform_point3(p))
            })
            .collect();
        let error = errors.iter().sum::<f64>() / errors.len() as f64;
        println!(
            "{name}: {:.2} mm, fitness {:.3}, {:.1} mm RMS, doubt {:?}",
            error * 1e3,
            best.fitness,
            best.inlier_rmse_m * 1e3,
            transfer.doubt.as_ref().map(ToString::to_string)
        );
        if transfer.doubt.is_none() {
            assert!(error < 0.005, "{name}: {error} m off, reported as trusted");
            carried += 1;
        }
    }
    assert!(carried >= 2, "only {carried} regions carried with trust");
}
