"""The sign-evident normal form of a polynomial: a change of variables after which every coefficient is >= 0.

``P >= 0`` on a box is *evident* when, after substituting each variable by a function of a new variable
``p >= 0``, the result is ``Q(p) / (positive denominators)`` with every coefficient of ``Q`` nonnegative (and
variables of unknown sign in even powers only). The substitutions, tried per variable in this order:

- ``x`` in even powers only, box within ``|x| < h``: ``x^2 = h^2 w/(1 + w)``, ``w >= 0`` (then the barrier's
  ``h^2 - x^2 = h^2/(1 + w)``: the BLF denominators ``den_i`` become evidently positive);
- ``x >= 0`` (its box starts at ``lo >= 0``): ``x`` itself, and if that fails ``x = lo + p``;
- a finite box ``[lo, hi]``: ``x = (lo + hi p)/(1 + p)`` (a Möbius map of ``p >= 0`` onto ``[lo, hi)``);
- otherwise ``x`` keeps its sign unknown and must appear in even powers only.

Every map is onto a superset of the variable's box, so a certificate holds on the box, and the record says on
which set: e.g. a gain with box [1e-2, 1e2] proved with ``x >= 0`` is proved for every gain >= 0. All
arithmetic is exact (python-flint ``fmpq_mpoly``); the check is the list of the terms' signs.
"""

from __future__ import annotations

from math import comb

import flint

__all__ = ["evident", "Bounds"]


class Bounds:
    """What is known of variable j: its box (exact rationals or None for unbounded), or ``nonneg``."""

    def __init__(self, lo=None, hi=None, nonneg: bool = False):
        self.lo, self.hi, self.nonneg = lo, hi, nonneg
        if nonneg and (lo is None or lo < 0):
            self.lo = flint.fmpq(0)


def _terms(p) -> dict:
    """Sparse terms: {((j, k), ...): c} over the nonzero exponents (claims have up to thousands of variables)."""
    return {tuple((j, k) for j, k in enumerate(e) if k): c for e, c in p.to_dict().items()}


def _exp(e: tuple, j: int) -> int:
    for i, k in e:
        if i == j:
            return k
    return 0


def _with(e: tuple, j: int, k: int) -> tuple:
    """Monomial e with the exponent of j set to k."""
    rest = [(i, x) for i, x in e if i != j]
    if k:
        rest.append((j, k))
    return tuple(sorted(rest))


def _even_in(ks: list) -> bool:
    return all(k % 2 == 0 for k in ks)


def _accumulate(out: dict, e: tuple, c) -> None:
    out[e] = out.get(e, 0) + c


def _w_substitution(terms: dict, j: int, h2, ks: list) -> dict:
    """x_j^2 = h2 w/(1 + w), times (1 + w)^E (E the largest power of x_j^2): exponents of slot j become w's.
    ``ks``: the exponent of x_j in each term (in the order of ``terms``), computed once per variable."""
    E = max(ks) // 2
    out: dict = {}
    for (e, c), kj in zip(terms.items(), ks):
        k = kj // 2
        base = c * h2**k
        for m in range(E - k + 1):
            _accumulate(out, _with(e, j, k + m), base * comb(E - k, m))
    return {e: c for e, c in out.items() if c != 0}


def _shift(terms: dict, j: int, lo, ks: list) -> dict:
    """x_j = lo + p."""
    out: dict = {}
    for (e, c), n in zip(terms.items(), ks):
        for m in range(n + 1):
            _accumulate(out, _with(e, j, m), c * comb(n, m) * lo ** (n - m))
    return {e: c for e, c in out.items() if c != 0}


def _moebius(terms: dict, j: int, lo, hi, ks: list) -> dict:
    """x_j = (lo + hi p)/(1 + p), times (1 + p)^n (n the degree in x_j)."""
    n = max(ks)
    out: dict = {}
    for (e, c), k in zip(terms.items(), ks):
        for a in range(k + 1):  # (lo + hi p)^k (1 + p)^(n - k)
            ca_ = comb(k, a) * lo ** (k - a) * hi**a
            for b in range(n - k + 1):
                _accumulate(out, _with(e, j, a + b), c * ca_ * comb(n - k, b))
    return {e: c for e, c in out.items() if c != 0}


def _signs_ok(terms: dict, free: set) -> bool:
    return all(c > 0 for c in terms.values()) and all(k % 2 == 0 for e in terms for j, k in e if j in free)


def _plan(terms: dict, bounds: dict, j: int, option: int, ks: list):
    """The substitution for variable j: (name, new terms, the set covered) or None if ``option`` does not apply.
    ``ks``: the exponent of x_j in each term."""
    b = bounds.get(j)
    if b is None:
        return None
    if option == 0 and _even_in(ks) and b.lo is not None and b.hi is not None:
        if len(terms) * (1 + max(ks) // 2) > MAX_TERMS:
            return None
        h = max(abs(b.lo), abs(b.hi))
        return ("even: x^2 = h^2 w/(1+w)", _w_substitution(terms, j, h * h, ks), f"|x| < {h}")
    if option == 1 and b.lo is not None and b.lo >= 0:
        return ("x >= 0", terms, "x >= 0")
    if option == 2 and b.lo is not None and b.lo > 0:
        return ("x = lo + p", _shift(terms, j, b.lo, ks), f"x >= {b.lo}")
    if option == 3 and b.lo is not None and b.hi is not None:
        if len(terms) * (1 + max(ks)) ** 2 > MAX_TERMS:
            return None
        return ("x = (lo + hi p)/(1 + p)", _moebius(terms, j, b.lo, b.hi, ks), f"{b.lo} <= x < {b.hi}")
    return None


MAX_TERMS = 200_000  # a substitution that would make more terms is skipped (clearing (1 + w) over many variables)
PASSES = ((0, 1, 2, 3), (0, 2, 3, 1), (3, 0, 2, 1))  # broadest sets first: x >= 0 before x >= lo


def _one_pass(terms: dict, bounds: dict, names: list, order: tuple):
    used = sorted({j for e in terms for j, _ in e})
    subs, free = {}, set()
    for j in used:
        ks = [_exp(e, j) for e in terms]
        for option in order:
            plan = _plan(terms, bounds, j, option, ks)
            if plan is not None:
                terms = plan[1]
                subs[names[j]] = {"map": plan[0], "covers": plan[2]}
                break
        else:
            free.add(j)
            subs[names[j]] = {"map": "none (sign unknown: even powers only)", "covers": "any real"}
    return terms, subs, free


def evident(p, bounds: dict, names: list) -> dict:
    """Certify ``p >= 0`` on the variables' sets by a sign-evident normal form (module doc).

    ``bounds``: variable index -> :class:`Bounds`. Returns ``certified``, ``substitutions`` (variable -> the
    map and the set it covers) and, when not certified, ``reason`` naming a term without evident sign."""
    terms0 = _terms(p)
    if not terms0:
        return {"certified": True, "substitutions": {}, "terms": 0}
    nonneg = {j for j, b in bounds.items() if b.lo is not None and b.lo >= 0}
    n_used = len({j for e in terms0 for j, _ in e})
    if all(c > 0 for c in terms0.values()) and all(k % 2 == 0 for e in terms0 for j, k in e if j not in nonneg):
        return {"certified": True, "substitutions": {}, "terms": len(terms0),
                "direct": "every term is a positive multiple of squares and nonnegative variables"}
    if n_used * len(terms0) > MAX_TERMS * 10:
        return {"certified": False, "substitutions": {}, "terms": len(terms0),
                "reason": f"not attempted beyond the direct check: {n_used} variables x {len(terms0)} terms"}
    first = None
    for order in PASSES:
        terms, subs, free = _one_pass(terms0, bounds, names, order)
        if _signs_ok(terms, free):
            return {"certified": True, "substitutions": subs, "terms": len(terms)}
        first = first or (terms, subs, free)
    terms, subs, free = first
    bad = [(e, c) for e, c in terms.items() if c < 0 or any(k % 2 for j, k in e if j in free)]
    e, c = bad[0]
    mono = "*".join(f"{names[j]}^{k}" for j, k in e) or "1"
    return {"certified": False, "substitutions": subs, "terms": len(terms),
            "reason": f"{len(bad)} of {len(terms)} terms of the normal form have no evident sign, e.g. {c} {mono}"[:240]}
