"""``sblf reproduce``: the paper's Section IV, the verification, and a Markdown derivation report.

Computing and drawing are separate: every run is saved as ``sblf simulate`` saves it
(``runs/<name>/trajectory.npz`` + ``run.json``), figures are drawn from the saved runs, and the
report is written from the saved runs, the sweep table and ``verification/verification.json``.
``metrics.json`` holds only deterministic numbers (no wall times), so two runs give identical files.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import SCENARIOS, ConfigError, dump_toml, resolve, scenario_overlay
from .simulate import source_hash

__all__ = ["RunSpec", "default_runs", "reproduce", "source_hash", "register_cli", "SWEEP_GRID"]

REPORT_STORE_EVERY = 50  # 0.05 s at dt = 1e-3: figures stay sharp, reports/paper stays small in git


@dataclass(frozen=True)
class RunSpec:
    name: str
    law: str
    variant: str
    scenario: str = "paper"
    role: str = ""
    figures: tuple[str, ...] = ("eta", "z1", "z2", "tau")
    extra: dict = field(default_factory=dict)


def default_runs() -> list[RunSpec]:
    return [
        RunSpec("sblf-nn_printed", "sblf-nn", "printed", role="Figs. 2-5: adaptive SBLF law (20)-(21) as printed",
                figures=("eta", "z1", "z2", "tau", "lyapunov", "nn_fit")),
        RunSpec("sblf-nn_corrected", "sblf-nn", "corrected", role="Figs. 2-5 with the corrected laws",
                figures=("eta", "z1", "z2", "tau", "nn_fit")),
        RunSpec("quad-nn_printed", "quad-nn", "printed", role="Figs. 6-9: the same adaptive design without constraints",
                figures=("eta", "z1", "z2", "tau")),
        RunSpec("sblf-ideal_printed", "sblf-ideal", "printed", role="reference: model-based law (18) as printed",
                figures=("z1",)),
        RunSpec("sblf-ideal_corrected", "sblf-ideal", "corrected", role="reference: model-based law (18), corrected",
                figures=("z1",)),
        RunSpec("quad-ideal_printed", "quad-ideal", "printed", role="reference: model-based law, quadratic V1",
                figures=("z1",)),
        RunSpec("paper-tuned_sblf-nn", "sblf-nn", SCENARIOS["paper-tuned"]["_variant"], scenario="paper-tuned",
                role="the paper-tuned scenario found by the sweep", figures=("eta", "z1", "z2", "tau", "nn_fit")),
    ]


# The design study shown in the report (and used to pick paper-tuned): NN rate x feedback gain.
SWEEP_GRID = [("nn.gamma", [0.01, 1.0, 10.0]), ("gains.K2_scale", [1.0, 3.0, 10.0])]


TUNING_RULE = "max_i |z1_i|/Nb_i <= 0.9 over the 100 s, then the smallest peak max_i max_t |tau_i|"


def tuned_pick(rows: list[dict]) -> dict | None:
    """The sweep point TUNING_RULE selects (None if no point keeps max ratio <= 0.9)."""
    ok = [r for r in rows if r["status"] == "completed" and r.get("max_ratio") is not None and r["max_ratio"] <= 0.9]
    if not ok:
        return None
    return min(ok, key=lambda r: max(r["max_abs_tau"]))


def _run_all(specs: list[RunSpec], out: Path, backend: str, quiet: bool) -> dict:
    from .run import prepare, run

    timings = {}
    for spec in specs:
        cfg = scenario_overlay(spec.scenario)
        cfg.setdefault("sim", {})
        cfg["sim"] = {**cfg["sim"], "store_every": REPORT_STORE_EVERY}
        prep = prepare(cfg, spec.law, spec.variant)
        t0 = time.perf_counter()
        result, _ = run(prep, backend=backend, out_dir=str(out / "runs" / spec.name), quiet=True)
        timings[spec.name] = time.perf_counter() - t0
        if not quiet:
            print(f"  run {spec.name:24s} {result.status:9s} t_end = {result.arrays['t'][-1]:7.3f} s, "
                  f"max ratio {max(result.metrics['max_ratio']):.3f}, {timings[spec.name]:.1f} s", file=sys.stderr)
    return timings


BARRIER_STUDY_DT = (1e-3, 5e-4, 2.5e-4, 1.25e-4)


def _barrier_study(out: Path, backend: str) -> list[dict]:
    """sblf-nn as printed, refined in dt: does the psi crossing converge, and what torque does it take?"""
    from .run import prepare, run

    rows = []
    for dt in BARRIER_STUDY_DT:
        prep = prepare({"sim": {"t_final": 1.0, "dt": dt, "store_every": 1}}, "sblf-nn", "printed")
        result, _ = run(prep, backend=backend, quiet=True)
        m = result.metrics
        ratio = np.abs(result.arrays["z1"]) / prep.scenario.Nb
        before = ratio[:-1].max(axis=1) if result.status == "barrier" else ratio.max(axis=1)
        rows.append({
            "dt": dt,
            "status": result.status,
            "first_crossing_t": m["first_violation_t"],
            "closest_gap_before": float(1.0 - before.max()),
            "max_abs_tau": m["max_abs_tau"],
        })
    _write_json(out / "barrier_study.json", rows)
    return rows


def _barrier_study_table(rows: list[dict]) -> str:
    if not rows:
        return ""
    lines = ["| dt [s] | status | first crossing [s] | closest 1 - \\|z1_i\\|/Nb_i before it | max \\|tau\\| (x, y, psi) |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['dt']:g} | {r['status']} | {_fmt(r['first_crossing_t'], 6)} | {r['closest_gap_before']:.3g} | "
                     f"{_fmt(r['max_abs_tau'], 3)} |")
    return "\n".join(lines)


def _draw(specs: list[RunSpec], out: Path) -> dict[str, list[str]]:
    from .plots import FIGURES, load_run, save_figure

    figs: dict[str, list[str]] = {}
    (out / "figures").mkdir(parents=True, exist_ok=True)
    for spec in specs:
        saved = load_run(str(out / "runs" / spec.name))
        for fig_name in spec.figures:
            stem = out / "figures" / f"{spec.name}_{fig_name}"
            save_figure(FIGURES[fig_name](saved), str(stem))
            figs.setdefault(spec.name, []).append(f"figures/{spec.name}_{fig_name}.png")
    return figs


def _verification(out: Path, quiet: bool) -> dict | None:
    from .cli import main as cli_main

    vdir = out / "verification"
    t0 = time.perf_counter()
    code = cli_main(["verify", "--out", str(vdir)] + (["--quiet"] if quiet else []))
    if code not in (0, 1) or not (vdir / "verification.json").exists():
        if not quiet:
            print(f"  verification did not produce {vdir / 'verification.json'} (exit {code})", file=sys.stderr)
        return None
    data = json.loads((vdir / "verification.json").read_text())
    data["_wall_s"] = time.perf_counter() - t0
    return data


def _load(out: Path, name: str) -> tuple[dict, dict]:
    run = json.loads((out / "runs" / name / "run.json").read_text())
    with np.load(out / "runs" / name / "trajectory.npz") as data:
        arrays = {k: data[k] for k in data.files}
    return run, arrays


def _metrics_json(specs, out: Path, sweep_rows, verification) -> dict:
    runs = {}
    for spec in specs:
        run, _ = _load(out, spec.name)
        runs[spec.name] = {"law": spec.law, "variant": spec.variant, "scenario": spec.scenario,
                           "status": run["status"], "message": run["message"], "metrics": run["metrics"]}
    sweep = [{"params": r["params"], "status": r["status"], "constraint_kept": r.get("constraint_kept"),
              "max_ratio": r.get("max_ratio"), "first_crossing_t": r.get("first_crossing_t"),
              "max_abs_tau": r.get("max_abs_tau")} for r in sweep_rows]
    ver = None
    if verification is not None:
        ver = [{"id": c["id"], "variant": c["variant"], "verdict": c["verdict"]} for c in verification["claims"]]
    pick = tuned_pick(sweep_rows) if sweep_rows else None
    return {"source_hash": source_hash(), "runs": runs, "sweep": sweep, "verification": ver,
            "tuned_pick": None if pick is None else pick["params"],
            "paper_tuned": SCENARIOS["paper-tuned"].get("_sweep_point")}


def reproduce(out: str = "reports/paper", backend: str = "casadi", quiet: bool = False,
              with_sweep: bool = True, with_verification: bool = True, redraw_only: bool = False) -> Path:
    """Run everything, draw every figure, write ``report.md`` and ``metrics.json`` under ``out``.

    ``redraw_only=True`` simulates nothing: figures and report are redrawn from the saved runs,
    ``sweep/results.json`` and ``verification/verification.json`` (restyling without recomputing).
    """
    from .sweep import run_sweep

    out_path = Path(out)
    out_path.mkdir(parents=True, exist_ok=True)
    specs = default_runs()
    t_all = time.perf_counter()
    sweep_rows, sweep_wall, verification, timings, study = [], 0.0, None, {}, []
    if redraw_only:
        missing = [s.name for s in specs if not (out_path / "runs" / s.name / "run.json").exists()]
        if missing:
            raise ConfigError(f"--redraw: no saved runs {missing} under {out_path}/runs; run `sblf reproduce` first")
        timings = {s.name: json.loads((out_path / "runs" / s.name / "run.json").read_text())["wall_s"] for s in specs}
        if (out_path / "sweep" / "results.json").exists():
            sweep_rows = json.loads((out_path / "sweep" / "results.json").read_text())["points"]
            sweep_wall = sum(r["wall_s"] for r in sweep_rows)
        if (out_path / "verification" / "verification.json").exists():
            verification = json.loads((out_path / "verification" / "verification.json").read_text())
        if (out_path / "barrier_study.json").exists():
            study = json.loads((out_path / "barrier_study.json").read_text())
    else:
        timings = _run_all(specs, out_path, backend, quiet)
        study = _barrier_study(out_path, backend)
        if with_sweep:
            t0 = time.perf_counter()
            # the main job recomputes the design study (resume is for interrupted sweeps)
            shutil.rmtree(out_path / "sweep", ignore_errors=True)
            base = {"sim": {"store_every": REPORT_STORE_EVERY}}
            sweep_rows = run_sweep(SWEEP_GRID, base, "sblf-nn", SCENARIOS["paper-tuned"]["_variant"],
                                   str(out_path / "sweep"), backend=backend, quiet=quiet, keep_trajectories=False)
            sweep_wall = time.perf_counter() - t0
        verification = _verification(out_path, quiet) if with_verification else None
    figs = _draw(specs, out_path)
    metrics = _metrics_json(specs, out_path, sweep_rows, verification)
    metrics["barrier_study"] = study
    _write_json(out_path / "metrics.json", metrics)
    text = _report_markdown(specs, out_path, figs, sweep_rows, verification, timings, sweep_wall,
                            time.perf_counter() - t_all, backend, study)
    (out_path / "report.md").write_text(text)
    return out_path


def _write_json(path: Path, payload) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


# --- Markdown ------------------------------------------------------------------------------------

def _fmt(x, digits=4):
    if x is None:
        return "-"
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_fmt(v, digits) for v in x) + "]"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _setup_table(cfg: dict) -> str:
    c = cfg
    Nb = np.asarray(c["constraints"]["Nc1"]) - np.asarray(c["constraints"]["A0"])
    rows = [
        ("vessel", f"Cybership II, parameter set `{c['vessel']['parameter_set']}`", "Sec. IV, Skjetne et al. 2005"),
        ("reference", "eta_xd = 0.5 sin 0.5t, eta_yd = 10 cos 1.1t, eta_psid = (pi/2) sin t", "eq. (35)"),
        ("constraints", f"Nc1 = {_fmt(c['constraints']['Nc1'])}, A0 = {_fmt(c['constraints']['A0'])}, Nb1 = {_fmt(Nb.tolist())}", "Sec. IV"),
        ("initial state", f"eta(0) = {_fmt(c['initial']['eta0'])}, v(0) = {_fmt(c['initial']['v0'])}", "Sec. IV"),
        ("K1, K2", f"diag {_fmt(np.diag(c['gains']['K1']).tolist())}, diag {_fmt(np.diag(c['gains']['K2']).tolist())}", "Sec. IV"),
        ("NN", f"{c['nn']['nodes']} nodes, centres `{c['nn']['centres']}`, width {c['nn']['width']}, Gamma_i = {c['nn']['gamma'][0]} I, varsigma_i = {c['nn']['sigma'][0]}, W(0) = {c['nn']['W0']}", "Sec. IV, eqs. (5), (21)"),
        ("(z2^T)^dagger", f"{c['pinv']['mode']} (delta = {c['pinv']['delta']})", "eq. (20), our choice"),
        ("integration", f"{c['sim']['method']}, dt = {c['sim']['dt']} s, {c['sim']['t_final']} s", "our choice (the paper gives none)"),
        ("disturbance", c["disturbance"]["model"], "none printed"),
    ]
    lines = ["| item | value | source |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {s} |" for a, b, s in rows]
    return "\n".join(lines)


def _metrics_table(specs, out: Path) -> str:
    lines = ["| run | role | status | max \\|z1_i\\|/Nb_i (x, y, psi) | constraint kept | first crossing [s] | "
             "rms z1, last 10% | max \\|tau\\| [N, N, N m] |", "|---|---|---|---|---|---|---|---|"]
    for spec in specs:
        run, _ = _load(out, spec.name)
        m = run["metrics"]
        lines.append(
            f"| `{spec.name}` | {spec.role} | {run['status']} | {_fmt(m['max_ratio'], 3)} | "
            f"{_fmt(not m['constraint_violated'])} | {_fmt(m['first_violation_t'])} | {_fmt(m['rms_z1_tail'], 3)} | "
            f"{_fmt(m['max_abs_tau'], 3)} |"
        )
    return "\n".join(lines)


def _evidence(out: Path) -> str:
    """Why the printed parameters do not reproduce the paper's claims: numbers from the saved runs."""
    run, a = _load(out, "sblf-nn_printed")
    Nb = np.asarray(run["config"]["constraints"]["Nc1"]) - np.asarray(run["config"]["constraints"]["A0"])
    t = a["t"]
    lines = []
    if run["status"] == "completed":
        lines.append("With the printed parameters the adaptive SBLF run completed: " + run["message"])
        return "\n".join(lines)
    k = len(t) - 1
    ratio = np.abs(a["z1"]) / Nb
    axis = int(np.argmax(ratio[k]))
    from .reference import paper_reference_closed_form

    eta_d_dot_max = np.abs(paper_reference_closed_form(np.linspace(0.0, 100.0, 100001))[1]).max(axis=1)
    nn_err = np.abs(a["f_model"][: k + 1] - a["nn_out"][: k + 1]).max(axis=0)
    f_max = np.abs(a["f_model"][: k + 1]).max(axis=0)
    nn_max = np.abs(a["nn_out"][: k + 1]).max(axis=0)
    V1 = a["V1"]
    lines += [
        f"- **When and where.** {run['message']}.",
        f"- **V(t).** V1 rises from {V1[0]:.3g} at t = 0 to {V1[k - 1]:.3g} at t = {t[k - 1]:.3f} s "
        f"(last finite sample) and is infinite at the crossing; the bound 0 <= V2(t) <= beta/alpha + V2(0) of "
        f"Theorem 3.2 therefore cannot hold with any constant beta (figure `sblf-nn_printed_lyapunov`).",
        f"- **The NN does not learn in time.** Over the run the unknown function of eq. (22) reaches "
        f"|f| = {_fmt(f_max.tolist(), 3)} (x, y, psi) while the NN output stays at |W^T S| <= {_fmt(nn_max.tolist(), 3)}; "
        f"the approximation error is up to {_fmt(nn_err.tolist(), 3)} (figure `sblf-nn_printed_nn_fit`). "
        f"With Gamma_i = 0.01 and width 50 every node is ~1, so the NN is a slow integrator of z2 "
        f"(rate Gamma * l = {0.01 * 512:.3g} 1/s), not an approximator that can follow f within a second.",
        f"- **Why the error grows.** The reference asks Cybership II (a 1.255 m model ship) for |eta_d_dot| up to "
        f"{_fmt(eta_d_dot_max.tolist(), 3)} (m/s, m/s, rad/s): 11 m/s in y is ~20 times its service speed, and "
        f"quadratic damping Y|v|v = -36.47 kg/m alone then demands ~4.4 kN. "
        + _decomposition(run, a, k - 1, axis),
        "- **Why the proof does not prevent it.** The BLF argument needs the NN approximation (6) with a bound "
        "eps_bar valid on the whole compact set the state visits and the printed derivation to be right; the "
        "verification below shows which printed steps fail, and the closed-loop claims (Theorem 3.2) are "
        "checked along this trajectory.",
        f"- **Control effort.** max |tau| = {_fmt(run['metrics']['max_abs_tau'], 3)} (N, N, N m) before the crossing.",
    ]
    return "\n".join(lines)


def _decomposition(run: dict, a: dict, k: int, axis: int) -> str:
    """The parts of f = C v + D v + M alpha1_dot (eq. (22)) on ``axis`` at sample k, from the saved state."""
    import casadi as ca

    from .vessel import build_cybership

    vs = build_cybership(run["config"]["vessel"]["parameter_set"])
    parts = ca.Function("parts", [vs.v], [vs.C @ vs.v, vs.D @ vs.v])
    v = a["v"][k]
    Cv, Dv = (np.asarray(x).ravel() for x in parts(v))
    Ma = vs.M @ a["alpha1_dot"][k]
    names = ("x", "y", "psi")
    u, vv = v[0], v[1]
    munk = (vs.M[1, 1] - vs.M[0, 0]) * u * vv
    text = (
        f"At t = {a['t'][k]:.3f} s (last sample before the crossing) the {names[axis]} component of f splits into "
        f"C(v)v = {Cv[axis]:.4g}, D(v)v = {Dv[axis]:.4g} and M alpha1_dot = {Ma[axis]:.4g}, against an NN output of "
        f"{a['nn_out'][k][axis]:.4g}"
    )
    if axis == 2:
        text += (f"; the Munk moment (m22 - m11) u v = {munk:.4g} N m (u = {u:.3g} m/s, v = {vv:.3g} m/s) is "
                 f"the part the feedback K2 = {np.diag(run['config']['gains']['K2'])[2]:g} must absorb as error z2")
    return text + "."


_STEP_OF = [
    (8, 13, "Step 1 (eqs. 8-13)"),
    (14, 19, "Step 2 (eqs. 14-19)"),
    (20, 24, "Adaptive law (eqs. 20-24)"),
    (25, 34, "Bounds (eqs. 25-34) and Lemma 3.1"),
]


def _step_name(claim_id: str) -> str:
    if claim_id.startswith("lemma"):
        return "Bounds (eqs. 25-34) and Lemma 3.1"
    if claim_id.startswith("thm") or claim_id.startswith("theorem"):
        return "Theorem 3.2"
    m = re.match(r"eq(\d+)", claim_id)
    if m:
        n = int(m.group(1))
        for lo, hi, name in _STEP_OF:
            if lo <= n <= hi:
                return name
    return "Other claims"


def _short(x, digits=3):
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _verification_sections(ver: dict | None) -> tuple[str, str]:
    if ver is None:
        msg = "_Verification was not run (or failed); run `sblf verify --out DIR`._"
        return msg, msg
    claims = ver["claims"]
    table = ["| claim | variant | kind | verdict | worst violation | decided by | samples | optimiser starts |",
             "|---|---|---|---|---|---|---|---|"]
    for c in claims:
        methods = c.get("methods")
        if isinstance(methods, dict):
            decided = methods.get("decided_by") or ", ".join(methods)
        elif isinstance(methods, list):
            decided = ", ".join(str(m) if not isinstance(m, dict) else m.get("name", "?") for m in methods)
        else:
            decided = str(methods)
        table.append(f"| `{c['id']}` | {c['variant']} | {c['kind']} | **{c['verdict']}** | "
                     f"{_short(c.get('worst_violation'))} | {decided} | {c.get('samples')} | {c.get('optimizer_starts')} |")
    failed_printed = [c for c in claims if c["variant"] == "printed" and c["verdict"] == "fails"]
    corrected = {c["id"]: c for c in claims if c["variant"] == "corrected"}
    errata = ["", "**Errata found** (printed claims that fail, and their corrections):", ""]
    for c in failed_printed:
        corr = corrected.get(c["id"])
        fix = f"corrected: {corr['verdict']}" if corr else "no corrected variant"
        errata.append(f"- `{c['id']}`: fails (worst violation {_short(c.get('worst_violation'))}); {fix}.")
    summary = "\n".join(table + errata)
    # derivation section, grouped by step
    groups: dict[str, list] = {}
    for c in claims:
        groups.setdefault(_step_name(c["id"]), []).append(c)
    parts = []
    for name in [n for _, _, n in _STEP_OF] + ["Theorem 3.2", "Other claims"]:
        if name not in groups:
            continue
        parts.append(f"### {name}\n")
        for c in groups[name]:
            parts.append(f"**`{c['id']}` ({c['variant']}, {c['kind']}): {c['verdict']}**\n")
            parts.append(f"$$\n{c['statement']}\n$$\n")
            if c["verdict"] == "fails" and c.get("counterexample"):
                ce = c["counterexample"]
                parts.append("Counterexample: `" + json.dumps(ce, default=str)[:600] + "`\n")
            else:
                parts.append(f"Worst margin: {_short(c.get('worst_violation'))}.\n")
    return summary, "\n".join(parts)


def _sweep_table(rows) -> str:
    if not rows:
        return "_No sweep was run._"
    keys = list(rows[0]["params"])
    lines = ["| " + " | ".join(keys) + " | status | constraint kept | max ratio | first crossing [s] | max \\|tau\\| |",
             "|" + "---|" * (len(keys) + 5)]
    for r in rows:
        lines.append("| " + " | ".join(str(r["params"][k]) for k in keys) +
                     f" | {r['status']} | {_fmt(r.get('constraint_kept'))} | {_fmt(r.get('max_ratio'), 3)} | "
                     f"{_fmt(r.get('first_crossing_t'))} | {_fmt(r.get('max_abs_tau'), 3)} |")
    return "\n".join(lines)


def _report_markdown(specs, out: Path, figs, sweep_rows, verification, timings, sweep_wall, wall_all, backend,
                     study=()) -> str:
    from .simulate import versions

    paper_cfg = resolve(scenario_overlay("paper"))[0]
    tuned_cfg = resolve(scenario_overlay("paper-tuned"))[0]
    run0, _ = _load(out, specs[0].name)
    ver_summary, derivation = _verification_sections(verification)
    L = []
    L.append("# Reproduction of Zhao, He, Ge (2014), Section IV, with verification\n")
    L.append("Generated by `sblf reproduce`. Every run below is saved under `runs/<name>/` exactly as "
             "`sblf simulate` saves it; figures are drawn from those files (`sblf_tools.plots`).\n")
    L.append("## Setup\n")
    L.append(_setup_table(paper_cfg) + "\n")
    L.append("### Interpretation decisions\n")
    L.append(
        "- **M**: coefficient-derived m23 = m xg - Y_rdot = 1.0948 (`skjetne2005`); the widely printed 1.0115 is "
        "`vessel.parameter_set = \"m23-1.0115\"`.\n"
        "- **NN size**: Sec. IV prints 12 x 512 centres but weight vectors of 50/100/200 entries; we use 512 nodes per "
        "output (1542 closed-loop states); `nn.nodes = [50, 100, 200]` is the other reading.\n"
        "- **(z2^T)^dagger**: regularised z2/(|z2|^2 + delta), delta = 1e-6 (m/s)^2; `pinv.mode = \"exact\"` available.\n"
        "- **Typo in (20)**: the second term's denominator N_b1^T I_psi N_b1 - z1^T I_y z1 is read with I_y.\n"
        "- **Laws without constraints (Figs. 6-9)**: alpha1 = J^T(-K1 z1 + eta_d_dot), coupling J^T z1, the same NN "
        "and update law, no (z2^T)^dagger terms (they come from the barrier).\n"
        "- **Variant `corrected`**: alpha1 with Lambda = diag(Nb_i^2 - z1_i^2) and coupling J^T Lambda^-1 z1 (see "
        "the derivation section). Note the corrected alpha1's x-gain is K1 Nb_x^2 = 0.04 K1, far weaker than the "
        "printed scalar factor |Nb|^2 - |z1|^2 ~ 1.4.\n"
        "- **Integration**: fixed-step RK4, dt = 1e-3 s; stored every "
        f"{REPORT_STORE_EVERY} steps; metrics over every step.\n"
    )
    L.append("## Results\n")
    L.append(_metrics_table(specs, out) + "\n")
    L.append("### Does the printed design reproduce the paper's claims?\n")
    L.append("The paper states that the vessel tracks with high precision and that the constraints are never "
             "violated (Figs. 2-3). With the printed parameters:\n")
    L.append(_evidence(out) + "\n")
    if study:
        L.append("**Is the crossing a discretisation artefact?** The same run, refined in dt (1 s horizon, every step "
                 "checked):\n")
        L.append(_barrier_study_table(study) + "\n")
        L.append("The crossing time converges as dt shrinks while the torque just before it grows: the exact solution "
                 "reaches the barrier's neighbourhood at the same instant, and only an unbounded control (the coupling "
                 "and (z2^T)^dagger terms grow like 1/(Nb_i^2 - z1_i^2)) could hold it inside. The verification's "
                 "`thm3.2` records the same finding (V2 stays finite up to the crossing, so in exact arithmetic the "
                 "state would be held within ~1e-35 of the barrier by a torque that no actuator or double-precision "
                 "implementation delivers). Either way the printed parameters do not give the constraint-keeping, "
                 "high-precision tracking of Figs. 2-3 with a bounded input.\n")
    for spec in specs:
        if spec.name not in figs:
            continue
        L.append(f"### `{spec.name}`: {spec.role}\n")
        L.append(" ".join(f"![{Path(f).stem}]({f})" for f in figs[spec.name]) + "\n")
    L.append("## Design study: `sblf sweep` and the `paper-tuned` scenario\n")
    L.append("Grid: " + ", ".join(f"`{k}` = {v}" for k, v in SWEEP_GRID) +
             f" on `sblf-nn` ({SCENARIOS['paper-tuned']['_variant']}), 100 s on the paper's trajectory.\n")
    L.append(_sweep_table(sweep_rows) + "\n")
    if sweep_rows:
        L.append("![max ratio](sweep/heatmap_max_ratio.png) ![rms](sweep/heatmap_rms_z1.png) "
                 "![tau](sweep/heatmap_max_tau.png)\n")
    pick = tuned_pick(sweep_rows) if sweep_rows else None
    shipped = SCENARIOS["paper-tuned"].get("_sweep_point")
    if pick is not None:
        agree = "is" if pick["params"] == shipped else "is **not**"
        L.append(f"Selection rule: {TUNING_RULE}. The sweep picks {pick['params']} (max ratio "
                 f"{pick['max_ratio']:.3g}, peak |tau| {max(pick['max_abs_tau']):.4g}); the shipped `paper-tuned` "
                 f"scenario {agree} this point.\n")
    L.append("The shipped `paper-tuned` scenario (`sblf simulate --scenario paper-tuned`) changes only:\n")
    L.append("```toml\n" + dump_toml(scenario_overlay("paper-tuned"), comments=False).strip() + "\n```\n")
    L.append("## Verification of the derivation\n")
    L.append(ver_summary + "\n")
    L.append("## Derivation, step by step\n")
    L.append(derivation + "\n")
    L.append("## Expression sizes and timings\n")
    nc = run0.get("node_counts", {})
    L.append("| expression | SX nodes |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in nc.items()) + "\n")
    L.append(f"Closed-loop states: {run0.get('n_states')}. Backend: `{backend}`.\n")
    L.append("| step | wall [s] |\n|---|---|\n" + "\n".join(f"| run `{k}` | {v:.2f} |" for k, v in timings.items()))
    L.append(f"\n| sweep ({len(sweep_rows)} points) | {sweep_wall:.1f} |")
    if verification is not None:
        L.append(f"\n| verification | {verification.get('_wall_s', float('nan')):.1f} |")
    L.append(f"\n| total | {wall_all:.1f} |\n")
    L.append("## Versions, configuration, seed\n")
    L.append("```json\n" + json.dumps(versions(), indent=2) + "\n```\n")
    L.append(f"Seed: {paper_cfg['seed']}. Source hash: `{source_hash()}`.\n")
    L.append("Paper scenario configuration:\n\n```toml\n" + dump_toml(paper_cfg, comments=False) + "```\n")
    L.append("paper-tuned configuration:\n\n```toml\n" + dump_toml(tuned_cfg, comments=False) + "```\n")
    return "\n".join(L)


def _cmd_reproduce(args) -> int:
    from .cli import _select_backend

    backend = _select_backend(args.backend, quiet=args.quiet)
    if not args.quiet:
        print(f"sblf reproduce: writing {args.out} (backend {backend})", file=sys.stderr)
    out = reproduce(args.out, backend=backend, quiet=args.quiet, with_sweep=not args.no_sweep,
                    with_verification=not args.no_verify, redraw_only=args.redraw)
    if not args.quiet:
        print(f"  wrote {out}/report.md, {out}/metrics.json, runs/, figures/", file=sys.stderr)
    return 0


def register_cli(sub) -> None:
    p = sub.add_parser("reproduce", help="the paper's Section IV + verification -> Markdown report")
    p.add_argument("--out", default="reports/paper", metavar="DIR")
    p.add_argument("--backend", choices=("c", "casadi"), default=None)
    p.add_argument("--no-sweep", action="store_true", help="skip the design study")
    p.add_argument("--no-verify", action="store_true", help="skip the verification")
    p.add_argument("--redraw", action="store_true",
                   help="simulate nothing: redraw figures and report from the runs saved under --out")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_reproduce)
