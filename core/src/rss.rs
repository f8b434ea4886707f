//! Responsibility-Sensitive Safety distances (SPEC §11, after
//! Shalev-Shwartz, Shammah and Shashua 2017): the longitudinal and lateral
//! distances below which a vehicle can no longer avoid a collision that is
//! its own fault, the gaps between two vehicles, and whether a pair is
//! `dangerous`. The shield's veto at the root of the search (the second
//! half of SPEC §11) is built on them.
//!
//! Everything is in the ego frame of SPEC §2 (`lon` ahead, `lat` to the
//! ego's right). Readings where SPEC is silent (`docs/fixtures.md`, kind
//! `rss`):
//! - the ego moves along its own heading, so its velocity in its frame is
//!   `(speed, 0)`; the other's is `speed · (cos Δh, sin Δh)`, `Δh` the
//!   heading difference;
//! - `lon >= 0` puts the other ahead (the ego is the rear one), as §2's
//!   `Ahead`; `lat >= 0` puts it on the right (the ego is the left one);
//! - speeds along the ego's heading enter the formula as they are, even
//!   negative (an oncoming vehicle): its squares do not see the sign.

use crate::math;
use crate::relation::{self, Pose};
use core::fmt;
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// The parameters of SPEC §11, with its defaults. Times in s, accelerations
/// in m/s², lengths in m.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RssConfig {
    /// Response time `rho`, s (0.5).
    pub rho: f32,
    /// Worst acceleration of the rear vehicle during `rho`, `a_acc` (2.0).
    pub a_acc: f32,
    /// Braking the rear vehicle is sure to manage, `b_min` (6.0).
    pub b_min: f32,
    /// The hardest the front vehicle brakes, `b_max` (8.0).
    pub b_max: f32,
    /// Worst lateral acceleration towards the other during `rho`, `a_lat` (0.2).
    pub a_lat: f32,
    /// Lateral braking after `rho`, `b_lat` (0.8).
    pub b_lat: f32,
    /// Lateral fluctuation margin `mu`, m (0.1).
    pub mu: f32,
    /// Vehicle length, m (5.0): `gap_lon = |lon| - length`.
    pub length: f32,
    /// Vehicle width, m (2.0): `gap_lat = |lat| - width`.
    pub width: f32,
}

impl Default for RssConfig {
    fn default() -> Self {
        RssConfig {
            rho: 0.5,
            a_acc: 2.0,
            b_min: 6.0,
            b_max: 8.0,
            a_lat: 0.2,
            b_lat: 0.8,
            mu: 0.1,
            length: 5.0,
            width: 2.0,
        }
    }
}

impl RssConfig {
    /// Every parameter finite and non-negative, the three brakings above 0
    /// (they divide).
    pub fn validate(&self) -> Result<(), RssError> {
        let all = [
            self.rho,
            self.a_acc,
            self.b_min,
            self.b_max,
            self.a_lat,
            self.b_lat,
            self.mu,
            self.length,
            self.width,
        ];
        if !all.iter().all(|v| v.is_finite()) {
            return Err(RssError::NonFinite);
        }
        if all.iter().any(|&v| v < 0.0) || [self.b_min, self.b_max, self.b_lat].contains(&0.0) {
            return Err(RssError::BadParameter);
        }
        Ok(())
    }
}

/// Why an RSS check could not be made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum RssError {
    /// A state or parameter is NaN or infinite.
    NonFinite,
    /// A parameter is negative, or a braking is 0.
    BadParameter,
}

impl fmt::Display for RssError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RssError::NonFinite => f.write_str("non-finite vehicle state or RSS parameter"),
            RssError::BadParameter => {
                f.write_str("RSS parameters must be non-negative, and the brakings above 0")
            }
        }
    }
}

/// What RSS reads of one vehicle: pose in the world frame (m, rad) and
/// speed along its heading (m/s).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, MaxSize)]
pub struct RssState {
    /// Longitudinal position, m.
    pub x: f32,
    /// Lateral position, m (positive to the right).
    pub y: f32,
    /// Heading, rad.
    pub heading: f32,
    /// Speed along the heading, m/s.
    pub speed: f32,
}

impl RssState {
    fn pose(&self) -> Pose {
        Pose {
            x: self.x,
            y: self.y,
            heading: self.heading,
        }
    }

    fn is_finite(&self) -> bool {
        [self.x, self.y, self.heading, self.speed]
            .iter()
            .all(|v| v.is_finite())
    }
}

/// One pair's distances and gaps (SPEC §11), m.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, MaxSize)]
pub struct RssCheck {
    /// Safe longitudinal distance `d_lon`.
    pub d_lon: f32,
    /// Safe lateral distance `d_lat`.
    pub d_lat: f32,
    /// Longitudinal gap `|lon| - length`.
    pub gap_lon: f32,
    /// Lateral gap `|lat| - width`.
    pub gap_lat: f32,
}

impl RssCheck {
    /// Both gaps below their safe distances (SPEC §11 `dangerous`).
    #[must_use]
    pub fn dangerous(&self) -> bool {
        self.gap_lon < self.d_lon && self.gap_lat < self.d_lat
    }

    /// `gap_lon - d_lon`: how far the pair is from longitudinal danger
    /// (negative inside it). The shield compares it across actions.
    #[must_use]
    pub fn lon_margin(&self) -> f32 {
        self.gap_lon - self.d_lon
    }
}

/// Safe longitudinal distance of a rear vehicle at `v_rear` behind a front
/// one at `v_front` (m/s along the same heading), SPEC §11:
/// `max(0, v_r ρ + a_acc ρ²/2 + (v_r + ρ a_acc)²/(2 b_min) − v_f²/(2 b_max))`.
#[must_use]
pub fn d_lon(v_rear: f32, v_front: f32, config: &RssConfig) -> f32 {
    let RssConfig {
        rho,
        a_acc,
        b_min,
        b_max,
        ..
    } = *config;
    let v_after = v_rear + rho * a_acc;
    let rear = v_rear * rho + a_acc * rho * rho / 2.0 + v_after * v_after / (2.0 * b_min);
    let front = v_front * v_front / (2.0 * b_max);
    let d = rear - front;
    if d > 0.0 { d } else { 0.0 }
}

/// Safe lateral distance of a left vehicle with lateral velocity `v_left`
/// and a right one with `v_right` (m/s, positive to the right), SPEC §11:
/// `mu + max(0, s_1 - s_2)`, each `s` the worst lateral travel towards the
/// other during `rho` then braking at `b_lat`.
#[must_use]
pub fn d_lat(v_left: f32, v_right: f32, config: &RssConfig) -> f32 {
    let travel = |v: f32, v_after: f32| {
        (v + v_after) / 2.0 * config.rho + v_after * math::abs(v_after) / (2.0 * config.b_lat)
    };
    let s_left = travel(v_left, v_left + config.rho * config.a_lat);
    let s_right = travel(v_right, v_right - config.rho * config.a_lat);
    let closing = s_left - s_right;
    config.mu + if closing > 0.0 { closing } else { 0.0 }
}

/// SPEC §11 for `other` seen from `ego`: the two distances and the two gaps.
pub fn check(ego: &RssState, other: &RssState, config: &RssConfig) -> Result<RssCheck, RssError> {
    config.validate()?;
    if !ego.is_finite() || !other.is_finite() {
        return Err(RssError::NonFinite);
    }
    Ok(check_valid(ego, other, config))
}

/// [`check`] without its validation: `config` valid and both states finite.
pub(crate) fn check_valid(ego: &RssState, other: &RssState, config: &RssConfig) -> RssCheck {
    let offset = relation::ego_frame_offset(ego.pose(), other.x, other.y);
    let (lon, lat) = (offset.x, offset.y);
    let (sin, cos) = math::sin_cos(other.heading - ego.heading);
    let (other_lon, other_lat) = (other.speed * cos, other.speed * sin);
    let d_lon = if lon >= 0.0 {
        d_lon(ego.speed, other_lon, config)
    } else {
        d_lon(other_lon, ego.speed, config)
    };
    let d_lat = if lat >= 0.0 {
        d_lat(0.0, other_lat, config)
    } else {
        d_lat(other_lat, 0.0, config)
    };
    RssCheck {
        d_lon,
        d_lat,
        gap_lon: math::abs(lon) - config.length,
        gap_lat: math::abs(lat) - config.width,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(x: f32, y: f32, heading: f32, speed: f32) -> RssState {
        RssState {
            x,
            y,
            heading,
            speed,
        }
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-4
    }

    #[test]
    fn a_follower_at_equal_speed_needs_its_reaction_distance() {
        let c = RssConfig::default();
        // 30*0.5 + 2*0.25/2 + 31²/12 - 30²/16
        let want = 15.0 + 0.25 + 961.0 / 12.0 - 900.0 / 16.0;
        assert!(close(d_lon(30.0, 30.0, &c), want));
        let ego = car(100.0, 4.0, 0.0, 30.0);
        let near = check(&ego, &car(130.0, 4.0, 0.0, 30.0), &c).unwrap();
        assert!(near.dangerous() && close(near.gap_lon, 25.0), "{near:?}");
        let far = check(&ego, &car(160.0, 4.0, 0.0, 30.0), &c).unwrap();
        assert!(!far.dangerous());
        assert!(close(far.lon_margin(), 55.0 - want));
    }

    #[test]
    fn a_faster_front_vehicle_needs_no_distance() {
        assert_eq!(d_lon(30.0, 40.0, &RssConfig::default()), 0.0);
    }

    #[test]
    fn a_vehicle_behind_is_the_rear_one() {
        let c = RssConfig::default();
        let ego = car(100.0, 4.0, 0.0, 25.0);
        let tailgater = check(&ego, &car(80.0, 4.0, 0.0, 35.0), &c).unwrap();
        assert!(close(tailgater.d_lon, d_lon(35.0, 25.0, &c)));
        assert!(tailgater.dangerous());
    }

    #[test]
    fn parallel_neighbours_keep_mu_and_the_reaction_drift_apart() {
        let c = RssConfig::default();
        // s_1 = 0.03125, s_2 = -0.03125 with defaults.
        assert!(close(d_lat(0.0, 0.0, &c), 0.1625));
        let ego = car(100.0, 4.0, 0.0, 30.0);
        let left = check(&ego, &car(100.0, 0.0, 0.0, 30.0), &c).unwrap();
        assert!(close(left.gap_lat, 2.0) && !left.dangerous(), "{left:?}");
    }

    #[test]
    fn a_neighbour_drifting_in_is_dangerous_and_one_drifting_away_is_not() {
        let c = RssConfig::default();
        let ego = car(100.0, 4.0, 0.0, 30.0);
        let closing = check(&ego, &car(102.0, 8.0, -0.1, 30.0), &c).unwrap();
        assert!(closing.dangerous() && closing.d_lat > 7.0, "{closing:?}");
        let away = check(&ego, &car(100.0, 0.0, -0.1, 30.0), &c).unwrap();
        assert!(close(away.d_lat, c.mu) && !away.dangerous(), "{away:?}");
    }

    #[test]
    fn the_boundary_is_strict() {
        let c = RssConfig {
            b_min: 8.0,
            ..RssConfig::default()
        };
        // d_lon = 0.25 + 1/16 = 0.3125 for two standing cars, exact in binary.
        let ego = car(0.0, 0.0, 0.0, 0.0);
        let at = check(&ego, &car(5.3125, 0.0, 0.0, 0.0), &c).unwrap();
        assert_eq!((at.gap_lon, at.d_lon), (0.3125, 0.3125));
        assert!(!at.dangerous());
        assert!(
            check(&ego, &car(5.3, 0.0, 0.0, 0.0), &c)
                .unwrap()
                .dangerous()
        );
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let c = RssConfig::default();
        let ego = car(0.0, 0.0, 0.0, 10.0);
        assert_eq!(
            check(&ego, &car(f32::NAN, 0.0, 0.0, 0.0), &c),
            Err(RssError::NonFinite)
        );
        let zero_brake = RssConfig { b_min: 0.0, ..c };
        assert_eq!(check(&ego, &ego, &zero_brake), Err(RssError::BadParameter));
        let negative = RssConfig { rho: -0.1, ..c };
        assert_eq!(negative.validate(), Err(RssError::BadParameter));
        let infinite = RssConfig {
            mu: f32::INFINITY,
            ..c
        };
        assert_eq!(infinite.validate(), Err(RssError::NonFinite));
    }
}
