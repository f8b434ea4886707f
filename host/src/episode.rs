//! The closed loop of C-TRAIL on the compact simulator (paper Algorithm 1):
//! each step observe, recall (prompt, `M` answers, parse, trust), plan,
//! act, update — scored as SPEC §9 says ([`crate::metrics`]): beside the
//! episode the reference driver (highway-env's IDM with MOBIL in the ego's
//! place) drives from the same initial state for the closed-loop progress,
//! and from each cycle's state for the open-loop ADE, FDE and SR at `H`.
//!
//! The ego's driver is C-TRAIL's planner or a baseline ([`EgoDriver`]).

use crate::fault::{CrashFault, FaultTracker};
use crate::llm::{LlmBackend, LlmFault, LlmRequest};
use crate::metrics::{
    EpisodeScore, EpisodeScorer, Odometer, Path, constant_velocity, planned_path,
};
use crate::prompt::commonsense_prompt;
use ctrail_core::observation::{Observation, Scenario};
use ctrail_core::parse::{self, Reply};
use ctrail_core::planner::{Ablation, Plan, PlanError, Planner, TrustReport, UpdateReport};
use ctrail_core::sim::planning::{
    observe, reference_step, reference_step_watched, reference_world,
};
use ctrail_core::sim::reward::{Rules, has_arrived};
use ctrail_core::sim::setup::{SceneConfig, spawn_scene};
use ctrail_core::sim::{SimError, StepOutcome, Vehicle, World};
use ctrail_core::{Action, Config};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::time::{Duration, Instant};

/// The world every episode runs in (32 vehicles, 32 lanes).
pub type EpisodeWorld = World;

/// What an episode runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeConfig {
    /// The scenario.
    pub scenario: Scenario,
    /// The scene's seed (spawning) and the planner's seed.
    pub seed: u64,
    /// Policy steps at most.
    pub steps: u32,
    /// Queries `M` per cycle.
    pub samples: usize,
    /// LLM sampling temperature.
    pub temperature: f32,
    /// Most tokens per reply.
    pub max_tokens: u32,
    /// The core's configuration.
    pub core: Config,
    /// Ablation switches.
    pub ablation: Ablation,
    /// The scene's density and width.
    pub scene: SceneConfig,
    /// What the search simulates.
    pub world_model: WorldModelSource,
    /// Who drives the ego.
    #[serde(default)]
    pub driver: EgoDriver,
}

/// Who drives the ego: C-TRAIL's planner or one of SPEC §9's baselines.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EgoDriver {
    /// The planner with its LLM (its ablation switches included).
    #[default]
    Planner,
    /// Constant velocity: `IDLE` every step in the closed loop, the current
    /// velocity extrapolated in the open loop.
    ConstantVelocity,
    /// highway-env's IDM with MOBIL (log replay only: in simulation it is
    /// the reference driver itself).
    Idm,
}

/// Where the planner's world model comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WorldModelSource {
    /// A copy of the simulator's true state (IDM exponents, lane-change
    /// timers and all), as rl-agents' MCTS deep-copies highway-env: the
    /// paper's setting.
    #[default]
    Simulator,
    /// A world rebuilt from the observation alone, as on a vehicle, where
    /// the others' internals are unknown and take highway-env's defaults.
    Observation,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        EpisodeConfig {
            scenario: Scenario::Highway,
            seed: 0,
            steps: 10,
            samples: 5,
            temperature: 0.7,
            max_tokens: 256,
            core: Config::default(),
            ablation: Ablation::default(),
            scene: SceneConfig::SEEN,
            world_model: WorldModelSource::Simulator,
            driver: EgoDriver::Planner,
        }
    }
}

/// highway-env's episode length of `scenario`, policy steps (SPEC §9.1):
/// highway-v0's `duration` 40, merge-v0 at most 40 (it ends once the ego
/// passes `x = 370` m), roundabout-v0 11, intersection-v0 13. The
/// simulator ends each episode there itself; this is the cap to run to.
#[must_use]
pub const fn episode_steps(scenario: Scenario) -> u32 {
    match scenario {
        Scenario::Highway | Scenario::Merge => 40,
        Scenario::Roundabout => 11,
        Scenario::Intersection => 13,
    }
}

/// Why an episode could not run.
#[derive(Debug)]
pub enum EpisodeError {
    /// The scene could not be built or stepped.
    Sim(SimError),
    /// The planner refused its input.
    Planner(String),
    /// The driver cannot drive here (the IDM driver in simulation, where it
    /// is the reference).
    Driver(EgoDriver),
}

impl fmt::Display for EpisodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EpisodeError::Sim(e) => write!(f, "simulator: {e}"),
            EpisodeError::Planner(e) => write!(f, "planner: {e}"),
            EpisodeError::Driver(d) => write!(
                f,
                "the {d:?} driver does not drive simulated episodes: there it is the reference"
            ),
        }
    }
}

impl std::error::Error for EpisodeError {}

impl From<SimError> for EpisodeError {
    fn from(e: SimError) -> Self {
        EpisodeError::Sim(e)
    }
}

/// How one reply parsed, for the log.
#[derive(Clone, Debug, Serialize)]
pub struct ReplyRecord {
    /// The raw text, or the fault that stopped it.
    pub text: Result<String, LlmFault>,
    /// Its parse, when there was text.
    pub parsed: Option<Result<Reply, parse::ReplyError>>,
    /// The reply's latency.
    pub latency_ms: f64,
}

/// Wall time of one cycle's stages.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Latency {
    /// Waiting for the LLM's `M` answers.
    pub llm_ms: f64,
    /// Parsing and `recall`.
    pub recall_ms: f64,
    /// `plan`.
    pub plan_ms: f64,
    /// `update`.
    pub update_ms: f64,
}

/// One cycle of the loop.
#[derive(Clone, Debug, Serialize)]
pub struct StepRecord {
    /// The step.
    pub step: u32,
    /// What the planner observed.
    pub observation: Observation,
    /// The cycle's recall and plan: prompt, replies, faults, trust, plan
    /// and stage latencies (`update_ms` included). Its fields stand in the
    /// step's own JSON object, not under a key of their own.
    #[serde(flatten)]
    pub cycle: CycleRecord,
    /// The executed step's reward in `[0, 1]`.
    pub reward: f32,
    /// What `update` found.
    pub update: UpdateReport,
    /// Whether the ego crashed in this step.
    pub crashed: bool,
    /// Whether the ego is on the road after it.
    pub on_road: bool,
    /// The ego's position after the step.
    pub ego: [f32; 2],
    /// The reference driver's ego position after the same step.
    pub reference: [f32; 2],
}

/// A whole episode.
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeLog {
    /// What ran.
    pub config: EpisodeConfig,
    /// The LLM back-end.
    pub backend: String,
    /// The initial observation.
    pub initial: Observation,
    /// Every step the planner planned (none for a baseline driver).
    pub steps: Vec<StepRecord>,
    /// Whether the ego crashed.
    pub crashed: bool,
    /// Whether the ego left the road.
    pub off_road: bool,
    /// Its closed- and open-loop figures (SPEC §9).
    pub score: EpisodeScore,
    /// Who caused the crash, if the ego crashed (issue 12's at-fault measure).
    pub fault: Option<CrashFault>,
}

impl EpisodeLog {
    /// Actions the shield vetoed over the episode (SPEC §11; 0 with it off).
    #[must_use]
    pub fn vetoes(&self) -> u32 {
        self.score.vetoes.unwrap_or(0)
    }

    /// Steps whose plan had at least one action vetoed (SPEC §11; 0 with
    /// the shield off): the score's count.
    #[must_use]
    pub fn veto_cycles(&self) -> u32 {
        self.score.veto_cycles.unwrap_or(0)
    }

    /// Steps whose every action was vetoed (the plan was `SLOWER`).
    #[must_use]
    pub fn all_vetoed_cycles(&self) -> usize {
        self.steps
            .iter()
            .filter(|s| s.cycle.plan.shield.as_ref().is_some_and(|r| r.all_vetoed))
            .count()
    }

    /// Steps whose plan ran degraded.
    #[must_use]
    pub fn degraded_steps(&self) -> usize {
        self.steps
            .iter()
            .filter(|s| s.cycle.plan.degraded.is_some())
            .count()
    }
}

/// What one cycle's recall and plan produced, before the plan is executed.
#[derive(Clone, Debug, Serialize)]
pub struct CycleRecord {
    /// The prompt sent.
    pub prompt: String,
    /// Every reply.
    pub replies: Vec<ReplyRecord>,
    /// Every LLM fault of the cycle (retried ones included).
    pub faults: Vec<LlmFault>,
    /// Whether the LLM missed its deadline.
    pub deadline_missed: bool,
    /// Trust.
    pub trust: TrustReport,
    /// The plan.
    pub plan: Plan,
    /// Stage latencies (`update_ms` is 0 until the update, which comes
    /// later: a [`StepRecord`]'s holds it).
    pub latency: Latency,
}

/// The scene an episode starts from: its scenario, density and seed.
///
/// # Errors
/// When the scene cannot be spawned.
pub fn spawn_world(config: &EpisodeConfig) -> Result<EpisodeWorld, SimError> {
    spawn_scene(config.scenario, &config.scene, config.seed)
}

/// Whether an episode ends after a step with this outcome (SPEC §9.1): a
/// crash, leaving the road, or the scenario's own end.
#[must_use]
pub fn ends_episode(outcome: &StepOutcome) -> bool {
    outcome.ends_episode()
}

/// One cycle of recall and plan: the prompt of `observation`, `M` answers
/// from `backend`, their parse, `recall` (on `model` when given, else on a
/// world rebuilt from the observation) and `plan`. The in-process loop and
/// `ctrail serve` both run exactly this.
///
/// # Errors
/// When the planner refuses its input.
pub fn plan_cycle(
    config: &EpisodeConfig,
    planner: &mut Planner<EpisodeWorld>,
    backend: &mut dyn LlmBackend,
    observation: &Observation,
    cycle_number: u64,
    model: Option<EpisodeWorld>,
) -> Result<CycleRecord, EpisodeError> {
    // Before the LLM is asked: a synthetic one simulates the observation.
    observation
        .validate()
        .map_err(|e| EpisodeError::Planner(PlanError::<SimError>::Invalid(e).to_string()))?;
    let prompt = commonsense_prompt(observation, &config.core.relation);
    let neighbour_ids: Vec<u32> = observation.neighbours.iter().map(|n| n.id).collect();
    let start = Instant::now();
    let request = LlmRequest {
        prompt: &prompt,
        samples: config.samples,
        temperature: config.temperature,
        max_tokens: config.max_tokens,
        cycle: cycle_number,
        observation,
    };
    let cycle = backend.query(&request);
    let llm_time = start.elapsed();

    let start = Instant::now();
    let mut replies = Vec::with_capacity(cycle.answers.len());
    let mut answers: Vec<Option<Reply>> = Vec::with_capacity(cycle.answers.len());
    for answer in &cycle.answers {
        let parsed = answer.text.as_ref().ok().map(|text| {
            parse::parse_reply(
                text.as_bytes(),
                observation.ego.id,
                &neighbour_ids,
                &config.core.parse,
            )
        });
        answers.push(parsed.as_ref().and_then(|p| p.as_ref().ok().cloned()));
        replies.push(ReplyRecord {
            text: answer.text.clone(),
            parsed,
            latency_ms: ms(answer.latency),
        });
    }
    let recalled = match model {
        Some(world) => planner.recall_with_model(world, observation, &answers),
        None => planner.recall(observation, &answers),
    };
    let trust = recalled.map_err(|e| EpisodeError::Planner(e.to_string()))?;
    let recall_time = start.elapsed();

    let start = Instant::now();
    let plan = planner
        .plan(cycle.deadline_missed)
        .map_err(|e| EpisodeError::Planner(e.to_string()))?;
    let plan_time = start.elapsed();
    Ok(CycleRecord {
        prompt,
        replies,
        faults: cycle.faults,
        deadline_missed: cycle.deadline_missed,
        trust,
        plan,
        latency: Latency {
            llm_ms: ms(llm_time),
            recall_ms: ms(recall_time),
            plan_ms: ms(plan_time),
            update_ms: 0.0,
        },
    })
}

/// Runs one episode with `backend` answering; `on_step` sees each cycle as
/// it completes (for progress and tables).
///
/// # Errors
/// When the scene cannot be spawned or stepped, or the planner refuses its
/// input.
pub fn run_episode(
    config: &EpisodeConfig,
    backend: &mut dyn LlmBackend,
    mut on_step: impl FnMut(&StepRecord),
) -> Result<EpisodeLog, EpisodeError> {
    let mut steps = Vec::new();
    let (initial, score, fault) = drive(config, backend, |record| {
        on_step(&record);
        steps.push(record);
    })?;
    Ok(EpisodeLog {
        config: config.clone(),
        backend: backend.name(),
        initial,
        steps,
        crashed: score.crashed,
        off_road: score.off_road,
        score,
        fault,
    })
}

/// [`run_episode`] that keeps no step: only the score (the evaluation's
/// episodes).
///
/// # Errors
/// As [`run_episode`].
pub fn score_episode(
    config: &EpisodeConfig,
    backend: &mut dyn LlmBackend,
) -> Result<EpisodeScore, EpisodeError> {
    drive(config, backend, |_| {}).map(|(_, score, _)| score)
}

/// The ego's position, speed and acceleration among `vehicles`.
fn ego_frame(vehicles: &[Vehicle], ego: usize) -> Option<([f32; 2], f32, f32)> {
    vehicles
        .get(ego)
        .map(|v| ([v.position.x, v.position.y], v.speed, v.action.acceleration))
}

/// The position of vehicle `id` among `vehicles`.
fn position_of(vehicles: &[Vehicle], id: u32) -> Option<[f32; 2]> {
    vehicles
        .iter()
        .find(|v| v.id == id)
        .map(|v| [v.position.x, v.position.y])
}

/// SPEC §9.2's reference from `world`'s state: the ego handed to the
/// IDM/MOBIL driver, its positions after each of `steps` policy steps.
///
/// # Errors
/// When the world has no ego.
pub fn reference_forecast(world: &EpisodeWorld, steps: usize) -> Result<Path, SimError> {
    let id = world.ego().map(|e| e.id).ok_or(SimError::NoEgo)?;
    let mut reference = reference_world(world)?;
    let mut path = Path::new();
    for _ in 0..steps.min(path.capacity()) {
        reference_step(&mut reference);
        let Some(p) = position_of(reference.vehicles(), id) else {
            break;
        };
        let _ = path.push(p);
    }
    Ok(path)
}

/// highway-env's `has_arrived` for the ego at the end, where the scenario
/// has a goal (intersection); `None` elsewhere.
fn arrived(world: &EpisodeWorld) -> Option<bool> {
    match (world.rules(), world.ego()) {
        (Rules::Intersection(r), Some(ego)) => Some(has_arrived(world.road(), ego, r)),
        (Rules::Intersection(_), None) => Some(false),
        _ => None,
    }
}

/// The closed loop itself: every step plan (or the baseline's action),
/// score the cycle against the reference's forecast, act, update; `keep`
/// takes each planned step's record. Returns the initial observation, the
/// score and, after a crash of the ego, who caused it.
fn drive(
    config: &EpisodeConfig,
    backend: &mut dyn LlmBackend,
    mut keep: impl FnMut(StepRecord),
) -> Result<(Observation, EpisodeScore, Option<CrashFault>), EpisodeError> {
    if config.driver == EgoDriver::Idm {
        return Err(EpisodeError::Driver(config.driver));
    }
    let mut world = spawn_world(config)?;
    let mut reference = reference_world(&world)?;
    let ego_index = world.ego_index().ok_or(SimError::NoEgo)?;
    let ego_id = world.ego().map(|e| e.id).ok_or(SimError::NoEgo)?;
    let mut planner: Planner<EpisodeWorld> =
        Planner::new(config.core, config.ablation, config.seed);
    let initial: Observation = observe(&world, 0)?;
    let start = [initial.ego.x, initial.ego.y];
    let mut scorer = EpisodeScorer::new(&config.core.metrics, start);
    let mut odometer = Odometer::new(start);
    let dt = 1.0 / f32::from(world.config().policy_frequency.max(1));
    let mut observation = initial.clone();
    let mut faults: FaultTracker = FaultTracker::new();

    for step in 0..config.steps {
        let cycle = match config.driver {
            EgoDriver::Planner => {
                let model = match config.world_model {
                    WorldModelSource::Simulator => Some(world.clone()),
                    WorldModelSource::Observation => None,
                };
                Some(plan_cycle(
                    config,
                    &mut planner,
                    backend,
                    &observation,
                    u64::from(step),
                    model,
                )?)
            }
            EgoDriver::ConstantVelocity | EgoDriver::Idm => None,
        };
        let horizon = scorer.horizon().min((config.steps - step) as usize);
        let planned = match &cycle {
            Some(c) => planned_path(&c.plan),
            None => constant_velocity(&observation.ego, horizon, dt),
        };
        scorer.cycle(&planned, &reference_forecast(&world, horizon)?);
        if let Some(c) = &cycle {
            scorer.plan(&c.plan);
        }

        let action = cycle.as_ref().map_or(Action::Idle, |c| c.plan.action);
        faults.record(&world);
        let outcome = world.step_watched(action, |_, vehicles| {
            if let Some((p, speed, accel)) = ego_frame(vehicles, ego_index) {
                scorer.frame(p, speed, accel);
            }
        })?;
        reference_step_watched(&mut reference, |vehicles| {
            if let Some(p) = position_of(vehicles, ego_id) {
                odometer.frame(p);
            }
        });
        scorer.step(outcome.reward, outcome.crashed, outcome.on_road);
        let next: Observation = observe(&world, u64::from(step) + 1)?;
        if let Some(mut cycle) = cycle {
            let start = Instant::now();
            let update = planner
                .update(&next, outcome.reward)
                .map_err(|e| EpisodeError::Planner(e.to_string()))?;
            cycle.latency.update_ms = ms(start.elapsed());
            let ego = [next.ego.x, next.ego.y];
            keep(StepRecord {
                step,
                observation,
                cycle,
                reward: outcome.reward,
                update,
                crashed: outcome.crashed,
                on_road: outcome.on_road,
                ego,
                reference: position_of(reference.vehicles(), ego_id).unwrap_or(ego),
            });
        }
        observation = next;
        if ends_episode(&outcome) {
            break;
        }
    }
    let fault = scorer
        .crashed()
        .then(|| faults.judge(&world, &config.core.shield.rss));
    scorer.fault(fault.is_some_and(|f| f.ego_at_fault));
    let score = scorer
        .finish(config.seed, odometer.distance, arrived(&world))
        .map_err(|_| EpisodeError::Sim(SimError::NonFinite))?;
    Ok((initial, score, fault))
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}
