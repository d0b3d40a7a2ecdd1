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

import numpy as np

from .pyplot import plt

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
    "decisive_arrays",
    "plot_overlay",
    "plot_approach",
    "plot_dt_study",
    "plot_actuator_study",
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



@dataclass
class SavedRun:
    path: str
    arrays: dict
    record: dict
    recheck_arrays: dict | None = None  # the reference solution of a re-checked run

    @property
    def Nb(self) -> np.ndarray:
        c = self.record["config"]["constraints"]
        return np.asarray(c["Nc1"], float) - np.asarray(c["A0"], float)

    @property
    def Nc1(self) -> np.ndarray:
        return np.asarray(self.record["config"]["constraints"]["Nc1"], float)

    @property
    def title(self) -> str:
        name = os.path.basename(os.path.normpath(self.path))
        return f"{self.record['law']} ({self.record['variant']}), run '{name}'"


def load_run(path: str) -> SavedRun:
    with np.load(os.path.join(path, "trajectory.npz")) as data:
        arrays = {k: data[k] for k in data.files}
    with open(os.path.join(path, "run.json")) as fh:
        record = json.load(fh)
    run = SavedRun(path, arrays, record)
    recheck = os.path.join(path, "recheck_trajectory.npz")
    if os.path.exists(recheck):
        with np.load(recheck) as data:
            run.recheck_arrays = {k: data[k] for k in data.files}
    return run


def decisive_arrays(run: SavedRun) -> dict:
    """The trajectory that decides the run's verdict: the reference solution of a re-checked run."""
    return run.recheck_arrays if run.recheck_arrays is not None else run.arrays


def _three_axes(title: str, ylabel: str):
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 6.0), sharex=True, constrained_layout=True)
    fig.suptitle(title)
    axes[-1].set_xlabel("t [s]")
    return fig, axes


def _stop_label(run: SavedRun) -> str:
    """The legend entry of the dotted stop line: where the run stopped, why, and its verdict."""
    v = run.record.get("verdict", {})
    status = run.record.get("status")
    t_end = float(run.arrays["t"][-1])
    if status == "barrier":
        art = v.get("fixed_step_artefact")
        what = {True: "artefact: the reference solution does not cross", False: "confirmed by the reference solution",
                None: "not re-checked / undecided"}[art]
        why = f"fixed-step barrier stop, {what}"
    else:
        why = str(status)
    return f"run stopped (t = {t_end:.6g} s): {why}; verdict {v.get('class', '?')}"


def _mark_stop(ax, run: SavedRun) -> None:
    if run.record.get("status") != "completed":
        ax.axvline(run.arrays["t"][-1], color="k", lw=0.8, ls=":", label=_stop_label(run))


def _shared_legend(fig, axes, fontsize: float = 7):
    """One legend below the panels holding every labelled artist of all panels, each label once (the barrier
    and stop lines are drawn, and labelled, on every panel); below, so that it never hides a curve."""
    seen: dict[str, object] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    labels = list(seen)
    ncol = len(labels) if sum(len(lab) for lab in labels) <= 90 else 1
    return fig.legend(list(seen.values()), labels, loc="outside lower center", ncol=max(ncol, 1), fontsize=fontsize,
                      frameon=False)


def _plot_components(run: SavedRun, key: str, title: str, ylabel: str, units, reference: str | None = None,
                     barrier: bool = False, constraint: bool = False):
    """One panel per axis of the N x 3 array ``key`` (optionally against ``reference`` and the barrier)."""
    t, y = run.arrays["t"], run.arrays[key]
    fig, axes = _three_axes(f"{title}: {run.title}", "")
    for i, ax in enumerate(axes):
        st = AXIS_STYLE[i]
        ax.plot(t, y[:, i], color=st["color"], lw=1.2, label=ylabel)
        if reference is not None:
            ax.plot(t, run.arrays[reference][:, i], color="k", lw=0.9, ls="--", label=reference)
        if barrier:
            for sign in (1, -1):
                ax.axhline(sign * run.Nb[i], color="k", ls="--", lw=0.9,
                           label=r"barrier $\pm N_{b1}$" if sign > 0 else None)
        if constraint:
            for sign in (1, -1):
                ax.axhline(sign * run.Nc1[i], color="0.4", ls="-.", lw=0.9,
                           label=r"output constraint $\pm N_{c1}$" if sign > 0 else None)
        ax.set_ylabel(f"{ylabel} {st['label']} [{units[i]}]")
        _mark_stop(ax, run)
    if reference is not None or barrier or constraint or run.record.get("status") != "completed":
        _shared_legend(fig, axes)
    return fig


def plot_eta(run: SavedRun):
    """eta (solid) against eta_d (dashed), Figs. 2 and 6."""
    return _plot_components(run, "eta", "eta vs eta_d", "eta", UNITS_POS, reference="eta_d", constraint=True)


def plot_z1(run: SavedRun):
    """z1 with the barrier lines +-Nb1 (dashed), Figs. 3 and 7."""
    return _plot_components(run, "z1", "tracking error z1 and barrier", "z1", UNITS_POS, barrier=True)


def plot_z2(run: SavedRun):
    """z2 = v - alpha1, Figs. 4 and 8."""
    return _plot_components(run, "z2", "z2 = v - alpha1", "z2", UNITS_VEL)


def plot_tau(run: SavedRun):
    """Control input tau, Figs. 5 and 9."""
    return _plot_components(run, "tau", "control input tau", "tau", UNITS_TAU)


def plot_lyapunov(run: SavedRun):
    """V1(t) and V1 + 1/2 z2^T M z2 (the known part of V2), log scale."""
    t = run.arrays["t"]
    fig, ax = plt.subplots(figsize=(6.4, 3.0), constrained_layout=True)
    for name, style in (("V1", "-"), ("V2", "--")):
        y = np.asarray(run.arrays[name], float)
        ok = np.isfinite(y) & (y > 0)
        ax.semilogy(t[ok], y[ok], ls=style, color="k", lw=1.0,
                    label=name if name == "V1" else r"V1 + $\frac{1}{2}z_2^T M z_2$")
    _mark_stop(ax, run)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("V [-]")
    ax.set_title(f"Lyapunov functions: {run.title}")
    _shared_legend(fig, [ax])
    return fig


def plot_nn_fit(run: SavedRun):
    """The NN output W_hat^T S(Z) against f = Cv + Dv + g - d + M alpha1_dot it should approximate, eq. (22)."""
    return _plot_components(run, "nn_out", "NN output vs f of eq. (22)", "W^T S", UNITS_TAU, reference="f_model")


def plot_overlay(runs: dict[str, SavedRun]):
    """|z1_i|/Nb_i(t) of several runs (1 = barrier), one line per run: the solution that decides each verdict
    (the reference solution of a re-checked run, which may end early: unresolved)."""
    fig, axes = _three_axes("|z1_i| / Nb_i of the designs side by side (1 = barrier)", "")
    for name, run in runs.items():
        a = decisive_arrays(run)
        ratio = np.abs(a["z1"]) / run.Nb
        v = run.record.get("verdict", {}).get("class", "?")
        how = ", reference solution" if run.recheck_arrays is not None else ""
        for i, ax in enumerate(axes):
            ax.plot(a["t"], ratio[:, i], lw=1.0, label=f"{name} ({v}{how})")
    for i, ax in enumerate(axes):
        ax.axhline(1.0, color="k", ls="--", lw=0.9, label="barrier" if i == 0 else None)
        ax.set_ylabel(f"|z1 {AXIS_STYLE[i]['label']}| / Nb")
        ax.set_ylim(0, 1.3)
    axes[0].legend(fontsize=6, loc="upper right", ncol=2)
    return fig


def plot_approach(series: dict[str, dict], windows=((0.80, 0.95), (1.40, 1.54))):
    """The approach of the printed law to the psi barrier (left) and the y barrier (right): gap 1 - |z1_i|/Nb_i on a
    log scale, the reference solution against fixed-step RK4; a gap <= 0 (crossed) is drawn at the bottom."""
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.4), constrained_layout=True)
    floor = 1e-14
    for (lo, hi), axis, ax in zip(windows, (2, 1), axes):
        for name, s in series.items():
            t, g = s["t"], s["gap"][:, axis]
            sel = (t >= lo) & (t <= hi)
            if sel.any():
                ref = "reference" in name
                ax.semilogy(t[sel], np.maximum(g[sel], floor), lw=1.6 if ref else 0.9, marker="." if ref else "x",
                            ms=2 if ref else 4, zorder=1 if ref else 3, label=name)
        ax.axhline(floor, color="k", lw=0.6, ls=":", label="gap <= 0 (crossed) drawn here")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"1 - |z1 {AXIS_STYLE[axis]['label']}| / Nb")
        ax.set_title(f"approach to the {AXIS_STYLE[axis]['label']} barrier", fontsize=9)
    axes[0].legend(fontsize=6)
    return fig


def plot_dt_study(study: dict):
    """Closest approach and peak torque of fixed-step RK4 against dt, with the reference solution's values."""
    fixed = study["fixed_step"]
    dts = np.array([r["dt"] for r in fixed])
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.2), constrained_layout=True)
    axes[0].loglog(dts, [max(r["closest_gap_psi_before_stop"], 1e-16) for r in fixed], "o-",
                   label="RK4: closest gap before its stop")
    axes[1].loglog(dts, [r["peak_abs_tau_before_stop"][2] for r in fixed], "o-",
                   label="RK4: peak |tau_psi| before its stop")
    for r in study["reference_to_graze"]:
        lab = f"reference {r['method']} rtol {r['rtol']:g}"
        axes[0].axhline(r["min_gap"][2], ls="--", lw=0.9, label=lab)
        axes[1].axhline(r["peak_abs_tau"][2], ls="--", lw=0.9, label=lab)
    axes[0].set_ylabel("closest 1 - |z1_psi|/Nb_psi")
    axes[1].set_ylabel("peak |tau_psi| [N m]")
    for ax in axes:
        ax.set_xlabel("RK4 step dt [s]")
        ax.set_xticks(dts, [f"{d:g}" for d in dts], minor=False)
        ax.xaxis.set_minor_locator(plt.NullLocator())
        ax.tick_params(axis="x", labelsize=6)
        ax.legend(fontsize=6)
    fig.suptitle(f"printed adaptive law, paper scenario, t <= {study['graze_horizon_s']:g} s", fontsize=9)
    return fig


def plot_actuator_study(study: dict):
    """Closest gap over the horizon against the actuator limit (multiples of the 1 g ceiling tau_c)."""
    fig, ax = plt.subplots(figsize=(6.0, 3.2), constrained_layout=True)
    groups: dict[str, list] = {}
    for r in study["rows"]:
        groups.setdefault(f"{r['law']} {r['variant']}, {r['scenario']}", []).append(r)
    for name, rows in groups.items():
        s = [r["scale"] for r in rows]
        g = [r["closest_gap"] if r["closest_gap"] is not None else np.nan for r in rows]
        ax.semilogx(s, g, "o-", label=name)
        for r in rows:
            ax.annotate(r["class"], (r["scale"], r["closest_gap"] if r["closest_gap"] is not None else 0), fontsize=6)
    ax.axhline(0.0, color="k", ls="--", lw=0.9, label="barrier (gap 0)")
    ax.set_xlabel(r"actuator limit / $\tau_c$ ($\tau_c$ = diag(M) g)")
    ax.set_ylabel(r"closest gap $\min_{i,t} 1 - |z_{1i}|/N_{b1,i}$")
    ax.set_title(f"reference integrator, {study['horizon_s']:g} s", fontsize=9)
    ax.legend(fontsize=7)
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
