//! `kpa reconstruct`: fuse a recording's depth frames at its trajectory into a mesh.

use std::path::PathBuf;

use std::fmt::Write as _;

use anyhow::{Context as _, bail};

use crate::export::progress::Progress;
use crate::io::reconstruction::find_reconstructions;
use crate::io::sequence::{OpenOptions, Sequence};
use crate::reconstruct::{ReconstructOptions, output_path, reconstruct};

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
    /// Replace an existing reconstruction.ply.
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
    if path.exists() && !args.force {
        bail!(
            "{} exists: pass --force to replace it, or --out DIR to write elsewhere",
            path.display()
        );
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let started = std::time::Instant::now();
    let mut progress = Progress::new(
        &format!("{}: fusing", root.display()),
        sequence.frames.len(),
        args.quiet,
    );
    let mut done = 0;
    let result = reconstruct(
        &sequence,
        &ReconstructOptions {
            voxel_m: args.voxel_m,
            max_depth_m: args.max_depth_m,
            ..ReconstructOptions::default()
        },
        |now, _| {
            progress.advance(now - done);
            done = now;
        },
    );
    progress.finish();
    let (mesh, summary) = result?;
    crate::io::ply::write_binary_ply(&path, &mesh)?;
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
