"""The trajectory method: claims evaluated along simulated closed loops, and trajectory claims decided by verdict classes."""

from __future__ import annotations

import dataclasses
import math
import time

import casadi as ca
import numpy as np

from ..codegen import compiler_available
from ..design.closed_loop import build_closed_loop
from ..design.prepared import Prepared
from ..paper.config import Scenario
from ..run import run
from ..sim.simulate import CasadiBackend
from .claims import Claim, TrajectoryClaim
from .context import Context, Settings
from .domains import as_column
from .results import ClaimResult, Worst, finite_or_none, result_line
from .sampling import sample_domain

__all__ = []


class _RecordingBackend:
    """Wraps a backend and keeps every stored full state (the simulator keeps only eta, v, |W|)."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.k: list = []
        self.x: list = []

    def advance(self, k0, x0, n, dt, store_every, stop_on_barrier, limit):
        ch = self.inner.advance(k0, x0, n, dt, store_every, stop_on_barrier, limit)
        self.k.append(ch.k_store)
        self.x.append(ch.x_store)
        return ch


def _fast_backend() -> str:
    """The right-hand side for the reference integrator: compiled C where a compiler exists (~40x the VM)."""
    return "c" if compiler_available() else "casadi"


def simulate_design(design, scenario: Scenario, horizon: float, eta0=None, v0=None, dt: float | None = None,
                    config: dict | None = None, cache: dict | None = None, store_all: bool = True,
                    integrator: str = "fixed"):
    """Simulate ``design``'s closed loop with the package's simulator (``run.run``, CasADi backend).

    Returns (result, prep, t, X) with every stored full state ``X`` (rows) at times ``t``.
    """
    dt = scenario.dt if dt is None else dt
    key = (id(design), float(horizon), float(dt), None if eta0 is None else tuple(np.round(eta0, 15)),
           None if v0 is None else tuple(np.round(v0, 15)), integrator)
    if cache is not None and key in cache:
        return cache[key]
    eta0 = scenario.eta0 if eta0 is None else np.asarray(eta0, float)
    v0 = scenario.v0 if v0 is None else np.asarray(v0, float)
    sc = dataclasses.replace(scenario, t_final=float(horizon), dt=float(dt), store_every=1, eta0=eta0, v0=v0)
    loop = build_closed_loop(design)
    prep = Prepared(config or {}, sc, design.law, design.variant, loop)
    if integrator == "reference":  # error-controlled solution; rows on the store grid, no full record
        sc = dataclasses.replace(sc, store_every=max(1, int(round(0.01 / sc.dt))))
        prep = Prepared(config or {}, sc, design.law, design.variant, loop)
        result, _ = run(prep, backend=_fast_backend(), integrator="reference")
        out = (result, prep, result.arrays["t"], None)
        if cache is not None:
            cache[key] = out
        return out
    backend = _RecordingBackend(CasadiBackend(loop, sc.method))
    result, _ = run(prep, backend=backend, recheck_backend=_fast_backend())
    x0 = prep.x0()
    ks = np.concatenate([np.array([0])] + [k for k in backend.k if len(k)])
    X = np.vstack([x0[None, :]] + [x for x in backend.x if len(x)])
    out = (result, prep, ks * sc.dt, X)
    if cache is not None:
        cache[key] = out
    return out


def trajectory_check(claim: Claim, ctx: Context, settings: Settings) -> dict:
    al = claim.along
    t0 = time.perf_counter()
    horizon = al.horizon or settings.horizon
    result, prep, ts, X = simulate_design(al.design, al.scenario, horizon, config=ctx.config, cache=ctx.trajectories)
    d = al.design
    state_syms = [d.t, ca.vertcat(d.eta, d.v, d.W)]
    coords = []
    for var in claim.domain.variables:
        if var.at_state is not None:
            coords.append(ca.SX(var.at_state))
        else:
            coords.append(ca.SX(as_column(al.fixed[var.name], var.size, f"{claim.label()} fixed '{var.name}'")))
    G = ca.Function("sblf_verify_coords", state_syms, [ca.vertcat(*coords)], ["t", "x"], ["coords"])
    n = X.shape[0]
    C = np.asarray(G.map(n, "thread", settings.threads)(ts[None, :], X.T), dtype=float)
    ok = np.isfinite(C).all(axis=0)
    ev = claim.evaluate(C, settings.threads)
    r, viol, tol = claim.residual(ev)
    feasible = np.ones(n, dtype=bool)
    if ev["assume"].shape[0]:
        feasible = (ev["assume"] >= 0).all(axis=0)
    # states outside an open bound (e.g. the step that crossed the barrier) are outside the domain of
    # definition of the sides: excluded, and counted
    inside = np.ones(n, dtype=bool)
    i = 0
    for var in claim.domain.variables:
        if var.gap > 0:
            c = C[i : i + var.size]
            inside &= ((c > var.lo[:, None]) & (c < var.hi[:, None])).all(axis=0)
        i += var.size
    finite = np.isfinite(ev["lhs"]).all(axis=0) & np.isfinite(ev["rhs"]).all(axis=0)
    use = ok & feasible & inside & finite
    rel = np.where(use[None, :], viol / tol, -np.inf)
    worst = Worst()
    worst.update(rel, viol, tol, ev["lhs"], ev["rhs"], C, "trajectory")
    info: dict = {
        "method": "trajectory",
        "law": d.law,
        "variant": d.variant,
        "points": int(use.sum()),
        "excluded": {"outside_open_bounds": int((~inside).sum()), "non_finite_sides": int((inside & ~finite).sum()),
                     "outside_assumptions": int((~feasible).sum())},
        "horizon_s": float(horizon),
        "dt_s": float(al.scenario.dt),
        "simulation": result.status,
        "simulation_message": result.message,
        "fixed": {k: (np.asarray(v).tolist() if np.asarray(v).size <= 6 else f"{np.asarray(v).size} values")
                  for k, v in al.fixed.items()},
        "worst_relative": finite_or_none(worst.rel),
        "worst_violation": finite_or_none(worst.viol),
        "found_violation": bool(worst.rel > 1.0),
    }
    if al.note:
        info["note"] = al.note
    if al.V is not None and claim.n_out == 1:
        Vexpr = claim.domain.apply(al.V)
        FV = ca.Function("sblf_verify_V", [claim.domain.x], [Vexpr])
        V = np.asarray(FV.map(n, "thread", settings.threads)(C), dtype=float).ravel()
        h = float(al.scenario.dt)
        lhs = ev["lhs"][0]
        idx = np.arange(2, n - 3)  # central differences with h and 2h; the last stored steps excluded
        if idx.size:
            Dh = (V[idx + 1] - V[idx - 1]) / (2 * h)
            D2h = (V[idx + 2] - V[idx - 2]) / (4 * h)
            good = np.isfinite(Dh) & np.isfinite(D2h) & np.isfinite(lhs[idx]) & use[idx]
            idx, Dh, D2h = idx[good], Dh[good], D2h[good]
            fd_tol = np.abs(Dh - D2h) + 1e-6 * (1 + np.abs(lhs[idx]))
            err = np.abs(lhs[idx] - Dh)
            q = err / fd_tol
            j = int(np.argmax(q)) if q.size else 0
            info["fd_check"] = {
                "what": "symbolic V_dot (the claim's lhs) vs central difference of V(t) along the stored states",
                "points": int(idx.size),
                "max_abs_error": finite_or_none(err.max()) if err.size else None,
                "max_error_over_allowance": finite_or_none(q.max()) if q.size else None,
                "allowance": "|D_h - D_2h| + 1e-6 (1 + |V_dot|) (Richardson estimate of the FD error)",
                "at_t": finite_or_none(ts[idx[j]]) if q.size else None,
                "consistent": bool(q.size == 0 or q.max() <= 1.0),
                "max_rel_error": finite_or_none(np.max(err / (1e-12 + np.abs(Dh) + np.abs(lhs[idx])))) if err.size else None,
            }
            # the claim with the finite difference in place of the symbolic lhs (independent of AD)
            rhs = ev["rhs"][0][idx]
            rfd = (Dh - rhs) if claim.sense == "<=" else (rhs - Dh)
            vfd = np.abs(rfd) if claim.kind == "identity" else rfd
            tfd = tol[0][idx] + fd_tol
            relfd = vfd / tfd
            if relfd.size:
                k = int(np.argmax(relfd))
                info["fd_claim"] = {"worst_relative": finite_or_none(relfd[k]), "worst_violation": finite_or_none(vfd[k]), "at_t": finite_or_none(ts[idx[k]]),
                                    "found_violation": bool(relfd[k] > 1.0)}
    info["seconds"] = round(time.perf_counter() - t0, 3)
    return {"info": info, "worst": worst}


def verify_trajectory_claim(claim: TrajectoryClaim, ctx: Context, settings: Settings, log) -> ClaimResult:
    t_start = time.perf_counter()
    dom = claim.initial
    m = max(0, int(math.ceil(math.log2(max(1, settings.ic_samples if claim.samples is None else claim.samples)))))
    n_main = settings.ic_samples if claim.samples is None else claim.samples
    groups = sample_domain(dom, dataclasses.replace(settings, shell_log2=m, pin_n=1), log2=m, seed_offset=17)
    points: list[tuple[str, np.ndarray]] = []
    for gname, X in groups.items():
        take = X.shape[1] if gname.startswith("pin:") else (n_main if gname == "main" else max(1, n_main // 2))
        for j in range(min(take, X.shape[1])):
            points.append((gname, X[:, j]))
    points.sort(key=lambda p: not p[0].startswith("pin:"))  # pinned (e.g. the paper's) first
    uniq: list = []
    for g, x in points:
        if not any(np.array_equal(x, y) for _, y in uniq):
            uniq.append((g, x))
    points = uniq
    runs = []
    worst = None
    for gname, x in points:
        pt = {v.name: x[i : i + v.size] for v, i in zip(dom.variables, np.cumsum([0] + [v.size for v in dom.variables]))}
        eta0, v0 = claim.initial_state(pt)
        t0 = time.perf_counter()
        result, prep, _, _ = simulate_design(claim.design, claim.scenario, claim.horizon, eta0=eta0, v0=v0,
                                             config=ctx.config, cache=ctx.trajectories, integrator=claim.integrator)
        meas = claim.measure(result, prep)
        viol = meas["lhs"] - meas["rhs"]
        cls = meas.get("class")
        if cls is not None:  # decided by the verdict class (re-checked), not by a fixed-step number
            failed = cls in ("crossed", "diverged", "nonfinite")
        else:
            failed = viol >= 0 if claim.strict else viol > 0
        rec = {"group": gname, "class": cls, "initial": {k: [float(a) for a in np.ravel(v)] for k, v in pt.items()},
               "eta0": [float(a) for a in eta0], "v0": [float(a) for a in v0], "lhs": finite_or_none(meas["lhs"]),
               "rhs": finite_or_none(meas["rhs"]), "violation": finite_or_none(viol), "fails": bool(failed), "info": meas.get("info", {}),
               "seconds": round(time.perf_counter() - t0, 3)}
        runs.append(rec)
        # decisive run: the first failing one (pins first, e.g. the paper's initial condition); else the closest
        if worst is None or (failed and not worst["fails"]) or (not failed and not worst["fails"] and viol > worst["violation_raw"]):
            worst = dict(rec, violation_raw=viol, point=pt, eta0_arr=eta0, v0_arr=v0)
    max_viol = max((r["violation"] for r in runs if r["violation"] is not None), default=None)
    refine = []
    if worst is not None and worst["fails"]:
        t_cross = worst["info"].get("first_violation_t") or claim.horizon
        for r in claim.refine:
            dt = claim.scenario.dt / r
            t0 = time.perf_counter()
            result, prep, _, _ = simulate_design(claim.design, claim.scenario, min(claim.horizon, 1.05 * t_cross + 10 * claim.scenario.dt),
                                                 eta0=worst["eta0_arr"], v0=worst["v0_arr"], dt=dt, config=ctx.config,
                                                 cache=ctx.trajectories)
            meas = claim.measure(result, prep)
            refine.append({"dt_s": dt, "lhs": finite_or_none(meas["lhs"]), "first_violation_t": meas["info"].get("first_violation_t"),
                           "info": meas.get("info", {}), "seconds": round(time.perf_counter() - t0, 3)})
    n_fail = sum(r["fails"] for r in runs)
    n_unresolved = sum(r.get("class") == "unresolved" for r in runs)
    if n_fail:
        ts = [r["info"].get("first_violation_t") for r in runs if r["fails"]]
        ts = [t for t in ts if t is not None]
    methods = [
        {"method": "sampling:sobol", "what": "initial conditions (Sobol over the domain, shells, pins); one simulation each",
         "points": len(runs), "violations": n_fail, "unresolved": n_unresolved, "runs": runs,
         "earliest_crossing_t": (min(ts) if n_fail and ts else None)},
        {"method": "optimizer", "ran": False,
         "reason": "maximising over initial conditions needs a derivative through a full closed-loop simulation "
                   "(1542 states for the NN law); out of the time budget -- the worst sampled run is reported instead"},
        {"method": "trajectory", "what": "package simulator (sblf_tools.run, CasADi backend, fixed step; every run "
                                         "that stops re-checked by the error-controlled reference integrator)",
         "horizon_s": claim.horizon, "dt_s": claim.scenario.dt, "refinement": refine},
    ]
    if worst is not None and worst["fails"]:
        verdict, detail = "refuted", "a crossing the reference integrator confirms"
        cex = {"point": {k: [float(a) for a in np.ravel(v)] for k, v in worst["point"].items()},
               "eta0": worst["eta0"], "v0": worst["v0"], "lhs": worst["lhs"], "rhs": worst["rhs"],
               "violation": worst["violation"], "method": "trajectory", "group": worst["group"], "info": worst["info"],
               "refinement": refine}
        decided = "trajectory"
    elif n_unresolved:
        verdict, cex, detail = "not-refuted", None, "undecided: runs end in integration breakdowns"
        decided = (f"trajectory: {n_unresolved} of {len(runs)} runs end in an integration breakdown (unresolved), "
                   f"none crosses")
    else:
        verdict, cex, decided = "not-refuted", None, "trajectory (all sampled initial conditions)"
        detail = "no sampled run violates it"
    margin = None
    if worst is not None and verdict == "not-refuted" and not n_unresolved:
        margin = {"value": finite_or_none(-worst["violation_raw"]), "where": worst["initial"], "group": worst["group"]}
    res = ClaimResult(claim=claim, verdict=verdict, worst_violation=max_viol,
                      counterexample=cex, samples=len(runs), optimizer_starts=0, methods=methods,
                      seconds=time.perf_counter() - t_start, decided_by=decided, margin=margin,
                      violation_set=None, notes=_trajectory_notes(claim, worst, refine), detail=detail)
    if log:
        log(result_line(res))
    return res


def _trajectory_notes(claim, worst, refine) -> list:
    if worst is None or not worst["fails"]:
        return []
    info = worst["info"]
    notes = [f"the decisive run (first failing; pinned initial conditions first) ends {info.get('class')}: "
             f"{info.get('reference_message') or info.get('message', '')}"]
    if refine:
        ts = [info.get("first_violation_t")] + [r.get("first_violation_t") for r in refine]
        dts = [claim.scenario.dt] + [r["dt_s"] for r in refine]
        notes.append("crossing time vs step: " + ", ".join(f"dt = {d:g} s: t = {t}" for d, t in zip(dts, ts)))
    if "max_V2_inside" in info:
        v2max = info["max_V2_inside"]
        gap = float(np.min(claim.design.Nb)) * math.exp(-2 * v2max) / 2
        notes.append(
            f"V2 = V1 + z2^T M z2 / 2 stays bounded up to the crossing (max {v2max:.4g}, last inside "
            f"{info.get('V2_last_inside', float('nan')):.4g}; V1 last inside {info.get('V1_last_inside', float('nan')):.4g}). "
            f"A bounded V2 keeps the exact solution at a gap >= ~Nb e^(-2 V2) ~ {gap:.2g} from the barrier, held by a "
            f"control that grows like 1/gap; no fixed-step double-precision realisation resolves that, so the "
            f"crossing is what every implementation of the law does, while the exact-arithmetic solution is not "
            f"shown to cross"
        )
    return notes
