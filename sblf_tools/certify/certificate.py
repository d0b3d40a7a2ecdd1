"""The sublevel-set certificate of a model-based law: level, invariance, ultimate level, bounds, verdict.

The argument (the standard one, every step decided by :mod:`certify.search`):

1. V_0 = sup V over the initial set at t = 0 (an upper bound by branch and bound).
2. A level V_bar >= V_0 with dV/dt < 0 on the shell {V = V_bar}, for every t of the range and every
   |d_c| <= d_max (levels V_0, 2 V_0, 4 V_0, ... are tried). Then no solution from the set reaches V_bar:
   {V <= V_bar} is invariant, and since V1 -> inf at the barrier, |z1_i| <= Nb_i sqrt(1 - exp(-2 V_bar)) < Nb_i.
3. The ultimate level V_inf: the smallest V_u of V_bar / 4^k with dV/dt < 0 on the whole band
   {V_u <= V <= V_bar}: every solution enters {V <= V_u} within (V_bar - V_u) / c, c = -sup dV/dt on the band,
   and stays there.
4. Certified bounds over {V <= V_bar} and the time range: |z1_i|, |z2_i| (from the level), |eta_i| and the
   commanded |tau_i| (branch and bound on the set itself: the actuator requirement).

Times: the range covers all t when it is a whole period of the reference (``certify.period``); otherwise the
certificate says which times it covers. The closed loop must have solutions on the set: the model-based laws
are locally Lipschitz inside the barrier (no pseudo-inverse, no switching), which the record checks on the
tape of tau.
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np
from flint import arb

from ..design.derive import Design
from ..util.errors import UsageError
from ..verify.balls import upper as arb_upper
from ..verify.tape import tape_of
from .intervals import evaluate
from .period import reference_period
from .plant_box import plant_box
from .problem import CertificateFunctions, certificate_functions
from .search import Band, Budget, certified_max, prove_negative
from .sets import CertifySet

__all__ = ["certify_model_based", "level_box", "z1_bound_of_level", "time_range", "shell_box", "worst_d_setter",
           "margin_record", "hypotheses", "axes_record", "finite_or_none", "LEVEL_FACTORS", "ULTIMATE_STEPS"]

LEVEL_FACTORS = tuple(2.0**k for k in range(0, 11))  # V_bar / V_0 tried, in order
ULTIMATE_STEPS = 8  # V_u = V_bar / 4^k, k = 1..8
TAU_REL_TOL = 0.05
TAU_BOXES = 150_000  # per axis: a count, not a time, so that the bound is the same on every machine  # the torque bound's branch and bound stops when sup <= 1.05 x the largest value attained
# the torque bound stays in the time coordinate: on the corrected vessel law (z1 frac 0.5, z2 0.1, d 1, 1, 0.1) it
# gave tighter bounds within the same budget than signal coordinates with eta_d_ddot (13 dimensions instead of 7)
DISTURBANCE_STEPS = 6  # bisection steps of the disturbance margin (a factor 2^-6 in the scale)
DISTURBANCE_BOXES = 200_000
_NON_SMOOTH = frozenset({"sign", "lt", "le", "eq", "ne", "if_else_zero", "fmin", "fmax"})


def z1_bound_of_level(Nb: np.ndarray, level: float) -> np.ndarray:
    """max |z1_i| over {V1 <= level} for V1 = sum_i 1/2 log(Nb_i^2 / (Nb_i^2 - z1_i^2)): Nb_i sqrt(1 - e^-2 level),
    rounded up (arb)."""
    out = np.empty(len(Nb))
    for i, nb in enumerate(Nb):
        out[i] = arb_upper(arb(float(nb)) * (-(arb(-2.0) * arb(float(level))).expm1()).sqrt())
    return out


def _z2_bound_of_level(design: Design, level: float, eta_box) -> np.ndarray:
    """max |z2_i| over {1/2 z2^T M z2 <= level}: sqrt(2 level (M^-1)_ii) for a constant M, rounded up; for
    M(eta), sqrt(2 level / lambda) with lambda a Gershgorin lower bound of lambda_min(M) over the eta box."""
    plant = design.plant
    if plant.M_is_constant:
        Minv = np.linalg.inv(plant.M)
        diag = np.maximum(np.diag(Minv), 0.0) * (1 + 1e-12)
        return np.array([arb_upper((arb(2.0) * arb(float(level)) * arb(float(m))).sqrt()) for m in diag])
    fn = ca.Function("cert_M", [plant.eta], [ca.reshape(plant.M_expr, -1, 1)])
    lo, hi = evaluate(tape_of(fn), eta_box[0][:, None], eta_box[1][:, None])
    n = design.n_axes
    Mlo, Mhi = lo[:, 0].reshape(n, n, order="F"), hi[:, 0].reshape(n, n, order="F")
    off = np.maximum(np.abs(Mlo), np.abs(Mhi))
    lam = min(Mlo[i, i] - sum(off[i, j] for j in range(n) if j != i) for i in range(n))
    if not lam > 0:
        raise UsageError(f"M(eta) is not certified positive definite over eta in {eta_box[0]} .. {eta_box[1]} "
                         f"(Gershgorin bound {lam:g}); valid: a plant whose M(eta) is SPD on the set")
    return np.full(n, arb_upper((arb(2.0) * arb(float(level)) / arb(float(lam))).sqrt()))


def time_range(design: Design, cset: CertifySet, t_final: float) -> tuple[tuple, str, dict]:
    """(t_range, what it covers, the reference's period record): one whole period of a periodic reference
    covers all t >= 0; otherwise the stated range or [0, t_final]."""
    period = reference_period(design.reference.eta_d, design.reference.t)
    if cset.t_range is not None:
        return cset.t_range, "the stated range", period
    if period["period"] is not None:
        return (0.0, float(period["period"])), "all t >= 0 (one whole period of the reference)", period
    return (0.0, float(t_final)), f"t in [0, {t_final:g}] s only (the reference is not periodic)", period


def level_box(F: CertificateFunctions, design: Design, level: float, t_range, d_max) -> tuple[np.ndarray, np.ndarray]:
    """The box of y that holds {V <= level} x [t_range] x [-d_max, d_max]."""
    lay = F.layout
    Nb = np.asarray(design.Nb, dtype=float)
    rho = z1_bound_of_level(Nb, level)
    eta_d_bound = _eta_d_sup(F, t_range)
    zeta = _z2_bound_of_level(design, level, (-(eta_d_bound + rho), eta_d_bound + rho))
    lo = np.concatenate([-rho, -zeta, [t_range[0]], -np.asarray(d_max, dtype=float)])
    hi = np.concatenate([rho, zeta, [t_range[1]], np.asarray(d_max, dtype=float)])
    assert lo.size == lay.size
    return lo, hi


def _eta_d_sup(F: CertificateFunctions, t_range) -> np.ndarray:
    """sup_t |eta_d,i(t)| over the range: an upper bound from 4096 subintervals (the reference is smooth)."""
    edges = np.linspace(t_range[0], t_range[1], 4097)
    lo, hi = evaluate(tape_of(F.eta_d), edges[None, :-1], edges[None, 1:])
    return np.maximum(np.abs(lo), np.abs(hi)).max(axis=1)


def _shell_or_band(S, band, budget, worst_d):
    tp = S.tapes
    return prove_negative(tp["Vdot"], tp["Vdot_grad"], tp["V"], tp["V_grad"], band, budget, S.d, worst_d)


def worst_d_setter(S, d_max: np.ndarray):
    """Midpoints of failing boxes get the worst admissible disturbance, d_i = d_max_i sign(d(dV/dt)/dd_i)."""
    grad_tape = S.tapes["Vdot_grad"]

    def setter(points: np.ndarray) -> np.ndarray:
        lo, hi = evaluate(grad_tape, points, points)
        g = 0.5 * (lo + hi)[1:].reshape(S.size, 1, -1)[:, 0, :]  # d(dV/dt)/dy at the points
        out = points.copy()
        out[S.d] = np.asarray(d_max)[:, None] * np.sign(g[S.d])
        return out

    return setter


def shell_box(S, F, design, level, t_range, d_max):
    lo_t, hi_t = level_box(F, design, level, t_range, d_max)
    lay = F.layout
    return S.box(hi_t[lay.z1], hi_t[lay.z2], np.asarray(d_max, dtype=float))


def _invariant_level(S, F, design, V0, t_range, d_max, budget, worst_d, account, note):
    """The first level V_0 x 2^k whose shell has dV/dt < 0: (level, its result, the levels tried, the margin of
    the last failure); level None when none closes before the shell reaches the barrier."""
    Nb = np.asarray(design.Nb, dtype=float)
    tried, margin = [], None
    for factor in LEVEL_FACTORS:
        L = V0 * factor
        if np.any(z1_bound_of_level(Nb, L) >= Nb * (1 - 1e-12)):
            break
        lo, hi = shell_box(S, F, design, L, t_range, d_max)
        res = _shell_or_band(S, Band(lo, hi, L, L, S.split), budget, worst_d)
        account(f"dV/dt < 0 on {{V = {L:.6g}}}", res)
        tried.append({"level": L, "status": res.status, "boxes": res.boxes, "worst_upper": finite_or_none(res.worst_upper)})
        note(f"shell V = {L:.6g}: {res.status} ({res.boxes} boxes, {res.seconds:.1f} s)")
        if res.status == "proved":
            return L, res, tried, None
        if margin is None or res.status == "failed":
            margin = margin_record(res, L, S.names)
    return None, None, tried, margin


def _largest_disturbance(S, F, design, level, t_range, d_max, worst_d, lo, hi, account) -> dict:
    """The largest s (bisection, DISTURBANCE_STEPS steps, DISTURBANCE_BOXES boxes each) with dV/dt < 0 on the shell
    {V = level} for every |d_c| <= s d_max; ``hi`` None: doubled from ``lo`` until it fails (at most 2^10)."""
    budget = Budget(DISTURBANCE_BOXES, 3600.0)
    status_at: dict = {}

    def closes(scale: float) -> bool:
        box_lo, box_hi = shell_box(S, F, design, level, t_range, scale * d_max)
        res = _shell_or_band(S, Band(box_lo, box_hi, level, level, S.split), budget, worst_d)
        account(f"dV/dt < 0 on {{V = {level:.6g}}} with d_max x {scale:.6g}", res)
        status_at[scale] = res.status
        return res.status == "proved"

    if hi is None:
        hi = max(lo, 1.0) * 2
        while closes(hi) and hi < 2**10:
            lo, hi = hi, 2 * hi
    for _ in range(DISTURBANCE_STEPS):
        mid = 0.5 * (lo + hi)
        if closes(mid):
            lo = mid
        else:
            hi = mid
    how = {"failed": "fails (a point with dV/dt >= 0)", "budget": f"is undecided within {DISTURBANCE_BOXES} boxes"}
    # lo > 0: a scale shown to close (the caller's lo = 1 is the certified d_max itself); lo = 0 was never tested
    text = (f"at V_bar = {level:.6g} the shell condition closes for |d_c| <= {lo:.4g} d_max and "
            f"{how.get(status_at.get(hi), 'is not shown')} for {hi:.4g} d_max" if lo > 0 else
            f"at V_bar = {level:.6g} the shell condition does not close for any disturbance scale tried, down to "
            f"{hi:.4g} d_max ({how.get(status_at.get(hi), 'not shown')} there)")
    return {"level": level, "scale_closes": lo if lo > 0 else None, "scale_fails_or_undecided": hi,
            "status_above": status_at.get(hi), "d_max_closes": [float(v) for v in lo * d_max] if lo > 0 else None,
            "text": text}


def _ultimate_level(S, F, design, level, shell, t_range, d_max, budget, worst_d, account, note):
    """The smallest V_bar / 4^k (k <= ULTIMATE_STEPS) whose band up to V_bar has dV/dt < 0, its decay rate, the
    tries."""
    ultimate, rate, tries = level, float(-shell.certified_upper), []
    lo, hi = shell_box(S, F, design, level, t_range, d_max)
    small = Budget(max(1, budget.boxes // 4), budget.seconds / 4)
    for k in range(1, ULTIMATE_STEPS + 1):
        Vu = level / 4.0**k
        res = _shell_or_band(S, Band(lo, hi, Vu, level, S.split), small, worst_d)
        account(f"dV/dt < 0 on {{{Vu:.6g} <= V <= {level:.6g}}}", res)
        tries.append({"level": Vu, "status": res.status, "boxes": res.boxes})
        note(f"band [{Vu:.6g}, {level:.6g}]: {res.status} ({res.boxes} boxes, {res.seconds:.1f} s)")
        if res.status != "proved":
            break
        ultimate, rate = Vu, float(-res.certified_upper)
    return ultimate, rate, tries


def certify_model_based(design: Design, cset: CertifySet, t_final: float, Nc1: np.ndarray | None = None,
                        progress=None) -> dict:
    """The certificate record of a model-based ``design`` on ``cset`` (see the module docstring)."""
    if design.Nb is None or design.barrier_kind != "log":
        raise UsageError(f"design {design.name} ({design.law}/{design.variant}): barrier '{design.barrier_kind}', "
                         "constraint " + ("symmetric constant" if design.Nb is not None else "not constant symmetric")
                         + "; valid here: the log-type SBLF of eq. (8) with a constant symmetric bound")
    note = progress or (lambda msg: None)
    t_start = time.perf_counter()
    axes = tuple(design.axis_names)
    Nb = np.asarray(design.Nb, dtype=float)
    t_range, covers, period = time_range(design, cset, t_final)
    box = plant_box(design, cset.param_box)
    F = certificate_functions(design, t_range, box)
    lay, tp, S = F.layout, F.tapes, F.shell
    budget = Budget(cset.budget_boxes, cset.budget_seconds)
    d_max = np.asarray(cset.d_max, dtype=float)
    d_slice = lay.d
    work = {"boxes": 0, "seconds": 0.0, "conditions": []}

    def account(name, res):
        work["boxes"] += int(res.boxes)
        work["conditions"].append({"condition": name, "status": getattr(res, "status", "bound"),
                                   "boxes": int(res.boxes), "seconds": round(res.seconds, 3),
                                   "ended_by_time": bool(res.by_time)})
        work["reproducible"] = work.get("reproducible", True) and not res.by_time

    # 1. the initial level
    lo0 = np.concatenate([cset.z1_lo, cset.z2_lo, [0.0], np.zeros(lay.n)])
    hi0 = np.concatenate([cset.z1_hi, cset.z2_hi, [0.0], np.zeros(lay.n)])
    band0 = Band(lo0, hi0, -np.inf, np.inf, tuple(range(2 * lay.n)))
    v0 = certified_max(tp["V"], tp["V_grad"], 1, tp["V"], tp["V_grad"], band0, budget, None, rel_tol=1e-2)[0]
    account("V_0 = sup V over the initial set at t = 0", v0)
    V0 = float(v0.upper)
    note(f"initial level V_0 <= {V0:.6g} ({v0.boxes} boxes)")
    if not V0 > 0:
        V0 = 1e-12
    worst_d = worst_d_setter(S, d_max)
    # 2. the invariant level
    level, shell, tried, margin = _invariant_level(S, F, design, V0, t_range, d_max, budget, worst_d, account, note)
    record = {
        "argument": "sublevel set of V = V2 (eq. (14)); dV/dt along the closed loop as built with an added "
                    "disturbance d_c, in the form of 'derivative' (its identity certificate: equal to AD of V along "
                    "the loop)",
        "covers": covers, "t_range": list(t_range), "reference_period": period,
        "arithmetic": "interval arithmetic on IEEE doubles, outward rounded; sin, cos, exp, log by argument "
                      "reduction and series with remainder and rounding bounds (certify.elementary); mean-value form "
                      "with AD (or exact) gradients",
        "hypotheses": hypotheses(F),
        "plant_box": None if box is None else box.record(),
        "initial_level": V0, "levels_tried": tried,
        "initial_argmax": None if v0.argmax is None else [float(v) for v in v0.argmax[:2 * lay.n]],
        "derivative": S.record(),
    }
    if level is None:
        record.update({"verdict": "not-proved", "level": None, "ultimate_level": None, "margin": margin})
        if np.any(d_max > 0):  # what would close it: the largest disturbance for which the initial level's shell closes
            margin["would_close"] = _largest_disturbance(S, F, design, V0, t_range, d_max, worst_d, 0.0, 1.0, account)
        work["seconds"] = round(time.perf_counter() - t_start, 3)
        record["work"] = work
        return record
    # 3. the ultimate level
    ultimate, ultimate_rate, ultimate_tries = _ultimate_level(S, F, design, level, shell, t_range, d_max, budget,
                                                              worst_d, account, note)
    # 4. bounds over {V <= V_bar}
    lo, hi = level_box(F, design, level, t_range, d_max)
    band = Band(lo, hi, -np.inf, level, tuple(lay.split))
    tau_budget = Budget(min(budget.boxes, TAU_BOXES), budget.seconds)
    tau = certified_max(tp["tau"], tp["tau_grad"], lay.n, tp["V"], tp["V_grad"], band, tau_budget, d_slice,
                        rel_tol=TAU_REL_TOL)
    for k, r in enumerate(tau):
        account(f"sup |tau_{axes[k]}| over {{V <= V_bar}}", r)
    eta = certified_max(tp["eta"], tp["eta_grad"], lay.n, tp["V"], tp["V_grad"], band, budget, d_slice)
    for k, r in enumerate(eta):
        account(f"sup |eta_{axes[k]}| over {{V <= V_bar}}", r)
    z1_bound = z1_bound_of_level(Nb, level)
    record.update({
        "verdict": "proved",
        "level": level,
        "ultimate_level": ultimate,
        "ultimate_decay_rate": ultimate_rate,
        "ultimate_time_bound": (level - ultimate) / ultimate_rate if ultimate < level and ultimate_rate > 0 else 0.0,
        "ultimate_levels_tried": ultimate_tries,
        "z1_bound": axes_record(axes, z1_bound),
        "z1_bound_over_Nb": axes_record(axes, z1_bound / Nb),
        "z1_ultimate_bound": axes_record(axes, z1_bound_of_level(Nb, ultimate)),
        "z2_bound": axes_record(axes, hi[lay.z2]),
        "eta_bound": axes_record(axes, [r.upper for r in eta]),
        "eta_attained": axes_record(axes, [r.lower for r in eta]),
        "tau_bound": axes_record(axes, [r.upper for r in tau]),
        "tau_attained": axes_record(axes, [r.lower for r in tau]),
        "tau_converged": all(r.converged for r in tau),
        "tau_coordinates": "time coordinate",
        "margin": None,
        "decay_rate_on_shell": float(-shell.certified_upper),
    })
    if np.any(d_max > 0):  # how much larger a disturbance the same level still takes
        record["disturbance_margin"] = _largest_disturbance(S, F, design, level, t_range, d_max, worst_d, 1.0, None,
                                                            account)
    if Nc1 is not None:
        record["eta_constraint"] = axes_record(axes, Nc1)
        record["eta_kept"] = bool(all(r.upper < c for r, c in zip(eta, Nc1)))
    work["seconds"] = round(time.perf_counter() - t_start, 3)
    record["work"] = work
    return record


def axes_record(axes, values) -> dict:
    return {a: float(v) for a, v in zip(axes, values)}


def finite_or_none(x):
    return float(x) if x is not None and math.isfinite(x) else None


def margin_record(res, level, names) -> dict:
    out = {"condition": f"dV/dt < 0 on the shell V = {level:.6g}", "status": res.status,
           "worst_enclosure_upper": finite_or_none(res.worst_upper)}
    if res.witness is not None:
        y = res.witness["y"]
        out["at"] = {k: v for k, v in zip(names, y)}
        out["dV/dt_at_point"] = [res.witness["f_lower"], res.witness["f_upper"]]
        out["V_at_point"] = res.witness["V"]
        out["text"] = (f"dV/dt on the shell at V_bar = {level:.6g} is at least {res.witness['f_lower']:.3g} at "
                       + ", ".join(f"{k} = {v:.4g}" for k, v in zip(names, y)))
    elif res.status == "budget":
        out["text"] = (f"the box budget ended the check at V_bar = {level:.6g} with undecided boxes "
                       f"(sup dV/dt enclosure <= {res.worst_upper:.3g})")
    return out


def hypotheses(F: CertificateFunctions) -> dict:
    ops = set(F.tapes["tau"].ops) | set(F.shell.tapes["Vdot"].ops)
    rough = sorted(ops & _NON_SMOOTH)
    return {
        "locally_lipschitz": not rough,
        "text": ("the closed loop is built from smooth operations and |.| (Lipschitz): solutions exist and are unique "
                 "while they stay in the set" if not rough else
                 f"the law uses {', '.join(rough)}: the vector field may switch; solutions are taken in the "
                 "Caratheodory sense and the certificate holds along every one of them"),
    }
