"""Interval arithmetic on many boxes at once: a CasADi tape replayed on numpy arrays of lower and upper bounds.

Why not arb balls (``verify/balls.py``): a sublevel-set certificate of the vessel evaluates the Lyapunov
derivative and its gradient on 10^4 - 10^6 boxes; replayed on arrays, one pass over the tape serves every box
of a batch (~1000x faster than one arb evaluation per box).

Rigour. Every operation returns an interval that contains the exact result for every point of its arguments:
- ``+ - * / sqrt`` are correctly rounded in IEEE double (round to nearest), so each bound moved one ulp
  outward (``nextafter``) encloses the exact value; negation, ``2x``, ``|x|``, min and max are exact;
- ``sin cos exp log log1p`` are *not* correctly rounded by libm: their values at the end points come from
  :mod:`certify.elementary` (argument reduction and series with remainder bounds, in the same outward
  arithmetic), ``tanh atan expm1`` from arb (flint, rounded outward), one call per distinct end point; between
  the end points sin and cos take their extremes at the critical points k pi + pi/2 (resp. k pi), included
  whenever the interval comes within 1e-9 of one (a superset, never a subset);
- a division by an interval that holds 0 is the whole line, an undecided comparison is {0, 1}.
Constants are the tape's doubles, read exactly: a certificate is of the function as built.
"""

from __future__ import annotations

import math

import numpy as np
from flint import arb

from ..verify.balls import lower as arb_lower
from ..verify.balls import upper as arb_upper
from ..verify.tape import Tape, run
from .elementary import cos_at, exp_at, log1p_at, log_at, sin_at

__all__ = ["Iv", "IntervalArithmetic", "evaluate", "point"]

_INF = np.inf
_CRITICAL_SLACK = 1e-9  # rad: a critical point of sin/cos this close to an interval counts as inside


class Iv:
    """Intervals [lo, hi] elementwise (numpy arrays of one shape)."""

    __slots__ = ("lo", "hi")

    def __init__(self, lo, hi):
        self.lo, self.hi = lo, hi

    def __repr__(self) -> str:
        return f"Iv({self.lo!r}, {self.hi!r})"


def point(x) -> Iv:
    x = np.asarray(x, dtype=float)
    return Iv(x, x)


def _down(x):
    return np.nextafter(x, -_INF)


def _up(x):
    return np.nextafter(x, _INF)


def _arb_bounds(fn, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward-rounded double bounds of fn(x) (fn an arb method name) at every x, one arb call per distinct x."""
    flat = np.asarray(x, dtype=float).ravel()
    uniq, inv = np.unique(flat, return_inverse=True)
    lo = np.empty(uniq.size)
    hi = np.empty(uniq.size)
    for k, u in enumerate(uniq):
        if not math.isfinite(u):
            lo[k], hi[k] = -_INF, _INF
            continue
        b = getattr(arb(float(u)), fn)()
        if not b.is_finite():
            lo[k], hi[k] = -_INF, _INF
        else:
            lo[k], hi[k] = arb_lower(b), arb_upper(b)
    return lo[inv].reshape(np.shape(x)), hi[inv].reshape(np.shape(x))


def _unique(fn, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """fn at every entry of x, evaluated once per distinct value: the end points of a branch and bound's boxes
    come from halving one root box, so an argument like w t takes few distinct values in a batch."""
    flat = np.asarray(x, dtype=float).ravel()
    if flat.size < 64:
        lo, hi = fn(flat)
    else:
        uniq, inv = np.unique(flat, return_inverse=True)
        if uniq.size > 0.5 * flat.size:
            lo, hi = fn(flat)
        else:
            ulo, uhi = fn(uniq)
            lo, hi = ulo[inv], uhi[inv]
    return lo.reshape(np.shape(x)), hi.reshape(np.shape(x))


def _monotone(fn: str, a: Iv, increasing: bool = True) -> Iv:
    lo_l, lo_h = _arb_bounds(fn, a.lo)
    hi_l, hi_h = _arb_bounds(fn, a.hi)
    return Iv(lo_l, hi_h) if increasing else Iv(hi_l, lo_h)


class IntervalArithmetic:
    """The operations of :func:`sblf_tools.verify.tape.run` on :class:`Iv` values."""

    def __init__(self, shape=(), constants: dict | None = None):
        self.shape = shape
        self.constants = constants or {}  # double -> (lo, hi): the exact rational the double stands for

    def const(self, x: float) -> Iv:
        hit = self.constants.get(float(x))
        if hit is not None:
            return Iv(np.full(self.shape, hit[0]), np.full(self.shape, hit[1]))
        v = np.full(self.shape, float(x))
        return Iv(v, v)

    # exact operations
    def neg(self, a):
        return Iv(-a.hi, -a.lo)

    def twice(self, a):
        return Iv(2.0 * a.lo, 2.0 * a.hi)

    def assign(self, a):
        return a

    def fabs(self, a):
        lo = np.where(a.lo >= 0, a.lo, np.where(a.hi <= 0, -a.hi, 0.0))
        return Iv(lo, np.maximum(np.abs(a.lo), np.abs(a.hi)))

    def fmin(self, a, b):
        return Iv(np.minimum(a.lo, b.lo), np.minimum(a.hi, b.hi))

    def fmax(self, a, b):
        return Iv(np.maximum(a.lo, b.lo), np.maximum(a.hi, b.hi))

    # correctly rounded operations, one ulp outward
    def add(self, a, b):
        return Iv(_down(a.lo + b.lo), _up(a.hi + b.hi))

    def sub(self, a, b):
        return Iv(_down(a.lo - b.hi), _up(a.hi - b.lo))

    def mul(self, a, b):
        with np.errstate(invalid="ignore"):
            p = np.stack([a.lo * b.lo, a.lo * b.hi, a.hi * b.lo, a.hi * b.hi])
        p = np.where(np.isnan(p), 0.0, p)  # 0 * inf: the factor 0 is exact
        return Iv(_down(p.min(axis=0)), _up(p.max(axis=0)))

    def sq(self, a):
        m = np.maximum(np.abs(a.lo), np.abs(a.hi))
        n = np.where((a.lo <= 0) & (a.hi >= 0), 0.0, np.minimum(np.abs(a.lo), np.abs(a.hi)))
        return Iv(np.maximum(_down(n * n), 0.0), _up(m * m))

    def inv(self, a):
        holds_zero = (a.lo <= 0) & (a.hi >= 0)
        with np.errstate(divide="ignore"):
            lo, hi = _down(1.0 / a.hi), _up(1.0 / a.lo)
        return Iv(np.where(holds_zero, -_INF, lo), np.where(holds_zero, _INF, hi))

    def div(self, a, b):
        return self.mul(a, self.inv(b))

    def sqrt(self, a):
        # the function is defined where its argument is >= 0; an enclosure that dips below 0 is overestimation
        return Iv(np.maximum(_down(np.sqrt(np.maximum(a.lo, 0.0))), 0.0), _up(np.sqrt(np.maximum(a.hi, 0.0))))

    def constpow(self, a, b):
        e = b.lo
        if not (np.all(e == b.hi) and np.all(e == np.round(e)) and np.all(e == e.flat[0])):
            raise ArithmeticError("constpow with a non-integer or varying exponent")
        n = int(e.flat[0])
        if n == 0:
            return self.const(1.0)
        if n < 0:
            return self.inv(self.constpow(a, Iv(-b.lo, -b.hi)))
        out = None
        base = a
        while n:
            if n & 1:
                out = base if out is None else self.mul(out, base)
            n >>= 1
            if n:
                base = self.sq(base)
        return out

    pow = constpow

    # transcendental functions: end points from arb
    def exp(self, a):
        return Iv(_unique(exp_at, a.lo)[0], _unique(exp_at, a.hi)[1])

    def expm1(self, a):
        return _monotone("expm1", a)

    def log(self, a):
        return Iv(_unique(log_at, np.maximum(a.lo, 0.0))[0], _unique(log_at, a.hi)[1])

    def log1p(self, a):
        lo = np.maximum(a.lo, -1.0)
        return Iv(np.where(lo <= -1.0, -np.inf, _unique(log1p_at, np.maximum(lo, -1.0 + 2**-53))[0]),
                  _unique(log1p_at, a.hi)[1])

    def tanh(self, a):
        return _monotone("tanh", a)

    def atan(self, a):
        return _monotone("atan", a)

    def _periodic(self, fn: str, a: Iv, top: float, bottom: float) -> Iv:
        """sin (top = pi/2, bottom = -pi/2) or cos (top = 0, bottom = pi) over [lo, hi] mod 2 pi."""
        at = sin_at if fn == "sin" else cos_at
        l_lo, l_hi = _unique(at, a.lo)
        h_lo, h_hi = _unique(at, a.hi)
        lo, hi = np.minimum(l_lo, h_lo), np.maximum(l_hi, h_hi)
        wide = (a.hi - a.lo) >= 2 * math.pi
        has_top = wide | _has_extreme(a.lo, a.hi, top)
        has_bottom = wide | _has_extreme(a.lo, a.hi, bottom)
        return Iv(np.where(has_bottom | ~np.isfinite(a.lo + a.hi), -1.0, lo),
                  np.where(has_top | ~np.isfinite(a.lo + a.hi), 1.0, hi))

    def sin(self, a):
        return self._periodic("sin", a, math.pi / 2, -math.pi / 2)

    def cos(self, a):
        return self._periodic("cos", a, 0.0, math.pi)

    # comparisons and branches: {0}, {1} or {0, 1}
    def lt(self, a, b):
        return Iv(np.where(a.hi < b.lo, 1.0, 0.0), np.where(a.lo >= b.hi, 0.0, 1.0))

    def le(self, a, b):
        return Iv(np.where(a.hi <= b.lo, 1.0, 0.0), np.where(a.lo > b.hi, 0.0, 1.0))

    def eq(self, a, b):
        sure = (a.lo == a.hi) & (b.lo == b.hi) & (a.lo == b.lo)
        never = (a.hi < b.lo) | (b.hi < a.lo)
        return Iv(np.where(sure, 1.0, 0.0), np.where(never, 0.0, 1.0))

    def ne(self, a, b):
        e = self.eq(a, b)
        return Iv(1.0 - e.hi, 1.0 - e.lo)

    def not_(self, a):
        zero = (a.lo == 0) & (a.hi == 0)
        nonzero = (a.lo > 0) | (a.hi < 0)
        return Iv(np.where(zero, 1.0, 0.0), np.where(nonzero, 0.0, 1.0))

    def and_(self, a, b):
        return Iv(np.minimum(a.lo, b.lo), np.minimum(a.hi, b.hi))

    def or_(self, a, b):
        return Iv(np.maximum(a.lo, b.lo), np.maximum(a.hi, b.hi))

    def sign(self, a):
        return Iv(np.where(a.lo > 0, 1.0, np.where(a.lo == 0, 0.0, -1.0)),
                  np.where(a.hi < 0, -1.0, np.where(a.hi == 0, 0.0, 1.0)))

    def if_else_zero(self, c, x):
        true = (c.lo > 0) | (c.hi < 0)  # c certainly nonzero
        false = (c.lo == 0) & (c.hi == 0)
        return Iv(np.where(false, 0.0, np.where(true, x.lo, np.minimum(x.lo, 0.0))),
                  np.where(false, 0.0, np.where(true, x.hi, np.maximum(x.hi, 0.0))))


def _has_extreme(lo, hi, offset: float) -> np.ndarray:
    """[lo, hi] holds offset + 2 k pi (within the slack)."""
    k = np.ceil((lo - _CRITICAL_SLACK - offset) / (2 * math.pi))
    return offset + k * 2 * math.pi <= hi + _CRITICAL_SLACK


def evaluate(tape: Tape, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Enclosures of every output entry of a one-input tape on N boxes: ``lo``, ``hi`` of shape (n_in, N);
    returns (out_lo, out_hi) of shape (n_out, N) (all outputs stacked, column-major nonzeros). ``tape`` may be
    a ``certify.normal.ExactTape``, whose constants are enclosures of exact rationals."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    ar = IntervalArithmetic(shape=lo.shape[1:], constants=getattr(tape, "constants", None))
    inputs = [[Iv(lo[i], hi[i]) for i in range(lo.shape[0])]]
    outs = run(getattr(tape, "tape", tape), inputs, ar)
    flat = [v for out in outs for v in out]
    return np.stack([v.lo for v in flat]), np.stack([v.hi for v in flat])
