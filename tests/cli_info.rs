//! `kpa info` as a user runs it, on the bundled sample and the real recording.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use std::path::Path;
use std::process::Command;

use common::shared_data;

fn kpa(args: &[&str]) -> (bool, String, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_kpa"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    (
        output.status.success(),
        String::from_utf8(output.stdout).unwrap(),
        String::from_utf8(output.stderr).unwrap(),
    )
}

#[test]
fn info_on_each_bundled_sample_prints_its_facts() {
    for (sample, kind) in [
        ("crate-mesh", "mesh, "),
        ("gas-can-surfels", "surfel map, "),
    ] {
        let (ok, stdout, stderr) = kpa(&["info", &format!("sample_sequences/{sample}")]);
        assert!(ok, "{stderr}");
        for wanted in [
            "(TUM RGB-D lists)",
            "frames          50",
            "50 RGB, 50 depth images -> 50 pairs within 0.02 s",
            "resolution      320x240 px",
            "5000 units/m (TUM RGB-D default)",
            "fx 264.000 fy 264.000 cx 159.500 cy 119.500 px",
            "recording.freiburg (discovered: the reconstruction's estimate; groundtruth.txt also present): 50 poses, 50/50 frames with a pose",
            kind,
            "bounding box [-2.000, -2.000, -0.800]",
            "problems        0 errors, 0 warnings",
        ] {
            assert!(
                stdout.contains(wanted),
                "{sample}: missing {wanted:?} in\n{stdout}"
            );
        }
    }
}

#[test]
fn info_json_on_a_bundled_sample_is_machine_readable() {
    let (ok, stdout, stderr) = kpa(&["info", "sample_sequences/crate-mesh", "--json"]);
    assert!(ok, "{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(report["frames"], 50);
    assert_eq!(report["layout"], "tum");
    assert_eq!(report["resolution_px"], serde_json::json!([320, 240]));
    assert_eq!(report["intrinsics"]["value"]["fx_px"], 264.0);
    assert_eq!(report["trajectory"]["frames_with_pose"], 50);
    assert_eq!(report["reconstruction"]["kind"], "mesh");
    let median = report["median_depth_m"].as_f64().unwrap();
    assert!((0.6..1.5).contains(&median), "{median}");
    assert_eq!(report["problems"], serde_json::json!([]));
}

#[test]
fn info_on_the_real_recording_prints_its_facts() {
    let Some(path) = shared_data("apc-tabletop-realsense") else {
        return;
    };
    let (ok, stdout, stderr) = kpa(&["info", path.to_str().unwrap(), "--verify"]);
    assert!(ok, "{stderr}");
    for wanted in [
        "(7-Scenes / 3DMatch frame files)",
        "frames          50",
        "resolution      640x480 px",
        "1000 units/m",
        "fx 615.195 fy 615.195 cx 298.443 cy 247.519 px",
        "intrinsics.K.txt",
        "50 poses, 50/50 frames with a pose",
        "mesh, 68194 vertices, 120000 triangles",
        "problems        0 errors, 1 warnings",
        "annotation.json: no annotation yet",
    ] {
        assert!(stdout.contains(wanted), "missing {wanted:?} in\n{stdout}");
    }
}

#[test]
fn info_on_a_damaged_sequence_lists_its_problems_and_a_missing_folder_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    kpa::synth::SyntheticRecording::box_orbit(common::SMALL_CAMERA, 3)
        .write_tum(dir.path())
        .unwrap();
    std::fs::write(
        dir.path().join("groundtruth.txt"),
        "1305031102.175304 0 0 0 0 0 0 1\nnot a pose\n",
    )
    .unwrap();
    let (ok, stdout, _) = kpa(&["info", dir.path().to_str().unwrap()]);
    assert!(!ok, "errors make `kpa info` exit non-zero");
    assert!(
        stdout.contains("groundtruth.txt, line 2: pose rejected"),
        "{stdout}"
    );
    assert!(stdout.contains("2 of 3 frames have no pose"), "{stdout}");

    let (ok, _, stderr) = kpa(&["info", Path::new("no/such/folder").to_str().unwrap()]);
    assert!(!ok);
    assert!(stderr.contains("no/such/folder: not a folder"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
