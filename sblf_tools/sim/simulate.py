"""Fixed-step simulation of the closed loop over a swappable backend, with stop conditions.

Steps are indexed globally: t_k = k * dt exactly (no accumulated round-off), so every backend
evaluates the same times. A backend advances n steps and stops *at the step* where the state
becomes non-finite, exceeds the divergence limit, or (for barrier laws) |z1_i| >= Nb_i.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import casadi as ca
import numpy as np

from ..design.closed_loop import OUTPUT_NAMES, ClosedLoop
from ..util import interrupt
from ..util.atomic import save_npz_atomic, write_json_atomic
from ..util.errors import UsageError
from ..util.provenance import source_hash, versions  # noqa: F401  (re-exported)
from .metrics import RMS_WINDOW_S, finite_or_none, run_metrics, windowed_rms  # noqa: F401  (re-exported)

__all__ = [
    "step_function",
    "Chunk",
    "Sampling",
    "check_sampling",
    "Backend",
    "CasadiBackend",
    "SimulationResult",
    "simulate",
    "versions",
    "source_hash",
    "write_run",
    "axis_label",
    "is_symmetric",
    "bounds_at",
    "noise_width",
    "evaluate_rows",
    "run_metrics",
]

FLAG_OK, FLAG_BARRIER, FLAG_NONFINITE, FLAG_DIVERGED = 0, 1, 2, 3
STATUS = {FLAG_OK: "completed", FLAG_BARRIER: "barrier", FLAG_NONFINITE: "nonfinite", FLAG_DIVERGED: "diverged"}


def step_function(loop: ClosedLoop, method: str = "rk4") -> ca.Function:
    """One fixed step as an MX Function calling the SX right-hand side (small code, see CASADI-NOTES).

    ``sblf_<method>_step(t, x, dt[, p]) -> (x_next, ratio, tau)`` where ratio = |z1|/Nb and tau are
    evaluated at (t + dt, x_next): the monitors the stop conditions and metrics need. A parametric
    loop takes its runtime parameters p as the last input.
    """
    n = loop.n_states
    t = ca.MX.sym("t")
    x = ca.MX.sym("x", n)
    h = ca.MX.sym("dt")
    extra = [ca.MX.sym("p", loop.design.p.shape[0])] if loop.is_parametric else []

    def rhs(tt, xx):
        return loop.rhs(tt, xx, *extra)

    if method == "rk4":
        k1 = rhs(t, x)
        k2 = rhs(t + h / 2, x + h / 2 * k1)
        k3 = rhs(t + h / 2, x + h / 2 * k2)
        k4 = rhs(t + h, x + h * k3)
        x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    elif method == "euler":
        x_next = x + h * rhs(t, x)
    else:
        raise ValueError(f"method {method!r}; valid: rk4, euler")
    ratio, tau = loop.monitor(t + h, x_next, *extra)
    names = ["t", "x", "dt"] + (["p"] if extra else [])
    return ca.Function(f"sblf_{method}_step", [t, x, h, *extra], [x_next, ratio, tau], names, ["x_next", "ratio", "tau"])


@dataclass
class Chunk:
    """What a backend returns for n steps starting at step k0 (states after each kept step)."""

    k_store: np.ndarray  # step indices of the stored rows
    x_store: np.ndarray  # (rows, n_states)
    k_last: int  # index of the last step taken (the state x_last is at t = k_last * dt)
    x_last: np.ndarray
    max_ratio: np.ndarray  # (n_axes,) over every step of the chunk
    max_abs_tau: np.ndarray  # (n_axes,) over every step of the chunk
    first_violation_k: int | None  # first step with some ratio_i >= 1
    flag: int  # FLAG_*
    flag_index: int  # offending state (nonfinite/diverged) or axis (barrier); -1 if none
    max_ratio_k: np.ndarray | None = None  # first step of max_ratio (None: -1 for every axis)

    def __post_init__(self):
        if self.max_ratio_k is None:
            self.max_ratio_k = np.full(len(self.max_ratio), -1, dtype=np.int64)


@dataclass(frozen=True)
class Sampling:
    """A sampled-data loop's controller timing: a jump before step k whenever (k - 1) % every == 0, with the
    noise row (k - 1) // every (``noise``: (rows, 2 n) = [eta; v] noise) and the control period ``period``."""

    noise: np.ndarray
    every: int
    period: float


def noise_width(loop: ClosedLoop) -> int:
    """Entries of one noise row of a sampled-data loop: the jump's noise input ([eta; v], 2 n)."""
    if loop.jump_inputs:
        return int(loop.jump_inputs[0].numel())
    return 2 * loop.n_axes


def check_sampling(sampling, last_step: int, width: int = 6) -> Sampling:
    """``sampling`` if it covers the control instants up to ``last_step`` with rows of ``width``, else a clear
    error."""
    if not isinstance(sampling, Sampling):
        raise UsageError(f"a sampled-data loop needs backend.sampling = Sampling(noise, every, period); "
                         f"got {sampling!r}")
    need = (last_step - 1) // sampling.every + 1
    noise = np.asarray(sampling.noise)
    if noise.ndim != 2 or noise.shape[1] != width or len(noise) < need or not np.isfinite(noise).all():
        raise UsageError(f"sampling.noise has shape {noise.shape}; valid: >= {need} finite rows of {width} "
                         f"([eta; v] at each control instant up to step {last_step})")
    return sampling


class Backend(Protocol):
    name: str

    def advance(self, k0: int, x0: np.ndarray, n: int, dt: float, store_every: int, stop_on_barrier: bool, limit: float) -> Chunk: ...


class CasadiBackend:
    """A Python loop over the CasADi VM step (one call per step)."""

    name = "casadi"

    def __init__(self, loop: ClosedLoop, method: str = "rk4", p_value: np.ndarray | None = None):
        self.loop = loop
        self.step = step_function(loop, method)
        self.p_value = loop.p_value if p_value is None else np.asarray(p_value, dtype=float)
        self.sampling: Sampling | None = None  # a sampled-data loop's controller timing and noise (per run)

    @property
    def extra(self) -> list:
        return [self.p_value] if self.loop.is_parametric else []

    def advance(self, k0, x0, n, dt, store_every, stop_on_barrier, limit) -> Chunk:
        step = self.step
        extra = self.extra
        x = np.asarray(x0, dtype=float)
        ks, xs = [], []
        n_axes = self.loop.n_axes
        max_ratio = np.zeros(n_axes)
        max_ratio_k = np.full(n_axes, -1, dtype=np.int64)
        max_tau = np.zeros(n_axes)
        first_violation = None
        flag, index = FLAG_OK, -1
        k = k0
        jump = self.loop.jump_function
        sampling = check_sampling(self.sampling, k0 + n, noise_width(self.loop)) if jump is not None else None
        for k in range(k0 + 1, k0 + n + 1):
            if sampling is not None and (k - 1) % sampling.every == 0:  # a control instant
                row = sampling.noise[(k - 1) // sampling.every]
                x = np.asarray(jump((k - 1) * dt, x, row, sampling.period, *extra)).ravel()
            x_next, ratio, tau = step((k - 1) * dt, x, dt, *extra)
            x = np.asarray(x_next).ravel()
            ratio = np.asarray(ratio).ravel()
            tau = np.asarray(tau).ravel()
            finite = np.isfinite(x)
            if not finite.all():
                flag, index = FLAG_NONFINITE, int(np.argmin(finite))
            elif np.abs(x).max() > limit:
                flag, index = FLAG_DIVERGED, int(np.argmax(np.abs(x)))
            else:
                newer = (max_ratio_k < 0) | (ratio > max_ratio)
                max_ratio_k[newer] = k
                np.maximum(max_ratio, ratio, out=max_ratio)
                np.maximum(max_tau, np.abs(tau), out=max_tau)
                if first_violation is None and (ratio >= 1.0).any():
                    first_violation = k
                    if stop_on_barrier:
                        flag, index = FLAG_BARRIER, int(np.argmax(ratio))
            if flag != FLAG_OK or k % store_every == 0:
                ks.append(k)
                xs.append(x.copy())
            if flag != FLAG_OK:
                break
        return Chunk(
            k_store=np.asarray(ks, dtype=np.int64),
            x_store=np.asarray(xs).reshape(len(xs), -1) if xs else np.zeros((0, x.size)),
            k_last=k,
            x_last=x,
            max_ratio=max_ratio,
            max_abs_tau=max_tau,
            max_ratio_k=max_ratio_k,
            first_violation_k=first_violation,
            flag=flag,
            flag_index=index,
        )


@dataclass
class SimulationResult:
    arrays: dict[str, np.ndarray]
    status: str
    message: str
    metrics: dict
    wall_s: float
    backend: str
    extra: dict = field(default_factory=dict)


def axis_label(loop: ClosedLoop, index: int) -> str:
    """The name of axis ``index`` in messages (the paper's with its direction)."""
    return loop.plant_labels()[0][index]


def is_symmetric(loop: ClosedLoop) -> bool:
    """True for the constant symmetric constraint |z1_i| < Nb_i (ratio |z1_i|/Nb_i computed from Nb)."""
    return loop.design.constraint_kind == "symmetric"


def bounds_at(loop: ClosedLoop, t: float, extra: list) -> tuple[np.ndarray, np.ndarray] | None:
    """(k_lower, k_upper) at t of a general constraint -k_lower_i < z1_i < k_upper_i (None if not declared)."""
    fn = getattr(loop.design, "bounds_function", None)
    if fn is None:
        return None
    args = [t] + (list(extra) if fn.n_in() > 1 else [])
    lower, upper = fn(*args)
    return np.asarray(lower, dtype=float).ravel(), np.asarray(upper, dtype=float).ravel()


def _barrier_message(index: int, t: float, loop: ClosedLoop, r: float, z1: float | None, extra: list) -> str:
    """The barrier stop of a general constraint: z1_i against the bound it reached at t."""
    i = index + 1
    bounds = bounds_at(loop, t, extra)
    if bounds is None or z1 is None:
        where = f"ratio_{i} = {r:.6g} >= 1"
    elif z1 >= 0:
        where = f"z1_{i} = {z1:.6g} >= k_upper_{i}(t) = {bounds[1][index]:.6g} (ratio {r:.6g})"
    else:
        where = f"z1_{i} = {z1:.6g} <= -k_lower_{i}(t) = {-bounds[0][index]:.6g} (ratio {r:.6g})"
    return (f"barrier reached at t = {t:.6g} s on axis {axis_label(loop, index)}: {where}; the barrier Lyapunov "
            f"function is undefined beyond it, so the run stops (partial trajectory kept)")


def _stop_message(flag: int, index: int, t: float, loop: ClosedLoop, x: np.ndarray, ratio_row: np.ndarray | None,
                  z1_row: np.ndarray | None = None, extra: list = ()) -> str:
    if flag == FLAG_BARRIER and not is_symmetric(loop):
        r = float(ratio_row[index]) if ratio_row is not None else float("nan")
        z1 = float(z1_row[index]) if z1_row is not None else None
        return _barrier_message(index, t, loop, r, z1, list(extra))
    if flag == FLAG_BARRIER:
        Nb = loop.design.Nb
        r = float(ratio_row[index]) if ratio_row is not None else float("nan")
        return (
            f"barrier reached at t = {t:.6g} s on axis {axis_label(loop, index)}: |z1_{index + 1}| = {r * Nb[index]:.6g} "
            f">= Nb1_{index + 1} = {Nb[index]:.6g} (ratio {r:.6g}); the SBLF (8) is undefined beyond it, "
            f"so the run stops (partial trajectory kept)"
        )
    label = loop.labels[index] if index < len(loop.labels) else f"x[{index}]"
    if flag == FLAG_NONFINITE:
        return f"non-finite state at t = {t:.6g} s: {label} = {float(x[index])!r}; run stopped (partial trajectory kept)"
    if flag == FLAG_DIVERGED:
        return (
            f"divergence at t = {t:.6g} s: |{label}| = {abs(x[index]):.6g} exceeds sim.divergence_limit; "
            f"run stopped (partial trajectory kept)"
        )
    return f"completed: all steps to t = {t:.6g} s taken"


_SCALAR_OUTPUTS = ("V1", "V2")


def evaluate_rows(loop: ClosedLoop, ts: np.ndarray, xs: np.ndarray, extra: list) -> dict[str, np.ndarray]:
    """The trajectory.npz columns (t, eta, v, W_norm and OUTPUT_NAMES) of states ``xs`` at times ``ts``.

    ``W_norm`` has one column per weight block W_hat_j (n columns of zeros for a law without weights)."""
    ts = np.asarray(ts, dtype=float)
    xs = np.asarray(xs, dtype=float).reshape(len(ts), -1)
    n = loop.n_axes
    n_w = int(loop.design.W.shape[0])
    nodes = tuple(loop.design.rbf.nodes) if loop.design.rbf is not None else ()
    rows: dict[str, np.ndarray] = {"t": ts, "eta": xs[:, 0:n], "v": xs[:, n : 2 * n]}
    if n_w and len(ts):
        splits = np.cumsum((2 * n,) + nodes)
        rows["W_norm"] = np.stack(
            [np.linalg.norm(xs[:, splits[j] : splits[j + 1]], axis=1) for j in range(len(nodes))], axis=1
        )
    else:
        rows["W_norm"] = np.zeros((len(ts), len(nodes) if n_w else n))
    if len(ts):
        out = loop.outputs.map(len(ts))(ts[None, :], xs.T, *extra)
        for name, value in zip(OUTPUT_NAMES, out):
            arr = np.asarray(value).T
            rows[name] = arr[:, 0] if name in _SCALAR_OUTPUTS else arr
    return rows


def simulate(
    loop: ClosedLoop,
    x0: np.ndarray,
    dt: float,
    n_steps: int,
    backend: Backend,
    store_every: int = 1,
    divergence_limit: float = 1e8,
    progress: Callable[[float, float], None] | None = None,
    chunk_steps: int = 2000,
    Nc1: np.ndarray | None = None,
) -> SimulationResult:
    """Run ``n_steps`` fixed steps from ``x0`` at t = 0 and evaluate the stored outputs.

    For a parametric loop the runtime parameters are the backend's ``p_value``. ``Nc1`` (the output
    constraint |eta| < Nc1) adds ``max_eta_ratio`` to the metrics. The last step taken is always
    stored, so ``z1(t_end)`` and the tail rms are those of the end of the run.
    """
    _check_loop_arguments(dt, n_steps, store_every, divergence_limit, chunk_steps)
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (loop.n_states,):
        raise ValueError(f"x0 must have shape ({loop.n_states},), got {x0.shape}")
    if not np.isfinite(x0).all():
        raise ValueError(f"x0 must be finite; non-finite entry {loop.labels[int(np.argmin(np.isfinite(x0)))]}")
    stop_on_barrier = loop.design.is_barrier
    extra = [getattr(backend, "p_value", loop.p_value)] if loop.is_parametric else []
    parts: list[dict[str, np.ndarray]] = []

    def store(ks: np.ndarray, xs: np.ndarray) -> None:
        if len(ks):
            parts.append(evaluate_rows(loop, ks * dt, xs, extra))

    t_start = time.perf_counter()
    store(np.array([0]), x0[None, :])
    max_ratio = np.asarray(loop.z1_ratio(0.0, x0, *extra)).ravel()
    max_ratio_k = np.zeros(loop.n_axes, dtype=np.int64)
    max_tau = np.abs(outputs_tau(loop, 0.0, x0, extra))
    first_violation_k = 0 if (max_ratio >= 1.0).any() else None
    k, x = 0, x0
    flag, index = FLAG_OK, -1
    while k < n_steps:
        n = min(chunk_steps, n_steps - k)
        ch = backend.advance(k, x, n, dt, store_every, stop_on_barrier, divergence_limit)
        store(ch.k_store, ch.x_store)
        newer = (ch.max_ratio_k >= 0) & (ch.max_ratio > max_ratio)
        max_ratio_k[newer] = ch.max_ratio_k[newer]
        np.maximum(max_ratio, ch.max_ratio, out=max_ratio)
        np.maximum(max_tau, ch.max_abs_tau, out=max_tau)
        if first_violation_k is None and ch.first_violation_k is not None:
            first_violation_k = ch.first_violation_k
        k, x = ch.k_last, ch.x_last
        flag, index = ch.flag, ch.flag_index
        if progress is not None:
            progress(k * dt, n_steps * dt)
        if flag != FLAG_OK:
            break
        if interrupt.requested() and k < n_steps:
            break
    if parts[-1]["t"][-1] != k * dt:  # the last step taken is always stored
        store(np.array([k]), np.asarray(x)[None, :])
    wall = time.perf_counter() - t_start
    arrays = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
    n_w = int(loop.design.W.shape[0])
    n2 = 2 * loop.n_axes
    arrays["W_final"] = np.asarray(x[n2:n2 + n_w], dtype=float)
    z1_last = np.asarray(arrays["z1"][-1], dtype=float).reshape(-1)
    if is_symmetric(loop):
        last_ratio = np.abs(z1_last) / loop.design.Nb
    else:
        last_ratio = np.asarray(loop.z1_ratio(k * dt, x, *extra), dtype=float).ravel()
    message = _stop_message(flag, index, k * dt, loop, x, last_ratio, z1_last, extra)
    metrics = run_metrics(arrays, max_ratio, max_ratio_k * dt, max_tau, first_violation_k, dt, Nc1)
    stop = stop_info(flag, index, k * dt, loop)
    status = STATUS[flag]
    if flag == FLAG_OK and k < n_steps:  # stopped on request (SIGINT/SIGTERM inside interrupt.guard)
        status = "interrupted"
        message = (f"interrupted by {interrupt.requested()} at t = {k * dt:.6g} s of {n_steps * dt:.6g} s "
                   f"({k} of {n_steps} steps); partial trajectory kept")
        stop["reason"] = message
    return SimulationResult(arrays, status, message, metrics, wall, backend.name,
                            {"stop": stop, "axis_names": tuple(loop.axis_names)})


def _check_loop_arguments(dt, n_steps, store_every, divergence_limit, chunk_steps) -> None:
    def integer(name, value, lo):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
            raise UsageError(f"simulate: {name} = {value!r} is out of range; valid: an integer >= {lo}")

    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) or not np.isfinite(dt) or dt <= 0:
        raise UsageError(f"simulate: dt = {dt!r} is out of range; valid: a finite step in s > 0")
    integer("n_steps", n_steps, 1)
    integer("store_every", store_every, 1)
    integer("chunk_steps", chunk_steps, 1)
    if not isinstance(divergence_limit, (int, float, np.floating)) or not divergence_limit > 0:
        raise UsageError(f"simulate: divergence_limit = {divergence_limit!r} is out of range; valid: a number > 0")


def outputs_tau(loop: ClosedLoop, t: float, x: np.ndarray, extra: list) -> np.ndarray:
    """The commanded torque tau(t, x) (what the law asks for, before any actuator limit)."""
    return np.asarray(loop.outputs(t, x, *extra)[OUTPUT_NAMES.index("tau")]).ravel()




def stop_info(flag: int, index: int, t: float, loop: ClosedLoop) -> dict:
    """Where a run stopped: time, and the axis (barrier) or the state (non-finite, diverged)."""
    info = {"t": float(t), "axis": None, "state": None}
    if flag == FLAG_BARRIER:
        info["axis"] = loop.axis_names[index]
    elif flag in (FLAG_NONFINITE, FLAG_DIVERGED):
        info["state"] = loop.labels[index] if index < len(loop.labels) else f"x[{index}]"
    return info


def write_run(out_dir: str, result: SimulationResult, record: dict) -> list[str]:
    """Write ``trajectory.npz`` and ``run.json`` (atomically: temp file, then rename); return the names written.

    Nothing machine-dependent goes into them: the wall time is ``result.wall_s`` (for ``timings.json``)."""
    os.makedirs(out_dir, exist_ok=True)
    written = ["trajectory.npz", "run.json"]
    save_npz_atomic(os.path.join(out_dir, "trajectory.npz"), result.arrays)
    payload = dict(record)
    payload.update(
        {
            "status": result.status,
            "message": result.message,
            "metrics": result.metrics,
            "backend": result.backend,
        }
    )
    for key in ("verdict", "integrator", "recheck"):
        if key in result.extra:
            payload[key] = result.extra[key]
    ref = result.extra.get("recheck_result")
    if ref is not None:  # the reference solution of a re-checked run, same columns as trajectory.npz
        save_npz_atomic(os.path.join(out_dir, "recheck_trajectory.npz"), ref.arrays)
        written.append("recheck_trajectory.npz")
    write_json_atomic(os.path.join(out_dir, "run.json"), payload)
    return written


def progress_printer(stream=sys.stderr, every_s: float = 2.0) -> Callable[[float, float], None]:
    start = time.perf_counter()
    last = [start]

    def report(t: float, t_final: float) -> None:
        now = time.perf_counter()
        if now - last[0] < every_s and t < t_final:
            return
        if now - start < every_s:
            return
        last[0] = now
        frac = t / t_final if t_final > 0 else 1.0
        eta = (now - start) * (1 - frac) / frac if frac > 0 else float("nan")
        print(f"  t = {t:8.3f} / {t_final:g} s ({100 * frac:5.1f}%), {now - start:6.1f} s elapsed, ~{eta:5.1f} s left",
              file=stream, flush=True)

    return report
