//! The one door to floating-point maths in the core.
//!
//! Every transcendental function goes through here, so that a build picks
//! exactly one implementation: by default `libm` (correctly rounded or
//! close to it, identical on every platform, so a seeded run gives the same
//! plan bit for bit everywhere), except sine, cosine and tangent, which are
//! the core's own [`trig`] (libm's compute in `f64`, which an FPU for `f32`
//! alone does in software; [`trig`]'s are within an ulp, in `f32`
//! arithmetic only); or, with the `micromath` feature, micromath's fast
//! approximations for parts without an FPU. Calls are never made through
//! `f32`'s inherent methods, which need `std`.

pub mod trig;

#[cfg(feature = "micromath")]
use micromath::F32Ext;

macro_rules! unary {
    ($($(#[$doc:meta])* $name:ident => $libm:ident;)*) => {$(
        $(#[$doc])*
        #[inline]
        #[must_use]
        pub fn $name(x: f32) -> f32 {
            #[cfg(feature = "micromath")]
            { F32Ext::$name(x) }
            #[cfg(not(feature = "micromath"))]
            { libm::$libm(x) }
        }
    )*};
}

unary! {
    /// Square root.
    sqrt => sqrtf;
    /// `e^x`.
    exp => expf;
    /// Natural logarithm.
    ln => logf;
    /// Arc sine, in radians.
    asin => asinf;
    /// Arc tangent, in radians.
    atan => atanf;
    /// Largest integer not above `x`.
    floor => floorf;
    /// Nearest integer, halves away from zero.
    round => roundf;
}

macro_rules! own {
    ($($(#[$doc:meta])* $name:ident;)*) => {$(
        $(#[$doc])*
        #[inline]
        #[must_use]
        pub fn $name(x: f32) -> f32 {
            #[cfg(feature = "micromath")]
            { F32Ext::$name(x) }
            #[cfg(not(feature = "micromath"))]
            { trig::$name(x) }
        }
    )*};
}

own! {
    /// Sine of an angle in radians ([`trig::sin`]).
    sin;
    /// Cosine of an angle in radians ([`trig::cos`]).
    cos;
    /// Tangent of an angle in radians ([`trig::tan`]).
    tan;
}

/// Four-quadrant arc tangent of `y / x`, in radians.
#[inline]
#[must_use]
pub fn atan2(y: f32, x: f32) -> f32 {
    #[cfg(feature = "micromath")]
    {
        F32Ext::atan2(y, x)
    }
    #[cfg(not(feature = "micromath"))]
    {
        libm::atan2f(y, x)
    }
}

/// `(sin x, cos x)` of an angle in radians, in one call: [`trig::sin_cos`]
/// shares the argument reduction and returns exactly [`sin`] and [`cos`];
/// micromath's are its separate `sin` and `cos`.
#[inline]
#[must_use]
pub fn sin_cos(x: f32) -> (f32, f32) {
    #[cfg(feature = "micromath")]
    {
        (F32Ext::sin(x), F32Ext::cos(x))
    }
    #[cfg(not(feature = "micromath"))]
    {
        trig::sin_cos(x)
    }
}

/// `x` raised to the power `y`.
#[inline]
#[must_use]
pub fn powf(x: f32, y: f32) -> f32 {
    #[cfg(feature = "micromath")]
    {
        F32Ext::powf(x, y)
    }
    #[cfg(not(feature = "micromath"))]
    {
        libm::powf(x, y)
    }
}

/// The larger of `x` and `y`: `x > y ? x : y`, so `y` when they compare
/// equal (`±0`) or unordered (a NaN). `f32::max` differs only there (it
/// returns the number beside a NaN), but a target without a float maximum
/// instruction (a Cortex-M4F) calls libm's `fmaxf` for it; this is one
/// comparison there and one `maxss` on x86, and the same function on both.
/// The simulator's states are finite, so its maxima never meet a NaN.
#[inline]
#[must_use]
pub fn max(x: f32, y: f32) -> f32 {
    if x > y { x } else { y }
}

/// The smaller of `x` and `y`: `x < y ? x : y` (see [`max`]).
#[inline]
#[must_use]
pub fn min(x: f32, y: f32) -> f32 {
    if x < y { x } else { y }
}

/// Absolute value (exact in both back-ends).
#[inline]
#[must_use]
pub fn abs(x: f32) -> f32 {
    libm::fabsf(x)
}

/// `σ(x) = 1 / (1 + e^-x)` (SPEC, preamble).
#[inline]
#[must_use]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `x` clamped to `[lo, hi]`, computed as `f32::clamp` computes it (the
/// same bits), but without its panic when `lo > hi` or a bound is NaN: it
/// then gives `hi` (or `x`). Use it wherever a bound comes from input or
/// configuration, so that no value can reach a panic (issue 14).
#[inline]
#[must_use]
pub fn clamp(x: f32, lo: f32, hi: f32) -> f32 {
    let mut y = x;
    if y < lo {
        y = lo;
    }
    if y > hi {
        y = hi;
    }
    y
}

/// `min(1, max(0, x))` (SPEC, preamble). NaN stays NaN; callers reject
/// non-finite inputs before they get here.
#[inline]
#[must_use]
pub fn clamp01(x: f32) -> f32 {
    x.clamp(0.0, 1.0)
}

/// Wraps an angle to `[-π, π)` (highway-env's `utils.wrap_to_pi`). Angles
/// already in range come back untouched, so `f32` adds no rounding to them.
#[inline]
#[must_use]
pub fn wrap_to_pi(x: f32) -> f32 {
    use core::f32::consts::PI;
    if (-PI..PI).contains(&x) {
        return x;
    }
    let two_pi = 2.0 * PI;
    let y = x + PI;
    y - two_pi * floor(y / two_pi) - PI
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamp_is_f32_clamp_without_its_panic() {
        let values = [-3.5f32, -0.0, 0.0, 0.25, 1.0, 7.0, f32::NAN, f32::INFINITY];
        for &x in &values {
            for (lo, hi) in [(0.0f32, 1.0f32), (-0.0, 0.0), (-2.0, 5.0), (1.0, 1.0)] {
                assert_eq!(
                    clamp(x, lo, hi).to_bits(),
                    x.clamp(lo, hi).to_bits(),
                    "{x} {lo} {hi}"
                );
            }
            // Where f32::clamp would panic: the upper bound (or x for NaN bounds).
            assert_eq!(clamp(x.max(-1.0), 0.0, -5.0), -5.0, "{x}");
            assert_eq!(clamp(x, f32::NAN, f32::NAN).to_bits(), x.to_bits());
        }
    }

    #[test]
    fn max_and_min_are_f32s_own_on_numbers() {
        let values = [-1.5f32, -0.0, 0.0, 2.0, f32::INFINITY, f32::NEG_INFINITY];
        for &x in &values {
            for &y in &values {
                assert_eq!(max(x, y), x.max(y), "max({x}, {y})");
                assert_eq!(min(x, y), x.min(y), "min({x}, {y})");
            }
            // Beside a NaN: the second argument, whichever it is.
            assert!(max(f32::NAN, x) == x && min(f32::NAN, x) == x);
            assert!(max(x, f32::NAN).is_nan() && min(x, f32::NAN).is_nan());
        }
        // Equal values: the second, whatever the sign of zero.
        assert!(max(0.0, -0.0).is_sign_negative() && min(-0.0, 0.0).is_sign_positive());
    }

    #[test]
    fn sigmoid_is_half_at_zero() {
        assert!((sigmoid(0.0) - 0.5).abs() < 1e-7);
        assert!(sigmoid(20.0) > 0.999_999);
    }

    #[test]
    fn sin_cos_is_sin_and_cos() {
        let mut x = -1000.0f32;
        while x < 1000.0 {
            let (s, c) = sin_cos(x);
            assert_eq!(
                (s.to_bits(), c.to_bits()),
                (sin(x).to_bits(), cos(x).to_bits()),
                "{x}"
            );
            x += 0.0137;
        }
    }

    #[test]
    fn wrap_keeps_angles_in_range() {
        use core::f32::consts::PI;
        for k in -20..=20 {
            let x = k as f32 * 0.7;
            let w = wrap_to_pi(x);
            assert!((-PI - 1e-5..=PI + 1e-5).contains(&w), "{x} -> {w}");
            assert!((sin(w) - sin(x)).abs() < 1e-4 && (cos(w) - cos(x)).abs() < 1e-4);
        }
    }
}
