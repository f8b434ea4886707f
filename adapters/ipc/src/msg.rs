//! The two payloads that cross shared memory: [`ObservationMsg`]
//! (controller → planner) and [`PlanMsg`] (planner → controller).
//!
//! iceoryx2 hands a subscriber the publisher's bytes in place, so each
//! payload is `#[repr(C)]`, fixed size, without pointers or `Drop`, every
//! byte a named field (the padding is explicit, so no byte is
//! uninitialised), and carries a versioned `type_name` that both sides
//! must agree on. Enums travel as `u8` codes: the reader checks each one
//! and returns a [`MsgError`] for a code it does not know, never a panic.
//! Converting a core value to its message and back gives the same value,
//! bit for bit (pinned by the tests, edge values included). Units are
//! those of the core: m, m/s, m/s², rad, s.

use core::fmt;
use core::time::Duration;
use ctrail_core::Action;
use ctrail_core::mcts::SelectionRule;
use ctrail_core::mcts::tree::{PREDICTED_STEPS, PredictedStep, RootAction};
use ctrail_core::observation::{
    DEFAULT_NEIGHBOURS, Observation, RoadObservation, Scenario, VehicleObservation,
};
use ctrail_core::planner::{Degradation, Plan};
use ctrail_core::relation::Pose;
use iceoryx2::prelude::ZeroCopySend;

/// Neighbours an [`ObservationMsg`] holds: the core's default capacity.
pub const NEIGHBOURS: usize = DEFAULT_NEIGHBOURS;

/// Predicted ego poses a [`PlanMsg`] holds: the search's principal
/// variation length.
pub const PREDICTED: usize = PREDICTED_STEPS;

/// Why a message's bytes are not a valid core value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MsgError {
    /// The scenario code is not one of [`Scenario::ALL`].
    Scenario(u8),
    /// More neighbours claimed than [`NEIGHBOURS`].
    NeighbourCount(u8),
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
}

impl fmt::Display for MsgError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MsgError::Scenario(c) => write!(f, "unknown scenario code {c}"),
            MsgError::NeighbourCount(n) => {
                write!(f, "{n} neighbours claimed, at most {NEIGHBOURS} fit")
            }
            MsgError::Action(c) => write!(f, "unknown action code {c}"),
            MsgError::Rule(c) => write!(f, "unknown selection rule code {c}"),
            MsgError::Degradation(c) => write!(f, "unknown degradation code {c}"),
            MsgError::PredictedCount(n) => {
                write!(f, "{n} predicted poses claimed, at most {PREDICTED} fit")
            }
            MsgError::Flag(field, v) => write!(f, "{field} is {v}, not 0 or 1"),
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

/// One cycle's observation, controller → planner: [`Observation`] plus
/// the controller's clock and the reward of the step that led here (the
/// planner's `update` needs it, SPEC §6.3). 1 232 bytes.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("ctrail::ObservationMsg/1")]
pub struct ObservationMsg {
    /// Sequence number of the observation (the policy step).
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
    /// Explicit tail padding, written as zeros.
    pub reserved_tail: u32,
}

impl ObservationMsg {
    /// The message of `observation`, stamped `timestamp_ns` on the
    /// publisher's clock, with the reward of the step that led to it.
    #[must_use]
    pub fn new(observation: &Observation, timestamp_ns: u64, reward: Option<f32>) -> Self {
        let mut neighbours = [VehicleMsg::default(); NEIGHBOURS];
        for (slot, n) in neighbours.iter_mut().zip(&observation.neighbours) {
            *slot = VehicleMsg::from(n);
        }
        let road = &observation.road;
        ObservationMsg {
            sequence: observation.sequence,
            timestamp_ns,
            time: observation.time,
            reward: reward.unwrap_or(0.0),
            has_reward: u8::from(reward.is_some()),
            // An `Observation<NEIGHBOURS>` holds at most 32 entries.
            neighbour_count: u8::try_from(observation.neighbours.len()).unwrap_or(u8::MAX),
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
            reserved_tail: 0,
        }
    }

    /// The core's observation these bytes describe.
    ///
    /// # Errors
    /// An unknown scenario code or more neighbours than fit.
    pub fn observation(&self) -> Result<Observation, MsgError> {
        let scenario = Scenario::ALL
            .get(usize::from(self.road.scenario))
            .copied()
            .ok_or(MsgError::Scenario(self.road.scenario))?;
        let count = usize::from(self.neighbour_count);
        let valid = self
            .neighbours
            .get(..count)
            .ok_or(MsgError::NeighbourCount(self.neighbour_count))?;
        let mut neighbours = heapless::Vec::new();
        for n in valid {
            neighbours
                .push(VehicleObservation::from(n))
                .map_err(|_| MsgError::NeighbourCount(self.neighbour_count))?;
        }
        Ok(Observation {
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
        })
    }

    /// The reward of the step that led here (`None` at the first
    /// observation of an episode).
    ///
    /// # Errors
    /// `has_reward` is neither 0 nor 1.
    pub fn previous_reward(&self) -> Result<Option<f32>, MsgError> {
        Ok(flag("has_reward", self.has_reward)?.then_some(self.reward))
    }
}

impl TryFrom<&ObservationMsg> for Observation {
    type Error = MsgError;

    fn try_from(msg: &ObservationMsg) -> Result<Self, MsgError> {
        msg.observation()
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

/// The plan for one observation, planner → controller: every field of the
/// core's [`Plan`] plus the publisher's sequence, the planning time and
/// whether the LLM missed its deadline. 216 bytes.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("ctrail::PlanMsg/1")]
pub struct PlanMsg {
    /// Plans published by this planner process, counting from 0.
    pub sequence: u64,
    /// Sequence number of the observation it answers.
    pub observation: u64,
    /// The planner's cycle (plans made since the planner started).
    pub cycle: u64,
    /// From the observation's receipt to the plan's publication, ns.
    pub planning_time_ns: u64,
    /// The meta-action to execute (SPEC §1 index).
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
    /// Explicit padding, written as zeros.
    pub reserved: [u8; 3],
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
    /// Explicit tail padding, written as zeros.
    pub reserved_tail: u32,
}

impl PlanMsg {
    /// The message of `plan`, the planner's `sequence`-th, made in
    /// `planning_time`.
    #[must_use]
    pub fn new(plan: &Plan, sequence: u64, planning_time: Duration, deadline_missed: bool) -> Self {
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
        PlanMsg {
            sequence,
            observation: plan.observation,
            cycle: plan.cycle,
            planning_time_ns: u64::try_from(planning_time.as_nanos()).unwrap_or(u64::MAX),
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
            reserved: [0; 3],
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
            reserved_tail: 0,
        }
    }

    /// The core's plan these bytes describe.
    ///
    /// # Errors
    /// An unknown action, rule or degradation code, or more predicted
    /// poses than fit.
    pub fn plan(&self) -> Result<Plan, MsgError> {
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
        })
    }

    /// The action alone, for a controller that needs nothing else.
    ///
    /// # Errors
    /// An unknown action code.
    pub fn action(&self) -> Result<Action, MsgError> {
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

fn scenario_code(s: Scenario) -> u8 {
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

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{offset_of, size_of};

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
    fn layouts_are_pinned() {
        assert_eq!(size_of::<VehicleMsg>(), 36);
        assert_eq!(size_of::<RoadMsg>(), 12);
        assert_eq!(size_of::<ObservationMsg>(), 1232);
        assert_eq!(offset_of!(ObservationMsg, sequence), 0);
        assert_eq!(offset_of!(ObservationMsg, timestamp_ns), 8);
        assert_eq!(offset_of!(ObservationMsg, time), 16);
        assert_eq!(offset_of!(ObservationMsg, reward), 20);
        assert_eq!(offset_of!(ObservationMsg, has_reward), 24);
        assert_eq!(offset_of!(ObservationMsg, neighbour_count), 25);
        assert_eq!(offset_of!(ObservationMsg, road), 28);
        assert_eq!(offset_of!(ObservationMsg, ego), 40);
        assert_eq!(offset_of!(ObservationMsg, neighbours), 76);
        assert_eq!(offset_of!(ObservationMsg, reserved_tail), 1228);
        assert_eq!(offset_of!(VehicleMsg, x), 12);
        assert_eq!(offset_of!(VehicleMsg, target_speed), 32);
        assert_eq!(offset_of!(RoadMsg, speed_limit), 4);

        assert_eq!(size_of::<RootMsg>(), 12);
        assert_eq!(size_of::<PoseMsg>(), 16);
        assert_eq!(size_of::<PlanMsg>(), 216);
        assert_eq!(offset_of!(PlanMsg, observation), 8);
        assert_eq!(offset_of!(PlanMsg, cycle), 16);
        assert_eq!(offset_of!(PlanMsg, planning_time_ns), 24);
        assert_eq!(offset_of!(PlanMsg, action), 32);
        assert_eq!(offset_of!(PlanMsg, deadline_missed), 36);
        assert_eq!(offset_of!(PlanMsg, c_t), 40);
        assert_eq!(offset_of!(PlanMsg, prior), 52);
        assert_eq!(offset_of!(PlanMsg, root), 72);
        assert_eq!(offset_of!(PlanMsg, predicted), 132);
        assert_eq!(offset_of!(PlanMsg, reserved_tail), 212);
        assert_eq!(offset_of!(PoseMsg, x), 4);
    }

    #[test]
    fn observations_round_trip_bit_for_bit() {
        for n in [0, 1, 7, NEIGHBOURS] {
            let obs = observation(n);
            for reward in [None, Some(0.0), Some(1.0), Some(f32::NAN)] {
                let msg = ObservationMsg::new(&obs, u64::MAX - 3, reward);
                assert_eq!(usize::from(msg.neighbour_count), n);
                let back = Observation::try_from(&msg).unwrap();
                assert!(same_bits(&back, &obs), "{n} neighbours");
                let r = msg.previous_reward().unwrap();
                assert_eq!(r.map(f32::to_bits), reward.map(f32::to_bits));
                assert_eq!(msg.timestamp_ns, u64::MAX - 3);
            }
        }
        for scenario in Scenario::ALL {
            let mut obs = observation(2);
            obs.road.scenario = scenario;
            let msg = ObservationMsg::new(&obs, 0, None);
            assert_eq!(msg.observation().unwrap().road.scenario, scenario);
        }
    }

    #[test]
    fn invalid_observation_bytes_are_typed_errors() {
        let good = ObservationMsg::new(&observation(3), 0, Some(0.5));
        let mut m = good;
        m.road.scenario = 4;
        assert_eq!(m.observation(), Err(MsgError::Scenario(4)));
        for n in [33u8, 200, u8::MAX] {
            let mut m = good;
            m.neighbour_count = n;
            assert_eq!(m.observation(), Err(MsgError::NeighbourCount(n)));
        }
        let mut m = good;
        m.has_reward = 2;
        assert_eq!(m.previous_reward(), Err(MsgError::Flag("has_reward", 2)));
        assert_eq!(
            MsgError::NeighbourCount(40).to_string(),
            "40 neighbours claimed, at most 32 fit"
        );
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
                    let msg = PlanMsg::new(&p, 9, Duration::from_micros(1500), n % 2 == 1);
                    let back = Plan::try_from(&msg).unwrap();
                    assert!(same_bits(&back, &p));
                    assert_eq!(msg.action().unwrap(), action);
                    assert_eq!(msg.sequence, 9);
                    assert_eq!(msg.planning_time(), Duration::from_micros(1500));
                    assert_eq!(msg.llm_deadline_missed().unwrap(), n % 2 == 1);
                }
            }
        }
        let forever = PlanMsg::new(&plan(0), 0, Duration::MAX, false);
        assert_eq!(forever.planning_time_ns, u64::MAX);
    }

    #[test]
    fn invalid_plan_bytes_are_typed_errors() {
        let good = PlanMsg::new(&plan(3), 1, Duration::ZERO, false);
        type Spoil = fn(&mut PlanMsg);
        let cases: [(Spoil, MsgError); 7] = [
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
