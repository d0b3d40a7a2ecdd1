"""Markdown tables of the reproduction report (report.py): setup, verification, sweep, studies."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from ..model.reference import paper_reference_closed_form

__all__ = ["fmt", "setup_table", "verification_sections", "sweep_table", "barrier_study_table", "breakdown_table",
           "actuator_study_table", "learning_table", "cross_check_table", "load_saved", "decisive_metrics",
           "metrics_table", "printed_evidence"]


def fmt(x, digits=4):
    if x is None:
        return "-"
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(fmt(v, digits) for v in x) + "]"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def setup_table(cfg: dict) -> str:
    c = cfg
    Nb = np.asarray(c["constraints"]["Nc1"]) - np.asarray(c["constraints"]["A0"])
    rows = [
        ("vessel", f"Cybership II, parameter set `{c['vessel']['parameter_set']}`", "Sec. IV, Skjetne et al. 2005"),
        ("reference", "eta_xd = 0.5 sin 0.5t, eta_yd = 10 cos 1.1t, eta_psid = (pi/2) sin t", "eq. (35)"),
        ("constraints", f"Nc1 = {fmt(c['constraints']['Nc1'])}, A0 = {fmt(c['constraints']['A0'])}, Nb1 = {fmt(Nb.tolist())}", "Sec. IV"),
        ("initial state", f"eta(0) = {fmt(c['initial']['eta0'])}, v(0) = {fmt(c['initial']['v0'])}", "Sec. IV"),
        ("K1, K2", f"diag {fmt(np.diag(c['gains']['K1']).tolist())}, diag {fmt(np.diag(c['gains']['K2']).tolist())}", "Sec. IV"),
        ("NN", f"{c['nn']['nodes']} nodes, centres `{c['nn']['centres']}`, width {c['nn']['width']}, Gamma_i = {c['nn']['gamma'][0]} I, varsigma_i = {c['nn']['sigma'][0]}, W(0) = {c['nn']['W0']}", "Sec. IV, eqs. (5), (21)"),
        ("(z2^T)^dagger", f"{c['pinv']['mode']} (delta = {c['pinv']['delta']})", "eq. (20), our choice"),
        ("integration", f"{c['sim']['method']}, dt = {c['sim']['dt']} s, {c['sim']['t_final']} s; every run that stops re-checked by the reference integrator (DOP853, rtol 1e-10)", "our choice (the paper gives none)"),
        ("actuator", "no limit (the paper states none); see the actuator study", "-"),
        ("disturbance", c["disturbance"]["model"], "none printed"),
    ]
    lines = ["| item | value | source |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {s} |" for a, b, s in rows]
    return "\n".join(lines)


_STEP_OF = [
    (8, 13, "Step 1 (eqs. 8-13)"),
    (14, 19, "Step 2 (eqs. 14-19)"),
    (20, 24, "Adaptive law (eqs. 20-24)"),
    (25, 34, "Bounds (eqs. 25-34) and Lemma 3.1"),
]


def _step_name(claim_id: str) -> str:
    if claim_id.startswith("lemma"):
        return "Bounds (eqs. 25-34) and Lemma 3.1"
    if claim_id.startswith("thm") or claim_id.startswith("theorem"):
        return "Theorem 3.2"
    m = re.match(r"eq(\d+)", claim_id)
    if m:
        n = int(m.group(1))
        for lo, hi, name in _STEP_OF:
            if lo <= n <= hi:
                return name
    return "Other claims"


def _short(x, digits=3):
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _symbolic_evidence(method: str, sym: dict) -> str:
    """An exact symbolic certificate in one cell: the method, its branches and the largest numerator."""
    br = sym.get("branches") or []
    terms = max((b.get("numerator_terms") or 0 for b in br), default=0)
    deg = max((b.get("numerator_degree") or 0 for b in br), default=0)
    return f"{method}, exact over Q: {len(br)} part(s), numerator <= {terms} terms of degree <= {deg}"


def _evidence(c: dict) -> str:
    """One cell: the certificate of a proved claim, the surviving re-evaluation of a refuted one, the gaps of the
    evidence of a not-refuted one."""
    pr = c.get("proof") or {}
    if c["verdict"] == "proved":
        if pr.get("certificate") == "exact":
            return f"exact, P(wrong) <= 2^{_short((pr.get('exact') or {}).get('log2_error_bound'))}"
        if pr.get("certificate") in ("composition", "Lyapunov composition"):
            links = pr.get("chain") or c.get("chain") or []
            return f"{pr['certificate']} of {len(links)} proved links" if links else str(pr["certificate"])
        sym = pr.get("symbolic") or {}
        if pr.get("certificate") != "ball arithmetic" and sym.get("proved"):
            return _symbolic_evidence(pr.get("certificate"), sym)
        bb = pr.get("branch_and_bound") or {}
        return f"ball arithmetic, {bb.get('boxes')} boxes, gaps to {_short(bb.get('smallest_gap_certified'))}"
    if c["verdict"] == "refuted":
        pc = (c.get("counterexample") or {}).get("precision_check") or {}
        return (f"survives {pc.get('bits')}-bit re-evaluation" if pc else
                (c.get("verdict_detail") or "closed-loop crossing"))
    bits = []
    if c.get("verdict_detail"):
        bits.append(c["verdict_detail"])
    bb = pr.get("branch_and_bound") or {}
    if bb.get("attempted"):
        bits.append(f"{_short(100 * (bb.get('certified_fraction') or 0))} % certified")
    elif c.get("reason"):
        bits.append(c["reason"])
    elif pr.get("reason"):
        bits.append("no certificate")
    if c.get("weaknesses"):
        bits.append(f"{len(c['weaknesses'])} weakness(es)")
    return "; ".join(bits) or "-"


def _counterexample_text(ce: dict) -> str:
    pts = []
    for k, v in (ce.get("point") or {}).items():
        if isinstance(v, list):
            pts.append(f"{k} = [" + ", ".join(f"{a:.4g}" for a in v) + "]")
        elif isinstance(v, dict):
            pts.append(f"{k}: {v.get('n')} entries, |.| = {v.get('norm', float('nan')):.3g}")
    gaps = ce.get("gap_coordinates") or {}
    g = (" (gap coordinates: " + ", ".join(f"{k} g = {v['g']:.3g}" for k, v in gaps.items()) + ")") if gaps else ""
    pc = ce.get("precision_check") or {}
    surv = f"; survives {pc.get('bits')}-bit ball arithmetic" if pc else ""
    if ce.get("method") == "sampling:barrier-near":
        cmp_ = (f": violation {_short(ce.get('violation'))} > 0 in exact (ball) arithmetic, beyond double precision "
                f"(the double-precision tolerance, {_short(ce.get('tolerance'))}, does not apply there)")
    elif ce.get("tolerance") is None:
        cmp_ = f": violation {_short(ce.get('violation'))} > 0"
    else:
        cmp_ = f": violation {_short(ce.get('violation'))} > tolerance {_short(ce.get('tolerance'))}"
    return f"Counterexample ({ce.get('method')}): " + "; ".join(pts) + g + cmp_ + f"{surv}."


def verification_sections(ver: dict | None) -> tuple[str, str]:
    if ver is None:
        msg = "_Verification was not run (or failed); run `sblf verify --out DIR`._"
        return msg, msg
    claims = ver["claims"]
    counts = ver.get("summary") or {}
    table = ["Verdicts: **proved** = an exact certificate covers the whole stated domain with no tolerance: the exact zero test of the residual (GF(p), Schwartz-Zippel bound), a sign-evident normal form or a Handelman or sum-of-squares representation over Q, ball arithmetic on every box (sup(lhs - rhs) <= 0, open barrier bounds down to gap 1e-300), or a composition of proved links; **refuted** = a counterexample that survives re-evaluation of the claim's graph in >= 128-bit ball arithmetic (barrier-near points beyond double precision: the violation ball lies above 0); closed-loop claims: a crossing the reference integrator confirms, and for the tracking claim a reference solution whose 10-s windowed rms of z1 settles on a plateau over 60 s; **not-refuted** = no counterexample "
             "and no certificate (evidence, not proof; the cell gives the prover's reason); **definition** = checked "
             "exactly, never counted among the proved. The worst-violation column is the residual at the point of "
             "largest violation relative to the tolerance, in double precision (a positive value on a proved claim "
             "is within the tolerance and below what exact arithmetic gives). Counts: "
             + ", ".join(f"{n} {v}" for v, n in counts.items()) + ".", "",
             "| claim | variant | kind | verdict | worst violation | decided by | certificate / evidence | samples |",
             "|---|---|---|---|---|---|---|---|"]
    for c in claims:
        table.append(f"| `{c['id']}` | {c['variant']} | {c['kind']} | **{c['verdict']}** | "
                     f"{_short(c.get('worst_violation'))} | {c.get('decided_by', '?')} | {_evidence(c)} | {c.get('samples')} |")
    failed_printed = [c for c in claims if c["variant"] == "printed" and c["verdict"] == "refuted"]
    corrected = {c["id"]: c for c in claims if c["variant"] == "corrected"}
    errata = ["", "**Errata found** (printed claims refuted, and their corrections):", ""]
    for c in failed_printed:
        corr = corrected.get(c["id"])
        fix = f"corrected: {corr['verdict']}" if corr else "no corrected variant"
        errata.append(f"- `{c['id']}`: refuted (worst violation {_short(c.get('worst_violation'))}); {fix}.")
    summary = "\n".join(table + errata)
    # derivation section, grouped by step
    groups: dict[str, list] = {}
    for c in claims:
        groups.setdefault(_step_name(c["id"]), []).append(c)
    parts = []
    for name in [n for _, _, n in _STEP_OF] + ["Theorem 3.2", "Other claims"]:
        if name not in groups:
            continue
        parts.append(f"### {name}\n")
        for c in groups[name]:
            parts.append(f"**`{c['id']}` ({c['variant']}, {c['kind']}): {c['verdict']}**\n")
            parts.append(f"$$\n{c['statement']}\n$$\n")
            if c["verdict"] == "refuted" and c.get("counterexample"):
                parts.append(_counterexample_text(c["counterexample"]) + "\n")
            else:
                parts.append(f"Worst margin: {_short(c.get('worst_violation'))}. {_evidence(c)}.\n")
    return summary, "\n".join(parts)


def sweep_table(rows) -> str:
    if not rows:
        return "_No sweep was run._"
    keys = list(rows[0]["params"])
    lines = ["| " + " | ".join(keys) + " | fixed-step run | verdict | fixed-step stop an artefact? | max ratio "
             "(fixed step) | max \\|tau\\| |", "|" + "---|" * (len(keys) + 5)]
    for r in rows:
        lines.append("| " + " | ".join(str(r["params"][k]) for k in keys) +
                     f" | {r['status']} | **{r.get('verdict')}** | {fmt(r.get('fixed_step_artefact'))} | "
                     f"{fmt(r.get('max_ratio'), 3)} | {fmt(r.get('max_abs_tau'), 3)} |")
    return "\n".join(lines)


def barrier_study_table(study: dict) -> str:
    """Fixed-step RK4 at several dt against the reference solution (printed adaptive law, paper scenario)."""
    if not study:
        return ""
    lines = ["| integrator | ends | stop [s] | closest 1 - \\|z1_psi\\|/Nb_psi (at t [s]) | peak \\|tau\\| [N, N, N m] |",
             "|---|---|---|---|---|"]
    for r in study["fixed_step"]:
        lines.append(f"| RK4 dt = {r['dt']:g} s | {r['status']} (gap {fmt(r['gap_psi_at_stop'], 3)} at the stop) | "
                     f"{fmt(r['stop_t'], 6)} | {r['closest_gap_psi_before_stop']:.3g} before the stop "
                     f"({r['closest_gap_psi_t']:.4f}) | {fmt(r['peak_abs_tau_before_stop'], 3)} before the stop |")
    for r in study["reference_to_graze"]:
        lines.append(f"| reference {r['method']} rtol {r['rtol']:g} | {r['class']} to {r['t_final']:g} s | - | "
                     f"{r['min_gap'][2]:.3g} ({r['min_gap_t'][2]:.5f}) | {fmt(r['peak_abs_tau'], 3)} |")
    return "\n".join(lines)


def breakdown_table(study: dict) -> str:
    lines = ["| reference | class | stop [s] | axis | closest gaps (x, y, psi) | peak \\|tau\\| | accepted steps | "
             "smallest step [s] |", "|---|---|---|---|---|---|---|---|"]
    for r in study.get("reference_to_breakdown", []):
        lines.append(f"| {r['method']} rtol {r['rtol']:g} | {r['class']} | {fmt(r['stop_t'], 8)} | {r['stop_axis']} | "
                     f"{fmt(r['min_gap'], 3)} | {fmt(r['peak_abs_tau'], 3)} | {r['accepted_steps']} | "
                     f"{fmt(r['smallest_step'], 3)} |")
    return "\n".join(lines)


def actuator_study_table(study: dict) -> str:
    if not study:
        return ""
    lines = ["| design | limit / tau_c | tau_max [N, N, N m] | verdict | when [s] | axis | closest gaps (x, y, psi) | "
             "peak commanded \\|tau\\| |", "|---|---|---|---|---|---|---|---|"]
    for r in study["rows"]:
        lines.append(f"| {r['law']} {r['variant']}, {r['scenario']} | {r['scale']:g} | {fmt(r['tau_max'], 3)} | "
                     f"**{r['class']}** | {fmt(r['t'], 5)} | {r['axis'] or '-'} | {fmt(r['min_gap'], 3)} | "
                     f"{fmt(r['peak_abs_tau_commanded'], 3)} |")
    return "\n".join(lines)


def learning_table(entries: list[dict]) -> str:
    if not entries:
        return "_No learning diagnostics._"
    lines = ["| run | NN rel. error (x, y, psi) | frozen-weight rel. error | basis spread | no-NN baseline | verdict |",
             "|---|---|---|---|---|---|"]
    for e in entries:
        b = e.get("no_nn_baseline") or {}
        base = (f"{b.get('verdict')}, max ratio {fmt(b.get('max_ratio'), 3)}, tail rms {fmt(b.get('rms_z1_tail'), 3)}"
                if b else "-")
        lines.append(f"| `{e['run']}` | {fmt(e.get('nn_rel_error'), 3)} | {fmt(e.get('frozen_weight_rel_error'), 3)} | "
                     f"{fmt(e.get('basis_spread'), 3)} | {base} | **{e.get('verdict')}** |")
    return "\n".join(lines)


def cross_check_table(checks: dict) -> str:
    lines = ["| run | fixed step: closest gaps | reference: class, closest gaps (method, steps) | max gap difference | "
             "agree |", "|---|---|---|---|---|"]
    for name, c in checks.items():
        r = c["reference"]
        lines.append(f"| `{name}` | {fmt(c['fixed_step']['min_gap'], 3)} | {r['class']}, {fmt(r['min_gap'], 3)} "
                     f"({r['final_method']}, {r['accepted_steps']}) | {fmt(c['max_gap_difference'], 2)} | "
                     f"**{fmt(c['agree'])}** |")
    return "\n".join(lines)


def load_saved(out: Path, name: str) -> tuple[dict, dict]:
    run = json.loads((out / "runs" / name / "run.json").read_text())
    with np.load(out / "runs" / name / "trajectory.npz") as data:
        arrays = {k: data[k] for k in data.files}
    return run, arrays


def decisive_metrics(run: dict) -> dict:
    """The metrics of the solution that decides the verdict: the reference solution's for a re-checked run
    (a fixed-step run that stopped early has metrics over its partial horizon only)."""
    return run["recheck"]["metrics"] if "recheck" in run else run["metrics"]


def metrics_table(specs, out: Path) -> str:
    lines = ["| run | role | fixed-step run ends | verdict (re-checked) | fixed-step stop an artefact? | closest gap "
             r"1 - \|z1_i\|/Nb_i (x, y, psi) | max \|eta_i\|/Nc1_i | rms z1, last 10% | peak \|tau\| [N, N, N m] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for spec in specs:
        run, _ = load_saved(out, spec.name)
        m, v = decisive_metrics(run), run["verdict"]
        ends = run["status"] if run["status"] != "barrier" else f"barrier stop at {run['verdict'].get('fixed_step', {}).get('t', '?')} s"
        lines.append(
            f"| `{spec.name}` | {spec.role} | {ends} | **{v['class']}**"
            f"{'' if v.get('t') is None else ' at %.6g s' % v['t']}{'' if not v.get('axis') else ' (' + v['axis'] + ')'} | "
            f"{fmt(v.get('fixed_step_artefact'))} | {fmt(v['min_gap'], 3)} | {fmt(m.get('max_eta_ratio'), 3)} | "
            f"{fmt(m['rms_z1_tail'], 3)} | {fmt(v['peak_abs_tau'], 3)} |"
        )
    return "\n".join(lines)


def printed_evidence(out: Path, study: dict) -> str:
    """What the printed design does, from the saved runs and the reference solution (two methods)."""
    run, a = load_saved(out, "sblf-nn_printed")
    v = run["verdict"]
    fx = v.get("fixed_step", {})
    rc = run.get("recheck", {})
    stop = rc.get("stop", {})
    lines = [
        f"- **Fixed step.** {fx.get('reason', run['message'])}.",
        f"- **Reference solution** ({v['integrator']}): {rc.get('message', '-')}. The psi error does not cross: it "
        f"grazes the barrier with a closest gap of {v['min_gap'][2]:.3g} at t = {v['min_gap_t'][2]:.6g} s; then the y "
        f"error is driven to a gap of {fmt(v['min_gap'][1], 3)} and the integration breaks down at t = "
        f"{fmt(stop.get('t'), 7)} s (step {fmt(rc.get('integrator', {}).get('smallest_step'), 3)} s, the spacing of "
        f"doubles), with a torque of {fmt([abs(x) for x in (stop.get('tau_at_stop') or [])] or None, 3)} (N, N, N m). "
        f"Verdict: **{v['class']}**: in double precision nobody can say whether the exact solution crosses; the "
        f"fixed-step crossing at 0.875 s is an artefact of the step (`fixed_step_artefact` = "
        f"{fmt(v.get('fixed_step_artefact'))}).",
    ]
    if study:
        bd = study.get("reference_to_breakdown", [])
        if len(bd) >= 2:
            lines.append(f"- **Second method.** {bd[1]['method']} (implicit, exact sparse Jacobian, rtol "
                         f"{bd[1]['rtol']:g}) ends {bd[1]['class']} at t = {fmt(bd[1]['stop_t'], 8)} s on {bd[1]['stop_axis']}; "
                         f"{bd[0]['method']} rtol {bd[0]['rtol']:g} at {fmt(bd[0]['stop_t'], 8)} s. The psi graze: "
                         + ", ".join(f"{r['method']} rtol {r['rtol']:g}: gap {r['min_gap'][2]:.3g} at {r['min_gap_t'][2]:.6f} s"
                                     for r in study.get("reference_to_graze", [])) + ".")

    eta_d_dot_max = np.abs(paper_reference_closed_form(np.linspace(0.0, 100.0, 100001))[1]).max(axis=1)
    lines += [
        f"- **Why.** The reference asks Cybership II (a 1.255 m model ship) for |eta_d_dot| up to "
        f"{fmt(eta_d_dot_max.tolist(), 3)} (m/s, m/s, rad/s): 11 m/s in y is ~20 times its service speed. With "
        f"Gamma_i = 0.01 and width 50 every node is ~1 and the network is a slow integrator of z2; the barrier terms "
        f"(coupling and (z2^T)^dagger) then hold z1 inside by a torque that grows like 1/gap: "
        f"{fmt(v['peak_abs_tau'], 3)} (N, N, N m) up to the breakdown, on a 23.8 kg model.",
        "- **What it means for Theorem 3.2.** The barrier is kept only as long as the input is unbounded: the actuator "
        "study below shows what happens with any finite limit. `thm3.2` is decided from these verdict classes.",
    ]
    return "\n".join(lines)


