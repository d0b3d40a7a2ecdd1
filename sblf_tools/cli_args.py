"""What every subcommand shares: the design and output arguments, the configuration they name, the backend.

Library modules never import the command line; the command modules (``cli``, ``sweep_cli``, ``report_cli``,
``montecarlo_cli``, ``codegen.cli``, ``verify.cli``) import these helpers from here.
"""

from __future__ import annotations

import argparse
import sys

from .config import LAWS, SCENARIOS, VARIANTS, default_config, load_toml, scenario_overlay
from .errors import UsageError

__all__ = ["user_config", "select_backend", "reference_options_from_args", "add_integrator_args", "add_design_args",
           "add_force_arg"]


def user_config(args, tables: dict | None = None) -> dict:
    """The configuration the options name; a scenario file's ``[uncertainty]`` table (the study of
    ``sblf montecarlo``) goes into ``tables`` and is not part of the scenario."""
    user = scenario_overlay(getattr(args, "scenario", None) or "paper")
    if getattr(args, "config", None):
        from .config import _merge

        user = _merge(default_config(), user)
        loaded = load_toml(args.config)
        extra = loaded.pop("uncertainty", None)
        if tables is not None and extra is not None:
            tables["uncertainty"] = extra
        user = _merge(user, loaded)
    sim = dict(user.get("sim", {}))
    if getattr(args, "t_final", None) is not None:
        sim["t_final"] = args.t_final
    if getattr(args, "dt", None) is not None:
        sim["dt"] = args.dt
    if sim:
        user = dict(user)
        user["sim"] = sim
    return user


def reference_options_from_args(args):
    """ReferenceOptions from --ref-method/--rtol/--atol/--near-gap (bad values: exit 2 before any work)."""
    from .reference_integrator import ReferenceOptions

    kwargs = {}
    for name in ("ref_method", "rtol", "atol", "near_gap"):
        value = getattr(args, name, None)
        if value is not None:
            kwargs["method" if name == "ref_method" else name] = value
    try:
        return ReferenceOptions(**kwargs)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def add_integrator_args(parser: argparse.ArgumentParser, integrator: bool = True) -> None:
    """--integrator, --no-recheck and the reference integrator's options (simulate, sweep, reproduce)."""
    from .reference_integrator import METHODS

    if integrator:
        parser.add_argument("--integrator", choices=("fixed", "reference"), default="fixed",
                            help="fixed: fixed-step simulator (default, C or CasADi backend); reference: "
                                 "error-controlled scipy integrator with event location")
    parser.add_argument("--no-recheck", action="store_true",
                        help="do not re-examine a fixed-step run that stops (barrier, divergence, NaN) "
                             "with the reference integrator")
    parser.add_argument("--ref-method", choices=tuple(METHODS), default=None,
                        help="reference integrator method (default DOP853)")
    parser.add_argument("--rtol", type=float, default=None, help="reference integrator rtol (default 1e-10)")
    parser.add_argument("--atol", type=float, default=None, help="reference integrator atol (default 1e-12)")
    parser.add_argument("--near-gap", type=float, default=None,
                        help="near-contact threshold on 1 - |z1_i|/Nb_i (default 1e-3)")


def select_backend(requested: str | None, quiet: bool) -> str:
    if requested == "casadi":
        return "casadi"
    try:
        from .codegen import compiler_available
    except ImportError:
        if requested == "c":
            raise UsageError("the compiled backend is not available in this build (sblf_tools.codegen missing)")
        return "casadi"
    if compiler_available():
        from .cache import BuildCache

        BuildCache().check(write=True)  # an unusable SBLF_CACHE_DIR: one line, exit 2, before any work
        return "c"
    if requested == "c":
        raise UsageError("--backend c needs a C compiler (set CC or install gcc); none was found")
    print("warning: no C compiler found; using the CasADi backend", file=sys.stderr)
    return "casadi"


def add_design_args(parser: argparse.ArgumentParser, scenario: bool = True) -> None:
    """--law, --variant, [--scenario,] --config: how every subcommand names the design it works on."""
    parser.add_argument("--law", choices=LAWS, default="sblf-nn",
                        help="sblf-ideal: model-based law (18); sblf-nn: adaptive law (20)-(21); quad-*: the same "
                             "without constraints (V1 = z1^T z1 / 2)")
    parser.add_argument("--variant", choices=VARIANTS, default="printed",
                        help="printed: as in the paper; minimal: corrected coupling term; corrected: the laws under "
                             "which the printed Lyapunov identities hold")
    if scenario:
        parser.add_argument("--scenario", choices=tuple(SCENARIOS), default="paper",
                            help="named scenario the config file (if any) is applied on top of")
    parser.add_argument("--config", metavar="FILE.toml", help="scenario file (see `sblf config show`)")


def add_force_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--force", action="store_true",
                        help="write into an --out that holds files sblf did not write (same-named files are "
                             "replaced; no other file is touched or deleted)")


