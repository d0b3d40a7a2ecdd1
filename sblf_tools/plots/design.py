"""Figures of a declared design's report (design_report.py), drawn from saved trajectories, never live runs.

Per variant: the tracking figure (z1_i(t) inside the corridor (-k_lower_i(t), k_upper_i(t)), shaded, so that a
narrowing or asymmetric constraint is visible; eta_i against eta_d,i) and the control figure (commanded and
applied tau_i, V1 and V2 on a log axis). Across variants: the closest constraint margin over time,
min_i 1 - ratio_i(t) (ratio_i = z1_i / k_upper_i or -z1_i / k_lower_i, constraint.Constraint.ratio).

PNG only, byte-reproducible: Agg renders deterministically, and the one varying chunk matplotlib writes (the
"Software" text, which names the matplotlib version) is dropped, as in plots.save_figure.
"""

from __future__ import annotations

import numpy as np

from .pyplot import plt

__all__ = ["plot_tracking", "plot_control", "plot_margin", "save_png", "GAP_FLOOR"]

GAP_FLOOR = 1e-16  # a gap <= 0 (crossed) or below double precision is drawn here on the log axis
_AXIS_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#8c564b", "#e377c2")
_RC = {"figure.dpi": 100, "savefig.dpi": 110, "font.size": 8}


def _colour(i: int) -> str:
    return _AXIS_COLOURS[i % len(_AXIS_COLOURS)]


def _column(a: np.ndarray, i: int) -> np.ndarray:
    """Column i of an N x n array (an N-vector is axis 0)."""
    a = np.asarray(a, float)
    return a if a.ndim == 1 else a[:, i]


def _mark_stop(ax, t_end: float, completed: bool) -> None:
    if not completed:
        ax.axvline(t_end, color="k", lw=0.8, ls=":", label=f"run stopped (t = {t_end:.6g} s)")


def _legend_below(fig, axes) -> None:
    """One legend under the panels, each label once (bounds and stop lines repeat on every panel)."""
    seen: dict[str, object] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=min(len(seen), 4),
                   fontsize=7, frameon=False)


def plot_tracking(arrays: dict, k_lower: np.ndarray, k_upper: np.ndarray, axis_names, title: str,
                  completed: bool = True):
    """Left: z1_i(t) with the bounds -k_lower_i(t), k_upper_i(t) drawn and the admissible band shaded;
    right: eta_i (solid) against eta_d,i (dashed) inside the admissible band of eta (eta_d - k_lower, eta_d + k_upper).
    ``k_lower``, ``k_upper``: N x n, on the rows of ``arrays``."""
    t = np.asarray(arrays["t"], float)
    n = len(axis_names)
    with plt.rc_context(_RC):
        fig, axes = plt.subplots(n, 2, figsize=(8.0, 1.9 * n + 1.0), sharex=True, squeeze=False,
                                 constrained_layout=True)
        fig.suptitle(title)
        for i, name in enumerate(axis_names):
            lo, up = -_column(k_lower, i), _column(k_upper, i)
            ax = axes[i, 0]
            ax.fill_between(t, lo, up, color="0.92", lw=0, label="admissible: -k_lower(t) < z1 < k_upper(t)")
            ax.plot(t, up, color="k", ls="--", lw=0.8, label="bounds k_upper(t), -k_lower(t)")
            ax.plot(t, lo, color="k", ls="--", lw=0.8)
            ax.plot(t, _column(arrays["z1"], i), color=_colour(i), lw=1.1, label="z1")
            ax.set_ylabel(f"z1 {name}")
            _mark_stop(ax, float(t[-1]), completed)
            ax = axes[i, 1]
            eta_d = _column(arrays["eta_d"], i)
            # the output constraint itself: eta_d - k_lower < eta < eta_d + k_upper (the corridor's walls)
            ax.fill_between(t, eta_d + lo, eta_d + up, color="0.92", lw=0, label="admissible eta")
            ax.plot(t, _column(arrays["eta"], i), color=_colour(i), lw=1.1, label="eta")
            ax.plot(t, eta_d, color="k", ls="--", lw=0.8, label="eta_d")
            ax.set_ylabel(f"eta {name}")
            _mark_stop(ax, float(t[-1]), completed)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        _legend_below(fig, axes.ravel())
    return fig


def _positive(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    y = np.asarray(y, float)
    ok = np.isfinite(y) & (y > 0)
    return t[ok], y[ok]


def plot_control(arrays: dict, axis_names, title: str, completed: bool = True):
    """One panel per axis: commanded tau_i (the law's output) and tau_applied,i (after the actuator limit, what
    reaches the plant); last panel: V1 and V2 on a log axis (values <= 0 are not drawn)."""
    t = np.asarray(arrays["t"], float)
    n = len(axis_names)
    applied = arrays.get("tau_applied", arrays["tau"])
    with plt.rc_context(_RC):
        fig, axes = plt.subplots(n + 1, 1, figsize=(6.4, 1.6 * (n + 1) + 1.0), sharex=True, squeeze=False,
                                 constrained_layout=True)
        axes = axes[:, 0]
        fig.suptitle(title)
        for i, name in enumerate(axis_names):
            ax = axes[i]
            ax.plot(t, _column(arrays["tau"], i), color=_colour(i), lw=1.1, label="tau (commanded)")
            ax.plot(t, _column(applied, i), color="k", ls="--", lw=0.8, label="tau_applied")
            ax.set_ylabel(f"tau {name}")
            _mark_stop(ax, float(t[-1]), completed)
        ax = axes[-1]
        for key, style in (("V1", "-"), ("V2", "--")):
            if key in arrays:
                tt, yy = _positive(t, arrays[key])
                ax.semilogy(tt, yy, color="k", ls=style, lw=1.0, label=key)
        ax.set_ylabel("V [-]")
        ax.set_xlabel("t [s]")
        _mark_stop(ax, float(t[-1]), completed)
        _legend_below(fig, axes)
    return fig


def plot_margin(series: dict[str, dict], title: str):
    """min_i 1 - ratio_i(t) of every variant on a log axis (0 = the constraint); ``series[name]`` holds "t",
    "gap" (N, the minimum over axes) and "label" (legend text with the verdict)."""
    styles = ("-", "--", "-.", ":")
    with plt.rc_context(_RC):
        fig, ax = plt.subplots(figsize=(6.4, 3.2), constrained_layout=True)
        lowest = 1.0
        for k, (name, s) in enumerate(series.items()):
            gap = np.maximum(np.asarray(s["gap"], float), GAP_FLOOR)
            lowest = min(lowest, float(np.min(gap)))
            ax.semilogy(s["t"], gap, color=_colour(k), ls=styles[k % len(styles)], lw=1.1, label=s.get("label", name))
        if lowest <= GAP_FLOOR:
            ax.axhline(GAP_FLOOR, color="k", lw=0.6, ls=":", label=f"gap <= {GAP_FLOOR:g} (or crossed) drawn here")
        # the range the data need (a decade below the closest approach), not down to the floor
        ax.set_ylim(max(GAP_FLOOR / 3, lowest / 10), 2.0)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("min over axes of 1 - ratio_i")
        ax.set_title(title)
        ax.legend(fontsize=7, loc="lower right")
    return fig


def save_png(fig, path) -> None:
    """Write ``fig`` as PNG without the "Software" chunk (byte-stable across reruns), then close it.

    Saved under _RC too: savefig reads savefig.dpi at save time, and the process-wide value differs between
    `sblf report` and `sblf reproduce` (plots.py sets 110 when imported), which made the same report's PNGs differ.
    """
    with plt.rc_context(_RC):
        fig.savefig(path, format="png", metadata={"Software": None})
    plt.close(fig)
