//! The paper's closed loop as one value (Algorithm 1, SPEC §6–§8):
//! `recall` turns the LLM's parsed answers into trust, `plan` draws the
//! Dirichlet prior and searches the world model, `update` takes the reward
//! that steers the next cycle's trust decay.
//!
//! The planner owns the trust table, the Dirichlet concentration, the RNG
//! and the search arena, all in fixed memory; it is generic over the world
//! model ([`PlanningModel`]), which the compact simulator implements.
//! It degrades to UCB1 (SPEC §8) when no answer was valid, when `C_t` is
//! below the trust floor, or when the caller says the LLM missed its
//! deadline, and says so in the [`Plan`].

use crate::mcts::tree::{Guidance, PREDICTED_STEPS, PredictedStep, RootAction, Tree, WorldModel};
use crate::mcts::{SearchError, SelectionRule};
use crate::observation::{Observation, VehicleObservation};
use crate::parse::Reply;
use crate::policy::{self, ActionValues, ActionVotes, DirichletPolicy, PolicyError};
use crate::relation::{self, RelationError};
use crate::rng::Pcg32;
use crate::shield::{self, RssView, ShieldError, ShieldReport};
use crate::trust::{
    self, FreshTrust, KinematicState, RelationVotes, TrustError, TrustPair, TrustTable, UpdateMode,
};
use crate::validate::{ObservationError, ObservationField, Problem, VehicleField, validate_reward};
use crate::{Action, ActionSet, Config, VehicleId};
use core::fmt;
use postcard::experimental::max_size::MaxSize;
use rand_core::SeedableRng;
use serde::{Deserialize, Serialize};

/// What the planner needs of a world model beyond the search's
/// [`WorldModel`]: construction from an observation, the ego alone on the
/// same road (SPEC §6.5), vehicles' kinematic states, and their RSS states
/// for the shield ([`RssView`], SPEC §11).
pub trait PlanningModel: WorldModel + RssView {
    /// Why a model could not be built.
    type Error: Copy + fmt::Debug;
    /// The world model of this observation.
    fn from_observation<const N: usize>(observation: &Observation<N>) -> Result<Self, Self::Error>;
    /// The same road and ego with no other vehicle.
    fn without_traffic(&self) -> Self;
    /// An empty model, for the planner to hold from its start and rebuild
    /// in place every cycle ([`PlanningModel::rebuild_from`]).
    fn blank() -> Self;
    /// Makes this model [`PlanningModel::from_observation`] of
    /// `observation`. The default builds a new model and moves it in; the
    /// simulator rebuilds its world in its own memory, so that no world is
    /// built on the stack (issue 14's stack bound). On an error `self` may
    /// hold a part of it.
    fn rebuild_from<const N: usize>(
        &mut self,
        observation: &Observation<N>,
    ) -> Result<(), Self::Error> {
        *self = Self::from_observation(observation)?;
        Ok(())
    }
    /// Makes this model [`PlanningModel::without_traffic`] of `source`, in
    /// place where the model can.
    fn become_alone_of(&mut self, source: &Self) {
        *self = source.without_traffic();
    }
    /// The ego's state (SPEC §4).
    fn ego_state(&self) -> KinematicState;
    /// A vehicle's state, if it is in the model.
    fn vehicle_state(&self, id: VehicleId) -> Option<KinematicState>;
}

/// Ablations of the paper's Table (each switch off reproduces one row).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize, MaxSize)]
pub struct Ablation {
    /// "Without trust": `C_t` fixed at 1.
    pub without_trust: bool,
    /// "Without Dirichlet policy": UCB1 instead of trust-aware PUCT.
    pub without_dirichlet: bool,
    /// "Without adaptive update": fresh trust only, no EMA of `alpha`.
    pub without_adaptive_update: bool,
}

/// Why a cycle's search ran degraded on UCB1 (SPEC §8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum Degradation {
    /// No answer of this cycle was valid.
    NoValidAnswer,
    /// `C_t` was below `trust_floor`.
    LowTrust,
    /// The LLM missed its deadline.
    DeadlineMissed,
}

impl Degradation {
    /// The name used in logs.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Degradation::NoValidAnswer => "no_valid_answer",
            Degradation::LowTrust => "low_trust",
            Degradation::DeadlineMissed => "deadline_missed",
        }
    }
}

/// Why a planner call failed. Its state is unchanged when one is returned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlanError<E> {
    /// The observation (or the reward given with it) is not physically
    /// valid ([`crate::validate`]): the field and what is wrong with it.
    Invalid(ObservationError),
    /// The world model could not be built from the observation.
    Model(E),
    /// `plan` was called without a `recall` for this cycle.
    NoRecall,
    /// More answers than the counters hold (over 65 535).
    TooManyAnswers,
    /// Trust computation failed.
    Trust(TrustError),
    /// The policy failed.
    Policy(PolicyError),
    /// The search refused its configuration.
    Search(SearchError),
    /// The shield refused its parameters or a vehicle's state (SPEC §11).
    Shield(ShieldError),
}

impl<E: fmt::Debug> fmt::Display for PlanError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlanError::Invalid(e) => write!(f, "invalid input: {e}"),
            PlanError::Model(e) => write!(f, "world model: {e:?}"),
            PlanError::NoRecall => f.write_str("plan() needs a recall() first"),
            PlanError::TooManyAnswers => f.write_str("more answers than 65535"),
            PlanError::Trust(e) => write!(f, "trust: {e}"),
            PlanError::Policy(e) => write!(f, "policy: {e}"),
            PlanError::Search(e) => write!(f, "search: {e}"),
            PlanError::Shield(e) => write!(f, "shield: {e}"),
        }
    }
}

/// One neighbour's trust in a [`TrustReport`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct NeighbourTrust {
    /// The neighbour.
    pub id: VehicleId,
    /// This cycle's fresh commonsense trust `~c_i_llm` (SPEC §3).
    pub fresh_llm: f32,
    /// This cycle's fresh kinematic trust `~c_i_kin` (SPEC §6.2).
    pub fresh_kin: f32,
    /// The updated pair (SPEC §6.3).
    pub trust: TrustPair,
    /// Per-relation trust `c_0i` (SPEC §6.4).
    pub relation_trust: f32,
    /// The majority relation the LLM gave (index of SPEC §1), if any.
    pub majority: Option<crate::Relation>,
    /// The oracle relation (SPEC §2).
    pub oracle: crate::Relation,
}

/// What `recall` found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct TrustReport<const N: usize = { crate::observation::DEFAULT_NEIGHBOURS }> {
    /// The cycle.
    pub cycle: u64,
    /// Queries `M` (failed ones included).
    pub queries: u16,
    /// Answers that carried a valid action or at least one valid pair.
    pub valid_answers: u16,
    /// Votes per action.
    pub action_votes: [u16; Action::COUNT],
    /// The majority action, if any answer named one.
    pub majority_action: Option<Action>,
    /// Mean fresh commonsense trust over the neighbours (`c_llm`, SPEC §3).
    pub c_llm: f32,
    /// Feasibility of the majority action (`c_kin`, SPEC §6.5).
    pub c_kin: f32,
    /// Scalar trust `C_t` (SPEC §6.6; 1 under "without trust").
    pub c_t: f32,
    /// `gamma_t` of the update (SPEC §6.3).
    pub gamma_t: f32,
    /// The Dirichlet concentration after this cycle (SPEC §7).
    pub alpha: ActionValues,
    /// Relation prediction accuracy of this cycle's valid pairs against the
    /// oracle: (correct, total) (SPEC §9).
    pub rpa: (u32, u32),
    /// Per neighbour.
    pub neighbours: heapless::Vec<NeighbourTrust, N>,
}

/// The planner's output for one cycle: plain data, postcard with `MaxSize`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct Plan {
    /// The cycle it answers.
    pub cycle: u64,
    /// The observation's sequence number it answers.
    pub observation: u64,
    /// The meta-action to execute.
    pub action: Action,
    /// `C_t` the search used.
    pub c_t: f32,
    /// The rule that searched.
    pub rule: SelectionRule,
    /// Why it degraded to UCB1, if it did.
    pub degraded: Option<Degradation>,
    /// The prior `π` drawn for this cycle.
    pub prior: ActionValues,
    /// Per root action: visits, Q and prior.
    pub root: [RootAction; Action::COUNT],
    /// Predicted ego poses along the principal variation.
    pub predicted: heapless::Vec<PredictedStep, PREDICTED_STEPS>,
    /// Expansions the full arena refused.
    pub refused_expansions: u32,
    /// Simulations run.
    pub simulations: u32,
    /// What the RSS shield vetoed at the root (SPEC §11); `None` when it is off.
    pub shield: Option<ShieldReport>,
}

/// What `update` found.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct UpdateReport {
    /// The reward taken (in `[0, 1]`).
    pub reward: f32,
    /// Kinematic trust of the ego's predicted state against the next
    /// observation (SPEC §4): how well the world model foresaw the step.
    pub ego_consistency: Option<f32>,
}

/// What `recall` leaves for `plan` (the model itself stays in the
/// planner's `model`).
struct Cycle {
    sequence: u64,
    c_t: f32,
    no_valid_answer: bool,
}

/// The C-TRAIL planner with `N` neighbour slots and a `NODES`-node arena.
pub struct Planner<
    M: PlanningModel,
    const N: usize = { crate::observation::DEFAULT_NEIGHBOURS },
    const NODES: usize = { crate::mcts::tree::DEFAULT_NODES },
> {
    config: Config,
    ablation: Ablation,
    table: TrustTable<N>,
    policy: DirichletPolicy,
    rng: Pcg32,
    tree: Tree<NODES>,
    cycle: u64,
    reward: Option<f32>,
    current: Option<Cycle>,
    predicted_ego: Option<KinematicState>,
    /// The world model of the current cycle (when `current` is `Some`),
    /// rebuilt in place by `recall`.
    model: M,
    /// A second world the search forks into for every simulation, and
    /// feasibility and the prediction step: the planner's memory, not the
    /// stack (issue 14).
    scratch: M,
}

impl<M: PlanningModel, const N: usize, const NODES: usize> Planner<M, N, NODES> {
    /// A planner with `config`, `ablation` and the seed of every draw.
    /// Inlined, so that a caller writing it into its place (the C ABI's
    /// storage) builds it there rather than on the stack.
    #[must_use]
    #[inline(always)]
    pub fn new(config: Config, ablation: Ablation, seed: u64) -> Self {
        Planner {
            config,
            ablation,
            table: TrustTable::new(),
            policy: DirichletPolicy::new(),
            rng: Pcg32::seed_from_u64(seed),
            tree: Tree::new(),
            cycle: 0,
            reward: None,
            current: None,
            predicted_ego: None,
            model: M::blank(),
            scratch: M::blank(),
        }
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The trust table.
    #[must_use]
    pub fn trust_table(&self) -> &TrustTable<N> {
        &self.table
    }

    /// Cycles completed (plans made).
    #[must_use]
    pub fn cycle(&self) -> u64 {
        self.cycle
    }

    /// Recall: this cycle's answers (`None` for a query that failed) become
    /// trust and the Dirichlet concentration (SPEC §3–§7). The world model
    /// is rebuilt in the planner's memory; a failed recall drops the cycle
    /// a previous recall left for `plan`, and changes nothing else.
    pub fn recall<const T: usize>(
        &mut self,
        observation: &Observation<N>,
        answers: &[Option<Reply<T>>],
    ) -> Result<TrustReport<N>, PlanError<M::Error>> {
        observation.validate().map_err(PlanError::Invalid)?;
        self.current = None;
        self.model
            .rebuild_from(observation)
            .map_err(PlanError::Model)?;
        self.recall_built(observation, answers)
    }

    /// [`Planner::recall`] with a world model the caller already has — the
    /// simulator's own state when the planner drives a simulation, as
    /// rl-agents' MCTS copies highway-env (the paper's setting) — instead
    /// of one built from the observation.
    pub fn recall_with_model<const T: usize>(
        &mut self,
        model: M,
        observation: &Observation<N>,
        answers: &[Option<Reply<T>>],
    ) -> Result<TrustReport<N>, PlanError<M::Error>> {
        observation.validate().map_err(PlanError::Invalid)?;
        self.current = None;
        self.model = model;
        self.recall_built(observation, answers)
    }

    /// Recall over the model in `self.model`.
    fn recall_built<const T: usize>(
        &mut self,
        observation: &Observation<N>,
        answers: &[Option<Reply<T>>],
    ) -> Result<TrustReport<N>, PlanError<M::Error>> {
        let model = &self.model;
        let queries = u16::try_from(answers.len()).map_err(|_| PlanError::TooManyAnswers)?;
        let cfg = &self.config;
        let ego = observation.ego;

        let mut action_votes = ActionVotes::default();
        let mut valid_answers = 0u16;
        for reply in answers.iter().flatten() {
            if let Ok(a) = reply.action {
                action_votes.add(a);
            }
            if reply.action.is_ok() || !reply.pairs().is_empty() {
                valid_answers += 1;
            }
        }

        let mut fresh: heapless::Vec<FreshTrust, N> = heapless::Vec::new();
        // Per neighbour: its observation, majority relation and oracle.
        let mut rows: heapless::Vec<
            (VehicleObservation, Option<crate::Relation>, crate::Relation),
            N,
        > = heapless::Vec::new();
        let mut rpa = (0u32, 0u32);
        for (k, other) in observation.neighbours.iter().enumerate() {
            // Validated finite above; the error names the field all the same.
            let oracle = relation::relation(ego.pose(), other.x, other.y, &cfg.relation).map_err(
                |RelationError::NonFinite| {
                    PlanError::Invalid(ObservationError {
                        field: ObservationField::Neighbour {
                            index: u16::try_from(k).unwrap_or(u16::MAX),
                            field: VehicleField::X,
                        },
                        problem: Problem::NonFinite,
                    })
                },
            )?;
            let mut votes = RelationVotes::default();
            for reply in answers.iter().flatten() {
                if let Some(r) = reply.relation_of(other.id) {
                    votes.add(r);
                    rpa.1 += 1;
                    if r == oracle {
                        rpa.0 += 1;
                    }
                }
            }
            let fresh_llm = if queries == 0 {
                0.0
            } else {
                trust::commonsense_trust(&votes, queries, &cfg.trust).map_err(PlanError::Trust)?
            };
            let observed = other.kinematic_state();
            let mut predicted = self
                .table
                .get(other.id)
                .and_then(|e| e.predicted)
                .unwrap_or(observed);
            // SPEC §6.2: the lane term is relation consistency.
            let majority = votes.majority();
            predicted.lane = if majority == Some(oracle) {
                observed.lane
            } else {
                observed.lane.wrapping_add(1)
            };
            let fresh_kin = trust::kinematic_trust(&predicted, &observed, &cfg.trust)
                .map_err(PlanError::Trust)?;
            let entry = FreshTrust {
                id: other.id,
                trust: TrustPair {
                    llm: fresh_llm,
                    kin: fresh_kin,
                },
            };
            if fresh.push(entry).is_err() || rows.push((*other, majority, oracle)).is_err() {
                return Err(PlanError::Trust(TrustError::TableFull));
            }
        }

        let majority_action = action_votes.majority();
        let c_kin = match majority_action {
            Some(a) => action_feasibility_in(model, &mut self.scratch, a, &cfg.trust)
                .map_err(PlanError::Trust)?,
            None => 0.0,
        };

        // Everything below changes state: all fallible reads are done.
        let mode = if self.ablation.without_adaptive_update {
            UpdateMode::FreshOnly
        } else {
            UpdateMode::Adaptive
        };
        let mut table = self.table.clone();
        let gamma_t = table
            .update(&fresh, self.reward.unwrap_or(1.0), mode, &cfg.trust)
            .map_err(PlanError::Trust)?;
        let mut neighbours: heapless::Vec<NeighbourTrust, N> = heapless::Vec::new();
        let mut relation_trust: heapless::Vec<f32, N> = heapless::Vec::new();
        for ((other, majority, oracle), f) in rows.iter().zip(&fresh) {
            let pair = table.get(other.id).map(|e| e.trust).unwrap_or(f.trust);
            let c0i = trust::gate(pair.llm, pair.kin, &cfg.trust).map_err(PlanError::Trust)?;
            let _ = relation_trust.push(c0i);
            let _ = neighbours.push(NeighbourTrust {
                id: other.id,
                fresh_llm: f.trust.llm,
                fresh_kin: f.trust.kin,
                trust: pair,
                relation_trust: c0i,
                majority: *majority,
                oracle: *oracle,
            });
        }
        let no_valid_answer = valid_answers == 0;
        let c_t = if self.ablation.without_trust {
            1.0
        } else if no_valid_answer {
            0.0
        } else {
            trust::scalar_trust(&relation_trust, c_kin, &cfg.trust).map_err(PlanError::Trust)?
        };
        // Pushed, not collected: heapless's `collect` panics when full.
        let mut fresh_values: heapless::Vec<f32, N> = heapless::Vec::new();
        for f in &fresh {
            let _ = fresh_values.push(f.trust.llm);
        }
        let alpha = if queries == 0 {
            self.policy
                .alpha()
                .unwrap_or([cfg.policy.eps; Action::COUNT])
        } else {
            let prior = policy::action_prior(&action_votes, queries, model.actions(), &cfg.policy)
                .map_err(PlanError::Policy)?;
            let target =
                policy::dirichlet_target(&prior, c_t, &cfg.policy).map_err(PlanError::Policy)?;
            let mut next = self.policy;
            let alpha = next
                .update(&target, !self.ablation.without_adaptive_update, &cfg.policy)
                .map_err(PlanError::Policy)?;
            self.policy = next;
            alpha
        };
        self.table = table;
        self.current = Some(Cycle {
            sequence: observation.sequence,
            c_t,
            no_valid_answer,
        });
        Ok(TrustReport {
            cycle: self.cycle,
            queries,
            valid_answers,
            action_votes: action_votes.counts,
            majority_action,
            c_llm: trust::mean_trust(&fresh_values),
            c_kin,
            c_t,
            gamma_t,
            alpha,
            rpa,
            neighbours,
        })
    }

    /// Plan: draws `π` (SPEC §7) and searches (SPEC §8). `deadline_missed`
    /// is the caller's word that the LLM did not answer in time.
    pub fn plan(&mut self, deadline_missed: bool) -> Result<Plan, PlanError<M::Error>> {
        let Some(current) = self.current.as_ref() else {
            return Err(PlanError::NoRecall);
        };
        let model = &self.model;
        let cfg = &self.config;
        let degraded = if current.no_valid_answer && !self.ablation.without_trust {
            Some(Degradation::NoValidAnswer)
        } else if deadline_missed {
            Some(Degradation::DeadlineMissed)
        } else if current.c_t < cfg.search.trust_floor {
            Some(Degradation::LowTrust)
        } else {
            None
        };
        let rule = if degraded.is_some() || self.ablation.without_dirichlet {
            SelectionRule::Ucb1
        } else {
            SelectionRule::TrustPuct
        };
        let next = &mut self.scratch;
        // Before the draw: a refused shield leaves the RNG where it was.
        let shield = shield_root::<M, N>(model, next, &cfg.shield)?;
        let prior =
            policy::restricted(&self.policy.pi(&mut self.rng, &cfg.policy), model.actions());
        let guidance = Guidance {
            rule,
            prior,
            trust: current.c_t,
            root: shield
                .as_ref()
                .map_or(ActionSet::ALL, |s| s.allowed(model.actions())),
        };
        let report = self
            .tree
            .search_in(model, next, &guidance, &cfg.search, &mut self.rng)
            .map_err(PlanError::Search)?;

        model.predict_into(next, report.choice);
        // SPEC §6.2: a prediction is for the next cycle only; a vehicle the
        // model does not hold now has none, so on its return `P = O`.
        self.table.refresh_predictions(|id| next.vehicle_state(id));
        self.predicted_ego = Some(next.ego_state());
        let plan = Plan {
            cycle: self.cycle,
            observation: current.sequence,
            action: report.choice,
            c_t: current.c_t,
            rule,
            degraded,
            prior,
            root: report.root,
            predicted: report.predicted,
            refused_expansions: report.refused_expansions,
            simulations: report.simulations,
            shield,
        };
        self.current = None;
        self.cycle += 1;
        Ok(plan)
    }

    /// Update: the reward of the executed step (in `[0, 1]`) steers the next
    /// cycle's decay (SPEC §6.3); the next observation checks the ego's
    /// predicted step. A reward outside `[0, 1]` or an observation that is
    /// not valid is refused ([`PlanError::Invalid`]), changing nothing.
    pub fn update(
        &mut self,
        next: &Observation<N>,
        reward: f32,
    ) -> Result<UpdateReport, PlanError<M::Error>> {
        validate_reward(reward).map_err(PlanError::Invalid)?;
        next.validate().map_err(PlanError::Invalid)?;
        let ego_consistency = match self.predicted_ego.take() {
            Some(p) => Some(
                trust::kinematic_trust(&p, &next.ego.kinematic_state(), &self.config.trust)
                    .map_err(PlanError::Trust)?,
            ),
            None => None,
        };
        self.reward = Some(reward);
        Ok(UpdateReport {
            reward,
            ego_consistency,
        })
    }
}

/// The shield step between recall and search (SPEC §11), predicting in
/// `scratch`: its report, or `None` when it is off.
fn shield_root<M: PlanningModel, const N: usize>(
    model: &M,
    scratch: &mut M,
    config: &shield::ShieldConfig,
) -> Result<Option<ShieldReport>, PlanError<M::Error>> {
    if !config.enabled {
        return Ok(None);
    }
    shield::shield::<M, N>(model, scratch, config)
        .map(Some)
        .map_err(PlanError::Shield)
}

/// Feasibility `c_kin` of `action` (SPEC §6.5): the ego alone on the road
/// (with the intended lane) against the ego among the observed traffic.
pub fn action_feasibility<M: PlanningModel>(
    model: &M,
    action: Action,
    config: &trust::TrustConfig,
) -> Result<f32, TrustError> {
    action_feasibility_in(model, &mut M::blank(), action, config)
}

/// [`action_feasibility`] stepping both worlds, one after the other, in
/// `scratch` (any model: it is overwritten; the planner's memory, not the
/// stack).
pub fn action_feasibility_in<M: PlanningModel>(
    model: &M,
    scratch: &mut M,
    action: Action,
    config: &trust::TrustConfig,
) -> Result<f32, TrustError> {
    scratch.become_alone_of(model);
    let world = &mut *scratch;
    let start_lane = world.ego_state().lane;
    world.step(action);
    let mut predicted = world.ego_state();
    predicted.lane = match action {
        Action::LaneLeft => start_lane - 1,
        Action::LaneRight => start_lane + 1,
        _ => predicted.lane,
    };
    model.predict_into(scratch, action);
    trust::kinematic_trust(&predicted, &scratch.ego_state(), config)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcts::Transition;
    use crate::observation::{RoadObservation, Scenario};
    use crate::parse::{ParseConfig, parse_reply};
    use crate::relation::Pose;

    /// A toy world: constant-speed vehicles on a 3-lane road; a lane change
    /// is instant; sharing a lane within 5 m is a crash.
    #[derive(Clone, Debug)]
    struct Corridor {
        ego: VehicleObservation,
        others: heapless::Vec<VehicleObservation, 8>,
        lanes: i32,
    }

    impl WorldModel for Corridor {
        fn step(&mut self, action: Action) -> Transition {
            match action {
                Action::LaneLeft if self.ego.lane > 0 => self.ego.lane -= 1,
                Action::LaneRight if self.ego.lane + 1 < self.lanes => self.ego.lane += 1,
                Action::Faster => self.ego.speed += 5.0,
                Action::Slower => self.ego.speed -= 5.0,
                _ => {}
            }
            self.ego.y = 4.0 * self.ego.lane as f32;
            self.ego.x += self.ego.speed;
            for o in self.others.iter_mut() {
                o.x += o.speed;
            }
            let crash = self
                .others
                .iter()
                .any(|o| o.lane == self.ego.lane && (o.x - self.ego.x).abs() < 5.0);
            Transition {
                reward: if crash { 0.0 } else { self.ego.speed / 40.0 },
                terminal: crash,
            }
        }

        fn ego_pose(&self) -> Pose {
            self.ego.pose()
        }
    }

    impl RssView for Corridor {
        fn ego_rss(&self) -> crate::rss::RssState {
            rss_of(&self.ego)
        }
        fn for_each_other_rss<F: FnMut(VehicleId, crate::rss::RssState)>(&self, mut visit: F) {
            for o in &self.others {
                visit(o.id, rss_of(o));
            }
        }
        fn ego_collided_with(&self) -> Option<VehicleId> {
            None
        }
    }

    fn rss_of(v: &VehicleObservation) -> crate::rss::RssState {
        crate::rss::RssState {
            x: v.x,
            y: v.y,
            heading: v.heading,
            speed: v.speed,
        }
    }

    impl PlanningModel for Corridor {
        type Error = ();
        fn from_observation<const K: usize>(o: &Observation<K>) -> Result<Self, ()> {
            let others = o.neighbours.iter().copied().take(8).collect();
            Ok(Corridor {
                ego: o.ego,
                others,
                lanes: i32::from(o.road.lanes),
            })
        }
        fn blank() -> Self {
            Corridor {
                ego: VehicleObservation::default(),
                others: heapless::Vec::new(),
                lanes: 0,
            }
        }
        fn without_traffic(&self) -> Self {
            Corridor {
                others: heapless::Vec::new(),
                ..self.clone()
            }
        }
        fn ego_state(&self) -> KinematicState {
            self.ego.kinematic_state()
        }
        fn vehicle_state(&self, id: VehicleId) -> Option<KinematicState> {
            self.others
                .iter()
                .find(|o| o.id == id)
                .map(VehicleObservation::kinematic_state)
        }
    }

    fn scene() -> Observation<8> {
        let v = |id, x, lane: i32, speed| VehicleObservation {
            id,
            x,
            y: 4.0 * lane as f32,
            speed,
            lane,
            target_lane: lane,
            target_speed: speed,
            ..Default::default()
        };
        let mut neighbours = heapless::Vec::new();
        neighbours.push(v(992, 30.0, 2, 15.0)).unwrap();
        neighbours.push(v(712, 20.0, 1, 15.0)).unwrap();
        Observation {
            road: RoadObservation {
                scenario: Scenario::Highway,
                lanes: 3,
                speed_limit: 30.0,
                length: 1000.0,
            },
            ego: v(659, 0.0, 1, 20.0),
            neighbours,
            ..Default::default()
        }
    }

    fn replies(text: &str, m: usize) -> Vec<Option<Reply>> {
        let r = parse_reply(text.as_bytes(), 659, &[992, 712], &ParseConfig::default()).unwrap();
        vec![Some(r); m]
    }

    const GOOD: &str = "Action: Turn-Left\nRelation: [(659, 992, RightAhead), (659, 712, Ahead)]";

    type Toy = Planner<Corridor, 8, 256>;

    #[test]
    fn consistent_answers_are_trusted_and_steer_the_search() {
        let mut planner = Toy::new(Config::default(), Ablation::default(), 1);
        let report = planner.recall(&scene(), &replies(GOOD, 5)).unwrap();
        assert_eq!(report.majority_action, Some(Action::LaneLeft));
        assert_eq!(report.rpa, (10, 10));
        assert!(report.c_llm > 0.99 && report.c_t > 0.5, "{report:?}");
        let plan = planner.plan(false).unwrap();
        assert_eq!(plan.degraded, None);
        assert_eq!(plan.rule, SelectionRule::TrustPuct);
        assert_eq!(plan.root.iter().map(|r| r.visits).sum::<u32>(), 50);
        assert!(
            planner
                .update(&scene(), 1.0)
                .unwrap()
                .ego_consistency
                .is_some()
        );
    }

    #[test]
    fn garbage_degrades_to_ucb1_and_still_plans() {
        let mut planner = Toy::new(Config::default(), Ablation::default(), 1);
        let report = planner.recall(&scene(), &vec![None::<Reply>; 5]).unwrap();
        assert_eq!(report.c_t, 0.0);
        let plan = planner.plan(false).unwrap();
        assert_eq!(plan.degraded, Some(Degradation::NoValidAnswer));
        assert_eq!(plan.rule, SelectionRule::Ucb1);
        planner.recall(&scene(), &replies(GOOD, 5)).unwrap();
        assert_eq!(
            planner.plan(true).unwrap().degraded,
            Some(Degradation::DeadlineMissed)
        );
    }

    #[test]
    fn the_same_seed_gives_the_same_plan_bit_for_bit() {
        let run = || {
            let mut planner = Toy::new(Config::default(), Ablation::default(), 42);
            let mut plans = Vec::new();
            for _ in 0..3 {
                planner.recall(&scene(), &replies(GOOD, 5)).unwrap();
                plans.push(planner.plan(false).unwrap());
                planner.update(&scene(), 0.7).unwrap();
            }
            plans
        };
        let (a, b) = (run(), run());
        assert_eq!(a, b);
        let bits = |p: &Plan| p.prior.map(f32::to_bits);
        assert_eq!(
            a.iter().map(bits).collect::<Vec<_>>(),
            b.iter().map(bits).collect::<Vec<_>>()
        );
    }

    #[test]
    fn bad_input_changes_nothing() {
        let mut planner = Toy::new(Config::default(), Ablation::default(), 1);
        assert_eq!(planner.plan(false).err(), Some(PlanError::NoRecall));
        let mut bad = scene();
        bad.neighbours[0].speed = f32::NAN;
        let speed = ObservationField::Neighbour {
            index: 0,
            field: VehicleField::Speed,
        };
        assert_eq!(
            planner.recall(&bad, &replies(GOOD, 5)).err(),
            Some(PlanError::Invalid(ObservationError {
                field: speed,
                problem: Problem::NonFinite
            }))
        );
        bad.neighbours[0].speed = 15.0;
        bad.road.speed_limit = -1.0;
        let refused = planner.recall(&bad, &replies(GOOD, 5)).unwrap_err();
        assert_eq!(
            refused.to_string(),
            "invalid input: road.speed_limit is below its range [0, 100]"
        );
        assert!(planner.trust_table().is_empty());
        for reward in [f32::INFINITY, 1e308_f64 as f32, -0.1, 1.5] {
            let e = planner.update(&scene(), reward).unwrap_err();
            assert!(
                matches!(
                    e,
                    PlanError::Invalid(ObservationError {
                        field: ObservationField::Reward,
                        ..
                    })
                ),
                "{reward}: {e}"
            );
        }
    }

    #[test]
    fn ablations_switch_what_they_name() {
        let ablation = Ablation {
            without_trust: true,
            without_dirichlet: true,
            without_adaptive_update: true,
        };
        let mut planner = Toy::new(Config::default(), ablation, 1);
        let report = planner.recall(&scene(), &replies(GOOD, 5)).unwrap();
        assert_eq!(report.c_t, 1.0);
        assert_eq!(planner.plan(false).unwrap().rule, SelectionRule::Ucb1);
    }

    fn without_shield() -> Config {
        let mut config = Config::default();
        config.shield.enabled = false;
        config
    }

    #[test]
    fn the_shield_keeps_the_search_off_vetoed_actions_and_reports_them() {
        // scene(): 712 is 20 m ahead at 15 m/s against the ego's 20, already
        // dangerous; IDLE and FASTER close in more than SLOWER, and
        // LANE_RIGHT pulls in 15 m behind 992.
        let mut planner = Toy::new(Config::default(), Ablation::default(), 1);
        planner.recall(&scene(), &replies(GOOD, 5)).unwrap();
        let plan = planner.plan(false).unwrap();
        let shield = plan.shield.clone().unwrap();
        let vetoed: Vec<(Action, VehicleId)> = shield
            .vetoes
            .iter()
            .map(|v| (v.action, v.vehicle))
            .collect();
        assert_eq!(
            vetoed,
            [
                (Action::Idle, 712),
                (Action::LaneRight, 992),
                (Action::Faster, 712)
            ]
        );
        assert!(shield.vetoes.iter().all(|v| v.check.dangerous()));
        assert!(!shield.all_vetoed);
        assert!(matches!(plan.action, Action::LaneLeft | Action::Slower));
        for v in &shield.vetoes {
            assert_eq!(plan.root[v.action.index()].visits, 0, "{:?}", v.action);
        }
        assert_eq!(plan.root.iter().map(|r| r.visits).sum::<u32>(), 50);

        let mut open = Toy::new(without_shield(), Ablation::default(), 1);
        open.recall(&scene(), &replies(GOOD, 5)).unwrap();
        let plan = open.plan(false).unwrap();
        assert_eq!(plan.shield, None);
        assert!(plan.root[Action::Idle.index()].visits > 0);
    }

    #[test]
    fn with_every_action_vetoed_the_plan_is_slower() {
        // One lane: braking brings 2 too close behind, anything else the
        // ego too close to 1 ahead.
        let v = |id, x, speed| VehicleObservation {
            id,
            x,
            speed,
            target_speed: speed,
            ..Default::default()
        };
        let mut observation = scene();
        observation.road.lanes = 1;
        observation.ego = v(659, 0.0, 20.0);
        observation.neighbours.clear();
        observation.neighbours.push(v(992, 40.0, 15.0)).unwrap();
        observation.neighbours.push(v(712, -30.0, 20.0)).unwrap();
        // SPEC §11's literal rule: every action vetoed, the plan SLOWER.
        let mut literal = Config::default();
        literal.shield.rule = crate::shield::VetoRule::Literal;
        let mut planner = Toy::new(literal, Ablation::default(), 3);
        planner
            .recall(&observation, &replies("Action: Faster", 5))
            .unwrap();
        let plan = planner.plan(false).unwrap();
        assert_eq!(plan.action, Action::Slower);
        let shield = plan.shield.unwrap();
        assert!(shield.all_vetoed && shield.vetoes.len() == 5);
        assert_eq!(plan.root[Action::Slower.index()].visits, 50);
        // The default rule keeps open what leaves the ego's worst margin
        // no smaller than SLOWER's (the danger behind counts too), and
        // the plan is one of those.
        let mut planner = Toy::new(Config::default(), Ablation::default(), 3);
        planner
            .recall(&observation, &replies("Action: Faster", 5))
            .unwrap();
        let plan = planner.plan(false).unwrap();
        let shield = plan.shield.unwrap();
        assert!(!shield.all_vetoed && shield.vetoes.len() < 5);
        assert!(!shield.vetoed(plan.action));
    }

    #[test]
    fn bad_shield_parameters_are_an_error_that_changes_nothing() {
        let mut config = Config::default();
        config.shield.rss.b_min = -1.0;
        let mut planner = Toy::new(config, Ablation::default(), 1);
        planner.recall(&scene(), &replies(GOOD, 5)).unwrap();
        assert_eq!(
            planner.plan(false).err(),
            Some(PlanError::Shield(ShieldError::Rss(
                crate::rss::RssError::BadParameter
            )))
        );
        assert_eq!(planner.cycle(), 0);
        // The cycle's recall is still there: the same error, not NoRecall.
        assert_eq!(
            planner.plan(false).err(),
            Some(PlanError::Shield(ShieldError::Rss(
                crate::rss::RssError::BadParameter
            )))
        );
    }

    #[test]
    fn a_plan_crosses_the_wire_within_its_bound() {
        let mut planner = Toy::new(Config::default(), Ablation::default(), 1);
        planner.recall(&scene(), &replies(GOOD, 5)).unwrap();
        let plan = planner.plan(false).unwrap();
        let mut buffer = [0u8; Plan::POSTCARD_MAX_SIZE];
        let used = postcard::to_slice(&plan, &mut buffer).unwrap().len();
        assert_eq!(postcard::from_bytes::<Plan>(&buffer[..used]).unwrap(), plan);
    }
}
