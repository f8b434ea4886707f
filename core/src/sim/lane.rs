//! Lanes: the central curve of one lane and its local frame
//! (highway-env `road/lane.py`).
//!
//! A lane maps world positions (m) to local coordinates `(s, r)`: `s` the
//! longitudinal abscissa along the lane (m), `r` the lateral offset (m),
//! positive to the right of the direction of travel (screen-down on a
//! straight eastbound lane).

use super::{Point, SimError, Vec2};
use crate::math::wrap_to_pi;
use crate::math::{abs, atan, atan2, cos, max, sin};
use serde::{Deserialize, Serialize};

/// `AbstractLane.DEFAULT_WIDTH` (m).
pub const DEFAULT_WIDTH: f32 = 4.0;
/// `AbstractLane.VEHICLE_LENGTH` (m): the margin before the start and past
/// the end within which a position still counts as on the lane.
pub const VEHICLE_LENGTH: f32 = 5.0;
/// Speed limit of a lane built without one (m/s): highway-env's default 20.
pub const DEFAULT_SPEED_LIMIT: f32 = 20.0;

/// A straight segment from `start` to `end` (`StraightLane`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StraightLane {
    /// Start of the centre line (m).
    pub start: Vec2,
    /// End of the centre line (m).
    pub end: Vec2,
    /// Heading of the segment (rad).
    pub heading: f32,
    /// Length of the segment (m).
    pub length: f32,
    /// Unit vector from `start` to `end`.
    pub direction: Vec2,
    /// `direction` turned by +90° (to the right in the screen frame).
    pub direction_lateral: Vec2,
}

impl StraightLane {
    /// The segment `start → end`. Fails on a zero-length or non-finite segment.
    pub fn new(start: Vec2, end: Vec2) -> Result<Self, SimError> {
        if !(start.is_finite() && end.is_finite()) {
            return Err(SimError::NonFinite);
        }
        let d = end - start;
        let length = d.norm();
        if !(length > 0.0 && length.is_finite()) {
            return Err(SimError::InvalidParameter);
        }
        let direction = d * (1.0 / length);
        Ok(Self {
            start,
            end,
            heading: atan2(d.y, d.x),
            length,
            direction,
            direction_lateral: Vec2::new(-direction.y, direction.x),
        })
    }

    /// World position of local coordinates `(s, r)`.
    #[inline]
    #[must_use]
    pub fn position(&self, s: f32, r: f32) -> Vec2 {
        self.start + self.direction * s + self.direction_lateral * r
    }

    /// Local coordinates `(s, r)` of a world position.
    #[inline]
    #[must_use]
    pub fn local_coordinates(&self, p: impl Into<Point>) -> (f32, f32) {
        let delta = p.into().minus(self.start);
        (delta.dot(self.direction), delta.dot(self.direction_lateral))
    }
}

/// A straight segment with a sinusoidal lateral offset
/// `amplitude * sin(pulsation * s + phase)` (`SineLane`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SineLane {
    /// The underlying straight segment.
    pub base: StraightLane,
    /// Amplitude of the oscillation (m).
    pub amplitude: f32,
    /// Pulsation (rad/m).
    pub pulsation: f32,
    /// Phase at `s = 0` (rad).
    pub phase: f32,
}

/// A circle arc (`CircularLane`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CircularLane {
    /// Centre of the circle (m).
    pub center: Vec2,
    /// Radius of the centre line (m).
    pub radius: f32,
    /// Polar angle at `s = 0` (rad).
    pub start_phase: f32,
    /// Polar angle at the end (rad).
    pub end_phase: f32,
    /// `+1` when clockwise in the screen frame (increasing polar angle), else `-1`.
    pub direction: f32,
    /// Arc length (m).
    pub length: f32,
}

impl CircularLane {
    #[inline(never)]
    fn local_coordinates(&self, p: Point) -> (f32, f32) {
        let delta = p.minus(self.center);
        let phi = atan2(delta.y, delta.x);
        let phi = self.start_phase + wrap_to_pi(phi - self.start_phase);
        let r = delta.norm();
        (
            self.direction * (phi - self.start_phase) * self.radius,
            self.direction * (self.radius - r),
        )
    }

    /// The arc of `radius` around `center` from `start_phase` to `end_phase`.
    pub fn new(
        center: Vec2,
        radius: f32,
        start_phase: f32,
        end_phase: f32,
        clockwise: bool,
    ) -> Result<Self, SimError> {
        if !(center.is_finite()
            && radius.is_finite()
            && start_phase.is_finite()
            && end_phase.is_finite())
        {
            return Err(SimError::NonFinite);
        }
        let direction = if clockwise { 1.0 } else { -1.0 };
        let length = radius * (end_phase - start_phase) * direction;
        if !(radius > 0.0 && length > 0.0) {
            return Err(SimError::InvalidParameter);
        }
        Ok(Self {
            center,
            radius,
            start_phase,
            end_phase,
            direction,
            length,
        })
    }
}

/// The geometry of a lane's centre line.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum LaneShape {
    /// A straight segment.
    Straight(StraightLane),
    /// A sinusoid around a straight segment.
    Sine(SineLane),
    /// A circle arc.
    Circular(CircularLane),
}

/// One lane: its centre line, width (m), speed limit (m/s), and whether
/// changing into it is forbidden (`AbstractLane`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lane {
    /// Centre-line geometry.
    pub shape: LaneShape,
    /// Width (m), constant along the lane.
    pub width: f32,
    /// Speed limit (m/s).
    pub speed_limit: f32,
    /// Lane changes into this lane are refused (`is_reachable_from` is false).
    pub forbidden: bool,
    /// Right-of-way level (`priority`), used by regulated intersections.
    pub priority: i8,
}

impl Lane {
    /// A straight lane `start → end` of default width and the given speed limit.
    pub fn straight(start: Vec2, end: Vec2, speed_limit: f32) -> Result<Self, SimError> {
        Ok(Self::with_shape(
            LaneShape::Straight(StraightLane::new(start, end)?),
            speed_limit,
        ))
    }

    /// A sine lane around the segment `start → end`.
    pub fn sine(
        start: Vec2,
        end: Vec2,
        amplitude: f32,
        pulsation: f32,
        phase: f32,
        speed_limit: f32,
    ) -> Result<Self, SimError> {
        if !(amplitude.is_finite() && pulsation.is_finite() && phase.is_finite()) {
            return Err(SimError::NonFinite);
        }
        let base = StraightLane::new(start, end)?;
        Ok(Self::with_shape(
            LaneShape::Sine(SineLane {
                base,
                amplitude,
                pulsation,
                phase,
            }),
            speed_limit,
        ))
    }

    /// A circular lane (see [`CircularLane::new`]).
    pub fn circular(
        center: Vec2,
        radius: f32,
        start_phase: f32,
        end_phase: f32,
        clockwise: bool,
        speed_limit: f32,
    ) -> Result<Self, SimError> {
        let arc = CircularLane::new(center, radius, start_phase, end_phase, clockwise)?;
        Ok(Self::with_shape(LaneShape::Circular(arc), speed_limit))
    }

    /// A lane of the given shape, default width, not forbidden, priority 0.
    #[must_use]
    pub const fn with_shape(shape: LaneShape, speed_limit: f32) -> Self {
        Self {
            shape,
            width: DEFAULT_WIDTH,
            speed_limit,
            forbidden: false,
            priority: 0,
        }
    }

    /// Length of the centre line (m).
    #[inline]
    #[must_use]
    pub fn length(&self) -> f32 {
        match &self.shape {
            LaneShape::Straight(l) => l.length,
            LaneShape::Sine(l) => l.base.length,
            LaneShape::Circular(l) => l.length,
        }
    }

    /// World position of local coordinates `(s, r)` (`position`).
    #[must_use]
    #[inline]
    pub fn position(&self, s: f32, r: f32) -> Vec2 {
        match &self.shape {
            LaneShape::Straight(l) => l.position(s, r),
            LaneShape::Sine(l) => l
                .base
                .position(s, r + l.amplitude * sin(l.pulsation * s + l.phase)),
            LaneShape::Circular(l) => {
                let phi = l.direction * s / l.radius + l.start_phase;
                l.center + Vec2::from_angle(phi) * (l.radius - r * l.direction)
            }
        }
    }

    /// Local coordinates `(s, r)` of a world position (`local_coordinates`).
    #[inline]
    #[must_use]
    pub fn local_coordinates(&self, p: impl Into<Point>) -> (f32, f32) {
        let p = p.into();
        match &self.shape {
            LaneShape::Straight(l) => l.local_coordinates(p),
            LaneShape::Sine(l) => {
                let (s, r) = l.base.local_coordinates(p);
                (s, r - l.amplitude * sin(l.pulsation * s + l.phase))
            }
            LaneShape::Circular(l) => l.local_coordinates(p),
        }
    }

    /// Heading of the lane at abscissa `s` (rad) (`heading_at`).
    #[must_use]
    #[inline]
    pub fn heading_at(&self, s: f32) -> f32 {
        match &self.shape {
            LaneShape::Straight(l) => l.heading,
            LaneShape::Sine(l) => {
                l.base.heading + atan(l.amplitude * l.pulsation * cos(l.pulsation * s + l.phase))
            }
            LaneShape::Circular(l) => {
                let phi = l.direction * s / l.radius + l.start_phase;
                phi + core::f32::consts::FRAC_PI_2 * l.direction
            }
        }
    }

    /// Width at abscissa `s` (m) (`width_at`); constant for these shapes.
    #[inline]
    #[must_use]
    pub fn width_at(&self, _s: f32) -> f32 {
        self.width
    }

    /// Whether local coordinates `(s, r)` lie on the lane, widened by
    /// `margin` (m) on each side (`on_lane`).
    #[inline]
    #[must_use]
    pub fn on_lane_local(&self, s: f32, r: f32, margin: f32) -> bool {
        abs(r) <= self.width_at(s) / 2.0 + margin
            && -VEHICLE_LENGTH <= s
            && s < self.length() + VEHICLE_LENGTH
    }

    /// Whether a world position is on the lane (`on_lane`).
    #[must_use]
    pub fn on_lane(&self, p: impl Into<Point>, margin: f32) -> bool {
        let (s, r) = self.local_coordinates(p);
        self.on_lane_local(s, r, margin)
    }

    /// Whether a lane change into this lane is possible from `p`
    /// (`is_reachable_from`): not forbidden, within two widths laterally,
    /// and between its start and its end plus a vehicle length.
    #[must_use]
    pub fn is_reachable_from(&self, p: impl Into<Point>) -> bool {
        if self.forbidden {
            return false;
        }
        let (s, r) = self.local_coordinates(p);
        abs(r) <= 2.0 * self.width_at(s) && 0.0 <= s && s < self.length() + VEHICLE_LENGTH
    }

    /// Whether `p` is past the end of the lane, less half a vehicle (`after_end`).
    #[must_use]
    pub fn after_end(&self, p: impl Into<Point>) -> bool {
        self.after_end_local(self.local_coordinates(p).0)
    }

    /// [`Lane::after_end`] of the abscissa `s` (m).
    #[inline]
    #[must_use]
    pub fn after_end_local(&self, s: f32) -> bool {
        s > self.length() - VEHICLE_LENGTH / 2.0
    }

    /// L1 distance from `p` to the lane (m) (`distance`).
    #[must_use]
    pub fn distance(&self, p: impl Into<Point>) -> f32 {
        let (s, r) = self.local_coordinates(p);
        abs(r) + max(s - self.length(), 0.0) + max(0.0 - s, 0.0)
    }

    /// Distance plus the absolute heading error (rad, weight 1)
    /// (`distance_with_heading`), the criterion of the closest lane.
    #[must_use]
    pub fn distance_with_heading(&self, p: impl Into<Point>, heading: f32) -> f32 {
        let (s, r) = self.local_coordinates(p);
        self.distance_with_heading_local(s, r, heading)
    }

    /// [`Lane::distance_with_heading`] from known local coordinates.
    #[inline]
    #[must_use]
    pub fn distance_with_heading_local(&self, s: f32, r: f32, heading: f32) -> f32 {
        let angle = abs(self.local_angle(heading, s));
        abs(r) + max(s - self.length(), 0.0) + max(0.0 - s, 0.0) + angle
    }

    /// Heading relative to the lane at `s`, wrapped to `(-π, π]` (`local_angle`).
    #[inline]
    #[must_use]
    pub fn local_angle(&self, heading: f32, s: f32) -> f32 {
        wrap_to_pi(heading - self.heading_at(s))
    }

    /// Whether every parameter is finite.
    #[must_use]
    pub fn is_finite(&self) -> bool {
        let shape = match &self.shape {
            LaneShape::Straight(l) => l.start.is_finite() && l.end.is_finite(),
            LaneShape::Sine(l) => {
                l.base.start.is_finite()
                    && l.base.end.is_finite()
                    && (l.amplitude + l.pulsation + l.phase).is_finite()
            }
            LaneShape::Circular(l) => {
                l.center.is_finite() && (l.radius + l.start_phase + l.end_phase).is_finite()
            }
        };
        shape && self.width.is_finite() && self.speed_limit.is_finite()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_round_trip() {
        let l = Lane::straight(Vec2::new(0.0, 4.0), Vec2::new(100.0, 4.0), 30.0).unwrap();
        let p = l.position(12.0, -1.5);
        assert_eq!(p, Vec2::new(12.0, 2.5));
        assert_eq!(l.local_coordinates(p), (12.0, -1.5));
        assert!(l.on_lane(p, 0.0));
        assert!(!l.on_lane(Vec2::new(12.0, 7.0), 0.0));
    }

    #[test]
    fn circular_round_trip() {
        let l = Lane::circular(Vec2::new(0.0, 0.0), 20.0, 0.5, -0.5, false, 20.0).unwrap();
        let p = l.position(5.0, 1.0);
        let (s, r) = l.local_coordinates(p);
        assert!((s - 5.0).abs() < 1e-4 && (r - 1.0).abs() < 1e-4, "{s} {r}");
    }

    #[test]
    fn sine_round_trip() {
        let l = Lane::sine(
            Vec2::new(0.0, 0.0),
            Vec2::new(80.0, 0.0),
            3.25,
            0.04,
            1.5,
            20.0,
        )
        .unwrap();
        let p = l.position(33.0, 0.7);
        let (s, r) = l.local_coordinates(p);
        assert!((s - 33.0).abs() < 1e-4 && (r - 0.7).abs() < 1e-4);
    }
}
