//! The two payloads that cross shared memory: [`ObservationMsg`]
//! (controller → planner) and [`PlanMsg`] (planner → controller).
//!
//! iceoryx2 hands a subscriber the publisher's bytes in place, so each
//! payload is `#[repr(C)]`, fixed size, without pointers or `Drop`, every
//! byte a named field (the padding is explicit, so no byte is
//! uninitialised), and carries a versioned `type_name` that both sides
//! must agree on: the version goes up with every change of a layout or of
//! a field's meaning. Enums travel as `u8` codes: the reader checks each
//! one and returns a typed error for a code it does not know, never a
//! panic. Converting a core value to its message and back gives the same
//! value, bit for bit (pinned by the tests, edge values included). Units
//! are those of the core: m, m/s, m/s², rad, s. `docs/ipc.md` is the
//! interface control document of both.
//!
//! Both messages carry the controller's **episode id**: the planner keys
//! its planner (and its trust) on it, and a controller takes only plans
//! that carry its own.

use crate::status::{Field, Problem, Reason, Refusal, Status};
use core::fmt;
use core::time::Duration;
use ctrail_core::Action;
use ctrail_core::mcts::SelectionRule;
use ctrail_core::mcts::tree::{PREDICTED_STEPS, PredictedStep, RootAction};
use ctrail_core::observation::{Observation, RoadObservation, Scenario, VehicleObservation};
use ctrail_core::planner::{Degradation, Plan};
use ctrail_core::relation::Pose;
use ctrail_core::rss::RssCheck;
use ctrail_core::shield::{ShieldReport, Veto, VetoReason};
use ctrail_core::sim::World;
use ctrail_core::validate::validate_reward;
use iceoryx2::prelude::ZeroCopySend;

/// The world the planner behind `ctrail serve` rebuilds from each
/// observation: the core's default world, whose vehicles include the ego.
pub type PlannerWorld = World;

/// The vehicles a world of this type holds.
const fn vehicles<const N: usize, const L: usize>(_: Option<&World<N, L>>) -> usize {
    N
}

/// Neighbours an [`ObservationMsg`] holds: what [`PlannerWorld`] holds
/// beside the ego (31), so that every observation the message can carry
/// is one the planner can build its world from.
pub const NEIGHBOURS: usize = vehicles(None::<&PlannerWorld>) - 1;

/// Predicted ego poses a [`PlanMsg`] holds: the search's principal
/// variation length.
pub const PREDICTED: usize = PREDICTED_STEPS;

/// Why a message cannot be written from a value, or its bytes are not a
/// valid value (the plan's side; an observation's bytes are judged by
/// [`ObservationMsg::read`], whose answer is a [`Refusal`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MsgError {
    /// An observation with more neighbours than [`NEIGHBOURS`].
    TooManyNeighbours(usize),
    /// An action code outside SPEC §1's five.
    Action(u8),
    /// A selection-rule code that is neither PUCT (0) nor UCB1 (1).
    Rule(u8),
    /// A degradation code outside 0 (none) ..= 3.
    Degradation(u8),
    /// More predicted poses claimed than [`PREDICTED`].
    PredictedCount(u8),
    /// A yes/no byte that is neither 0 nor 1 (named by its field).
    Flag(&'static str, u8),
    /// A shield code outside 0 (off) ..= 2 (every action vetoed).
    Shield(u8),
    /// More vetoes claimed than [`Action::COUNT`], or vetoes with the
    /// shield off.
    VetoCount(u8),
    /// A veto reason code outside 0 (creates), 1 (worsens), 2 (collides).
    VetoReason(u8),
    /// A status code outside 0 ..= 2.
    Status(u8),
    /// A refusal's reason code that no [`Reason`] has.
    Reason(u8),
    /// A refusal's problem code that no [`Problem`] has.
    Problem(u8),
    /// A refusal's `(field, index)` that no [`Field`] has.
    Field(u8, u8),
    /// The message is a refusal, not a plan.
    Refused(Refusal),
}

impl fmt::Display for MsgError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MsgError::TooManyNeighbours(n) => {
                write!(f, "{n} neighbours, at most {NEIGHBOURS} fit")
            }
            MsgError::Action(c) => write!(f, "unknown action code {c}"),
            MsgError::Rule(c) => write!(f, "unknown selection rule code {c}"),
            MsgError::Degradation(c) => write!(f, "unknown degradation code {c}"),
            MsgError::PredictedCount(n) => {
                write!(f, "{n} predicted poses claimed, at most {PREDICTED} fit")
            }
            MsgError::Flag(field, v) => write!(f, "{field} is {v}, not 0 or 1"),
            MsgError::Shield(c) => write!(f, "unknown shield code {c}"),
            MsgError::VetoCount(n) => write!(
                f,
                "{n} vetoes claimed, at most {} fit and none with the shield off",
                Action::COUNT
            ),
            MsgError::VetoReason(c) => write!(f, "unknown veto reason code {c}"),
            MsgError::Status(c) => write!(f, "unknown status code {c}"),
            MsgError::Reason(c) => write!(f, "unknown refusal reason code {c}"),
            MsgError::Problem(c) => write!(f, "unknown problem code {c}"),
            MsgError::Field(c, i) => write!(f, "unknown field code {c} (index {i})"),
            MsgError::Refused(r) => write!(f, "refused: {r}"),
        }
    }
}

impl std::error::Error for MsgError {}

/// One vehicle as observed ([`VehicleObservation`]), 36 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("ctrail::VehicleMsg/1")]
pub struct VehicleMsg {
    /// Its identifier.
    pub id: u32,
    /// Lane index on its road (0 is the leftmost).
    pub lane: i32,
    /// The lane it is heading for.
    pub target_lane: i32,
    /// Position along the road, m.
    pub x: f32,
    /// Lateral position, m (positive to the right).
    pub y: f32,
    /// Heading, rad.
    pub heading: f32,
    /// Speed, m/s.
    pub speed: f32,
    /// Longitudinal acceleration, m/s².
    pub accel: f32,
    /// Speed set-point, m/s.
    pub target_speed: f32,
}

impl From<&VehicleObservation> for VehicleMsg {
    fn from(v: &VehicleObservation) -> Self {
        VehicleMsg {
            id: v.id,
            lane: v.lane,
            target_lane: v.target_lane,
            x: v.x,
            y: v.y,
            heading: v.heading,
            speed: v.speed,
            accel: v.accel,
            target_speed: v.target_speed,
        }
    }
}

impl From<&VehicleMsg> for VehicleObservation {
    fn from(v: &VehicleMsg) -> Self {
        VehicleObservation {
            id: v.id,
            x: v.x,
            y: v.y,
            heading: v.heading,
            speed: v.speed,
            accel: v.accel,
            lane: v.lane,
            target_lane: v.target_lane,
            target_speed: v.target_speed,
        }
    }
}

/// The road ([`RoadObservation`]), 12 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("ctrail::RoadMsg/1")]
pub struct RoadMsg {
    /// Index of the scenario in [`Scenario::ALL`].
    pub scenario: u8,
    /// Lanes of the main road.
    pub lanes: u8,
    /// Explicit padding, written as zeros.
    pub reserved: [u8; 2],
    /// Speed limit of the main road, m/s.
    pub speed_limit: f32,
    /// Length of the main road, m.
    pub length: f32,
}

/// One cycle's observation, controller → planner: the controller's
/// episode id, [`Observation`], the controller's clock and the reward of
/// the step that led here (the planner's `update` needs it, SPEC §6.3).
/// 1 200 bytes.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("ctrail::ObservationMsg/2")]
pub struct ObservationMsg {
    /// The controller's episode: a new id starts a fresh planner, the
    /// same id continues the episode's planner and trust.
    pub episode: u64,
    /// Sequence number of the observation within its episode (the policy
    /// step); it never goes down within an episode.
    pub sequence: u64,
    /// When it was published, ns on the publisher's monotonic clock
    /// (meaningful to the publisher only: it measures plan ages with it).
    pub timestamp_ns: u64,
    /// Time since the episode began, s.
    pub time: f32,
    /// Reward in `[0, 1]` of the step that led to this observation, when
    /// `has_reward` is 1.
    pub reward: f32,
    /// 1 when `reward` holds a value (not at the first observation).
    pub has_reward: u8,
    /// Valid entries of `neighbours`.
    pub neighbour_count: u8,
    /// Explicit padding, written as zeros.
    pub reserved: [u8; 2],
    /// The road.
    pub road: RoadMsg,
    /// The ego.
    pub ego: VehicleMsg,
    /// The other vehicles in view; entries past `neighbour_count` are zeros.
    pub neighbours: [VehicleMsg; NEIGHBOURS],
}

impl ObservationMsg {
    /// The message of `observation` in `episode`, stamped `timestamp_ns`
    /// on the publisher's clock, with the reward of the step that led to
    /// it.
    ///
    /// # Errors
    /// More neighbours than [`NEIGHBOURS`].
    pub fn new(
        episode: u64,
        observation: &Observation,
        timestamp_ns: u64,
        reward: Option<f32>,
    ) -> Result<Self, MsgError> {
        let count = observation.neighbours.len();
        if count > NEIGHBOURS {
            return Err(MsgError::TooManyNeighbours(count));
        }
        let mut neighbours = [VehicleMsg::default(); NEIGHBOURS];
        for (slot, n) in neighbours.iter_mut().zip(&observation.neighbours) {
            *slot = VehicleMsg::from(n);
        }
        let road = &observation.road;
        Ok(ObservationMsg {
            episode,
            sequence: observation.sequence,
            timestamp_ns,
            time: observation.time,
            reward: reward.unwrap_or(0.0),
            has_reward: u8::from(reward.is_some()),
            neighbour_count: u8::try_from(count).map_err(|_| MsgError::TooManyNeighbours(count))?,
            reserved: [0; 2],
            road: RoadMsg {
                scenario: scenario_code(road.scenario),
                lanes: road.lanes,
                reserved: [0; 2],
                speed_limit: road.speed_limit,
                length: road.length,
            },
            ego: VehicleMsg::from(&observation.ego),
            neighbours,
        })
    }

    /// The core's observation these bytes describe, and the reward of the
    /// step that led to it (`None` at the first observation of an
    /// episode). What the message's layout decides is checked here: codes,
    /// counts, flags, reserved bytes, and the reward's range (the core's
    /// `validate_reward`); the observation's own values are the core's to
    /// judge (`Observation::validate`, which `ctrail serve` runs next).
    ///
    /// # Errors
    /// The [`Refusal`] naming the first field that is wrong.
    pub fn read(&self) -> Result<(Observation, Option<f32>), Refusal> {
        let refuse = |reason, field| Err(Refusal::new(reason, field));
        if self.reserved != [0; 2] {
            return refuse(Reason::ReservedNotZero, Field::Reserved);
        }
        if self.road.reserved != [0; 2] {
            return refuse(Reason::ReservedNotZero, Field::RoadReserved);
        }
        let Some(scenario) = Scenario::ALL.get(usize::from(self.road.scenario)).copied() else {
            return refuse(Reason::UnknownCode, Field::RoadScenario);
        };
        let Some(valid) = self.neighbours.get(..usize::from(self.neighbour_count)) else {
            return refuse(Reason::OverCapacity, Field::NeighbourCount);
        };
        let reward = match self.has_reward {
            0 => None,
            1 => {
                validate_reward(self.reward)?;
                Some(self.reward)
            }
            _ => return refuse(Reason::NotAFlag, Field::HasReward),
        };
        let mut neighbours = heapless::Vec::new();
        for n in valid {
            // NEIGHBOURS < the observation's capacity: never refused.
            if neighbours.push(VehicleObservation::from(n)).is_err() {
                return refuse(Reason::OverCapacity, Field::NeighbourCount);
            }
        }
        let observation = Observation {
            sequence: self.sequence,
            time: self.time,
            road: RoadObservation {
                scenario,
                lanes: self.road.lanes,
                speed_limit: self.road.speed_limit,
                length: self.road.length,
            },
            ego: VehicleObservation::from(&self.ego),
            neighbours,
        };
        Ok((observation, reward))
    }

    /// Whether `other` is this observation sent again: the same episode,
    /// sequence and contents, whatever its timestamp (a controller may
    /// stamp a re-send anew).
    #[must_use]
    pub fn same_as(&self, other: &ObservationMsg) -> bool {
        ObservationMsg {
            timestamp_ns: other.timestamp_ns,
            ..*self
        } == *other
    }
}

/// Visits, value and prior of one root action ([`RootAction`]), 12 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("ctrail::RootMsg/1")]
pub struct RootMsg {
    /// Visits `N(root, a)`.
    pub visits: u32,
    /// Mean discounted return `Q(root, a)`.
    pub q: f32,
    /// The prior `π(a)` the search used.
    pub prior: f32,
}

/// One predicted ego step ([`PredictedStep`]), 16 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("ctrail::PoseMsg/1")]
pub struct PoseMsg {
    /// Action code (SPEC §1 index).
    pub action: u8,
    /// 1 when the step follows the tree's most-visited path.
    pub in_tree: u8,
    /// Explicit padding, written as zeros.
    pub reserved: [u8; 2],
    /// Predicted longitudinal position, m.
    pub x: f32,
    /// Predicted lateral position, m.
    pub y: f32,
    /// Predicted heading, rad.
    pub heading: f32,
}

/// One root action the RSS shield vetoed ([`Veto`], SPEC §11), 24 bytes:
/// the vehicle that caused it and that pair's gaps and safe distances in
/// the predicted state, m.
#[derive(Clone, Copy, Debug, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("ctrail::VetoMsg/1")]
pub struct VetoMsg {
    /// The vetoed action (SPEC §1 index).
    pub action: u8,
    /// 0 the action creates the danger, 1 it leaves an existing one
    /// worse than `SLOWER` would, 2 the ego collides with the vehicle
    /// within the step.
    pub reason: u8,
    /// Explicit padding, written as zeros.
    pub reserved: [u8; 2],
    /// The vehicle.
    pub vehicle: u32,
    /// Longitudinal gap `|lon| - length`.
    pub gap_lon: f32,
    /// Safe longitudinal distance `d_lon`.
    pub d_lon: f32,
    /// Lateral gap `|lat| - width`.
    pub gap_lat: f32,
    /// Safe lateral distance `d_lat`.
    pub d_lat: f32,
}

impl VetoMsg {
    /// The message of `veto`.
    #[must_use]
    pub fn new(veto: &Veto) -> Self {
        VetoMsg {
            action: action_code(veto.action),
            reason: veto.reason.code(),
            reserved: [0; 2],
            vehicle: veto.vehicle,
            gap_lon: veto.check.gap_lon,
            d_lon: veto.check.d_lon,
            gap_lat: veto.check.gap_lat,
            d_lat: veto.check.d_lat,
        }
    }

    /// The core's veto these bytes describe.
    ///
    /// # Errors
    /// An unknown action or reason code.
    pub fn veto(&self) -> Result<Veto, MsgError> {
        Ok(Veto {
            action: action_of(self.action)?,
            vehicle: self.vehicle,
            reason: VetoReason::from_code(self.reason).ok_or(MsgError::VetoReason(self.reason))?,
            check: RssCheck {
                d_lon: self.d_lon,
                d_lat: self.d_lat,
                gap_lon: self.gap_lon,
                gap_lat: self.gap_lat,
            },
        })
    }
}

/// [`PlanMsg::shield`]'s code of a plan's shield report: 0 off, 1 judged,
/// 2 judged with every offered action vetoed (the plan is `SLOWER`).
fn shield_code(report: Option<&ShieldReport>) -> u8 {
    match report {
        None => 0,
        Some(r) if r.all_vetoed => 2,
        Some(_) => 1,
    }
}

/// The answer to one observation, planner → controller: its episode and
/// sequence, a [`Status`] (planned, resent or refused with its reason and
/// field) and, unless refused, every field of the core's [`Plan`] plus
/// the planning time and whether the LLM missed its deadline. 344 bytes.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("ctrail::PlanMsg/3")]
pub struct PlanMsg {
    /// The episode of the observation it answers.
    pub episode: u64,
    /// Answers made by this planner process, counting from 0 (a resent
    /// plan keeps its number).
    pub sequence: u64,
    /// Sequence number of the observation it answers.
    pub observation: u64,
    /// Plans made in this episode before this one (the planner's cycle).
    pub cycle: u64,
    /// From the observation's receipt to the answer's publication, ns.
    pub planning_time_ns: u64,
    /// 0 planned, 1 resent, 2 refused.
    pub status: u8,
    /// Refused: why ([`Reason`] code; 0 otherwise).
    pub reason: u8,
    /// Refused for an invalid value: the core's [`Problem`] code (1 not
    /// finite, 2 below its range, 3 above it, 4 a repeated id; 0
    /// otherwise).
    pub problem: u8,
    /// Refused: the field of the observation message it is about
    /// ([`Field`] code; 0 otherwise).
    pub field: u8,
    /// Refused: the neighbour's index when `field` is a neighbour's (0
    /// otherwise).
    pub index: u8,
    /// The meta-action to execute (SPEC §1 index); IDLE (1) in a refusal,
    /// which carries no plan.
    pub action: u8,
    /// The search's rule: 0 trust-aware PUCT, 1 UCB1.
    pub rule: u8,
    /// Why the search degraded to UCB1 (SPEC §8): 0 not degraded,
    /// 1 no valid answer, 2 low trust, 3 deadline missed.
    pub degraded: u8,
    /// Valid entries of `predicted`.
    pub predicted_count: u8,
    /// 1 when the LLM's answers were not in by the deadline.
    pub deadline_missed: u8,
    /// The RSS shield (SPEC §11): 0 off, 1 on, 2 on with every offered
    /// action vetoed (the plan is `SLOWER`).
    pub shield: u8,
    /// Valid entries of `vetoes` (0 with the shield off).
    pub veto_count: u8,
    /// `C_t` the search used.
    pub c_t: f32,
    /// Expansions the full arena refused.
    pub refused_expansions: u32,
    /// Simulations run.
    pub simulations: u32,
    /// The prior `π` drawn for this cycle, per action.
    pub prior: [f32; Action::COUNT],
    /// Per root action.
    pub root: [RootMsg; Action::COUNT],
    /// Predicted ego poses along the principal variation.
    pub predicted: [PoseMsg; PREDICTED],
    /// The actions the shield vetoed, in SPEC §1 index order.
    pub vetoes: [VetoMsg; Action::COUNT],
}

impl PlanMsg {
    /// The message of `plan` for an observation of `episode`: the
    /// planner's `sequence`-th answer, made in `planning_time`.
    #[must_use]
    pub fn planned(
        episode: u64,
        plan: &Plan,
        sequence: u64,
        planning_time: Duration,
        deadline_missed: bool,
    ) -> Self {
        let mut predicted = [PoseMsg::default(); PREDICTED];
        for (slot, p) in predicted.iter_mut().zip(&plan.predicted) {
            *slot = PoseMsg {
                action: action_code(p.action),
                in_tree: u8::from(p.in_tree),
                reserved: [0; 2],
                x: p.pose.x,
                y: p.pose.y,
                heading: p.pose.heading,
            };
        }
        let mut vetoes = [VetoMsg::default(); Action::COUNT];
        let reported = plan.shield.as_ref().map_or(&[][..], |r| &r.vetoes[..]);
        for (slot, v) in vetoes.iter_mut().zip(reported) {
            *slot = VetoMsg::new(v);
        }
        PlanMsg {
            episode,
            sequence,
            observation: plan.observation,
            cycle: plan.cycle,
            planning_time_ns: nanos(planning_time),
            status: Status::Planned.code(),
            reason: 0,
            problem: 0,
            field: 0,
            index: 0,
            action: action_code(plan.action),
            rule: match plan.rule {
                SelectionRule::TrustPuct => 0,
                SelectionRule::Ucb1 => 1,
            },
            degraded: match plan.degraded {
                None => 0,
                Some(Degradation::NoValidAnswer) => 1,
                Some(Degradation::LowTrust) => 2,
                Some(Degradation::DeadlineMissed) => 3,
            },
            // A plan holds at most PREDICTED (5) poses.
            predicted_count: u8::try_from(plan.predicted.len()).unwrap_or(u8::MAX),
            deadline_missed: u8::from(deadline_missed),
            shield: shield_code(plan.shield.as_ref()),
            // A report holds at most Action::COUNT (5) vetoes.
            veto_count: u8::try_from(reported.len()).unwrap_or(u8::MAX),
            c_t: plan.c_t,
            refused_expansions: plan.refused_expansions,
            simulations: plan.simulations,
            prior: plan.prior,
            root: plan.root.map(|r| RootMsg {
                visits: r.visits,
                q: r.q,
                prior: r.prior,
            }),
            predicted,
            vetoes,
        }
    }

    /// The refusal of observation `observation` of `episode`, the
    /// planner's `sequence`-th answer, after `cycle` plans in the episode:
    /// no plan, the action IDLE, every plan field zero.
    #[must_use]
    pub fn refused(
        episode: u64,
        observation: u64,
        sequence: u64,
        cycle: u64,
        refusal: Refusal,
        planning_time: Duration,
    ) -> Self {
        let (field, index) = refusal.field.code();
        PlanMsg {
            episode,
            sequence,
            observation,
            cycle,
            planning_time_ns: nanos(planning_time),
            status: Status::Refused(refusal).code(),
            reason: refusal.reason.code(),
            problem: refusal.problem.map_or(0, Problem::code),
            field,
            index,
            action: action_code(Action::Idle),
            rule: 0,
            degraded: 0,
            predicted_count: 0,
            deadline_missed: 0,
            shield: 0,
            veto_count: 0,
            c_t: 0.0,
            refused_expansions: 0,
            simulations: 0,
            prior: [0.0; Action::COUNT],
            root: [RootMsg::default(); Action::COUNT],
            predicted: [PoseMsg::default(); PREDICTED],
            vetoes: [VetoMsg::default(); Action::COUNT],
        }
    }

    /// This answer, marked as sent again for the same observation.
    #[must_use]
    pub fn resent(self) -> Self {
        if self.status == Status::Planned.code() {
            PlanMsg {
                status: Status::Resent.code(),
                ..self
            }
        } else {
            self
        }
    }

    /// How the observation was answered.
    ///
    /// # Errors
    /// An unknown status, reason or field code.
    pub fn status(&self) -> Result<Status, MsgError> {
        match self.status {
            0 => Ok(Status::Planned),
            1 => Ok(Status::Resent),
            2 => {
                let reason = Reason::from_code(self.reason).ok_or(MsgError::Reason(self.reason))?;
                let problem = match self.problem {
                    0 => None,
                    c => Some(Problem::from_code(c).ok_or(MsgError::Problem(c))?),
                };
                let field = Field::from_code(self.field, self.index)
                    .ok_or(MsgError::Field(self.field, self.index))?;
                Ok(Status::Refused(Refusal {
                    reason,
                    problem,
                    field,
                }))
            }
            c => Err(MsgError::Status(c)),
        }
    }

    /// The core's plan these bytes describe.
    ///
    /// # Errors
    /// A refusal ([`MsgError::Refused`]); an unknown status, action, rule
    /// or degradation code; more predicted poses than fit.
    pub fn plan(&self) -> Result<Plan, MsgError> {
        if let Status::Refused(r) = self.status()? {
            return Err(MsgError::Refused(r));
        }
        let count = usize::from(self.predicted_count);
        let valid = self
            .predicted
            .get(..count)
            .ok_or(MsgError::PredictedCount(self.predicted_count))?;
        let mut predicted = heapless::Vec::new();
        for p in valid {
            let step = PredictedStep {
                action: action_of(p.action)?,
                pose: Pose {
                    x: p.x,
                    y: p.y,
                    heading: p.heading,
                },
                in_tree: flag("in_tree", p.in_tree)?,
            };
            predicted
                .push(step)
                .map_err(|_| MsgError::PredictedCount(self.predicted_count))?;
        }
        Ok(Plan {
            cycle: self.cycle,
            observation: self.observation,
            action: action_of(self.action)?,
            c_t: self.c_t,
            rule: match self.rule {
                0 => SelectionRule::TrustPuct,
                1 => SelectionRule::Ucb1,
                c => return Err(MsgError::Rule(c)),
            },
            degraded: match self.degraded {
                0 => None,
                1 => Some(Degradation::NoValidAnswer),
                2 => Some(Degradation::LowTrust),
                3 => Some(Degradation::DeadlineMissed),
                c => return Err(MsgError::Degradation(c)),
            },
            prior: self.prior,
            root: self.root.map(|r| RootAction {
                visits: r.visits,
                q: r.q,
                prior: r.prior,
            }),
            predicted,
            refused_expansions: self.refused_expansions,
            simulations: self.simulations,
            shield: self.shield_report()?,
        })
    }

    /// The shield's report these bytes describe (`None`: it was off).
    ///
    /// # Errors
    /// An unknown shield, action or reason code; more vetoes claimed than
    /// fit, or any with the shield off.
    fn shield_report(&self) -> Result<Option<ShieldReport>, MsgError> {
        let all_vetoed = match self.shield {
            0 if self.veto_count == 0 => return Ok(None),
            0 => return Err(MsgError::VetoCount(self.veto_count)),
            1 => false,
            2 => true,
            c => return Err(MsgError::Shield(c)),
        };
        let valid = self
            .vetoes
            .get(..usize::from(self.veto_count))
            .ok_or(MsgError::VetoCount(self.veto_count))?;
        let mut vetoes = heapless::Vec::new();
        for v in valid {
            vetoes
                .push(v.veto()?)
                .map_err(|_| MsgError::VetoCount(self.veto_count))?;
        }
        Ok(Some(ShieldReport { vetoes, all_vetoed }))
    }

    /// The action alone, for a controller that needs nothing else.
    ///
    /// # Errors
    /// A refusal, or an unknown status or action code.
    pub fn action(&self) -> Result<Action, MsgError> {
        if let Status::Refused(r) = self.status()? {
            return Err(MsgError::Refused(r));
        }
        action_of(self.action)
    }

    /// Whether the LLM missed its deadline for this plan.
    ///
    /// # Errors
    /// `deadline_missed` is neither 0 nor 1.
    pub fn llm_deadline_missed(&self) -> Result<bool, MsgError> {
        flag("deadline_missed", self.deadline_missed)
    }

    /// The planning time.
    #[must_use]
    pub fn planning_time(&self) -> Duration {
        Duration::from_nanos(self.planning_time_ns)
    }
}

impl TryFrom<&PlanMsg> for Plan {
    type Error = MsgError;

    fn try_from(msg: &PlanMsg) -> Result<Self, MsgError> {
        msg.plan()
    }
}

/// The wire code of `s`: its index in [`Scenario::ALL`].
#[must_use]
pub fn scenario_code(s: Scenario) -> u8 {
    match s {
        Scenario::Highway => 0,
        Scenario::Merge => 1,
        Scenario::Roundabout => 2,
        Scenario::Intersection => 3,
    }
}

fn action_code(a: Action) -> u8 {
    // Action is `repr(u8)` with SPEC §1's indices.
    a as u8
}

fn action_of(code: u8) -> Result<Action, MsgError> {
    Action::from_index(usize::from(code)).ok_or(MsgError::Action(code))
}

fn flag(field: &'static str, v: u8) -> Result<bool, MsgError> {
    match v {
        0 => Ok(false),
        1 => Ok(true),
        _ => Err(MsgError::Flag(field, v)),
    }
}

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::status::VehicleField;
    use core::mem::{align_of, offset_of, size_of};

    /// Bit-for-bit equality: postcard writes floats as their bits, so NaN
    /// payloads and signed zeros count.
    fn same_bits<T: serde::Serialize>(a: &T, b: &T) -> bool {
        let (mut x, mut y) = ([0u8; 4096], [0u8; 4096]);
        let x = postcard::to_slice(a, &mut x).unwrap();
        let y = postcard::to_slice(b, &mut y).unwrap();
        x == y
    }

    fn vehicle(id: u32, f: f32, lane: i32) -> VehicleObservation {
        VehicleObservation {
            id,
            x: f,
            y: -f,
            heading: f32::from_bits(f.to_bits() ^ 1),
            speed: f32::MIN_POSITIVE,
            accel: -0.0,
            lane,
            target_lane: lane.wrapping_add(1),
            target_speed: f32::MAX,
        }
    }

    /// An observation full of edge values: the message carries numbers,
    /// it does not judge them.
    fn observation(neighbours: usize) -> Observation {
        let edges = [
            0.0,
            -0.0,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            f32::from_bits(1),
            f32::EPSILON,
            24.03,
        ];
        let mut obs = Observation {
            sequence: u64::MAX,
            time: 1e-38,
            road: RoadObservation {
                scenario: Scenario::Intersection,
                lanes: u8::MAX,
                speed_limit: 33.3,
                length: f32::INFINITY,
            },
            ego: vehicle(u32::MAX, 408.13, i32::MIN),
            neighbours: heapless::Vec::new(),
        };
        for k in 0..neighbours {
            let f = edges.get(k % edges.len()).copied().unwrap();
            obs.neighbours
                .push(vehicle(k as u32, f, i32::MAX - k as i32))
                .unwrap();
        }
        obs
    }

    #[test]
    fn the_message_holds_what_the_planner_world_holds_beside_the_ego() {
        assert_eq!(NEIGHBOURS, 31);
        let full = observation(NEIGHBOURS);
        assert!(ObservationMsg::new(7, &full, 0, None).is_ok());
        let over = observation(NEIGHBOURS + 1);
        assert_eq!(
            ObservationMsg::new(7, &over, 0, None),
            Err(MsgError::TooManyNeighbours(32))
        );
    }

    #[test]
    fn layouts_are_pinned() {
        assert_eq!(size_of::<VehicleMsg>(), 36);
        assert_eq!(size_of::<RoadMsg>(), 12);
        assert_eq!(size_of::<ObservationMsg>(), 1200);
        assert_eq!(align_of::<ObservationMsg>(), 8);
        assert_eq!(offset_of!(ObservationMsg, episode), 0);
        assert_eq!(offset_of!(ObservationMsg, sequence), 8);
        assert_eq!(offset_of!(ObservationMsg, timestamp_ns), 16);
        assert_eq!(offset_of!(ObservationMsg, time), 24);
        assert_eq!(offset_of!(ObservationMsg, reward), 28);
        assert_eq!(offset_of!(ObservationMsg, has_reward), 32);
        assert_eq!(offset_of!(ObservationMsg, neighbour_count), 33);
        assert_eq!(offset_of!(ObservationMsg, reserved), 34);
        assert_eq!(offset_of!(ObservationMsg, road), 36);
        assert_eq!(offset_of!(ObservationMsg, ego), 48);
        assert_eq!(offset_of!(ObservationMsg, neighbours), 84);
        assert_eq!(offset_of!(VehicleMsg, x), 12);
        assert_eq!(offset_of!(VehicleMsg, target_speed), 32);
        assert_eq!(offset_of!(RoadMsg, speed_limit), 4);

        assert_eq!(size_of::<RootMsg>(), 12);
        assert_eq!(size_of::<PoseMsg>(), 16);
        assert_eq!(size_of::<VetoMsg>(), 24);
        assert_eq!(offset_of!(VetoMsg, vehicle), 4);
        assert_eq!(offset_of!(VetoMsg, d_lat), 20);
        assert_eq!(size_of::<PlanMsg>(), 344);
        assert_eq!(align_of::<PlanMsg>(), 8);
        assert_eq!(offset_of!(PlanMsg, episode), 0);
        assert_eq!(offset_of!(PlanMsg, sequence), 8);
        assert_eq!(offset_of!(PlanMsg, observation), 16);
        assert_eq!(offset_of!(PlanMsg, cycle), 24);
        assert_eq!(offset_of!(PlanMsg, planning_time_ns), 32);
        assert_eq!(offset_of!(PlanMsg, status), 40);
        assert_eq!(offset_of!(PlanMsg, reason), 41);
        assert_eq!(offset_of!(PlanMsg, problem), 42);
        assert_eq!(offset_of!(PlanMsg, field), 43);
        assert_eq!(offset_of!(PlanMsg, index), 44);
        assert_eq!(offset_of!(PlanMsg, action), 45);
        assert_eq!(offset_of!(PlanMsg, rule), 46);
        assert_eq!(offset_of!(PlanMsg, deadline_missed), 49);
        assert_eq!(offset_of!(PlanMsg, shield), 50);
        assert_eq!(offset_of!(PlanMsg, veto_count), 51);
        assert_eq!(offset_of!(PlanMsg, c_t), 52);
        assert_eq!(offset_of!(PlanMsg, prior), 64);
        assert_eq!(offset_of!(PlanMsg, root), 84);
        assert_eq!(offset_of!(PlanMsg, predicted), 144);
        assert_eq!(offset_of!(PlanMsg, vetoes), 224);
        assert_eq!(offset_of!(PoseMsg, x), 4);
    }

    #[test]
    fn observations_round_trip_bit_for_bit() {
        for n in [0, 1, 7, NEIGHBOURS] {
            let obs = observation(n);
            for reward in [None, Some(0.0), Some(1.0), Some(0.25)] {
                let msg = ObservationMsg::new(u64::MAX, &obs, u64::MAX - 3, reward).unwrap();
                assert_eq!(usize::from(msg.neighbour_count), n);
                let (back, r) = msg.read().unwrap();
                assert!(same_bits(&back, &obs), "{n} neighbours");
                assert_eq!(r.map(f32::to_bits), reward.map(f32::to_bits));
                assert_eq!((msg.episode, msg.timestamp_ns), (u64::MAX, u64::MAX - 3));
            }
        }
        for scenario in Scenario::ALL {
            let mut obs = observation(2);
            obs.road.scenario = scenario;
            let msg = ObservationMsg::new(0, &obs, 0, None).unwrap();
            assert_eq!(msg.read().unwrap().0.road.scenario, scenario);
        }
    }

    #[test]
    fn bad_observation_bytes_are_refusals_naming_the_field() {
        let good = ObservationMsg::new(1, &observation(3), 0, Some(0.5)).unwrap();
        type Spoil = fn(&mut ObservationMsg);
        let refused = Refusal::new;
        let invalid = |problem| Refusal {
            reason: Reason::Invalid,
            problem: Some(problem),
            field: Field::Reward,
        };
        let cases: [(Spoil, Refusal); 10] = [
            (
                |m| m.road.scenario = 4,
                refused(Reason::UnknownCode, Field::RoadScenario),
            ),
            (
                |m| m.neighbour_count = 32,
                refused(Reason::OverCapacity, Field::NeighbourCount),
            ),
            (
                |m| m.neighbour_count = u8::MAX,
                refused(Reason::OverCapacity, Field::NeighbourCount),
            ),
            (
                |m| m.has_reward = 2,
                refused(Reason::NotAFlag, Field::HasReward),
            ),
            (|m| m.reward = f32::NAN, invalid(Problem::NonFinite)),
            (
                |m| m.reward = f32::NEG_INFINITY,
                invalid(Problem::NonFinite),
            ),
            (|m| m.reward = 1.5, invalid(Problem::AboveRange)),
            (|m| m.reward = -0.1, invalid(Problem::BelowRange)),
            (
                |m| m.reserved[1] = 1,
                refused(Reason::ReservedNotZero, Field::Reserved),
            ),
            (
                |m| m.road.reserved[0] = 7,
                refused(Reason::ReservedNotZero, Field::RoadReserved),
            ),
        ];
        for (spoil, expected) in cases {
            let mut m = good;
            spoil(&mut m);
            assert_eq!(m.read(), Err(expected));
        }
        // Without a reward, the reward's bytes are not read.
        let mut m = good;
        m.has_reward = 0;
        m.reward = f32::NAN;
        assert_eq!(m.read().unwrap().1, None);
    }

    #[test]
    fn a_re_sent_observation_is_the_same_whatever_its_timestamp() {
        let a = ObservationMsg::new(5, &observation(2), 10, None).unwrap();
        let b = ObservationMsg {
            timestamp_ns: 99,
            ..a
        };
        assert!(a.same_as(&b));
        let other_episode = ObservationMsg { episode: 6, ..a };
        assert!(!a.same_as(&other_episode));
        let mut moved = a;
        moved.ego.x += 1.0;
        assert!(!a.same_as(&moved));
    }

    fn plan(predicted: usize) -> Plan {
        let mut p = Plan {
            cycle: u64::MAX,
            observation: 12,
            action: Action::Slower,
            c_t: f32::MIN_POSITIVE,
            rule: SelectionRule::Ucb1,
            degraded: Some(Degradation::DeadlineMissed),
            prior: [0.0, -0.0, f32::NAN, 1.0, f32::MAX],
            root: [
                RootAction {
                    visits: u32::MAX,
                    q: f32::NEG_INFINITY,
                    prior: 0.2,
                },
                RootAction::default(),
                RootAction {
                    visits: 1,
                    q: f32::from_bits(7),
                    prior: -0.0,
                },
                RootAction::default(),
                RootAction::default(),
            ],
            predicted: heapless::Vec::new(),
            refused_expansions: u32::MAX,
            simulations: 50,
            shield: None,
        };
        for k in 0..predicted {
            p.predicted
                .push(PredictedStep {
                    action: Action::ALL[k % Action::COUNT],
                    pose: Pose {
                        x: k as f32 * 1e30,
                        y: -(k as f32),
                        heading: f32::INFINITY,
                    },
                    in_tree: k % 2 == 0,
                })
                .unwrap();
        }
        p
    }

    #[test]
    fn plans_round_trip_bit_for_bit() {
        for n in 0..=PREDICTED {
            let mut p = plan(n);
            for (rule, degraded) in [
                (SelectionRule::TrustPuct, None),
                (SelectionRule::Ucb1, Some(Degradation::NoValidAnswer)),
                (SelectionRule::Ucb1, Some(Degradation::LowTrust)),
                (SelectionRule::Ucb1, Some(Degradation::DeadlineMissed)),
            ] {
                p.rule = rule;
                p.degraded = degraded;
                for action in Action::ALL {
                    p.action = action;
                    let msg = PlanMsg::planned(3, &p, 9, Duration::from_micros(1500), n % 2 == 1);
                    assert_eq!(msg.status(), Ok(Status::Planned));
                    let back = Plan::try_from(&msg).unwrap();
                    assert!(same_bits(&back, &p));
                    assert_eq!(msg.action().unwrap(), action);
                    assert_eq!((msg.episode, msg.sequence), (3, 9));
                    assert_eq!(msg.planning_time(), Duration::from_micros(1500));
                    assert_eq!(msg.llm_deadline_missed().unwrap(), n % 2 == 1);
                    let again = msg.resent();
                    assert_eq!(again.status(), Ok(Status::Resent));
                    assert!(same_bits(&again.plan().unwrap(), &p));
                }
            }
        }
        let forever = PlanMsg::planned(0, &plan(0), 0, Duration::MAX, false);
        assert_eq!(forever.planning_time_ns, u64::MAX);
    }

    /// A shield report with `n` vetoes of edge values.
    fn report(n: usize, all_vetoed: bool) -> ShieldReport {
        let mut vetoes = heapless::Vec::new();
        for k in 0..n {
            vetoes
                .push(Veto {
                    action: Action::ALL[k],
                    vehicle: u32::MAX - k as u32,
                    reason: [
                        VetoReason::Creates,
                        VetoReason::Worsens,
                        VetoReason::Collides,
                    ][k % 3],
                    check: RssCheck {
                        d_lon: k as f32 * 1e30,
                        d_lat: f32::MIN_POSITIVE,
                        gap_lon: -(k as f32),
                        gap_lat: f32::NEG_INFINITY,
                    },
                })
                .unwrap();
        }
        ShieldReport { vetoes, all_vetoed }
    }

    #[test]
    fn the_shields_vetoes_round_trip_bit_for_bit() {
        let mut p = plan(2);
        let off = PlanMsg::planned(1, &p, 2, Duration::ZERO, false);
        assert_eq!((off.shield, off.veto_count), (0, 0));
        assert_eq!(off.plan().unwrap().shield, None);
        for n in 0..=Action::COUNT {
            for all in [false, true] {
                p.shield = Some(report(n, all));
                let msg = PlanMsg::planned(1, &p, 2, Duration::ZERO, false);
                assert_eq!(msg.shield, if all { 2 } else { 1 });
                assert_eq!(usize::from(msg.veto_count), n);
                assert!(same_bits(&msg.plan().unwrap(), &p), "{n} vetoes");
                assert!(same_bits(&msg.resent().plan().unwrap(), &p));
            }
        }
    }

    #[test]
    fn a_refusal_carries_its_reason_and_field_and_no_plan() {
        let refusal = Refusal {
            reason: Reason::Invalid,
            problem: Some(Problem::AboveRange),
            field: Field::Neighbour(30, VehicleField::Speed),
        };
        let msg = PlanMsg::refused(8, 4, 2, 1, refusal, Duration::from_micros(3));
        assert_eq!(msg.status(), Ok(Status::Refused(refusal)));
        assert_eq!((msg.episode, msg.observation, msg.sequence), (8, 4, 2));
        // neighbours[].speed is 48 + the core's code of speed (4).
        assert_eq!(
            (msg.reason, msg.problem, msg.field, msg.index),
            (5, 3, 52, 30)
        );
        assert_eq!(msg.action, Action::Idle as u8);
        assert_eq!(msg.plan(), Err(MsgError::Refused(refusal)));
        assert_eq!(msg.action(), Err(MsgError::Refused(refusal)));
        // A refusal stays one when sent again.
        assert_eq!(msg.resent(), msg);
    }

    #[test]
    fn invalid_plan_bytes_are_typed_errors() {
        let mut p = plan(3);
        p.shield = Some(report(1, false));
        let good = PlanMsg::planned(0, &p, 1, Duration::ZERO, false);
        type Spoil = fn(&mut PlanMsg);
        let cases: [(Spoil, MsgError); 15] = [
            (|m| m.action = 5, MsgError::Action(5)),
            (|m| m.rule = 2, MsgError::Rule(2)),
            (|m| m.degraded = 4, MsgError::Degradation(4)),
            (|m| m.predicted_count = 6, MsgError::PredictedCount(6)),
            (
                |m| m.predicted_count = u8::MAX,
                MsgError::PredictedCount(255),
            ),
            (|m| m.predicted[1].action = 9, MsgError::Action(9)),
            (|m| m.predicted[0].in_tree = 3, MsgError::Flag("in_tree", 3)),
            (|m| m.status = 3, MsgError::Status(3)),
            (
                |m| {
                    m.status = 2;
                    m.reason = 99;
                },
                MsgError::Reason(99),
            ),
            (
                |m| {
                    m.status = 2;
                    m.reason = 1;
                    m.field = 200;
                },
                MsgError::Field(200, 0),
            ),
            (
                |m| {
                    m.status = 2;
                    m.reason = 5;
                    m.problem = 9;
                },
                MsgError::Problem(9),
            ),
            (|m| m.shield = 3, MsgError::Shield(3)),
            (|m| m.veto_count = 6, MsgError::VetoCount(6)),
            (
                |m| {
                    m.shield = 0;
                    m.veto_count = 1;
                },
                MsgError::VetoCount(1),
            ),
            (|m| m.vetoes[0].reason = 3, MsgError::VetoReason(3)),
        ];
        for (spoil, expected) in cases {
            let mut m = good;
            spoil(&mut m);
            assert_eq!(m.plan(), Err(expected));
        }
        let mut m = good;
        m.deadline_missed = 7;
        assert_eq!(
            m.llm_deadline_missed(),
            Err(MsgError::Flag("deadline_missed", 7))
        );
        let mut m = good;
        m.action = 200;
        assert_eq!(m.action(), Err(MsgError::Action(200)));
    }
}
