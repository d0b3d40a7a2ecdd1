"""Rigorous ball arithmetic (python-flint's ``arb``) for the tape of a claim: enclosures over boxes, and
re-evaluation of points at any precision, with variables next to an open bound given in gap coordinates.

Every operation returns a ball that contains the exact result for every point of its argument balls. The
working precision is a context (:func:`precision`); next to a barrier it must follow the gap (the
denominators ``Nb_i^2 - z1_i^2 = Nb_i^2 g_i`` need ``-log2(g)`` more bits than the value itself).

Comparisons on balls return three-valued results (1, 0 or the ball [0, 1] when undecided), so
``if_else_zero`` on an undecided condition is the union of the branch and zero: still an enclosure.
"""

from __future__ import annotations

import contextlib
import math

import flint
from flint import arb

__all__ = ["ArbArithmetic", "precision", "prec_for_gap", "lower", "upper", "ball", "hull", "gap_to_value", "to_float"]

_UNIT = arb(0).union(arb(1))  # the undecided boolean


@contextlib.contextmanager
def precision(bits: int):
    """Working precision of arb (bits) inside the block."""
    old = flint.ctx.prec
    flint.ctx.prec = int(bits)
    try:
        yield
    finally:
        flint.ctx.prec = old


def prec_for_gap(g_min: float, base: int = 128) -> int:
    """Bits that keep ``base`` bits next to a barrier at gap ``g_min`` (1 - z^2/Nb^2): Lyapunov derivatives there
    hold terms ~1/g^2 that cancel to O(1), so twice ``-log2(g)`` bits go to the cancellation."""
    if not g_min or g_min >= 1:
        return base
    return int(base + 2 * max(0.0, -math.log2(g_min)) + 16)


def ball(x: float) -> arb:
    """The exact ball of a double (radius 0)."""
    return arb(float(x))


def hull(lo, hi) -> arb:
    """The ball containing the interval [lo, hi] (doubles or balls)."""
    a, b = arb(lo), arb(hi)
    return a.union(b)


def lower(x: arb) -> float:
    """A double <= every point of the ball (rounded outward)."""
    v = x.lower()
    f = float(v)
    return f if arb(f) <= v or f == -math.inf else math.nextafter(f, -math.inf)


def upper(x: arb) -> float:
    """A double >= every point of the ball (rounded outward)."""
    v = x.upper()
    f = float(v)
    return f if arb(f) >= v or f == math.inf else math.nextafter(f, math.inf)


def to_float(x: arb) -> float:
    return float(x.mid())


def gap_to_value(c: float, h: float, side: int, g) -> arb:
    """``c + side * h * sqrt(1 - g)``: the point of the bound side ``side`` at gap coordinate ``g = 1 - r^2``
    (``r = (x - c)/h``); ``g`` a double or a ball; the result is a ball at the working precision."""
    return arb(c) + side * arb(h) * (1 - arb(g)).sqrt()


def _contains_zero(x: arb) -> bool:
    return x.contains(0)


class ArbArithmetic:
    """The operations of a tape on arb balls. ``sq`` of a ball that contains 0 starts at 0 (x * x would
    not); division by a ball that contains 0 gives the whole line (arb's [nan +/- inf])."""

    def __init__(self, constants=None):
        self.constants = constants  # constants.ConstantMap: folded doubles read as exact values
        self._cache: dict = {}

    def const(self, x: float) -> arb:
        if self.constants is None:
            return arb(x)
        hit = self._cache.get(x)
        if hit is None or hit[1] != flint.ctx.prec:
            fr = self.constants.lookup(x)
            val = arb(x) if fr is None else arb(flint.fmpq(fr.numerator, fr.denominator))
            hit = (val, flint.ctx.prec)
            self._cache[x] = hit
        return hit[0]

    def add(self, a, b):
        return a + b

    def sub(self, a, b):
        return a - b

    def mul(self, a, b):
        if a is b:
            return self.sq(a)
        return a * b

    def div(self, a, b):
        return a / b

    def neg(self, a):
        return -a

    def twice(self, a):
        return 2 * a

    def inv(self, a):
        return 1 / a

    def sq(self, a):
        if _contains_zero(a) and not a.is_exact():
            m = a.abs_upper()
            return arb(0).union(arb(m) * arb(m))
        return a * a

    def sqrt(self, a):
        if a.lower() < 0 and a.upper() >= 0:
            return a.nonnegative_part().sqrt()
        return a.sqrt()

    def fabs(self, a):
        if _contains_zero(a) and not a.is_exact():
            return arb(0).union(arb(a.abs_upper()))
        return abs(a)

    def sin(self, a):
        return a.sin()

    def cos(self, a):
        return a.cos()

    def tan(self, a):
        return a.tan()

    def exp(self, a):
        return a.exp()

    def expm1(self, a):
        return a.expm1()

    def log(self, a):
        return a.log()

    def log1p(self, a):
        return a.log1p()

    def tanh(self, a):
        return a.tanh()

    def sinh(self, a):
        return a.sinh()

    def cosh(self, a):
        return a.cosh()

    def atan(self, a):
        return a.atan()

    def atan2(self, a, b):
        return arb.atan2(a, b)

    def hypot(self, a, b):
        return (self.sq(a) + self.sq(b)).sqrt()

    def pow(self, a, b):
        return a**b

    def constpow(self, a, b):
        if b.is_exact() and b.is_integer():
            n = int(b.mid().unique_fmpz() if hasattr(b.mid(), "unique_fmpz") else float(b.mid()))
            if n == 2:
                return self.sq(a)
            return a**n
        return a**b

    def fmin(self, a, b):
        return a.min(b)

    def fmax(self, a, b):
        return a.max(b)

    def sign(self, a):
        if a > 0:
            return arb(1)
        if a < 0:
            return arb(-1)
        if a.is_zero():
            return arb(0)
        return arb(-1).union(arb(1))

    def assign(self, a):
        return a

    # three-valued comparisons: arb(1), arb(0) or the undecided [0, 1]
    def lt(self, a, b):
        return arb(1) if a < b else (arb(0) if a >= b else _UNIT)

    def le(self, a, b):
        return arb(1) if a <= b else (arb(0) if a > b else _UNIT)

    def eq(self, a, b):
        if a.is_exact() and b.is_exact():
            return arb(1) if a == b else arb(0)
        return _UNIT if a.overlaps(b) else arb(0)

    def ne(self, a, b):
        e = self.eq(a, b)
        return 1 - e if e.is_exact() else _UNIT

    def not_(self, a):
        return 1 - a if a.is_exact() else _UNIT

    def and_(self, a, b):
        if a.is_exact() and b.is_exact():
            return arb(1) if (not a.is_zero() and not b.is_zero()) else arb(0)
        if (a.is_exact() and a.is_zero()) or (b.is_exact() and b.is_zero()):
            return arb(0)
        return _UNIT

    def or_(self, a, b):
        if a.is_exact() and b.is_exact():
            return arb(1) if (not a.is_zero() or not b.is_zero()) else arb(0)
        if (a.is_exact() and not a.is_zero()) or (b.is_exact() and not b.is_zero()):
            return arb(1)
        return _UNIT

    def if_else_zero(self, c, x):
        if c.is_exact():
            return arb(0) if c.is_zero() else x
        return arb(0).union(x)
