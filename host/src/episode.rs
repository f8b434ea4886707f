//! The closed loop of C-TRAIL on the compact simulator (paper Algorithm 1):
//! each step observe, recall (prompt, `M` answers, parse, trust), plan,
//! act, update — and, beside it, the reference driver of SPEC §9 from the
//! same initial state, for ADE, FDE and success.

use crate::llm::{LlmBackend, LlmFault, LlmRequest};
use crate::prompt::commonsense_prompt;
use ctrail_core::Config;
use ctrail_core::metrics::{Displacement, MetricsConfig};
use ctrail_core::observation::{Observation, Scenario};
use ctrail_core::parse::{self, Reply};
use ctrail_core::planner::{Ablation, Plan, PlanError, Planner, TrustReport, UpdateReport};
use ctrail_core::sim::planning::{observe, reference_step, reference_world};
use ctrail_core::sim::setup::{SceneConfig, spawn_scene};
use ctrail_core::sim::{SimError, StepOutcome, World};
use serde::Serialize;
use std::fmt;
use std::time::{Duration, Instant};

/// The world every episode runs in (32 vehicles, 32 lanes).
pub type EpisodeWorld = World;

/// What an episode runs.
#[derive(Clone, Debug, Serialize)]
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
}

/// Where the planner's world model comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize)]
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
        }
    }
}

/// Why an episode could not run.
#[derive(Debug)]
pub enum EpisodeError {
    /// The scene could not be built or stepped.
    Sim(SimError),
    /// The planner refused its input.
    Planner(String),
}

impl fmt::Display for EpisodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EpisodeError::Sim(e) => write!(f, "simulator: {e}"),
            EpisodeError::Planner(e) => write!(f, "planner: {e}"),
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
    /// Every step.
    pub steps: Vec<StepRecord>,
    /// Whether the ego crashed.
    pub crashed: bool,
    /// Whether the ego left the road.
    pub off_road: bool,
    /// ADE against the reference driver, m (SPEC §9).
    pub ade: Option<f32>,
    /// FDE against the reference driver, m.
    pub fde: Option<f32>,
    /// Success (SPEC §9).
    pub success: Option<bool>,
}

impl EpisodeLog {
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

/// Whether an episode ends after a step with this outcome.
#[must_use]
pub fn ends_episode(outcome: &StepOutcome) -> bool {
    outcome.terminated || outcome.truncated || outcome.crashed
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
pub fn run_episode(
    config: &EpisodeConfig,
    backend: &mut dyn LlmBackend,
    mut on_step: impl FnMut(&StepRecord),
) -> Result<EpisodeLog, EpisodeError> {
    let mut world = spawn_world(config)?;
    let mut reference = reference_world(&world)?;
    let ego_id = world.ego().map(|e| e.id).ok_or(SimError::NoEgo)?;
    let mut planner: Planner<EpisodeWorld> =
        Planner::new(config.core, config.ablation, config.seed);
    let initial: Observation = observe(&world, 0)?;
    let mut observation = initial.clone();
    let mut steps = Vec::new();
    let mut displacement = Displacement::new();
    let (mut crashed, mut off_road) = (false, false);

    for step in 0..config.steps {
        let model = match config.world_model {
            WorldModelSource::Simulator => Some(world.clone()),
            WorldModelSource::Observation => None,
        };
        let mut cycle = plan_cycle(
            config,
            &mut planner,
            backend,
            &observation,
            u64::from(step),
            model,
        )?;

        let outcome = world.step(cycle.plan.action)?;
        reference_step(&mut reference);
        let next: Observation = observe(&world, u64::from(step) + 1)?;

        let start = Instant::now();
        let update = planner
            .update(&next, outcome.reward)
            .map_err(|e| EpisodeError::Planner(e.to_string()))?;
        cycle.latency.update_ms = ms(start.elapsed());

        let ego = [next.ego.x, next.ego.y];
        let reference_ego = reference
            .vehicles()
            .iter()
            .find(|v| v.id == ego_id)
            .map_or(ego, |v| [v.position.x, v.position.y]);
        if displacement.push(ego, reference_ego).is_err() {
            return Err(EpisodeError::Sim(SimError::NonFinite));
        }
        crashed |= outcome.crashed;
        off_road |= !outcome.on_road;
        let record = StepRecord {
            step,
            observation: observation.clone(),
            cycle,
            reward: outcome.reward,
            update,
            crashed: outcome.crashed,
            on_road: outcome.on_road,
            ego,
            reference: reference_ego,
        };
        on_step(&record);
        steps.push(record);
        observation = next;
        if ends_episode(&outcome) {
            break;
        }
    }
    let (ade, fde, success) = score(&displacement, crashed, off_road, &config.core.metrics);
    Ok(EpisodeLog {
        config: config.clone(),
        backend: backend.name(),
        initial,
        steps,
        crashed,
        off_road,
        ade,
        fde,
        success,
    })
}

/// ADE, FDE and success of an episode (SPEC §9) under the configured
/// `metrics` (its δ), each `None` when the episode has no step.
#[must_use]
pub fn score(
    displacement: &Displacement,
    crashed: bool,
    off_road: bool,
    metrics: &MetricsConfig,
) -> (Option<f32>, Option<f32>, Option<bool>) {
    (
        displacement.ade().ok(),
        displacement.fde().ok(),
        displacement.success(crashed, off_road, metrics).ok(),
    )
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}
