"""Figures: of a run (the paper's Figs. 2-9), of a declared design, of a sweep and of a Monte Carlo study."""

from __future__ import annotations

from .montecarlo import draw_columns, montecarlo_figures
from .runs import plot_eta, plot_tau, plot_z1, plot_z2, save_figure
from .sweep import heatmaps

__all__ = ["plot_eta", "plot_z1", "plot_z2", "plot_tau", "save_figure", "montecarlo_figures", "draw_columns", "heatmaps"]
