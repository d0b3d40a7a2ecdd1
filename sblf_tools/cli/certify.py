"""`sblf certify`: a sublevel-set certificate of constraint satisfaction, ultimate bounds and peak torque.

Exit codes: 0 proved, 1 not-proved, 3 refuted, 2 bad input (one line naming the value, before any work).
"""

from __future__ import annotations

import argparse
import sys

from ..certify import certify_prepared, write_certificate
from ..paper.config import merge_tables
from ..util.errors import UsageError
from ..util.outdir import claim
from ..util.toml import load_toml
from .args import add_design_args, add_force_arg, prepare_from_args, user_config

__all__ = ["register_cli", "EXIT_CODES"]

EXIT_CODES = {"proved": 0, "not-proved": 1, "refuted": 3}


def _floats(text: str, flag: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{flag} {text!r} is not valid; valid: one number or comma-separated numbers per axis") from None
    if not values:
        raise UsageError(f"{flag} {text!r} holds no number; valid: one number or one per axis")
    return values


def _param_boxes(items: list[str]) -> dict:
    """--param-box KEY=REL (repeatable) -> {KEY: REL}; the keys and ranges are checked by certify.sets."""
    out = {}
    for item in items:
        key, sep, rel = item.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"--param-box {item!r} is not valid; valid: KEY=REL, e.g. plant.M=0.1")
        out[key.strip()] = _floats(rel, f"--param-box {key.strip()}=")[0]
    return out


def _split_config(args) -> dict | None:
    """The [certify] table of --config; the other tables stay the scenario's (refused with --design)."""
    if not getattr(args, "config", None):
        return None
    loaded = load_toml(args.config)
    table = loaded.pop("certify", None)
    if table is not None and not isinstance(table, dict):
        raise UsageError(f"{args.config}: [certify] must be a table; valid keys: see `sblf certify --help`")
    if args.design and loaded:
        raise UsageError(f"{args.config}: tables {', '.join(sorted(loaded))} configure the paper's design; with "
                         "--design only a [certify] table is read")
    args._scenario_tables = loaded
    return table or {}


def _cmd_certify(args) -> int:
    table = _split_config(args)
    overrides = {
        "z1_frac": _floats(args.z1_frac, "--z1-frac") if args.z1_frac is not None else None,
        "z2_max": _floats(args.z2_max, "--z2-max") if args.z2_max is not None else None,
        "d_max": _floats(args.d_max, "--d-max") if args.d_max is not None else None,
        "montecarlo_runs": args.mc_runs,
        "budget_seconds": args.budget_seconds,
        "budget_boxes": args.budget_boxes,
        "seed": args.seed,
    }
    if args.param_box:
        overrides["param_box"] = _param_boxes(args.param_box)
    if args.design:
        config_was, args.config = args.config, None
        prep = prepare_from_args(args)
        args.config = config_was
    else:
        user = user_config(argparse.Namespace(scenario=args.scenario, config=None))
        scen = getattr(args, "_scenario_tables", None)
        if scen:
            user = merge_tables(user, scen)
        prep = prepare_from_args(args, user=user)
    out = claim(args.out, "certify", force=args.force)
    record = certify_prepared(prep, table, overrides, progress=None if args.quiet else _progress)
    write_certificate(out, record)
    out.finish()
    verdict = record["verdict"]
    if not args.quiet:
        print(record["summary"], file=sys.stderr)
    return EXIT_CODES[verdict]


def _progress(msg: str) -> None:
    print(f"  {msg}", file=sys.stderr)


def register_cli(sub) -> None:
    p = sub.add_parser("certify", help="certify constraint satisfaction, ultimate bounds and peak torque over a set of "
                                       "initial states and disturbances (sublevel sets, interval branch and bound)")
    add_design_args(p)
    p.add_argument("--z1-frac", metavar="F", help="|z1_i(0)| <= F_i Nb_i (one number, or one per axis); default: the "
                                                  "declared initial state")
    p.add_argument("--z2-max", metavar="Z", help="|z2_i(0)| <= Z_i (one number, or one per axis)")
    p.add_argument("--d-max", metavar="D", help="|d_i(t)| <= D_i, an added plant disturbance of any time dependence")
    p.add_argument("--param-box", metavar="KEY=REL", action="append", default=[],
                   help="relative box on the plant's coefficients, the controller on the nominal model: plant.M, "
                        "plant.C, plant.D or plant.<coefficient> (repeatable; Cybership II, as sblf montecarlo)")
    p.add_argument("--mc-runs", type=int, default=None, help="runs of the Monte Carlo second method (default 100)")
    p.add_argument("--budget-seconds", type=float, default=None, help="time budget per condition (default 300 s)")
    p.add_argument("--budget-boxes", type=int, default=None, help="box budget per condition (default 2e6)")
    p.add_argument("--seed", type=int, default=None, help="seed of the Monte Carlo runs (default 0)")
    p.add_argument("--out", required=True, metavar="DIR", help="writes DIR/certificate.json and DIR/certificate.md")
    add_force_arg(p)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_certify)

