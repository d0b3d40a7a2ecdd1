"""The second method behind a certificate: closed-loop runs from the certified set under admissible disturbances.

Every run starts in the initial set (Sobol points, plus the point where V(0) is largest) and is driven by a
disturbance with |d_c,i(t)| <= d_max_i: a quarter of the runs by the worst case for the certificate's argument,
d_c = d_max sign(dV/dd) (the disturbance that maximises dV/dt at every instant), the rest by
d_c,i = b_i + a_i sin(w_i t + phi_i) with |b_i| + |a_i| <= d_max_i. All runs advance in lockstep with the
classical RK4 at a fixed step (one mapped CasADi call per stage). Each step checks, against the certificate:
V <= V_bar, |z1_i| < Nb_i and |tau_i| <= tau_bound_i. A run that breaks one of them is integrated again by
scipy's DOP853 (rtol 1e-10) with the same disturbance; the record says whether the reference run confirms it.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp
from scipy.stats import qmc

from ..design.closed_loop import saturate
from ..design.derive import Design
from ..design.uncertain_loop import plant_v_dot
from .plant_box import PlantBox
from .sets import CertifySet

__all__ = ["montecarlo_check", "loop_functions"]

ADVERSARIAL_SHARE = 0.25
V_SLACK = 1e-9  # relative: rounding of V itself along a run
REFERENCE_RTOL = 1e-10
REFERENCE_MAX_EVALS = 1_000_000  # per re-check: right-hand sides (a count, so the record is the same everywhere)


def loop_functions(design: Design, gamma: np.ndarray | None = None, box: PlantBox | None = None) -> dict:
    """(t, x, d) Functions of the closed loop with the added disturbance, x = [eta; v] (and W_hat for an adaptive
    law, whose V is Theorem 3.2's V2 + sum_i |W_hat_i|^2 / (2 gamma_i), ``gamma`` per axis; and with a plant box
    the run's coefficients as constant states, the plant perturbed under the nominal controller)."""
    plant = design.plant
    d = ca.SX.sym("d_c", design.n_axes)
    tau_applied = saturate(design.tau, design.tau_max)
    if box is None:
        x = ca.vertcat(design.eta, design.v, design.W)
        Minv_d = ca.DM(np.linalg.inv(plant.M)) @ d if plant.M_is_constant else ca.solve(plant.M_expr, d)
        x_dot = ca.vertcat(plant.eta_dot(), plant.v_dot(tau_applied) + Minv_d, design.W_dot)
        M_inv = ca.DM(np.linalg.inv(plant.M)) if plant.M_is_constant else ca.inv(plant.M_expr)
    else:
        x = ca.vertcat(design.eta, design.v, design.W, box.symbols)
        q, v, t = box.q(), design.v, design.t
        zero = ca.SX.zeros(design.n_axes, 1)
        Minv_d = plant_v_dot(design, q, v, t, d) - plant_v_dot(design, q, v, t, zero)  # linear in the force
        x_dot = ca.vertcat(plant.eta_dot(), plant_v_dot(design, q, v, t, tau_applied + d), design.W_dot,
                           ca.SX.zeros(box.size, 1))
        M_inv = ca.jacobian(Minv_d, d)
    V = design.V2
    if design.W.shape[0]:
        nodes, start = design.rbf.nodes, 0
        for i, k in enumerate(nodes):
            V = V + ca.sumsqr(design.W[start:start + k]) / (2.0 * float(gamma[i]))
            start += k
    g = ca.jacobian(V, design.v) @ M_inv
    t = design.t
    n_extra = design.W.shape[0] + (0 if box is None else box.size)
    return {
        "x_dot": ca.Function("mc_x_dot", [t, x, d], [x_dot], {"cse": True}),
        "d_input": ca.Function("mc_d_input", [t, x, d], [ca.vertcat(ca.SX.zeros(design.n_axes, 1), Minv_d,
                                                                     ca.SX.zeros(n_extra, 1))]),
        "worst": ca.Function("mc_dV_dd", [t, x], [g.T], {"cse": True}),
        "monitor": ca.Function("mc_monitor", [t, x], [V, ca.fabs(design.z1) / ca.DM(design.Nb), design.tau],
                               {"cse": True}),
        "V": ca.Function("mc_V", [t, x], [V], {"cse": True}),
        "start": ca.Function("mc_start", [t, design.eta], [design.alpha1]),
        "eta_d": ca.Function("mc_eta_d", [t], [ca.substitute(design.reference.eta_d, design.reference.t, t)]),
    }


def _initial_points(cset: CertifySet, runs: int, seed: int, worst_point) -> np.ndarray:
    lo = np.concatenate([cset.z1_lo, cset.z2_lo])
    hi = np.concatenate([cset.z1_hi, cset.z2_hi])
    m = max(0, runs - 1)
    pts = np.empty((0, lo.size))
    if m:
        sob = qmc.Sobol(d=lo.size, scramble=True, seed=seed).random_base2(int(np.ceil(np.log2(m))))[:m]
        pts = lo + (hi - lo) * sob
    if worst_point is not None:
        pts = np.vstack([np.asarray(worst_point, dtype=float)[None, :], pts])
    return pts[:runs]


def _disturbances(runs: int, d_max: np.ndarray, seed: int) -> dict:
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
    n = d_max.size
    n_adv = int(round(ADVERSARIAL_SHARE * runs)) if np.any(d_max > 0) else 0
    share = rng.uniform(-1, 1, size=(runs, n))
    bias = share * d_max
    amp = (1 - np.abs(share)) * d_max * rng.uniform(0, 1, size=(runs, n))
    return {"adversarial": np.arange(runs) < n_adv, "bias": bias, "amplitude": amp,
            "frequency": rng.uniform(0.1, 5.0, size=(runs, n)), "phase": rng.uniform(0, 2 * np.pi, size=(runs, n))}


def _d_at(t: float, X: np.ndarray, dist: dict, d_max: np.ndarray, worst_fn) -> np.ndarray:
    d = dist["bias"] + dist["amplitude"] * np.sin(dist["frequency"] * t + dist["phase"])
    adv = dist["adversarial"]
    if adv.any():
        g = np.asarray(worst_fn(t, X[:, adv]), dtype=float)
        d[adv] = (d_max[:, None] * np.sign(g)).T
    return d.T  # (n, runs)


def montecarlo_check(design: Design, cset: CertifySet, level: float | None, tau_bound: np.ndarray | None,
                     horizon: float, dt: float, worst_point=None, runs: int | None = None,
                     gamma: np.ndarray | None = None, nominal=None, box: PlantBox | None = None) -> dict:
    """Runs from the set; the record of what each check found (see the module docstring). Without a level and
    a torque bound (no certificate) the runs only look for a barrier crossing. ``nominal``: the compiled closed loop's
    evaluator (``sim.reference_rhs``: rhs and monitor at d_c = 0) (the disturbance is added as [0; M^-1 d_c; 0]); default the CasADi VM."""
    n_axes = design.n_axes
    level = np.inf if level is None else float(level)
    tau_bound = np.full(n_axes, np.inf) if tau_bound is None else np.asarray(tau_bound, dtype=float)
    t0 = time.perf_counter()
    runs = int(cset.montecarlo_runs if runs is None else runs)
    if runs == 0:
        return {"n": 0, "note": "montecarlo_runs = 0: no second method"}
    fns = loop_functions(design, gamma, box)
    n = design.n_axes
    d_max = np.asarray(cset.d_max, dtype=float)
    one_point = (np.array_equal(cset.z1_lo, cset.z1_hi) and np.array_equal(cset.z2_lo, cset.z2_hi)
                 and not np.any(d_max > 0) and box is None)
    if one_point:  # every run would be the same run: the set is one state and d_c = 0
        runs = 1
    pts = _initial_points(cset, runs, cset.seed, worst_point)
    runs = pts.shape[0]
    dist = _disturbances(runs, d_max, cset.seed)
    eta_d0 = np.asarray(fns["eta_d"](0.0), dtype=float).ravel()
    eta0 = eta_d0[:, None] + pts[:, :n].T
    alpha0 = np.asarray(fns["start"].map(runs)(0.0, eta0), dtype=float)
    plants = (np.zeros((0, runs)) if box is None
              else box.draw(np.random.default_rng(np.random.SeedSequence(cset.seed, spawn_key=(11,))), runs))
    X = np.vstack([eta0, alpha0 + pts[:, n:].T, np.zeros((design.W.shape[0], runs)), plants])  # W_hat(0) = 0
    X_init = X.copy()
    f = fns["x_dot"].map(runs)
    rhs_label = "CasADi VM"
    if nominal is not None:
        f, rhs_label = _with_nominal(fns, nominal, runs, X), nominal.name
    worst = fns["worst"].map(int(dist["adversarial"].sum())) if dist["adversarial"].any() else None
    mon = fns["monitor"].map(runs)
    steps = int(np.ceil(horizon / dt))
    max_V = np.zeros(runs)
    max_ratio = np.zeros((n, runs))
    max_tau = np.zeros((n, runs))
    first_break = np.full(runs, -1.0)
    alive = np.ones(runs, dtype=bool)

    def rhs(t, X):
        return np.asarray(f(t, X, _d_at(t, X, dist, d_max, worst)), dtype=float)

    def monitor(t, X):
        V, ratio, tau = (np.asarray(v, dtype=float) for v in mon(t, X))
        return V.ravel(), ratio, tau

    if nominal is not None:  # ratio and tau from the compiled loop's monitor (the law's NN costs ~0.5 ms in the VM)
        V_map = fns["V"].map(runs)

        def monitor(t, X):  # noqa: F811
            parts = [nominal.monitor(t, X[:, j]) for j in range(X.shape[1])]
            ratio = np.column_stack([p[1] for p in parts])
            tau = np.column_stack([p[2] for p in parts])
            return np.asarray(V_map(t, X), dtype=float).ravel(), ratio, tau

    V, ratio, tau = monitor(0.0, X)
    for k in range(steps + 1):
        t = k * dt
        if k:
            k1 = rhs(t - dt, X)
            k2 = rhs(t - dt / 2, X + dt / 2 * k1)
            k3 = rhs(t - dt / 2, X + dt / 2 * k2)
            k4 = rhs(t, X + dt * k3)
            X = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            V, ratio, tau = monitor(t, X)
        ok = np.isfinite(V) & (ratio < 1).all(axis=0)
        max_V = np.where(alive, np.fmax(max_V, np.where(np.isfinite(V), V, np.inf)), max_V)
        max_ratio = np.where(alive, np.fmax(max_ratio, ratio), max_ratio)
        max_tau = np.where(alive, np.fmax(max_tau, np.abs(tau)), max_tau)
        broke = alive & (~ok | (V > level * (1 + V_SLACK)) | (np.abs(tau) > tau_bound[:, None]).any(axis=0))
        first_break[broke & (first_break < 0)] = t
        alive &= ok
        if not alive.any():
            break
    breaks = np.flatnonzero(first_break >= 0)
    rechecks = [_recheck(fns, X_init[:, j], dist, int(j), d_max, level, tau_bound, horizon, nominal)
                for j in breaks[:5]]
    return {
        "n": runs,
        "kept": int(((max_ratio < 1).all(axis=0) & np.isfinite(max_V)).sum()),
        "inside_level": int((max_V <= level * (1 + V_SLACK)).sum()),
        "max_V_over_level": float(np.max(max_V) / level) if np.isfinite(level) else None,
        "max_tau_over_bound": float(np.max(max_tau / tau_bound[:, None])) if np.isfinite(tau_bound).all() else None,
        "max_tau_over_bound_per_axis": ([float(v) for v in (max_tau / tau_bound[:, None]).max(axis=1)]
                                        if np.isfinite(tau_bound).all() else None),
        "peak_abs_tau": [float(v) for v in max_tau.max(axis=1)],
        "max_z1_over_Nb": [float(v) for v in max_ratio.max(axis=1)],
        "broken_runs": [int(j) for j in breaks],
        "crossed_runs": [int(j) for j in np.flatnonzero(~(max_ratio < 1).all(axis=0))],
        "initial_states": {int(j): {"z1_0": [float(v) for v in pts[j, :n_axes]], "z2_0": [float(v) for v in pts[j, n_axes:]]}
                           for j in breaks[:5]},
        "disturbances": {int(j): _disturbance_record(dist, int(j)) for j in breaks[:5]},
        "plants": (None if box is None else {"coefficients": list(box.names), "corners": min(runs // 2, 2 ** box.size),
                                             "broken_runs": {int(j): [float(v) for v in plants[:, j]]
                                                             for j in breaks[:5]}}),
        "rechecks": rechecks,
        "adversarial_runs": int(dist["adversarial"].sum()),
        "note": "the set is one state and d_c = 0: one run is every run" if one_point else None,
        "integrator": f"RK4, fixed step dt = {dt:g} s, lockstep over the runs ({rhs_label})",
        "horizon_s": float(horizon),
        "disturbance": "a quarter of the runs d_c = d_max sign(dV/dd); the others d_c = b + a sin(w t + phi), "
                       "|b| + |a| <= d_max, w in [0.1, 5] rad/s",
        "seed": int(cset.seed),
        "seconds": round(time.perf_counter() - t0, 3),
    }


def _disturbance_record(dist: dict, j: int) -> dict:
    if dist["adversarial"][j]:
        return {"kind": "d_max sign(dV/dd)"}
    return {"kind": "b + a sin(w t + phi)", **{k: [float(v) for v in dist[k][j]] for k in
                                              ("bias", "amplitude", "frequency", "phase")}}


def _with_nominal(fns, nominal, runs: int, X: np.ndarray):
    """x_dot(t, X, D) of the runs from the compiled loop: nominal(t, x) + [0; M^-1 d; 0], checked against the
    CasADi graph at the initial states (the same vector field, or the VM is used)."""
    rhs = nominal.rhs
    add_d = fns["d_input"].map(runs)

    def f(t, X, D):
        base = np.column_stack([rhs(t, X[:, j]) for j in range(X.shape[1])])
        return base + np.asarray(add_d(t, X, D), dtype=float)

    D0 = np.zeros((fns["d_input"].size1_in(2), runs))
    ref = np.asarray(fns["x_dot"].map(runs)(0.0, X, D0), dtype=float)
    got = f(0.0, X, D0)
    if not np.allclose(got, ref, rtol=1e-9, atol=1e-9 * max(1.0, float(np.abs(ref).max()))):
        raise RuntimeError("the compiled closed loop and the certificate's CasADi graph disagree at the initial "
                           f"states (max difference {float(np.abs(got - ref).max()):.3g}): not the same design")
    return f


class _OutOfTime(Exception):
    """A re-check used REFERENCE_MAX_EVALS right-hand sides."""


def _recheck(fns, x0, dist, j, d_max, level, tau_bound, horizon, nominal=None) -> dict:
    """Run j again with DOP853 (rtol 1e-10) and the same disturbance: does the break persist?"""
    xdot, worst, mon = fns["x_dot"], fns["worst"], fns["monitor"]
    if nominal is not None:
        rhs_c, add_d, V_fn = nominal.rhs, fns["d_input"], fns["V"]

        def xdot(t, x, d):  # noqa: F811 - the compiled loop, as in the lockstep runs
            return rhs_c(t, np.asarray(x, dtype=float).ravel()) + np.asarray(add_d(t, x, d), dtype=float).ravel()

        def mon(t, x):  # noqa: F811 - ratio and tau compiled, V from its (cheap) graph
            _, ratio, tau = nominal.monitor(t, np.asarray(x, dtype=float).ravel())
            return float(V_fn(t, x)), ratio, tau
    adversarial = bool(dist["adversarial"][j])

    def d_of(t, x):
        if adversarial:
            return d_max * np.sign(np.asarray(worst(t, x), dtype=float).ravel())
        return dist["bias"][j] + dist["amplitude"][j] * np.sin(dist["frequency"][j] * t + dist["phase"][j])

    reached = [0.0, 0]

    def fun(t, x):
        reached[1] += 1
        if reached[1] > REFERENCE_MAX_EVALS:  # the re-check's budget (a stiff adaptive loop can take DOP853 hours)
            raise _OutOfTime
        reached[0] = max(reached[0], float(t))
        return np.asarray(xdot(t, x, d_of(t, x)), dtype=float).ravel()

    def level_event(t, x):
        v = float(mon(t, x)[0])
        return v - level * (1 + V_SLACK) if np.isfinite(level) else -1.0

    def barrier_event(t, x):
        return 1.0 - float(np.max(np.asarray(mon(t, x)[1], dtype=float)))

    level_event.terminal = bool(np.isfinite(level))
    barrier_event.terminal = True
    try:
        sol = solve_ivp(fun, (0.0, horizon), np.asarray(x0, dtype=float), method="DOP853", rtol=REFERENCE_RTOL,
                        atol=1e-12, events=[level_event, barrier_event], max_step=0.05)
    except _OutOfTime:
        return {"run": int(j), "method": f"DOP853 rtol {REFERENCE_RTOL:g}",
                "status": f"budget of {REFERENCE_MAX_EVALS} evaluations reached at t = {reached[0]:.6g} s: undecided",
                "left_level_at": None, "reached_barrier_at": None, "max_tau_over_bound": None,
                "adversarial": adversarial, "confirmed": False, "trajectory": {"t": np.zeros(0), "x": np.zeros((0, 0))}}
    tau_peak = max((float(np.max(np.abs(np.asarray(mon(t, x)[2], dtype=float)) / tau_bound))
                    for t, x in zip(sol.t, sol.y.T)), default=0.0) if np.isfinite(tau_bound).all() else 0.0
    return {"run": int(j), "method": f"DOP853 rtol {REFERENCE_RTOL:g}", "status": sol.message,
            "left_level_at": float(sol.t_events[0][0]) if len(sol.t_events[0]) else None,
            "reached_barrier_at": float(sol.t_events[1][0]) if len(sol.t_events[1]) else None,
            "max_tau_over_bound": tau_peak, "adversarial": adversarial,
            "confirmed": bool(len(sol.t_events[0]) or len(sol.t_events[1]) or tau_peak > 1.0),
            "trajectory": {"t": sol.t, "x": sol.y.T}}
