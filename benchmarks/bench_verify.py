"""Benchmark: the full default ``sblf verify`` run (all claims of derivations/), against its 3-minute budget.

Runs ``sblf_tools.verify.run_verify`` exactly as ``sblf verify --out DIR`` does (default settings:
2**12 Sobol points per claim plus shells and pins, 8 IPOPT starts; claims on the 1536 NN weights use 2**9
points and 4 starts; trajectory checks over 2 s; Theorem 3.2 from 7 initial conditions) in a fresh process,
``--rounds`` times, and reports the wall time (median and each round), the peak RSS, the CPU count, the
verdict counts (proved / refuted / not-refuted), the time of each claim and of each method in the slowest
claims, and the proof engine's time per claim (exact GF(p) test, ball-arithmetic branch and bound: boxes and
seconds). The budget is <= 180 s on 2 cores.

Usage::

    python benchmarks/bench_verify.py [--rounds N] [--json FILE] [--out DIR]

Exit code 1 if the median exceeds the budget.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BUDGET_S = 180.0


def one_round(out_dir: Path) -> tuple[float, float, dict]:
    cmd = [sys.executable, "-m", "sblf_tools", "verify", "--out", str(out_dir), "--quiet"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"sblf verify failed ({proc.returncode}): {proc.stderr.strip()}")
    rss_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return wall, rss_mb, json.loads((out_dir / "verification.json").read_text())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--json", metavar="FILE", help="write the measurements as JSON")
    ap.add_argument("--out", metavar="DIR", help="keep the last verification output here")
    args = ap.parse_args(argv)
    walls, rss, payload = [], 0.0, None
    for r in range(args.rounds):
        out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_verify_"))
        out.mkdir(parents=True, exist_ok=True)
        wall, rss_mb, payload = one_round(out)
        walls.append(wall)
        rss = max(rss, rss_mb)
        print(f"round {r + 1}: {wall:.1f} s", file=sys.stderr)
    med = statistics.median(walls)
    claims = payload["claims"]
    per_claim = sorted(((c["seconds"], c["id"], c["variant"], c["verdict"]) for c in claims), reverse=True)
    print(f"sblf verify (default claims): {len(claims)} claims, median wall {med:.1f} s over {len(walls)} round(s) "
          f"{[round(w, 1) for w in walls]}, budget {BUDGET_S:.0f} s -> {'OK' if med <= BUDGET_S else 'OVER BUDGET'}")
    print(f"  cpus {os.cpu_count()}, peak RSS {rss:.0f} MB, python {platform.python_version()}, "
          f"casadi {payload['versions'].get('casadi')}, git {str(payload['versions'].get('git_commit'))[:10]}")
    print(f"  sum of per-claim seconds {sum(s for s, *_ in per_claim):.1f} s (the rest: loading, building designs)")
    print(f"  verdicts: {payload.get('summary')}")
    proofs = []
    for c in claims:
        pr = c.get("proof") or {}
        ex, bb = pr.get("exact") or {}, pr.get("branch_and_bound") or {}
        if pr:
            proofs.append({"id": c["id"], "variant": c["variant"], "verdict": c["verdict"],
                           "exact_s": ex.get("seconds"), "exact_zero": ex.get("zero"),
                           "bb_s": bb.get("seconds"), "bb_boxes": bb.get("boxes"),
                           "bb_certified_fraction": bb.get("certified_fraction")})
    print("  proof engine per claim (exact test s / zero; branch and bound s / boxes / certified fraction):")
    for q in proofs:
        print(f"    {q['id']:<24s} {q['variant']:<9s} {q['verdict']:<11s} exact {q['exact_s']} s ({q['exact_zero']})"
              + (f"; b&b {q['bb_s']} s, {q['bb_boxes']} boxes, {q['bb_certified_fraction']:.6g}" if q["bb_s"] is not None else ""))
    print("  slowest claims:")
    for s, cid, var, verdict in per_claim[:10]:
        c = next(x for x in claims if x["id"] == cid and x["variant"] == var)
        parts = ", ".join(f"{m['method']} {m['seconds']:.2f}" for m in c["methods"] if m.get("seconds") is not None)
        print(f"    {cid:<24s} {var:<9s} {verdict:<11s} {s:6.2f} s  ({parts})")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "walls_s": walls, "median_s": med, "budget_s": BUDGET_S, "peak_rss_mb": rss, "cpus": os.cpu_count(),
            "per_claim_s": [{"id": i, "variant": v, "verdict": d, "seconds": s} for s, i, v, d in per_claim],
            "summary": payload.get("summary"), "proof_engine": proofs,
            "versions": payload["versions"],
        }, indent=2) + "\n")
    return 0 if med <= BUDGET_S else 1


if __name__ == "__main__":
    raise SystemExit(main())
