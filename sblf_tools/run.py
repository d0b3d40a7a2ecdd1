"""From a configuration to a finished, recorded run: what ``sblf simulate`` does, as a function."""

from __future__ import annotations

from dataclasses import dataclass

from .backstepping import build_design
from .closed_loop import ClosedLoop, build_closed_loop
from .config import Scenario, resolve
from .simulate import CasadiBackend, SimulationResult, progress_printer, simulate, versions, write_run

__all__ = ["Prepared", "prepare", "make_backend", "run", "BACKENDS"]

BACKENDS = ("casadi", "c")


@dataclass
class Prepared:
    config: dict
    scenario: Scenario
    law: str
    variant: str
    loop: ClosedLoop

    def x0(self):
        sc = self.scenario
        return self.loop.initial_state(sc.eta0, sc.v0, sc.W0)


def prepare(user_config: dict | None = None, law: str = "sblf-nn", variant: str = "printed",
            overrides: dict | None = None, parametric: bool = False) -> Prepared:
    """Validate the configuration (before any heavy work) and build the closed loop.

    ``parametric=True`` keeps gains, barrier, NN rates and widths as runtime inputs p (one compiled
    library then serves a whole parameter sweep).
    """
    config, scenario = resolve(user_config, overrides)
    loop = build_closed_loop(build_design(scenario, law, variant, parametric=parametric))
    return Prepared(config, scenario, law, variant, loop)


def make_backend(prep: Prepared, backend: str = "casadi"):
    if backend == "casadi":
        return CasadiBackend(prep.loop, prep.scenario.method)
    if backend == "c":
        from .codegen import CBackend  # compiled backend, see codegen.py

        return CBackend(prep.loop, prep.scenario.method)
    raise ValueError(f"backend {backend!r}; valid: {', '.join(BACKENDS)}")


def run(prep: Prepared, backend="casadi", out_dir: str | None = None, quiet: bool = True) -> tuple[SimulationResult, dict]:
    """Simulate ``prep`` with ``backend`` (a name or a Backend object); optionally write ``out_dir``."""
    be = make_backend(prep, backend) if isinstance(backend, str) else backend
    sc = prep.scenario
    result = simulate(
        prep.loop,
        prep.x0(),
        sc.dt,
        sc.n_steps,
        be,
        store_every=sc.store_every,
        divergence_limit=sc.divergence_limit,
        progress=None if quiet else progress_printer(),
    )
    record = {
        "law": prep.law,
        "variant": prep.variant,
        "config": prep.config,
        "versions": versions(),
        "seed": sc.seed,
        "parameter_set": sc.parameter_set,
        "node_counts": prep.loop.design.node_counts(),
        "n_states": prep.loop.n_states,
    }
    if out_dir is not None:
        write_run(out_dir, result, record)
    return result, record
