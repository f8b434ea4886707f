//! `ctrail eval`: the evaluation grid of SPEC §9 ([`ctrail_host::eval`])
//! with a progress bar while it runs, then the paper-shaped table on
//! stdout and `eval.md`, `eval.csv`, `eval.json` and the figures in the
//! output folder ([`super::eval_report`]). `--shard I/N` runs one of `N`
//! parts and writes its `eval.json`; `ctrail eval merge DIR...` writes what
//! one run would have.

use super::eval_report;
use super::replay::{DatasetArg, sample_folder};
use super::run::{Backend, PlannerArgs, backend, planner_config};
use super::{CliError, ScenarioArg, ShieldArg, WorldModelArg, config, repository_file};
use clap::{Args, Subcommand, ValueEnum};
use ctrail_core::config::Profile;
use ctrail_core::observation::Scenario;
use ctrail_host::dataset::{self, DatasetKind, LoadPolicy, Recording};
use ctrail_host::episode::{EpisodeConfig, WorldModelSource};
use ctrail_host::eval::{
    Advice, AdvisorKind, Environment, Evaluation, Grid, HighdSource, HighwayEnvRunner, Method,
    Profiles, Setting, Shard, ShieldSetting, episodes_per_unit, evaluate, merge,
};
use ctrail_host::llm::LlmBackend;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::time::Instant;

/// A traffic setting as the command line names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SettingArg {
    /// 4 lanes, density 2.
    Seen,
    /// 5 lanes, density 3.
    Unseen,
}

/// A method as the command line names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// Constant velocity: IDLE every step.
    ConstantVelocity,
    /// IDM with MOBIL driving the ego (highD replay only).
    Idm,
    /// Plain UCB1 MCTS, no LLM.
    Ucb1,
    /// C-TRAIL, profile ctrail.
    Ctrail,
    /// C-TRAIL, profile paper.
    Paper,
    /// Trust fixed at 1.
    WithoutTrust,
    /// UCB1 instead of the Dirichlet prior, the LLM still asked.
    WithoutDirichlet,
    /// Fresh trust only.
    WithoutAdaptiveUpdate,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::ConstantVelocity => Method::ConstantVelocity,
            MethodArg::Idm => Method::Idm,
            MethodArg::Ucb1 => Method::Ucb1,
            MethodArg::Ctrail => Method::CTrail,
            MethodArg::Paper => Method::Paper,
            MethodArg::WithoutTrust => Method::WithoutTrust,
            MethodArg::WithoutDirichlet => Method::WithoutDirichlet,
            MethodArg::WithoutAdaptiveUpdate => Method::WithoutAdaptiveUpdate,
        }
    }
}

/// The LLM's answers as the command line names them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum AdviceArg {
    /// Correct relations and the advisor's action.
    Truthful,
    /// Truthful, 40 % of relations wrong from step 4.
    Injected,
    /// No answer parses.
    Garbage,
    /// The --llm back-end as configured (synthetic: its default error rates).
    Llm,
}

impl From<AdviceArg> for Advice {
    fn from(a: AdviceArg) -> Self {
        match a {
            AdviceArg::Truthful => Advice::Truthful,
            AdviceArg::Injected => Advice::Injected,
            AdviceArg::Garbage => Advice::Garbage,
            AdviceArg::Llm => Advice::Llm,
        }
    }
}

/// The synthetic LLM's advisor as the command line names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum AdvisorArg {
    /// highway-env's human-like driver with a lookahead.
    Human,
    /// A UCB1 search over the observed scene (about 40 ms a cycle).
    Expert,
}

/// A named grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum GridArg {
    /// A couple of minutes here: four scenarios and highD, every method,
    /// K = 50, truthful advice, 3 seeds × 2 episodes.
    Default,
    /// docs/eval.md's tables: four scenarios and highD, every method, K in
    /// {10, 25, 50, 100}, truthful, injected and garbage advice, both
    /// advisors, 10 seeds × 10 episodes.
    Full,
    /// Issue 11's goals G1–G4: highway (seen), UCB1, C-TRAIL in both
    /// profiles and without trust, K in {10, 25, 50}, the three advice
    /// kinds, both advisors, 10 seeds × 10 episodes.
    Goals,
}

/// `ctrail eval` flags. Axis flags take comma-separated lists; the first
/// value of each is the headline slice of the paper-shaped table.
#[derive(Args, Debug, Clone)]
#[command(args_conflicts_with_subcommands = true)]
pub struct EvalArgs {
    /// Merge shards instead of running a grid.
    #[command(subcommand)]
    pub command: Option<EvalCommand>,
    /// A named grid; the flags below change its axes [default: default].
    #[arg(long, value_enum)]
    pub grid: Option<GridArg>,
    /// Scenarios of the compact simulator.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub scenarios: Vec<ScenarioArg>,
    /// Traffic settings (only the highway has an unseen one).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub settings: Vec<SettingArg>,
    /// Methods.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub methods: Vec<MethodArg>,
    /// Simulations per cycle K, e.g. 10,25,50.
    #[arg(long, value_delimiter = ',', value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub budgets: Vec<u32>,
    /// The LLM's answers, e.g. truthful,injected,garbage.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub advice: Vec<AdviceArg>,
    /// Who picks the synthetic LLM's advised action: human, expert or both
    /// (human,expert).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub advisor: Vec<AdvisorArg>,
    /// What the search simulates: observation (a world rebuilt from what
    /// the car sees) or simulator (an exact copy: the oracle setting).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub world_model: Vec<WorldModelArg>,
    /// Shares of aggressive NPCs (the paper's robustness test: 0.3), e.g.
    /// 0,0.3; 0 is highway-env's own traffic.
    #[arg(long, value_name = "SHARE", value_delimiter = ',')]
    pub aggressive: Vec<f32>,
    /// The first seed; seeds run from it.
    #[arg(long)]
    pub first_seed: Option<u32>,
    /// Seeds per cell.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub seeds: Option<u32>,
    /// Episodes per seed and cell.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub episodes: Option<u32>,
    /// Cap every episode at this many policy steps [default: highway-env's
    /// lengths; highD segments 10].
    #[arg(long)]
    pub steps: Option<u32>,
    /// Run the I-th of N disjoint parts of the grid (0 <= I < N) and write
    /// only its eval.json; `ctrail eval merge` combines the parts.
    #[arg(long, value_name = "I/N", value_parser = Shard::parse)]
    pub shard: Option<Shard>,
    /// Folder of a highD recording to replay [default: the sample
    /// recording, fixtures/datasets/highd].
    #[arg(long)]
    pub highd: Option<PathBuf>,
    /// The highD recording's id.
    #[arg(long, default_value_t = 1)]
    pub highd_recording: u32,
    /// Leave highD replay out.
    #[arg(long, conflicts_with = "highd")]
    pub no_highd: bool,
    /// Also run the scenarios in the real Python highway-env, through
    /// adapters/highway_env/drive.py (needs `pip install highway-env==1.12.2`).
    #[arg(long)]
    pub highway_env: bool,
    /// The Python interpreter for --highway-env.
    #[arg(long, default_value = "python3")]
    pub python: PathBuf,
    /// Worker threads [default: the machine's cores].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output folder [default: out/eval].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The planner and its LLM.
    #[command(flatten)]
    pub planner: PlannerArgs,
}

/// `ctrail eval`'s subcommands.
#[derive(Subcommand, Debug, Clone)]
pub enum EvalCommand {
    /// Combine the eval.json of shards (--shard I/N runs) into the files one
    /// run of the whole grid writes, bit for bit.
    Merge {
        /// The shards' output folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder [default: out/eval].
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// The named grid's axes before the flags.
fn preset(name: GridArg) -> Grid {
    let all_seen: Vec<Environment> = Scenario::ALL
        .into_iter()
        .map(|s| Environment::Simulated(s, Setting::Seen))
        .collect();
    let defaults = Grid::default();
    match name {
        GridArg::Default => defaults,
        GridArg::Full => Grid {
            environments: all_seen
                .into_iter()
                .chain(std::iter::once(Environment::HighD))
                .collect(),
            budgets: vec![50, 10, 25, 100],
            advice: vec![Advice::Truthful, Advice::Injected, Advice::Garbage],
            advisors: vec![AdvisorKind::Human, AdvisorKind::Expert],
            seeds: 10,
            episodes: 10,
            ..defaults
        },
        GridArg::Goals => ctrail_host::eval::goals::grid(defaults),
    }
}

/// The grid the flags describe (the recording is loaded by the caller).
fn grid_of(args: &EvalArgs) -> Result<Grid, CliError> {
    let file = args.planner.file_config()?;
    let mut grid = preset(args.grid.unwrap_or(GridArg::Default));
    let base: EpisodeConfig = planner_config(&args.planner, &file);
    // Each profile's defaults with the file's keys laid over them.
    let core_of = |profile: Profile| -> Result<ctrail_core::Config, CliError> {
        let file = match &args.planner.config {
            Some(path) => config::load(path, Some(profile))?,
            None => config::FileConfig::for_profile(profile),
        };
        Ok(planner_config(&args.planner, &file).core)
    };
    grid.profiles = Profiles {
        ctrail: core_of(Profile::Ctrail)?,
        paper: core_of(Profile::Paper)?,
        ablations: base.core.profile,
    };
    grid.base = base;
    if let Some(steps) = args.steps.or(file.episode.steps) {
        grid.steps = Some(steps);
    }
    if !args.scenarios.is_empty() || !args.settings.is_empty() {
        let scenarios: Vec<Scenario> = if args.scenarios.is_empty() {
            Scenario::ALL.to_vec()
        } else {
            args.scenarios.iter().map(|&s| s.into()).collect()
        };
        let settings: Vec<Setting> = if args.settings.is_empty() {
            vec![Setting::Seen]
        } else {
            args.settings
                .iter()
                .map(|s| match s {
                    SettingArg::Seen => Setting::Seen,
                    SettingArg::Unseen => Setting::Unseen,
                })
                .collect()
        };
        let had_highd = grid.environments.contains(&Environment::HighD);
        grid.environments = settings
            .iter()
            .flat_map(|&setting| {
                scenarios
                    .iter()
                    .filter(move |&&s| setting.applies_to(s))
                    .map(move |&s| Environment::Simulated(s, setting))
            })
            .collect();
        if had_highd {
            grid.environments.push(Environment::HighD);
        }
    }
    if args.highway_env {
        let simulated: Vec<Environment> = grid
            .environments
            .iter()
            .filter_map(|e| match *e {
                Environment::Simulated(s, setting) => Some(Environment::HighwayEnv(s, setting)),
                _ => None,
            })
            .collect();
        let at = grid
            .environments
            .iter()
            .position(|e| *e == Environment::HighD)
            .unwrap_or(grid.environments.len());
        grid.environments.splice(at..at, simulated);
    }
    if args.no_highd {
        grid.environments.retain(|e| *e != Environment::HighD);
    }
    if args.highd.is_some() && !grid.environments.contains(&Environment::HighD) {
        grid.environments.push(Environment::HighD);
    }
    grid.highd = grid
        .environments
        .contains(&Environment::HighD)
        .then(|| HighdSource {
            dir: args.highd.clone(),
            recording: args.highd_recording,
        });
    if !args.methods.is_empty() {
        grid.methods = args.methods.iter().map(|&m| m.into()).collect();
    }
    if !args.budgets.is_empty() {
        grid.budgets.clone_from(&args.budgets);
    }
    if !args.advice.is_empty() {
        grid.advice = args.advice.iter().map(|&a| a.into()).collect();
    }
    if !args.advisor.is_empty() {
        grid.advisors = args
            .advisor
            .iter()
            .map(|a| match a {
                AdvisorArg::Human => AdvisorKind::Human,
                AdvisorArg::Expert => AdvisorKind::Expert,
            })
            .collect();
    }
    if !args.world_model.is_empty() {
        grid.world_models = args
            .world_model
            .iter()
            .map(|&w| WorldModelSource::from(w))
            .collect();
    }
    // The planner flags' --shield is the grid's shield axis here.
    if let Some(shield) = args.planner.shield {
        grid.shields = match shield {
            ShieldArg::Profile => vec![ShieldSetting::Profile],
            ShieldArg::On => vec![ShieldSetting::On],
            ShieldArg::Off => vec![ShieldSetting::Off],
            ShieldArg::Both => vec![ShieldSetting::On, ShieldSetting::Off],
        };
    }
    if !args.aggressive.is_empty() {
        grid.aggressive = args
            .aggressive
            .iter()
            .map(|&share| match share {
                s if !(0.0..=1.0).contains(&s) => Err(CliError(format!(
                    "the aggressive share must lie in [0, 1], not {s}"
                ))),
                0.0 => Ok(None),
                s => Ok(Some(s)),
            })
            .collect::<Result<_, _>>()?;
    }
    if let Some(first) = args.first_seed {
        grid.first_seed = first;
    }
    if let Some(seeds) = args.seeds {
        grid.seeds = seeds;
    }
    if let Some(episodes) = args.episodes {
        grid.episodes = episodes;
    }
    Ok(grid)
}

/// The planner flags `ctrail bridge` gets for a highway-env episode: the
/// ones given to `ctrail eval`, except the seed (each episode has its own),
/// the ablations and the shield (each cell sets its own).
fn bridge_flags(p: &PlannerArgs) -> Vec<String> {
    let mut flags = Vec::new();
    let mut push = |name: &str, value: Option<String>| {
        if let Some(v) = value {
            flags.push(name.to_owned());
            flags.push(v);
        }
    };
    push("--llm", p.llm.clone());
    push("--model", p.model.clone());
    push("--samples", p.samples.map(|v| v.to_string()));
    push(
        "--profile",
        p.profile.map(|v| Profile::from(v).name().to_owned()),
    );
    push(
        "--config",
        p.config.as_ref().map(|c| c.display().to_string()),
    );
    push("--cache", p.cache.as_ref().map(|c| c.display().to_string()));
    push(
        "--deadline",
        p.deadline.map(|d| d.as_secs_f64().to_string()),
    );
    push("--max-tokens", p.max_tokens.map(|v| v.to_string()));
    push("--temperature", p.temperature.map(|v| v.to_string()));
    flags
}

/// The highD recording of the grid, when it has highD.
fn recording(grid: &Grid) -> Result<Option<Recording>, CliError> {
    let Some(source) = &grid.highd else {
        return Ok(None);
    };
    let dir = source
        .dir
        .clone()
        .unwrap_or_else(|| sample_folder(DatasetArg::Highd.into()));
    dataset::load(
        DatasetKind::HighD,
        &dir,
        source.recording,
        LoadPolicy::SkipBrokenRows,
    )
    .map(Some)
    .map_err(|e| CliError(e.to_string()))
}

/// Runs `ctrail eval`.
///
/// # Errors
/// When the configuration is wrong, the highD recording cannot be loaded,
/// an episode cannot run, or the output cannot be written.
pub fn run(args: &EvalArgs) -> Result<(), CliError> {
    if let Some(EvalCommand::Merge { dirs, out }) = &args.command {
        return run_merge(dirs, out.clone());
    }
    let file = args.planner.file_config()?;
    let mut grid = grid_of(args)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/eval"));
    if args.highway_env {
        grid.highway_env = Some(HighwayEnvRunner {
            python: args.python.clone(),
            script: repository_file("adapters/highway_env/drive.py"),
            ctrail: std::env::current_exe()
                .map_err(|e| CliError(format!("the ctrail binary's path: {e}")))?,
            bridge_flags: bridge_flags(&args.planner),
            work: out.join("highway-env"),
        });
    }
    let recording = recording(&grid)?;

    // The --llm back-end per episode, seeded by it (the synthetic LLM; an
    // HTTP one ignores the seed), made as `ctrail run` makes its own.
    let make = |seed: u64| -> Result<Box<dyn LlmBackend>, String> {
        let episode = EpisodeConfig {
            seed,
            ..grid.base.clone()
        };
        backend(&args.planner, &file, &episode)
            .map(Backend::into_dyn)
            .map_err(|e| e.0)
    };
    let backend_name = make(0).map_err(CliError)?.name();
    let workers = args.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let units: Vec<_> = grid
        .units()
        .into_iter()
        .enumerate()
        .filter(|(k, _)| args.shard.is_none_or(|s| s.has(*k)))
        .map(|(_, u)| u)
        .collect();
    let episodes: u64 = units
        .iter()
        .map(|(cell, _)| episodes_per_unit(&grid, recording.as_ref(), cell))
        .sum();
    println!(
        "ctrail eval: {} cells × {} seeds ({} units{}), {episodes} episodes, LLM {backend_name}, {workers} workers",
        grid.cells().len(),
        grid.seeds,
        units.len(),
        args.shard.map_or(String::new(), |s| format!(
            ", shard {}/{}",
            s.index, s.count
        )),
    );
    let bar = ProgressBar::new(episodes);
    bar.set_style(
        ProgressStyle::with_template("{spinner} episode {pos}/{len} {bar:32} {elapsed} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let eval = evaluate(
        &grid,
        recording.as_ref(),
        &make,
        &backend_name,
        workers,
        args.shard,
        &|| bar.inc(1),
    );
    bar.finish_and_clear();
    let eval = eval.map_err(|e| CliError(e.to_string()))?;
    println!(
        "ran {} episodes in {:.1} s",
        episodes,
        started.elapsed().as_secs_f64()
    );
    finish(&eval, &out)
}

/// Prints the table (a whole grid) and writes the files.
fn finish(eval: &Evaluation, out: &std::path::Path) -> Result<(), CliError> {
    if eval.shard.is_none() {
        print!("{}", eval_report::markdown(eval));
    }
    let names = eval_report::write_all(eval, out)?;
    println!("wrote    {}/{{{}}}", out.display(), names.join(", "));
    if let Some(s) = eval.shard {
        println!(
            "shard {}/{}: combine the {} folders with `ctrail eval merge DIR...`",
            s.index, s.count, s.count
        );
    }
    Ok(())
}

/// Runs `ctrail eval merge`.
fn run_merge(dirs: &[PathBuf], out: Option<PathBuf>) -> Result<(), CliError> {
    let parts = dirs
        .iter()
        .map(|d| eval_report::read_part(d))
        .collect::<Result<Vec<_>, _>>()?;
    let eval = merge(parts).map_err(|e| CliError(format!("merge: {e}")))?;
    finish(&eval, &out.unwrap_or_else(|| PathBuf::from("out/eval")))
}
