"""Rigorous enclosures of sin, cos, exp, log and log1p at many points at once, without trusting libm.

libm's transcendental functions are not correctly rounded, so their doubles cannot bound a proof. Here each
function is reduced to a small argument (the reduction in outward-rounded interval arithmetic, with pi/2 and
ln 2 as two-double intervals) and evaluated by a truncated series at the reduced argument's midpoint in plain
floating point; the enclosure adds, with every term rounded up:

- Horner's rounding error, bounded by 64 u sum_k |c_k| |x|^k (Higham, Accuracy and Stability, eq. (5.3),
  with one more u for each coefficient's own rounding);
- the series' remainder;
- the function's slope on the reduced interval times its radius (which holds the reduction error).

sin, cos: x = k pi/2 + r, |r| <= pi/4, degree 19 / 18; exp: x = k ln 2 + r, degree 20, times 2^k (exact);
log: y = m 2^e (frexp, exact), m in [1/sqrt 2, sqrt 2), log m = 2 atanh((m - 1)/(m + 1)) to s^23; log1p: its
series for |x| < 2^-10, log of the enclosure of 1 + x otherwise. Arguments up to |x| <= 2^40 (sin, cos).
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

__all__ = ["sin_at", "cos_at", "exp_at", "log_at", "log1p_at"]


def _bounds(q: Fraction) -> tuple[float, float]:
    f = float(q)
    lo = f if Fraction(f) <= q else math.nextafter(f, -math.inf)
    hi = f if Fraction(f) >= q else math.nextafter(f, math.inf)
    return lo, hi


# pi/2 and ln 2 to 60 digits (exact rationals of their decimal expansions, which bracket the constants)
_PIO2 = (_bounds(Fraction("1.570796326794896619231321691639751442098584699687552910487472"))[0],
         _bounds(Fraction("1.570796326794896619231321691639751442098584699687552910487473"))[1])
_LN2 = (_bounds(Fraction("0.693147180559945309417232121458176568075500134360255254120680"))[0],
        _bounds(Fraction("0.693147180559945309417232121458176568075500134360255254120681"))[1])


def _down(x):
    return np.nextafter(x, -np.inf)


def _up(x):
    return np.nextafter(x, np.inf)


# interval helpers on (lo, hi) pairs of arrays, outward rounded
def _add(a, b):
    return _down(a[0] + b[0]), _up(a[1] + b[1])


def _sub(a, b):
    return _down(a[0] - b[1]), _up(a[1] - b[0])


def _mul(a, b):
    p = (a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1])
    return _down(np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))), _up(
        np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3])))


_U = 2.0**-53  # unit roundoff
# Higham's bound for Horner's rule in floating point, |fl(p(x)) - p(x)| <= gamma_2d sum_k |c_k| |x|^k, gamma_n =
# n u / (1 - n u); with the coefficients' own rounding (one more u each) and d <= 21 steps, 64 u bounds it.
_HORNER = 64 * _U


def _coeffs(values) -> np.ndarray:
    return np.array([float(v) for v in values])


_SIN = _coeffs(Fraction((-1) ** k, math.factorial(2 * k + 1)) for k in range(10))  # r (c_0 + c_1 r^2 + ...)
_COS = _coeffs(Fraction((-1) ** k, math.factorial(2 * k)) for k in range(10))
_EXP = _coeffs(Fraction(1, math.factorial(k)) for k in range(21))
_ATANH = _coeffs(Fraction(2, 2 * k + 1) for k in range(12))  # 2 (s + s^3/3 + ...) = s (c_0 + c_1 s^2 + ...)
_LOG1P = _coeffs(Fraction((-1) ** k, k + 1) for k in range(9))  # x (c_0 + c_1 x + ...)
_SQRT2 = math.sqrt(2.0)


def _horner(x, c):
    acc = np.full_like(x, c[-1])
    for ck in c[-2::-1]:
        acc = acc * x + ck
    return acc


def _reduce(x, const):
    """(k, midpoint, radius) with x = k const + r, k = round(x / const), r in [mid - rad, mid + rad]."""
    k = np.round(x / const[0])
    kc = _mul((k, k), const)
    r = _sub((x, x), kc)
    mid = 0.5 * (r[0] + r[1])
    rad = _up(np.maximum(r[1] - mid, mid - r[0]))
    return k, mid, rad


def _sin_cos_reduced(mid, rad):
    """Enclosures of sin r and cos r for r in [mid - rad, mid + rad], |r| <= pi/4 + 1e-6: the series at the
    midpoint, Horner's error (sum |c_k| |r|^k = sinh |r| <= 1.2 |r| for sin, cosh |r| < 1.4 for cos), the
    remainder (|r|^21/21! for sin, |r|^20/20! < 1e-20 for cos) and the slope (|sin'|, |cos'| <= 1) times the
    radius: relative accuracy for sin of small arguments, absolute ~1e-14 for cos."""
    r2 = mid * mid
    sv = mid * _horner(r2, _SIN)
    cv = _horner(r2, _COS)
    am = np.abs(mid)
    slope = _up(rad * (1 + 4 * _U))
    err_s = _up(_HORNER * 1.2 * am + am**21 / 5.1e19 + slope)
    err_c = _up(_HORNER * 1.4 + 1e-20 + slope)
    return (_down(sv - err_s), _up(sv + err_s)), (_down(cv - err_c), _up(cv + err_c))


def _quadrant(x):
    x = np.asarray(x, dtype=float)
    k, mid, rad = _reduce(x, _PIO2)
    s, c = _sin_cos_reduced(mid, rad)
    q = np.mod(k, 4).astype(int)
    return q, s, c


def sin_at(x) -> tuple[np.ndarray, np.ndarray]:
    q, s, c = _quadrant(x)
    lo = np.choose(q, [s[0], c[0], -s[1], -c[1]])
    hi = np.choose(q, [s[1], c[1], -s[0], -c[0]])
    return np.maximum(lo, -1.0), np.minimum(hi, 1.0)


def cos_at(x) -> tuple[np.ndarray, np.ndarray]:
    q, s, c = _quadrant(x)
    lo = np.choose(q, [c[0], -s[1], -c[1], s[0]])
    hi = np.choose(q, [c[1], -s[0], -c[0], s[1]])
    return np.maximum(lo, -1.0), np.minimum(hi, 1.0)


def exp_at(x) -> tuple[np.ndarray, np.ndarray]:
    """exp x = 2^k e^r: the series at r's midpoint (sum |c_k| |r|^k <= e^0.35 < 1.5), the remainder
    (e^0.35 |r|^21 / 21! < 1e-28) and the slope e^|r| < 1.5 times the radius; 2^k by ldexp (exact)."""
    x = np.asarray(x, dtype=float)
    with np.errstate(all="ignore"):
        big = x > 709.0
        tiny = x < -745.0
        xc = np.clip(x, -745.0, 709.0)
        k, mid, rad = _reduce(xc, _LN2)
        ev = _horner(mid, _EXP)
        err = _up(_HORNER * 1.5 + 1e-28 + _up(1.5 * rad))
        ki = k.astype(int)
        lo = _down(np.ldexp(np.maximum(_down(ev - err), 0.0), ki))
        hi = _up(np.ldexp(_up(ev + err), ki))
    lo = np.where(tiny, 0.0, np.where(big, np.finfo(float).max, lo))
    hi = np.where(tiny, 5e-324, np.where(big, np.inf, hi))
    return np.maximum(lo, 0.0), hi


def log_at(y) -> tuple[np.ndarray, np.ndarray]:
    """log y = e ln 2 + 2 atanh s (y > 0; y <= 0: -inf). s = (m - 1)/(m + 1) is computed with two roundings
    (m - 1 is exact by Sterbenz), |s_fl - s| <= 2.1 u |s|; 2 atanh has slope 2/(1 - s^2) < 2.1 there; the series
    to s^23 has Horner error <= 64 u x 0.35 and remainder <= 2 |s|^25 / (25 (1 - s^2)) < 1e-20."""
    y = np.asarray(y, dtype=float)
    pos = y > 0
    yy = np.where(pos & np.isfinite(y), y, 1.0)
    m, e = np.frexp(yy)
    low = m < 1 / _SQRT2
    m = np.where(low, 2 * m, m)
    e = np.where(low, e - 1, e).astype(float)
    sv = (m - 1.0) / (m + 1.0)
    lv = sv * _horner(sv * sv, _ATANH)
    err = _up(_HORNER * 0.35 + 1e-20 + 2.1 * 2.1 * _U * np.abs(sv) * (1 + 4 * _U))
    out = _add(_mul((e, e), _LN2), (_down(lv - err), _up(lv + err)))
    lo = np.where(pos, np.where(np.isfinite(y), out[0], np.finfo(float).max), -np.inf)
    hi = np.where(pos, np.where(np.isfinite(y), out[1], np.inf), -np.inf)
    return lo, hi


def log1p_at(x) -> tuple[np.ndarray, np.ndarray]:
    """log(1 + x) for doubles x > -1: the series for |x| < 2^-10 (Horner error <= 64 u |x| 1.01, remainder
    <= |x|^10 / (10 (1 - |x|))), log of the enclosure of 1 + x otherwise."""
    x = np.asarray(x, dtype=float)
    small = np.abs(x) < 2.0**-10
    xs = np.where(small, x, 0.0)
    ax = np.abs(xs)
    sv = xs * _horner(xs, _LOG1P)
    err = _up(_HORNER * 1.01 * ax + ax**10 / (10 * (1 - ax)) * (1 + 1e-12))
    one_lo, one_hi = _down(1.0 + x), _up(1.0 + x)
    lo_l, _ = log_at(np.where(small, 1.0, one_lo))
    _, hi_h = log_at(np.where(small, 1.0, one_hi))
    return np.where(small, _down(sv - err), lo_l), np.where(small, _up(sv + err), hi_h)
