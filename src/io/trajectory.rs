//! TUM `groundtruth.txt` and ElasticFusion `*.freiburg` trajectories: one line per pose,
//! `t tx ty tz qx qy qz qw`, `world_from_camera`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use glam::DAffine3;

use crate::io::text_table;
use crate::model::pose::{pose_from_tum, pose_to_tum};
use crate::model::{Location, Problem};

/// Timestamps closer than this are the same time, seconds (a nanosecond).
const SAME_TIME_S: f64 = 1e-9;

/// A timestamped `world_from_camera` pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedPose {
    /// Seconds, in the clock of the recording.
    pub timestamp_s: f64,
    /// Camera to world.
    pub world_from_camera: DAffine3,
}

/// A trajectory read from a file, sorted by time, with what was wrong in the file.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// The file it came from.
    pub path: PathBuf,
    /// Poses sorted by timestamp (rejected lines left out).
    pub poses: Vec<TimedPose>,
    /// Lines that were rejected and why.
    pub problems: Vec<Problem>,
}

/// Reads a TUM/freiburg trajectory. Lines that are not 8 numbers, non-finite poses and
/// quaternions far from unit norm are rejected with a problem naming the line; the file is
/// unusable (an error) only when it cannot be read at all.
pub fn read_tum_trajectory(path: &Path) -> Result<Trajectory, crate::io::FileError> {
    let text = crate::io::read_text(path)?;
    Ok(parse_tum_trajectory(path, &text))
}

/// Parses trajectory text; see [`read_tum_trajectory`].
#[must_use]
pub fn parse_tum_trajectory(path: &Path, text: &str) -> Trajectory {
    let mut poses = Vec::new();
    let mut problems = Vec::new();
    let reject = |line: usize, message: String| {
        Problem::error(
            Some(path.to_owned()),
            Some(Location::Line(line)),
            format!("pose rejected: {message}"),
        )
    };
    for row in text_table::rows(text) {
        let values = match text_table::parse_floats(&row) {
            Ok(values) => values,
            Err(not_a_number) => {
                problems.push(reject(row.line, not_a_number.to_string()));
                continue;
            }
        };
        if values.len() != 8 {
            problems.push(reject(
                row.line,
                format!(
                    "expected 8 numbers (t tx ty tz qx qy qz qw), found {}",
                    values.len()
                ),
            ));
            continue;
        }
        if !values[0].is_finite() {
            problems.push(reject(row.line, "timestamp is not finite".to_owned()));
            continue;
        }
        match pose_from_tum(
            [values[1], values[2], values[3]],
            [values[4], values[5], values[6], values[7]],
        ) {
            Ok(world_from_camera) => poses.push(TimedPose {
                timestamp_s: values[0],
                world_from_camera,
            }),
            Err(e) => problems.push(reject(row.line, e.to_string())),
        }
    }
    let sorted = poses
        .windows(2)
        .all(|w| w[0].timestamp_s <= w[1].timestamp_s);
    if !sorted {
        problems.push(Problem::warning(
            Some(path.to_owned()),
            None,
            "timestamps are not in increasing order; sorted them",
        ));
        poses.sort_by(|a, b| a.timestamp_s.total_cmp(&b.timestamp_s));
    }
    // The sort is stable: of poses sharing a timestamp the first in the file comes first,
    // and association takes it. Say so when they disagree.
    let conflicting = poses
        .windows(2)
        .filter(|w| {
            (w[1].timestamp_s - w[0].timestamp_s).abs() < SAME_TIME_S
                && !w[0]
                    .world_from_camera
                    .abs_diff_eq(w[1].world_from_camera, 1e-9)
        })
        .count();
    if conflicting > 0 {
        let first = poses
            .windows(2)
            .find(|w| (w[1].timestamp_s - w[0].timestamp_s).abs() < SAME_TIME_S)
            .map_or(0.0, |w| w[0].timestamp_s);
        problems.push(Problem::warning(
            Some(path.to_owned()),
            None,
            format!(
                "{conflicting} timestamps (the first {first:.6} s) carry two different poses; the first in the file is used"
            ),
        ));
    }
    Trajectory {
        path: path.to_owned(),
        poses,
        problems,
    }
}

/// Formats poses as TUM lines (`t tx ty tz qx qy qz qw`), timestamps with 6 decimals as
/// ElasticFusion writes them.
#[must_use]
pub fn format_tum_trajectory(poses: &[TimedPose]) -> String {
    let mut text = String::new();
    for pose in poses {
        let (t, q) = pose_to_tum(&pose.world_from_camera);
        let _ = writeln!(
            text,
            "{:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
            pose.timestamp_s, t[0], t[1], t[2], q[0], q[1], q[2], q[3]
        );
    }
    text
}

impl Trajectory {
    /// The pose nearest in time to `timestamp_s`, if one lies within `max_difference_s`.
    #[must_use]
    pub fn nearest(&self, timestamp_s: f64, max_difference_s: f64) -> Option<&TimedPose> {
        let after = self.poses.partition_point(|p| p.timestamp_s < timestamp_s);
        let candidates = [after.checked_sub(1), Some(after)];
        candidates
            .into_iter()
            .flatten()
            .filter_map(|i| self.poses.get(i))
            .filter(|p| (p.timestamp_s - timestamp_s).abs() <= max_difference_s)
            .min_by(|a, b| {
                (a.timestamp_s - timestamp_s)
                    .abs()
                    .total_cmp(&(b.timestamp_s - timestamp_s).abs())
            })
    }

    /// The pose at `timestamp_s`: none unless a pose lies within `max_difference_s` of
    /// it; interpolated between the poses on either side of it (translation linearly,
    /// rotation along the shortest arc) when they are at most twice that apart (a 30 Hz
    /// trajectory's neighbours, 33 ms apart, for a colour image taken 12 ms from one of
    /// them), else the nearest. A pose at the very time is returned as it is. Motion capture runs at 100-300 Hz and depth
    /// at 30 Hz: the nearest pose can be 5 ms off, a quarter of a degree at the 50°/s of a
    /// hand-held sweep.
    #[must_use]
    pub fn at(&self, timestamp_s: f64, max_difference_s: f64) -> Option<DAffine3> {
        let nearest = self.nearest(timestamp_s, max_difference_s)?;
        if (nearest.timestamp_s - timestamp_s).abs() <= SAME_TIME_S {
            return Some(nearest.world_from_camera);
        }
        let after = self.poses.partition_point(|p| p.timestamp_s < timestamp_s);
        let bracket = after
            .checked_sub(1)
            .and_then(|before| Some((self.poses.get(before)?, self.poses.get(after)?)));
        let Some((before, after)) =
            bracket.filter(|(b, a)| a.timestamp_s - b.timestamp_s <= 2.0 * max_difference_s)
        else {
            return Some(nearest.world_from_camera);
        };
        let share = (timestamp_s - before.timestamp_s) / (after.timestamp_s - before.timestamp_s);
        let rotation = |pose: &DAffine3| glam::DQuat::from_mat3(&pose.matrix3).normalize();
        let turned =
            rotation(&before.world_from_camera).slerp(rotation(&after.world_from_camera), share);
        let moved = before
            .world_from_camera
            .translation
            .lerp(after.world_from_camera.translation, share);
        Some(DAffine3::from_rotation_translation(turned, moved))
    }

    /// The largest time between consecutive poses, seconds (0 with fewer than two poses).
    #[must_use]
    pub fn largest_gap_s(&self) -> f64 {
        self.poses
            .windows(2)
            .map(|w| w[1].timestamp_s - w[0].timestamp_s)
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn a_timestamp_with_two_different_poses_is_reported_and_the_first_used() {
        let text = "1.0 0 0 0 0 0 0 1\n1.0 5 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 1\n";
        let trajectory = parse_tum_trajectory(Path::new("t.txt"), text);
        assert_eq!(trajectory.problems.len(), 1, "{:?}", trajectory.problems);
        let words = trajectory.problems[0].to_string();
        assert!(
            words.contains("1 timestamps (the first 1.000000 s) carry two different poses"),
            "{words}"
        );
        assert!(trajectory.poses[0].world_from_camera.translation.x.abs() < 1e-12);
    }

    use super::*;

    #[test]
    fn a_pose_between_two_is_interpolated_and_one_at_the_time_is_returned_as_it_is() {
        let turned = |deg: f64, x: f64| {
            DAffine3::from_rotation_translation(
                glam::DQuat::from_rotation_z(deg.to_radians()),
                glam::DVec3::new(x, 0.0, 0.0),
            )
        };
        let trajectory = Trajectory {
            path: PathBuf::from("t.txt"),
            poses: vec![
                TimedPose {
                    timestamp_s: 1.00,
                    world_from_camera: turned(0.0, 0.0),
                },
                TimedPose {
                    timestamp_s: 1.01,
                    world_from_camera: turned(20.0, 1.0),
                },
                TimedPose {
                    timestamp_s: 1.50,
                    world_from_camera: turned(40.0, 2.0),
                },
            ],
            problems: Vec::new(),
        };
        // A quarter of the way: a quarter of the turn and of the shift.
        let between = trajectory.at(1.0025, 0.02).unwrap();
        assert!(between.abs_diff_eq(turned(5.0, 0.25), 1e-9), "{between:?}");
        // At a pose's own time: that pose, bit for bit.
        assert_eq!(trajectory.at(1.01, 0.02), Some(turned(20.0, 1.0)));
        // Only one neighbour within reach: the nearest, not an extrapolation.
        assert_eq!(trajectory.at(1.02, 0.02), Some(turned(20.0, 1.0)));
        assert_eq!(trajectory.at(1.49, 0.02), Some(turned(40.0, 2.0)));
        // Neighbours at most twice the reach apart are interpolated, even where one of
        // them lies beyond the reach (poses 32 ms apart, as at 30 Hz).
        let thirty_hz = Trajectory {
            path: PathBuf::from("t.txt"),
            poses: vec![
                TimedPose {
                    timestamp_s: 2.0,
                    world_from_camera: turned(0.0, 0.0),
                },
                TimedPose {
                    timestamp_s: 2.032,
                    world_from_camera: turned(20.0, 1.0),
                },
            ],
            problems: Vec::new(),
        };
        let near_the_second = thirty_hz.at(2.024, 0.02).unwrap();
        assert!(
            near_the_second.abs_diff_eq(turned(15.0, 0.75), 1e-9),
            "{near_the_second:?}"
        );
        // None within reach: no pose.
        assert_eq!(trajectory.at(1.3, 0.02), None);
        assert_eq!(trajectory.at(0.9, 0.02), None);
    }

    #[test]
    fn round_trip_and_rejections() {
        let text = "# t tx ty tz qx qy qz qw\n\
                    1.0 0 0 0 0 0 0 1\n\
                    2.0 1 2 3 0 0 0.7071068 0.7071068\n\
                    3.0 nan 0 0 0 0 0 1\n\
                    4.0 0 0 0 0 0 0 2\n\
                    5.0 0 0 0 0 0 1\n";
        let trajectory = parse_tum_trajectory(Path::new("t.txt"), text);
        assert_eq!(trajectory.poses.len(), 2);
        assert_eq!(trajectory.problems.len(), 3);
        assert_eq!(trajectory.problems[0].location, Some(Location::Line(4)));
        let again = parse_tum_trajectory(
            Path::new("t.txt"),
            &format_tum_trajectory(&trajectory.poses),
        );
        for (a, b) in trajectory.poses.iter().zip(&again.poses) {
            assert!(a.world_from_camera.abs_diff_eq(b.world_from_camera, 1e-8));
        }
        assert_eq!(
            trajectory.nearest(2.01, 0.02).map(|p| p.timestamp_s),
            Some(2.0)
        );
        assert!(trajectory.nearest(1.5, 0.02).is_none());
        assert!((trajectory.largest_gap_s() - 1.0).abs() < 1e-12);
    }
}
