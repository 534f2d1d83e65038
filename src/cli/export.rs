//! `kpa --export` / `kpa export`: label whole sequences headlessly.

use std::path::PathBuf;

use crate::export::format::{FormatChoice, Formats};
use crate::export::run::{ExportError, ExportOptions, SequenceSummary, export_sequences};
use crate::refine::RefineMethod;

/// Options of a labelling run (shared by `--export` and `export`).
#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// Output root: each sequence's labels go to DIR/SEQUENCE_FOLDER_NAME
    /// (default: SEQ/labels).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Annotation file (default: SEQ/annotation.json).
    #[arg(long, value_name = "FILE")]
    pub annotation: Option<PathBuf>,
    /// Trajectory to use instead of the discovered one.
    #[arg(long, value_name = "FILE")]
    pub trajectory: Option<PathBuf>,
    /// A folder of class schemas (`*.toml`) beside the built-in ones and the user's
    /// (`~/.config/kpa/classes`); repeat for more. Later ones replace classes of the
    /// same name.
    #[arg(long = "classes", value_name = "DIR")]
    pub class_folders: Vec<PathBuf>,
    /// Drift refinement.
    #[arg(long, value_enum, default_value_t = RefineMethod::Icp)]
    pub refine: RefineMethod,
    /// Label every N-th frame.
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub every: u64,
    /// Comma-separated formats: coco, yolo, hourglass, bop, frames, shape-model, or all.
    #[arg(
        long,
        default_value = "all",
        value_delimiter = ',',
        value_parser = FormatChoice::parse,
        value_name = "LIST"
    )]
    pub formats: Vec<FormatChoice>,
    /// Render ICP's target with one pixel per N×N image pixels: 2 labels a dense mesh
    /// about 1.5× as fast, a little less accurately (docs/export.md).
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=8))]
    pub icp_target_step: u32,
    /// Replace existing output folders.
    #[arg(long)]
    pub force: bool,
    /// Label objects whose keypoint names are not all in their class's schema (or are
    /// placed twice), dropping those keypoints, instead of refusing them.
    #[arg(long)]
    pub allow_unknown_keypoints: bool,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// `--merge` and its splits.
    #[command(flatten)]
    pub merge: MergeArgs,
}

/// Merging an export's sequences into one dataset.
#[derive(Debug, Clone, clap::Args)]
pub struct MergeArgs {
    /// Also merge the sequences' exports into one dataset in `<out>/dataset/`, split
    /// by sequence (see `kpa dataset`; needs --out and the coco format).
    #[arg(long, requires = "out")]
    pub merge: bool,
    /// How `--merge` splits.
    #[command(flatten)]
    pub splits: super::dataset::SplitArgs,
}

/// Arguments of `kpa export`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExportCommand {
    /// Sequence folders.
    #[arg(required = true, value_name = "SEQ")]
    pub sequences: Vec<PathBuf>,
    /// Options.
    #[command(flatten)]
    pub options: ExportArgs,
}

/// `kpa --export` and `kpa export`: runs the export and prints a summary per sequence;
/// fails when a sequence failed.
#[must_use]
pub fn main(sequences: &[PathBuf], args: &ExportArgs) -> std::process::ExitCode {
    if run(sequences, args) {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}

/// Runs the export and prints a summary per sequence; returns whether every sequence
/// succeeded.
#[must_use]
pub fn run(sequences: &[PathBuf], args: &ExportArgs) -> bool {
    let classes = match super::class_library(&args.class_folders) {
        Ok(classes) => classes,
        Err(error) => {
            eprintln!("error: {error:#}");
            return false;
        }
    };
    let options = ExportOptions {
        classes,
        out: args.out.clone(),
        annotation: args.annotation.clone(),
        trajectory: args.trajectory.clone(),
        refine: args.refine,
        every: usize::try_from(args.every).unwrap_or(usize::MAX),
        formats: Formats::of(&args.formats),
        force: args.force,
        allow_unknown_keypoints: args.allow_unknown_keypoints,
        quiet: args.quiet,
        params: crate::pipeline::PipelineParams {
            icp: crate::refine::icp::IcpParams {
                target_pixel_step: args.icp_target_step,
                ..crate::refine::icp::IcpParams::default()
            },
            ..crate::pipeline::PipelineParams::default()
        },
        ..ExportOptions::default()
    };
    if args.merge.merge {
        if !options
            .formats
            .contains(crate::export::format::Format::Coco)
        {
            eprintln!("error: --merge reads each sequence's coco.json: add coco to --formats");
            return false;
        }
        if let Some(clash) = sequences
            .iter()
            .find(|s| s.file_name().is_some_and(|n| n == MERGED_FOLDER))
        {
            eprintln!(
                "error: {}: a sequence folder named {MERGED_FOLDER:?} would be exported where --merge writes the dataset; rename it or export without --merge",
                clash.display()
            );
            return false;
        }
    }
    let results = export_sequences(sequences, &options);
    let mut ok = true;
    let mut merged = Vec::new();
    for (sequence, result) in sequences.iter().zip(results) {
        match result {
            Ok(summary) => {
                merged.extend(summary.output.clone());
                for refused in &summary.refused_objects {
                    eprintln!(
                        "warning: {}: {refused}: object not labelled (rename the keypoints, or pass --allow-unknown-keypoints)",
                        sequence.display()
                    );
                }
                for problem in &summary.input_errors {
                    eprintln!("warning: {}: {problem}", sequence.display());
                }
                for warning in &summary.keypoint_warnings {
                    eprintln!("warning: {}: {warning}", sequence.display());
                }
                if let Some(warning) = &summary.clock_warning {
                    eprintln!("warning: {}: {warning}", sequence.display());
                }
                println!("{}", describe(&summary));
            }
            Err(error) => {
                ok = false;
                // Most errors name the sequence themselves; say it once.
                let words = describe_error(&error);
                let prefix = format!("{}: ", sequence.display());
                if words.starts_with(&prefix) {
                    eprintln!("error: {words}");
                } else {
                    eprintln!("error: {prefix}{words}");
                }
            }
        }
    }
    if args.merge.merge && !merged.is_empty() {
        if merged.len() < sequences.len() {
            eprintln!(
                "warning: the dataset holds {} of the {} sequences (the others failed or were skipped)",
                merged.len(),
                sequences.len()
            );
        }
        let destination = args
            .out
            .as_deref()
            .unwrap_or(std::path::Path::new("."))
            .join(MERGED_FOLDER);
        match crate::dataset::merge_exports(
            &merged,
            &destination,
            &args.merge.splits.options(args.force),
        ) {
            Ok(summary) => println!("{}", summary.line()),
            Err(error) => {
                eprintln!("error: {error}");
                ok = false;
            }
        }
    }
    ok
}

/// The folder of `--out` that `--merge` writes the dataset to.
pub const MERGED_FOLDER: &str = "dataset";

fn describe_error(error: &ExportError) -> String {
    error.to_string()
}

/// The summary of one sequence in words.
#[must_use]
pub fn describe(summary: &SequenceSummary) -> String {
    if let Some(reason) = &summary.skipped_because {
        return format!("{}: skipped: {reason}", summary.sequence.display());
    }
    let skipped = crate::export::summary::skip_list(&summary.skipped);
    let fitness = summary
        .mean_fitness
        .map_or_else(|| "n/a".to_owned(), |f| format!("{f:.2}"));
    format!(
        "{}: labelled {} of {} frames ({:.1} frames/s); skipped: {skipped}; refinement flagged {} object-frames; mean ICP fitness {fitness}; labels in {}",
        summary.sequence.display(),
        summary.labelled,
        summary.frames,
        summary.frames_per_second,
        summary.flagged,
        summary
            .output
            .as_ref()
            .map_or_else(String::new, |p| p.display().to_string())
    )
}
