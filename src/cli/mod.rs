//! The `kpa` command line: one file per subcommand. The `///` doc of a command is its
//! `--help`.

pub mod dataset;
pub mod export;
pub mod info;
pub mod pose;
pub mod project;
pub mod reconstruct;
pub mod review;
pub mod synth;
pub mod transfer;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// Semi-automatic keypoint annotation of RGB-D sequences.
#[derive(Debug, Parser)]
#[command(name = "kpa", version, about)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Cli {
    /// Open this sequence folder in the annotator window (`kpa` alone opens it empty).
    #[arg(value_name = "SEQ")]
    pub sequence: Option<PathBuf>,
    /// Save a PNG of the window once the sequence is shown, then close (documentation
    /// screenshots; run under Xvfb on a headless machine).
    #[arg(
        long,
        value_name = "PNG",
        requires = "sequence",
        hide_short_help = true
    )]
    pub screenshot: Option<PathBuf>,
    /// The tab to show with `--screenshot`.
    #[arg(long, value_enum, default_value = "scene", hide_short_help = true)]
    pub tab: WindowTab,
    /// Label these sequences headlessly (the main job; same as `kpa export`).
    #[arg(long, num_args = 1.., value_name = "SEQ")]
    pub export: Vec<PathBuf>,
    /// Options of `--export`.
    #[command(flatten)]
    pub export_options: export::ExportArgs,
    /// What to do.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// A tab of the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WindowTab {
    /// The 3D view.
    Scene,
    /// The frame view.
    Frame,
    /// The review.
    Review,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Label whole sequences headlessly: COCO, YOLO-pose, the hourglass trainer's layout,
    /// BOP poses, per-frame JSON Lines and the keypoint shape models.
    Export(export::ExportCommand),
    /// Print what kpa finds in a sequence folder: frames, resolution, depth scale,
    /// intrinsics, trajectory coverage, reconstruction, and every problem.
    Info(info::InfoArgs),
    /// Write a synthetic sequence with ground truth: an object of a class on a table with
    /// clutter, a camera loop at 0.6–1.5 m, noisy depth, a drifting estimated trajectory,
    /// the reconstruction, the annotation, true labels and simulated manual labels.
    Synth(synth::SynthArgs),
    /// Estimate 6-DoF poses from detected keypoints with a shape model: full perspective
    /// with intrinsics, weak perspective without.
    Pose(pose::PoseArgs),
    /// Compare kpa's labels, for every refinement method, with reference labels (a COCO
    /// keypoints file): pixel distances per class, visibility agreement.
    Review(review::ReviewArgs),
    /// Build a keypoint shape model (mean shape and PCA modes) from annotated instances.
    ShapeModel(pose::ShapeModelArgs),
    /// Fuse a recording's depth frames at its trajectory's poses (TSDF, marching cubes)
    /// into `reconstruction.ply`, the mesh the sequence then opens with.
    Reconstruct(reconstruct::ReconstructArgs),
    /// Carry an annotated object's keypoints to other recordings of the same object: its
    /// surface is found in each one's reconstruction (FPFH, RANSAC, ICP) and the keypoints
    /// follow; each target says whether the placement is trusted, and why not.
    Transfer(transfer::TransferArgs),
    /// Show where each sequence of a folder of sequences stands: not started, keypoints
    /// placed of those its classes list, skipped with why, exported, or labels older than
    /// the annotation; and the next one to annotate.
    Project(project::ProjectArgs),
    /// Merge sequences' exports into one training dataset (COCO, YOLO-pose, hourglass,
    /// BOP scenes, per-class shape models), split by sequence without leakage.
    Dataset(dataset::DatasetArgs),
}

/// The classes a command knows: the built-in ones, the user's folder
/// ([`crate::io::settings::user_classes_dir`]; a file there that is no schema is reported
/// on stderr and left out) and `folders` (`--classes`, which must read).
pub fn class_library(
    folders: &[PathBuf],
) -> Result<crate::io::class_schema::ClassLibrary, crate::io::class_schema::ClassSchemaError> {
    let (library, skipped) = crate::io::class_schema::ClassLibrary::for_user(folders)?;
    for problem in skipped {
        eprintln!("warning: class schema left out: {problem}");
    }
    Ok(library)
}

/// Options shared by commands that open a sequence.
#[derive(Debug, Clone, clap::Args)]
pub struct SequenceArgs {
    /// The sequence folder.
    pub sequence: PathBuf,
    /// Use this trajectory instead of the discovered one (a TUM / .freiburg file).
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
}
