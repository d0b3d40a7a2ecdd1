"""Benchmark: `sblf certify` on the scalar design and on the corrected vessel law, side by side with the Monte Carlo
study of the same set (the certificate's second method), interleaved rounds, medians.

Targets (issue 20): the vessel's model-based certificate (6 state dimensions plus the reference signals) in at
most 60 s on 2 cores; the scalar design's (model-based and adaptive, Theorem 3.2's V) in a few seconds. The certificate's time here excludes its Monte Carlo
part, which is timed on its own (the same runs the certificate records).

Usage::

    python benchmarks/bench_certify.py [--rounds N] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

from sblf_tools.certify.adaptive import certify_adaptive
from sblf_tools.certify.certificate import certify_model_based
from sblf_tools.certify.montecarlo_check import montecarlo_check
from sblf_tools.certify.run import initial_point
from sblf_tools.certify.sets import resolve_set
from sblf_tools.design.declared import prepare_declared
from sblf_tools.paper.preparation import prepare

ROOT = Path(__file__).resolve().parents[1]

CASES = {
    "scalar model-based": (lambda: prepare_declared(str(ROOT / "designs" / "scalar.py"), variant="model-based"),
                           {"z1_frac": 0.5, "z2_max": 0.2, "d_max": 0.1}, 5.0),
    "scalar adaptive": (lambda: prepare_declared(str(ROOT / "designs" / "scalar.py"), variant="adaptive"),
                        {"z1_frac": 0.5, "z2_max": 0.1, "d_max": 0.1}, 10.0),
    "vessel sblf-ideal corrected": (lambda: prepare(None, "sblf-ideal", "corrected"),
                                    {"z1_frac": 0.5, "z2_max": 0.1, "d_max": [1.0, 1.0, 0.1]}, 60.0),
}


def _one(prep, overrides) -> tuple[float, float, dict]:
    d = prep.loop.design
    z1p, z2p = initial_point(prep)
    cset = resolve_set(np.asarray(d.Nb), z1p, z2p, tuple(d.axis_names), None, overrides)
    t0 = time.perf_counter()
    certify = certify_adaptive if d.W.shape[0] else certify_model_based
    rec = certify(d, cset, float(prep.scenario.t_final))
    t_cert = time.perf_counter() - t0
    tau = np.array([rec["tau_bound"][a] for a in d.axis_names])
    gamma = np.asarray(rec["weights"]["gamma"]) if "weights" in rec else None
    t0 = time.perf_counter()
    mc = montecarlo_check(d, cset, rec["level"], tau, min(20.0, rec["t_range"][1]), float(prep.scenario.dt),
                          gamma=gamma)
    t_mc = time.perf_counter() - t0
    return t_cert, t_mc, {"verdict": rec["verdict"], "boxes": rec["work"]["boxes"], "level": rec["level"],
                          "mc_inside": mc["inside_level"], "mc_n": mc["n"],
                          "peak_tau_over_bound": mc["max_tau_over_bound"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    preps = {name: make() for name, (make, _, _) in CASES.items()}
    times = {name: {"certificate": [], "montecarlo": []} for name in CASES}
    last = {}
    for _ in range(args.rounds):  # interleaved: every case once per round
        for name, (_, overrides, _) in CASES.items():
            tc, tm, info = _one(preps[name], overrides)
            times[name]["certificate"].append(tc)
            times[name]["montecarlo"].append(tm)
            last[name] = info
    out = {"cpus": os.cpu_count(), "rounds": args.rounds, "cases": {}}
    failed = False
    for name, (_, overrides, target) in CASES.items():
        mc, mm = statistics.median(times[name]["certificate"]), statistics.median(times[name]["montecarlo"])
        out["cases"][name] = {"set": overrides, "certificate_median_s": round(mc, 2), "montecarlo_median_s": round(mm, 2),
                              "certificate_over_montecarlo": round(mc / mm, 3), "target_s": target, **last[name]}
        print(f"{name}: certificate {mc:.1f} s (target {target:g} s), Monte Carlo of the same set {mm:.1f} s, "
              f"ratio {mc / mm:.2f}; {last[name]}")
        failed |= mc > target
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
