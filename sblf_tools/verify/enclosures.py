"""Exact enclosures of ``sup r`` on a box where the residual touches zero (the equality set of a claim).

The natural and mean-value enclosures of ``r = lhs - rhs`` over a box that touches the equality set (``z1_j = 0``
in ``z1^T z1 >= z1_i^2``, ``x = 0`` in Lemma 3.1) end a few ulps above 0: balls carry radii, and a residual
that *is* 0 there comes out as ``[-eps, eps]``. Exactness needs two things.

- Monotonicity: where a partial derivative of r has a certified sign on the box, ``sup r`` is attained on one
  face; the variable is replaced by that end point and the others are tested again on the face. A sign that
  the derivative's own enclosure cannot show (``r' = -2 rho^3`` on ``[0, w]``) is shown by a chain of higher
  derivatives (called *taylor* in the records): ``D^k r <= 0`` on ``[lo, hi]`` holds when ``D^k r(lo) <= 0``
  and ``D^k r`` decreases, i.e. ``D^(k+1) r <= 0`` on the box, and so on up to :data:`ORDER`.
- Exact end points: the derivatives are Taylor coefficients of the claim's *own* tape replayed in truncated
  series arithmetic (not CasADi's derivative graph, whose folded constants, e.g. ``1/fl(0.2) -> 5.0``, are a
  different function by one rounding), exact rational (``fmpq_series``) while every input and constant is
  rational and every function is at a point where its value is (``log 1 = 0``, ``log1p 0 = 0``, ``0 x = 0``);
  balls (``arb_series``) from the first operation that is not.

Every derivative argument needs r smooth on the box: a comparison whose outcome the box leaves undecided (a
possible jump), ``|x|`` at 0, ``fmin`` of overlapping arguments end the series evaluation (:class:`NotSmooth`),
and the enclosure is not used.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

from flint import arb, arb_series, fmpq, fmpq_series

from .balls import ArbArithmetic, gap_to_value, hull, upper
from .comparisons import FlaggedComparisons, comparison_flags, jump_variables, pieces
from .tape import run

__all__ = ["ORDER", "NotSmooth", "SeriesArithmetic", "ExactEnclosure", "FlaggedComparisons", "exact_double",
           "jump_variables", "comparison_flags", "pieces", "upper_of", "as_ball", "midpoint", "coordinate_ball",
           "generic_point", "end_points"]

ORDER = 4  # highest derivative of the monotonicity chain: r ~ -rho^4/2 at Lemma 3.1's equality point

_UNIT = arb(0).union(arb(1))
_STRENGTH = ("mean-value", "monotone", "taylor")  # the enclosure a box is counted under: the last one it needed
_BALLS = ArbArithmetic()
_FAILURES = (ArithmeticError, ValueError)  # singular series (division by a ball around 0), NotSmooth


class NotSmooth(ArithmeticError):
    """The residual may not be differentiable on the box (an undecided comparison, |x| at 0)."""


def exact_double(x: float) -> fmpq:
    n, d = float(x).as_integer_ratio()
    return fmpq(n, d)


def _square_root(q: fmpq):
    """sqrt(q) as an fmpq when q is the square of a rational, else None."""
    if q < 0:
        return None
    (a, ra), (b, rb) = q.p.sqrtrem(), q.q.sqrtrem()
    return fmpq(a, b) if ra == 0 and rb == 0 else None


# -- box coordinates: a segment (kind, lo, hi, weight, c, h) of a domain variable (proof._segments) and a box's
# range [lo, hi] in it (x, or the gap coordinate g = 1 - ((x - c)/h)^2 for the layers "layer-"/"layer+") -----------

def midpoint(seg, lo, hi) -> float:
    if seg[0] == "log" or seg[0].startswith("layer"):
        return math.exp(0.5 * (math.log(lo) + math.log(hi)))  # geometric, without underflow at 1e-300
    return 0.5 * (lo + hi)


def coordinate_ball(seg, lo, hi, point: bool = False) -> arb:
    """The ball of x over the box's range (its midpoint, ``point``)."""
    kind, _, _, _, c, h = seg
    if kind.startswith("layer"):
        side = -1 if kind == "layer-" else 1
        g = arb(midpoint(seg, lo, hi)) if point else hull(lo, hi)
        return gap_to_value(c, h, side, g)
    return arb(midpoint(seg, lo, hi)) if point else hull(lo, hi)


def generic_point(seg) -> float:
    """A point of the segment off its centre and ends (where a piecewise-constant variable jumps: z2 = 0)."""
    return seg[1] + 0.3819660112501051 * (seg[2] - seg[1])


def end_points(seg, lo, hi):
    """(lower, upper) end of the box's x-range: exact (fmpq) for doubles, balls in gap coordinates."""
    kind, _, _, _, c, h = seg
    if kind.startswith("layer"):
        side = -1 if kind == "layer-" else 1
        outer, inner = gap_to_value(c, h, side, lo), gap_to_value(c, h, side, hi)  # g = lo is nearest the bound
        return (outer, inner) if side < 0 else (inner, outer)
    return exact_double(lo), exact_double(hi)


class SeriesArithmetic:
    """Truncated Taylor series in one variable t (``n`` coefficients) for :func:`tape.run`.

    Values are ``fmpq_series`` while exact and ``arb_series`` after; ``n = 1`` is a point (or ball)
    evaluation that stays exact where it can. Coefficient k of an output encloses ``D^k r / k!`` at every point
    of the input balls.
    """

    def __init__(self, n: int, constants=None):
        self.n = n
        self.constants = constants
        self.flags: tuple = ()  # per comparison in tape order: its outcome is forced (see ExactEnclosure)
        self.forced: tuple = ()  # the forced outcomes (0/1), in order
        self._i = self._f = 0
        self._consts: dict = {}  # double -> fmpq (the constant map's exact reading)

    def start(self) -> None:
        self._i = self._f = 0

    # -- values -------------------------------------------------------------------------------
    def exact(self, q) -> fmpq_series:
        return fmpq_series([q], prec=self.n)

    def value(self, v, seed: bool = False):
        """A constant (or, ``seed``, the variable ``v + t``) from an fmpq or a ball."""
        coeffs = [v, 1] if seed and self.n > 1 else [v]
        return fmpq_series(coeffs, prec=self.n) if isinstance(v, fmpq) else arb_series(coeffs, prec=self.n)

    def const(self, x: float):
        q = self._consts.get(x)
        if q is None:
            fr = self.constants.lookup(x) if self.constants is not None else None
            fr = Fraction(x) if fr is None else fr
            q = self._consts[x] = fmpq(fr.numerator, fr.denominator)
        return self.exact(q)

    def _ball(self, s) -> arb_series:
        return s if isinstance(s, arb_series) else arb_series(s, prec=self.n)

    def _c0(self, s) -> arb:
        return arb(s[0]) if isinstance(s, fmpq_series) else s[0]

    def _with_c0(self, s: arb_series, c0: arb) -> arb_series:
        s[0] = c0  # the series' own constant term can be wider than the point function's (sq, log1p)
        return s

    def _smooth_only(self):
        if self.n > 1:
            raise NotSmooth("not differentiable on the box")

    @staticmethod
    def _both_exact(a, b) -> bool:
        return isinstance(a, fmpq_series) and isinstance(b, fmpq_series)

    # -- rational operations --------------------------------------------------------------------
    def add(self, a, b):
        return a + b if self._both_exact(a, b) else self._ball(a) + self._ball(b)

    def sub(self, a, b):
        return a - b if self._both_exact(a, b) else self._ball(a) - self._ball(b)

    def mul(self, a, b):
        if a is b:
            return self.sq(a)
        return a * b if self._both_exact(a, b) else self._ball(a) * self._ball(b)

    def div(self, a, b):
        if self._both_exact(a, b):
            return a * b.inv()  # ValueError at an exact 0: the residual is undefined there
        return self._ball(a) / self._ball(b)

    def inv(self, a):
        return a.inv() if isinstance(a, fmpq_series) else 1 / a

    def neg(self, a):
        return -a

    def twice(self, a):
        return 2 * a

    def assign(self, a):
        return a

    def sq(self, a):
        if isinstance(a, fmpq_series):
            return a * a
        return self._with_c0(a * a, _BALLS.sq(a[0]))

    def constpow(self, a, b):
        k = b[0] if isinstance(b, fmpq_series) and all(c == 0 for c in b.coeffs()[1:]) else None
        if k is not None and k.q == 1:
            p = abs(int(k.p))
            out = self.sq(a) if p == 2 else (a**p if p else self.exact(fmpq(1)))
            return out if k >= 0 else self.inv(out)
        return (self._ball(b) * self._ball(a).log()).exp()

    pow = constpow

    # -- functions: exact at the points where their value is rational ------------------------------
    def sqrt(self, a):
        if isinstance(a, fmpq_series):
            r = _square_root(a[0])
            if r is not None and r != 0:
                return self.exact(r) * (a * self.exact(1 / a[0])).sqrt()
            if r == 0 and self.n == 1:
                return a
        a = self._ball(a)
        if a[0].lower() < 0 <= a[0].upper():
            self._smooth_only()
            return self.value(_BALLS.sqrt(a[0]))
        return a.sqrt()

    def log(self, a):
        if isinstance(a, fmpq_series) and a[0] == 1:
            return a.log()
        return self._ball(a).log()

    def log1p(self, a):
        if isinstance(a, fmpq_series) and a[0] == 0:
            return (1 + a).log()
        a = self._ball(a)
        return self._with_c0((1 + a).log(), a[0].log1p())

    def expm1(self, a):
        if isinstance(a, fmpq_series) and a[0] == 0:
            return a.exp() - 1
        a = self._ball(a)
        return self._with_c0(a.exp() - 1, a[0].expm1())

    def _elementary(self, name: str, a):
        if isinstance(a, fmpq_series) and a[0] == 0:
            return getattr(a, name)()
        a = self._ball(a)
        if name in ("sinh", "cosh", "tanh"):  # arb_series has no hyperbolic functions
            e = a.exp()
            s, c = (e - 1 / e) / 2, (e + 1 / e) / 2
            out = s if name == "sinh" else c if name == "cosh" else s / c
            return self._with_c0(out, getattr(a[0], name)())
        return getattr(a, name)()

    def exp(self, a):
        return self._elementary("exp", a)

    def sin(self, a):
        return self._elementary("sin", a)

    def cos(self, a):
        return self._elementary("cos", a)

    def tan(self, a):
        return self._elementary("tan", a)

    def atan(self, a):
        return self._elementary("atan", a)

    def sinh(self, a):
        return self._elementary("sinh", a)

    def cosh(self, a):
        return self._elementary("cosh", a)

    def tanh(self, a):
        return self._elementary("tanh", a)

    def atan2(self, a, b):
        a0, b0 = self._c0(a), self._c0(b)
        a, b = self._ball(a), self._ball(b)
        if self.n == 1:
            return self.value(arb.atan2(a0, b0))
        if b0 > 0:  # away from the branch cut: the derivatives are those of atan(a/b), or of -atan(b/a)
            out = (a / b).atan()
        elif a0 > 0 or a0 < 0:
            out = -(b / a).atan()
        else:
            raise NotSmooth("atan2 on its branch cut")
        return self._with_c0(out, arb.atan2(a0, b0))

    def hypot(self, a, b):
        return self.sqrt(self.add(self.sq(a), self.sq(b)))

    # -- piecewise operations: smooth only where the box decides the piece ----------------------------
    def _order(self, a, b):
        """-1 (a < b), 1 (a > b), 0 (a == b exactly) or None (undecided). Equality at a point decides nothing
        about its neighbourhood: with derivatives (n > 1) it is undecided."""
        if self._both_exact(a, b):
            s = (a[0] > b[0]) - (a[0] < b[0])
        else:
            x, y = self._c0(a), self._c0(b)
            s = -1 if x < y else 1 if x > y else 0 if (x.is_exact() and y.is_exact() and x == y) else None
        return None if s == 0 and self.n > 1 else s

    def fabs(self, a):
        if self.n > 1 and isinstance(a, fmpq_series) and not a.coeffs():
            return a  # |0| = 0 on the whole box
        s = self._order(a, self.exact(fmpq(0)))
        if s is None:
            self._smooth_only()
            return self.value(_BALLS.fabs(self._c0(a)))
        return -a if s < 0 else a

    def _pick(self, a, b, want_min: bool):
        s = self._order(a, b)
        if s is None:
            self._smooth_only()
            x, y = self._c0(a), self._c0(b)
            return self.value(x.min(y) if want_min else x.max(y))
        return (a if s <= 0 else b) if want_min else (a if s >= 0 else b)

    def fmin(self, a, b):
        return self._pick(a, b, True)

    def fmax(self, a, b):
        return self._pick(a, b, False)

    def _truth(self, holds):
        if holds is None:
            self._smooth_only()
            return self.value(_UNIT)
        return self.exact(fmpq(int(holds)))

    def _compare(self, decide):
        """A comparison in tape order: its forced outcome if flagged, else ``decide()`` (None: undecided)."""
        i = self._i
        self._i += 1
        if i < len(self.flags) and self.flags[i]:
            f = self.forced[self._f]
            self._f += 1
            return self._truth(None if f is None else bool(f))
        return self._truth(decide())

    def lt(self, a, b):
        return self._compare(lambda: None if (s := self._order(a, b)) is None else s < 0)

    def le(self, a, b):
        return self._compare(lambda: None if (s := self._order(a, b)) is None else s <= 0)

    def eq(self, a, b):
        return self._compare(lambda: None if (s := self._order(a, b)) is None else s == 0)

    def ne(self, a, b):
        return self._compare(lambda: None if (s := self._order(a, b)) is None else s != 0)

    def sign(self, a):
        i = self._i
        self._i += 1
        if i < len(self.flags) and self.flags[i]:
            raise NotSmooth("the sign of a piecewise-constant variable")
        s = self._order(a, self.exact(fmpq(0)))
        return self._truth(None) if s is None else self.exact(fmpq(s))

    def _bool(self, a):
        """True/False for a decided condition, None for the undecided [0, 1]."""
        if isinstance(a, fmpq_series):
            return a[0] != 0
        c = a[0]
        return None if not c.is_exact() else not c.is_zero()

    def not_(self, a):
        v = self._bool(a)
        return self._truth(None if v is None else not v)

    def and_(self, a, b):
        x, y = self._bool(a), self._bool(b)
        return self._truth(False if False in (x, y) else (None if None in (x, y) else True))

    def or_(self, a, b):
        x, y = self._bool(a), self._bool(b)
        return self._truth(True if True in (x, y) else (None if None in (x, y) else False))

    def if_else_zero(self, c, x):
        v = self._bool(c)
        if v is None:
            self._smooth_only()
            return self.value(arb(0).union(self._c0(x)))
        return x if v else self.exact(fmpq(0))


def _has_sign(c, want: int) -> bool:
    """The value c (fmpq or ball) is certainly <= 0 (want -1) or >= 0 (want +1)."""
    if isinstance(c, fmpq):
        return c * want >= 0
    if not c.is_finite():
        return False
    return c.upper() <= 0 if want < 0 else c.lower() >= 0


def upper_of(v) -> float | None:
    """A double >= the value (fmpq or ball); None when the ball is not finite."""
    if isinstance(v, fmpq):
        f = float(v)
        return f if exact_double(f) >= v else math.nextafter(f, math.inf)
    return upper(v) if v.is_finite() else None


def as_ball(v) -> arb:
    return arb(v) if isinstance(v, fmpq) else v


class ExactEnclosure:
    """Enclosures of r on a box from the claim's tape in series arithmetic: the mean-value form and sup r by
    monotonicity (first-order signs, then the higher-derivative chain), with exact end points.

    A box is a list of coordinates: ``("free", ball, lo, hi)`` (the variable ranges over the ball, whose end
    points ``lo``, ``hi`` are fmpq when they are doubles, balls in gap coordinates) or ``("fixed", value)``.
    """

    MAX_PIECES = 8  # flagged comparisons enumerated: at most 3

    def __init__(self, tape, constants=None, order: int = ORDER, flags: tuple = ()):
        self.tape = tape
        self.order = order
        self.points = SeriesArithmetic(1, constants)
        self.slopes = SeriesArithmetic(2, constants)
        self.series = SeriesArithmetic(order + 1, constants)
        for ar in (self.points, self.slopes, self.series):
            ar.flags = tuple(flags)
        self.n_flagged = sum(f == 1 for f in flags)
        self.work = 0  # instructions replayed, weighted by the series length

    def _run(self, ar: SeriesArithmetic, box, seed=None, at=None):
        inputs = [ar.value(at if j == seed else c[1], seed=j == seed) for j, c in enumerate(box)]
        self.work += self.tape.n_instructions * ar.n
        ar.start()
        return run(self.tape, [inputs], ar)[0][0]

    def bound(self, box, mids: dict) -> tuple[float | None, str | None]:
        """The best upper bound of r on the box (None: no finite one) and the enclosure that gave it.

        Flagged comparisons (read a piecewise-constant variable taken at one point) are enumerated: every
        point of the box lies in one piece, where r is that piece's smooth function, so sup r <= the largest
        of the pieces' bounds."""
        if 2**self.n_flagged > self.MAX_PIECES:
            return None, None
        worst, how = -math.inf, None
        for forced in itertools.product((0, 1), repeat=self.n_flagged):
            for ar in (self.points, self.slopes, self.series):
                ar.forced = forced
            grad = self.gradient(box)
            best, piece_how = self.mean_value(box, mids, grad), "mean-value"
            if best is None or best > 0:
                ub, method = self.sup(box, grad)
                if ub is not None and (best is None or ub < best):
                    best, piece_how = ub, method
            if best is None:
                return None, None
            if best > worst:
                worst = best
            how = max(how or piece_how, piece_how, key=_STRENGTH.index)
        return worst, how

    def value(self, box):
        """r at the box (fixed coordinates exact, free ones as balls): an fmpq, a ball or None."""
        try:
            return self._run(self.points, box)[0]
        except _FAILURES:
            return None

    def _coefficients(self, ar, box, j, at) -> list | None:
        try:
            s = self._run(ar, box, seed=j, at=at)
        except _FAILURES:
            return None
        return [s[k] for k in range(ar.n)]

    def gradient(self, box) -> dict:
        """{free variable: enclosure of dr/dx_j on the box} (None where r is not smooth on it)."""
        out = {}
        for j, c in enumerate(box):
            if c[0] == "free":
                co = self._coefficients(self.slopes, box, j, c[1])
                out[j] = None if co is None else co[1]
        return out

    def mean_value(self, box, mids: dict, grad: dict) -> float | None:
        """sup of r(m) + sum_j dr/dx_j(B) (B_j - m_j), m the box's midpoint ``mids``."""
        if any(g is None for g in grad.values()):
            return None
        rm = self.value([("fixed", mids[j]) if j in mids else c for j, c in enumerate(box)])
        if rm is None:
            return None
        enc = as_ball(rm)
        for j, g in grad.items():
            enc = enc + as_ball(g) * (box[j][1] - as_ball(mids[j]))
        return upper_of(enc)

    def _chain(self, box_c, lo_c, hi_c, k: int, want: int) -> bool:
        """D^k r has the sign ``want`` on the box: its enclosure shows it, or it has that sign at an end
        point and D^k r moves away from it monotonically toward the box (D^(k+1) r of the matching sign)."""
        if _has_sign(box_c[k], want):
            return True
        if k >= self.order:
            return False
        return ((lo_c is not None and _has_sign(lo_c[k], want) and self._chain(box_c, lo_c, hi_c, k + 1, want))
                or (hi_c is not None and _has_sign(hi_c[k], want) and self._chain(box_c, lo_c, hi_c, k + 1, -want)))

    def direction(self, box, j, slope=None) -> tuple[int, bool]:
        """(+1: r increases in x_j on the box, -1: decreases, 0: not shown; whether the chain showed it).
        ``slope``: dr/dx_j on the box when already known."""
        _, ball, lo, hi = box[j]
        for want in (-1, 1):
            if slope is not None and _has_sign(slope, want):
                return want, False
        box_c = self._coefficients(self.series, box, j, ball)
        if box_c is None:
            return 0, False
        for want in (-1, 1):
            if _has_sign(box_c[1], want):
                return want, False
        lo_c, hi_c = self._coefficients(self.series, box, j, lo), self._coefficients(self.series, box, j, hi)
        for want in (-1, 1):
            if self._chain(box_c, lo_c, hi_c, 1, want):
                return want, True
        return 0, False

    def sup(self, box, grad: dict | None = None) -> tuple[float | None, str | None]:
        """An upper bound of r on the box by monotonicity (None: no finite one) and the enclosure that gave
        it ("monotone", "taylor" when the chain was needed; None when no variable could be fixed)."""
        box = list(box)
        method = None
        free = [j for j, c in enumerate(box) if c[0] == "free"]
        slopes = dict(grad or {})
        progress = True
        while progress and free:
            progress = False
            for j in list(free):
                s, chained = self.direction(box, j, slopes.get(j))
                if s:
                    box[j] = ("fixed", box[j][3] if s > 0 else box[j][2])
                    free.remove(j)
                    progress = True
                    method = "taylor" if chained or method == "taylor" else "monotone"
        if method is None:
            return None, None
        v = self.value(box)
        return (None if v is None else upper_of(v)), method
