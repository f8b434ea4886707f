//! What a [`PlanMsg`](crate::PlanMsg) says about the observation it
//! answers: planned, resent, or refused — and, for a refusal, why
//! ([`Reason`], with the core's [`Problem`] when its validation refused a
//! value) and which field of the [`ObservationMsg`](crate::ObservationMsg)
//! it is about ([`Field`], with the array index for a neighbour; a
//! vehicle's fields keep the core's [`VehicleField`] codes).
//!
//! Every code here is part of the wire format (`docs/ipc.md` tables
//! them): a code keeps its meaning for as long as the message's type name
//! keeps its version; new codes may be added, none is reused.

use core::fmt;
pub use ctrail_core::validate::{ObservationError, ObservationField, Problem, VehicleField};

/// How the planner answered an observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// A plan searched for this observation.
    Planned,
    /// The plan already made for this observation, sent again because the
    /// same observation came again (no new search).
    Resent,
    /// No plan: the observation was refused.
    Refused(Refusal),
}

impl Status {
    /// The `status` byte: 0 planned, 1 resent, 2 refused.
    #[must_use]
    pub const fn code(self) -> u8 {
        match self {
            Status::Planned => 0,
            Status::Resent => 1,
            Status::Refused(_) => 2,
        }
    }
}

/// Why an observation was refused, and what about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Refusal {
    /// Why.
    pub reason: Reason,
    /// With [`Reason::Invalid`]: what the core's validation found wrong
    /// with the field (its stable code travels as is).
    pub problem: Option<Problem>,
    /// The field of the observation message it is about.
    pub field: Field,
}

impl Refusal {
    /// A refusal for `reason` about `field`.
    #[must_use]
    pub const fn new(reason: Reason, field: Field) -> Self {
        Refusal {
            reason,
            problem: None,
            field,
        }
    }
}

impl From<ObservationError> for Refusal {
    /// The core's validation refused a value: [`Reason::Invalid`] with its
    /// problem, about the same field.
    fn from(e: ObservationError) -> Self {
        Refusal {
            reason: Reason::Invalid,
            problem: Some(e.problem),
            field: Field::from(e.field),
        }
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.problem {
            Some(problem) => write!(f, "{} {problem}", self.field),
            None => write!(f, "{}: {}", self.field, self.reason.describe()),
        }
    }
}

/// Why an observation was refused (the `reason` code of a plan message).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Reason {
    /// A code field holds a value no table knows (e.g. scenario 9).
    UnknownCode = 1,
    /// More entries claimed than the array holds.
    OverCapacity = 2,
    /// A yes/no byte that is neither 0 nor 1.
    NotAFlag = 3,
    /// A reserved (padding) byte that is not 0.
    ReservedNotZero = 4,
    /// The core's validation refused a value (`Observation::validate`,
    /// the reward's range): the refusal's [`Problem`] says how.
    Invalid = 5,
    /// A sequence number below the last one answered in this episode.
    SequenceBackwards = 6,
    /// The sequence number of an observation already answered in this
    /// episode, with other contents.
    SequenceReused = 7,
    /// The planner could not build its world from the observation (e.g. a
    /// lane the scenario's road does not have).
    WorldModel = 8,
    /// The planner refused the observation for another reason.
    Planner = 9,
    /// A newer observation arrived before this one was answered: only the
    /// newest is planned for.
    Superseded = 10,
}

impl Reason {
    /// Every reason, in code order.
    pub const ALL: [Reason; 10] = [
        Reason::UnknownCode,
        Reason::OverCapacity,
        Reason::NotAFlag,
        Reason::ReservedNotZero,
        Reason::Invalid,
        Reason::SequenceBackwards,
        Reason::SequenceReused,
        Reason::WorldModel,
        Reason::Planner,
        Reason::Superseded,
    ];

    /// The wire code.
    #[must_use]
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The reason of `code`, if it is one.
    #[must_use]
    pub fn from_code(code: u8) -> Option<Reason> {
        Reason::ALL.into_iter().find(|r| r.code() == code)
    }

    /// A stable lower-case name (`unknown_code`, …), for logs and tables.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Reason::UnknownCode => "unknown_code",
            Reason::OverCapacity => "over_capacity",
            Reason::NotAFlag => "not_a_flag",
            Reason::ReservedNotZero => "reserved_not_zero",
            Reason::Invalid => "invalid",
            Reason::SequenceBackwards => "sequence_backwards",
            Reason::SequenceReused => "sequence_reused",
            Reason::WorldModel => "world_model",
            Reason::Planner => "planner",
            Reason::Superseded => "superseded",
        }
    }

    /// A few words for people.
    #[must_use]
    pub const fn describe(self) -> &'static str {
        match self {
            Reason::UnknownCode => "unknown code",
            Reason::OverCapacity => "more entries than fit",
            Reason::NotAFlag => "neither 0 nor 1",
            Reason::ReservedNotZero => "reserved byte not 0",
            Reason::Invalid => "not a valid value",
            Reason::SequenceBackwards => "below the last sequence answered in this episode",
            Reason::SequenceReused => "already answered in this episode, with other contents",
            Reason::WorldModel => "the planner cannot build its world from it",
            Reason::Planner => "the planner refused it",
            Reason::Superseded => "a newer observation arrived before it was answered",
        }
    }
}

/// A field of an [`ObservationMsg`](crate::ObservationMsg): what a
/// refusal is about. On the wire a `field` code and an `index` byte (the
/// neighbour's position in `neighbours`, 0 for every other field).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Field {
    /// Not about one field (code 0).
    Whole,
    /// `episode` (1).
    Episode,
    /// `sequence` (2).
    Sequence,
    /// `timestamp_ns` (3).
    TimestampNs,
    /// `time` (4).
    Time,
    /// `reward` (5).
    Reward,
    /// `has_reward` (6).
    HasReward,
    /// `neighbour_count` (7).
    NeighbourCount,
    /// `reserved` (8).
    Reserved,
    /// `road.scenario` (16).
    RoadScenario,
    /// `road.lanes` (17).
    RoadLanes,
    /// `road.reserved` (18).
    RoadReserved,
    /// `road.speed_limit` (19).
    RoadSpeedLimit,
    /// `road.length` (20).
    RoadLength,
    /// A field of `ego` (32 + the core's [`VehicleField`] code).
    Ego(VehicleField),
    /// A field of `neighbours[index]` (48 + the core's [`VehicleField`]
    /// code).
    Neighbour(u8, VehicleField),
}

impl From<ObservationField> for Field {
    /// The message's field of a field the core names (a neighbour past
    /// the message's 31 is never named: an observation read from a
    /// message has no more).
    fn from(f: ObservationField) -> Self {
        match f {
            ObservationField::Time => Field::Time,
            ObservationField::Lanes => Field::RoadLanes,
            ObservationField::SpeedLimit => Field::RoadSpeedLimit,
            ObservationField::Length => Field::RoadLength,
            ObservationField::Reward => Field::Reward,
            ObservationField::Ego(v) => Field::Ego(v),
            ObservationField::Neighbour { index, field } => {
                Field::Neighbour(u8::try_from(index).unwrap_or(u8::MAX), field)
            }
        }
    }
}

/// Codes of the fields that are not vehicle fields.
const PLAIN_FIELDS: [(Field, u8, &str); 14] = [
    (Field::Whole, 0, "observation"),
    (Field::Episode, 1, "episode"),
    (Field::Sequence, 2, "sequence"),
    (Field::TimestampNs, 3, "timestamp_ns"),
    (Field::Time, 4, "time"),
    (Field::Reward, 5, "reward"),
    (Field::HasReward, 6, "has_reward"),
    (Field::NeighbourCount, 7, "neighbour_count"),
    (Field::Reserved, 8, "reserved"),
    (Field::RoadScenario, 16, "road.scenario"),
    (Field::RoadLanes, 17, "road.lanes"),
    (Field::RoadReserved, 18, "road.reserved"),
    (Field::RoadSpeedLimit, 19, "road.speed_limit"),
    (Field::RoadLength, 20, "road.length"),
];

/// The first code of the ego's fields.
const EGO_BASE: u8 = 32;
/// The first code of a neighbour's fields.
const NEIGHBOUR_BASE: u8 = 48;

impl Field {
    /// The wire `(field, index)` pair.
    #[must_use]
    pub fn code(self) -> (u8, u8) {
        match self {
            Field::Ego(v) => (EGO_BASE + v.code(), 0),
            Field::Neighbour(k, v) => (NEIGHBOUR_BASE + v.code(), k),
            plain => (
                PLAIN_FIELDS
                    .iter()
                    .find(|(f, _, _)| *f == plain)
                    .map_or(0, |(_, c, _)| *c),
                0,
            ),
        }
    }

    /// The field of a wire `(field, index)` pair, if it names one (the
    /// index must be 0 for a field that is not a neighbour's).
    #[must_use]
    pub fn from_code(code: u8, index: u8) -> Option<Field> {
        let vehicle = |base: u8| code.checked_sub(base).and_then(VehicleField::from_code);
        if let Some(v) = vehicle(NEIGHBOUR_BASE) {
            return Some(Field::Neighbour(index, v));
        }
        if index != 0 {
            return None;
        }
        if let Some(v) = vehicle(EGO_BASE) {
            return Some(Field::Ego(v));
        }
        PLAIN_FIELDS
            .iter()
            .find(|(_, c, _)| *c == code)
            .map(|(f, _, _)| *f)
    }

    /// Every field code with its name (neighbours' as `neighbours[].x`),
    /// in code order: the table of `docs/ipc.md` and of the Python mirror.
    #[must_use]
    pub fn table() -> Vec<(u8, String)> {
        let mut rows: Vec<(u8, String)> = PLAIN_FIELDS
            .iter()
            .map(|(_, c, n)| (*c, (*n).to_owned()))
            .collect();
        for v in VehicleField::ALL {
            rows.push((EGO_BASE + v as u8, format!("ego.{}", v.name())));
        }
        for v in VehicleField::ALL {
            rows.push((
                NEIGHBOUR_BASE + v as u8,
                format!("neighbours[].{}", v.name()),
            ));
        }
        rows
    }
}

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Field::Ego(v) => write!(f, "ego.{}", v.name()),
            Field::Neighbour(k, v) => write!(f, "neighbours[{k}].{}", v.name()),
            plain => f.write_str(
                PLAIN_FIELDS
                    .iter()
                    .find(|(p, _, _)| p == plain)
                    .map_or("observation", |(_, _, n)| n),
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_field_code_reads_back_as_its_field() {
        let mut fields: Vec<Field> = PLAIN_FIELDS.iter().map(|(f, _, _)| *f).collect();
        for v in VehicleField::ALL {
            fields.push(Field::Ego(v));
            fields.push(Field::Neighbour(0, v));
            fields.push(Field::Neighbour(30, v));
        }
        let mut seen = std::collections::HashSet::new();
        for f in fields {
            let (code, index) = f.code();
            assert_eq!(Field::from_code(code, index), Some(f), "{f}");
            assert!(seen.insert((code, index)), "{f} shares its code");
        }
        assert_eq!(Field::from_code(9, 0), None);
        assert_eq!(Field::from_code(EGO_BASE + 9, 0), None);
        // The core's fields, as the core's validation names them.
        let core = ObservationField::Neighbour {
            index: 4,
            field: VehicleField::Speed,
        };
        assert_eq!(Field::from(core), Field::Neighbour(4, VehicleField::Speed));
        assert_eq!(Field::from(core).code(), (48 + 4, 4));
        assert_eq!(Field::from(ObservationField::Lanes), Field::RoadLanes);
        assert_eq!(Field::from_code(1, 3), None, "an index on a plain field");
        assert_eq!(Field::table().len(), PLAIN_FIELDS.len() + 18);
        assert_eq!(
            Field::Neighbour(4, VehicleField::Speed).to_string(),
            "neighbours[4].speed"
        );
    }

    #[test]
    fn every_reason_code_reads_back_and_unknown_ones_do_not() {
        for r in Reason::ALL {
            assert_eq!(Reason::from_code(r.code()), Some(r));
        }
        assert_eq!(Reason::from_code(0), None);
        assert_eq!(Reason::from_code(11), None);
        let refusal = Refusal::new(Reason::UnknownCode, Field::RoadScenario);
        assert_eq!(refusal.to_string(), "road.scenario: unknown code");
        assert_eq!(Status::Refused(refusal).code(), 2);
        let invalid = Refusal::from(ObservationError {
            field: ObservationField::Ego(VehicleField::X),
            problem: Problem::NonFinite,
        });
        assert_eq!(invalid.reason, Reason::Invalid);
        assert_eq!(invalid.to_string(), "ego.x is not finite");
    }
}
