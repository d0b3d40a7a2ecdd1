"""``sblf verify --recheck DIR``: re-evaluate the saved counterexamples in double and ball arithmetic."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..util.errors import ConfigError
from .claims import Claim
from .context import Context
from .loading import default_claim_files, find_claims_file, load_claims_file
from .precise import BallClaim, PrecisePoint, recheck
from .symbolic import prove_symbolic, stored_certificates

__all__ = ["recheck_dir"]


def _load(dir_: Path):
    js, npz = dir_ / "verification.json", dir_ / "counterexamples.npz"
    for f in (js, npz):
        if not f.is_file():
            raise ConfigError(f"--recheck {dir_}: {f.name} not found (run `sblf verify --out {dir_}` first)")
    try:
        payload = json.loads(js.read_text())
        data = dict(np.load(npz))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--recheck {dir_}: cannot read the outputs: {exc}") from None
    return payload, data


def _certificate_rows(payload: dict, claims: dict, ctx) -> list[dict]:
    """One row per claim proved with sum-of-squares certificates: the stored certificates checked exactly
    against the claim's residual rebuilt from its graph (no SDP is solved)."""
    rows = []
    for rec in payload.get("claims", []):
        pr = rec.get("proof") or {}
        stored = stored_certificates(pr.get("symbolic") or {})
        if rec.get("verdict") != "proved" or not stored:
            continue
        c = claims.get((rec["id"], rec["variant"]))
        if not isinstance(c, Claim):
            rows.append({"id": rec["id"], "variant": rec["variant"], "double": "-", "ball": "-",
                         "outcome": "claim not found"})
            continue
        res = prove_symbolic(c, ctx.exact_constants(), stored=stored)
        rows.append({"id": rec["id"], "variant": rec["variant"], "double": "-",
                     "ball": f"{len(stored)} SOS certificate{'s' * (len(stored) != 1)}",
                     "outcome": "certificate checks (exact)" if res.get("proved") else
                     f"certificate fails: {res.get('reason', '')[:120]}"})
    return rows


def recheck_dir(dir_, config_file=None, claims_files=None) -> list[dict]:
    """One row per saved counterexample (the double-precision violation/tolerance and the ball outcome), then
    one per claim proved by sum of squares (its stored certificates checked exactly)."""
    dir_ = Path(dir_)
    payload, data = _load(dir_)
    ctx = Context(payload.get("config", {}).get("scenario"))
    recorded = payload.get("config", {}).get("claims_files", [])
    files = claims_files or [find_claims_file(f) for f in recorded] or default_claim_files()
    claims = {}
    for f in files:
        for c in load_claims_file(f, ctx):
            claims[(c.id, c.variant)] = c
    rows = []
    for key in sorted({k.rsplit("|", 1)[0] for k in data}):
        cid, variant = key.split("|")
        c = claims.get((cid, variant))
        if not isinstance(c, Claim):
            rows.append({"id": cid, "variant": variant, "double": "-", "ball": "-", "outcome": "claim not found"})
            continue
        x = data[key + "|x"]
        gaps = {int(j): (int(s), float(g)) for j, s, g in data[key + "|gaps"]}
        comp = int(data[key + "|component"][0])
        ev = c.evaluate(x[:, None], 1)
        r, viol, tol = c.residual(ev)
        dbl = f"{float(viol[comp, 0]):.3g}/{float(tol[comp, 0]):.3g}" if not gaps else "n/a (gap coords)"
        # a point in gap coordinates lies beyond double precision: judged in exact arithmetic (threshold 0)
        res = recheck(BallClaim(c, ctx.exact_constants()), PrecisePoint(x, gaps), comp, exact=bool(gaps))
        v, t = res.get("violation", [None, None]), res.get("tolerance", [None, None])
        thr = "0" if gaps else (f"{t[1]:.4g}" if t and t[1] is not None else "?")
        ball = f"{v[0]:.4g}/{thr} @{res.get('bits')}b" if v and v[0] is not None else "-"
        rows.append({"id": cid, "variant": variant, "double": dbl, "ball": ball, "outcome": res["outcome"]})
    return rows + _certificate_rows(payload, claims, ctx)
