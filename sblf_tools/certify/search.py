"""Branch and bound on batches of boxes: a sign condition on a sublevel-set region, and a certified maximum.

Both work on a box of y (``certify.problem.Layout``) intersected with a band of the Lyapunov function,
``{level_lo <= V(y) <= level_hi}``: a box whose enclosure of V misses the band is dropped. Enclosures are the
intersection of the natural interval extension and the mean-value form

    f(B) in f(m) + sum_j df/dy_j(B) (B_j - m_j),      m the box's midpoint (d_c at 0),

both from :mod:`certify.intervals` (outward rounded, end points of transcendental functions from arb). The
mean-value form is what makes a Lyapunov derivative provable at all: the law cancels the plant's forces,
M alpha1_dot and the reference terms, and only the form's second-order error survives the cancellation.
A box is split in two along the coordinate with the largest ``width x |df/dy_j|`` (d_c, which enters
linearly, never). Boxes are processed breadth first in fixed batches, so the work (boxes) is reproducible.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..verify.tape import Tape
from .intervals import IntervalArithmetic, Iv, evaluate

__all__ = ["Band", "Budget", "SignResult", "MaxResult", "prove_negative", "certified_max"]

SHELL_WITNESS = 1e-3
BATCH = 16384  # boxes per tape pass: numpy's per-call overhead amortised, memory ~100 MB


@dataclass(frozen=True)
class Band:
    """The region {level_lo <= V <= level_hi} within the box [lo, hi] of y (``split``: the coordinates that may
    be split)."""

    lo: np.ndarray
    hi: np.ndarray
    level_lo: float
    level_hi: float
    split: tuple


@dataclass(frozen=True)
class Budget:
    boxes: int = 2_000_000
    seconds: float = 600.0


@dataclass
class SignResult:
    """sup f < 0 on the band: ``status`` proved / failed (a point of the band with f >= 0) / budget."""

    status: str
    boxes: int
    seconds: float
    worst_upper: float  # the largest enclosure upper bound among the undecided boxes at the end (-inf: none)
    witness: dict | None = None  # failed: the point y, its f enclosure and V
    certified_upper: float = -np.inf  # proved: the largest upper bound of f over the certified boxes
    depth: int = 0
    by_time: bool = False  # the wall-clock cap, not the box count, ended it: not reproducible


@dataclass
class MaxResult:
    """sup_{band} |f_k| <= upper, attained >= lower (a point of the band)."""

    upper: float
    lower: float
    argmax: list
    boxes: int
    seconds: float
    converged: bool
    per_output: list = field(default_factory=list)
    by_time: bool = False


def _enclose(value: Tape, grad: Tape, lo: np.ndarray, hi: np.ndarray, n_out: int, mid_d_zero: slice | None):
    """(f_lo, f_hi, contributions) for N boxes (lo, hi: (size, N)); f = the first n_out outputs of ``value``,
    ``grad`` stacks [f; df/dy column-major (n_out x size)]; contributions (n_out, size, N) = |df/dy_j| x width_j.
    Every operation of the mean-value sum is an outward-rounded interval operation."""
    size, N = lo.shape
    mid = 0.5 * (lo + hi)
    if mid_d_zero is not None:
        mid[mid_d_zero] = 0.0
    with np.errstate(all="ignore"):
        g_lo, g_hi = evaluate(grad, lo, hi)
        m_lo, m_hi = evaluate(value, mid, mid)
        ar = IntervalArithmetic()
        J = Iv(g_lo[n_out:].reshape(size, n_out, N).transpose(1, 0, 2),
               g_hi[n_out:].reshape(size, n_out, N).transpose(1, 0, 2))  # (n_out, size, N)
        offset = ar.sub(Iv(lo, hi), Iv(mid, mid))
        terms = ar.mul(J, Iv(offset.lo[None], offset.hi[None]))
        mv = Iv(m_lo[:n_out], m_hi[:n_out])
        for j in range(size):
            mv = ar.add(mv, Iv(terms.lo[:, j], terms.hi[:, j]))
        f_lo = np.maximum(g_lo[:n_out], np.where(np.isnan(mv.lo), -np.inf, mv.lo))
        f_hi = np.minimum(g_hi[:n_out], np.where(np.isnan(mv.hi), np.inf, mv.hi))
        contrib = np.maximum(np.abs(J.lo), np.abs(J.hi)) * (hi - lo)[None]
    f_lo = np.where(np.isnan(f_lo), -np.inf, f_lo)
    f_hi = np.where(np.isnan(f_hi), np.inf, f_hi)
    return f_lo, f_hi, np.where(np.isnan(contrib), np.inf, contrib)


def _split(lo: np.ndarray, hi: np.ndarray, contrib: np.ndarray, split: tuple):
    """Children of every box (columns): halve the split coordinate with the largest contribution (widest
    relative to the root when the contributions are not finite)."""
    sp = np.asarray(split)
    c = contrib[sp]
    widths = (hi - lo)[sp]
    c = np.where(np.isfinite(c).all(axis=0, keepdims=True), c, widths)
    j = sp[np.argmax(c, axis=0)]
    cols = np.arange(lo.shape[1])
    m = 0.5 * (lo[j, cols] + hi[j, cols])
    lo2, hi2 = lo.copy(), hi.copy()
    hi_left = hi.copy()
    hi_left[j, cols] = m
    lo2[j, cols] = m
    return np.concatenate([lo, lo2], axis=1), np.concatenate([hi_left, hi2], axis=1)


def _in_band(shell_v: Tape, shell_g: Tape, lo, hi, band: Band, d_slice):
    v_lo, v_hi, _ = _enclose(shell_v, shell_g, lo, hi, 1, d_slice)
    return (v_hi[0] >= band.level_lo) & (v_lo[0] <= band.level_hi), v_lo[0], v_hi[0]


def prove_negative(f_value: Tape, f_grad: Tape, V_value: Tape, V_grad: Tape, band: Band, budget: Budget,
                   d_slice: slice | None = None, worst_d=None) -> SignResult:
    """Prove sup f < 0 on the band, or find a point of it where f >= 0.

    ``worst_d(y_points) -> y_points``: sets the d_c coordinates of midpoints to the worst case (the sign of
    df/dd there), so that a failing point is a point of the band with an admissible disturbance."""
    t0 = time.perf_counter()
    lo, hi = band.lo[:, None].astype(float), band.hi[:, None].astype(float)
    boxes, depth, worst_upper, certified_upper = 0, 0, -np.inf, -np.inf
    while lo.shape[1]:
        if boxes >= budget.boxes or time.perf_counter() - t0 > budget.seconds:
            worst_upper = max(worst_upper, float(np.max(_enclose(f_value, f_grad, lo[:, :BATCH], hi[:, :BATCH], 1,
                                                                 d_slice)[1])))
            return SignResult("budget", boxes, time.perf_counter() - t0, worst_upper, depth=depth,
                              by_time=boxes < budget.boxes)
        take_lo, take_hi = lo[:, :BATCH], hi[:, :BATCH]
        lo, hi = lo[:, BATCH:], hi[:, BATCH:]
        boxes += take_lo.shape[1]
        keep, _, _ = _in_band(V_value, V_grad, take_lo, take_hi, band, d_slice)
        take_lo, take_hi = take_lo[:, keep], take_hi[:, keep]
        if not take_lo.shape[1]:
            continue
        f_lo, f_hi, contrib = _enclose(f_value, f_grad, take_lo, take_hi, 1, d_slice)
        done = f_hi[0] < 0
        if done.any():
            certified_upper = max(certified_upper, float(f_hi[0][done].max()))
        open_lo, open_hi, open_c = take_lo[:, ~done], take_hi[:, ~done], contrib[0][:, ~done]
        if open_lo.shape[1]:
            witness = _failing_point(f_value, V_value, open_lo, open_hi, band, d_slice, worst_d)
            if witness is not None:
                return SignResult("failed", boxes, time.perf_counter() - t0, float(np.max(f_hi[0][~done])),
                                  witness=witness, depth=depth)
            c_lo, c_hi = _split(open_lo, open_hi, open_c, band.split)
            lo, hi = np.concatenate([lo, c_lo], axis=1), np.concatenate([hi, c_hi], axis=1)
            depth += 1
    return SignResult("proved", boxes, time.perf_counter() - t0, -np.inf, certified_upper=certified_upper, depth=depth)


def _failing_point(f_value: Tape, V_value: Tape, lo, hi, band: Band, d_slice, worst_d) -> dict | None:
    """A midpoint of an undecided box that lies certainly in the band and has f >= 0 there (with the worst
    admissible d_c), if there is one; small boxes only (the midpoint of a big box says little)."""
    mid = 0.5 * (lo + hi)
    if d_slice is not None:
        mid[d_slice] = 0.0
    if worst_d is not None:
        mid = worst_d(mid)
    with np.errstate(all="ignore"):
        v_lo, v_hi = evaluate(V_value, mid, mid)
        f_lo, f_hi = evaluate(f_value, mid, mid)
    # a shell has no interior: a midpoint within SHELL_WITNESS (relative) of the level counts, and the record
    # gives its V, so the margin reads "dV/dt > 0 at V = ... (that close to V_bar)"
    tol = SHELL_WITNESS * max(abs(band.level_hi), 1e-300) if band.level_lo == band.level_hi else 0.0
    inside = (v_lo[0] >= band.level_lo - tol) & (v_hi[0] <= band.level_hi + tol)
    bad = inside & (f_lo[0] >= 0)
    if not bad.any():
        return None
    k = int(np.argmax(np.where(bad, f_lo[0], -np.inf)))
    return {"y": [float(v) for v in mid[:, k]], "f_lower": float(f_lo[0][k]), "f_upper": float(f_hi[0][k]),
            "V": [float(v_lo[0][k]), float(v_hi[0][k])]}


def certified_max(f_value: Tape, f_grad: Tape, n_out: int, V_value: Tape, V_grad: Tape, band: Band,
                  budget: Budget, d_slice: slice | None = None, rel_tol: float = 0.02) -> list[MaxResult]:
    """sup |f_k| over the band, for each output k: an upper bound by enclosures and a lower bound attained at
    a point of the band; boxes whose upper bound is below the best attained value are pruned."""
    out = []
    for k in range(n_out):
        out.append(_max_one(f_value, f_grad, n_out, k, V_value, V_grad, band, budget, d_slice, rel_tol))
    return out


def _max_one(f_value, f_grad, n_out, k, V_value, V_grad, band, budget, d_slice, rel_tol) -> MaxResult:
    t0 = time.perf_counter()
    lo, hi = band.lo[:, None].astype(float), band.hi[:, None].astype(float)
    best, arg, boxes = 0.0, None, 0
    uppers = np.empty(0)
    while lo.shape[1]:
        take_lo, take_hi = lo[:, :BATCH], hi[:, :BATCH]
        lo, hi = lo[:, BATCH:], hi[:, BATCH:]
        boxes += take_lo.shape[1]
        keep, v_lo, v_hi = _in_band(V_value, V_grad, take_lo, take_hi, band, d_slice)
        take_lo, take_hi = take_lo[:, keep], take_hi[:, keep]
        if not take_lo.shape[1]:
            continue
        f_lo, f_hi, contrib = _enclose(f_value, f_grad, take_lo, take_hi, n_out, d_slice)
        up = np.maximum(np.abs(f_lo[k]), np.abs(f_hi[k]))
        mid = 0.5 * (take_lo + take_hi)
        if d_slice is not None:
            mid[d_slice] = 0.0
        with np.errstate(all="ignore"):
            mv_lo, mv_hi = evaluate(V_value, mid, mid)
            fm_lo, fm_hi = evaluate(f_value, mid, mid)
        inside = (mv_lo[0] >= band.level_lo) & (mv_hi[0] <= band.level_hi)
        attained = np.where(inside, np.minimum(np.abs(fm_lo[k]), np.abs(fm_hi[k])), -np.inf)
        attained = np.where((fm_lo[k] <= 0) & (fm_hi[k] >= 0), 0.0, attained)
        j = int(np.argmax(attained))
        if attained[j] > best:
            best, arg = float(attained[j]), [float(v) for v in mid[:, j]]
        open_ = up > best * (1 + rel_tol)
        uppers = np.concatenate([uppers, up[~open_]])
        if boxes >= budget.boxes or time.perf_counter() - t0 > budget.seconds:
            upper = float(max(np.max(up, initial=0.0), np.max(uppers, initial=0.0), best))
            # the boxes still queued are covered by their parents' bounds (kept in ``pending``)
            return MaxResult(max(upper, _pending_upper(f_value, f_grad, n_out, k, lo, hi, d_slice)), best, arg,
                             boxes, time.perf_counter() - t0, False, by_time=boxes < budget.boxes)
        if open_.any():
            c_lo, c_hi = _split(take_lo[:, open_], take_hi[:, open_], contrib[k][:, open_], band.split)
            lo, hi = np.concatenate([lo, c_lo], axis=1), np.concatenate([hi, c_hi], axis=1)
    upper = float(max(np.max(uppers, initial=0.0), best))
    return MaxResult(upper, best, arg, boxes, time.perf_counter() - t0, True)


def _pending_upper(f_value, f_grad, n_out, k, lo, hi, d_slice) -> float:
    if not lo.shape[1]:
        return 0.0
    worst = 0.0
    for s in range(0, lo.shape[1], BATCH):
        f_lo, f_hi, _ = _enclose(f_value, f_grad, lo[:, s:s + BATCH], hi[:, s:s + BATCH], n_out, d_slice)
        worst = max(worst, float(np.max(np.maximum(np.abs(f_lo[k]), np.abs(f_hi[k])))))
    return worst
