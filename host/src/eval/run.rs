//! Running a grid: each unit (a cell and a seed) runs its episodes —
//! simulated, in highway-env, or replayed — and the units spread over
//! worker threads land in grid order, so the result does not depend on
//! the number of workers.

use super::grid::{Advice, AdvisorKind, Cell, Environment, Grid, Shard};
use super::summary::{Evaluation, SeedResult};
use crate::behaviour::{Garbage, injected, truthful};
use crate::dataset::Recording;
use crate::episode::{EpisodeConfig, EpisodeError, WorldModelSource, score_episode};
use crate::llm::{LlmBackend, LlmCycle, LlmRequest};
use crate::metrics::EpisodeScore;
use crate::replay::{ReplayConfig, ReplayError, run_replay, segments};
use crate::synthetic::{SyntheticConfig, SyntheticLlm};
use std::fmt;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Makes the `--llm` back-end for an episode from its seed (the
/// [`Advice::Llm`] cells' LLM).
pub type LlmFactory<'a> = dyn Fn(u64) -> Result<Box<dyn LlmBackend>, String> + Sync + 'a;

/// Why an evaluation stopped.
#[derive(Debug)]
pub enum EvalError {
    /// A simulated episode failed.
    Episode(Cell, u64, EpisodeError),
    /// A replay failed.
    Replay(Cell, u32, ReplayError),
    /// highD is in the grid but no recording was given.
    NoRecording,
    /// highway-env is in the grid but no runner was given.
    NoHighwayEnv,
    /// A highway-env episode failed.
    HighwayEnv(Cell, u64, String),
    /// The LLM back-end could not be made.
    Backend(String),
}

impl fmt::Display for EvalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = |c: &Cell| format!("{} {}", c.environment.name(), c.method.name());
        match self {
            EvalError::Episode(c, scene, e) => write!(f, "{} scene {scene}: {e}", name(c)),
            EvalError::Replay(c, ego, e) => write!(f, "{} track {ego}: {e}", name(c)),
            EvalError::NoRecording => f.write_str("highd is in the grid but no recording is"),
            EvalError::NoHighwayEnv => {
                f.write_str("highway-env is in the grid but no way to run it is")
            }
            EvalError::HighwayEnv(c, scene, why) => write!(f, "{} seed {scene}: {why}", name(c)),
            EvalError::Backend(e) => write!(f, "LLM back-end: {e}"),
        }
    }
}

impl std::error::Error for EvalError {}

/// The LLM of a planner that asks none (plain UCB1): no answer.
struct NoLlm;

impl LlmBackend for NoLlm {
    fn name(&self) -> String {
        "none".to_owned()
    }

    fn query(&mut self, _request: &LlmRequest<'_>) -> LlmCycle {
        LlmCycle {
            answers: Vec::new(),
            elapsed: std::time::Duration::ZERO,
            deadline_missed: false,
            faults: Vec::new(),
        }
    }
}

/// Runs a grid's cells: the library entry point for one cell (a test or
/// an example: [`Harness::run_cell`]) and the engine of [`evaluate`].
pub struct Harness<'a> {
    /// The grid: its episodes per seed, steps, LLM sampling, profiles.
    pub grid: &'a Grid,
    /// The highD recording, for highD cells.
    pub recording: Option<&'a Recording>,
    /// The `--llm` back-end, for [`Advice::Llm`] cells.
    pub llm: &'a LlmFactory<'a>,
}

impl Harness<'_> {
    /// The episode `cell` runs with scene (or planner) seed `scene`.
    #[must_use]
    pub fn episode_config(&self, cell: &Cell, scene: u64) -> EpisodeConfig {
        let g = self.grid;
        let mut core = g.profiles.of(cell.method.profile(&g.profiles));
        if let Some(k) = cell.budget {
            core.search.simulations = k;
        }
        // SPEC §11: the cell's shield, else the method's profile default.
        core.shield.enabled = cell
            .shield
            .unwrap_or_else(|| cell.method.shield_by_default(&g.profiles));
        let samples = if cell.method.asks_llm() {
            g.base.samples
        } else {
            0
        };
        core.samples = u16::try_from(samples).unwrap_or(u16::MAX);
        let mut scene_config = match cell.environment {
            Environment::Simulated(_, setting) | Environment::HighwayEnv(_, setting) => {
                setting.scene()
            }
            Environment::HighD => g.base.scene,
        };
        if let Some(share) = cell.aggressive {
            scene_config = scene_config.with_aggressive(share);
        }
        EpisodeConfig {
            scenario: cell.environment.scenario(),
            seed: scene,
            steps: g.steps_in(cell.environment),
            samples,
            core,
            ablation: cell.method.ablation(),
            scene: scene_config,
            world_model: cell.world_model.unwrap_or(WorldModelSource::Observation),
            driver: cell.method.driver(),
            ..g.base.clone()
        }
    }

    /// The LLM of `cell`'s episode with seed `seed`.
    fn backend(&self, cell: &Cell, seed: u64) -> Result<Box<dyn LlmBackend>, EvalError> {
        if !cell.method.asks_llm() {
            return Ok(Box::new(NoLlm));
        }
        let advisor = cell.advisor.unwrap_or(AdvisorKind::Human).advisor();
        let synthetic = |config: SyntheticConfig| -> Box<dyn LlmBackend> {
            Box::new(SyntheticLlm::new(SyntheticConfig { seed, ..config }))
        };
        Ok(match cell.advice {
            Some(Advice::Truthful) => synthetic(truthful(advisor)),
            Some(Advice::Injected) => synthetic(injected(advisor)),
            Some(Advice::Garbage) => Box::new(Garbage),
            Some(Advice::Llm) | None => (self.llm)(seed).map_err(EvalError::Backend)?,
        })
    }

    /// One seed of `cell`: its episodes, `on_episode` called after each.
    ///
    /// # Errors
    /// When an episode cannot run.
    pub fn run_seed(
        &self,
        cell: &Cell,
        seed: u32,
        on_episode: &(dyn Fn() + Sync),
    ) -> Result<SeedResult, EvalError> {
        let g = self.grid;
        let mut episodes: Vec<EpisodeScore> = Vec::with_capacity(g.episodes as usize);
        match cell.environment {
            Environment::Simulated(..) => {
                for e in 0..g.episodes {
                    let scene = Grid::scene_seed(seed, e);
                    let config = self.episode_config(cell, scene);
                    let mut llm = self.backend(cell, scene)?;
                    let score = score_episode(&config, llm.as_mut())
                        .map_err(|err| EvalError::Episode(*cell, scene, err))?;
                    episodes.push(score);
                    on_episode();
                }
            }
            Environment::HighwayEnv(scenario, setting) => {
                let runner = g.highway_env.as_ref().ok_or(EvalError::NoHighwayEnv)?;
                for e in 0..g.episodes {
                    let scene = Grid::scene_seed(seed, e);
                    let config = self.episode_config(cell, scene);
                    let score = runner
                        .episode(
                            (scenario, setting),
                            cell.method,
                            scene,
                            config.steps,
                            config.core.shield.enabled,
                            &config.core.metrics,
                        )
                        .map_err(|why| EvalError::HighwayEnv(*cell, scene, why))?;
                    episodes.push(score);
                    on_episode();
                }
            }
            Environment::HighD => {
                let recording = self.recording.ok_or(EvalError::NoRecording)?;
                let steps = g.steps_in(cell.environment);
                let chosen = segments(recording, steps, g.episodes as usize);
                for (k, (ego, start)) in chosen.into_iter().enumerate() {
                    let planner_seed = Grid::scene_seed(seed, k as u32);
                    let config =
                        ReplayConfig::new(self.episode_config(cell, planner_seed), ego, start);
                    let mut llm = self.backend(cell, planner_seed)?;
                    let log = run_replay(recording, &config, llm.as_mut(), |_| {})
                        .map_err(|err| EvalError::Replay(*cell, ego, err))?;
                    episodes.push(log.score);
                    on_episode();
                }
            }
        }
        Ok(SeedResult {
            cell: *cell,
            seed,
            episodes,
        })
    }

    /// `cell` over `seeds`, one after the other.
    ///
    /// # Errors
    /// When an episode cannot run.
    pub fn run_cell(
        &self,
        cell: &Cell,
        seeds: std::ops::Range<u32>,
    ) -> Result<Vec<SeedResult>, EvalError> {
        let cell = cell.normalised(&self.grid.profiles);
        seeds.map(|s| self.run_seed(&cell, s, &|| {})).collect()
    }
}

/// Episodes a unit of `grid` runs (for progress bars).
#[must_use]
pub fn episodes_per_unit(grid: &Grid, recording: Option<&Recording>, cell: &Cell) -> u64 {
    match (cell.environment, recording) {
        (Environment::HighD, Some(r)) => {
            segments(r, grid.steps_in(cell.environment), grid.episodes as usize).len() as u64
        }
        _ => u64::from(grid.episodes),
    }
}

/// Runs `grid` (or its `shard`) on `workers` threads; `llm` makes the
/// `--llm` back-end named `backend_name`, and `on_episode` is called after
/// every episode (for progress).
///
/// # Errors
/// The first unit, in grid order, that could not run.
pub fn evaluate(
    grid: &Grid,
    recording: Option<&Recording>,
    llm: &LlmFactory<'_>,
    backend_name: &str,
    workers: usize,
    shard: Option<Shard>,
    on_episode: &(dyn Fn() + Sync),
) -> Result<Evaluation, EvalError> {
    let units: Vec<(Cell, u32)> = grid
        .units()
        .into_iter()
        .enumerate()
        .filter(|(k, _)| shard.is_none_or(|s| s.has(*k)))
        .map(|(_, u)| u)
        .collect();
    let harness = Harness {
        grid,
        recording,
        llm,
    };
    let results: Mutex<Vec<Option<Result<SeedResult, EvalError>>>> =
        Mutex::new((0..units.len()).map(|_| None).collect());
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    std::thread::scope(|scope| {
        for _ in 0..workers.clamp(1, units.len().max(1)) {
            scope.spawn(|| {
                loop {
                    if failed.load(Ordering::Relaxed) {
                        return;
                    }
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some((cell, seed)) = units.get(k) else {
                        return;
                    };
                    let result = harness.run_seed(cell, *seed, on_episode);
                    if result.is_err() {
                        failed.store(true, Ordering::Relaxed);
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
    let mut seeds = Vec::with_capacity(units.len());
    for result in results
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .into_iter()
        .flatten()
    {
        seeds.push(result?);
    }
    Ok(Evaluation::new(
        grid.clone(),
        backend_name.to_owned(),
        shard,
        seeds,
    ))
}
