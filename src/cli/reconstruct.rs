//! `kpa reconstruct`: fuse a recording's depth frames at its trajectory into a mesh.

use std::fmt::Write as _;
use std::ops::ControlFlow;
use std::path::PathBuf;

use anyhow::Context as _;

use crate::export::progress::Progress;
use crate::io::reconstruction::find_reconstructions;
use crate::io::sequence::{OpenOptions, Sequence};
use crate::reconstruct::run::{RunReport, RunRequest, run_reconstruction, will_track};
use crate::reconstruct::trajectory_error::{absolute_trajectory_error, frame_poses};
use crate::reconstruct::{ReconstructOptions, TrackedTrajectory};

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
        ..Default::default()
    };
    let sequence = Sequence::open(root, &options)
        .with_context(|| format!("cannot open {}", root.display()))?;
    let request = RunRequest {
        out: args.out.clone(),
        options: ReconstructOptions {
            voxel_m: args.voxel_m,
            max_depth_m: args.max_depth_m,
            ..ReconstructOptions::default()
        },
        track: args.track,
        force: args.force,
    };
    let started = std::time::Instant::now();
    let mut progress = Progress::new(
        &format!(
            "{}: {}",
            root.display(),
            if will_track(&sequence, &request) {
                "tracking and fusing"
            } else {
                "fusing"
            }
        ),
        sequence.frames.len(),
        args.quiet,
    );
    let mut done = 0;
    let result = run_reconstruction(&sequence, &request, |now, _| {
        progress.advance(now - done);
        done = now;
        ControlFlow::Continue(())
    });
    progress.finish();
    let RunReport {
        mesh_path: path,
        triangles,
        summary,
        tracked,
    } = result?;
    let tracking_words = tracked
        .as_ref()
        .map(|(trajectory, written)| describe_tracking(&sequence, trajectory, written));
    let mut line = format!(
        "{}: fused {} frames into {} voxel blocks ({:.0} MiB), {} triangles ({} fragments \
         removed) in {:.1} s",
        path.display(),
        summary.fused_frames,
        summary.blocks,
        summary.voxel_bytes as f64 / f64::from(1 << 20),
        triangles,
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
        let reference = frame_poses(sequence, &source.source);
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

/// `kpa reconstruct`: reconstructs and prints the summary.
pub fn main(args: &ReconstructArgs) -> anyhow::Result<std::process::ExitCode> {
    println!("{}", run(args)?);
    Ok(std::process::ExitCode::SUCCESS)
}
