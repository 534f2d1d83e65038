//! `kpa project`: where each sequence of a folder of sequences stands (the window's project
//! list, headless).

use std::fmt::Write as _;
use std::path::PathBuf;

use crate::project::status::{Labels, Progress, SequenceStatus};
use crate::project::{Project, next_unfinished};

/// Arguments of `kpa project`.
#[derive(Debug, Clone, clap::Args)]
pub struct ProjectArgs {
    /// The folder whose subfolders are sequences.
    pub folder: PathBuf,
    /// Where the labels go, as `kpa --export --out` (default `<sequence>/labels`).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// A folder of class schemas beside the built-in ones and the user's; repeatable.
    #[arg(long = "classes", value_name = "DIR")]
    pub class_folders: Vec<PathBuf>,
}

/// Reads every sequence's state.
pub fn run(args: &ProjectArgs) -> anyhow::Result<(Project, Vec<SequenceStatus>)> {
    let library = super::class_library(&args.class_folders)?;
    let project = Project::discover(&args.folder, args.out.clone())?;
    let statuses = project.statuses(&library);
    Ok((project, statuses))
}

/// One line per sequence, then the counts and the next unfinished one.
#[must_use]
pub fn format_text(project: &Project, statuses: &[SequenceStatus]) -> String {
    let mut text = String::new();
    let width = statuses
        .iter()
        .map(|s| name_of(&s.sequence).len())
        .max()
        .unwrap_or(0);
    for status in statuses {
        let _ = writeln!(
            text,
            "{:width$}  {}",
            name_of(&status.sequence),
            status.words()
        );
    }
    let count = |f: &dyn Fn(&SequenceStatus) -> bool| statuses.iter().filter(|s| f(s)).count();
    let _ = writeln!(
        text,
        "{} sequences in {}: {} to annotate, {} complete ({} exported, {} to export), {} skipped, {} unreadable",
        statuses.len(),
        project.root.display(),
        count(&SequenceStatus::unfinished),
        count(&|s| matches!(s.progress, Progress::Complete { .. })),
        count(&|s| matches!(s.progress, Progress::Complete { .. }) && s.labels == Labels::UpToDate),
        count(&SequenceStatus::wants_export),
        count(&|s| matches!(s.progress, Progress::Skipped { .. })),
        count(&|s| matches!(s.progress, Progress::Unreadable(_))),
    );
    if let Some(next) = next_unfinished(statuses, None, true) {
        let _ = writeln!(
            text,
            "next unfinished: {}",
            statuses[next].sequence.display()
        );
    }
    text
}

fn name_of(path: &std::path::Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// `kpa project`: prints where each sequence stands.
pub fn main(args: &ProjectArgs) -> anyhow::Result<std::process::ExitCode> {
    let (project, statuses) = run(args)?;
    print!("{}", format_text(&project, &statuses));
    Ok(std::process::ExitCode::SUCCESS)
}
