//! The compact traffic simulator: an allocation-free, panic-free
//! re-implementation of highway-env's traffic (SPEC §10 `sim_trace`),
//! faithful enough to follow highway-env 1.12 step for step.
//!
//! Each file mirrors one file of highway-env, so the two read side by side:
//!
//! | here | highway-env |
//! |---|---|
//! | [`lane`] | `road/lane.py` (straight, sine, circular lanes) |
//! | [`road`] | `road/road.py` (`RoadNetwork`, `Road.neighbour_vehicles`) |
//! | [`kinematics`] | `vehicle/kinematics.py` (`Vehicle`), `vehicle/objects.py` |
//! | [`controller`] | `vehicle/controller.py` (`ControlledVehicle`, `MDPVehicle`) |
//! | [`behavior`] | `vehicle/behavior.py` (`IDMVehicle`: IDM + MOBIL) |
//! | [`collision`] | `utils.py` (`are_polygons_intersecting`), `RoadObject._is_colliding` |
//! | [`regulation`] | `road/regulation.py` (`RegulatedRoad`) |
//! | [`world`] | `Road.act`/`Road.step`, `AbstractEnv.step`/`_simulate` |
//! | [`reward`] | the `_reward`/`_is_terminated`/`_is_truncated` of `envs/*.py` |
//! | [`scenario`] | the `_make_road`/`_make_vehicles` of `envs/*.py` |
//! | [`aggression`] | none: the paper's aggressive NPCs (robustness test) |
//!
//! Frame and units as highway-env: `x` along the road, `y` to the right
//! (screen-down), heading in radians with `0` along `+x`, never wrapped;
//! metres, m/s, m/s², seconds.
//!
//! # Entry points
//! A [`World`] is built from an explicit state — [`World::new`] on a
//! [`RoadNetwork`], then [`World::push_vehicle`] with a [`VehicleInit`] per
//! vehicle in `road.vehicles` order — or by a seeded builder of
//! [`scenario`] (`spawn_highway`, `spawn_merge`, `spawn_roundabout`,
//! `spawn_intersection`) drawing from any [`Uniform`]. [`World::step`]
//! runs one policy step and returns the reward and end flags.
//!
//! # Precision
//! Scalars are `f32`, maths through [`crate::math`]. highway-env computes
//! in `f64`; to stay within ~1e-4 m of it over 20 policy steps:
//! - positions are Kahan-compensated ([`Vehicle::position_carry`]), and
//!   lane geometry and collision tests subtract the carry after the
//!   origin ([`Point`]): plain `f32` drifts by ~1e-5 m per frame at
//!   `x ~ 500 m`, ~2e-3 m over 20 steps;
//! - the MOBIL timer is `f64`: fifteen frames of 1/15 s sum to
//!   `0.9999999999999999` in `f64` but to exactly `1.0` in `f32`, and the
//!   test is `1 < timer`;
//! - `atan(2 tan(asin(u)))` is computed as `atan(2u / sqrt(1 - u²))`: in
//!   `f32`, `asin(1)` rounds above π/2, where `tan` flips sign;
//! - `math::wrap_to_pi` leaves in-range angles untouched.
//!
//! Not reproducible by any `f32` implementation: the ego (or a yielding
//! IDM vehicle) slowing to a standstill, where the lateral controller's
//! gain `LENGTH / 2 / not_zero(speed)` reaches 250 and amplifies rounding
//! to centimetres; highway-env itself diverges there under `f32`-sized
//! noise, and the trace recorder rejects such episodes.
//!
//! # Left out
//! Rendering, observations, lane line types, `PolyLane`, `LinearVehicle`
//! and the other behaviours, multi-agent control, highway-env's numpy
//! random streams (builders draw from [`Uniform`]; states are reproduced
//! exactly only from explicit input).

pub mod aggression;
pub mod behavior;
pub mod collision;
pub mod controller;
pub mod kinematics;
pub mod lane;
pub mod planning;
pub mod regulation;
pub mod reward;
pub mod road;
pub mod scenario;
pub mod setup;
pub mod world;

pub use aggression::{AggressiveConfig, CutIn, CutInParams};
pub use behavior::IdmParams;
pub use controller::TargetSpeeds;
pub use kinematics::{Control, Driver, IdmState, MdpState, Obstacle, Vehicle};
pub use lane::{CircularLane, Lane, LaneShape, SineLane, StraightLane};
pub use regulation::Regulation;
pub use reward::Rules;
pub use road::{LaneId, LaneIndex, NodeId, RoadNetwork, Route, RouteStep};
pub use scenario::{HighwayConfig, Uniform};
pub use world::{SimConfig, StepOutcome, VehicleInit, World};

use core::fmt;
use core::ops::{Add, AddAssign, Mul, Neg, Sub};
use serde::{Deserialize, Serialize};

/// A 2-D vector in the world frame, metres (or m/s for a velocity).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vec2 {
    /// Along the road (m).
    pub x: f32,
    /// To the right of the road, screen-down (m).
    pub y: f32,
}

impl Vec2 {
    /// The vector `(x, y)`.
    #[inline]
    #[must_use]
    pub const fn new(x: f32, y: f32) -> Self {
        Self { x, y }
    }

    /// Dot product.
    #[inline]
    #[must_use]
    pub fn dot(self, o: Self) -> f32 {
        self.x * o.x + self.y * o.y
    }

    /// Euclidean norm.
    #[inline]
    #[must_use]
    pub fn norm(self) -> f32 {
        crate::math::sqrt(self.x * self.x + self.y * self.y)
    }

    /// Unit vector at `angle` rad: `(cos, sin)`.
    #[inline]
    #[must_use]
    pub fn from_angle(angle: f32) -> Self {
        let (sin, cos) = crate::math::sin_cos(angle);
        Self::new(cos, sin)
    }

    /// Both components finite.
    #[inline]
    #[must_use]
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

impl Add for Vec2 {
    type Output = Self;
    #[inline]
    fn add(self, o: Self) -> Self {
        Self::new(self.x + o.x, self.y + o.y)
    }
}

impl AddAssign for Vec2 {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        self.x += o.x;
        self.y += o.y;
    }
}

impl Sub for Vec2 {
    type Output = Self;
    #[inline]
    fn sub(self, o: Self) -> Self {
        Self::new(self.x - o.x, self.y - o.y)
    }
}

impl Neg for Vec2 {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        Self::new(-self.x, -self.y)
    }
}

impl Mul<f32> for Vec2 {
    type Output = Self;
    #[inline]
    fn mul(self, k: f32) -> Self {
        Self::new(self.x * k, self.y * k)
    }
}

/// A world position together with the round-off its `f32` coordinates
/// lost (the Kahan carry of [`Vehicle`]'s compensated position): the point
/// is `p - carry`. Lane geometry subtracts the carry *after* the lane's
/// origin, so a vehicle 150 m down a lane knows it is 3.6 µm short of its
/// end, where a bare `f32` says "exactly at the end" and picks the next lane.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Point {
    /// The rounded position (m).
    pub p: Vec2,
    /// What rounding added to it (m).
    pub carry: Vec2,
}

impl From<Vec2> for Point {
    #[inline]
    fn from(p: Vec2) -> Self {
        Self {
            p,
            carry: Vec2::default(),
        }
    }
}

impl Point {
    /// `self - origin`, the carry removed after the subtraction.
    #[inline]
    #[must_use]
    pub fn minus(self, origin: Vec2) -> Vec2 {
        (self.p - origin) - self.carry
    }
}

/// Why the simulator refused a request. It never panics instead.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SimError {
    /// A fixed-capacity store (vehicles, lanes, objects, route steps) is full.
    CapacityFull,
    /// A given state holds a NaN or an infinity.
    NonFinite,
    /// A lane index names no lane of the network.
    UnknownLane,
    /// A parameter is out of its domain (for example zero frequency, or an
    /// empty list of target speeds).
    InvalidParameter,
    /// The world has no ego vehicle.
    NoEgo,
}

impl fmt::Display for SimError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::CapacityFull => "simulator capacity full",
            Self::NonFinite => "non-finite simulator state",
            Self::UnknownLane => "unknown lane",
            Self::InvalidParameter => "invalid simulator parameter",
            Self::NoEgo => "world has no ego vehicle",
        })
    }
}

/// `utils.not_zero`: `x` pushed away from zero to at least `1e-2` in
/// magnitude, keeping its sign (zero goes to `+1e-2`).
#[inline]
#[must_use]
pub fn not_zero(x: f32) -> f32 {
    const EPS: f32 = 1e-2;
    if crate::math::abs(x) > EPS {
        x
    } else if x >= 0.0 {
        EPS
    } else {
        -EPS
    }
}

/// `utils.lmap`: maps `v` linearly from `[x0, x1]` onto `[y0, y1]`.
#[inline]
#[must_use]
pub fn lmap(v: f32, x: [f32; 2], y: [f32; 2]) -> f32 {
    let [x0, x1] = x;
    let [y0, y1] = y;
    y0 + (v - x0) * (y1 - y0) / (x1 - x0)
}
