//! `kpa transfer`: an object's keypoints carried from one scene to others holding the same
//! object instance (another table grain, other clutter, the object turned, the world frame
//! anywhere), compared with the true keypoints of the other scene.
// Helpers in test files unwrap on purpose: an unexpected error must fail the test loudly.
#![allow(clippy::unwrap_used)]

mod common;

use glam::{DAffine3, DQuat, DVec3};
use rand::Rng;

use kpa::model::Reconstruction;
use kpa::model::annotation::AnnotatedObject;
use kpa::synth::random::{normal, stream};
use kpa::synth::scene::SyntheticScene;
use kpa::transfer::carry::{TransferParams, find_object};

/// A scene of `class` from `seed`, its world moved by a seeded rigid motion when `moved`,
/// as a surfel map when `surfels`.
fn scene(class: &str, seed: u64, moved: bool, surfels: bool) -> (Reconstruction, SyntheticScene) {
    let mut scene = SyntheticScene::new(class, &mut stream(seed, 1)).unwrap();
    if moved {
        let mut rng = stream(seed, 7);
        let q = glam::DVec4::new(
            normal(&mut rng),
            normal(&mut rng),
            normal(&mut rng),
            normal(&mut rng),
        );
        let motion = DAffine3::from_rotation_translation(
            DQuat::from_vec4(q.normalize()),
            DVec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ),
        );
        scene.move_world(motion);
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
            .map(|p| format!("[{:.3} z {:.1}]", p.fitness, p.worse_than_best_z))
            .collect::<String>(),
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
