"""``sblf sweep``: the command line of parameter sweeps (sblf_tools.studies.sweep)."""

from __future__ import annotations

import sys

from ..codegen import set_build_notes
from ..studies.declared_sweep import declared_base, parse_declared_param, prepare_base
from ..studies.sweep import count_text, parse_param, run_sweep, verdict_counts
from ..util.errors import ConfigError
from .args import add_design_args, paper_law, refuse_design_config, select_backend, user_config

__all__ = ["register_cli"]


def _cmd_sweep(args) -> int:

    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers = {args.workers} is out of range; valid: an integer >= 1 (default: all cores)")
    if args.design:
        refuse_design_config(args)
        base = declared_base(args.design, args.law, args.variant, args.t_final)
        prep = prepare_base(base)
        params = [parse_declared_param(p, prep.loop.design.param_layout) for p in args.param]
        law, variant = prep.law, prep.variant
    else:
        params = [parse_param(p) for p in args.param]
        base = user_config(args)
        if args.t_final is not None:
            base.setdefault("sim", {})["t_final"] = args.t_final
        law, variant = paper_law(args)
    backend = select_backend(args.backend, quiet=args.quiet)
    if args.quiet and backend == "c":
        set_build_notes(None)
    rows = run_sweep(params, base, law, variant, args.out, workers=args.workers, backend=backend,
                     quiet=args.quiet, recheck=not args.no_recheck, resume=not args.no_resume, force=args.force,
                     dask=args.dask)
    failed = [r for r in rows if r["status"] == "failed"]
    if not args.quiet:
        counts = verdict_counts(rows)
        text = ", ".join(f"{n} {c}" for c, n in counts.items() if n)
        artefacts = sum(1 for r in rows if r.get("fixed_step_artefact"))
        art = f" ({artefacts} fixed-step stops were artefacts of the step, re-checked)" if artefacts else ""
        print(f"  {count_text(len(rows), 'point')}: {text}{art}; wrote {args.out}/results.csv, results.json and heatmap_*.png/svg",
              file=sys.stderr)
        for r in failed:
            print(f"  failed {r['params']}: {r['message']}", file=sys.stderr)
    return 0


def register_cli(sub) -> None:
    p = sub.add_parser("sweep", help="run a parameter grid on all cores (resumable)")
    p.add_argument("--param", action="append", required=True, metavar="KEY=V1,V2,...",
                   help="a configuration key and its values, e.g. nn.gamma=0.01,0.1,1 (repeatable); "
                        "gains.K1_scale / gains.K2_scale scale the configured matrices")
    add_design_args(p)
    p.add_argument("--t-final", type=float, metavar="S")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--dask", metavar="local|tcp://HOST:PORT", default=None,
                   help="run on dask.distributed: local starts a LocalCluster of --workers processes; an address "
                        "uses a running scheduler (the workers write into --out: a shared file system)")
    p.add_argument("--backend", choices=("c", "casadi"), default=None)
    p.add_argument("--no-recheck", action="store_true",
                   help="do not re-examine points that stop with the reference integrator (verdicts then rest on "
                        "the fixed step alone)")
    p.add_argument("--no-resume", action="store_true",
                   help="recompute every point (default: reuse the points of DIR computed from the same configuration "
                        "and code)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--force", action="store_true",
                   help="write into an --out that holds files sblf did not write (they are never deleted)")
    p.set_defaults(func=_cmd_sweep)
