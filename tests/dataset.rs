//! Many sequences' exports merged into one dataset (`kpa dataset`, `--merge`): unique ids,
//! every image in exactly one split, no sequence in two, the files as their trainers read
//! them, blocks with gaps for one sequence, and the split list file's errors.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use kpa::dataset::{DatasetError, DatasetOptions, merge_exports};
use kpa::export::run::{ExportOptions, export_sequences};
use kpa::io::coco::{CocoVisibility, read_coco};
use kpa::refine::RefineMethod;
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};

const SPLITS: [&str; 3] = ["train", "val", "test"];

/// Synthetic sequences of `classes` (one each, `frames` frames), exported without
/// refinement into `dir/out`; the export folders.
fn exported(dir: &Path, classes: &[&str], frames: usize) -> Vec<PathBuf> {
    let sequences: Vec<PathBuf> = classes
        .iter()
        .enumerate()
        .map(|(i, class)| {
            let folder = dir.join(format!("seq-{i}-{class}"));
            let options = SynthOptions {
                class: (*class).to_owned(),
                frames,
                seed: i as u64 + 1,
                width_px: 160,
                height_px: 120,
                ..SynthOptions::default()
            };
            write_synthetic_sequence(&folder, &options, false).unwrap();
            folder
        })
        .collect();
    let options = ExportOptions {
        out: Some(dir.join("out")),
        refine: RefineMethod::None,
        quiet: true,
        ..ExportOptions::default()
    };
    export_sequences(&sequences, &options)
        .into_iter()
        .map(|r| r.unwrap().output.unwrap())
        .collect()
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn three_sequences_merge_into_one_dataset_split_by_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let exports = exported(dir.path(), &["crate", "barrel", "crate"], 10);
    let out = dir.path().join("dataset");
    let summary = merge_exports(&exports, &out, &DatasetOptions::default()).unwrap();
    assert_eq!(summary.sequences, 3);
    assert_eq!(summary.classes, vec!["barrel", "crate"]);
    // The summary line's visible fractions: each split's classes, means of stats.json's.
    let stats = read_json(&out.join("stats.json"));
    for (split, classes) in &summary.mean_visible_fraction {
        for (class, mean) in classes {
            let fractions = stats["classes"][split.name()][class]["visible_fraction"]
                .as_object()
                .unwrap()
                .values()
                .map(|v| v.as_f64().unwrap())
                .collect::<Vec<_>>();
            let expected = fractions.iter().sum::<f64>() / fractions.len() as f64;
            assert!((mean - expected).abs() < 1e-12);
            assert!(
                summary
                    .line()
                    .contains(&format!("{split} {class} {:.0}%", 100.0 * mean))
            );
        }
    }
    assert!(
        summary
            .line()
            .contains("30 images (train 10, val 10, test 10)"),
        "{}",
        summary.line()
    );

    // No sequence in two splits, every sequence in one.
    let splits = read_json(&out.join("splits.json"));
    let split_of: BTreeMap<String, String> = splits
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["sequence"].as_str().unwrap().to_owned(),
                s["split"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    assert_eq!(split_of.len(), 3);
    assert_eq!(
        split_of.values().collect::<BTreeSet<_>>().len(),
        3,
        "{split_of:?}"
    );

    // COCO: ids unique over all splits, one category list with the classes' keypoint
    // names, each image once, its file where file_name says, and its sequence's split.
    let (mut image_ids, mut annotation_ids, mut files) =
        (BTreeSet::new(), BTreeSet::new(), BTreeSet::new());
    for split in SPLITS {
        let coco = read_coco(&out.join(format!("coco/{split}.json"))).unwrap();
        let names: Vec<&str> = coco.categories.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, vec!["barrel", "crate"]);
        assert_eq!(coco.categories[1].keypoints.len(), 12);
        assert_eq!(coco.categories[1].keypoints[0], "bottom_front_left");
        assert_eq!(coco.images.len(), 10);
        for image in &coco.images {
            assert!(image_ids.insert(image.id), "image id {} twice", image.id);
            assert!(files.insert(image.file_name.clone()));
            assert!(out.join(&image.file_name).is_file(), "{}", image.file_name);
            assert!(image.file_name.starts_with(&format!("images/{split}/")));
            let sequence = &image.file_name[format!("images/{split}/").len()..]
                .rsplit_once('_')
                .unwrap()
                .0;
            assert_eq!(split_of[*sequence], split, "{}", image.file_name);
        }
        for annotation in &coco.annotations {
            assert!(annotation_ids.insert(annotation.id));
            assert!(coco.images.iter().any(|i| i.id == annotation.image_id));
            let class = &coco.categories[annotation.category_id as usize - 1];
            assert_eq!(annotation.keypoints.len(), class.keypoints.len());
        }
    }
    assert_eq!(image_ids.len(), 30);

    // YOLO rows: class, box and 3 columns per keypoint of the largest class, normalised.
    let yaml = std::fs::read_to_string(out.join("yolo/dataset.yaml")).unwrap();
    assert!(yaml.contains("kpt_shape: [12, 3]"), "{yaml}");
    for split in SPLITS {
        for entry in std::fs::read_dir(out.join("yolo/labels").join(split)).unwrap() {
            let text = std::fs::read_to_string(entry.unwrap().path()).unwrap();
            for row in text.lines() {
                let columns: Vec<f64> = row.split(' ').map(|c| c.parse().unwrap()).collect();
                assert_eq!(columns.len(), 5 + 12 * 3, "{row}");
                assert!([0.0, 1.0].contains(&columns[0]));
                assert!(columns[1..5].iter().all(|v| (0.0..=1.0).contains(v)));
                for k in columns[5..].chunks(3) {
                    assert!((0.0..=1.0).contains(&k[0]) && (0.0..=1.0).contains(&k[1]));
                    assert!([0.0, 1.0, 2.0].contains(&k[2]));
                }
            }
        }
    }

    // Hourglass: one row per object in train and valid (and test), channels of both
    // classes (barrel's then crate's block), image lists naming the linked images.
    let classes = read_json(&out.join("hourglass/annot/classes.json"));
    let channels = classes["channels"].as_u64().unwrap();
    assert_eq!(
        channels,
        12 + classes["classes"][0]["keypoints"].as_array().unwrap().len() as u64
    );
    for (split, file) in [("train", "train"), ("val", "valid"), ("test", "test")] {
        let h5 = hdf5_pure::File::open(out.join(format!("hourglass/annot/{file}.h5"))).unwrap();
        let part = h5.dataset("part").unwrap().shape().unwrap();
        let coco = read_coco(&out.join(format!("coco/{split}.json"))).unwrap();
        assert_eq!(part, vec![coco.annotations.len() as u64, channels, 2]);
        let names = std::fs::read_to_string(out.join(format!("hourglass/annot/{file}_images.txt")))
            .unwrap();
        assert_eq!(names.lines().count(), coco.annotations.len());
        assert!(
            names
                .lines()
                .all(|n| out.join("hourglass/images").join(n).is_file())
        );
    }

    check_stats(&out);
    check_bop_scenes(&out);

    // Shape models per class: the crate's from its two instances, with one mode.
    let crate_model = read_json(&out.join("shape_models/crate.json"));
    assert_eq!(crate_model["instances"].as_array().unwrap().len(), 2);
    assert_eq!(crate_model["modes"].as_array().unwrap().len(), 1);
    assert!(out.join("shape_models/barrel.dat").is_file());

    // An existing dataset is not replaced without force, and is with it.
    let again = merge_exports(&exports, &out, &DatasetOptions::default());
    assert!(
        again
            .as_ref()
            .is_err_and(|e| e.to_string().contains("--force")),
        "{again:?}"
    );
    let forced = DatasetOptions {
        force: true,
        seed: 5,
        ..DatasetOptions::default()
    };
    assert!(merge_exports(&exports, &out, &forced).is_ok());
}

/// `stats.json` agrees with the COCO files: images and objects per split and class,
/// visible fractions per keypoint.
fn check_stats(out: &Path) {
    // Stats: images and objects per split and class, visible fractions per keypoint
    // counted from the COCO files.
    let stats = read_json(&out.join("stats.json"));
    for split in SPLITS {
        let coco = read_coco(&out.join(format!("coco/{split}.json"))).unwrap();
        assert_eq!(stats["images"][split], 10);
        for category in &coco.categories {
            let of_class: Vec<_> = coco
                .annotations
                .iter()
                .filter(|a| a.category_id == category.id)
                .collect();
            let entry = &stats["classes"][split][&category.name];
            if of_class.is_empty() {
                assert!(entry.is_null());
                continue;
            }
            assert_eq!(entry["objects"], of_class.len());
            for (j, name) in category.keypoints.iter().enumerate() {
                let visible = of_class
                    .iter()
                    .filter(|a| a.keypoints[j].visibility == CocoVisibility::Visible)
                    .count() as f64
                    / of_class.len() as f64;
                let stated = entry["visible_fraction"][name].as_f64().unwrap();
                assert!((stated - visible).abs() < 1e-12, "{split} {name}");
            }
        }
    }
}

/// One BOP scene per sequence in its split, with the dataset's object ids.
fn check_bop_scenes(out: &Path) {
    // BOP: one scene per sequence in its split, object ids the dataset's.
    let mut scenes = 0;
    for split in SPLITS {
        for scene in std::fs::read_dir(out.join("bop").join(split)).unwrap() {
            let scene = scene.unwrap().path();
            scenes += 1;
            let gt = read_json(&scene.join("scene_gt.json"));
            assert_eq!(gt.as_object().unwrap().len(), 10);
            let objects = read_json(&scene.join("objects.json"));
            let class = objects[0]["class"].as_str().unwrap();
            let id = if class == "barrel" { 1 } else { 2 };
            for entry in gt.as_object().unwrap().values() {
                assert_eq!(entry[0]["obj_id"], id);
            }
        }
    }
    assert_eq!(scenes, 3);
}

#[test]
fn the_yolo_dataset_is_laid_out_as_ultralytics_finds_it() {
    // Ultralytics (docs.ultralytics.com/datasets/pose, ultralytics/data/utils.py
    // img2label_paths): a split given as a folder lists its images; each image's label
    // is the path with the last `/images/` replaced by `/labels/` and the extension by
    // `.txt`; `kpt_shape: [K, 3]` gives the columns; `flip_idx` is a permutation of K.
    let dir = tempfile::tempdir().unwrap();
    let exports = exported(dir.path(), &["crate", "crate"], 6);
    let out = dir.path().join("run #3: merged");
    merge_exports(&exports, &out, &DatasetOptions::default()).unwrap();
    let yaml = std::fs::read_to_string(out.join("yolo/dataset.yaml")).unwrap();
    let value = |key: &str| -> String {
        let line = yaml
            .lines()
            .find(|l| l.starts_with(&format!("{key}: ")))
            .unwrap_or_else(|| panic!("no {key} in {yaml}"));
        let raw = line[key.len() + 2..].trim();
        if raw.starts_with('"') {
            serde_json::from_str(raw).unwrap()
        } else {
            raw.to_owned()
        }
    };
    let root = PathBuf::from(value("path"));
    assert_eq!(root, std::path::absolute(out.join("yolo")).unwrap());
    let mut found = 0;
    for split in ["train", "val"] {
        let folder = root.join(value(split));
        for image in std::fs::read_dir(&folder).unwrap() {
            let image = image.unwrap().path().display().to_string();
            let at = image.rfind("/images/").unwrap();
            let label = format!("{}/labels/{}", &image[..at], &image[at + 8..]);
            let label = Path::new(&label).with_extension("txt");
            let rows = std::fs::read_to_string(&label).unwrap();
            assert_eq!(rows.lines().count(), 1, "{}", label.display());
            found += 1;
        }
    }
    assert_eq!(found, 12);
    assert_eq!(value("kpt_shape"), "[12, 3]");
    let flip: Vec<usize> = value("flip_idx")
        .trim_matches(['[', ']'])
        .split(", ")
        .map(|v| v.parse().unwrap())
        .collect();
    let mut sorted = flip.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, (0..12).collect::<Vec<_>>());
    assert!(flip.iter().enumerate().all(|(i, &j)| flip[j] == i));
    assert!(yaml.contains("names:\n  0: \"crate\"\n"), "{yaml}");
}

#[test]
fn one_sequence_splits_into_contiguous_blocks_with_gaps() {
    let dir = tempfile::tempdir().unwrap();
    let exports = exported(dir.path(), &["barrier"], 40);
    let out = dir.path().join("dataset");
    let options = DatasetOptions {
        gap_frames: Some(2),
        ..DatasetOptions::default()
    };
    let summary = merge_exports(&exports, &out, &options).unwrap();
    assert_eq!(summary.split_by, "frames");
    // 40 frames: 6 validate and 4 test, after gaps of 2; 26 train.
    assert!(
        summary
            .line()
            .contains("36 images (train 26, val 6, test 4)"),
        "{}",
        summary.line()
    );
    let blocks = read_json(&out.join("splits.json"))[0]["blocks"].clone();
    let block = |i: usize| {
        (
            blocks[i]["split"].as_str().unwrap().to_owned(),
            blocks[i]["first_frame"].as_u64().unwrap(),
            blocks[i]["last_frame"].as_u64().unwrap(),
        )
    };
    assert_eq!(blocks.as_array().unwrap().len(), 3);
    assert_eq!(block(0), ("train".to_owned(), 0, 25));
    assert_eq!(block(1), ("val".to_owned(), 28, 33));
    assert_eq!(block(2), ("test".to_owned(), 36, 39));
    // The gap frames are in no split.
    let mut all = Vec::new();
    for split in SPLITS {
        let coco = read_coco(&out.join(format!("coco/{split}.json"))).unwrap();
        all.extend(coco.images.iter().map(|i| i.file_name.clone()));
    }
    assert_eq!(all.len(), 36);
    assert!(
        !all.iter()
            .any(|f| f.ends_with("_000026.png") || f.ends_with("_000035.png"))
    );
}

#[test]
fn a_split_list_file_fixes_the_splits_and_its_mistakes_name_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let exports = exported(dir.path(), &["crate", "crate"], 4);
    let names: Vec<String> = exports
        .iter()
        .map(|e| e.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    let list = dir.path().join("splits.txt");
    let merge = |text: &str| {
        std::fs::write(&list, text).unwrap();
        let options = DatasetOptions {
            split_file: Some(list.clone()),
            force: true,
            ..DatasetOptions::default()
        };
        merge_exports(&exports, &dir.path().join("dataset"), &options)
    };
    let summary = merge(&format!("# fixed\n{} test\n{} train\n", names[0], names[1])).unwrap();
    assert!(
        summary.line().contains("(train 4, val 0, test 4)"),
        "{}",
        summary.line()
    );
    let message = |result: Result<_, DatasetError>| result.unwrap_err().to_string();
    let line = message(merge(&format!("{} test\n{} holdout\n", names[0], names[1])));
    assert!(
        line.contains("splits.txt, line 2") && line.contains("holdout"),
        "{line}"
    );
    let unknown = message(merge(&format!("{} test\nnot-a-sequence val\n", names[0])));
    assert!(
        unknown.contains("line 2") && unknown.contains("not-a-sequence"),
        "{unknown}"
    );
    let missing = message(merge(&format!("{} test\n", names[0])));
    assert!(
        missing.contains(&names[1]) && missing.contains("not listed"),
        "{missing}"
    );
    let twice = message(merge(&format!("{0} test\n{0} val\n", names[0])));
    assert!(twice.contains("listed twice"), "{twice}");
    // A folder that is no export is named.
    let not = merge_exports(
        &[dir.path().to_owned()],
        &dir.path().join("d2"),
        &DatasetOptions::default(),
    );
    assert!(message(not).contains("not a kpa export"));
}

#[test]
fn export_with_merge_labels_the_sequences_and_writes_the_dataset_beside_them() {
    let dir = tempfile::tempdir().unwrap();
    let mut sequences = Vec::new();
    for (i, class) in ["crate", "barrel"].iter().enumerate() {
        let folder = dir.path().join(format!("rec-{i}"));
        let options = SynthOptions {
            class: (*class).to_owned(),
            frames: 5,
            seed: 9 + i as u64,
            width_px: 160,
            height_px: 120,
            ..SynthOptions::default()
        };
        write_synthetic_sequence(&folder, &options, false).unwrap();
        sequences.push(folder);
    }
    let out = dir.path().join("labels");
    let run = || {
        std::process::Command::new(env!("CARGO_BIN_EXE_kpa"))
            .arg("--export")
            .args(&sequences)
            .args(["--out", out.to_str().unwrap()])
            .args(["--refine", "none", "--quiet", "--merge", "--seed", "3"])
            .output()
            .unwrap()
    };
    let output = run();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains(
            "dataset of 2 sequences (split by sequence): 10 images (train 5, val 5, test 0)"
        ),
        "{stdout}"
    );
    assert!(out.join("rec-0/coco.json").is_file() && out.join("dataset/coco/val.json").is_file());
    // Again without --force: the labels and the dataset are kept, and it says so.
    let again = run();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
}
