"""Certificates for inequality claims: branch and bound in ball arithmetic over the whole stated domain.

The claim's residual ``r = lhs - rhs`` (``rhs - lhs`` for ``>=``) and tolerance ``tol = atol + rtol |scale|``
are enclosed over boxes of the domain by walking the claim's own instruction list in arb balls
(:mod:`balls`, :mod:`tape`). A box is *certified* when ``sup r <= 0``, exactly, and *certified within
tolerance* when only ``sup r <= inf tol`` (the claim as the double-precision verifier states it; a box beyond
double precision, gap coordinate below ``DOUBLE_GAP``, has no tolerance). Only a run that certifies every box
is a certificate; one that certifies some only within tolerance says so and is not a proof. Boxes are split
(the widest normalised coordinate; at 0 when they straddle it), the ones certified within tolerance after
every undecided one, until every box is certified, a box refutes the claim (``inf r > sup tol`` with every
assumption certainly satisfied) or the budget ends.

Enclosures, counted per component in ``decided_by``: *natural* (the tape in balls) and, for small claims,
from the tape in series arithmetic (:mod:`enclosures`): *mean-value*, *monotone* (a partial derivative of
certified sign: sup r on a face) and *taylor* (that sign shown by higher derivatives), exact at end points,
so that boxes touching the equality set come out ``sup r <= 0``, not ``<= eps``.

Open bounds (the barrier) are reached in gap coordinates: each open component is split into a core
``|r| <= sqrt(1 - G0)`` and two layers where the box coordinate is ``g = 1 - r^2`` in ``[gap, G0]`` (split in
log scale), ``x = c +- h sqrt(1 - g)`` formed in arb at a precision that follows ``g`` (down to e.g. 1e-300).

A variable with an identically zero partial derivative (the exact test) is taken at one point; if a comparison
reads it, it is piecewise constant (``z2^T (z2^T)^dagger``: 0 at z2 = 0, 1 elsewhere) and every piece is
evaluated. Measure: Lebesgue measure in the domain's coordinates (log scale for log variables), normalised.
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
from .balls import lower, prec_for_gap, precision, upper
from .domains import DOUBLE_GAP
from .enclosures import (
    ExactEnclosure,
    FlaggedComparisons,
    comparison_flags,
    coordinate_ball,
    end_points,
    exact_double,
    generic_point,
    jump_variables,
    midpoint,
    pieces,
)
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
    mean_value_vars: int = 12  # series enclosures (mean-value, monotone, taylor) for at most this many variables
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


def _split_point(seg, lo, hi) -> float:
    # the equality sets of the paper's bounds sit at 0 (z1 = 0, x = 0): as a face of the boxes, monotonicity
    # certifies them exactly; strictly inside a box no enclosure can (sup r >= r(0) = 0 with a positive radius)
    if seg[0] in ("lin", "core") and lo < 0.0 < hi:
        return 0.0
    return midpoint(seg, lo, hi)


ENCLOSURES = ("natural", "mean-value", "monotone", "taylor", "infeasible")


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
        Jr = ca.jacobian(r, x)
        dep_r = self._dependencies(Jr, self.m)
        dep_t = self._dependencies(ca.jacobian(ca.vertcat(tol, assume), x), self.m + self.bc.n_assume)
        dep_assume = set().union(*dep_t[self.m:]) if self.bc.n_assume else set()
        # one tape per component (its residual, tolerance, assumptions): a box of component k evaluates only
        # what k needs; and its residual alone, for the series enclosures
        name = self.bc.function.name()
        self.tapes = [tape_of(ca.Function(f"{name}_{k}", [x], [ca.densify(r[k]), ca.densify(tol[k]), ca.densify(assume)]))
                      for k in range(self.m)]
        self.rtapes = [tape_of(ca.Function(f"r_{name}_{k}", [x], [ca.densify(r[k])])) for k in range(self.m)]
        self.frozen = [self._frozen(x, Jr, k, dep_r[k], constants) for k in range(self.m)]
        # a zero derivative makes a variable irrelevant only where nothing jumps: one that reaches a comparison
        # (s = z2^T (z2^T)^dagger: derivative 0, s = 0 at z2 = 0 and 1 elsewhere) is taken at one point with
        # every comparison it reaches left undecided (both pieces), and at a generic point, off the jump
        jumps = [jump_variables(self.tapes[k], self.n) for k in range(self.m)]
        self.jumpy = [self.frozen[k] & jumps[k] for k in range(self.m)]
        self.flags = [comparison_flags(self.tapes[k], self.n, self.jumpy[k]) for k in range(self.m)]
        Jt = ca.jacobian(tol, x)
        self.frozen_tol = [self._frozen(x, Jt, k, dep_t[k] - jumps[k], constants) for k in range(self.m)]
        # taken at a point in every output: no output (residual, tolerance, assumptions) depends on it
        self.frozen_all = [{j for j in range(self.n)
                            if (j not in dep_r[k] or j in self.frozen[k]) and (j not in dep_t[k] or j in self.frozen_tol[k])
                            and j not in dep_assume} for k in range(self.m)]
        self.split_vars = [sorted((dep_r[k] - self.frozen[k]) | (dep_assume - self.frozen[k])) for k in range(self.m)]
        self.exact = None
        if self.n <= settings.mean_value_vars:
            self.exact = [ExactEnclosure(self.rtapes[k], constants,
                                         flags=comparison_flags(self.rtapes[k], self.n, self.jumpy[k]))
                          for k in range(self.m)]
        self.tries = [0] * self.m  # series enclosures attempted / successful, per component
        self.wins = [0] * self.m

    @staticmethod
    def _dependencies(J, rows: int) -> list:
        deps = [set() for _ in range(rows)]
        for k, j in zip(*J.sparsity().get_triplet()):
            deps[k].add(j)
        return deps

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
        """(status, enclosure) for component k on ``box``: status 'exact' (sup r <= 0), 'certified' (within
        tolerance only), 'infeasible', 'refutes' or None (undecided); the enclosure that decided an exact box."""
        with precision(self._bits(box)):
            balls = [self._input(k, j, entry, point=j in self.frozen_all[k]) for j, entry in enumerate(box)]
            rk, tk, assume = self._natural(k, balls)
            if any(upper(a) < 0 for a in assume):
                return "infeasible", "infeasible"
            if self.frozen[k] - self.frozen_all[k]:
                pts = list(balls)
                for j in self.frozen[k]:
                    pts[j] = self._input(k, j, box[j], point=True)
                rk = self._natural(k, pts)[0]
            # beyond double precision (a layer box reaching below DOUBLE_GAP) the claim is judged in exact
            # arithmetic: the double-rounding tolerance has no meaning there (as for refutation)
            beyond = self._beyond_double(box)
            thr = 0.0 if beyond else lower(tk)
            sup_r = upper(rk) if rk.is_finite() else math.inf
            if sup_r <= 0:
                return "exact", "natural"
            feasible = all(lower(a) >= 0 for a in assume)
            if feasible and rk.is_finite() and tk.is_finite() and lower(rk) > (0.0 if beyond else upper(tk)):
                return "refutes", None
            # r > 0 on the whole box: no enclosure can make it exact
            if self.exact is None or (rk.is_finite() and lower(rk) > 0) or not self._worth_trying(k, sup_r <= thr):
                return ("certified" if sup_r <= thr else None), None
            bound, how = self._series(box, k, balls)
            if bound <= 0:
                return "exact", how
            return ("certified" if min(sup_r, bound) <= thr else None), None

    def _input(self, k, j, entry, point: bool):
        si, lo, hi = entry
        seg = self.seg(j, si)
        if point and j in self.jumpy[k]:
            return arb(generic_point(seg))
        return coordinate_ball(seg, lo, hi, point=point)

    def _natural(self, k, balls) -> tuple:
        """(r, tol, assumptions) of component k in balls: the union over the pieces of its piecewise-constant
        variables (every point of the box lies in one; the pieces keep the two uses of one comparison in step)."""
        out = None
        for forced in pieces(self.flags[k]) if self.jumpy[k] else [()]:
            ar = FlaggedComparisons(self.bc.arith, self.flags[k], forced) if self.jumpy[k] else self.bc.arith
            r, tol, assume = run(self.tapes[k], [balls], ar)
            self.work += self.tapes[k].n_instructions
            if out is None:
                out = [r[0], tol[0], list(assume)]
            else:
                out = [out[0].union(r[0]), out[1].union(tol[0]), [a.union(b) for a, b in zip(out[2], assume)]]
        return tuple(out)

    def _worth_trying(self, k: int, within: bool) -> bool:
        # the series enclosures cost several natural ones: once they keep failing on a claim, only the boxes
        # certified within tolerance (those touching the equality set) get them
        return within or self.tries[k] < 64 or 20 * self.wins[k] >= self.tries[k]

    def _series(self, box, k, balls) -> tuple[float, str | None]:
        """The best upper bound of r on the box from the series enclosures (inf if none) and its enclosure."""
        enc = self.exact[k]
        work0 = enc.work
        self.tries[k] += 1
        coords, mids = [], {}
        for j, (si, lo, hi) in enumerate(box):
            seg = self.seg(j, si)
            if j in self.split_vars[k]:
                coords.append(("free", balls[j], *end_points(seg, lo, hi)))
                mids[j] = (coordinate_ball(seg, lo, hi, point=True) if seg[0].startswith("layer")
                           else exact_double(midpoint(seg, lo, hi)))
            else:  # r does not depend on it (frozen or absent): the domain's centre, exactly
                coords.append(("fixed", exact_double(generic_point(seg) if j in self.jumpy[k] else seg[4])))
        bound, how = enc.bound(coords, mids)
        best = math.inf if bound is None else bound
        self.work += enc.work - work0
        self.wins[k] += best <= 0
        return best, how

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
        mid = _split_point(self.seg(j, si), lo, hi)
        a, b = list(box), list(box)
        a[j], b[j] = (si, lo, mid), (si, mid, hi)
        return tuple(a), tuple(b)

    def _initial(self, k) -> list:
        boxes = [()]
        for j, segs in enumerate(self.segs):
            if j in self.split_vars[k]:
                boxes = [b + ((si, sg[1], sg[2]),) for b in boxes for si, sg in enumerate(segs)]
            else:  # not split: its whole range as one ball (the component does not depend on it)
                boxes = [b + (self._whole(j, (0, segs[0][1], segs[0][2])),) for b in boxes]
        return boxes

    def component(self, k: int, deadline: float, max_work: int, max_boxes: int) -> dict:
        """Branch and bound on component k. Heap entries (rank, -volume, n, box, evaluated): rank 1 for boxes
        certified within tolerance (or inside one), split only after every undecided box (rank 0)."""
        heap, counter, total = [], 0, 0.0
        for b in self._initial(k):
            v = self.volume(b, k)
            total += v
            heapq.heappush(heap, (0, -v, counter, b, False))
            counter += 1
        done = {"exact": 0.0, "infeasible": 0.0}
        decided = dict.fromkeys(ENCLOSURES, 0)
        tol_open = 0.0  # volume of the open boxes of rank 1
        stuck = []  # undecided boxes that cannot be split (no variable to split): (rank, volume)
        n_boxes, refuting, smallest_gap, stopped_by = 0, None, None, None
        work0 = self.work
        check_at = work0 + max_work // 4
        while heap:
            if self.work - work0 >= max_work or n_boxes >= max_boxes:
                stopped_by = "work budget"
                break
            if time.perf_counter() > deadline:
                stopped_by = "wall-clock cap"
                break
            if check_at is not None and self.work >= check_at:
                # a quarter of the work spent without certifying a thousandth: the rest will not finish it
                if sum(done.values()) + tol_open < 1e-3 * total:
                    stopped_by = "no progress"
                    break
                check_at = None
            rank, negv, _, box, evaluated = heapq.heappop(heap)
            tol_open -= -negv if rank else 0.0
            if not evaluated:
                n_boxes += 1
                res, how = self.evaluate(box, k)
                if res == "refutes":
                    refuting = box
                    break
                if res in ("exact", "infeasible"):
                    done[res] += -negv
                    decided[how] += 1
                    smallest_gap = self._smallest_gap(box, smallest_gap)
                    continue
                if res == "certified":  # not done: split once every undecided box is
                    heapq.heappush(heap, (1, negv, counter, box, True))
                    counter += 1
                    tol_open += -negv
                    continue
            if not self.split_vars[k]:
                stuck.append((rank, -negv))
                continue
            for child in self.split(box, k):
                v = self.volume(child, k)
                heapq.heappush(heap, (rank, -v, counter, child, False))
                counter += 1
                tol_open += v if rank else 0.0
        total = total or 1.0
        certified = refuting is None and not heap and not stuck
        within = refuting is None and all(e[0] == 1 for e in heap) and all(rk == 1 for rk, _ in stuck)
        tol_open = max(0.0, tol_open) + sum(v for rk, v in stuck if rk == 1)
        # no box left open: the whole domain, not a sum of volumes rounded to 1 - 3e-16
        exact_fraction = 1.0 if certified else min(1.0, sum(done.values()) / total)
        return {"component": k, "certified": certified, "certified_within_tolerance": within, "stopped_by": stopped_by,
                "fraction": 1.0 if within else min(1.0, (sum(done.values()) + tol_open) / total),
                "exact_fraction": exact_fraction, "decided_by": decided,
                "boxes": n_boxes, "work": self.work - work0, "open_boxes": len(heap) + len(stuck),
                "open_within_tolerance": sum(e[0] == 1 for e in heap) + sum(rk == 1 for rk, _ in stuck),
                "refuting_box": refuting, "smallest_gap": smallest_gap,
                "variables": [self.names[j] for j in self.split_vars[k]],
                "frozen": [self.names[j] for j in sorted(self.frozen[k])],
                "piecewise_constant": [self.names[j] for j in sorted(self.jumpy[k])]}

    def _smallest_gap(self, box, smallest):
        for j, (si, lo, hi) in enumerate(box):
            if self.seg(j, si)[0].startswith("layer"):
                smallest = lo if smallest is None else min(smallest, lo)
        return smallest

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


def _percent(f: float) -> str:
    """f as a percentage, rounded down, with the digits that keep it below 100 unless f is 1 (99.93, 99.9997)."""
    if f >= 1.0:
        return "100"
    for digits in range(2, 13):
        v = math.floor(100 * f * 10**digits) / 10**digits
        if v < 100.0:
            return f"{v:.{digits}f}"
    return f"{100 * f:.12f}"


def _run_components(pv: _Prover, settings: ProofSettings, t0: float) -> tuple[list, tuple | None]:
    comps, refuting, used, used_boxes = [], None, 0, 0
    for k in range(pv.m):
        left = pv.m - k
        deadline = time.perf_counter() + max(0.0, (settings.seconds - (time.perf_counter() - t0)) / left)
        c = pv.component(k, deadline, (settings.max_work - used) // left, (settings.max_boxes - used_boxes) // left)
        used += c["work"]
        used_boxes += c["boxes"]
        comps.append(c)
        if c["refuting_box"] is not None:
            refuting = (c["refuting_box"], k)
            break
    return comps, refuting


def prove_inequality(claim, settings: ProofSettings | None = None, constants=None) -> dict:
    """Branch and bound over the claim's whole stated domain; the certificate (or what is left of it).

    ``certified``: sup(lhs - rhs) <= 0 (for ``<=``; sup(rhs - lhs) for ``>=``) on every box of the domain.
    ``certified_within_tolerance``: every box satisfies at least sup r <= inf(atol + rtol |scale|), the claim as
    the double-precision verifier states it; true but ``certified`` false is not a proof (``reason`` says so).
    """
    settings = settings or ProofSettings()
    t0 = time.perf_counter()
    info = {"method": "ball arithmetic branch and bound (python-flint arb; natural, mean-value, monotone and "
                      "taylor enclosures)", "certified": False}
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
    comps, refuting = _run_components(pv, settings, t0)
    missing = pv.m - len(comps)
    gaps = [c["smallest_gap"] for c in comps if c["smallest_gap"] is not None]
    exact = not missing and refuting is None and all(c["certified"] for c in comps)
    within = not missing and refuting is None and all(c["certified_within_tolerance"] for c in comps)
    info.update(
        attempted=True,
        certified_within_tolerance=within,
        tolerance={"atol": float(claim.atol), "rtol": float(claim.rtol)},
        boxes=sum(c["boxes"] for c in comps),
        work=sum(c["work"] for c in comps),
        open_boxes=sum(c["open_boxes"] for c in comps),
        seconds=round(time.perf_counter() - t0, 3),
        certified_fraction=max(0.0, 1.0 - sum(1.0 - c["fraction"] for c in comps) - missing),
        exact_fraction=max(0.0, 1.0 - sum(1.0 - c["exact_fraction"] for c in comps) - missing),
        decided_by={e: sum(c["decided_by"][e] for c in comps) for e in ENCLOSURES},
        mean_value_form=pv.exact is not None,
        smallest_gap_certified=min(gaps) if gaps else None,
        precision_bits=settings.bits,
        components=[{k: v for k, v in c.items() if k != "refuting_box"} for c in comps],
        reproducible=True,  # False below when the wall clock, not the work budget, ended it
    )
    why = sorted({c.get("stopped_by") for c in comps if c.get("stopped_by")})
    info["reproducible"] = "wall-clock cap" not in why
    if refuting is not None:
        box, k = refuting
        info["refuting_box"] = {"component": int(k), "box": _box_record(pv, box)}
        info["reason"] = "a box on which every point violates the claim"
    elif exact:
        info["certified"] = True
        gap_vars = [v.gap for v in claim.domain.variables if v.gap > 0]
        info["covers"] = "the whole stated domain" + (
            f", open bounds down to gap coordinate {min(gap_vars):g}" if gap_vars else "")
    elif within:
        side = "lhs - rhs" if claim.sense == "<=" else "rhs - lhs"
        info["reason"] = (f"certified within atol {claim.atol:g}, rtol {claim.rtol:g} on every box; exactly "
                          f"(sup({side}) <= 0) on {_percent(info['exact_fraction'])} % of the domain: not a proof "
                          f"({info['open_boxes']} {'box' if info['open_boxes'] == 1 else 'boxes'} certified only within "
                          f"tolerance when the budget ended; stopped by: {', '.join(why) or 'boxes that cannot be split'})")
    else:
        info["reason"] = (f"budget exhausted ({settings.max_work:.3g} instruction evaluations" + (f", {settings.seconds:g} s cap" if
                          "wall-clock cap" in why else "") + f"; stopped by: {', '.join(why) or 'boxes that cannot be split'}) with "
                          f"{info['open_boxes']} {'box' if info['open_boxes'] == 1 else 'boxes'} undecided")
    return info


def _box_record(pv: _Prover, box) -> list:
    out = []
    for j, (si, lo, hi) in enumerate(box):
        seg = pv.seg(j, si)
        out.append({"coordinate": "gap" if seg[0].startswith("layer") else "x", "side": seg[0], "lo": lo, "hi": hi})
    return out
