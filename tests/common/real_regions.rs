//! Regions of the real recordings in ../shared/data that refinement is measured on (no one
//! annotated them: each is the box around what the first frame measures inside a pixel
//! rectangle), shared by tests/icp_reference.rs and benches/refinement.rs.

use std::path::Path;
use std::sync::Arc;

use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::model::Reconstruction;

/// Objects of the real RealSense recording, by their pixels in its first frame.
pub const REALSENSE_OBJECTS: [(&str, [u32; 4]); 5] = [
    ("book_face_on", [340, 490, 100, 270]),
    ("cracker_box", [505, 635, 150, 235]),
    ("glue_bottle", [268, 335, 90, 310]),
    ("box_side_wall", [0, 140, 60, 460]),
    ("open_box", [0, 500, 40, 470]),
];

/// Objects of the TUM fr1/rpy frames, by their pixels in the first frame: flat things
/// on a desk, as the recording had.
pub const TUM_OBJECTS: [(&str, [u32; 4]); 4] = [
    ("keyboard", [0, 200, 255, 390]),
    ("paper_on_desk", [200, 380, 300, 470]),
    ("monitor", [210, 430, 85, 280]),
    ("blue_book", [370, 460, 290, 380]),
];

/// The TUM frames at `path` (opened with the benchmark's freiburg1 intrinsics, which their
/// lists' header names), and a reconstruction fused
/// from them at their motion-capture poses (`kpa reconstruct`, 5 mm voxels, up to 2 m).
pub fn tum_with_reconstruction(path: &Path) -> (Sequence, Arc<Reconstruction>) {
    tum_with_reconstruction_at(path, None)
}

/// [`tum_with_reconstruction`] with the motion-capture poses looked up
/// `trajectory_offset_s` from each image's timestamp (fused there too).
pub fn tum_with_reconstruction_at(
    path: &Path,
    trajectory_offset_s: Option<f64>,
) -> (Sequence, Arc<Reconstruction>) {
    let options = OpenOptions {
        trajectory_offset_s,
        ..OpenOptions::default()
    };
    let sequence = Sequence::open(path, &options).expect("open TUM");
    assert!((sequence.intrinsics.value.fx_px - 517.3).abs() < 1e-9);
    let options = kpa::reconstruct::ReconstructOptions {
        voxel_m: 0.005,
        max_depth_m: 2.0,
        ..kpa::reconstruct::ReconstructOptions::default()
    };
    let (mesh, _) = kpa::reconstruct::reconstruct(&sequence, &options, |_, _| {
        std::ops::ControlFlow::Continue(())
    })
    .expect("fuse TUM");
    (sequence, Arc::new(mesh))
}
