"""Closed-loop studies of the report that need a second, independent method: the barrier approach of the
printed law refined in dt against the reference integrator, and the printed law under actuator limits.

Every number here is computed twice where it can be: fixed-step RK4 at several dt, and the error-controlled
reference integrator with two methods (DOP853 explicit, Radau implicit with the exact Jacobian) and two
tolerances. ``barrier_study.json`` and ``actuator_study.json`` hold the results (no wall times: the files are
deterministic).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from ..model.vessel import build_cybership
from ..paper.config import default_config, scenario_overlay
from ..paper.preparation import prepare
from ..run import run, run_reference
from ..sim.reference_integrator import ReferenceOptions
from ..util.toml import merge_tables

__all__ = ["BARRIER_STUDY_DT", "barrier_study", "actuator_limits", "actuator_study", "ACTUATOR_SCALES",
           "cross_check_kept"]

BARRIER_STUDY_DT = (2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4)
GRAZE_HORIZON = 1.0  # s: past the psi graze at t ~ 0.875 s, before the y breakdown at t ~ 1.53 s
BREAKDOWN_HORIZON = 2.0  # s
REFERENCE_VARIANTS = (
    ReferenceOptions(method="DOP853", rtol=1e-10, atol=1e-12),
    ReferenceOptions(method="DOP853", rtol=1e-8, atol=1e-10),
    ReferenceOptions(method="Radau", rtol=1e-8, atol=1e-10),
)


def _prep(extra: dict | None = None, law: str = "sblf-nn", variant: str = "printed", scenario: str = "paper"):
    cfg = scenario_overlay(scenario)
    if extra:
        cfg = merge_tables(merge_tables(default_config(), cfg), extra)
    return prepare(cfg, law, variant)


def _fixed_row(dt: float, backend: str) -> tuple[dict, dict]:
    prep = _prep({"sim": {"t_final": GRAZE_HORIZON, "dt": dt, "store_every": 1}})
    result, _ = run(prep, backend=backend, recheck=False)
    a = result.arrays
    gap = 1.0 - np.abs(a["z1"]) / prep.scenario.Nb
    stopped = result.status == "barrier"
    inside = slice(0, len(a["t"]) - 1) if stopped else slice(0, len(a["t"]))  # every step before the stop
    k = int(np.argmin(gap[inside, 2]))
    row = {
        "dt": dt,
        "status": result.status,
        "stop_t": result.extra["stop"]["t"] if stopped else None,
        "stop_axis": result.extra["stop"]["axis"],
        "closest_gap_psi_before_stop": float(gap[inside, 2].min()),
        "closest_gap_psi_t": float(a["t"][inside][k]),
        "peak_abs_tau_before_stop": [float(v) for v in np.abs(a["tau"][inside]).max(axis=0)],
        "gap_psi_at_stop": float(gap[-1, 2]) if stopped else None,
    }
    series = {"t": a["t"], "gap": gap}
    return row, series


def _reference_row(options: ReferenceOptions, t_final: float, backend: str) -> tuple[dict, dict]:
    prep = _prep({"sim": {"t_final": t_final, "store_every": 1}})
    result = run_reference(prep, backend, options)
    v = result.extra["verdict"]
    st = result.extra["integrator"]
    row = {
        "method": options.method,
        "rtol": options.rtol,
        "atol": options.atol,
        "t_final": t_final,
        "class": v["class"],
        "stop_t": result.extra["stop"]["t"] if result.status != "completed" else None,
        "stop_axis": result.extra["stop"]["axis"] if result.status != "completed" else None,
        "min_gap": v["min_gap"],
        "min_gap_t": v["min_gap_t"],
        "peak_abs_tau": v["peak_abs_tau"],
        "accepted_steps": st["accepted_steps"],
        "rhs_evaluations": st["rhs_evaluations"],
        "smallest_step": st["smallest_step"],
    }
    a = result.arrays
    series = {"t": a["t"], "gap": 1.0 - np.abs(a["z1"]) / prep.scenario.Nb}
    return row, series


def _fmt_num(x: float) -> str:
    """1e-3, 2.5e-4, 0.875: the shortest readable form of a step or a time."""
    if x != 0 and (abs(x) < 1e-2 or abs(x) >= 1e4):
        mantissa, exponent = f"{x:.6e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    return f"{x:.6g}"


def _say(quiet: bool, study: str, k: int, n: int, what: str, outcome: str, t0: float) -> None:
    """One progress line per finished row, on stderr: ``  dt study [2/10]: RK4 dt = 1e-3 s: ... (3.1 s)``."""
    if not quiet:
        print(f"  {study} [{k}/{n}]: {what}: {outcome} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr,
              flush=True)


def _fixed_outcome(row: dict) -> str:
    if row["status"] == "barrier":
        return f"RK4 stopped at the {row['stop_axis']} barrier at t = {_fmt_num(row['stop_t'])} s"
    return (f"{row['status']}, closest psi gap {row['closest_gap_psi_before_stop']:.3g} "
            f"at t = {_fmt_num(row['closest_gap_psi_t'])} s")


def _reference_outcome(row: dict) -> str:
    if row["stop_t"] is not None:
        return f"{row['class']} at t = {_fmt_num(row['stop_t'])} s ({row['stop_axis']})"
    gap = row["min_gap"][2]
    return f"{row['class']}, closest psi gap {gap:.3g}" if gap is not None else row["class"]


def barrier_study(backend: str = "c", *, quiet: bool = True) -> tuple[dict, dict]:
    """The printed adaptive law from the paper's initial state: fixed-step RK4 at BARRIER_STUDY_DT against the
    reference solution (three method/tolerance settings) over GRAZE_HORIZON, and to the breakdown.

    Parameters
    ----------
    backend : str
        ``"c"`` or ``"casadi"``, for both the fixed-step runs and the reference right-hand side.
    quiet : bool
        False: one line per finished run on stderr (what was run, how it ended, its wall time).

    Returns (payload for barrier_study.json, series for the approach figure).
    """
    n_rows = len(BARRIER_STUDY_DT) + len(REFERENCE_VARIANTS) + 2
    k = 0
    fixed, series = [], {}
    for dt in BARRIER_STUDY_DT:
        t0 = time.perf_counter()
        row, s = _fixed_row(dt, backend)
        fixed.append(row)
        k += 1
        _say(quiet, "dt study", k, n_rows, f"RK4 dt = {_fmt_num(dt)} s to t = {_fmt_num(GRAZE_HORIZON)} s",
             _fixed_outcome(row), t0)
        if dt in (1e-3, 1.25e-4):
            series[f"RK4 dt = {dt:g} s"] = s
    reference = []
    for opt in REFERENCE_VARIANTS:
        t0 = time.perf_counter()
        row, s = _reference_row(opt, GRAZE_HORIZON, backend)
        reference.append(row)
        k += 1
        _say(quiet, "dt study", k, n_rows,
             f"reference {opt.method} rtol {_fmt_num(opt.rtol)} to t = {_fmt_num(GRAZE_HORIZON)} s",
             _reference_outcome(row), t0)
    breakdown = []
    for opt in (REFERENCE_VARIANTS[0], REFERENCE_VARIANTS[2]):
        t0 = time.perf_counter()
        row, s = _reference_row(opt, BREAKDOWN_HORIZON, backend)
        breakdown.append(row)
        k += 1
        _say(quiet, "dt study", k, n_rows,
             f"reference {opt.method} rtol {_fmt_num(opt.rtol)} to t = {_fmt_num(BREAKDOWN_HORIZON)} s",
             _reference_outcome(row), t0)
        if opt.method == "DOP853":
            series[f"reference {opt.method} rtol {opt.rtol:g}"] = s
    payload = {"law": "sblf-nn", "variant": "printed", "scenario": "paper", "fixed_step": fixed,
               "reference_to_graze": reference, "reference_to_breakdown": breakdown,
               "graze_horizon_s": GRAZE_HORIZON, "breakdown_horizon_s": BREAKDOWN_HORIZON}
    return payload, series


# Actuator limits. No thruster capacity of Cybership II is given in the paper or in the material at hand, so the
# scale is a generous physical ceiling built from the cited inertia (Skjetne et al. 2005, vessel.py): the force
# (torque) that accelerates the 23.8 kg model ship at 1 g (yaw: 9.81 rad/s^2), tau_c = diag(M) * 9.81. Its
# real thrusters are small electric propellers far below this; the study sweeps decades on both sides.
G = 9.81  # m/s^2
ACTUATOR_SCALES = (0.1, 1.0, 10.0, 100.0, 1000.0)
ACTUATOR_HORIZON = 20.0  # s


def actuator_limits(parameter_set: str = "skjetne2005") -> np.ndarray:
    """tau_c = [m11, m22, m33] g: the 1 g ceiling [N, N, N m] of the actuator study."""
    return np.diag(build_cybership(parameter_set).M) * G


def actuator_study(backend: str = "c", designs=(("sblf-nn", "printed", "paper"),
                                                ("sblf-nn", "printed", "paper-high-gain")), *,
                   quiet: bool = True) -> dict:
    """Each design under |tau_i| <= s tau_c,i for s in ACTUATOR_SCALES, by the reference integrator.

    ``quiet=False``: one line per finished run on stderr (design, limit, verdict, wall time).
    """
    base = actuator_limits()
    rows = []
    n_rows = len(designs) * len(ACTUATOR_SCALES)
    for law, variant, scenario in designs:
        for s in ACTUATOR_SCALES:
            t0 = time.perf_counter()
            limit = [float(v) for v in s * base]
            prep = _prep({"actuator": {"tau_max": limit}, "sim": {"t_final": ACTUATOR_HORIZON}}, law, variant, scenario)
            result = run_reference(prep, backend)
            v = result.extra["verdict"]
            gaps = [g for g in v["min_gap"] if g is not None]
            rows.append({"law": law, "variant": variant, "scenario": scenario, "scale": s, "tau_max": limit,
                         "class": v["class"], "t": v["t"], "axis": v["axis"], "min_gap": v["min_gap"],
                         "closest_gap": min(gaps) if gaps else None, "peak_abs_tau_commanded": v["peak_abs_tau"]})
            r = rows[-1]
            outcome = (f"{r['class']} at t = {_fmt_num(r['t'])} s ({r['axis']})" if r["t"] is not None else
                       r["class"] + (f", closest gap {r['closest_gap']:.3g}" if r["closest_gap"] is not None else ""))
            _say(quiet, "actuator study", len(rows), n_rows,
                 f"{law} {variant}, {scenario}, |tau_i| <= {s:g} tau_c,i to t = {_fmt_num(ACTUATOR_HORIZON)} s",
                 outcome, t0)
    return {"tau_c": [float(v) for v in base], "tau_c_rule": "diag(M) x 9.81 (1 g of the model ship)",
            "horizon_s": ACTUATOR_HORIZON, "rows": rows}


def cross_check_kept(prep, verdict: dict, backend: str = "c") -> dict | None:
    """A fixed-step run that ended ``kept`` (so it was not re-checked), integrated again by the reference
    integrator over the same horizon: the second, independent method behind every ``kept`` in the report.

    ``agree`` is true when the reference solution is ``kept`` too and every axis's closest gap agrees to
    0.01 (an absolute tolerance on 1 - |z1_i|/Nb_i, far above RK4's error at dt = 1e-3 on a smooth run).
    """
    if verdict["class"] != "kept":
        return None
    ref = run_reference(prep, backend)
    rv = ref.extra["verdict"]
    diffs = [abs(a - b) for a, b in zip(verdict["min_gap"], rv["min_gap"]) if a is not None and b is not None]
    st = ref.extra["integrator"]
    return {
        "fixed_step": {"class": verdict["class"], "min_gap": verdict["min_gap"]},
        "reference": {"class": rv["class"], "min_gap": rv["min_gap"], "min_gap_t": rv["min_gap_t"],
                      "peak_abs_tau": rv["peak_abs_tau"], "final_method": st["final_method"],
                      "accepted_steps": st["accepted_steps"], "t_end": float(ref.arrays["t"][-1])},
        "max_gap_difference": max(diffs) if diffs else None,
        "agree": rv["class"] == "kept" and len(diffs) == 3 and max(diffs) <= 0.01,
    }
