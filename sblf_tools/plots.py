"""Figures drawn from saved runs (trajectory.npz + run.json), never from live simulations.

The paper's Section IV figures: eta vs eta_d (Figs. 2, 6), z1 with the barrier (Figs. 3, 7), z2 (Figs. 4, 8),
tau (Figs. 5, 9); plus the evidence figures the reproduction needs: V1/V2(t) and the NN output against
the function it is meant to approximate. A user restyles by editing AXIS_STYLE or calling these
functions on their own runs.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = [
    "SavedRun",
    "load_run",
    "AXIS_STYLE",
    "plot_eta",
    "plot_z1",
    "plot_z2",
    "plot_tau",
    "plot_lyapunov",
    "plot_nn_fit",
    "save_figure",
    "FIGURES",
]

# One colour per axis throughout (x, y, psi), as a reader compares Figs. 2-9 side by side.
AXIS_STYLE = (
    {"color": "#1f77b4", "label": "x"},
    {"color": "#d62728", "label": "y"},
    {"color": "#2ca02c", "label": r"$\psi$"},
)
UNITS_POS = ("m", "m", "rad")
UNITS_VEL = ("m/s", "m/s", "rad/s")
UNITS_TAU = ("N", "N", "N m")

plt.rcParams.update({"svg.hashsalt": "sblf_tools", "figure.dpi": 100, "savefig.dpi": 110, "font.size": 9})


@dataclass
class SavedRun:
    path: str
    arrays: dict
    record: dict

    @property
    def Nb(self) -> np.ndarray:
        c = self.record["config"]["constraints"]
        return np.asarray(c["Nc1"], float) - np.asarray(c["A0"], float)

    @property
    def title(self) -> str:
        name = os.path.basename(os.path.normpath(self.path))
        return f"{self.record['law']} ({self.record['variant']}), run '{name}'"


def load_run(path: str) -> SavedRun:
    with np.load(os.path.join(path, "trajectory.npz")) as data:
        arrays = {k: data[k] for k in data.files}
    with open(os.path.join(path, "run.json")) as fh:
        record = json.load(fh)
    return SavedRun(path, arrays, record)


def _three_axes(title: str, ylabel: str):
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 6.0), sharex=True, constrained_layout=True)
    fig.suptitle(title)
    axes[-1].set_xlabel("t [s]")
    return fig, axes


def _mark_stop(ax, run: SavedRun) -> None:
    if run.record.get("status") != "completed":
        ax.axvline(run.arrays["t"][-1], color="k", lw=0.8, ls=":")


def plot_eta(run: SavedRun):
    """eta (solid) against eta_d (dashed), Figs. 2 and 6."""
    t, eta, eta_d = run.arrays["t"], run.arrays["eta"], run.arrays["eta_d"]
    fig, axes = _three_axes(f"eta vs eta_d: {run.title}", "")
    for i, ax in enumerate(axes):
        st = AXIS_STYLE[i]
        ax.plot(t, eta[:, i], color=st["color"], lw=1.2, label=r"$\eta$")
        ax.plot(t, eta_d[:, i], color="k", lw=0.9, ls="--", label=r"$\eta_d$")
        ax.set_ylabel(f"{st['label']} [{UNITS_POS[i]}]")
        _mark_stop(ax, run)
    axes[0].legend(loc="upper right", fontsize=8)
    return fig


def plot_z1(run: SavedRun):
    """z1 with the barrier lines +-Nb1 (dashed), Figs. 3 and 7."""
    t, z1 = run.arrays["t"], run.arrays["z1"]
    Nb = run.Nb
    fig, axes = _three_axes(f"tracking error z1 and barrier: {run.title}", "")
    for i, ax in enumerate(axes):
        st = AXIS_STYLE[i]
        ax.plot(t, z1[:, i], color=st["color"], lw=1.2)
        for s in (1, -1):
            ax.axhline(s * Nb[i], color="k", ls="--", lw=0.9)
        ax.set_ylabel(f"z1 {st['label']} [{UNITS_POS[i]}]")
        _mark_stop(ax, run)
    return fig


def plot_z2(run: SavedRun):
    """z2 = v - alpha1, Figs. 4 and 8."""
    t, z2 = run.arrays["t"], run.arrays["z2"]
    fig, axes = _three_axes(f"z2 = v - alpha1: {run.title}", "")
    for i, ax in enumerate(axes):
        st = AXIS_STYLE[i]
        ax.plot(t, z2[:, i], color=st["color"], lw=1.0)
        ax.set_ylabel(f"z2 {st['label']} [{UNITS_VEL[i]}]")
        _mark_stop(ax, run)
    return fig


def plot_tau(run: SavedRun):
    """Control input tau, Figs. 5 and 9."""
    t, tau = run.arrays["t"], run.arrays["tau"]
    fig, axes = _three_axes(f"control input tau: {run.title}", "")
    for i, ax in enumerate(axes):
        st = AXIS_STYLE[i]
        ax.plot(t, tau[:, i], color=st["color"], lw=1.0)
        ax.set_ylabel(f"tau {st['label']} [{UNITS_TAU[i]}]")
        _mark_stop(ax, run)
    return fig


def plot_lyapunov(run: SavedRun):
    """V1(t) and V1 + 1/2 z2^T M z2 (the known part of V2), log scale."""
    t = run.arrays["t"]
    fig, ax = plt.subplots(figsize=(6.4, 3.0), constrained_layout=True)
    for name, style in (("V1", "-"), ("V2", "--")):
        y = np.asarray(run.arrays[name], float)
        ok = np.isfinite(y) & (y > 0)
        ax.semilogy(t[ok], y[ok], ls=style, color="k", lw=1.0, label=name if name == "V1" else r"V1 + $\frac{1}{2}z_2^T M z_2$")
    _mark_stop(ax, run)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("V [-]")
    ax.set_title(f"Lyapunov functions: {run.title}")
    ax.legend(fontsize=8)
    return fig


def plot_nn_fit(run: SavedRun):
    """The NN output W_hat^T S(Z) against f = Cv + Dv + g - d + M alpha1_dot it should approximate, eq. (22)."""
    t, nn, f = run.arrays["t"], run.arrays["nn_out"], run.arrays["f_model"]
    fig, axes = _three_axes(f"NN output vs the function of eq. (22): {run.title}", "")
    for i, ax in enumerate(axes):
        st = AXIS_STYLE[i]
        ax.plot(t, f[:, i], color="k", lw=0.9, label="f (true)")
        ax.plot(t, nn[:, i], color=st["color"], lw=1.1, label=r"$\hat W^T S(Z)$")
        ax.set_ylabel(f"{st['label']} [{UNITS_TAU[i]}]")
        _mark_stop(ax, run)
    axes[0].legend(loc="upper right", fontsize=8)
    return fig


FIGURES = {
    "eta": plot_eta,
    "z1": plot_z1,
    "z2": plot_z2,
    "tau": plot_tau,
    "lyapunov": plot_lyapunov,
    "nn_fit": plot_nn_fit,
}


def save_figure(fig, path_stem: str) -> list[str]:
    """Write ``<stem>.png`` and ``<stem>.svg`` (SVG without a date, so reruns are byte-stable)."""
    paths = []
    for ext in ("png", "svg"):
        path = f"{path_stem}.{ext}"
        meta = {"Date": None} if ext == "svg" else {"Software": None}
        fig.savefig(path, metadata=meta)
        paths.append(path)
    plt.close(fig)
    return paths
