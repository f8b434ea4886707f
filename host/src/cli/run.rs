//! `ctrail run`: the closed loop of C-TRAIL on the compact simulator with
//! an LLM (the offline synthetic one by default), a per-step table on
//! stdout, progress on stderr, and `run.json`, `trajectory.svg` and
//! `trust.svg` in the output folder.

use super::config::{self, FileConfig, ScenePreset};
use super::figures::{self, Snapshot};
use super::{
    CliError, ProfileArg, ScenarioArg, ShieldArg, WorldModelArg, io_error, median, with_aggressive,
};
use clap::Args;
use ctrail_core::config::Profile;
use ctrail_core::observation::Scenario;
use ctrail_core::planner::Ablation;
use ctrail_core::sim::setup::SceneConfig;
use ctrail_core::sim::{RoadNetwork, World};
use ctrail_host::episode::{EpisodeConfig, EpisodeLog, StepRecord, run_episode, spawn_world};
use ctrail_host::llm::LlmBackend;
use ctrail_host::llm::cache::CachedBackend;
use ctrail_host::llm::constrain::ConstrainMode;
use ctrail_host::llm::hints::LimitHints;
use ctrail_host::llm::openai::{OpenAiBackend, OpenAiConfig};
use ctrail_host::synthetic::SyntheticLlm;
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// `ctrail run` flags. Flags left out take the `--config` file's value,
/// else the default shown.
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    /// Scenario [default: highway].
    #[arg(long, value_enum)]
    pub scenario: Option<ScenarioArg>,
    /// Policy steps at most (1 s each) [default: 10].
    #[arg(long)]
    pub steps: Option<u32>,
    /// Output folder [default: out/run-<scenario>-<seed>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// What the search simulates [default: simulator].
    #[arg(long, value_enum)]
    pub world_model: Option<WorldModelArg>,
    /// Make this share of the NPCs aggressive, in [0, 1] (the paper's
    /// robustness test: 0.3; README, "Aggressive NPCs") [default: none].
    #[arg(long, value_name = "SHARE")]
    pub aggressive: Option<f32>,
    /// The planner and its LLM.
    #[command(flatten)]
    pub planner: PlannerArgs,
}

/// The planner's flags, shared by `ctrail run` and `ctrail serve`.
#[derive(Args, Debug, Clone)]
pub struct PlannerArgs {
    /// Seed of the scene, the planner and the synthetic LLM [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// `synthetic` (offline, built in) or the base URL of an
    /// OpenAI-compatible API, e.g. http://127.0.0.1:8765/v1 (API key from
    /// CTRAIL_API_KEY) [default: synthetic].
    #[arg(long)]
    pub llm: Option<String>,
    /// Model name sent to an HTTP LLM [default: smollm2-135m-instruct].
    #[arg(long)]
    pub model: Option<String>,
    /// Answers M sampled per step [default: 5].
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=64))]
    pub samples: Option<u16>,
    /// Rule set of SPEC §7–§8: `ctrail`, or `paper` (the paper to the
    /// letter); a `--config` file's keys then apply over its defaults
    /// [default: the file's `profile`, else ctrail].
    #[arg(long, value_enum)]
    pub profile: Option<ProfileArg>,
    /// TOML file of hyper-parameters (see docs/ctrail.example.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Keep LLM replies in this folder and replay them on later runs.
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Longest wait for one step's answers, seconds [default: for `run`
    /// with an HTTP LLM, sized from the prompt's length, M and the longest
    /// reply (docs/llm.md); 0.8 for `serve`].
    #[arg(long, value_parser = parse_seconds)]
    pub deadline: Option<Duration>,
    /// Longest one HTTP request to the LLM may take, seconds [default: the
    /// step's deadline].
    #[arg(long, value_parser = parse_seconds)]
    pub request_timeout: Option<Duration>,
    /// Constrained decoding for an HTTP LLM: `auto` probes the server once
    /// and sends a GBNF grammar or a JSON schema if it takes one, else none
    /// [default: auto].
    #[arg(long, value_enum)]
    pub constrain: Option<ConstrainMode>,
    /// Most tokens per reply [default: 256; under a constraint, the
    /// longest reply it allows].
    #[arg(long)]
    pub max_tokens: Option<u32>,
    /// LLM sampling temperature [default: 0.7].
    #[arg(long)]
    pub temperature: Option<f32>,
    /// The RSS safety shield at the root of every search (SPEC §11):
    /// profile, on, off, or (`ctrail eval` only) both [default: profile,
    /// i.e. the file's `[shield] enabled`, else on under profile ctrail and
    /// off under paper].
    #[arg(long, value_enum)]
    pub shield: Option<ShieldArg>,
    /// Ablation: trust fixed at 1 (also `without_trust` in the file).
    #[arg(long)]
    pub without_trust: bool,
    /// Ablation: UCB1 instead of the Dirichlet prior, i.e. plain MCTS
    /// (also `without_dirichlet` in the file).
    #[arg(long)]
    pub without_dirichlet: bool,
    /// Ablation: fresh trust only, no EMA (also `without_adaptive_update`
    /// in the file).
    #[arg(long)]
    pub without_adaptive_update: bool,
}

impl PlannerArgs {
    /// The `--config` file over the `--profile`'s defaults, or those
    /// defaults alone when no file is given.
    ///
    /// # Errors
    /// When the file cannot be read or holds unknown or invalid keys.
    pub fn file_config(&self) -> Result<FileConfig, CliError> {
        let profile = self.profile.map(Profile::from);
        match &self.config {
            Some(path) => config::load(path, profile),
            None => Ok(FileConfig::for_profile(profile.unwrap_or_default())),
        }
    }

    /// Refuses `--shield both`, which only `ctrail eval` (a grid) can run.
    ///
    /// # Errors
    /// When `--shield both` was given.
    pub fn one_shield(&self) -> Result<(), CliError> {
        if self.shield == Some(ShieldArg::Both) {
            return Err(CliError(
                "--shield both is an axis of ctrail eval's grid; here take on, off or profile"
                    .to_owned(),
            ));
        }
        Ok(())
    }
}

fn parse_seconds(text: &str) -> Result<Duration, String> {
    let secs: f64 = text
        .parse()
        .map_err(|_| format!("`{text}` is not a number of seconds"))?;
    if secs.is_finite() && secs > 0.0 && secs < 1e6 {
        Ok(Duration::from_secs_f64(secs))
    } else {
        Err(format!("`{text}`: the deadline must be more than 0 s"))
    }
}

/// The episode the flags and the file describe.
///
/// # Errors
/// When the aggressive share is not in `[0, 1]`.
pub fn episode_config(args: &RunArgs, file: &FileConfig) -> Result<EpisodeConfig, CliError> {
    args.planner.one_shield()?;
    let e = &file.episode;
    let defaults = EpisodeConfig::default();
    let mut scene = match e.scene {
        Some(ScenePreset::Unseen) => SceneConfig::UNSEEN,
        Some(ScenePreset::Seen) | None => SceneConfig::SEEN,
    };
    scene.lanes = e.lanes.unwrap_or(scene.lanes);
    scene.vehicles = e.vehicles.unwrap_or(scene.vehicles);
    scene.density = e.density.unwrap_or(scene.density);
    let scene = with_aggressive(scene, args.aggressive.or(e.aggressive))?;
    Ok(EpisodeConfig {
        scenario: args
            .scenario
            .or(e.scenario)
            .map_or(defaults.scenario, Scenario::from),
        steps: args.steps.or(e.steps).unwrap_or(defaults.steps),
        scene,
        world_model: args
            .world_model
            .or(e.world_model)
            .map_or(defaults.world_model, Into::into),
        ..planner_config(&args.planner, file)
    })
}

/// What the planner flags and the file say of the planner (seed, `M`,
/// sampling, the core's configuration, ablations); the scene and the
/// episode's length keep their defaults.
#[must_use]
pub fn planner_config(args: &PlannerArgs, file: &FileConfig) -> EpisodeConfig {
    let e = &file.episode;
    let defaults = EpisodeConfig::default();
    let samples = args.samples.unwrap_or(file.core.samples).max(1);
    let mut core = file.core;
    core.samples = samples;
    if let Some(on) = args.shield.and_then(ShieldArg::fixed) {
        core.shield.enabled = on;
    }
    EpisodeConfig {
        seed: args.seed.or(e.seed).unwrap_or(defaults.seed),
        samples: usize::from(samples),
        temperature: args
            .temperature
            .or(e.temperature)
            .unwrap_or(defaults.temperature),
        max_tokens: args
            .max_tokens
            .or(e.max_tokens)
            .unwrap_or(defaults.max_tokens),
        core,
        ablation: Ablation {
            without_trust: args.without_trust || e.without_trust,
            without_dirichlet: args.without_dirichlet || e.without_dirichlet,
            without_adaptive_update: args.without_adaptive_update || e.without_adaptive_update,
        },
        ..defaults
    }
}

/// The HTTP back-end's settings: the file's `[openai]` table under the flags.
#[must_use]
pub fn openai_config(
    url: &str,
    args: &PlannerArgs,
    file: &FileConfig,
    episode: &EpisodeConfig,
) -> OpenAiConfig {
    let mut c = file.openai.clone();
    c.base_url = url.trim_end_matches('/').to_owned();
    if let Some(model) = &args.model {
        c.model = model.clone();
    }
    c.max_tokens = episode.max_tokens;
    c.temperature = episode.temperature;
    if let Some(deadline) = args.deadline {
        c.cycle_deadline = Some(deadline);
    }
    if let Some(timeout) = args.request_timeout {
        c.request_timeout = Some(timeout);
    }
    if let Some(mode) = args.constrain {
        c.constrain = mode;
    }
    c
}

/// The back-end `--llm` names, with the response cache around it when
/// `--cache` is given.
pub enum Backend {
    Plain(Box<dyn LlmBackend>),
    Cached(CachedBackend<Box<dyn LlmBackend>>),
}

impl Backend {
    /// The back-end to query.
    pub fn as_dyn(&mut self) -> &mut dyn LlmBackend {
        match self {
            Backend::Plain(b) => b.as_mut(),
            Backend::Cached(b) => b,
        }
    }

    /// The back-end as a trait object, for a thread of its own.
    #[must_use]
    pub fn into_dyn(self) -> Box<dyn LlmBackend> {
        match self {
            Backend::Plain(b) => b,
            Backend::Cached(b) => Box::new(b),
        }
    }
}

/// The back-end `--llm` (or the file) names for `episode`.
///
/// # Errors
/// An `--llm` that is neither `synthetic` nor an http(s) URL, an HTTP
/// back-end that cannot be set up, or a cache folder that cannot be used.
pub fn backend(
    args: &PlannerArgs,
    file: &FileConfig,
    episode: &EpisodeConfig,
) -> Result<Backend, CliError> {
    let llm = args
        .llm
        .as_deref()
        .or(file.episode.llm.as_deref())
        .unwrap_or("synthetic");
    let inner: Box<dyn LlmBackend> = if llm.eq_ignore_ascii_case("synthetic") {
        let mut c = file.synthetic;
        if !file.synthetic_seed {
            c.seed = episode.seed;
        }
        Box::new(SyntheticLlm::new(c))
    } else if llm.starts_with("http://") || llm.starts_with("https://") {
        let mut http = OpenAiBackend::new(openai_config(llm, args, file, episode))?;
        // `auto` asks the server now, so the table's header, the cache's
        // keys and the log name the constraint from the first step on.
        if let (_, Some(notice)) = http.resolve_constraint() {
            eprintln!("ctrail: {notice}");
        }
        Box::new(http)
    } else {
        return Err(CliError(format!(
            "--llm `{llm}`: give `synthetic` or the base URL of an OpenAI-compatible API \
             (http://HOST:PORT/v1)"
        )));
    };
    Ok(match &args.cache {
        None => Backend::Plain(inner),
        Some(dir) => {
            Backend::Cached(CachedBackend::new(inner, dir).map_err(|e| io_error(dir, &e))?)
        }
    })
}

/// The table's header.
pub const HEADER: &str = "step  action        C_t  c_llm  c_kin    RPA  reward  degraded          LLM ms  faults  vetoed";

/// One row of the table.
#[must_use]
pub fn row(s: &StepRecord) -> String {
    let t = &s.cycle.trust;
    let rpa = format!("{}/{}", t.rpa.0, t.rpa.1);
    let degraded = s.cycle.plan.degraded.map_or("-", |d| d.name());
    let mut faults: BTreeMap<&str, usize> = BTreeMap::new();
    for f in &s.cycle.faults {
        *faults.entry(f.name()).or_default() += 1;
    }
    let faults: Vec<String> = faults.iter().map(|(k, n)| format!("{n} {k}")).collect();
    let mut line = format!(
        "{:>4}  {:<11} {:>5.3}  {:>5.3}  {:>5.3}  {:>5}  {:>6.3}  {:<16} {:>7.1}  {}",
        s.step,
        s.cycle.plan.action.name(),
        t.c_t,
        t.c_llm,
        t.c_kin,
        rpa,
        s.reward,
        degraded,
        s.cycle.latency.llm_ms,
        if faults.is_empty() {
            "-".to_owned()
        } else {
            faults.join(", ")
        },
    );
    line.push_str("  ");
    line.push_str(&vetoed(s));
    if s.crashed {
        line.push_str("  CRASH");
    }
    line
}

/// The actions the shield vetoed this step, each with the vehicle that
/// caused it (`FASTER:12,IDLE:12`), `-` for none, `off` with the shield off.
fn vetoed(s: &StepRecord) -> String {
    match &s.cycle.plan.shield {
        None => "off".to_owned(),
        Some(r) if r.vetoes.is_empty() => "-".to_owned(),
        Some(r) => r
            .vetoes
            .iter()
            .map(|v| format!("{}:{}", v.action.name(), v.vehicle))
            .collect::<Vec<_>>()
            .join(","),
    }
}

/// The lines after the table: ADE, FDE, SR, success, latency medians.
#[must_use]
pub fn summary(log: &EpisodeLog) -> Vec<String> {
    let mut lines = log.score.lines().to_vec();
    let mut ending = Vec::new();
    if let Some(s) = log.steps.iter().find(|s| s.crashed) {
        ending.push(format!("ego crashed at step {}", s.step));
    }
    if log.off_road {
        ending.push("ego left the road".to_owned());
    }
    if ending.is_empty() {
        ending.push("no crash, on the road".to_owned());
    }
    lines.push(format!(
        "ended    {} after {} of {} steps",
        ending.join(", "),
        log.steps.len(),
        log.config.steps
    ));
    let mut reasons: BTreeMap<&str, usize> = BTreeMap::new();
    for d in log.steps.iter().filter_map(|s| s.cycle.plan.degraded) {
        *reasons.entry(d.name()).or_default() += 1;
    }
    let reasons: Vec<String> = reasons.iter().map(|(k, n)| format!("{n} {k}")).collect();
    lines.push(format!(
        "degraded {} of {} steps{}",
        log.degraded_steps(),
        log.steps.len(),
        if reasons.is_empty() {
            String::new()
        } else {
            format!(" ({})", reasons.join(", "))
        }
    ));
    lines.push(shield_summary(log));
    let m = |f: fn(&StepRecord) -> f64| median(log.steps.iter().map(f));
    lines.push(format!(
        "latency  medians per step: LLM {:.1} ms, recall {:.2} ms, plan {:.1} ms, update {:.2} ms",
        m(|s| s.cycle.latency.llm_ms),
        m(|s| s.cycle.latency.recall_ms),
        m(|s| s.cycle.latency.plan_ms),
        m(|s| s.cycle.latency.update_ms),
    ));
    lines
}

/// The shield's line of the summary: vetoes and cycles with one, and who
/// caused a crash (issue 12's at-fault measure).
fn shield_summary(log: &EpisodeLog) -> String {
    let fault = match log.fault {
        Some(f) if f.ego_at_fault => ", the crash the ego's fault".to_owned(),
        Some(f) => format!(
            ", the crash another's fault (vehicle {})",
            f.partner.map_or("-".to_owned(), |id| id.to_string())
        ),
        None => String::new(),
    };
    if !log.config.core.shield.enabled {
        return format!("shield   off{fault}");
    }
    format!(
        "shield   {} vetoes in {} of {} steps ({} with every action vetoed){fault}",
        log.vetoes(),
        log.veto_cycles(),
        log.steps.len(),
        log.all_vetoed_cycles()
    )
}

/// Re-steps the episode's scene with the logged actions, for the figure:
/// every vehicle's pose before the first step and after each.
///
/// # Errors
/// When the scene cannot be rebuilt or stepped.
pub fn replay(log: &EpisodeLog) -> Result<(RoadNetwork, Vec<Snapshot>), CliError> {
    let c = &log.config;
    let mut world: World = spawn_world(c)?;
    let road = world.road().clone();
    let ego = log.initial.ego.id;
    let mut snapshots = vec![Snapshot::of(&world, ego, 0)];
    for s in &log.steps {
        world.step(s.cycle.plan.action)?;
        snapshots.push(Snapshot::of(&world, ego, s.step + 1));
    }
    Ok((road, snapshots))
}

/// Runs `ctrail run`.
///
/// # Errors
/// When the configuration is wrong, the back-end cannot be set up, the
/// episode cannot run, or the output cannot be written. A failing LLM is
/// not an error: its steps run degraded.
pub fn run(args: &RunArgs) -> Result<(), CliError> {
    let file = args.planner.file_config()?;
    let episode = episode_config(args, &file)?;
    let mut backend = backend(&args.planner, &file, &episode)?;
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "out/run-{}-{}",
            episode.scenario.name(),
            episode.seed
        ))
    });
    fs::create_dir_all(&out).map_err(|e| io_error(&out, &e))?;

    println!(
        "ctrail run: {}, seed {}, {} steps, M = {}, LLM {}, world model {:?}, shield {}",
        episode.scenario.name(),
        episode.seed,
        episode.steps,
        episode.samples,
        backend.as_dyn().name(),
        episode.world_model,
        if episode.core.shield.enabled {
            "on"
        } else {
            "off"
        }
    );
    println!("{HEADER}");
    let bar = ProgressBar::new(u64::from(episode.steps));
    bar.set_style(
        ProgressStyle::with_template("{spinner} step {pos}/{len} {bar:32} {elapsed} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message("waiting for the LLM");
    let mut llm = LimitHints::new(backend.as_dyn(), |hint| {
        bar.suspend(|| eprintln!("ctrail: {hint}"));
    });
    let log = run_episode(&episode, &mut llm, |record| {
        bar.suspend(|| println!("{}", row(record)));
        bar.inc(1);
    });
    drop(llm);
    bar.finish_and_clear();
    let log = log?;
    for line in summary(&log) {
        println!("{line}");
    }
    if let Backend::Cached(c) = &backend {
        let s = c.stats();
        println!(
            "cache    {}: {} hits, {} misses",
            c.dir().display(),
            s.hits,
            s.misses
        );
    }
    write_outputs(&out, &log)?;
    println!(
        "wrote    {}/{{run.json, trajectory.svg, trust.svg}}",
        out.display()
    );
    Ok(())
}

fn write_outputs(out: &Path, log: &EpisodeLog) -> Result<(), CliError> {
    let write = |name: &str, text: &str| -> Result<(), CliError> {
        let path = out.join(name);
        fs::write(&path, text).map_err(|e| io_error(&path, &e))
    };
    let json = serde_json::to_string_pretty(log).map_err(|e| CliError(format!("run.json: {e}")))?;
    write("run.json", &json)?;
    let (road, snapshots) = replay(log)?;
    if let (Some(last), Some(s)) = (log.steps.last(), snapshots.last().and_then(Snapshot::ego)) {
        let d = f64::from(last.ego[0]) - s.x;
        let e = f64::from(last.ego[1]) - s.y;
        if d.hypot(e) > 1e-3 {
            eprintln!(
                "warning: the figure's replay ended {:.3} m from the logged ego; others' paths may be off",
                d.hypot(e)
            );
        }
    }
    write(
        "trajectory.svg",
        &figures::trajectory(log, &road, &snapshots),
    )?;
    write("trust.svg", &figures::trust(log))?;
    Ok(())
}
