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


def write_json(path, results: Sequence[ClaimResult], ctx: Context, extra: dict | None = None) -> dict:
    from ..simulate import versions

    payload = {
        "claims": [r.asdict() for r in results],
        "versions": versions(),
        "config": {"scenario": ctx.config, "verify": ctx.settings.asdict(), **(extra or {})},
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
        "Each claim is tried by three methods: Sobol sampling with shells (next to the barrier, z2 next to 0, large z2) "
        "and pinned special points (z2 = 0, z1 = 0 exactly); IPOPT maximising the violation relative to the tolerance "
        "from the worst samples; and, for closed-loop claims, evaluation along a simulated trajectory with the "
        "symbolic V_dot checked against a finite difference of V(t). A residual is a violation when it exceeds "
        "atol + rtol * scale (scale = |lhs| + |rhs| unless stated); rtol, atol per claim below.",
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
        verdict = f"**{c['verdict']}**" if c["verdict"] == "fails" else c["verdict"]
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
        if p is None or p["verdict"] != "fails":
            continue
        n_err += 1
        lines.append(f"### {cid}: {p.get('title') or ''}".rstrip(": "))
        lines.append("")
        lines.append(f"Printed: ${p['statement']}$")
        lines.append("")
        cex = p["counterexample"] or {}
        if "point" in cex:
            lines.append(
                f"- fails ({cex.get('method')}, {cex.get('group', '')}): at {_fmt_point(cex['point'])}"
                f"{' (component %d)' % cex['component'] if p['shape'] != [1, 1] and 'component' in cex else ''}: "
                f"lhs = {_fmt(cex.get('lhs'), 8)}, rhs = {_fmt(cex.get('rhs'), 8)}, violation = {_fmt(cex.get('violation'), 4)} "
                f"(tolerance {_fmt(cex.get('tolerance'), 3)})."
            )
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
        lines.append("No printed claim failed.")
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
        if c["verdict"] == "holds" and c.get("smallest_margin"):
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
