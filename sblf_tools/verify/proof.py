"""Certificates for inequality claims: branch and bound in ball arithmetic over the whole stated domain.

The claim's residual ``r = lhs - rhs`` (``rhs - lhs`` for ``>=``) and tolerance ``tol = atol + rtol |scale|``
are enclosed over boxes of the domain by walking the claim's own instruction list in arb balls
(:mod:`balls`, :mod:`tape`). A box is *certified* for a component when ``sup r <= inf tol`` (the claim, as
the verifier states it, holds at every point of the box), and *exactly* certified when ``sup r <= 0``; a box
that reaches beyond double precision (gap coordinate below ``DOUBLE_GAP``) must be certified exactly, as a
barrier-near counterexample is judged in exact arithmetic. Boxes
that are not certified are split (the widest normalised coordinate) until every box is certified, a box
refutes the claim (``inf r > sup tol`` with every assumption certainly satisfied: every point of it is a
counterexample), or the budget ends; then the certified fraction of the domain is reported.

Enclosures: the natural one (the tape in balls), intersected with the mean-value form
``r(m) + J(B)(B - m)`` (J, the Jacobian of r, is itself a tape built by CasADi's AD) for small claims.

Open bounds (the barrier) are reached in gap coordinates: each open component is split into a core
``|r| <= sqrt(1 - G0)`` and two layers where the box coordinate is ``g = 1 - r^2`` in ``[gap, G0]`` (split in
log scale), ``x = c +- h sqrt(1 - g)`` formed in arb at a precision that follows ``g`` (down to the
variable's stated gap, e.g. 1e-300).

Measure: the certified fraction is Lebesgue measure of the box in the domain's coordinates (log scale for
log-uniform variables), normalised to 1.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from flint import arb

from ..util.errors import UnsupportedOp
from .balls import gap_to_value, hull, lower, prec_for_gap, precision, upper
from .domains import DOUBLE_GAP
from .exact import certify_zero
from .precise import BallClaim, flat_names
from .tape import run, tape_of

__all__ = ["ProofSettings", "prove_inequality"]

G0 = 1e-2  # open components: layers g = 1 - r^2 in [gap, G0], core |r| <= sqrt(1 - G0)


@dataclass
class ProofSettings:
    max_work: int = 10_000_000  # per claim (--prove-work): instructions evaluated in balls; the budget that
    # decides (a count, not a time, so that results are reproducible on any machine)
    max_boxes: int = 400_000
    # per claim, a wall-clock safety cap (--prove-budget), ~40x the longest proof of the default claims (7 s on 2
    # cores): the work count ends every proof of the default set; when the cap does, the result says so
    seconds: float = 300.0
    max_instructions: int = 20_000  # larger claims are not attempted (reported as such)
    max_vars: int = 16
    mean_value_vars: int = 12  # mean-value form for claims with at most this many variables
    bits: int = 128


def _segments(domain):
    """Per scalar component: list of (kind, lo, hi, weight, c, h) covering its range."""
    comps = []
    for v in domain.variables:
        for i in range(v.size):
            lo, hi = float(v.lo[i]), float(v.hi[i])
            c, h = (lo + hi) / 2, (hi - lo) / 2
            if v.gap > 0 and h > 0:
                if v.gap >= G0:
                    r = math.sqrt(1 - v.gap)
                    comps.append([("core", c - h * r, c + h * r, 1.0, c, h)])
                    continue
                r0 = math.sqrt(1 - G0)
                w_layer = (math.sqrt(1 - v.gap) - r0) / 2
                comps.append([("layer-", v.gap, G0, w_layer, c, h), ("core", c - h * r0, c + h * r0, r0, c, h),
                              ("layer+", v.gap, G0, w_layer, c, h)])
            elif v.log:
                comps.append([("log", lo, hi, 1.0, c, h)])
            else:
                comps.append([("lin", lo, hi, 1.0, c, h)])
    return comps


def _weight(seg, lo, hi) -> float:
    """Fraction of the component's measure covered by [lo, hi] of segment ``seg``."""
    kind, slo, shi, w, c, h = seg
    if kind == "log":
        return math.log(hi / lo) / math.log(shi / slo) if shi > slo else 1.0
    if kind.startswith("layer"):
        # x-extent of g in [lo, hi]: h (sqrt(1 - lo) - sqrt(1 - hi)) = h (hi - lo)/(sqrt(1 - lo) + sqrt(1 - hi))
        return (hi - lo) / (math.sqrt(1 - lo) + math.sqrt(1 - hi)) / 2
    return (hi - lo) / (2 * h) if h > 0 else 1.0


def _split_width(seg, lo, hi) -> float:
    kind, slo, shi = seg[0], seg[1], seg[2]
    if kind == "log" or kind.startswith("layer"):
        return math.log(hi / lo) / math.log(shi / slo) if shi > slo else 0.0
    return (hi - lo) / (shi - slo) if shi > slo else 0.0


def _midpoint(seg, lo, hi) -> float:
    kind = seg[0]
    if kind == "log" or kind.startswith("layer"):
        return math.exp(0.5 * (math.log(lo) + math.log(hi)))  # geometric, without underflow at 1e-300
    return 0.5 * (lo + hi)


def _ball(seg, lo, hi, point: bool = False):
    kind, _, _, _, c, h = seg
    if kind.startswith("layer"):
        side = -1 if kind == "layer-" else 1
        g = arb(_midpoint(seg, lo, hi)) if point else hull(lo, hi)
        return gap_to_value(c, h, side, g)
    if point:
        return arb(_midpoint(seg, lo, hi))
    return hull(lo, hi)


class _Prover:
    """Branch and bound for one claim, one output component at a time (its own variables only)."""

    def __init__(self, claim, settings: ProofSettings, constants=None):
        self.claim = claim
        self.settings = settings
        self.constants = constants
        self.bc = BallClaim(claim, constants)
        self.work = 0  # instructions evaluated in balls so far
        self.segs = _segments(claim.domain)
        self.n = len(self.segs)
        self.m = self.bc.n_out
        x = claim.domain.x
        r, tol, assume = self.bc.function(x)
        self.jac = None
        Jr = ca.jacobian(r, x)
        sp = Jr.sparsity()
        dep_r = [set() for _ in range(self.m)]
        for k, j in zip(*sp.get_triplet()):
            dep_r[k].add(j)
        sp_t = ca.jacobian(ca.vertcat(tol, assume), x).sparsity()
        dep_t = [set() for _ in range(self.m + self.bc.n_assume)]
        for k, j in zip(*sp_t.get_triplet()):
            dep_t[k].add(j)
        dep_assume = set().union(*dep_t[self.m:]) if self.bc.n_assume else set()
        # variables a component provably does not depend on (its partial derivative is identically zero, by
        # the exact test) are taken at one point: no dependency blow-up, no splitting
        self.frozen = [self._frozen(x, Jr, k, dep_r[k], constants) for k in range(self.m)]
        Jt = ca.jacobian(tol, x)
        self.frozen_tol = [self._frozen(x, Jt, k, dep_t[k], constants) for k in range(self.m)]
        # taken at a point in every output: no output (residual, tolerance, assumptions) depends on it
        self.frozen_all = [{j for j in range(self.n)
                            if (j not in dep_r[k] or j in self.frozen[k]) and (j not in dep_t[k] or j in self.frozen_tol[k])
                            and j not in dep_assume} for k in range(self.m)]
        self.split_vars = [sorted((dep_r[k] - self.frozen[k]) | (dep_assume - self.frozen[k])) for k in range(self.m)]
        # one tape per component (its residual, tolerance, assumptions; its gradient row): a box of component
        # k evaluates only what k needs
        name = self.bc.function.name()
        self.tapes = [tape_of(ca.Function(f"{name}_{k}", [x], [ca.densify(r[k]), ca.densify(tol[k]), ca.densify(assume)]))
                      for k in range(self.m)]
        if self.n <= settings.mean_value_vars:
            try:
                self.jac = [tape_of(ca.Function(f"jac_{name}_{k}", [x], [ca.densify(Jr[k, :].T)]))
                            for k in range(self.m)]
            except UnsupportedOp:
                self.jac = None

    @staticmethod
    def _frozen(x, Jac, k: int, deps, constants) -> set:
        out = set()
        for j in sorted(deps):
            f = ca.Function("d", [x], [ca.densify(ca.SX(Jac[k, j]))])
            try:
                res = certify_zero(f, trials=2, seed=k * 7919 + j, constants=constants)
            except Exception:  # noqa: BLE001 - not freezing is always sound
                continue
            if res.get("zero") is True:
                out.add(j)
        return out

    def _beyond_double(self, box) -> bool:
        return any(self.seg(j, si)[0].startswith("layer") and lo < DOUBLE_GAP for j, (si, lo, hi) in enumerate(box))

    def _bits(self, box) -> int:
        gaps = [lo for j, (si, lo, hi) in enumerate(box) if self.seg(j, si)[0].startswith("layer")]
        return prec_for_gap(min(gaps), self.settings.bits) if gaps else self.settings.bits

    def evaluate(self, box, k):
        """'exact' / 'certified' / 'infeasible' / 'refutes' / None (undecided) for component k on ``box``."""
        with precision(self._bits(box)):
            balls = [_ball(self.seg(j, si), lo, hi, point=j in self.frozen_all[k]) for j, (si, lo, hi) in enumerate(box)]
            r, tol, assume = run(self.tapes[k], [balls], self.bc.arith)
            self.work += self.tapes[k].n_instructions
            if any(upper(a) < 0 for a in assume):
                return "infeasible"
            if self.frozen[k] - self.frozen_all[k]:
                pts = list(balls)
                for j in self.frozen[k]:
                    si, lo, hi = box[j]
                    pts[j] = _ball(self.seg(j, si), lo, hi, point=True)
                r = run(self.tapes[k], [pts], self.bc.arith)[0]
                self.work += self.tapes[k].n_instructions
            rk, tk = r[0], tol[0]
            # beyond double precision (a layer box reaching below DOUBLE_GAP) the claim is certified in exact
            # arithmetic, sup r <= 0: the double-rounding tolerance has no meaning there (as for refutation)
            beyond = self._beyond_double(box)
            thr = 0.0 if beyond else lower(tk)
            if rk.is_finite() and upper(rk) <= thr:
                return "exact" if upper(rk) <= 0 else "certified"
            feasible = all(lower(a) >= 0 for a in assume)
            if feasible and rk.is_finite() and tk.is_finite() and lower(rk) > (0.0 if beyond else upper(tk)):
                return "refutes"
            if self.jac is not None:
                mids = list(balls)
                for j in self.split_vars[k]:
                    si, lo, hi = box[j]
                    mids[j] = _ball(self.seg(j, si), lo, hi, point=True)
                for j in self.frozen[k]:
                    si, lo, hi = box[j]
                    mids[j] = _ball(self.seg(j, si), lo, hi, point=True)
                rm = run(self.tapes[k], [mids], self.bc.arith)[0][0]
                J = run(self.jac[k], [balls], self.bc.arith)[0]
                self.work += self.tapes[k].n_instructions + self.jac[k].n_instructions
                enc = rm
                for j in self.split_vars[k]:
                    enc = enc + J[j] * (balls[j] - mids[j])
                if enc.is_finite() and upper(enc) <= thr:
                    return "exact" if upper(enc) <= 0 else "certified"
            return None

    def volume(self, box, k) -> float:
        v = 1.0
        for j in self.split_vars[k]:
            si, lo, hi = box[j]
            v *= _weight(self.seg(j, si), lo, hi)
        return v

    def split(self, box, k):
        js = self.split_vars[k]
        widths = [_split_width(self.seg(j, box[j][0]), box[j][1], box[j][2]) for j in js]
        j = js[int(np.argmax(widths))]
        si, lo, hi = box[j]
        mid = _midpoint(self.seg(j, si), lo, hi)
        a, b = list(box), list(box)
        a[j], b[j] = (si, lo, mid), (si, mid, hi)
        return tuple(a), tuple(b)

    def component(self, k: int, deadline: float, max_work: int, max_boxes: int) -> dict:
        boxes = [()]
        for j, segs in enumerate(self.segs):
            if j in self.split_vars[k]:
                boxes = [b + ((si, sg[1], sg[2]),) for b in boxes for si, sg in enumerate(segs)]
            else:  # not split: its whole range as one ball (the component does not depend on it)
                boxes = [b + (self._whole(j, (0, segs[0][1], segs[0][2])),) for b in boxes]
        heap, counter, total = [], 0, 0.0
        for b in boxes:
            v = self.volume(b, k)
            total += v
            heapq.heappush(heap, (-v, counter, b))
            counter += 1
        done = {"exact": 0.0, "certified": 0.0, "infeasible": 0.0}
        n_boxes, refuting, smallest_gap = 0, None, None
        work0 = self.work
        check_at = work0 + max_work // 4
        stopped_by = None
        while heap:
            if self.work - work0 >= max_work or n_boxes >= max_boxes:
                stopped_by = "work budget"
                break
            if time.perf_counter() > deadline:
                stopped_by = "wall-clock cap"
                break
            if check_at is not None and self.work >= check_at:
                # a quarter of the work spent without certifying a thousandth: the rest will not finish it
                if sum(done.values()) < 1e-3 * total:
                    stopped_by = "no progress"
                    break
                check_at = None
            negv, _, box = heapq.heappop(heap)
            n_boxes += 1
            res = self.evaluate(box, k)
            if res == "refutes":
                refuting = box
                break
            if res is not None:
                done[res] += -negv
                for j, (si, lo, hi) in enumerate(box):
                    if self.seg(j, si)[0].startswith("layer"):
                        smallest_gap = lo if smallest_gap is None else min(smallest_gap, lo)
                continue
            for child in self.split(box, k):
                heapq.heappush(heap, (-self.volume(child, k), counter, child))
                counter += 1
        total = total or 1.0
        return {"component": k, "certified": refuting is None and not heap, "stopped_by": stopped_by,
                "fraction": sum(done.values()) / total, "exact_fraction": (done["exact"] + done["infeasible"]) / total,
                "boxes": n_boxes, "work": self.work - work0, "open_boxes": len(heap), "refuting_box": refuting,
                "smallest_gap": smallest_gap,
                "variables": [self.names[j] for j in self.split_vars[k]],
                "frozen": [self.names[j] for j in sorted(self.frozen[k])]}

    def _whole(self, j, entry):
        if len(self.segs[j]) == 1:
            return entry
        c, h = self.segs[j][0][4], self.segs[j][0][5]
        return ("whole", c - h, c + h)

    def seg(self, j, si):
        """Segment ``si`` of component j; "whole" is its entire closed range (for variables not split)."""
        if si == "whole":
            c, h = self.segs[j][0][4], self.segs[j][0][5]
            return ("lin", c - h, c + h, 1.0, c, h)
        return self.segs[j][si]

    @property
    def names(self) -> list[str]:
        return flat_names(self.claim.domain)


def prove_inequality(claim, settings: ProofSettings | None = None, constants=None) -> dict:
    """Branch and bound over the claim's whole stated domain; the certificate (or what is left of it)."""
    settings = settings or ProofSettings()
    t0 = time.perf_counter()
    info = {"method": "ball arithmetic branch and bound (python-flint arb, natural and mean-value enclosures)",
            "certified": False}
    n_instr = claim.function().n_instructions()
    if claim.domain.size > settings.max_vars or n_instr > settings.max_instructions:
        info.update(attempted=False, reason=f"not attempted: {claim.domain.size} variable{'s' * (claim.domain.size != 1)}, "
                                            f"{n_instr} instruction{'s' * (n_instr != 1)} "
                                            f"(limits {settings.max_vars}, {settings.max_instructions})")
        return info
    try:
        pv = _Prover(claim, settings, constants)
    except UnsupportedOp as exc:
        info.update(attempted=False, reason=f"not attempted: {exc}")
        return info
    comps = []
    refuting = None
    used, used_boxes = 0, 0
    for k in range(pv.m):
        left = pv.m - k
        deadline = time.perf_counter() + max(0.0, (settings.seconds - (time.perf_counter() - t0)) / left)
        c = pv.component(k, deadline, (settings.max_work - used) // left, (settings.max_boxes - used_boxes) // left)
        used += c["work"]
        used_boxes += c["boxes"]
        if c["refuting_box"] is not None:
            refuting = (c["refuting_box"], k)
        comps.append(c)
        if refuting:
            break
    miss = sum(1.0 - c["fraction"] for c in comps) + (pv.m - len(comps))
    gaps = [c["smallest_gap"] for c in comps if c["smallest_gap"] is not None]
    info.update(
        attempted=True,
        boxes=sum(c["boxes"] for c in comps),
        work=sum(c["work"] for c in comps),
        open_boxes=sum(c["open_boxes"] for c in comps),
        seconds=round(time.perf_counter() - t0, 3),
        certified_fraction=max(0.0, 1.0 - miss),
        exact_fraction=max(0.0, 1.0 - sum(1.0 - c["exact_fraction"] for c in comps) - (pv.m - len(comps))),
        mean_value_form=pv.jac is not None,
        smallest_gap_certified=min(gaps) if gaps else None,
        precision_bits=settings.bits,
        components=[{k: v for k, v in c.items() if k != "refuting_box"} for c in comps],
        reproducible=True,  # False below when the wall clock, not the work budget, ended it
    )
    if refuting is not None:
        box, k = refuting
        info["refuting_box"] = {"component": int(k), "box": _box_record(pv, box)}
        info["reason"] = "a box on which every point violates the claim"
        return info
    if all(c["certified"] for c in comps) and len(comps) == pv.m:
        info["certified"] = True
        gap_vars = [v.gap for v in claim.domain.variables if v.gap > 0]
        info["covers"] = "the whole stated domain" + (
            f", open bounds down to gap coordinate {min(gap_vars):g}" if gap_vars else "")
    else:
        why = sorted({c.get("stopped_by") for c in comps if c.get("stopped_by")})
        info["reason"] = (f"budget exhausted ({settings.max_work:.3g} instruction evaluations" + (f", {settings.seconds:g} s cap" if
                          "wall-clock cap" in why else "") + f"; stopped by: {', '.join(why)}) with "
                          f"{info['open_boxes']} {'box' if info['open_boxes'] == 1 else 'boxes'} undecided")
        info["reproducible"] = "wall-clock cap" not in why
    return info


def _box_record(pv: _Prover, box) -> list:
    out = []
    for j, (si, lo, hi) in enumerate(box):
        seg = pv.seg(j, si)
        out.append({"coordinate": "gap" if seg[0].startswith("layer") else "x", "side": seg[0], "lo": lo, "hi": hi})
    return out
