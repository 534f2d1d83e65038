//! `kpa project`: a folder of sequences read as a project, each sequence's state from its
//! annotation and its labels, as a user sees them after annotating, skipping, exporting
//! and editing again.

mod common;

use kpa::io::annotation::{read_annotation, write_annotation};

#[test]
fn each_sequence_of_a_folder_says_where_it_stands_and_the_next_one_to_annotate() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("project");
    std::fs::create_dir(&root).unwrap();
    let a = common::sample(&root, "crate-mesh");
    std::fs::rename(&a, root.join("a")).unwrap();
    let a = root.join("a");
    let b = root.join("b");
    common::copy_dir(&a, &b);
    let c = root.join("c");
    common::copy_dir(&a, &c);
    let d = root.join("d");
    common::copy_dir(&a, &d);
    // A folder that is no recording is not listed.
    std::fs::create_dir(root.join("notes")).unwrap();
    std::fs::write(root.join("notes/todo.txt"), "x").unwrap();

    let mut partial = read_annotation(&b.join("annotation.json")).unwrap();
    partial.objects[0].keypoints.truncate(5);
    write_annotation(&b.join("annotation.json"), &partial).unwrap();
    let mut skipped = partial.clone();
    skipped.skip = true;
    skipped.skip_reason = Some("object half out of view".into());
    write_annotation(&c.join("annotation.json"), &skipped).unwrap();
    std::fs::write(d.join("annotation.json"), "{\"objects\": [").unwrap();

    let out = common::kpa(&["project", root.to_str().unwrap()]);
    let text = common::said(&out);
    assert!(out.status.success(), "{text}");
    let line = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(&format!("{name} ")))
            .unwrap_or_else(|| panic!("no line for {name} in {text}"))
            .to_owned()
    };
    assert!(line("a").ends_with("  12 keypoints placed"), "{text}");
    assert!(
        line("b").ends_with("in progress, 5 of 12 keypoints"),
        "{text}"
    );
    assert!(
        line("c").ends_with("skipped: object half out of view"),
        "{text}"
    );
    assert!(
        line("d").contains("annotation unreadable") && line("d").contains("line 1"),
        "{text}"
    );
    assert!(!text.contains("notes"), "{text}");
    assert!(
        text.contains("4 sequences in")
            && text.contains(
                "1 to annotate, 1 complete (0 exported, 1 to export), 1 skipped, 1 unreadable"
            ),
        "{text}"
    );
    assert!(
        text.contains(&format!("next unfinished: {}", b.display())),
        "{text}"
    );

    // Exported into a labels folder of the project's: up to date, until the annotation
    // is saved again.
    let labels = dir.path().join("labels");
    let export = common::kpa(&[
        "--export",
        a.to_str().unwrap(),
        "--refine",
        "none",
        "--formats",
        "coco",
        "--out",
        labels.to_str().unwrap(),
    ]);
    assert!(export.status.success(), "{}", common::said(&export));
    let with_out = |root: &std::path::Path| {
        common::said(&common::kpa(&[
            "project",
            root.to_str().unwrap(),
            "--out",
            labels.to_str().unwrap(),
        ]))
    };
    let text = with_out(&root);
    assert!(text.contains("12 keypoints placed, exported"), "{text}");
    // Without --out, the labels are looked for in <sequence>/labels, where there are none.
    let plain = common::said(&common::kpa(&["project", root.to_str().unwrap()]));
    assert!(
        !plain.contains("placed, exported") && plain.contains("0 exported"),
        "{plain}"
    );
    std::thread::sleep(std::time::Duration::from_millis(20));
    let annotation = read_annotation(&a.join("annotation.json")).unwrap();
    write_annotation(&a.join("annotation.json"), &annotation).unwrap();
    let text = with_out(&root);
    assert!(
        text.contains("12 keypoints placed, labels older than the annotation"),
        "{text}"
    );

    // A folder without sequences is refused in words.
    let out = common::kpa(&["project", root.join("notes").to_str().unwrap()]);
    common::fails_saying(&out, &["notes", "no subfolder is a sequence"]);
}
