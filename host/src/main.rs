//! `ctrail`: the command line of ctrail.

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Trust-aware trajectory planning with LLM commonsense (C-TRAIL).
#[derive(Parser)]
#[command(name = "ctrail", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run conformance fixtures (files or folders) against the core.
    Conform {
        /// Fixture files or folders (searched recursively for *.json).
        #[arg(required = true)]
        paths: Vec<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Conform { paths } => {
            let report = ctrail_host::conform::run_paths(&paths);
            println!("{report}");
            if report.ok() {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
