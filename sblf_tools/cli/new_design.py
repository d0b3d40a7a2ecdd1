"""``sblf new-design NAME [--out DIR]``."""

from __future__ import annotations

import sys

from ..design.new_design import write_new_design

__all__ = ["register_cli"]


def _cmd_new_design(args) -> int:
    path = write_new_design(args.name, args.out, force=args.force)
    print(f"wrote {path}; try: sblf simulate --design {path} --out runs/{args.name}", file=sys.stderr)
    return 0


def register_cli(sub) -> None:
    p = sub.add_parser("new-design", help="write a commented starting design declaration (runs as written)")
    p.add_argument("name", metavar="NAME", help="design name (the file is DIR/NAME.py)")
    p.add_argument("--out", default="designs", metavar="DIR", help="directory of the new file")
    p.add_argument("--force", action="store_true", help="replace an existing DIR/NAME.py")
    p.set_defaults(func=_cmd_new_design)
