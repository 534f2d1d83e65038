//! `kpa pose` on what detectors write: Ultralytics YOLO-pose `save_txt` label folders and
//! COCO results lists, with several classes and several objects per image, classes mapped
//! to shape models by the detector's dataset, wrong detections reported as outliers, and
//! `--draw`. Truth: poses chosen by the test and projected by the test itself.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

use std::fmt::Write as _;
use std::path::Path;

mod common;

use common::kpa;
use kpa::pose::ShapeModel;
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const FX: f64 = 525.0;
const FY: f64 = 525.0;
const CX: f64 = 319.5;
const CY: f64 = 239.5;
const WIDTH: u32 = 640;
const HEIGHT: u32 = 480;

fn model(rng: &mut ChaCha8Rng, class: &str, keypoints: usize) -> ShapeModel {
    ShapeModel {
        class: class.to_owned(),
        keypoint_names: (0..keypoints).map(|j| format!("{class}_{j}")).collect(),
        mean_shape_m: (0..keypoints)
            .map(|_| std::array::from_fn(|_| rng.random_range(-0.12..0.12)))
            .collect(),
        modes: Vec::new(),
        explained_variance: Vec::new(),
        instances: Vec::new(),
        world_from_object: None,
    }
}

/// One object placed by the test: its class id, model, true pose and which keypoint is a
/// wrong detection.
struct Placed {
    class_id: usize,
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
    pixels: Vec<Vector2<f64>>,
    wrong: usize,
}

fn place(rng: &mut ChaCha8Rng, class_id: usize, model: &ShapeModel, x_m: f64) -> Placed {
    let rotation = Rotation3::from_euler_angles(
        rng.random_range(-0.6..0.6),
        rng.random_range(-0.6..0.6),
        rng.random_range(-3.0..3.0),
    )
    .into_inner();
    let translation = Vector3::new(
        x_m,
        rng.random_range(-0.05..0.05),
        rng.random_range(0.9..1.3),
    );
    let mut pixels: Vec<Vector2<f64>> = model
        .shape(&[])
        .iter()
        .map(|p| {
            let q = rotation * p + translation;
            Vector2::new(FX * q.x / q.z + CX, FY * q.y / q.z + CY)
        })
        .collect();
    let wrong = rng.random_range(0..pixels.len());
    pixels[wrong] += Vector2::new(60.0, -45.0);
    Placed {
        class_id,
        rotation,
        translation,
        pixels,
        wrong,
    }
}

/// A YOLO `save_txt` row with `slots` keypoint slots and a box confidence.
fn yolo_row(placed: &Placed, slots: usize) -> String {
    let (w, h) = (f64::from(WIDTH), f64::from(HEIGHT));
    let (min, max) = placed.pixels.iter().fold(
        (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        ),
        |(a, b), p| (a.inf(p), b.sup(p)),
    );
    let mut row = format!(
        "{} {:.8} {:.8} {:.8} {:.8}",
        placed.class_id,
        f64::midpoint(min.x, max.x) / w,
        f64::midpoint(min.y, max.y) / h,
        (max.x - min.x) / w,
        (max.y - min.y) / h
    );
    for j in 0..slots {
        match placed.pixels.get(j) {
            Some(p) => write!(row, " {:.8} {:.8} 0.93", p.x / w, p.y / h).unwrap(),
            None => row.push_str(" 0 0 0"),
        }
    }
    row.push_str(" 0.88\n");
    row
}

fn rotation_of(pose: &serde_json::Value) -> Matrix3<f64> {
    let rows: Vec<Vec<f64>> = serde_json::from_value(pose["rotation"].clone()).unwrap();
    Matrix3::from_fn(|r, c| rows[r][c])
}

fn translation_of(pose: &serde_json::Value) -> Vector3<f64> {
    let t: Vec<f64> = serde_json::from_value(pose["translation_m"].clone()).unwrap();
    Vector3::new(t[0], t[1], t[2])
}

/// Two classes (8 and 12 keypoints), two objects in each of four images.
fn scene(dir: &Path) -> (Vec<ShapeModel>, Vec<Vec<Placed>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let models = vec![model(&mut rng, "alpha", 8), model(&mut rng, "beta", 12)];
    let models_dir = dir.join("shape_models");
    std::fs::create_dir_all(&models_dir).unwrap();
    for m in &models {
        m.write(&models_dir, &m.class).unwrap();
    }
    let images = (0..4)
        .map(|_| {
            vec![
                place(&mut rng, 1, &models[1], 0.15),
                place(&mut rng, 0, &models[0], -0.15),
            ]
        })
        .collect();
    (models, images)
}

fn check_poses(
    output: &[serde_json::Value],
    models: &[ShapeModel],
    images: &[Vec<Placed>],
    image_key: impl Fn(usize) -> (String, serde_json::Value),
) {
    assert_eq!(output.len(), 8, "{output:#?}");
    for (i, placed) in images.iter().enumerate() {
        for (object, truth) in placed.iter().enumerate() {
            let pose = output
                .iter()
                .find(|p| {
                    let (key, value) = image_key(i);
                    p[key.as_str()] == value && p["object"] == object
                })
                .unwrap_or_else(|| panic!("image {i} object {object} in {output:#?}"));
            let model = &models[truth.class_id];
            assert_eq!(pose["class"], model.class.as_str());
            let error = kpa::pose::rotation_error_rad(&truth.rotation, &rotation_of(pose));
            let moved = (translation_of(pose) - truth.translation).norm();
            assert!(
                error < 1e-5 && moved < 1e-5,
                "image {i} object {object}: {error} rad, {moved} m"
            );
            assert_eq!(
                pose["outliers"],
                serde_json::json!([model.keypoint_names[truth.wrong]]),
                "image {i} object {object}"
            );
        }
    }
}

#[test]
fn yolo_label_files_with_two_classes_give_the_poses_back_and_name_the_wrong_keypoints() {
    let dir = tempfile::tempdir().unwrap();
    let (models, images) = scene(dir.path());
    // Ultralytics' predict layout: predict/NAME.png and predict/labels/NAME.txt.
    let predict = dir.path().join("predict");
    std::fs::create_dir_all(predict.join("labels")).unwrap();
    for (i, objects) in images.iter().enumerate() {
        let rows: String = objects.iter().map(|o| yolo_row(o, 12)).collect();
        std::fs::write(predict.join(format!("labels/frame_{i:03}.txt")), rows).unwrap();
        image::RgbImage::from_pixel(WIDTH, HEIGHT, image::Rgb([90, 90, 90]))
            .save(predict.join(format!("frame_{i:03}.png")))
            .unwrap();
    }
    let yaml = dir.path().join("dataset.yaml");
    std::fs::write(
        &yaml,
        "kpt_shape: [12, 3]\nnames:\n  0: \"alpha\"\n  1: \"beta\"\n",
    )
    .unwrap();
    let out = dir.path().join("poses.json");
    let drawn = dir.path().join("drawn");
    let models_dir = dir.path().join("shape_models");
    let labels_dir = predict.join("labels");
    let args = [
        "pose",
        "--models",
        models_dir.to_str().unwrap(),
        "--dataset",
        yaml.to_str().unwrap(),
        "--detections",
        labels_dir.to_str().unwrap(),
        "--intrinsics",
        "525,525,319.5,239.5",
        "--out",
        out.to_str().unwrap(),
        "--draw",
        drawn.to_str().unwrap(),
    ];
    let run = kpa(&args);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let output: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    check_poses(&output, &models, &images, |i| {
        (
            "image".to_owned(),
            serde_json::json!(format!("frame_{i:03}.png")),
        )
    });
    // The drawing: every image, the detections drawn where they are.
    for (i, objects) in images.iter().enumerate() {
        let picture = image::open(drawn.join(format!("frame_{i:03}.png")))
            .unwrap()
            .to_rgb8();
        let p = objects[0].pixels[(objects[0].wrong + 1) % 12];
        assert_eq!(
            picture.get_pixel(p.x.round() as u32, p.y.round() as u32).0,
            [40, 220, 60]
        );
        let q = objects[0].pixels[objects[0].wrong];
        assert_eq!(
            picture.get_pixel(q.x.round() as u32, q.y.round() as u32).0,
            [235, 40, 40]
        );
    }
    // A second run does not replace the results.
    let before = std::fs::read(&out).unwrap();
    let again = kpa(&args);
    assert!(!again.status.success());
    let message = String::from_utf8_lossy(&again.stderr);
    assert!(
        message.contains("exists") && message.contains("--force"),
        "{message}"
    );
    assert_eq!(std::fs::read(&out).unwrap(), before);
    // Without images nor a size, the message says what is missing.
    std::fs::remove_file(predict.join("frame_000.png")).unwrap();
    let no_image = kpa(&[
        "pose",
        "--models",
        dir.path().join("shape_models").to_str().unwrap(),
        "--dataset",
        yaml.to_str().unwrap(),
        "--detections",
        predict.join("labels").to_str().unwrap(),
    ]);
    let message = String::from_utf8_lossy(&no_image.stderr);
    assert!(
        !no_image.status.success()
            && message.contains("frame_000.txt")
            && message.contains("--image-size"),
        "{message}"
    );
    // With the size given, the weak perspective fit (no intrinsics) also names the wrong
    // keypoints.
    let weak = kpa(&[
        "pose",
        "--models",
        dir.path().join("shape_models").to_str().unwrap(),
        "--dataset",
        yaml.to_str().unwrap(),
        "--detections",
        predict.join("labels").to_str().unwrap(),
        "--image-size",
        "640,480",
        "--json",
    ]);
    assert!(
        weak.status.success(),
        "{}",
        String::from_utf8_lossy(&weak.stderr)
    );
    let weak: Vec<serde_json::Value> = serde_json::from_slice(&weak.stdout).unwrap();
    assert_eq!(weak.len(), 8);
    // (Weak perspective cannot fit the perspective of objects 1 m away exactly: its
    // residuals are that model error, not noise, and up to two right keypoints of twelve
    // may be judged wrong too; the wrong one always is.)
    for (pose, truth) in weak.iter().zip(images.iter().flatten()) {
        let model = &models[truth.class_id];
        let outliers = pose["outliers"].as_array().unwrap();
        assert!(
            outliers.contains(&serde_json::json!(model.keypoint_names[truth.wrong]))
                && outliers.len() <= 3,
            "{outliers:?}"
        );
    }
}

#[test]
fn coco_results_with_categories_give_the_poses_back() {
    let dir = tempfile::tempdir().unwrap();
    let (models, images) = scene(dir.path());
    // kpa's COCO categories count from 1: alpha 1, beta 2.
    let mut results = Vec::new();
    for (i, objects) in images.iter().enumerate() {
        for o in objects {
            let keypoints: Vec<f64> = o.pixels.iter().flat_map(|p| [p.x, p.y, 0.93]).collect();
            results.push(serde_json::json!({
                "image_id": i + 10,
                "category_id": o.class_id + 1,
                "keypoints": keypoints,
                "score": 0.88,
            }));
        }
    }
    let results_path = dir.path().join("results.json");
    std::fs::write(&results_path, serde_json::to_string(&results).unwrap()).unwrap();
    let dataset = dir.path().join("val.json");
    std::fs::write(
        &dataset,
        serde_json::json!({
            "images": (0..4).map(|i| serde_json::json!({"id": i + 10, "file_name": format!("images/val/{i}.png")})).collect::<Vec<_>>(),
            "categories": [{"id": 1, "name": "alpha"}, {"id": 2, "name": "beta"}],
        })
        .to_string(),
    )
    .unwrap();
    let run = kpa(&[
        "pose",
        "--model",
        dir.path().join("shape_models/beta.json").to_str().unwrap(),
        "--model",
        dir.path().join("shape_models/alpha.json").to_str().unwrap(),
        "--dataset",
        dataset.to_str().unwrap(),
        "--detections",
        results_path.to_str().unwrap(),
        "--intrinsics",
        "525,525,319.5,239.5",
        "--json",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let output: Vec<serde_json::Value> = serde_json::from_slice(&run.stdout).unwrap();
    check_poses(&output, &models, &images, |i| {
        ("image_id".to_owned(), serde_json::json!(i + 10))
    });
    assert_eq!(output[0]["image"], "images/val/0.png");
    // Two models without ids and nothing naming the classes: refused with the way out.
    let ambiguous = kpa(&[
        "pose",
        "--models",
        dir.path().join("shape_models").to_str().unwrap(),
        "--detections",
        results_path.to_str().unwrap(),
    ]);
    let message = String::from_utf8_lossy(&ambiguous.stderr);
    assert!(
        !ambiguous.status.success() && message.contains("--dataset") && message.contains("ID=FILE"),
        "{message}"
    );
}

#[test]
fn the_exports_own_yolo_labels_give_the_exported_poses_back() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("labels");
    let export = kpa(&[
        "--export",
        "sample_sequences/crate-mesh",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--formats",
        "yolo,bop,shape-model",
    ]);
    assert!(
        export.status.success(),
        "{}",
        String::from_utf8_lossy(&export.stderr)
    );
    let labels = out.join("crate-mesh");
    let run = kpa(&[
        "pose",
        "--model",
        labels.join("shape_model/crate-1.json").to_str().unwrap(),
        "--dataset",
        labels.join("yolo/dataset.yaml").to_str().unwrap(),
        "--detections",
        labels.join("yolo/labels").to_str().unwrap(),
        "--calibration",
        "sample_sequences/crate-mesh/calibration.txt",
        "--fit",
        "plain",
        "--json",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let poses: Vec<serde_json::Value> = serde_json::from_slice(&run.stdout).unwrap();
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(labels.join("bop/scene_gt.json")).unwrap())
            .unwrap();
    assert_eq!(poses.len(), 50);
    for pose in &poses {
        // The export's flat names start with the frame index, BOP's image id.
        let name = pose["image"].as_str().unwrap();
        let digits: String = name.chars().take_while(char::is_ascii_digit).collect();
        let frame: u64 = digits.parse().unwrap();
        let entry = &gt[frame.to_string()][0];
        let r: Vec<f64> = serde_json::from_value(entry["cam_R_m2c"].clone()).unwrap();
        let t: Vec<f64> = serde_json::from_value(entry["cam_t_m2c"].clone()).unwrap();
        let truth = Matrix3::from_row_slice(&r);
        let error = kpa::pose::rotation_error_rad(&truth, &rotation_of(pose));
        let moved_mm = (translation_of(pose) * 1000.0 - Vector3::new(t[0], t[1], t[2])).norm();
        assert!(
            error < 1e-4 && moved_mm < 0.5,
            "{name}: {error} rad, {moved_mm} mm"
        );
    }
}
