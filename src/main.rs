//! The `kpa` binary.

use clap::Parser as _;
use kpa::cli::{Cli, Command, info};

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Info(args) => {
            let report = info::report(&args)?;
            if args.json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", info::format_text(&report));
            }
        }
    }
    Ok(())
}
