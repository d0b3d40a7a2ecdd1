"""The constants of a claim's graph read as the exact numbers they were rounded from.

CasADi folds operations on constants in double precision when it builds a graph: ``Nb_i^2``, ``1/Nb_i``
(from the derivative of ``z/Nb_i``), the entries of ``M^-1``, ``Nb^T Nb`` become rounded doubles. Read as
exact rationals, those doubles break the identities of the derivation by one rounding (``fl(Nb^2) !=
Nb * Nb``), and next to the barrier that one rounding is the whole story: the graph's ``fl(Nb^2) - z^2``
vanishes about 1e-17 (relative) away from where ``1 - (z/Nb)^2`` does, so at gaps below ~1e-16 the
encoded claim compares two different barriers. Exact and ball arithmetic therefore read each folded
constant as the exact value of the expression it was folded from: every double equal (up to sign and a
power of two, which rounding preserves) to the rounding of a candidate below is replaced by the candidate's
exact value.

Candidates, from the design's *base* doubles (the numbers the design code starts from: Nb_i = Nc1_i - A0_i,
the entries of M, the gains): ``b^k`` (k = +-1..+-4), ``Nb_i Nb_j``, ``Nb_i / Nb_j``, ``Nb^T Nb``, ``M^-1``,
each rounded in the orders CasADi and numpy use. Short dyadics (<= 32 significant bits: 2, 0.5, 25, 100)
are never replaced: they are typed, and a rounding that lands on one is exact. A double that is both a
typed constant and the rounding of a candidate would be misread; none is in the paper's scenario (the
exact tests of the identities come out zero, which a misread constant would prevent). The map is part of the verification record (``config.verify.
exact_constants``).
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import casadi as ca
import numpy as np

from ..paper.declaration import build_vessel

__all__ = ["ConstantMap", "exact_constants", "design_constants", "constant_map"]


def _short(x: float) -> bool:
    return Fraction(math.frexp(abs(x))[0]).denominator <= 2**32


def _key(x: float):
    """Sign- and power-of-two-free key of a nonzero double (rounding commutes with both)."""
    m, _ = math.frexp(abs(x))
    return m


class ConstantMap:
    """double -> exact Fraction for the folded constants; ``lookup`` returns None for the others."""

    def __init__(self):
        self._by_key: dict[float, tuple[float, Fraction, str]] = {}

    def add(self, rounded: float, exact: Fraction, name: str) -> None:
        if not math.isfinite(rounded) or rounded == 0.0 or Fraction(rounded) == exact or _short(rounded):
            return  # exact already: nothing to replace
        k = _key(rounded)
        if k not in self._by_key:
            self._by_key[k] = (abs(rounded), abs(exact), name)

    def lookup(self, x: float) -> Fraction | None:
        if x == 0.0 or not math.isfinite(x) or _short(x):
            return None  # short dyadics (<= 32 significant bits: 2, 0.5, 25, 100) are typed, never folded
        hit = self._by_key.get(_key(x))
        if hit is None:
            return None
        rounded, exact, _ = hit
        scale = Fraction(abs(x)) / Fraction(rounded)  # a power of two
        return (exact * scale) * (1 if x > 0 else -1)

    def records(self) -> list[dict]:
        return [{"double": r, "exact": f"{e.numerator}/{e.denominator}" if e.denominator != 1 else str(e.numerator),
                 "from": name} for r, e, name in sorted(self._by_key.values())]

    def __len__(self) -> int:
        return len(self._by_key)


def _pow_variants(b: float):
    """(rounded, exact, name) for b^k in the rounding orders of numpy/CasADi."""
    fb = Fraction(b)
    out = []
    for k in (2, 3, 4):
        out.append((b**k, fb**k, f"{b!r}^{k}"))
        out.append((float(np.float64(b) ** k), fb**k, f"{b!r}^{k}"))
        out.append((1.0 / (b**k), fb**-k, f"{b!r}^-{k}"))
        out.append(((1.0 / b) ** k, fb**-k, f"{b!r}^-{k}"))
    out.append((b * b, fb * fb, f"{b!r}^2"))
    out.append((1.0 / b, 1 / fb, f"1/{b!r}"))
    out.append((1.0 / (b * b), fb**-2, f"{b!r}^-2"))
    return out


def _inverse(M: np.ndarray) -> list[list[Fraction]]:
    """Exact inverse of a small matrix of doubles (Gauss-Jordan in Fractions)."""
    n = M.shape[0]
    A = [[Fraction(float(M[i, j])) for j in range(n)] + [Fraction(int(i == j)) for j in range(n)] for i in range(n)]
    for c in range(n):
        p = next(r for r in range(c, n) if A[r][c] != 0)
        A[c], A[p] = A[p], A[c]
        piv = A[c][c]
        A[c] = [a / piv for a in A[c]]
        for r in range(n):
            if r != c and A[r][c] != 0:
                f = A[r][c]
                A[r] = [a - f * b for a, b in zip(A[r], A[c])]
    return [row[n:] for row in A]


def exact_constants(ctx) -> ConstantMap:
    """The map for the designs of a verification context (its scenario and vessel)."""
    sc = ctx.scenario

    try:
        vessel = build_vessel(sc)
    except Exception:  # noqa: BLE001 - no vessel: barrier constants only
        vessel = None
    gains = np.concatenate([np.ravel(sc.gamma), np.ravel(sc.sigma), np.ravel(sc.K1), np.ravel(sc.K2),
                            [sc.width, sc.pinv_delta]])
    return constant_map(np.ravel(sc.Nb), gains, zip(np.ravel(sc.gamma), np.ravel(sc.sigma)),
                        None if vessel is None else np.asarray(vessel.M, dtype=float))


def design_constants(designs) -> ConstantMap:
    """The map for declared designs (backstepping.Design): their constant bounds, gains, NN rates and constant M."""
    bases, gains, rates, M, tan_bases = [], [], [], None, []
    for d in designs:
        c = d.constraint
        for k in (c.k_lower, c.k_upper):
            if isinstance(k, ca.SX) and not k.is_constant():
                continue  # a time-varying bound or the symbols p: no folded base number
            bases += [float(b) for b in np.ravel(np.asarray(ca.DM(k) if isinstance(k, ca.SX) else k, dtype=float))]
        gains += list(np.ravel(d.K1)) + list(np.ravel(d.K2))
        decl = d.declaration
        net = getattr(getattr(decl, "law", None), "network", None)
        if net is not None:
            gamma = np.broadcast_to(np.asarray(net.gamma, dtype=float), (d.n_axes,))
            sigma = np.broadcast_to(np.asarray(net.sigma, dtype=float), (d.n_axes,))
            gains += list(gamma) + list(sigma) + [float(net.width)]
            rates += list(zip(gamma, sigma))
        if d.vessel.M_is_constant:
            M = np.asarray(d.vessel.M, dtype=float)
        if d.barrier_kind == "tan":
            tan_bases += bases
    cm = constant_map(sorted(set(bases)), gains, rates, M)
    for k in sorted(set(tan_bases)):  # the tan barrier folds k^2 / pi and pi / (2 k^2) (barrier.barrier_terms)
        pi = Fraction(math.pi)
        cm.add((k * k) / math.pi, Fraction(k) ** 2 / pi, f"{k!r}^2/pi")
        cm.add(math.pi / (2 * (k * k)), pi / (2 * Fraction(k) ** 2), f"pi/(2 {k!r}^2)")
    return cm


def constant_map(bases, gains, rates, M) -> ConstantMap:
    """Candidates from the barrier numbers ``bases``, the ``gains``, the NN ``rates`` (gamma_i, sigma_i) and M."""
    cm = ConstantMap()
    bases = [float(b) for b in bases]
    gains = sorted({float(g) for g in gains if g != 0.0})
    for b in bases + gains:
        for rounded, exact, name in _pow_variants(b):
            cm.add(rounded, exact, name)
    nb = [Fraction(b) for b in bases]
    cm.add(float(np.dot(bases, bases)), sum(x * x for x in nb), "Nb^T Nb")
    cm.add(sum(b * b for b in bases), sum(x * x for x in nb), "Nb^T Nb")
    # products and quotients among the barrier's numbers only: a product of unrelated gains (0.01 * 110) can
    # round to a typed constant of another role (the reference's 1.1) and must not capture it
    for a, b in itertools.permutations(bases, 2):
        cm.add(a * b, Fraction(a) * Fraction(b), f"{a!r}*{b!r}")
        cm.add(a / b, Fraction(a) / Fraction(b), f"{a!r}/{b!r}")
    # the adaptation's products sigma_i gamma_i (alpha of (34), sigma_i / lambda_max(Gamma_i^-1))
    for g, sg in rates:
        cm.add(float(sg) * float(g), Fraction(float(sg)) * Fraction(float(g)), "sigma_i*gamma_i")
        cm.add(float(sg) / float(g), Fraction(float(sg)) / Fraction(float(g)), "sigma_i/gamma_i")
    if M is not None:
        Minv = np.linalg.inv(M)
        ex = _inverse(M)
        for i in range(M.shape[0]):
            for j in range(M.shape[1]):
                cm.add(float(Minv[i, j]), ex[i][j], f"M^-1[{i},{j}]")
    return cm
