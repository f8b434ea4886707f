//! `ctrail bridge`: the planner on standard input and output, a JSON
//! request per line in and a JSON response per line out
//! ([`ctrail_host::bridge`]), for a process that cannot speak iceoryx2:
//! `adapters/highway_env/drive.py` drives the real Python highway-env
//! with it. A summary goes to standard error at the end.

use super::CliError;
use super::run::{PlannerArgs, backend, planner_config};
use clap::Args;
use std::io;

/// `ctrail bridge` flags.
#[derive(Args, Debug, Clone)]
pub struct BridgeArgs {
    /// The planner and its LLM.
    #[command(flatten)]
    pub planner: PlannerArgs,
}

/// Runs `ctrail bridge` until standard input ends.
///
/// # Errors
/// When the configuration is wrong, the back-end cannot be set up, or
/// standard input or output fails. A bad request is not an error: it is
/// answered with one.
pub fn run(args: &BridgeArgs) -> Result<(), CliError> {
    args.planner.one_shield()?;
    let file = args.planner.file_config()?;
    let episode = planner_config(&args.planner, &file);
    let mut llm = backend(&args.planner, &file, &episode)?;
    let stats = ctrail_host::bridge::bridge(
        io::stdin().lock(),
        io::stdout().lock(),
        &episode,
        llm.as_dyn(),
    )
    .map_err(|e| CliError(format!("standard input or output: {e}")))?;
    eprintln!(
        "ctrail bridge: {} answered, {} refused, {} episodes",
        stats.answered, stats.refused, stats.episodes
    );
    Ok(())
}
