"""verification.md: the verdicts table, the errata and every claim in detail, from the JSON payload.

Robust to any value being None or NaN (the JSON writes non-finite numbers as null): a missing number is
printed ``n/a``, never a crash after the verdicts are known.
"""

from __future__ import annotations

import math

from ..util.atomic import write_text_atomic
from .output import write_json
from .results import plural

__all__ = ["write_json", "write_markdown", "claims_title", "plural", "DEFAULT_TITLE"]

DEFAULT_TITLE = "Verification of the derivation (Zhao, He, Ge 2014)"


def _num(x, spec: str = ".3g") -> str:
    """``x`` formatted with ``spec``, or ``n/a`` when it is not a finite number."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return "n/a" if x is None else str(x)
    if isinstance(x, float) and not math.isfinite(x):
        return "n/a" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    try:
        return format(x, spec)
    except (TypeError, ValueError):
        return str(x)


def _fmt(x, digits: int = 3) -> str:
    if isinstance(x, float) or x is None:
        return _num(x, f".{digits}g")
    return str(x)


def _pct(x) -> str:
    return _num(100 * x, ".4g") if isinstance(x, (int, float)) and not isinstance(x, bool) else "n/a"


def _fmt_point(p) -> str:
    if not isinstance(p, dict):
        return str(p)
    parts = []
    for k, v in p.items():
        if isinstance(v, list):
            parts.append(f"{k} = [" + ", ".join(_num(a, ".6g") for a in v) + "]")
        elif isinstance(v, dict):
            parts.append(f"{k}: n = {v.get('n')}, |.| = {_num(v.get('norm'), '.4g')}")
        else:
            parts.append(f"{k} = {v}")
    return "; ".join(parts)


def _proof_line(pr: dict) -> str:
    ex = pr.get("exact") or {}
    bb = pr.get("branch_and_bound") or {}
    method = pr.get("method") or pr.get("certificate")
    if pr.get("proved"):
        if pr.get("certificate") == "exact":
            return (f"Certificate (exact zero test): {pr.get('statement')}; GF(p) evaluation, p of "
                    f"{_num(ex.get('prime_bits'), 'd')} bits, {plural(ex.get('points'), 'point')}, "
                    f"{plural(ex.get('choices', 0), 'branch choice')}; probability that it is wrong <= "
                    f"2^{_fmt(ex.get('log2_error_bound'), 4)}.")
        if method == "composition":
            links = pr.get("chain") or []
            return "Composed: every link proved (" + ", ".join(f"{lk['id']} ({lk['variant']})" for lk in links) + ")."
        if method == "ball arithmetic":
            return (f"Certificate (ball arithmetic, exact): {pr.get('statement')}; {plural(bb.get('boxes'), 'box', 'boxes')}, "
                    f"{_num(bb.get('work'), ',')} instruction evaluations, sup(lhs - rhs) <= 0 on every box.")
        return f"Certificate ({method}, exact rational arithmetic): {pr.get('statement')}."
    return f"No certificate: {pr.get('reason')}."


def claims_title(files) -> str:
    """The heading of a report on a user's claims files (their display paths)."""
    names = [f"`{f}`" for f in files or []]
    if not names:
        return "Verification of claims"
    listed = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return f"Verification of the claims in {listed}"


def _header(payload: dict, title: str) -> list:
    v = payload.get("versions") or {}
    src = str(v.get("source_hash") or "n/a")[:12]
    return [
        f"# {title}",
        "",
        f"`sblf verify` -- sblf_tools {v.get('sblf_tools')} (source hash {src}), CasADi {v.get('casadi')}, numpy "
        f"{v.get('numpy')}, scipy {v.get('scipy')}, python-flint {v.get('python-flint')}. Wall times: `timings.json`.",
        "",
        "Verdicts: **proved** = an exact certificate covers the whole stated domain, sup(lhs - rhs) <= 0 with no "
        "tolerance (the residual is zero as a rational function, by evaluation in GF(p) at random points with a "
        "Schwartz-Zippel bound; a sign-evident normal form, a Handelman (LP) or sum-of-squares certificate of the "
        "exact rational residual, checked in rational arithmetic; ball-arithmetic branch and bound with "
        "sup(lhs - rhs) <= 0 on every box; or a chain whose links are all proved); a certificate that needs the "
        "tolerance is evidence, never a proof; **definition** = checked exactly, not counted as proved; **refuted** = a "
        "counterexample that survives re-evaluation of the claim's graph in >= 128-bit ball arithmetic; "
        "**not-refuted** = sampling (Sobol, shells, pinned points, barrier-near points in gap coordinates down to "
        "1e-300 evaluated in ball arithmetic), IPOPT search and trajectories found no counterexample, and no "
        "certificate was obtained: evidence, not proof. A residual is a violation when it exceeds "
        "atol + rtol * scale (scale = |lhs| + |rhs| unless stated); rtol, atol per claim below.",
        "",
        "Counts: " + ", ".join(f"{n} {k}" for k, n in (payload.get("summary") or {}).items()) + ".",
    ]


def _table(claims: list) -> list:
    lines = ["", "## Verdicts", "",
             "| id | variant | kind | verdict | worst violation | rel. to tol | decided by | samples | starts |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c in claims:
        rel = None
        cex, margin = c.get("counterexample"), c.get("smallest_margin")
        if cex:
            rel = cex.get("relative")
        elif margin and "relative_to_tolerance" in margin:
            rel = margin.get("relative_to_tolerance")
        verdict = f"**{c.get('verdict')}**" if c.get("verdict") in ("refuted", "proved") else str(c.get("verdict"))
        if c.get("verdict_detail") and c.get("verdict") == "not-refuted":
            verdict += f" ({str(c['verdict_detail']).split(':')[0]})"
        if c.get("reproducible") is False:
            verdict += " (wall-clock cap: not reproducible)"
        lines.append(f"| {c.get('id')} | {c.get('variant')} | {c.get('kind')} | {verdict} | "
                     f"{_fmt(c.get('worst_violation'))} | {_fmt(rel)} | {c.get('decided_by')} | {c.get('samples')} | "
                     f"{c.get('optimizer_starts')} |")
    open_ = [c for c in claims if c.get("verdict") == "not-refuted"]
    if open_:
        lines += ["", "## Why the not-refuted claims are not proved", "",
                  "One line per claim: which prover got how far, and the named obstacle.", ""]
        lines += [f"- {c.get('id')} ({c.get('variant')}): {c.get('reason') or 'no reason recorded'}" for c in open_]
    return lines


def _counterexample_lines(p: dict) -> list:
    lines = []
    cex = p.get("counterexample") or {}
    if "point" in cex:
        comp = cex.get("component")
        where = f" (component {comp})" if p.get("shape") != [1, 1] and comp is not None else ""
        lines.append(f"- refuted ({cex.get('method')}, {cex.get('group', '')}): at {_fmt_point(cex['point'])}{where}: "
                     f"lhs = {_fmt(cex.get('lhs'), 8)}, rhs = {_fmt(cex.get('rhs'), 8)}, violation = "
                     f"{_fmt(cex.get('violation'), 4)} (tolerance {_fmt(cex.get('tolerance'), 3)}).")
    gaps = cex.get("gap_coordinates")
    if isinstance(gaps, dict) and gaps:
        lines.append("- barrier-near point, gap coordinates g = 1 - r^2: " + ", ".join(
            f"{k}: g = {_num((v or {}).get('g'), '.3g')} (side {_num((v or {}).get('side'), '+d')})"
            for k, v in gaps.items()) + ".")
    pc = cex.get("precision_check")
    if pc:
        tol = pc.get("tolerance") or [None, None]
        viol = pc.get("violation") or [None, None]
        thr = ("0 (exact arithmetic: beyond double precision the double-precision tolerance does not apply)"
               if str(pc.get("threshold", "")).startswith("0") else f"tolerance {_fmt(tol[-1], 6)}")
        lines.append(f"- survives re-evaluation in {_num(pc.get('bits'), 'd')}-bit ball arithmetic: violation in "
                     f"[{_fmt(viol[0], 6)}, {_fmt(viol[-1], 6)}] > {thr}.")
        if cex.get("violation_set"):
            lines.append(f"- violation set: {cex['violation_set']}.")
    return lines


def _errata(claims: list) -> list:
    by_id: dict = {}
    for c in claims:
        by_id.setdefault(c.get("id"), {})[c.get("variant")] = c
    lines = ["", "## Errata found and their corrections", ""]
    n_err = 0
    for cid, vs in by_id.items():
        p = vs.get("printed")
        if p is None or p.get("verdict") != "refuted":
            continue
        n_err += 1
        lines += [f"### {cid}: {p.get('title') or ''}".rstrip(": "), "", f"Printed: ${p.get('statement')}$", ""]
        lines += _counterexample_lines(p)
        lines += [f"- {n}" for n in p.get("notes") or []]
        cor = vs.get("corrected")
        lines.append("")
        if cor is not None:
            m = cor.get("smallest_margin") or {}
            lines.append(f"Corrected: ${cor.get('statement')}$ -- **{cor.get('verdict')}**"
                         + (f" (smallest margin {_fmt(m.get('value'))})" if m.get("value") is not None else ""))
            lines += [f"- {n}" for n in cor.get("notes") or []]
        else:
            lines.append("No corrected statement in this claim set.")
        lines.append("")
    if n_err == 0:
        lines.append("No printed claim is refuted.")
    return lines


def _method_line(mm: dict) -> str:
    desc = mm.get("method")
    if mm.get("ran") is False:
        return f"- {desc}: not run -- {mm.get('reason')}"
    if desc == "trajectory" and "fd_check" in mm:
        fd = mm.get("fd_check") or {}
        return (f"- trajectory ({mm.get('law')}/{mm.get('variant')}, {plural(mm.get('points'), 'state')}, "
                f"{mm.get('simulation')}): worst rel. {_fmt(mm.get('worst_relative'))}; V_dot vs FD of V: max "
                f"error/allowance {_fmt(fd.get('max_error_over_allowance'))} (max rel. error "
                f"{_fmt(fd.get('max_rel_error'))}), consistent: {fd.get('consistent')}")
    if desc == "trajectory" and "refinement" in mm:
        return (f"- trajectory: horizon {mm.get('horizon_s')} s, dt {mm.get('dt_s')} s, refinements: "
                + ", ".join(f"dt {_num((r or {}).get('dt_s'), 'g')}: crossing at {(r or {}).get('first_violation_t')}"
                            for r in mm.get("refinement") or []))
    if desc == "trajectory":
        return (f"- trajectory ({mm.get('law')}/{mm.get('variant')}, {plural(mm.get('points'), 'state')}): worst rel. "
                f"{_fmt(mm.get('worst_relative'))}" + (f" -- {mm['error']}" if "error" in mm else ""))
    if desc == "sampling:barrier-near":
        gaps = [g.get("smallest_gap") for g in (mm.get("groups") or {}).values() if isinstance(g, dict)]
        gaps = [g for g in gaps if isinstance(g, (int, float)) and not isinstance(g, bool) and math.isfinite(g)]
        return (f"- barrier-near sampling (ball arithmetic, gap coordinates): {plural(mm.get('points'), 'point')}, "
                f"worst rel. {_fmt(mm.get('worst_relative'))}, smallest gap {_fmt(min(gaps) if gaps else None)}")
    if desc == "optimizer":
        return (f"- optimizer: {plural(mm.get('starts'), 'start')}, {_num(mm.get('improved'), 'd')} improved on their start, "
                f"worst rel. {_fmt(mm.get('worst_relative'))}, statuses {mm.get('statuses')}")
    return (f"- {desc}: {plural(mm.get('points'), 'point')}, worst rel. {_fmt(mm.get('worst_relative'))}"
            + (f", {plural(mm.get('violations'), 'violating run')}" if "violations" in mm else ""))


def _margin_line(m: dict) -> str | None:
    w = m.get("where")
    where = _fmt_point(w) if isinstance(w, dict) and w and all(isinstance(vv, (list, dict)) for vv in w.values()) else w
    if "value" in m:
        return f"Smallest margin rhs - lhs = {_fmt(m.get('value'))} at {where} ({m.get('group')})."
    if "largest_abs_residual" in m:
        return (f"Largest |lhs - rhs| = {_fmt(m.get('largest_abs_residual'))} "
                f"({_fmt(m.get('relative_to_tolerance'))} of the tolerance) at {where} ({m.get('group')}).")
    return None


def _details(claims: list) -> list:
    lines = ["", "## Claims in detail", ""]
    for c in claims:
        lines += [f"### {c.get('id')} ({c.get('variant')}) -- {c.get('verdict')}", ""]
        if c.get("title"):
            lines += [f"{c['title']}.", ""]
        lines += [f"${c.get('statement')}$", "", "Domain: " + "; ".join(str(d) for d in c.get("domain") or [])]
        tol = c.get("tolerance") or {}
        if "rtol" in tol:
            lines.append(f"Tolerance: rtol = {_num(tol.get('rtol'), 'g')}, atol = {_num(tol.get('atol'), 'g')} "
                         f"({tol.get('rule')}).")
        if c.get("verdict_detail"):
            lines.append(f"Verdict detail: {c['verdict_detail']}.")
        if c.get("reproducible") is False:
            lines.append("Not reproducible: a wall-clock cap, not a work count, ended part of this claim's work "
                         "(raise --prove-budget); on another machine or under another load the evidence may differ.")
        if isinstance(c.get("proof"), dict) and c["proof"]:
            lines.append(_proof_line(c["proof"]))
        for chk in c.get("precision_checks") or []:
            if isinstance(chk, dict) and chk.get("outcome") == "artefact":
                lines.append(f"- floating-point artefact: the {chk.get('method')} violation does not survive "
                             f"{_num(chk.get('bits'), 'd')}-bit ball arithmetic (violation {_fmt((chk.get('violation') or [None])[-1])} "
                             f"<= tolerance {_fmt((chk.get('tolerance') or [None])[0])}).")
        lines += [f"- weakness of the evidence: {w}" for w in c.get("weaknesses") or []]
        if c.get("verdict") != "refuted" and isinstance(c.get("smallest_margin"), dict):
            line = _margin_line(c["smallest_margin"])
            if line:
                lines.append(line)
        lines += [_method_line(mm) for mm in c.get("methods") or [] if isinstance(mm, dict)]
        lines += [f"- note: {n}" for n in c.get("notes") or []]
        lines.append("")
    return lines


def write_markdown(path, payload: dict, title: str | None = None) -> None:
    """Write ``verification.md`` from the payload of :func:`write_json` (nothing machine-dependent).

    ``title``: the report's heading (default :data:`DEFAULT_TITLE`, the paper's derivation); a user's claims
    files give ``"Verification of the claims in ..."`` (see :func:`claims_title`).
    """
    claims = [c for c in payload.get("claims") or [] if isinstance(c, dict)]
    lines = _header(payload, title or DEFAULT_TITLE) + _table(claims) + _errata(claims) + _details(claims)
    write_text_atomic(path, "\n".join(lines) + "\n")
