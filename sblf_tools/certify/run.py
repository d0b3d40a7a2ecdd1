"""A certificate of a prepared design end to end: the set, the certificate, the second method, the record.

``certificate.json`` keys (the interface of issue 20): ``verdict``, ``set``, ``level``, ``ultimate_level``,
``z1_bound``, ``eta_bound``, ``tau_bound`` (per axis, absolute units), ``margin``, ``work`` and ``montecarlo``;
with the design, the argument, the arithmetic, the hypotheses, versions and the seed.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..codegen import CompilerNotFound
from ..design.prepared import Prepared
from ..run import make_evaluator
from ..util.atomic import save_npz_atomic, write_text_atomic
from ..util.errors import UsageError
from ..util.jsonio import dumps_strict
from ..util.provenance import TIMINGS_FILE, versions, write_timings
from .adaptive import certify_adaptive
from .certificate import certify_model_based
from .montecarlo_check import montecarlo_check
from .plant_box import plant_box
from .sets import resolve_set

__all__ = ["certify_prepared", "write_certificate", "initial_point", "MC_HORIZON"]

MC_HORIZON = 20.0  # s: the second method's default horizon (the certificate itself covers all t)


def initial_point(prep: Prepared) -> tuple[np.ndarray, np.ndarray]:
    """(z1(0), z2(0)) of the declared initial state."""
    d = prep.loop.design
    sc = prep.scenario
    eta0 = np.asarray(sc.eta0, dtype=float)
    v0 = np.asarray(sc.v0, dtype=float)
    f = ca.Function("z_at", [d.t, d.eta, d.v], [d.z1, d.z2])
    z1, z2 = (np.asarray(v, dtype=float).ravel() for v in f(0.0, eta0, v0))
    return z1, z2


def certify_prepared(prep: Prepared, table: dict | None, overrides: dict | None, progress=None) -> dict:
    """The certificate record of ``prep`` on the set its table and overrides describe."""
    design = prep.loop.design
    if design.is_parametric:
        design = design.numeric()
    if design.Nb is None:
        raise UsageError(f"law {design.law} ({design.variant}) has no constant symmetric barrier; valid: an SBLF design")
    axes = tuple(design.axis_names)
    Nb = np.asarray(design.Nb, dtype=float)
    z1p, z2p = initial_point(prep)
    cset = resolve_set(Nb, z1p, z2p, axes, table, overrides)
    box = plant_box(design, cset.param_box)  # refused here (Cybership II only, M_p SPD) before any work
    sc = prep.scenario
    Nc1 = getattr(sc, "Nc1", None)
    certify = certify_adaptive if design.W.shape[0] else certify_model_based
    record = certify(design, cset, float(sc.t_final), None if Nc1 is None else np.asarray(Nc1, float), progress)
    gamma = np.asarray(record["weights"]["gamma"], dtype=float) if "weights" in record else None
    horizon = cset.montecarlo_horizon or min(MC_HORIZON, float(record["t_range"][1] - record["t_range"][0]))
    nominal = _compiled_nominal(prep) if design.W.shape[0] else None
    worst = record.get("initial_argmax")
    trajectories = {}
    if record["verdict"] == "proved":
        tau_bound = np.array([record["tau_bound"][a] for a in axes])
        mc = montecarlo_check(design, cset, record["level"], tau_bound, horizon, float(sc.dt), worst, gamma=gamma,
                              nominal=nominal, box=box)
        if mc.get("n") and any(r.get("confirmed") for r in mc.get("rechecks", [])):
            record["second_method_disagrees"] = True  # a bug to find: the certificate and a reference run disagree
    else:  # no certificate: look for a start that crosses the barrier (a refutation needs the reference run)
        mc = montecarlo_check(design, cset, None, None, horizon, float(sc.dt), worst,
                              runs=max(8, min(cset.montecarlo_runs, 32)), gamma=gamma, nominal=nominal, box=box)
        crossing = [r for r in mc.get("rechecks", []) if r.get("reached_barrier_at") is not None]
        if crossing:
            r = crossing[0]
            record["verdict"] = "refuted"
            record["refutation"] = {"run": r["run"], "initial_state": mc["initial_states"][r["run"]],
                                    "disturbance": mc["disturbances"][r["run"]], "reached_barrier_at": r["reached_barrier_at"],
                                    "confirmed_by": r["method"], "file": "refutation.npz"}
            trajectories["refutation.npz"] = r["trajectory"]
    for r in mc.get("rechecks", []):
        r.pop("trajectory", None)
    record["montecarlo"] = mc
    out = {
        "verdict": record["verdict"],
        "design": {"name": design.name, "law": design.law, "variant": design.variant, "axes": list(axes),
                   "Nb": [float(v) for v in Nb], "K1": np.asarray(design.K1).tolist(),
                   "K2": np.asarray(design.K2).tolist(),
                   "tau_max": None if design.tau_max is None else [float(v) for v in design.tau_max]},
        "set": cset.record(axes),
    }
    out.update({k: v for k, v in record.items() if k != "verdict"})
    out["versions"] = versions()
    out["seed"] = int(cset.seed)
    out["summary"] = summary_line(out)
    if trajectories:
        out["_arrays"] = trajectories  # written by write_certificate, not part of the JSON
    return out


def _compiled_nominal(prep: Prepared):
    """The compiled closed loop's evaluator, for the runs of an adaptive law (its 1542 states cost ~0.7 ms per
    evaluation in the CasADi VM, ~25 us compiled); None without a C compiler."""
    try:
        return make_evaluator(prep, "c")
    except CompilerNotFound:
        return None


def summary_line(rec: dict) -> str:
    v = rec["verdict"]
    if v == "proved":
        axes = rec["design"]["axes"]
        z = ", ".join(f"{a} {rec['z1_bound_over_Nb'][a]:.3g}" for a in axes)
        tau = ", ".join(f"{a} {rec['tau_bound'][a]:.4g}" for a in axes)
        mc = rec.get("montecarlo", {})
        mc_text = (f"; Monte Carlo {mc['inside_level']}/{mc['n']} runs inside the level, peak |tau|/bound "
                   f"{mc['max_tau_over_bound']:.3g}" if mc.get("n") else "")
        return (f"proved: {{V <= {rec['level']:.4g}}} is invariant for {rec['covers']}; |z1_i|/Nb_i <= {z}; "
                f"|tau_i| <= {tau}; ultimate level {rec['ultimate_level']:.3g}{mc_text}")
    if v == "refuted":
        r = rec["refutation"]
        return (f"refuted: the run from z1(0) = {r['initial_state']['z1_0']}, z2(0) = {r['initial_state']['z2_0']} "
                f"({r['disturbance']['kind']}) reaches the barrier at t = {r['reached_barrier_at']:.6g} s ({r['confirmed_by']})")
    m = rec.get("margin") or {}
    return f"{v}: {m.get('text', m.get('condition', ''))}"


def _pop_seconds(obj, path: str, found: dict):
    """Remove every "seconds" entry (wall times: machine-dependent) into ``found``, keyed by where it was."""
    if isinstance(obj, dict):
        if "seconds" in obj:
            found[path or "total"] = obj.pop("seconds")
        for k, v in obj.items():
            _pop_seconds(v, f"{path}.{k}" if path else k, found)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            label = v.get("condition", str(i)) if isinstance(v, dict) else str(i)
            _pop_seconds(v, f"{path}[{label}]", found)


def write_certificate(out, record: dict) -> None:
    """certificate.json and certificate.md (the same bytes on every run with the same arguments), the wall times
    in the untracked timings.json, and a refutation's run as refutation.npz."""
    arrays = record.pop("_arrays", {})
    times: dict = {}
    _pop_seconds(record, "", times)
    write_timings(out.path, "certify", times)
    out.record(TIMINGS_FILE)
    write_text_atomic(out.file("certificate.json"), dumps_strict(record) + "\n")
    write_text_atomic(out.file("certificate.md"), certificate_markdown(record))
    for name, traj in arrays.items():
        save_npz_atomic(out.file(name), {"t": np.asarray(traj["t"]), "x": np.asarray(traj["x"])})


def certificate_markdown(rec: dict) -> str:
    d = rec["design"]
    lines = [f"# Certificate: {d['name']} {d['law']} ({d['variant']})", "", f"**Verdict: {rec['verdict']}.** "
             + rec["summary"], "", "## The set", ""]
    s = rec["set"]
    axes = d["axes"]
    lines += ["| axis | z1(0) | z2(0) | d_max |", "|---|---|---|---|"]
    for a in axes:
        lines.append(f"| {a} | [{s['z1_0'][a][0]:.4g}, {s['z1_0'][a][1]:.4g}] | [{s['z2_0'][a][0]:.4g}, "
                     f"{s['z2_0'][a][1]:.4g}] | {s['d_max'][a]:.4g} |")
    lines += ["", f"Times covered: {rec['covers']} (t in [{rec['t_range'][0]:.6g}, {rec['t_range'][1]:.6g}] s). "
              f"Argument: {rec['argument']}. Arithmetic: {rec['arithmetic']}. {rec['hypotheses']['text']}.", ""]
    if rec["verdict"] == "proved":
        lines += ["## Certified bounds", "", f"Level V_bar = {rec['level']:.6g} (initial level V_0 <= "
                  f"{rec['initial_level']:.6g}); ultimate level {rec['ultimate_level']:.6g}, reached within "
                  f"{rec['ultimate_time_bound']:.4g} s.", "",
                  "| axis | Nb | max z1 / Nb | ultimate z1 | max z2 | max eta | max tau (certified) | max tau (attained) |",
                  "|---|---|---|---|---|---|---|---|"]
        for a, nb in zip(axes, d["Nb"]):
            lines.append(f"| {a} | {nb:.4g} | {rec['z1_bound_over_Nb'][a]:.4g} | {rec['z1_ultimate_bound'][a]:.4g} | "
                         f"{rec['z2_bound'][a]:.4g} | {rec['eta_bound'][a]:.4g} | {rec['tau_bound'][a]:.4g} | "
                         f"{rec['tau_attained'][a]:.4g} |")
        mc = rec.get("montecarlo", {})
        if mc.get("n"):
            lines += ["", "## Second method", "", f"{mc['n']} runs ({mc['adversarial_runs']} with the worst-case "
                      f"disturbance), {mc['integrator']}, {mc['horizon_s']:.4g} s: {mc['kept']} kept the constraints, "
                      f"{mc['inside_level']} stayed in {{V <= V_bar}} (max V/V_bar {mc['max_V_over_level']:.4g}), peak "
                      f"|tau|/certified bound {mc['max_tau_over_bound']:.4g}."]
    else:
        m = rec.get("margin") or {}
        lines += ["## Why it is not proved", "", m.get("text", m.get("condition", "")), ""]
    w = rec["work"]
    lines += ["", "## Work", "", f"{w['boxes']} boxes (wall times in timings.json).", "",
              "| condition | status | boxes |", "|---|---|---|"]
    for c in w["conditions"]:
        lines.append(f"| {c['condition']} | {c['status']} | {c['boxes']} |")
    return "\n".join(lines) + "\n"
