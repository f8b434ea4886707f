//! Sine, cosine and tangent of an `f32` in `f32` arithmetic only.
//!
//! libm's `sinf`, `cosf`, `sincosf` and `tanf` reduce and evaluate in
//! `f64`, which a Cortex-M4F has no hardware for: there every call costs
//! hundreds of instructions of software double precision (issue 14). These
//! use only `f32` additions, multiplications and divisions (IEEE 754,
//! rounded to nearest, so bit for bit the same on every target) and, for
//! arguments beyond ±200, integer arithmetic.
//!
//! - **Reduction** to `r = x - n π/2`, `|r| ≤ π/4`: none below π/4;
//!   Cody–Waite with π/2 in four `f32` parts up to ±200 (the first three
//!   with 17 significant bits, so `n · part` is exact for `n ≤ 128`), its
//!   roundings carried in a tail;
//!   beyond, `x · 2/π` in fixed point from 256 bits of 2/π (Payne–Hanek
//!   with integers), exact to 2⁻⁷⁰ of a quadrant.
//! - **Kernels** on `[-π/4, π/4]`, with `z = r²`: `sin r = r + r z S(z)`,
//!   `cos r = 1 - z/2 + z² C(z)`, `tan r = r + r z T(z)`, `S` and `C` of
//!   degree 2 and `T` of degree 6 in `z`, fitted for least maximum relative
//!   error (`scripts/fit_trig_f32.py` makes the coefficients: relative
//!   errors 3.8·10⁻⁹, 1.2·10⁻¹⁰ and 1.3·10⁻⁹, far below an `f32` ulp).
//!   In odd quadrants `tan x = -1 / tan r`.
//! - **Accuracy**, against the exact value (the tests measure it on a
//!   sample of every binade): `sin` and `cos` within 0.81 ulp below 200,
//!   `tan` within 1.6 (its odd quadrants divide); under 2 ulp beyond; the
//!   correctly rounded result for 98 % of arguments (`tan`: 92 %), where
//!   libm's are nearly always correctly rounded. Below 2⁻¹² in magnitude
//!   `sin x = tan x = x` and `cos x = 1`, as libm gives them.

use core::f32::consts::FRAC_PI_4;

/// `sin r` on `[-π/4, π/4]`: `r + r z (S1 + z (S2 + z S3))`.
const S1: f32 = f32::from_bits(0xbe2a_aaa3);
const S2: f32 = f32::from_bits(0x3c08_839e);
const S3: f32 = f32::from_bits(0xb94c_a1f2);
/// `cos r` on `[-π/4, π/4]`: `1 - z/2 + z² (C1 + z (C2 + z C3))`.
const C1: f32 = f32::from_bits(0x3d2a_aaa5);
const C2: f32 = f32::from_bits(0xbab6_061a);
const C3: f32 = f32::from_bits(0x37cc_f5cd);
/// `tan r` on `[-π/4, π/4]`: `r + r z (T1 + z (T2 + … + z T7))`.
const T: [f32; 7] = [
    f32::from_bits(0x3eaa_aab0),
    f32::from_bits(0x3e08_86c7),
    f32::from_bits(0x3d5d_6ded),
    f32::from_bits(0x3cae_5807),
    f32::from_bits(0x3c31_8876),
    f32::from_bits(0x38bb_ecb4),
    f32::from_bits(0x3b8f_6689),
];

/// π/2 = `PIO2_1 + PIO2_2 + PIO2_3 + PIO2_4` (the first three with 17
/// significant bits, the last rounded).
const PIO2_1: f32 = f32::from_bits(0x3fc9_0f80);
const PIO2_2: f32 = f32::from_bits(0x3735_4400);
const PIO2_3: f32 = f32::from_bits(0x2e85_a300);
const PIO2_4: f32 = f32::from_bits(0x248d_3132);
/// `2/π` rounded.
const FRAC_2_PI: f32 = f32::from_bits(0x3f22_f983);
/// Beyond this magnitude the reduction is by integers (`n` would exceed
/// 128, where `n · PIO2_1` is no longer exact).
const MEDIUM: f32 = 200.0;
/// Below this magnitude (2⁻¹²), `sin x` and `tan x` round to `x`, `cos x` to 1.
const TINY: f32 = f32::from_bits(0x3980_0000);

/// The first 256 bits of `2/π`, most significant first.
const TWO_OVER_PI: [u32; 8] = [
    0xa2f9_836e,
    0x4e44_1529,
    0xfc27_57d1,
    0xf534_ddc0,
    0xdb62_9599,
    0x3c43_9041,
    0xfe51_63ab,
    0xdebb_c561,
];
/// `π · 2⁻⁶³` split in two: turns a quadrant fraction with 62 fractional
/// bits into radians.
const PI_2_63_HI: f32 = f32::from_bits(0x20c9_0fdb);
const PI_2_63_LO: f32 = f32::from_bits(0x943b_bd2e);

/// A reduced argument `r + tail`, `|r| ≤ π/4` and `|tail|` below half an
/// ulp of `r`.
#[derive(Clone, Copy)]
struct Reduced {
    r: f32,
    tail: f32,
}

/// `sin(r + tail)`, as `sin r + tail cos r`.
#[inline(always)]
fn sin_kernel(a: Reduced) -> f32 {
    let Reduced { r, tail } = a;
    let z = r * r;
    r + ((r * z) * (S1 + z * (S2 + z * S3)) + tail * (1.0 - 0.5 * z))
}

/// `cos(r + tail)`, as `cos r - tail sin r`.
#[inline(always)]
fn cos_kernel(a: Reduced) -> f32 {
    let Reduced { r, tail } = a;
    let z = r * r;
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    // `(1 - w) - hz` is what rounding `w` lost (1 - w is exact here).
    w + ((((1.0 - w) - hz) + (z * z) * (C1 + z * (C2 + z * C3))) - tail * r)
}

/// `tan(r + tail)`, as `tan r + tail (1 + tan² r)`.
#[inline(always)]
fn tan_kernel(a: Reduced) -> f32 {
    let Reduced { r, tail } = a;
    let z = r * r;
    let mut p = 0.0f32;
    for &t in T.iter().rev() {
        p = t + z * p;
    }
    let t = r + (r * z) * p;
    r + ((r * z) * p + tail * (1.0 + t * t))
}

/// `a + b` exactly, as `(sum, error)` (Knuth's two-sum).
#[inline(always)]
fn two_sum(a: f32, b: f32) -> (f32, f32) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

/// `a · b` exactly, as `(product, error)` (Dekker's product with
/// Veltkamp's split; no overflow for the magnitudes used here).
#[inline(always)]
fn two_product(a: f32, b: f32) -> (f32, f32) {
    const SPLIT: f32 = 4097.0;
    let split = |x: f32| {
        let c = SPLIT * x;
        let hi = c - (c - x);
        (hi, x - hi)
    };
    let p = a * b;
    let ((ah, al), (bh, bl)) = (split(a), split(b));
    let e = ((ah * bh - p) + ah * bl + al * bh) + al * bl;
    (p, e)
}

/// `x = n π/2 + r`, `|r| ≤ π/4` (a little more through rounding): the
/// quadrant `n mod 4` and `r`. `x` finite.
#[inline(always)]
fn reduce(x: f32) -> (u32, Reduced) {
    let ax = super::abs(x);
    if ax <= FRAC_PI_4 {
        return (0, Reduced { r: x, tail: 0.0 });
    }
    if ax >= MEDIUM {
        return reduce_large(x);
    }
    // The nearest integer of |x| 2/π, below 128 here: the products with
    // the 17-bit parts of π/2 are exact, and so is `|x| - n PIO2_1`.
    let n = (ax * FRAC_2_PI + 0.5) as u32;
    let nf = n as f32;
    let (a, e1) = two_sum(ax - nf * PIO2_1, -(nf * PIO2_2));
    let (b, e2) = two_sum(a, -(nf * PIO2_3));
    let rest = (e1 + e2) - nf * PIO2_4;
    let r = b + rest;
    let tail = (b - r) + rest;
    signed(x, n & 3, Reduced { r, tail })
}

/// The reduction of `|x|` turned into that of `x`.
#[inline(always)]
fn signed(x: f32, quadrant: u32, a: Reduced) -> (u32, Reduced) {
    if x < 0.0 {
        (
            (4 - quadrant) & 3,
            Reduced {
                r: -a.r,
                tail: -a.tail,
            },
        )
    } else {
        (quadrant, a)
    }
}

/// [`reduce`] for finite `|x| ≥ MEDIUM`: `x · 2/π` in fixed point.
#[cold]
#[inline(never)]
fn reduce_large(x: f32) -> (u32, Reduced) {
    let bits = x.to_bits();
    // x = m 2^k with m an integer of 24 bits.
    let m = u128::from((bits & 0x007f_ffff) | 0x0080_0000);
    let k = ((bits >> 23) & 0xff) as i32 - 150;
    // The bits of 2/π from position s (1 first) on: those before it make
    // multiples of 4 quadrants, which do not matter.
    let s = (k - 1).max(1);
    let window = two_over_pi_window(s);
    let product = m * window;
    // `product` holds x · 2/π with `shift` fractional bits.
    let shift = (s + 95 - k) as u32;
    let mut quadrant = ((product >> shift) & 3) as u32;
    let mask = (1u128 << shift) - 1;
    let mut fraction = (product & mask) as i128;
    if fraction >= 1i128 << (shift - 1) {
        quadrant = (quadrant + 1) & 3;
        fraction -= 1i128 << shift;
    }
    // The fraction of a quadrant with 62 fractional bits, in [-1/2, 1/2].
    let f = (fraction >> (shift - 62)) as i64;
    let hi = f as f32;
    let lo = (f - hi as i64) as f32;
    // (hi + lo)(C_HI + C_LO), the leading product exact.
    let (p, e) = two_product(hi, PI_2_63_HI);
    let rest = e + (hi * PI_2_63_LO + lo * PI_2_63_HI);
    let r = p + rest;
    let tail = (p - r) + rest;
    signed(x, quadrant, Reduced { r, tail })
}

/// 96 bits of 2/π from bit `s` (1 the first after the point), `1 ≤ s ≤ 128`.
fn two_over_pi_window(s: i32) -> u128 {
    let o = (s - 1) as usize;
    let (word, bit) = (o / 32, o % 32);
    let w = |k: usize| u128::from(TWO_OVER_PI.get(word + k).copied().unwrap_or(0));
    let chunk = (w(0) << 96) | (w(1) << 64) | (w(2) << 32) | w(3);
    let chunk = if bit == 0 {
        chunk
    } else {
        (chunk << bit) | (w(4) >> (32 - bit))
    };
    chunk >> 32
}

/// `(sin x, cos x)` (radians), `f32` arithmetic only.
#[must_use]
pub fn sin_cos(x: f32) -> (f32, f32) {
    if !x.is_finite() {
        return (f32::NAN, f32::NAN);
    }
    if super::abs(x) < TINY {
        return (x, 1.0);
    }
    let (q, a) = reduce(x);
    let (s, c) = (sin_kernel(a), cos_kernel(a));
    match q {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// `sin x` (radians), `f32` arithmetic only.
#[must_use]
pub fn sin(x: f32) -> f32 {
    if !x.is_finite() {
        return f32::NAN;
    }
    if super::abs(x) < TINY {
        return x;
    }
    let (q, a) = reduce(x);
    match q {
        0 => sin_kernel(a),
        1 => cos_kernel(a),
        2 => -sin_kernel(a),
        _ => -cos_kernel(a),
    }
}

/// `cos x` (radians), `f32` arithmetic only.
#[must_use]
pub fn cos(x: f32) -> f32 {
    if !x.is_finite() {
        return f32::NAN;
    }
    if super::abs(x) < TINY {
        return 1.0;
    }
    let (q, a) = reduce(x);
    match q {
        0 => cos_kernel(a),
        1 => -sin_kernel(a),
        2 => -cos_kernel(a),
        _ => sin_kernel(a),
    }
}

/// `tan x` (radians), `f32` arithmetic only.
#[must_use]
pub fn tan(x: f32) -> f32 {
    if !x.is_finite() {
        return f32::NAN;
    }
    if super::abs(x) < TINY {
        return x;
    }
    let (q, a) = reduce(x);
    let t = tan_kernel(a);
    if q & 1 == 0 { t } else { -1.0 / t }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in ulps between `got` and the exact `want`, in units of
    /// `got`'s binade.
    fn ulps(got: f32, want: f64) -> f64 {
        if got as f64 == want {
            return 0.0;
        }
        let ulp = f64::from(f32::from_bits(got.abs().to_bits() + 1)) - f64::from(got.abs());
        ((f64::from(got) - want) / ulp).abs()
    }

    /// Every `stride`-th `f32` of `[lo, hi)` and its negative.
    fn floats(lo: f32, hi: f32, stride: u32) -> impl Iterator<Item = f32> {
        (lo.to_bits()..hi.to_bits())
            .step_by(stride as usize)
            .map(f32::from_bits)
            .flat_map(|x| [x, -x])
    }

    /// Worst error (ulp) of each function, and how many results are not
    /// the correctly rounded ones, over `xs`.
    fn worst(xs: impl Iterator<Item = f32>) -> ([f64; 3], [u64; 3], u64) {
        let (mut w, mut off, mut n) = ([0.0f64; 3], [0u64; 3], 0u64);
        for x in xs {
            let xd = f64::from(x);
            let (s, c) = sin_cos(x);
            assert_eq!(
                (s.to_bits(), c.to_bits()),
                (sin(x).to_bits(), cos(x).to_bits())
            );
            let t = tan(x);
            for (k, (got, want)) in [(s, xd.sin()), (c, xd.cos()), (t, xd.tan())]
                .into_iter()
                .enumerate()
            {
                let e = ulps(got, want);
                w[k] = w[k].max(e);
                off[k] += u64::from(got != want as f32);
            }
            n += 1;
        }
        (w, off, n)
    }

    #[test]
    fn sin_cos_within_an_ulp_and_tan_two_below_two_hundred() {
        // 1 float in 61 of every binade from 2^-12 to 200 (about 3·10⁶).
        let (w, off, n) = worst(floats(TINY, MEDIUM, 61));
        let [sin, cos, tan] = w;
        assert!(sin < 1.0 && cos < 1.0 && tan < 2.0, "worst ulps {w:?}");
        // Mostly the correctly rounded value (when written: 97.9 %, 98.1 %
        // and 92.4 % of the sample).
        eprintln!("worst ulps {w:?}; not correctly rounded: {off:?} of {n}");
        let [s, c, t] = off;
        assert!(s * 40 < n && c * 40 < n && t * 10 < n, "{off:?} of {n}");
    }

    #[test]
    fn within_two_ulps_beyond() {
        let (w, _, _) = worst(floats(MEDIUM, f32::MAX, 4099));
        eprintln!("worst ulps {w:?}");
        assert!(w.iter().all(|&e| e < 2.0), "worst ulps {w:?}");
        // The hardest f32 for the reduction (closest to a multiple of π/2)
        // and a few very large ones.
        for x in [
            f32::from_bits(0x5922_aa80),
            f32::from_bits(0x6a1f_1c6e),
            1.0e30,
            -3.0e38,
            16_777_216.0,
        ] {
            let (w, _, _) = worst([x].into_iter());
            assert!(w.iter().all(|&e| e < 2.0), "{x}: {w:?}");
        }
    }

    #[test]
    fn special_values() {
        for f in [sin, cos, tan] {
            assert!(f(f32::NAN).is_nan() && f(f32::INFINITY).is_nan());
            assert!(f(f32::NEG_INFINITY).is_nan());
        }
        assert_eq!(sin(-0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(tan(-0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(cos(-0.0), 1.0);
        assert_eq!(sin_cos(1e-30), (1e-30, 1.0));
        let sub = f32::from_bits(1);
        assert_eq!(sin(sub), sub);
    }

    #[test]
    fn the_window_is_the_bits_of_two_over_pi() {
        // (s, its first 32 bits, its last 32), from 2/π to 150 digits.
        for (s, first, last) in [
            (1, 0xa2f9_836e, 0xfc27_57d1),
            (5, 0x2f98_36e4, 0xc275_7d1f),
            (33, 0x4e44_1529, 0xf534_ddc0),
            (103, 0x4d37_7036, 0x10e4_107f),
            (128, 0x6db1_4acc, 0xff28_b1d5),
        ] {
            let w = two_over_pi_window(s);
            assert_eq!(((w >> 64) as u32, w as u32), (first, last), "s = {s}");
        }
    }
}
