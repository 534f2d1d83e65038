//! Bad input gets a clear error naming the file and the problem, never a panic and never
//! a silently wrong label (each case from the review of about 400 faults).
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use common::{fails_saying, kpa, said};

use std::path::Path;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Exports the bundled crate sample to `out` in `formats`, without refinement.
fn export_crate_sample(out: &Path, formats: &str) {
    let export = kpa(&[
        "--export",
        "sample_sequences/crate-mesh",
        "--out",
        s(out),
        "--quiet",
        "--formats",
        formats,
        "--refine",
        "none",
    ]);
    assert!(export.status.success(), "{}", said(&export));
}

#[test]
fn an_invalid_calibration_stops_the_export_with_the_words_kpa_info_uses() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = common::sample(dir.path(), "crate-mesh");
    let out = dir.path().join("out");
    for bad in [
        "0 0 0 0\n",
        "nan 1 2 3\n",
        "garbage\n",
        "",
        "-5 264 159.5 119.5\n",
    ] {
        std::fs::write(sequence.join("calibration.txt"), bad).unwrap();
        let info = kpa(&["info", s(&sequence)]);
        fails_saying(&info, &["calibration.txt"]);
        let export = kpa(&["--export", s(&sequence), "--out", s(&out), "--quiet"]);
        fails_saying(&export, &["calibration.txt", "fix the calibration"]);
        assert!(!out.join("crate-mesh").exists(), "{bad:?}");
    }
    // Valid but implausible: a warning in both.
    std::fs::write(
        sequence.join("calibration.txt"),
        "1e-30 1e-30 99999 119.5\n",
    )
    .unwrap();
    let info = kpa(&["info", s(&sequence)]);
    assert!(said(&info).contains("implausible"), "{}", said(&info));
    // A sequence.toml naming a calibration file that is not there.
    std::fs::write(sequence.join("calibration.txt"), "264 264 159.5 119.5\n").unwrap();
    std::fs::write(
        sequence.join("sequence.toml"),
        "intrinsics_file = \"cam.txt\"\n",
    )
    .unwrap();
    let export = kpa(&["--export", s(&sequence), "--out", s(&out), "--quiet"]);
    fails_saying(&export, &["cam.txt"]);
}

#[test]
fn colour_images_of_the_wrong_size_or_unreadable_are_not_labelled() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = common::sample(dir.path(), "crate-mesh");
    let list = std::fs::read_to_string(sequence.join("rgb.txt")).unwrap();
    let names: Vec<&str> = list
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split_whitespace().nth(1).unwrap())
        .collect();
    image::RgbImage::new(160, 120)
        .save(sequence.join(names[4]))
        .unwrap();
    std::fs::write(sequence.join(names[6]), b"\x89PNG\r\n\x1a\ntruncated").unwrap();
    let out = dir.path().join("out");
    let export = kpa(&[
        "--export",
        s(&sequence),
        "--out",
        s(&out),
        "--refine",
        "none",
    ]);
    assert!(export.status.success(), "{}", said(&export));
    let text = said(&export);
    assert!(text.contains("2 unreadable colour image"), "{text}");
    assert!(
        text.contains("the colour image is 160×120 px, the depth images 320×240 px"),
        "{text}"
    );
    let coco = kpa::io::coco::read_coco(&out.join("crate-mesh/coco.json")).unwrap();
    for image in &coco.images {
        let (w, h) = image::image_dimensions(sequence.join(&image.file_name)).unwrap();
        assert_eq!((w, h, image.width, image.height), (320, 240, 320, 240));
    }
    assert_eq!(coco.images.len(), 48);
}

#[test]
fn impossible_image_sizes_are_refused_before_anything_is_allocated() {
    let dir = tempfile::tempdir().unwrap();
    kpa::synth::SyntheticRecording::box_orbit(common::SMALL_CAMERA, 2)
        .write_klg_folder(
            dir.path(),
            "log",
            kpa::io::klg::KlgDepthEncoding::Raw,
            kpa::io::klg::KlgImageEncoding::Raw,
        )
        .unwrap();
    std::fs::write(
        dir.path().join("sequence.toml"),
        "width_px = 4294967295\nheight_px = 120\n",
    )
    .unwrap();
    fails_saying(
        &kpa(&["info", s(dir.path())]),
        &["log.klg", "4294967295×120"],
    );
    for resolution in ["4294967295x4294967295", "200000x200000", "0x480"] {
        let synth = kpa(&[
            "synth",
            s(&dir.path().join("s")),
            "--resolution",
            resolution,
        ]);
        fails_saying(&synth, &["--resolution"]);
    }
}

#[test]
fn bad_numbers_never_reach_the_pose_fit() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("labels");
    export_crate_sample(&out, "coco,shape-model");
    let model = out.join("crate-mesh/shape_model/crate-1.json");
    let detections = out.join("crate-mesh/coco.json");
    for intrinsics in ["0,0,0,0", "nan,nan,1,1", "-528,528,320,240"] {
        let flag = format!("--intrinsics={intrinsics}");
        let run = kpa(&[
            "pose",
            "--model",
            s(&model),
            "--detections",
            s(&detections),
            &flag,
        ]);
        fails_saying(&run, &["fx,fy,cx,cy"]);
    }
    let run = kpa(&[
        "pose",
        "--model",
        s(&model),
        "--detections",
        s(&detections),
        "--shape-regularisation",
        "nan",
    ]);
    fails_saying(&run, &["--shape-regularisation"]);
    let mut coco: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&detections).unwrap()).unwrap();
    coco["annotations"][0]["keypoints"][0] = serde_json::json!(1e300);
    let far = dir.path().join("far.json");
    std::fs::write(&far, coco.to_string()).unwrap();
    let run = kpa(&["pose", "--model", s(&model), "--detections", s(&far)]);
    fails_saying(&run, &["far.json", "annotation 0", "is not a pixel"]);
    let mut broken: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    broken["mean_shape_m"][0] = serde_json::json!([0.0, 1e300, 0.0]);
    let bad_model = dir.path().join("bad.json");
    std::fs::write(&bad_model, broken.to_string()).unwrap();
    let run = kpa(&[
        "pose",
        "--model",
        s(&bad_model),
        "--detections",
        s(&detections),
    ]);
    fails_saying(&run, &["bad.json", "not a position in metres"]);
    // A keypoint at 1e300 m is refused when the annotation is read.
    let mut annotation: serde_json::Value = serde_json::from_slice(
        &std::fs::read("sample_sequences/crate-mesh/annotation.json").unwrap(),
    )
    .unwrap();
    annotation["objects"][0]["keypoints"][0]["position_m"][0] = serde_json::json!(1e300);
    let far_annotation = dir.path().join("annotation.json");
    std::fs::write(&far_annotation, annotation.to_string()).unwrap();
    let run = kpa(&[
        "shape-model",
        "--class",
        "crate",
        "--out",
        s(&dir.path().join("m")),
        s(&far_annotation),
    ]);
    fails_saying(&run, &["annotation.json", "farther than"]);
    // More modes than the instances give.
    let run = kpa(&[
        "shape-model",
        "--class",
        "crate",
        "--modes",
        "5",
        "--out",
        s(&dir.path().join("m")),
        "sample_sequences/crate-mesh/annotation.json",
    ]);
    fails_saying(&run, &["--modes 5", "1 instances"]);
}

#[test]
fn a_review_against_labels_that_match_nothing_or_are_malformed_fails_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let reference = "sample_sequences/crate-mesh/synthetic/manual_labels.coco.json";
    let mut coco: serde_json::Value =
        serde_json::from_slice(&std::fs::read(reference).unwrap()).unwrap();
    let write = |name: &str, value: &serde_json::Value| {
        let path = dir.path().join(name);
        std::fs::write(&path, value.to_string()).unwrap();
        path
    };
    let mut short = coco.clone();
    short["annotations"][0]["keypoints"]
        .as_array_mut()
        .unwrap()
        .pop();
    let run = kpa(&[
        "review",
        "sample_sequences/crate-mesh",
        "--reference",
        s(&write("short.json", &short)),
    ]);
    fails_saying(&run, &["short.json", "not x, y, v triples"]);
    let mut fewer = coco.clone();
    for _ in 0..3 {
        fewer["annotations"][1]["keypoints"]
            .as_array_mut()
            .unwrap()
            .pop();
    }
    let run = kpa(&[
        "review",
        "sample_sequences/crate-mesh",
        "--reference",
        s(&write("fewer.json", &fewer)),
    ]);
    fails_saying(
        &run,
        &[
            "fewer.json",
            "annotation 1",
            "11 keypoints, but category \"crate\" has 12",
        ],
    );
    for annotation in coco["annotations"].as_array_mut().unwrap() {
        annotation["instance"] = "someone-else".into();
    }
    let run = kpa(&[
        "review",
        "sample_sequences/crate-mesh",
        "--reference",
        s(&write("other.json", &coco)),
    ]);
    fails_saying(&run, &["other.json", "nothing to compare"]);
}

#[test]
fn a_ply_coordinate_beyond_single_precision_is_refused_and_empty_options_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("m.ply");
    std::fs::write(
        &ply,
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1e39 0 0\n0 1 0\n3 0 1 2\n",
    )
    .unwrap();
    let error = kpa::io::reconstruction::read_reconstruction(&ply)
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("m.ply") && error.contains("vertex 1 has non-finite"),
        "{error}"
    );
    let seq = "sample_sequences/crate-mesh";
    let out = dir.path().join("out");
    fails_saying(
        &kpa(&["--export", seq, "--out", s(&out), "--every", "0"]),
        &["--every"],
    );
    fails_saying(
        &kpa(&["--export", seq, "--out", s(&out), "--formats", ""]),
        &["unknown format"],
    );
    assert!(!out.exists());
}

#[test]
fn yolo_dataset_yaml_quotes_paths_that_yaml_would_cut() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run #3: final");
    export_crate_sample(&out, "yolo");
    let yaml = std::fs::read_to_string(out.join("crate-mesh/yolo/dataset.yaml")).unwrap();
    let path_line = yaml.lines().find(|l| l.starts_with("path: ")).unwrap();
    let quoted = path_line.trim_start_matches("path: ");
    let unquoted: String = serde_json::from_str(quoted).unwrap();
    assert_eq!(
        Path::new(&unquoted),
        std::path::absolute(out.join("crate-mesh/yolo")).unwrap()
    );
}

#[test]
fn damaged_inputs_are_named_once_and_reported_by_the_export_too() {
    let dir = tempfile::tempdir().unwrap();
    // A .klg log cut short: `kpa info` says where it ends (and the export passes its
    // input errors on, as below for a PNG).
    let klg = dir.path().join("klg");
    std::fs::create_dir_all(&klg).unwrap();
    kpa::synth::SyntheticRecording::box_orbit(common::SMALL_CAMERA, 4)
        .write_klg_folder(
            &klg,
            "log",
            kpa::io::klg::KlgDepthEncoding::Raw,
            kpa::io::klg::KlgImageEncoding::Raw,
        )
        .unwrap();
    std::fs::write(
        klg.join("sequence.toml"),
        "width_px = 160\nheight_px = 120\n",
    )
    .unwrap();
    let log = klg.join("log.klg");
    let bytes = std::fs::read(&log).unwrap();
    std::fs::write(&log, &bytes[..bytes.len() * 3 / 5]).unwrap();
    let info = kpa(&["info", s(&klg)]);
    assert!(said(&info).contains("the file ends at"), "{}", said(&info));
    // A depth image that does not decode is named with its frame once.
    let sequence = common::sample(dir.path(), "crate-mesh");
    let depth_list = std::fs::read_to_string(sequence.join("depth.txt")).unwrap();
    let tenth = depth_list
        .lines()
        .filter(|l| !l.starts_with('#'))
        .nth(10)
        .unwrap()
        .split_whitespace()
        .nth(1)
        .unwrap()
        .to_owned();
    std::fs::write(sequence.join(&tenth), b"not a png").unwrap();
    // The first frame's depth image too: it must not set the size of the good ones.
    let first = depth_list
        .lines()
        .find(|l| !l.starts_with('#'))
        .unwrap()
        .split_whitespace()
        .nth(1)
        .unwrap()
        .to_owned();
    std::fs::write(sequence.join(&first), b"\x89PNG\r\n\x1a\nbroken").unwrap();
    let info = kpa(&["info", s(&sequence)]);
    let text = said(&info);
    assert!(
        text.contains("frame 10: ") && !text.contains("frame 10: frame 10"),
        "{text}"
    );
    assert!(text.contains("resolution      320x240 px"), "{text}");
    let out = dir.path().join("out");
    let export = kpa(&[
        "--export",
        s(&sequence),
        "--out",
        s(&out),
        "--refine",
        "none",
    ]);
    assert!(export.status.success(), "{}", said(&export));
    assert!(
        said(&export).contains("warning: ") && said(&export).contains(&tenth),
        "{}",
        said(&export)
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("crate-mesh/summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["labelled"], 48, "{summary}");
    assert!(!summary["input_errors"].as_array().unwrap().is_empty());
    // A folder that is not there is named as such, not as a missing annotation.
    let missing = kpa(&["--export", s(&dir.path().join("nowhere")), "--out", s(&out)]);
    fails_saying(&missing, &["nowhere: not a folder"]);
}

#[test]
fn detections_that_are_not_coco_keypoints_are_explained() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.json");
    let out = dir.path().join("labels");
    export_crate_sample(&out, "shape-model");
    std::fs::copy(out.join("crate-mesh/shape_model/crate-1.json"), &model).unwrap();
    for (text, words) in [
        ("{\"images\": []}", "needs an `annotations` list"),
        (
            "[{\"image_id\": 1}]",
            "annotation 0: missing field `keypoints`",
        ),
        ("{\"annotations\": [", "line 1, column"),
        ("42", "expected a COCO dataset"),
    ] {
        let detections = dir.path().join("d.json");
        std::fs::write(&detections, text).unwrap();
        let run = kpa(&["pose", "--model", s(&model), "--detections", s(&detections)]);
        fails_saying(&run, &["d.json", words]);
    }
}

#[test]
fn an_unreadable_reconstruction_is_named_with_its_reason_by_the_export() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = common::sample(dir.path(), "crate-mesh");
    std::fs::write(
        sequence.join("mesh.ply"),
        "ply\nformat ascii 1.0\nelement vertex abc\nend_header\n",
    )
    .unwrap();
    let run = kpa(&[
        "--export",
        s(&sequence),
        "--out",
        s(&dir.path().join("out")),
    ]);
    fails_saying(
        &run,
        &[
            "no reconstruction to label with",
            "mesh.ply",
            "header line 3",
        ],
    );
    let text = said(&run);
    let name = s(&sequence);
    assert_eq!(text.matches(&format!("{name}: ")).count(), 1, "{text}");
}
