//! Low-level control of a vehicle that follows a lane at a target speed
//! (highway-env `vehicle/controller.py`: `ControlledVehicle`, and the
//! ego's discrete meta-actions of `MDPVehicle`).

use super::kinematics::{Control, Driver, LENGTH, Vehicle};
use super::lane::{Lane, LaneShape};
use super::road::RoadNetwork;
use super::{SimError, not_zero};
use crate::Action;
use crate::math::wrap_to_pi;
use crate::math::{asin, atan, floor, sqrt};
use core::f32::consts::{FRAC_PI_3, FRAC_PI_4};
use serde::{Deserialize, Serialize};

/// `TAU_ACC` (s).
pub const TAU_ACC: f32 = 0.6;
/// `TAU_HEADING` (s).
pub const TAU_HEADING: f32 = 0.2;
/// `TAU_LATERAL` (s).
pub const TAU_LATERAL: f32 = 0.6;
/// `TAU_PURSUIT = 0.5 * TAU_HEADING` (s): look-ahead of the lane heading.
pub const TAU_PURSUIT: f32 = 0.5 * TAU_HEADING;
/// `KP_A = 1 / TAU_ACC` (1/s).
pub const KP_A: f32 = 1.0 / TAU_ACC;
/// `KP_HEADING = 1 / TAU_HEADING` (1/s).
pub const KP_HEADING: f32 = 1.0 / TAU_HEADING;
/// `KP_LATERAL = 1 / TAU_LATERAL` (1/s).
pub const KP_LATERAL: f32 = 1.0 / TAU_LATERAL;
/// `MAX_STEERING_ANGLE = π/3` (rad).
pub const MAX_STEERING_ANGLE: f32 = FRAC_PI_3;

/// Most entries in a list of target speeds.
pub const MAX_TARGET_SPEEDS: usize = 8;

/// The ego's allowed target speeds (m/s), increasing and uniformly spaced
/// (`MDPVehicle.target_speeds`; highway-v0 `[20, 25, 30]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetSpeeds {
    values: [f32; MAX_TARGET_SPEEDS],
    len: u8,
}

impl TargetSpeeds {
    /// `DEFAULT_TARGET_SPEEDS = linspace(20, 30, 3)`.
    pub const HIGHWAY: Self = Self {
        values: [20.0, 25.0, 30.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        len: 3,
    };

    /// A list of at least two finite, increasing speeds.
    pub fn new(values: &[f32]) -> Result<Self, SimError> {
        if values.len() < 2 || values.len() > MAX_TARGET_SPEEDS {
            return Err(SimError::InvalidParameter);
        }
        if values.iter().any(|v| !v.is_finite()) {
            return Err(SimError::NonFinite);
        }
        if values.windows(2).any(|w| matches!(w, [a, b] if b <= a)) {
            return Err(SimError::InvalidParameter);
        }
        let mut out = [0.0; MAX_TARGET_SPEEDS];
        out.iter_mut().zip(values).for_each(|(o, v)| *o = *v);
        Ok(Self {
            values: out,
            len: u8::try_from(values.len()).map_err(|_| SimError::InvalidParameter)?,
        })
    }

    /// The speeds, in order.
    #[must_use]
    pub fn as_slice(&self) -> &[f32] {
        self.values.get(..usize::from(self.len)).unwrap_or(&[])
    }

    /// Number of speeds.
    #[must_use]
    pub fn len(&self) -> u8 {
        self.len
    }

    /// Never true for a constructed list; for clippy's `len` convention.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// `index_to_speed` (m/s); out-of-range ranks clip to the ends.
    #[must_use]
    pub fn speed(&self, index: u8) -> f32 {
        let last = self.len.saturating_sub(1);
        self.values
            .get(usize::from(index.min(last)))
            .copied()
            .unwrap_or(0.0)
    }

    /// `speed_to_index`: the rank closest to `speed`, assuming uniform
    /// spacing, `np.round` (halves to even) then clipped.
    #[must_use]
    pub fn index_of(&self, speed: f32) -> u8 {
        let last = self.len.saturating_sub(1);
        let x = (speed - self.speed(0)) / (self.speed(last) - self.speed(0));
        let r = round_half_even(x * f32::from(last));
        if r.is_nan() || r <= 0.0 {
            0
        } else if r >= f32::from(last) {
            last
        } else {
            // `r` is an integer in (0, last) here.
            (0..last).find(|k| f32::from(*k) >= r).unwrap_or(last)
        }
    }
}

/// `np.round`: nearest integer, halves to even.
#[must_use]
pub fn round_half_even(x: f32) -> f32 {
    let f = floor(x);
    let diff = x - f;
    let odd = f - 2.0 * floor(f / 2.0) != 0.0;
    if diff > 0.5 || (diff == 0.5 && odd) {
        f + 1.0
    } else {
        f
    }
}

/// `ControlledVehicle.steering_control`: a lateral P-controller on the
/// offset from `target`'s centre line yields a heading reference (plus the
/// lane heading `TAU_PURSUIT` ahead), a heading P-controller a yaw rate,
/// converted to a front-wheel angle through the bicycle model (rad,
/// clipped to `±MAX_STEERING_ANGLE`).
#[must_use]
pub fn steering_control(v: &Vehicle, target: &Lane) -> f32 {
    steering_control_at(v, target, target.local_coordinates(v.point()))
}

/// [`steering_control`] given `v`'s local coordinates `(s, r)` on `target`.
#[inline(always)]
#[must_use]
pub fn steering_control_at(v: &Vehicle, target: &Lane, (s, r): (f32, f32)) -> f32 {
    if let Some(steering) = centred_steering(v, target, r) {
        return steering;
    }
    let s_next = s + v.speed * TAU_PURSUIT;
    let future_heading = target.heading_at(s_next);
    let lateral_speed_command = -KP_LATERAL * r;
    let speed = not_zero(v.speed);
    let heading_command = odd_at_zero((lateral_speed_command / speed).clamp(-1.0, 1.0), asin);
    let heading_ref = future_heading + heading_command.clamp(-FRAC_PI_4, FRAC_PI_4);
    let heading_rate_command = KP_HEADING * wrap_to_pi(heading_ref - v.heading);
    // slip = asin(u), steering = atan(2 tan(slip)), with tan(asin(u)) =
    // u / sqrt(1 - u²). Besides saving two calls, this keeps the sign at
    // saturation: in f32, asin(1) rounds *above* π/2, where tan is hugely
    // negative, whereas highway-env's f64 asin(1) lies below π/2.
    let u = (LENGTH / 2.0 / speed * heading_rate_command).clamp(-1.0, 1.0);
    let steering = odd_at_zero(2.0 * u / sqrt(1.0 - u * u), atan);
    steering.clamp(-MAX_STEERING_ANGLE, MAX_STEERING_ANGLE)
}

/// [`steering_control_at`] for a vehicle on the centre line of a straight
/// lane (`r = ±0`) heading exactly along it: most vehicles, most of the
/// time. Every term is then a signed zero, and so is the result; a
/// product of zeros has the sign a quotient of them would, and `asin`,
/// `atan`, the square root of 1, the clips and `wrap_to_pi` leave a zero
/// as it is, so multiplications give the very bits of the full law
/// without its divisions. `None` when the vehicle is not so placed.
#[inline(always)]
fn centred_steering(v: &Vehicle, target: &Lane, r: f32) -> Option<f32> {
    let LaneShape::Straight(lane) = &target.shape else {
        return None;
    };
    let speed = not_zero(v.speed);
    if r != 0.0 || !speed.is_finite() {
        return None;
    }
    // `heading_command` is `asin(clip(lateral_speed_command / speed))`.
    let heading_command = (-KP_LATERAL * r) * speed;
    let heading_error = (lane.heading + heading_command) - v.heading;
    if heading_error != 0.0 {
        return None;
    }
    // `u` is `clip(LENGTH / 2 / speed * heading_rate_command)`; the
    // steering `atan(2 u / sqrt(1 - u²))`.
    let u = speed * (KP_HEADING * heading_error);
    Some(2.0 * u)
}

/// `f(x)` for an odd `f` with `f(±0) = ±0` (`asin`, `atan`), without the
/// call at `±0`: a vehicle keeping the centre of a straight lane steers by
/// exactly zero, and most of them do, most of the time.
#[inline]
fn odd_at_zero(x: f32, f: impl Fn(f32) -> f32) -> f32 {
    if x == 0.0 { x } else { f(x) }
}

/// `ControlledVehicle.speed_control`: `KP_A * (target_speed - speed)` (m/s²).
#[inline]
#[must_use]
pub fn speed_control(v: &Vehicle, target_speed: f32) -> f32 {
    KP_A * (target_speed - v.speed)
}

/// `ControlledVehicle.follow_road`: past the end of the target lane, the
/// target becomes the next lane (along the route, if any).
pub fn follow_road<const L: usize>(v: &mut Vehicle, net: &RoadNetwork<L>) {
    let _ = follow_road_local(v, net);
}

/// [`follow_road`], returning `v`'s local coordinates on its target lane
/// when that lane stayed the same (`None` when it changed or is unknown).
#[inline]
pub fn follow_road_local<const L: usize>(
    v: &mut Vehicle,
    net: &RoadNetwork<L>,
) -> Option<(f32, f32)> {
    let lane = net.lane(v.target_lane)?;
    let at = lane.local_coordinates(v.point());
    if lane.after_end_local(at.0) && change_to_next_lane(v, net) {
        return None;
    }
    Some(at)
}

/// The lane change of `follow_road`, once the target lane is finished:
/// whether the target lane changed.
#[cold]
#[inline(never)]
fn change_to_next_lane<const L: usize>(v: &mut Vehicle, net: &RoadNetwork<L>) -> bool {
    let p = v.point();
    let next = net.next_lane(v.target_lane, &mut v.route, p);
    let changed = next != v.target_lane;
    v.target_lane = next;
    changed
}

/// `ControlledVehicle.act()` without a meta-action: follow the road, then
/// the steering and speed commands for the current targets.
pub fn controlled_act<const L: usize>(v: &mut Vehicle, net: &RoadNetwork<L>) {
    let followed = v.target_lane;
    let on_target = follow_road_local(v, net).filter(|_| v.target_lane == followed);
    let steering = net.lane(v.target_lane).map_or(0.0, |l| {
        let at = on_target.unwrap_or_else(|| l.local_coordinates(v.point()));
        steering_control_at(v, l, at)
    });
    v.action = Control {
        steering: steering.clamp(-MAX_STEERING_ANGLE, MAX_STEERING_ANGLE),
        acceleration: speed_control(v, v.target_speed),
    };
}

/// `MDPVehicle.act(action)` up to, not including, the low-level control
/// that `Road.act` recomputes on the same frame: `follow_road`, then a
/// speed action moves the target speed to the rank next to the *current
/// speed's* rank; a lane action moves the target lane by one rank on the
/// target lane's road, clipped to the road, when that lane is reachable.
pub fn apply_meta_action<const L: usize>(
    v: &mut Vehicle,
    action: Action,
    speeds: &TargetSpeeds,
    net: &RoadNetwork<L>,
) {
    // Every meta-action goes through `ControlledVehicle.act`, which follows
    // the road first; `Road.act` then follows it again on the same frame.
    follow_road(v, net);
    let step = match action {
        Action::Faster => 1i16,
        Action::Slower => -1,
        Action::LaneLeft | Action::LaneRight => {
            let Some(ti) = net.index(v.target_lane) else {
                return;
            };
            let n = i16::from(net.lanes_on_road(ti.from, ti.to));
            let delta = if action == Action::LaneRight { 1 } else { -1 };
            let id = (i16::from(ti.id) + delta).clamp(0, (n - 1).max(0));
            let Ok(id) = u8::try_from(id) else { return };
            if let Some(lid) = net.id_on_road(ti.from, ti.to, id)
                && net
                    .lane(lid)
                    .is_some_and(|l| l.is_reachable_from(v.point()))
            {
                v.target_lane = lid;
            }
            return;
        }
        Action::Idle => return,
    };
    let index = i16::from(speeds.index_of(v.speed)) + step;
    let index = index.clamp(0, i16::from(speeds.len().saturating_sub(1)));
    let index = u8::try_from(index).unwrap_or(0);
    if let Driver::Mdp(m) = &mut v.driver {
        m.speed_index = index;
    }
    v.target_speed = speeds.speed(index);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::kinematics::IdmState;
    use crate::sim::road::{LaneId, Route};
    use crate::sim::{Vec2, kinematics::Control};

    fn vehicle(heading: f32, speed: f32) -> Vehicle {
        Vehicle {
            id: 1,
            position: Vec2::new(10.0, 0.0),
            position_carry: Vec2::default(),
            heading,
            direction: Vec2::from_angle(heading),
            speed,
            lane: LaneId(0),
            target_lane: LaneId(0),
            target_speed: speed,
            route: Route::empty(),
            action: Control::default(),
            crashed: false,
            impact: None,
            driver: Driver::Idm(IdmState::new(0.0, 4.0)),
        }
    }

    #[test]
    fn centred_steering_has_the_bits_of_the_full_law() {
        // A sine lane of zero amplitude has the straight lane's heading
        // everywhere, but takes the full law: the two must agree bit for bit.
        let ends = [
            (Vec2::new(0.0, 0.0), Vec2::new(100.0, 0.0)),
            (Vec2::new(0.0, 0.0), Vec2::new(0.0, 100.0)),
            (Vec2::new(0.0, 0.0), Vec2::new(-100.0, 0.0)),
            (Vec2::new(1.0, 2.0), Vec2::new(31.0, 42.0)),
        ];
        let speeds = [25.0, 0.005, 1e-3, 0.0, -0.0, -3.0, -0.004, 40.0];
        let mut centred = 0;
        for (a, b) in ends {
            let straight = Lane::straight(a, b, 30.0).unwrap();
            let sine = Lane::sine(a, b, 0.0, 0.3, 0.7, 30.0).unwrap();
            let heading = straight.heading_at(0.0);
            assert_eq!(sine.heading_at(12.0).to_bits(), heading.to_bits());
            for speed in speeds {
                for r in [0.0, -0.0, 1e-7] {
                    for h in [heading, heading + 1e-6] {
                        let v = vehicle(h, speed);
                        let fast = steering_control_at(&v, &straight, (12.0, r));
                        let full = steering_control_at(&v, &sine, (12.0, r));
                        assert_eq!(fast.to_bits(), full.to_bits(), "{a:?} {speed} {r} {h}");
                        centred += usize::from(centred_steering(&v, &straight, r).is_some());
                    }
                }
            }
        }
        // Both signs of every zero were met on the shortcut.
        assert_eq!(centred, ends.len() * speeds.len() * 2);
    }

    #[test]
    fn rounding_is_numpy_like() {
        assert_eq!(round_half_even(0.5), 0.0);
        assert_eq!(round_half_even(1.5), 2.0);
        assert_eq!(round_half_even(2.5), 2.0);
        assert_eq!(round_half_even(-0.5), 0.0);
        assert_eq!(round_half_even(0.51), 1.0);
    }

    #[test]
    fn speed_index() {
        let s = TargetSpeeds::HIGHWAY;
        assert_eq!(s.index_of(25.0), 1);
        assert_eq!(s.index_of(22.5), 0);
        assert_eq!(s.index_of(27.5), 2);
        assert_eq!(s.index_of(27.4), 1);
        assert_eq!(s.index_of(-3.0), 0);
        assert_eq!(s.index_of(99.0), 2);
    }
}
