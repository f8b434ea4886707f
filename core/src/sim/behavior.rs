//! Human-like drivers: IDM longitudinal control and MOBIL lane changes
//! (highway-env `vehicle/behavior.py`, `IDMVehicle`).

use super::aggression::{CutInParams, cut_in_policy};
use super::controller::{MAX_STEERING_ANGLE, follow_road_local, steering_control_at};
use super::kinematics::{Control, Driver, Obstacle, Vehicle};
use super::road::{
    LaneId, LaneOccupancy, Neighbours, Other, Others, RoadNetwork, neighbour_vehicles,
};
use super::{Point, Vec2, not_zero};
use crate::math::{abs, exp, ln, max, min, sqrt};
use serde::{Deserialize, Serialize};

/// The class constants of `IDMVehicle` (SI units). highway-v0 uses
/// [`IdmParams::HIGHWAY`]; intersection-v0 overrides three of them for
/// every IDM vehicle ([`IdmParams::INTERSECTION`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct IdmParams {
    /// `ACC_MAX` (m/s²): bound of the commanded acceleration.
    pub acc_max: f32,
    /// `COMFORT_ACC_MAX` (m/s²): the IDM `a`.
    pub comfort_acc_max: f32,
    /// `COMFORT_ACC_MIN` (m/s², negative): the IDM `-b`.
    pub comfort_acc_min: f32,
    /// `DISTANCE_WANTED` (m): jam distance, centre to centre.
    pub distance_wanted: f32,
    /// `TIME_WANTED` (s): desired time gap.
    pub time_wanted: f32,
    /// `POLITENESS` (in `[0, 1]`) of MOBIL.
    pub politeness: f32,
    /// `LANE_CHANGE_MIN_ACC_GAIN` (m/s²).
    pub lane_change_min_acc_gain: f32,
    /// `LANE_CHANGE_MAX_BRAKING_IMPOSED` (m/s²).
    pub lane_change_max_braking_imposed: f32,
    /// `LANE_CHANGE_DELAY` (s) between two lane-change decisions.
    pub lane_change_delay: f64,
}

impl IdmParams {
    /// highway-env's defaults.
    pub const HIGHWAY: Self = Self {
        acc_max: 6.0,
        comfort_acc_max: 3.0,
        comfort_acc_min: -5.0,
        distance_wanted: 5.0 + super::kinematics::LENGTH,
        time_wanted: 1.5,
        politeness: 0.0,
        lane_change_min_acc_gain: 0.2,
        lane_change_max_braking_imposed: 2.0,
        lane_change_delay: 1.0,
    };

    /// intersection-v0's overrides (`DISTANCE_WANTED = 7`,
    /// `COMFORT_ACC_MAX = 6`, `COMFORT_ACC_MIN = -3`).
    pub const INTERSECTION: Self = Self {
        distance_wanted: 7.0,
        comfort_acc_max: 6.0,
        comfort_acc_min: -3.0,
        ..Self::HIGHWAY
    };
}

impl Default for IdmParams {
    fn default() -> Self {
        Self::HIGHWAY
    }
}

/// `delay < timer` (false when either is NaN). For two non-negative
/// numbers it compares their bits, which order them the same way: two
/// integer comparisons instead of two calls where the FPU has no double
/// precision (the test runs for every IDM vehicle on every frame).
#[inline(always)]
fn passed(delay: f64, timer: f64) -> bool {
    const INFINITY: u64 = 0x7ff0_0000_0000_0000;
    let (d, t) = (delay.to_bits(), timer.to_bits());
    if d <= INFINITY && t <= INFINITY {
        d < t
    } else {
        delay < timer
    }
}

/// `IDMVehicle.DELTA_RANGE`: range of the randomised IDM exponent.
pub const DELTA_RANGE: [f32; 2] = [3.5, 4.5];
/// `IDMVehicle.DELTA`: the IDM exponent before randomisation.
pub const DELTA: f32 = 4.0;

/// A participant as IDM sees it: a vehicle, or a static object (which has
/// no acceleration of its own and zero velocity).
#[derive(Clone, Copy, Debug)]
pub enum Agent<'a> {
    /// A vehicle.
    Vehicle(&'a Vehicle),
    /// A static object.
    Object(&'a Obstacle),
}

impl Agent<'_> {
    fn point(&self) -> Point {
        match self {
            Self::Vehicle(v) => v.point(),
            Self::Object(o) => o.position.into(),
        }
    }

    fn velocity(&self) -> Vec2 {
        match self {
            Self::Vehicle(v) => v.velocity(),
            Self::Object(_) => Vec2::default(),
        }
    }
}

/// What an IDM decision reads: the network, every other vehicle and every
/// object, the IDM constants, and whether neighbours are searched on
/// connected lanes.
#[derive(Clone, Copy, Debug)]
pub struct Scene<'a, const L: usize> {
    /// The road network.
    pub net: &'a RoadNetwork<L>,
    /// Every vehicle but the deciding one, by `road.vehicles` rank.
    pub others: Others<'a>,
    /// All static objects, in `road.objects` order.
    pub objects: &'a [Obstacle],
    /// IDM and MOBIL constants.
    pub params: &'a IdmParams,
    /// `neighbour_vehicles_connected_lanes`.
    pub connected: bool,
    /// Who is on which lane, built from all vehicles and `objects`.
    pub occupancy: &'a LaneOccupancy<L>,
    /// How aggressive vehicles cut in, when some may.
    pub cut_in: Option<&'a CutInParams>,
    /// `2 sqrt(a b)` of `params` ([`Scene::gap_scale_of`]), the divisor of
    /// every [`Scene::desired_gap`], computed once per frame.
    pub(super) gap_scale: f32,
}

impl<'a, const L: usize> Scene<'a, L> {
    /// `2 sqrt(COMFORT_ACC_MAX · -COMFORT_ACC_MIN)` of `params`: the
    /// divisor of [`Scene::desired_gap`].
    #[must_use]
    pub fn gap_scale_of(params: &IdmParams) -> f32 {
        2.0 * sqrt(-params.comfort_acc_max * params.comfort_acc_min)
    }

    fn agent(&self, o: Option<Other>) -> Option<Agent<'a>> {
        match o? {
            Other::Vehicle(k) => self.others.get(k).map(Agent::Vehicle),
            Other::Object(k) => self.objects.get(k).map(Agent::Object),
        }
    }

    /// `neighbour_vehicles(me, lane)`, from the index when it can answer.
    /// `s`, when known, is `me`'s abscissa on `lane`.
    #[inline(always)]
    fn search(&self, me: &Vehicle, lane: LaneId, s: Option<f32>) -> Neighbours {
        if !self.connected {
            if let Some(found) = self.occupancy.own(self.others.me(), lane) {
                return found;
            }
            let s = s.or_else(|| {
                self.net
                    .lane(lane)
                    .map(|l| l.local_coordinates(me.point()).0)
            });
            if let Some(found) = s.and_then(|s| self.occupancy.query(self.others.me(), lane, s)) {
                return found;
            }
        }
        neighbour_vehicles(
            self.net,
            self.others,
            me.point(),
            self.objects,
            lane,
            self.connected,
        )
    }

    /// `neighbour_vehicles(me, lane)` as agents. With them, the front's gap
    /// `lane_distance_to` when `lane` is `me`'s own lane, which the search
    /// already measured (it is exactly the same difference of abscissae;
    /// not so on connected lanes, whose offsets `lane_distance_to` ignores).
    #[inline(always)]
    fn neighbours(
        &self,
        me: &Vehicle,
        lane: LaneId,
        s: Option<f32>,
    ) -> (Option<Agent<'a>>, Option<Agent<'a>>, Option<f32>) {
        let n = self.search(me, lane, s);
        let gap = match n.front {
            Some((_, sf)) if lane == me.lane && !self.connected => Some(sf - n.s),
            _ => None,
        };
        (
            self.agent(n.front.map(|f| f.0)),
            self.agent(n.rear.map(|r| r.0)),
            gap,
        )
    }

    /// `lane_distance_to`: `other`'s abscissa minus `ego`'s, on `ego`'s lane (m).
    fn lane_distance(&self, ego: &Vehicle, other: Point) -> f32 {
        self.net.lane(ego.lane).map_or(f32::NAN, |l| {
            l.local_coordinates(other).0 - l.local_coordinates(ego.point()).0
        })
    }

    /// `IDMVehicle.desired_gap` (projected): `d0 + v T + v Δv / (2 sqrt(a b))` (m).
    #[must_use]
    pub fn desired_gap(&self, ego: &Vehicle, front: Agent<'_>) -> f32 {
        let p = self.params;
        let dir = ego.direction();
        let dv = (ego.velocity() - front.velocity()).dot(dir);
        p.distance_wanted + ego.speed * p.time_wanted + ego.speed * dv / self.gap_scale
    }

    /// `IDMVehicle.acceleration` with exponent `delta` (that of the vehicle
    /// *asking*, as in highway-env): free-road term towards the ego's
    /// target speed clipped to its lane's limit, minus the interaction
    /// term with `front` (m/s²). No ego, or an object as ego: `0`.
    #[must_use]
    pub fn acceleration(
        &self,
        delta: f32,
        ego: Option<Agent<'_>>,
        front: Option<Agent<'_>>,
    ) -> f32 {
        self.acceleration_with_gap(delta, ego, front, None)
    }

    /// [`Scene::acceleration`] given the front's `lane_distance_to` when
    /// already known.
    #[inline(always)]
    fn acceleration_with_gap(
        &self,
        delta: f32,
        ego: Option<Agent<'_>>,
        front: Option<Agent<'_>>,
        gap: Option<f32>,
    ) -> f32 {
        let Some(Agent::Vehicle(ego)) = ego else {
            return 0.0;
        };
        self.interaction(self.free_road(delta, ego), ego, front, gap)
    }

    /// The free-road term of `IDMVehicle.acceleration` for `ego` with
    /// exponent `delta`: `COMFORT_ACC_MAX (1 - (v / v0)^delta)`, `v0` the
    /// target speed clipped to the lane's limit (m/s²). It depends on `ego`
    /// alone, so one decision computes it once for all its accelerations.
    #[inline(always)]
    fn free_road(&self, delta: f32, ego: &Vehicle) -> f32 {
        let p = self.params;
        let mut target = ego.target_speed;
        if let Some(lane) = self.net.lane(ego.lane) {
            target = crate::math::clamp(target, 0.0, lane.speed_limit);
        }
        let ratio = max(ego.speed, 0.0) / abs(not_zero(target));
        // ratio^delta as exp(delta ln ratio): libm's correctly rounded powf
        // costs several times more, for a difference far below 1e-6 here.
        // At ratio 1 (a vehicle at its target speed: every IDM vehicle at
        // spawn, and many after) that is exactly exp(0) = 1.
        let power = if ratio == 1.0 {
            1.0
        } else {
            exp(delta * ln(ratio))
        };
        p.comfort_acc_max * (1.0 - power)
    }

    /// `IDMVehicle.acceleration` from its free-road term `free`: minus the
    /// interaction term with `front`, given its gap when known (m/s²).
    #[inline(always)]
    fn interaction(
        &self,
        free: f32,
        ego: &Vehicle,
        front: Option<Agent<'_>>,
        gap: Option<f32>,
    ) -> f32 {
        let mut acc = free;
        if let Some(front) = front {
            let d = gap.unwrap_or_else(|| self.lane_distance(ego, front.point()));
            let g = self.desired_gap(ego, front) / not_zero(d);
            acc -= self.params.comfort_acc_max * (g * g);
        }
        acc
    }

    /// `IDMVehicle.act()` for the deciding vehicle `me`, which receives
    /// the new targets, timer and command. A crashed vehicle keeps its
    /// command. Inlined into `Road.act`'s loop, its one caller, which then
    /// does not copy the scene to the stack for every vehicle.
    #[inline(always)]
    pub fn idm_act(&self, me: &mut Vehicle) {
        let Driver::Idm(state) = me.driver else {
            return;
        };
        if me.crashed {
            return;
        }
        // The target lane's local coordinates serve `follow_road`, the
        // steering and, when it is the current lane, the neighbour search.
        let followed = me.target_lane;
        let mut on_target = follow_road_local(me, self.net);
        let free = self.free_road(state.delta, me);
        if state.enable_lane_change {
            let cutting = self
                .cut_in
                .is_some_and(|c| cut_in_policy(self.net, &self.others, c, me));
            if !cutting {
                self.change_lane_policy(me, free);
            }
        }
        if me.target_lane != followed {
            on_target = None;
        }
        let steering = self
            .net
            .lane(me.target_lane)
            .map_or(0.0, |l| {
                let at = on_target.unwrap_or_else(|| l.local_coordinates(me.point()));
                steering_control_at(me, l, at)
            })
            .clamp(-MAX_STEERING_ANGLE, MAX_STEERING_ANGLE);
        let s = on_target.filter(|_| me.lane == me.target_lane).map(|c| c.0);
        let (front, _, gap) = self.neighbours(me, me.lane, s);
        let mut acc = self.interaction(free, me, front, gap);
        if me.lane != me.target_lane {
            let s = on_target.map(|c| c.0);
            let (front, _, gap) = self.neighbours(me, me.target_lane, s);
            acc = min(acc, self.interaction(free, me, front, gap));
        }
        let acc_max = self.params.acc_max;
        me.action = Control {
            steering,
            acceleration: crate::math::clamp(acc, -acc_max, acc_max),
        };
    }

    /// `IDMVehicle.change_lane_policy`: an ongoing change is aborted when
    /// another vehicle heads for the same lane within its desired gap
    /// ahead; otherwise, once the timer passed `LANE_CHANGE_DELAY`, reset
    /// it and take each side lane (left, then right) that is reachable and
    /// that MOBIL approves, while moving at 1 m/s or more.
    /// `free` is `me`'s free-road term ([`Scene::free_road`]).
    ///
    /// Only the timer test runs on every frame; the rest, out of line,
    /// leaves the registers of `idm_act`'s every-frame path alone.
    #[inline(always)]
    fn change_lane_policy(&self, me: &mut Vehicle, free: f32) {
        if me.lane != me.target_lane {
            self.abort_lane_change(me);
            return;
        }
        let Driver::Idm(state) = &me.driver else {
            return;
        };
        // `utils.do_every(delay, timer)` is `delay < timer`.
        if !passed(self.params.lane_change_delay, state.timer) {
            return;
        }
        self.decide_lane_change(me, free);
    }

    /// The abort of an ongoing lane change, in [`Scene::change_lane_policy`].
    #[inline(never)]
    fn abort_lane_change(&self, me: &mut Vehicle) {
        let net = self.net;
        let (Some(li), Some(ti)) = (net.index(me.lane), net.index(me.target_lane)) else {
            return;
        };
        if li.same_road(&ti) {
            for (_, v) in self.others.iter() {
                if v.lane != me.target_lane && v.target_lane == me.target_lane {
                    let d = self.lane_distance(me, v.point());
                    let d_star = self.desired_gap(me, Agent::Vehicle(v));
                    if 0.0 < d && d < d_star {
                        me.target_lane = me.lane;
                        break;
                    }
                }
            }
        }
    }

    /// A lane-change decision once the timer passed, in
    /// [`Scene::change_lane_policy`].
    #[inline(never)]
    fn decide_lane_change(&self, me: &mut Vehicle, free: f32) {
        let net = self.net;
        if let Driver::Idm(state) = &mut me.driver {
            state.timer = 0.0;
        }
        for side in net.side_lanes(me.lane).into_iter().flatten() {
            if !net
                .lane(side)
                .is_some_and(|l| l.is_reachable_from(me.point()))
            {
                continue;
            }
            if abs(me.speed) < 1.0 {
                continue;
            }
            if self.mobil(me, side, free) {
                me.target_lane = side;
            }
        }
    }

    /// `IDMVehicle.mobil`: change into `lane` unless the new follower
    /// would brake harder than `LANE_CHANGE_MAX_BRAKING_IMPOSED`; with a
    /// route that fixes the lane, only towards it and only if safe for
    /// oneself; otherwise only for an acceleration gain (politeness-weighted
    /// with the followers') of at least `LANE_CHANGE_MIN_ACC_GAIN`.
    /// `free` is `me`'s free-road term ([`Scene::free_road`]).
    fn mobil(&self, me: &Vehicle, lane: LaneId, free: f32) -> bool {
        let Driver::Idm(state) = me.driver else {
            return false;
        };
        let p = self.params;
        let delta = state.delta;
        let this = Some(Agent::Vehicle(me));
        let (new_preceding, new_following, _) = self.neighbours(me, lane, None);
        // Every criterion is a pure test that must pass, so their order
        // does not change the outcome: the new follower's (its own IDM
        // power) goes last, as the cheap gain test rejects most changes.
        let new_following_pred_a = || self.acceleration(delta, new_following, this);
        let (old_preceding, old_following, old_gap) = self.neighbours(me, me.lane, None);
        let self_pred_a = self.interaction(free, me, new_preceding, None);
        let route_lane = me.route.first().and_then(|s| s.id);
        if let Some(route_id) = route_lane {
            let (Some(li), Some(ti)) = (self.net.index(lane), self.net.index(me.target_lane))
            else {
                return false;
            };
            let sign = |a: u8, b: u8| (i16::from(a) - i16::from(b)).signum();
            if sign(li.id, ti.id) != sign(route_id, ti.id) {
                return false;
            }
            if self_pred_a < -p.lane_change_max_braking_imposed {
                return false;
            }
        } else {
            let self_a = self.interaction(free, me, old_preceding, old_gap);
            let mut jerk = self_pred_a - self_a;
            // Accelerations are always finite, so with zero politeness (every
            // -v0 scenario) the followers' terms vanish exactly; skip them.
            if p.politeness != 0.0 {
                let new_following_a = self.acceleration(delta, new_following, new_preceding);
                let old_following_a = self.acceleration(delta, old_following, this);
                let old_following_pred_a = self.acceleration(delta, old_following, old_preceding);
                jerk += p.politeness
                    * (new_following_pred_a() - new_following_a + old_following_pred_a
                        - old_following_a);
            }
            if jerk < p.lane_change_min_acc_gain {
                return false;
            }
        }
        if new_following_pred_a() < -p.lane_change_max_braking_imposed {
            return false;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::passed;

    #[test]
    fn passed_is_delay_below_timer() {
        let values = [
            0.0,
            -0.0,
            1.0,
            0.999_999_999_999_999_9,
            1.000_000_000_000_000_2,
            -1.0,
            f64::MIN_POSITIVE,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for &delay in &values {
            for &timer in &values {
                assert_eq!(passed(delay, timer), delay < timer, "{delay} < {timer}");
            }
        }
    }
}
