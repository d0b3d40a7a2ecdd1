"""Benchmark: batched compiled rollouts (``sblf_rollout_batch``) of the paper's sblf-nn closed loop on 1..T threads.

B independent runs of the paper's loop (the nominal closed loop of ``sblf simulate``, its NN kernel included;
initial conditions spread over z1(0) in [-0.5, 0.5] Nb1) of ``--steps`` RK4
steps at dt = 1e-3 each, in one C call, with 1, 2, ... ``--threads`` threads. Rounds are interleaved (every
thread count once per round) and the medians of ``--rounds`` are reported: runs per second, steps per second,
and the parallel efficiency = throughput(T threads) / throughput(1 thread). The results of every thread count
are checked bitwise against the 1-thread batch before any number is reported.

The paper's printed law crosses its psi barrier at t = 0.875 s, so the horizon (800 steps = 0.8 s) stays
before it: every run takes the same number of steps, and the efficiency measures the threads, not the stops.

Usage::

    python benchmarks/bench_batch.py [--rounds N] [--runs B] [--steps S] [--threads T] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np
from _machine import machine_info  # noqa: E402 (benchmarks/ is the script directory)

from sblf_tools.codegen import CBackend, rollout_batch
from sblf_tools.paper.preparation import prepare

DT = 1e-3
EFFICIENCY_TARGET = 1.8  # 2 threads on 2 cores (issue "Robustness studies at scale")


def measure(rounds: int, runs: int, steps: int, max_threads: int, scenario: str = "paper") -> dict:
    from sblf_tools.paper.config import scenario_overlay

    prep = prepare(scenario_overlay(scenario), "sblf-nn", "printed")
    loop = prep.loop
    be = CBackend(loop, "rk4", label="bench_batch")
    sc = prep.scenario
    fracs = np.linspace(-0.5, 0.5, runs)
    eta_d0 = np.array([0.0, 10.0, 0.0])  # eq. (35) at t = 0
    x0s = np.stack([loop.initial_state(eta_d0 + f * sc.Nb, sc.v0) for f in fracs])
    ps = None  # the nominal loop has no runtime parameters
    threads = list(range(1, max_threads + 1))
    walls: dict[int, list[float]] = {t: [] for t in threads}
    first = None
    for r in range(rounds):
        for t in threads:
            t0 = time.perf_counter()
            chunks = rollout_batch(be, x0s, ps, steps, DT, store_every=steps, threads=t)
            walls[t].append(time.perf_counter() - t0)
            if first is None:
                first = chunks
            elif any(not np.array_equal(a.x_last, b.x_last) for a, b in zip(first, chunks)):
                raise SystemExit(f"threads = {t}: results differ from 1 thread (they must be bitwise equal)")
        print(f"  round {r + 1}/{rounds}: " + ", ".join(f"{t} thr {walls[t][-1]:.3f} s" for t in threads),
              file=sys.stderr, flush=True)
    if any(c.k_last != steps for c in first):
        raise SystemExit("a run stopped early: the horizon must stay before the barrier")
    med = {t: statistics.median(walls[t]) for t in threads}
    out = {"n_states": loop.n_states, "runs": runs, "steps": steps, "rounds": rounds,
           "threads": {}, "machine": machine_info()}
    for t in threads:
        out["threads"][str(t)] = {"wall_s": med[t], "runs_per_s": runs / med[t], "steps_per_s": runs * steps / med[t],
                                  "us_per_step": 1e6 * med[t] / (runs * steps), "efficiency": med[1] / med[t],
                                  "min_s": min(walls[t]), "max_s": max(walls[t])}
    best = max(threads)
    out["batch"] = {"runs_per_s": runs / med[best], "threads": best, "efficiency": med[1] / med[best]}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    res = measure(args.rounds, args.runs, args.steps, args.threads)
    print(f"batched rollouts, paper sblf-nn ({res['n_states']} states), {res['runs']} runs x {res['steps']} RK4 steps, "
          f"median of {res['rounds']} rounds")
    print("| threads | wall s | runs/s | steps/s | us/step | efficiency |")
    print("|---:|---:|---:|---:|---:|---:|")
    for t, row in res["threads"].items():
        print(f"| {t} | {row['wall_s']:.3f} | {row['runs_per_s']:.2f} | {row['steps_per_s']:.0f} | "
              f"{row['us_per_step']:.1f} | {row['efficiency']:.2f}x |")
    eff = res["batch"]["efficiency"]
    print(f"efficiency at {res['batch']['threads']} threads: {eff:.2f}x (target >= {EFFICIENCY_TARGET}x on 2 cores: "
          f"{'met' if eff >= EFFICIENCY_TARGET else 'NOT met'})")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
