"""``sblf montecarlo``: the command line of a robustness study (sblf_tools.studies.montecarlo)."""

from __future__ import annotations

import argparse
import sys

from ..design.declaration import load_declaration
from ..model.uncertainty import uncertainty_from_table
from ..paper.config import resolve
from ..paper.declaration import NAME
from ..studies.montecarlo import Study, run_montecarlo
from ..studies.robustness import UNCERTAINTY_SET
from . import args as cli
from .args import add_design_args, add_force_arg, add_integrator_args

__all__ = ["register_cli"]


def _cmd_montecarlo(args) -> int:
    ref_options = cli.reference_options_from_args(args)
    tables: dict = {}
    user = cli.user_config(args, tables)
    resolve(user)
    law, variant = _study_design(args)
    table = tables.get("uncertainty")
    if table is None and not args.vary:
        table = UNCERTAINTY_SET
        if not args.quiet:
            print("sblf montecarlo: no uncertainty declared ([uncertainty] in --config, or --vary KEY=DIST): drawing "
                  "from the set U of the report's robustness section (sblf_tools.studies.robustness.UNCERTAINTY_SET)",
                  file=sys.stderr)
    unc = uncertainty_from_table(table, args.vary)
    backend = cli.select_backend(args.backend, quiet=args.quiet)
    study = Study(user_config=user, law=law, variant=variant, uncertainty=unc, seed=args.seed, n=args.n,
                  backend=backend, integrator=args.integrator, recheck=not args.no_recheck,
                  reference={"method": ref_options.method, "rtol": ref_options.rtol, "atol": ref_options.atol,
                             "near_gap": ref_options.near_gap},
                  store_every=args.store_every)
    summary = run_montecarlo(study, args.out, workers=args.workers, quiet=args.quiet, force=args.force,
                             threads=args.threads, dask=args.dask)
    if not args.quiet:
        k = summary["kept"]
        counts = ", ".join(f"{c} {v}" for c, v in summary["counts"].items() if v)
        lo, hi = k["wilson95"]
        gap = summary["quantiles"]["min_gap"]["all"]["values"]
        print(f"  {counts}; constraint kept in {k['count']}/{summary['n']} runs = {k['fraction']:.3f} "
              f"(95 % Wilson interval [{lo:.3f}, {hi:.3f}])\n"
              f"  closest approach (min over axes): median {_num(gap[4])}, 1 % quantile {_num(gap[1])}, "
              f"worst {_num(gap[0])}\n"
              f"  wrote {args.out}/montecarlo.json, {args.out}/runs.csv, {args.out}/figures/", file=sys.stderr)
    return 0


def _num(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def _int_at_least(lo: int):
    """An argparse type: an integer >= ``lo``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < lo:
            raise argparse.ArgumentTypeError(f"{value} is out of range; valid: an integer >= {lo}")
        return value

    return parse


_positive_int, _seed = _int_at_least(1), _int_at_least(0)


def _study_design(args) -> tuple[str, str]:
    """(law, variant) of the study. A robustness study perturbs Cybership II through its named coefficients
    (uncertain_loop.py), so --design is accepted for the paper's declaration (designs/zhao-he-ge-2014.py) and
    refused, in one line, for a declaration without that perturbation model."""
    if not args.design:
        return cli.paper_law(args)
    cli.refuse_design_config(args)
    decl = load_declaration(args.design, law=args.law, variant=args.variant)
    if decl.name != NAME or "law" not in decl.info:
        raise cli.UsageError(
            f"montecarlo --design {args.design}: the design {decl.name!r} has no perturbation model (a study draws "
            f"Cybership II's named coefficients, uncertain_loop.py); valid: the paper's declaration "
            f"designs/zhao-he-ge-2014.py, or `sblf sweep --design` over the declared design's parameters")
    return decl.info["law"], decl.variant


def register_cli(sub) -> None:
    mc = sub.add_parser("montecarlo", help="robustness study: N runs drawn from declared uncertainty, with verdicts")
    add_design_args(mc)
    mc.add_argument("--n", type=_positive_int, required=True, metavar="N", help="number of runs")
    mc.add_argument("--vary", action="append", default=[], metavar="KEY=DIST",
                    help="a drawn quantity, e.g. initial.z1_frac=uniform(-0.9,0.9), plant.M=uniform(-0.3,0.3), "
                         "disturbance.bias=[uniform(-300,300),uniform(-300,300),uniform(-30,30)], "
                         "sampling.rate_hz=100, noise.eta_std=1e-3 (see sblf_tools/uncertainty.py); adds to and "
                         "overrides the [uncertainty] table of --config")
    mc.add_argument("--seed", type=_seed, default=0, help="seed of the draws (the scenario's seed, which fixes the "
                                                          "NN centres, is the config's)")
    mc.add_argument("--workers", type=_positive_int, default=None, help="processes (default: all cores)")
    mc.add_argument("--threads", type=_positive_int, default=1,
                    help="threads per process for the compiled rollouts: each process advances blocks of "
                         "4 x threads runs in one C call (results do not depend on workers or threads)")
    mc.add_argument("--t-final", type=float, metavar="S", help="horizon in s (overrides sim.t_final)")
    mc.add_argument("--dt", type=float, metavar="S", help="fixed step in s (overrides sim.dt)")
    mc.add_argument("--store-every", type=_positive_int, default=100,
                    help="keep every k-th step for the tail rms (the extrema cover every step)")
    mc.add_argument("--backend", choices=("c", "casadi"), default=None,
                    help="c (compiled, default where a compiler exists) or casadi (VM)")
    mc.add_argument("--dask", metavar="local|tcp://HOST:PORT", default=None,
                    help="run on dask.distributed: local starts a LocalCluster of --workers processes; an address "
                         "uses a running scheduler (needs pip install 'sblf_tools[dask]')")
    add_integrator_args(mc)
    mc.add_argument("--quiet", action="store_true", help="no progress on stderr")
    mc.add_argument("--out", required=True, metavar="DIR")
    add_force_arg(mc)
    mc.set_defaults(func=_cmd_montecarlo)
