//! The pose estimator on exported labels of synthetic sequences with true poses: the true
//! keypoints of every frame with 2 px noise, and 20% of them replaced by wrong detections
//! anywhere in the object's box given low confidence (0.1 against 0.9), as a detector
//! would produce; the model is the export's shape model. Median rotation and translation
//! errors with confidence weights and with uniform weights, then the time per image.
//! `cargo bench --bench pose`.

use std::time::Instant;

use kpa::export::format::Formats;
use kpa::export::run::{ExportOptions, export_sequences};
use kpa::io::coco::read_coco;
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::pose::weak_perspective::FitParams;
use kpa::pose::{ShapeModel, fit_full_perspective, rotation_error_rad};
use kpa::synth::random::{normal, stream};
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::Rng;

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

fn main() {
    let dir = std::env::temp_dir().join(format!("kpa-pose-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    println!("| class | images | weighting | median rotation error | median translation error |");
    println!("|---|---:|---|---:|---:|");
    let mut timings = Vec::new();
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
            },
        )
        .expect("open");
        let k = truth.intrinsics.value;
        let labels = read_coco(&folder.join("synthetic/true_labels.coco.json")).expect("truth");
        let mut rng = stream(9, 1);
        let (mut rotation, mut translation) = ([Vec::new(), Vec::new()], [Vec::new(), Vec::new()]);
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
            let mut pixels = Vec::new();
            let (mut confident, mut uniform) = (Vec::new(), Vec::new());
            for kp in &annotation.keypoints {
                if !kp.visibility.labelled() {
                    pixels.push(Vector2::zeros());
                    confident.push(0.0);
                    uniform.push(0.0);
                } else if rng.random::<f64>() < 0.2 {
                    pixels.push(Vector2::new(
                        bx + bw * rng.random::<f64>(),
                        by + bh * rng.random::<f64>(),
                    ));
                    confident.push(0.1);
                    uniform.push(1.0);
                } else {
                    pixels.push(Vector2::new(
                        kp.x_px + 2.0 * normal(&mut rng),
                        kp.y_px + 2.0 * normal(&mut rng),
                    ));
                    confident.push(0.9);
                    uniform.push(1.0);
                }
            }
            if uniform.iter().filter(|w| **w > 0.0).count() < 6 {
                continue;
            }
            for (m, weights) in [&confident, &uniform].into_iter().enumerate() {
                let start = Instant::now();
                let fit = fit_full_perspective(&model, &pixels, weights, &k, &FitParams::default());
                timings.push(start.elapsed().as_secs_f64());
                rotation[m].push(rotation_error_rad(&true_rotation, &fit.rotation).to_degrees());
                translation[m].push((fit.translation_m - true_translation).norm() * 1e3);
            }
        }
        for (m, name) in ["confidence", "uniform"].iter().enumerate() {
            println!(
                "| {class} | {} | {name} | {:.2}° | {:.1} mm |",
                rotation[m].len(),
                median(rotation[m].clone()),
                median(translation[m].clone())
            );
        }
    }
    println!(
        "\ntime per image (12 keypoints or fewer, full perspective): median {:.3} ms",
        median(timings) * 1e3
    );
    let _ = std::fs::remove_dir_all(&dir);
}
