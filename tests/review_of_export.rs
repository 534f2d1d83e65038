//! A review of an export measures the labels that export wrote: it labels with the
//! setup the export recorded in `summary.json` (the objects and their classes, the
//! trajectory and its clock, the frames and the method's warm-started runs), whatever the
//! sequence's folder says by the time of the review.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use std::path::Path;

use kpa::io::class_schema::ClassLibrary;
use kpa::io::coco::{CocoDataset, read_coco, write_coco};
use kpa::pipeline::PipelineParams;
use kpa::refine::RefineMethod;

/// Per reference keypoint that both label, in the reference's order, the distance from
/// the reference to the labels of `labels` (a COCO file kpa wrote).
fn distances_from(labels: &CocoDataset, reference: &CocoDataset) -> Vec<f64> {
    let mut distances = Vec::new();
    for image in &reference.images {
        let Some(labelled) = labels
            .images
            .iter()
            .find(|i| i.file_name == image.file_name)
        else {
            continue;
        };
        for wanted in reference
            .annotations
            .iter()
            .filter(|a| a.image_id == image.id)
        {
            let Some(found) = labels
                .annotations
                .iter()
                .find(|a| a.image_id == labelled.id && a.instance == wanted.instance)
            else {
                continue;
            };
            for (label, reference_keypoint) in found.keypoints.iter().zip(&wanted.keypoints) {
                if let (Some(a), Some(b)) =
                    (label.labelled_pixel(), reference_keypoint.labelled_pixel())
                {
                    distances.push((a[0] - b[0]).hypot(a[1] - b[1]));
                }
            }
        }
    }
    distances
}

/// The crate's keypoints in reverse order, as a class of the project's own.
fn write_reversed_crate_class(folder: &Path) -> Vec<String> {
    let library = ClassLibrary::built_in();
    let names: Vec<String> = library
        .get("crate")
        .unwrap()
        .keypoints
        .iter()
        .rev()
        .cloned()
        .collect();
    std::fs::create_dir_all(folder).unwrap();
    let list: Vec<String> = names.iter().map(|n| format!("{n:?}")).collect();
    std::fs::write(
        folder.join("my_crate.toml"),
        format!("name = \"my_crate\"\nkeypoints = [{}]\n", list.join(", ")),
    )
    .unwrap();
    names
}

#[test]
fn a_review_of_an_export_measures_the_labels_the_export_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = common::sample(dir.path(), "crate-mesh");
    // The object is of a class the project defines (`--classes`), whose keypoint order is
    // not the order they were placed in.
    let classes = dir.path().join("classes");
    let names = write_reversed_crate_class(&classes);
    let annotation_path = sequence.join("annotation.json");
    let mut annotation: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&annotation_path).unwrap()).unwrap();
    for object in annotation["objects"].as_array_mut().unwrap() {
        object["class"] = "my_crate".into();
    }
    std::fs::write(&annotation_path, annotation.to_string()).unwrap();
    // The trajectory's clock is set in the folder.
    std::fs::write(
        sequence.join("sequence.toml"),
        "trajectory_offset_s = 0.006\n",
    )
    .unwrap();
    let out = dir.path().join("labels");
    let export = common::kpa(&[
        "--export",
        sequence.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--trajectory",
        sequence.join("groundtruth.txt").to_str().unwrap(),
        "--classes",
        classes.to_str().unwrap(),
        "--every",
        "2",
        "--formats",
        "coco",
        "--quiet",
    ]);
    assert!(export.status.success(), "{}", common::said(&export));
    // Since the export, the folder's clock and the class's file changed; the review of the
    // export labels as the export did all the same.
    std::fs::remove_file(sequence.join("sequence.toml")).unwrap();
    std::fs::remove_dir_all(&classes).unwrap();

    // The reference: the sample's simulated clicks, for the project's class and its order.
    let mut reference = read_coco(&sequence.join("synthetic/manual_labels.coco.json")).unwrap();
    for category in &mut reference.categories {
        category.name = "my_crate".to_owned();
        category.keypoints.clone_from(&names);
        category.skeleton.clear();
        category.flip_pairs.clear();
    }
    for annotation in &mut reference.annotations {
        annotation.keypoints.reverse();
    }
    let reference_path = dir.path().join("reference.coco.json");
    write_coco(&reference_path, &reference).unwrap();

    let export = out.join("crate-mesh");
    let review = kpa::review::review(&export, &reference_path, PipelineParams::default()).unwrap();
    let labels = read_coco(&export.join("coco.json")).unwrap();
    let expected = distances_from(&labels, &reference);
    // Every 5th frame has clicks and every 2nd was exported: frames 0, 10, 20, 30 and 40,
    // 12 keypoints each, those in the image compared.
    assert_eq!(review.matched_images, 5, "{review:?}");
    assert!(expected.len() >= 40, "{expected:?}");
    let reviewed = &review.distances[&("all".to_owned(), RefineMethod::Icp)];
    assert_eq!(reviewed.len(), expected.len());
    for (i, (a, b)) in reviewed.iter().zip(&expected).enumerate() {
        assert!(
            (a - b).abs() < 1e-9,
            "keypoint {i}: the review measured {a} px, the export's labels are {b} px off"
        );
    }
}
