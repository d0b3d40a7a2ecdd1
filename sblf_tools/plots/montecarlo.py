"""Figures of a Monte Carlo study: empirical CDFs of the closest approach and of the peak torque, and the
drawn quantities that go with the worst runs."""

from __future__ import annotations

import os

import numpy as np

from ..model.uncertainty import PLANT_GROUPS
from ..model.vessel import AXES
from .pyplot import plt
from .runs import save_figure

__all__ = ["montecarlo_figures", "ecdf"]

_UNITS = ("N", "N", "N m")
_CLASS_COLOURS = {"kept": "tab:green", "crossed": "tab:red", "unresolved": "tab:orange", "diverged": "tab:purple",
                  "nonfinite": "black", "interrupted": "tab:gray"}


def ecdf(values) -> tuple[np.ndarray, np.ndarray]:
    """(sorted finite values, i/n): the empirical CDF as steps."""
    v = np.sort(np.array([x for x in values if x is not None and np.isfinite(x)], dtype=float))
    return v, np.arange(1, len(v) + 1) / max(len(v), 1)


def _min_gap(r) -> float | None:
    g = [x for x in r["min_gap"] if x is not None]
    return min(g) if len(g) == 3 else None


def _fig_min_gap(rows, n):
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for i, axis in enumerate(AXES):
        v, p = ecdf([r["min_gap"][i] for r in rows])
        ax.step(v, p, where="post", label=f"axis {axis}")
    v, p = ecdf([_min_gap(r) for r in rows])
    ax.step(v, p, where="post", color="black", lw=1.6, label="min over axes")
    ax.axvline(0.0, color="tab:red", ls="--", lw=1, label="barrier (gap 0)")
    ax.set_xlabel("closest approach 1 - max_t |z1_i|/Nb1_i")
    ax.set_ylabel("fraction of runs")
    ax.set_title(f"Closest approach to the barrier, empirical CDF ({n} runs)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _fig_peak_tau(rows, n, tau_max):
    fig, axes = plt.subplots(1, 3, figsize=(9.0, 3.0))
    for i, ax in enumerate(axes):
        v, p = ecdf([r["peak_abs_tau"][i] for r in rows])
        ax.step(v, p, where="post", color="tab:blue")
        if tau_max is not None and tau_max[i] is not None:
            ax.axvline(tau_max[i], color="tab:red", ls="--", lw=1, label="actuator limit")
            ax.legend(fontsize=7)
        ax.set_xlabel(f"peak |tau_{AXES[i]}| [{_UNITS[i]}]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction of runs")
    fig.suptitle(f"Peak commanded torque, empirical CDF ({n} runs)", fontsize=9)
    fig.tight_layout()
    return fig


def _scalar_draws(rows) -> dict[str, np.ndarray]:
    """Every drawn scalar that varies, labelled as in runs.csv (e.g. plant.D[Xu], disturbance.bias[y])."""

    out = {label: np.array([r["draws"][key][i] for r in rows], dtype=float) for label, key, i in draw_columns(rows)}
    return {k: v for k, v in out.items() if np.ptp(v) > 0}


def _rank(v: np.ndarray) -> np.ndarray:
    order = np.argsort(v, kind="stable")
    r = np.empty(len(v))
    r[order] = np.arange(len(v))
    return r


def influential_draws(rows, k: int = 6) -> list[tuple[str, float]]:
    """The drawn scalars with the largest |Spearman rank correlation| with the closest approach."""
    gaps = np.array([_min_gap(r) if _min_gap(r) is not None else -1.0 for r in rows])
    scored = []
    for label, v in _scalar_draws(rows).items():
        rg, rv = _rank(gaps), _rank(v)
        c = np.corrcoef(rg, rv)[0, 1] if np.std(rg) > 0 and np.std(rv) > 0 else 0.0
        scored.append((label, float(c)))
    scored.sort(key=lambda t: (-abs(t[1]), t[0]))
    return scored[:k]


def _fig_worst(rows, n):
    top = influential_draws(rows)
    if not top:
        return None
    draws = _scalar_draws(rows)
    gaps = np.array([_min_gap(r) if _min_gap(r) is not None else np.nan for r in rows])
    worst = set(np.argsort(np.where(np.isnan(gaps), -np.inf, gaps), kind="stable")[:10])
    cols = min(3, len(top))
    nrows = (len(top) + cols - 1) // cols
    fig, axes = plt.subplots(nrows, cols, figsize=(3.2 * cols, 2.7 * nrows), squeeze=False)
    classes = [r["class"] for r in rows]
    for ax, (label, corr) in zip(axes.flat, top):
        for cls, colour in _CLASS_COLOURS.items():
            sel = np.array([c == cls for c in classes])
            if sel.any():
                ax.scatter(draws[label][sel], gaps[sel], s=9, color=colour, label=cls)
        idx = sorted(worst)
        ax.scatter(draws[label][idx], gaps[idx], s=40, facecolors="none", edgecolors="black", lw=0.8,
                   label="10 worst")
        ax.axhline(0.0, color="tab:red", ls="--", lw=0.8)
        ax.set_xlabel(label, fontsize=8)
        ax.set_title(f"Spearman rho = {corr:+.2f}", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(top):]:
        ax.axis("off")
    for row_axes in axes:
        row_axes[0].set_ylabel("closest approach (min over axes)", fontsize=8)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=7, frameon=False)
    fig.suptitle(f"Closest approach against the most influential draws ({n} runs)", fontsize=9)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return fig


def montecarlo_figures(out_dir: str, rows: list[dict], summary: dict) -> list[str]:
    """Write the figures under ``out_dir/figures``; return their paths relative to ``out_dir``."""
    fig_dir = os.path.join(out_dir, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    n = len(rows)
    tau_max = None
    cfg_limit = summary["config"].get("actuator", {}).get("tau_max") or None
    draws = summary["uncertainty"]["draws"].get("actuator.tau_max")
    if cfg_limit and not draws:
        tau_max = cfg_limit
    written = []
    for stem, fig in (("mc_min_gap_cdf", _fig_min_gap(rows, n)), ("mc_peak_tau_cdf", _fig_peak_tau(rows, n, tau_max)),
                      ("mc_worst_draws", _fig_worst(rows, n))):
        if fig is None:
            continue
        written += [os.path.relpath(p, out_dir) for p in save_figure(fig, os.path.join(fig_dir, stem))]
    return written


def draw_columns(rows: list[dict]) -> list[tuple[str, str, int]]:
    """(label, draw key, index) of every drawn number of a study's rows, in the order of runs.csv."""
    cols = []
    keys = []
    for r in rows:
        for k in r["draws"]:
            if k not in keys:
                keys.append(k)
    for k in keys:
        size = len(rows[0]["draws"][k])
        group = k[6:] if k.startswith("plant.") else None
        for i in range(size):
            label = f"{k}[{PLANT_GROUPS[group][i]}]" if group in PLANT_GROUPS else (
                f"{k}[{AXES[i]}]" if size == 3 else k)
            cols.append((label, k, i))
    return cols
