"""Benchmark: 1000 RK4 steps of the paper's sblf-nn closed loop (1542 states) at dt = 1e-3, four ways.

(a) ``c``          the compiled C loop: ``CBackend.advance`` (``sblf_rollout`` in the generated library)
(b) ``casadi_vm``  a Python loop over the CasADi VM step: ``CasadiBackend.advance``
(c) ``numpy``      an independent numpy RK4 of the same closed loop, vectorised over the RBF nodes
                   (:class:`NumpyClosedLoop`, written from the paper's equations, not from sblf_tools)
(d) ``scipy_rk45`` scipy ``solve_ivp`` RK45 on the numpy right-hand side, rtol 1e-8 (atol 1e-10), over
                   the same 1 s; us_per_step = wall / 1000 (per millisecond simulated)

Each round runs (a)-(d) once, in that order; the medians of ``--rounds`` (>= 5) interleaved rounds
are reported, so drifts of the machine hit all four alike. The barrier is recorded, not stopped at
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
from _machine import machine_info  # noqa: E402 (benchmarks/ is the script directory)
from _numpy_loop import NumpyClosedLoop, check_numpy_rhs  # noqa: E402
from scipy.integrate import solve_ivp

from sblf_tools import codegen
from sblf_tools.cache import BuildCache
from sblf_tools.run import prepare
from sblf_tools.simulate import CasadiBackend

HERE = Path(__file__).resolve().parent
RESULTS_MD = HERE / "RESULTS.md"
N_STEPS = 1000
DT = 1e-3
T_ACC = 0.85  # s, accuracy check time (before the psi barrier crossing at 0.875 s)
TARGETS = {"casadi_vm": 10.0, "numpy": 6.0}  # required speed-up of C over these
COLD_TARGET_S, CACHED_TARGET_S, RSS_TARGET_MB = 30.0, 1.0, 500.0


# =================================================================================================
# measurements
# =================================================================================================


def cached_start_fresh_process(cache_root: Path) -> dict:
    """Wall time of a fresh process's cached start: imports, prepare, CBackend (generate, hash, load)."""
    code = (
        "import time; t0 = time.perf_counter()\n"
        "from sblf_tools.run import prepare\nfrom sblf_tools.codegen import CBackend\n"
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
        f"{args.rounds} rounds of {N_STEPS} steps x 4 methods follow the builds")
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

        def run_vm():
            return vm_backend.advance(0, x0, N_STEPS, DT, 10, False, 1e8).x_last

        def run_np():
            return nl.rk4(x0, N_STEPS, DT)

        scipy_info = {}

        def run_scipy():
            sol = solve_ivp(nl.rhs, (0.0, N_STEPS * DT), x0, method="RK45", rtol=1e-8, atol=1e-10)
            scipy_info.update(nfev=int(sol.nfev), steps=int(len(sol.t) - 1), status=int(sol.status))
            return sol.y[:, -1]

        methods = {"c": run_c, "casadi_vm": run_vm, "numpy": run_np, "scipy_rk45": run_scipy}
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
            "casadi_vm": vm_backend.advance(0, x0, n_acc, DT, n_acc, False, 1e8).x_last,
            "numpy": nl.rk4(x0, n_acc, DT),
            "scipy_rk45": solve_ivp(nl.rhs, (0.0, T_ACC), x0, method="RK45", rtol=1e-8, atol=1e-10,
                                    t_eval=[T_ACC]).y[:, -1],
        }
        accuracy = {m: float(np.abs(v - ref).max()) for m, v in at.items()}
        accuracy["reference_error_estimate"] = float(np.abs(ref2 - ref).max() / 15.0)
        say(f"accuracy at t = {T_ACC:g} s against C RK4 dt = 1e-4: "
            + ", ".join(f"{m} {accuracy[m]:.2g}" for m in at))
        agreement = {
            "c_vs_casadi_vm_1000_steps": float(np.abs(finals["c"] - finals["casadi_vm"]).max()),
            "numpy_vs_c_at_0.85s": float(np.abs(at["numpy"] - at["c"]).max()),
            "numpy_rhs_vs_casadi_rel": rhs_check,
        }
    finally:
        shutil.rmtree(tmp_cache, ignore_errors=True)

    rss_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    rss_children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    ratios = {m: us[m] / us["c"] for m in ("casadi_vm", "numpy", "scipy_rk45")}
    result = {
        "scenario": "paper sblf-nn (printed), 1542 states, 1000 RK4 steps at dt = 1e-3, barrier recorded not stopped",
        "us_per_step": us,
        "us_per_step_min_max": spread,
        "speedup_of_c": ratios,
        "targets": {"c_vs_casadi_vm": TARGETS["casadi_vm"], "c_vs_numpy": TARGETS["numpy"], "cold_s": COLD_TARGET_S,
                    "cached_s": CACHED_TARGET_S, "peak_rss_mb": RSS_TARGET_MB},
        "compile_s": {"cold": cold, "cached": cached, "cached_fresh_process": fresh},
        "compile_detail": {"generate_s": manifest["timings"]["generate_s"], "cc_s": manifest["timings"]["compile_s"],
                           "source_bytes": manifest["sizes"]["source_bytes"],
                           "source_lines": manifest["sizes"]["source_lines"],
                           "monitor_instructions": manifest["functions"]["sblf_closed_loop_monitor"]["n_instructions"],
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
    us, sp, acc, fast = r["us_per_step"], r["us_per_step_min_max"], r["accuracy_at_0.85s_max_abs"], r["speedup_of_c"]
    lines = [f"{'method':<11s} {'us/step':>9s} {'min - max':>17s} {'C faster':>9s} {'error at 0.85 s':>16s}"]
    for m in us:
        ratio = "1x" if m == "c" else f"{fast[m]:.1f}x"
        lines.append(f"{m:<11s} {us[m]:9.1f} {sp[m][0]:8.1f} - {sp[m][1]:6.1f} {ratio:>9s} {acc[m]:16.2g}")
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
        "c": "(a) compiled C loop (`CBackend`, `sblf_rollout`)",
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
        "| method | us/step (median) | min - max | C is faster by | max abs state error at t = 0.85 s |",
        "|---|---:|---:|---:|---:|",
    ]
    for m in ("c", "casadi_vm", "numpy", "scipy_rk45"):
        ratio = "1" if m == "c" else f"{r['speedup_of_c'][m]:.1f}x"
        lines.append(f"| {label[m]} | {us[m]:.1f} | {sp[m][0]:.1f} - {sp[m][1]:.1f} | {ratio} | {acc[m]:.2g} |")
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
        f"Generated C: {cd['source_bytes'] / 1024:.0f} KiB, {cd['source_lines']} lines; the one SX Function "
        f"(`sblf_closed_loop_monitor`, CSE) has {cd['monitor_instructions']} instructions; code generation "
        f"{cd['generate_s']:.2f} s, compiler {cd['cc_s']:.1f} s (library and sblf_sim side by side), flags "
        f"`{' '.join(cd['cflags'])}`.",
        f"Peak RSS: {r['peak_rss_mb']:.0f} MB (this process), {r['peak_rss_children_mb']:.0f} MB (largest child, "
        f"the compiler); target <= {r['targets']['peak_rss_mb']:g} MB.",
        "",
    ]
    if r.get("profile_c"):
        lines += ["C loop profile (`perf record -e task-clock` of `sblf_sim`, 5 x 1000 steps; "
                  "`sblf_codegen_f0` is the CSE'd SX monitor):", ""]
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
    t, us, cs = r["targets"], r["speedup_of_c"], r["compile_s"]
    return [
        ("C vs CasADi VM loop", f">= {t['c_vs_casadi_vm']:g}x", f"{us['casadi_vm']:.1f}x",
         us["casadi_vm"] >= t["c_vs_casadi_vm"]),
        ("C vs numpy", f">= {t['c_vs_numpy']:g}x", f"{us['numpy']:.1f}x", us["numpy"] >= t["c_vs_numpy"]),
        ("cold codegen + compile", f"<= {t['cold_s']:g} s", f"{cs['cold']:.1f} s", cs["cold"] <= t["cold_s"]),
        ("cached start", f"<= {t['cached_s']:g} s", f"{cs['cached']:.2f} s", cs["cached"] <= t["cached_s"]),
        ("peak RSS", f"<= {t['peak_rss_mb']:g} MB", f"{r['peak_rss_mb']:.0f} MB", r["peak_rss_mb"] <= t["peak_rss_mb"]),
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

        mon = share(lambda s: s.startswith("sblf_codegen_f0"))
        exp = share(lambda s: "exp" in s or s == "@plt")
        step = share(lambda s: "_step_k1" in s)
        roll = share(lambda s: s == "sblf_rollout")
        n_instr = r["compile_detail"]["monitor_instructions"]
        per_eval = mon / 100 * r["us_per_step"]["c"] / (4 + extra)
        per_exp = exp / 100 * r["us_per_step"]["c"] / (512 * (4 + extra)) * 1e3
        text += (
            f" Measured shares: the CSE'd SX graph {mon:.0f} % ({per_eval:.1f} us per evaluation of its {n_instr} "
            f"instructions, {per_eval / n_instr * 1e3:.2f} ns each: scalar straight-line code), glibc exp "
            f"{exp:.0f} % (512 Gaussian nodes per evaluation, ~{512 * (4 + extra):.0f} calls per step, "
            f"{per_exp:.1f} ns each), the MX step's vector loops {step:.0f} %, the rollout's checks {roll:.0f} %. "
            f"The VM exposes no cycle counters (perf stat: cycles not supported), so shares are from task-clock "
            f"sampling. A vector exp (glibc's libmvec) is only used under -ffast-math and rounds differently, so "
            f"further speed would need a formulation that is no longer bitwise equal to the CasADi backend."
        )
    missed = [a for a, _, _, ok in rows if not ok]
    if missed:
        text += f" Missed on this run: {', '.join(missed)}; the numbers above are what this machine measured."
    return lines + [text, ""]


if __name__ == "__main__":
    raise SystemExit(main())
