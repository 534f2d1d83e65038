//! One reconstruction run as the command line and the window start it: check the
//! intrinsics and the outputs, fuse (at the trajectory's poses, or tracking), and write
//! `reconstruction.ply` and, when it tracked, `reconstruction.freiburg`, atomically and
//! never over an existing file without `force`.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use crate::io::FileError;
use crate::io::sequence::Sequence;
use crate::io::trajectory::format_tum_trajectory;
use crate::reconstruct::track::TrackParams;
use crate::reconstruct::{
    ReconstructError, ReconstructOptions, ReconstructSummary, TRACKED_TRAJECTORY_FILE,
    TrackedTrajectory, output_path, reconstruct, reconstruct_tracking,
};

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRequest {
    /// Folder for the outputs (`None`: the sequence folder, so that it opens with them).
    pub out: Option<PathBuf>,
    /// Fusion's parameters.
    pub options: ReconstructOptions,
    /// Estimate the trajectory while fusing even when the sequence has one.
    pub track: bool,
    /// Replace existing outputs.
    pub force: bool,
}

/// What a run wrote.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// The mesh written.
    pub mesh_path: PathBuf,
    /// Triangles in it.
    pub triangles: usize,
    /// What fusion did.
    pub summary: ReconstructSummary,
    /// The tracked trajectory and where it was written, when the run tracked.
    pub tracked: Option<(TrackedTrajectory, PathBuf)>,
}

/// Why a run wrote nothing.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The intrinsics are a fallback: the surface would be bent.
    #[error("{}: {problem}: fusing with fallback intrinsics would bend the surface", path.display())]
    FallbackIntrinsics {
        /// The sequence.
        path: PathBuf,
        /// What is wrong with its intrinsics.
        problem: String,
    },
    /// The intrinsics are published ones for 640×480 and the images have another size.
    #[error(
        "{}: no calibration for {width_px}×{height_px} images (the intrinsics are the {intrinsics_source}, \
         made for 640×480): fusing with them would bend the surface; give the camera's \
         (calibration.txt: fx fy cx cy)",
        path.display()
    )]
    IntrinsicsForAnotherSize {
        /// The sequence.
        path: PathBuf,
        /// Where the intrinsics came from.
        intrinsics_source: String,
        /// The images' width.
        width_px: u32,
        /// The images' height.
        height_px: u32,
    },
    /// An output exists and `force` was not given.
    #[error("{} exists: pass --force to replace it, or --out DIR to write elsewhere", .0.display())]
    Exists(PathBuf),
    /// The output folder could not be made.
    #[error("cannot create {}: {source}", path.display())]
    CreateFolder {
        /// The folder.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// Fusion or tracking failed (or was cancelled).
    #[error(transparent)]
    Reconstruct(#[from] ReconstructError),
    /// Writing an output failed.
    #[error(transparent)]
    Write(#[from] FileError),
}

/// Whether `sequence` will be tracked by `request`: when asked, or when it has no
/// trajectory.
#[must_use]
pub fn will_track(sequence: &Sequence, request: &RunRequest) -> bool {
    request.track || sequence.trajectory.is_none()
}

/// Runs `request` on `sequence`; `progress` gets (frames done, frames) and stops the run
/// when it breaks, leaving no output.
pub fn run_reconstruction(
    sequence: &Sequence,
    request: &RunRequest,
    progress: impl FnMut(usize, usize) -> ControlFlow<()>,
) -> Result<RunReport, RunError> {
    let root = &sequence.root;
    if let Some(problem) = sequence.intrinsics_errors.first() {
        return Err(RunError::FallbackIntrinsics {
            path: root.clone(),
            problem: problem.to_string(),
        });
    }
    if sequence.intrinsics_assumed_for_another_size() {
        let k = &sequence.intrinsics.value;
        return Err(RunError::IntrinsicsForAnotherSize {
            path: root.clone(),
            intrinsics_source: sequence.intrinsics.source.clone(),
            width_px: k.width_px,
            height_px: k.height_px,
        });
    }
    let mesh_path = output_path(root, request.out.as_deref());
    let track = will_track(sequence, request);
    let trajectory_path = mesh_path.with_file_name(TRACKED_TRAJECTORY_FILE);
    for output in std::iter::once(&mesh_path).chain(track.then_some(&trajectory_path)) {
        if output.exists() && !request.force {
            return Err(RunError::Exists(output.clone()));
        }
    }
    if let Some(dir) = mesh_path.parent() {
        create_folder(dir)?;
    }
    let (mesh, summary, tracked) = if track {
        let (mesh, summary, trajectory) = reconstruct_tracking(
            sequence,
            &request.options,
            &TrackParams::default(),
            progress,
        )?;
        (mesh, summary, Some(trajectory))
    } else {
        let (mesh, summary) = reconstruct(sequence, &request.options, progress)?;
        (mesh, summary, None)
    };
    crate::io::ply::write_binary_ply(&mesh_path, &mesh)?;
    let tracked = match tracked {
        Some(trajectory) => {
            crate::io::write_atomically(
                &trajectory_path,
                format_tum_trajectory(&trajectory.poses).as_bytes(),
            )?;
            Some((trajectory, trajectory_path))
        }
        None => None,
    };
    Ok(RunReport {
        mesh_path,
        triangles: mesh.triangles.len(),
        summary,
        tracked,
    })
}

fn create_folder(dir: &Path) -> Result<(), RunError> {
    std::fs::create_dir_all(dir).map_err(|source| RunError::CreateFolder {
        path: dir.to_owned(),
        source,
    })
}
