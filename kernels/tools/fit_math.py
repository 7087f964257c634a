#!/usr/bin/env python3
"""Derives the polynomial coefficients in kernels/src/vector/math.rs.

Each fit is a Chebyshev interpolant (near-minimax) from mpmath.chebyfit, computed in
60-digit arithmetic, then rounded to f32. The script prints the f32 constants and the error
of evaluating the rounded polynomial with f32 FMA Horner steps on a dense grid, which is the
bound quoted in math.rs.

Run: python3 kernels/tools/fit_math.py   (needs only mpmath)
"""
import struct
import mpmath as mp

mp.mp.dps = 60


def f32(x):
    return struct.unpack("f", struct.pack("f", float(x)))[0]


def horner32(cs, x):
    # cs highest degree first; each step one f32 FMA (the double product of two f32 is exact).
    acc = f32(cs[0])
    for c in cs[1:]:
        acc = f32(acc * x + c)
    return acc


def fit(name, f, a, b, n, rel=True):
    c, e = mp.chebyfit(f, [a, b], n, error=True)
    cs = [f32(v) for v in c]
    worst = 0.0
    for i in range(2001):
        x = f32(a + (b - a) * i / 2000)
        exact = f(mp.mpf(x))
        err = abs(horner32(cs, x) - exact)
        if rel:
            err /= abs(exact)
        worst = max(worst, float(err))
    print(f"// {name}: degree {n - 1} on [{mp.nstr(a, 6)}, {mp.nstr(b, 6)}], fit error "
          f"{mp.nstr(e, 3)}, f32 Horner {'rel' if rel else 'abs'} error {worst:.3g}")
    print("[" + ", ".join(repr(v) for v in cs) + "]")
    return cs


def exp_p(r):
    # (e^r - 1 - r) / r^2, by its series near 0 where the closed form cancels.
    if abs(r) < mp.mpf(10) ** -12:
        return mp.mpf(1) / 2 + r / 6 + r * r / 24
    return (mp.exp(r) - 1 - r) / r**2


def tanh_p(s):
    # (tanh(x)/x - 1) / x^2 as a function of s = x^2.
    if s == 0:
        return -mp.mpf(1) / 3
    x = mp.sqrt(s)
    return (mp.tanh(x) / x - 1) / s


def erf_p(s):
    # erf(x)/x as a function of s = x^2.
    if s == 0:
        return 2 / mp.sqrt(mp.pi)
    x = mp.sqrt(s)
    return mp.erf(x) / x


def erfc_q(t):
    # e^{x^2} erfc(x) as a function of t = 1/(1 + x/2).
    x = 2 * (1 / t - 1)
    return mp.exp(x * x) * mp.erfc(x)


ln2 = mp.log(2)
fit("exp: (e^r-1-r)/r^2", exp_p, -ln2 / 2, ln2 / 2, 6)
fit("tanh: (tanh(x)/x-1)/x^2 in s=x^2", tanh_p, mp.mpf(0), mp.mpf("0.625") ** 2, 6)
fit("erf: erf(x)/x in s=x^2", erf_p, mp.mpf(0), mp.mpf(1), 7)
fit("erfc: e^{x^2} erfc(x) in t=1/(1+x/2), x in [1, 10.1]", erfc_q,
    1 / (1 + mp.mpf("10.1") / 2), 1 / mp.mpf("1.5"), 9)
