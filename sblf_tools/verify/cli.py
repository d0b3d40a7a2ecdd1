"""`sblf verify`: run the claims and write the outputs."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

from ..config import ConfigError, load_toml
from .claims import Claim
from .context import Context, Settings
from .engine import preflight, verify_claims
from .loading import default_claim_files, display_path, load_claims_file, select_claims
from .markdown import write_json, write_markdown

__all__ = ["run_verify", "register_cli"]


def run_verify(out_dir, config_file: str | None = None, patterns: str | None = None, claims_files: Sequence | None = None,
               settings: Settings | None = None, log: Callable[[str], None] | None = None, user_config: dict | None = None):
    """Load, select, verify and write: what ``sblf verify`` does. Returns (payload, results)."""
    t_start = time.perf_counter()
    user = load_toml(config_file) if config_file else (user_config or {})
    ctx = Context(user, settings)
    files = [Path(f) for f in claims_files] if claims_files else default_claim_files()
    claims = []
    for f in files:
        claims += load_claims_file(f, ctx)
    selected = select_claims(claims, patterns)
    # refuse bad claims before the long work: compile each and check its domain
    for c in selected:
        if isinstance(c, Claim):
            preflight(c, ctx.settings)
    os.makedirs(out_dir, exist_ok=True)
    if log:
        log(f"sblf verify: {len(selected)} claims from {', '.join(str(f) for f in files)}")
    results = verify_claims(selected, ctx, log)
    total = time.perf_counter() - t_start
    payload = write_json(Path(out_dir) / "verification.json", results, ctx,
                         {"claims_files": [display_path(f) for f in files], "patterns": patterns,
                          "total_seconds": round(total, 2)})
    write_markdown(Path(out_dir) / "verification.md", payload, total)
    return payload, results


def _cmd_verify(args) -> int:
    settings = Settings(
        samples_log2=args.samples_log2, starts=args.starts, seed=args.seed, trajectory=not args.no_trajectory,
        horizon=args.horizon, ic_samples=args.ic_samples,
    )
    if settings.samples_log2 < 4 or settings.samples_log2 > 20:
        raise ConfigError(f"--samples-log2 = {settings.samples_log2} is out of range; valid: 4 ... 20")
    if settings.starts < 0:
        raise ConfigError(f"--starts = {settings.starts} is out of range; valid: >= 0")
    log = None if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    payload, results = run_verify(args.out, args.config, args.claims, args.claims_file, settings, log)
    n_fail = sum(r.verdict == "fails" for r in results)
    if not args.quiet:
        n_und = sum(r.verdict == "undecided" for r in results)
        print(f"{len(results)} claims: {len(results) - n_fail - n_und} hold, {n_fail} fail, {n_und} undecided; "
              f"wrote {args.out}/verification.json "
              f"and {args.out}/verification.md ({payload['config']['total_seconds']:.1f} s)", file=sys.stderr)
    return 1 if (args.strict and n_fail) else 0


def register_cli(subparsers) -> None:
    """Add ``sblf verify`` to the ``sblf`` command line."""
    p = subparsers.add_parser("verify", help="check every claim of a derivation (sampling, IPOPT, trajectories)",
                              description="Verify claims (default: derivations/ of Zhao, He, Ge 2014) and write "
                                          "DIR/verification.json and DIR/verification.md.")
    p.add_argument("--config", metavar="FILE.toml", help="scenario file (see `sblf config show`)")
    p.add_argument("--claims", metavar="PATTERN", help="comma-separated id patterns, e.g. 'eq13,eq2*' or 'eq19:corrected'")
    p.add_argument("--claims-file", metavar="FILE.py", action="append",
                   help="claims module (defines claims(ctx) or CLAIMS); repeatable; replaces the default set")
    p.add_argument("--out", required=True, metavar="DIR")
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
    p.add_argument("--strict", action="store_true", help="exit 1 when a claim fails")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_verify)
