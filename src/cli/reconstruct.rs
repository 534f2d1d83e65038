//! `kpa reconstruct`: fuse a recording's depth frames at its trajectory into a mesh.

use std::path::PathBuf;

use std::fmt::Write as _;

use anyhow::{Context as _, bail};

use crate::export::progress::Progress;
use crate::io::reconstruction::find_reconstructions;
use crate::io::sequence::{OpenOptions, Sequence};
use crate::io::trajectory::{TimedPose, Trajectory, format_tum_trajectory};
use crate::reconstruct::track::TrackParams;
use crate::reconstruct::trajectory_error::absolute_trajectory_error;
use crate::reconstruct::{
    ReconstructOptions, TRACKED_TRAJECTORY_FILE, TrackedTrajectory, output_path, reconstruct,
    reconstruct_tracking,
};

/// Arguments of `kpa reconstruct`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReconstructArgs {
    /// The sequence and its trajectory.
    #[command(flatten)]
    pub sequence: super::SequenceArgs,
    /// Folder to write `reconstruction.ply` to (default: the sequence folder, so that
    /// the sequence opens with it).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Voxel edge, metres.
    #[arg(long, default_value_t = 0.004, value_name = "V")]
    pub voxel_m: f64,
    /// Depth beyond which measurements are not fused, metres.
    #[arg(long, default_value_t = 3.0, value_name = "D")]
    pub max_depth_m: f64,
    /// Estimate the trajectory while fusing (frame-to-model tracking; the default when
    /// the sequence has no trajectory) and write it as `reconstruction.freiburg` beside
    /// the mesh.
    #[arg(long)]
    pub track: bool,
    /// Replace an existing reconstruction.ply (and reconstruction.freiburg).
    #[arg(long)]
    pub force: bool,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs the command; returns the line to print.
pub fn run(args: &ReconstructArgs) -> anyhow::Result<String> {
    let root = &args.sequence.sequence;
    let options = OpenOptions {
        trajectory: args.sequence.trajectory.clone(),
    };
    let sequence = Sequence::open(root, &options)
        .with_context(|| format!("cannot open {}", root.display()))?;
    if let Some(problem) = sequence.intrinsics_errors.first() {
        bail!(
            "{}: {problem}: fusing with fallback intrinsics would bend the surface",
            root.display()
        );
    }
    let path = output_path(root, args.out.as_deref());
    let track = args.track || sequence.trajectory.is_none();
    let trajectory_path = path.with_file_name(TRACKED_TRAJECTORY_FILE);
    for output in std::iter::once(&path).chain(track.then_some(&trajectory_path)) {
        if output.exists() && !args.force {
            bail!(
                "{} exists: pass --force to replace it, or --out DIR to write elsewhere",
                output.display()
            );
        }
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let started = std::time::Instant::now();
    let mut progress = Progress::new(
        &format!(
            "{}: {}",
            root.display(),
            if track {
                "tracking and fusing"
            } else {
                "fusing"
            }
        ),
        sequence.frames.len(),
        args.quiet,
    );
    let mut done = 0;
    let options = ReconstructOptions {
        voxel_m: args.voxel_m,
        max_depth_m: args.max_depth_m,
        ..ReconstructOptions::default()
    };
    let mut on_frame = |now: usize, _: usize| {
        progress.advance(now - done);
        done = now;
    };
    let (result, tracked) = if track {
        match reconstruct_tracking(&sequence, &options, &TrackParams::default(), &mut on_frame) {
            Ok((mesh, summary, trajectory)) => (Ok((mesh, summary)), Some(trajectory)),
            Err(e) => (Err(e), None),
        }
    } else {
        (reconstruct(&sequence, &options, &mut on_frame), None)
    };
    progress.finish();
    let (mesh, summary) = result?;
    crate::io::ply::write_binary_ply(&path, &mesh)?;
    let tracking_words = match &tracked {
        Some(trajectory) => {
            crate::io::write_atomically(
                &trajectory_path,
                format_tum_trajectory(&trajectory.poses).as_bytes(),
            )?;
            Some(describe_tracking(&sequence, trajectory, &trajectory_path))
        }
        None => None,
    };
    let mut line = format!(
        "{}: fused {} frames into {} voxel blocks ({:.0} MiB), {} triangles ({} fragments \
         removed) in {:.1} s",
        path.display(),
        summary.fused_frames,
        summary.blocks,
        summary.voxel_bytes as f64 / f64::from(1 << 20),
        mesh.triangles.len(),
        summary.fragments_removed,
        started.elapsed().as_secs_f64()
    );
    if summary.frames_without_pose > 0 {
        let _ = write!(
            line,
            "; {} frames without a pose not fused",
            summary.frames_without_pose
        );
    }
    if let Some(words) = tracking_words {
        line.push_str(&words);
    }
    for frame in &summary.unreadable_frames {
        let _ = write!(line, "\n  not fused: {frame}");
    }
    if let Some(dir) = path.parent() {
        let (candidates, _) = find_reconstructions(dir);
        if let Some(first) = candidates.first().filter(|c| c.path != path) {
            let _ = write!(
                line,
                "\n  note: {} ranks above it, and kpa opens that one: move it aside to use \
                 the new mesh",
                first.path.display()
            );
        }
    }
    Ok(line)
}

/// What tracking did, for the summary: frames tracked, the failed ones with why (the
/// first five), and the error against the sequence's own trajectory when it has one.
fn describe_tracking(
    sequence: &Sequence,
    tracked: &TrackedTrajectory,
    path: &std::path::Path,
) -> String {
    let mut words = format!(
        "\n  tracked {} of {} frames; trajectory in {}",
        tracked.poses.len(),
        sequence.frames.len(),
        path.display()
    );
    if !tracked.failures.is_empty() {
        let _ = write!(
            words,
            "\n  {} frames failed the tracking gates (not fused, no pose):",
            tracked.failures.len()
        );
        for (frame, failure) in tracked.failures.iter().take(5) {
            let _ = write!(words, "\n    frame {frame}: {failure}");
        }
    }
    if let Some(source) = &sequence.trajectory {
        let reference = Trajectory {
            path: source.source.clone().into(),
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
        };
        if let Some(error) = absolute_trajectory_error(&tracked.poses, &reference, 1e-6) {
            let _ = write!(
                words,
                "\n  against {}: absolute trajectory error {:.1} mm rms, {:.1} mm median, {:.1} mm at most, over {} poses",
                source.source,
                error.rmse_m * 1e3,
                error.median_m * 1e3,
                error.max_m * 1e3,
                error.pairs
            );
        }
    }
    words
}
