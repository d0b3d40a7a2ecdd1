"""Fixed-step simulation of the closed loop over a swappable backend, with stop conditions.

Steps are indexed globally: t_k = k * dt exactly (no accumulated round-off), so every backend
evaluates the same times. A backend advances n steps and stops *at the step* where the state
becomes non-finite, exceeds the divergence limit, or (for barrier laws) |z1_i| >= Nb_i.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Protocol

import casadi as ca
import numpy as np

from .closed_loop import OUTPUT_NAMES, ClosedLoop

__all__ = [
    "step_function",
    "Chunk",
    "Backend",
    "CasadiBackend",
    "SimulationResult",
    "simulate",
    "versions",
    "source_hash",
    "write_run",
    "AXES",
]

AXES = ("x (north)", "y (east)", "psi (heading)")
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
    max_ratio: np.ndarray  # (3,) over every step of the chunk
    max_abs_tau: np.ndarray  # (3,) over every step of the chunk
    first_violation_k: int | None  # first step with some |z1_i| >= Nb_i
    flag: int  # FLAG_*
    flag_index: int  # offending state (nonfinite/diverged) or axis (barrier); -1 if none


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

    @property
    def extra(self) -> list:
        return [self.p_value] if self.loop.is_parametric else []

    def advance(self, k0, x0, n, dt, store_every, stop_on_barrier, limit) -> Chunk:
        step = self.step
        extra = self.extra
        x = np.asarray(x0, dtype=float)
        ks, xs = [], []
        max_ratio = np.zeros(3)
        max_tau = np.zeros(3)
        first_violation = None
        flag, index = FLAG_OK, -1
        k = k0
        for k in range(k0 + 1, k0 + n + 1):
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


def _git_commit() -> str | None:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(
            ["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=True
        )
        return out.stdout.strip() or None
    except Exception:
        return None


def source_hash(root: Path | None = None) -> str:
    """SHA-256 over the package and derivations sources (what a result was computed with)."""
    root = root or Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    files = sorted((root / "sblf_tools").glob("*.py")) + sorted((root / "derivations").glob("*.py"))
    for path in files:
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes().replace(b"\r\n", b"\n"))
        h.update(b"\0")
    return h.hexdigest()


def versions() -> dict:
    from . import __version__

    return {
        "python": platform.python_version(),
        "casadi": ca.__version__,
        "numpy": np.__version__,
        "sblf_tools": __version__,
        "git_commit": _git_commit(),
        "source_hash": source_hash(),
        "platform": platform.platform(),
    }


def _stop_message(flag: int, index: int, t: float, loop: ClosedLoop, x: np.ndarray, ratio_row: np.ndarray | None) -> str:
    if flag == FLAG_BARRIER:
        Nb = loop.design.Nb
        r = float(ratio_row[index]) if ratio_row is not None else float("nan")
        return (
            f"barrier reached at t = {t:.6g} s on axis {AXES[index]}: |z1_{index + 1}| = {r * Nb[index]:.6g} "
            f">= Nb1_{index + 1} = {Nb[index]:.6g} (ratio {r:.6g}); the SBLF (8) is undefined beyond it, "
            f"so the run stops (partial trajectory kept)"
        )
    label = loop.labels[index] if index < len(loop.labels) else f"x[{index}]"
    if flag == FLAG_NONFINITE:
        return f"non-finite state at t = {t:.6g} s: {label} = {x[index]!r}; run stopped (partial trajectory kept)"
    if flag == FLAG_DIVERGED:
        return (
            f"divergence at t = {t:.6g} s: |{label}| = {abs(x[index]):.6g} exceeds sim.divergence_limit; "
            f"run stopped (partial trajectory kept)"
        )
    return f"completed: all steps to t = {t:.6g} s taken"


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
) -> SimulationResult:
    """Run ``n_steps`` fixed steps from ``x0`` at t = 0 and evaluate the stored outputs.

    For a parametric loop the runtime parameters are the backend's ``p_value``.
    """
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (loop.n_states,):
        raise ValueError(f"x0 must have shape ({loop.n_states},), got {x0.shape}")
    if not np.isfinite(x0).all():
        raise ValueError(f"x0 must be finite; non-finite entry {loop.labels[int(np.argmin(np.isfinite(x0)))]}")
    stop_on_barrier = loop.design.is_barrier
    extra = [getattr(backend, "p_value", loop.p_value)] if loop.is_parametric else []
    outputs = loop.outputs
    n_w = int(loop.design.W.shape[0])
    nodes = loop.design.rbf.nodes if loop.design.rbf is not None else ()
    rows: dict[str, list] = {name: [] for name in ("t", "eta", "v", "W_norm", *OUTPUT_NAMES)}

    def store(ks: np.ndarray, xs: np.ndarray) -> None:
        if len(ks) == 0:
            return
        ts = ks * dt
        out = outputs.map(len(ks))(ts[None, :], xs.T, *extra)
        rows["t"].append(ts)
        rows["eta"].append(xs[:, 0:3])
        rows["v"].append(xs[:, 3:6])
        if n_w:
            splits = np.cumsum((6,) + nodes)
            rows["W_norm"].append(
                np.stack([np.linalg.norm(xs[:, splits[j] : splits[j + 1]], axis=1) for j in range(3)], axis=1)
            )
        else:
            rows["W_norm"].append(np.zeros((len(ks), 3)))
        for name, value in zip(OUTPUT_NAMES, out):
            arr = np.asarray(value).T
            rows[name].append(arr[:, 0] if arr.shape[1] == 1 else arr)

    t_start = time.perf_counter()
    store(np.array([0]), x0[None, :])
    max_ratio = np.asarray(loop.z1_ratio(0.0, x0, *extra)).ravel()
    max_tau = np.abs(np.asarray(outputs(0.0, x0, *extra)[OUTPUT_NAMES.index("tau")]).ravel())
    first_violation_k = 0 if (max_ratio >= 1.0).any() else None
    k, x = 0, x0
    flag, index = FLAG_OK, -1
    while k < n_steps:
        n = min(chunk_steps, n_steps - k)
        ch = backend.advance(k, x, n, dt, store_every, stop_on_barrier, divergence_limit)
        store(ch.k_store, ch.x_store)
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
    wall = time.perf_counter() - t_start
    arrays = {name: np.concatenate(vals) if vals else np.zeros(0) for name, vals in rows.items()}
    arrays["W_final"] = np.asarray(x[6:], dtype=float) if n_w else np.zeros(0)
    last_ratio = np.abs(arrays["z1"][-1]) / loop.design.Nb
    message = _stop_message(flag, index, k * dt, loop, x, last_ratio)
    metrics = _metrics(arrays, max_ratio, max_tau, first_violation_k, dt)
    return SimulationResult(arrays, STATUS[flag], message, metrics, wall, backend.name)


def _metrics(arrays, max_ratio, max_tau, first_violation_k, dt) -> dict:
    t = arrays["t"]
    z1 = arrays["z1"]
    finite = np.isfinite(z1).all(axis=1)
    t_end = t[-1]
    tail = finite & (t >= 0.9 * t_end)
    rms = np.sqrt(np.mean(z1[tail] ** 2, axis=0)) if tail.any() else np.full(3, np.nan)
    return {
        "max_ratio": [float(r) for r in max_ratio],
        "constraint_violated": bool(first_violation_k is not None),
        "first_violation_t": None if first_violation_k is None else float(first_violation_k * dt),
        "rms_z1_tail": [None if not np.isfinite(r) else float(r) for r in rms],
        "max_abs_tau": [float(v) for v in max_tau],
    }


def write_run(out_dir: str, result: SimulationResult, record: dict) -> None:
    """Write ``trajectory.npz`` and ``run.json`` (atomically: temp file, then rename)."""
    os.makedirs(out_dir, exist_ok=True)
    npz_tmp = os.path.join(out_dir, ".trajectory.npz.tmp")
    with open(npz_tmp, "wb") as fh:
        np.savez_compressed(fh, **result.arrays)
    os.replace(npz_tmp, os.path.join(out_dir, "trajectory.npz"))
    payload = dict(record)
    payload.update(
        {
            "wall_s": result.wall_s,
            "status": result.status,
            "message": result.message,
            "metrics": result.metrics,
            "backend": result.backend,
        }
    )
    json_tmp = os.path.join(out_dir, ".run.json.tmp")
    with open(json_tmp, "w") as fh:
        json.dump(payload, fh, indent=2, sort_keys=False)
        fh.write("\n")
    os.replace(json_tmp, os.path.join(out_dir, "run.json"))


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
