//! `kpa dataset`: one training dataset from many sequences' exports, split by sequence
//! (or, for one sequence, by contiguous blocks of frames); also `--merge` of an export.

use std::path::PathBuf;

use crate::dataset::{DatasetOptions, DatasetSummary, merge_exports};
use crate::export::split::SplitFractions;

/// How a merged dataset is split.
#[derive(Debug, Clone, clap::Args)]
pub struct SplitArgs {
    /// Validation and test fractions: of the sequences, or of one sequence's frames.
    #[arg(long, default_value = "val=0.15,test=0.1", value_name = "val=F,test=F")]
    pub split: SplitFractions,
    /// Seed of the draw of sequences into splits.
    #[arg(long, default_value_t = 0, value_name = "S")]
    pub seed: u64,
    /// Each sequence's split from a file instead of the draw: `SEQUENCE SPLIT` per line
    /// (the sequence's folder name, then train, val or test; `#` comments).
    #[arg(long, value_name = "FILE")]
    pub split_file: Option<PathBuf>,
    /// Frames left out between blocks of a single sequence (default: 2% of its frames,
    /// 1–30).
    #[arg(long, value_name = "N")]
    pub gap_frames: Option<usize>,
}

impl SplitArgs {
    /// The options of a merge with these splits.
    #[must_use]
    pub fn options(&self, force: bool) -> DatasetOptions {
        DatasetOptions {
            fractions: self.split,
            seed: self.seed,
            split_file: self.split_file.clone(),
            gap_frames: self.gap_frames,
            force,
        }
    }
}

/// Arguments of `kpa dataset`.
#[derive(Debug, Clone, clap::Args)]
pub struct DatasetArgs {
    /// Export folders (or sequence folders, whose `labels/` is taken).
    #[arg(required = true, value_name = "EXPORT")]
    pub exports: Vec<PathBuf>,
    /// The dataset folder to write.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// How to split.
    #[command(flatten)]
    pub splits: SplitArgs,
    /// Replace an existing dataset folder (one kpa wrote).
    #[arg(long)]
    pub force: bool,
}

/// Runs `kpa dataset`.
pub fn run(args: &DatasetArgs) -> anyhow::Result<DatasetSummary> {
    Ok(merge_exports(
        &args.exports,
        &args.out,
        &args.splits.options(args.force),
    )?)
}

/// `kpa dataset`: merges the exports and prints the summary line.
pub fn main(args: &DatasetArgs) -> anyhow::Result<std::process::ExitCode> {
    println!("{}", run(args)?.line());
    Ok(std::process::ExitCode::SUCCESS)
}
