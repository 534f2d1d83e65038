//! `kpa pose` and `kpa shape-model` as a user runs them: on the exported labels of a
//! bundled sample the estimator recovers the poses the export wrote in BOP form.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

use std::path::Path;
use std::process::Command;

fn kpa(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_kpa"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

#[test]
fn pose_on_exported_labels_recovers_the_exported_object_poses() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("labels");
    let export = kpa(&[
        "--export",
        "sample_sequences/crate-mesh",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--formats",
        "coco,bop,shape-model",
    ]);
    assert!(
        export.status.success(),
        "{}",
        String::from_utf8_lossy(&export.stderr)
    );
    let labels = out.join("crate-mesh");
    let output = kpa(&[
        "pose",
        "--model",
        labels.join("shape_model/crate-1.dat").to_str().unwrap(),
        "--detections",
        labels.join("coco.json").to_str().unwrap(),
        "--calibration",
        "sample_sequences/crate-mesh/calibration.txt",
        "--json",
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let poses: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(labels.join("bop/scene_gt.json")).unwrap())
            .unwrap();
    let poses = poses.as_array().unwrap();
    assert_eq!(poses.len(), 50);
    for pose in poses {
        let frame = (pose["image_id"].as_u64().unwrap() - 1).to_string();
        let r: Vec<f64> = serde_json::from_value(gt[&frame][0]["cam_R_m2c"].clone()).unwrap();
        let t: Vec<f64> = serde_json::from_value(gt[&frame][0]["cam_t_m2c"].clone()).unwrap();
        let fitted_r: Vec<f64> = pose["rotation"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
            .collect();
        let fitted_t: Vec<f64> = serde_json::from_value(pose["translation_m"].clone()).unwrap();
        for (a, b) in fitted_r.iter().zip(&r) {
            assert!((a - b).abs() < 1e-5, "frame {frame}: {fitted_r:?} vs {r:?}");
        }
        for (a, b) in fitted_t.iter().zip(&t) {
            assert!(
                (a * 1000.0 - b).abs() < 0.01,
                "frame {frame}: {fitted_t:?} m vs {t:?} mm"
            );
        }
        assert!(pose["residual_px"].as_f64().unwrap() < 0.01);
    }
    // Without intrinsics: weak perspective, a scale and a pixel translation instead.
    let weak = kpa(&[
        "pose",
        "--model",
        labels.join("shape_model/crate-1.json").to_str().unwrap(),
        "--detections",
        labels.join("coco.json").to_str().unwrap(),
    ]);
    assert!(weak.status.success());
    assert!(String::from_utf8_lossy(&weak.stdout).contains("px/m"));
}

#[test]
fn shape_model_builds_modes_from_annotated_instances() {
    let dir = tempfile::tempdir().unwrap();
    let original = kpa::io::annotation::read_annotation(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/sample_sequences/crate-mesh/annotation.json"
    )))
    .unwrap();
    let mut paths = Vec::new();
    for (i, stretch) in [0.8, 1.0, 1.2, 1.4].iter().enumerate() {
        let mut annotation = original.clone();
        for keypoint in &mut annotation.objects[0].keypoints {
            keypoint.position_m[0] *= stretch;
            keypoint.position_m[2] += 0.5 * i as f64;
        }
        let path = dir.path().join(format!("a{i}.json"));
        kpa::io::annotation::write_annotation(&path, &annotation).unwrap();
        paths.push(path.to_str().unwrap().to_owned());
    }
    let stem = dir.path().join("crates");
    let mut args = vec![
        "shape-model",
        "--class",
        "crate",
        "--modes",
        "2",
        "--out",
        stem.to_str().unwrap(),
    ];
    args.extend(paths.iter().map(String::as_str));
    let output = kpa(&args);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.contains("12 keypoints from 4 instances, 2 modes"),
        "{stdout}"
    );
    let model = kpa::pose::ShapeModel::read(&dir.path().join("crates.dat")).unwrap();
    assert_eq!(model.modes.len(), 2);
    let json = kpa::pose::ShapeModel::read(&dir.path().join("crates.json")).unwrap();
    // Stretching along one axis is one mode: it explains nearly all the variance.
    assert!(
        json.explained_variance[0] > 0.99,
        "{:?}",
        json.explained_variance
    );
}
