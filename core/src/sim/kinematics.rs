//! Vehicle state and its bicycle-model integration (highway-env
//! `vehicle/kinematics.py` `Vehicle`, `vehicle/objects.py` `RoadObject`,
//! `Obstacle`).

use super::aggression::CutIn;
use super::road::{LaneId, RoadNetwork, Route};
use super::{Point, SimError, Vec2};
use crate::math::{atan, max, min, sqrt, tan};
use serde::{Deserialize, Serialize};

/// `Vehicle.LENGTH` (m).
pub const LENGTH: f32 = 5.0;
/// `Vehicle.WIDTH` (m).
pub const WIDTH: f32 = 2.0;
/// `Vehicle.MAX_SPEED` (m/s).
pub const MAX_SPEED: f32 = 40.0;
/// `Vehicle.MIN_SPEED` (m/s).
pub const MIN_SPEED: f32 = -40.0;
/// `RoadObject.LENGTH` and `WIDTH` of an obstacle (m).
pub const OBSTACLE_SIZE: f32 = 2.0;

/// The low-level command a vehicle holds between decisions
/// (`Vehicle.action`): front-wheel steering angle (rad) and
/// acceleration (m/s²).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Control {
    /// Steering angle of the front wheel (rad).
    pub steering: f32,
    /// Longitudinal acceleration (m/s²).
    pub acceleration: f32,
}

/// The ego's discrete cruise control (`MDPVehicle`): its allowed target
/// speeds (m/s, increasing, uniformly spaced) and the rank it tracks.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MdpState {
    /// Rank of the tracked speed in [`SimConfig::target_speeds`](super::world::SimConfig).
    pub speed_index: u8,
}

/// The state of an `IDMVehicle`'s decision process.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct IdmState {
    /// Time since the last lane-change decision (s). `f64` as in
    /// highway-env: the "timer > 1 s" test is an exact tie in `f32` right
    /// after a reset (see the [module docs](super)).
    pub timer: f64,
    /// The IDM velocity exponent `DELTA` of this vehicle (randomised in
    /// `[3.5, 4.5]` on highway-v0 by `randomize_behavior`).
    pub delta: f32,
    /// MOBIL lane changes enabled (`enable_lane_change`).
    pub enable_lane_change: bool,
    /// Yielding at a regulated intersection (`is_yielding`), with the
    /// regulation rounds spent so (`yield_timer`); `None` when not.
    pub yielding: Option<u16>,
    /// Cutting in front of the ego ([`CutIn`]; not in highway-env, whose
    /// drivers are all [`CutIn::Calm`]).
    #[serde(default)]
    pub cut_in: CutIn,
}

impl IdmState {
    /// A calm driver with this timer and exponent, lane changes on, not yielding.
    #[must_use]
    pub const fn new(timer: f64, delta: f32) -> Self {
        Self {
            timer,
            delta,
            enable_lane_change: true,
            yielding: None,
            cut_in: CutIn::Calm,
        }
    }
}

/// Who drives a vehicle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Driver {
    /// The controlled ego (`MDPVehicle`): meta-actions from the planner.
    Mdp(MdpState),
    /// An `IDMVehicle`: IDM longitudinal control and MOBIL lane changes.
    Idm(IdmState),
}

/// One vehicle: pose (m, rad), speed (m/s), lanes, targets, the last
/// command, and crash state (`Vehicle` + `ControlledVehicle` fields).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Vehicle {
    /// Caller's identifier (traces carry highway-env's).
    pub id: u32,
    /// Centre position (m).
    pub position: Vec2,
    /// Round-off of `position` not yet applied (m): the compensation term
    /// of its Kahan summation. Zero for a freshly placed vehicle.
    pub position_carry: Vec2,
    /// Heading (rad), `0` along `+x`.
    pub heading: f32,
    /// `(cos heading, sin heading)`, kept in step with `heading` by
    /// [`Vehicle::step`] (IDM and the collision test read it many times a frame).
    pub(super) direction: Vec2,
    /// Signed speed along the heading (m/s).
    pub speed: f32,
    /// Current lane, the closest to the pose after every step (`lane_index`).
    pub lane: LaneId,
    /// Lane the steering controller follows (`target_lane_index`).
    pub target_lane: LaneId,
    /// Speed the longitudinal controller tracks (m/s) (`target_speed`).
    pub target_speed: f32,
    /// Planned route, empty when none (`route`).
    pub route: Route,
    /// The command held until the next decision (`action`).
    pub action: Control,
    /// Has collided (`crashed`); a crashed vehicle brakes to a stop with
    /// the wheel straight.
    pub crashed: bool,
    /// Pending displacement from a predicted collision (m), applied at the
    /// next step, which also marks the vehicle crashed (`impact`).
    pub impact: Option<Vec2>,
    /// Who drives it.
    pub driver: Driver,
}

impl Vehicle {
    /// Unit vector of the heading, `(cos h, sin h)` (`direction`).
    #[inline]
    #[must_use]
    pub fn direction(&self) -> Vec2 {
        self.direction
    }

    /// `speed * direction` (`velocity`), m/s.
    #[inline]
    #[must_use]
    pub fn velocity(&self) -> Vec2 {
        self.direction() * self.speed
    }

    /// Whether every float of the state is finite.
    #[must_use]
    pub fn is_finite(&self) -> bool {
        let driver = match self.driver {
            Driver::Mdp(_) => true,
            Driver::Idm(s) => s.timer.is_finite() && s.delta.is_finite(),
        };
        self.position.is_finite()
            && self.position_carry.is_finite()
            && self.heading.is_finite()
            && self.direction.is_finite()
            && self.speed.is_finite()
            && self.target_speed.is_finite()
            && self.action.steering.is_finite()
            && self.action.acceleration.is_finite()
            && self.impact.is_none_or(Vec2::is_finite)
            && driver
    }

    /// `position += d`, Kahan-compensated: the rounding error of each
    /// addition is carried to the next one, so hundreds of frames at
    /// `|x| ~ 10³ m` do not drift by their accumulated `f32` round-off
    /// (about `1e-5` m per frame) away from highway-env's `f64` positions.
    #[inline]
    fn advance(&mut self, d: Vec2) {
        let y = d - self.position_carry;
        let t = self.position + y;
        self.position_carry = (t - self.position) - y;
        self.position = t;
    }

    /// The compensated position, for lane geometry.
    #[inline]
    #[must_use]
    pub fn point(&self) -> Point {
        Point {
            p: self.position,
            carry: self.position_carry,
        }
    }

    /// `other.position - self.position` from the compensated positions
    /// (each is `position - position_carry`), accurate to ~1e-7 m however
    /// far from the origin the two are.
    #[inline]
    #[must_use]
    pub fn offset_from(&self, other: &Self) -> Vec2 {
        (self.position - other.position) - (self.position_carry - other.position_carry)
    }

    /// `Vehicle.clip_actions`: a crashed vehicle steers straight and
    /// brakes with `-speed`; the acceleration is limited so the speed
    /// returns within `[MIN_SPEED, MAX_SPEED]`.
    #[inline]
    pub fn clip_actions(&mut self) {
        if self.crashed {
            self.action.steering = 0.0;
            self.action.acceleration = -self.speed;
        }
        if self.speed > MAX_SPEED {
            self.action.acceleration = min(self.action.acceleration, MAX_SPEED - self.speed);
        } else if self.speed < MIN_SPEED {
            self.action.acceleration = max(self.action.acceleration, MIN_SPEED - self.speed);
        }
    }

    /// `Vehicle.step(dt)`: integrates the kinematic bicycle model over `dt`
    /// seconds with the held command, applies a pending impact, then
    /// re-assigns the current lane (`on_state_update`). An IDM vehicle's
    /// timer advances first (`IDMVehicle.step`).
    pub fn step<const L: usize>(&mut self, dt: f32, dt64: f64, net: &RoadNetwork<L>) {
        self.integrate(dt, dt64);
        if let Some(lane) = net.closest_lane(self.point(), self.heading) {
            self.lane = lane;
        }
    }

    /// [`Vehicle::step`] without the lane re-assignment, which the world
    /// does for all vehicles at once ([`LaneOccupancy::update`](super::road::LaneOccupancy::update)).
    #[inline]
    pub fn integrate(&mut self, dt: f32, dt64: f64) {
        if let Driver::Idm(s) = &mut self.driver {
            s.timer += dt64;
        }
        self.clip_actions();
        let steering = self.action.steering;
        // Straight wheel (lane keeping on a lane centre, or crashed): the
        // slip is 0 and the cached direction is the direction of motion.
        let (motion, tan_beta) = if steering == 0.0 {
            (self.direction, 0.0)
        } else {
            let tan_beta = 0.5 * tan(steering);
            let h = self.heading + atan(tan_beta);
            (Vec2::from_angle(h), tan_beta)
        };
        self.advance(Vec2::new(
            self.speed * motion.x * dt,
            self.speed * motion.y * dt,
        ));
        if let Some(impact) = self.impact.take() {
            self.advance(impact);
            self.crashed = true;
        }
        if tan_beta != 0.0 {
            // sin(atan(t)) = t / sqrt(1 + t²): one transcendental fewer.
            let sin_beta = tan_beta / sqrt(1.0 + tan_beta * tan_beta);
            self.heading += self.speed * sin_beta / (LENGTH / 2.0) * dt;
            self.direction = Vec2::from_angle(self.heading);
        }
        self.speed += self.action.acceleration * dt;
    }
}

/// A static obstacle (`Obstacle`): a 2 m × 2 m square that never moves.
/// It is solid: vehicles crash into it, and it is marked `crashed` too.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Obstacle {
    /// Centre (m).
    pub position: Vec2,
    /// Heading (rad).
    pub heading: f32,
    /// `(cos heading, sin heading)`.
    direction: Vec2,
    /// Lane it stands on (`lane_index`), if the network has any.
    pub lane: Option<LaneId>,
    /// Has been hit.
    pub crashed: bool,
}

impl Obstacle {
    /// `(cos heading, sin heading)`.
    #[inline]
    #[must_use]
    pub fn direction(&self) -> Vec2 {
        self.direction
    }

    /// An obstacle at `position` with `heading`, placed on its closest lane.
    pub fn new<const L: usize>(
        position: Vec2,
        heading: f32,
        net: &RoadNetwork<L>,
    ) -> Result<Self, SimError> {
        if !(position.is_finite() && heading.is_finite()) {
            return Err(SimError::NonFinite);
        }
        Ok(Self {
            position,
            heading,
            direction: Vec2::from_angle(heading),
            lane: net.closest_lane(position, heading),
            crashed: false,
        })
    }
}
