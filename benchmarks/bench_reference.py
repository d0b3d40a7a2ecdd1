"""Benchmark: the reference integrator on the paper's loop (sblf-nn printed, 1542 states), beside the fixed-step C loop.

Reference integrator (:func:`sblf_tools.sim.reference_integrator.integrate_reference` over the compiled
right-hand side ``sblf_eval_monitor``), three methods, two horizons:

- ``t_final = 0.9 s``: past the first graze of the psi barrier (t = 0.8746 s, gap ~9e-9);
- ``t_final = 3 s``: the run ends at the breakdown (step collapse at t = 1.5315 s, y gap ~1e-11).

Methods: DOP853 (explicit, order 8, the default), Radau and BDF (implicit, the exact sparse CasADi
Jacobian); all at the default rtol 1e-10, atol 1e-12. Reported per case: wall time of the whole call
(for Radau/BDF this includes building the CasADi Jacobian Function) and of the stepping alone, accepted
steps, right-hand side evaluations (the solver's ``nfev``), monitor evaluations (the gap/torque checks
after each step), Jacobian evaluations and LU decompositions, how and where the run ended.

Fixed-step C loop (RK4, dt = 1e-3, ``CBackend``) over the same simulated time:

- ``simulate``: what ``sblf simulate`` runs: it stops at the psi barrier at t = 0.875 s on both horizons;
- ``advance``, barrier recorded not stopped (as in bench_simulate.py): 900 steps for 0.9 s; for the long
  horizon as many steps as the reference's span up to its breakdown (it diverges earlier, at t = 1.477 s).

Each round runs every case once, in a fixed order; the medians of ``--rounds`` interleaved rounds are
reported, so drifts of the machine hit all cases alike. Step counts and stop times are deterministic and
checked to be identical across rounds.

Usage::

    python benchmarks/bench_reference.py [--rounds N] [--methods DOP853,Radau,BDF] [--json FILE] [--write-results]

Prints a progress line per measured case (stderr) and the Markdown table (stdout). Writes nothing unless
asked: ``--json FILE`` the results as JSON to FILE, ``--write-results`` to the committed
benchmarks/reference.json (a full run only: all methods). ``--rounds 1 --methods DOP853`` tries the script in
well under a minute; Radau and BDF take minutes per round.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Callable

from _machine import machine_info  # noqa: E402 (benchmarks/ is the script directory)

from sblf_tools import codegen
from sblf_tools.paper.preparation import prepare
from sblf_tools.sim.reference_integrator import ReferenceOptions, compiled_evaluator, integrate_reference
from sblf_tools.sim.simulate import simulate

HERE = Path(__file__).resolve().parent
RESULTS_JSON = HERE / "reference.json"
METHODS = ("DOP853", "Radau", "BDF")
HORIZONS = (0.9, 3.0)  # s: past the first graze; to the breakdown
DT = 1e-3  # s, the fixed step (the paper's)
STORE_DT = 0.01  # s, rows of the reference (as a run stores them: dt * store_every)
N_EVAL = 2000  # calls for the per-evaluation cost of sblf_eval_monitor


def reference_case(prep, library, method: str, t_final: float) -> dict:
    """One reference integration; wall of the whole call and the integrator's own statistics."""
    sc = prep.scenario
    evaluator = compiled_evaluator(prep.loop, library)
    t0 = time.perf_counter()
    res = integrate_reference(prep.loop, prep.x0(), t_final, evaluator, ReferenceOptions(method=method),
                              store_dt=STORE_DT, divergence_limit=sc.divergence_limit, Nc1=sc.Nc1)
    wall = time.perf_counter() - t0
    st, stop, m = res.extra["integrator"], res.extra["stop"], res.metrics
    return {
        "wall_s": wall,
        "stepping_s": st.get("wall_s", res.wall_s),  # the integrator's own time (stats or result)
        "status": res.status,
        "t_end": stop["t"],
        "axis": stop["axis"],
        "accepted_steps": st["accepted_steps"],
        "rhs_evaluations": st["rhs_evaluations"],
        "monitor_evaluations": st["monitor_evaluations"],
        "jacobian_evaluations": st["jacobian_evaluations"],
        "lu_decompositions": st["lu_decompositions"],
        "smallest_step": st["smallest_step"],
        "min_gap_psi": m["min_gap"][2],
        "min_gap_psi_t": m["min_gap_t"][2],
        "min_gap_y": m["min_gap"][1],
        "events": res.extra["events"],
    }


def fixed_simulate_case(prep, backend, t_final: float) -> dict:
    """``simulate`` as a run calls it: stops at the first step with some |z1_i| >= Nb_i."""
    sc = prep.scenario
    n = int(round(t_final / DT))
    t0 = time.perf_counter()
    res = simulate(prep.loop, prep.x0(), DT, n, backend, store_every=10, divergence_limit=sc.divergence_limit,
                   Nc1=sc.Nc1)
    wall = time.perf_counter() - t0
    t_end = float(res.arrays["t"][-1])
    return {"wall_s": wall, "status": res.status, "t_end": t_end, "steps": int(round(t_end / DT)),
            "axis": res.extra["stop"]["axis"]}


def fixed_advance_case(prep, backend, n_steps: int) -> dict:
    """``CBackend.advance`` with the barrier recorded, not stopped at (stops only on divergence)."""
    t0 = time.perf_counter()
    ch = backend.advance(0, prep.x0(), n_steps, DT, 10, False, prep.scenario.divergence_limit)
    wall = time.perf_counter() - t0
    status = {0: "completed", 1: "barrier", 2: "nonfinite", 3: "diverged"}[ch.flag]
    return {"wall_s": wall, "status": status, "t_end": ch.k_last * DT, "steps": int(ch.k_last),
            "first_violation_t": None if ch.first_violation_k is None else ch.first_violation_k * DT}


def eval_cost_us(prep, library) -> float:
    ev = compiled_evaluator(prep.loop, library)
    x = prep.x0()
    t0 = time.perf_counter()
    for k in range(N_EVAL):
        ev.monitor(1e-4 * k, x)
    return (time.perf_counter() - t0) / N_EVAL * 1e6


DETERMINISTIC = ("status", "t_end", "accepted_steps", "rhs_evaluations", "steps")


def say(text: str) -> None:
    """A progress line (stderr, so that the table on stdout stays clean)."""
    print(f"bench_reference: {text}", file=sys.stderr, flush=True)


def outcome(case: dict) -> str:
    """How one measured case ended, in a few words."""
    if "us_per_eval" in case:
        return f"{case['us_per_eval']:.1f} us per call"
    steps = case.get("accepted_steps", case.get("steps"))
    return f"{case['status']} at t = {case['t_end']:.6g} s, {steps} steps"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds (>= 1; default 5)")
    ap.add_argument("--methods", default=",".join(METHODS), metavar="M1,M2",
                    help=f"reference methods, comma-separated (default {','.join(METHODS)})")
    ap.add_argument("--json", metavar="FILE", help="write the results as JSON to FILE")
    ap.add_argument("--write-results", action="store_true", help="write the committed benchmarks/reference.json")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds = {args.rounds} is out of range; valid: >= 1")
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods or len(set(methods)) != len(methods):
        ap.error(f"--methods {args.methods!r}: valid: distinct names among {', '.join(METHODS)}")
    if args.write_results and set(methods) != set(METHODS):
        ap.error("--write-results records a full run; drop --methods (or use --json FILE)")
    if not codegen.compiler_available():
        print("bench_reference: no C compiler found (set CC); the compiled right-hand side needs one", file=sys.stderr)
        return 2

    machine = machine_info()
    prep = prepare({"sim": {"t_final": max(HORIZONS)}}, "sblf-nn", "printed")
    t0 = time.perf_counter()
    backend = codegen.CBackend(prep.loop, "rk4")
    build = {"seconds": time.perf_counter() - t0, "built": bool(backend.library.built)}
    library = backend.library
    say(f"library {'built' if build['built'] else 'loaded from the cache'} in {build['seconds']:.1f} s")

    # the fixed-step span of the long horizon: up to the reference's breakdown (from a first DOP853 run)
    t0 = time.perf_counter()
    probe = reference_case(prep, library, "DOP853", HORIZONS[-1])
    n_long = int(round(probe["t_end"] / DT))
    say(f"probe DOP853 to t_final = {HORIZONS[-1]:g} s: {outcome(probe)} ({time.perf_counter() - t0:.1f} s); "
        f"the fixed-step long span is {n_long} steps")

    cases: dict[str, Callable[[], dict]] = {}
    for t_final in HORIZONS:
        for method in methods:
            cases[f"reference {method} t_final={t_final:g}"] = (
                lambda m=method, tf=t_final: reference_case(prep, library, m, tf))
        cases[f"fixed simulate t_final={t_final:g}"] = lambda tf=t_final: fixed_simulate_case(prep, backend, tf)
        n = int(round(t_final / DT)) if t_final < HORIZONS[-1] else n_long
        cases[f"fixed advance t_final={t_final:g}"] = lambda n=n: fixed_advance_case(prep, backend, n)
    cases["eval sblf_eval_monitor"] = lambda: {"us_per_eval": eval_cost_us(prep, library)}

    samples: dict[str, list[dict]] = {name: [] for name in cases}
    for r in range(args.rounds):
        for k, (name, fn) in enumerate(cases.items()):
            t0 = time.perf_counter()
            samples[name].append(fn())
            say(f"round {r + 1}/{args.rounds}, case {k + 1}/{len(cases)}: {name}: {outcome(samples[name][-1])} "
                f"({time.perf_counter() - t0:.2f} s)")

    results = {}
    for name, runs in samples.items():
        first = dict(runs[0])
        for key in DETERMINISTIC:
            if key in first and any(run[key] != first[key] for run in runs):
                raise AssertionError(f"{name}: {key} differs between rounds: {[run[key] for run in runs]}")
        for key in ("wall_s", "stepping_s", "us_per_eval"):
            if key in first:
                values = [run[key] for run in runs]
                first[key] = statistics.median(values)
                first[f"{key}_min_max"] = [min(values), max(values)]
        results[name] = first
    # agreement of the methods on the events that matter
    long = [results[f"reference {m} t_final={HORIZONS[-1]:g}"] for m in methods]
    agreement = {
        "breakdown_t": {m: c["t_end"] for m, c in zip(methods, long)},
        "breakdown_t_max_rel_spread": (max(c["t_end"] for c in long) - min(c["t_end"] for c in long))
        / long[0]["t_end"],
        "graze_t": {m: c["min_gap_psi_t"] for m, c in zip(methods, long)},
    }
    out = {
        "scenario": "paper sblf-nn (printed), 1542 states; reference rtol 1e-10, atol 1e-12 over the compiled RHS; "
                    f"fixed-step RK4 dt = {DT:g} s on the compiled C loop",
        "rounds": args.rounds,
        "methods": list(methods),
        "build": build,
        "cases": results,
        "agreement": agreement,
        "machine": machine,
    }
    print(markdown(out))
    for path in ([args.json] if args.json else []) + ([RESULTS_JSON] if args.write_results else []):
        Path(path).write_text(json.dumps(out, indent=2) + "\n")
        print(f"wrote {path}")
    return 0


def _fmt_s(case: dict, key: str = "wall_s") -> str:
    lo, hi = case[f"{key}_min_max"]
    return f"{case[key]:.3g} ({lo:.3g} - {hi:.3g})"


def markdown(r: dict) -> str:
    c = r["cases"]
    subset = r.get("methods", list(METHODS)) != list(METHODS)
    options = f"--rounds {r['rounds']}" + (f" --methods {','.join(r['methods'])}" if subset else "")
    lines = [
        "# Reference integrator benchmark",
        "",
        f"Generated by `python benchmarks/bench_reference.py {options}` ("
        + ("one round" if r["rounds"] == 1 else f"medians of {r['rounds']} interleaved rounds, min - max in brackets")
        + f"). Scenario: {r['scenario']}.",
        "",
        "| integrator | t_final (s) | wall s, median (min - max) | stepping s | ends | at t (s) | accepted steps "
        "| RHS evals | Jacobians / LUs | us per RHS eval (stepping) | closest psi gap (at t) |",
        "|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---|",
    ]
    for tf in HORIZONS:
        for m in r.get("methods", METHODS):
            x = c[f"reference {m} t_final={tf:g}"]
            per_eval = x["stepping_s"] / x["rhs_evaluations"] * 1e6 if x["rhs_evaluations"] else float("nan")
            jl = f"{x['jacobian_evaluations']} / {x['lu_decompositions']}" if m != "DOP853" else "-"
            lines.append(
                f"| reference {m} | {tf:g} | {_fmt_s(x)} | {x['stepping_s']:.3g} | {x['status']} | {x['t_end']:.8g} "
                f"| {x['accepted_steps']} | {x['rhs_evaluations']} | {jl} | {per_eval:.1f} "
                f"| {x['min_gap_psi']:.3g} ({x['min_gap_psi_t']:.6f}) |")
        s = c[f"fixed simulate t_final={tf:g}"]
        a = c[f"fixed advance t_final={tf:g}"]
        lines.append(f"| fixed RK4, C, `simulate` (stops at barrier) | {tf:g} | {_fmt_s(s)} | - | {s['status']} "
                     f"| {s['t_end']:.6g} | {s['steps']} | 4 per step | - | - | - |")
        lines.append(f"| fixed RK4, C, `advance` (barrier recorded) | {tf:g} | {_fmt_s(a)} | - | {a['status']} "
                     f"| {a['t_end']:.6g} | {a['steps']} | 4 per step | - | - | first contact t = "
                     f"{a['first_violation_t']} |")
    ag = r["agreement"]
    ev = c["eval sblf_eval_monitor"]
    b = r["build"]
    lines += [
        "",
        f"One call of the compiled `sblf_eval_monitor` (x_dot, |z1|/Nb, tau) from Python: {ev['us_per_eval']:.1f} us "
        f"(median; ctypes call + copies included). Library {'built' if b['built'] else 'loaded from the cache'} in "
        f"{b['seconds']:.1f} s before the rounds.",
        "Breakdown time by method: " + ", ".join(f"{m} {t:.12g} s" for m, t in ag["breakdown_t"].items())
        + f" (largest relative spread {ag['breakdown_t_max_rel_spread']:.2g}); closest psi approach at "
        + ", ".join(f"{m} {t:.9g} s" for m, t in ag["graze_t"].items()) + ".",
        "'stepping s' is the integrator's own time (after the set-up: for Radau/BDF building the CasADi "
        "Jacobian Function of the 1542-state graph); 'us per RHS eval' = stepping time / RHS evaluations, so it "
        "also carries the solver's own work (linear algebra, dense output, gap search).",
        "",
    ]
    m = r["machine"]
    lines.append(f"Machine: {m['cpu']}, {m['cores']} cores, {m['platform']}; Python {m['python']}, numpy {m['numpy']}, "
                 f"scipy {m['scipy']}, CasADi {m['casadi']}, {m['compiler']}; load average at start "
                 f"{m['load_average_at_start']}.")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
