"""Benchmark: the full default ``sblf verify`` run (all claims of derivations/), against its 3-minute budget.

Runs ``sblf_tools.verify.run_verify`` exactly as ``sblf verify --out DIR`` does (default settings:
2**12 Sobol points per claim plus shells and pins, 8 IPOPT starts; claims on the 1536 NN weights use 2**9
points and 4 starts; trajectory checks over 2 s; Theorem 3.2 from 7 initial conditions) in a fresh process,
``--rounds`` times, and reports the wall time (median and each round), the peak RSS, the CPU count, the
verdict counts (proved / refuted / not-refuted), the time of each claim and of each method in the slowest
claims, and the proof engine's time per claim (exact GF(p) test, ball-arithmetic branch and bound: boxes and
seconds). The budget is <= 180 s on 2 cores.

Usage::

    python benchmarks/bench_verify.py [--rounds N] [--json FILE] [--out DIR] [--claims PATTERN] [--quiet]

Progress: ``sblf verify``'s own line per finished claim, on stderr (``--quiet``: none). Writes nothing but the
verification output (a temporary directory, or ``--out``) and, with ``--json FILE``, FILE (the committed
measurements are benchmarks/verify.json: ``--json benchmarks/verify.json``). ``--claims`` measures a subset
(e.g. ``--claims eq13`` to try the script in seconds); the budget applies to the full set only.

Exit code 1 if the median of a full run exceeds the budget.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BUDGET_S = 180.0


def plural(n, word: str, many: str | None = None) -> str:
    """``"1 claim"``, ``"2 claims"`` (``many`` for irregular plurals)."""
    return f"{n} {word}" if n == 1 else f"{n} {many or word + 's'}"


def one_round(out_dir: Path, claims: str | None = None, quiet: bool = False,
              prefix: str = "") -> tuple[float, float, dict, dict]:
    """One ``sblf verify`` in a fresh process: (wall s, peak RSS MB, verification.json, timings.json).

    Its progress lines (one per finished claim) are passed on to stderr; CasADi's warnings about NaN probes
    of the optimizer (expected where a claim's domain touches a pole) are counted, not repeated.
    """
    cmd = [sys.executable, "-m", "sblf_tools", "verify", "--out", str(out_dir)]
    if claims:
        cmd += ["--claims", claims]
    tail: list[str] = []
    casadi_warnings = 0
    t0 = time.perf_counter()
    with subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, bufsize=1) as proc:
        for line in proc.stderr:
            line = line.rstrip()
            tail = (tail + [line])[-20:]
            if line.startswith("CasADi - ") and "WARNING" in line:
                casadi_warnings += 1
            elif not quiet:
                print(f"{prefix}{line}", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"sblf verify failed ({proc.returncode}): " + "\n".join(tail))
    if casadi_warnings and not quiet:
        print(f"{prefix}({plural(casadi_warnings, 'CasADi warning')} not shown)", file=sys.stderr, flush=True)
    rss_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    timings_file = out_dir / "timings.json"
    timings = json.loads(timings_file.read_text()) if timings_file.exists() else {}
    return wall, rss_mb, json.loads((out_dir / "verification.json").read_text()), timings


def claim_seconds(claim: dict, timings: dict) -> tuple[float | None, dict[str, float]]:
    """A claim's wall time and its parts (``{"optimizer": s, "proof.exact": s, ...}``) from timings.json
    (``sblf verify`` keeps wall times out of the deterministic verification.json)."""
    rec = (timings.get("verify", {}).get("claims", {})).get(f"{claim['id']}:{claim['variant']}")
    if rec is None:  # an older sblf verify: the times were in verification.json
        return claim.get("seconds"), {m["method"]: m["seconds"] for m in claim.get("methods", [])
                                      if m.get("seconds") is not None}
    parts = {}
    for key, value in rec.get("parts", {}).items():
        name = key.removesuffix(".seconds")
        if name.startswith("methods[") and name.endswith("]"):
            name = name[len("methods["):-1]
        parts[name] = value
    return rec.get("seconds"), parts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=1, help="fresh-process runs (>= 1; default 1)")
    ap.add_argument("--json", metavar="FILE", help="write the measurements as JSON to FILE (nothing else is written)")
    ap.add_argument("--out", metavar="DIR", help="keep the last verification output here")
    ap.add_argument("--claims", metavar="PATTERN", help="a subset of the claims (sblf verify --claims), e.g. eq13")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds = {args.rounds} is out of range; valid: >= 1")
    walls, rss, payload, timings = [], 0.0, None, {}
    what = f"claims {args.claims!r}" if args.claims else "the default claims"
    if not args.quiet:
        print(f"bench_verify: sblf verify on {what}, {plural(args.rounds, 'round')} in fresh processes "
              f"(the full set takes minutes)", file=sys.stderr, flush=True)
    for r in range(args.rounds):
        out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_verify_"))
        out.mkdir(parents=True, exist_ok=True)
        try:
            wall, rss_mb, payload, timings = one_round(out, args.claims, args.quiet,
                                                       prefix=f"  round {r + 1}/{args.rounds}: ")
        finally:
            if not args.out:
                shutil.rmtree(out, ignore_errors=True)
        walls.append(wall)
        rss = max(rss, rss_mb)
        if not args.quiet:
            print(f"bench_verify: round {r + 1}/{args.rounds} done in {wall:.1f} s", file=sys.stderr, flush=True)
    med = statistics.median(walls)
    claims = payload["claims"]
    times = {(c["id"], c["variant"]): claim_seconds(c, timings) for c in claims}
    per_claim = sorted(((times[c["id"], c["variant"]][0] or 0.0, c["id"], c["variant"], c["verdict"])
                        for c in claims), reverse=True)
    verdict = ("OK" if med <= BUDGET_S else "OVER BUDGET") if not args.claims else "a subset: not compared"
    print(f"sblf verify ({what}): {plural(len(claims), 'claim')}, median wall {med:.1f} s over "
          f"{plural(len(walls), 'round')} {[round(w, 1) for w in walls]}, budget {BUDGET_S:.0f} s -> {verdict}")
    git = timings.get("environment", {}).get("git_commit") or payload["versions"].get("git_commit")
    print(f"  cpus {os.cpu_count()}, peak RSS {rss:.0f} MB, python {platform.python_version()}, "
          f"casadi {payload['versions'].get('casadi')}, git {str(git)[:10]}")
    print(f"  sum of per-claim seconds {sum(s for s, *_ in per_claim):.1f} s (the rest: loading, building designs)")
    print(f"  verdicts: {payload.get('summary')}")
    proofs = []
    for c in claims:
        pr = c.get("proof") or {}
        ex, bb = pr.get("exact") or {}, pr.get("branch_and_bound") or {}
        parts = times[c["id"], c["variant"]][1]
        if pr:
            proofs.append({"id": c["id"], "variant": c["variant"], "verdict": c["verdict"],
                           "exact_s": parts.get("proof.exact", ex.get("seconds")), "exact_zero": ex.get("zero"),
                           "bb_s": parts.get("proof.branch_and_bound", bb.get("seconds")), "bb_boxes": bb.get("boxes"),
                           "bb_certified_fraction": bb.get("certified_fraction")})
    print("  proof engine per claim (exact test s / zero; branch and bound s / boxes / certified fraction):")
    for q in proofs:
        bb = ""
        if q["bb_s"] is not None:
            frac = q["bb_certified_fraction"]
            bb = f"; b&b {q['bb_s']} s, {plural(q['bb_boxes'], 'box', 'boxes')}, " + (f"{frac:.6g}" if frac is not None else "-")
        print(f"    {q['id']:<24s} {q['variant']:<9s} {q['verdict']:<11s} exact {q['exact_s']} s "
              f"({q['exact_zero']}){bb}")
    print("  slowest claims:")
    for s, cid, var, verdict in per_claim[:10]:
        parts = ", ".join(f"{name} {sec:.2f}" for name, sec in times[cid, var][1].items())
        print(f"    {cid:<24s} {var:<9s} {verdict:<11s} {s:6.2f} s  ({parts})")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "walls_s": walls, "median_s": med, "budget_s": BUDGET_S, "peak_rss_mb": rss, "cpus": os.cpu_count(),
            "per_claim_s": [{"id": i, "variant": v, "verdict": d, "seconds": s} for s, i, v, d in per_claim],
            "summary": payload.get("summary"), "proof_engine": proofs,
            "versions": payload["versions"], "claims_pattern": args.claims,
        }, indent=2) + "\n")
        print(f"  wrote {args.json}")
    return 0 if (args.claims or med <= BUDGET_S) else 1


if __name__ == "__main__":
    raise SystemExit(main())
