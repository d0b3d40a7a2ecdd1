"""A claim in ball arithmetic: points in gap coordinates, >= 100-bit re-evaluation of counterexamples, and
barrier-near sampling that double precision cannot represent.

A *precise point* is the double vector of the domain variables plus, for components next to an open bound,
their gap coordinate ``g = 1 - r^2`` (``r = (x - c)/h``, ``c``/``h`` the centre/half-width of the variable's
box) and side: ``x = c + side h sqrt(1 - g)``. ``g`` down to 1e-300 is a double; the value of ``x`` it stands
for is not, and is formed in arb at a precision that follows ``g`` (:func:`balls.prec_for_gap`).

Re-evaluation (:func:`recheck`) walks the claim's own tape (the instruction list of ``Claim.function``'s
sides, :mod:`tape`) in balls at 128 bits and more: a violation *survives* when the lower end of the
violation ball exceeds the upper end of the tolerance ball (rigorously, at that exact point), is a
*floating-point artefact* when the violation ball lies below the tolerance ball, and is undetermined when
the balls overlap up to the highest precision tried.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from flint import arb

from ..util.errors import UnsupportedOp
from .balls import ArbArithmetic, gap_to_value, lower, prec_for_gap, precision, upper
from .tape import Tape, run, tape_of

__all__ = ["PrecisePoint", "BallClaim", "recheck", "RECHECK_BITS"]

RECHECK_BITS = (128, 256, 1024, 4096)


@dataclass
class PrecisePoint:
    """Domain point: doubles ``x`` and gap coordinates ``gaps`` {flat index: (side, g)} that override them."""

    x: np.ndarray
    gaps: dict = field(default_factory=dict)

    def min_gap(self) -> float | None:
        return min((g for _, g in self.gaps.values()), default=None)

    def record(self, domain) -> dict:
        """JSON form: the gap coordinates by variable name and component."""
        names = flat_names(domain)
        return {names[j]: {"side": int(s), "g": float(g)} for j, (s, g) in sorted(self.gaps.items())}


def flat_names(domain) -> list[str]:
    out = []
    for v in domain.variables:
        out += [f"{v.name}[{i}]" for i in range(v.size)] if v.size > 1 else [v.name]
    return out


def _centres(domain) -> tuple[np.ndarray, np.ndarray]:
    lo = np.concatenate([v.lo for v in domain.variables])
    hi = np.concatenate([v.hi for v in domain.variables])
    return (lo + hi) / 2, (hi - lo) / 2


class BallClaim:
    """The tape of a claim's signed residual, tolerance and assumptions, evaluated in arb balls."""

    def __init__(self, claim, constants=None):
        self.claim = claim
        self.constants = constants
        dom = claim.domain
        x = dom.x
        lhs, rhs = ca.vec(claim._lhs), ca.vec(claim._rhs)
        r = lhs - rhs if claim.sense == "<=" else rhs - lhs
        if claim._scale is None:
            scale = ca.fabs(lhs) + ca.fabs(rhs)
        else:
            sc = ca.vec(claim._scale)
            scale = sc if sc.numel() == lhs.numel() else ca.repmat(sc, lhs.numel(), 1)
        tol = claim.atol + claim.rtol * ca.fabs(scale)
        assume = ca.vertcat(*[ca.vec(a) for a in claim._assume]) if claim._assume else ca.SX.zeros(0, 1)
        self.n_out = int(r.numel())
        self.n_assume = int(assume.numel())
        self.function = ca.Function("ball_" + claim.function().name(), [x],
                                    [ca.densify(r), ca.densify(tol), ca.densify(assume)])
        self.tape: Tape = tape_of(self.function)
        self.c, self.h = _centres(dom)
        self.arith = ArbArithmetic(constants)

    def balls_of(self, p: PrecisePoint) -> list:
        vals = [arb(float(v)) for v in p.x]
        for j, (side, g) in p.gaps.items():
            vals[j] = gap_to_value(float(self.c[j]), float(self.h[j]), int(side), g)
        return vals

    def evaluate(self, inputs: list) -> tuple[list, list, list]:
        """(residual, tolerance, assumptions) balls at the balls ``inputs`` (current precision)."""
        r, tol, g = run(self.tape, [inputs], self.arith)
        return r, tol, g

    def violation(self, r: arb) -> arb:
        return self.arith.fabs(r) if self.claim.kind != "inequality" else r

    def evaluate_point(self, p: PrecisePoint, bits: int) -> dict:
        """Balls of the violation and tolerance per component at ``p`` and ``bits`` of precision."""
        with precision(max(bits, prec_for_gap(p.min_gap() or 1.0, bits))):
            r, tol, g = self.evaluate(self.balls_of(p))
            viol = [self.violation(v) for v in r]
            return {"viol": viol, "tol": tol, "assume": g}


def _interval(b: arb) -> list:
    lo, hi = lower(b), upper(b)
    return [lo if math.isfinite(lo) else None, hi if math.isfinite(hi) else None]


def recheck(bc: BallClaim, p: PrecisePoint, comp: int | None = None, bits=RECHECK_BITS, exact: bool = False) -> dict:
    """Re-evaluate a counterexample in ball arithmetic at increasing precision.

    ``outcome``: ``survives`` (violation ball > tolerance ball: the claim is false at this exact point),
    ``artefact`` (violation ball <= tolerance ball: the double-precision violation was rounding),
    ``outside-assumptions`` (an assumption g(x) >= 0 is violated at the exact point) or ``undetermined``.
    ``exact``: the threshold is 0 instead of the tolerance (a point beyond double precision, where the
    double-rounding tolerance has no meaning): ``survives`` when the violation ball lies above 0.
    """
    last = None
    for b in bits:
        ev = bc.evaluate_point(p, b)
        comps = range(bc.n_out) if comp is None else [comp]
        if any(upper(a) < 0 for a in ev["assume"]):
            return {"outcome": "outside-assumptions", "bits": b}
        best = None
        for k in comps:
            v, t = ev["viol"][k], ev["tol"][k]
            if not (v.is_finite() and t.is_finite()):
                continue
            if lower(v) > (0.0 if exact else upper(t)):
                best = {"outcome": "survives", "bits": b, "component": k, "violation": _interval(v),
                        "tolerance": _interval(t), "threshold": "0 (exact arithmetic)" if exact else "tolerance"}
                break
        if best is not None:
            return best
        decided_below = all(ev["viol"][k].is_finite() and ev["tol"][k].is_finite()
                            and upper(ev["viol"][k]) <= (0.0 if exact else lower(ev["tol"][k])) for k in comps)
        k0 = comps[0] if comp is None else comp
        last = {"bits": b, "component": k0, "violation": _interval(ev["viol"][k0]), "tolerance": _interval(ev["tol"][k0])}
        if decided_below:
            return {"outcome": "artefact", **last}
    return {"outcome": "undetermined", **(last or {})}


def supported(claim) -> tuple[bool, str]:
    """Whether the claim's tape can be replayed in balls (and why not)."""
    try:
        BallClaim(claim)
    except UnsupportedOp as exc:
        return False, str(exc)
    return True, ""
