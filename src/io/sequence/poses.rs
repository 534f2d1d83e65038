//! Each frame's pose from the sequence's trajectory: which trajectory, at which clock
//! offset, and the frames left without one.

use std::path::{Path, PathBuf};

use glam::DAffine3;

use super::layouts::file_names;
use super::{
    DEFAULT_TRAJECTORY_MAX_DIFFERENCE_S, Frame, ImageSource, OpenOptions, PROBLEMS_LISTED_PER_KIND,
    TrajectorySummary, file_problem,
};
use crate::io::klg::KlgLog;
use crate::io::pose_matrix;
use crate::io::sequence_config::{Layout, SequenceConfig};
use crate::io::trajectory::{Trajectory, read_tum_trajectory};
use crate::model::{Location, Problem};

pub(super) fn attach_trajectory(
    root: &Path,
    layout: Layout,
    config: &SequenceConfig,
    options: &OpenOptions,
    klg: Option<&KlgLog>,
    frames: &mut [Frame],
    problems: &mut Vec<Problem>,
) -> Option<TrajectorySummary> {
    let max_difference_s = config
        .trajectory_max_difference_s
        .unwrap_or(DEFAULT_TRAJECTORY_MAX_DIFFERENCE_S);
    let chosen = if let Some(path) = &options.trajectory {
        Some((path.clone(), "--trajectory".to_owned()))
    } else if let Some(name) = &config.trajectory {
        Some((root.join(name), "sequence.toml".to_owned()))
    } else {
        discovered_trajectory(root, klg, problems)
    };
    if chosen.is_none() && layout == Layout::Frames {
        return Some(per_frame_poses(root, frames, problems));
    }
    let Some((path, why)) = chosen else {
        problems.push(Problem::warning(
            None,
            None,
            "no trajectory found (*.freiburg, groundtruth.txt, or frame-XXXXXX.pose.txt): frames have no pose",
        ));
        return None;
    };
    let trajectory: Trajectory = match read_tum_trajectory(&path) {
        Ok(t) => t,
        Err(e) => {
            problems.push(file_problem(&path, format!("trajectory unusable: {e}")));
            return None;
        }
    };
    let rejected = trajectory.problems.len();
    problems.extend(
        trajectory
            .problems
            .iter()
            .take(PROBLEMS_LISTED_PER_KIND)
            .cloned(),
    );
    if rejected > PROBLEMS_LISTED_PER_KIND {
        problems.push(file_problem(
            &path,
            format!("{rejected} poses rejected in all"),
        ));
    }
    let rgb_depth_offset_s = config.rgb_depth_offset_s.unwrap_or(0.0);
    let offset_s = options
        .trajectory_offset_s
        .or(config.trajectory_offset_s)
        .unwrap_or(0.0);
    let mut without_pose = Vec::new();
    for (index, frame) in frames.iter_mut().enumerate() {
        frame.world_from_camera =
            trajectory.at(frame.depth_timestamp_s + offset_s, max_difference_s);
        // The trajectory runs on the depth images' clock plus `offset_s`
        // (`rgb_depth_offset_s` is added to the depth images' to pair them with the colour
        // images).
        frame.colour_from_depth_camera = frame
            .rgb_timestamp_s
            .map(|t| t - rgb_depth_offset_s)
            .filter(|t| (t - frame.depth_timestamp_s).abs() > 1e-9)
            .and_then(|t| trajectory.at(t + offset_s, max_difference_s))
            .zip(frame.world_from_camera)
            .map_or(
                DAffine3::IDENTITY,
                |(world_from_colour, world_from_depth)| {
                    world_from_colour.inverse() * world_from_depth
                },
            );
        if frame.world_from_camera.is_none() {
            without_pose.push(index);
        }
    }
    report_frames_without_pose(&without_pose, frames.len(), max_difference_s, problems);
    Some(TrajectorySummary {
        source: format!("{} ({why})", path.display()),
        poses: trajectory.poses.len(),
        frames_with_pose: frames.len() - without_pose.len(),
        frames: frames.len(),
        largest_gap_s: trajectory.largest_gap_s(),
        offset_s,
        path: Some(path),
        max_difference_s,
    })
}

/// `*.freiburg` (the reconstruction's own estimate; the log's namesake first) before
/// `groundtruth.txt`.
pub(super) fn discovered_trajectory(
    root: &Path,
    klg: Option<&KlgLog>,
    problems: &mut Vec<Problem>,
) -> Option<(PathBuf, String)> {
    let names = file_names(root);
    let mut freiburg: Vec<&String> = names.iter().filter(|n| n.ends_with(".freiburg")).collect();
    if let Some(stem) = klg
        .and_then(|log| log.path().file_stem())
        .map(|s| s.to_string_lossy().into_owned())
    {
        freiburg.sort_by_key(|n| n.strip_suffix(".freiburg") != Some(stem.as_str()));
    }
    if let Some(first) = freiburg.first() {
        if freiburg.len() > 1 {
            problems.push(Problem::warning(
                None,
                None,
                format!("several .freiburg trajectories; using {first} (choose with --trajectory or sequence.toml)"),
            ));
        }
        let also = if names.iter().any(|n| n == "groundtruth.txt") {
            "; groundtruth.txt also present"
        } else {
            ""
        };
        return Some((
            root.join(first),
            format!("discovered: the reconstruction's estimate{also}"),
        ));
    }
    names
        .iter()
        .any(|n| n == "groundtruth.txt")
        .then(|| (root.join("groundtruth.txt"), "discovered".to_owned()))
}

pub(super) fn per_frame_poses(
    root: &Path,
    frames: &mut [Frame],
    problems: &mut Vec<Problem>,
) -> TrajectorySummary {
    let mut without_pose = Vec::new();
    let mut listed = 0;
    for (index, frame) in frames.iter_mut().enumerate() {
        let ImageSource::File(depth) = &frame.depth else {
            continue;
        };
        let name = depth.to_string_lossy().replace(".depth.png", ".pose.txt");
        let path = root.join(name);
        match pose_matrix::read_pose_matrix(&path) {
            Ok(pose) => frame.world_from_camera = Some(pose),
            Err(e) => {
                without_pose.push(index);
                listed += 1;
                if listed <= PROBLEMS_LISTED_PER_KIND {
                    problems.push(Problem::error(
                        Some(path),
                        Some(Location::Frame(index)),
                        format!("pose rejected: {e}"),
                    ));
                }
            }
        }
    }
    report_frames_without_pose(&without_pose, frames.len(), 0.0, problems);
    let timestamps: Vec<f64> = frames
        .iter()
        .filter(|f| f.world_from_camera.is_some())
        .map(|f| f.depth_timestamp_s)
        .collect();
    TrajectorySummary {
        source: "frame-XXXXXX.pose.txt files".to_owned(),
        poses: timestamps.len(),
        frames_with_pose: timestamps.len(),
        frames: frames.len(),
        largest_gap_s: timestamps
            .windows(2)
            .map(|w| w[1] - w[0])
            .fold(0.0, f64::max),
        offset_s: 0.0,
        path: None,
        max_difference_s: 0.0,
    }
}

pub(super) fn report_frames_without_pose(
    without_pose: &[usize],
    total: usize,
    max_difference_s: f64,
    problems: &mut Vec<Problem>,
) {
    if without_pose.is_empty() {
        return;
    }
    let shown: Vec<String> = without_pose
        .iter()
        .take(PROBLEMS_LISTED_PER_KIND)
        .map(ToString::to_string)
        .collect();
    let more = if without_pose.len() > shown.len() {
        ", …"
    } else {
        ""
    };
    let within = if max_difference_s > 0.0 {
        format!(" within {max_difference_s} s")
    } else {
        String::new()
    };
    problems.push(Problem::warning(
        None,
        None,
        format!(
            "{} of {total} frames have no pose{within} and will not be labelled (frames {}{more})",
            without_pose.len(),
            shown.join(", ")
        ),
    ));
}
