"""Sign-evident certificates: a polynomial written as a nonnegative combination of products of known-sign factors.

The target ``T >= 0`` (T a polynomial with rational coefficients, :mod:`rational`) is certified on a set
described by *facts*: factors ``g >= 0`` (the domain's box sides ``x - lo``, ``hi - x``, whose product is the
barrier's ``den_i = Nb_i^2 - z1_i^2`` for a symmetric box; gains in their ranges; squares of variables;
branch conditions; the domain's assumptions) and equalities ``h = 0`` (sqrt atoms). A certificate is

    T = sum_m c_m prod_k g_k^{e_mk} + sum_j lambda_j(x) h_j,    c_m >= 0 (exact rationals),

(Handelman's representation with squares, a linear-programming Positivstellensatz): every term is
evidently >= 0 on the set. The coefficients come from a linear programme (scipy's HiGHS) over the products up
to the degree of T; the solution's support is then solved *exactly* over Q (python-flint ``fmpq_mat``) and the
identity and the signs are checked exactly, so the floating-point LP only proposes. :func:`check` redoes the
exact check from the JSON record.
"""

from __future__ import annotations

import itertools
import time

import flint
import numpy as np
from scipy.optimize import linprog
from scipy.sparse import coo_matrix

__all__ = ["prove_nonnegative", "check", "poly_to_json", "poly_from_json"]

MAX_COLUMNS = 40000  # LP columns (products and multiplier terms); beyond, the prover declines
LP_ZERO = 1e-10  # an LP coefficient below this (relative to the largest) is outside the support


def poly_to_json(p) -> list:
    """[[exponents, "p/q"], ...] (exact, sorted)."""
    return [[list(e), str(c)] for e, c in sorted(p.to_dict().items())]


def poly_from_json(terms, ctx):
    return ctx.from_dict({tuple(e): flint.fmpq(*_ratio(c)) for e, c in terms})


def _ratio(s: str) -> tuple[int, int]:
    if "/" in s:
        a, b = s.split("/")
        return int(a), int(b)
    return int(s), 1


def _products(facts: list, degree: int, max_deg: tuple, limit: int):
    """Multisets of facts (exponent vectors over ``facts``) whose product has total degree <= degree and degree
    in each variable <= max_deg: breadth-first by degree, at most ``limit``."""
    degs = [f.total_degree() for f in facts]
    vdeg = [f.degrees() for f in facts]
    out = [((0,) * len(facts), tuple(0 for _ in max_deg), 0)]
    frontier = list(out)
    seen = {out[0][0]}
    while frontier:
        nxt = []
        for e, vd, d in frontier:
            start = max((k for k, x in enumerate(e) if x), default=0)
            for k in range(start, len(facts)):
                nd = d + degs[k]
                if nd > degree:
                    continue
                nv = tuple(a + b for a, b in zip(vd, vdeg[k]))
                if any(a > b for a, b in zip(nv, max_deg)):
                    continue
                ne = tuple(x + (i == k) for i, x in enumerate(e))
                if ne in seen:
                    continue
                seen.add(ne)
                nxt.append((ne, nv, nd))
                if len(seen) > limit:
                    return None
        out += nxt
        frontier = nxt
    return [e for e, _, _ in out]


def _power_product(facts, e, cache):
    if e in cache:
        return cache[e]
    k = max(i for i, x in enumerate(e) if x)
    prev = tuple(x - (i == k) for i, x in enumerate(e))
    p = _power_product(facts, prev, cache) * facts[k]
    cache[e] = p
    return p


def _multiplier_monomials(ctx, h, degree: int, max_deg: tuple):
    """Monomials m with deg(m h) <= degree, restricted to the variables of the target and of h."""
    dh = h.total_degree()
    used = [j for j, d in enumerate(max_deg) if d > 0 or h.degrees()[j] > 0]
    out = []
    for total in range(0, degree - dh + 1):
        for combo in itertools.combinations_with_replacement(used, total):
            e = [0] * len(max_deg)
            for j in combo:
                e[j] += 1
            out.append(ctx.from_dict({tuple(e): 1}))
    return out


def _exact_solve(columns: list, target, support: list):
    """Exact coefficients on ``support`` with sum c_k columns[k] = target, or None."""
    monos = sorted({m for k in support for m in columns[k].to_dict()} | set(target.to_dict()))
    index = {m: i for i, m in enumerate(monos)}
    A = flint.fmpq_mat(len(monos), len(support))
    b = flint.fmpq_mat(len(monos), 1)
    for jj, k in enumerate(support):
        for m, c in columns[k].to_dict().items():
            A[index[m], jj] = c
    for m, c in target.to_dict().items():
        b[index[m], 0] = c
    At = A.transpose()
    try:
        x = (At * A).solve(At * b)
    except (ZeroDivisionError, ValueError):
        return None
    if A * x != b:
        return None
    return [x[i, 0] for i in range(len(support))]


def _lp(columns: list, free: list, target) -> list | None:
    """The LP's proposal: indices of the support of a solution of sum c columns = target, c >= 0 off ``free``."""
    monos = sorted({m for col in columns for m in col.to_dict()} | set(target.to_dict()))
    index = {m: i for i, m in enumerate(monos)}
    rows, cols, vals, norms = [], [], [], []
    for k, col in enumerate(columns):
        d = col.to_dict()
        s = max(abs(float(c)) for c in d.values())
        norms.append(s)
        for m, c in d.items():
            rows.append(index[m])
            cols.append(k)
            vals.append(float(c) / s)
    A = coo_matrix((vals, (rows, cols)), shape=(len(monos), len(columns))).tocsr()
    b = np.zeros(len(monos))
    for m, c in target.to_dict().items():
        b[index[m]] = float(c)
    scale = max(np.abs(b).max(), 1e-300)
    bounds = [(None, None) if k in free else (0, None) for k in range(len(columns))]
    cost = np.array([0.0 if k in free else 1.0 for k in range(len(columns))])
    res = linprog(cost, A_eq=A, b_eq=b / scale, bounds=bounds, method="highs")
    if res.status != 0:
        return None
    xs = np.abs(res.x)
    top = xs.max() if xs.size else 0.0
    return [k for k in range(len(columns)) if xs[k] > LP_ZERO * max(top, 1e-300)]


def prove_nonnegative(target, facts=(), equalities=(), *, seconds: float = 20.0, extra_degree: int = 0,
                      max_columns: int = MAX_COLUMNS) -> dict:
    """Certify ``target >= 0`` on {facts >= 0, equalities = 0} by a sign-evident representation (module doc).

    Returns ``certified`` (bool), the certificate (``products``: [coefficient, exponents over ``facts``],
    ``multipliers``), ``columns`` and ``seconds``, or a one-line ``reason``."""
    t0 = time.perf_counter()
    if target.is_zero():
        return {"certified": True, "products": [], "multipliers": [], "columns": 0, "seconds": 0.0}
    if target.is_constant():
        ok = target.leading_coefficient() > 0
        return {"certified": bool(ok), "products": [[str(target.leading_coefficient()), [0] * len(facts)]] if ok else [],
                "multipliers": [], "columns": 1, "seconds": 0.0, **({} if ok else {"reason": "a negative constant"})}
    ctx = target.context()
    degree = target.total_degree() + extra_degree
    max_deg = tuple(d + extra_degree for d in target.degrees())
    facts = [f for f in facts if not f.is_constant()]
    prods = _products(facts, degree, max_deg, max_columns)
    if prods is None:
        return {"certified": False, "reason": f"more than {max_columns} products of {len(facts)} facts up to degree "
                                               f"{degree}", "seconds": round(time.perf_counter() - t0, 3)}
    cache = {(0,) * len(facts): ctx.from_dict({(0,) * ctx.nvars(): 1})}
    columns = [_power_product(facts, e, cache) for e in prods]
    mult = []
    for j, h in enumerate(equalities):
        for m in _multiplier_monomials(ctx, h, degree, max_deg):
            mult.append((j, m))
            columns.append(m * h)
    free = set(range(len(prods), len(columns)))
    support = _lp(columns, free, target)
    out = {"columns": len(columns), "facts": len(facts)}
    if support is None:
        return {**out, "certified": False, "reason": f"no nonnegative combination of {len(prods)} products of the "
                f"{len(facts)} known-sign factors up to degree {degree} (LP infeasible)",
                "seconds": round(time.perf_counter() - t0, 3)}
    coef = _exact_solve(columns, target, support)
    if coef is None or any(c < 0 for k, c in zip(support, coef) if k not in free):
        return {**out, "certified": False, "reason": "the LP's support has no exact nonnegative solution (rounding)",
                "seconds": round(time.perf_counter() - t0, 3)}
    cert = {"products": [[str(c), list(prods[k])] for k, c in zip(support, coef) if k not in free and c != 0],
            "multipliers": [[mult[k - len(prods)][0], poly_to_json(mult[k - len(prods)][1] * c)]
                            for k, c in zip(support, coef) if k in free and c != 0]}
    ok = check(cert, target, facts, equalities)
    return {**out, **cert, "certified": ok, "seconds": round(time.perf_counter() - t0, 3),
            **({} if ok else {"reason": "the exact re-check of the certificate failed"})}


def check(cert: dict, target, facts, equalities=()) -> bool:
    """The exact check: every product coefficient >= 0 and the identity holds over Q."""
    ctx = target.context()
    facts = [f for f in facts if not f.is_constant()]
    total = ctx.from_dict({})
    one = ctx.from_dict({(0,) * ctx.nvars(): 1})
    for c, e in cert["products"]:
        q = flint.fmpq(*_ratio(c))
        if q < 0 or len(e) != len(facts):
            return False
        p = one
        for f, k in zip(facts, e):
            p = p * f**k
        total += p * q
    for j, terms in cert["multipliers"]:
        total += poly_from_json(terms, ctx) * equalities[j]
    return total == target
