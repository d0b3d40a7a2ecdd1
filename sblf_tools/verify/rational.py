"""A claim's residual as an exact rational function: its CasADi tape replayed over Q[x, atoms].

Where :mod:`exact` only decides whether a residual is identically zero (at random points of a prime field),
the provers of :mod:`positivity` and :mod:`sos` need the residual itself: ``N / D`` with ``N``, ``D``
polynomials with rational coefficients (python-flint ``fmpq_mpoly``, reduced by their gcd after every
operation) in the domain variables and one *atom variable* per distinct transcendental:

- sin/cos of one argument share a circle variable ``u`` (sin = 2u/(1+u^2), cos = (1-u^2)/(1+u^2), so
  sin^2 + cos^2 = 1 exactly); atoms are keyed by their argument's reduced form, so J(eta) J(eta)^T = I;
- exp(a) is a variable ``E > 0``, log(a) a free variable ``L``;
- sqrt(a) is a variable ``s >= 0`` with the equality ``s^2 = a`` (kept for the provers, never substituted).

Treating atoms as independent variables forgets relations (sin 2a = 2 sin a cos a), which only enlarges the
set the provers must cover: a proof over the larger set is a proof over the claim's domain.

Piecewise operations (lt, le, eq, ne, fabs, fmin, fmax) are *choices*: one per distinct site, each branch
with its condition (``g > 0``, ``g >= 0`` or ``g = 0``) added to the facts of that branch; a proof must cover
every branch (:func:`branches`). ``if_else_zero(c, x)`` with a decided ``c`` is ``x`` or 0. Constants are
read as the exact values CasADi folded them from (:mod:`constants`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from fractions import Fraction

import casadi as ca
import flint

from ..util.errors import NotExact, UnsupportedOp
from .tape import Tape, tape_of

__all__ = ["Atom", "Branch", "RationalFunction", "branches", "residual_tape"]

MAX_ATOMS = 24  # atom variables per claim (the context is built once, with this many spare generators)
MAX_SITES = 8  # distinct choice sites: 2^8 branches at most


@dataclass(frozen=True)
class Atom:
    """An atom variable: ``kind`` in circle / exp / log / sqrt; ``relation`` is the polynomial that is 0
    (sqrt: s^2 den(a) - num(a)) or None; ``positive``: the variable is > 0 (exp) or >= 0 (sqrt)."""

    name: str
    kind: str
    key: tuple
    relation: object = None
    nonneg: bool = False


@dataclass
class Branch:
    """One leaf of the choice tree: the outputs as (num, den) pairs and the conditions taken.

    ``conditions``: (polynomial, relation) with relation '>' / '>=' / '==' meaning ``poly rel 0``."""

    outputs: list
    conditions: list = field(default_factory=list)
    choices: tuple = ()


class _Choice(Exception):
    """Raised when a run needs a choice beyond its prefix (never: the tape evaluates every site)."""


class RationalFunction:
    """Arithmetic on (num, den) pairs of fmpq_mpoly in one context, with atoms and recorded choices."""

    def __init__(self, names: list[str], constants=None, choices: tuple = ()):
        self.n_vars = len(names)
        self.names = list(names) + [f"_a{k}" for k in range(MAX_ATOMS)]
        self.ctx = flint.fmpq_mpoly_ctx.get(tuple(self.names), "degrevlex")
        self.gens = self.ctx.gens()
        self.zero, self.one = self.ctx.from_dict({}), self.ctx.from_dict({(0,) * len(self.names): 1})
        self.constants = constants
        self.atoms: list[Atom] = []
        self._atom_of: dict = {}
        self.choices, self.sites, self.conditions = choices, [], []
        self._site_of: dict = {}
        self._factors: list = []
        self._factor_ids: dict = {}

    # -- values ---------------------------------------------------------------------------------------
    # A value is (numerator, denominator) with the denominator kept *factored*: a sorted tuple of (factor
    # id, multiplicity) over irreducible monic polynomials (self._factor). Sums take the lcm of the factored
    # denominators and cancel by trial division per factor: no multivariate gcd, which dominated the cost.
    def variable(self, j: int):
        return (self.gens[j], ())

    def _factor_id(self, f) -> int:
        key = tuple(sorted(f.to_dict().items()))
        if key not in self._factor_ids:
            self._factor_ids[key] = len(self._factors)
            self._factors.append(f)
        return self._factor_ids[key]

    def den_poly(self, den: tuple):
        out = self.one
        for k, m in den:
            out = out * self._factors[k] ** m
        return out

    def expand(self, a):
        """(numerator, denominator polynomial)."""
        return (a[0], self.den_poly(a[1]))

    def _cancel(self, n, den: dict, only: set | None = None):
        if n.is_zero():
            return (self.zero, ())
        for k in sorted(den if only is None else only):
            f = self._factors[k]
            while den[k] > 0:
                q, r = divmod(n, f)
                if not r.is_zero():
                    break
                n, den[k] = q, den[k] - 1
        return (n, tuple(sorted((k, m) for k, m in den.items() if m > 0)))

    def const(self, x: float):
        if x != x or x in (float("inf"), float("-inf")):
            raise NotExact(f"constant {x} has no exact value")
        q = self.constants.lookup(x) if self.constants is not None else None
        q = Fraction(x) if q is None else q
        return (self.one * flint.fmpq(q.numerator, q.denominator), ())

    def _lift(self, a, lcm: dict):
        n = a[0]
        have = dict(a[1])
        for k, m in lcm.items():
            if m > have.get(k, 0):
                n = n * self._factors[k] ** (m - have.get(k, 0))
        return n

    def add(self, a, b):
        if a[1] == b[1]:
            return self._cancel(a[0] + b[0], dict(a[1])) if a[1] else (a[0] + b[0], ())
        da, db = dict(a[1]), dict(b[1])
        lcm = dict(da)
        for k, m in db.items():
            lcm[k] = max(lcm.get(k, 0), m)
        # Only a factor of equal multiplicity in both can cancel: with f^m1 | den(a), m1 > m2, the lifted sum is
        # n_a L_a + f^(m1-m2) (...), and the irreducible f divides neither n_a (a is reduced) nor L_a (the other
        # factors). Skipping the other trial divisions leaves the value and its reduced form unchanged.
        return self._cancel(self._lift(a, lcm) + self._lift(b, lcm), lcm,
                            only={k for k in lcm if da.get(k, 0) == db.get(k, 0)})

    def sub(self, a, b): return self.add(a, self.neg(b))
    def neg(self, a): return (-a[0], a[1])

    def mul(self, a, b):
        if not a[1] and not b[1]:
            return (a[0] * b[0], ())
        den = dict(a[1])
        for k, m in b[1]:
            den[k] = den.get(k, 0) + m
        return self._cancel(a[0] * b[0], den)

    def twice(self, a): return (a[0] * 2, a[1])
    def sq(self, a): return self.mul(a, a)
    def assign(self, a): return a

    def inv(self, a):
        if a[0].is_zero():
            raise NotExact("division by an identically zero expression")
        c, factors = a[0].factor()
        den = {}
        for f, m in factors:
            lc = f.leading_coefficient()
            if lc != 1:
                f, c = f * (1 / lc), c * lc**m
            k = self._factor_id(f)
            den[k] = den.get(k, 0) + m
        return (self.den_poly(a[1]) * (1 / c), tuple(sorted(den.items())))

    def div(self, a, b): return self.mul(a, self.inv(b))

    def constpow(self, a, b):
        e = self._integer(b, "pow")
        out = (self.one, ())
        base = a if e >= 0 else self.inv(a)
        for _ in range(abs(e)):
            out = self.mul(out, base)
        return out

    pow = constpow

    def _integer(self, b, what: str) -> int:
        if not b[0].is_constant() or b[1]:
            raise UnsupportedOp(f"{what} with a non-constant exponent has no rational form")
        q = b[0].leading_coefficient() if not b[0].is_zero() else flint.fmpq(0)
        if q.q != 1 or abs(int(q.p)) > 64:
            raise UnsupportedOp(f"{what} with exponent {q} has no rational form")
        return int(q.p)

    # -- atoms ----------------------------------------------------------------------------------------
    @staticmethod
    def _key(a) -> tuple:
        return (tuple(sorted(a[0].to_dict().items())), a[1])

    def _atom(self, kind: str, a, relation=None, nonneg=False):
        key = (kind, self._key(a))
        if key in self._atom_of:
            return self._atom_of[key]
        if len(self.atoms) >= MAX_ATOMS:
            raise UnsupportedOp(f"more than {MAX_ATOMS} distinct transcendental atoms")
        j = self.n_vars + len(self.atoms)
        g = self.gens[j]
        rel = relation(g) if relation else None
        self.atoms.append(Atom(self.names[j], kind, key, rel, nonneg))
        self._atom_of[key] = g
        return g

    def _circle(self, a):
        if a[0].is_zero():
            return (self.zero, ()), (self.one, ())
        neg = ("circle", self._key(self.neg(a)))
        u = -self._atom_of[neg] if neg in self._atom_of else self._atom("circle", a)
        den = ((self._factor_id(self.one + u * u), 1),)
        return (2 * u, den), (self.one - u * u, den)

    def sin(self, a): return self._circle(a)[0]
    def cos(self, a): return self._circle(a)[1]
    def tan(self, a): return self.div(*self._circle(a))

    def exp(self, a):
        return (self.one, ()) if a[0].is_zero() else (self._atom("exp", a, nonneg=True), ())

    def log(self, a):
        if not a[1] and a[0].is_one():
            return (self.zero, ())
        return (self._atom("log", a), ())

    def log1p(self, a):
        return self.log(self.add(a, (self.one, ())))

    def expm1(self, a):
        return self.sub(self.exp(a), (self.one, ()))

    def _exp_pm(self, a, sgn: int):
        """(E + sgn/E)/2 of E = exp(a): cosh (sgn = 1), sinh (sgn = -1)."""
        E = self.exp(a)
        return self.mul(self.add(E, self.mul((self.one * sgn, ()), self.inv(E))), (self.one * flint.fmpq(1, 2), ()))

    def sinh(self, a): return self._exp_pm(a, -1)
    def cosh(self, a): return self._exp_pm(a, 1)
    def tanh(self, a): return self.div(self.sinh(a), self.cosh(a))
    def atan(self, a): return (self._atom("atan", a), ())

    def sqrt(self, a):
        return (self._atom("sqrt", a, relation=lambda s: s * s * self.den_poly(a[1]) - a[0], nonneg=True), ())

    # -- choices --------------------------------------------------------------------------------------
    def _choose(self, key, true_cond, false_cond) -> int:
        if key not in self._site_of:
            k = len(self.sites)
            if k >= MAX_SITES:
                raise UnsupportedOp(f"more than {MAX_SITES} distinct piecewise sites")
            self._site_of[key] = k
            self.sites.append(key)
        k = self._site_of[key]
        bit = self.choices[k] if k < len(self.choices) else 0
        self.conditions.append((k, true_cond if bit else false_cond))
        return bit

    def _bool(self, bit: int):
        return (self.one if bit else self.zero, ())

    def _diff(self, a, b):
        """b - a as one polynomial with the sign of b - a: numerator times the odd part of the denominator."""
        n, d = self.sub(b, a)
        return n * self.den_poly(tuple((k, m % 2) for k, m in d if m % 2))

    def lt(self, a, b):
        g = self._diff(a, b)
        if g.is_constant():
            return self._bool(int(g.leading_coefficient() > 0) if not g.is_zero() else 0)
        return self._bool(self._choose(("lt", self._key(a), self._key(b)), (g, ">"), (-g, ">=")))

    def le(self, a, b):
        g = self._diff(a, b)
        if g.is_constant():
            return self._bool(int(g.is_zero() or g.leading_coefficient() > 0))
        return self._bool(self._choose(("le", self._key(a), self._key(b)), (g, ">="), (-g, ">")))

    def eq(self, a, b):
        g = self._diff(a, b)
        if g.is_zero():
            return self._bool(1)
        if g.is_constant():
            return self._bool(0)
        return self._bool(self._choose(("eq", self._key(a), self._key(b)), (g, "=="), (g, "!=")))

    def ne(self, a, b):
        e = self.eq(a, b)
        return self._bool(int(e[0].is_zero()))

    def fabs(self, a):
        g = a[0] * self.den_poly(tuple((k, m % 2) for k, m in a[1] if m % 2))
        if g.is_constant():
            return a if g.is_zero() or g.leading_coefficient() > 0 else self.neg(a)
        bit = self._choose(("fabs", self._key(a)), (g, ">="), (-g, ">="))
        return a if bit else self.neg(a)

    def fmin(self, a, b):
        return a if self.le(a, b)[0].is_one() else b

    def fmax(self, a, b):
        return b if self.le(a, b)[0].is_one() else a

    def _truth(self, c) -> int:
        if not c[0].is_constant() or c[1]:
            raise UnsupportedOp("a condition that is not a comparison has no branch form")
        return int(not c[0].is_zero())

    def not_(self, a): return self._bool(1 - self._truth(a))
    def and_(self, a, b): return self._bool(self._truth(a) & self._truth(b))
    def or_(self, a, b): return self._bool(self._truth(a) | self._truth(b))

    def if_else_zero(self, c, x):
        if c[0].is_constant() and not c[1]:
            return x if not c[0].is_zero() else (self.zero, ())
        return self.mul(c, x)


def residual_tape(claim) -> Tape:
    """The tape of the claim's signed residual r (r <= 0 is the claim; identities: r = lhs - rhs)."""
    lhs, rhs = ca.vec(claim._lhs), ca.vec(claim._rhs)
    r = rhs - lhs if claim.sense == ">=" else lhs - rhs
    assume = ca.vertcat(*[ca.vec(a) for a in claim._assume]) if claim._assume else ca.SX.zeros(0, 1)
    f = ca.Function("rational_" + claim.function().name(), [claim.domain.x], [ca.densify(r), ca.densify(assume)])
    return tape_of(f)


def _share(first: "RationalFunction", ar: "RationalFunction") -> None:
    """Let ``ar`` continue in ``first``'s polynomial context, atoms and denominator factors (the cached values
    refer to them); its own choices and conditions stay its own."""
    ar.ctx, ar.gens, ar.zero, ar.one = first.ctx, first.gens, first.zero, first.one
    ar.atoms, ar._atom_of = first.atoms, first._atom_of
    ar._factors, ar._factor_ids = first._factors, first._factor_ids


_BINARY = frozenset({"add", "sub", "mul", "div", "pow", "constpow", "fmin", "fmax", "lt", "le", "eq", "ne", "and_",
                     "or_", "if_else_zero", "atan2", "hypot"})
_SITES = frozenset({"lt", "le", "eq", "ne", "fabs", "fmin", "fmax"})


class _Sum:
    """An add whose only reader is another add: its operands, summed later by the chain's last add."""
    __slots__ = ("left", "right")

    def __init__(self, left, right):
        self.left, self.right = left, right


def _inner_adds(tape: Tape) -> frozenset:
    """The instructions of add chains whose value only the next add of the chain reads. CasADi's tape adds
    the terms of a sum one at a time, and each exact add copies the partial sum: O(n^2) in the number of
    terms (eq31's sums of 512 products: 7 s). The chain's last add sums its leaves pairwise instead. Exact
    rational arithmetic is associative and every sum is cancelled over all its denominator factors, so the
    value is the same (the reduced form over irreducible factors is unique)."""
    producer: dict = {}
    readers: dict = {}
    read_by_add: dict = {}
    for k, (name, o, a, b, extra) in enumerate(tape.code):
        if name == "input" or name == "const":
            producer[o] = k
            continue
        regs = [a] if name not in _BINARY else [a, b]
        for r in regs:
            src = producer.get(r)
            if src is not None:
                readers[src] = readers.get(src, 0) + 1
                if name == "add":
                    read_by_add[src] = read_by_add.get(src, 0) + 1
        if name != "output":
            producer[o] = k
    return frozenset(k for k, (name, *_rest) in enumerate(tape.code)
                     if name == "add" and readers.get(k, 0) == 1 and read_by_add.get(k, 0) == 1)


def _leaves(node) -> list:
    out, stack = [], [node]
    while stack:
        v = stack.pop()
        if isinstance(v, _Sum):
            stack.append(v.right)
            stack.append(v.left)
        else:
            out.append(v)
    return out


def _balanced_sum(ar, terms: list):
    while len(terms) > 1:
        terms = [ar.add(terms[i], terms[i + 1]) if i + 1 < len(terms) else terms[i] for i in range(0, len(terms), 2)]
    return terms[0]


def _replay(tape: Tape, inputs: list, ar, cache: list | None):
    """``tape.run`` that reuses, from ``cache`` (the values of an earlier branch, per instruction), every value
    that no choice site reaches: only the instructions downstream of a piecewise operation are recomputed.
    Add chains are summed pairwise at their last add (:func:`_inner_adds`).
    Returns (outputs, values per instruction, which instructions a site reaches)."""
    inner = _inner_adds(tape)
    w: list = [None] * max(tape.n_work, 1)
    taint = [False] * max(tape.n_work, 1)
    values, tainted = [None] * len(tape.code), [False] * len(tape.code)
    outs = [[None] * n for n in tape.out_sizes]
    for k, (name, o, a, b, extra) in enumerate(tape.code):
        if name == "input":
            w[o], taint[o] = inputs[extra[0]][extra[1]], False
            continue
        if name == "output":
            outs[extra[0]][extra[1]] = w[a]
            continue
        t = name in _SITES or (name != "const" and (taint[a] or (name in _BINARY and taint[b])))
        if name != "const" and not hasattr(ar, name):
            raise UnsupportedOp(f"{tape.name}: the rational normal form has no '{name}'")
        if cache is not None and not t:
            v = cache[k]
        elif name == "const":
            v = ar.const(extra)
        elif k in inner:
            v = _Sum(w[a], w[b])
        elif name == "add" and (isinstance(w[a], _Sum) or isinstance(w[b], _Sum)):
            v = _balanced_sum(ar, _leaves(_Sum(w[a], w[b])))
        elif name in _BINARY:
            v = getattr(ar, name)(w[a], w[b])
        else:
            v = getattr(ar, name)(w[a])
        w[o], taint[o], values[k], tainted[k] = v, t, v, t
    for lst in outs:
        for i, v in enumerate(lst):
            if v is None:
                lst[i] = ar.const(0.0)
    return outs, values, tainted


def branches(tape: Tape, names: list[str], constants=None):
    """Every branch of the choice tree: (RationalFunction of the branch, Branch). A branch whose conditions
    contradict at the level of one site is skipped by the enumeration (each site has one bit)."""
    first = RationalFunction(names, constants)
    inputs = [[first.variable(j) for j in range(len(names))]]
    outs, cache, _ = _replay(tape, inputs, first, None)
    n_sites = len(first.sites)
    if n_sites == 0:
        yield first, Branch(outputs=[[first.expand(v) for v in o] for o in outs], conditions=[], choices=())
        return
    for bits in itertools.product((0, 1), repeat=n_sites):
        ar = RationalFunction(names, constants, choices=bits)
        _share(first, ar)  # the cached values live in the first run's context, atoms and factors
        outs, _, _ = _replay(tape, [[ar.variable(j) for j in range(len(names))]], ar, cache)
        if len(ar.sites) != n_sites:  # a choice changed which sites exist: not expected of a straight-line tape
            raise UnsupportedOp("the piecewise sites depend on the branch")
        conds = list({k: c for k, c in ar.conditions}.values())
        yield ar, Branch(outputs=[[ar.expand(v) for v in o] for o in outs], conditions=conds, choices=bits)
