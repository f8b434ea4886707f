//! Collision test of two rectangles (highway-env `RoadObject._is_colliding`
//! and `utils.are_polygons_intersecting`, a separating-axis test that also
//! predicts the overlap after the frame's motion).

use super::Vec2;
use crate::math::{max, min, sqrt};

/// A rectangle in the world: centre (m), heading as a unit vector, length
/// and width (m), speed along the heading (m/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    /// Centre (m).
    pub position: Vec2,
    /// `(cos h, sin h)` of the heading `h`.
    pub direction: Vec2,
    /// Speed along the heading (m/s).
    pub speed: f32,
    /// Length along the heading (m).
    pub length: f32,
    /// Width across the heading (m).
    pub width: f32,
}

/// The outcome of one pair's test (`_is_colliding`'s triple).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Contact {
    /// The rectangles overlap now.
    pub intersecting: bool,
    /// They overlap once each has moved by its velocity over the frame.
    pub will_intersect: bool,
    /// When `will_intersect`, the minimum translation that separates them
    /// (m), pointing from the second body towards the first.
    pub translation: Vec2,
}

impl Body {
    /// `diagonal`: `sqrt(length² + width²)` (m).
    #[inline]
    #[must_use]
    pub fn diagonal(&self) -> f32 {
        diagonal(self.length, self.width)
    }

    /// `polygon()` without the closing repeat of the first corner:
    /// rear-left, rear-right, front-right, front-left in the body frame
    /// `(-l/2, -w/2), (-l/2, +w/2), (+l/2, +w/2), (+l/2, -w/2)`.
    #[must_use]
    #[inline]
    pub fn corners(&self) -> [Vec2; 4] {
        let Vec2 { x: c, y: s } = self.direction;
        let (hl, hw) = (self.length / 2.0, self.width / 2.0);
        [(-hl, -hw), (-hl, hw), (hl, hw), (hl, -hw)].map(|(px, py)| {
            Vec2::new(
                c * px - s * py + self.position.x,
                s * px + c * py + self.position.y,
            )
        })
    }

    /// `velocity`: `speed * (cos h, sin h)` (m/s).
    #[inline]
    #[must_use]
    pub fn velocity(&self) -> Vec2 {
        self.direction * self.speed
    }
}

/// `sqrt(length² + width²)` (m).
#[inline]
#[must_use]
pub fn diagonal(length: f32, width: f32) -> f32 {
    sqrt(length * length + width * width)
}

/// `_is_colliding(self=a, other=b, dt)`: a circle pre-check (centres
/// farther apart than the half-diagonals plus `a`'s travel over `dt` never
/// touch), then [`polygons_intersecting`] with each body's displacement
/// over `dt`.
#[must_use]
pub fn is_colliding(a: &Body, b: &Body, dt: f32) -> Contact {
    is_colliding_from(a, &a.corners(), b, dt)
}

/// [`is_colliding`] given `a`'s corners, which one body tested against
/// several computes once.
#[must_use]
#[inline]
pub fn is_colliding_from(a: &Body, a_corners: &[Vec2; 4], b: &Body, dt: f32) -> Contact {
    if (b.position - a.position).norm() > (a.diagonal() + b.diagonal()) / 2.0 + a.speed * dt {
        return Contact::default();
    }
    polygons_intersecting(
        a_corners,
        &b.corners(),
        a.velocity() * dt,
        b.velocity() * dt,
    )
}

fn project(poly: &[Vec2; 4], axis: Vec2) -> (f32, f32) {
    let mut lo = f32::INFINITY;
    let mut hi = f32::NEG_INFINITY;
    for p in poly {
        let d = p.dot(axis);
        lo = min(lo, d);
        hi = max(hi, d);
    }
    (lo, hi)
}

/// `interval_distance`: the gap between `[min_a, max_a]` and
/// `[min_b, max_b]`, negative when they overlap.
#[inline]
fn interval_distance(min_a: f32, max_a: f32, min_b: f32, max_b: f32) -> f32 {
    if min_a < min_b {
        min_b - max_a
    } else {
        min_a - max_b
    }
}

/// `utils.are_polygons_intersecting` for two convex quadrilaterals, edge
/// normals of `a` then of `b`, stopping early once both tests failed, the
/// translation along the axis of least overlap, oriented from `b`'s centre
/// towards `a`'s.
#[must_use]
#[inline]
pub fn polygons_intersecting(a: &[Vec2; 4], b: &[Vec2; 4], disp_a: Vec2, disp_b: Vec2) -> Contact {
    let mut intersecting = true;
    let mut will_intersect = true;
    let mut min_distance = f32::INFINITY;
    let mut axis_best = Vec2::default();
    let centre = |p: &[Vec2; 4]| {
        let [p0, p1, p2, p3] = *p;
        let s = p0 + p1 + p2 + p3;
        Vec2::new(s.x / 4.0, s.y / 4.0)
    };
    let d = centre(a) - centre(b);
    let rel = disp_a - disp_b;
    'polygons: for poly in [a, b] {
        for k in 0..4 {
            let (Some(&p1), Some(&p2)) = (poly.get(k), poly.get((k + 1) % 4)) else {
                continue;
            };
            let n = Vec2::new(-p2.y + p1.y, p2.x - p1.x);
            let len = n.norm();
            let normal = Vec2::new(n.x / len, n.y / len);
            let (mut min_a, mut max_a) = project(a, normal);
            let (min_b, max_b) = project(b, normal);
            if interval_distance(min_a, max_a, min_b, max_b) > 0.0 {
                intersecting = false;
            }
            let vp = normal.dot(rel);
            if vp < 0.0 {
                min_a += vp;
            } else {
                max_a += vp;
            }
            let distance = interval_distance(min_a, max_a, min_b, max_b);
            if distance > 0.0 {
                will_intersect = false;
            }
            if !intersecting && !will_intersect {
                break 'polygons;
            }
            if crate::math::abs(distance) < min_distance {
                min_distance = crate::math::abs(distance);
                axis_best = if d.dot(normal) > 0.0 { normal } else { -normal };
            }
        }
    }
    Contact {
        intersecting,
        will_intersect,
        translation: if will_intersect {
            axis_best * min_distance
        } else {
            Vec2::default()
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(x: f32, y: f32, speed: f32) -> Body {
        Body {
            position: Vec2::new(x, y),
            direction: Vec2::new(1.0, 0.0),
            speed,
            length: 5.0,
            width: 2.0,
        }
    }

    #[test]
    fn overlap_and_miss() {
        let c = is_colliding(&car(0.0, 0.0, 0.0), &car(4.0, 0.5, 0.0), 1.0 / 15.0);
        assert!(c.intersecting && c.will_intersect);
        // 1 m overlap along x: pushed back along -x.
        assert!((c.translation.x + 1.0).abs() < 1e-5, "{:?}", c.translation);
        let c = is_colliding(&car(0.0, 0.0, 0.0), &car(0.0, 4.0, 0.0), 1.0 / 15.0);
        assert!(!c.intersecting && !c.will_intersect);
    }

    #[test]
    fn predicted_by_motion() {
        // 0.5 m apart, closing at 15 m/s: 1 m in one frame.
        let c = is_colliding(&car(0.0, 0.0, 15.0), &car(5.5, 0.0, 0.0), 1.0 / 15.0);
        assert!(!c.intersecting && c.will_intersect);
    }
}
