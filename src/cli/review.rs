//! `kpa review`: compare kpa's labels with reference labels.

use std::path::PathBuf;

use crate::pipeline::PipelineParams;
use crate::review::{Review, review};

/// Arguments of `kpa review`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReviewArgs {
    /// A sequence folder, or an export folder of one (its `summary.json` names the sequence).
    pub target: PathBuf,
    /// Reference labels: any COCO keypoints file (manual labels, or kpa's synthetic truth).
    #[arg(long, value_name = "COCO")]
    pub reference: PathBuf,
    /// Write the tables (`review.md`, `.csv`, `.json`), histograms, tiles of the worst
    /// frames and a self-contained `report.html` into this folder.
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
        crate::review::report::write_report(&result, out)?;
    }
    Ok(result)
}

/// `kpa review`: prints the review's tables (as JSON with `--json`).
pub fn main(args: &ReviewArgs) -> anyhow::Result<std::process::ExitCode> {
    let result = run(args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&result)?);
    } else {
        print!("{}", crate::review::to_markdown(&result));
    }
    Ok(std::process::ExitCode::SUCCESS)
}
