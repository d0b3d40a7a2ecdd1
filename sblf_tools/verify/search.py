"""Adversarial search: IPOPT multistart maximising the relative violation."""

from __future__ import annotations

import casadi as ca
import numpy as np

from .claims import Claim, safe_identifier
from .context import Settings
from .domains import IPOPT_SILENT

__all__ = []


def build_solver(claim: Claim, settings: Settings, n_iter: int):
    dom = claim.domain
    x = dom.x
    n = x.shape[0]
    lhs, rhs = ca.vec(claim._lhs), ca.vec(claim._rhs)
    r = lhs - rhs if claim.sense == "<=" else rhs - lhs
    if claim._scale is None:
        scale = ca.sqrt(lhs**2 + rhs**2)  # smooth stand-in for |lhs| + |rhs| (same order)
    else:
        sc = ca.vec(claim._scale)
        scale = ca.sqrt(sc**2) if sc.numel() == lhs.numel() else ca.repmat(ca.sqrt(sc**2), lhs.numel(), 1)
    tol = claim.atol + claim.rtol * scale
    w = ca.SX.sym("w", lhs.numel())
    f = -ca.dot(w, r / tol)
    g = ca.vertcat(*[ca.vec(a) for a in claim._assume]) if claim._assume else ca.SX.zeros(0, 1)
    opts = dict(IPOPT_SILENT)
    opts.update({
        "ipopt.max_iter": n_iter,
        "ipopt.tol": 1e-9,
        "ipopt.bound_relax_factor": 0.0,
        "ipopt.honor_original_bounds": "yes",
        "ipopt.bound_push": 1e-10,
        "ipopt.bound_frac": 1e-10,
        "ipopt.mu_strategy": "adaptive",
        # a runaway guard only (~80x the slowest start of the default claims): max_iter, a count, ends the search
        "ipopt.max_cpu_time": 120.0,
        "error_on_fail": False,
    })
    if n > settings.exact_hessian_max_vars:
        opts["ipopt.hessian_approximation"] = "limited-memory"
    solver = ca.nlpsol(f"sblf_verify_nlp_{safe_identifier(claim.id)}_{safe_identifier(claim.variant)}", "ipopt", {"x": x, "p": w, "f": f, "g": g}, opts)
    return solver, g.shape[0]


def pick_starts(rel_by_group: dict, X_by_group: dict, n_starts: int) -> list[tuple[np.ndarray, int, float, str]]:
    """The worst points over all groups (distinct), at least one from each group when possible."""
    cands = []
    for gname, rel in rel_by_group.items():
        if rel.size == 0:
            continue
        score = np.where(np.isnan(rel), -np.inf, rel)
        best_comp = np.argmax(score, axis=0)
        best = score[best_comp, np.arange(score.shape[1])]
        order = np.argsort(-best)[: max(n_starts, 1)]
        for rank, j in enumerate(order):
            if np.isfinite(best[j]):
                cands.append((rank, -best[j], X_by_group[gname][:, j], int(best_comp[j]), gname))
    cands.sort(key=lambda c: (c[0] > 0, c[1]))  # each group's best first, then by score
    picked, seen = [], []
    for rank, negscore, x, comp, gname in cands:
        if any(np.allclose(x, s, rtol=1e-9, atol=1e-12) for s in seen):
            continue
        picked.append((x, comp, -negscore, gname))
        seen.append(x)
        if len(picked) >= n_starts:
            break
    return picked
