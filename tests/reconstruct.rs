//! `kpa reconstruct`: a synthetic recording's noisy depth fused at its true trajectory
//! lands on the true surface (parry's point projection onto the scene's true triangles,
//! not kpa's own code), the sequence then opens with it, and existing files are never
//! overwritten without --force.
// Helpers in test files unwrap on purpose: an unexpected error must fail the test loudly.
#![allow(clippy::unwrap_used)]

mod common;

use common::{fails_saying, kpa, said};

/// What a run that must succeed printed.
fn ok(output: &std::process::Output) -> String {
    let text = said(output);
    assert!(output.status.success(), "{text}");
    text
}
use parry3d::query::PointQuery as _;
use parry3d::shape::TriMesh;

fn synth(dir: &std::path::Path, class: &str) -> std::path::PathBuf {
    let folder = dir.join(class);
    ok(&kpa(&[
        "synth",
        folder.to_str().unwrap(),
        "--class",
        class,
        "--frames",
        "40",
        "--seed",
        "3",
        "--resolution",
        "320x240",
    ]));
    folder
}

#[test]
fn fused_depth_lies_on_the_true_surface_and_the_sequence_opens_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let folder = synth(dir.path(), "crate");
    let truth = kpa::io::ply::read_ply(&folder.join("mesh.ply")).unwrap().0;
    // The sequence's own reconstruction goes; kpa's takes its place.
    std::fs::remove_file(folder.join("mesh.ply")).unwrap();
    let line = ok(&kpa(&[
        "reconstruct",
        folder.to_str().unwrap(),
        "--trajectory",
        folder.join("groundtruth.txt").to_str().unwrap(),
        "--voxel-m",
        "0.005",
        "--quiet",
    ]));
    assert!(line.contains("fused 40 frames"), "{line}");
    let path = folder.join("reconstruction.ply");
    let (mesh, problems) = kpa::io::ply::read_ply(&path).unwrap();
    assert!(problems.is_empty(), "{problems:?}");
    assert!(mesh.triangles.len() > 5000, "{}", mesh.triangles.len());
    assert!(mesh.colors_rgb.is_some());
    let true_surface = TriMesh::new(truth.positions_m.clone(), truth.triangles.clone()).unwrap();
    // The table and what stands on it (the floor, 0.75 m below and up to 3 m from the
    // camera, carries the sensor's noise at that range).
    let mut distances: Vec<f64> = mesh
        .positions_m
        .iter()
        .filter(|p| p.z > -0.1)
        .step_by(7)
        .map(|p| {
            let projected = true_surface.project_local_point(*p, false);
            f64::from((projected.point - *p).length())
        })
        .collect();
    distances.sort_by(f64::total_cmp);
    let at = |q: f64| distances[((distances.len() - 1) as f64 * q) as usize];
    println!(
        "fused mesh to the true surface: median {:.2} mm, p90 {:.2} mm, p99 {:.2} mm",
        at(0.5) * 1e3,
        at(0.9) * 1e3,
        at(0.99) * 1e3
    );
    assert!(at(0.5) < 1e-3 && at(0.9) < 3e-3, "{:?}", (at(0.5), at(0.9)));
    // Normals face the cameras: the table's point up.
    let up = mesh
        .normals
        .iter()
        .zip(&mesh.positions_m)
        .filter(|(_, p)| p.z.abs() < 0.002)
        .filter(|(n, _)| n.z > 0.9)
        .count();
    let on_table = mesh
        .positions_m
        .iter()
        .filter(|p| p.z.abs() < 0.002)
        .count();
    assert!(up * 10 > on_table * 9, "{up} of {on_table}");
    // The sequence now opens with it.
    let info = ok(&kpa(&["info", folder.to_str().unwrap()]));
    assert!(info.contains("reconstruction.ply"), "{info}");
    // A second run refuses to overwrite; --force replaces.
    fails_saying(
        &kpa(&["reconstruct", folder.to_str().unwrap(), "--quiet"]),
        &["exists: pass --force"],
    );
    let before = std::fs::metadata(&path).unwrap().len();
    ok(&kpa(&[
        "reconstruct",
        folder.to_str().unwrap(),
        "--quiet",
        "--force",
        "--voxel-m",
        "0.01",
    ]));
    assert_ne!(std::fs::metadata(&path).unwrap().len(), before);
}

#[test]
fn a_recording_without_trajectory_or_with_bad_options_is_refused_in_words() {
    let dir = tempfile::tempdir().unwrap();
    let folder = synth(dir.path(), "barrel");
    std::fs::remove_file(folder.join("recording.freiburg")).unwrap();
    std::fs::remove_file(folder.join("groundtruth.txt")).unwrap();
    fails_saying(
        &kpa(&["reconstruct", folder.to_str().unwrap(), "--quiet"]),
        &["no trajectory"],
    );
    assert!(!folder.join("reconstruction.ply").exists());
    let out = dir.path().join("out");
    fails_saying(
        &kpa(&[
            "reconstruct",
            folder.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--voxel-m",
            "0",
        ]),
        &["--voxel-m 0"],
    );
}
