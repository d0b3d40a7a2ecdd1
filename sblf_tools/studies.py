"""Closed-loop studies of the report that need a second, independent method: the barrier approach of the
printed law refined in dt against the reference integrator, and the printed law under actuator limits.

Every number here is computed twice where it can be: fixed-step RK4 at several dt, and the error-controlled
reference integrator with two methods (DOP853 explicit, Radau implicit with the exact Jacobian) and two
tolerances. ``barrier_study.json`` and ``actuator_study.json`` hold the results (no wall times: the files are
deterministic).
"""

from __future__ import annotations

import numpy as np

from .reference_integrator import ReferenceOptions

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
    from .config import _merge, default_config, scenario_overlay
    from .run import prepare

    cfg = scenario_overlay(scenario)
    if extra:
        cfg = _merge(_merge(default_config(), cfg), extra)
    return prepare(cfg, law, variant)


def _fixed_row(dt: float, backend: str) -> tuple[dict, dict]:
    from .run import run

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
    from .run import run_reference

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


def barrier_study(backend: str = "c") -> tuple[dict, dict]:
    """The printed adaptive law from the paper's initial state: fixed-step RK4 at BARRIER_STUDY_DT against the
    reference solution (three method/tolerance settings) over GRAZE_HORIZON, and to the breakdown.

    Returns (payload for barrier_study.json, series for the approach figure).
    """
    fixed, series = [], {}
    for dt in BARRIER_STUDY_DT:
        row, s = _fixed_row(dt, backend)
        fixed.append(row)
        if dt in (1e-3, 1.25e-4):
            series[f"RK4 dt = {dt:g} s"] = s
    reference = []
    for opt in REFERENCE_VARIANTS:
        row, s = _reference_row(opt, GRAZE_HORIZON, backend)
        reference.append(row)
    breakdown = []
    for opt in (REFERENCE_VARIANTS[0], REFERENCE_VARIANTS[2]):
        row, s = _reference_row(opt, BREAKDOWN_HORIZON, backend)
        breakdown.append(row)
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
    from .vessel import build_cybership

    return np.diag(build_cybership(parameter_set).M) * G


def actuator_study(backend: str = "c", designs=(("sblf-nn", "printed", "paper"),
                                                ("sblf-nn", "printed", "paper-high-gain"))) -> dict:
    """Each design under |tau_i| <= s tau_c,i for s in ACTUATOR_SCALES, by the reference integrator."""
    from .run import run_reference

    base = actuator_limits()
    rows = []
    for law, variant, scenario in designs:
        for s in ACTUATOR_SCALES:
            limit = [float(v) for v in s * base]
            prep = _prep({"actuator": {"tau_max": limit}, "sim": {"t_final": ACTUATOR_HORIZON}}, law, variant, scenario)
            result = run_reference(prep, backend)
            v = result.extra["verdict"]
            gaps = [g for g in v["min_gap"] if g is not None]
            rows.append({"law": law, "variant": variant, "scenario": scenario, "scale": s, "tau_max": limit,
                         "class": v["class"], "t": v["t"], "axis": v["axis"], "min_gap": v["min_gap"],
                         "closest_gap": min(gaps) if gaps else None, "peak_abs_tau_commanded": v["peak_abs_tau"]})
    return {"tau_c": [float(v) for v in base], "tau_c_rule": "diag(M) x 9.81 (1 g of the model ship)",
            "horizon_s": ACTUATOR_HORIZON, "rows": rows}


def cross_check_kept(prep, verdict: dict, backend: str = "c") -> dict | None:
    """A fixed-step run that ended ``kept`` (so it was not re-checked), integrated again by the reference
    integrator over the same horizon: the second, independent method behind every ``kept`` in the report.

    ``agree`` is true when the reference solution is ``kept`` too and every axis's closest gap agrees to
    0.01 (an absolute tolerance on 1 - |z1_i|/Nb_i, far above RK4's error at dt = 1e-3 on a smooth run).
    """
    from .run import run_reference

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
