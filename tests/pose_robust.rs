//! The robust pose fits: with up to 30% gross outliers among noise-free keypoints (uniform
//! confidence, so only the geometry can tell), the pose comes back exactly and the outliers
//! are named; with none, nothing is called an outlier; with Gaussian noise beside wrong
//! detections, the right keypoints are not called wrong.

use kpa::model::Intrinsics;
use kpa::pose::weak_perspective::FitParams;
use kpa::pose::{
    RobustParams, ShapeModel, fit_full_perspective_robust, fit_weak_perspective_robust,
    rotation_error_rad,
};
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CAMERA: Intrinsics = Intrinsics {
    fx_px: 528.0,
    fy_px: 528.0,
    cx_px: 319.5,
    cy_px: 239.5,
    width_px: 640,
    height_px: 480,
};

fn random_points(rng: &mut ChaCha8Rng, n: usize, spread: f64) -> Vec<[f64; 3]> {
    (0..n)
        .map(|_| std::array::from_fn(|_| rng.random_range(-spread..spread)))
        .collect()
}

fn model(rng: &mut ChaCha8Rng, keypoints: usize, modes: usize) -> ShapeModel {
    ShapeModel {
        class: "test".to_owned(),
        keypoint_names: (0..keypoints).map(|j| format!("k{j}")).collect(),
        mean_shape_m: random_points(rng, keypoints, 0.2),
        modes: (0..modes)
            .map(|_| random_points(rng, keypoints, 0.02))
            .collect(),
        explained_variance: Vec::new(),
        instances: Vec::new(),
        world_from_object: None,
    }
}

fn random_rotation(rng: &mut ChaCha8Rng) -> Matrix3<f64> {
    let axis = nalgebra::Unit::new_normalize(Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    ));
    Rotation3::from_axis_angle(&axis, rng.random_range(0.0..3.0)).into_inner()
}

/// Moves `count` keypoints by 30–120 px in a random direction; returns their indices.
fn corrupt(rng: &mut ChaCha8Rng, pixels: &mut [Vector2<f64>], count: usize) -> Vec<usize> {
    let mut chosen: Vec<usize> = Vec::new();
    while chosen.len() < count {
        let j = rng.random_range(0..pixels.len());
        if !chosen.contains(&j) {
            chosen.push(j);
        }
    }
    for &j in &chosen {
        let angle = rng.random_range(0.0..std::f64::consts::TAU);
        let distance = rng.random_range(30.0..120.0);
        pixels[j] += distance * Vector2::new(angle.cos(), angle.sin());
    }
    chosen.sort_unstable();
    chosen
}

const EXACT: FitParams = FitParams {
    shape_regularisation: 0.0,
    max_iterations: 1000,
    tolerance: 1e-14,
};

#[test]
fn the_full_perspective_fit_recovers_the_pose_exactly_with_30_percent_gross_outliers() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    // (keypoints, modes, wrong): 30%, and 4 of 11 (36%), where 4 of the 7 keypoints a
    // right subset leaves out are wrong.
    for (keypoints, modes, wrong_count) in
        [(10, 0, 3), (12, 0, 3), (12, 2, 3), (8, 0, 2), (11, 0, 4)]
    {
        let shape = model(&mut rng, keypoints, modes);
        for trial in 0..10 {
            let c: Vec<f64> = (0..modes).map(|_| rng.random_range(-1.0..1.0)).collect();
            let r = random_rotation(&mut rng);
            let t = Vector3::new(
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.2..0.2),
                rng.random_range(0.8..2.0),
            );
            let mut pixels: Vec<Vector2<f64>> = shape
                .shape(&c)
                .iter()
                .map(|p| {
                    let q = r * p + t;
                    Vector2::new(
                        CAMERA.fx_px * q.x / q.z + CAMERA.cx_px,
                        CAMERA.fy_px * q.y / q.z + CAMERA.cy_px,
                    )
                })
                .collect();
            let wrong = corrupt(&mut rng, &mut pixels, wrong_count);
            let weights = vec![1.0; keypoints];
            let robust = fit_full_perspective_robust(
                &shape,
                &pixels,
                &weights,
                &CAMERA,
                &EXACT,
                &RobustParams::default(),
            );
            let error = rotation_error_rad(&r, &robust.fit.rotation);
            let moved = (robust.fit.translation_m - t).norm();
            assert!(
                error < 1e-6 && moved < 1e-6,
                "{keypoints} keypoints, {modes} modes, trial {trial}: {error} rad, {moved} m"
            );
            assert_eq!(robust.outliers, wrong, "trial {trial}");
        }
    }
}

#[test]
fn the_weak_perspective_fit_recovers_the_pose_exactly_with_30_percent_gross_outliers() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for (keypoints, modes) in [(10, 0), (12, 0), (12, 2)] {
        let shape = model(&mut rng, keypoints, modes);
        for trial in 0..10 {
            let c: Vec<f64> = (0..modes).map(|_| rng.random_range(-1.0..1.0)).collect();
            let r = random_rotation(&mut rng);
            let s = rng.random_range(300.0..800.0);
            let t = Vector2::new(
                rng.random_range(100.0..500.0),
                rng.random_range(100.0..400.0),
            );
            let mut pixels: Vec<Vector2<f64>> = shape
                .shape(&c)
                .iter()
                .map(|p| s * (r * p).xy() + t)
                .collect();
            let wrong = corrupt(&mut rng, &mut pixels, keypoints * 3 / 10);
            let robust = fit_weak_perspective_robust(
                &shape,
                &pixels,
                &vec![1.0; keypoints],
                &EXACT,
                &RobustParams::default(),
            );
            let error = rotation_error_rad(&r, &robust.fit.rotation);
            assert!(
                error < 1e-6
                    && (robust.fit.scale - s).abs() < 1e-6 * s
                    && (robust.fit.translation - t).norm() < 1e-6,
                "{keypoints} keypoints, {modes} modes, trial {trial}: {error} rad, scale {} vs {s}",
                robust.fit.scale
            );
            assert_eq!(robust.outliers, wrong, "trial {trial}");
        }
    }
}

#[test]
fn noisy_keypoints_without_wrong_ones_have_no_outliers_and_the_plain_fit() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let shape = model(&mut rng, 12, 0);
    let mut false_outliers = 0;
    for _ in 0..20 {
        let r = random_rotation(&mut rng);
        let t = Vector3::new(0.05, -0.03, 1.3);
        let pixels: Vec<Vector2<f64>> = shape
            .shape(&[])
            .iter()
            .map(|p| {
                let q = r * p + t;
                Vector2::new(
                    CAMERA.fx_px * q.x / q.z + CAMERA.cx_px + rng.random_range(-2.0..2.0),
                    CAMERA.fy_px * q.y / q.z + CAMERA.cy_px + rng.random_range(-2.0..2.0),
                )
            })
            .collect();
        let weights = vec![1.0; 12];
        let robust = fit_full_perspective_robust(
            &shape,
            &pixels,
            &weights,
            &CAMERA,
            &FitParams::default(),
            &RobustParams::default(),
        );
        let plain = kpa::pose::fit_full_perspective(
            &shape,
            &pixels,
            &weights,
            &CAMERA,
            &FitParams::default(),
        );
        false_outliers += robust.outliers.len();
        assert!(
            rotation_error_rad(&plain.rotation, &robust.fit.rotation) < 1e-6,
            "the same minimum as the plain fit: {} rad apart, outliers {:?}",
            rotation_error_rad(&plain.rotation, &robust.fit.rotation),
            robust.outliers
        );
        assert!(
            robust.scale_px >= 1.0 && robust.scale_px < 2.0,
            "{}",
            robust.scale_px
        );
    }
    assert_eq!(false_outliers, 0);
}

#[test]
fn right_keypoints_with_gaussian_noise_are_not_called_wrong_beside_wrong_ones() {
    // σ comes from the few keypoints of one object and often comes out low; judging a
    // right keypoint by a Gaussian of that estimate called right ones 4-5 px off wrong.
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let shape = model(&mut rng, 10, 0);
    let (mut right_called_wrong, mut right_keypoints, mut wrong_missed) = (0, 0, 0);
    for _ in 0..100 {
        let r = random_rotation(&mut rng);
        let t = Vector3::new(0.05, -0.03, 1.3);
        let mut pixels: Vec<Vector2<f64>> = shape
            .shape(&[])
            .iter()
            .map(|p| {
                let q = r * p + t;
                Vector2::new(
                    CAMERA.fx_px * q.x / q.z + CAMERA.cx_px + 2.0 * normal(&mut rng),
                    CAMERA.fy_px * q.y / q.z + CAMERA.cy_px + 2.0 * normal(&mut rng),
                )
            })
            .collect();
        let wrong = corrupt(&mut rng, &mut pixels, 2);
        let robust = fit_full_perspective_robust(
            &shape,
            &pixels,
            &[1.0; 10],
            &CAMERA,
            &FitParams::default(),
            &RobustParams::default(),
        );
        wrong_missed += wrong
            .iter()
            .filter(|j| !robust.outliers.contains(j))
            .count();
        right_called_wrong += robust
            .outliers
            .iter()
            .filter(|j| !wrong.contains(j))
            .count();
        right_keypoints += 10 - wrong.len();
    }
    println!(
        "{right_called_wrong} of {right_keypoints} right keypoints called wrong, \
         {wrong_missed} of 200 wrong ones missed"
    );
    assert!(
        wrong_missed <= 4,
        "{wrong_missed} of 200 wrong keypoints missed"
    );
    assert!(
        right_called_wrong * 200 <= right_keypoints,
        "{right_called_wrong} of {right_keypoints}"
    );
}

/// A standard normal draw (Box–Muller).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = rng.random_range(f64::EPSILON..1.0);
    let v: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}
