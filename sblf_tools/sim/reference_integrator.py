"""Error-controlled reference integration of the closed loop, with event location and breakdown detection.

Why this exists: next to a barrier the SBLF closed loop is extremely stiff (terms in 1/(Nb_i^2 - z1_i^2)),
and a fixed-step RK4 run can step *across* a barrier that the exact solution only grazes. A verdict about
the system, not about the integrator, needs a solution whose local error is controlled.

How (measured on the paper's 1542-state adaptive loop, 2-core VM; benchmarks/bench_reference.py):
scipy's OdeSolver classes are stepped one accepted step at a time, over the closed loop's right-hand
side evaluated by the compiled library (``sblf_eval_monitor``, ~30 us per call from Python) or, without a
C compiler, by the CasADi VM (~0.5 ms). DOP853 (explicit, order 8, rtol 1e-10) is the default: it reaches
the printed law's psi graze (t = 0.8746 s) in ~0.4 s and its breakdown at t = 1.5315 s in ~1.9 s of wall
time (1159 steps, 21.6k evaluations); Radau (~65 s) and BDF (~10 s), given the exact sparse CasADi
Jacobian (13k non-zeros), reach the same breakdown time to 2.5e-9 relative and serve as cross-checks.
CVODES with a dense Jacobian did not reach 1.6 s within 5 minutes (CASADI-NOTES), so it is not used.

What it decides, at every accepted step [t_old, t_new] (gap_i = 1 - |z1_i|/Nb_i, z1 = eta - eta_d; for a
general constraint gap_i = 1 - ratio_i with the loop's own ``z1_ratio``):
- **barrier contact** (gap = 0) located as an event on the solver's dense output (root of
  Nb_i^2 - z1_i^2, or of 1 - ratio_i, by brentq): terminal for the barrier laws (the SBLF is undefined
  beyond), recorded for the quadratic laws;
- **closest approach** per axis: the smallest gap over the step, refined between sample points of the
  dense output (bounded scalar minimisation), with its time;
- **integration breakdown** as its own stop reason (``unresolved``): the solver fails (step below the
  spacing of doubles), the step falls below ``min_step`` x max(1, |t|), the run stalls (``stall_steps``
  accepted steps advancing t by less than ``stall_span``), or ``max_steps`` is exhausted; with the time,
  the gaps and the torque at the last accepted state;
- **divergence** (|x| > divergence limit) and **non-finite** states at accepted steps.
Rows are stored on the fixed grid t = j * store_dt (dense output) plus *every accepted step* while some
gap is below ``near_gap`` (so the approach to the barrier can be plotted), the events and the last state.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np
from scipy import optimize
from scipy.integrate import BDF, DOP853, LSODA, RK45, Radau

from ..design.closed_loop import ClosedLoop
from ..util import interrupt
from .reference_rhs import (
    RhsEvaluator,
    casadi_evaluator,
    compiled_evaluator,
    jacobian_evaluator,
    ratio_evaluator,
    reference_eta_d,
)
from .simulate import SimulationResult, evaluate_rows, finite_or_none, is_symmetric, run_metrics

__all__ = ["ReferenceOptions", "METHODS", "RhsEvaluator", "compiled_evaluator", "casadi_evaluator",
           "integrate_reference"]

METHODS = {"DOP853": DOP853, "RK45": RK45, "Radau": Radau, "BDF": BDF, "LSODA": LSODA}
IMPLICIT = ("Radau", "BDF", "LSODA")


@dataclass(frozen=True)
class ReferenceOptions:
    """Settings of the reference integrator (recorded in run.json under ``integrator``).

    method : scipy OdeSolver: DOP853 (default), RK45, Radau, BDF, LSODA (the implicit ones use the exact
        CasADi Jacobian).
    rtol, atol : local error tolerances (atol on every state: m, rad, m/s, rad/s, NN weights).
    near_gap : store every accepted step while min_i gap_i < near_gap; also the "near contact" flag.
    min_step : breakdown when the accepted step is below min_step * max(1, |t|) (s).
    stall_steps, stall_span : breakdown when ``stall_steps`` accepted steps advance t by < stall_span (s).
    max_steps : breakdown after this many accepted steps (a budget, never silently truncated).
    max_near_rows : at most this many extra near-contact rows are stored (the events are always kept).
    samples : dense-output sample points per step for the gap search (besides the step's ends).
    stiff_switch, switch_window, switch_mean_step : an explicit method whose last ``switch_window`` accepted
        steps average below ``switch_mean_step`` s (2000 steps for 0.02 s) is stability-limited (measured: the corrected adaptive law
        from near-barrier initial states, DOP853 at h ~ 6e-9 s for 3e5 steps; the high-gain law without network,
        h ~ 1e-4 s for 5e5 steps at ~0.3 ms of Python per step); the integration then continues
        from the current state with Radau and the exact sparse Jacobian (recorded as an event).
    max_wall_s : wall-clock budget; exhausting it ends the run ``unresolved`` with that reason.
    """

    method: str = "DOP853"
    rtol: float = 1e-10
    atol: float = 1e-12
    near_gap: float = 1e-3
    min_step: float = 1e-14
    stall_steps: int = 20000
    stall_span: float = 1e-9
    max_steps: int = 2_000_000
    max_near_rows: int = 5000
    samples: int = 6
    stiff_switch: bool = True
    switch_window: int = 2000
    switch_mean_step: float = 1e-5
    max_wall_s: float = 900.0

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"reference method {self.method!r}; valid: {', '.join(METHODS)}")
        for name in ("rtol", "atol", "near_gap", "stall_span", "switch_mean_step", "max_wall_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"reference option {name} = {value!r} is out of range; valid: a finite number > 0")
        if self.near_gap >= 1.0:  # the gap 1 - |z1_i|/Nb_i lies in (0, 1]: every state would be "near"
            raise ValueError(f"reference option near_gap = {self.near_gap!r} is out of range; valid: 0 < near_gap < 1 "
                             f"(a threshold on the gap 1 - |z1_i|/Nb_i)")
        if not (np.isfinite(self.min_step) and self.min_step >= 0):
            raise ValueError(f"reference option min_step = {self.min_step!r} is out of range; valid: >= 0")
        if self.rtol < 1e-13:
            raise ValueError(f"reference option rtol = {self.rtol!r} is out of range; valid: rtol >= 1e-13 "
                             f"(below it the error estimate is round-off)")
        for name in ("stall_steps", "max_steps", "max_near_rows", "samples", "switch_window"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"reference option {name} = {value!r} is out of range; valid: an integer >= 1")

    def record(self) -> dict:
        return asdict(self)


@dataclass
class _Tracker:
    """Per-axis extrema and events along the accepted steps."""

    Nb: np.ndarray
    min_gap: np.ndarray
    min_gap_t: np.ndarray
    peak_tau: np.ndarray
    peak_tau_t: np.ndarray
    first_cross_t: float | None = None
    first_cross_axis: int | None = None

    def update_gap(self, ts: np.ndarray, gaps: np.ndarray) -> None:  # gaps (m, n_axes)
        for i in range(len(self.min_gap)):
            j = int(np.argmin(gaps[:, i]))
            if gaps[j, i] < self.min_gap[i]:
                self.min_gap[i] = gaps[j, i]
                self.min_gap_t[i] = ts[j]

    def update_tau(self, t: float, tau: np.ndarray) -> None:
        a = np.abs(tau)
        newer = a > self.peak_tau
        self.peak_tau[newer] = a[newer]
        self.peak_tau_t[newer] = t


def _check_arguments(loop: ClosedLoop, x0: np.ndarray, t_final: float, store_dt: float) -> np.ndarray:
    """Refuse out-of-range arguments; return x0 as a float vector."""
    if not (np.isfinite(t_final) and t_final > 0):
        raise ValueError(f"t_final = {t_final!r} is out of range; valid: a finite number > 0")
    if not (np.isfinite(store_dt) and store_dt > 0):
        raise ValueError(f"store_dt = {store_dt!r} is out of range; valid: a finite number > 0")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (loop.n_states,) or not np.isfinite(x0).all():
        raise ValueError(f"x0 must be a finite vector of shape ({loop.n_states},)")
    return x0


class _ReferenceRun:
    """The state of one reference integration: solver, tracker, stored rows and how the run ends."""

    def __init__(self, loop: ClosedLoop, x0: np.ndarray, t_final: float, evaluator: RhsEvaluator,
                 options: ReferenceOptions, store_dt: float, divergence_limit: float,
                 p_value: np.ndarray | None):
        """Set up the gap functions, the first solver, the tracker and the stored rows at t = 0."""
        self.loop, self.t_final, self.evaluator, self.options = loop, t_final, evaluator, options
        self.store_dt, self.divergence_limit = store_dt, divergence_limit
        self.p_value = loop.p_value if p_value is None else np.asarray(p_value, dtype=float)
        self.extra = [self.p_value] if loop.is_parametric else []
        self.n_axes, self.names = loop.n_axes, tuple(loop.axis_names)
        self.symmetric = is_symmetric(loop)
        # the Nb the loop's monitors use (from p in a parametric design); a general constraint: the loop's ratio
        self.Nb = loop.barrier_numbers(self.p_value) if self.symmetric else None
        self.barrier_law = loop.design.is_barrier
        self.eta_d = reference_eta_d(loop)
        self.ratio_of = ratio_evaluator(loop, self.extra)

        self.method = options.method
        self.solver = self._make_solver(self.method, 0.0, x0)
        self.counts = {"nfev": 0, "njev": 0, "nlu": 0}

        self.t_wall = time.perf_counter()
        _, ratio0, tau0 = evaluator.monitor(0.0, x0)
        self.tr = _Tracker(self.Nb, 1.0 - ratio0, np.zeros(self.n_axes), np.abs(tau0), np.zeros(self.n_axes))
        self.store_t: list[float] = [0.0]
        self.store_x: list[np.ndarray] = [x0.copy()]
        self.grid_next = 1
        self.n_near = 0
        self.n_accepted = 0
        self.h_min = np.inf
        self.h_min_t = None
        self.recent: deque = deque(maxlen=options.stall_steps + 1)  # times of the last accepted steps
        self.status, self.reason, self.stop_t, self.stop_axis, self.stop_state = "completed", "", t_final, None, None
        self.events: list[dict] = []
        self.x_last, self.t_last = x0, 0.0
        self.wall = 0.0

    def _gaps_at(self, ts: np.ndarray, xs: np.ndarray) -> np.ndarray:  # (m,), (m, n_states) -> (m, n_axes)
        """The gaps of every axis at the rows (ts, xs)."""
        if self.symmetric:
            return 1.0 - np.abs(xs[:, :self.n_axes] - self.eta_d(ts)) / self.Nb
        return 1.0 - self.ratio_of(ts, xs)

    def _make_solver(self, method: str, t0: float, y0: np.ndarray):
        """A scipy OdeSolver of ``method`` from (t0, y0) to t_final (the implicit ones with the exact Jacobian)."""
        kwargs = {}
        if method in IMPLICIT:
            kwargs["jac"] = jacobian_evaluator(self.loop, self.p_value, dense=method == "LSODA")
        return METHODS[method](self.evaluator.rhs, t0, y0, self.t_final, rtol=self.options.rtol,
                               atol=self.options.atol, **kwargs)

    def _contact_function(self, dense, i: int):
        """The scalar of t whose root on the dense output is the barrier contact of axis i."""
        if self.symmetric:
            def f(tt):
                """Nb_i^2 - z1_i^2 on the dense output."""
                z = float(np.asarray(dense(tt))[i]) - float(self.eta_d(tt)[0, i])
                return self.Nb[i] ** 2 - z * z
        else:
            def f(tt):  # gap_i = 1 - ratio_i: z1_i/k_upper_i(t) or -z1_i/k_lower_i(t)
                """1 - ratio_i on the dense output."""
                return 1.0 - float(self.ratio_of(np.array([tt]), np.asarray(dense(tt))[None, :])[0, i])
        return f

    def _gap_function(self, dense, i: int):
        """The gap of axis i as a scalar function of t on the dense output."""
        if self.symmetric:
            def gi(tt):
                """1 - |z1_i|/Nb_i on the dense output."""
                z = float(np.asarray(dense(tt))[i]) - float(self.eta_d(tt)[0, i])
                return 1.0 - abs(z) / self.Nb[i]
        else:
            def gi(tt):
                """1 - ratio_i on the dense output."""
                return 1.0 - float(self.ratio_of(np.array([tt]), np.asarray(dense(tt))[None, :])[0, i])
        return gi

    def step_until_stop(self, progress: Callable[[float, float], None] | None) -> None:
        """Step the solver until t_final or a stop; then add the last state as a row."""
        while True:
            step = self._accepted_step()
            if step is None:
                break
            t_old, t_new, h, x_new = step
            # a step that is not cut at a barrier contact keeps its t_new, x_new
            if self._examine_step(t_old, t_new, x_new) or self._stops_after(h, t_new, x_new, progress):
                break
        if self.status == "unresolved" and self.solver.status == "failed":
            self.stop_t = self.t_last
        if self.store_t[-1] != self.t_last:
            self.store_t.append(self.t_last)
            self.store_x.append(np.asarray(self.x_last, dtype=float))
        self.wall = time.perf_counter() - self.t_wall

    def _accepted_step(self) -> tuple[float, float, float, np.ndarray] | None:
        """Take one solver step: (t_old, t_new, h, x_new), or None when the solver failed or x_new is not finite."""
        try:
            message = self.solver.step()
        except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            # e.g. BDF's sparse LU of a Jacobian evaluated at a predicted state outside the model's domain
            self.status, self.reason = "unresolved", f"the {self.method} solver failed: {type(exc).__name__}: {exc}"
            self.stop_t = self.t_last
            return None
        if self.solver.status == "failed":
            self.status, self.reason = "unresolved", f"the {self.method} solver failed: {message}"
            return None
        t_old, t_new = self.solver.t_old, self.solver.t
        h = t_new - t_old
        x_new = np.asarray(self.solver.y, dtype=float)
        self.n_accepted += 1
        if h < self.h_min:
            self.h_min, self.h_min_t = h, t_new
        if not np.isfinite(x_new).all():
            self.status = "nonfinite"
            i = int(np.argmin(np.isfinite(x_new)))
            self.stop_state = self.loop.labels[i] if i < len(self.loop.labels) else f"x[{i}]"
            self.reason = f"non-finite accepted state {self.stop_state} at t = {t_new:.9g} s"
            self.stop_t = t_new
            return None
        return t_old, t_new, h, x_new

    def _examine_step(self, t_old: float, t_new: float, x_new: np.ndarray) -> bool:
        """Gaps, contact, extrema and rows of the accepted step; True when a barrier contact ends the run."""
        dense = self.solver.dense_output()
        # gap search over the step: its ends and interior samples of the dense output
        ts = np.linspace(t_old, t_new, self.options.samples + 2)
        xs = np.asarray(dense(ts)).T
        xs[-1] = x_new
        g = self._gaps_at(ts, xs)
        crossed_axis = None
        if self.tr.first_cross_t is None and (g <= 0.0).any():
            crossed_axis, ts, g, t_new, x_new = self._locate_contact(dense, t_old, ts, g, t_new, x_new)
        self.tr.update_gap(ts, g)
        self._refine_closest_approach(dense, ts, g)
        if not (crossed_axis is not None and self.barrier_law):  # at the contact itself the law is singular
            _, ratio_new, tau_new = self.evaluator.monitor(t_new, x_new)
            self.tr.update_tau(t_new, tau_new)
        self._store_rows(dense, t_new, x_new, g, crossed_axis)
        self.x_last, self.t_last = x_new, t_new
        if crossed_axis is not None and self.barrier_law:
            self.status = "barrier"
            self.stop_t, self.stop_axis = self.tr.first_cross_t, self.names[self.tr.first_cross_axis]
            self.reason = (f"the reference solution reaches the barrier on axis {self.stop_axis} at "
                           f"t = {self.stop_t:.9g} s (event located on the dense output)")
            if self.store_t[-1] != self.stop_t:
                self.store_t.append(self.stop_t)
                self.store_x.append(x_new)
            self.x_last, self.t_last = x_new, self.stop_t
            return True
        return False

    def _locate_contact(self, dense, t_old: float, ts: np.ndarray, g: np.ndarray, t_new: float,
                        x_new: np.ndarray) -> tuple[int, np.ndarray, np.ndarray, float, np.ndarray]:
        """Locate the first barrier contact in the step; a barrier law's step is cut at it."""
        tr = self.tr
        j = int(np.argmax((g <= 0.0).any(axis=1)))  # first sample at or beyond a barrier
        axes = [i for i in range(self.n_axes) if g[j, i] <= 0.0]
        t_hits = []
        for i in axes:
            lo = ts[j - 1] if j > 0 else t_old
            f = self._contact_function(dense, i)
            t_hits.append(optimize.brentq(f, lo, ts[j], xtol=1e-15, rtol=4 * np.finfo(float).eps)
                          if f(lo) > 0 else lo)
        k = int(np.argmin(t_hits))
        crossed_axis, t_hit = axes[k], t_hits[k]
        if tr.first_cross_t is None:
            tr.first_cross_t, tr.first_cross_axis = t_hit, crossed_axis
            self.events.append({"kind": "barrier contact", "t": t_hit, "axis": self.names[crossed_axis]})
        tr.min_gap[crossed_axis] = min(tr.min_gap[crossed_axis], 0.0)
        if tr.min_gap[crossed_axis] == 0.0:
            tr.min_gap_t[crossed_axis] = t_hit
        if self.barrier_law:  # terminal: nothing past the contact counts (extrema, rows, torque)
            before = ts < t_hit
            x_hit = np.asarray(dense(t_hit), dtype=float)
            ts = np.append(ts[before], t_hit)
            g = np.vstack([g[before], self._gaps_at(np.array([t_hit]), x_hit[None, :])])
            g[-1, crossed_axis] = 0.0
            t_new, x_new = t_hit, x_hit
        return crossed_axis, ts, g, t_new, x_new

    def _refine_closest_approach(self, dense, ts: np.ndarray, g: np.ndarray) -> None:
        """Refine each axis's closest approach between samples (the gap of a graze can be 1e-9 or less)."""
        for i in range(self.n_axes):
            j = int(np.argmin(g[:, i]))
            if 0 < j < len(ts) - 1 and g[j, i] < 0.5 and g[j, i] > 0:
                gi = self._gap_function(dense, i)
                res = optimize.minimize_scalar(gi, bounds=(ts[j - 1], ts[j + 1]), method="bounded",
                                               options={"xatol": max(1e-16, 1e-6 * (ts[j + 1] - ts[j - 1]))})
                if res.fun < self.tr.min_gap[i]:
                    self.tr.min_gap[i], self.tr.min_gap_t[i] = float(res.fun), float(res.x)

    def _store_rows(self, dense, t_new: float, x_new: np.ndarray, g: np.ndarray, crossed_axis: int | None) -> None:
        """Store the grid rows up to t_new, then the accepted step itself when it is near a barrier."""
        while self.grid_next * self.store_dt < t_new - 1e-12 * max(1.0, t_new):
            tg = self.grid_next * self.store_dt
            self.store_t.append(tg)
            self.store_x.append(np.asarray(dense(tg), dtype=float))
            self.grid_next += 1
        near = bool(((g > 0.0) & (g < self.options.near_gap)).any()) or crossed_axis is not None
        if near and self.n_near < self.options.max_near_rows:
            self.store_t.append(t_new)
            self.store_x.append(x_new.copy())
            self.n_near += 1

    def _stops_after(self, h: float, t_new: float, x_new: np.ndarray,
                     progress: Callable[[float, float], None] | None) -> bool:
        """Divergence, breakdown, stiff switch, budgets, progress and interrupt after a step; True to stop."""
        options = self.options
        big = np.abs(x_new).max()
        if big > self.divergence_limit:
            i = int(np.argmax(np.abs(x_new)))
            self.status, self.stop_t = "diverged", t_new
            self.stop_state = self.loop.labels[i] if i < len(self.loop.labels) else f"x[{i}]"
            self.reason = f"|{self.stop_state}| = {big:.6g} exceeds sim.divergence_limit = {self.divergence_limit:.6g}"
            return True
        if options.min_step > 0 and h < options.min_step * max(1.0, abs(t_new)) and t_new < self.t_final:
            self.status, self.stop_t = "unresolved", t_new
            self.reason = (f"integration breakdown: accepted step {h:.3g} s below the floor "
                           f"{options.min_step:.3g} x max(1, t)")
            return True
        recent = self.recent
        recent.append(t_new)
        if len(recent) > options.stall_steps and recent[-1] - recent[0] < options.stall_span:
            self.status, self.stop_t = "unresolved", t_new
            self.reason = (f"integration breakdown: stiffness stall, {options.stall_steps} accepted steps advanced t "
                           f"by {recent[-1] - recent[0]:.3g} s < {options.stall_span:.3g} s")
            return True
        self._switch_if_stability_limited(t_new, x_new)
        return self._budget_progress_or_interrupt_stop(t_new, progress)

    def _switch_if_stability_limited(self, t_new: float, x_new: np.ndarray) -> None:
        """Continue with Radau from (t_new, x_new) when the explicit method's recent steps are too small."""
        options, recent = self.options, self.recent
        if (options.stiff_switch and self.method not in IMPLICIT and len(recent) > options.switch_window
                and recent[-1] - recent[-1 - options.switch_window] < options.switch_window * options.switch_mean_step
                and self.solver.status == "running"):
            for key in self.counts:
                self.counts[key] += int(getattr(self.solver, key, 0))
            self.events.append({"kind": f"{self.method} stability-limited (mean step < {options.switch_mean_step:g} s "
                                        f"over {options.switch_window} steps): continued with Radau",
                                "t": t_new, "axis": None})
            self.method = "Radau"
            self.solver = self._make_solver(self.method, t_new, x_new)
            recent.clear()

    def _budget_progress_or_interrupt_stop(self, t_new: float, progress: Callable[[float, float], None] | None) -> bool:
        """Wall-time and step budgets, the progress callback, t_final and the interrupt flag; True to stop."""
        options, solver = self.options, self.solver
        if time.perf_counter() - self.t_wall > options.max_wall_s and solver.status == "running":
            self.status, self.stop_t = "unresolved", t_new
            self.reason = (f"integration budget exhausted: {options.max_wall_s:g} s of wall time reached "
                           f"at t = {t_new:.9g} s")
            return True
        if self.n_accepted >= options.max_steps and solver.status == "running":
            self.status, self.stop_t = "unresolved", t_new
            self.reason = (f"integration budget exhausted: {options.max_steps} accepted steps reached "
                           f"at t = {t_new:.9g} s")
            return True
        if progress is not None:
            progress(t_new, self.t_final)
        if solver.status == "finished":
            return True
        if interrupt.requested():
            self.status, self.stop_t = "interrupted", t_new
            self.reason = f"interrupted by {interrupt.requested()} at t = {t_new:.9g} s of {self.t_final:g} s"
            return True
        return False

    def result(self, Nc1: np.ndarray | None) -> SimulationResult:
        """Assemble the SimulationResult: rows, metrics, stop record, step statistics and message."""
        loop, evaluator, x_last, t_last, tr = self.loop, self.evaluator, self.x_last, self.t_last, self.tr
        order = np.argsort(np.asarray(self.store_t), kind="stable")
        ts_all = np.asarray(self.store_t)[order]
        xs_all = np.asarray(self.store_x)[order]
        keep = np.concatenate([[True], np.diff(ts_all) > 0])
        arrays = evaluate_rows(loop, ts_all[keep], xs_all[keep], self.extra)
        arrays["W_final"] = (np.asarray(x_last[2 * self.n_axes:], dtype=float) if int(loop.design.W.shape[0])
                             else np.zeros(0))
        _, ratio_end, tau_end = evaluator.monitor(t_last, x_last) if np.isfinite(x_last).all() else (None, None, None)
        first = tr.first_cross_t
        metrics = run_metrics(arrays, 1.0 - tr.min_gap, tr.min_gap_t, tr.peak_tau, first, None, Nc1)
        gaps_end = None if ratio_end is None else [finite_or_none(1.0 - r) for r in ratio_end]
        stop = {"t": float(self.stop_t if self.status != "completed" else t_last), "axis": self.stop_axis,
                "state": self.stop_state, "reason": self.reason or f"reached t_final = {self.t_final:g} s",
                "gap_at_stop": gaps_end,
                "tau_at_stop": None if tau_end is None else [finite_or_none(v) for v in tau_end]}
        if self.status == "unresolved":
            tight = int(np.argmin(gaps_end)) if gaps_end is not None else None
            stop["axis"] = self.names[tight] if tight is not None else None
        stats = self._statistics(int(keep.sum()))
        message = _message(self.status, stop, metrics, self.t_final,
                           "1 - |z1_i|/Nb_i" if self.symmetric else "1 - ratio_i")
        return SimulationResult(arrays, self.status, message, metrics, self.wall, f"reference ({self.options.method})",
                                {"stop": stop, "integrator": stats, "events": self.events, "axis_names": self.names})

    def _statistics(self, stored_rows: int) -> dict:
        """The ``integrator`` record: options, methods and step/evaluation counts."""
        solver, counts = self.solver, self.counts
        return {
            "name": "reference",
            "method": self.options.method,
            "options": self.options.record(),
            "rhs": self.evaluator.name,
            "final_method": self.method,
            "accepted_steps": self.n_accepted,
            "rhs_evaluations": counts["nfev"] + int(getattr(solver, "nfev", 0)),
            "monitor_evaluations": self.evaluator.n_eval,
            "jacobian_evaluations": counts["njev"] + int(getattr(solver, "njev", 0)),
            "lu_decompositions": counts["nlu"] + int(getattr(solver, "nlu", 0)),
            "smallest_step": finite_or_none(self.h_min),
            "smallest_step_t": self.h_min_t,
            "near_contact_rows": self.n_near,
            "stored_rows": stored_rows,
        }


def integrate_reference(
    loop: ClosedLoop,
    x0: np.ndarray,
    t_final: float,
    evaluator: RhsEvaluator,
    options: ReferenceOptions = ReferenceOptions(),
    store_dt: float = 0.01,
    divergence_limit: float = 1e8,
    Nc1: np.ndarray | None = None,
    p_value: np.ndarray | None = None,
    progress: Callable[[float, float], None] | None = None,
) -> SimulationResult:
    """Integrate ``loop`` from (0, x0) to ``t_final`` with error control; classify how it ends.

    Returns a :class:`~sblf_tools.simulate.SimulationResult` with the fixed-step path's arrays and
    metrics, ``status`` in {completed, barrier, unresolved, diverged, nonfinite, interrupted}, and in ``extra``:
    ``stop`` (t, axis, state, reason), ``integrator`` (options, step statistics), ``events``.
    """
    x0 = _check_arguments(loop, x0, t_final, store_dt)
    integration = _ReferenceRun(loop, x0, t_final, evaluator, options, store_dt, divergence_limit, p_value)
    integration.step_until_stop(progress)
    return integration.result(Nc1)


def _message(status: str, stop: dict, metrics: dict, t_final: float, gap: str = "1 - |z1_i|/Nb_i") -> str:
    gaps = ", ".join("-" if g is None else f"{g:.3g}" for g in metrics["min_gap"])
    if status == "completed":
        return f"completed (reference integrator): t = {t_final:g} s reached; closest gaps {gap} = [{gaps}]"
    at = f"t = {stop['t']:.9g} s"
    where = f" on axis {stop['axis']}" if stop.get("axis") else (f" ({stop['state']})" if stop.get("state") else "")
    tau = stop.get("tau_at_stop")
    tau_txt = "" if not tau else " ; |tau| there = [" + ", ".join("-" if v is None else f"{abs(v):.3g}" for v in tau) + "]"
    return f"{status} at {at}{where}: {stop['reason']}; closest gaps [{gaps}]{tau_txt}"
