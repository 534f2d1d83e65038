//! The `kpa` binary.

use clap::Parser as _;
use std::process::ExitCode;

use kpa::cli::{
    Cli, Command, dataset, export, info, pose, project, reconstruct, review, synth, transfer,
};

fn main() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    let Some(command) = cli.command else {
        if cli.export.is_empty() {
            open_window(&cli)?;
            return Ok(ExitCode::SUCCESS);
        }
        return Ok(export::main(&cli.export, &cli.export_options));
    };
    match command {
        Command::Export(args) => Ok(export::main(&args.sequences, &args.options)),
        Command::Info(args) => info::main(&args),
        Command::Review(args) => review::main(&args),
        Command::Pose(args) => pose::main(&args),
        Command::ShapeModel(args) => pose::shape_model_main(&args),
        Command::Reconstruct(args) => reconstruct::main(&args),
        Command::Project(args) => project::main(&args),
        Command::Transfer(args) => transfer::main(&args),
        Command::Dataset(args) => dataset::main(&args),
        Command::Synth(args) => synth::main(&args),
    }
}

#[cfg(feature = "gui")]
fn open_window(cli: &Cli) -> anyhow::Result<()> {
    use kpa::cli::WindowTab;
    use kpa::gui::command::Tab;
    use kpa::gui::screenshot::ScreenshotPlan;
    let screenshot = cli.screenshot.clone().map(|path| {
        let tab = match cli.tab {
            WindowTab::Scene => Tab::Scene,
            WindowTab::Frame => Tab::Frame,
            WindowTab::Review => Tab::Review,
        };
        ScreenshotPlan::new(path, tab)
    });
    kpa::gui::run(
        cli.sequence.as_deref(),
        screenshot,
        &cli.export_options.class_folders,
    )
}

/// Built without the window: say so, and how to label headlessly.
#[cfg(not(feature = "gui"))]
fn open_window(_cli: &Cli) -> anyhow::Result<()> {
    use clap::CommandFactory as _;
    Cli::command().print_help()?;
    anyhow::bail!("this kpa was built without the window (feature `gui`); use `kpa --export SEQ`")
}
