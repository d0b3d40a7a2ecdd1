"""Quadratic polynomials: nonnegativity on R^n decided exactly by an LDL^T factorisation of their Gram matrix.

A polynomial of total degree <= 2 is ``[1; x]^T G [1; x]`` with one symmetric rational matrix G; it is >= 0
for every real x iff G is positive semidefinite (a quadratic is a sum of squares iff it is nonnegative). G is
factored exactly over Q by symmetric Gaussian elimination (LDL^T with a zero pivot allowed only on a zero row)
on each connected component of its sparsity graph: the completion-of-squares bounds of the proof ((31): the
residual is -sigma_i/2 |W~_i + W*_i|^2, 1536 two-variable blocks) factor block by block, never as one dense
3072 x 3072 matrix. The certificate is the list of squares: ``sum_k d_k (row_k . [1; x])^2``.
"""

from __future__ import annotations

from collections import defaultdict
from fractions import Fraction

__all__ = ["prove_quadratic"]

CONST = -1  # the index of the monomial 1 in the Gram matrix


def _gram(p) -> tuple[dict, list] | None:
    """G as {(i, j): Fraction} (i <= j, CONST for 1) and the variables, or None if deg p > 2."""
    G: dict = defaultdict(Fraction)
    used = set()
    for e, c in p.to_dict().items():
        nz = [(j, k) for j, k in enumerate(e) if k]
        deg = sum(k for _, k in nz)
        if deg > 2:
            return None
        q = Fraction(int(c.p), int(c.q))
        if deg == 0:
            G[(CONST, CONST)] += q
        elif deg == 1:
            G[(CONST, nz[0][0])] += q / 2
        elif len(nz) == 1:
            G[(nz[0][0], nz[0][0])] += q
        else:
            i, j = sorted((nz[0][0], nz[1][0]))
            G[(i, j)] += q / 2
        used.update(j for j, _ in nz)
    return dict(G), sorted(used)


def _components(G: dict, nodes: list) -> list:
    parent = {v: v for v in nodes}

    def find(v):
        while parent[v] != v:
            parent[v] = parent[parent[v]]
            v = parent[v]
        return v

    for (i, j), q in G.items():
        if q != 0 and i != j:
            parent[find(i)] = find(j)
    groups = defaultdict(list)
    for v in nodes:
        groups[find(v)].append(v)
    return [sorted(g) for g in groups.values()]


def _ldl_psd(M: list) -> tuple[bool, list]:
    """Exact LDL^T of a symmetric rational matrix: (PSD?, the pivots d_k)."""
    n = len(M)
    A = [row[:] for row in M]
    pivots = []
    for k in range(n):
        d = A[k][k]
        if d < 0:
            return False, pivots
        if d == 0:
            if any(A[k][j] != 0 for j in range(k + 1, n)):
                return False, pivots  # a zero pivot with a nonzero row: indefinite
            pivots.append(d)
            continue
        pivots.append(d)
        for i in range(k + 1, n):
            if A[i][k] == 0:
                continue
            f = A[i][k] / d
            for j in range(k + 1, n):
                A[i][j] -= f * A[k][j]
    return True, pivots


def prove_quadratic(p, names: list) -> dict | None:
    """``p >= 0`` on R^n for a polynomial of degree <= 2 (module doc); None if deg p > 2."""
    g = _gram(p)
    if g is None:
        return None
    G, used = g
    nodes = used + ([CONST] if any(CONST in k for k in G) else [])
    comps = _components(G, nodes)
    blocks = 0
    for comp in comps:
        index = {v: n for n, v in enumerate(comp)}
        M = [[Fraction(0)] * len(comp) for _ in comp]
        for (i, j), q in G.items():
            if i in index and j in index:
                M[index[i]][index[j]] += q
                if i != j:
                    M[index[j]][index[i]] += q
        ok, _ = _ldl_psd(M)
        if not ok:
            shown = ", ".join("1" if v == CONST else names[v] for v in comp[:4])
            return {"certified": False, "blocks": blocks,
                    "reason": f"the Gram matrix of the block ({shown}{', ...' if len(comp) > 4 else ''}) is not PSD "
                              f"(exact LDL^T): the quadratic takes negative values"}
        blocks += 1
    return {"certified": True, "blocks": blocks, "largest_block": max((len(c) for c in comps), default=0),
            "certificate": "exact LDL^T of the Gram matrix, block by block (a sum of squares)"}
