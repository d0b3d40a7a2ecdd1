"""verification.json and counterexamples.npz: deterministic outputs; wall times go to timings.json.

Two runs with the same arguments on one machine write byte-identical files: no wall-clock field, no
interpreter or platform, no git commit, no absolute path, fixed zip member dates. What is machine- or
moment-dependent (seconds per claim and per method, the total, the environment) is split off by
:func:`split_timings` and written by the command to the untracked ``timings.json``
(:func:`sblf_tools.util.provenance.write_timings`).
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path
from typing import Sequence

import numpy as np

from ..util.atomic import atomic_open
from ..util.provenance import versions
from .context import Context
from .loading import project_root
from .results import finite_or_none
from .tiers import VERDICTS

__all__ = ["write_json", "write_counterexamples", "split_timings", "claim_timings", "TIME_KEYS", "ZIP_DATE"]

# keys whose values are wall-clock measurements, wherever they occur in a claim's record
TIME_KEYS = frozenset({"seconds", "total_seconds", "wall_s"})
ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the zip format's earliest date: members carry no time of writing


def _json_safe(obj, scrub):
    if isinstance(obj, dict):
        return {str(k): _json_safe(v, scrub) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v, scrub) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist(), scrub)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (np.floating, float)):
        return finite_or_none(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, str):
        return scrub(obj)
    return obj


def _path_scrubber(extra_paths: dict[str, str] | None = None):
    """A function that replaces absolute paths of this run (claims files, the working directory, the project
    root) inside strings (e.g. error messages) by their display form."""
    subs = dict(extra_paths or {})
    for base in (Path(os.getcwd()).resolve(), project_root()):
        subs.setdefault(str(base) + os.sep, "")
    order = sorted(subs, key=len, reverse=True)

    def scrub(s: str) -> str:
        if os.sep not in s:
            return s
        for old in order:
            if old in s:
                s = s.replace(old, subs[old])
        return s

    return scrub


def split_timings(obj, path: str = ""):
    """(``obj`` without its wall-time keys, {dotted path: value} of what was removed).

    List items are named by their ``method`` (or ``group``) where they have one, else by their index.
    """
    times: dict = {}
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            sub = f"{path}.{k}" if path else str(k)
            if k in TIME_KEYS and (v is None or isinstance(v, (int, float))):
                times[sub] = v
                continue
            out[k], t = split_timings(v, sub)
            times.update(t)
        return out, times
    if isinstance(obj, (list, tuple)):
        out_list = []
        for i, v in enumerate(obj):
            name = (v.get("method") or v.get("group")) if isinstance(v, dict) else None
            sub = f"{path}[{name if isinstance(name, str) else i}]"
            item, t = split_timings(v, sub)
            out_list.append(item)
            times.update(t)
        return out_list, times
    return obj, times


def claim_timings(records: Sequence[dict]) -> dict:
    """Wall times by claim ("id:variant"): the claim's total and every timed part of its record."""
    out = {}
    for rec in records:
        _, times = split_timings(rec)
        total = times.pop("seconds", None)
        out[f"{rec['id']}:{rec['variant']}"] = {"seconds": total, "parts": dict(sorted(times.items()))}
    return out


def write_counterexamples(path, results: Sequence) -> int:
    """Full counterexample vectors by claim, for ``sblf verify --recheck`` (npz; atomic; byte-stable).

    ``numpy.savez`` stamps each member with the time of writing; this writes the same ``.npy`` members with
    a fixed date, in the order of the claims.
    """
    arrays = {}
    for r in results:
        vec = r.vector()
        if vec is None:
            continue
        key = f"{r.claim.id}|{r.claim.variant}"
        arrays[key + "|x"] = np.asarray(vec["x"], dtype=float)
        arrays[key + "|gaps"] = np.array([[j, s, g] for j, (s, g) in sorted(vec["gaps"].items())],
                                         dtype=float).reshape(-1, 3)
        arrays[key + "|component"] = np.array([vec["component"]])
    with atomic_open(path, "wb") as fh, zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, arr in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arr), allow_pickle=False)
            info = zipfile.ZipInfo(name + ".npy", date_time=ZIP_DATE)
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())
    return len(arrays) // 3


def write_json(path, results: Sequence, ctx: Context, extra: dict | None = None,
               display: dict[str, str] | None = None) -> dict:
    """Write ``verification.json`` (and ``counterexamples.npz`` beside it); return the payload written.

    ``display``: absolute path -> display path replacements for strings in the records (claims files).
    Wall-time keys (:data:`TIME_KEYS`) are left out; :func:`claim_timings` gives them.
    """
    n_vec = write_counterexamples(Path(path).with_name("counterexamples.npz"), results)
    cm = ctx.exact_constants()
    records = [split_timings(r.asdict())[0] for r in results]
    config = {"scenario": ctx.config, "verify": ctx.settings.asdict(),
              "exact_constants": cm.records() if cm is not None else [], **(extra or {})}
    payload = {
        "summary": {v: sum(r.verdict == v for r in results) for v in VERDICTS},
        "verdicts": {
            "definition": "a definition (eq. (11), (15)): checked exactly, never counted among the proved",
            "proved": ('an exact certificate covers the whole stated domain with no tolerance: the exact zero test of the residual (GF(p), Schwartz-Zippel bound), a sign-evident normal form or a Handelman or sum-of-squares representation over Q, ball arithmetic on every box (sup(lhs - rhs) <= 0, open barrier bounds down to gap 1e-300), or a composition of proved links'),
            "refuted": ("a counterexample that survives re-evaluation of the claim's graph in >= 128-bit ball arithmetic (barrier-near points beyond double precision: the violation ball lies above 0); closed-loop claims: a crossing the reference integrator confirms, and for the tracking claim a reference solution whose 10-s windowed rms of z1 settles on a plateau over 60 s"),
            "not-refuted": "sampling, search (and trajectories) found no counterexample; no certificate (see evidence)",
        },
        "claims": records,
        "counterexamples_file": "counterexamples.npz" if n_vec else None,
        "versions": versions(),
        "config": split_timings(config)[0],
    }
    payload = _json_safe(payload, _path_scrubber(display))
    with atomic_open(path, "w", encoding="utf-8") as fh:
        json.dump(payload, fh, indent=2)
        fh.write("\n")
    return payload
