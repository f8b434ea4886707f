//! Right of way at a regulated intersection (highway-env
//! `road/regulation.py`, `RegulatedRoad`): every few frames, IDM vehicles
//! whose constant-speed predictions conflict with a vehicle of higher
//! priority are told to stop, and released at the next round.

use super::Vec2;
use super::kinematics::{Driver, LENGTH, Vehicle, WIDTH};
use super::road::{LaneIndex, RoadNetwork};
use crate::math::{cos, sin};
use serde::{Deserialize, Serialize};

/// `RegulatedRoad`'s state and constants.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Regulation {
    /// Frames stepped so far (`steps`).
    pub steps: u32,
    /// Regulation rounds per second (`REGULATION_FREQUENCY`, 2).
    pub frequency: u32,
    /// Time a yielding vehicle stays stopped (s) (`YIELD_DURATION`, 0).
    pub yield_duration: f32,
}

impl Default for Regulation {
    fn default() -> Self {
        Self {
            steps: 0,
            frequency: 2,
            yield_duration: 0.0,
        }
    }
}

impl Regulation {
    /// `RegulatedRoad.step`'s first half: counts the frame and, every
    /// `int(1 / dt / frequency)` frames, enforces the road rules. Runs
    /// after `Road.act`, before the vehicles move.
    pub fn step<const L: usize>(
        &mut self,
        dt64: f64,
        net: &RoadNetwork<L>,
        vehicles: &mut [Vehicle],
    ) {
        self.steps = self.steps.wrapping_add(1);
        // `int(1 / dt / REGULATION_FREQUENCY)`, in f64 as highway-env.
        let period = (1.0 / dt64 / f64::from(self.frequency.max(1))) as u32;
        if period > 0 && self.steps.is_multiple_of(period) {
            self.enforce_road_rules(net, vehicles);
        }
    }

    /// `enforce_road_rules`: release the yielding vehicles whose wait is
    /// over (their target becomes their lane's speed limit), then for every
    /// pair `(i, j > i)` in conflict make the one without priority yield
    /// (target speed 0), if it is an IDM vehicle.
    pub fn enforce_road_rules<const L: usize>(
        &self,
        net: &RoadNetwork<L>,
        vehicles: &mut [Vehicle],
    ) {
        let wait = self.yield_duration * self.frequency as f32;
        for v in vehicles.iter_mut() {
            let limit = net.lane(v.lane).map_or(v.target_speed, |l| l.speed_limit);
            if let Driver::Idm(s) = &mut v.driver
                && let Some(timer) = s.yielding.as_mut()
            {
                if f32::from(*timer) >= wait {
                    s.yielding = None;
                    v.target_speed = limit;
                } else {
                    *timer = timer.saturating_add(1);
                }
            }
        }
        let n = vehicles.len();
        for i in 0..n {
            for j in i + 1..n {
                let (Some(a), Some(b)) = (vehicles.get(i), vehicles.get(j)) else {
                    continue;
                };
                if !is_conflict_possible(net, a, b) {
                    continue;
                }
                let yielding = if respect_priorities(net, a, b) { i } else { j };
                if let Some(y) = vehicles.get_mut(yielding)
                    && let Driver::Idm(s) = &mut y.driver
                {
                    y.target_speed = 0.0;
                    s.yielding = Some(0);
                }
            }
        }
    }
}

/// `respect_priorities(a, b)`: whether `a` (else `b`) yields. The lane of
/// lower priority yields; on equal priorities, the vehicle behind.
#[must_use]
pub fn respect_priorities<const L: usize>(net: &RoadNetwork<L>, a: &Vehicle, b: &Vehicle) -> bool {
    let pa = net.lane(a.lane).map_or(0, |l| l.priority);
    let pb = net.lane(b.lane).map_or(0, |l| l.priority);
    if pa != pb {
        return pa < pb;
    }
    let front = |x: &Vehicle, y: &Vehicle| x.direction().dot(y.offset_from(x));
    front(a, b) > front(b, a)
}

/// `is_conflict_possible(a, b)` with `horizon = 3`, `step = 0.25`: at
/// `t = 0.25, 0.5, …, 2.75` s along their routes at constant speed, are the
/// two within 5 m and do their rectangles, stretched to 1.5 × length and
/// 0.9 × width, overlap ([`rotated_rectangles_intersect`])?
#[must_use]
pub fn is_conflict_possible<const L: usize>(
    net: &RoadNetwork<L>,
    a: &Vehicle,
    b: &Vehicle,
) -> bool {
    (1..12u8).any(|k| {
        let t = 0.25 * f32::from(k);
        let (Some((pa, ha)), Some((pb, hb))) = (
            predict_constant_speed(net, a, t),
            predict_constant_speed(net, b, t),
        ) else {
            return false;
        };
        if (pb - pa).norm() > LENGTH {
            return false;
        }
        rotated_rectangles_intersect(
            (pa, 1.5 * LENGTH, 0.9 * WIDTH, ha),
            (pb, 1.5 * LENGTH, 0.9 * WIDTH, hb),
        )
    })
}

/// `ControlledVehicle.predict_trajectory_constant_speed` at one time `t`
/// (s): the pose `speed * t` further along the route (or the current lane)
/// from the abscissa on the current lane (`position_heading_along_route`).
#[must_use]
pub fn predict_constant_speed<const L: usize>(
    net: &RoadNetwork<L>,
    v: &Vehicle,
    t: f32,
) -> Option<(Vec2, f32)> {
    let current = net.index(v.lane)?;
    let mut s = net.lane(v.lane)?.local_coordinates(v.point()).0 + v.speed * t;
    // A route step with any lane takes the current lane's rank (or 0).
    let head = |step: super::road::RouteStep| -> LaneIndex {
        let id = step.id.unwrap_or_else(|| {
            if current.id < net.lanes_on_road(current.from, current.to) {
                current.id
            } else {
                0
            }
        });
        LaneIndex {
            from: step.from,
            to: step.to,
            id,
        }
    };
    let mut steps = v.route.iter().map(head);
    let mut lane_index = steps.next().unwrap_or(current);
    let mut remaining = v.route.len().max(1);
    let mut lane = net.get_lane(lane_index)?;
    while remaining > 1 && s > lane.length() {
        s -= lane.length();
        remaining -= 1;
        lane_index = steps.next()?;
        lane = net.get_lane(lane_index)?;
    }
    Some((lane.position(s, 0.0), lane.heading_at(s)))
}

/// A rectangle: centre (m), length, width (m), angle (rad).
pub type Rect = (Vec2, f32, f32, f32);

/// `utils.rotated_rectangles_intersect`: does either rectangle have one of
/// its 9 points (corners, centre, edge midpoints) inside the other?
#[must_use]
pub fn rotated_rectangles_intersect(r1: Rect, r2: Rect) -> bool {
    has_corner_inside(r1, r2) || has_corner_inside(r2, r1)
}

/// `utils.has_corner_inside(r1, r2)`.
fn has_corner_inside(r1: Rect, r2: Rect) -> bool {
    let (c1, l1, w1, a1) = r1;
    let (hl, hw) = (l1 / 2.0, w1 / 2.0);
    let (c, s) = (cos(a1), sin(a1));
    let points = [
        (-hl, -hw),
        (-hl, hw),
        (hl, hw),
        (hl, -hw),
        (0.0, 0.0),
        (-hl, 0.0),
        (hl, 0.0),
        (0.0, -hw),
        (0.0, hw),
    ];
    points.iter().any(|&(px, py)| {
        point_in_rotated_rectangle(c1 + Vec2::new(c * px - s * py, s * px + c * py), r2)
    })
}

/// `utils.point_in_rotated_rectangle`. It rotates `p - centre` by
/// `+angle`, where the inverse rotation was meant; highway-env's regulation
/// depends on that, so it is kept.
fn point_in_rotated_rectangle(p: Vec2, r: Rect) -> bool {
    let (center, length, width, angle) = r;
    let (c, s) = (cos(angle), sin(angle));
    let d = p - center;
    let (u, v) = (c * d.x - s * d.y, s * d.x + c * d.y);
    -length / 2.0 <= u && u <= length / 2.0 && -width / 2.0 <= v && v <= width / 2.0
}
