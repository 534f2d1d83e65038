//! The trajectory's clock: `trajectory_offset_s` looks poses up that many seconds from the
//! images' timestamps, and [`estimate_trajectory_offset`] finds the offset from the depth
//! images alone. The synthetic truth is a trajectory re-stamped by a known offset; the
//! real case is the shared TUM fr1/rpy frames, whose motion-capture poses fit their depth
//! best about 17 ms early.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use std::path::Path;

use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::io::trajectory_clock::{ClockParams, estimate_trajectory_offset};
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};

/// Writes `groundtruth.txt`'s poses to `out` with every timestamp moved by `shift_s`.
fn restamp(groundtruth: &Path, out: &Path, shift_s: f64) {
    let text = std::fs::read_to_string(groundtruth).unwrap();
    let lines: Vec<String> = text
        .lines()
        .map(|line| {
            if line.starts_with('#') {
                return line.to_owned();
            }
            let mut fields = line.split_whitespace();
            let t: f64 = fields.next().unwrap().parse().unwrap();
            let rest: Vec<&str> = fields.collect();
            format!("{:.6} {}", t + shift_s, rest.join(" "))
        })
        .collect();
    std::fs::write(out, lines.join("\n") + "\n").unwrap();
}

/// A `kpa synth` crate sequence in `dir` (colour taken with the depth) with its true
/// trajectory also written as `restamped.txt`, each pose stamped `shift_s` later.
fn restamped_crate(dir: &Path, frames: usize, seed: u64, shift_s: f64) -> std::path::PathBuf {
    let folder = dir.join("crate");
    let options = SynthOptions {
        class: "crate".to_owned(),
        frames,
        seed,
        colour_lag_s: 0.0,
        ..SynthOptions::default()
    };
    write_synthetic_sequence(&folder, &options, false).unwrap();
    restamp(
        &folder.join("groundtruth.txt"),
        &folder.join("restamped.txt"),
        shift_s,
    );
    folder
}

#[test]
fn a_trajectory_stamped_on_another_clock_is_found_and_its_offset_restores_the_poses() {
    let dir = tempfile::tempdir().unwrap();
    // The tracker's clock runs 24 ms ahead of the camera's: the pose of the image taken
    // at t is stamped t + 24 ms.
    let shift_s = 0.024;
    let folder = restamped_crate(dir.path(), 90, 4, shift_s);
    let restamped = folder.join("restamped.txt");
    let truth = Sequence::open(
        &folder,
        &OpenOptions {
            trajectory: Some(folder.join("groundtruth.txt")),
            ..Default::default()
        },
    )
    .unwrap();
    let open = |offset_s: Option<f64>| {
        Sequence::open(
            &folder,
            &OpenOptions {
                trajectory: Some(restamped.clone()),
                trajectory_offset_s: offset_s,
            },
        )
        .unwrap()
    };

    let shifted = open(None);
    let estimate = estimate_trajectory_offset(&shifted, &ClockParams::default())
        .unwrap()
        .expect("an estimate");
    println!("{estimate:?}");
    assert!(
        (estimate.best_offset_s - shift_s).abs() <= 0.003,
        "{estimate:?}"
    );
    assert!(estimate.suggests_change, "{estimate:?}");
    assert!(
        estimate.disagreement_at_best_m < 0.8 * estimate.disagreement_in_use_m,
        "{estimate:?}"
    );

    // With the offset, every frame gets its true pose back; without it, poses a
    // moment off.
    let corrected = open(Some(shift_s));
    let mut off_without_m: f64 = 0.0;
    for ((t, s), c) in truth
        .frames
        .iter()
        .zip(&shifted.frames)
        .zip(&corrected.frames)
    {
        let t = t.world_from_camera.unwrap();
        let c = c.world_from_camera.unwrap();
        assert!(
            (t.translation - c.translation).length() < 1e-5
                && (t.matrix3 - c.matrix3).abs_diff_eq(glam::DMat3::ZERO, 1e-5),
            "{t:?} vs {c:?}"
        );
        // The first frame has no pose without the offset (the trajectory starts 24 ms
        // after it, beyond `trajectory_max_difference_s`).
        if let Some(s) = s.world_from_camera {
            off_without_m = off_without_m.max((t.translation - s.translation).length());
        }
    }
    assert!(off_without_m > 1e-3, "{off_without_m}");
    // And the estimate at the corrected offset sees nothing more to change.
    let again = estimate_trajectory_offset(&corrected, &ClockParams::default())
        .unwrap()
        .unwrap();
    assert!(!again.suggests_change, "{again:?}");
    assert!((again.best_offset_s - shift_s).abs() <= 0.003, "{again:?}");

    // The same from `sequence.toml`, as a user sets it; a value that is no number is
    // refused with its line.
    let config = folder.join("sequence.toml");
    std::fs::write(
        &config,
        "trajectory = \"restamped.txt\"\ntrajectory_offset_s = 0.024\n",
    )
    .unwrap();
    let configured = Sequence::open(&folder, &OpenOptions::default()).unwrap();
    assert!((configured.trajectory.as_ref().unwrap().offset_s - shift_s).abs() < 1e-12);
    for (t, c) in truth.frames.iter().zip(&configured.frames) {
        let (t, c) = (t.world_from_camera.unwrap(), c.world_from_camera.unwrap());
        assert!((t.translation - c.translation).length() < 1e-5);
    }
    std::fs::write(
        &config,
        "trajectory = \"restamped.txt\"\ntrajectory_offset_s = nan\n",
    )
    .unwrap();
    let error = Sequence::open(&folder, &OpenOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("sequence.toml")
            && error.contains("line 2")
            && error.contains("trajectory_offset_s"),
        "{error}"
    );
}

#[test]
fn the_tum_motion_capture_clock_fits_the_depth_best_a_little_early() {
    let Some(path) = common::shared_data("tum-fr1-rpy-first200") else {
        return;
    };
    let sequence = Sequence::open(&path, &OpenOptions::default()).unwrap();
    for pairs in [24, 96] {
        let params = ClockParams {
            pairs,
            ..ClockParams::default()
        };
        let estimate = estimate_trajectory_offset(&sequence, &params)
            .unwrap()
            .unwrap();
        println!("{pairs} pairs: {estimate:?}");
        assert!(
            (-0.030..=-0.005).contains(&estimate.best_offset_s),
            "{estimate:?}"
        );
        assert!(
            estimate.disagreement_at_best_m < 0.95 * estimate.disagreement_in_use_m,
            "{estimate:?}"
        );
    }
}

#[test]
fn the_export_warns_of_a_trajectory_on_another_clock_until_its_offset_is_set() {
    let dir = tempfile::tempdir().unwrap();
    let folder = restamped_crate(dir.path(), 60, 5, -0.02);
    let config = folder.join("sequence.toml");
    let export = |name: &str| {
        let out = dir.path().join(name);
        let output = common::kpa(&[
            "--export",
            folder.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--formats",
            "coco",
            "--refine",
            "none",
        ]);
        assert!(output.status.success(), "{}", common::said(&output));
        let summary = std::fs::read_to_string(out.join("crate").join("summary.json")).unwrap();
        (common::said(&output), summary)
    };
    std::fs::write(&config, "trajectory = \"restamped.txt\"\n").unwrap();
    // `kpa info` says it first: its clock line, and the warning with the value to set.
    let info = common::said(&common::kpa(&["info", folder.to_str().unwrap()]));
    assert!(
        info.contains("clock           offset in use +0.0 ms"),
        "{info}"
    );
    assert!(info.contains("set trajectory_offset_s = -0.0"), "{info}");
    let (said, summary) = export("off");
    assert!(said.contains("trajectory's clock looks offset"), "{said}");
    let suggested: f64 = said
        .split("set trajectory_offset_s = ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|value| value.parse().ok())
        .unwrap_or_else(|| panic!("no offset suggested: {said}"));
    assert!((suggested + 0.02).abs() <= 0.003, "{said}");
    assert!(summary.contains("clock_warning"), "{summary}");
    std::fs::write(
        &config,
        "trajectory = \"restamped.txt\"\ntrajectory_offset_s = -0.02\n",
    )
    .unwrap();
    let (said, summary) = export("set");
    assert!(!said.contains("clock looks offset"), "{said}");
    let info = common::said(&common::kpa(&["info", folder.to_str().unwrap()]));
    assert!(
        info.contains("clock           offset in use -20.0 ms"),
        "{info}"
    );
    assert!(!info.contains("clock looks offset"), "{info}");
    assert!(!summary.contains("clock_warning"), "{summary}");
}
