"""The verification run that ``sblf verify`` and the reports call: claim --out, load the claims, verify them,
write verification.json and verification.md.

Every refusal (an --out that is not ours, an unusable claims file, a claim that cannot be verified as stated)
is one line and exit 2, before the verification work starts.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path
from typing import Callable, Sequence

from ..design.declared import design_variants, prepare_declared
from ..util.outdir import claim
from ..util.provenance import TIMINGS_FILE, write_timings
from ..util.toml import load_toml
from .claims import Claim
from .constants import design_constants
from .context import Context, Settings
from .engine import preflight, verify_claims
from .generated import compose_invariance, design_claims
from .loading import default_claim_files, display_path, load_claims_file, select_claims
from .markdown import claims_title, plural, write_markdown
from .output import claim_timings, write_json
from .tiers import VERDICTS
from .trajectory import memo_of, shared_run_keys

__all__ = ["run_verify", "declared_claims", "summary_counts", "MAX_WORKERS"]

MAX_WORKERS = 256


def run_verify(out_dir, config_file: str | None = None, patterns: str | None = None, claims_files: Sequence | None = None,
               settings: Settings | None = None, log: Callable[[str], None] | None = None, user_config: dict | None = None,
               workers: int = 1, force: bool = False, design_file: str | None = None, design_options: dict | None = None):
    """Load, select, verify and write: what ``sblf verify`` does. Returns (payload, results).

    ``out_dir`` is claimed first (:func:`sblf_tools.util.outdir.claim`, refused with a UsageError before any work);
    a directory this call created is removed again when loading or checking the claims fails.
    """
    t_start = time.perf_counter()
    created = _first_missing(Path(out_dir))
    out = claim(out_dir, "verify", force=force)
    try:
        user = load_toml(config_file) if config_file else (user_config or {})
        ctx = Context(user, settings)
        if design_file is not None:
            files = [Path(design_file)]
            claims = declared_claims(design_file, design_options or {}, ctx.settings)

            ctx._constants = design_constants([c.design_of for c in claims])
        else:
            files = [Path(f) for f in claims_files] if claims_files else default_claim_files()
            claims = []
            for f in files:
                claims += load_claims_file(f, ctx)
        selected = select_claims(claims, patterns)
        # refuse bad claims before the long work: compile each and check its domain
        for c in selected:
            if isinstance(c, Claim):
                preflight(c, ctx.settings)
    except BaseException:
        _remove_if_empty(out.path, created)
        raise
    shown = [display_path(f) for f in files]
    n_workers = min(workers, len(selected)) if workers > 1 and len(selected) > 1 else 1
    if log:
        log(f"sblf verify: {plural(len(selected), 'claim')} from {', '.join(shown)} ({plural(n_workers, 'worker')})")
    results, runs = _verify_sharing_runs(selected, ctx, log, workers, n_workers)
    if design_file is not None:
        results = compose_invariance(results, selected, log)
    display = {str(Path(f).resolve()): d for f, d in zip(files, shown)}
    payload = write_json(out.file("verification.json"), results, ctx,
                         {"claims_files": shown, "patterns": patterns}, display=display)
    out.record("counterexamples.npz")
    title = None if not (claims_files or design_file) else claims_title(shown)
    write_markdown(out.file("verification.md"), payload, title=title)
    total = time.perf_counter() - t_start
    write_timings(out.path, "verify", {"total_seconds": round(total, 2), "workers": n_workers, "closed_loop_runs": runs,
                                       "claims": claim_timings([r.asdict() for r in results])})
    out.record(TIMINGS_FILE)
    out.finish()
    return payload, results


def _verify_sharing_runs(selected: list, ctx: Context, log, workers: int, n_workers: int) -> tuple[list, dict]:
    """``verify_claims`` with every closed-loop simulation run once for all the claims that need it.

    Before the fork, the simulations each claim starts with are planned by content key (design, scenario, initial
    condition, horizon, integrator; :func:`trajectory.shared_run_keys`): the memo keeps in memory only the runs
    more than one claim needs, and with several workers those runs are exchanged through a temporary directory
    (the first worker to need one simulates it, the others load it). The closed loops and their fingerprints
    planned here are inherited by the forked workers. Returns (results, the plan's counts for timings.json).
    """
    memo = memo_of(ctx)
    demand, shared = shared_run_keys(selected, ctx)
    memo.demand = demand
    runs = {"planned": sum(demand.values()), "distinct": len(demand), "needed_by_several_claims": len(shared)}
    if n_workers <= 1 or not shared:
        return verify_claims(selected, ctx, log, workers=workers), runs
    tmp = Path(tempfile.mkdtemp(prefix="sblf-verify-runs-"))
    memo.share(tmp, shared)
    try:
        results = verify_claims(selected, ctx, log, workers=workers)
        runs["shared_runs_simulated"] = len(list(tmp.glob("*.pkl")))
        return results, runs
    finally:
        memo.unshare()
        shutil.rmtree(tmp, ignore_errors=True)


def declared_claims(design_file, options: dict, settings: Settings) -> list:
    """The generated claims (verify/generated.py) of every variant of ``design_file`` (or the one given)."""
    variants = [options["variant"]] if options.get("variant") else [v or None for v in design_variants(design_file)]
    claims = []
    for variant in variants:
        prep = prepare_declared(design_file, law=options.get("law"), variant=variant, parametric=True)
        claims += design_claims(prep.loop.design, prep.scenario, horizon=prep.scenario.t_final,
                                ic_samples=settings.ic_samples)
    return claims


def _first_missing(path: Path) -> Path | None:
    """The outermost ancestor of ``path`` (or itself) that does not exist yet: what claiming it creates."""
    missing = None
    for p in [path, *path.parents]:
        if p.exists():
            break
        missing = p
    return missing


def _remove_if_empty(path: Path, created: Path | None) -> None:
    """Remove the directories claiming ``path`` created (only while they are empty)."""
    if created is None:
        return
    for p in [path, *path.parents]:
        try:
            p.rmdir()
        except OSError:
            return
        if p == created:
            return


def summary_counts(results) -> dict:
    """Claims per verdict (every verdict listed, zeros included)."""
    return {v: sum(r.verdict == v for r in results) for v in VERDICTS}
