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
from .symbolic import prove_symbolic

__all__ = ["VERDICTS", "PROVERS", "refute", "prove", "reason_line"]

VERDICTS = ("proved", "refuted", "not-refuted", "definition")  # a definition is checked, never a proof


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


SYMBOLIC_SECONDS = 120.0  # per claim, a wall-clock safety cap: the default claims need < 20 s on 2 idle cores
PROVERS = ("exact zero test", "sign-evident normal form", "Handelman representation (LP, exact)", "sum of squares",
           "ball arithmetic")


def _exact_zero(claim, constants) -> dict:
    t0 = time.perf_counter()
    f = _residual_function(claim)
    try:
        ex = certify_zero(f, trials=2, seed=0, constants=constants)
    except Exception as exc:  # noqa: BLE001
        ex = {"zero": None, "reason": f"{type(exc).__name__}: {exc}"}
    ex = {k: v for k, v in ex.items() if k != "components" or v}
    ex["seconds"] = round(time.perf_counter() - t0, 3)
    return ex


def _bb_line(bb: dict) -> str:
    if not bb.get("attempted", True) and bb.get("reason"):
        return f"ball arithmetic: {bb['reason']}"
    if bb.get("certified_within_tolerance"):
        return (f"ball arithmetic: certified within atol, rtol on every box, exactly (sup(lhs - rhs) <= 0) on "
                f"{100 * (bb.get('exact_fraction') or 0):.4g} % of the domain")
    return (f"ball arithmetic: {100 * (bb.get('certified_fraction') or 0):.4g} % of the domain certified "
            f"({100 * (bb.get('exact_fraction') or 0):.4g} % exactly), {bb.get('open_boxes')} boxes open")


def reason_line(proof: dict) -> str:
    """One line: which prover got how far, for a claim without a proof."""
    parts = []
    for a in proof.get("attempts", []):
        if a["prover"] == "exact zero test":
            continue
        parts.append(a["line"])
    return "; ".join(parts)[:600] or str(proof.get("reason", ""))


def prove(claim, settings: ProofSettings, constants=None) -> dict:
    """The certificate attempt for ``claim``, provers in order of cost (each recorded in ``attempts``):
    the exact zero test (identities, and inequalities whose margin is identically zero), the exact provers on
    the rational normal form (:mod:`symbolic`: sign-evident, Handelman LP, sum of squares), then branch and
    bound in ball arithmetic. ``proved`` means exact: sup(lhs - rhs) <= 0 on the whole stated domain, with no
    tolerance; ``method`` names the prover that proved it."""
    ex = _exact_zero(claim, constants)
    attempts = [{"prover": "exact zero test", "outcome": "proved" if ex.get("zero") is True else "failed",
                 "line": "exact zero test: " + ("zero" if ex.get("zero") else "not identically zero"
                                                if ex.get("zero") is False else str(ex.get("reason")))}]
    if ex.get("zero") is True:
        what = ("the residual lhs - rhs is identically zero" if claim.kind in ("identity", "definition")
                else "the margin rhs - lhs is identically zero (the inequality is an equality)")
        return {"proved": True, "certificate": "exact", "method": "exact zero test", "exact": ex, "statement": what,
                "attempts": attempts}
    out = {"proved": False, "exact": ex, "attempts": attempts}
    if claim.kind != "inequality":
        out["reason"] = ("the exact test finds the residual not identically zero (as a rational function of the "
                         "variables and the atoms sin, cos, exp, log of its arguments): no certificate"
                         if ex.get("zero") is False else f"no exact certificate: {ex.get('reason', 'not applicable')}")
        return out
    wanted = set(getattr(claim, "provers", PROVERS))
    symbolic_names = {"sign-evident normal form", "Handelman representation (LP, exact)", "sum of squares"}
    if not wanted & symbolic_names:
        sym = {"proved": False, "attempted": False, "reason": "not requested by the claim's provers"}
    else:
        sym = prove_symbolic(claim, constants, seconds=getattr(settings, "symbolic_seconds", SYMBOLIC_SECONDS),
                             use_sos="sum of squares" in wanted, solver=getattr(claim, "sos_solver", "CLARABEL"))
    out["symbolic"] = sym
    attempts.append({"prover": sym.get("method") or "sign-evident normal form",
                     "outcome": "proved" if sym.get("proved") else "failed",
                     "line": f"{sym.get('method') or 'rational normal form'}: "
                             + ("proved" if sym.get("proved") else str(sym.get("reason", "not certified")))[:300]})
    if sym.get("proved"):
        out.update(proved=True, certificate=sym["method"], method=sym["method"],
                   statement=f"sup(lhs - rhs) <= 0 exactly on {sym.get('covers')}")
        return out
    if "ball arithmetic" not in wanted:
        out["reason"] = reason_line(out)
        return out
    bb = prove_inequality(claim, settings, constants)
    out["branch_and_bound"] = bb
    attempts.append({"prover": "ball arithmetic", "outcome": "proved" if bb.get("certified") else "failed",
                     "line": "proved" if bb.get("certified") else _bb_line(bb)})
    if bb.get("certified"):
        out.update(proved=True, certificate="ball arithmetic", method="ball arithmetic",
                   statement=f"sup(lhs - rhs) <= 0 exactly on every box: {bb.get('covers')}")
    else:
        out["reason"] = reason_line(out)
    return out


def point_of(x: np.ndarray) -> PrecisePoint:
    return PrecisePoint(np.asarray(x, dtype=float).copy(), {})
