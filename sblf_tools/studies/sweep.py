"""Parameter sweeps: ``sblf sweep --param nn.gamma=0.01,0.1 --param nn.width=1,5,50 --out DIR``.

The grid runs on a process pool. Each worker builds the *parametric* closed loop once per code
structure (law, variant, node count, centres, ...) and reuses it, with its compiled library, for
every point that differs only in runtime parameters (gains, barrier, NN rates and width, initial
state, horizon). Every finished point is written atomically to ``DIR/points/<id>/run.json``; a
rerun skips the points already there (resume), and a failing point is recorded with its reason
without losing the others.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import itertools
import json
import math
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from ..model.vessel import AXES
from ..paper.config import default_config, resolve
from ..paper.design import param_values
from ..paper.preparation import prepare
from ..plots.sweep import heatmaps, max_or_none
from ..run import make_backend, run
from ..sim.simulate import source_hash
from ..sim.verdict import CLASSES
from ..util import interrupt
from ..util.atomic import atomic_open, write_json_atomic
from ..util.errors import ConfigError
from ..util.outdir import claim
from ..util.provenance import TIMINGS_FILE, versions, write_timings
from .declared_sweep import declared_p_value, is_declared, prepare_base
from .distributed import as_completed_results, check_address, dask_client
from .grid import parse_param_values

__all__ = ["parse_param", "grid_points", "apply_point", "run_sweep", "RUNTIME_KEYS", "verdict_counts"]

# Keys that only change runtime inputs (p, x0, horizon), not the generated code.
RUNTIME_KEYS = {
    "constraints.Nc1", "constraints.A0", "gains.K1", "gains.K2", "nn.gamma", "nn.sigma", "nn.width",
    "pinv.delta", "initial.eta0", "initial.v0", "nn.W0", "sim.t_final", "sim.dt", "sim.store_every",
    "sim.divergence_limit",
}
# What a worker writes into points/<id>/ (point.json last: its presence marks the point finished).
POINT_FILES = ("run.json", "trajectory.npz", "recheck_trajectory.npz", "point.json")
# Convenience keys that scale the configured matrix instead of replacing it.
SCALE_KEYS = {"gains.K1_scale": "gains.K1", "gains.K2_scale": "gains.K2"}


def parse_param(spec: str) -> tuple[str, list]:
    """``"nn.gamma=0.01,0.1"`` -> ("nn.gamma", [0.01, 0.1]); the key is checked against the config."""
    key, vals = parse_param_values(spec)
    if key in SCALE_KEYS:
        for v in vals:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"--param {key}: scale {v!r} is out of range; valid: a finite number > 0")
        return key, vals
    section, _, name = key.partition(".")
    defaults = default_config()
    top_level = not name and section in defaults and not isinstance(defaults[section], dict)
    nested = isinstance(defaults.get(section), dict) and name in defaults[section]
    if not (top_level or nested):
        valid = sorted([k for k, v in defaults.items() if not isinstance(v, dict)]
                       + [f"{s}.{k}" for s, t in defaults.items() if isinstance(t, dict) for k in t]
                       + list(SCALE_KEYS))
        raise ConfigError(f"--param {key!r}: unknown configuration key; valid: {', '.join(valid)} "
                          f"(see `sblf config show`)")
    return key, vals


def check_params(params: list[tuple[str, list]]) -> None:
    """Each key swept once (a second --param of the same key would silently replace the first)."""
    seen: set[str] = set()
    for key, _ in params:
        target = SCALE_KEYS.get(key, key)
        if target in seen:
            raise ConfigError(f"--param {key}: given twice (or together with the key it scales); valid: each key "
                              f"once, all its values in one --param KEY=V1,V2,...")
        seen.add(target)
    if not params:
        raise ConfigError("no --param given; valid: at least one --param KEY=V1,V2,...")


def grid_points(params: list[tuple[str, list]]) -> list[dict]:
    """Cartesian product, in the order the parameters were given."""
    keys = [k for k, _ in params]
    return [dict(zip(keys, combo)) for combo in itertools.product(*[v for _, v in params])]


def apply_point(base: dict, point: dict) -> dict:
    """The user configuration with ``point`` applied (scalars broadcast over 3-vectors)."""
    if is_declared(base):
        return {**copy.deepcopy(base), "point": dict(point)}
    cfg = copy.deepcopy(base)
    defaults = default_config()
    resolved = resolve(base)[0]
    for key, value in point.items():
        if key in SCALE_KEYS:
            target = SCALE_KEYS[key]
            section, name = target.split(".")
            mat = np.asarray(resolved[section][name], dtype=float)
            if mat.shape == (3,):
                mat = np.diag(mat)
            cfg.setdefault(section, {})[name] = (value * mat).tolist()
            continue
        if "." not in key:  # a top-level key (seed)
            cfg[key] = value
            continue
        section, name = key.split(".", 1)
        default = defaults[section][name]
        if isinstance(default, list) and not isinstance(value, list):
            if isinstance(default[0], list):
                value = (float(value) * np.eye(3)).tolist()
            else:
                value = [value] * len(default)
        cfg.setdefault(section, {})[name] = value
    return cfg


def point_id(point: dict) -> str:
    text = json.dumps(point, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _fingerprint(point: dict, base: dict, law: str, variant: str, recheck: bool = True) -> str:
    """What a finished point was computed from: a resumed sweep reuses it only if all of this matches."""
    config = apply_point(base, point) if is_declared(base) else resolve(apply_point(base, point))[0]
    text = json.dumps({"config": config, "law": law, "variant": variant,
                       "source": source_hash(), "recheck": recheck}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _structure_key(cfg: dict) -> str:
    flat = {}
    for section, table in cfg.items():
        if isinstance(table, dict):
            for k, v in table.items():
                if f"{section}.{k}" not in RUNTIME_KEYS:
                    flat[f"{section}.{k}"] = v
        else:
            flat[section] = table
    return json.dumps(flat, sort_keys=True)


# --- worker side ---------------------------------------------------------------------------------
_WORKER: dict = {}


def _worker_init(law: str, variant: str, backend: str, keep_trajectories: bool = True, recheck: bool = True) -> None:
    if threading.current_thread() is threading.main_thread():  # a pool worker (dask runs tasks in threads)
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the parent stops the pool
        interrupt.restore_in_child()  # forked inside interrupt.deferred(): pool.terminate()'s SIGTERM must reach us
    _WORKER.update({"law": law, "variant": variant, "backend": backend, "loops": {}, "keep": keep_trajectories,
                    "recheck": recheck, "init": (law, variant, backend, keep_trajectories, recheck)})


def _dask_point(point: dict, init: tuple, base: dict, out_dir: str) -> dict:
    """One point on a dask worker: the worker keeps its loops and libraries across the points of a sweep."""
    if _WORKER.get("init") != init:
        _worker_init(*init)
    return _worker_run(point, base, out_dir)


def _worker_run(point: dict, base: dict, out_dir: str) -> dict:
    t0 = time.perf_counter()
    row = {"id": point_id(point), "params": point}
    try:
        cache = _WORKER["loops"]
        if is_declared(base):  # one parametric loop for the whole grid (declared_sweep.py)
            if "declared" not in cache:
                prep = prepare_base(base)
                cache["declared"] = (prep, make_backend(prep, _WORKER["backend"]))
            prep0, backend = cache["declared"]
            prep = type(prep0)({**prep0.config, "point": dict(point)}, prep0.scenario, prep0.law, prep0.variant,
                               prep0.loop)
            backend.p_value = declared_p_value(prep0.loop.design, point)
        else:
            cfg = apply_point(base, point)
            config, scenario = resolve(cfg)
            key = _structure_key(config)
            if key not in cache:
                prep = prepare(cfg, _WORKER["law"], _WORKER["variant"], parametric=True)
                cache[key] = (prep, make_backend(prep, _WORKER["backend"]))
            prep0, backend = cache[key]
            prep = type(prep0)(config, scenario, prep0.law, prep0.variant, prep0.loop)
            backend.p_value = param_values(scenario)
        pdir = os.path.join(out_dir, "points", row["id"])
        for own in ("trajectory.npz", "recheck_trajectory.npz"):  # an earlier computation's, never a user's
            if os.path.exists(os.path.join(pdir, own)):
                os.remove(os.path.join(pdir, own))
        result, record = run(prep, backend=backend, out_dir=pdir, quiet=True,
                             recheck=_WORKER.get("recheck", True), timings=False)
        files = [f for f in record["files"] if _WORKER.get("keep", True) or not f.endswith("trajectory.npz")]
        for dropped in set(record["files"]) - set(files):
            os.remove(os.path.join(pdir, dropped))
        row["files"] = [f"points/{row['id']}/{f}" for f in files + ["point.json"]]
        # the point's parameters and fingerprint, for resume (written last: its presence marks "finished")
        with atomic_open(os.path.join(out_dir, "points", row["id"], "point.json"), "w") as fh:
            json.dump({"params": point, "fingerprint": _fingerprint(point, base, prep.law, prep.variant,
                                                                     _WORKER.get("recheck", True))}, fh,
                      sort_keys=True)
        row.update(_row_from_run(result.status, result.message, result.metrics, result.extra.get("verdict")))
    except ConfigError as exc:
        row.update({"status": "failed", "message": f"invalid point: {exc}"})
    except Exception as exc:  # one failing point never loses the others
        row.update({"status": "failed", "message": f"{type(exc).__name__}: {exc}"})
    row["_wall_s"] = time.perf_counter() - t0  # machine-dependent: goes to timings.json only
    return row


def _row_from_run(status: str, message: str, metrics: dict, verdict: dict | None) -> dict:
    """One results row. ``verdict`` (run.json's) decides: ``constraint_kept`` is True only for class
    ``kept``, False for crossed / diverged / nonfinite, None for unresolved (or a run without verdict)."""
    cls = verdict["class"] if verdict else None
    kept = {"kept": True, "crossed": False, "diverged": False, "nonfinite": False}.get(cls)
    return {
        "status": status,
        "message": message,
        "verdict": cls,
        "fixed_step_artefact": verdict.get("fixed_step_artefact") if verdict else None,
        "min_gap": verdict.get("min_gap") if verdict else None,
        "constraint_kept": kept,
        "max_ratio": max_or_none(metrics["max_ratio"]),
        "max_ratio_axes": metrics["max_ratio"],
        "first_crossing_t": metrics["first_violation_t"],
        "rms_z1_tail": metrics["rms_z1_tail"],
        "max_abs_tau": metrics["max_abs_tau"],
    }


def _finished(out_dir: str, point: dict, fingerprint: str) -> dict | None:
    """The saved row of a point computed from exactly this configuration, law, variant and code, or None."""
    pdir = os.path.join(out_dir, "points", point_id(point))
    try:
        with open(os.path.join(pdir, "point.json")) as fh:
            if json.load(fh).get("fingerprint") != fingerprint:
                return None
        with open(os.path.join(pdir, "run.json")) as fh:
            rec = json.load(fh)
    except (OSError, ValueError, KeyError):
        return None
    row = {"id": point_id(point), "params": point}
    row.update(_row_from_run(rec["status"], rec["message"], rec["metrics"], rec.get("verdict")))
    row["files"] = [f"points/{row['id']}/{f}" for f in sorted(os.listdir(pdir)) if not f.startswith(".")]
    row["_resumed"] = True
    return row


def _progress(done: int, total: int, failed: int, start: float, stream=sys.stderr) -> None:
    width = 30
    frac = done / total if total else 1.0
    bar = "#" * int(width * frac) + "." * (width - int(width * frac))
    elapsed = time.perf_counter() - start
    eta = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
    print(f"\r  [{bar}] {done}/{total} points, {failed} failed, {elapsed:6.1f} s elapsed, ~{eta:6.1f} s left",
          end="" if done < total else "\n", file=stream, flush=True)


def run_sweep(params: list[tuple[str, list]], base: dict, law: str, variant: str, out_dir: str,
              workers: int | None = None, backend: str = "casadi", quiet: bool = False,
              keep_trajectories: bool = True, recheck: bool = True, resume: bool = True,
              force: bool = False, dask: str | None = None) -> list[dict]:
    """Run the grid (resuming finished points unless ``resume=False``) and write results.csv / results.json /
    heatmaps.

    ``recheck`` (default): every point that does not end ``kept`` is re-examined by the reference
    integrator, and its verdict class is the reference's (sblf_tools.sim.verdict). ``out_dir`` is claimed
    (sblf_tools.util.outdir): files sblf did not write there are refused unless ``force``, and never deleted.
    Wall times go to ``out_dir/timings.json`` only, so results.json/csv are the same on every machine.
    ``dask`` ("local" or a scheduler address): the points run on dask.distributed instead of the local pool
    (same results; the workers write into ``out_dir``, which a remote cluster must share).
    """
    dask = check_address(dask)
    check_params(params)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError(f"workers = {workers!r} is out of range; valid: an integer >= 1 (or None: all cores)")
    points = grid_points(params)
    axes = AXES
    if is_declared(base):  # the declaration, then every point, checked before any long work
        prep = prepare_base(base)
        axes = prep.loop.axis_names
        for point in points:
            declared_p_value(prep.loop.design, point)
    else:
        for point in points:  # validate every point before any long work
            resolve(apply_point(base, point))
    out = claim(out_dir, "sweep", force=force)
    os.makedirs(os.path.join(out_dir, "points"), exist_ok=True)
    rows: dict[str, dict] = {}
    todo = []
    for point in points:
        done = _finished(out_dir, point, _fingerprint(point, base, law, variant, recheck)) if resume else None
        if done is not None:
            rows[done["id"]] = done
        else:
            todo.append(point)
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo) or 1))
    start = time.perf_counter()
    failed = sum(1 for r in rows.values() if r["status"] == "failed")
    if not quiet:
        print(f"sblf sweep: {count_text(len(points), 'point')} ({len(rows)} already done), {count_text(workers, 'worker')}, "
              f"backend {backend}", file=sys.stderr)
    def take(row: dict) -> None:
        nonlocal failed
        rows[row["id"]] = row
        out.record(*row.get("files", ()))
        failed += row["status"] == "failed"
        if not quiet:
            _progress(len(rows), len(points), failed, start)

    if todo and dask is not None:
        init = (law, variant, backend, keep_trajectories, recheck)
        with dask_client(dask, workers, quiet) as client:
            for row in as_completed_results(client, _dask_point, todo, init, base, out_dir):
                take(row)
    elif todo:
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                                   initargs=(law, variant, backend, keep_trajectories, recheck))
        try:
            with interrupt.deferred():  # the first submit forks the workers; a Ctrl-C then would be lost
                futures = [pool.submit(_worker_run, point, base, out_dir) for point in todo]
            for fut in as_completed(futures):
                take(fut.result())
        except KeyboardInterrupt:
            procs = list((getattr(pool, "_processes", None) or {}).values())
            for proc in procs:  # stop the points in flight now, and wait until they wrote their last byte
                proc.terminate()
            for proc in procs:
                proc.join(timeout=10)
                if proc.is_alive():
                    proc.kill()
                    proc.join(timeout=5)
            pool.shutdown(wait=False, cancel_futures=True)
            saved = 0
            for point in points:  # what the workers wrote is sblf's, finished or not (a rerun replaces it)
                pid = point_id(point)
                files = [f for f in POINT_FILES if os.path.exists(os.path.join(out_dir, "points", pid, f))]
                out.record(*(f"points/{pid}/{f}" for f in files))
                saved += "point.json" in files
            out.finish(remove_stale=False)
            print(f"\nsblf sweep: interrupted; {saved} of {len(points)} points are saved under {out_dir}/points "
                  f"(the same command resumes from them)", file=sys.stderr)
            raise
        pool.shutdown()
    ordered = [rows[point_id(p)] for p in points]
    for r in ordered:
        out.record(*r.get("files", ()))
    out.record(*_write_results(out_dir, params, ordered, law, variant, base, axes))

    write_timings(out_dir, "sweep", {"points": {r["id"]: r.get("_wall_s") for r in ordered},
                                     "resumed": sorted(r["id"] for r in ordered if r.get("_resumed")),
                                     "total_s": time.perf_counter() - start}, merge=False)
    out.record(TIMINGS_FILE)
    out.finish()
    return [{k: v for k, v in r.items() if not k.startswith("_") and k != "files"} for r in ordered]


def count_text(count: int, noun: str) -> str:
    return f"{count} {noun}{'' if count == 1 else 's'}"


def _write_results(out_dir: str, params, rows: list[dict], law: str, variant: str, base: dict,
                   axes=AXES) -> list[str]:
    keys = [k for k, _ in params]
    clean = [{k: v for k, v in r.items() if not k.startswith("_") and k != "files"} for r in rows]
    payload = {"law": law, "variant": variant, "params": {k: v for k, v in params}, "base_config": base,
               "versions": versions(), "points": clean}
    payload["counts"] = verdict_counts(clean)
    write_json_atomic(os.path.join(out_dir, "results.json"), payload)
    with atomic_open(os.path.join(out_dir, "results.csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", *keys, "status", "verdict", "fixed_step_artefact", "constraint_kept", "max_ratio",
                    "first_crossing_t",
                    *[f"rms_z1_{a}" for a in axes], *[f"max_tau_{a}" for a in axes], "message"])
        for r in clean:
            rms = r.get("rms_z1_tail") or [None] * len(axes)
            tau = r.get("max_abs_tau") or [None] * len(axes)
            w.writerow([r["id"], *[r["params"][k] for k in keys], r["status"], r.get("verdict"),
                        r.get("fixed_step_artefact"), r.get("constraint_kept"),
                        r.get("max_ratio"), r.get("first_crossing_t"), *rms, *tau, r["message"]])
    written = ["results.json", "results.csv"]
    if len(keys) >= 1:
        written += [os.path.relpath(f, out_dir) for f in heatmaps(out_dir, params, clean)]
    return written


def verdict_counts(rows: list[dict]) -> dict[str, int]:
    """How many points ended in each verdict class (and how many failed to run at all)."""
    counts = {c: 0 for c in CLASSES}
    counts["failed"] = 0
    for r in rows:
        key = "failed" if r["status"] == "failed" else (r.get("verdict") or "failed")
        counts[key] = counts.get(key, 0) + 1
    return counts
