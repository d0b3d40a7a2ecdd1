"""Exact certificate that a CasADi SX expression is identically zero: its tape replayed in a prime field.

Model. The residual r(x) is a rational function of *formal variables*: the inputs and one variable per
distinct transcendental *atom*. sin/cos of one argument share the circle parameter u (sin = 2u/(1+u^2),
cos = (1-u^2)/(1+u^2): sin^2 + cos^2 = 1 exactly; tan = sin/cos); exp, log, log1p, atan get one each
(expm1, sinh, cosh, tanh are built from the E of exp). Atoms are keyed by their argument's value at the
point, so nodes computing the same rational function share one (d/dt sin(w t) = w cos(w t), J J^T = I).
Piecewise operations (lt, le, eq, ne, fabs, sign, fmin, fmax) are *free choices*: a bit per distinct site
(op and argument values; fabs/sign of a and -a share one), and every leaf of the decision tree must give
zero; if_else_zero(c, x) = c x. sqrt, atan2, hypot, non-integer powers: ``zero=None``.

Soundness. ``zero=True``: every leaf is the zero rational function. Real values specialise the formal
variables and a real point takes one leaf, so r = 0 wherever the evaluation has no division by zero in a
value that reaches the output (if_else_zero drops its unused branch) and no sign(0). Constants are the
doubles *as stored*: CasADi folds constants in double precision (fl(0.2*0.2) != 0.2^2, M^-1 from numpy),
which can make an identity of the reals nonzero here. ``zero=False`` is *not* by itself a real
counterexample: the model forgets sin 2a = 2 sin a cos a, exp(a+b) = exp a exp b, and enumerates branch
combinations no real point takes (``if_else(x > 0, x, -x) - fabs(x)`` is not certified).

Bound. :class:`_Bounds` writes each value as an unreduced N/Dn of integer polynomials and bounds deg N,
deg Dn and log2 of their coefficient L1 norms. A trial evaluates all leaves at a random point modulo a
random prime p, uniform among the > 2^511 primes of [2^520, 2^521) (Rosser-Schoenfeld; 128 Miller-Rabin
rounds); a fixed p could divide every coefficient of a nonzero N (x 2^521 - x is 0 mod 2^521 - 1). A wrong
``zero=True`` needs in every trial a bad point among its <= 3 (resampled on division by zero): p composite
(<= 2^8 4^-128), p | a coefficient of height 2^H (<= H/520 such primes), N(point) = 0 (<= D/p, Schwartz-
Zippel), or two of the <= K atom/choice keys colliding (<= K^2 (Da/p + Ha/520 2^-511)). ``error_bound`` =
leaves * (3 sum)^trials (the leaves factor is a conservative union bound); probability over the seed, with
shake_256 as a random oracle.
"""

from __future__ import annotations

import hashlib
import math
from fractions import Fraction
from functools import lru_cache

import casadi as ca

from ..util.errors import NotExact, UnsupportedOp
from .tape import run, tape_of

__all__ = ["certify_zero", "NotExact"]

METHOD = "exact: GF(p) evaluation (Schwartz-Zippel)"
PRIME_BITS = 521
MR_ROUNDS = 128
ATTEMPTS = 3  # points per trial before giving up on division by zero
_SMALL_PRIMES = [q for q in range(3, 1000, 2) if all(q % r for r in range(3, int(q**0.5) + 1, 2))]
_OPS = {"const", "add", "sub", "mul", "div", "neg", "twice", "sq", "inv", "assign", "pow", "constpow",
        "sin", "cos", "tan", "exp", "expm1", "sinh", "cosh", "tanh", "log", "log1p", "atan",
        "lt", "le", "eq", "ne", "fabs", "sign", "fmin", "fmax", "not_", "and_", "or_", "if_else_zero"}


class _DivZero(Exception):
    """Division by zero mod p at this point: resample."""


class _TooManyChoices(Exception):
    pass


def _oracle(*label) -> int:
    """A 1024-bit integer derived from ``label`` (the random oracle of the bound)."""
    return int.from_bytes(hashlib.shake_256(repr(label).encode()).digest(128), "big")


def _miller_rabin(n: int, a: int) -> bool:
    d, s = n - 1, 0
    while d % 2 == 0:
        d, s = d // 2, s + 1
    y = pow(a, d, n)
    if y in (1, n - 1):
        return True
    for _ in range(s - 1):
        y = y * y % n
        if y == n - 1:
            return True
    return False


@lru_cache(maxsize=64)
def _prime(*label) -> int:
    """The first (probable) prime among uniform odd candidates in [2^520, 2^521): a uniform prime."""
    j = 0
    while True:
        j += 1
        n = (1 << (PRIME_BITS - 1)) | (_oracle(label, "prime", j) % (1 << (PRIME_BITS - 1))) | 1
        if all(n % q for q in _SMALL_PRIMES) and all(
                _miller_rabin(n, 2 + _oracle(label, "mr", j, i) % (n - 3)) for i in range(MR_ROUNDS)):
            return n


def _log2(v) -> float:
    return math.log2(abs(v)) if v else 0.0


_B0 = (0, 0, 0.0, 0.0, None, True)  # a 0/1 value (a choice)


class _Bounds:
    """One pass of bounds: values (deg N, deg Dn, log2|N|_1, log2|Dn|_1, the constant or None, is 0/1)."""

    def __init__(self, constants=None):
        self.constants = constants
        self.arg = (0, 0, 0.0, 0.0)  # componentwise max over atom/choice arguments
        self.sites = 0  # atom/choice instructions
        self.long_constants: set = set()  # doubles with a long binary expansion (likely rounded)

    def _site(self, out, *args):
        """An atom or choice site with result bounds ``out``: its arguments enter the collision term."""
        self.sites += 1
        self.arg = tuple(max(m, *(a[i] for a in args)) for i, m in enumerate(self.arg))
        return out

    def const(self, x):
        if not math.isfinite(x):
            raise NotExact(f"constant {x} has no exact replay")
        q = _exact(x, self.constants)
        if q.denominator > 2**32:
            self.long_constants.add(x)
        return (0, 0, _log2(q.numerator), _log2(q.denominator), x, x in (0.0, 1.0))

    def add(self, a, b):
        return (max(a[0] + b[1], b[0] + a[1]), a[1] + b[1], max(a[2] + b[3], b[2] + a[3]) + 1, a[3] + b[3],
                None, False)

    sub = add

    def mul(self, a, b):
        return (a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3], None, False)

    def inv(self, a): return (a[1], a[0], a[3], a[2], None, False)
    def div(self, a, b): return self.mul(a, self.inv(b))
    def sq(self, a): return self.mul(a, a)
    def neg(self, a): return a[:4] + (None, False)
    def twice(self, a): return (a[0], a[1], a[2] + 1, a[3], None, False)
    def assign(self, a): return a

    def constpow(self, a, b):
        if b[4] is None or not float(b[4]).is_integer():
            raise NotExact("operation pow with a non-integer or non-constant exponent has no exact replay")
        k = int(b[4])
        n, d, hn, hd = a[:4] if k >= 0 else (a[1], a[0], a[3], a[2])
        return (abs(k) * n, abs(k) * d, abs(k) * hn, abs(k) * hd, None, False)

    pow = constpow

    def _atom(self, a, n, d, h=1.0):
        """An atom: a fixed rational function of its new variable (e.g. sin = 2u/(1+u^2): (1, 2), L1 2, 2)."""
        return self._site((n, d, h, h, None, False), a)

    def sin(self, a): return self._atom(a, 1, 2)
    def tan(self, a): return self._atom(a, 1, 2)  # 2u/(1-u^2)
    def cos(self, a): return self._atom(a, 2, 2)
    def exp(self, a): return self._atom(a, 1, 0, 0.0)
    log = log1p = atan = exp
    def expm1(self, a): return self._atom(a, 1, 0)
    def sinh(self, a): return self._atom(a, 2, 1)  # (E^2 - 1)/(2E)
    cosh = sinh
    def tanh(self, a): return self._atom(a, 2, 2)

    def lt(self, a, b): return self._site(_B0, a, b)
    le = eq = ne = lt
    def sign(self, a): return self._site(_B0[:5] + (False,), a)
    def fabs(self, a): return self._site(a[:4] + (None, False), a)

    def fmin(self, a, b):
        return self._site(tuple(max(u, v) for u, v in zip(a[:4], b[:4])) + (None, a[5] and b[5]), a, b)

    fmax = fmin

    def _bool(self, name, *args):
        if not all(a[5] for a in args):
            raise NotExact(f"operation {name} of a non-boolean operand has no exact replay")
        return _B0

    def not_(self, a): return self._bool("not", a)
    def and_(self, a, b): return self._bool("and", a, b)
    def or_(self, a, b): return self._bool("or", a, b)

    def if_else_zero(self, c, x):
        self._bool("if_else_zero", c)
        return x[:4] + (None, x[5])


class _K(int):
    """A field element that came from a constant; ``.x`` is the double (for integer exponents)."""


class _Field:
    """GF(p) for :func:`tape.run`: atoms drawn from the oracle, choice bits read from ``prefix``."""

    def __init__(self, p: int, label: tuple, max_choices: int, constants=None):
        self.p, self.label, self.max_choices = p, label, max_choices
        self.constants = constants
        self.half = pow(2, -1, p)
        self.atoms: dict = {}  # (kind, argument) -> value, shared by the leaves of one point
        self.consts: dict = {}
        self.prefix, self.sites = (), {}

    def const(self, x):
        k = self.consts.get(x)
        if k is None:
            q = _exact(x, self.constants)
            k = self.consts[x] = _K(q.numerator * pow(q.denominator, -1, self.p) % self.p)
            k.x = x
        return k

    def _inv(self, b):
        if b == 0:
            raise _DivZero
        return pow(b, -1, self.p)

    # the inner loop: plain and small
    def add(self, a, b): return (a + b) % self.p
    def sub(self, a, b): return (a - b) % self.p
    def mul(self, a, b): return a * b % self.p
    def div(self, a, b): return a * self._inv(b) % self.p
    def inv(self, a): return self._inv(a)
    def neg(self, a): return -a % self.p
    def twice(self, a): return 2 * a % self.p
    def sq(self, a): return a * a % self.p
    def assign(self, a): return a

    def constpow(self, a, b):
        k = int(b.x)  # an integer constant: checked by _Bounds
        return pow(a, k, self.p) if k >= 0 else pow(self._inv(a), -k, self.p)

    pow = constpow

    def _atom(self, kind, a):
        v = self.atoms.get((kind, a))
        if v is None:
            v = self.atoms[(kind, a)] = _oracle(self.label, kind, a) % self.p
        return v

    def _circle(self, a):
        p, u = self.p, self._atom("sin/cos", a)
        d = self._inv(1 + u * u)
        return 2 * u * d % p, (1 - u * u) * d % p

    def sin(self, a): return self._circle(a)[0]
    def cos(self, a): return self._circle(a)[1]
    def exp(self, a): return self._atom("exp", a)
    def expm1(self, a): return (self._atom("exp", a) - 1) % self.p
    def log(self, a): return self._atom("log", a)
    def log1p(self, a): return self._atom("log1p", a)
    def atan(self, a): return self._atom("atan", a)

    def tan(self, a): return self.sin(a) * self._inv(self.cos(a)) % self.p
    def sinh(self, a): return self._exp_pm(a, -1)
    def cosh(self, a): return self._exp_pm(a, 1)
    def tanh(self, a): return self.sinh(a) * self._inv(self.cosh(a)) % self.p  # (E^2 - 1)/(E^2 + 1)

    def _exp_pm(self, a, sgn):
        e = self._atom("exp", a)
        return (e + sgn * self._inv(e)) * self.half % self.p

    def _choose(self, key) -> int:
        """The bit of a choice site: the leaf's prefix, then 0 (sites numbered by first appearance)."""
        bit = self.sites.get(key)
        if bit is None:
            i = len(self.sites)
            if i >= self.max_choices:
                raise _TooManyChoices
            bit = self.sites[key] = self.prefix[i] if i < len(self.prefix) else 0
        return bit

    # equal arguments mod p are the same function (but for a collision, counted in the bound): no choice
    def lt(self, a, b): return 0 if a == b else self._choose(("lt", a, b))
    def le(self, a, b): return 1 if a == b else self._choose(("le", a, b))
    def eq(self, a, b): return 1 if a == b else self._choose(("eq", a, b))
    def ne(self, a, b): return 0 if a == b else self._choose(("ne", a, b))
    def fmin(self, a, b): return a if a == b or not self._choose(("fmin", a, b)) else b
    def fmax(self, a, b): return a if a == b or not self._choose(("fmax", a, b)) else b

    def _sign(self, a):
        """+-1 for a != 0: one bit for a and -a (|a| = |-a|)."""
        c = min(a, self.p - a)
        s = 1 - 2 * self._choose(("sign", c))
        return s if a == c else -s

    def fabs(self, a): return a and self._sign(a) * a % self.p
    def sign(self, a): return a and self._sign(a) % self.p
    def not_(self, a): return 1 - a
    def and_(self, a, b): return a * b
    def or_(self, a, b): return a | b
    def if_else_zero(self, c, x): return x if c else 0

    def leaves(self, tape, x):
        """The outputs of every leaf of the decision tree (depth first) and the number of sites seen."""
        stack = [()]
        while stack:
            self.prefix, self.sites = stack.pop(), {}
            out = run(tape, [x], self)[0]
            k, n = len(self.sites), len(self.prefix)
            stack.extend(self.prefix + (0,) * (j - n) + (1,) for j in range(n, k))
            yield [v % self.p for v in out], k


def _poly_terms(deg: int, height: float, log2_count: float = 0.0) -> list:
    """log2 of Pr[one of 2^log2_count nonzero integer polynomials (degree <= deg, log2 L1 <= height) vanishes
    mod p at the point]: Schwartz-Zippel, and p dividing the coefficients (p >= 2^520, > 2^511 primes)."""
    sz = _log2(deg) - (PRIME_BITS - 1) if deg else -math.inf
    div = math.log2(height / (PRIME_BITS - 1)) - 511 if height >= PRIME_BITS - 1 else -math.inf
    return [log2_count + sz, log2_count + div]


def _exact(x: float, constants) -> Fraction:
    """The exact value a double constant stands for: the folded ones from ``constants`` (constants.py)."""
    q = constants.lookup(x) if constants is not None else None
    return Fraction(x) if q is None else q


def _point(tape, n: int, label: tuple, max_choices: int, constants=None):
    """All leaves at one point: (indices of nonzero outputs, leaves, max sites, the field); or _DivZero."""
    p = _prime(*label)
    field = _Field(p, label, max_choices, constants)
    x = [_oracle(label, "x", i) % p for i in range(n)]
    nonzero, leaves, sites = set(), 0, 0
    for out, k in field.leaves(tape, x):
        nonzero |= {i for i, v in enumerate(out) if v}
        leaves, sites = leaves + 1, max(sites, k)
    return nonzero, leaves, sites, field


def _json_int(v: int):
    return v if v < 2**63 else str(v)


def certify_zero(f: ca.Function, trials: int = 2, seed: int = 0, max_choices: int = 10, constants=None) -> dict:
    """Certify that the SX Function ``f: x (n x 1) -> r (m x 1)`` is identically zero (see the module doc).

    Returns a JSON-serialisable dict: ``zero`` (True, False, or None with ``reason``), ``components``
    (the nonzero outputs), ``error_bound`` and ``log2_error_bound`` (for True), ``degree_bound``, ``atoms``,
    ``choices`` (sites), ``combinations`` (leaves), ``points`` (tape evaluations at the accepted points).
    ``zero=False`` says the residual is nonzero in the formal model, not that a real point violates it.
    """
    if f.n_in() != 1 or f.n_out() != 1 or f.size2_in(0) != 1 or not f.sparsity_in(0).is_dense():
        raise ValueError("certify_zero needs one dense column input and one output")
    if trials < 1:
        raise ValueError("certify_zero needs trials >= 1")
    res = {"method": METHOD, "prime_bits": PRIME_BITS, "trials": trials, "points": 0}
    try:
        tape = tape_of(f)
        bad = sorted(set(tape.ops) - _OPS)
        if bad:
            raise NotExact(f"operation {bad[0]} has no exact replay")
        bounds = _Bounds(constants)
        outs = run(tape, [[(1, 0, 0.0, 0.0, None, False)] * f.nnz_in(0)], bounds)[0]
    except (UnsupportedOp, NotExact) as exc:
        return {**res, "zero": None, "reason": str(exc)}
    deg, height = max((o[0] for o in outs), default=0), max((o[2] for o in outs), default=0.0)
    an, ad, ahn, ahd = bounds.arg
    res.update(degree_bound=_json_int(deg), log2_degree_bound=_log2(deg), atom_degree_bound=_json_int(an + ad))
    leaves = 1
    for trial in range(trials):
        for attempt in range(ATTEMPTS):
            try:
                nonzero, n_leaves, sites, field = _point(tape, f.nnz_in(0), (seed, trial, attempt), max_choices, constants)
                break
            except _DivZero:
                continue
            except _TooManyChoices:
                return {**res, "zero": None, "reason": f"more than max_choices={max_choices} choice sites"}
        else:
            return {**res, "zero": None, "reason": "division by zero at every sampled point"}
        res["points"] += n_leaves
        leaves = max(leaves, n_leaves)
        if trial == 0:
            kinds = [k[0] for k in field.atoms]
            res.update(atoms={k: kinds.count(k) for k in sorted(set(kinds))}, choices=sites)
        res["combinations"] = leaves
        if nonzero:
            res.update(zero=False, components=sorted(nonzero))
            if bounds.long_constants:
                res["note"] = (f"{len(bounds.long_constants)} constants are not short dyadic rationals: if they "
                               "are rounded reals, constant folding in double precision can break an identity")
            return res
    # a wrong zero=True needs a bad point in every trial (the terms are in the module doc)
    keys = bounds.sites * 2**max_choices + 1  # atom/choice keys in any tree of <= max_choices levels, and 0
    terms = _poly_terms(deg, height) + _poly_terms(an + ad, ahn + ahd + 1, 2 * _log2(keys)) + [8 - 2 * MR_ROUNDS]
    per_point = math.log2(sum(2.0 ** min(t, 0.0) for t in terms))  # the MR term keeps the sum > 0
    log2_err = min(0.0, math.log2(leaves) + trials * min(0.0, math.log2(ATTEMPTS) + per_point))
    res.update(zero=True, components=[], error_bound=2.0**log2_err, log2_error_bound=log2_err)
    return res
