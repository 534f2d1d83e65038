//! The real RealSense recording in ../shared/data/apc-tabletop-realsense: 7-Scenes layout,
//! 50 frames with poses, a 3×3 intrinsics file and a double-precision TSDF mesh.

mod common;

use common::{median, reprojection_depth_errors_m, shared_data};
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::io::sequence_config::Layout;
use kpa::model::ReconstructionKind;

#[test]
fn the_real_recording_loads_with_every_pose_and_the_stated_intrinsics() {
    let Some(path) = shared_data("apc-tabletop-realsense") else {
        return;
    };
    let sequence = Sequence::open(&path, &OpenOptions::default()).unwrap();
    assert_eq!(sequence.layout, Layout::Frames);
    assert!(sequence.problems.is_empty(), "{:?}", sequence.problems);
    assert_eq!(sequence.frames.len(), 50);
    let trajectory = sequence.trajectory.as_ref().unwrap();
    assert_eq!((trajectory.poses, trajectory.frames_with_pose), (50, 50));
    // frame-000015 is the identity.
    assert!(
        sequence.frames[0]
            .world_from_camera
            .unwrap()
            .abs_diff_eq(glam::DAffine3::IDENTITY, 1e-12)
    );
    let k = sequence.intrinsics.value;
    assert!((k.fx_px - 615.195_190_429_687_5).abs() < 1e-9);
    assert!((k.cx_px - 298.442_687_988_281_25).abs() < 1e-9);
    assert!((k.cy_px - 247.519_195_556_640_62).abs() < 1e-9);
    assert_eq!((k.width_px, k.height_px), (640, 480));
    assert!((sequence.depth_units_per_m.value - 1000.0).abs() < 1e-12);
    // The sensor's sparse grid leaves about 65% of the pixels empty.
    let valid = sequence.load_depth(10).unwrap().valid_fraction();
    assert!((0.2..0.5).contains(&valid), "{valid}");
}

#[test]
fn the_real_reconstruction_is_a_double_precision_mesh_with_uint_faces() {
    let Some(path) = shared_data("apc-tabletop-realsense") else {
        return;
    };
    let sequence = Sequence::open(&path, &OpenOptions::default()).unwrap();
    let (mesh, problems) = sequence.load_reconstruction().unwrap().unwrap();
    assert!(problems.is_empty(), "{problems:?}");
    assert_eq!(mesh.kind, ReconstructionKind::Mesh);
    assert_eq!(mesh.positions_m.len(), 68_194);
    assert_eq!(mesh.triangles.len(), 120_000);
    assert!(mesh.colors_rgb.is_some());
    let (lo, hi) = mesh.bounding_box_m().unwrap();
    // The box on the desk, 0.25–1 m in front of the first camera.
    assert!(lo.z > 0.2 && hi.z < 1.1, "{lo} {hi}");
    // Normals computed from the faces point out of the surface, towards the cameras that
    // saw it: most vertices face at least one camera of the sweep.
    let cameras: Vec<glam::Vec3> = sequence
        .frames
        .iter()
        .map(|f| f.world_from_camera.unwrap().translation.as_vec3())
        .collect();
    let facing = mesh
        .positions_m
        .iter()
        .zip(&mesh.normals)
        .filter(|(p, n)| cameras.iter().any(|c| n.dot(*c - **p) > 0.0))
        .count();
    let fraction = facing as f64 / mesh.positions_m.len() as f64;
    // 91% here; the rest are walls of the open box seen from behind and fusion debris.
    // Reversed winding would give under 20%.
    assert!(fraction > 0.85, "{fraction}");
}

#[test]
fn each_real_frame_reprojected_into_the_next_matches_its_measured_depth() {
    let Some(path) = shared_data("apc-tabletop-realsense") else {
        return;
    };
    let sequence = Sequence::open(&path, &OpenOptions::default()).unwrap();
    let mut medians = Vec::new();
    for i in 0..sequence.frames.len() - 1 {
        let errors = reprojection_depth_errors_m(&sequence, i, i + 1);
        assert!(
            errors.len() > 10_000,
            "frame {i}: {} overlapping pixels",
            errors.len()
        );
        let m = median(&errors);
        assert!(m < 5e-3, "frame {i} → {}: median {:.2} mm", i + 1, m * 1e3);
        medians.push(m);
    }
    println!(
        "median reprojection depth error over all pairs: {:.2} mm",
        median(&medians) * 1e3
    );
}
