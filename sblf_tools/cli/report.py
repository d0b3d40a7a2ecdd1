"""``sblf reproduce`` (the paper reproduction, sblf_tools.report, then the shipped designs' reports) and
``sblf report --design FILE`` (the report of one declared design, sblf_tools.report.design)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..codegen import set_build_notes
from ..report.design import write_design_report
from ..report.paper import reproduce
from ..util.errors import UsageError
from .args import add_force_arg, select_backend

__all__ = ["register_cli", "SHIPPED_DESIGNS"]

# The declared designs whose reports `sblf reproduce` writes next to the paper's (reports/<name>/).
SHIPPED_DESIGNS = ("two-link-manipulator", "vessel-corridor", "scalar")


def _quiet_builds(args, backend: str) -> None:
    if args.quiet and backend == "c":
        set_build_notes(None)


def _cmd_reproduce(args) -> int:
    backend = select_backend(args.backend, quiet=args.quiet)
    _quiet_builds(args, backend)
    designs = [] if args.no_designs or args.redraw else [Path("designs") / f"{n}.py" for n in SHIPPED_DESIGNS]
    missing = [str(p) for p in designs if not p.is_file()]
    if missing:
        raise UsageError(f"the shipped designs {', '.join(missing)} are not here; valid: run from the repository root "
                         f"(or pass --no-designs)")
    out = reproduce(args.out, backend=backend, quiet=args.quiet, with_sweep=not args.no_sweep,
                    with_verification=not args.no_verify, redraw_only=args.redraw, force=args.force)
    if not args.quiet:
        print(f"  wrote {out}/report.md, {out}/metrics.json, runs/, figures/", file=sys.stderr)

    for path in designs:
        target = Path(args.out).parent / path.stem
        if not args.quiet:
            print(f"sblf reproduce: design {path} -> {target}", file=sys.stderr)
        write_design_report(path, target, backend=backend, quiet=args.quiet, force=args.force,
                            verify=not args.no_verify)
    return 0


def _cmd_report(args) -> int:
    backend = select_backend(args.backend, quiet=args.quiet)
    _quiet_builds(args, backend)
    write_design_report(args.design, args.out, backend=backend, quiet=args.quiet, force=args.force,
                        verify=not args.no_verify, t_final=args.t_final, dt=args.dt)
    if not args.quiet:
        print(f"  wrote {args.out}/report.md, metrics.json, runs/, figures/, verification/", file=sys.stderr)
    return 0


def register_cli(sub) -> None:
    p = sub.add_parser("reproduce", help="the paper's Section IV + verification -> Markdown report, then the shipped "
                                         "designs' reports")
    p.add_argument("--out", default="reports/paper", metavar="DIR",
                   help="the paper's report; the shipped designs' reports go next to it (DIR/../<design>)")
    p.add_argument("--backend", choices=("c", "casadi"), default=None)
    p.add_argument("--no-sweep", action="store_true", help="skip the design study")
    p.add_argument("--no-verify", action="store_true", help="skip the verification")
    p.add_argument("--no-designs", action="store_true",
                   help=f"skip the reports of the shipped designs ({', '.join(SHIPPED_DESIGNS)})")
    p.add_argument("--redraw", action="store_true",
                   help="simulate nothing: redraw figures and report from the runs saved under --out")
    p.add_argument("--quiet", action="store_true")
    add_force_arg(p)
    p.set_defaults(func=_cmd_reproduce)

    r = sub.add_parser("report", help="the report of a declared design: every variant simulated, its generated "
                                      "claims verified, C code size -> Markdown + figures")
    r.add_argument("--design", required=True, metavar="FILE.py", help="the design declaration")
    r.add_argument("--out", required=True, metavar="DIR")
    r.add_argument("--backend", choices=("c", "casadi"), default=None)
    r.add_argument("--t-final", type=float, metavar="S", help="horizon in s (overrides the declaration's)")
    r.add_argument("--dt", type=float, metavar="S", help="fixed step in s (overrides the declaration's)")
    r.add_argument("--no-verify", action="store_true", help="skip the verification of the generated claims")
    r.add_argument("--quiet", action="store_true")
    add_force_arg(r)
    r.set_defaults(func=_cmd_report)
