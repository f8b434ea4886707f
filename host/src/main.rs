//! `ctrail`: the command line of ctrail.
//!
//! - `ctrail run`: the closed loop of C-TRAIL on the compact simulator,
//!   offline by default (the synthetic LLM); a per-step table, and a JSON
//!   log and two figures in the output folder.
//! - `ctrail replay`: the closed loop on a highD recording: C-TRAIL drives
//!   logged cars while the others move as logged, scored against the
//!   logged human trajectories.
//! - `ctrail eval`: the evaluation grid of SPEC §9 — the paper's results
//!   and ablation tables and the closed-loop figures — over scenarios,
//!   methods, budgets, advice and seeds, as Markdown, CSV, JSON and
//!   figures; `--shard I/N` and `ctrail eval merge` split it over machines.
//! - `ctrail serve`: the planner as a process, answering a co-located
//!   controller's observations with plans over iceoryx2 shared memory.
//! - `ctrail bridge`: the planner on standard input and output, a JSON
//!   line per observation and per plan (the highway-env driver uses it).
//! - `ctrail sim`: the compact simulator under a fixed policy, with a
//!   per-step table and a figure of the scene.
//! - `ctrail conform`: the conformance fixtures against the core.

mod cli;
mod svg;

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
    /// Run the closed loop (observe, recall, plan, act, update) with an LLM;
    /// with no flags: offline, highway, seed 0, 10 steps.
    Run(cli::run::RunArgs),
    /// Drive logged cars of a highD recording with C-TRAIL while the others
    /// move as logged; score against the human drivers (ADE, FDE, SR).
    Replay(cli::replay::ReplayArgs),
    /// The evaluation grid (SPEC §9): closed-loop crash rate, success and
    /// return and the paper's open-loop ADE, FDE and SR per environment,
    /// method, budget and advice over seeds (Markdown, CSV, JSON, SVG).
    Eval(Box<cli::eval::EvalArgs>),
    /// Serve plans to a co-located controller over iceoryx2 shared memory
    /// (ctrail/observation in, ctrail/plan out) until SIGINT or SIGTERM.
    Serve(cli::serve::ServeArgs),
    /// Answer JSON observations on standard input with JSON plans on
    /// standard output, a line each (for drivers such as the highway-env
    /// bridge, adapters/highway_env).
    Bridge(cli::bridge::BridgeArgs),
    /// Step the compact simulator under a fixed policy and draw the scene.
    Sim(cli::sim::SimArgs),
    /// Run conformance fixtures (files or folders) against the core.
    Conform {
        /// Fixture files or folders (searched recursively for *.json).
        #[arg(required = true)]
        paths: Vec<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => cli::run::run(&args),
        Command::Replay(args) => cli::replay::run(&args),
        Command::Eval(args) => cli::eval::run(&args),
        Command::Serve(args) => cli::serve::run(&args),
        Command::Sim(args) => cli::sim::run(&args),
        Command::Bridge(args) => cli::bridge::run(&args),
        Command::Conform { paths } => {
            let report = ctrail_host::conform::run_paths(&paths);
            println!("{report}");
            return if report.ok() {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            };
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
