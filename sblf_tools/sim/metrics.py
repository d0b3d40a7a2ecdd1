"""The metrics of run.json: per-axis extrema over every step, tail and windowed rms of z1 over the stored rows."""

from __future__ import annotations

import numpy as np

__all__ = ["run_metrics", "finite_or_none", "windowed_rms", "RMS_WINDOW_S"]

RMS_WINDOW_S = 10.0  # s, the window of metrics.rms_z1_windows


def run_metrics(arrays, max_ratio, max_ratio_t, max_tau, first_violation_t_or_k, dt, Nc1=None) -> dict:
    """The metrics of run.json from the stored rows and the every-step maxima.

    ``max_ratio`` / ``min_gap`` / ``max_abs_tau`` cover every step (for the reference integrator:
    every accepted step, with the closest approach located between steps); ``max_eta_ratio``,
    ``rms_z1_tail`` and ``rms_z1_windows`` are taken over the stored rows. The first violation is a
    step index (times ``dt``) or, with ``dt = None``, already a time. Non-finite values become None.
    """
    t = arrays["t"]
    z1 = arrays["z1"]
    z1 = z1.reshape(len(z1), -1)
    finite = np.isfinite(z1).all(axis=1)
    t_end = t[-1]
    tail = finite & (t >= 0.9 * t_end)
    rms = np.sqrt(np.mean(z1[tail] ** 2, axis=0)) if tail.any() else np.full(z1.shape[1], np.nan)
    max_ratio = np.asarray(max_ratio, dtype=float)
    fv = first_violation_t_or_k
    first_t = None if fv is None else float(fv * dt if dt is not None else fv)
    metrics = {
        "max_ratio": [finite_or_none(r) for r in max_ratio],
        "min_gap": [finite_or_none(1.0 - r) for r in max_ratio],
        "min_gap_t": [finite_or_none(v) for v in np.asarray(max_ratio_t, dtype=float)],
        "constraint_violated": bool(fv is not None),
        "first_violation_t": first_t,
        "rms_z1_tail": [finite_or_none(r) for r in rms],
        "rms_z1_windows": windowed_rms(t[finite], z1[finite]),
        "max_abs_tau": [finite_or_none(v) for v in max_tau],
    }
    if Nc1 is not None:
        eta = arrays["eta"]
        ok = np.isfinite(eta).all(axis=1)
        ratio = np.abs(eta[ok]) / np.asarray(Nc1, dtype=float) if ok.any() else np.full((1, eta.shape[1]), np.nan)
        metrics["max_eta_ratio"] = [finite_or_none(r) for r in ratio.max(axis=0)]
    return metrics


def finite_or_none(value) -> float | None:
    value = float(value)
    return value if np.isfinite(value) else None


def windowed_rms(t: np.ndarray, z1: np.ndarray, window: float = RMS_WINDOW_S) -> dict:
    """rms of z1 per axis over consecutive windows [k w, (k+1) w) of the stored rows: Theorem 3.2's
    asymptotic tracking shows as a sequence decaying to 0, an ultimate bound as a plateau."""
    if len(t) == 0:
        return {"window_s": window, "t_start": [], "rms": []}
    n_win = max(1, int(np.ceil(t[-1] / window - 1e-9)))
    starts, values = [], []
    for k in range(n_win):
        sel = (t >= k * window) & ((t < (k + 1) * window) if k < n_win - 1 else (t <= t[-1]))
        if sel.any():
            starts.append(k * window)
            values.append([float(v) for v in np.sqrt(np.mean(z1[sel] ** 2, axis=0))])
    return {"window_s": window, "t_start": starts, "rms": values}
