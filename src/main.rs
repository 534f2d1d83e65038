//! The `kpa` binary.

use clap::Parser as _;
use kpa::cli::{Cli, Command, export, info, pose, reconstruct, review, synth};

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let Some(command) = cli.command else {
        if cli.export.is_empty() {
            return open_window(&cli);
        }
        if !export::run(&cli.export, &cli.export_options) {
            std::process::exit(1);
        }
        return Ok(());
    };
    match command {
        Command::Export(args) => {
            if !export::run(&args.sequences, &args.options) {
                std::process::exit(1);
            }
        }
        Command::Info(args) => {
            let report = info::report(&args)?;
            if args.json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", info::format_text(&report));
            }
            if report.has_errors() {
                std::process::exit(1);
            }
        }
        Command::Review(args) => {
            let result = review::run(&args)?;
            if args.json {
                println!("{}", serde_json::to_string_pretty(&result)?);
            } else {
                print!("{}", kpa::review::to_markdown(&result));
            }
        }
        Command::Pose(args) => {
            let poses = pose::run_pose(&args)?;
            if let Some(path) = &args.out {
                pose::write_poses_json(path, &poses, args.force)?;
                eprintln!("{} poses written to {}", poses.len(), path.display());
            } else if args.json {
                println!("{}", serde_json::to_string_pretty(&poses)?);
            } else {
                print!("{}", pose::format_poses(&poses));
            }
        }
        Command::ShapeModel(args) => {
            let model = pose::run_shape_model(&args)?;
            let variance: Vec<String> = model
                .explained_variance
                .iter()
                .map(|v| format!("{:.1}%", 100.0 * v))
                .collect();
            println!(
                "{} keypoints from {} instances, {} modes (explained variance: {})",
                model.mean_shape_m.len(),
                model.instances.len(),
                model.modes.len(),
                if variance.is_empty() {
                    "none".to_owned()
                } else {
                    variance.join(", ")
                }
            );
        }
        Command::Reconstruct(args) => println!("{}", reconstruct::run(&args)?),
        Command::Project(args) => {
            let (project, statuses) = kpa::cli::project::run(&args)?;
            print!("{}", kpa::cli::project::format_text(&project, &statuses));
        }
        Command::Transfer(args) => {
            let outcomes = kpa::cli::transfer::run(&args)?;
            if args.json {
                println!("{}", serde_json::to_string_pretty(&outcomes)?);
            } else {
                for outcome in &outcomes {
                    println!("{}", outcome.line());
                }
                let unsure = outcomes.iter().filter(|o| !o.confident).count();
                if unsure > 0 {
                    println!(
                        "{unsure} of {} need a look: open them in the window",
                        outcomes.len()
                    );
                }
            }
            if outcomes.iter().any(|o| o.error.is_some()) {
                std::process::exit(1);
            }
        }
        Command::Dataset(args) => println!("{}", kpa::cli::dataset::run(&args)?.line()),
        Command::Synth(args) => {
            let facts = synth::run(&args)?;
            println!(
                "wrote {}: {} frames of a {} ({}), drift up to {:.1} mm and {:.2}°, hand in frames {}–{}",
                args.out.display(),
                facts.frames,
                facts.class,
                facts.reconstruction,
                facts.drift_peak_translation_m * 1e3,
                facts.drift_peak_rotation_deg,
                facts.hand_frames[0],
                facts.hand_frames[1]
            );
        }
    }
    Ok(())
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
