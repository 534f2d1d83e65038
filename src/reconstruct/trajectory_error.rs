//! How far an estimated trajectory lies from a reference one: the TUM benchmark's
//! absolute trajectory error (evaluate_ate.py): poses paired by timestamp, the estimate's
//! positions rigidly aligned to the reference's (rotation and translation, no scale;
//! Horn's closed form by SVD), then the distances between paired positions.

use glam::DVec3;
use nalgebra::{Matrix3, Vector3};

use crate::io::sequence::Sequence;
use crate::io::trajectory::{TimedPose, Trajectory};

/// The absolute trajectory error of an estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryError {
    /// Poses paired.
    pub pairs: usize,
    /// Root mean square distance after alignment, metres.
    pub rmse_m: f64,
    /// Median distance, metres.
    pub median_m: f64,
    /// Largest distance, metres.
    pub max_m: f64,
}

/// The poses `sequence`'s frames carry (its own trajectory, interpolated at the depth
/// timestamps), as a trajectory named `path` to measure a tracked one against.
#[must_use]
pub fn frame_poses(sequence: &Sequence, path: &str) -> Trajectory {
    Trajectory {
        path: path.into(),
        poses: sequence
            .frames
            .iter()
            .filter_map(|f| {
                Some(TimedPose {
                    timestamp_s: f.depth_timestamp_s,
                    world_from_camera: f.world_from_camera?,
                })
            })
            .collect(),
        problems: Vec::new(),
    }
}

/// Pairs each estimated pose with the reference pose nearest in time (within
/// `max_difference_s`), aligns and measures; `None` with fewer than three pairs.
#[must_use]
pub fn absolute_trajectory_error(
    estimate: &[TimedPose],
    reference: &Trajectory,
    max_difference_s: f64,
) -> Option<TrajectoryError> {
    let pairs: Vec<(DVec3, DVec3)> = estimate
        .iter()
        .filter_map(|pose| {
            let truth = reference.nearest(pose.timestamp_s, max_difference_s)?;
            Some((
                pose.world_from_camera.translation,
                truth.world_from_camera.translation,
            ))
        })
        .collect();
    if pairs.len() < 3 {
        return None;
    }
    let n = pairs.len() as f64;
    let mean_estimate = pairs.iter().map(|p| p.0).sum::<DVec3>() / n;
    let mean_reference = pairs.iter().map(|p| p.1).sum::<DVec3>() / n;
    let mut covariance = Matrix3::zeros();
    for (e, r) in &pairs {
        let (e, r) = (*e - mean_estimate, *r - mean_reference);
        covariance += Vector3::new(r.x, r.y, r.z) * Vector3::new(e.x, e.y, e.z).transpose();
    }
    let svd = covariance.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut correction = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        correction[(2, 2)] = -1.0;
    }
    let rotation = u * correction * v_t;
    let mut distances: Vec<f64> = pairs
        .iter()
        .map(|(e, r)| {
            let e = *e - mean_estimate;
            let aligned = rotation * Vector3::new(e.x, e.y, e.z);
            let aligned = DVec3::new(aligned.x, aligned.y, aligned.z) + mean_reference;
            aligned.distance(*r)
        })
        .collect();
    let rmse_m = (distances.iter().map(|d| d * d).sum::<f64>() / n).sqrt();
    distances.sort_by(f64::total_cmp);
    Some(TrajectoryError {
        pairs: pairs.len(),
        rmse_m,
        median_m: distances[distances.len() / 2],
        max_m: distances[distances.len() - 1],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DAffine3, DQuat};

    #[test]
    fn a_rigidly_moved_copy_has_no_error_and_noise_shows() {
        let poses: Vec<TimedPose> = (0..20)
            .map(|i| {
                let t = f64::from(i) * 0.1;
                TimedPose {
                    timestamp_s: t,
                    world_from_camera: DAffine3::from_translation(DVec3::new(
                        t.sin(),
                        0.3 * t,
                        (2.0 * t).cos(),
                    )),
                }
            })
            .collect();
        let moved = DAffine3::from_rotation_translation(
            DQuat::from_axis_angle(DVec3::new(1.0, 2.0, 0.5).normalize_or_zero(), 0.7),
            DVec3::new(3.0, -1.0, 2.0),
        );
        let reference = Trajectory {
            path: "reference".into(),
            poses: poses
                .iter()
                .map(|p| TimedPose {
                    timestamp_s: p.timestamp_s,
                    world_from_camera: moved * p.world_from_camera,
                })
                .collect(),
            problems: Vec::new(),
        };
        let error = absolute_trajectory_error(&poses, &reference, 0.01);
        assert!(
            error.is_some_and(|e| e.pairs == 20 && e.rmse_m < 1e-9),
            "{error:?}"
        );
        let mut noisy = poses.clone();
        noisy[5].world_from_camera.translation.x += 0.1;
        let error = absolute_trajectory_error(&noisy, &reference, 0.01);
        assert!(
            error.is_some_and(|e| e.max_m > 0.05 && e.rmse_m > 0.01),
            "{error:?}"
        );
    }
}
