"""From a prepared design to a finished, recorded run: what ``sblf simulate`` does, as a function."""

from __future__ import annotations

from .codegen import BuildOptions, CBackend, build_library
from .codegen.jacobians import use_cached_jacobian
from .design.prepared import Prepared
from .sim.reference_integrator import (
    ReferenceOptions,
    RhsEvaluator,
    casadi_evaluator,
    compiled_evaluator,
    integrate_reference,
)
from .sim.simulate import CasadiBackend, SimulationResult, progress_printer, simulate, versions, write_run
from .sim.verdict import apply_verdict, classify, combine_with_recheck
from .util import interrupt
from .util.errors import UsageError
from .util.provenance import TIMINGS_FILE, write_timings

__all__ = ["make_backend", "make_evaluator", "run", "run_reference", "BACKENDS", "INTEGRATORS"]

BACKENDS = ("casadi", "c")
INTEGRATORS = ("fixed", "reference")


def make_backend(prep: Prepared, backend: str = "casadi", fast: bool = False):
    """The fixed-step backend ``backend``; ``fast=True`` (C only): the opt-in fast mode (BuildOptions.fast)."""
    if fast and backend != "c":
        raise UsageError(f"fast mode needs the compiled backend (backend = 'c'), not {backend!r}")
    if backend == "casadi":
        return CasadiBackend(prep.loop, prep.scenario.method)
    if backend == "c":
        return CBackend(prep.loop, prep.scenario.method, label=f"{prep.law}/{prep.variant}" + ("/fast" if fast else ""),
                        options=BuildOptions(fast=True) if fast else None)
    raise UsageError(f"backend = {backend!r} is not valid; valid: {', '.join(BACKENDS)}")


def make_evaluator(prep: Prepared, backend) -> RhsEvaluator:
    """The right-hand side for the reference integrator: the compiled library of ``backend`` if it has one
    (a CBackend or the name "c"), else the CasADi VM."""
    library = getattr(backend, "library", None)
    if library is None and backend == "c":
        library = build_library(prep.loop, prep.scenario.method)
    p_value = getattr(backend, "p_value", None)
    if library is not None:
        return compiled_evaluator(prep.loop, library, p_value)
    return casadi_evaluator(prep.loop, p_value)


def fixed_label(prep: Prepared, backend_name: str) -> str:
    sc = prep.scenario
    return f"fixed-step {sc.method} dt = {sc.dt:g} s ({backend_name} backend)"


def run_reference(prep: Prepared, backend="casadi", options: ReferenceOptions | None = None, quiet: bool = True,
                  t_final: float | None = None) -> SimulationResult:
    """The error-controlled reference solution of ``prep`` (its verdict in ``extra["verdict"]``)."""
    sc = prep.scenario
    options = options or ReferenceOptions()
    evaluator = make_evaluator(prep, backend)
    use_cached_jacobian(prep.loop)
    result = integrate_reference(
        prep.loop, prep.x0(), sc.t_final if t_final is None else t_final, evaluator, options,
        store_dt=sc.dt * sc.store_every, divergence_limit=sc.divergence_limit, Nc1=sc.Nc1,
        p_value=getattr(backend, "p_value", None), progress=None if quiet else progress_printer(),
    )
    label = f"reference {options.method} rtol = {options.rtol:g}, atol = {options.atol:g} ({evaluator.name})"
    apply_verdict(result, classify(result, label, options.near_gap))
    return result


def run(prep: Prepared, backend="casadi", out_dir: str | None = None, quiet: bool = True,
        integrator: str = "fixed", recheck: bool = True,
        reference_options: ReferenceOptions | None = None, recheck_backend=None,
        timings: bool = True, fast: bool = False) -> tuple[SimulationResult, dict]:
    """Simulate ``prep`` and give the run its verdict; optionally write ``out_dir``.

    ``integrator="fixed"`` (default) runs the fixed-step simulator on ``backend`` (a name or a Backend
    object); a run that does not end ``kept`` is then re-examined by the reference integrator unless
    ``recheck=False`` (see :mod:`sblf_tools.sim.verdict`); its right-hand side comes from ``recheck_backend``
    (default: ``backend``'s compiled library if it has one, else the CasADi VM). ``integrator="reference"``
    runs the error-controlled reference integrator only. ``out_dir`` receives trajectory.npz and run.json
    (deterministic) and, with ``timings=True``, the wall times in the untracked timings.json; the names
    written are in ``record["files"]``.

    ``fast=True`` (backend "c" given by name): the opt-in fast mode of the compiled backend (BuildOptions.fast;
    not bitwise equal to the CasADi backend). ``record["fast"]`` says which mode ran (false for the CasADi
    backend and the exact C build) and ``record["fast_cflags"]`` the compiler flags of a fast build; a re-check
    then takes its right-hand side from the same fast library.
    """
    if integrator not in INTEGRATORS:
        raise UsageError(f"integrator = {integrator!r} is not valid; valid: {', '.join(INTEGRATORS)}")
    sc = prep.scenario
    reference_options = reference_options or ReferenceOptions()
    record = {
        "law": prep.law,
        "variant": prep.variant,
        "config": prep.config,
        "versions": versions(),
        "seed": sc.seed,
        "parameter_set": sc.parameter_set,
        "node_counts": prep.loop.design.node_counts(),
        "n_states": prep.loop.n_states,
        "actuator_tau_max": None if sc.tau_max is None else [float(v) for v in sc.tau_max],
    }
    if integrator == "reference":
        if fast:
            raise UsageError("fast mode is a fixed-step backend option; the reference integrator does not take it")
        result = run_reference(prep, backend, reference_options, quiet)
    else:
        be = make_backend(prep, backend, fast=fast) if isinstance(backend, str) else backend
        record["fast"] = bool(getattr(be, "fast", False))
        if record["fast"]:
            record["fast_cflags"] = list(be.library.manifest["compiler"]["cflags"])
        result = simulate(
            prep.loop,
            prep.x0(),
            sc.dt,
            sc.n_steps,
            be,
            store_every=sc.store_every,
            divergence_limit=sc.divergence_limit,
            progress=None if quiet else progress_printer(),
            Nc1=sc.Nc1,
        )
        result.extra["integrator"] = {"name": "fixed", "method": sc.method, "dt": sc.dt, "backend": be.name,
                                      "steps": int(round(result.arrays["t"][-1] / sc.dt))}
        verdict = classify(result, fixed_label(prep, be.name), reference_options.near_gap)
        if recheck and verdict["class"] not in ("kept", "interrupted") and not interrupt.requested():
            ref = run_reference(prep, be if recheck_backend is None else recheck_backend, reference_options, quiet=True)
            ref_end = ref.extra["stop"]["t"] if ref.status != "completed" else sc.t_final
            verdict = combine_with_recheck(verdict, ref.extra["verdict"], ref_end, sc.dt)
            result.extra["recheck"] = {"status": ref.status, "message": ref.message, "metrics": ref.metrics,
                                       "integrator": ref.extra["integrator"], "stop": ref.extra["stop"],
                                       "events": ref.extra["events"]}
            result.extra["recheck_result"] = ref
        apply_verdict(result, verdict)
    if out_dir is not None:
        files = write_run(out_dir, result, record)
        if timings:
            recheck_wall = getattr(result.extra.get("recheck_result"), "wall_s", None)
            write_timings(out_dir, "run", {"wall_s": result.wall_s, "recheck_wall_s": recheck_wall})
            files.append(TIMINGS_FILE)
        record["files"] = files
    return result, record
