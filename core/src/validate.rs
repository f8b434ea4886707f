//! What a physically valid observation is, and the typed error that names
//! the first field outside it.
//!
//! Every entry of the planner (the [`Planner`](crate::planner::Planner)
//! itself, and through it the bridge, `ctrail serve`, log replay and the
//! C ABI) checks an observation with [`Observation::validate`] before it
//! builds anything from it. The ranges are wide enough for every scene the
//! compact simulator produces in every scenario and for the highD and rounD
//! recordings (a test of each holds them to that), and narrow enough that
//! the work of one cycle depends on the capacities alone, never on the
//! values: `f32` positions stay metre-accurate, speeds move a vehicle a few
//! metres per frame, and every angle the simulator takes a sine of stays
//! in the fast argument reduction of `libm`.
//!
//! | field | range | unit |
//! |---|---|---|
//! | `time` | `[0, 1e6]` | s |
//! | `road.lanes` | `[1, 16]` | lanes |
//! | `road.speed_limit` | `[0, 100]` | m/s |
//! | `road.length` | `[1, 1e5]` | m |
//! | `x`, `y` | `[-1e5, 1e5]` | m |
//! | `heading` | `[-1024π, 1024π]` | rad |
//! | `speed`, `target_speed` | `[-100, 100]` | m/s |
//! | `accel` | `[-100, 100]` | m/s² |
//! | `lane`, `target_lane` | `[0, 15]`, and below `road.lanes` on a highway | index |
//! | `id` | any, but no two vehicles share one | — |
//! | reward | `[0, 1]`, or absent | — |
//!
//! Every number must also be finite. Each violation is an
//! [`ObservationError`]: the [`ObservationField`] and the [`Problem`], both
//! with stable numeric codes for the IPC status message and the C ABI.

use crate::observation::{Observation, Scenario, VehicleObservation};
use core::f32::consts::PI;
use core::fmt;

/// Largest `|x|` and `|y|` of a vehicle, m (100 km: `f32` still resolves 8 mm there).
pub const MAX_ABS_POSITION: f32 = 1.0e5;
/// Largest `|speed|` and `|target_speed|`, m/s (360 km/h).
pub const MAX_ABS_SPEED: f32 = 100.0;
/// Largest `|accel|`, m/s² (about 10 g).
pub const MAX_ABS_ACCEL: f32 = 100.0;
/// Largest `|heading|`, rad: 512 turns either way. The simulator never
/// wraps a heading (as highway-env), so a vehicle that keeps circling a
/// roundabout adds 2π a lap (150 steps run past the episode's end reach
/// 22 rad); sines of angles this size still take the fast argument
/// reduction.
pub const MAX_ABS_HEADING: f32 = 1024.0 * PI;
/// Largest road speed limit, m/s.
pub const MAX_SPEED_LIMIT: f32 = 100.0;
/// Shortest road, m.
pub const MIN_ROAD_LENGTH: f32 = 1.0;
/// Longest road, m.
pub const MAX_ROAD_LENGTH: f32 = 1.0e5;
/// Longest time since the episode began, s (11.6 days).
pub const MAX_TIME: f32 = 1.0e6;
/// Most lanes of a road; lane indices lie in `0..MAX_LANES`.
pub const MAX_LANES: u8 = 16;
/// Largest neighbour index a field code can name; a later neighbour of an
/// observation with more slots is named by this index.
pub const MAX_NAMED_NEIGHBOUR: u16 = 4093;

/// A field of one vehicle ([`VehicleObservation`]), with its stable code.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum VehicleField {
    /// `id` (code 0).
    Id,
    /// `x` (code 1).
    X,
    /// `y` (code 2).
    Y,
    /// `heading` (code 3).
    Heading,
    /// `speed` (code 4).
    Speed,
    /// `accel` (code 5).
    Accel,
    /// `lane` (code 6).
    Lane,
    /// `target_lane` (code 7).
    TargetLane,
    /// `target_speed` (code 8).
    TargetSpeed,
}

impl VehicleField {
    /// Every field, in code order.
    pub const ALL: [VehicleField; 9] = [
        VehicleField::Id,
        VehicleField::X,
        VehicleField::Y,
        VehicleField::Heading,
        VehicleField::Speed,
        VehicleField::Accel,
        VehicleField::Lane,
        VehicleField::TargetLane,
        VehicleField::TargetSpeed,
    ];

    /// Its stable code (`0..=8`).
    #[must_use]
    pub const fn code(self) -> u8 {
        match self {
            VehicleField::Id => 0,
            VehicleField::X => 1,
            VehicleField::Y => 2,
            VehicleField::Heading => 3,
            VehicleField::Speed => 4,
            VehicleField::Accel => 5,
            VehicleField::Lane => 6,
            VehicleField::TargetLane => 7,
            VehicleField::TargetSpeed => 8,
        }
    }

    /// The field of a code.
    #[must_use]
    pub fn from_code(code: u8) -> Option<VehicleField> {
        VehicleField::ALL.into_iter().find(|f| f.code() == code)
    }

    /// Its name in the observation's serde form.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            VehicleField::Id => "id",
            VehicleField::X => "x",
            VehicleField::Y => "y",
            VehicleField::Heading => "heading",
            VehicleField::Speed => "speed",
            VehicleField::Accel => "accel",
            VehicleField::Lane => "lane",
            VehicleField::TargetLane => "target_lane",
            VehicleField::TargetSpeed => "target_speed",
        }
    }

    /// Its valid range, inclusive (lanes: on any road; a highway also
    /// needs the index below its `lanes`); `None` for the id.
    #[must_use]
    pub const fn range(self) -> Option<(f32, f32)> {
        match self {
            VehicleField::Id => None,
            VehicleField::X | VehicleField::Y => Some((-MAX_ABS_POSITION, MAX_ABS_POSITION)),
            VehicleField::Heading => Some((-MAX_ABS_HEADING, MAX_ABS_HEADING)),
            VehicleField::Speed | VehicleField::TargetSpeed => {
                Some((-MAX_ABS_SPEED, MAX_ABS_SPEED))
            }
            VehicleField::Accel => Some((-MAX_ABS_ACCEL, MAX_ABS_ACCEL)),
            VehicleField::Lane | VehicleField::TargetLane => Some((0.0, (MAX_LANES - 1) as f32)),
        }
    }
}

/// A field of an observation (or the reward that comes with it), with its
/// stable `u16` code: the high twelve bits say whose field (0 the road and
/// the message, 1 the ego, `k + 2` neighbour `k`), the low four bits which.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ObservationField {
    /// `time` (code `0x001`).
    Time,
    /// `road.lanes` (code `0x002`).
    Lanes,
    /// `road.speed_limit` (code `0x003`).
    SpeedLimit,
    /// `road.length` (code `0x004`).
    Length,
    /// The reward of the step that led to the observation (code `0x005`).
    Reward,
    /// A field of the ego (code `0x010 | field`).
    Ego(VehicleField),
    /// A field of neighbour `index` (code `(index + 2) << 4 | field`).
    Neighbour {
        /// Its rank in `neighbours` (at most [`MAX_NAMED_NEIGHBOUR`]).
        index: u16,
        /// Which of its fields.
        field: VehicleField,
    },
}

impl ObservationField {
    /// Its stable code (see the type's doc).
    #[must_use]
    pub const fn code(self) -> u16 {
        match self {
            ObservationField::Time => 0x001,
            ObservationField::Lanes => 0x002,
            ObservationField::SpeedLimit => 0x003,
            ObservationField::Length => 0x004,
            ObservationField::Reward => 0x005,
            ObservationField::Ego(f) => 0x010 | f.code() as u16,
            ObservationField::Neighbour { index, field } => {
                let index = if index > MAX_NAMED_NEIGHBOUR {
                    MAX_NAMED_NEIGHBOUR
                } else {
                    index
                };
                ((index + 2) << 4) | field.code() as u16
            }
        }
    }

    /// The field of a code.
    #[must_use]
    pub fn from_code(code: u16) -> Option<ObservationField> {
        let field = u8::try_from(code & 0xF)
            .ok()
            .and_then(VehicleField::from_code);
        match code >> 4 {
            0 => match code {
                0x001 => Some(ObservationField::Time),
                0x002 => Some(ObservationField::Lanes),
                0x003 => Some(ObservationField::SpeedLimit),
                0x004 => Some(ObservationField::Length),
                0x005 => Some(ObservationField::Reward),
                _ => None,
            },
            1 => field.map(ObservationField::Ego),
            whose => field.map(|field| ObservationField::Neighbour {
                index: whose - 2,
                field,
            }),
        }
    }

    /// Its valid range, inclusive (`None` for an id).
    #[must_use]
    pub const fn range(self) -> Option<(f32, f32)> {
        match self {
            ObservationField::Time => Some((0.0, MAX_TIME)),
            ObservationField::Lanes => Some((1.0, MAX_LANES as f32)),
            ObservationField::SpeedLimit => Some((0.0, MAX_SPEED_LIMIT)),
            ObservationField::Length => Some((MIN_ROAD_LENGTH, MAX_ROAD_LENGTH)),
            ObservationField::Reward => Some((0.0, 1.0)),
            ObservationField::Ego(f) | ObservationField::Neighbour { field: f, .. } => f.range(),
        }
    }
}

impl fmt::Display for ObservationField {
    /// `time`, `road.lanes`, `ego.speed`, `neighbours[3].x`, `reward`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ObservationField::Time => f.write_str("time"),
            ObservationField::Lanes => f.write_str("road.lanes"),
            ObservationField::SpeedLimit => f.write_str("road.speed_limit"),
            ObservationField::Length => f.write_str("road.length"),
            ObservationField::Reward => f.write_str("reward"),
            ObservationField::Ego(v) => write!(f, "ego.{}", v.name()),
            ObservationField::Neighbour { index, field } => {
                write!(f, "neighbours[{index}].{}", field.name())
            }
        }
    }
}

/// What is wrong with a field, with its stable `u8` code.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Problem {
    /// NaN or infinite (code 1).
    NonFinite,
    /// Below the field's range (code 2).
    BelowRange,
    /// Above the field's range (a lane index: beyond the road's lanes) (code 3).
    AboveRange,
    /// Another vehicle of the observation has the same id (code 4).
    RepeatedId,
}

impl Problem {
    /// Every problem, in code order.
    pub const ALL: [Problem; 4] = [
        Problem::NonFinite,
        Problem::BelowRange,
        Problem::AboveRange,
        Problem::RepeatedId,
    ];

    /// Its stable code (`1..=4`; 0 is left for "no problem" on the wire).
    #[must_use]
    pub const fn code(self) -> u8 {
        match self {
            Problem::NonFinite => 1,
            Problem::BelowRange => 2,
            Problem::AboveRange => 3,
            Problem::RepeatedId => 4,
        }
    }

    /// The problem of a code.
    #[must_use]
    pub fn from_code(code: u8) -> Option<Problem> {
        Problem::ALL.into_iter().find(|p| p.code() == code)
    }
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Problem::NonFinite => "is not finite",
            Problem::BelowRange => "is below its range",
            Problem::AboveRange => "is above its range",
            Problem::RepeatedId => "repeats another vehicle's id",
        })
    }
}

/// Why an observation is not physically valid: the first field at fault
/// (road, then ego, then neighbours in order; fields in code order).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ObservationError {
    /// The field.
    pub field: ObservationField,
    /// What is wrong with it.
    pub problem: Problem,
}

impl fmt::Display for ObservationError {
    /// `neighbours[2].speed is above its range [-100, 100]`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {}", self.field, self.problem)?;
        match (self.problem, self.field.range()) {
            (Problem::BelowRange | Problem::AboveRange, Some((lo, hi))) => {
                write!(f, " [{lo}, {hi}]")?;
                if matches!(
                    self.field,
                    ObservationField::Ego(VehicleField::Lane | VehicleField::TargetLane)
                        | ObservationField::Neighbour {
                            field: VehicleField::Lane | VehicleField::TargetLane,
                            ..
                        }
                ) {
                    f.write_str(" (on a highway: below road.lanes)")?;
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
}

/// `value` within the field's range, finite.
fn in_range(field: ObservationField, value: f32) -> Result<(), ObservationError> {
    let problem = if !value.is_finite() {
        Some(Problem::NonFinite)
    } else {
        match field.range() {
            Some((lo, _)) if value < lo => Some(Problem::BelowRange),
            Some((_, hi)) if value > hi => Some(Problem::AboveRange),
            _ => None,
        }
    };
    match problem {
        Some(problem) => Err(ObservationError { field, problem }),
        None => Ok(()),
    }
}

/// A lane index: in `0..MAX_LANES`, and below `lanes` on a highway (the
/// other scenarios' roads have their own lane counts per section).
fn lane_in_range(
    field: ObservationField,
    lane: i32,
    lanes: u8,
    scenario: Scenario,
) -> Result<(), ObservationError> {
    let top = if scenario == Scenario::Highway {
        i32::from(lanes.min(MAX_LANES))
    } else {
        i32::from(MAX_LANES)
    };
    let problem = if lane < 0 {
        Some(Problem::BelowRange)
    } else if lane >= top {
        Some(Problem::AboveRange)
    } else {
        None
    };
    match problem {
        Some(problem) => Err(ObservationError { field, problem }),
        None => Ok(()),
    }
}

/// Checks one vehicle; `name` turns one of its fields into the
/// observation's field (ego or neighbour `k`).
fn vehicle(
    v: &VehicleObservation,
    lanes: u8,
    scenario: Scenario,
    name: impl Fn(VehicleField) -> ObservationField,
) -> Result<(), ObservationError> {
    for (field, value) in [
        (VehicleField::X, v.x),
        (VehicleField::Y, v.y),
        (VehicleField::Heading, v.heading),
        (VehicleField::Speed, v.speed),
        (VehicleField::Accel, v.accel),
    ] {
        in_range(name(field), value)?;
    }
    lane_in_range(name(VehicleField::Lane), v.lane, lanes, scenario)?;
    lane_in_range(
        name(VehicleField::TargetLane),
        v.target_lane,
        lanes,
        scenario,
    )?;
    in_range(name(VehicleField::TargetSpeed), v.target_speed)
}

fn neighbour_field(k: usize) -> impl Fn(VehicleField) -> ObservationField {
    let index = u16::try_from(k)
        .unwrap_or(MAX_NAMED_NEIGHBOUR)
        .min(MAX_NAMED_NEIGHBOUR);
    move |field| ObservationField::Neighbour { index, field }
}

/// The reward of a step: finite and in `[0, 1]`.
///
/// # Errors
/// [`ObservationField::Reward`] with the problem.
pub fn validate_reward(reward: f32) -> Result<(), ObservationError> {
    in_range(ObservationField::Reward, reward)
}

impl<const N: usize> Observation<N> {
    /// Whether the observation is physically valid (see the ranges of
    /// [`crate::validate`]): every number finite and within its range, lane
    /// indices on the road, no id twice. Work: one pass over the vehicles
    /// and one comparison per pair of ids (`N²/2`).
    ///
    /// # Errors
    /// The first field at fault: road, then ego, then the neighbours in
    /// order.
    pub fn validate(&self) -> Result<(), ObservationError> {
        in_range(ObservationField::Time, self.time)?;
        let lanes = self.road.lanes;
        in_range(ObservationField::Lanes, f32::from(lanes))?;
        in_range(ObservationField::SpeedLimit, self.road.speed_limit)?;
        in_range(ObservationField::Length, self.road.length)?;
        let scenario = self.road.scenario;
        vehicle(&self.ego, lanes, scenario, ObservationField::Ego)?;
        for (k, n) in self.neighbours.iter().enumerate() {
            let name = neighbour_field(k);
            let earlier = self.neighbours.get(..k).unwrap_or(&[]);
            if n.id == self.ego.id || earlier.iter().any(|e| e.id == n.id) {
                return Err(ObservationError {
                    field: name(VehicleField::Id),
                    problem: Problem::RepeatedId,
                });
            }
            vehicle(n, lanes, scenario, name)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::RoadObservation;

    fn car(id: u32, x: f32, lane: i32) -> VehicleObservation {
        VehicleObservation {
            id,
            x,
            y: 4.0 * lane as f32,
            speed: 25.0,
            lane,
            target_lane: lane,
            target_speed: 25.0,
            ..Default::default()
        }
    }

    fn scene() -> Observation<4> {
        let mut neighbours = heapless::Vec::new();
        neighbours.push(car(1, 150.0, 1)).unwrap();
        neighbours.push(car(2, 80.0, 2)).unwrap();
        Observation {
            road: RoadObservation {
                scenario: Scenario::Highway,
                lanes: 4,
                speed_limit: 30.0,
                length: 1000.0,
            },
            ego: car(0, 100.0, 1),
            neighbours,
            ..Default::default()
        }
    }

    fn error(field: ObservationField, problem: Problem) -> Result<(), ObservationError> {
        Err(ObservationError { field, problem })
    }

    #[test]
    fn a_plain_scene_is_valid() {
        assert_eq!(scene().validate(), Ok(()));
    }

    #[test]
    fn each_violation_names_its_field() {
        let mut o = scene();
        o.road.speed_limit = -1.0;
        assert_eq!(
            o.validate(),
            error(ObservationField::SpeedLimit, Problem::BelowRange)
        );
        let mut o = scene();
        o.road.lanes = 0;
        assert_eq!(
            o.validate(),
            error(ObservationField::Lanes, Problem::BelowRange)
        );
        let mut o = scene();
        o.time = f32::NAN;
        assert_eq!(
            o.validate(),
            error(ObservationField::Time, Problem::NonFinite)
        );
        let mut o = scene();
        o.ego.accel = -1e3;
        assert_eq!(
            o.validate(),
            error(
                ObservationField::Ego(VehicleField::Accel),
                Problem::BelowRange
            )
        );
        let mut o = scene();
        o.neighbours[1].speed = 1e30;
        let e = o.validate().unwrap_err();
        assert_eq!(
            e,
            ObservationError {
                field: ObservationField::Neighbour {
                    index: 1,
                    field: VehicleField::Speed
                },
                problem: Problem::AboveRange
            }
        );
        assert_eq!(
            e.to_string(),
            "neighbours[1].speed is above its range [-100, 100]"
        );
        let mut o = scene();
        o.neighbours[0].x = 5.6e22;
        assert_eq!(
            o.validate().map_err(|e| e.field),
            Err(ObservationField::Neighbour {
                index: 0,
                field: VehicleField::X
            })
        );
    }

    #[test]
    fn lanes_must_be_on_the_road() {
        let mut o = scene();
        o.neighbours[0].lane = 4;
        assert_eq!(
            o.validate().map_err(|e| (e.field.code(), e.problem)),
            Err((0x026, Problem::AboveRange))
        );
        o.road.scenario = Scenario::Merge;
        assert_eq!(o.validate(), Ok(()));
        o.neighbours[0].target_lane = -1;
        assert_eq!(
            o.validate(),
            error(
                ObservationField::Neighbour {
                    index: 0,
                    field: VehicleField::TargetLane
                },
                Problem::BelowRange
            )
        );
        o.neighbours[0].target_lane = i32::from(MAX_LANES);
        assert_eq!(
            o.validate().map_err(|e| e.problem),
            Err(Problem::AboveRange)
        );
    }

    #[test]
    fn no_two_vehicles_share_an_id() {
        let mut o = scene();
        o.neighbours[1].id = 1;
        assert_eq!(
            o.validate(),
            error(
                ObservationField::Neighbour {
                    index: 1,
                    field: VehicleField::Id
                },
                Problem::RepeatedId
            )
        );
        let mut o = scene();
        o.neighbours[0].id = o.ego.id;
        assert_eq!(
            o.validate().map_err(|e| e.field.code()),
            Err(0x020),
            "neighbour 0's id is code 0x020"
        );
    }

    #[test]
    fn the_bounds_themselves_are_valid() {
        let mut o = scene();
        o.time = MAX_TIME;
        o.road.speed_limit = 0.0;
        o.road.length = MIN_ROAD_LENGTH;
        o.road.lanes = MAX_LANES;
        o.ego.x = -MAX_ABS_POSITION;
        o.ego.heading = MAX_ABS_HEADING;
        o.ego.speed = -MAX_ABS_SPEED;
        o.ego.accel = MAX_ABS_ACCEL;
        o.ego.lane = i32::from(MAX_LANES) - 1;
        assert_eq!(o.validate(), Ok(()));
        assert_eq!(validate_reward(0.0), Ok(()));
        assert_eq!(validate_reward(1.0), Ok(()));
        assert_eq!(
            validate_reward(1e308_f64 as f32),
            error(ObservationField::Reward, Problem::NonFinite)
        );
        assert_eq!(
            validate_reward(1.5),
            error(ObservationField::Reward, Problem::AboveRange)
        );
    }

    #[test]
    fn codes_are_stable_and_round_trip() {
        // Pinned: the IPC status message and the C ABI carry these.
        assert_eq!(ObservationField::Time.code(), 0x001);
        assert_eq!(ObservationField::Reward.code(), 0x005);
        assert_eq!(ObservationField::Ego(VehicleField::Speed).code(), 0x014);
        let n31 = ObservationField::Neighbour {
            index: 31,
            field: VehicleField::TargetSpeed,
        };
        assert_eq!(n31.code(), 0x218);
        assert_eq!(Problem::NonFinite.code(), 1);
        assert_eq!(Problem::RepeatedId.code(), 4);
        let mut fields = vec![
            ObservationField::Time,
            ObservationField::Lanes,
            ObservationField::SpeedLimit,
            ObservationField::Length,
            ObservationField::Reward,
        ];
        for f in VehicleField::ALL {
            fields.push(ObservationField::Ego(f));
            for index in [0, 1, 31, MAX_NAMED_NEIGHBOUR] {
                fields.push(ObservationField::Neighbour { index, field: f });
            }
        }
        for f in fields {
            assert_eq!(ObservationField::from_code(f.code()), Some(f), "{f}");
        }
        for code in [0x000, 0x006, 0x00F, 0x019, 0x02F] {
            assert_eq!(ObservationField::from_code(code), None, "{code:#x}");
        }
        for p in Problem::ALL {
            assert_eq!(Problem::from_code(p.code()), Some(p));
        }
        assert_eq!(Problem::from_code(0), None);
        assert_eq!(
            ObservationField::Neighbour {
                index: u16::MAX,
                field: VehicleField::X
            }
            .code(),
            ObservationField::Neighbour {
                index: MAX_NAMED_NEIGHBOUR,
                field: VehicleField::X
            }
            .code()
        );
    }
}
