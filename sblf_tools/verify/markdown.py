"""verification.json and verification.md."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from .context import Context
from .results import ClaimResult, _f

__all__ = ["write_json", "write_markdown"]


def _json_safe(obj):
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return _f(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def write_counterexamples(path, results: Sequence[ClaimResult]) -> int:
    """Full counterexample vectors by claim, for ``sblf verify --recheck`` (npz; atomic)."""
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
    path = Path(path)
    tmp = path.with_name("." + path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)
    return len(arrays) // 3


def write_json(path, results: Sequence[ClaimResult], ctx: Context, extra: dict | None = None) -> dict:
    from ..simulate import versions
    from .tiers import VERDICTS

    n_vec = write_counterexamples(Path(path).with_name("counterexamples.npz"), results)
    cm = ctx.exact_constants()
    payload = {
        "summary": {v: sum(r.verdict == v for r in results) for v in VERDICTS},
        "verdicts": {
            "proved": "a certificate covers the whole stated domain (exact zero test of the residual, or ball "
                      "arithmetic on every box)",
            "refuted": "a counterexample that survives re-evaluation of the claim's graph in >= 128-bit ball arithmetic",
            "not-refuted": "sampling, search (and trajectories) found no counterexample; no certificate (see evidence)",
        },
        "claims": [r.asdict() for r in results],
        "counterexamples_file": "counterexamples.npz" if n_vec else None,
        "versions": versions(),
        "config": {"scenario": ctx.config, "verify": ctx.settings.asdict(),
                   "exact_constants": cm.records() if cm is not None else [], **(extra or {})},
    }
    payload = _json_safe(payload)
    path = Path(path)
    tmp = path.with_name("." + path.name + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(payload, fh, indent=2)
        fh.write("\n")
    os.replace(tmp, path)
    return payload


def _fmt(x, digits: int = 3) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _fmt_point(p: dict) -> str:
    parts = []
    for k, v in p.items():
        if isinstance(v, list):
            parts.append(f"{k} = [" + ", ".join(f"{a:.6g}" for a in v) + "]")
        elif isinstance(v, dict):
            parts.append(f"{k}: n = {v['n']}, |.| = {v['norm']:.4g}")
        else:
            parts.append(f"{k} = {v}")
    return "; ".join(parts)


def _proof_line(pr: dict) -> str:
    ex = pr.get("exact") or {}
    bb = pr.get("branch_and_bound") or {}
    if pr.get("proved"):
        if pr.get("certificate") == "exact":
            return (f"Certificate (exact): {pr.get('statement')}; GF(p) evaluation, p of {ex.get('prime_bits')} bits, "
                    f"{ex.get('points')} points, {ex.get('choices', 0)} branch choices; probability that it is wrong "
                    f"<= 2^{_fmt(ex.get('log2_error_bound'), 4)}.")
        return (f"Certificate (ball arithmetic): {pr.get('statement')}; {bb.get('boxes')} boxes in {bb.get('seconds')} s, "
                f"exact (sup r <= 0) on {_fmt(100 * (bb.get('exact_fraction') or 0), 4)} % of the domain, the rest within "
                f"the claim's tolerance.")
    parts = [f"No certificate: {pr.get('reason')}."]
    if bb.get("attempted"):
        parts.append(f"Ball arithmetic certified {_fmt(100 * (bb.get('certified_fraction') or 0), 4)} % of the domain "
                     f"({bb.get('boxes')} boxes, {bb.get('seconds')} s).")
    return " ".join(parts)


def write_markdown(path, payload: dict, total_seconds: float | None = None) -> None:
    claims = payload["claims"]
    v = payload["versions"]
    lines = [
        "# Verification of the derivation (Zhao, He, Ge 2014)",
        "",
        f"`sblf verify` -- sblf_tools {v.get('sblf_tools')} (git {str(v.get('git_commit'))[:10]}), CasADi {v.get('casadi')}, "
        f"numpy {v.get('numpy')}, Python {v.get('python')}."
        + (f" Total {total_seconds:.1f} s." if total_seconds is not None else ""),
        "",
        "Verdicts: **proved** = a certificate covers the whole stated domain (the residual lhs - rhs is exactly zero "
        "as a rational function, by evaluation in GF(p) at random points with a Schwartz-Zippel bound; or an "
        "inequality certified on every box of the domain in ball arithmetic, python-flint arb); **refuted** = a "
        "counterexample that survives re-evaluation of the claim's graph in >= 128-bit ball arithmetic; "
        "**not-refuted** = sampling (Sobol, shells, pinned points, barrier-near points in gap coordinates down to "
        "1e-300 evaluated in ball arithmetic), IPOPT search and trajectories found no counterexample, and no "
        "certificate was obtained: evidence, not proof. A residual is a violation when it exceeds "
        "atol + rtol * scale (scale = |lhs| + |rhs| unless stated); rtol, atol per claim below.",
        "",
        "Counts: " + ", ".join(f"{n} {v}" for v, n in payload.get("summary", {}).items()) + ".",
        "",
        "## Verdicts",
        "",
        "| id | variant | kind | verdict | worst violation | rel. to tol | decided by | samples | starts | s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in claims:
        rel = None
        if c["counterexample"]:
            rel = c["counterexample"].get("relative")
        elif c.get("smallest_margin") and "relative_to_tolerance" in c["smallest_margin"]:
            rel = c["smallest_margin"]["relative_to_tolerance"]
        verdict = f"**{c['verdict']}**" if c["verdict"] in ("refuted", "proved") else c["verdict"]
        if c.get("verdict_detail") and c["verdict"] == "not-refuted":
            verdict += f" ({c['verdict_detail'].split(':')[0]})"
        lines.append(
            f"| {c['id']} | {c['variant']} | {c['kind']} | {verdict} | {_fmt(c['worst_violation'])} | {_fmt(rel)} | "
            f"{c['decided_by']} | {c['samples']} | {c['optimizer_starts']} | {c['seconds']:.2f} |"
        )
    # errata
    by_id: dict = {}
    for c in claims:
        by_id.setdefault(c["id"], {})[c["variant"]] = c
    lines += ["", "## Errata found and their corrections", ""]
    n_err = 0
    for cid, vs in by_id.items():
        p = vs.get("printed")
        if p is None or p["verdict"] != "refuted":
            continue
        n_err += 1
        lines.append(f"### {cid}: {p.get('title') or ''}".rstrip(": "))
        lines.append("")
        lines.append(f"Printed: ${p['statement']}$")
        lines.append("")
        cex = p["counterexample"] or {}
        if "point" in cex:
            lines.append(
                f"- refuted ({cex.get('method')}, {cex.get('group', '')}): at {_fmt_point(cex['point'])}"
                f"{' (component %d)' % cex['component'] if p['shape'] != [1, 1] and 'component' in cex else ''}: "
                f"lhs = {_fmt(cex.get('lhs'), 8)}, rhs = {_fmt(cex.get('rhs'), 8)}, violation = {_fmt(cex.get('violation'), 4)} "
                f"(tolerance {_fmt(cex.get('tolerance'), 3)})."
            )
        if cex.get("gap_coordinates"):
            lines.append("- barrier-near point, gap coordinates g = 1 - r^2: " + ", ".join(
                f"{k}: g = {v['g']:.3g} (side {v['side']:+d})" for k, v in cex["gap_coordinates"].items()) + ".")
        pc = cex.get("precision_check")
        if pc:
            thr = ("0 (exact arithmetic: beyond double precision the double-precision tolerance does not apply)"
                   if str(pc.get("threshold", "")).startswith("0") else f"tolerance {_fmt(pc['tolerance'][1], 6)}")
            lines.append(f"- survives re-evaluation in {pc.get('bits')}-bit ball arithmetic: violation in "
                         f"[{_fmt(pc['violation'][0], 6)}, {_fmt(pc['violation'][1], 6)}] > {thr}.")
            if cex.get("violation_set"):
                lines.append(f"- violation set: {cex['violation_set']}.")
        for n in p.get("notes", []):
            lines.append(f"- {n}")
        cor = vs.get("corrected")
        if cor is not None:
            lines.append("")
            lines.append(f"Corrected: ${cor['statement']}$ -- **{cor['verdict']}**"
                         + (f" (smallest margin {_fmt(cor['smallest_margin'].get('value'))})"
                            if cor.get("smallest_margin") and cor["smallest_margin"].get("value") is not None else ""))
            for n in cor.get("notes", []):
                lines.append(f"- {n}")
        else:
            lines.append("")
            lines.append("No corrected statement in this claim set.")
        lines.append("")
    if n_err == 0:
        lines.append("No printed claim is refuted.")
    lines += ["", "## Claims in detail", ""]
    for c in claims:
        lines.append(f"### {c['id']} ({c['variant']}) -- {c['verdict']}")
        lines.append("")
        if c.get("title"):
            lines.append(f"{c['title']}.")
            lines.append("")
        lines.append(f"${c['statement']}$")
        lines.append("")
        lines.append("Domain: " + "; ".join(c.get("domain", [])))
        tol = c.get("tolerance", {})
        if "rtol" in tol:
            lines.append(f"Tolerance: rtol = {tol['rtol']:g}, atol = {tol['atol']:g} ({tol['rule']}).")
        if c.get("verdict_detail"):
            lines.append(f"Verdict detail: {c['verdict_detail']}.")
        pr = c.get("proof")
        if pr:
            lines.append(_proof_line(pr))
        for chk in c.get("precision_checks") or []:
            if chk.get("outcome") == "artefact":
                lines.append(f"- floating-point artefact: the {chk.get('method')} violation does not survive "
                             f"{chk.get('bits')}-bit ball arithmetic (violation {_fmt((chk.get('violation') or [None])[1])} "
                             f"<= tolerance {_fmt((chk.get('tolerance') or [None])[0])}).")
        for w in c.get("weaknesses") or []:
            lines.append(f"- weakness of the evidence: {w}")
        if c["verdict"] != "refuted" and c.get("smallest_margin"):
            m = c["smallest_margin"]
            where = _fmt_point(m["where"]) if isinstance(m.get("where"), dict) and m["where"] and all(
                isinstance(vv, (list, dict)) for vv in m["where"].values()) else m.get("where")
            if "value" in m:
                lines.append(f"Smallest margin rhs - lhs = {_fmt(m['value'])} at {where} ({m.get('group')}).")
            else:
                lines.append(f"Largest |lhs - rhs| = {_fmt(m['largest_abs_residual'])} "
                             f"({_fmt(m['relative_to_tolerance'])} of the tolerance) at {where} ({m.get('group')}).")
        for mm in c["methods"]:
            desc = mm.get("method")
            if mm.get("ran") is False:
                lines.append(f"- {desc}: not run -- {mm.get('reason')}")
                continue
            if desc == "trajectory" and "fd_check" in mm:
                fd = mm["fd_check"]
                lines.append(f"- trajectory ({mm.get('law')}/{mm.get('variant')}, {mm.get('points')} states, "
                             f"{mm.get('simulation')}): worst rel. {_fmt(mm.get('worst_relative'))}; V_dot vs FD of V: "
                             f"max error/allowance {_fmt(fd.get('max_error_over_allowance'))} (max rel. error "
                             f"{_fmt(fd.get('max_rel_error'))}), consistent: {fd.get('consistent')}")
            elif desc == "trajectory" and "refinement" in mm:
                lines.append(f"- trajectory: horizon {mm.get('horizon_s')} s, dt {mm.get('dt_s')} s, refinements: "
                             + ", ".join(f"dt {r['dt_s']:g}: crossing at {r.get('first_violation_t')}" for r in mm["refinement"]))
            elif desc == "trajectory":
                lines.append(f"- trajectory ({mm.get('law')}/{mm.get('variant')}, {mm.get('points')} states): worst rel. "
                             f"{_fmt(mm.get('worst_relative'))}" + (f" -- {mm['error']}" if "error" in mm else ""))
            elif desc == "sampling:barrier-near":
                lines.append(f"- barrier-near sampling (ball arithmetic, gap coordinates): {mm.get('points')} points, "
                             f"worst rel. {_fmt(mm.get('worst_relative'))}, smallest gap "
                             f"{_fmt(min((g.get('smallest_gap') or 1.0) for g in mm.get('groups', {}).values()) if mm.get('groups') else None)}")
            elif desc == "optimizer":
                lines.append(f"- optimizer: {mm.get('starts')} starts, {mm.get('improved')} improved on their start, "
                             f"worst rel. {_fmt(mm.get('worst_relative'))}, statuses {mm.get('statuses')}")
            else:
                lines.append(f"- {desc}: {mm.get('points')} points, worst rel. {_fmt(mm.get('worst_relative'))}"
                             + (f", {mm.get('violations')} violating runs" if "violations" in mm else ""))
        for n in c.get("notes", []):
            lines.append(f"- note: {n}")
        lines.append("")
    path = Path(path)
    tmp = path.with_name("." + path.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)
