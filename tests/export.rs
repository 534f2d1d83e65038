//! The headless labelling run end to end on the bundled samples: every format checked
//! against its spec and the ground truth, byte-identical output for any thread count,
//! and outputs that are never half-written or silently replaced.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]
// COCO and YOLO visibility flags are the integers 0, 1, 2 stored as numbers.
#![expect(clippy::float_cmp, reason = "exact values are compared on purpose")]

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use kpa::export::run::{ExportOptions, export_sequences};
use kpa::io::coco::read_coco;

use common::{copy_dir, sample};

fn kpa(args: &[&str], threads: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_kpa"))
        .args(args)
        .env("RAYON_NUM_THREADS", threads)
        .output()
        .unwrap()
}

/// Every file under `folder` (symbolic links as their targets).
fn tree(folder: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![folder.to_owned()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.strip_prefix(folder).unwrap().display().to_string();
            let meta = std::fs::symlink_metadata(&path).unwrap();
            if meta.file_type().is_symlink() {
                out.insert(
                    name,
                    std::fs::read_link(&path)
                        .unwrap()
                        .display()
                        .to_string()
                        .into_bytes(),
                );
            } else if meta.is_dir() {
                stack.push(path);
            } else {
                out.insert(name, std::fs::read(&path).unwrap());
            }
        }
    }
    out
}

#[test]
#[expect(
    clippy::too_many_lines,
    reason = "One export, every format checked in turn against its spec."
)]
fn every_format_matches_its_spec_and_the_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = sample(dir.path(), "crate-mesh");
    let output = kpa(&["--export", sequence.to_str().unwrap(), "--quiet"], "2");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("labelled 50 of 50 frames"), "{stdout}");
    let labels = sequence.join("labels");

    // COCO: fields, flags, and accuracy against the truth.
    let coco = read_coco(&labels.join("coco.json")).unwrap();
    // Spliced from its streamed arrays, the file is exactly the dataset serialised whole.
    assert_eq!(
        std::fs::read_to_string(labels.join("coco.json")).unwrap(),
        serde_json::to_string(&coco).unwrap()
    );
    // Nothing of the streaming is left behind.
    assert!(!labels.join(".parts").exists());
    let truth = read_coco(&sequence.join("synthetic/true_labels.coco.json")).unwrap();
    assert_eq!(coco.images.len(), 50);
    assert_eq!(coco.categories.len(), 1);
    let category = &coco.categories[0];
    assert_eq!(category.name, "crate");
    assert_eq!(category.keypoints.len(), 12);
    assert!(
        category
            .skeleton
            .iter()
            .flatten()
            .all(|&i| (1..=12).contains(&i))
    );
    let mut errors = Vec::new();
    for annotation in &coco.annotations {
        let image = coco
            .images
            .iter()
            .find(|i| i.id == annotation.image_id)
            .unwrap();
        assert!(
            sequence.join(&image.file_name).is_file(),
            "{}",
            image.file_name
        );
        assert_eq!(annotation.keypoints.len(), 12);
        assert_eq!(
            annotation.num_keypoints,
            annotation
                .keypoints
                .iter()
                .filter(|k| k.visibility.labelled())
                .count()
        );
        for k in annotation
            .keypoints
            .iter()
            .filter(|k| !k.visibility.labelled())
        {
            assert_eq!((k.x_px, k.y_px), (0.0, 0.0));
        }
        let [x, y, w, h] = annotation.bbox;
        assert!(
            x >= 0.0
                && y >= 0.0
                && w > 0.0
                && h > 0.0
                && x + w <= 320.0 + 1e-9
                && y + h <= 240.0 + 1e-9
        );
        let expected = truth
            .annotations
            .iter()
            .find(|a| a.image_id == annotation.image_id)
            .unwrap();
        for (k, t) in annotation.keypoints.iter().zip(&expected.keypoints) {
            if let (Some(k), Some(t)) = (k.labelled_pixel(), t.labelled_pixel()) {
                errors.push((k[0] - t[0]).hypot(k[1] - t[1]));
            }
        }
    }
    assert_eq!(coco.annotations.len(), 50);
    let median = common::median(&errors);
    println!(
        "exported labels vs truth: median {median:.2} px over {}",
        errors.len()
    );
    assert!(median < 1.0, "{median}");

    // YOLO-pose: columns, normalisation, dataset yaml, images.
    let yaml = std::fs::read_to_string(labels.join("yolo/dataset.yaml")).unwrap();
    assert!(
        yaml.contains("kpt_shape: [12, 3]")
            && yaml.contains("flip_idx: [1, 0, 3, 2, 5, 4, 7, 6, 10, 11, 8, 9]")
            && yaml.contains("0: \"crate\""),
        "{yaml}"
    );
    let label_files: Vec<PathBuf> = std::fs::read_dir(labels.join("yolo/labels"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(label_files.len(), 50);
    for file in &label_files {
        for row in std::fs::read_to_string(file).unwrap().lines() {
            let columns: Vec<f64> = row.split(' ').map(|c| c.parse().unwrap()).collect();
            assert_eq!(columns.len(), 5 + 12 * 3, "{row}");
            assert_eq!(columns[0], 0.0);
            assert!(columns[1..].iter().all(|v| (0.0..=2.0).contains(v)));
            assert!(columns[1..5].iter().all(|v| (0.0..=1.0).contains(v)));
            for k in columns[5..].chunks(3) {
                assert!(
                    (0.0..=1.0).contains(&k[0])
                        && (0.0..=1.0).contains(&k[1])
                        && [0.0, 1.0, 2.0].contains(&k[2])
                );
            }
        }
        let stem = file.file_stem().unwrap().to_str().unwrap();
        assert!(
            labels
                .join("yolo/images")
                .join(format!("{stem}.png"))
                .is_file(),
            "image for {stem}"
        );
    }

    // The hourglass trainer's layout: h5 shapes, image lists, images.
    let mut rows = 0;
    let mut frames_of_split = Vec::new();
    for split in ["train", "valid"] {
        let file =
            hdf5_pure::File::open(labels.join(format!("hourglass/annot/{split}.h5"))).unwrap();
        let part = file.dataset("part").unwrap();
        let n = part.shape().unwrap()[0];
        assert_eq!(part.shape().unwrap(), vec![n, 12, 2]);
        assert_eq!(file.dataset("center").unwrap().shape().unwrap(), vec![n, 2]);
        assert_eq!(file.dataset("scale").unwrap().shape().unwrap(), vec![n]);
        assert!(
            file.dataset("scale")
                .unwrap()
                .read_f64()
                .unwrap()
                .iter()
                .all(|s| *s > 0.0)
        );
        let names =
            std::fs::read_to_string(labels.join(format!("hourglass/annot/{split}_images.txt")))
                .unwrap();
        assert!(names.ends_with('\n'));
        assert_eq!(names.lines().count() as u64, n);
        for name in names.lines() {
            assert!(
                labels.join("hourglass/images").join(name).is_file(),
                "{name}"
            );
        }
        rows += n;
        frames_of_split.push(
            names
                .lines()
                .map(|n| n[..6].parse::<usize>().unwrap())
                .collect::<Vec<_>>(),
        );
    }
    // Contiguous blocks, not interleaved frames: training frames 0–40, one frame of gap,
    // validation 42–49 (15% of 50).
    assert_eq!(rows, 49);
    assert_eq!(frames_of_split[0], (0..41).collect::<Vec<_>>());
    assert_eq!(frames_of_split[1], (42..50).collect::<Vec<_>>());

    // YOLO's image lists name the same blocks, relative to their folder as Ultralytics
    // reads a list (`./` lines), each image's label found by its `images/` → `labels/`
    // rule.
    assert!(
        yaml.contains("train: \"train.txt\"") && yaml.contains("val: \"val.txt\""),
        "{yaml}"
    );
    for (list, frames) in [("train.txt", 0..41), ("val.txt", 42..50)] {
        let text = std::fs::read_to_string(labels.join("yolo").join(list)).unwrap();
        let listed: Vec<&str> = text.lines().collect();
        assert_eq!(listed.len(), frames.len(), "{list}");
        for (line, frame) in listed.iter().zip(frames) {
            let relative = line.strip_prefix("./images/").unwrap();
            assert_eq!(relative[..6].parse::<usize>().unwrap(), frame);
            let image = labels.join("yolo/images").join(relative);
            assert!(image.is_file(), "{line}");
            let label = labels
                .join("yolo/labels")
                .join(Path::new(relative).with_extension("txt"));
            assert!(label.is_file(), "{line}");
        }
    }

    // BOP: the object pose maps the shape model onto the exported keypoints.
    let camera: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(labels.join("bop/scene_camera.json")).unwrap(),
    )
    .unwrap();
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(labels.join("bop/scene_gt.json")).unwrap())
            .unwrap();
    let model: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(labels.join("shape_model/crate-1.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(camera.as_object().unwrap().len(), 50);
    assert!((camera["0"]["depth_scale"].as_f64().unwrap() - 0.2).abs() < 1e-12);
    let mean: Vec<[f64; 3]> = serde_json::from_value(model["mean_shape_m"].clone()).unwrap();
    for annotation in coco.annotations.iter().take(10) {
        let frame = (annotation.image_id - 1).to_string();
        let entry = &gt[&frame][0];
        assert_eq!(entry["obj_id"], 1);
        let r: Vec<f64> = serde_json::from_value(entry["cam_R_m2c"].clone()).unwrap();
        let t: Vec<f64> = serde_json::from_value(entry["cam_t_m2c"].clone()).unwrap();
        let k: Vec<f64> = serde_json::from_value(camera[&frame]["cam_K"].clone()).unwrap();
        for (j, p) in mean.iter().enumerate() {
            let c: Vec<f64> = (0..3)
                .map(|i| {
                    r[3 * i] * p[0] + r[3 * i + 1] * p[1] + r[3 * i + 2] * p[2] + t[i] / 1000.0
                })
                .collect();
            let (u, v) = (k[0] * c[0] / c[2] + k[2], k[4] * c[1] / c[2] + k[5]);
            if let Some(kp) = annotation.keypoints[j].labelled_pixel() {
                assert!(
                    (u - kp[0]).hypot(v - kp[1]) < 0.01,
                    "frame {frame} keypoint {j}: ({u}, {v}) vs {kp:?}"
                );
            }
        }
    }

    // The shape model's .dat: `N k`, then the mean shape's three rows.
    let dat = std::fs::read_to_string(labels.join("shape_model/crate-1.dat")).unwrap();
    let lines: Vec<&str> = dat.lines().collect();
    assert_eq!(lines[0], "12 0");
    assert_eq!(lines.len(), 4);
    for (axis, line) in lines[1..].iter().enumerate() {
        let values: Vec<f64> = line.split(' ').map(|v| v.parse().unwrap()).collect();
        assert_eq!(values.len(), 12);
        for (value, point) in values.iter().zip(&mean) {
            assert!((value - point[axis]).abs() < 1e-8);
        }
    }

    // Frames: one JSON line per labelled frame with everything.
    let jsonl = std::fs::read_to_string(labels.join("frames.jsonl")).unwrap();
    assert_eq!(jsonl.lines().count(), 50);
    let first: serde_json::Value = serde_json::from_str(jsonl.lines().next().unwrap()).unwrap();
    assert_eq!(first["objects"][0]["method"], "icp");
    assert!(first["objects"][0]["projected"]["keypoints"][0]["visibility"].is_string());
}

#[test]
fn the_output_is_byte_identical_whatever_the_number_of_threads() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = sample(dir.path(), "gas-can-surfels");
    let one = dir.path().join("one");
    let two = dir.path().join("two");
    for (out, threads) in [(&one, "1"), (&two, "2")] {
        let status = kpa(
            &[
                "export",
                sequence.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--quiet",
            ],
            threads,
        );
        assert!(
            status.status.success(),
            "{}",
            String::from_utf8_lossy(&status.stderr)
        );
    }
    let (a, b) = (
        tree(&one.join("gas-can-surfels")),
        tree(&two.join("gas-can-surfels")),
    );
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, bytes) in &a {
        if name.ends_with("dataset.yaml") {
            continue; // It names its own folder.
        }
        assert!(bytes == &b[name], "{name} differs between 1 and 2 threads");
    }
}

#[test]
fn existing_labels_are_never_replaced_without_force_and_failures_leave_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = sample(dir.path(), "crate-mesh");
    let seq = sequence.to_str().unwrap();
    assert!(
        kpa(&["--export", seq, "--quiet", "--formats", "coco"], "2")
            .status
            .success()
    );
    let before = std::fs::read(sequence.join("labels/coco.json")).unwrap();
    let again = kpa(&["--export", seq, "--quiet", "--formats", "coco,yolo"], "2");
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("already exists; pass --force"));
    assert_eq!(
        std::fs::read(sequence.join("labels/coco.json")).unwrap(),
        before
    );
    assert!(!sequence.join("labels/yolo").exists());
    assert!(
        kpa(
            &[
                "--export",
                seq,
                "--quiet",
                "--formats",
                "coco,yolo",
                "--force"
            ],
            "2"
        )
        .status
        .success()
    );
    assert!(sequence.join("labels/yolo/dataset.yaml").is_file());

    // A run that fails after starting (no reconstruction) leaves no output and no staging.
    std::fs::remove_file(sequence.join("mesh.ply")).unwrap();
    let out = dir.path().join("out");
    let failed = kpa(
        &["--export", seq, "--out", out.to_str().unwrap(), "--quiet"],
        "2",
    );
    assert!(!failed.status.success());
    assert!(
        String::from_utf8_lossy(&failed.stderr).contains("no reconstruction"),
        "{}",
        String::from_utf8_lossy(&failed.stderr)
    );
    let leftovers: Vec<_> = std::fs::read_dir(&out)
        .map(|d| d.map(|e| e.unwrap().file_name()).collect())
        .unwrap_or_default();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn skipped_sequences_are_passed_over_and_several_sequences_share_one_class_layout() {
    let dir = tempfile::tempdir().unwrap();
    let crate_seq = sample(dir.path(), "crate-mesh");
    let gas_can = sample(dir.path(), "gas-can-surfels");
    // `skipped` is a copy of the crate sample whose annotation says skip.
    let skipped = dir.path().join("skipped");
    copy_dir(&crate_seq, &skipped);
    let path = skipped.join("annotation.json");
    let mut annotation = kpa::io::annotation::read_annotation(&path).unwrap();
    annotation.skip = true;
    annotation.skip_reason = Some("reconstruction broken".to_owned());
    kpa::io::annotation::write_annotation(&path, &annotation).unwrap();

    let options = ExportOptions {
        every: 5,
        quiet: true,
        out: Some(dir.path().join("out")),
        ..ExportOptions::default()
    };
    let results = export_sequences(&[crate_seq, gas_can, skipped], &options);
    let summaries: Vec<_> = results.into_iter().map(Result::unwrap).collect();
    assert_eq!(summaries[0].labelled, 10);
    assert_eq!(summaries[1].labelled, 10);
    assert_eq!(
        summaries[2].skipped_because.as_deref(),
        Some("the annotation marks it skipped: reconstruction broken")
    );
    assert!(!dir.path().join("out/skipped").exists());
    for name in ["crate-mesh", "gas-can-surfels"] {
        let coco = read_coco(&dir.path().join("out").join(name).join("coco.json")).unwrap();
        let names: Vec<_> = coco
            .categories
            .iter()
            .map(|c| (c.id, c.name.as_str()))
            .collect();
        assert_eq!(names, [(1, "crate"), (2, "gas_can")]);
        let layout: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(
                dir.path()
                    .join("out")
                    .join(name)
                    .join("hourglass/annot/classes.json"),
            )
            .unwrap(),
        )
        .unwrap();
        assert_eq!(layout["channels"], 22);
        assert_eq!(layout["classes"][1]["channel_offset"], 12);
    }
}

#[test]
fn h5py_reads_the_hourglass_annotation_as_the_trainer_does() {
    let python = Path::new("/usr/bin/python3");
    let has_h5py = python.is_file()
        && Command::new(python)
            .args(["-c", "import h5py"])
            .status()
            .is_ok_and(|s| s.success());
    if !has_h5py {
        println!(
            "SKIPPED: h5py is not installed (.ci/install-system-packages installs python3-h5py)"
        );
        return;
    }
    // What keypoint-detection's dataset.py reads: part, center, scale, and the image list.
    let script = r#"
import h5py, sys
root = sys.argv[1]
total = 0
for split in ("train", "valid"):
    with h5py.File(f"{root}/annot/{split}.h5", "r") as f:
        part, center, scale = f["part"][()], f["center"][()], f["scale"][()]
        n = part.shape[0]
        assert part.shape == (n, 12, 2) and center.shape == (n, 2) and scale.shape == (n,), (part.shape, center.shape, scale.shape)
        names = open(f"{root}/annot/{split}_images.txt").read().split("\n")[:-1]
        assert len(names) == n
        assert (scale > 0).all() and (part[:, :, 0] >= 0).all()
        total += n
print(total)
"#;
    let dir = tempfile::tempdir().unwrap();
    let sequence = sample(dir.path(), "crate-mesh");
    // Exports the hourglass layout into `out` every `every` frames; the rows h5py read.
    let rows_read = |out: &Path, every: &str| -> String {
        let exported = kpa(
            &[
                "--export",
                sequence.to_str().unwrap(),
                "--quiet",
                "--formats",
                "hourglass",
                "--every",
                every,
                "--out",
                out.to_str().unwrap(),
            ],
            "2",
        );
        assert!(exported.status.success());
        let output = Command::new(python)
            .args([
                "-c",
                script,
                out.join("crate-mesh/hourglass").to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        String::from_utf8_lossy(&output.stdout).trim().to_owned()
    };
    // 50 frames but the one of gap between the training and validation blocks.
    assert_eq!(rows_read(&dir.path().join("all"), "1"), "49");
    // One frame: the valid split is empty, and libhdf5 reads its empty arrays.
    assert_eq!(rows_read(&dir.path().join("one"), "50"), "1");
}

#[test]
fn a_klg_recording_exports_with_its_frames_written_as_images() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("log");
    std::fs::create_dir_all(&folder).unwrap();
    let camera = kpa::model::Intrinsics {
        fx_px: 132.0,
        fy_px: 132.0,
        cx_px: 79.5,
        cy_px: 59.5,
        width_px: 160,
        height_px: 120,
    };
    let recording = kpa::synth::SyntheticRecording::box_orbit(camera, 4);
    recording
        .write_klg_folder(
            &folder,
            "log",
            kpa::io::klg::KlgDepthEncoding::Zlib,
            kpa::io::klg::KlgImageEncoding::Jpeg,
        )
        .unwrap();
    std::fs::write(
        folder.join("sequence.toml"),
        "width_px = 160\nheight_px = 120\n",
    )
    .unwrap();
    // The box's top corners as a user's own four-keypoint class.
    let scene = kpa::synth::BoxScene::default();
    let (lo, hi) = (scene.box_min_m, scene.box_max_m);
    let keypoints = [(lo.x, lo.y), (hi.x, lo.y), (hi.x, hi.y), (lo.x, hi.y)]
        .iter()
        .enumerate()
        .map(|(i, (x, y))| kpa::model::annotation::AnnotatedKeypoint {
            name: format!("top_{i}"),
            position_m: [*x, *y, hi.z],
            normal: None,
            extra: serde_json::Map::new(),
        })
        .collect();
    let annotation = kpa::model::annotation::Annotation {
        objects: vec![kpa::model::annotation::AnnotatedObject {
            class: "box".to_owned(),
            instance: "box-1".to_owned(),
            keypoints,
            extra: serde_json::Map::new(),
        }],
        ..Default::default()
    };
    kpa::io::annotation::write_annotation(&folder.join("annotation.json"), &annotation).unwrap();
    let output = kpa(&["--export", folder.to_str().unwrap(), "--quiet"], "2");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let labels = folder.join("labels");
    let coco = read_coco(&labels.join("coco.json")).unwrap();
    assert_eq!(coco.images.len(), 4);
    for image in &coco.images {
        assert!(
            image.file_name.starts_with("labels/images/"),
            "{}",
            image.file_name
        );
        assert!(
            folder.join(&image.file_name).is_file(),
            "{}",
            image.file_name
        );
    }
    for entry in std::fs::read_dir(labels.join("yolo/images")).unwrap() {
        assert!(
            entry.unwrap().path().is_file(),
            "the link must resolve after the rename"
        );
    }
    assert_eq!(
        coco.categories[0].keypoints,
        ["top_0", "top_1", "top_2", "top_3"]
    );
}

#[test]
fn a_missing_sequence_folder_is_an_error_and_is_not_created() {
    let dir = tempfile::tempdir().unwrap();
    let annotation = dir.path().join("annotation.json");
    kpa::io::annotation::write_annotation(
        &annotation,
        &kpa::model::annotation::Annotation::default(),
    )
    .unwrap();
    let missing = dir.path().join("no-such-sequence");
    let output = kpa(
        &[
            "--export",
            missing.to_str().unwrap(),
            "--annotation",
            annotation.to_str().unwrap(),
            "--quiet",
        ],
        "2",
    );
    assert!(!output.status.success());
    assert!(
        String::from_utf8_lossy(&output.stderr).contains("not a folder"),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(!missing.exists());
}

#[test]
fn a_coarser_icp_target_labels_close_to_the_default_and_a_zero_step_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = sample(dir.path(), "crate-mesh");
    let seq = sequence.to_str().unwrap();
    let (fine, coarse) = (dir.path().join("fine"), dir.path().join("coarse"));
    for (out, step) in [(&fine, "1"), (&coarse, "2")] {
        let output = kpa(
            &[
                "--export",
                seq,
                "--quiet",
                "--formats",
                "coco",
                "--out",
                out.to_str().unwrap(),
                "--icp-target-step",
                step,
            ],
            "2",
        );
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let read = |out: &Path| read_coco(&out.join("crate-mesh/coco.json")).unwrap();
    let (a, b) = (read(&fine), read(&coarse));
    assert_eq!(a.annotations.len(), b.annotations.len());
    let mut moved: Vec<f64> = a
        .annotations
        .iter()
        .zip(&b.annotations)
        .flat_map(|(a, b)| {
            a.keypoints
                .iter()
                .zip(&b.keypoints)
                .filter_map(|(p, q)| Some((p.labelled_pixel()?, q.labelled_pixel()?)))
                .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
                .collect::<Vec<_>>()
        })
        .collect();
    moved.sort_by(f64::total_cmp);
    assert!(!moved.is_empty());
    assert!(
        moved.iter().any(|d| *d > 0.0),
        "the option changes something"
    );
    let median = moved[moved.len() / 2];
    assert!(median < 0.5, "median difference {median} px");

    let refused = kpa(&["--export", seq, "--icp-target-step", "0"], "2");
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("icp-target-step"), "{stderr}");
}
