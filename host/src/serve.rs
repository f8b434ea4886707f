//! The planner as a process (`ctrail serve`): for each new observation
//! that arrives on `ctrail/observation`, `update` with the reward of the
//! step that led to it, then recall and plan ([`plan_cycle`], the very
//! cycle of the in-process loop), and publish the plan on `ctrail/plan`.
//!
//! - One planner per episode: an observation whose sequence number does
//!   not follow the last one answered starts a fresh planner with the
//!   configured seed, so a two-process episode equals the in-process one.
//! - The same observation again (a controller that re-sent it after a
//!   timeout) gets the same plan again, not a new search: a search draws
//!   from the planner's RNG, and a second draw would change every later
//!   plan.
//! - Only the newest waiting observation is answered; older ones are
//!   stale by the time the planner is free.
//! - With no controller connected the loop idles, looking for dead nodes
//!   every [`ServeConfig::housekeeping`] (a killed controller's publisher
//!   stays registered until someone removes it).

use crate::episode::{CycleRecord, EpisodeConfig, EpisodeError, EpisodeWorld, plan_cycle};
use crate::llm::LlmBackend;
use ctrail_core::planner::Planner;
use ctrail_ipc::link::{self, Link};
use ctrail_ipc::{IpcError, MsgError, ObservationMsg, PlanMsg, Stop};
use std::fmt;
use std::time::{Duration, Instant};

/// How `ctrail serve` runs.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    /// The planner's configuration (its world model is always the
    /// observation: the planner has nothing else).
    pub episode: EpisodeConfig,
    /// Sleep between looks at the observation service.
    pub poll: Duration,
    /// How often to look for dead nodes and count controllers.
    pub housekeeping: Duration,
    /// Exit after this long without a controller (`None`: wait forever).
    pub exit_when_idle: Option<Duration>,
}

/// What the loop reports as it goes.
#[derive(Debug)]
pub enum ServeEvent<'a> {
    /// No controller publishes observations (reported once per idle spell).
    Idle,
    /// A controller publishes observations again.
    Connected,
    /// Resources of dead nodes were removed.
    RemovedDeadNodes(u64),
    /// A fresh planner for an episode starting at this observation.
    NewEpisode(u64),
    /// An observation was answered.
    Planned {
        /// The cycle's trust, plan and latencies.
        cycle: &'a CycleRecord,
        /// What was published.
        msg: &'a PlanMsg,
        /// Subscribers it reached.
        reached: usize,
    },
    /// An observation already answered came again; its plan was re-sent.
    Resent(u64),
    /// An observation was not answered.
    Skipped {
        /// Its sequence number.
        sequence: u64,
        /// Why.
        why: SkipReason,
    },
}

/// Why an observation was not answered.
#[derive(Debug)]
pub enum SkipReason {
    /// Its bytes are not a valid observation.
    Malformed(MsgError),
    /// The planner refused it (non-finite numbers, a world it cannot build).
    Planner(EpisodeError),
}

impl fmt::Display for SkipReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SkipReason::Malformed(e) => write!(f, "malformed observation: {e}"),
            SkipReason::Planner(e) => write!(f, "{e}"),
        }
    }
}

/// Why the loop ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ServeEnd {
    /// A signal asked it to.
    Signal(Stop),
    /// No controller for [`ServeConfig::exit_when_idle`].
    Idle,
}

/// One episode's planner and what it answered last.
struct Episode {
    planner: Planner<EpisodeWorld>,
    last: ObservationMsg,
    plan: PlanMsg,
}

/// Serves plans over `link` until a signal (or the idle limit) stops it.
///
/// # Errors
/// When the plan publisher cannot be created or a receive or send fails
/// (a full queue is not an error: the oldest sample makes room).
pub fn serve(
    link: &Link,
    config: &ServeConfig,
    backend: &mut dyn LlmBackend,
    mut on_event: impl FnMut(ServeEvent<'_>),
) -> Result<ServeEnd, IpcError> {
    let observations = link.observation_subscriber()?;
    let plans = link.plan_publisher()?;
    let mut episode: Option<Episode> = None;
    let mut published = 0u64;
    let mut connected: Option<bool> = None;
    let mut idle_since = Instant::now();
    let mut last_housekeeping: Option<Instant> = None;
    loop {
        if let Err(stop) = link.wait(config.poll) {
            return Ok(ServeEnd::Signal(stop));
        }
        if last_housekeeping.is_none_or(|t| t.elapsed() >= config.housekeeping) {
            last_housekeeping = Some(Instant::now());
            let removed = link.cleanup_dead_nodes();
            if removed > 0 {
                on_event(ServeEvent::RemovedDeadNodes(removed));
            }
            let now = link.observation_publishers() > 0;
            if connected != Some(now) {
                on_event(if now {
                    ServeEvent::Connected
                } else {
                    ServeEvent::Idle
                });
                connected = Some(now);
                idle_since = Instant::now();
            }
            if !now
                && config
                    .exit_when_idle
                    .is_some_and(|d| idle_since.elapsed() >= d)
            {
                return Ok(ServeEnd::Idle);
            }
        }
        let mut newest: Option<(ObservationMsg, Instant)> = None;
        link::drain(&observations, |m| newest = Some((m, Instant::now())))?;
        let Some((msg, received)) = newest else {
            continue;
        };
        if connected != Some(true) {
            on_event(ServeEvent::Connected);
            connected = Some(true);
        }
        if let Some(e) = &episode
            && e.last == msg
        {
            link::publish(&plans, e.plan)?;
            on_event(ServeEvent::Resent(msg.sequence));
            continue;
        }
        let (observation, reward) = match msg
            .observation()
            .and_then(|o| Ok((o, msg.previous_reward()?)))
        {
            Ok(parsed) => parsed,
            Err(e) => {
                on_event(ServeEvent::Skipped {
                    sequence: msg.sequence,
                    why: SkipReason::Malformed(e),
                });
                continue;
            }
        };
        let follows = episode
            .as_ref()
            .is_some_and(|e| msg.sequence > e.last.sequence);
        let (mut planner, previous) = match episode.take() {
            Some(e) if follows => (e.planner, Some((e.last, e.plan))),
            _ => {
                on_event(ServeEvent::NewEpisode(msg.sequence));
                let fresh = Planner::new(
                    config.episode.core,
                    config.episode.ablation,
                    config.episode.seed,
                );
                (fresh, None)
            }
        };
        let answered = answer(
            &config.episode,
            &mut planner,
            backend,
            &observation,
            reward.filter(|_| follows),
        );
        match answered {
            Ok(cycle) => {
                let plan = PlanMsg::new(
                    &cycle.plan,
                    published,
                    received.elapsed(),
                    cycle.deadline_missed,
                );
                let reached = link::publish(&plans, plan)?;
                published += 1;
                on_event(ServeEvent::Planned {
                    cycle: &cycle,
                    msg: &plan,
                    reached,
                });
                episode = Some(Episode {
                    planner,
                    last: msg,
                    plan,
                });
            }
            Err(why) => {
                on_event(ServeEvent::Skipped {
                    sequence: msg.sequence,
                    why: SkipReason::Planner(why),
                });
                // The episode goes on with the plan it had.
                episode = previous.map(|(last, plan)| Episode {
                    planner,
                    last,
                    plan,
                });
            }
        }
    }
}

/// `update` with the reward that led to `observation` (when this planner
/// planned the step before), then one cycle of recall and plan. Every
/// transport of the planner answers an observation with this.
///
/// # Errors
/// When the planner refuses the observation.
pub fn answer(
    config: &EpisodeConfig,
    planner: &mut Planner<EpisodeWorld>,
    backend: &mut dyn LlmBackend,
    observation: &ctrail_core::observation::Observation,
    reward: Option<f32>,
) -> Result<CycleRecord, EpisodeError> {
    if let Some(reward) = reward {
        planner
            .update(observation, reward)
            .map_err(|e| EpisodeError::Planner(e.to_string()))?;
    }
    plan_cycle(
        config,
        planner,
        backend,
        observation,
        observation.sequence,
        None,
    )
}
