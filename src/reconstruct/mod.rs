//! `kpa reconstruct`: a recording's depth frames fused at its trajectory's poses into a
//! truncated signed distance volume ([`tsdf`]), meshed by marching cubes
//! ([`marching_cubes`]), with small disconnected fragments removed ([`fragments`]) and
//! per-vertex normals from the faces: the mesh kpa's labelling then renders.

pub mod fragments;
pub mod marching_cubes;
pub mod raycast;
pub mod run;
pub mod track;
pub mod trajectory_error;
pub mod tsdf;

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use glam::DAffine3;

use crate::io::sequence::Sequence;
use crate::io::trajectory::TimedPose;
use crate::model::reconstruction::NormalSource;
use crate::model::{Reconstruction, ReconstructionKind};
use crate::reconstruct::marching_cubes::extract_mesh;
use crate::reconstruct::track::{TrackFailure, TrackParams};
use crate::reconstruct::tsdf::{TsdfParams, TsdfVolume};

/// The file `kpa reconstruct` writes, and the sequence then opens.
pub const RECONSTRUCTION_FILE: &str = "reconstruction.ply";

/// The trajectory `kpa reconstruct --track` writes beside the mesh (TUM format, one
/// `world_from_camera` per tracked depth frame; world = the first frame's camera), which
/// kpa then discovers as the sequence's trajectory.
pub const TRACKED_TRAJECTORY_FILE: &str = "reconstruction.freiburg";

/// How to fuse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReconstructOptions {
    /// Voxel edge, metres.
    pub voxel_m: f64,
    /// Depth beyond which measurements are not fused, metres.
    pub max_depth_m: f64,
    /// Disconnected pieces with less surface than this are removed, square metres.
    pub min_fragment_area_m2: f64,
    /// Only voxels fused from at least this many frames are meshed: one frame's outliers
    /// (flying pixels at depth edges) leave no surface.
    pub min_observations: f32,
}

impl Default for ReconstructOptions {
    fn default() -> Self {
        Self {
            voxel_m: 0.004,
            max_depth_m: 3.0,
            min_fragment_area_m2: 5e-4,
            min_observations: 3.0,
        }
    }
}

/// What fusion did.
#[derive(Debug, Clone, PartialEq)]
pub struct ReconstructSummary {
    /// Frames fused.
    pub fused_frames: usize,
    /// Frames without a pose (not fused).
    pub frames_without_pose: usize,
    /// Frames whose depth could not be read, with why (not fused).
    pub unreadable_frames: Vec<String>,
    /// Voxel blocks allocated.
    pub blocks: usize,
    /// Bytes of voxel storage.
    pub voxel_bytes: usize,
    /// Triangles before removing fragments.
    pub triangles_before_cleanup: usize,
    /// Fragments removed.
    pub fragments_removed: usize,
}

/// Why fusion could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReconstructError {
    /// The recording has no trajectory.
    #[error(
        "{0}: no trajectory: kpa fuses depth frames at known poses (give one with \
         --trajectory FILE)"
    )]
    NoTrajectory(PathBuf),
    /// No frame could be fused.
    #[error("{path}: no frame could be fused ({reason})")]
    NothingFused {
        /// The sequence.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The parameters make no sense.
    #[error("{0}")]
    BadOption(String),
    /// The fused surface is empty.
    #[error("{0}: the fused volume holds no surface (are the depth scale and range right?)")]
    EmptySurface(PathBuf),
    /// The caller asked to stop.
    #[error("{0}: reconstruction cancelled")]
    Cancelled(PathBuf),
    /// Tracking lost the camera too early to fuse a surface.
    #[error(
        "{path}: tracking kept only {tracked} of {frames} frames, too few for a surface; \
         the first it lost, frame {first_frame}: {first_failure} (the camera may move too \
         far between frames: give a trajectory with --trajectory)"
    )]
    TrackingLost {
        /// The sequence.
        path: PathBuf,
        /// Frames tracked.
        tracked: usize,
        /// Frames in all.
        frames: usize,
        /// The first frame that failed.
        first_frame: usize,
        /// Why.
        first_failure: TrackFailure,
    },
}

/// Refuses options that make no sense.
fn check_options(options: &ReconstructOptions) -> Result<(), ReconstructError> {
    if !(options.voxel_m >= 5e-4 && options.voxel_m <= 0.1) {
        return Err(ReconstructError::BadOption(format!(
            "--voxel-m {}: expected 0.0005 to 0.1 m",
            options.voxel_m
        )));
    }
    if !(options.max_depth_m > 0.2 && options.max_depth_m <= 20.0) {
        return Err(ReconstructError::BadOption(format!(
            "--max-depth-m {}: expected more than 0.2 and at most 20 m",
            options.max_depth_m
        )));
    }
    Ok(())
}

fn empty_summary() -> ReconstructSummary {
    ReconstructSummary {
        fused_frames: 0,
        frames_without_pose: 0,
        unreadable_frames: Vec::new(),
        blocks: 0,
        voxel_bytes: 0,
        triangles_before_cleanup: 0,
        fragments_removed: 0,
    }
}

/// Reports progress and stops with [`ReconstructError::Cancelled`] when the caller breaks.
fn report(
    progress: &mut impl FnMut(usize, usize) -> ControlFlow<()>,
    done: usize,
    total: usize,
    sequence: &Sequence,
) -> Result<(), ReconstructError> {
    match progress(done, total) {
        ControlFlow::Continue(()) => Ok(()),
        ControlFlow::Break(()) => Err(ReconstructError::Cancelled(sequence.root.clone())),
    }
}

/// Fuses every frame of `sequence` that has a pose and readable depth; `progress` is called
/// after each frame with (done, total) and stops the work when it breaks.
pub fn reconstruct(
    sequence: &Sequence,
    options: &ReconstructOptions,
    mut progress: impl FnMut(usize, usize) -> ControlFlow<()>,
) -> Result<(Reconstruction, ReconstructSummary), ReconstructError> {
    check_options(options)?;
    if sequence.trajectory.is_none() {
        return Err(ReconstructError::NoTrajectory(sequence.root.clone()));
    }
    let mut volume = TsdfVolume::new(TsdfParams::new(options.voxel_m, options.max_depth_m));
    let intrinsics = sequence.intrinsics.value;
    let mut summary = empty_summary();
    let total = sequence.frames.len();
    for (i, frame) in sequence.frames.iter().enumerate() {
        let Some(pose) = frame.world_from_camera else {
            summary.frames_without_pose += 1;
            report(&mut progress, i + 1, total, sequence)?;
            continue;
        };
        match sequence.load_depth(i) {
            Ok(depth) => {
                // A colour image that cannot be read only costs the colours.
                let rgb = sequence.load_rgb(i).ok().flatten();
                volume.integrate(&depth, rgb.as_ref(), &intrinsics, &pose);
                summary.fused_frames += 1;
            }
            Err(error) => summary.unreadable_frames.push(error.to_string()),
        }
        report(&mut progress, i + 1, total, sequence)?;
    }
    let mesh = finish(sequence, &volume, options, &mut summary)?;
    Ok((mesh, summary))
}

/// The trajectory tracking estimated: one pose per tracked frame at its depth timestamp,
/// and the frames it could not track.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedTrajectory {
    /// `world_from_camera` per tracked frame (world = the first frame's camera).
    pub poses: Vec<TimedPose>,
    /// Frames whose alignment failed the gates (not fused, no pose), with why.
    pub failures: Vec<(usize, TrackFailure)>,
}

/// Estimates the trajectory while fusing (frame-to-model tracking, [`track`]): the
/// first readable frame defines the world; each next frame is aligned to the model
/// raycast at the last tracked pose, from a constant-velocity prediction, and fused at
/// its pose when the alignment passes the gates. A frame that fails them is not fused
/// and gets no pose; the next starts again from the last tracked pose. `progress` as in
/// [`reconstruct`].
pub fn reconstruct_tracking(
    sequence: &Sequence,
    options: &ReconstructOptions,
    params: &TrackParams,
    mut progress: impl FnMut(usize, usize) -> ControlFlow<()>,
) -> Result<(Reconstruction, ReconstructSummary, TrackedTrajectory), ReconstructError> {
    check_options(options)?;
    let volume_params = TsdfParams::new(options.voxel_m, options.max_depth_m);
    let params = TrackParams {
        depth_range_m: (volume_params.min_depth_m, volume_params.max_depth_m),
        ..*params
    };
    let params = &params;
    let mut volume = TsdfVolume::new(volume_params);
    // Tracking aligns to a coarser model when the mesh's voxels are finer: a finer
    // volume's thin band of observed distances leaves holes in the raycast that cost
    // tracking its overlap.
    let mut tracking_volume = (options.voxel_m < TRACKING_VOXEL_M)
        .then(|| TsdfVolume::new(TsdfParams::new(TRACKING_VOXEL_M, options.max_depth_m)));
    let intrinsics = sequence.intrinsics.value;
    let view_intrinsics =
        raycast::scaled_intrinsics(&intrinsics, tracking_view_step(intrinsics.width_px));
    let mut summary = empty_summary();
    let mut trajectory = TrackedTrajectory {
        poses: Vec::new(),
        failures: Vec::new(),
    };
    // The last tracked pose, and the motion from the one before it.
    let mut last: Option<DAffine3> = None;
    let mut velocity = DAffine3::IDENTITY;
    // The last model view, whose surfaces tell the next raycast where to start.
    let mut last_view: Option<raycast::ModelView> = None;
    let total = sequence.frames.len();
    for (i, frame) in sequence.frames.iter().enumerate() {
        let depth = match sequence.load_depth(i) {
            Ok(depth) => depth,
            Err(error) => {
                summary.unreadable_frames.push(error.to_string());
                report(&mut progress, i + 1, total, sequence)?;
                continue;
            }
        };
        let rgb = sequence.load_rgb(i).ok().flatten();
        let pose = match last {
            None => Ok(DAffine3::IDENTITY),
            Some(previous) => {
                let model = raycast::raycast_near(
                    tracking_volume.as_ref().unwrap_or(&volume),
                    &view_intrinsics,
                    &previous,
                    last_view.as_ref(),
                );
                let intensity = rgb
                    .as_ref()
                    .filter(|c| (c.width_px, c.height_px) == (depth.width_px, depth.height_px))
                    .map(track::Intensity::of);
                // Until enough frames are fused, every surface seen counts.
                let frame_params = TrackParams {
                    min_model_weight: if summary.fused_frames >= MODEL_WARMUP_FRAMES {
                        params.min_model_weight
                    } else {
                        0.0
                    },
                    ..*params
                };
                let tracked = track::track_frame(
                    &model,
                    &depth,
                    intensity.as_ref(),
                    &intrinsics,
                    &(previous * velocity),
                    &frame_params,
                )
                .map(|t| t.world_from_camera);
                last_view = Some(model);
                tracked
            }
        };
        match pose {
            Ok(pose) => {
                if let Some(previous) = last {
                    velocity = previous.inverse() * pose;
                }
                last = Some(pose);
                volume.integrate(&depth, rgb.as_ref(), &intrinsics, &pose);
                if let Some(coarse) = tracking_volume.as_mut() {
                    coarse.integrate(&depth, rgb.as_ref(), &intrinsics, &pose);
                }
                summary.fused_frames += 1;
                trajectory.poses.push(TimedPose {
                    timestamp_s: frame.depth_timestamp_s,
                    world_from_camera: pose,
                });
            }
            Err(failure) => {
                velocity = DAffine3::IDENTITY;
                trajectory.failures.push((i, failure));
            }
        }
        report(&mut progress, i + 1, total, sequence)?;
    }
    let mesh = match finish(sequence, &volume, options, &mut summary) {
        Err(ReconstructError::EmptySurface(_) | ReconstructError::NothingFused { .. })
            if !trajectory.failures.is_empty() =>
        {
            let (first_frame, first_failure) = trajectory.failures[0].clone();
            return Err(ReconstructError::TrackingLost {
                path: sequence.root.clone(),
                tracked: trajectory.poses.len(),
                frames: total,
                first_frame,
                first_failure,
            });
        }
        other => other?,
    };
    Ok((mesh, summary, trajectory))
}

/// The model view tracking aligns to is at least this wide, pixels.
pub const TRACKING_VIEW_MIN_WIDTH_PX: u32 = 160;

/// Pixels of the image per pixel of the model view tracking aligns to: 4 at 640×480, 2 at
/// 320×240, 1 at 160×120 (the view at least [`TRACKING_VIEW_MIN_WIDTH_PX`] wide).
#[must_use]
pub fn tracking_view_step(width_px: u32) -> u32 {
    (width_px / TRACKING_VIEW_MIN_WIDTH_PX).clamp(1, 4)
}

/// Frames fused before tracking ignores model surfaces seen by fewer than
/// [`TrackParams::min_model_weight`] frames.
pub const MODEL_WARMUP_FRAMES: usize = 10;

/// The voxel edge of the model tracking aligns to when the mesh's is finer, metres.
pub const TRACKING_VOXEL_M: f64 = 0.008;

/// Meshes the volume, removes small fragments and computes normals.
fn finish(
    sequence: &Sequence,
    volume: &TsdfVolume,
    options: &ReconstructOptions,
    summary: &mut ReconstructSummary,
) -> Result<Reconstruction, ReconstructError> {
    let total = sequence.frames.len();
    if summary.fused_frames == 0 {
        let reason = summary
            .unreadable_frames
            .first()
            .cloned()
            .unwrap_or_else(|| format!("none of the {total} frames has a pose in the trajectory"));
        return Err(ReconstructError::NothingFused {
            path: sequence.root.clone(),
            reason,
        });
    }
    summary.blocks = volume.block_count();
    summary.voxel_bytes = volume.voxel_bytes();
    let mesh = extract_mesh(volume, options.min_observations);
    summary.triangles_before_cleanup = mesh.triangles.len();
    let (mesh, removed) = fragments::remove_small_fragments(&mesh, options.min_fragment_area_m2);
    summary.fragments_removed = removed;
    if mesh.triangles.is_empty() {
        return Err(ReconstructError::EmptySurface(sequence.root.clone()));
    }
    let normals =
        crate::geometry::normals::vertex_normals_from_faces(&mesh.positions_m, &mesh.triangles);
    Ok(Reconstruction {
        kind: ReconstructionKind::Mesh,
        positions_m: mesh.positions_m,
        normals,
        normal_source: NormalSource::ComputedFromFaces,
        colors_rgb: Some(mesh.colors_rgb),
        radii_m: None,
        triangles: mesh.triangles,
    })
}

/// Where `kpa reconstruct` writes for sequence folder `sequence` and `--out`.
#[must_use]
pub fn output_path(sequence: &Path, out: Option<&Path>) -> PathBuf {
    out.unwrap_or(sequence).join(RECONSTRUCTION_FILE)
}

#[cfg(test)]
mod tests {
    use glam::{DAffine3, DVec2, DVec3};

    use super::marching_cubes::extract_mesh;
    use super::tsdf::{TsdfParams, TsdfVolume};
    use crate::model::{DepthImage, Intrinsics};

    /// The depth image of a sphere seen from `world_from_camera` (ray casting).
    fn sphere_depth(
        k: &Intrinsics,
        world_from_camera: &DAffine3,
        centre: DVec3,
        r: f64,
    ) -> DepthImage {
        let camera_from_world = world_from_camera.inverse();
        let c = camera_from_world.transform_point3(centre);
        let mut depth_m = vec![0.0_f32; (k.width_px * k.height_px) as usize];
        for v in 0..k.height_px {
            for u in 0..k.width_px {
                let ray = k.unproject(DVec2::new(f64::from(u), f64::from(v)), 1.0);
                let dir = ray.normalize_or_zero();
                let b = dir.dot(c);
                let disc = b * b - (c.length_squared() - r * r);
                if disc > 0.0 {
                    let t = b - disc.sqrt();
                    depth_m[(v * k.width_px + u) as usize] = (t * dir.z) as f32;
                }
            }
        }
        DepthImage {
            width_px: k.width_px,
            height_px: k.height_px,
            depth_m,
        }
    }

    /// A camera at `eye` looking at `target`, y down.
    fn looking_at(eye: DVec3, target: DVec3) -> DAffine3 {
        let forward = (target - eye).normalize_or_zero();
        let up = if forward.z.abs() > 0.9 {
            DVec3::X
        } else {
            DVec3::Z
        };
        let right = forward.cross(up).normalize_or_zero();
        let down = forward.cross(right);
        DAffine3::from_mat3_translation(glam::DMat3::from_cols(right, down, forward), eye)
    }

    #[test]
    fn the_raycast_lands_on_the_fused_sphere_and_a_hint_from_the_last_view_changes_nothing() {
        let k = Intrinsics {
            fx_px: 150.0,
            fy_px: 150.0,
            cx_px: 79.5,
            cy_px: 59.5,
            width_px: 160,
            height_px: 120,
        };
        let (centre, r) = (DVec3::new(0.05, -0.02, 0.03), 0.1);
        let mut volume = TsdfVolume::new(TsdfParams::new(0.004, 3.0));
        for eye in [
            DVec3::X,
            DVec3::Y,
            DVec3::new(1.0, 1.0, 0.5).normalize_or_zero(),
        ] {
            let pose = looking_at(centre + 0.6 * eye, centre);
            volume.integrate(&sphere_depth(&k, &pose, centre, r), None, &k, &pose);
        }
        let before = looking_at(
            centre + 0.6 * DVec3::new(1.0, 0.8, 0.3).normalize_or_zero(),
            centre,
        );
        let now = looking_at(
            centre + 0.62 * DVec3::new(1.0, 0.9, 0.3).normalize_or_zero(),
            centre,
        );
        let plain = super::raycast::raycast(&volume, &k, &now);
        let hint = super::raycast::raycast(&volume, &k, &before);
        let hinted = super::raycast::raycast_near(&volume, &k, &now, Some(&hint));
        let hits: Vec<_> = plain.points.iter().flatten().collect();
        assert!(hits.len() > 1000, "{}", hits.len());
        let mut errors: Vec<f64> = hits
            .iter()
            .map(|p| (p.position_m.distance(centre) - r).abs())
            .collect();
        errors.sort_by(f64::total_cmp);
        assert!(
            errors[errors.len() / 2] < 1e-3,
            "{}",
            errors[errors.len() / 2]
        );
        // Where the trilinear field is not available around the crossing, its place
        // depends on where the march's samples fall (within a voxel): the hint's later
        // start may move it by a few millimetres, and silhouette pixels may flip.
        let same = plain
            .points
            .iter()
            .zip(&hinted.points)
            .filter(|(a, b)| match (a, b) {
                (Some(a), Some(b)) => a.position_m.distance(b.position_m) < 4e-3,
                (None, None) => true,
                _ => false,
            })
            .count();
        assert!(
            same * 1000 >= plain.points.len() * 995,
            "{same} of {}",
            plain.points.len()
        );
    }

    #[test]
    fn a_sphere_seen_from_all_sides_meshes_closed_on_its_surface_facing_out() {
        let k = Intrinsics {
            fx_px: 300.0,
            fy_px: 300.0,
            cx_px: 159.5,
            cy_px: 119.5,
            width_px: 320,
            height_px: 240,
        };
        let (centre, r) = (DVec3::new(0.05, -0.02, 0.03), 0.1);
        let mut volume = TsdfVolume::new(TsdfParams::new(0.004, 3.0));
        let eyes = [
            DVec3::X,
            -DVec3::X,
            DVec3::Y,
            -DVec3::Y,
            DVec3::Z,
            -DVec3::Z,
            DVec3::new(1.0, 1.0, 1.0).normalize_or_zero(),
            DVec3::new(-1.0, -1.0, 1.0).normalize_or_zero(),
            DVec3::new(1.0, -1.0, -1.0).normalize_or_zero(),
            DVec3::new(-1.0, 1.0, -1.0).normalize_or_zero(),
        ];
        for eye in eyes {
            let up = if eye.z.abs() > 0.9 {
                DVec3::X
            } else {
                DVec3::Z
            };
            let forward = -eye;
            let right = forward.cross(up).normalize_or_zero();
            let down = forward.cross(right);
            let pose = DAffine3::from_mat3_translation(
                glam::DMat3::from_cols(right, down, forward),
                centre + 0.6 * eye,
            );
            volume.integrate(&sphere_depth(&k, &pose, centre, r), None, &k, &pose);
        }
        let mesh = extract_mesh(&volume, 1.0);
        assert!(mesh.triangles.len() > 1000, "{}", mesh.triangles.len());
        // Projective distances (along the camera's z, not to the nearest surface point)
        // overstate the distance near a silhouette: within a voxel at worst.
        let mut errors: Vec<f64> = mesh
            .positions_m
            .iter()
            .map(|p| (p.as_dvec3().distance(centre) - r).abs())
            .collect();
        errors.sort_by(f64::total_cmp);
        let (median, worst) = (errors[errors.len() / 2], errors[errors.len() - 1]);
        assert!(
            median < 5e-4 && worst < 3e-3,
            "median {median} worst {worst}"
        );
        let mut outward = 0;
        let mut edges = std::collections::HashMap::new();
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| mesh.positions_m[i as usize].as_dvec3());
            let normal = (b - a).cross(c - a);
            outward += usize::from(normal.dot((a + b + c) / 3.0 - centre) > 0.0);
            for (x, y) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                *edges.entry((x.min(y), x.max(y))).or_insert(0) += 1;
            }
        }
        assert_eq!(outward, mesh.triangles.len());
        let open = edges.values().filter(|n| **n != 2).count();
        assert_eq!(
            open,
            0,
            "{open} of {} edges not shared by two triangles",
            edges.len()
        );
    }
}
