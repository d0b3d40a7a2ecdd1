"""The ``sblf`` command line.

Subcommands live in small ``_cmd_*`` functions; each validates its input before any long work and
turns expected errors (ConfigError, ValueError from bad input) into one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import numpy as np

from ..codegen import set_build_notes
from ..paper.config import SCENARIOS, resolve, scenario_overlay
from ..run import run
from ..sim.verdict import summary_line
from ..util import interrupt
from ..util.errors import ConfigError
from ..util.outdir import claim
from ..util.toml import dump_toml
from ..version import __version__
from . import certify as certify_cli
from . import codegen as codegen_cli
from . import montecarlo as montecarlo_cli
from . import new_design as new_design_cli
from . import report as report_cli
from . import sweep as sweep_cli
from . import verify as verify_cli
from .args import (  # noqa: F401  (re-exported: the helpers every subcommand shares)
    add_design_args,
    add_force_arg,
    add_integrator_args,
    prepare_from_args,
    reference_options_from_args,
    select_backend,
    user_config,
)

_user_config = user_config  # former names, kept for callers of the Python API
_select_backend = select_backend

__all__ = ["main", "build_parser", "add_force_arg", "add_design_args", "add_integrator_args", "reference_options_from_args"]


from ..util.errors import UsageError  # noqa: E402  (re-exported: bad input, exit code 2)


def _cmd_simulate(args) -> int:
    ref_options = reference_options_from_args(args)
    user = _user_config(args)
    # the configuration or declaration, the compiler and cache, then the output directory: all before any work
    if args.design:
        prep = prepare_from_args(args)
    else:
        resolve(user)
    backend = _select_backend(args.backend, quiet=args.quiet)
    if args.fast and (backend != "c" or args.integrator != "fixed"):
        raise UsageError("--fast needs the compiled backend and the fixed-step integrator (--backend c)")
    out = claim(args.out, "simulate", force=args.force)
    if not args.design:
        prep = prepare_from_args(args, user)
    if args.quiet and backend == "c":
        set_build_notes(None)  # no "compiling ..." line either
    if not args.quiet:
        sc = prep.scenario
        how = (f"{sc.n_steps} {sc.method} steps of {sc.dt:g} s, backend {backend}"
               + (" (fast mode: not bitwise equal to the CasADi backend)" if args.fast else "")
               if args.integrator == "fixed" else
               f"reference integrator {ref_options.method} (rtol {ref_options.rtol:g}, atol {ref_options.atol:g}) "
               f"to t = {sc.t_final:g} s, right-hand side from the {backend} backend")
        what = f"design {prep.config['design']['name']}, " if args.design else ""
        print(f"sblf simulate: {what}law {prep.law}, variant {prep.variant}, {prep.loop.n_states} states, {how}",
              file=sys.stderr)
    with interrupt.guard():  # SIGINT/SIGTERM: the run stops at the next chunk and its partial trajectory is written
        result, record = run(prep, backend=backend, out_dir=args.out, quiet=args.quiet, integrator=args.integrator,
                             recheck=not args.no_recheck, reference_options=ref_options, fast=args.fast)
        stopped_by = interrupt.requested()
    out.record(*record["files"])
    out.finish()
    m = result.metrics
    verdict = result.extra["verdict"]
    if not args.quiet:
        z1_end = result.arrays["z1"][-1]
        violated = m["constraint_violated"]
        kept = ("violated" if violated else "kept") if violated is not None else f"undecided ({verdict['class']})"
        recheck = result.extra.get("recheck")
        recheck_txt = f"\n  re-check: {recheck['message']}" if recheck else ""
        print(
            f"{result.message}{recheck_txt}\n"
            f"  {summary_line(verdict)}\n"
            f"  z1(t_end = {result.arrays['t'][-1]:.6g} s) = {_vec(np.atleast_1d(z1_end))}; "
            + (f"max_t |z1_i|/Nb_i = {_vec(m['max_ratio'])}; max_t |eta_i|/Nc1_i = "
               f"{_vec(m.get('max_eta_ratio', [None] * 3))} (x, y, psi)" if not args.design else
               f"max_t of z1_i / bound_i = {_vec(m['max_ratio'])} ({', '.join(prep.loop.axis_names)})")
            + f"; constraint {kept}\n"
            f"  rms z1 over the last 10% = {_vec(m['rms_z1_tail'])}; max |tau| = {_vec(m['max_abs_tau'])}; "
            f"wall {result.wall_s:.2f} s\n"
            f"  wrote {', '.join(f'{args.out}/{f}' for f in record['files'])}",
            file=sys.stderr,
        )
    if stopped_by:
        print(f"sblf: interrupted by {stopped_by}; the partial trajectory is in {args.out}", file=sys.stderr)
        return 130
    return 0 if verdict["class"] == "kept" and result.status == "completed" else 3


def _vec(values) -> str:
    values = list(values)
    return "[" + ", ".join("-" if v is None else f"{v:.4g}" for v in values) + "]"


def _cmd_config_show(args) -> int:
    sys.stdout.write(dump_toml(resolve(scenario_overlay(args.scenario))[0]))
    return 0


class _DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows "(default: X)" where there is a default to show (not for flags, nor for None = "from the config")."""

    def _get_help_string(self, action):
        if action.default in (None, False, argparse.SUPPRESS) or action.help is None:
            return action.help
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """Every (sub)command shows its defaults in --help."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message):
        """One line, exit 2 (argparse prints the whole usage block first; --help has it)."""
        self.exit(2, f"sblf: error: {message}; see `{self.prog} --help`\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="sblf",
        description="SBLF backstepping with adaptive NNs (Zhao, He, Ge 2014): simulate, verify, generate C.",
    )
    parser.add_argument("--version", action="version", version=f"sblf_tools {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = sub.add_parser("simulate", help="closed-loop simulation (fixed-step, or the reference integrator) with a verdict")
    add_design_args(sim)
    sim.add_argument("--t-final", type=float, metavar="S", help="horizon in s (overrides sim.t_final)")
    sim.add_argument("--dt", type=float, metavar="S", help="fixed step in s (overrides sim.dt; must divide the horizon)")
    sim.add_argument("--backend", choices=("c", "casadi"), default=None,
                     help="c (compiled, default where a compiler exists) or casadi (VM)")
    add_integrator_args(sim)
    sim.add_argument("--fast", action="store_true",
                     help="opt-in fast mode of the C backend: -O3 -march=native, a fast-math subset and a vector exp "
                          "(NOT bitwise equal to the CasADi backend; deviation in benchmarks/RESULTS.md); recorded "
                          "in run.json")
    sim.add_argument("--quiet", action="store_true", help="no progress on stderr")
    sim.add_argument("--out", required=True, metavar="DIR")
    add_force_arg(sim)
    sim.set_defaults(func=_cmd_simulate)

    cfg = sub.add_parser("config", help="scenario configuration")
    cfg_sub = cfg.add_subparsers(dest="config_command", required=True)
    show = cfg_sub.add_parser("show", help="print the full default configuration as TOML")
    show.add_argument("--scenario", choices=tuple(SCENARIOS), default="paper")
    show.set_defaults(func=_cmd_config_show)

    for register in _extensions():
        register(sub)
    return parser


def _extensions():
    """Subcommands defined beside this module (codegen and cache, verify, report and reproduce, sweep, montecarlo,
    new-design)."""
    return [codegen_cli.register_cli, verify_cli.register_cli, report_cli.register_cli, sweep_cli.register_cli,
            montecarlo_cli.register_cli, new_design_cli.register_cli, certify_cli.register_cli]


def _sigterm_as_interrupt(signum, frame):  # noqa: ARG001
    raise KeyboardInterrupt  # clean-up (compiler process groups, sweep workers) runs as for Ctrl-C


def main(argv: list[str] | None = None) -> int:

    parser = build_parser()
    args = parser.parse_args(argv)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)

    notes = set_build_notes(None)  # a --quiet command silences the compiling line; restored below
    set_build_notes(notes)
    try:
        with interrupt.watched():  # a Ctrl-C whose KeyboardInterrupt CasADi swallowed ends the command at a check()
            return int(args.func(args) or 0)
    except (ConfigError, UsageError) as exc:
        print(f"sblf: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sblf: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # the file system failed under a running command (disk full, permissions changed)
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"sblf: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 1
    finally:
        set_build_notes(notes)
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
