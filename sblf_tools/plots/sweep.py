"""Figures of a parameter sweep: heatmaps of the design study over the first two swept keys.

The work is split so that each choice can be tested on its own: :func:`sweep_cells` gathers the rows into
cells, :func:`cell_label` and :func:`text_colour` decide what a cell says and in which colour,
:func:`heatmap_figures` draws the figures and :func:`heatmaps` writes them.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from ..sim.verdict import CLASSES
from .pyplot import plt
from .runs import save_figure

__all__ = ["QUANTITIES", "Cell", "sweep_cells", "cell_label", "format_ratio", "text_colour", "heatmap_figures",
           "heatmaps"]


def max_or_none(values):
    if not values:
        return None
    vals = [v for v in values if v is not None]
    return max(vals) if len(vals) == len(values) else None


# name -> (colour bar label with units, value of one results row). The maxima run over the three axes, whose
# units differ (x, y in m or N; psi in rad or N m): the label says so.
QUANTITIES = {
    "max_ratio": ("max_i max_t |z1_i|/Nb1_i [-] (1 = barrier)", lambda r: r.get("max_ratio")),
    "rms_z1": ("max_i rms z1_i, last 10% [m or rad]", lambda r: max_or_none(r.get("rms_z1_tail"))),
    "max_tau": ("max_i max_t |tau_i| [N or N m]", lambda r: max_or_none(r.get("max_abs_tau"))),
}
_TITLES = {"max_ratio": "closest approach to the barrier", "rms_z1": "tracking error", "max_tau": "control effort"}
HATCH = "///"  # the mark of a cell whose verdict is not kept


@dataclass
class Cell:
    """The rows of one (x, y) grid cell: several when more than two keys were swept."""

    rows: list = field(default_factory=list)

    @property
    def failed(self) -> bool:
        """Every run of the cell failed (no numbers at all)."""
        return bool(self.rows) and all(r["status"] == "failed" for r in self.rows)

    @property
    def verdict(self) -> str | None:
        """The worst verdict of the cell (later in verdict.CLASSES is worse; a failed run is worst), None if
        the cell has no rows."""
        order = {c: k for k, c in enumerate(CLASSES)}
        worst = None
        for r in self.rows:
            c = "failed" if r["status"] == "failed" else (r.get("verdict") or "failed")
            if worst is None or order.get(c, len(order)) > order.get(worst, len(order)):
                worst = c
        return worst

    def value(self, get) -> float | None:
        """The best (smallest) finite value of the quantity over the cell's runs that did not fail."""
        vals = [get(r) for r in self.rows if r["status"] != "failed"]
        vals = [float(v) for v in vals if v is not None and math.isfinite(v)]
        return min(vals) if vals else None


def sweep_cells(params, rows: list[dict]) -> tuple[list, list, dict[tuple[int, int], Cell]]:
    """(x values, y values, {(i, j): Cell}) over the first two swept keys (y = [None] for a 1-D sweep)."""
    keys = [k for k, _ in params]
    xs = list(params[0][1])
    ys = list(params[1][1]) if len(params) > 1 else [None]
    cells = {(i, j): Cell() for i in range(len(ys)) for j in range(len(xs))}
    for r in rows:
        i = ys.index(r["params"][keys[1]]) if len(keys) > 1 else 0
        j = xs.index(r["params"][keys[0]])
        cells[(i, j)].rows.append(r)
    return xs, ys, cells


def format_ratio(value: float) -> str:
    """|z1|/Nb with 4 significant digits, more where needed so that the printed number lies on the same side
    of 1 as the value (1.0007 never prints as "1", 0.99996 never as "1")."""
    for digits in range(4, 18):
        text = f"{value:.{digits}g}"
        shown = float(text)
        if (shown > 1.0) == (value > 1.0) and (shown < 1.0) == (value < 1.0):
            return text
    return repr(value)


def cell_label(quantity: str, value: float | None, verdict: str | None, failed: bool = False) -> tuple[str, bool]:
    """The text of one heatmap cell and whether it is marked (hatched): its verdict is not ``kept``, or (max
    ratio) the fixed-step run reached the barrier.

    A cell without a number says why: "no data" (no run, or no finite value) or "failed". A max-ratio cell at
    or past the barrier (ratio >= 1) is always marked and carries its class, or, for a fixed-step crossing
    that the reference solution did not confirm, says so.
    """
    if verdict is None:
        return "no data", False
    if failed:
        return "failed", True
    marked = verdict != "kept"
    if value is None:
        return ("no data" + (f"\n{verdict}" if marked else "")), marked
    if quantity == "max_ratio":
        text = format_ratio(value)
        if marked:
            text += f"\n{verdict}"
        elif value >= 1.0:
            text += "\nRK4 >= 1,\nkept (ref.)"
        return text, marked or value >= 1.0
    text = f"{value:.0f}" if 1e4 <= abs(value) < 1e7 else f"{value:.4g}"
    return (text + (f"\n{verdict}" if marked else "")), marked


def text_colour(rgba) -> str:
    """Black or white, whichever contrasts more with the background ``rgba`` (WCAG relative luminance: black
    above 0.179, where both contrasts are equal)."""
    lin = [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in rgba[:3]]
    lum = 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]
    return "k" if lum > 0.179 else "w"


def heatmap_figures(params, rows: list[dict]) -> dict:
    """The heatmaps of max ratio, tracking error and control effort over the first two parameters, as
    ``{name: Figure}`` (unsaved; :func:`heatmaps` writes them).

    Where more parameters were swept, each cell shows the best value over the others and the worst verdict.
    The numbers are the fixed-step run's; a cell whose verdict is not ``kept`` is hatched and labelled with
    its class (the re-checked one).
    """
    import matplotlib.colors as mcolors  # matplotlib: heavy, loaded only where a figure is drawn
    import matplotlib.patches as mpatches  # matplotlib: heavy, loaded only where a figure is drawn


    keys = [k for k, _ in params]
    xs, ys, cells = sweep_cells(params, rows)
    figures = {}
    for qname, (label, get) in QUANTITIES.items():
        grid = np.full((len(ys), len(xs)), np.nan)
        for (i, j), cell in cells.items():
            v = cell.value(get)
            if v is not None:
                grid[i, j] = v
        cmap = plt.get_cmap("viridis").with_extremes(bad="0.85")  # cells without a number: light grey, black text
        finite = grid[np.isfinite(grid)]
        norm = mcolors.Normalize(*(finite.min(), finite.max()) if finite.size else (0.0, 1.0))
        size = (max(3.6, 1.6 + 0.9 * len(xs)), max(2.8, 1.3 + 0.7 * len(ys)))
        fig, ax = plt.subplots(figsize=size, constrained_layout=True)
        im = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap=cmap, norm=norm)
        ax.set_xticks(range(len(xs)), [str(x) for x in xs])
        ax.set_xlabel(keys[0])
        if len(keys) > 1:
            ax.set_yticks(range(len(ys)), [str(y) for y in ys])
            ax.set_ylabel(keys[1])
        else:
            ax.set_yticks([])
        any_marked = False
        for (i, j), cell in sorted(cells.items()):
            value = None if np.isnan(grid[i, j]) else float(grid[i, j])
            text, marked = cell_label(qname, value, cell.verdict, cell.failed)
            background = cmap.get_bad() if value is None else cmap(norm(value))
            colour = text_colour(background)
            if marked:
                any_marked = True
                ax.add_patch(mpatches.Rectangle((j - 0.5, i - 0.5), 1.0, 1.0, fill=False, hatch=HATCH,
                                                edgecolor=colour, alpha=0.35, lw=0.0))
            ax.text(j, i, text, ha="center", va="center", color=colour, fontsize=7,
                    fontweight="bold" if marked else "normal")
        cbar = fig.colorbar(im, ax=ax)
        cbar.set_label(label, fontsize=8)
        cbar.ax.ticklabel_format(useOffset=False)  # ratios next to 1 read as themselves, not as "+1" offsets
        note = "\nhatched: verdict not kept" + (" or ratio >= 1" if qname == "max_ratio" else "")
        ax.set_title(_TITLES[qname] + (note if any_marked else ""), fontsize=8)
        figures[qname] = fig
    return figures


def heatmaps(out_dir: str, params, rows: list[dict]) -> list[str]:
    """Write ``heatmap_<quantity>.png`` / ``.svg`` of :func:`heatmap_figures` to ``out_dir``; the paths written."""
    written = []
    for qname, fig in heatmap_figures(params, rows).items():
        written += save_figure(fig, os.path.join(out_dir, f"heatmap_{qname}"))
    return written
