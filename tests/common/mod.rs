//! Helpers shared by the integration tests.
// Each test binary uses some of these helpers, so which are dead differs between them.
#![allow(dead_code, reason = "each test binary uses only some of the helpers")]
#![expect(
    clippy::unwrap_used,
    reason = "a helper fails its test loudly on an unexpected error"
)]

use std::path::PathBuf;

use glam::DVec2;
use kpa::io::sequence::Sequence;
use kpa::model::{DepthImage, Intrinsics};

/// The small camera the synthetic tests render with.
pub const SMALL_CAMERA: Intrinsics = Intrinsics {
    fx_px: 132.0,
    fy_px: 132.0,
    cx_px: 79.5,
    cy_px: 59.5,
    width_px: 160,
    height_px: 120,
};

/// `../shared/data/<name>` when the shared data is present; prints a notice otherwise.
///
/// # Panics
/// With `KPA_REQUIRE_SHARED_DATA` set (as `.ci/run` sets it) when the data is absent, so
/// that a run meant to measure the real recordings cannot pass without them.
pub fn shared_data(name: &str) -> Option<PathBuf> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(name);
    if path.is_dir() {
        Some(path)
    } else {
        assert!(
            std::env::var_os("KPA_REQUIRE_SHARED_DATA").is_none(),
            "{} is absent, and KPA_REQUIRE_SHARED_DATA asks for the shared recordings",
            path.display()
        );
        println!(
            "SKIPPED: {} is absent (the shared recordings live beside the repository)",
            path.display()
        );
        None
    }
}

/// Back-projects frame `from`'s depth to the world with its pose, re-projects every point
/// into frame `to` and returns |predicted depth − measured depth| in metres at each pixel
/// where both exist. Proof that depth scale, intrinsics and pose conventions agree.
pub fn reprojection_depth_errors_m(sequence: &Sequence, from: usize, to: usize) -> Vec<f64> {
    let frame = |i: usize| {
        (
            sequence.load_depth(i).unwrap(),
            sequence.frames[i].world_from_camera.unwrap(),
        )
    };
    let ((depth_from, world_from_a), (depth_to, world_from_b)) = (frame(from), frame(to));
    reprojection_depth_errors_at_m(
        &sequence.intrinsics.value,
        (&depth_from, world_from_a),
        (&depth_to, world_from_b),
    )
}

/// [`reprojection_depth_errors_m`] of two depth images already read, each at the pose
/// given beside it.
pub fn reprojection_depth_errors_at_m(
    k: &Intrinsics,
    (depth_from, world_from_a): (&DepthImage, glam::DAffine3),
    (depth_to, world_from_b): (&DepthImage, glam::DAffine3),
) -> Vec<f64> {
    let b_from_a = world_from_b.inverse() * world_from_a;
    let mut errors = Vec::new();
    for v in 0..k.height_px {
        for u in 0..k.width_px {
            let Some(depth) = depth_from.at(u, v) else {
                continue;
            };
            let point_in_a = k.unproject(DVec2::new(f64::from(u), f64::from(v)), f64::from(depth));
            let point_in_b = b_from_a.transform_point3(point_in_a);
            let Some(pixel) = k.project(point_in_b) else {
                continue;
            };
            if !k.contains(pixel) {
                continue;
            }
            if let Some(measured) = interpolated_depth_m(depth_to, pixel) {
                errors.push((point_in_b.z - measured).abs());
            }
        }
    }
    errors
}

/// Bilinear depth at a sub-pixel position where the four neighbours are valid and within
/// 2 cm of each other (one surface); the nearest pixel's depth otherwise.
pub fn interpolated_depth_m(depth: &DepthImage, pixel: DVec2) -> Option<f64> {
    let (u0, v0) = (pixel.x.floor(), pixel.y.floor());
    let (fu, fv) = (pixel.x - u0, pixel.y - v0);
    let corners = [(0, 0), (1, 0), (0, 1), (1, 1)].map(|(du, dv)| {
        let (u, v) = (u0 as i64 + du, v0 as i64 + dv);
        if u < 0 || v < 0 {
            None
        } else {
            depth.at(u as u32, v as u32).map(f64::from)
        }
    });
    if let [Some(a), Some(b), Some(c), Some(d)] = corners {
        let (lo, hi) = [a, b, c, d]
            .iter()
            .fold((f64::MAX, f64::MIN), |(lo, hi), x| (lo.min(*x), hi.max(*x)));
        if hi - lo < 0.02 {
            return Some((a * (1.0 - fu) + b * fu) * (1.0 - fv) + (c * (1.0 - fu) + d * fu) * fv);
        }
    }
    depth
        .at(pixel.x.round() as u32, pixel.y.round() as u32)
        .map(f64::from)
}

/// The median of a list (sorted copy).
pub fn median(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted[sorted.len() / 2]
}

/// Copies a folder recursively, leaving out `labels/` folders.
pub fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        let target = to.join(path.file_name().unwrap());
        if path.is_dir() {
            if path.file_name().unwrap() != "labels" {
                copy_dir(&path, &target);
            }
        } else {
            std::fs::copy(&path, &target).unwrap();
        }
    }
}

/// A copy of bundled sample `name` in `dir`.
pub fn sample(dir: &std::path::Path, name: &str) -> PathBuf {
    let target = dir.join(name);
    copy_dir(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("sample_sequences")
            .join(name),
        &target,
    );
    target
}

/// Runs the `kpa` binary of this build with `args`.
pub fn kpa(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_kpa"))
        .args(args)
        .output()
        .unwrap()
}

/// What a run printed, standard output then standard error.
pub fn said(output: &std::process::Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned() + &String::from_utf8_lossy(&output.stderr)
}

/// Asserts that the run failed, without a panic, saying each of `words`.
pub fn fails_saying(output: &std::process::Output, words: &[&str]) {
    let text = said(output);
    assert!(!output.status.success(), "succeeded: {text}");
    assert!(!text.contains("panicked"), "{text}");
    for w in words {
        assert!(text.contains(w), "missing {w:?} in {text}");
    }
}
