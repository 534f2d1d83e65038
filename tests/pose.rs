//! The pose estimator: exact recovery from noise-free keypoints (weak and full
//! perspective), recovery of known shape coefficients, shape models from instances, the
//! `.dat` layout, and why confidence weights matter.

use glam::DVec3;
use kpa::model::Intrinsics;
use kpa::pose::weak_perspective::FitParams;
use kpa::pose::{ShapeModel, fit_full_perspective, fit_weak_perspective, rotation_error_rad};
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
        .map(|_| {
            [
                rng.random_range(-spread..spread),
                rng.random_range(-spread..spread),
                rng.random_range(-spread..spread),
            ]
        })
        .collect()
}

fn model(rng: &mut ChaCha8Rng, modes: usize) -> ShapeModel {
    ShapeModel {
        class: "test".to_owned(),
        keypoint_names: (0..12).map(|j| format!("k{j}")).collect(),
        mean_shape_m: random_points(rng, 12, 0.2),
        modes: (0..modes).map(|_| random_points(rng, 12, 0.02)).collect(),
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

fn project(model: &ShapeModel, c: &[f64], r: &Matrix3<f64>, t: &Vector3<f64>) -> Vec<Vector2<f64>> {
    model
        .shape(c)
        .iter()
        .map(|p| {
            let q = r * p + t;
            Vector2::new(
                CAMERA.fx_px * q.x / q.z + CAMERA.cx_px,
                CAMERA.fy_px * q.y / q.z + CAMERA.cy_px,
            )
        })
        .collect()
}

#[test]
fn weak_perspective_recovers_noise_free_poses_exactly() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let shape = model(&mut rng, 0);
    for _ in 0..10 {
        let r = random_rotation(&mut rng);
        let s = rng.random_range(200.0..800.0);
        let t = Vector2::new(
            rng.random_range(100.0..500.0),
            rng.random_range(100.0..400.0),
        );
        let points: Vec<Vector2<f64>> = shape
            .shape(&[])
            .iter()
            .map(|p| s * (r * p).xy() + t)
            .collect();
        let fit = fit_weak_perspective(
            &shape,
            &points,
            &[1.0; 12],
            &FitParams {
                shape_regularisation: 0.0,
                ..FitParams::default()
            },
        );
        let error = rotation_error_rad(&r, &fit.rotation);
        assert!(error < 1e-6, "rotation error {error} rad");
        assert!(
            (fit.scale - s).abs() < 1e-6 * s && (fit.translation - t).norm() < 1e-6,
            "{} vs {s}",
            fit.scale
        );
        assert!(fit.residual_px < 1e-6);
    }
}

#[test]
fn full_perspective_recovers_noise_free_poses_exactly() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let shape = model(&mut rng, 0);
    for _ in 0..10 {
        let r = random_rotation(&mut rng);
        let t = Vector3::new(
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
            rng.random_range(0.8..2.0),
        );
        let pixels = project(&shape, &[], &r, &t);
        let fit = fit_full_perspective(
            &shape,
            &pixels,
            &[1.0; 12],
            &CAMERA,
            &FitParams {
                shape_regularisation: 0.0,
                ..FitParams::default()
            },
        );
        let error = rotation_error_rad(&r, &fit.rotation);
        assert!(
            error < 1e-6,
            "rotation error {error} rad after {} iterations",
            fit.iterations
        );
        assert!(
            (fit.translation_m - t).norm() < 1e-6,
            "translation error {} m",
            (fit.translation_m - t).norm()
        );
    }
}

#[test]
fn known_shape_coefficients_are_recovered() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let shape = model(&mut rng, 2);
    let truth = [0.8, -0.5];
    let r = random_rotation(&mut rng);
    let t = Vector3::new(0.05, -0.03, 1.2);
    let pixels = project(&shape, &truth, &r, &t);
    let fit = fit_full_perspective(
        &shape,
        &pixels,
        &[1.0; 12],
        &CAMERA,
        &FitParams {
            shape_regularisation: 1e-12,
            ..FitParams::default()
        },
    );
    for (c, expected) in fit.coefficients.iter().zip(truth) {
        assert!(
            (c - expected).abs() < 1e-4,
            "{:?} vs {truth:?}",
            fit.coefficients
        );
    }
    assert!(rotation_error_rad(&r, &fit.rotation) < 1e-6 && (fit.translation_m - t).norm() < 1e-6);
}

#[test]
fn a_shape_model_from_instances_aligns_them_and_finds_their_modes() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let truth = model(&mut rng, 1);
    let names = truth.keypoint_names.clone();
    // Instances: the model with coefficients −1..1, each placed anywhere in its own world.
    let instances: Vec<(String, Vec<DVec3>)> = (0..6)
        .map(|i| {
            let c = -1.0 + 0.4 * f64::from(i);
            let r = random_rotation(&mut rng);
            let t = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let points = truth
                .shape(&[c])
                .iter()
                .map(|p| {
                    let q = r * p + t;
                    DVec3::new(q.x, q.y, q.z)
                })
                .collect();
            (format!("instance-{i}"), points)
        })
        .collect();
    let built = ShapeModel::from_instances("test", &names, &instances, 3).unwrap();
    // One true mode of variation: it explains (nearly) everything.
    assert_eq!(built.modes.len(), 3);
    assert!(
        built.explained_variance[0] > 0.999,
        "{:?}",
        built.explained_variance
    );
    // Every instance is the model at some coefficient, up to a rigid motion.
    for (_, points) in &instances {
        let target: Vec<Vector3<f64>> =
            points.iter().map(|p| Vector3::new(p.x, p.y, p.z)).collect();
        let mut best = f64::INFINITY;
        for step in -300..=300 {
            let shape = built.shape(&[f64::from(step) / 100.0]);
            let (r, t) = kpa::pose::linalg::weighted_procrustes(&shape, &target, &[1.0; 12]);
            let error: f64 = shape
                .iter()
                .zip(&target)
                .map(|(s, p)| (r * s + t - p).norm())
                .fold(0.0, f64::max);
            best = best.min(error);
        }
        assert!(best < 2e-3, "instance off the model by {best} m");
    }
    let single = ShapeModel::from_instances("test", &names, &instances[..1], 3).unwrap();
    assert!(single.modes.is_empty());
}

#[test]
fn the_dat_layout_round_trips() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let shape = model(&mut rng, 2);
    let dir = tempfile::tempdir().unwrap();
    shape.write(dir.path(), "gas_can").unwrap();
    let text = std::fs::read_to_string(dir.path().join("gas_can.dat")).unwrap();
    assert!(text.starts_with("12 2\n"));
    assert_eq!(text.lines().count(), 1 + 3 + 6);
    let again = ShapeModel::read(&dir.path().join("gas_can.dat")).unwrap();
    for (a, b) in again
        .mean_shape_m
        .iter()
        .flatten()
        .chain(again.modes.iter().flatten().flatten())
        .zip(
            shape
                .mean_shape_m
                .iter()
                .flatten()
                .chain(shape.modes.iter().flatten().flatten()),
        )
    {
        assert!((a - b).abs() < 1e-8);
    }
    let json = ShapeModel::read(&dir.path().join("gas_can.json")).unwrap();
    assert_eq!(json, shape);
    std::fs::write(dir.path().join("bad.dat"), "12 1\n1 2 3\n").unwrap();
    let error = ShapeModel::read(&dir.path().join("bad.dat"))
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("bad.dat")
            && error.contains("file ends before the mean shape, row 1, keypoint 3"),
        "{error}"
    );
}

#[test]
fn confidence_weights_discount_wrong_detections() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let shape = model(&mut rng, 0);
    let (mut weighted_errors, mut uniform_errors) = (Vec::new(), Vec::new());
    for _ in 0..20 {
        let r = random_rotation(&mut rng);
        let t = Vector3::new(0.0, 0.0, 1.2);
        let mut pixels = project(&shape, &[], &r, &t);
        let mut weights = vec![0.9; 12];
        for j in 0..3 {
            pixels[j] += Vector2::new(rng.random_range(-80.0..80.0), rng.random_range(-80.0..80.0));
            weights[j] = 0.05;
        }
        let params = FitParams::default();
        weighted_errors.push(rotation_error_rad(
            &r,
            &fit_full_perspective(&shape, &pixels, &weights, &CAMERA, &params).rotation,
        ));
        uniform_errors.push(rotation_error_rad(
            &r,
            &fit_full_perspective(&shape, &pixels, &[1.0; 12], &CAMERA, &params).rotation,
        ));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (w, u) = (median(&mut weighted_errors), median(&mut uniform_errors));
    println!(
        "median rotation error: weighted {:.2}°, uniform {:.2}°",
        w.to_degrees(),
        u.to_degrees()
    );
    assert!(w < 0.5 * u, "weighted {w}, uniform {u}");
}
