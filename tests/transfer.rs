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

/// Carries `class`'s keypoints from scene `seed` to scene `seed + 1000`: the mean keypoint
/// error of the best placement, metres, and whether it was trusted.
fn carry(class: &str, seed: u64, surfels: bool) -> (f64, bool, String) {
    let (from, a) = scene(class, seed, false, false);
    let (to, b) = scene(class, seed + 1000, true, surfels);
    let object: AnnotatedObject = a.annotation("a").objects.remove(0);
    let transfer = find_object(&from, &object, &to, &TransferParams::default()).unwrap();
    let Some(best) = transfer.best() else {
        return (f64::INFINITY, transfer.doubt.is_none(), "none".to_owned());
    };
    let errors: Vec<f64> = object
        .keypoints
        .iter()
        .zip(&b.keypoints_m)
        .map(|(k, (_, truth))| {
            best.scene_from_object
                .transform_point3(DVec3::from_array(k.position_m))
                .distance(*truth)
        })
        .collect();
    let words = format!(
        "fitness {:.3} rmse {:.1} mm, {} placements, voxel {:.1} mm, {} / {} points, doubt {:?}",
        best.fitness,
        best.inlier_rmse_m * 1e3,
        transfer.placements.len(),
        transfer.voxel_m * 1e3,
        transfer.object_points,
        transfer.scene_points,
        transfer.doubt.as_ref().map(ToString::to_string)
    ) + &transfer
        .placements
        .iter()
        .map(|p| format!(" [{:.3} z {:.1}]", p.fitness, p.worse_than_best_z))
        .collect::<String>();
    (
        errors.iter().sum::<f64>() / errors.len() as f64,
        transfer.doubt.is_none(),
        words,
    )
}

#[test]
fn probe_pairs() {
    let pairs: u64 = std::env::var("TRANSFER_PAIRS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    let classes = std::env::var("TRANSFER_CLASSES").unwrap_or_else(|_| "crate".to_owned());
    for class in classes.split(',') {
        for seed in 1..=pairs {
            let started = std::time::Instant::now();
            let (error, confident, words) = carry(class, seed, false);
            println!(
                "{class} {seed}: error {:.1} mm, confident {confident}, {:.2} s; {words}",
                error * 1e3,
                started.elapsed().as_secs_f64()
            );
        }
    }
}
