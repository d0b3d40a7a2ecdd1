"""The three verdicts and what decides them.

- ``refuted``: a counterexample that survives re-evaluation from the claim's expression graph in >= 128-bit
  ball arithmetic (:func:`precise.recheck`): the violation ball lies above the tolerance ball at that exact
  point. A double-precision violation that does not survive is a *floating-point artefact*, listed, never a
  refutation.
- ``proved``: a certificate covers the whole stated domain: an identity whose residual is exactly zero as a
  rational function (:mod:`exact`, GF(p) evaluation with a Schwartz-Zippel bound), or an inequality certified
  on every box of the domain by ball arithmetic (:mod:`proof`); an inequality whose margin is identically zero
  is proved by the exact test.
- ``not-refuted``: neither. The evidence is listed (samples per region, smallest margin, optimizer outcomes,
  the certified fraction of the domain) together with its weaknesses.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from .exact import certify_zero
from .precise import BallClaim, PrecisePoint, recheck
from .proof import ProofSettings, prove_inequality

__all__ = ["VERDICTS", "refute", "prove"]

VERDICTS = ("proved", "refuted", "not-refuted")


def refute(bc: BallClaim | None, candidates: list, exact_methods=()) -> tuple[dict | None, list]:
    """Re-evaluate candidate counterexamples ``(method, PrecisePoint, component)`` in ball arithmetic;
    the first that survives refutes. Returns (the surviving check, all checks). Candidates of ``exact_methods``
    (barrier-near points, beyond double precision) survive when the violation ball lies above 0."""
    checks = []
    if bc is None:
        return None, checks
    seen = []
    for index, (method, p, comp) in enumerate(candidates):
        key = (tuple(np.round(p.x, 15)), tuple(sorted(p.gaps.items())))
        if key in seen:
            continue
        seen.append(key)
        try:
            res = recheck(bc, p, comp, exact=method in exact_methods)
        except Exception as exc:  # noqa: BLE001 - a re-evaluation that fails decides nothing
            res = {"outcome": "undetermined", "error": f"{type(exc).__name__}: {exc}"}
        res["method"] = method
        res["index"] = index
        checks.append(res)
        if res["outcome"] == "survives":
            return res, checks
    return None, checks


def _residual_function(claim) -> ca.Function:
    """lhs - rhs of the claim as one SX Function of the domain variables (what the exact test replays)."""
    lhs, rhs = ca.vec(claim._lhs), ca.vec(claim._rhs)
    r = lhs - rhs
    return ca.Function("residual_" + claim.function().name(), [claim.domain.x], [ca.densify(r)])


def prove(claim, settings: ProofSettings, constants=None) -> dict:
    """The certificate attempt for ``claim`` (identity: exact; inequality: exact if the margin is identically
    zero, else branch and bound)."""
    t0 = time.perf_counter()
    f = _residual_function(claim)
    try:
        ex = certify_zero(f, trials=2, seed=0, constants=constants)
    except Exception as exc:  # noqa: BLE001
        ex = {"zero": None, "reason": f"{type(exc).__name__}: {exc}"}
    ex = {k: v for k, v in ex.items() if k != "components" or v}
    ex["seconds"] = round(time.perf_counter() - t0, 3)
    if ex.get("zero") is True:
        what = ("the residual lhs - rhs is identically zero" if claim.kind == "identity"
                else "the margin rhs - lhs is identically zero (the inequality is an equality)")
        return {"proved": True, "certificate": "exact", "exact": ex, "statement": what}
    out = {"proved": False, "exact": ex}
    if claim.kind == "identity":
        if ex.get("zero") is False:
            out["reason"] = ("the exact test finds the residual not identically zero (as a rational function of the "
                             "variables and the atoms sin, cos, exp, log of its arguments): no certificate")
        else:
            out["reason"] = f"no exact certificate: {ex.get('reason', 'not applicable')}"
        return out
    bb = prove_inequality(claim, settings, constants)
    out["branch_and_bound"] = bb
    if bb.get("certified"):
        out.update(proved=True, certificate="ball arithmetic",
                   statement=f"sup(lhs - rhs - tol) <= 0 on every box: {bb.get('covers')}")
    else:
        out["reason"] = bb.get("reason", "not certified")
    return out


def point_of(x: np.ndarray) -> PrecisePoint:
    return PrecisePoint(np.asarray(x, dtype=float).copy(), {})
