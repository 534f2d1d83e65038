//! One rule decides an object's keypoint list everywhere; an annotation that departs
//! from it (keypoint names not in the class's schema, a name placed twice, a schema
//! keypoint left unplaced) is reported by `kpa info`, and the export refuses such an
//! object by name (the others go on) unless asked to drop the keypoints.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use common::{kpa, said as text};

use std::path::Path;

/// Renames keypoints of the sample's gas can as a user with older names would have them,
/// and adds a second object that matches its schema.
fn annotate_with_old_names(sequence: &Path) {
    let path = sequence.join("annotation.json");
    let mut annotation: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let good = annotation["objects"][0].clone();
    let keypoints = annotation["objects"][0]["keypoints"]
        .as_array_mut()
        .unwrap();
    keypoints[9]["name"] = "handle_back".into();
    keypoints[8]["name"] = "spout_cap".into();
    let mut second = good;
    second["instance"] = "gas_can-2".into();
    annotation["objects"].as_array_mut().unwrap().push(second);
    std::fs::write(&path, annotation.to_string()).unwrap();
}

#[test]
fn unknown_names_are_reported_and_their_object_refused_unless_dropping_is_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = common::sample(dir.path(), "gas-can-surfels");
    annotate_with_old_names(&sequence);
    let seq = sequence.to_str().unwrap();

    let info = kpa(&["info", seq]);
    assert!(
        !info.status.success(),
        "kpa info must exit non-zero on errors"
    );
    let said = text(&info);
    assert!(
        said.contains("object \"gas_can-1\": keypoints \"spout_cap\", \"handle_back\" are not in the schema of class \"gas_can\" (assets/classes/gas_can.toml)"),
        "{said}"
    );
    assert!(
        said.contains("keypoints \"spout_tip\", \"handle_center\" of the schema of class \"gas_can\" (assets/classes/gas_can.toml) are not placed"),
        "{said}"
    );

    let out = dir.path().join("out");
    let export = kpa(&[
        "--export",
        seq,
        "--out",
        out.to_str().unwrap(),
        "--refine",
        "none",
        "--quiet",
    ]);
    assert!(export.status.success(), "{}", text(&export));
    let said = text(&export);
    assert!(
        said.contains("\"gas_can-1\"") && said.contains("object not labelled"),
        "{said}"
    );
    let coco: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("gas-can-surfels/coco.json")).unwrap())
            .unwrap();
    let instances: std::collections::BTreeSet<&str> = coco["annotations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["instance"].as_str().unwrap())
        .collect();
    assert_eq!(instances.into_iter().collect::<Vec<_>>(), ["gas_can-2"]);
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("gas-can-surfels/summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["refused_objects"].as_array().unwrap().len(), 1);

    let allowed = kpa(&[
        "--export",
        seq,
        "--out",
        out.to_str().unwrap(),
        "--refine",
        "none",
        "--quiet",
        "--force",
        "--allow-unknown-keypoints",
    ]);
    assert!(allowed.status.success(), "{}", text(&allowed));
    let coco: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("gas-can-surfels/coco.json")).unwrap())
            .unwrap();
    let first = coco["annotations"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["instance"] == "gas_can-1")
        .unwrap();
    // The two renamed keypoints are the schema's last two: written as not labelled.
    let keypoints = first["keypoints"].as_array().unwrap();
    assert_eq!(keypoints.len(), 30);
    assert!(keypoints[24..].iter().all(|v| v.as_f64() == Some(0.0)));
}

#[test]
fn a_name_placed_twice_is_an_error_that_names_the_object_and_stops_the_export() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = common::sample(dir.path(), "crate-mesh");
    let path = sequence.join("annotation.json");
    let mut annotation: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let keypoints = annotation["objects"][0]["keypoints"]
        .as_array_mut()
        .unwrap();
    keypoints[1]["name"] = keypoints[0]["name"].clone();
    std::fs::write(&path, annotation.to_string()).unwrap();
    let seq = sequence.to_str().unwrap();
    let info = kpa(&["info", seq]);
    assert!(!info.status.success());
    assert!(
        text(&info).contains(
            "annotation.json: object \"crate-1\", keypoint \"bottom_front_left\" is annotated twice"
        ),
        "{}",
        text(&info)
    );
    let export = kpa(&[
        "--export",
        seq,
        "--out",
        dir.path().join("out").to_str().unwrap(),
        "--quiet",
    ]);
    assert!(!export.status.success());
    assert!(
        text(&export).contains("is annotated twice"),
        "{}",
        text(&export)
    );
    assert!(!dir.path().join("out/crate-mesh").exists());
}

/// `kpa` with its settings folder (and so its user classes) in `config`.
fn kpa_with_config(config: &Path, args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_kpa"))
        .args(args)
        .env("KPA_CONFIG_DIR", config)
        .output()
        .unwrap()
}

#[test]
fn the_users_classes_and_classes_folders_give_a_class_its_keypoint_order() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = common::sample(dir.path(), "gas-can-surfels");
    let seq = sequence.to_str().unwrap();
    // The object's class is one kpa does not ship: its list comes from a user's schema.
    let path = sequence.join("annotation.json");
    let mut annotation: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    annotation["objects"][0]["class"] = "jerrycan".into();
    let mut names: Vec<String> = annotation["objects"][0]["keypoints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| k["name"].as_str().unwrap().to_owned())
        .collect();
    std::fs::write(&path, annotation.to_string()).unwrap();
    names.reverse();
    let schema = |names: &[String]| {
        format!(
            "name = \"jerrycan\"\nkeypoints = [{}]\n",
            names
                .iter()
                .map(|n| format!("\"{n}\""))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    let config = dir.path().join("config");
    std::fs::create_dir_all(config.join("classes")).unwrap();
    std::fs::write(config.join("classes/jerrycan.toml"), schema(&names)).unwrap();
    std::fs::write(config.join("classes/broken.toml"), "name = [").unwrap();

    // The user's folder is read by every command; its broken file is named, not fatal.
    let info = kpa_with_config(&config, &["info", seq]);
    let said = text(&info);
    assert!(info.status.success(), "{said}");
    assert!(said.contains("broken.toml"), "{said}");
    let out = dir.path().join("out");
    let export = |extra: &[&str]| {
        let mut args = vec![
            "--export",
            seq,
            "--out",
            out.to_str().unwrap(),
            "--refine",
            "none",
            "--formats",
            "coco",
            "--force",
        ];
        args.extend_from_slice(extra);
        let run = kpa_with_config(&config, &args);
        assert!(run.status.success(), "{}", text(&run));
        let coco: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("gas-can-surfels/coco.json")).unwrap())
                .unwrap();
        coco["categories"][0]["keypoints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k.as_str().unwrap().to_owned())
            .collect::<Vec<String>>()
    };
    assert_eq!(export(&[]), names);

    // A --classes folder replaces the user's class of the same name.
    let project = dir.path().join("project-classes");
    std::fs::create_dir(&project).unwrap();
    names.rotate_left(3);
    std::fs::write(project.join("jerrycan.toml"), schema(&names)).unwrap();
    assert_eq!(export(&["--classes", project.to_str().unwrap()]), names);

    // A --classes folder that does not read is an error that names it.
    let missing = dir.path().join("no-such-classes");
    let run = kpa_with_config(
        &config,
        &["--export", seq, "--classes", missing.to_str().unwrap()],
    );
    common::fails_saying(&run, &["no-such-classes"]);
}
