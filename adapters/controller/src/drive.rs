//! The vehicle's episode: each policy step publish the observation, then
//! run the step's frames, commanding at every control tick
//! ([`crate::tick`]) whatever plan the [`PlanTracker`] says is new.
//! Every observation carries the episode's id; only plans that carry it
//! back count.
//!
//! Two modes:
//! - **lock-step**: before a step the controller waits (up to
//!   `plan_timeout`) for the plan answering this step's observation, so
//!   it is applied at tick 0 = frame 0, as `ctrail run` applies it, and
//!   the two-process episode equals the in-process one bit for bit. Time
//!   does not pace the steps: they run as fast as the plans come. The
//!   vehicle stands still while it waits, so plans age on the simulated
//!   clock (a plan applied at tick 0 is 0 ms old, and goes stale only
//!   when a step runs without its own plan): how loaded the machine is
//!   changes the wall time a step waited (`waited_ms`), not the episode.
//! - **real-time**: steps are paced by the wall clock (one every
//!   `period`, ticks `period / 10` apart); the controller never waits for
//!   a plan. A plan is applied at the first tick after it arrives; with
//!   none, the vehicle keeps the last one's targets, marked stale past
//!   `stale_after` on the wall clock.

use crate::record::{AppliedPlan, EgoState, Ending, EpisodeResult, Received, StepResult};
use crate::tick::TickClock;
use crate::tracker::{Offer, PlanTracker, TickEvent};
use ctrail_core::observation::{Observation, Scenario};
use ctrail_core::sim::planning::observe;
use ctrail_core::sim::setup::{SceneConfig, spawn_scene};
use ctrail_core::sim::{SimError, World};
use ctrail_ipc::link::{self, Link, OBSERVATION_SERVICE, PlanSubscriber};
use ctrail_ipc::{IpcError, MsgError, ObservationMsg, Stop};
use std::fmt;
use std::time::{Duration, Instant};

/// Whether steps wait for their plan or follow the clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Wait for the plan of each observation (exact, not paced).
    Lockstep,
    /// Paced by the wall clock; never wait for a plan.
    Realtime,
}

impl Mode {
    /// The name used in the output.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}

/// How the controller drives.
#[derive(Clone, Debug)]
pub struct DriveConfig {
    /// The scenario.
    pub scenario: Scenario,
    /// The scene's seed (as `ctrail run --seed`).
    pub seed: u64,
    /// The scene's density and width (`ctrail run`'s default: seen).
    pub scene: SceneConfig,
    /// Policy steps at most.
    pub steps: u32,
    /// The episode's id, in every observation.
    pub episode: u64,
    /// Lock-step or real-time.
    pub mode: Mode,
    /// Real-time: wall time of one policy step.
    pub period: Duration,
    /// Lock-step: longest wait for a plan before stepping without it.
    pub plan_timeout: Duration,
    /// Lock-step: longest wait for a planner to subscribe at the start.
    pub connect_timeout: Duration,
    /// A plan older than this is marked stale.
    pub stale_after: Duration,
    /// Keep stepping after a crash or the scenario's end (a soak test of
    /// the link, not a driving episode).
    pub run_past_end: bool,
}

/// Why the episode could not run.
#[derive(Debug)]
pub enum DriveError {
    /// The scene could not be built or stepped.
    Sim(SimError),
    /// iceoryx2 failed.
    Ipc(IpcError),
    /// An observation does not fit its message.
    Msg(MsgError),
    /// Lock-step: no planner subscribed within the connect timeout.
    NoPlanner(Duration),
}

impl fmt::Display for DriveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DriveError::Sim(e) => write!(f, "simulator: {e}"),
            DriveError::Ipc(e) => write!(f, "{e}"),
            DriveError::Msg(e) => write!(f, "observation message: {e}"),
            DriveError::NoPlanner(t) => write!(
                f,
                "no planner subscribed to {OBSERVATION_SERVICE} within {} ms (is `ctrail serve` running with the same --ipc-prefix?)",
                t.as_millis()
            ),
        }
    }
}

impl std::error::Error for DriveError {}

impl From<SimError> for DriveError {
    fn from(e: SimError) -> Self {
        DriveError::Sim(e)
    }
}

impl From<MsgError> for DriveError {
    fn from(e: MsgError) -> Self {
        DriveError::Msg(e)
    }
}

impl From<IpcError> for DriveError {
    fn from(e: IpcError) -> Self {
        DriveError::Ipc(e)
    }
}

/// A lock-step controller re-sends an unanswered observation this often,
/// in case the planner missed it (the planner answers a repeat with the
/// same plan, without searching again).
const RESEND: Duration = Duration::from_secs(2);
/// Sleep while waiting for a plan or a tick.
const POLL: Duration = Duration::from_micros(200);
/// Longest single sleep, so a signal is seen promptly.
const SLICE: Duration = Duration::from_millis(20);

/// The clock plans age on ([`PlanTracker`]): the wall clock since the
/// episode began in real time, the simulated clock in lock-step.
struct AgeClock {
    mode: Mode,
    start: Instant,
    /// Simulated time of one policy step.
    step: Duration,
    ticks_per_step: u16,
}

impl AgeClock {
    /// The time at control tick `tick` of policy step `step`.
    fn at(&self, step: u32, tick: u16) -> Duration {
        match self.mode {
            Mode::Realtime => self.start.elapsed(),
            Mode::Lockstep => {
                self.step.saturating_mul(step)
                    + self.step.saturating_mul(u32::from(tick))
                        / u32::from(self.ticks_per_step.max(1))
            }
        }
    }
}

/// What the controller needs at each tick.
struct Ports<'a> {
    link: &'a Link,
    plans: &'a PlanSubscriber,
    tracker: PlanTracker,
    received: Vec<Received>,
}

impl Ports<'_> {
    /// Takes every plan waiting.
    fn take_plans(&mut self, say: &mut dyn FnMut(String)) -> Result<(), IpcError> {
        let mut arrived = Vec::new();
        link::drain(self.plans, |m| arrived.push(m))?;
        for m in arrived {
            let mut refusal = None;
            let taken_as = match self.tracker.offer(m) {
                Ok(Offer::Accepted) => "accepted",
                Ok(Offer::Old) => "old",
                Ok(Offer::Foreign) => "foreign",
                Ok(Offer::Refused(r)) => {
                    say(format!(
                        "refused  observation {} by the planner: {r}; keeping the plan in force",
                        m.observation
                    ));
                    refusal = Some(r.to_string());
                    "refused"
                }
                Err(e) => {
                    say(format!("plan     {} unreadable: {e}", m.sequence));
                    "invalid"
                }
            };
            self.received.push(Received {
                episode: m.episode,
                sequence: m.sequence,
                observation: m.observation,
                taken_as,
                refusal,
            });
        }
        Ok(())
    }

    /// Sleeps until `until`, in slices, or returns the signal that came.
    fn sleep_until(&self, until: Instant) -> Result<(), Stop> {
        loop {
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(());
            }
            self.link.wait(left.min(SLICE))?;
        }
    }
}

/// Runs the episode; `say` gets one line per event.
///
/// # Errors
/// When the scene cannot be built or stepped, iceoryx2 fails, or (lock-
/// step) no planner subscribes in time.
pub fn drive(
    link: &Link,
    config: &DriveConfig,
    mut say: impl FnMut(String),
) -> Result<EpisodeResult, DriveError> {
    let mut world: World = spawn_scene(config.scenario, &config.scene, config.seed)?;
    let clock = TickClock::new(
        world.config().frames_per_step(),
        world.config().policy_frequency,
    );
    let publisher = link.observation_publisher()?;
    let plans = link.plan_subscriber()?;
    let mut ports = Ports {
        link,
        plans: &plans,
        tracker: PlanTracker::new(config.episode, config.stale_after),
        received: Vec::new(),
    };
    let start = Instant::now();
    let ages = AgeClock {
        mode: config.mode,
        start,
        step: Duration::from_secs(1) / u32::from(world.config().policy_frequency.max(1)),
        ticks_per_step: clock.ticks_per_step(),
    };
    let mut observation: Observation = observe(&world, 0)?;
    let initial_ego = EgoState::from(&observation.ego);
    let mut steps = Vec::new();
    let mut reward = None;
    let mut ended = Ending::Steps;

    if config.mode == Mode::Lockstep {
        while link.observation_subscribers() == 0 {
            if start.elapsed() > config.connect_timeout {
                return Err(DriveError::NoPlanner(config.connect_timeout));
            }
            if link.wait(POLL).is_err() {
                ended = Ending::Signal;
                break;
            }
        }
    }

    'episode: for step in 0..config.steps {
        if ended == Ending::Signal {
            break;
        }
        let sequence = u64::from(step);
        let step_start = match config.mode {
            Mode::Lockstep => Instant::now(),
            Mode::Realtime => start + config.period.saturating_mul(step),
        };
        if config.mode == Mode::Realtime && ports.sleep_until(step_start).is_err() {
            ended = Ending::Signal;
            break;
        }
        let published_at = Instant::now();
        let stamp = u64::try_from(published_at.duration_since(start).as_nanos()).unwrap_or(0);
        let msg = ObservationMsg::new(config.episode, &observation, stamp, reward)?;
        ports.tracker.published(sequence, ages.at(step, 0));
        link::publish(&publisher, msg)?;

        let mut timed_out = false;
        if config.mode == Mode::Lockstep {
            let mut last_sent = Instant::now();
            loop {
                ports.take_plans(&mut say)?;
                if ports.tracker.has_answer_to(sequence) {
                    break;
                }
                if published_at.elapsed() > config.plan_timeout {
                    timed_out = true;
                    say(format!(
                        "timeout  no plan for observation {sequence} within {} ms; keeping the last plan",
                        config.plan_timeout.as_millis()
                    ));
                    break;
                }
                // A planner that (re)started since is handed the
                // observation from the history when it connects.
                link::connect(&publisher)?;
                if last_sent.elapsed() > RESEND {
                    link::publish(&publisher, msg)?;
                    last_sent = Instant::now();
                }
                if link.wait(POLL).is_err() {
                    ended = Ending::Signal;
                    break 'episode;
                }
            }
        }
        let waited = match config.mode {
            Mode::Lockstep => published_at.elapsed(),
            Mode::Realtime => Duration::ZERO,
        };

        let mut applied = Vec::new();
        let mut stale = false;
        let mut failure: Option<IpcError> = None;
        let mut stop = false;
        let tick_period = config.period / u32::from(clock.ticks_per_step());
        let outcome = world.step_commanded(|frame| {
            let tick = clock.tick_at(frame)?;
            if failure.is_some() {
                return None;
            }
            if config.mode == Mode::Realtime
                && !stop
                && ports
                    .sleep_until(step_start + tick_period * u32::from(tick))
                    .is_err()
            {
                stop = true;
            }
            // A planner that (re)started since the step began is handed
            // this step's observation from the history when it connects.
            if let Err(e) = link::connect(&publisher).and_then(|()| ports.take_plans(&mut say)) {
                failure = Some(e);
                return None;
            }
            let command = match ports.tracker.tick(ages.at(step, tick)) {
                Some(TickEvent::Applied {
                    plan,
                    sequence: plan_sequence,
                    age,
                    resumed,
                }) => {
                    let age_ms = age.as_secs_f64() * 1e3;
                    let wait = match config.mode {
                        Mode::Lockstep => format!(" (waited {:.1} ms)", waited.as_secs_f64() * 1e3),
                        Mode::Realtime => String::new(),
                    };
                    say(format!(
                        "{}  step {step:>3} tick {tick}: plan {plan_sequence} (obs {}) {} applied, age {age_ms:.1} ms{wait}",
                        if resumed { "resumed" } else { "apply  " },
                        plan.observation,
                        plan.action.name(),
                    ));
                    let action = plan.action;
                    applied.push(AppliedPlan {
                        sequence: plan_sequence,
                        observation: plan.observation,
                        tick,
                        age_ms,
                        plan: *plan,
                    });
                    Some(action)
                }
                Some(TickEvent::BecameStale {
                    sequence: plan_sequence,
                    age,
                }) => {
                    say(format!(
                        "stale    step {step:>3} tick {tick}: plan {plan_sequence} is {:.1} ms old (> {} ms); keeping its lane and speed targets",
                        age.as_secs_f64() * 1e3,
                        config.stale_after.as_millis()
                    ));
                    None
                }
                None => None,
            };
            stale |= ports.tracker.current().is_some_and(|c| c.stale);
            command
        })?;
        if let Some(e) = failure {
            return Err(DriveError::Ipc(e));
        }
        let next: Observation = observe(&world, sequence + 1)?;
        let action = applied
            .first()
            .filter(|a| a.tick == 0)
            .map(|a| a.plan.action);
        steps.push(StepResult {
            step,
            action,
            applied,
            plan_in_force: ports.tracker.current().map(|c| c.msg.sequence),
            stale,
            timed_out,
            waited_ms: waited.as_secs_f64() * 1e3,
            refused: ports.tracker.refused(sequence),
            reward: outcome.reward,
            crashed: outcome.crashed,
            on_road: outcome.on_road,
            ego: EgoState::from(&next.ego),
        });
        reward = Some(outcome.reward);
        observation = next;
        if stop {
            ended = Ending::Signal;
            break;
        }
        if outcome.ends_episode() && !config.run_past_end {
            ended = Ending::Terminated;
            break;
        }
    }
    Ok(EpisodeResult {
        scenario: config.scenario,
        seed: config.seed,
        episode: config.episode,
        mode: config.mode.name(),
        steps_asked: config.steps,
        initial_ego,
        steps,
        plans_received: ports.received,
        ended,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tracker::{TickEvent, tests};

    #[test]
    fn lockstep_ages_on_the_simulated_clock_so_waiting_ages_nothing() {
        let ages = AgeClock {
            mode: Mode::Lockstep,
            // However long ago the episode began on the wall clock.
            start: Instant::now() - Duration::from_secs(3600),
            step: Duration::from_secs(1),
            ticks_per_step: 10,
        };
        let ms = Duration::from_millis;
        assert_eq!(ages.at(0, 0), Duration::ZERO);
        assert_eq!(ages.at(3, 0), ms(3000));
        assert_eq!(ages.at(3, 9), ms(3900));
        // A plan applied at tick 0 of its step is fresh and stays so for
        // the step; a step that runs without its own plan ages the last.
        let mut t = PlanTracker::new(tests::EPISODE, ms(1500));
        t.published(0, ages.at(0, 0));
        let plan = tests::msg(0, 0, ctrail_core::Action::Idle);
        assert!(t.offer(plan).is_ok());
        assert!(matches!(
            t.tick(ages.at(0, 0)),
            Some(TickEvent::Applied { age, .. }) if age.is_zero()
        ));
        assert!((1..10).all(|k| t.tick(ages.at(0, k)).is_none()));
        t.published(1, ages.at(1, 0));
        assert!((0..6).all(|k| t.tick(ages.at(1, k)).is_none()));
        assert!(matches!(
            t.tick(ages.at(1, 6)),
            Some(TickEvent::BecameStale { age, .. }) if age == ms(1600)
        ));
    }

    #[test]
    fn realtime_ages_on_the_wall_clock() {
        let ages = AgeClock {
            mode: Mode::Realtime,
            start: Instant::now() - Duration::from_secs(5),
            step: Duration::from_secs(1),
            ticks_per_step: 10,
        };
        assert!(ages.at(0, 0) >= Duration::from_secs(5));
    }
}
