"""sblf_tools: symbolic BLF backstepping design, verification and C code generation (CasADi).

Reference design: Zhao, He, Ge, "Adaptive Neural Network Control of a Fully Actuated Marine
Surface Vessel With Multiple Output Constraints", IEEE TCST 22(4), 2014.

The data path, one subpackage per stage (each imports only the stages to its left and ``util``)::

    model/         plant, reference, constraint, barrier, RBF network
      -> design/   Declaration -> derive() -> Design -> build_closed_loop() -> ClosedLoop
      -> paper/    the paper's Scenario and declaration: build_design(), prepare() -> Prepared
      -> sim/      fixed-step simulate(), verdicts, the error-controlled reference integrator
      -> codegen/  the closed loop as C: build_library(), CBackend, sblf_sim
      -> run       run(prepared): a finished, recorded run with its verdict
      -> plots/, studies/ (sweeps, Monte Carlo), verify/ (claims proved / refuted)
      -> report/   reproduce() and design reports
      -> cli/      the sblf command

The names below are the top-level API (``import sblf_tools as sb; sb.prepare(...); sb.run(...)``).
"""

from .util import interrupt
from .version import __version__

# A Ctrl-C during the import of CasADi (its overload dispatch clears a pending KeyboardInterrupt) would be lost.
with interrupt.watched():
    from .design.closed_loop import ClosedLoop, build_closed_loop
    from .design.derive import Design
    from .design.prepared import Prepared
    from .model.barrier import ablf_scalar, quadratic_v1, sblf_scalar, sblf_v1
    from .model.reference import Reference, paper_reference, reference_from_expr
    from .model.vessel import Vessel, build_cybership, custom_vessel
    from .paper.config import Scenario, default_config, resolve
    from .paper.declaration import build_vessel
    from .paper.design import Interpretation, build_design
    from .paper.preparation import prepare
    from .run import run
    from .sim.simulate import CasadiBackend, SimulationResult, simulate, step_function
    from .util.errors import ConfigError
    from .util.toml import dump_toml, load_toml
    interrupt.check()

__all__ = [
    "__version__",
    "Design",
    "Interpretation",
    "build_design",
    "ablf_scalar",
    "quadratic_v1",
    "sblf_scalar",
    "sblf_v1",
    "ClosedLoop",
    "build_closed_loop",
    "ConfigError",
    "Scenario",
    "default_config",
    "dump_toml",
    "load_toml",
    "resolve",
    "Reference",
    "paper_reference",
    "reference_from_expr",
    "Prepared",
    "prepare",
    "run",
    "CasadiBackend",
    "SimulationResult",
    "simulate",
    "step_function",
    "Vessel",
    "build_cybership",
    "build_vessel",
    "custom_vessel",
]
