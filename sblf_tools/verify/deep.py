"""Evidence beyond double precision: barrier-near sampling in ball arithmetic, the scale guard, and the full
counterexample vectors that ``sblf verify --recheck`` re-evaluates."""

from __future__ import annotations

import copy
import math
import time
import zlib

import numpy as np

from ..util.errors import UnsupportedOp
from .balls import lower, upper
from .domains import DOUBLE_GAP
from .precise import BallClaim, PrecisePoint, recheck
from .results import finite_or_none
from .sampling import deep_points, unpack_point

__all__ = []


def deep_sampling(claim, groups: dict, settings, big: bool, constants=None):
    """(BallClaim or None, method record, worst deep point or None)."""
    info = {"method": "sampling:barrier-near", "arithmetic": "arb balls at a precision that follows the gap"}
    try:
        bc = BallClaim(claim, constants)
    except UnsupportedOp as exc:
        info.update(ran=False, reason=f"no ball arithmetic for this claim: {exc}")
        return None, info, None
    dom = claim.domain
    deep_vars = [v.name for v in dom.variables if v.is_open and v.gap < DOUBLE_GAP]
    if not deep_vars:
        info.update(ran=False, reason="no open bound closer than double precision reaches (gap >= 1e-12)")
        return bc, info, None
    n = settings.big_deep_samples if big else settings.deep_samples
    t0 = time.perf_counter()
    pts = deep_points(dom, groups, n, settings.seed + zlib.crc32(claim.id.encode()) % 1000 + 31)
    worst = None
    exact_false = None  # a point where the claim is false in exact arithmetic, by less than its tolerance
    n_exact_false = 0
    per_group = {}
    for gname, plist in pts.items():
        nv, wrel, gmin = 0, -math.inf, math.inf
        for p in plist:
            ev = bc.evaluate_point(p, 128)
            if any(upper(a) < 0 for a in ev["assume"]):
                continue
            gmin = min(gmin, p.min_gap() or math.inf)
            for k, (v, t) in enumerate(zip(ev["viol"], ev["tol"])):
                fin = v.is_finite() and t.is_finite()
                rel = float(v.mid()) / max(float(t.mid()), 1e-300) if fin else math.inf
                # beyond double precision the double-rounding tolerance does not apply: the ball itself is the
                # error bound, and a violation ball entirely above 0 is a violation in exact arithmetic
                violates = bool(fin and lower(v) > 0)
                nv += violates
                if violates and not lower(v) > upper(t):
                    n_exact_false += 1
                    if exact_false is None or lower(v) > exact_false["violation"][0]:
                        exact_false = {"group": gname, "component": k, "violation": [lower(v), upper(v)],
                                       "tolerance": [lower(t), upper(t)], "point": unpack_point(dom, p.x),
                                       "gap_coordinates": p.record(dom)}
                wrel = max(wrel, rel)
                if worst is None or (violates, rel) > (worst["violates"], worst["rel"]):
                    worst = {"violates": violates, "rel": rel, "point": p, "comp": k, "group": gname,
                             "viol": float(v.mid()) if fin else math.inf, "tol": float(t.mid()) if fin else math.nan}
        per_group[gname] = {"points": len(plist), "violations": int(nv), "worst_relative": finite_or_none(wrel),
                            "smallest_gap": finite_or_none(gmin)}
    info["rule"] = ("a barrier-near point violates the claim when its violation ball lies above 0 (exact arithmetic: "
                    "the double-precision tolerance does not apply beyond double precision)")
    if exact_false is not None:
        info["violations_below_double_tolerance"] = {"points": n_exact_false, "largest": exact_false}
    info.update(ran=True, variables=deep_vars, points=sum(len(v) for v in pts.values()), groups=per_group,
                worst_relative=finite_or_none(worst["rel"]) if worst else None,
                found_violation=bool(worst and worst["violates"]), seconds=round(time.perf_counter() - t0, 3))
    return bc, info, worst


def deep_record(claim, w: dict) -> dict:
    p: PrecisePoint = w["point"]
    return {"point": unpack_point(claim.domain, p.x), "gap_coordinates": p.record(claim.domain), "component": w["comp"],
            "violation": finite_or_none(w["viol"]), "tolerance": finite_or_none(w["tol"]), "relative": finite_or_none(w["rel"]),
            "method": "sampling:barrier-near", "group": w["group"],
            "threshold": "0: beyond double precision the violation is judged in exact (ball) arithmetic",
            "violation_set": "barrier-near: beyond double precision (the point is given in gap coordinates)"}


def full_vector(deep_worst, w) -> dict:
    """The complete counterexample (every variable, gap coordinates) for counterexamples.npz."""
    if deep_worst is not None:
        p = deep_worst["point"]
        return {"x": p.x.copy(), "gaps": dict(p.gaps), "component": int(deep_worst["comp"])}
    return {"x": np.asarray(w.x, dtype=float).copy(), "gaps": {}, "component": int(w.comp)}


def scale_guard(claim, bc, groups: dict, settings) -> str | None:
    """A user ``scale`` checked against the claim's own magnitude |lhs| + |rhs|: when the residual exceeds the
    unscaled tolerance and that survives a 128-bit re-evaluation, the verdict rests on the scale alone."""
    if getattr(claim, "raw_scale", None) is None or bc is None:
        return None
    X = groups.get("main")
    if X is None or X.shape[1] == 0:
        return None
    ev = claim.evaluate(X, settings.threads)
    r = ev["lhs"] - ev["rhs"]
    viol = np.abs(r) if claim.kind != "inequality" else (r if claim.sense == "<=" else -r)
    tol0 = claim.atol + claim.rtol * (np.abs(ev["lhs"]) + np.abs(ev["rhs"]))
    ratio = np.where(np.isfinite(viol), viol / tol0, 0.0)
    if not (ratio > 1).any():
        return None
    k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    plain = copy.copy(claim)
    plain._scale = None
    try:
        res = recheck(BallClaim(plain, bc.constants), PrecisePoint(X[:, j].copy(), {}), int(k), bits=(128,))
    except UnsupportedOp:
        return None
    if res["outcome"] != "survives":
        return None
    n = int((ratio > 1).any(axis=0).sum())
    sc = float(np.abs(ev["scale"][k, j]))
    own = float(abs(ev["lhs"][k, j]) + abs(ev["rhs"][k, j]))
    return (f"scale guard: the residual exceeds the unscaled tolerance atol + rtol (|lhs| + |rhs|) at {n} of "
            f"{X.shape[1]} main samples (worst {float(ratio[k, j]):.3g} x, confirmed in 128-bit arithmetic), while the "
            f"claim's scale there is {sc:.3g} against |lhs| + |rhs| = {own:.3g}: the verdict rests on the scale; "
            f"it cannot be proved")
