//! A user's files are never lost: the export never deletes or replaces a sequence's own
//! files, replaces only its own outputs and only with `--force`, atomically (a killed run
//! leaves the old or the new labels whole, and the next run cleans up after it), never
//! writes one output from two runs at once, and keeps the old labels when a run labels
//! nothing or fails.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use common::{kpa, said as stderr};

use std::path::{Path, PathBuf};
use std::process::Command;

use rand::{Rng as _, SeedableRng as _};

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The names of the files a sample sequence consists of, to check that none was lost.
fn sequence_files(sequence: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let mut stack = vec![sequence.to_owned()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(dir).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                files.push(p.strip_prefix(sequence).unwrap().to_owned());
            }
        }
    }
    files.sort();
    files
}

/// Hidden leftovers (`.NAME.tmp-PID`, `.NAME.old-PID`, `.NAME.lock`) in `folder`.
fn leftovers(folder: &Path) -> Vec<String> {
    std::fs::read_dir(folder)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

#[test]
fn an_output_folder_that_is_holds_or_lies_inside_a_sequence_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = common::sample(dir.path(), "crate-mesh");
    let files = sequence_files(&sequence);
    // `--out` the sequence's parent makes the output folder the sequence itself.
    for (out, words) in [
        (dir.path().to_owned(), "is the sequence"),
        (
            dir.path().join("crate-mesh/rgb"),
            "lies inside the sequence",
        ),
        (dir.path().join("crate-mesh"), "lies inside the sequence"),
    ] {
        let run = kpa(&["--export", path(&sequence), "--out", path(&out), "--force"]);
        assert!(!run.status.success(), "--out {}", out.display());
        assert!(stderr(&run).contains(words), "{}", stderr(&run));
        assert_eq!(sequence_files(&sequence), files, "--out {}", out.display());
    }
    // An output folder holding the sequence: `runs/crate-mesh/crate-mesh` exported to
    // `--out runs` would replace `runs/crate-mesh`, which holds it.
    let runs = dir.path().join("runs");
    std::fs::create_dir_all(&runs).unwrap();
    let outer = common::sample(&runs, "crate-mesh");
    let inner = common::sample(&outer, "crate-mesh");
    let run = kpa(&[
        "--export",
        path(&inner),
        "--out",
        path(&runs),
        "--force",
        "--quiet",
    ]);
    assert!(!run.status.success());
    assert!(
        stderr(&run).contains("holds the sequence"),
        "{}",
        stderr(&run)
    );
    assert!(outer.join("annotation.json").is_file() && inner.join("mesh.ply").is_file());
    // The default, `<SEQ>/labels`, and `--out <SEQ>/labels` are the sequence's own.
    let run = kpa(&["--export", path(&inner), "--quiet"]);
    assert!(run.status.success(), "{}", stderr(&run));
    let run = kpa(&[
        "--export",
        path(&inner),
        "--out",
        path(&inner.join("labels")),
        "--quiet",
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
}

#[test]
fn a_killed_replacement_leaves_whole_labels_and_the_next_run_cleans_up() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = common::sample(dir.path(), "crate-mesh");
    let out = dir.path().join("out");
    let first = kpa(&[
        "--export",
        path(&sequence),
        "--out",
        path(&out),
        "--quiet",
        "--refine",
        "none",
    ]);
    assert!(first.status.success(), "{}", stderr(&first));
    let labels = out.join("crate-mesh");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
    let mut killed = 0;
    for _ in 0..12 {
        let mut child = Command::new(env!("CARGO_BIN_EXE_kpa"))
            .args([
                "--export",
                path(&sequence),
                "--out",
                path(&out),
                "--force",
                "--quiet",
            ])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(rng.random_range(5..400)));
        killed += usize::from(child.try_wait().unwrap().is_none());
        let _ = child.kill();
        let _ = child.wait();
        // Whatever the moment, the labels are whole, or (killed between the two renames)
        // whole beside it, for the next run to put back.
        let whole = labels.join("summary.json").is_file()
            || leftovers(&out)
                .iter()
                .any(|n| n.starts_with(".crate-mesh.old-"));
        assert!(whole, "{:?}", leftovers(&out));
        let next = kpa(&[
            "--export",
            path(&sequence),
            "--out",
            path(&out),
            "--force",
            "--quiet",
            "--refine",
            "none",
        ]);
        assert!(next.status.success(), "{}", stderr(&next));
        assert!(labels.join("summary.json").is_file() && labels.join("coco.json").is_file());
        assert!(leftovers(&out).is_empty(), "{:?}", leftovers(&out));
    }
    println!("{killed} of 12 runs killed while running");
    assert!(killed > 0);
}

#[test]
fn two_runs_to_the_same_output_never_both_report_success() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = common::sample(dir.path(), "gas-can-surfels");
    let out = dir.path().join("out");
    let spawn = || {
        Command::new(env!("CARGO_BIN_EXE_kpa"))
            .args(["--export", path(&sequence), "--out", path(&out), "--quiet"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn(), spawn());
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    assert_eq!(
        usize::from(a.status.success()) + usize::from(b.status.success()),
        1,
        "{} / {}",
        stderr(&a),
        stderr(&b)
    );
    let failed = if a.status.success() { &b } else { &a };
    assert!(
        stderr(failed).contains("another kpa run") || stderr(failed).contains("already exists"),
        "{}",
        stderr(failed)
    );
    assert!(out.join("gas-can-surfels/summary.json").is_file());
    assert!(leftovers(&out).is_empty(), "{:?}", leftovers(&out));
}

#[test]
fn a_run_that_labels_nothing_fails_and_keeps_the_old_labels() {
    let dir = tempfile::tempdir().unwrap();
    let sequence = common::sample(dir.path(), "crate-mesh");
    let out = dir.path().join("out");
    let first = kpa(&[
        "--export",
        path(&sequence),
        "--out",
        path(&out),
        "--quiet",
        "--refine",
        "none",
    ]);
    assert!(first.status.success());
    let before = std::fs::read(out.join("crate-mesh/coco.json")).unwrap();
    let empty = dir.path().join("empty.freiburg");
    std::fs::write(&empty, "# no poses\n").unwrap();
    let run = kpa(&[
        "--export",
        path(&sequence),
        "--out",
        path(&out),
        "--force",
        "--quiet",
        "--trajectory",
        path(&empty),
    ]);
    assert!(!run.status.success());
    assert!(
        stderr(&run).contains("no frame was labelled") && stderr(&run).contains("50 no pose"),
        "{}",
        stderr(&run)
    );
    assert_eq!(
        std::fs::read(out.join("crate-mesh/coco.json")).unwrap(),
        before
    );
}

#[test]
fn sequences_or_instances_that_would_share_an_output_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("a")).unwrap();
    std::fs::create_dir_all(dir.path().join("b")).unwrap();
    let a = common::sample(&dir.path().join("a"), "crate-mesh");
    let b = common::sample(&dir.path().join("b"), "crate-mesh");
    let out = dir.path().join("out");
    let run = kpa(&[
        "--export",
        path(&a),
        path(&b),
        "--out",
        path(&out),
        "--quiet",
    ]);
    assert!(!run.status.success());
    assert!(stderr(&run).contains("is also that of"), "{}", stderr(&run));
    assert!(!out.join("crate-mesh").exists());

    // Instances `a/b` and `a_b` would write the same shape model file.
    let annotation_path = a.join("annotation.json");
    let mut annotation: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&annotation_path).unwrap()).unwrap();
    let mut second = annotation["objects"][0].clone();
    annotation["objects"][0]["instance"] = "a/b".into();
    second["instance"] = "a_b".into();
    annotation["objects"].as_array_mut().unwrap().push(second);
    std::fs::write(&annotation_path, annotation.to_string()).unwrap();
    let run = kpa(&["--export", path(&a), "--out", path(&out), "--quiet"]);
    assert!(!run.status.success());
    assert!(
        stderr(&run).contains("\"a/b\" and \"a_b\" would both write shape_model/a_b.json"),
        "{}",
        stderr(&run)
    );
}

#[test]
fn a_failure_inside_one_sequence_stays_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let broken = common::sample(dir.path(), "crate-mesh");
    let good = common::sample(dir.path(), "gas-can-surfels");
    let out = dir.path().join("out");
    let run = Command::new(env!("CARGO_BIN_EXE_kpa"))
        .args([
            "--export",
            path(&broken),
            path(&good),
            "--out",
            path(&out),
            "--quiet",
            "--refine",
            "none",
        ])
        .env(kpa::export::run::PANIC_HOOK_VARIABLE, &broken)
        .output()
        .unwrap();
    assert!(!run.status.success());
    assert!(stderr(&run).contains("internal error"), "{}", stderr(&run));
    assert!(!out.join("crate-mesh").exists());
    assert!(out.join("gas-can-surfels/summary.json").is_file());
    assert!(leftovers(&out).is_empty(), "{:?}", leftovers(&out));
}
