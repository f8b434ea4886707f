//! The kinematic relation oracle: the ground-truth [`Relation`] of another
//! vehicle seen from the ego (SPEC §2). It scores the LLM's relations (RPA,
//! SPEC §9) and the relation-consistency term of neighbour trust (SPEC §6).

use crate::{Relation, math};
use core::fmt;
use nalgebra::Vector2;
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// A planar pose in highway-env's world frame: `x` along the road (m), `y`
/// to the right (m), heading (rad, 0 along `+x`, positive towards `+y`).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize, MaxSize)]
pub struct Pose {
    /// Longitudinal position, m.
    pub x: f32,
    /// Lateral position, m (positive to the right).
    pub y: f32,
    /// Heading, rad.
    pub heading: f32,
}

/// Geometry of the oracle (SPEC §2).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RelationConfig {
    /// Lane width, m (default 4.0).
    pub lane_width: f32,
    /// Vehicle length, m (default 5.0): beyond it a side vehicle is ahead or behind.
    pub length: f32,
}

impl Default for RelationConfig {
    fn default() -> Self {
        RelationConfig {
            lane_width: 4.0,
            length: 5.0,
        }
    }
}

/// Why the oracle could not answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RelationError {
    /// A coordinate, heading or parameter was NaN or infinite.
    NonFinite,
}

impl fmt::Display for RelationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RelationError::NonFinite => {
                f.write_str("non-finite pose or parameter in the relation oracle")
            }
        }
    }
}

/// The other vehicle's offset in the ego's frame: `(lon, lat)`, m, with
/// `lon` positive ahead and `lat` positive to the ego's right (SPEC §2).
#[must_use]
pub fn ego_frame_offset(ego: Pose, x: f32, y: f32) -> Vector2<f32> {
    let d = Vector2::new(x - ego.x, y - ego.y);
    let (s, c) = (math::sin(ego.heading), math::cos(ego.heading));
    Vector2::new(d.dot(&Vector2::new(c, s)), d.dot(&Vector2::new(-s, c)))
}

/// The relation of a vehicle at `(x, y)` to the ego (SPEC §2).
pub fn relation(
    ego: Pose,
    x: f32,
    y: f32,
    config: &RelationConfig,
) -> Result<Relation, RelationError> {
    let finite = [
        ego.x,
        ego.y,
        ego.heading,
        x,
        y,
        config.lane_width,
        config.length,
    ];
    if !finite.iter().all(|v| v.is_finite()) {
        return Err(RelationError::NonFinite);
    }
    let offset = ego_frame_offset(ego, x, y);
    let (lon, lat) = (offset.x, offset.y);
    let half_lane = config.lane_width / 2.0;
    if math::abs(lat) < half_lane {
        return Ok(if lon >= 0.0 {
            Relation::Ahead
        } else {
            Relation::Back
        });
    }
    let left = lat <= -half_lane;
    Ok(match (left, lon > config.length, lon < -config.length) {
        (true, true, _) => Relation::LeftAhead,
        (true, _, true) => Relation::LeftBack,
        (true, _, _) => Relation::Left,
        (false, true, _) => Relation::RightAhead,
        (false, _, true) => Relation::RightBack,
        (false, _, _) => Relation::Right,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(ego: (f32, f32, f32), other: (f32, f32)) -> Relation {
        let pose = Pose {
            x: ego.0,
            y: ego.1,
            heading: ego.2,
        };
        relation(pose, other.0, other.1, &RelationConfig::default()).unwrap_or(Relation::Ahead)
    }

    #[test]
    fn the_papers_worked_scene() {
        let ego = (408.13, 0.0, 0.0);
        assert_eq!(rel(ego, (422.72, 4.0)), Relation::RightAhead);
        assert_eq!(rel(ego, (442.23, 0.0)), Relation::Ahead);
    }

    #[test]
    fn every_region() {
        let ego = (0.0, 0.0, 0.0);
        assert_eq!(rel(ego, (-3.0, 1.0)), Relation::Back);
        assert_eq!(rel(ego, (0.0, -4.0)), Relation::Left);
        assert_eq!(rel(ego, (0.0, 4.0)), Relation::Right);
        assert_eq!(rel(ego, (6.0, -4.0)), Relation::LeftAhead);
        assert_eq!(rel(ego, (-6.0, -4.0)), Relation::LeftBack);
        assert_eq!(rel(ego, (-6.0, 4.0)), Relation::RightBack);
        // Boundaries as SPEC draws them: |lat| = w/2 is a side lane, |lon| = length is alongside.
        assert_eq!(rel(ego, (5.0, 2.0)), Relation::Right);
        assert_eq!(rel(ego, (-5.0, -2.0)), Relation::Left);
    }

    #[test]
    fn heading_turns_the_frame() {
        // Ego heading +90°: world +y is ahead, world -x is to its right.
        let ego = (0.0, 0.0, core::f32::consts::FRAC_PI_2);
        assert_eq!(rel(ego, (0.0, 10.0)), Relation::Ahead);
        assert_eq!(rel(ego, (-4.0, 0.0)), Relation::Right);
    }

    #[test]
    fn non_finite_is_an_error() {
        let pose = Pose {
            x: f32::NAN,
            y: 0.0,
            heading: 0.0,
        };
        assert_eq!(
            relation(pose, 1.0, 0.0, &RelationConfig::default()),
            Err(RelationError::NonFinite)
        );
    }
}
