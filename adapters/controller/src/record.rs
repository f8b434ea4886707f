//! The episode as the controller saw it, written as JSON for tests and
//! for comparison with `ctrail run`'s `run.json` (same action names, same
//! `Plan` fields, the ego's state after each step).

use ctrail_core::Action;
use ctrail_core::observation::{Scenario, VehicleObservation};
use ctrail_core::planner::Plan;
use serde::Serialize;

/// The ego's state, as observed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EgoState {
    /// Position along the road, m.
    pub x: f32,
    /// Lateral position, m.
    pub y: f32,
    /// Heading, rad.
    pub heading: f32,
    /// Speed, m/s.
    pub speed: f32,
    /// Lane index.
    pub lane: i32,
}

impl From<&VehicleObservation> for EgoState {
    fn from(v: &VehicleObservation) -> Self {
        EgoState {
            x: v.x,
            y: v.y,
            heading: v.heading,
            speed: v.speed,
            lane: v.lane,
        }
    }
}

/// A plan applied during a step.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AppliedPlan {
    /// The planner's sequence number of the plan.
    pub sequence: u64,
    /// The observation it answers.
    pub observation: u64,
    /// The control tick (0–9) it was applied at.
    pub tick: u16,
    /// Its age when applied, ms, since the observation it answers was
    /// published: on the wall clock in real time, on the simulated clock
    /// in lock-step (0 at tick 0; the wait is `StepResult::waited_ms`).
    pub age_ms: f64,
    /// The plan.
    pub plan: Plan,
}

/// One policy step.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepResult {
    /// The step, and the sequence number of the observation published at
    /// its start.
    pub step: u32,
    /// The meta-action applied at frame 0 (tick 0), if a plan was applied
    /// there: what `ctrail run` executes for the step.
    pub action: Option<Action>,
    /// Plans applied in this step, in order.
    pub applied: Vec<AppliedPlan>,
    /// Sequence number of the plan in force at the step's end.
    pub plan_in_force: Option<u64>,
    /// Whether the plan in force was stale at any tick of the step (in
    /// lock-step on the simulated clock: only after a step without its
    /// own plan).
    pub stale: bool,
    /// Lock-step: no plan for this step's observation came in time.
    pub timed_out: bool,
    /// Lock-step: wall time the step waited for its plan, ms (0 in real
    /// time, which never waits).
    pub waited_ms: f64,
    /// The planner refused this step's observation (the plan in force
    /// stayed).
    pub refused: bool,
    /// The step's reward in `[0, 1]`.
    pub reward: f32,
    /// Whether the ego crashed in this step.
    pub crashed: bool,
    /// Whether the ego is on the road after it.
    pub on_road: bool,
    /// The ego after the step.
    pub ego: EgoState,
}

/// A plan message as received.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Received {
    /// The episode it answers.
    pub episode: u64,
    /// The planner's sequence number.
    pub sequence: u64,
    /// The observation it answers.
    pub observation: u64,
    /// `accepted`, `old` (already answered), `foreign` (another episode's,
    /// or an observation never published here), `refused` (no plan for
    /// one of ours) or `invalid`.
    pub taken_as: &'static str,
    /// Why the planner refused it, when it did.
    pub refusal: Option<String>,
}

/// Why the episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Ending {
    /// All the steps asked for ran.
    Steps,
    /// The scenario ended it (crash, goal or time limit).
    Terminated,
    /// SIGINT or SIGTERM.
    Signal,
}

/// The whole episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeResult {
    /// The scenario.
    pub scenario: Scenario,
    /// The scene's seed.
    pub seed: u64,
    /// The episode's id, in every observation published.
    pub episode: u64,
    /// `lockstep` or `realtime`.
    pub mode: &'static str,
    /// Steps asked for.
    pub steps_asked: u32,
    /// The ego before the first step.
    pub initial_ego: EgoState,
    /// Every step run.
    pub steps: Vec<StepResult>,
    /// Every plan received, in order of arrival.
    pub plans_received: Vec<Received>,
    /// Why it ended.
    pub ended: Ending,
}
