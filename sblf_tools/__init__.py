"""sblf_tools: symbolic BLF backstepping design, verification and C code generation (CasADi).

Reference design: Zhao, He, Ge, "Adaptive Neural Network Control of a Fully Actuated Marine
Surface Vessel With Multiple Output Constraints", IEEE TCST 22(4), 2014.
"""

__version__ = "0.1.0"

from . import interrupt

# A Ctrl-C during the import of CasADi (its overload dispatch clears a pending KeyboardInterrupt) would be lost.
with interrupt.watched():
    from .backstepping import Design, Interpretation, build_design
    from .barrier import ablf_scalar, quadratic_v1, sblf_scalar, sblf_v1
    from .closed_loop import ClosedLoop, build_closed_loop
    from .config import ConfigError, Scenario, default_config, dump_toml, load_toml, resolve
    from .reference import Reference, paper_reference, reference_from_expr
    from .run import Prepared, prepare, run
    from .simulate import CasadiBackend, SimulationResult, simulate, step_function
    from .vessel import Vessel, build_cybership, build_vessel, custom_vessel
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
