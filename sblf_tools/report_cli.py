"""``sblf reproduce``: the command line of the paper reproduction (sblf_tools.report)."""

from __future__ import annotations

import sys

from .cli_args import add_force_arg, select_backend
from .report import reproduce

__all__ = ["register_cli"]


def _cmd_reproduce(args) -> int:
    backend = select_backend(args.backend, quiet=args.quiet)
    if args.quiet and backend == "c":
        from .codegen import set_build_notes

        set_build_notes(None)
    out = reproduce(args.out, backend=backend, quiet=args.quiet, with_sweep=not args.no_sweep,
                    with_verification=not args.no_verify, redraw_only=args.redraw, force=args.force)
    if not args.quiet:
        print(f"  wrote {out}/report.md, {out}/metrics.json, runs/, figures/", file=sys.stderr)
    return 0


def register_cli(sub) -> None:
    p = sub.add_parser("reproduce", help="the paper's Section IV + verification -> Markdown report")
    p.add_argument("--out", default="reports/paper", metavar="DIR")
    p.add_argument("--backend", choices=("c", "casadi"), default=None)
    p.add_argument("--no-sweep", action="store_true", help="skip the design study")
    p.add_argument("--no-verify", action="store_true", help="skip the verification")
    p.add_argument("--redraw", action="store_true",
                   help="simulate nothing: redraw figures and report from the runs saved under --out")
    p.add_argument("--quiet", action="store_true")
    add_force_arg(p)
    p.set_defaults(func=_cmd_reproduce)
