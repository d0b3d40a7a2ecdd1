"""What every subcommand shares: the design and output arguments, the configuration they name, the backend.

Library modules never import the command line; the command modules (``cli``, ``sweep_cli``, ``report_cli``,
``montecarlo_cli``, ``codegen.cli``, ``verify.cli``) import these helpers from here.
"""

from __future__ import annotations

import argparse
import sys

from ..codegen import compiler_available
from ..codegen.cache import BuildCache
from ..design.declared import prepare_declared
from ..paper.config import LAWS, SCENARIOS, VARIANTS, default_config, scenario_overlay
from ..paper.preparation import prepare
from ..sim.reference_integrator import METHODS, ReferenceOptions
from ..util.errors import ConfigError, UsageError
from ..util.toml import load_toml, merge_tables

__all__ = ["user_config", "select_backend", "reference_options_from_args", "add_integrator_args", "add_design_args",
           "add_force_arg", "prepare_from_args", "paper_law", "refuse_design_config"]


def user_config(args, tables: dict | None = None) -> dict:
    """The configuration the options name; a scenario file's ``[uncertainty]`` table (the study of
    ``sblf montecarlo``) goes into ``tables`` and is not part of the scenario."""
    user = scenario_overlay(getattr(args, "scenario", None) or "paper")
    if getattr(args, "config", None):
        user = merge_tables(default_config(), user)
        loaded = load_toml(args.config)
        extra = loaded.pop("uncertainty", None)
        if tables is not None and extra is not None:
            tables["uncertainty"] = extra
        user = merge_tables(user, loaded)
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
    if compiler_available():
        BuildCache().check(write=True)  # an unusable SBLF_CACHE_DIR: one line, exit 2, before any work
        return "c"
    if requested == "c":
        raise UsageError("--backend c needs a C compiler (set CC or install gcc); none was found")
    print("warning: no C compiler found; using the CasADi backend", file=sys.stderr)
    return "casadi"


def add_design_args(parser: argparse.ArgumentParser, scenario: bool = True, design: bool = True) -> None:
    """--design, --law, --variant, [--scenario,] --config: how every subcommand names the design it works on."""
    if design:
        parser.add_argument("--design", metavar="FILE.py",
                            help="a design declaration (designs/*.py, `sblf new-design`); --law / --variant are then "
                                 "passed to its declare(); without it, the paper's design (Zhao, He, Ge 2014)")
    parser.add_argument("--law", choices=LAWS, default=None,
                        help="the paper's law (default sblf-nn): sblf-ideal: model-based law (18); sblf-nn: adaptive "
                             "law (20)-(21); quad-*: the same without constraints (V1 = z1^T z1 / 2)")
    parser.add_argument("--variant", default=None, metavar="NAME",
                        help=f"the paper's variant (default printed; {', '.join(VARIANTS)}): printed as in the paper, "
                             f"minimal with the corrected coupling term, corrected the laws under which the printed "
                             f"Lyapunov identities hold; with --design, one of the declaration's VARIANTS")
    if scenario:
        parser.add_argument("--scenario", choices=tuple(SCENARIOS), default="paper",
                            help="named scenario the config file (if any) is applied on top of")
    parser.add_argument("--config", metavar="FILE.toml", help="scenario file (see `sblf config show`)")


def paper_law(args) -> tuple[str, str]:
    """(law, variant) of the paper's design named by the options (defaults sblf-nn, printed)."""
    law = getattr(args, "law", None) or "sblf-nn"
    variant = getattr(args, "variant", None) or "printed"
    if variant not in VARIANTS:
        raise ConfigError(f"--variant {variant!r} is not valid; valid: {', '.join(VARIANTS)} (or --design FILE.py "
                          f"with its own variants)")
    return law, variant


def refuse_design_config(args) -> None:
    """--design carries its own settings: a scenario file or a named scenario would silently not apply."""
    if getattr(args, "design", None) and (getattr(args, "config", None) or getattr(args, "scenario", "paper") != "paper"):
        raise UsageError("--config / --scenario configure the paper's design; a --design declaration carries its own "
                         "settings (edit the file, or use --t-final / --dt)")


def prepare_from_args(args, user: dict | None = None, parametric: bool = False):
    """The Prepared run the options name: the declaration of --design, or the paper's design."""
    if getattr(args, "design", None):
        refuse_design_config(args)
        return prepare_declared(args.design, law=getattr(args, "law", None), variant=getattr(args, "variant", None),
                                t_final=getattr(args, "t_final", None), dt=getattr(args, "dt", None),
                                parametric=parametric)

    law, variant = paper_law(args)
    return prepare(user, law, variant, parametric=parametric)


def add_force_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--force", action="store_true",
                        help="write into an --out that holds files sblf did not write (same-named files are "
                             "replaced; no other file is touched or deleted)")


