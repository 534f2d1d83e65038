//! The pose estimator on exported labels of synthetic sequences with true poses: the true
//! keypoints of every frame with 2 px noise, and a share of them replaced by wrong
//! detections anywhere in the object's box given low confidence (0.1 against 0.9), as a
//! detector would produce; the model is the export's shape model. Median rotation and
//! translation errors of the plain and the robust fit, with confidence weights and with
//! uniform weights, beside a reimplementation of OpenCV's `solvePnPRansac` (RANSAC +
//! EPnP with its defaults, `support/ransac_epnp.rs`) and the floor: the plain fit to the
//! right detections alone, as if the wrong ones were known. An image without a pose
//! counts as an infinite error. Then the time per image.
//! `cargo bench --bench pose`.

#[path = "support/ransac_epnp.rs"]
mod ransac_epnp;

use std::time::Instant;

use kpa::export::format::Formats;
use kpa::export::run::{ExportOptions, export_sequences};
use kpa::io::coco::read_coco;
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::model::Intrinsics;
use kpa::pose::weak_perspective::FitParams;
use kpa::pose::{
    RobustParams, ShapeModel, fit_full_perspective, fit_full_perspective_robust, rotation_error_rad,
};
use kpa::synth::random::{normal, stream};
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::Rng;

fn median(mut values: Vec<f64>) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// One image's detections with its true pose.
struct Case {
    pixels: Vec<Vector2<f64>>,
    confidence: Vec<f64>,
    labelled: Vec<bool>,
    true_rotation: Matrix3<f64>,
    true_translation: Vector3<f64>,
}

/// The ways of fitting compared.
const METHODS: [&str; 6] = [
    "floor: kpa on the right detections only",
    "kpa, confidence",
    "kpa robust, confidence",
    "kpa, uniform",
    "kpa robust, uniform",
    "RANSAC+EPnP (OpenCV defaults), uniform",
];

fn fit(
    method: usize,
    case: &Case,
    model: &ShapeModel,
    k: &Intrinsics,
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let uniform: Vec<f64> = case
        .labelled
        .iter()
        .map(|l| f64::from(u8::from(*l)))
        .collect();
    let params = FitParams::default();
    let robust = RobustParams::default();
    match method {
        0 => {
            let right: Vec<f64> = case
                .confidence
                .iter()
                .map(|c| f64::from(u8::from(*c > 0.5)))
                .collect();
            let f = fit_full_perspective(model, &case.pixels, &right, k, &params);
            Some((f.rotation, f.translation_m))
        }
        1 => {
            let f = fit_full_perspective(model, &case.pixels, &case.confidence, k, &params);
            Some((f.rotation, f.translation_m))
        }
        2 => {
            let f = fit_full_perspective_robust(
                model,
                &case.pixels,
                &case.confidence,
                k,
                &params,
                &robust,
            )
            .fit;
            Some((f.rotation, f.translation_m))
        }
        3 => {
            let f = fit_full_perspective(model, &case.pixels, &uniform, k, &params);
            Some((f.rotation, f.translation_m))
        }
        4 => {
            let f =
                fit_full_perspective_robust(model, &case.pixels, &uniform, k, &params, &robust).fit;
            Some((f.rotation, f.translation_m))
        }
        _ => ransac_epnp::solve_pnp_ransac(model, &case.pixels, &case.labelled, k, 7),
    }
}

/// EPnP on exact correspondences must give the pose back: a check of the baseline.
fn check_baseline() {
    let k = Intrinsics {
        fx_px: 528.0,
        fy_px: 528.0,
        cx_px: 319.5,
        cy_px: 239.5,
        width_px: 640,
        height_px: 480,
    };
    let mut rng = stream(3, 3);
    let world: Vec<Vector3<f64>> = (0..8)
        .map(|_| {
            Vector3::new(
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.2..0.2),
            )
        })
        .collect();
    let r = nalgebra::Rotation3::from_euler_angles(0.4, -0.7, 1.9).into_inner();
    let t = Vector3::new(0.1, -0.05, 1.1);
    let pixels: Vec<Vector2<f64>> = world
        .iter()
        .map(|p| {
            let q = r * p + t;
            Vector2::new(k.fx_px * q.x / q.z + k.cx_px, k.fy_px * q.y / q.z + k.cy_px)
        })
        .collect();
    let (fitted_r, fitted_t) =
        ransac_epnp::epnp(&world, &pixels, &k).expect("EPnP on exact points");
    let (rotation, translation) = (rotation_error_rad(&r, &fitted_r), (fitted_t - t).norm());
    assert!(
        rotation < 1e-6 && translation < 1e-6,
        "EPnP: {rotation} rad, {translation} m"
    );
}

/// Each annotated frame's detections: true keypoints with 2 px noise, a share of them
/// replaced by wrong ones in the object's box (confidence 0.1 against 0.9).
fn cases_of(
    labels: &kpa::io::coco::CocoDataset,
    truth: &Sequence,
    world_from_object: glam::DAffine3,
    wrong_fraction: f64,
) -> Vec<Case> {
    let mut rng = stream(9, 1);
    let mut cases = Vec::new();
    for annotation in &labels.annotations {
        let frame = (annotation.image_id - 1) as usize;
        let camera_from_object = truth.frames[frame]
            .world_from_camera
            .expect("pose")
            .inverse()
            * world_from_object;
        let m = camera_from_object.matrix3;
        let true_rotation = Matrix3::new(
            m.x_axis.x, m.y_axis.x, m.z_axis.x, m.x_axis.y, m.y_axis.y, m.z_axis.y, m.x_axis.z,
            m.y_axis.z, m.z_axis.z,
        );
        let true_translation = Vector3::from(camera_from_object.translation.to_array());
        let [bx, by, bw, bh] = annotation.bbox;
        let mut case = Case {
            pixels: Vec::new(),
            confidence: Vec::new(),
            labelled: Vec::new(),
            true_rotation,
            true_translation,
        };
        for kp in &annotation.keypoints {
            if !kp.visibility.labelled() {
                case.pixels.push(Vector2::zeros());
                case.confidence.push(0.0);
                case.labelled.push(false);
            } else if rng.random::<f64>() < wrong_fraction {
                case.pixels.push(Vector2::new(
                    bx + bw * rng.random::<f64>(),
                    by + bh * rng.random::<f64>(),
                ));
                case.confidence.push(0.1);
                case.labelled.push(true);
            } else {
                case.pixels.push(Vector2::new(
                    kp.x_px + 2.0 * normal(&mut rng),
                    kp.y_px + 2.0 * normal(&mut rng),
                ));
                case.confidence.push(0.9);
                case.labelled.push(true);
            }
        }
        if case.labelled.iter().filter(|l| **l).count() >= 6 {
            cases.push(case);
        }
    }
    cases
}

fn main() {
    check_baseline();
    let dir = std::env::temp_dir().join(format!("kpa-pose-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut rows = Vec::new();
    // Per scenario and method, the errors of every class pooled.
    let mut pooled: Vec<[(Vec<f64>, Vec<f64>); METHODS.len()]> =
        vec![std::array::from_fn(|_| (Vec::new(), Vec::new())); 2];
    let mut timings: Vec<Vec<f64>> = vec![Vec::new(); METHODS.len()];
    for class in ["crate", "gas_can", "car", "robot"] {
        let folder = dir.join(class);
        let options = SynthOptions {
            class: class.to_owned(),
            frames: 60,
            seed: 5,
            ..SynthOptions::default()
        };
        write_synthetic_sequence(&folder, &options, false).expect("synthesise");
        let export = ExportOptions {
            quiet: true,
            formats: Formats::parse("coco,shape-model").expect("formats"),
            ..ExportOptions::default()
        };
        export_sequences(std::slice::from_ref(&folder), &export)
            .remove(0)
            .expect("export");
        let model = ShapeModel::read(&folder.join(format!("labels/shape_model/{class}-1.json")))
            .expect("model");
        let world_from_object = {
            let r = model.world_from_object.expect("object frame");
            glam::DAffine3::from_mat4(glam::DMat4::from_cols_array_2d(&r).transpose())
        };
        let truth = Sequence::open(
            &folder,
            &OpenOptions {
                trajectory: Some(folder.join("groundtruth.txt")),
                ..Default::default()
            },
        )
        .expect("open");
        let k = truth.intrinsics.value;
        let labels = read_coco(&folder.join("synthetic/true_labels.coco.json")).expect("truth");
        for (scenario, wrong_fraction) in [0.1, 0.2].into_iter().enumerate() {
            let cases = cases_of(&labels, &truth, world_from_object, wrong_fraction);
            for (method, name) in METHODS.iter().enumerate() {
                let (mut rotation, mut translation) = (Vec::new(), Vec::new());
                let mut failed = 0;
                for case in &cases {
                    let start = Instant::now();
                    let pose = fit(method, case, &model, &k);
                    timings[method].push(start.elapsed().as_secs_f64());
                    let (r, t) = pose.map_or((f64::INFINITY, f64::INFINITY), |(r, t)| {
                        (
                            rotation_error_rad(&case.true_rotation, &r).to_degrees(),
                            (t - case.true_translation).norm() * 1e3,
                        )
                    });
                    failed += usize::from(!r.is_finite());
                    rotation.push(r);
                    translation.push(t);
                }
                pooled[scenario][method].0.extend(&rotation);
                pooled[scenario][method].1.extend(&translation);
                rows.push(format!(
                    "| {class} | {:.0}% | {name} | {} | {:.2}° | {:.1} mm | {failed} |",
                    wrong_fraction * 100.0,
                    cases.len(),
                    median(rotation),
                    median(translation)
                ));
            }
        }
    }
    println!(
        "| class | wrong detections | method | images | median rotation error | median translation error | no pose |"
    );
    println!("|---|---:|---|---:|---:|---:|---:|");
    for row in rows {
        println!("{row}");
    }
    println!("\nAll four classes pooled:\n");
    println!(
        "| wrong detections | method | images | median rotation error | median translation error |"
    );
    println!("|---:|---|---:|---:|---:|");
    for (scenario, fraction) in ["10%", "20%"].iter().enumerate() {
        for (method, name) in METHODS.iter().enumerate() {
            let (rotation, translation) = &pooled[scenario][method];
            println!(
                "| {fraction} | {name} | {} | {:.3}° | {:.2} mm |",
                rotation.len(),
                median(rotation.clone()),
                median(translation.clone())
            );
        }
    }
    println!("\nPer image, kpa robust (uniform) against RANSAC+EPnP (same detections):\n");
    println!(
        "| wrong detections | rotation: kpa closer | RANSAC closer | translation: kpa closer | RANSAC closer |"
    );
    println!("|---:|---:|---:|---:|---:|");
    for (scenario, fraction) in ["10%", "20%"].iter().enumerate() {
        let (kpa, ransac) = (&pooled[scenario][4], &pooled[scenario][5]);
        let closer = |a: &[f64], b: &[f64]| {
            let (mut first, mut second) = (0, 0);
            for (x, y) in a.iter().zip(b) {
                first += usize::from(x < y);
                second += usize::from(y < x);
            }
            (first, second)
        };
        let (kr, rr) = closer(&kpa.0, &ransac.0);
        let (kt, rt) = closer(&kpa.1, &ransac.1);
        println!("| {fraction} | {kr} | {rr} | {kt} | {rt} |");
    }
    println!("\ntime per image (12 keypoints or fewer, full perspective, one core):");
    for (name, times) in METHODS.iter().zip(timings) {
        let n = times.len();
        let mut sorted = times.clone();
        sorted.sort_by(f64::total_cmp);
        println!(
            "  {name}: median {:.3} ms, p95 {:.3} ms",
            median(times) * 1e3,
            sorted[(n * 95 / 100).min(n - 1)] * 1e3
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
