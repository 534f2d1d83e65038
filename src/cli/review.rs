//! `kpa review`: compare kpa's labels with reference labels.

use std::path::PathBuf;

use crate::pipeline::PipelineParams;
use crate::review::{Review, review, to_csv, to_markdown};

/// Arguments of `kpa review`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReviewArgs {
    /// A sequence folder, or an export folder of one (its `summary.json` names the sequence).
    pub target: PathBuf,
    /// Reference labels: any COCO keypoints file (manual labels, or kpa's synthetic truth).
    #[arg(long, value_name = "COCO")]
    pub reference: PathBuf,
    /// Write `review.md`, `review.csv` and `review.json` into this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Runs the review, writes the files asked for, returns it.
pub fn run(args: &ReviewArgs) -> anyhow::Result<Review> {
    let result = review(&args.target, &args.reference, PipelineParams::default())?;
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out)?;
        crate::io::write_atomically(&out.join("review.md"), to_markdown(&result).as_bytes())?;
        crate::io::write_atomically(&out.join("review.csv"), to_csv(&result).as_bytes())?;
        crate::io::write_atomically(
            &out.join("review.json"),
            (serde_json::to_string_pretty(&result)? + "\n").as_bytes(),
        )?;
    }
    Ok(result)
}
