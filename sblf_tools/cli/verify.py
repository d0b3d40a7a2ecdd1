"""`sblf verify`: check the arguments, claim --out, load the claims, verify them and write the outputs.

Every refusal (a bad argument, an --out that is not ours, an unusable claims file, a claim that cannot be
verified as stated) is one line and exit 2, before the verification work starts.
"""

from __future__ import annotations

import math
import os
import sys
import time

from ..util.errors import UsageError
from ..util.provenance import TIMINGS_FILE
from ..verify.context import Settings
from ..verify.markdown import plural
from ..verify.recheck import recheck_dir
from ..verify.run import MAX_WORKERS, run_verify, summary_counts

__all__ = ["register_cli"]


def _check_settings(args) -> None:
    """Refuse bad arguments before any work (exit 2 with the value and what is valid)."""
    def bad(flag, value, valid):
        raise UsageError(f"{flag} = {value!r} is out of range; valid: {valid}")

    if not 4 <= args.samples_log2 <= 20:
        bad("--samples-log2", args.samples_log2, "an integer 4 ... 20")
    if args.starts < 0:
        bad("--starts", args.starts, "an integer >= 0")
    if not 0 <= args.seed < 2**63:
        bad("--seed", args.seed, "an integer 0 ... 2**63 - 1")
    if not (math.isfinite(args.horizon) and args.horizon > 0):
        bad("--horizon", args.horizon, "a finite number of seconds > 0")
    if args.ic_samples < 1:
        bad("--ic-samples", args.ic_samples, "an integer >= 1")
    if not (math.isfinite(args.prove_budget) and args.prove_budget > 0):
        bad("--prove-budget", args.prove_budget, "a finite number of seconds > 0")
    if args.prove_work < 1:
        bad("--prove-work", args.prove_work, "an integer >= 1")
    if not 1 <= args.workers <= MAX_WORKERS:
        bad("--workers", args.workers, f"an integer 1 ... {MAX_WORKERS}")
    if args.claims is not None and not [p for p in args.claims.split(",") if p.strip()]:
        raise UsageError(f"--claims {args.claims!r} holds no pattern; valid: comma-separated id patterns, e.g. "
                         f"'eq13,eq2*' or 'eq19:corrected'")
    for f in args.claims_file or []:
        if not f.strip():
            raise UsageError("--claims-file '' names no file; valid: a claims module FILE.py")


def _cmd_verify(args) -> int:
    if args.recheck:
        return _cmd_recheck(args)
    if not args.out:
        raise UsageError("--out DIR is required (or --recheck DIR); valid: a new or sblf-written directory")
    _check_settings(args)
    settings = Settings(
        samples_log2=args.samples_log2, starts=args.starts, seed=args.seed, trajectory=not args.no_trajectory,
        horizon=args.horizon, ic_samples=args.ic_samples, prove=not args.no_proof, prove_budget=args.prove_budget,
        prove_work=args.prove_work,
    )
    log = None if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    t0 = time.perf_counter()
    if args.design and args.claims_file:
        raise UsageError("--design and --claims-file exclude each other: --design verifies the claims generated from "
                         "the declaration")
    payload, results = run_verify(args.out, args.config, args.claims, args.claims_file, settings, log,
                                  workers=args.workers, force=args.force, design_file=args.design,
                                  design_options={"law": args.law, "variant": args.variant})
    counts = summary_counts(results)
    if not args.quiet:
        capped = [c["id"] + ":" + c["variant"] for c in payload["claims"] if c.get("reproducible") is False]
        print(f"{plural(len(results), 'claim')}: " + ", ".join(f"{n} {v}" for v, n in counts.items())
              + f"; wrote {args.out}/verification.json and {args.out}/verification.md "
              f"({time.perf_counter() - t0:.1f} s; wall times in {args.out}/{TIMINGS_FILE})"
              + (f"; not reproducible (a wall-clock cap ended the work): {', '.join(capped)}" if capped else ""),
              file=sys.stderr)
    if args.strict == "refuted":
        return 1 if counts["refuted"] else 0
    if args.strict == "not-refuted":
        return 1 if (counts["refuted"] or counts["not-refuted"]) else 0
    return 0


def _cmd_recheck(args) -> int:
    rows = recheck_dir(args.recheck, args.config, args.claims_file)
    print("violation/threshold: double precision (threshold: the tolerance) and >= 128-bit balls (threshold: the "
          "tolerance, or 0 for points beyond double precision)")
    print(f"{'claim':<24s} {'variant':<10s} {'double':>20s} {'128+ bit':>30s}  outcome")
    for r in rows:
        print(f"{r['id']:<24s} {r['variant']:<10s} {r['double']:>20s} {r['ball']:>30s}  {r['outcome']}")
    return 0


def register_cli(subparsers) -> None:
    """Add ``sblf verify`` to the ``sblf`` command line."""
    p = subparsers.add_parser("verify", help="check every claim of a derivation (sampling, IPOPT, trajectories)",
                              description="Verify claims (default: derivations/ of Zhao, He, Ge 2014) and write "
                                          "DIR/verification.json, DIR/verification.md and DIR/counterexamples.npz "
                                          "(the same bytes on every run with the same arguments) and the wall times "
                                          "in DIR/timings.json.")
    p.add_argument("--config", metavar="FILE.toml", help="scenario file (see `sblf config show`)")
    p.add_argument("--claims", metavar="PATTERN", help="comma-separated id patterns, e.g. 'eq13,eq2*' or 'eq19:corrected'")
    p.add_argument("--claims-file", metavar="FILE.py", action="append",
                   help="claims module (defines claims(ctx) or CLAIMS); repeatable; replaces the default set")
    p.add_argument("--design", metavar="FILE.py", help="a design declaration: verify its generated claims (V1_dot and "
                                                       "V2_dot identities, barrier invariance) for each variant")
    p.add_argument("--law", default=None, help="with --design: the declaration's law option (e.g. sblf-ideal)")
    p.add_argument("--variant", default=None, help="with --design: one variant (default: all the file declares)")
    p.add_argument("--out", metavar="DIR", help="output directory (required unless --recheck); refused when it holds "
                                                "files sblf did not write, unless --force")
    p.add_argument("--force", action="store_true",
                   help="write into an --out that holds other files (same-named files are replaced, no other touched)")
    p.add_argument("--samples-log2", type=int, default=Settings.samples_log2, metavar="M",
                   help="main Sobol set of 2**M points per claim (default %(default)s)")
    p.add_argument("--starts", type=int, default=Settings.starts, help="optimizer starts per claim (default %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--horizon", type=float, default=Settings.horizon, metavar="S",
                   help="trajectory-check horizon in s (default %(default)s)")
    p.add_argument("--ic-samples", type=int, default=Settings.ic_samples, metavar="N",
                   help="sampled initial conditions per trajectory claim (default %(default)s)")
    p.add_argument("--no-trajectory", action="store_true",
                   help="skip the trajectory method of identity/inequality claims (trajectory claims still simulate)")
    p.add_argument("--strict", nargs="?", const="refuted", choices=("refuted", "not-refuted"), default=None,
                   help="exit 1 when a claim is refuted (--strict or --strict refuted), or when any claim is not "
                        "proved (--strict not-refuted)")
    p.add_argument("--prove-work", type=int, default=Settings.prove_work, metavar="N",
                   help="ball-arithmetic proof budget per claim, in instructions evaluated (default %(default)s; a "
                        "count, not a time, so that verdicts are reproducible on any machine)")
    p.add_argument("--prove-budget", type=float, default=Settings.prove_budget, metavar="S",
                   help="wall-clock cap in seconds per claim on the ball-arithmetic proof (default %(default)s; when "
                        "it, not --prove-work, ends a proof, the result is marked not reproducible)")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                   help="claims verified in parallel processes (default %(default)s; results do not depend on it)")
    p.add_argument("--no-proof", action="store_true", help="do not attempt certificates (verdicts: refuted / not-refuted)")
    p.add_argument("--recheck", metavar="DIR",
                   help="re-evaluate the counterexamples saved in DIR/counterexamples.npz (double and >= 128-bit) "
                        "and print the table")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_verify)
