"""The trajectory method: claims evaluated along simulated closed loops, and trajectory claims decided by verdict classes."""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import pickle
import time
from pathlib import Path

try:  # POSIX; elsewhere runs are not exchanged between worker processes
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

import casadi as ca
import numpy as np

from ..codegen import build_library, compiler_available
from ..design.closed_loop import build_closed_loop
from ..design.prepared import Prepared
from ..paper.config import Scenario
from ..run import run
from ..sim.reference_integrator import ReferenceOptions
from ..sim.simulate import CasadiBackend
from .claims import Claim, TrajectoryClaim
from .context import Context, Settings
from .domains import as_column
from .results import ClaimResult, Worst, finite_or_none, result_line
from .sampling import sample_domain

__all__ = []


# The claims read the integrator's own records (closest approach, torque peaks, events) and the rows on the store
# grid: the extra rows at every accepted step next to a barrier serve plots only. A breakdown is declared after
# 2000 (not 20000) accepted steps that advance t by < 1e-9 s: the verdict (unresolved) and the stop time to 1e-10 s
# are the same, and a thm3.2 claim takes 31 s instead of 40 s.
VERIFY_REFERENCE = ReferenceOptions(max_near_rows=1, stall_steps=2000)


class _RecordingBackend:
    """Wraps a backend and keeps every stored full state (the simulator keeps only eta, v, |W|)."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.k: list = []
        self.x: list = []

    def advance(self, k0, x0, n, dt, store_every, stop_on_barrier, limit):
        ch = self.inner.advance(k0, x0, n, dt, store_every, stop_on_barrier, limit)
        self.k.append(ch.k_store)
        self.x.append(ch.x_store)
        return ch


def _fast_backend() -> str:
    """The right-hand side for the reference integrator: compiled C where a compiler exists (~40x the VM)."""
    return "c" if compiler_available() else "casadi"


class _CompiledRhs:
    """A loop's compiled library (build cache, loaded once per process) in the form ``run.make_evaluator`` takes:
    an object with ``library`` (and no ``p_value``: the loop's own), exactly what the name "c" builds each time."""

    name = "c"
    p_value = None

    def __init__(self, library):
        self.library = library


def _canonical(value) -> bytes:
    """Bytes that tell two field values apart exactly (floats by their bits, arrays by dtype, shape and bits)."""
    if isinstance(value, np.ndarray) or isinstance(value, np.generic):
        a = np.ascontiguousarray(value)
        return b"nd" + repr((a.dtype.str, a.shape)).encode() + a.tobytes()
    if isinstance(value, float):
        return b"f" + float(value).hex().encode()
    if isinstance(value, (tuple, list)):
        return b"(" + b",".join(_canonical(v) for v in value) + b")"
    return b"r" + repr(value).encode()


def _scenario_bytes(sc) -> bytes:
    """Every field of a run's scenario (after the horizon, step and initial-condition replacements)."""
    if dataclasses.is_dataclass(sc):
        items = [(f.name, getattr(sc, f.name)) for f in dataclasses.fields(sc)]
    else:  # not a dataclass: its attributes
        items = sorted(vars(sc).items())
    return b";".join(name.encode() + b"=" + _canonical(v) for name, v in items)


def loop_fingerprint(loop) -> str:
    """SHA-256 of what a closed loop computes: its CasADi Functions serialized (right-hand side, monitors, outputs,
    barrier ratio, a sampled-data jump), its runtime parameters and the numbers the simulator reads from the design."""
    h = hashlib.sha256()
    fns = [loop.rhs, loop.monitor, loop.outputs, loop.z1_ratio]
    if loop.jump_function is not None:
        fns.append(loop.jump_function)
    for f in fns:
        data = f.serialize()
        data = data.encode() if isinstance(data, str) else data
        h.update(len(data).to_bytes(8, "little") + data)
    d = loop.design
    h.update(_canonical((loop.kind, bool(loop.is_parametric), loop.p_value if loop.is_parametric else None,
                         bool(d.is_barrier), str(d.constraint_kind), None if d.Nb is None else np.asarray(d.Nb, float),
                         tuple(loop.labels), tuple(loop.axis_names), int(d.W.shape[0]),
                         tuple(d.rbf.nodes) if d.rbf is not None else ())))
    return h.hexdigest()


def memo_of(ctx) -> "RunMemo":
    """The context's memo of closed-loop runs, created on first use."""
    if ctx.trajectories is None:
        ctx.trajectories = RunMemo()
    return ctx.trajectories


class RunMemo:
    """Process-level memo of closed-loop simulations: one run per content, whichever claims and variants need it.

    A run is keyed by :func:`run_key`, a SHA-256 over the closed loop's fingerprint (:func:`loop_fingerprint`),
    every field of the scenario the run uses (horizon, step, initial condition, storage, method, limits), the
    initial state and the integrator: two claims that simulate the same design from the same initial condition
    over the same horizon (e.g. Theorem 3.2 from the paper's eta(0) and the Along checks of (24) and (34) of the
    same law) get one simulation, the numbers bit-identical to each run's own. The memo also keeps one closed
    loop per design and one compiled library per loop (the build cache's, loaded once).

    Across forked workers (``sblf verify --workers``): :meth:`share` names a directory and the keys that more
    than one claim needs (:func:`shared_run_keys`, computed before the fork); the first worker to need such a
    run computes it under a file lock and leaves it there (pickle), the others wait for it and load it.
    ``counts``: simulations run here, memo hits, runs loaded from another worker.
    """

    def __init__(self):
        self.runs: dict = {}
        self._loops: dict = {}  # id(design) -> (design, loop)
        self._fingerprints: dict = {}  # id(loop) -> (loop, hex)
        self._compiled: dict = {}  # (id(loop), method) -> (loop, _CompiledRhs)
        self.shared_dir: Path | None = None
        self.shared_keys: frozenset = frozenset()
        self.demand: dict | None = None  # key -> number of claims that need it (None: unknown, keep every run)
        self.counts = {"simulated": 0, "memo": 0, "shared": 0}

    # -- what a run is built from -----------------------------------------------------------------
    def loop(self, design):
        hit = self._loops.get(id(design))
        if hit is None or hit[0] is not design:
            hit = self._loops[id(design)] = (design, build_closed_loop(design))
        return hit[1]

    def fingerprint(self, loop) -> str:
        """:func:`loop_fingerprint`, once per loop; a loop it cannot serialize gets a name of its own (its runs are
        then shared only by this loop object, in this process and the workers forked from it)."""
        hit = self._fingerprints.get(id(loop))
        if hit is None or hit[0] is not loop:
            try:
                fp = loop_fingerprint(loop)
            except Exception:  # noqa: BLE001 - not serializable: identity instead of content
                fp = f"object:{os.getpid()}:{id(loop)}:{len(self._fingerprints)}"
            hit = self._fingerprints[id(loop)] = (loop, fp)
        return hit[1]

    def compiled(self, loop, method: str):
        """The reference integrator's right-hand side for ``loop``: its compiled library where a compiler exists
        (built or found in the build cache once per process), else "casadi" (the VM)."""
        if not compiler_available():
            return "casadi"
        hit = self._compiled.get((id(loop), method))
        if hit is None or hit[0] is not loop:
            hit = self._compiled[(id(loop), method)] = (loop, _CompiledRhs(build_library(loop, method)))
        return hit[1]

    # -- runs -------------------------------------------------------------------------------------
    def share(self, directory, keys) -> None:
        """Runs with these keys are exchanged with the other worker processes through ``directory``."""
        if fcntl is None:
            return
        self.shared_dir = Path(directory)
        self.shared_keys = frozenset(keys)

    def unshare(self) -> None:
        self.shared_dir, self.shared_keys = None, frozenset()

    def get(self, key: str, compute):
        """The run ``key``: from the memo, from another worker (shared keys), or ``compute()`` (counted)."""
        if key in self.runs:
            self.counts["memo"] += 1
            return self.runs[key]
        if self.shared_dir is not None and key in self.shared_keys:
            out = self._shared(key, compute)
        else:
            out = compute()
            self.counts["simulated"] += 1
        if self.demand is None or self.demand.get(key, 0) > 1:
            self.runs[key] = out
        return out

    def _shared(self, key: str, compute):
        path = self.shared_dir / f"{key}.pkl"
        with open(self.shared_dir / f"{key}.lock", "a+") as lock:
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX)  # one worker computes, the others wait and load
            try:
                if path.exists():
                    with open(path, "rb") as fh:
                        out = pickle.load(fh)
                    self.counts["shared"] += 1
                    return out
                out = compute()
                self.counts["simulated"] += 1
                tmp = path.with_suffix(f".tmp{os.getpid()}")
                with open(tmp, "wb") as fh:
                    pickle.dump(out, fh, protocol=pickle.HIGHEST_PROTOCOL)
                os.replace(tmp, path)
                return out
            finally:
                fcntl.flock(lock.fileno(), fcntl.LOCK_UN)


def _run_setup(design, scenario, horizon: float, eta0=None, v0=None, dt: float | None = None,
               config: dict | None = None, integrator: str = "fixed", memo: RunMemo | None = None, keyed: bool = True):
    """(key, prep) of one simulation: the scenario it runs, its closed loop and its content key (None unless keyed)."""
    dt = scenario.dt if dt is None else dt
    eta0 = scenario.eta0 if eta0 is None else np.asarray(eta0, float)
    v0 = scenario.v0 if v0 is None else np.asarray(v0, float)
    sc = dataclasses.replace(scenario, t_final=float(horizon), dt=float(dt), store_every=1, eta0=eta0, v0=v0)
    if integrator == "reference":  # rows on the store grid
        sc = dataclasses.replace(sc, store_every=max(1, int(round(0.01 / sc.dt))))
    loop = memo.loop(design) if memo is not None else build_closed_loop(design)
    prep = Prepared(config or {}, sc, design.law, design.variant, loop)
    if not keyed:
        return None, prep
    fingerprint = (memo if memo is not None else RunMemo()).fingerprint(loop)
    return run_key(fingerprint, sc, prep.x0(), integrator), prep


def run_key(fingerprint: str, scenario, x0, integrator: str) -> str:
    """The content key of a simulation: loop fingerprint, scenario fields, initial state, integrator."""
    h = hashlib.sha256()
    for part in (fingerprint.encode(), _scenario_bytes(scenario), _canonical(np.asarray(x0, dtype=float)),
                 integrator.encode()):
        h.update(len(part).to_bytes(8, "little") + part)
    return h.hexdigest()


def simulate_design(design, scenario: Scenario, horizon: float, eta0=None, v0=None, dt: float | None = None,
                    config: dict | None = None, cache: RunMemo | dict | None = None, store_all: bool = True,
                    integrator: str = "fixed"):
    """Simulate ``design``'s closed loop with the package's simulator (``run.run``, CasADi backend).

    Returns (result, prep, t, X) with every stored full state ``X`` (rows) at times ``t``. ``cache``: a
    :class:`RunMemo` (a run of the same content is simulated once; see there) or a plain dict (content keys).
    """
    memo = cache if isinstance(cache, RunMemo) else None
    key, prep = _run_setup(design, scenario, horizon, eta0, v0, dt, config, integrator, memo, keyed=cache is not None)
    loop, sc = prep.loop, prep.scenario

    def compute():
        rhs = memo.compiled(loop, sc.method) if memo is not None else _fast_backend()
        if integrator == "reference":  # error-controlled solution; rows on the store grid, no full record
            result, _ = run(prep, backend=rhs, integrator="reference", reference_options=VERIFY_REFERENCE)
            return result, result.arrays["t"], None
        backend = _RecordingBackend(CasadiBackend(loop, sc.method))
        result, _ = run(prep, backend=backend, recheck_backend=rhs, reference_options=VERIFY_REFERENCE)
        ks = np.concatenate([np.array([0])] + [k for k in backend.k if len(k)])
        X = np.vstack([prep.x0()[None, :]] + [x for x in backend.x if len(x)])
        return result, ks * sc.dt, X

    if memo is not None:
        result, t, X = memo.get(key, compute)
    elif cache is not None:
        if key not in cache:
            cache[key] = compute()
        result, t, X = cache[key]
    else:
        result, t, X = compute()
    return result, prep, t, X


def _initial_points(claim: TrajectoryClaim, settings: Settings) -> list:
    """The initial conditions of a trajectory claim, (group, point): pins first, then Sobol and shell points,
    without repeats."""
    dom = claim.initial
    m = max(0, int(math.ceil(math.log2(max(1, settings.ic_samples if claim.samples is None else claim.samples)))))
    n_main = settings.ic_samples if claim.samples is None else claim.samples
    groups = sample_domain(dom, dataclasses.replace(settings, shell_log2=m, pin_n=1), log2=m, seed_offset=17)
    points: list[tuple[str, np.ndarray]] = []
    for gname, X in groups.items():
        take = X.shape[1] if gname.startswith("pin:") else (n_main if gname == "main" else max(1, n_main // 2))
        for j in range(min(take, X.shape[1])):
            points.append((gname, X[:, j]))
    points.sort(key=lambda p: not p[0].startswith("pin:"))  # pinned (e.g. the paper's) first
    uniq: list = []
    for g, x in points:
        if not any(np.array_equal(x, y) for _, y in uniq):
            uniq.append((g, x))
    return uniq


def _point_values(dom, x) -> dict:
    return {v.name: x[i : i + v.size] for v, i in zip(dom.variables, np.cumsum([0] + [v.size for v in dom.variables]))}


def planned_run_keys(claim, ctx: Context, settings: Settings | None = None) -> list:
    """The content keys of the simulations ``claim`` starts with (each initial condition of a trajectory claim; the
    Along run of a claim checked along a trajectory); a refinement that depends on the outcome is not planned."""
    settings = settings or ctx.settings
    memo = memo_of(ctx)
    if isinstance(claim, TrajectoryClaim):
        keys = []
        for _, x in _initial_points(claim, settings):
            eta0, v0 = claim.initial_state(_point_values(claim.initial, x))
            keys.append(_run_setup(claim.design, claim.scenario, claim.horizon, eta0=eta0, v0=v0, config=ctx.config,
                                   integrator=claim.integrator, memo=memo)[0])
        return keys
    al = getattr(claim, "along", None)
    if al is None or not settings.trajectory:
        return []
    return [_run_setup(al.design, al.scenario, al.horizon or settings.horizon, config=ctx.config, memo=memo)[0]]


def shared_run_keys(claims, ctx: Context, settings: Settings | None = None) -> tuple[dict, set]:
    """(demand, shared): how many of ``claims`` need each planned run, and the runs more than one needs."""
    demand: dict = {}
    for c in claims:
        try:
            keys = set(planned_run_keys(c, ctx, settings))
        except Exception:  # noqa: BLE001 - the claim reports its own failure when it runs; nothing to plan
            continue
        for k in keys:
            demand[k] = demand.get(k, 0) + 1
    return demand, {k for k, n in demand.items() if n > 1}


def trajectory_check(claim: Claim, ctx: Context, settings: Settings) -> dict:
    al = claim.along
    t0 = time.perf_counter()
    horizon = al.horizon or settings.horizon
    result, prep, ts, X = simulate_design(al.design, al.scenario, horizon, config=ctx.config, cache=memo_of(ctx))
    d = al.design
    state_syms = [d.t, ca.vertcat(d.eta, d.v, d.W)]
    coords = []
    for var in claim.domain.variables:
        if var.at_state is not None:
            coords.append(ca.SX(var.at_state))
        else:
            coords.append(ca.SX(as_column(al.fixed[var.name], var.size, f"{claim.label()} fixed '{var.name}'")))
    G = ca.Function("sblf_verify_coords", state_syms, [ca.vertcat(*coords)], ["t", "x"], ["coords"])
    n = X.shape[0]
    C = np.asarray(G.map(n, "thread", settings.threads)(ts[None, :], X.T), dtype=float)
    ok = np.isfinite(C).all(axis=0)
    ev = claim.evaluate(C, settings.threads)
    r, viol, tol = claim.residual(ev)
    feasible = np.ones(n, dtype=bool)
    if ev["assume"].shape[0]:
        feasible = (ev["assume"] >= 0).all(axis=0)
    # states outside an open bound (e.g. the step that crossed the barrier) are outside the domain of
    # definition of the sides: excluded, and counted
    inside = np.ones(n, dtype=bool)
    i = 0
    for var in claim.domain.variables:
        if var.gap > 0:
            c = C[i : i + var.size]
            inside &= ((c > var.lo[:, None]) & (c < var.hi[:, None])).all(axis=0)
        i += var.size
    finite = np.isfinite(ev["lhs"]).all(axis=0) & np.isfinite(ev["rhs"]).all(axis=0)
    use = ok & feasible & inside & finite
    rel = np.where(use[None, :], viol / tol, -np.inf)
    worst = Worst()
    worst.update(rel, viol, tol, ev["lhs"], ev["rhs"], C, "trajectory")
    info: dict = {
        "method": "trajectory",
        "law": d.law,
        "variant": d.variant,
        "points": int(use.sum()),
        "excluded": {"outside_open_bounds": int((~inside).sum()), "non_finite_sides": int((inside & ~finite).sum()),
                     "outside_assumptions": int((~feasible).sum())},
        "horizon_s": float(horizon),
        "dt_s": float(al.scenario.dt),
        "simulation": result.status,
        "simulation_message": result.message,
        "fixed": {k: (np.asarray(v).tolist() if np.asarray(v).size <= 6 else f"{np.asarray(v).size} values")
                  for k, v in al.fixed.items()},
        "worst_relative": finite_or_none(worst.rel),
        "worst_violation": finite_or_none(worst.viol),
        "found_violation": bool(worst.rel > 1.0),
    }
    if al.note:
        info["note"] = al.note
    if al.V is not None and claim.n_out == 1:
        Vexpr = claim.domain.apply(al.V)
        FV = ca.Function("sblf_verify_V", [claim.domain.x], [Vexpr])
        V = np.asarray(FV.map(n, "thread", settings.threads)(C), dtype=float).ravel()
        h = float(al.scenario.dt)
        lhs = ev["lhs"][0]
        idx = np.arange(2, n - 3)  # central differences with h and 2h; the last stored steps excluded
        if idx.size:
            Dh = (V[idx + 1] - V[idx - 1]) / (2 * h)
            D2h = (V[idx + 2] - V[idx - 2]) / (4 * h)
            good = np.isfinite(Dh) & np.isfinite(D2h) & np.isfinite(lhs[idx]) & use[idx]
            idx, Dh, D2h = idx[good], Dh[good], D2h[good]
            fd_tol = np.abs(Dh - D2h) + 1e-6 * (1 + np.abs(lhs[idx]))
            err = np.abs(lhs[idx] - Dh)
            q = err / fd_tol
            j = int(np.argmax(q)) if q.size else 0
            info["fd_check"] = {
                "what": "symbolic V_dot (the claim's lhs) vs central difference of V(t) along the stored states",
                "points": int(idx.size),
                "max_abs_error": finite_or_none(err.max()) if err.size else None,
                "max_error_over_allowance": finite_or_none(q.max()) if q.size else None,
                "allowance": "|D_h - D_2h| + 1e-6 (1 + |V_dot|) (Richardson estimate of the FD error)",
                "at_t": finite_or_none(ts[idx[j]]) if q.size else None,
                "consistent": bool(q.size == 0 or q.max() <= 1.0),
                "max_rel_error": finite_or_none(np.max(err / (1e-12 + np.abs(Dh) + np.abs(lhs[idx])))) if err.size else None,
            }
            # the claim with the finite difference in place of the symbolic lhs (independent of AD)
            rhs = ev["rhs"][0][idx]
            rfd = (Dh - rhs) if claim.sense == "<=" else (rhs - Dh)
            vfd = np.abs(rfd) if claim.kind != "inequality" else rfd
            tfd = tol[0][idx] + fd_tol
            relfd = vfd / tfd
            if relfd.size:
                k = int(np.argmax(relfd))
                info["fd_claim"] = {"worst_relative": finite_or_none(relfd[k]), "worst_violation": finite_or_none(vfd[k]), "at_t": finite_or_none(ts[idx[k]]),
                                    "found_violation": bool(relfd[k] > 1.0)}
    info["seconds"] = round(time.perf_counter() - t0, 3)
    return {"info": info, "worst": worst}


def verify_trajectory_claim(claim: TrajectoryClaim, ctx: Context, settings: Settings, log) -> ClaimResult:
    t_start = time.perf_counter()
    dom = claim.initial
    points = _initial_points(claim, settings)
    runs = []
    worst = None
    for gname, x in points:
        pt = _point_values(dom, x)
        eta0, v0 = claim.initial_state(pt)
        t0 = time.perf_counter()
        result, prep, _, _ = simulate_design(claim.design, claim.scenario, claim.horizon, eta0=eta0, v0=v0,
                                             config=ctx.config, cache=memo_of(ctx), integrator=claim.integrator)
        meas = claim.measure(result, prep)
        viol = meas["lhs"] - meas["rhs"]
        cls = meas.get("class")
        if cls is not None:  # decided by the verdict class (re-checked), not by a fixed-step number
            failed = cls in ("crossed", "diverged", "nonfinite")
        else:
            failed = viol >= 0 if claim.strict else viol > 0
        rec = {"group": gname, "class": cls, "initial": {k: [float(a) for a in np.ravel(v)] for k, v in pt.items()},
               "eta0": [float(a) for a in eta0], "v0": [float(a) for a in v0], "lhs": finite_or_none(meas["lhs"]),
               "rhs": finite_or_none(meas["rhs"]), "violation": finite_or_none(viol), "fails": bool(failed), "info": meas.get("info", {}),
               "seconds": round(time.perf_counter() - t0, 3)}
        runs.append(rec)
        # decisive run: the first failing one (pins first, e.g. the paper's initial condition); else the closest
        if worst is None or (failed and not worst["fails"]) or (not failed and not worst["fails"] and viol > worst["violation_raw"]):
            worst = dict(rec, violation_raw=viol, point=pt, eta0_arr=eta0, v0_arr=v0)
    max_viol = max((r["violation"] for r in runs if r["violation"] is not None), default=None)
    refine = []
    if worst is not None and worst["fails"]:
        t_cross = worst["info"].get("first_violation_t") or claim.horizon
        for r in claim.refine:
            dt = claim.scenario.dt / r
            t0 = time.perf_counter()
            result, prep, _, _ = simulate_design(claim.design, claim.scenario, min(claim.horizon, 1.05 * t_cross + 10 * claim.scenario.dt),
                                                 eta0=worst["eta0_arr"], v0=worst["v0_arr"], dt=dt, config=ctx.config,
                                                 cache=memo_of(ctx))
            meas = claim.measure(result, prep)
            refine.append({"dt_s": dt, "lhs": finite_or_none(meas["lhs"]), "first_violation_t": meas["info"].get("first_violation_t"),
                           "info": meas.get("info", {}), "seconds": round(time.perf_counter() - t0, 3)})
    n_fail = sum(r["fails"] for r in runs)
    n_unresolved = sum(r.get("class") == "unresolved" for r in runs)
    if n_fail:
        ts = [r["info"].get("first_violation_t") for r in runs if r["fails"]]
        ts = [t for t in ts if t is not None]
    methods = [
        {"method": "sampling:sobol", "what": "initial conditions (Sobol over the domain, shells, pins); one simulation each",
         "points": len(runs), "violations": n_fail, "unresolved": n_unresolved, "runs": runs,
         "earliest_crossing_t": (min(ts) if n_fail and ts else None)},
        {"method": "optimizer", "ran": False,
         "reason": "maximising over initial conditions needs a derivative through a full closed-loop simulation "
                   "(1542 states for the NN law); out of the time budget -- the worst sampled run is reported instead"},
        {"method": "trajectory", "what": "package simulator (sblf_tools.run, CasADi backend, fixed step; every run "
                                         "that stops re-checked by the error-controlled reference integrator)",
         "horizon_s": claim.horizon, "dt_s": claim.scenario.dt, "refinement": refine},
    ]
    if worst is not None and worst["fails"]:
        verdict = "refuted"
        detail = (worst["info"].get("tracking") + " (reference solution over the horizon)" if worst["info"].get("tracking")
                  else "a crossing the reference integrator confirms")
        cex = {"point": {k: [float(a) for a in np.ravel(v)] for k, v in worst["point"].items()},
               "eta0": worst["eta0"], "v0": worst["v0"], "lhs": worst["lhs"], "rhs": worst["rhs"],
               "violation": worst["violation"], "method": "trajectory", "group": worst["group"], "info": worst["info"],
               "refinement": refine}
        decided = "trajectory"
    elif n_unresolved:
        verdict, cex, detail = "not-refuted", None, "undecided: runs end in integration breakdowns"
        decided = (f"trajectory: {n_unresolved} of {len(runs)} runs end in an integration breakdown (unresolved), "
                   f"none crosses")
    else:
        verdict, cex, decided = "not-refuted", None, "trajectory (all sampled initial conditions)"
        detail = "no sampled run violates it"
    margin = None
    if worst is not None and verdict == "not-refuted" and not n_unresolved:
        margin = {"value": finite_or_none(-worst["violation_raw"]), "where": worst["initial"], "group": worst["group"]}
    res = ClaimResult(claim=claim, verdict=verdict, worst_violation=max_viol,
                      counterexample=cex, samples=len(runs), optimizer_starts=0, methods=methods,
                      seconds=time.perf_counter() - t_start, decided_by=decided, margin=margin,
                      violation_set=None, notes=_trajectory_notes(claim, worst, refine), detail=detail)
    if log:
        log(result_line(res))
    return res


def _trajectory_notes(claim, worst, refine) -> list:
    if worst is None or not worst["fails"]:
        return []
    info = worst["info"]
    notes = [f"the decisive run (first failing; pinned initial conditions first) ends {info.get('class')}: "
             f"{info.get('reference_message') or info.get('message', '')}"]
    if refine:
        ts = [info.get("first_violation_t")] + [r.get("first_violation_t") for r in refine]
        dts = [claim.scenario.dt] + [r["dt_s"] for r in refine]
        notes.append("crossing time vs step: " + ", ".join(f"dt = {d:g} s: t = {t}" for d, t in zip(dts, ts)))
    if "max_V2_inside" in info:
        v2max = info["max_V2_inside"]
        gap = float(np.min(claim.design.Nb)) * math.exp(-2 * v2max) / 2
        notes.append(
            f"V2 = V1 + z2^T M z2 / 2 stays bounded up to the crossing (max {v2max:.4g}, last inside "
            f"{info.get('V2_last_inside', float('nan')):.4g}; V1 last inside {info.get('V1_last_inside', float('nan')):.4g}). "
            f"A bounded V2 keeps the exact solution at a gap >= ~Nb e^(-2 V2) ~ {gap:.2g} from the barrier, held by a "
            f"control that grows like 1/gap; no fixed-step double-precision realisation resolves that, so the "
            f"crossing is what every implementation of the law does, while the exact-arithmetic solution is not "
            f"shown to cross"
        )
    return notes
