//! `ctrail serve`: the planner as a process for a co-located controller,
//! over iceoryx2 shared memory (`ctrail/observation` in, `ctrail/plan`
//! out). One line per event on stdout; SIGINT or SIGTERM end it cleanly
//! (ports, node and services removed), exit code 0.

use super::CliError;
use super::run::{PlannerArgs, backend, openai_config, planner_config};
use clap::Args;
use ctrail_host::episode::{EpisodeConfig, WorldModelSource};
use ctrail_host::llm::LlmBackend;
use ctrail_host::llm::deadline::DeadlineBackend;
use ctrail_host::serve::{ServeConfig, ServeEnd, ServeEvent, serve};
use ctrail_ipc::link::{OBSERVATION_SERVICE, PLAN_SERVICE, Poll};
use ctrail_ipc::{IpcArgs, Link};
use std::io::Write;
use std::time::Duration;

/// The LLM's deadline when `--deadline` is not given: a 1 Hz policy step
/// leaves 200 ms for the search and the way back.
pub const DEFAULT_DEADLINE: Duration = Duration::from_millis(800);

/// `ctrail serve` flags.
#[derive(Args, Debug, Clone)]
pub struct ServeArgs {
    /// The planner and its LLM (the scene comes from the observations).
    #[command(flatten)]
    pub planner: PlannerArgs,
    /// Where the processes meet.
    #[command(flatten)]
    pub ipc: IpcArgs,
    /// How the loop waits between looks for a new observation: `busy`
    /// (spin: microsecond round trips, one core kept busy) or `sleep:MS`
    /// (an answer waits up to MS ms, plus the scheduler's wake-up).
    #[arg(long, default_value_t = Poll::default())]
    pub poll: Poll,
    /// Exit (code 0) after this many seconds without a controller
    /// [default: wait for one forever].
    #[arg(long)]
    pub exit_when_idle: Option<f64>,
}

/// Runs `ctrail serve`.
///
/// # Errors
/// When the configuration is wrong, the LLM back-end cannot start, or
/// iceoryx2 fails.
pub fn run(args: &ServeArgs) -> Result<(), CliError> {
    args.planner.one_shield()?;
    let file = args.planner.file_config()?;
    let episode = EpisodeConfig {
        world_model: WorldModelSource::Observation,
        ..planner_config(&args.planner, &file)
    };
    let deadline = args.planner.deadline.unwrap_or(DEFAULT_DEADLINE);
    let mut planner_args = args.planner.clone();
    planner_args.deadline = Some(deadline);
    let exit_when_idle = match args.exit_when_idle {
        None => None,
        Some(s) if (0.0..1e9).contains(&s) => Some(Duration::from_secs_f64(s)),
        Some(s) => return Err(CliError(format!("--exit-when-idle {s}: give seconds ≥ 0"))),
    };
    let config = ServeConfig {
        episode: episode.clone(),
        poll: args.poll,
        housekeeping: Duration::from_millis(250),
        exit_when_idle,
    };
    if let Some(url) = planner_args.llm.as_deref()
        && url.starts_with("http")
    {
        let c = openai_config(url, &planner_args, &file, &episode);
        say(&format!("LLM      {} at {}", c.model, c.base_url));
    }
    let recipe = {
        let (planner_args, file, episode) = (planner_args.clone(), file.clone(), episode.clone());
        move || {
            backend(&planner_args, &file, &episode)
                .map(super::run::Backend::into_dyn)
                .map_err(|e| e.0)
        }
    };
    let mut llm = DeadlineBackend::spawn(recipe, deadline)?;
    let link = Link::open(&args.ipc, "ctrail-serve").map_err(|e| CliError(e.to_string()))?;
    say(&format!(
        "ctrail serve: seed {}, M = {}, LLM {} (deadline {} ms), prefix {}, poll {}",
        episode.seed,
        episode.samples,
        llm.name(),
        deadline.as_millis(),
        args.ipc.ipc_prefix,
        args.poll,
    ));
    say(&format!(
        "ipc      removed stale resources of {} dead node(s); subscribed to {OBSERVATION_SERVICE}, publishing {PLAN_SERVICE}",
        link.cleaned_at_start()
    ));
    let end = serve(&link, &config, &mut llm, |event| say(&line(&event)))
        .map_err(|e| CliError(e.to_string()))?;
    match end {
        ServeEnd::Signal(stop) => say(&format!("stopped  by {stop}; ports and node removed")),
        ServeEnd::Idle => say("stopped  no controller for the --exit-when-idle time"),
    }
    Ok(())
}

/// One event as a line of output.
fn line(event: &ServeEvent<'_>) -> String {
    match event {
        ServeEvent::Idle => {
            format!("idle     no controller publishes on {OBSERVATION_SERVICE}; waiting")
        }
        ServeEvent::Connected => {
            format!("connected a controller publishes on {OBSERVATION_SERVICE}")
        }
        ServeEvent::RemovedDeadNodes(n) => {
            format!("ipc      removed stale resources of {n} dead node(s)")
        }
        ServeEvent::NewEpisode { episode, sequence } => {
            format!("episode  {episode:016x} starts at observation {sequence}: fresh planner")
        }
        ServeEvent::Planned {
            cycle,
            msg,
            reached,
        } => {
            let plan = &cycle.plan;
            let mut text = format!(
                "plan {:>4}  obs {:>4}  {:<10} C_t {:.3}  degraded {:<15}  LLM {:>6.1} ms  plan {:>5.1} ms  total {:>6.1} ms  to {reached}",
                msg.sequence,
                msg.observation,
                plan.action.name(),
                plan.c_t,
                plan.degraded.map_or("-", |d| d.name()),
                cycle.latency.llm_ms,
                cycle.latency.plan_ms,
                msg.planning_time().as_secs_f64() * 1e3,
            );
            if cycle.deadline_missed {
                text.push_str("  (the LLM missed its deadline: planned without it)");
            }
            text
        }
        ServeEvent::Resent(msg) => format!(
            "resent   plan {} for observation {} (asked again)",
            msg.sequence, msg.observation
        ),
        ServeEvent::Refused {
            msg,
            refusal,
            detail,
        } => format!(
            "refused  obs {:>4}  {} ({}, reason {} field {} index {}): {detail}",
            msg.observation,
            refusal,
            refusal.reason.name(),
            msg.reason,
            msg.field,
            msg.index,
        ),
    }
}

/// Prints a line and flushes it at once, so a reader of a pipe sees it.
fn say(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{text}");
    let _ = out.flush();
}
