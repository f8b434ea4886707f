//! `ctrail-controller`: the reference controller. It owns a compact
//! simulator (the "vehicle", the scene `ctrail run` builds for the same
//! scenario and seed), publishes an observation each policy step on
//! `ctrail/observation`, applies the plans `ctrail serve` publishes on
//! `ctrail/plan` at 10 Hz, logs each plan's age when applied, and writes
//! the episode as JSON. See [`drive`] for the lock-step and real-time
//! modes, [`tick`] for how 10 Hz ticks sit on 15 Hz frames, and
//! [`vehicle`] for the vehicle alone, stepped over standard input and
//! output by a controller in another language.

mod drive;
mod record;
mod tick;
mod tracker;
mod vehicle;

use clap::{Parser, ValueEnum};
use ctrail_core::observation::Scenario;
use ctrail_core::sim::setup::SceneConfig;
use ctrail_ipc::{IpcArgs, Link};
use drive::{DriveConfig, Mode, drive};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// The reference controller: a simulated vehicle driven by ctrail's plans
/// over iceoryx2 shared memory.
#[derive(Parser, Debug)]
#[command(name = "ctrail-controller", version, about)]
struct Args {
    /// Scenario: highway, merge, roundabout or intersection.
    #[arg(long, default_value = "highway", value_parser = parse_scenario)]
    scenario: Scenario,
    /// Seed of the scene (as `ctrail run --seed`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Policy steps at most.
    #[arg(long, default_value_t = 10)]
    steps: u32,
    /// The episode's id, in every observation [default: a fresh random
    /// one per run, so no other run's plan can pass for this one's].
    #[arg(long)]
    episode: Option<u64>,
    /// `lockstep`: wait for each observation's plan (equals `ctrail run
    /// --world-model observation`); `realtime`: paced by the clock.
    #[arg(long, value_enum, default_value_t = ModeArg::Lockstep)]
    mode: ModeArg,
    /// Real-time: wall time of one policy step (simulated 1 s), ms.
    #[arg(long, default_value_t = 1000)]
    period_ms: u64,
    /// Lock-step: longest wait for a plan, ms.
    #[arg(long, default_value_t = 5000)]
    plan_timeout_ms: u64,
    /// Lock-step: longest wait for a planner at the start, ms.
    #[arg(long, default_value_t = 10_000)]
    connect_timeout_ms: u64,
    /// Mark the plan in force stale past this age, ms.
    #[arg(long, default_value_t = 1500)]
    stale_after_ms: u64,
    /// Keep stepping after a crash or the scenario's end (to exercise the
    /// link for as long as `--steps` says).
    #[arg(long)]
    run_past_end: bool,
    /// Where to write the episode's JSON [default:
    /// out/controller-<scenario>-<seed>.json].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run only the vehicle, stepped over standard input and output (JSON
    /// lines: an action code in, the next observation out), for a
    /// controller in another language; no shared memory.
    #[arg(long)]
    vehicle_stdio: bool,
    /// Where the processes meet.
    #[command(flatten)]
    ipc: IpcArgs,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ModeArg {
    Lockstep,
    Realtime,
}

fn parse_scenario(text: &str) -> Result<Scenario, String> {
    Scenario::from_name(text)
        .ok_or_else(|| format!("`{text}`: give highway, merge, roundabout or intersection"))
}

fn say(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{text}");
    let _ = out.flush();
}

fn run(args: &Args) -> Result<(), String> {
    let config = DriveConfig {
        scenario: args.scenario,
        seed: args.seed,
        scene: SceneConfig::SEEN,
        steps: args.steps,
        episode: args.episode.unwrap_or_else(fresh_episode_id),
        mode: match args.mode {
            ModeArg::Lockstep => Mode::Lockstep,
            ModeArg::Realtime => Mode::Realtime,
        },
        period: Duration::from_millis(args.period_ms.max(1)),
        plan_timeout: Duration::from_millis(args.plan_timeout_ms),
        connect_timeout: Duration::from_millis(args.connect_timeout_ms),
        stale_after: Duration::from_millis(args.stale_after_ms),
        run_past_end: args.run_past_end,
    };
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "out/controller-{}-{}.json",
            args.scenario.name(),
            args.seed
        ))
    });
    let link = Link::open(&args.ipc, "ctrail-controller").map_err(|e| e.to_string())?;
    say(&format!(
        "ctrail-controller: {}, seed {}, {} steps, episode {:016x}, {}{}, stale after {} ms, prefix {}",
        args.scenario.name(),
        args.seed,
        args.steps,
        config.episode,
        config.mode.name(),
        match config.mode {
            Mode::Realtime => format!(" (a step every {} ms)", config.period.as_millis()),
            Mode::Lockstep => String::new(),
        },
        args.stale_after_ms,
        args.ipc.ipc_prefix
    ));
    say(&format!(
        "ipc      removed stale resources of {} dead node(s)",
        link.cleaned_at_start()
    ));
    let result = drive(&link, &config, |line| say(&line)).map_err(|e| e.to_string())?;
    let applied: usize = result.steps.iter().map(|s| s.applied.len()).sum();
    let stale = result.steps.iter().filter(|s| s.stale).count();
    let json = serde_json::to_string_pretty(&result).map_err(|e| format!("JSON: {e}"))?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(&out, json).map_err(|e| format!("{}: {e}", out.display()))?;
    say(&format!(
        "done     {} steps ({:?}), {applied} plans applied, {stale} steps with a stale plan; wrote {}",
        result.steps.len(),
        result.ended,
        out.display()
    ));
    Ok(())
}

/// A random episode id: std's per-process random hash keys over the clock
/// and the process id (no two runs share one but by a 2^-64 chance).
fn fresh_episode_id() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    h.write_u128(now);
    h.write_u32(std::process::id());
    h.finish()
}

fn main() -> ExitCode {
    let args = Args::parse();
    let done = if args.vehicle_stdio {
        let stdin = std::io::stdin().lock();
        let stdout = std::io::stdout().lock();
        vehicle::run(args.scenario, &SceneConfig::SEEN, args.seed, stdin, stdout)
            .map_err(|e| e.to_string())
    } else {
        run(&args)
    };
    match done {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
