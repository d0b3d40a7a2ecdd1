"""The robustness section of ``sblf reproduce``: Monte Carlo studies of the shipped design and, for contrast,
the printed one, over one stated uncertainty set (sblf_tools.studies.montecarlo)."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from ..model.uncertainty import uncertainty_from_table
from ..model.vessel import AXES
from ..paper.config import scenario_overlay
from .montecarlo import QUANTILES, Study, run_montecarlo

__all__ = ["ROBUSTNESS_N", "ROBUSTNESS_T_FINAL", "UNCERTAINTY_SET", "STUDIES", "robustness_studies",
           "load_robustness", "robustness_markdown"]

ROBUSTNESS_N = 200  # runs of the shipped design with the sampled-data controller (re-checks: a finer fixed step)
CONTINUOUS_N = 100  # runs of the shipped design with the continuous controller: about one in four ends in a
# reference re-check of ~50 s (Radau near the barrier, measured), which bounds the study's size in the main job
CONTRAST_N = 50  # runs of the printed design: each ends in a reference re-check (~9 s of DOP853 near the barrier);
# 0 kept of 50 already bounds the kept fraction by 0.071 (95 % Wilson)
ROBUSTNESS_T_FINAL = 20.0  # s: covers the transient from z1(0) near the barrier and several reference periods
ROBUSTNESS_SEED = 2014
# The uncertainty set U (relative plant errors per coefficient; disturbances in the body frame, eq. (1)).
# Bias levels: the hand-picked single run of the issue survived d = [300, 300, 30]; U draws up to that level.
UNCERTAINTY_SET = {
    "initial": {"z1_frac": "uniform(-0.8, 0.8)"},  # z1(0) up to 80 % of Nb1 on every axis
    "plant": {"M": "uniform(-0.3, 0.3)", "D": "uniform(-0.5, 0.5)"},  # M +-30 %, damping +-50 % (C follows M)
    "disturbance": {
        "bias": ["uniform(-300, 300)", "uniform(-300, 300)", "uniform(-30, 30)"],  # N, N, N m
        "amplitude": ["uniform(0, 100)", "uniform(0, 100)", "uniform(0, 10)"],  # N, N, N m
        "frequency": "uniform(0.1, 2.0)",  # rad/s (wave-like periods 3 to 60 s)
        "phase": "uniform(0, 6.283185307179586)",  # rad
    },
}
SAMPLED = {"sampling": {"rate_hz": 100.0},  # a 100 Hz digital controller (ZOH)
           "noise": {"eta_std": [1e-3, 1e-3, 1e-3], "v_std": [1e-2, 1e-2, 1e-2]}}  # m, m, rad / m/s, m/s, rad/s


@dataclass(frozen=True)
class StudySpec:
    name: str
    scenario: str
    role: str
    sampled: bool = False
    n: int = ROBUSTNESS_N


STUDIES = (
    StudySpec("high-gain_continuous", "paper-high-gain", "shipped design (`paper-high-gain`), continuous controller",
              n=CONTINUOUS_N),
    StudySpec("high-gain_sampled", "paper-high-gain",
              "shipped design, 100 Hz sampled-data controller (ZOH) with measurement noise", sampled=True),
    StudySpec("printed_continuous", "paper", "printed design (`paper`), continuous controller, for contrast",
              n=CONTRAST_N),
)


def _table(spec: StudySpec) -> dict:
    table = json.loads(json.dumps(UNCERTAINTY_SET))
    if spec.sampled:
        table.update(json.loads(json.dumps(SAMPLED)))
    return table


def robustness_studies(out: Path, backend: str, quiet: bool, force: bool, workers: int = 2) -> dict:
    """Run every study of STUDIES into ``out/robustness/<name>``; return {name: montecarlo.json}."""
    results = {}
    for spec in STUDIES:
        user = scenario_overlay(spec.scenario)
        user["sim"] = {"t_final": ROBUSTNESS_T_FINAL}
        study = Study(user_config=user, law="sblf-nn", variant="printed", uncertainty=uncertainty_from_table(_table(spec)),
                      seed=ROBUSTNESS_SEED, n=spec.n, backend=backend)
        if not quiet:
            print(f"sblf reproduce: robustness study {spec.name} ({spec.n} runs)", file=sys.stderr)
        results[spec.name] = run_montecarlo(study, str(out / "robustness" / spec.name), workers=workers, threads=1,
                                            quiet=quiet, resume=False, force=force, keep_runs=False)
    return results


def load_robustness(out: Path) -> dict:
    found = {}
    for spec in STUDIES:
        path = out / "robustness" / spec.name / "montecarlo.json"
        if path.exists():
            found[spec.name] = json.loads(path.read_text())
    return found


def _num(v, fmt: str = ".3g") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def robustness_markdown(results: dict) -> str:
    if not results:
        return ""

    q = {level: i for i, level in enumerate(QUANTILES)}
    L = ["## Robustness: Monte Carlo over a stated uncertainty set\n"]
    L.append(f"`sblf montecarlo` runs of the law `sblf-nn` (printed variant): {CONTINUOUS_N} (continuous controller) "
             f"and {ROBUSTNESS_N} (sampled-data) runs of the shipped design, {CONTRAST_N} of the printed one, "
             f"{ROBUSTNESS_T_FINAL:g} s each, seed {ROBUSTNESS_SEED}. Every run draws from the set U below; the plant is "
             "perturbed while the controller keeps the nominal model (for the NN law, what the network must absorb). "
             "Every run that does not end `kept` is re-examined by a second method before its class counts: the "
             "reference integrator (DOP853, rtol 1e-10) for the continuous controller, the same run with an 8x finer "
             "plant step and the same samples and noise for the sampled-data one. Results do not depend on the "
             "number of processes or threads (tested bitwise).\n")
    L.append("Uncertainty set U (relative errors per coefficient: coefficient = nominal x (1 + delta)):\n")
    L.append("| quantity | distribution |\n|---|---|")
    for section, table in UNCERTAINTY_SET.items():
        for key, dist in table.items():
            L.append(f"| `{section}.{key}` | {', '.join(dist) if isinstance(dist, list) else dist} |")
    L.append(f"| sampled-data study only | ZOH at {SAMPLED['sampling']['rate_hz']:g} Hz; white noise std "
             f"{SAMPLED['noise']['eta_std']} on eta, {SAMPLED['noise']['v_std']} on v |\n")
    L.append("| study | runs | kept (95 % Wilson) | classes | closest approach: 1 % / 5 % / median | "
             "peak abs tau, 95 % quantile (x, y, psi) |")
    L.append("|---|---:|---|---|---|---|")
    for spec in STUDIES:
        s = results.get(spec.name)
        if s is None:
            continue
        k = s["kept"]
        lo, hi = k["wilson95"]
        classes = ", ".join(f"{c} {v}" for c, v in s["counts"].items() if v)
        gap = s["quantiles"]["min_gap"]["all"]["values"]
        tau = [s["quantiles"]["peak_abs_tau"][ax]["values"][q[0.95]] for ax in AXES]
        L.append(f"| {spec.role} | {s['n']} | {k['count']} ({k['fraction']:.3f}; [{lo:.3f}, {hi:.3f}]) | {classes} | "
                 f"{_num(gap[q[0.01]])} / {_num(gap[q[0.05]])} / {_num(gap[q[0.5]])} | "
                 f"{', '.join(_num(t, '.4g') for t in tau)} |")
    L.append("")
    for spec in STUDIES:
        s = results.get(spec.name)
        if s is None:
            continue
        art = s.get("fixed_step_artefacts", 0)
        worst = s["worst"][0] if s["worst"] else None
        near = s.get("kept_near_contact", 0)
        L.append(f"- **{spec.name}** ({s['controller']}): {s['counts']['kept']} of {s['n']} runs kept, {near} of them "
                 f"within {s.get('near_gap', 1e-3):g} of a barrier (near contact: kept in double precision by the "
                 f"reference solution, a fragile margin); {art} fixed-step stop{'s' if art != 1 else ''} "
                 f"re-classified by the second method"
                 + (f"; worst run #{worst['index']} ({worst['class']}, closest approach "
                    f"{_num(min(g for g in worst['min_gap'] if g is not None))})" if worst else "")
                 + f". Figures: `robustness/{spec.name}/figures/` (CDFs of the closest approach and of the peak "
                   f"torque, the most influential draws); every run with its draws in `robustness/{spec.name}/runs.csv`.")
    L.append("")
    L.append(" ".join(f"![{spec.name}](robustness/{spec.name}/figures/mc_min_gap_cdf.png)" for spec in STUDIES
                      if spec.name in results) + "\n")
    return "\n".join(L)
