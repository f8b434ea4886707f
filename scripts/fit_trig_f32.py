#!/usr/bin/env python3
"""Fits the polynomial kernels of core/src/math/trig.rs.

On r in [0, pi/4], z = r^2, each kernel is a fixed part plus a polynomial
whose coefficients minimise the maximum *relative* error of the whole
function: sin r = r + r z S(z), cos r = 1 - z/2 + z^2 C(z),
tan r = r + r z T(z). Least squares on Chebyshev nodes at 50 digits
(mpmath), re-weighted towards the worst nodes (a Lawson iteration, which
converges to the minimax fit); coefficients then rounded to f32. Prints
each fit's maximum relative error and its coefficients as f32 bit patterns,
as trig.rs writes them. Takes a few minutes.

    python3 scripts/fit_trig_f32.py
"""
import mpmath as mp
import numpy as np

mp.mp.dps = 50
HI = mp.pi / 4
NODES = 400
ITERATIONS = 40


def fit(target, terms):
    """target(r) -> (value to fit, basis functions, reference for the relative error)."""
    pts = [HI / 2 + HI / 2 * mp.cos(mp.pi * (k + 0.5) / NODES) for k in range(NODES)]
    pts = [p for p in pts if p > mp.mpf("1e-6")]
    w = [mp.mpf(1)] * len(pts)
    for _ in range(ITERATIONS):
        a = mp.matrix(len(pts), terms)
        b = mp.matrix(len(pts), 1)
        for i, r in enumerate(pts):
            t, basis, ref = target(r, terms)
            for k in range(terms):
                a[i, k] = basis[k] * w[i] / ref
            b[i] = t * w[i] / ref
        c = mp.lu_solve(a.T * a, a.T * b)
        errs = []
        for r in pts:
            t, basis, ref = target(r, terms)
            errs.append((t - sum(c[k] * basis[k] for k in range(terms))) / ref)
        worst = max(abs(e) for e in errs)
        w = [wi * mp.sqrt(abs(e) / worst) + mp.mpf("1e-30") for wi, e in zip(w, errs)]
    return [c[k] for k in range(terms)], worst


def sin_target(r, terms):
    z = r * r
    return mp.sin(r) - r, [r * z * z**k for k in range(terms)], mp.sin(r)


def cos_target(r, terms):
    z = r * r
    return mp.cos(r) - 1 + z / 2, [z * z * z**k for k in range(terms)], mp.cos(r)


def tan_target(r, terms):
    z = r * r
    return mp.tan(r) - r, [r * z * z**k for k in range(terms)], mp.tan(r)


for name, target, terms in [("S", sin_target, 3), ("C", cos_target, 3), ("T", tan_target, 7)]:
    coefficients, worst = fit(target, terms)
    as_f32 = [np.float32(float(x)) for x in coefficients]
    print(f"{name}: {terms} coefficients, max relative error {float(worst):.3g}")
    for k, x in enumerate(as_f32):
        print(f"  {name}{k + 1} = f32::from_bits(0x{int(x.view(np.uint32)):08x})  // {float(x):.9e}")
