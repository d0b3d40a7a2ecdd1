"""A declared design as a run: from ``--design FILE.py`` to the Prepared closed loop every command runs.

The simulation settings come from the declaration's ``Simulation`` (``--t-final`` / ``--dt`` override them);
the record keeps the declaration file's name and SHA-256, the options, and the resolved settings.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..util import interrupt
from ..util.errors import DeclarationError
from .closed_loop import build_closed_loop
from .declaration import Declaration, load_declaration
from .derive import Design, derive
from .prepared import Prepared

__all__ = ["DeclaredScenario", "prepare_declared", "declared_design", "declared_record", "design_variants"]


@dataclass(frozen=True)
class DeclaredScenario:
    """The fields of config.Scenario that the simulators, the verdicts and the verifier read."""

    seed: int
    parameter_set: str
    tau_max: np.ndarray | None
    method: str
    dt: float
    t_final: float
    store_every: int
    divergence_limit: float
    eta0: np.ndarray
    v0: np.ndarray
    W0: float
    Nc1: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        return int(round(self.t_final / self.dt))


def declared_scenario(decl: Declaration, t_final: float | None = None, dt: float | None = None) -> DeclaredScenario:
    sim = decl.sim
    t_final = float(sim.t_final if t_final is None else t_final)
    dt = float(sim.dt if dt is None else dt)
    for flag, value in (("--t-final", t_final), ("--dt", dt)):
        if not (np.isfinite(value) and value > 0):
            raise DeclarationError(f"{flag} = {value!r} is out of range; valid: a finite number of seconds > 0")
    steps = t_final / dt
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise DeclarationError(f"t_final = {t_final:g} is not a whole number of steps of dt = {dt:g}; valid: e.g. "
                               f"{max(1, int(steps)) * dt:g} or {(int(steps) + 1) * dt:g} s")
    if round(steps) > 10**8:
        raise DeclarationError(f"t_final / dt = {steps:.3g} steps is out of range; valid: at most 1e8 steps per run")
    net = decl.law.network
    return DeclaredScenario(
        seed=int(sim.seed), parameter_set=f"declared:{decl.name}",
        tau_max=None if sim.tau_max is None else np.broadcast_to(np.asarray(sim.tau_max, float), (decl.n_axes,)).copy(),
        method=sim.method, dt=dt, t_final=t_final, store_every=int(sim.store_every),
        divergence_limit=float(sim.divergence_limit), eta0=np.atleast_1d(np.asarray(sim.eta0, float)),
        v0=np.atleast_1d(np.asarray(sim.v0, float)), W0=float(net.W0) if net is not None else 0.0,
    )


def declared_design(decl: Declaration, parametric: bool = False) -> Design:
    """derive() with the paper's own names for the paper's declaration (law sblf-nn etc.)."""
    return derive(decl, parametric=parametric, law_name=decl.info.get("law"))


def declared_record(path, decl: Declaration, options: dict, scenario: DeclaredScenario) -> dict:
    """What run.json's ``config`` holds for a declared design (no absolute paths)."""
    data = Path(path).read_bytes()
    return {
        "design": {"name": decl.name, "file": Path(path).name, "sha256": hashlib.sha256(data).hexdigest(),
                   "options": {k: v for k, v in options.items() if v is not None}, "variant": decl.variant,
                   "barrier": decl.barrier, "constraint": decl.constraint.kind, "law": decl.law.kind,
                   "n_axes": decl.n_axes, "axis_names": list(decl.plant.axis_names), "source": decl.source},
        "sim": {"t_final": scenario.t_final, "dt": scenario.dt, "method": scenario.method,
                "store_every": scenario.store_every, "eta0": scenario.eta0.tolist(), "v0": scenario.v0.tolist(),
                "W0": scenario.W0, "divergence_limit": scenario.divergence_limit,
                "tau_max": None if scenario.tau_max is None else scenario.tau_max.tolist()},
        "seed": scenario.seed,
    }


def prepare_declared(path, law: str | None = None, variant: str | None = None, t_final: float | None = None,
                     dt: float | None = None, parametric: bool = False) -> Prepared:
    """Load, check and derive the declaration ``path`` (options ``law`` / ``variant`` passed to its declare())."""
    options = {"law": law, "variant": variant}
    decl = load_declaration(path, **options)
    scenario = declared_scenario(decl, t_final, dt)
    with interrupt.watched():  # CasADi's overload dispatch swallows a KeyboardInterrupt now and then
        design = declared_design(decl, parametric)
        loop = build_closed_loop(design)
        interrupt.check()
    return Prepared(declared_record(path, decl, options, scenario), scenario, design.law, design.variant, loop)


def design_variants(path) -> tuple[str, ...]:
    """The declaration file's VARIANTS (or its default only)."""
    spec = importlib.util.spec_from_file_location("sblf_design_variants", Path(path))
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # noqa: BLE001
        raise DeclarationError(f"--design {path}: {type(exc).__name__}: {exc}") from None
    return tuple(getattr(module, "VARIANTS", ())) or ("",)


def design_certify_table(path) -> dict:
    """The declaration file's CERTIFY table (the ``[certify]`` keys of ``sblf certify``: the set its report
    certifies), or {} (the declared initial state, d = 0)."""
    spec = importlib.util.spec_from_file_location("sblf_design_certify", Path(path))
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # noqa: BLE001
        raise DeclarationError(f"--design {path}: {type(exc).__name__}: {exc}") from None
    table = getattr(module, "CERTIFY", {}) or {}
    if not isinstance(table, dict):
        raise DeclarationError(f"--design {path}: CERTIFY = {table!r}; valid: a dict of [certify] keys "
                               "(z1_frac, z2_max, d_max, ...)")
    return dict(table)


def replace_sim(prep: Prepared, **changes) -> Prepared:
    return dataclasses.replace(prep, scenario=dataclasses.replace(prep.scenario, **changes))
