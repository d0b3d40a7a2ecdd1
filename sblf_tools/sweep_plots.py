"""Figures of a parameter sweep: heatmaps of the design study over the first two swept keys."""

from __future__ import annotations

import math
import os

import numpy as np

__all__ = ["heatmaps"]


def heatmaps(out_dir: str, params, rows: list[dict]) -> list[str]:
    """Heatmaps of max ratio, tracking error and control effort over the first two parameters.

    Where more parameters were swept, each cell shows the best value over the others. The numbers are the
    fixed-step run's; a cell whose verdict is not ``kept`` is labelled with its class (re-checked).
    """
    from .plots import plt, save_figure

    keys = [k for k, _ in params]
    xs = params[0][1]
    ys = params[1][1] if len(params) > 1 else [None]
    quantities = {
        "max_ratio": ("max_i |z1_i|/Nb_i", lambda r: r.get("max_ratio")),
        "rms_z1": ("max_i rms z1_i (last 10%)", lambda r: _maxnone(r.get("rms_z1_tail"))),
        "max_tau": ("max_i max_t |tau_i|", lambda r: _maxnone(r.get("max_abs_tau"))),
    }
    written = []
    classes: dict[tuple[int, int], str] = {}
    for r in rows:  # the verdict of each cell (several: the worst one, in CLASSES order reversed)
        i = ys.index(r["params"][keys[1]]) if len(keys) > 1 else 0
        j = xs.index(r["params"][keys[0]])
        c = r.get("verdict") or "failed"
        if classes.get((i, j), "kept") == "kept":
            classes[(i, j)] = c
    for qname, (label, get) in quantities.items():
        grid = np.full((len(ys), len(xs)), np.nan)
        for r in rows:
            value = get(r) if r["status"] != "failed" else None
            if value is None or not math.isfinite(value):
                continue
            i = ys.index(r["params"][keys[1]]) if len(keys) > 1 else 0
            j = xs.index(r["params"][keys[0]])
            grid[i, j] = value if np.isnan(grid[i, j]) else min(grid[i, j], value)
        fig, ax = plt.subplots(figsize=(1.2 + 0.9 * len(xs), 1.0 + 0.7 * len(ys)), constrained_layout=True)
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(xs)), [str(x) for x in xs])
        ax.set_xlabel(keys[0])
        if len(keys) > 1:
            ax.set_yticks(range(len(ys)), [str(y) for y in ys])
            ax.set_ylabel(keys[1])
        else:
            ax.set_yticks([])
        for i in range(len(ys)):
            for j in range(len(xs)):
                text = "fail" if np.isnan(grid[i, j]) else f"{grid[i, j]:.3g}"
                if classes.get((i, j), "kept") != "kept":
                    text += f"\n{classes[(i, j)]}"
                ax.text(j, i, text, ha="center", va="center", color="w", fontsize=7)
        fig.colorbar(im, ax=ax, label=label)
        ax.set_title(label, fontsize=9)
        written += save_figure(fig, os.path.join(out_dir, f"heatmap_{qname}"))
    return written


def _maxnone(values):
    if not values:
        return None
    vals = [v for v in values if v is not None]
    return max(vals) if len(vals) == len(values) else None
