//! Which plan the vehicle follows: the newest that answers an observation
//! this controller published in its episode (a plan of another episode id
//! is someone else's, however well its sequence number fits). A refusal
//! of one of its observations answers it too, with no plan: the plan in
//! force stays. A plan is applied once, at the first
//! control tick after it arrives; until a newer one comes the vehicle
//! keeps its targets (lane and speed set-point), i.e. it keeps the last
//! plan. A plan older than `stale_after` (its age counted from the
//! publication of the observation it answers) is marked stale, once; a
//! newer plan clears the mark (plans resumed).
//!
//! Times are on the episode's clock, a [`Duration`] since it began, which
//! the caller chooses: the wall clock in real time, the simulated clock
//! in lock-step (where the vehicle stands still while it waits for a
//! plan, so waiting ages nothing; see [`crate::drive`]).

use ctrail_core::planner::Plan;
use ctrail_ipc::{MsgError, PlanMsg, Refusal, Status};
use std::time::Duration;

/// The plan in force.
#[derive(Clone, Debug)]
pub struct Current {
    /// As received.
    pub msg: PlanMsg,
    /// Whether it has been marked stale.
    pub stale: bool,
}

/// What a received plan was taken as.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Offer {
    /// Newer than anything held: applied at the next tick.
    Accepted,
    /// It answers an observation already answered (a re-sent plan).
    Old,
    /// It answers an observation this controller never published: another
    /// episode's plan (the service hands a new subscriber the last plan
    /// sent), or one for a sequence number not yet published.
    Foreign,
    /// It refuses an observation of this controller.
    Refused(Refusal),
}

/// What happened at a control tick.
#[derive(Clone, Debug, PartialEq)]
pub enum TickEvent {
    /// A new plan was applied, `age` old.
    Applied {
        /// The plan.
        plan: Box<Plan>,
        /// Its sequence number.
        sequence: u64,
        /// Its age.
        age: Duration,
        /// Whether the plan before it was stale (plans resumed).
        resumed: bool,
    },
    /// The plan in force passed `stale_after`.
    BecameStale {
        /// Its sequence number.
        sequence: u64,
        /// Its age.
        age: Duration,
    },
}

/// The plans the controller has seen and the one it follows.
#[derive(Debug)]
pub struct PlanTracker {
    episode: u64,
    stale_after: Duration,
    /// When each observation was published, on the episode's clock.
    published: Vec<Duration>,
    /// The newest observation answered with a refusal.
    refused: Option<u64>,
    pending: Option<(PlanMsg, Plan)>,
    current: Option<Current>,
}

impl PlanTracker {
    /// A tracker for `episode` that marks plans stale past `stale_after`.
    #[must_use]
    pub fn new(episode: u64, stale_after: Duration) -> Self {
        PlanTracker {
            episode,
            stale_after,
            published: Vec::new(),
            refused: None,
            pending: None,
            current: None,
        }
    }

    /// Observation `sequence` was published at `at` (the episode's
    /// clock); sequences count from 0, one each step.
    pub fn published(&mut self, sequence: u64, at: Duration) {
        if usize::try_from(sequence).is_ok_and(|s| s == self.published.len()) {
            self.published.push(at);
        }
    }

    /// The age at `now` of a plan answering `observation`, if this
    /// controller published it.
    fn age(&self, observation: u64, now: Duration) -> Option<Duration> {
        let k = usize::try_from(observation).ok()?;
        self.published.get(k).map(|t| now.saturating_sub(*t))
    }

    /// Whether this controller published `observation`.
    fn was_published(&self, observation: u64) -> bool {
        usize::try_from(observation).is_ok_and(|k| k < self.published.len())
    }

    /// The newest observation answered by a plan held (pending or in force).
    fn answered(&self) -> Option<u64> {
        let pending = self.pending.as_ref().map(|(m, _)| m.observation);
        let current = self.current.as_ref().map(|c| c.msg.observation);
        pending.max(current)
    }

    /// Whether a plan or a refusal answering `observation` has arrived.
    #[must_use]
    pub fn has_answer_to(&self, observation: u64) -> bool {
        self.answered()
            .max(self.refused)
            .is_some_and(|a| a >= observation)
    }

    /// Whether the planner refused `observation`.
    #[must_use]
    pub fn refused(&self, observation: u64) -> bool {
        self.refused == Some(observation)
    }

    /// Takes a received plan.
    ///
    /// # Errors
    /// Its bytes are not a valid plan.
    pub fn offer(&mut self, msg: PlanMsg) -> Result<Offer, MsgError> {
        if msg.episode != self.episode || !self.was_published(msg.observation) {
            return Ok(Offer::Foreign);
        }
        if let Status::Refused(refusal) = msg.status()? {
            self.refused = self.refused.max(Some(msg.observation));
            return Ok(Offer::Refused(refusal));
        }
        let plan = msg.plan()?;
        if self.answered().is_some_and(|a| msg.observation <= a) {
            return Ok(Offer::Old);
        }
        self.pending = Some((msg, plan));
        Ok(Offer::Accepted)
    }

    /// A control tick at `now` (the episode's clock): applies a pending plan, or marks the plan
    /// in force stale when it has grown too old. Returns the meta-action
    /// to hand the vehicle (only when a plan was applied) and the event.
    pub fn tick(&mut self, now: Duration) -> Option<TickEvent> {
        if let Some((msg, plan)) = self.pending.take() {
            let age = self.age(msg.observation, now).unwrap_or_default();
            let resumed = self.current.as_ref().is_some_and(|c| c.stale);
            self.current = Some(Current { msg, stale: false });
            return Some(TickEvent::Applied {
                plan: Box::new(plan),
                sequence: msg.sequence,
                age,
                resumed,
            });
        }
        let observation = self.current.as_ref()?.msg.observation;
        let age = self.age(observation, now)?;
        let current = self.current.as_mut()?;
        if !current.stale && age > self.stale_after {
            current.stale = true;
            return Some(TickEvent::BecameStale {
                sequence: current.msg.sequence,
                age,
            });
        }
        None
    }

    /// The plan in force.
    #[must_use]
    pub fn current(&self) -> Option<&Current> {
        self.current.as_ref()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use ctrail_core::Action;
    use ctrail_core::mcts::SelectionRule;
    use ctrail_core::planner::Plan;
    use ctrail_ipc::{Field, Reason};

    pub(crate) const EPISODE: u64 = 0xC0FFEE;

    /// A planned answer to `observation` in [`EPISODE`].
    pub(crate) fn msg(sequence: u64, observation: u64, action: Action) -> PlanMsg {
        let plan = Plan {
            cycle: sequence,
            observation,
            action,
            c_t: 0.5,
            rule: SelectionRule::TrustPuct,
            degraded: None,
            prior: [0.2; 5],
            root: Default::default(),
            predicted: Default::default(),
            refused_expansions: 0,
            simulations: 50,
            shield: None,
        };
        PlanMsg::planned(EPISODE, &plan, sequence, Duration::ZERO, false)
    }

    #[test]
    fn applies_once_keeps_the_last_marks_stale_and_resumes() {
        let t0 = Duration::ZERO;
        let ms = Duration::from_millis;
        let mut t = PlanTracker::new(EPISODE, ms(500));
        t.published(0, t0);
        assert_eq!(t.tick(t0), None);
        assert_eq!(t.offer(msg(0, 0, Action::Faster)), Ok(Offer::Accepted));
        assert!(t.has_answer_to(0));
        let Some(TickEvent::Applied { age, resumed, .. }) = t.tick(t0 + ms(20)) else {
            panic!("not applied");
        };
        assert_eq!((age, resumed), (ms(20), false));
        // Kept, not applied again.
        assert_eq!(t.tick(t0 + ms(100)), None);
        assert_eq!(t.current().unwrap().msg.action(), Ok(Action::Faster));
        // A re-sent plan and one for an observation never published.
        assert_eq!(t.offer(msg(0, 0, Action::Faster)), Ok(Offer::Old));
        assert_eq!(t.offer(msg(9, 9, Action::Idle)), Ok(Offer::Foreign));
        // Past 500 ms: stale, once.
        t.published(1, t0 + ms(1000));
        assert_eq!(
            t.tick(t0 + ms(600)),
            Some(TickEvent::BecameStale {
                sequence: 0,
                age: ms(600)
            })
        );
        assert_eq!(t.tick(t0 + ms(700)), None);
        assert!(t.current().unwrap().stale);
        assert!(!t.has_answer_to(1));
        // Plans return.
        assert_eq!(t.offer(msg(0, 1, Action::Slower)), Ok(Offer::Accepted));
        let Some(TickEvent::Applied { resumed, plan, .. }) = t.tick(t0 + ms(1050)) else {
            panic!("not applied");
        };
        assert!(resumed);
        assert_eq!(plan.action, Action::Slower);
        assert!(!t.current().unwrap().stale);
        // Out-of-order publication records are ignored.
        t.published(5, t0);
        assert_eq!(t.offer(msg(1, 5, Action::Idle)), Ok(Offer::Foreign));
    }

    #[test]
    fn invalid_plan_bytes_are_refused() {
        let mut t = PlanTracker::new(EPISODE, Duration::from_secs(1));
        t.published(0, Duration::ZERO);
        let mut m = msg(0, 0, Action::Idle);
        m.action = 17;
        assert_eq!(t.offer(m), Err(MsgError::Action(17)));
        assert!(!t.has_answer_to(0));
    }

    #[test]
    fn a_plan_of_another_episode_is_foreign_even_for_the_same_sequence() {
        let mut t = PlanTracker::new(EPISODE, Duration::from_secs(1));
        t.published(0, Duration::ZERO);
        let theirs = PlanMsg {
            episode: EPISODE + 1,
            ..msg(54, 0, Action::Faster)
        };
        assert_eq!(t.offer(theirs), Ok(Offer::Foreign));
        assert!(!t.has_answer_to(0));
        assert_eq!(t.offer(msg(55, 0, Action::Faster)), Ok(Offer::Accepted));
        assert!(t.has_answer_to(0));
    }

    #[test]
    fn a_refusal_answers_the_observation_and_keeps_the_plan_in_force() {
        let mut t = PlanTracker::new(EPISODE, Duration::from_secs(1));
        let t0 = Duration::ZERO;
        t.published(0, t0);
        assert_eq!(t.offer(msg(0, 0, Action::Faster)), Ok(Offer::Accepted));
        assert!(matches!(t.tick(t0), Some(TickEvent::Applied { .. })));
        t.published(1, t0);
        let refusal = Refusal::new(Reason::ReservedNotZero, Field::Reserved);
        let no = PlanMsg::refused(EPISODE, 1, 1, 1, refusal, Duration::ZERO);
        assert_eq!(t.offer(no), Ok(Offer::Refused(refusal)));
        assert!(t.has_answer_to(1) && t.refused(1) && !t.refused(0));
        assert_eq!(t.tick(t0), None);
        assert_eq!(t.current().unwrap().msg.observation, 0);
        // Someone else's refusal is not ours.
        let theirs = PlanMsg::refused(EPISODE + 1, 1, 2, 0, refusal, Duration::ZERO);
        assert_eq!(t.offer(theirs), Ok(Offer::Foreign));
    }
}
