//! The evaluation harness: the paper's results and ablation tables (ADE,
//! FDE and SR per environment and method, mean and 95 % Student-t interval
//! over seeds, SPEC §9) re-run on the compact simulator and on highD log
//! replay, with the synthetic LLM or any other back-end.
//!
//! A [`Grid`] names the environments (scenario × the paper's seen and
//! unseen settings on the compact simulator and, through
//! `adapters/highway_env/drive.py`, in the real highway-env; and highD
//! replay), the methods (C-TRAIL and its three
//! ablations; "without Dirichlet policy" is plain UCB1 MCTS, the paper's
//! MCTS baseline) and the seeds. Each seed runs `episodes` episodes per
//! environment and method: episode `e` of seed `s` has scene seed
//! `1000 s + e` (planner and synthetic LLM seeded alike), so every method
//! meets the same scenes. A seed's ADE and FDE are the means over its
//! episodes, its SR the share of successes; the table reports the mean
//! over seeds and the half-width of its 95 % interval. Cells run on
//! worker threads and land in grid order, so the result does not depend
//! on the number of workers.

use crate::dataset::Recording;
use crate::episode::{EpisodeConfig, EpisodeError, EpisodeLog, run_episode};
use crate::llm::LlmBackend;
use crate::replay::{Estimate, ReplayConfig, ReplayError, ReplayLog, run_replay, segments};
use ctrail_core::observation::Scenario;
use ctrail_core::planner::Ablation;
use ctrail_core::sim::setup::SceneConfig;
use serde::Serialize;
use std::fmt;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A planner variant of the paper's tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum Method {
    /// C-TRAIL with SPEC's defaults.
    CTrail,
    /// Trust fixed at 1 (paper: "w/o Trust").
    WithoutTrust,
    /// UCB1 instead of the Dirichlet prior (paper: "w/o Dirichlet policy";
    /// also its plain MCTS baseline).
    WithoutDirichlet,
    /// Fresh trust only, no EMA (paper: "w/o Adaptive update").
    WithoutAdaptiveUpdate,
}

impl Method {
    /// Every method, in table order.
    pub const ALL: [Method; 4] = [
        Method::CTrail,
        Method::WithoutTrust,
        Method::WithoutDirichlet,
        Method::WithoutAdaptiveUpdate,
    ];

    /// The name the command line takes (`ctrail`, `without-trust`, …).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Method::CTrail => "ctrail",
            Method::WithoutTrust => "without-trust",
            Method::WithoutDirichlet => "without-dirichlet",
            Method::WithoutAdaptiveUpdate => "without-adaptive-update",
        }
    }

    /// The column title of the paper's tables.
    #[must_use]
    pub const fn title(self) -> &'static str {
        match self {
            Method::CTrail => "C-TRAIL",
            Method::WithoutTrust => "w/o Trust",
            Method::WithoutDirichlet => "w/o Dirichlet (UCB1 MCTS)",
            Method::WithoutAdaptiveUpdate => "w/o Adaptive update",
        }
    }

    /// Parses [`Method::name`].
    #[must_use]
    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(name))
    }

    /// Its ablation switches.
    #[must_use]
    pub const fn ablation(self) -> Ablation {
        Ablation {
            without_trust: matches!(self, Method::WithoutTrust),
            without_dirichlet: matches!(self, Method::WithoutDirichlet),
            without_adaptive_update: matches!(self, Method::WithoutAdaptiveUpdate),
        }
    }
}

/// The paper's two traffic settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum Setting {
    /// 4 lanes, density 2.
    Seen,
    /// 5 lanes, density 3.
    Unseen,
}

impl Setting {
    /// Both.
    pub const ALL: [Setting; 2] = [Setting::Seen, Setting::Unseen];

    /// `seen` or `unseen`.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Setting::Seen => "seen",
            Setting::Unseen => "unseen",
        }
    }

    /// Its scene.
    #[must_use]
    pub const fn scene(self) -> SceneConfig {
        match self {
            Setting::Seen => SceneConfig::SEEN,
            Setting::Unseen => SceneConfig::UNSEEN,
        }
    }

    /// Whether the setting changes `scenario`'s scene. Only the highway's
    /// lanes and density are settings (`SceneConfig`); merge, roundabout
    /// and intersection are highway-env's fixed scenes, so their unseen
    /// runs would repeat the seen ones.
    #[must_use]
    pub fn applies_to(self, scenario: Scenario) -> bool {
        self == Setting::Seen || scenario == Scenario::Highway
    }
}

/// Where episodes run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum Environment {
    /// A scenario of the compact simulator in a traffic setting; the
    /// reference is the simulator's IDM/MOBIL driver (SPEC §9).
    Simulated(Scenario, Setting),
    /// The same in the real Python highway-env, driven through
    /// `ctrail bridge` by `adapters/highway_env/drive.py`; the reference is
    /// highway-env's `IDMVehicle` from the same seed.
    HighwayEnv(Scenario, Setting),
    /// Log replay on a highD recording; the reference is the logged
    /// human driver.
    HighD,
}

impl Environment {
    /// `highway/seen`, `highway-env:highway/seen`, …, `highd`.
    #[must_use]
    pub fn name(self) -> String {
        match self {
            Environment::Simulated(s, setting) => format!("{}/{}", s.name(), setting.name()),
            Environment::HighwayEnv(s, setting) => {
                format!("highway-env:{}/{}", s.name(), setting.name())
            }
            Environment::HighD => "highd".to_owned(),
        }
    }
}

/// How to run an episode in the real highway-env: `python` runs `script`
/// (`adapters/highway_env/drive.py`), which starts `ctrail` as its bridge
/// with `bridge_flags` (the planner's flags: LLM, samples, configuration
/// file) and the method's ablation flag, and writes its `drive.json` under
/// `work`.
#[derive(Clone, Debug, Serialize)]
pub struct HighwayEnvRunner {
    /// The Python interpreter.
    pub python: std::path::PathBuf,
    /// `drive.py`.
    pub script: std::path::PathBuf,
    /// The `ctrail` binary the bridge runs.
    pub ctrail: std::path::PathBuf,
    /// Flags for `ctrail bridge` besides the seed and the ablation.
    pub bridge_flags: Vec<String>,
    /// A folder for the episodes' logs.
    pub work: std::path::PathBuf,
}

impl HighwayEnvRunner {
    /// One episode: its score, read from `drive.json`.
    fn episode(
        &self,
        scenario: Scenario,
        setting: Setting,
        method: Method,
        scene: u64,
        steps: u32,
    ) -> Result<EpisodeScore, String> {
        let out = self.work.join(format!(
            "{}-{}-{}-{scene}",
            scenario.name(),
            setting.name(),
            method.name()
        ));
        let mut command = std::process::Command::new(&self.python);
        command
            .arg(&self.script)
            .args(["--scenario", scenario.name(), "--setting", setting.name()])
            .args(["--seed", &scene.to_string(), "--steps", &steps.to_string()])
            .arg("--ctrail")
            .arg(&self.ctrail)
            .arg("--out")
            .arg(&out)
            .arg("--")
            .args(&self.bridge_flags);
        let flag = match method {
            Method::CTrail => None,
            Method::WithoutTrust => Some("--without-trust"),
            Method::WithoutDirichlet => Some("--without-dirichlet"),
            Method::WithoutAdaptiveUpdate => Some("--without-adaptive-update"),
        };
        command.args(flag);
        let result = command
            .output()
            .map_err(|e| format!("{}: {e}", self.python.display()))?;
        if !result.status.success() {
            return Err(format!(
                "drive.py failed ({}): {}",
                result.status,
                String::from_utf8_lossy(&result.stderr).trim()
            ));
        }
        let path = out.join("drive.json");
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let log: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        let number = |key: &str| {
            log.get(key)
                .and_then(serde_json::Value::as_f64)
                .map(|v| v as f32)
        };
        let steps = log
            .get("steps")
            .and_then(serde_json::Value::as_array)
            .ok_or_else(|| format!("{}: no steps", path.display()))?;
        Ok(EpisodeScore {
            scene,
            ade: number("ade"),
            fde: number("fde"),
            success: log.get("success").and_then(serde_json::Value::as_bool),
            crashed: log
                .get("crashed")
                .and_then(serde_json::Value::as_bool)
                .unwrap_or(false),
            steps: steps.len(),
            degraded: steps
                .iter()
                .filter(|s| {
                    s.pointer("/answer/ok/degraded")
                        .is_some_and(|d| !d.is_null())
                        || s.pointer("/answer/error").is_some()
                })
                .count(),
        })
    }
}

/// What to evaluate.
#[derive(Clone, Debug, Serialize)]
pub struct Grid {
    /// Environments, in table order.
    pub environments: Vec<Environment>,
    /// Methods, in table order.
    pub methods: Vec<Method>,
    /// Seeds (the paper: 5).
    pub seeds: u32,
    /// Episodes per seed, environment and method.
    pub episodes: u32,
    /// The planner, its LLM sampling and the episodes' length (scenario,
    /// scene, seed and ablation are the grid's).
    pub base: EpisodeConfig,
    /// How to run the highway-env environments (needed when there are any).
    pub highway_env: Option<HighwayEnvRunner>,
}

impl Grid {
    /// The scene seed of episode `episode` of seed `seed`.
    #[must_use]
    pub fn scene_seed(seed: u32, episode: u32) -> u64 {
        1000 * u64::from(seed) + u64::from(episode)
    }

    /// The cells, in order.
    #[must_use]
    pub fn cells(&self) -> Vec<(Environment, Method, u32)> {
        let mut cells = Vec::new();
        for &env in &self.environments {
            for &method in &self.methods {
                for seed in 0..self.seeds {
                    cells.push((env, method, seed));
                }
            }
        }
        cells
    }
}

/// One episode's score.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EpisodeScore {
    /// Its scene seed (the ego's track for highD).
    pub scene: u64,
    /// ADE, m.
    pub ade: Option<f32>,
    /// FDE, m.
    pub fde: Option<f32>,
    /// Success (SPEC §9).
    pub success: Option<bool>,
    /// Whether the ego crashed.
    pub crashed: bool,
    /// Steps run.
    pub steps: usize,
    /// Steps planned degraded.
    pub degraded: usize,
}

impl EpisodeScore {
    fn of_episode(scene: u64, log: &EpisodeLog) -> Self {
        EpisodeScore {
            scene,
            ade: log.ade,
            fde: log.fde,
            success: log.success,
            crashed: log.crashed,
            steps: log.steps.len(),
            degraded: log.degraded_steps(),
        }
    }

    fn of_replay(log: &ReplayLog) -> Self {
        EpisodeScore {
            scene: u64::from(log.config.ego),
            ade: log.ade,
            fde: log.fde,
            success: log.success,
            crashed: log.crashed,
            steps: log.steps.len(),
            degraded: log
                .steps
                .iter()
                .filter(|s| s.cycle.plan.degraded.is_some())
                .count(),
        }
    }
}

/// One seed of one environment and method.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SeedResult {
    /// The environment.
    pub environment: Environment,
    /// The method.
    pub method: Method,
    /// The seed.
    pub seed: u32,
    /// Its episodes.
    pub episodes: Vec<EpisodeScore>,
}

impl SeedResult {
    /// Mean ADE over the episodes that have one.
    #[must_use]
    pub fn ade(&self) -> Option<f32> {
        mean(self.episodes.iter().filter_map(|e| e.ade))
    }

    /// Mean FDE over the episodes that have one.
    #[must_use]
    pub fn fde(&self) -> Option<f32> {
        mean(self.episodes.iter().filter_map(|e| e.fde))
    }

    /// Share of successful episodes among those scored.
    #[must_use]
    pub fn sr(&self) -> Option<f32> {
        mean(
            self.episodes
                .iter()
                .filter_map(|e| e.success.map(|s| if s { 1.0 } else { 0.0 })),
        )
    }
}

fn mean(values: impl Iterator<Item = f32>) -> Option<f32> {
    let (sum, n) = values.fold((0.0f64, 0u32), |(s, n), v| (s + f64::from(v), n + 1));
    (n > 0).then(|| (sum / f64::from(n)) as f32)
}

/// One cell of a table: an environment and a method over the seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CellSummary {
    /// The environment.
    pub environment: Environment,
    /// The method.
    pub method: Method,
    /// ADE over seeds, m.
    pub ade: Option<Estimate>,
    /// FDE over seeds, m.
    pub fde: Option<Estimate>,
    /// SR over seeds, as a share.
    pub sr: Option<Estimate>,
    /// Episodes in all.
    pub episodes: usize,
    /// Episodes that crashed.
    pub crashes: usize,
}

/// The whole evaluation.
#[derive(Clone, Debug, Serialize)]
pub struct Evaluation {
    /// What ran.
    pub grid: Grid,
    /// The LLM back-end.
    pub backend: String,
    /// Every seed's episodes, in grid order.
    pub seeds: Vec<SeedResult>,
    /// Every cell, in table order.
    pub cells: Vec<CellSummary>,
}

impl Evaluation {
    /// The cell of `environment` and `method`.
    #[must_use]
    pub fn cell(&self, environment: Environment, method: Method) -> Option<&CellSummary> {
        self.cells
            .iter()
            .find(|c| c.environment == environment && c.method == method)
    }
}

/// Why an evaluation stopped.
#[derive(Debug)]
pub enum EvalError {
    /// A simulated episode failed.
    Episode(Environment, Method, u64, EpisodeError),
    /// A replay failed.
    Replay(Method, u32, ReplayError),
    /// highD is in the grid but no recording was given.
    NoRecording,
    /// highway-env is in the grid but no runner was given.
    NoHighwayEnv,
    /// A highway-env episode failed.
    HighwayEnv(Environment, Method, u64, String),
    /// The LLM back-end could not be made.
    Backend(String),
}

impl fmt::Display for EvalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EvalError::Episode(env, m, seed, e) => {
                write!(f, "{} {} scene {seed}: {e}", env.name(), m.name())
            }
            EvalError::Replay(m, ego, e) => write!(f, "highd {} track {ego}: {e}", m.name()),
            EvalError::NoRecording => f.write_str("highd is in the grid but no recording is"),
            EvalError::NoHighwayEnv => {
                f.write_str("highway-env is in the grid but no way to run it is")
            }
            EvalError::HighwayEnv(env, m, seed, why) => {
                write!(f, "{} {} seed {seed}: {why}", env.name(), m.name())
            }
            EvalError::Backend(e) => write!(f, "LLM back-end: {e}"),
        }
    }
}

impl std::error::Error for EvalError {}

/// Runs one cell's episodes with a back-end from `backend(seed)`.
fn run_cell(
    grid: &Grid,
    recording: Option<&Recording>,
    (environment, method, seed): (Environment, Method, u32),
    backend: &(dyn Fn(u64) -> Result<Box<dyn LlmBackend>, String> + Sync),
) -> Result<SeedResult, EvalError> {
    let mut episodes = Vec::new();
    match environment {
        Environment::Simulated(scenario, setting) => {
            for e in 0..grid.episodes {
                let scene = Grid::scene_seed(seed, e);
                let config = EpisodeConfig {
                    scenario,
                    seed: scene,
                    ablation: method.ablation(),
                    scene: setting.scene(),
                    ..grid.base.clone()
                };
                let mut llm = backend(scene).map_err(EvalError::Backend)?;
                let log = run_episode(&config, llm.as_mut(), |_| {})
                    .map_err(|err| EvalError::Episode(environment, method, scene, err))?;
                episodes.push(EpisodeScore::of_episode(scene, &log));
            }
        }
        Environment::HighwayEnv(scenario, setting) => {
            let runner = grid.highway_env.as_ref().ok_or(EvalError::NoHighwayEnv)?;
            for e in 0..grid.episodes {
                let scene = Grid::scene_seed(seed, e);
                let score = runner
                    .episode(scenario, setting, method, scene, grid.base.steps)
                    .map_err(|why| EvalError::HighwayEnv(environment, method, scene, why))?;
                episodes.push(score);
            }
        }
        Environment::HighD => {
            let recording = recording.ok_or(EvalError::NoRecording)?;
            let chosen = segments(recording, grid.base.steps, grid.episodes as usize);
            for (k, (ego, start)) in chosen.into_iter().enumerate() {
                let planner_seed = Grid::scene_seed(seed, k as u32);
                let episode = EpisodeConfig {
                    seed: planner_seed,
                    ablation: method.ablation(),
                    ..grid.base.clone()
                };
                let config = ReplayConfig::new(episode, ego, start);
                let mut llm = backend(planner_seed).map_err(EvalError::Backend)?;
                let log = run_replay(recording, &config, llm.as_mut(), |_| {})
                    .map_err(|err| EvalError::Replay(method, ego, err))?;
                episodes.push(EpisodeScore::of_replay(&log));
            }
        }
    }
    Ok(SeedResult {
        environment,
        method,
        seed,
        episodes,
    })
}

/// The summary of one cell's seeds.
fn summarize_cell(environment: Environment, method: Method, seeds: &[&SeedResult]) -> CellSummary {
    CellSummary {
        environment,
        method,
        ade: Estimate::of(seeds.iter().filter_map(|s| s.ade())),
        fde: Estimate::of(seeds.iter().filter_map(|s| s.fde())),
        sr: Estimate::of(seeds.iter().filter_map(|s| s.sr())),
        episodes: seeds.iter().map(|s| s.episodes.len()).sum(),
        crashes: seeds
            .iter()
            .flat_map(|s| &s.episodes)
            .filter(|e| e.crashed)
            .count(),
    }
}

/// Runs `grid` on `workers` threads; `backend(seed)` makes each episode's
/// LLM (seeded so for the synthetic one), `backend_name` names it, and
/// `on_cell` sees each finished cell (for progress).
///
/// # Errors
/// The first episode or replay that could not run, or a back-end that
/// could not be made.
pub fn evaluate(
    grid: &Grid,
    recording: Option<&Recording>,
    backend_name: &str,
    backend: &(dyn Fn(u64) -> Result<Box<dyn LlmBackend>, String> + Sync),
    workers: usize,
    on_cell: &(dyn Fn(&SeedResult) + Sync),
) -> Result<Evaluation, EvalError> {
    let cells = grid.cells();
    let results: Mutex<Vec<Option<Result<SeedResult, EvalError>>>> =
        Mutex::new((0..cells.len()).map(|_| None).collect());
    let next = AtomicUsize::new(0);
    let failed = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|scope| {
        for _ in 0..workers.max(1) {
            scope.spawn(|| {
                loop {
                    if failed.load(Ordering::Relaxed) {
                        return;
                    }
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&cell) = cells.get(k) else {
                        return;
                    };
                    let result = run_cell(grid, recording, cell, backend);
                    match &result {
                        Ok(r) => on_cell(r),
                        Err(_) => failed.store(true, Ordering::Relaxed),
                    }
                    let mut slots = results
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner);
                    if let Some(slot) = slots.get_mut(k) {
                        *slot = Some(result);
                    }
                }
            });
        }
    });
    let mut seeds = Vec::with_capacity(cells.len());
    for result in results
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .into_iter()
        .flatten()
    {
        seeds.push(result?);
    }
    let mut summaries = Vec::new();
    for &env in &grid.environments {
        for &method in &grid.methods {
            let of_cell: Vec<&SeedResult> = seeds
                .iter()
                .filter(|s| s.environment == env && s.method == method)
                .collect();
            summaries.push(summarize_cell(env, method, &of_cell));
        }
    }
    Ok(Evaluation {
        grid: grid.clone(),
        backend: backend_name.to_owned(),
        seeds,
        cells: summaries,
    })
}
