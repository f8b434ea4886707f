//! What the planner is told about the world at one cycle: the road, the
//! ego and its neighbours. Plain data, fixed size, serde + postcard with a
//! compile-time bound on its encoded size (`MaxSize`), so it crosses a
//! wire or shared memory unchanged. Units: m, m/s, m/s², rad.

use crate::VehicleId;
use crate::relation::Pose;
use crate::trust::KinematicState;
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// Default number of neighbours an [`Observation`] holds.
pub const DEFAULT_NEIGHBOURS: usize = 32;

/// The driving scenarios of the paper (highway-env's environments).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize, MaxSize)]
pub enum Scenario {
    /// `highway-v0`: a straight multi-lane road.
    #[default]
    Highway,
    /// `merge-v0`: a highway with an on-ramp.
    Merge,
    /// `roundabout-v0`.
    Roundabout,
    /// `intersection-v0`.
    Intersection,
}

impl Scenario {
    /// All scenarios.
    pub const ALL: [Scenario; 4] = [
        Scenario::Highway,
        Scenario::Merge,
        Scenario::Roundabout,
        Scenario::Intersection,
    ];

    /// The lower-case name (`highway`, …).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Scenario::Highway => "highway",
            Scenario::Merge => "merge",
            Scenario::Roundabout => "roundabout",
            Scenario::Intersection => "intersection",
        }
    }

    /// Parses a lower- or mixed-case name.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Scenario> {
        Scenario::ALL
            .into_iter()
            .find(|s| s.name().eq_ignore_ascii_case(name))
    }
}

/// The road the vehicles drive on.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, MaxSize)]
pub struct RoadObservation {
    /// Which scenario's geometry.
    pub scenario: Scenario,
    /// Lanes of the main road.
    pub lanes: u8,
    /// Speed limit of the main road, m/s.
    pub speed_limit: f32,
    /// Length of the main road, m.
    pub length: f32,
}

/// One vehicle as observed.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, MaxSize)]
pub struct VehicleObservation {
    /// Its identifier.
    pub id: VehicleId,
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
    /// Lane index on its road (0 is the leftmost).
    pub lane: i32,
    /// The lane it is heading for (its own lane unless it changes lane).
    pub target_lane: i32,
    /// Its speed set-point, m/s (its speed when unknown).
    pub target_speed: f32,
}

impl VehicleObservation {
    /// Its pose.
    #[must_use]
    pub fn pose(&self) -> Pose {
        Pose {
            x: self.x,
            y: self.y,
            heading: self.heading,
        }
    }

    /// The state kinematic trust compares (SPEC §4).
    #[must_use]
    pub fn kinematic_state(&self) -> KinematicState {
        KinematicState {
            speed: self.speed,
            accel: self.accel,
            heading: self.heading,
            lane: self.lane,
        }
    }

    /// Whether every number is finite.
    #[must_use]
    pub fn is_finite(&self) -> bool {
        [
            self.x,
            self.y,
            self.heading,
            self.speed,
            self.accel,
            self.target_speed,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// One cycle's observation.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize, MaxSize)]
pub struct Observation<const N: usize = DEFAULT_NEIGHBOURS> {
    /// Sequence number of the observation.
    pub sequence: u64,
    /// Time since the episode began, s.
    pub time: f32,
    /// The road.
    pub road: RoadObservation,
    /// The ego.
    pub ego: VehicleObservation,
    /// The other vehicles in view.
    pub neighbours: heapless::Vec<VehicleObservation, N>,
}

impl<const N: usize> Observation<N> {
    /// The neighbour with `id`.
    #[must_use]
    pub fn neighbour(&self, id: VehicleId) -> Option<&VehicleObservation> {
        self.neighbours.iter().find(|n| n.id == id)
    }

    /// Whether every number is finite.
    #[must_use]
    pub fn is_finite(&self) -> bool {
        self.time.is_finite()
            && self.road.speed_limit.is_finite()
            && self.road.length.is_finite()
            && self.ego.is_finite()
            && self.neighbours.iter().all(VehicleObservation::is_finite)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_observation_round_trips_within_its_bound() {
        let mut obs: Observation = Observation {
            road: RoadObservation {
                scenario: Scenario::Merge,
                lanes: 4,
                speed_limit: 30.0,
                length: 1000.0,
            },
            ego: VehicleObservation {
                id: 659,
                x: 408.13,
                speed: 24.03,
                ..Default::default()
            },
            ..Default::default()
        };
        for id in 0..32 {
            obs.neighbours
                .push(VehicleObservation {
                    id,
                    x: id as f32,
                    ..Default::default()
                })
                .unwrap();
        }
        let mut buffer = [0u8; Observation::<32>::POSTCARD_MAX_SIZE];
        let used = postcard::to_slice(&obs, &mut buffer).unwrap().len();
        let back: Observation = postcard::from_bytes(&buffer[..used]).unwrap();
        assert_eq!(back, obs);
        // Pinned: a change of the wire format shows here.
        assert_eq!(Observation::<32>::POSTCARD_MAX_SIZE, 1312);
        assert_eq!(
            Scenario::from_name("Roundabout"),
            Some(Scenario::Roundabout)
        );
    }
}
