//! The planner as a process (`ctrail serve`): every observation that
//! arrives on `ctrail/observation` is answered on `ctrail/plan` by a
//! [`PlanMsg`] carrying its episode id, its sequence number and a status —
//! planned, resent or refused with a reason code and the field it is about
//! (`docs/ipc.md` is the interface control document).
//!
//! - **Episodes** are the controller's: the planner keeps one planner (and
//!   its trust) per episode id. A new id gets a fresh planner with the
//!   configured seed, so a two-process episode equals the in-process one;
//!   the same id continues it, `update` with the reward of the step that
//!   led to the observation, then recall and plan ([`plan_cycle`], the
//!   very cycle of the in-process loop). Within an episode sequence
//!   numbers only go up: one below the last answered is refused.
//! - The same observation again (a controller that re-sent it after a
//!   timeout) gets the same plan again, marked resent, not a new search: a
//!   search draws from the planner's RNG, and a second draw would change
//!   every later plan.
//! - A refusal changes nothing: the episode goes on with the planner it
//!   had. Everything the message or the planner can refuse is checked
//!   before the planner is touched.
//! - Only the newest waiting observation is planned for; older ones still
//!   waiting are refused as superseded (they are stale by the time the
//!   planner is free; a copy of one already answered, a controller's
//!   re-send, needs no second answer), so every observation received gets
//!   an answer in the
//!   same turn of the loop, one poll period after it arrived at most (plus
//!   the planning of the one before, if the planner was busy).
//! - With no controller connected the loop idles, looking for dead nodes
//!   every [`ServeConfig::housekeeping`] (a killed controller's publisher
//!   stays registered until someone removes it).

use crate::episode::{CycleRecord, EpisodeConfig, EpisodeError, EpisodeWorld, plan_cycle};
use crate::llm::LlmBackend;
use ctrail_core::observation::Observation;
use ctrail_core::planner::{Planner, PlanningModel};
use ctrail_ipc::link::{self, Link, PlanPublisher, Poll};
use ctrail_ipc::{Field, IpcError, ObservationMsg, PlanMsg, Reason, Refusal, Stop};
use std::time::{Duration, Instant};

// The message holds what the planner's world holds: `ctrail-ipc` sizes
// its neighbour array from this type (compiles only while they agree).
const _: fn(EpisodeWorld) -> ctrail_ipc::msg::PlannerWorld = core::convert::identity;

/// How `ctrail serve` runs.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    /// The planner's configuration (its world model is always the
    /// observation: the planner has nothing else).
    pub episode: EpisodeConfig,
    /// How the loop waits between looks at the observation service.
    pub poll: Poll,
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
    /// A fresh planner for a new episode.
    NewEpisode {
        /// The episode's id.
        episode: u64,
        /// The observation it starts at.
        sequence: u64,
    },
    /// An observation was answered with a plan.
    Planned {
        /// The cycle's trust, plan and latencies.
        cycle: &'a CycleRecord,
        /// What was published.
        msg: &'a PlanMsg,
        /// Subscribers it reached.
        reached: usize,
    },
    /// An observation already answered came again; its plan was re-sent.
    Resent(&'a PlanMsg),
    /// An observation was refused.
    Refused {
        /// What was published.
        msg: &'a PlanMsg,
        /// Why, and about which field.
        refusal: Refusal,
        /// More for the log (the planner's own words, the bad value).
        detail: String,
    },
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
    id: u64,
    planner: Planner<EpisodeWorld>,
    /// The last observation answered with a plan, and that plan.
    last: Option<(ObservationMsg, PlanMsg)>,
}

/// What to do with an observation, decided before the planner is touched.
enum Verdict {
    /// Send this answer again (boxed: a plan message is 344 bytes).
    Resend(Box<PlanMsg>),
    /// Refuse it.
    Refuse(Refusal, String),
    /// Plan for it (boxed: a world and an observation are large).
    Plan(Box<Accepted>),
}

/// An observation the planner can plan for.
struct Accepted {
    observation: Observation,
    /// The reward of the step that led to it.
    reward: Option<f32>,
    /// The world built from it.
    model: EpisodeWorld,
}

/// The planner's side of the link: the episode in hand and the answers
/// published so far.
struct Server<'a> {
    config: &'a ServeConfig,
    plans: PlanPublisher,
    episode: Option<Episode>,
    published: u64,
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
    let mut server = Server {
        config,
        plans: link.plan_publisher()?,
        episode: None,
        published: 0,
    };
    let mut connected: Option<bool> = None;
    let mut idle_since = Instant::now();
    let mut last_housekeeping: Option<Instant> = None;
    loop {
        if let Err(stop) = link.pause(config.poll) {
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
        let mut arrived: Vec<(ObservationMsg, Instant)> = Vec::new();
        link::drain(&observations, |m| arrived.push((m, Instant::now())))?;
        let Some((&(newest, received), older)) = arrived.split_last() else {
            continue;
        };
        if connected != Some(true) {
            on_event(ServeEvent::Connected);
            connected = Some(true);
        }
        // An older copy of the newest is answered with it, and a copy of
        // the last observation answered (a controller's re-send) already
        // has its answer.
        let waiting: Vec<&(ObservationMsg, Instant)> = older
            .iter()
            .filter(|(m, _)| !m.same_as(&newest) && !server.answered(m))
            .collect();
        for (msg, at) in waiting {
            let refusal = Refusal::new(Reason::Superseded, Field::Sequence);
            let detail = format!(
                "observation {} arrived before it was answered",
                newest.sequence
            );
            server.refuse(msg, *at, refusal, detail, &mut on_event)?;
        }
        server.answer(&newest, received, backend, &mut on_event)?;
    }
}

impl Server<'_> {
    /// Whether `msg` is the observation last answered with a plan.
    fn answered(&self, msg: &ObservationMsg) -> bool {
        self.episode
            .as_ref()
            .and_then(|e| e.last.as_ref())
            .is_some_and(|(seen, _)| seen.same_as(msg))
    }

    /// Answers `msg`, received at `received`: re-sent, planned or refused.
    fn answer(
        &mut self,
        msg: &ObservationMsg,
        received: Instant,
        backend: &mut dyn LlmBackend,
        on_event: &mut impl FnMut(ServeEvent<'_>),
    ) -> Result<(), IpcError> {
        let (observation, reward, model) = match self.judge(msg) {
            Verdict::Resend(plan) => {
                let plan = *plan;
                link::publish(&self.plans, plan)?;
                on_event(ServeEvent::Resent(&plan));
                return Ok(());
            }
            Verdict::Refuse(refusal, detail) => {
                return self.refuse(msg, received, refusal, detail, on_event);
            }
            Verdict::Plan(accepted) => {
                let Accepted {
                    observation,
                    reward,
                    model,
                } = *accepted;
                (observation, reward, model)
            }
        };
        let mut episode = match self.episode.take() {
            Some(e) if e.id == msg.episode => e,
            _ => {
                on_event(ServeEvent::NewEpisode {
                    episode: msg.episode,
                    sequence: msg.sequence,
                });
                let c = &self.config.episode;
                Episode {
                    id: msg.episode,
                    planner: Planner::new(c.core, c.ablation, c.seed),
                    last: None,
                }
            }
        };
        // The reward of a step this planner did not plan is not its own.
        let reward = reward.filter(|_| episode.last.is_some());
        let answered = answer_with_model(
            &self.config.episode,
            &mut episode.planner,
            backend,
            &observation,
            reward,
            Some(model),
        );
        let id = episode.id;
        self.episode = Some(episode);
        match answered {
            Ok(cycle) => {
                let plan = PlanMsg::planned(
                    id,
                    &cycle.plan,
                    self.published,
                    received.elapsed(),
                    cycle.deadline_missed,
                );
                let reached = link::publish(&self.plans, plan)?;
                self.published += 1;
                if let Some(e) = &mut self.episode {
                    e.last = Some((*msg, plan));
                }
                on_event(ServeEvent::Planned {
                    cycle: &cycle,
                    msg: &plan,
                    reached,
                });
                Ok(())
            }
            Err(e) => {
                let refusal = Refusal::new(Reason::Planner, Field::Whole);
                self.refuse(msg, received, refusal, e.to_string(), on_event)
            }
        }
    }

    /// What to do with `msg`, from its bytes and the episode in hand.
    fn judge(&self, msg: &ObservationMsg) -> Verdict {
        let refuse =
            |reason, field, detail: String| Verdict::Refuse(Refusal::new(reason, field), detail);
        let last = self
            .episode
            .as_ref()
            .filter(|e| e.id == msg.episode)
            .and_then(|e| e.last.as_ref());
        if let Some((seen, plan)) = last {
            if seen.same_as(msg) {
                return Verdict::Resend(Box::new(plan.resent()));
            }
            if msg.sequence < seen.sequence {
                let detail = format!("{} after {}", msg.sequence, seen.sequence);
                return refuse(Reason::SequenceBackwards, Field::Sequence, detail);
            }
            if msg.sequence == seen.sequence {
                return refuse(
                    Reason::SequenceReused,
                    Field::Sequence,
                    msg.sequence.to_string(),
                );
            }
        }
        let (observation, reward) = match msg.read() {
            Ok(read) => read,
            Err(refusal) => return Verdict::Refuse(refusal, refusal.to_string()),
        };
        if let Err(e) = observation.validate() {
            return Verdict::Refuse(Refusal::from(e), e.to_string());
        }
        match EpisodeWorld::from_observation(&observation) {
            Ok(model) => Verdict::Plan(Box::new(Accepted {
                observation,
                reward,
                model,
            })),
            Err(e) => refuse(Reason::WorldModel, Field::Whole, e.to_string()),
        }
    }

    /// Publishes the refusal of `msg`.
    fn refuse(
        &mut self,
        msg: &ObservationMsg,
        received: Instant,
        refusal: Refusal,
        detail: String,
        on_event: &mut impl FnMut(ServeEvent<'_>),
    ) -> Result<(), IpcError> {
        let cycle = self
            .episode
            .as_ref()
            .filter(|e| e.id == msg.episode)
            .map_or(0, |e| e.planner.cycle());
        let answer = PlanMsg::refused(
            msg.episode,
            msg.sequence,
            self.published,
            cycle,
            refusal,
            received.elapsed(),
        );
        link::publish(&self.plans, answer)?;
        self.published += 1;
        on_event(ServeEvent::Refused {
            msg: &answer,
            refusal,
            detail,
        });
        Ok(())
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
    observation: &Observation,
    reward: Option<f32>,
) -> Result<CycleRecord, EpisodeError> {
    answer_with_model(config, planner, backend, observation, reward, None)
}

/// [`answer`] on a world model already built from `observation` (`None`:
/// recall builds it).
///
/// # Errors
/// When the planner refuses the observation.
pub fn answer_with_model(
    config: &EpisodeConfig,
    planner: &mut Planner<EpisodeWorld>,
    backend: &mut dyn LlmBackend,
    observation: &Observation,
    reward: Option<f32>,
    model: Option<EpisodeWorld>,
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
        model,
    )
}
