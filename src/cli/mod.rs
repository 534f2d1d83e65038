//! The `kpa` command line: one file per subcommand. The `///` doc of a command is its
//! `--help`.

pub mod info;
pub mod synth;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// Semi-automatic keypoint annotation of RGB-D sequences.
#[derive(Debug, Parser)]
#[command(name = "kpa", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print what kpa finds in a sequence folder: frames, resolution, depth scale,
    /// intrinsics, trajectory coverage, reconstruction, and every problem.
    Info(info::InfoArgs),
    /// Write a synthetic sequence with ground truth: an object of a class on a table with
    /// clutter, a camera loop at 0.6–1.5 m, noisy depth, a drifting estimated trajectory,
    /// the reconstruction, the annotation, true labels and simulated manual labels.
    Synth(synth::SynthArgs),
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
