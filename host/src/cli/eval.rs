//! `ctrail eval`: the paper's results and ablation tables re-run
//! ([`ctrail_host::eval`]): a progress bar while the grid runs, then the
//! table on stdout, and `eval.md`, `eval.csv`, `eval.json` and `eval.svg`
//! (SR per environment and method with its 95 % interval) in the output
//! folder.

use super::figures;
use super::replay::{DatasetArg, sample_folder};
use super::run::{Backend, PlannerArgs, backend, planner_config};
use super::{CliError, ScenarioArg, io_error, repository_file};
use clap::{Args, ValueEnum};
use ctrail_core::config::Profile;
use ctrail_core::observation::Scenario;
use ctrail_host::dataset::{self, DatasetKind, LoadPolicy};
use ctrail_host::episode::EpisodeConfig;
use ctrail_host::eval::{
    Environment, Evaluation, Grid, HighwayEnvRunner, Method, Setting, evaluate,
};
use ctrail_host::llm::LlmBackend;
use ctrail_host::replay::Estimate;
use indicatif::{ProgressBar, ProgressStyle};
use std::fmt::Write as _;
use std::fs;
use std::path::PathBuf;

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
    /// C-TRAIL with SPEC's defaults.
    Ctrail,
    /// Trust fixed at 1.
    WithoutTrust,
    /// UCB1 instead of the Dirichlet prior (plain MCTS).
    WithoutDirichlet,
    /// Fresh trust only.
    WithoutAdaptiveUpdate,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Ctrail => Method::CTrail,
            MethodArg::WithoutTrust => Method::WithoutTrust,
            MethodArg::WithoutDirichlet => Method::WithoutDirichlet,
            MethodArg::WithoutAdaptiveUpdate => Method::WithoutAdaptiveUpdate,
        }
    }
}

/// `ctrail eval` flags.
#[derive(Args, Debug, Clone)]
pub struct EvalArgs {
    /// Scenarios of the compact simulator [default: all four].
    #[arg(long, value_enum, value_delimiter = ',')]
    pub scenarios: Vec<ScenarioArg>,
    /// Traffic settings [default: seen,unseen].
    #[arg(long, value_enum, value_delimiter = ',')]
    pub settings: Vec<SettingArg>,
    /// Methods [default: all four].
    #[arg(long, value_enum, value_delimiter = ',')]
    pub methods: Vec<MethodArg>,
    /// Seeds (the paper: 5) [default: 5].
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=30))]
    pub seeds: u32,
    /// Episodes per seed, environment and method [default: 4].
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    pub episodes: u32,
    /// Policy steps per episode (1 s each) [default: 10].
    #[arg(long)]
    pub steps: Option<u32>,
    /// Folder of a highD recording to replay [default: the sample
    /// recording, fixtures/datasets/highd].
    #[arg(long)]
    pub highd: Option<PathBuf>,
    /// The highD recording's id [default: 1].
    #[arg(long, default_value_t = 1)]
    pub highd_recording: u32,
    /// Leave highD replay out.
    #[arg(long, conflicts_with = "highd")]
    pub no_highd: bool,
    /// Also run the scenarios in the real Python highway-env, through
    /// adapters/highway_env/drive.py (needs `pip install highway-env==1.12.2`).
    #[arg(long)]
    pub highway_env: bool,
    /// The Python interpreter for --highway-env [default: python3].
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

fn scenarios(args: &EvalArgs) -> Vec<Scenario> {
    if args.scenarios.is_empty() {
        Scenario::ALL.to_vec()
    } else {
        args.scenarios.iter().map(|&s| s.into()).collect()
    }
}

fn settings(args: &EvalArgs) -> Vec<Setting> {
    if args.settings.is_empty() {
        return Setting::ALL.to_vec();
    }
    args.settings
        .iter()
        .map(|s| match s {
            SettingArg::Seen => Setting::Seen,
            SettingArg::Unseen => Setting::Unseen,
        })
        .collect()
}

/// The cell's figure: `mean ± half-width`.
fn cell_text(e: Option<Estimate>, scale: f32, digits: usize) -> String {
    e.map_or("n/a".to_owned(), |e| {
        format!(
            "{:.digits$} ± {:.digits$}",
            e.mean * scale,
            e.half_width * scale
        )
    })
}

/// The table in the paper's shape: a block of ADE, FDE and SR rows per
/// environment, a column per method, the best figure of a row in bold.
fn markdown(eval: &Evaluation, highd_label: &str) -> String {
    let g = &eval.grid;
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# ctrail eval\n\n{} seeds × {} episodes per environment and method, {} steps each, K = {}, M = {}, LLM {}. Mean ± half-width of the 95 % Student-t interval over seeds (SPEC §9). Reference: the simulator's IDM/MOBIL driver; for highD the logged human driver. Success needs no collision, no leaving the road and FDE ≤ 2 m (SPEC §9). Only the highway has an unseen setting: merge, roundabout and intersection are highway-env's fixed scenes.\n",
        g.seeds,
        g.episodes,
        g.base.steps,
        g.base.core.search.simulations,
        g.base.samples,
        eval.backend
    );
    let _ = write!(md, "| environment | metric |");
    for m in &g.methods {
        let _ = write!(md, " {} |", m.title());
    }
    md.push('\n');
    md.push_str("|---|---|");
    for _ in &g.methods {
        md.push_str("---|");
    }
    md.push('\n');
    type Metric = (
        &'static str,
        fn(&ctrail_host::eval::CellSummary) -> Option<Estimate>,
        f32,
        usize,
        bool,
    );
    let metrics: [Metric; 3] = [
        ("ADE (m) ↓", |c| c.ade, 1.0, 2, false),
        ("FDE (m) ↓", |c| c.fde, 1.0, 2, false),
        ("SR (%) ↑", |c| c.sr, 100.0, 1, true),
    ];
    for &env in &g.environments {
        let label = match env {
            Environment::HighD => highd_label.to_owned(),
            other => other.name(),
        };
        for (k, (name, get, scale, digits, higher)) in metrics.iter().enumerate() {
            let values: Vec<Option<f32>> = g
                .methods
                .iter()
                .map(|&m| eval.cell(env, m).and_then(get).map(|e| e.mean))
                .collect();
            let best = values
                .iter()
                .flatten()
                .copied()
                .reduce(|a, b| if (b > a) == *higher { b } else { a });
            let _ = write!(
                md,
                "| {} | {name} |",
                if k == 0 { label.as_str() } else { "" }
            );
            for (&m, v) in g.methods.iter().zip(&values) {
                let text = cell_text(eval.cell(env, m).and_then(get), *scale, *digits);
                let all_equal = values.iter().all(|x| x == v);
                if v.is_some() && *v == best && !all_equal {
                    let _ = write!(md, " **{text}** |");
                } else {
                    let _ = write!(md, " {text} |");
                }
            }
            md.push('\n');
        }
    }
    md.push_str("\nCrashes (episodes ending in a collision of the ego), of all episodes:\n\n");
    for &env in &g.environments {
        let _ = write!(md, "- {}:", env.name());
        for &m in &g.methods {
            if let Some(c) = eval.cell(env, m) {
                let _ = write!(md, " {} {}/{};", m.title(), c.crashes, c.episodes);
            }
        }
        md.push('\n');
    }
    md
}

fn csv(eval: &Evaluation) -> String {
    let mut out = String::from(
        "environment,method,seed,episodes,ade_m,fde_m,sr,crashes,degraded_steps,steps\n",
    );
    let num = |v: Option<f32>| v.map_or(String::new(), |v| format!("{v}"));
    for s in &eval.seeds {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{}",
            s.environment.name(),
            s.method.name(),
            s.seed,
            s.episodes.len(),
            num(s.ade()),
            num(s.fde()),
            num(s.sr()),
            s.episodes.iter().filter(|e| e.crashed).count(),
            s.episodes.iter().map(|e| e.degraded).sum::<usize>(),
            s.episodes.iter().map(|e| e.steps).sum::<usize>(),
        );
    }
    out
}

/// The planner flags `ctrail bridge` gets for a highway-env episode: the
/// ones given to `ctrail eval`, except the seed (each episode has its own)
/// and the ablations (each method sets its own).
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

/// Runs `ctrail eval`.
///
/// # Errors
/// When the configuration is wrong, the highD recording cannot be loaded,
/// an episode cannot run, or the output cannot be written.
pub fn run(args: &EvalArgs) -> Result<(), CliError> {
    let file = args.planner.file_config()?;
    let mut base = planner_config(&args.planner, &file);
    base.steps = args.steps.or(file.episode.steps).unwrap_or(base.steps);
    let mut environments: Vec<Environment> = Vec::new();
    for setting in settings(args) {
        for scenario in scenarios(args) {
            if setting.applies_to(scenario) {
                environments.push(Environment::Simulated(scenario, setting));
            }
        }
    }
    if args.highway_env {
        for setting in settings(args) {
            for scenario in scenarios(args) {
                if setting.applies_to(scenario) {
                    environments.push(Environment::HighwayEnv(scenario, setting));
                }
            }
        }
    }
    let highd_dir = (!args.no_highd).then(|| {
        args.highd
            .clone()
            .unwrap_or_else(|| sample_folder(DatasetArg::Highd.into()))
    });
    let recording = match &highd_dir {
        Some(dir) => {
            let r = dataset::load(
                DatasetKind::HighD,
                dir,
                args.highd_recording,
                LoadPolicy::SkipBrokenRows,
            )
            .map_err(|e| CliError(e.to_string()))?;
            environments.push(Environment::HighD);
            Some(r)
        }
        None => None,
    };
    let highd_label = if args.highd.is_some() {
        format!("highd (recording {})", args.highd_recording)
    } else {
        "highd (synthetic sample)".to_owned()
    };
    let methods: Vec<Method> = if args.methods.is_empty() {
        Method::ALL.to_vec()
    } else {
        args.methods.iter().map(|&m| m.into()).collect()
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/eval"));
    let highway_env = if args.highway_env {
        Some(HighwayEnvRunner {
            python: args.python.clone(),
            script: repository_file("adapters/highway_env/drive.py"),
            ctrail: std::env::current_exe()
                .map_err(|e| CliError(format!("the ctrail binary's path: {e}")))?,
            bridge_flags: bridge_flags(&args.planner),
            work: out.join("highway-env"),
        })
    } else {
        None
    };
    let grid = Grid {
        environments,
        methods,
        seeds: args.seeds,
        episodes: args.episodes,
        base,
        highway_env,
    };

    // One back-end per episode, seeded by it (the synthetic LLM; an HTTP
    // one ignores the seed), made as `ctrail run` makes its own.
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
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/eval"));
    fs::create_dir_all(&out).map_err(|e| io_error(&out, &e))?;

    let cells = grid.cells().len();
    println!(
        "ctrail eval: {} environments × {} methods × {} seeds × {} episodes ({} cells), LLM {backend_name}, {workers} workers",
        grid.environments.len(),
        grid.methods.len(),
        grid.seeds,
        grid.episodes,
        cells
    );
    let bar = ProgressBar::new(cells as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} cell {pos}/{len} {bar:32} {elapsed} eta {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let eval = evaluate(
        &grid,
        recording.as_ref(),
        &backend_name,
        &make,
        workers,
        &|r| {
            bar.set_message(format!(
                "{} {} seed {}",
                r.environment.name(),
                r.method.name(),
                r.seed
            ));
            bar.inc(1);
        },
    );
    bar.finish_and_clear();
    let eval = eval.map_err(|e| CliError(e.to_string()))?;
    let md = markdown(&eval, &highd_label);
    print!("{md}");
    let write = |name: &str, text: &str| -> Result<(), CliError> {
        let path = out.join(name);
        fs::write(&path, text).map_err(|e| io_error(&path, &e))
    };
    write("eval.md", &md)?;
    write("eval.csv", &csv(&eval))?;
    let json =
        serde_json::to_string_pretty(&eval).map_err(|e| CliError(format!("eval.json: {e}")))?;
    write("eval.json", &json)?;
    write("eval.svg", &figures::eval_sr(&eval))?;
    println!(
        "wrote    {}/{{eval.md, eval.csv, eval.json, eval.svg}}",
        out.display()
    );
    Ok(())
}
