"""Benchmark: 1000 RK4 steps of the paper's sblf-nn closed loop (1542 states) at dt = 1e-3, seven ways.

(a) ``c``           the compiled C loop: ``CBackend.advance`` (``sblf_rollout`` in the generated library),
                    exact mode (bitwise equal to the CasADi backend)
(a') ``c_fast``     the same in the opt-in fast mode (``BuildOptions(fast=True)``, ``sblf simulate --fast``)
(h) ``hand_c``      the anchor: a careful hand-written C99 RK4 loop of the same closed loop (``hand_loop.c``,
                    from the paper's equations; numbers from a data file this script writes), -O2, no fast-math
(h') ``hand_c_fast`` the same file with the fast mode's flags and glibc's vector exp
(b) ``casadi_vm``   a Python loop over the CasADi VM step: ``CasadiBackend.advance``
(c) ``numpy``       an independent numpy RK4 of the same closed loop, vectorised over the RBF nodes
                    (:class:`NumpyClosedLoop`, written from the paper's equations, not from sblf_tools)
(d) ``scipy_rk45``  scipy ``solve_ivp`` RK45 on the numpy right-hand side, rtol 1e-8 (atol 1e-10), over
                    the same 1 s; us_per_step = wall / 1000 (per millisecond simulated)

Each round runs every method once, in that order; the medians of ``--rounds`` (>= 5) interleaved rounds
are reported, so drifts of the machine hit all alike. The ratios ``c / hand_c`` and ``c_fast / hand_c_fast``
are the compiled loop's distance from hand-written C (targets 1.1 and 1.25). ``batch`` is the batched
rollout (``sblf_rollout_batch``, benchmarks/bench_batch.py: 16 runs x 800 steps of the same loop in one C call on
1 and all cores' threads, interleaved rounds): runs per second at the largest thread count and the parallel
efficiency throughput(T) / throughput(1) (target >= 1.8 on 2 cores). The fast mode's deviation from the exact mode is measured per step (max
relative difference of one step from the same states, over a few hundred states of the paper run) and over
the paper horizon (100 s of ``paper-high-gain``, which keeps its constraints; the printed law stops at its
barrier at 0.875 s). The barrier is recorded, not stopped at
(the printed law crosses the psi barrier at t = 0.875 s): every method takes the same 1000 steps.

Accuracy is measured at t = 0.85 s, before that crossing: past it the printed law's 1/(Nb^2 - z1^2)
terms are singular and no solution is a meaningful reference. The reference is the C RK4 at
dt = 1e-4, its own error estimated from dt = 2e-4 by Richardson (|x_2e-4 - x_1e-4| / 15).

Usage::

    python benchmarks/bench_simulate.py [--rounds N] [--no-profile] [--json FILE] [--markdown FILE] [--write-results]

Prints a progress line per measured item (stderr) and a short summary table (stdout). Writes nothing unless
asked: ``--json FILE`` the measurements as JSON, ``--markdown FILE`` the Markdown section, ``--write-results``
that section into the committed benchmarks/RESULTS.md (replacing its "# Simulation benchmark" part only; the
reference-integrator and verification sections below it are kept).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _hand_loop import FAST_FLAGS, PLAIN_FLAGS, HandLoop, write_hand_data  # noqa: E402
from _machine import machine_info  # noqa: E402 (benchmarks/ is the script directory)
from _numpy_loop import NumpyClosedLoop, check_numpy_rhs  # noqa: E402
from scipy.integrate import solve_ivp

from sblf_tools import codegen
from sblf_tools.codegen.cache import BuildCache
from sblf_tools.paper.config import scenario_overlay
from sblf_tools.paper.preparation import prepare
from sblf_tools.sim.simulate import CasadiBackend

HERE = Path(__file__).resolve().parent
RESULTS_MD = HERE / "RESULTS.md"
N_STEPS = 1000
DT = 1e-3
T_ACC = 0.85  # s, accuracy check time (before the psi barrier crossing at 0.875 s)
TARGETS = {"casadi_vm": 10.0, "numpy": 6.0}  # required speed-up of C over these
HAND_TARGETS = {"c": 1.1, "c_fast": 1.25}  # issue 11 item 4: c / hand_c and c_fast / hand_c_fast at most these
COLD_TARGET_S, CACHED_TARGET_S, RSS_TARGET_MB = 10.0, 0.3, 500.0  # issue 11 item 4: cold <= 10 s, cached <= 0.3 s
HORIZON_SCENARIO, HORIZON_S = "paper-high-gain", 100.0  # the fast-mode trajectory comparison: a run that completes
N_STEP_SAMPLES = 300  # states of the paper run at which one exact and one fast step are compared


# =================================================================================================
# measurements
# =================================================================================================


def cached_start_fresh_process(cache_root: Path) -> dict:
    """Wall time of a fresh process's cached start: imports, prepare, CBackend (generate, hash, load)."""
    code = (
        "import time; t0 = time.perf_counter()\n"
        "from sblf_tools import prepare\nfrom sblf_tools.codegen import CBackend\n"
        "t1 = time.perf_counter(); be = CBackend(prepare(None, 'sblf-nn', 'printed').loop)\n"
        "t2 = time.perf_counter(); import json; print(json.dumps({'imports_s': t1 - t0, 'start_s': t2 - t1, "
        "'built': be.library.built}))\n"
    )
    env = {**os.environ, "SBLF_CACHE_DIR": str(cache_root)}
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    wall = time.perf_counter() - t0
    res = json.loads(out.stdout)
    res["process_wall_s"] = wall
    return res


def perf_profile(program: Path, x0_file: Path, repeats: int = 5) -> list[tuple[float, str]] | None:
    """Where the C loop spends its time: ``perf record`` (task-clock, 20 kHz) of sblf_sim, 5 x 1000 steps."""
    if shutil.which("perf") is None:
        return None
    run = (f"{program} --x0 {x0_file} -n {N_STEPS} --dt {DT!r} --every {N_STEPS} --no-barrier-stop --quiet "
           f"--out {os.devnull}")
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "perf.data"
        rec = subprocess.run(["perf", "record", "-q", "-F", "20000", "-e", "task-clock", "-o", str(data), "--", "sh",
                              "-c", "; ".join([run] * repeats)], capture_output=True, text=True)
        if rec.returncode != 0:
            return None
        rep = subprocess.run(["perf", "report", "-i", str(data), "--stdio", "--sort", "symbol"],
                             capture_output=True, text=True)
    rows = []
    for line in rep.stdout.splitlines():
        line = line.strip()
        if not line or line.startswith("#") or "%" not in line or "[" not in line:
            continue
        pct, _, rest = line.partition("%")
        try:
            rows.append((float(pct), rest.split("]", 1)[1].split()[0]))
        except (ValueError, IndexError):
            continue
    return rows[:8]


def fast_step_deviation(exact, fast, x0: np.ndarray, n_states: int = N_STEP_SAMPLES) -> dict:
    """One RK4 step of the fast mode against one of the exact mode from the same state, at ``n_states`` states of
    the exact run (every second step of the first 0.6 s, before the printed law's barrier at 0.875 s).

    ``rel_state``: max over the states of ||x_fast - x_exact||_inf / ||x_exact||_inf after the step;
    ``rel_increment``: the same difference relative to the step's increment ||x_exact - x||_inf.
    """
    every = 2
    run = exact.advance(0, x0, every * n_states, DT, every, False, 1e8)
    rel_state = rel_inc = 0.0
    for k, x in zip(run.k_store[:n_states], run.x_store[:n_states]):
        xe = exact.advance(int(k), x, 1, DT, 1, False, 1e8).x_last
        xf = fast.advance(int(k), x, 1, DT, 1, False, 1e8).x_last
        diff = float(np.abs(xf - xe).max())
        rel_state = max(rel_state, diff / float(np.abs(xe).max()))
        rel_inc = max(rel_inc, diff / float(np.abs(xe - x).max()))
    return {"states": int(min(n_states, len(run.k_store))), "dt": DT, "rel_state": rel_state, "rel_increment": rel_inc}


def fast_horizon_deviation(cache: BuildCache) -> dict:
    """The fast mode against the exact mode over the paper horizon: HORIZON_S of HORIZON_SCENARIO (sblf-nn printed
    law with the high gains, which keeps its constraints), the same RK4 at dt = 1e-3, rows every 0.1 s."""
    prep = prepare(scenario_overlay(HORIZON_SCENARIO), "sblf-nn", "printed")
    sc = prep.scenario
    n = int(round(HORIZON_S / sc.dt))
    every = int(round(0.1 / sc.dt))
    runs = {}
    for name, opts in (("exact", None), ("fast", codegen.BuildOptions(fast=True))):
        be = codegen.CBackend(prep.loop, sc.method, cache=cache, options=opts, note=None)
        runs[name] = be.advance(0, prep.x0(), n, sc.dt, every, False, 1e8)
    e, f = runs["exact"], runs["fast"]
    if not (np.array_equal(e.k_store, f.k_store) and e.flag == f.flag == 0):
        raise AssertionError(f"fast and exact runs of {HORIZON_SCENARIO} differ in length or stop ({e.flag}, {f.flag})")
    d = np.abs(f.x_store - e.x_store)
    scale = float(np.abs(e.x_store).max())
    return {
        "scenario": HORIZON_SCENARIO, "t_final": HORIZON_S, "dt": sc.dt, "rows": int(len(e.k_store)),
        "max_abs_state": float(d.max()),
        "max_rel_state": float(d.max() / scale),  # norm-wise, relative to the largest state entry of the run
        "max_abs_eta": [float(v) for v in d[:, :3].max(axis=0)],  # x [m], y [m], psi [rad]
        "max_abs_v": [float(v) for v in d[:, 3:6].max(axis=0)],
        "max_ratio_exact": [float(v) for v in e.max_ratio], "max_ratio_fast": [float(v) for v in f.max_ratio],
        "final_rel_state": float(np.abs(f.x_last - e.x_last).max() / np.abs(e.x_last).max()),
    }


def say(text: str) -> None:
    """A progress line (stderr, so that the summary on stdout stays clean)."""
    print(f"bench_simulate: {text}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds (>= 5; default 7)")
    ap.add_argument("--no-profile", action="store_true", help="skip the perf profile of the C loop")
    ap.add_argument("--json", metavar="FILE", help="write the results as JSON to FILE")
    ap.add_argument("--markdown", metavar="FILE", help="write the Markdown section to FILE")
    ap.add_argument("--write-results", action="store_true",
                    help="replace the simulation section of the committed benchmarks/RESULTS.md")
    args = ap.parse_args(argv)
    if args.rounds < 5:
        ap.error(f"--rounds = {args.rounds} is out of range; valid: >= 5")
    if not codegen.compiler_available():
        print("bench_simulate: no C compiler found (set CC); the C rows need one", file=sys.stderr)
        return 2

    machine = machine_info()
    t0 = time.perf_counter()
    prep = prepare(None, "sblf-nn", "printed")
    loop, x0 = prep.loop, prep.x0()
    say(f"closed loop prepared ({x0.size} states) in {time.perf_counter() - t0:.1f} s; "
        f"{args.rounds} rounds of {N_STEPS} steps x 7 methods follow the builds")
    tmp_cache = Path(tempfile.mkdtemp(prefix="sblf-bench-cache-"))
    try:
        # compile: cold (empty cache: generate + compile + load) and cached (same process, fresh graph)
        say("cold build (generate + compile + load, empty cache) ...")
        t0 = time.perf_counter()
        c_backend = codegen.CBackend(loop, "rk4", cache=BuildCache(tmp_cache))
        cold = time.perf_counter() - t0
        assert c_backend.library.built
        say(f"cold build: {cold:.1f} s")
        t0 = time.perf_counter()
        again = codegen.CBackend(prepare(None, "sblf-nn", "printed").loop, "rk4", cache=BuildCache(tmp_cache))
        cached = time.perf_counter() - t0
        assert not again.library.built
        say(f"cached start, same process: {cached:.2f} s")
        fresh = cached_start_fresh_process(tmp_cache)
        say(f"cached start, fresh process: {fresh['imports_s'] + fresh['start_s']:.2f} s "
            f"(imports {fresh['imports_s']:.2f} s; process wall {fresh['process_wall_s']:.2f} s)")
        manifest = c_backend.library.manifest
        say("cold build of the fast mode ...")
        t0 = time.perf_counter()
        c_fast = codegen.CBackend(loop, "rk4", cache=BuildCache(tmp_cache), options=codegen.BuildOptions(fast=True))
        cold_fast = time.perf_counter() - t0
        say(f"cold build, fast mode: {cold_fast:.1f} s")
        data_file = tmp_cache / "hand_loop_data.txt"
        write_hand_data(data_file, prep.scenario, loop.design.rbf.centres, x0)
        hand = HandLoop(tmp_cache, PLAIN_FLAGS, data_file, "plain")
        hand_fast = HandLoop(tmp_cache, FAST_FLAGS, data_file, "fast")
        profile = None
        if not args.no_profile:
            x0_file = tmp_cache / "x0.txt"
            x0_file.write_text("\n".join(repr(float(v)) for v in x0))
            profile = perf_profile(c_backend.library.program, x0_file)
            say("perf profile of the C loop: " + (f"{len(profile)} symbols" if profile else "perf not available"))

        vm_backend = CasadiBackend(loop, "rk4")
        nl = NumpyClosedLoop(prep.scenario, loop.design.rbf.centres)
        rhs_check = check_numpy_rhs(nl, loop, x0, np.random.default_rng(0))
        if rhs_check > 1e-12:
            raise AssertionError(f"numpy RHS differs from the CasADi RHS: relative {rhs_check:.3g} > 1e-12")
        say(f"numpy RHS vs CasADi RHS at 20 states: {rhs_check:.2g} relative")

        def run_c():
            return c_backend.advance(0, x0, N_STEPS, DT, 10, False, 1e8).x_last

        def run_c_fast():
            return c_fast.advance(0, x0, N_STEPS, DT, 10, False, 1e8).x_last

        def run_hand():
            return hand.rk4(x0, N_STEPS, DT)

        def run_hand_fast():
            return hand_fast.rk4(x0, N_STEPS, DT)

        def run_vm():
            return vm_backend.advance(0, x0, N_STEPS, DT, 10, False, 1e8).x_last

        def run_np():
            return nl.rk4(x0, N_STEPS, DT)

        scipy_info = {}

        def run_scipy():
            sol = solve_ivp(nl.rhs, (0.0, N_STEPS * DT), x0, method="RK45", rtol=1e-8, atol=1e-10)
            scipy_info.update(nfev=int(sol.nfev), steps=int(len(sol.t) - 1), status=int(sol.status))
            return sol.y[:, -1]

        methods = {"c": run_c, "c_fast": run_c_fast, "hand_c": run_hand, "hand_c_fast": run_hand_fast,
                   "casadi_vm": run_vm, "numpy": run_np, "scipy_rk45": run_scipy}
        times = {m: [] for m in methods}
        finals = {}
        for r in range(args.rounds):
            for name, fn in methods.items():
                t0 = time.perf_counter()
                finals[name] = fn()
                times[name].append(time.perf_counter() - t0)
            say(f"round {r + 1}/{args.rounds}: " + ", ".join(f"{m} {v[-1] / N_STEPS * 1e6:.1f}"
                                                             for m, v in times.items()) + " us/step")
        us = {m: statistics.median(v) / N_STEPS * 1e6 for m, v in times.items()}
        spread = {m: [min(v) / N_STEPS * 1e6, max(v) / N_STEPS * 1e6] for m, v in times.items()}

        # accuracy at T_ACC against the C RK4 at dt = 1e-4 (Richardson error estimate from 2e-4)
        def c_at(dt):
            n = int(round(T_ACC / dt))
            return c_backend.advance(0, x0, n, dt, n, False, 1e8).x_last

        ref, ref2 = c_at(1e-4), c_at(2e-4)
        n_acc = int(round(T_ACC / DT))
        at = {
            "c": c_at(DT),
            "c_fast": c_fast.advance(0, x0, n_acc, DT, n_acc, False, 1e8).x_last,
            "hand_c": hand.rk4(x0, n_acc, DT),
            "hand_c_fast": hand_fast.rk4(x0, n_acc, DT),
            "casadi_vm": vm_backend.advance(0, x0, n_acc, DT, n_acc, False, 1e8).x_last,
            "numpy": nl.rk4(x0, n_acc, DT),
            "scipy_rk45": solve_ivp(nl.rhs, (0.0, T_ACC), x0, method="RK45", rtol=1e-8, atol=1e-10,
                                    t_eval=[T_ACC]).y[:, -1],
        }
        accuracy = {m: float(np.abs(v - ref).max()) for m, v in at.items()}
        accuracy["reference_error_estimate"] = float(np.abs(ref2 - ref).max() / 15.0)
        say(f"accuracy at t = {T_ACC:g} s against C RK4 dt = 1e-4: "
            + ", ".join(f"{m} {accuracy[m]:.2g}" for m in at))
        def rel(a, b):
            return float(np.abs(a - b).max() / np.abs(b).max())

        agreement = {
            "c_vs_casadi_vm_1000_steps": float(np.abs(finals["c"] - finals["casadi_vm"]).max()),
            "hand_c_vs_c_1000_steps_rel": rel(finals["hand_c"], finals["c"]),
            "hand_c_fast_vs_c_1000_steps_rel": rel(finals["hand_c_fast"], finals["c"]),
            "c_fast_vs_c_1000_steps_rel": rel(finals["c_fast"], finals["c"]),
            "numpy_vs_c_at_0.85s": float(np.abs(at["numpy"] - at["c"]).max()),
            "numpy_rhs_vs_casadi_rel": rhs_check,
        }
        if agreement["hand_c_vs_c_1000_steps_rel"] > 1e-9 or agreement["hand_c_fast_vs_c_1000_steps_rel"] > 1e-9:
            raise AssertionError(f"the hand-written loop does not compute the package's trajectory: {agreement}")
        say("fast mode vs exact mode: one step from the same state, then the paper horizon ...")
        fast_dev = {"per_step": fast_step_deviation(c_backend, c_fast, x0),
                    "horizon": fast_horizon_deviation(BuildCache(tmp_cache))}
        say(f"fast vs exact: per step {fast_dev['per_step']['rel_state']:.2g} (relative to the state), "
            f"{fast_dev['per_step']['rel_increment']:.2g} (to the increment); over {HORIZON_S:g} s of "
            f"{HORIZON_SCENARIO}: {fast_dev['horizon']['max_rel_state']:.2g}")
    finally:
        shutil.rmtree(tmp_cache, ignore_errors=True)

    say("batched rollouts (16 runs x 800 steps, 1 and all threads) ...")
    from bench_batch import EFFICIENCY_TARGET
    from bench_batch import measure as measure_batch

    batch = measure_batch(max(9, args.rounds), 16, 800, os.cpu_count() or 2)
    say(f"batch: {batch['batch']['runs_per_s']:.1f} runs/s at {batch['batch']['threads']} threads, efficiency "
        f"{batch['batch']['efficiency']:.2f}x")
    rss_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    rss_children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    ratios = {m: us[m] / us["c"] for m in ("casadi_vm", "numpy", "scipy_rk45")}
    hand_ratios = {"c/hand_c": us["c"] / us["hand_c"], "c_fast/hand_c_fast": us["c_fast"] / us["hand_c_fast"]}
    result = {
        "scenario": "paper sblf-nn (printed), 1542 states, 1000 RK4 steps at dt = 1e-3, barrier recorded not stopped",
        "us_per_step": us,
        "batch": batch["batch"],
        "batch_detail": {k: batch[k] for k in ("n_states", "runs", "steps", "rounds", "threads")},
        "ratio_to_hand": hand_ratios,
        "hand_loop": {"source": "benchmarks/hand_loop.c", "plain_flags": list(PLAIN_FLAGS),
                      "fast_flags": list(FAST_FLAGS)},
        "fast_mode": {"cflags": c_fast.library.manifest["compiler"]["cflags"], "deviation": fast_dev,
                      "cold_s": cold_fast},
        "us_per_step_min_max": spread,
        "speedup_of_c": ratios,
        "targets": {"c_vs_casadi_vm": TARGETS["casadi_vm"], "c_vs_numpy": TARGETS["numpy"],
                    "c_vs_hand_c": HAND_TARGETS["c"], "c_fast_vs_hand_c_fast": HAND_TARGETS["c_fast"],
                    "cold_s": COLD_TARGET_S, "batch_efficiency": EFFICIENCY_TARGET,
                    "cached_s": CACHED_TARGET_S, "peak_rss_mb": RSS_TARGET_MB},
        "compile_s": {"cold": cold, "cached": cached, "cached_fresh_process": fresh},
        "compile_detail": {"generate_s": manifest["timings"]["generate_s"], "cc_s": manifest["timings"]["compile_s"],
                           "source_bytes": manifest["sizes"]["source_bytes"],
                           "source_lines": manifest["sizes"]["source_lines"],
                           "monitor_instructions": manifest["functions"]["sblf_closed_loop_monitor"]["n_instructions"],
                           "nn_kernel": manifest["model"].get("nn_kernel", False),
                           "pre_post_instructions": [manifest["functions"][f]["n_instructions"]
                                                     for f in ("sblf_nn_pre", "sblf_nn_post")
                                                     if f in manifest["functions"]],
                           "cflags": manifest["compiler"]["cflags"]},
        "peak_rss_mb": rss_self,
        "peak_rss_children_mb": rss_children,
        "accuracy_at_0.85s_max_abs": accuracy,
        "agreement": agreement,
        "scipy_rk45": scipy_info,
        "rounds": args.rounds,
        "profile_c": profile,
        "machine": machine,
    }
    print(summary(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    if args.markdown:
        Path(args.markdown).write_text(markdown(result))
        print(f"wrote {args.markdown}")
    if args.write_results:
        write_results(markdown(result))
        print(f"wrote {RESULTS_MD} (simulation section)")
    return 0


def summary(r: dict) -> str:
    """The measured numbers at a glance (the Markdown section and the JSON hold the rest)."""
    us, sp, acc = r["us_per_step"], r["us_per_step_min_max"], r["accuracy_at_0.85s_max_abs"]
    lines = [f"{'method':<12s} {'us/step':>9s} {'min - max':>17s} {'/ c':>7s} {'error at 0.85 s':>16s}"]
    for m in us:
        lines.append(f"{m:<12s} {us[m]:9.1f} {sp[m][0]:8.1f} - {sp[m][1]:6.1f} {us[m] / us['c']:6.2f}x {acc[m]:16.2g}")
    hr, dev = r["ratio_to_hand"], r["fast_mode"]["deviation"]
    lines.append(f"c / hand_c = {hr['c/hand_c']:.2f} (<= {r['targets']['c_vs_hand_c']:g}), c_fast / hand_c_fast = "
                 f"{hr['c_fast/hand_c_fast']:.2f} (<= {r['targets']['c_fast_vs_hand_c_fast']:g}); fast vs exact: "
                 f"{dev['per_step']['rel_state']:.2g} per step, {dev['horizon']['max_rel_state']:.2g} over "
                 f"{dev['horizon']['t_final']:g} s of {dev['horizon']['scenario']}")
    cs, t = r["compile_s"], r["targets"]
    fresh = cs["cached_fresh_process"]
    lines.append(f"build: cold {cs['cold']:.1f} s (<= {t['cold_s']:g}), cached {cs['cached']:.2f} s "
                 f"(<= {t['cached_s']:g}), fresh process {fresh['imports_s'] + fresh['start_s']:.2f} s; peak RSS "
                 f"{r['peak_rss_mb']:.0f} MB (<= {t['peak_rss_mb']:g}); median of {r['rounds']} rounds")
    missed = [name for name, _, _, ok in target_rows(r) if not ok]
    lines.append("targets: all met" if not missed else f"targets missed: {', '.join(missed)}")
    return "\n".join(lines)


def write_results(section: str, path: Path = RESULTS_MD) -> None:
    """Replace the simulation section (from the top to the first ``## `` heading) of RESULTS.md, keeping the
    sections of the other benchmarks below it."""
    old = path.read_text() if path.exists() else ""
    cut = old.find("\n## ")
    rest = old[cut:] if cut >= 0 else ""
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(section.rstrip("\n") + "\n" + rest)
    os.replace(tmp, path)


def markdown(r: dict) -> str:
    us, sp, acc = r["us_per_step"], r["us_per_step_min_max"], r["accuracy_at_0.85s_max_abs"]
    label = {
        "c": "(a) compiled C loop (`CBackend`, `sblf_rollout`), exact mode",
        "c_fast": "(a') the same, fast mode (`BuildOptions(fast=True)`, `--fast`)",
        "hand_c": "(h) hand-written C99 loop (`hand_loop.c`), -O2",
        "hand_c_fast": "(h') the same, fast mode's flags + vector exp",
        "casadi_vm": "(b) Python loop over the CasADi VM step (`CasadiBackend`)",
        "numpy": "(c) numpy RK4, vectorised over nodes",
        "scipy_rk45": "(d) scipy `solve_ivp` RK45 on (c)'s RHS, rtol 1e-8",
    }
    lines = [
        "# Simulation benchmark",
        "",
        f"Generated by `python benchmarks/bench_simulate.py --write-results` (median of {r['rounds']} interleaved "
        f"rounds). Scenario: {r['scenario']}.",
        "",
        "| method | us/step (median) | min - max | time / c | max abs state error at t = 0.85 s |",
        "|---|---:|---:|---:|---:|",
    ]
    for m in ("c", "c_fast", "hand_c", "hand_c_fast", "casadi_vm", "numpy", "scipy_rk45"):
        lines.append(f"| {label[m]} | {us[m]:.1f} | {sp[m][0]:.1f} - {sp[m][1]:.1f} | {us[m] / us['c']:.2f} "
                     f"| {acc[m]:.2g} |")
    hr, fm = r["ratio_to_hand"], r["fast_mode"]
    dev, hz = fm["deviation"]["per_step"], fm["deviation"]["horizon"]
    ag0 = r["agreement"]
    lines += [
        "",
        f"Against the hand-written loop: c / hand_c = **{hr['c/hand_c']:.2f}** (target <= "
        f"{r['targets']['c_vs_hand_c']:g}), c_fast / hand_c_fast = **{hr['c_fast/hand_c_fast']:.2f}** (target <= "
        f"{r['targets']['c_fast_vs_hand_c_fast']:g}). The hand loop (`benchmarks/hand_loop.c`, from the equations "
        f"of `_numpy_loop.py`, numbers from a data file written by this script) agrees with the exact C loop after "
        f"1000 steps to {ag0['hand_c_vs_c_1000_steps_rel']:.1g} relative ({ag0['hand_c_fast_vs_c_1000_steps_rel']:.1g} "
        f"for its fast build); plain flags `{' '.join(r['hand_loop']['plain_flags'])}`, fast flags "
        f"`{' '.join(r['hand_loop']['fast_flags'])}`.",
        "",
        f"Fast mode (opt-in, never the default; flags `{' '.join(fm['cflags'])}`, cold build {fm['cold_s']:.1f} s): "
        f"one step from the same state differs from the exact mode by at most {dev['rel_state']:.2g} relative to "
        f"the state ({dev['rel_increment']:.2g} relative to the step's increment; {dev['states']} states of the "
        f"paper run, dt = {dev['dt']:g}); over {hz['t_final']:g} s of `{hz['scenario']}` ({hz['rows']} rows) the "
        f"trajectories differ by at most {hz['max_rel_state']:.2g} relative (max |eta| difference "
        f"{', '.join(f'{v:.2g}' for v in hz['max_abs_eta'])} m, m, rad; final state {hz['final_rel_state']:.2g} "
        f"relative; max |z1|/Nb exact {', '.join(f'{v:.6f}' for v in hz['max_ratio_exact'])}, fast "
        f"{', '.join(f'{v:.6f}' for v in hz['max_ratio_fast'])}).",
    ]
    cs, cd = r["compile_s"], r["compile_detail"]
    sc = r["scipy_rk45"]
    ag = r["agreement"]
    lines += [
        "",
        f"scipy RK45: {sc.get('steps')} adaptive steps, {sc.get('nfev')} RHS evaluations over the 1 s "
        f"(us/step = wall / 1000). Accuracy reference: C RK4 at dt = 1e-4 "
        f"(its own error ~{acc['reference_error_estimate']:.1g}). "
        f"C vs CasADi VM after 1000 steps: max |diff| = {ag['c_vs_casadi_vm_1000_steps']:.3g}; "
        f"numpy RHS vs CasADi RHS: {ag['numpy_rhs_vs_casadi_rel']:.2g} relative.",
        "",
        "| build | seconds | target |",
        "|---|---:|---:|",
        f"| cold: generate + compile + load (empty cache) | {cs['cold']:.1f} | <= {r['targets']['cold_s']:g} |",
        f"| cached start, same process (generate, hash, lookup, load) | {cs['cached']:.2f} "
        f"| <= {r['targets']['cached_s']:g} |",
        f"| cached start, fresh process (imports {cs['cached_fresh_process']['imports_s']:.2f} s + prepare + load) "
        f"| {cs['cached_fresh_process']['imports_s'] + cs['cached_fresh_process']['start_s']:.2f} | |",
        "",
        f"Generated C: {cd['source_bytes'] / 1024:.0f} KiB, {cd['source_lines']} lines; the closed loop split at "
        f"the network (`sblf_nn_pre` / node loops / `sblf_nn_post`, SX with CSE: "
        f"{' + '.join(str(n) for n in cd['pre_post_instructions'])} instructions; the MX monitor over them "
        f"{cd['monitor_instructions']}); code generation "
        f"{cd['generate_s']:.2f} s, compiler {cd['cc_s']:.1f} s (library and sblf_sim side by side), flags "
        f"`{' '.join(cd['cflags'])}`.",
        f"Peak RSS: {r['peak_rss_mb']:.0f} MB (this process), {r['peak_rss_children_mb']:.0f} MB (largest child, "
        f"the compiler); target <= {r['targets']['peak_rss_mb']:g} MB.",
        "",
    ]
    if r.get("profile_c"):
        lines += ["C loop profile (`perf record -e task-clock` of `sblf_sim`, 5 x 1000 steps; "
                  "`sblf_nn_monitor` is the rollout's NN kernel, `sblf_codegen_f*` the SX Functions around it):", ""]
        lines += [f"- {pct:.1f} % {sym}" for pct, sym in r["profile_c"]]
        lines.append("")
    lines += closing_note(r)
    m = r["machine"]
    lines += [
        f"Machine: {m['cpu']}, {m['cores']} cores, {m['platform']}; Python {m['python']}, numpy {m['numpy']}, "
        f"scipy {m['scipy']}, CasADi {m['casadi']}, {m['compiler']}; "
        f"load average at start {m['load_average_at_start']}.",
        "",
    ]
    return "\n".join(lines)


def target_rows(r: dict) -> list[tuple[str, str, str, bool]]:
    """(target, required, measured, met) of each target."""
    t, us, cs, hr = r["targets"], r["speedup_of_c"], r["compile_s"], r["ratio_to_hand"]
    return [
        ("exact C loop vs hand-written C (-O2)", f"<= {t['c_vs_hand_c']:g}x", f"{hr['c/hand_c']:.2f}x",
         hr["c/hand_c"] <= t["c_vs_hand_c"]),
        ("fast C loop vs hand-written C (fast build)", f"<= {t['c_fast_vs_hand_c_fast']:g}x",
         f"{hr['c_fast/hand_c_fast']:.2f}x", hr["c_fast/hand_c_fast"] <= t["c_fast_vs_hand_c_fast"]),
        ("C vs CasADi VM loop", f">= {t['c_vs_casadi_vm']:g}x", f"{us['casadi_vm']:.1f}x",
         us["casadi_vm"] >= t["c_vs_casadi_vm"]),
        ("C vs numpy", f">= {t['c_vs_numpy']:g}x", f"{us['numpy']:.1f}x", us["numpy"] >= t["c_vs_numpy"]),
        ("cold codegen + compile", f"<= {t['cold_s']:g} s", f"{cs['cold']:.1f} s", cs["cold"] <= t["cold_s"]),
        ("cached start", f"<= {t['cached_s']:g} s", f"{cs['cached']:.2f} s", cs["cached"] <= t["cached_s"]),
        ("peak RSS", f"<= {t['peak_rss_mb']:g} MB", f"{r['peak_rss_mb']:.0f} MB", r["peak_rss_mb"] <= t["peak_rss_mb"]),
        (f"batched rollouts: parallel efficiency at {r['batch']['threads']} threads", f">= {t['batch_efficiency']:g}x",
         f"{r['batch']['efficiency']:.2f}x ({r['batch']['runs_per_s']:.1f} runs/s)",
         r["batch"]["efficiency"] >= t["batch_efficiency"]),
    ]


def closing_note(r: dict) -> list[str]:
    """Targets met or missed, and what limits the C loop, from the measured profile."""
    rows = target_rows(r)
    lines = ["| target | required | measured | |", "|---|---:|---:|---|"]
    lines += [f"| {a} | {b} | {c} | {'met' if ok else '**missed**'} |" for a, b, c, ok in rows]
    lines.append("")
    k = np.arange(1, N_STEPS + 1)
    extra = float(np.mean((k - 1) * DT + DT != k * DT))
    text = (
        f"What limits the C loop: per RK4 step it evaluates the closed-loop graph {4 + extra:.2f} times (the "
        f"monitor's x_dot at t + dt is re-used as the next k1 whenever t + dt == k dt in floating point, "
        f"{100 * (1 - extra):.0f} % of the steps at dt = 1e-3; otherwise re-evaluated so that results stay bitwise "
        f"equal to the CasADi backend)."
    )
    prof = r.get("profile_c")
    if prof:
        def share(pred):
            return sum(p for p, sym in prof if pred(sym))

        kern = share(lambda s: s.startswith("sblf_nn_monitor"))
        exp = share(lambda s: "exp" in s or s == "@plt")
        roll = share(lambda s: s == "sblf_rollout")
        trig = share(lambda s: "sincos" in s or s.startswith("sblf_codegen_f"))
        evals = 4 + extra
        per_eval = kern / 100 * r["us_per_step"]["c"] / evals
        per_exp = exp / 100 * r["us_per_step"]["c"] / (512 * evals) * 1e3
        text += (
            f" Measured shares: the NN kernel's node loops (eqs. (5), (20)'s W^T S, (21); `sblf_nn_monitor`) "
            f"{kern:.0f} % ({per_eval:.1f} us per evaluation), glibc's scalar exp {exp:.0f} % (512 nodes per "
            f"evaluation, ~{512 * evals:.0f} calls per step, {per_exp:.1f} ns each), the rollout (the RK4 "
            f"combination as fused loops, the stop checks) {roll:.0f} %, the two small SX Functions around the "
            f"kernel and their sin/cos {trig:.0f} %. The VM exposes no cycle counters (perf stat: cycles not "
            f"supported), so shares are from task-clock sampling. The exact mode cannot vectorise the exp (glibc's "
            f"vector exp rounds differently) nor the three sums W_j^T S (their order is the SX graph's); the fast "
            f"mode does both, which is most of its gain."
        )
    missed = [a for a, _, _, ok in rows if not ok]
    if missed:
        text += f" Missed on this run: {', '.join(missed)}; the numbers above are what this machine measured."
    return lines + [text, ""]


if __name__ == "__main__":
    raise SystemExit(main())
