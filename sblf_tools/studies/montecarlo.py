"""Monte Carlo robustness studies: ``sblf montecarlo --n N --out DIR``.

Each run draws its initial condition, plant coefficients, disturbance and actuator limit from the declared
uncertainty (:mod:`sblf_tools.model.uncertainty`), is simulated on the perturbed plant under the nominal controller
(:mod:`sblf_tools.design.uncertain_loop`), and gets a verdict class (:mod:`sblf_tools.sim.verdict`): a run that does
not end ``kept`` is re-examined by a second method before its class is final, the error-controlled
reference integrator for a continuous controller, the same run with an 8x finer plant step (same samples,
same noise) for a sampled-data one (whose plant between samples is a smooth ODE under a held torque).

Run i depends only on (configuration, uncertainty, seed, i): the results are the same for any number of
workers and any order. Every finished run is saved (``runs/<i>.json``, atomically, with a fingerprint of
everything it was computed from); the same command resumes from them.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import hashlib
import json
import math
import os
import signal
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

import numpy as np

from ..codegen import CBackend, ReplayBackend, rollout_batch, set_build_notes
from ..design.prepared import Prepared
from ..design.uncertain_loop import build_uncertain_loop, q_for_draws
from ..model.uncertainty import Uncertainty, draw_run, noise_samples
from ..model.vessel import AXES
from ..paper.config import resolve
from ..paper.preparation import prepare
from ..plots.montecarlo import draw_columns, montecarlo_figures
from ..run import run
from ..sim.reference_integrator import ReferenceOptions
from ..sim.simulate import CasadiBackend, Sampling
from ..sim.verdict import CLASSES, apply_verdict, classify, combine_with_recheck
from ..util import interrupt
from ..util.atomic import atomic_open, write_json_atomic
from ..util.errors import ConfigError
from ..util.outdir import claim
from ..util.provenance import TIMINGS_FILE, source_hash, versions, write_timings
from .distributed import as_completed_results, check_address, dask_client

__all__ = ["Study", "run_montecarlo", "wilson_interval", "summarise", "REFINE"]

REFINE = 8  # plant-step refinement of the sampled-data re-check
QUANTILES = (0.0, 0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99, 1.0)
WILSON_Z = 1.959963984540054  # the 97.5 % point of N(0, 1): a 95 % interval


def wilson_interval(k: int, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials (E. B. Wilson, JASA 22, 1927)."""
    if n <= 0:
        return 0.0, 1.0
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z / den * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclasses.dataclass(frozen=True)
class Study:
    """What every run of a study is computed from (picklable: workers rebuild the loop from it)."""

    user_config: dict
    law: str
    variant: str
    uncertainty: Uncertainty
    seed: int
    n: int
    backend: str = "c"
    integrator: str = "fixed"
    recheck: bool = True
    reference: dict = dataclasses.field(default_factory=dict)  # ReferenceOptions keyword arguments
    store_every: int = 100

    @functools.cached_property
    def _fingerprint_base(self) -> str:
        """Everything a run is computed from except its index (resolved config, code), built once per study."""
        config, _ = resolve(self.user_config)
        return json.dumps({"config": config, "law": self.law, "variant": self.variant, "seed": self.seed,
                           "uncertainty": self.uncertainty.describe(), "integrator": self.integrator,
                           "recheck": self.recheck, "reference": self.reference, "store_every": self.store_every,
                           "source": source_hash()}, sort_keys=True)

    def fingerprint(self, index: int) -> str:
        return hashlib.sha256(f"{self._fingerprint_base}|{index}".encode()).hexdigest()


# --- one run -------------------------------------------------------------------------------------------


class _Context:
    """The loop and backend of a study, built once per process."""

    def __init__(self, study: Study):
        self.study = study
        self.prep = prepare(study.user_config, study.law, study.variant)
        sc = self.prep.scenario
        unc = study.uncertainty
        saturate = sc.tau_max is not None or "actuator.tau_max" in unc.dists
        self.loop = build_uncertain_loop(self.prep.loop.design, saturate=saturate, sampled=unc.sampled)
        self.every, self.period = unc.control_period(sc.dt) if unc.sampled else (0, 0.0)
        self.options = ReferenceOptions(**study.reference)
        if study.backend == "c":
            self.backend = CBackend(self.loop, sc.method, label=f"{study.law}/{study.variant}/montecarlo")
        else:
            self.backend = CasadiBackend(self.loop, sc.method)
        d = self.loop.design
        self.eta_d0 = np.asarray(d.reference.function()(0.0)[0], dtype=float).ravel()  # eta(0) = eta_d(0) + z1(0)

    def initial(self, draws: dict) -> tuple[np.ndarray, np.ndarray]:
        sc = self.prep.scenario
        eta0 = np.asarray(sc.eta0, dtype=float)
        if "initial.z1_frac" in draws:
            eta0 = self.eta_d0 + np.asarray(draws["initial.z1_frac"]) * np.asarray(sc.Nb)
        v0 = np.asarray(draws.get("initial.v0", sc.v0), dtype=float)
        return eta0, v0

    def setup(self, index: int):
        """(draws, Prepared, q, Sampling or None) of run ``index``: everything drawn for it."""
        study, sc = self.study, self.prep.scenario
        draws = draw_run(study.uncertainty, study.seed, index)
        eta0, v0 = self.initial(draws)
        scenario = dataclasses.replace(sc, eta0=eta0, v0=v0, store_every=study.store_every)
        prep = Prepared(self.prep.config, scenario, study.law, study.variant, self.loop)
        sampling = None
        if self.loop.kind == "sampled":
            n_samples = (sc.n_steps - 1) // self.every + 1
            noise = noise_samples(study.uncertainty, study.seed, index, n_samples, self.period)
            sampling = Sampling(noise, self.every, self.period)
        return draws, prep, q_for_draws(self.loop.p_value, draws), sampling

    def run(self, index: int) -> dict:
        draws, prep, q, sampling = self.setup(index)
        return self.finish(index, draws, prep, q, sampling, self.backend)

    def run_many(self, indices: list[int], threads: int = 1) -> list[dict]:
        """The runs ``indices``; with the C backend their fixed-step rollouts go to C in one batched call on
        ``threads`` threads (bitwise the single rollouts), then each gets its verdict as in :meth:`run`."""
        if self.study.backend != "c" or self.study.integrator != "fixed":
            return [self.run(i) for i in indices]

        sc = self.prep.scenario
        setups = [self.setup(i) for i in indices]
        chunks = rollout_batch(self.backend, [s[1].x0() for s in setups], [s[2] for s in setups], sc.n_steps, sc.dt,
                               store_every=self.study.store_every, stop_on_barrier=self.loop.design.is_barrier,
                               limit=sc.divergence_limit, threads=threads,
                               samplings=[s[3] for s in setups] if self.loop.kind == "sampled" else None)
        rows = []
        for i, (draws, prep, q, sampling), chunk in zip(indices, setups, chunks):
            replay = ReplayBackend(chunk, q, self.backend.library)
            rows.append(self.finish(i, draws, prep, q, sampling, replay))
        return rows

    def finish(self, index, draws, prep, q, sampling, backend) -> dict:
        """Simulate run ``index`` on ``backend`` (live, or a replayed batch rollout) and give it its verdict."""
        study, sc = self.study, self.prep.scenario
        self.backend.p_value = q  # the re-checks run on the live backend
        self.backend.sampling = sampling
        sampled = sampling is not None
        result, _ = run(prep, backend=backend, integrator=study.integrator,
                        recheck=study.recheck and not sampled, reference_options=self.options,
                        recheck_backend=self.backend if study.integrator == "fixed" else None)
        verdict = result.extra["verdict"]
        if result.status == "interrupted" or verdict["class"] == "interrupted" or (
                (result.extra.get("recheck") or {}).get("status") == "interrupted"):
            raise KeyboardInterrupt  # a run cut short by a signal is never saved as finished
        if sampled and study.recheck and verdict["class"] not in ("kept", "interrupted"):
            fine = dataclasses.replace(prep.scenario, dt=sc.dt / REFINE)
            self.backend.sampling = Sampling(sampling.noise, self.every * REFINE, self.period)
            ref, _ = run(Prepared(prep.config, fine, study.law, study.variant, self.loop), backend=self.backend,
                         recheck=False, reference_options=self.options)
            if ref.status == "interrupted":
                raise KeyboardInterrupt
            label = f"fixed-step {sc.method} dt = {sc.dt / REFINE:g} s (plant step / {REFINE}, same samples)"
            ref_verdict = classify(ref, label, self.options.near_gap)
            ref_end = ref.extra["stop"]["t"] if ref.status != "completed" else sc.t_final
            verdict = combine_with_recheck(verdict, ref_verdict, ref_end, sc.dt)
            apply_verdict(result, verdict)
            result.extra["recheck"] = {"status": ref.status, "message": ref.message}
        m = result.metrics
        return {
            "index": index,
            "draws": draws,
            "class": verdict["class"],
            "status": result.status,
            "t_stop": result.extra["stop"]["t"] if result.status != "completed" else None,
            "axis": verdict.get("axis"),
            "state": verdict.get("state"),
            "fixed_step_artefact": verdict.get("fixed_step_artefact"),
            "near_contact": bool(verdict.get("near_contact")),
            "min_gap": verdict["min_gap"],
            "peak_abs_tau": m["max_abs_tau"],
            "rms_z1_tail": m["rms_z1_tail"],
            "message": result.message,
            "recheck": (result.extra.get("recheck") or {}).get("message"),
        }


_CTX: dict = {}


def _worker_init(study: Study) -> None:
    if threading.current_thread() is threading.main_thread():  # a process-pool worker (dask runs tasks in threads)
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the group: the parent stops the pool
        interrupt.restore_in_child()  # forked inside interrupt.deferred(): pool.terminate()'s SIGTERM must reach us

    set_build_notes(None)
    _CTX["ctx"] = _Context(study)


def _worker_run(indices: list[int], threads: int, study: Study | None = None) -> list[dict]:
    """The rows of runs ``indices`` (the caller saves them). ``study``: build this process's context for it
    first unless it has one (a dask worker; a pool worker was initialised with it)."""
    t0 = time.perf_counter()
    if study is not None and ("ctx" not in _CTX or _CTX["ctx"].study != study):
        _worker_init(study)
    rows = _CTX["ctx"].run_many(indices, threads)
    for row in rows:
        row["_wall_s"] = (time.perf_counter() - t0) / len(rows)  # a block's wall time, shared out
    return rows


def run_file(index: int) -> str:
    return f"runs/{index:06d}.json"


def _save_run(out_dir: str, study: Study, row: dict) -> None:
    write_json_atomic(os.path.join(out_dir, run_file(row["index"])),
                      {"fingerprint": study.fingerprint(row["index"]), "row": row})


def _saved_run(out_dir: str, study: Study, index: int) -> dict | None:
    try:
        with open(os.path.join(out_dir, run_file(index))) as fh:
            saved = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(saved, dict) or saved.get("fingerprint") != study.fingerprint(index):
        return None
    return saved.get("row")


# --- the study -----------------------------------------------------------------------------------------


def run_montecarlo(study: Study, out_dir: str, workers: int | None = None, quiet: bool = False,
                   resume: bool = True, force: bool = False, threads: int = 1, block: int | None = None,
                   keep_runs: bool = True, dask: str | None = None) -> dict:
    """Run (or resume) ``study`` into ``out_dir``; write montecarlo.json, runs.csv and figures; return the summary.

    ``workers`` processes each take blocks of ``block`` runs (default ``4 * threads``); with the C backend a
    block's rollouts run in one C call on ``threads`` threads. The results do not depend on any of the three.
    ``keep_runs=False`` removes the per-run files (``runs/``, what a resume needs) once the results are written.
    ``dask``: run the blocks on dask.distributed ("local" or a scheduler address, sblf_tools.studies.distributed)
    instead of the local process pool; the results are the same bytes.
    """
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError(f"workers = {workers!r} is out of range; valid: an integer >= 1 (or None: all cores)")
    if isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= 256:
        raise ConfigError(f"threads = {threads!r} is out of range; valid: an integer in [1, 256]")
    block = block or 4 * threads
    if isinstance(block, bool) or not isinstance(block, int) or block < 1:
        raise ConfigError(f"block = {block!r} is out of range; valid: an integer >= 1")
    _check_study(study)
    dask = check_address(dask)
    out = claim(out_dir, "montecarlo", force=force)
    os.makedirs(os.path.join(out_dir, "runs"), exist_ok=True)
    start = time.perf_counter()
    rows: dict[int, dict] = {}
    for i in range(study.n) if resume else ():
        row = _saved_run(out_dir, study, i)
        if row is not None:
            rows[i] = dict(row, _resumed=True)
    todo = [i for i in range(study.n) if i not in rows]
    blocks = [todo[k:k + block] for k in range(0, len(todo), block)]
    workers = max(1, min(workers or os.cpu_count() or 1, len(blocks) or 1))
    if not quiet:
        print(f"sblf montecarlo: {study.n} runs ({len(rows)} already done), {workers} worker"
              f"{'s' if workers != 1 else ''}, backend {study.backend}", file=sys.stderr)
    if todo:
        if (dask is None and workers == 1) or (study.backend == "c" and dask in (None, "local")):
            _worker_init_local(study)  # this process's context; it compiles once, so that workers only load the library
        try:
            # a signal only sets a flag (a KeyboardInterrupt inside a CasADi call surfaces as a SystemError); the
            # loops below stop at the next run or block, and a run cut short is not saved
            with interrupt.guard():
                _execute(study, out_dir, blocks, workers, threads, rows, out, quiet, start, dask)
        except KeyboardInterrupt:
            saved = [i for i in range(study.n) if os.path.exists(os.path.join(out_dir, run_file(i)))]
            out.record(*(run_file(i) for i in saved))
            out.finish(remove_stale=False)
            print(f"\nsblf montecarlo: interrupted; {len(saved)} of {study.n} runs are saved under {out_dir}/runs "
                  f"(the same command resumes from them)", file=sys.stderr)
            raise
    ordered = [rows[i] for i in range(study.n)]
    if keep_runs:
        out.record(*(run_file(i) for i in range(study.n)))
    else:
        for i in range(study.n):
            os.remove(os.path.join(out_dir, run_file(i)))
        os.rmdir(os.path.join(out_dir, "runs"))
    summary = summarise(study, ordered)
    write_json_atomic(os.path.join(out_dir, "montecarlo.json"), summary)
    _write_csv(os.path.join(out_dir, "runs.csv"), ordered)

    figures = montecarlo_figures(out_dir, ordered, summary)
    out.record("montecarlo.json", "runs.csv", *figures)
    write_timings(out_dir, "montecarlo", {"runs_s": {str(r["index"]): r.get("_wall_s") for r in ordered},
                                          "resumed": sorted(r["index"] for r in ordered if r.get("_resumed")),
                                          "workers": workers, "threads": threads, "block": block,
                                          "total_s": time.perf_counter() - start}, merge=False)
    out.record(TIMINGS_FILE)
    out.finish()
    return summary


def _stop_if_requested() -> None:
    if interrupt.requested():
        raise KeyboardInterrupt


def _execute(study, out_dir, blocks, workers, threads, rows, out, quiet, start, dask=None) -> None:
    def done(block_rows):
        for row in block_rows:
            _save_run(out_dir, study, row)
            rows[row["index"]] = row
            out.record(run_file(row["index"]))
        if not quiet:
            _progress(len(rows), study.n, start)
        _stop_if_requested()

    if dask is not None:
        with dask_client(dask, workers, quiet) as client:
            for block_rows in as_completed_results(client, _worker_run, blocks, threads, study):
                done(block_rows)
        return
    if workers == 1:
        _worker_init_local(study)
        for b in blocks:
            done(_worker_run(b, threads))
        return
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init, initargs=(study,))
    try:
        with interrupt.deferred():  # the first submit forks the workers
            pending = {pool.submit(_worker_run, b, threads) for b in blocks}
        while pending:
            finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            for fut in finished:
                done(fut.result())
            _stop_if_requested()
    except KeyboardInterrupt:
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.join(timeout=10)
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _worker_init_local(study: Study) -> None:
    if "ctx" not in _CTX or _CTX["ctx"].study != study:
        _CTX["ctx"] = _Context(study)


def _progress(done: int, total: int, start: float, stream=sys.stderr) -> None:
    elapsed = time.perf_counter() - start
    left = elapsed * (total - done) / done if done else float("nan")
    print(f"\r  {done}/{total} runs, {elapsed:6.1f} s elapsed, ~{left:6.1f} s left",
          end="" if done < total else "\n", file=stream, flush=True)


def _check_study(study: Study) -> None:
    if isinstance(study.n, bool) or not isinstance(study.n, int) or not 1 <= study.n <= 10**6:
        raise ConfigError(f"n = {study.n!r} is out of range; valid: an integer in [1, 1000000]")
    if isinstance(study.seed, bool) or not isinstance(study.seed, int) or study.seed < 0:
        raise ConfigError(f"seed = {study.seed!r} is out of range; valid: an integer >= 0")
    if study.integrator not in ("fixed", "reference"):
        raise ConfigError(f"integrator = {study.integrator!r} is not valid; valid: fixed, reference")
    if study.integrator == "reference" and study.uncertainty.sampled:
        raise ConfigError("--integrator reference integrates a continuous controller; a sampled-data study "
                          "(sampling.rate_hz or noise declared) runs the fixed-step simulator")
    _, sc = resolve(study.user_config)
    if study.uncertainty.sampled:
        study.uncertainty.control_period(sc.dt)  # the control period is a whole number of steps


# --- results -------------------------------------------------------------------------------------------


def _quantiles(values: list) -> dict:
    arr = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if not len(arr):
        return {"n": 0, "values": [None] * len(QUANTILES)}
    return {"n": int(len(arr)), "values": [float(v) for v in np.quantile(arr, QUANTILES)]}


def _axis_min(values) -> float | None:
    vals = [v for v in values if v is not None]
    return min(vals) if len(vals) == 3 else None


def summarise(study: Study, rows: list[dict]) -> dict:
    n = len(rows)
    counts = {c: sum(r["class"] == c for r in rows) for c in CLASSES}
    kept = counts["kept"]
    decided = n - counts["unresolved"] - counts["interrupted"]
    config, sc = resolve(study.user_config)
    unc = study.uncertainty
    controller = "continuous-time controller on the exact state"
    if unc.sampled:
        m, period = unc.control_period(sc.dt)
        controller = (f"sampled-data: zero-order hold at {1.0 / period:g} Hz (T_c = {period:g} s = {m} steps), "
                      f"W_hat by forward Euler at T_c")
    per_axis = {}
    for key in ("min_gap", "peak_abs_tau", "rms_z1_tail"):
        per_axis[key] = {ax: _quantiles([r[key][i] for r in rows]) for i, ax in enumerate(AXES)}
    per_axis["min_gap"]["all"] = _quantiles([_axis_min(r["min_gap"]) for r in rows])
    worst = sorted(rows, key=lambda r: (_axis_min(r["min_gap"]) if _axis_min(r["min_gap"]) is not None
                                        else -math.inf, r["index"]))[:10]
    return {
        "n": n,
        "seed": study.seed,
        "law": study.law,
        "variant": study.variant,
        "controller": controller,
        "counts": counts,
        "kept": {"count": kept, "fraction": kept / n if n else None,
                 "wilson95": list(wilson_interval(kept, n)),
                 "note": "unresolved and interrupted runs count as not kept",
                 "decided": decided, "fraction_of_decided": kept / decided if decided else None,
                 "wilson95_of_decided": list(wilson_interval(kept, decided)) if decided else None},
        "fixed_step_artefacts": sum(r.get("fixed_step_artefact") is True for r in rows),
        # kept, but within near_gap of a barrier: in double precision a fragile statement (the verdict's flag)
        "kept_near_contact": sum(r["class"] == "kept" and bool(r.get("near_contact")) for r in rows),
        "near_gap": study.reference.get("near_gap", 1e-3),
        "quantile_levels": list(QUANTILES),
        "quantiles": per_axis,
        "worst": [{"index": r["index"], "class": r["class"], "min_gap": r["min_gap"], "draws": r["draws"]}
                  for r in worst],
        "uncertainty": unc.describe(),
        "integrator": study.integrator,
        "recheck": study.recheck,
        "reference_options": study.reference,
        "store_every": study.store_every,
        "config": config,
        "versions": versions(),
    }


def _write_csv(path: str, rows: list[dict]) -> None:
    draw_cols = draw_columns(rows)
    header = ["index", "class", "status", "t_stop", "axis", "state", "fixed_step_artefact", "near_contact"]
    header += [f"{key}_{ax}" for key in ("min_gap", "peak_abs_tau", "rms_z1_tail") for ax in AXES]
    header += [c[0] for c in draw_cols]
    with atomic_open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        for r in rows:
            line = [r["index"], r["class"], r["status"], _cell(r["t_stop"]), r["axis"] or "", r["state"] or "",
                    _cell(r["fixed_step_artefact"]), _cell(bool(r.get("near_contact")))]
            line += [_cell(r[key][i]) for key in ("min_gap", "peak_abs_tau", "rms_z1_tail") for i in range(3)]
            line += [_cell(r["draws"][k][i]) for _, k, i in draw_cols]
            w.writerow(line)


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)
