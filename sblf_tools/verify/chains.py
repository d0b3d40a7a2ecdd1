"""Composed claims: a statement that follows from other claims (its links) and one combining step.

The paper proves (34) by chaining (24), (29)-(33) and Lemma 3.1; each link is a claim of its own, decided on
its own. A :class:`Chain` records the argument and is decided from its links' verdicts:

- ``proved``: every link and the combining step are proved (a checked definition counts as a proved link);
- ``refuted``: a link is refuted on the chain's domain (the argument is broken there; the link's
  counterexample is the record);
- ``not-refuted``: otherwise, naming the weakest link (the first not proved, in the order given).

The combining step is itself a claim (e.g. "the sum of the links' right-hand sides is <= -alpha V + beta"),
listed among the links with ``role = "combine"``: a chain is never proved by prose.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

from ..util.errors import ClaimError
from .claims import valid_variant

__all__ = ["Chain", "Link", "decide_chain", "ChainResult"]


@dataclass(frozen=True)
class Link:
    """A claim of the chain by (id, variant); ``role``: "link" or "combine"; ``why``: what it contributes."""

    id: str
    variant: str = "printed"
    role: str = "link"
    why: str = ""


class Chain:
    """A claim proved by composing other claims (module doc)."""

    kind = "chain"

    def __init__(self, id: str, statement: str, links: Sequence, variant: str = "printed", title: str = "",
                 notes: str = "", source: str = "", obstacle: str = ""):
        label = f"chain '{id}' ({variant})"
        if not isinstance(id, str) or not id.strip():
            raise ClaimError(f"{label}: the id must be a non-empty string")
        if not valid_variant(variant):
            raise ClaimError(f"{label}: variant {variant!r} is not a valid variant name")
        out = []
        for lk in links:
            lk = lk if isinstance(lk, Link) else Link(*lk)
            if lk.role not in ("link", "combine"):
                raise ClaimError(f"{label}: link {lk.id}: role must be 'link' or 'combine', got {lk.role!r}")
            out.append(lk)
        if not out:
            raise ClaimError(f"{label}: a chain needs at least one link")
        if sum(lk.role == "combine" for lk in out) > 1:
            raise ClaimError(f"{label}: at most one combining step")
        self.id, self.statement, self.variant, self.links = id, statement, variant, tuple(out)
        self.title, self.notes, self.source, self.obstacle = title, notes, source, obstacle
        self.shape = (1, 1)
        self.rtol = self.atol = 0.0

    def label(self) -> str:
        return f"{self.id} ({self.variant})"


@dataclass
class ChainResult:
    """The decided chain, with the same record interface as the other results."""

    claim: Chain
    verdict: str
    links: list
    weakest: dict | None = None
    notes: list = field(default_factory=list)

    def vector(self):
        return None

    def asdict(self) -> dict:
        c = self.claim
        reason = None
        if self.verdict == "not-refuted" and self.weakest:
            reason = (f"weakest link: {self.weakest['id']} ({self.weakest['variant']}) is {self.weakest['verdict']}"
                      + (f": {self.weakest['reason']}" if self.weakest.get("reason") else ""))
        decided = {"proved": "composition: every link proved",
                   "refuted": f"composition: link {self.weakest['id']} ({self.weakest['variant']}) refuted"
                   if self.weakest else "composition",
                   "not-refuted": "composition: a link is not proved"}[self.verdict]
        return {
            "id": c.id, "variant": c.variant, "kind": "chain", "statement": c.statement, "verdict": self.verdict,
            "verdict_detail": None, "reason": reason, "worst_violation": None, "counterexample": None,
            "proof": {"proved": self.verdict == "proved", "certificate": "composition" if self.verdict == "proved" else None,
                      "method": "composition", "chain": self.links},
            "precision_checks": [], "weaknesses": [], "samples": 0, "optimizer_starts": 0, "methods": [],
            "seconds": 0.0, "decided_by": decided, "reproducible": True, "title": c.title,
            "tolerance": {"rule": "none: decided from the links' verdicts"}, "smallest_margin": None,
            "violation_set": None, "domain": [], "shape": [1, 1],
            "notes": ([c.notes] if c.notes else []) + self.notes, "source": c.source,
        }

    def line(self) -> str:
        return f"  {self.claim.id:<22} {self.claim.variant:<9} {self.verdict:<12} by {self.asdict()['decided_by']}"


def decide_chain(chain: Chain, records: dict) -> ChainResult:
    """``records``: (id, variant) -> the record of every decided claim (chains decided earlier included)."""
    links, weakest, refuted = [], None, None
    for lk in chain.links:
        rec = records.get((lk.id, lk.variant)) or {"verdict": "not verified", "reason": "not selected in this run"}
        v = rec["verdict"]
        entry = {"id": lk.id, "variant": lk.variant, "role": lk.role, "why": lk.why, "verdict": v,
                 "method": (rec.get("proof") or {}).get("method") or (rec.get("proof") or {}).get("certificate"),
                 "reason": rec.get("reason")}
        links.append(entry)
        if v == "refuted" and refuted is None:
            refuted = entry
        elif v not in ("proved", "definition") and weakest is None:
            weakest = entry
    if refuted is not None:
        return ChainResult(chain, "refuted", links, refuted)
    if weakest is not None:
        return ChainResult(chain, "not-refuted", links, weakest)
    return ChainResult(chain, "proved", links)
