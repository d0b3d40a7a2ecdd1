"""Results of a claim: the worst point found, the ClaimResult record, the one-line summary."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .claims import Claim
from .sampling import unpack_point

__all__ = ["ClaimResult", "plural"]


def plural(n, word: str, many: str | None = None) -> str:
    """``"1 claim"``, ``"2 claims"`` (``many`` for irregular plurals); a missing count reads ``n/a``."""
    one = isinstance(n, (int, float)) and not isinstance(n, bool) and n == 1
    if isinstance(n, (int, np.integer)) and not isinstance(n, bool):
        shown = str(n)
    elif isinstance(n, float) and math.isfinite(n):
        shown = f"{n:g}"
    else:
        shown = "n/a" if n is None or isinstance(n, float) else str(n)
    return f"{shown} {word if one else (many or word + 's')}"


def finite_or_none(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass
class Worst:
    """The worst point of a method: largest violation relative to the tolerance."""

    rel: float = -np.inf  # violation / tolerance
    viol: float = -np.inf
    x: np.ndarray | None = None
    comp: int = 0
    lhs: float = float("nan")
    rhs: float = float("nan")
    tol: float = float("nan")
    group: str = ""

    def update(self, rel, viol, tol, lhs, rhs, X, group) -> None:
        if rel.size == 0:
            return
        flat = np.where(np.isnan(rel), np.inf, rel)
        k = np.unravel_index(int(np.argmax(flat)), flat.shape)
        if flat[k] > self.rel:
            self.rel, self.viol = float(flat[k]), float(viol[k])
            self.x, self.comp = X[:, k[1]].copy(), int(k[0])
            self.lhs, self.rhs, self.tol, self.group = float(lhs[k]), float(rhs[k]), float(tol[k]), group


@dataclass
class ClaimResult:
    claim: Any
    verdict: str
    worst_violation: float | None
    counterexample: dict | None
    samples: int
    optimizer_starts: int
    methods: list
    seconds: float
    decided_by: str
    margin: dict | None = None
    violation_set: str | None = None
    notes: list = field(default_factory=list)
    weaknesses: list = field(default_factory=list)
    proof: dict | None = None
    precision_checks: list = field(default_factory=list)
    detail: str = ""

    def vector(self) -> dict | None:
        """The full counterexample (for counterexamples.npz), or None."""
        return (self.counterexample or {}).get("vector")

    def wall_capped(self) -> list[str]:
        """The parts of the work that a wall-clock cap, not a work count, ended (empty: reproducible)."""
        out = []
        bb = (self.proof or {}).get("branch_and_bound") or {}
        if bb.get("reproducible") is False:
            out.append("proof (--prove-budget)")
        for m in self.methods:
            if any("CpuTime" in k or "WallTime" in k for k in (m.get("statuses") or {})):
                out.append("optimizer (IPOPT time cap)")
            for run in m.get("runs") or []:
                reason = str(((run.get("info") or {}).get("reference_stop") or {}).get("reason", ""))
                if "wall time" in reason:
                    out.append("trajectory (reference integrator wall-time budget)")
                    break
        return out

    def reproducible(self) -> bool:
        """True when work counts, not wall clocks, decided everything (the record is the same on any machine)."""
        return not self.wall_capped()

    def reason(self) -> str | None:
        """For a not-refuted claim: one line, which prover got how far and the obstacle."""
        if self.verdict != "not-refuted":
            return None
        pr = self.proof or {}
        obstacle = getattr(self.claim, "obstacle", "")
        line = pr.get("reason") or self.detail or "no certificate attempted"
        return f"{obstacle}: {line}" if obstacle else str(line)

    def asdict(self) -> dict:
        c = self.claim
        dom = getattr(c, "domain", None) or getattr(c, "initial", None)
        return {
            "id": c.id,
            "variant": c.variant,
            "kind": c.kind,
            "statement": c.statement,
            "verdict": self.verdict,
            "verdict_detail": self.detail or None,
            "reason": self.reason(),
            "worst_violation": finite_or_none(self.worst_violation) if self.worst_violation is not None else None,
            "counterexample": ({k: v for k, v in self.counterexample.items() if k != "vector"}
                               if self.counterexample else None),
            "proof": self.proof,
            "precision_checks": self.precision_checks,
            "weaknesses": self.weaknesses,
            "samples": int(self.samples),
            "optimizer_starts": int(self.optimizer_starts),
            "methods": self.methods,
            "seconds": round(float(self.seconds), 3),
            "decided_by": self.decided_by,
            "reproducible": self.reproducible(),
            "title": c.title,
            "tolerance": {"rtol": c.rtol, "atol": c.atol,
                          "rule": "violation if residual > atol + rtol * scale; scale = "
                          + ("|lhs| + |rhs|" if getattr(c, "raw_scale", None) is None else "the claim's magnitude expression")}
            if isinstance(c, Claim) else {"rule": "strict: lhs < rhs along every simulated solution"},
            "smallest_margin": self.margin,
            "violation_set": self.violation_set,
            "domain": dom.describe() if dom is not None else [],
            "shape": list(c.shape),
            "notes": ([c.notes] if c.notes else []) + self.notes,
            "source": c.source,
        }


def point_record(claim: Claim, w: Worst, method: str) -> dict:
    return {
        "point": unpack_point(claim.domain, w.x),
        "component": w.comp,
        "lhs": finite_or_none(w.lhs),
        "rhs": finite_or_none(w.rhs),
        "violation": finite_or_none(w.viol),
        "tolerance": finite_or_none(w.tol),
        "relative": finite_or_none(w.rel),
        "method": method,
        "group": w.group,
    }


def result_line(res: ClaimResult) -> str:
    c = res.claim
    w = res.worst_violation
    ws = "n/a" if w is None else f"{w:.3g}"
    return f"  {c.id:<22s} {c.variant:<9s} {res.verdict:<11s}  worst {ws:>10s}  by {res.decided_by:<30s} {res.seconds:6.2f} s"
