"""The "Certified guarantees" of a report: ``sblf certify`` on stated sets, saved as
``certificates/<name>/certificate.json`` + ``certificate.md``, and the section's table.

Each certificate is exactly what ``sblf certify`` writes for the same design, law, variant and set (the set as a
``[certify]`` table). The section puts the certified numbers (level, z1 and eta bounds, torque bound) next to the
Monte Carlo second method's (runs inside the level, peak |tau| over the bound), and for the adaptive laws whether
Theorem 3.2's own argument closes.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..certify import certify_prepared, write_certificate
from ..design.prepared import Prepared
from ..util.errors import UsageError
from ..util.outdir import claim

__all__ = ["CertificateSpec", "run_certificates", "load_certificates", "certified_section"]


@dataclass(frozen=True)
class CertificateSpec:
    """One certificate of a report: its directory name, what it is about (for the table) and its set."""

    name: str
    title: str
    table: dict = field(default_factory=dict)  # the [certify] table: z1_frac, z2_max, d_max, ...


def run_certificates(out_path: Path, jobs: list[tuple[CertificateSpec, Prepared]],
                     progress=None) -> tuple[list[dict], list[str], dict]:
    """Every certificate into ``out_path/certificates/<name>/``; (summaries, the files written relative to
    ``out_path``, wall times). The caller has claimed ``out_path`` (foreign files below it were refused there)."""
    summaries, written, walls = [], [], {}
    for spec, prep in jobs:
        t0 = time.perf_counter()
        if progress:
            progress(f"certify {spec.name}")
        try:
            record = certify_prepared(prep, dict(spec.table), None, progress=None)
        except UsageError as exc:  # outside what the certificate covers (e.g. a tan barrier): said, not hidden
            summaries.append({"name": spec.name, "title": spec.title, "verdict": "not applicable", "reason": str(exc)})
            walls[spec.name] = time.perf_counter() - t0
            continue
        out = claim(out_path / "certificates" / spec.name, "certify", force=True)
        write_certificate(out, record)
        out.finish()
        walls[spec.name] = time.perf_counter() - t0
        summaries.append(summary(spec, json.loads((out.path / "certificate.json").read_text())))
        written += sorted(p.relative_to(out_path).as_posix() for p in out.path.rglob("*") if p.is_file())
    return summaries, written, walls


def load_certificates(out_path: Path, specs: list[CertificateSpec]) -> list[dict]:
    """The saved certificates' summaries (``--redraw``), in the order of ``specs``; missing ones are skipped."""
    out = []
    for spec in specs:
        f = out_path / "certificates" / spec.name / "certificate.json"
        if f.exists():
            out.append(summary(spec, json.loads(f.read_text())))
    return out


def summary(spec: CertificateSpec, rec: dict) -> dict:
    """The numbers the section shows, from one certificate.json."""
    mc = rec.get("montecarlo") or {}
    th = rec.get("theorem_3_2")
    dm = rec.get("disturbance_margin") or (rec.get("margin") or {}).get("would_close") or None
    ident = (rec.get("derivative") or {}).get("identity_certificate") or {}
    return {"name": spec.name, "title": spec.title, "verdict": rec["verdict"], "set": rec["set"],
            "axes": rec["design"]["axes"], "level": rec.get("level"), "ultimate_level": rec.get("ultimate_level"),
            "ultimate_time_bound": rec.get("ultimate_time_bound"), "z1_ultimate_bound": rec.get("z1_ultimate_bound"),
            "z1_bound_over_Nb": rec.get("z1_bound_over_Nb"), "eta_bound": rec.get("eta_bound"),
            "eta_kept": rec.get("eta_kept"), "tau_bound": rec.get("tau_bound"), "W_hat_bound": rec.get("W_hat_bound"),
            "margin": rec.get("margin"), "summary": rec.get("summary"),
            "levels_tried": [{k: t.get(k) for k in ("level", "status", "worst_upper")} for t in rec.get("levels_tried", [])],
            "disturbance": None if dm is None else {k: dm.get(k) for k in ("level", "scale_closes",
                                                                           "scale_fails_or_undecided", "status_above")},
            "weights": None if "weights" not in rec else {k: rec["weights"].get(k) for k in ("W_star", "gamma", "sigma",
                                                                                           "nodes", "rho")},
            "identity_error_bound": ident.get("error_bound"),
            "montecarlo": {**{k: mc.get(k) for k in ("n", "kept", "inside_level", "max_V_over_level",
                                                     "max_tau_over_bound", "peak_abs_tau", "horizon_s", "integrator",
                                                     "adversarial_runs", "max_z1_over_Nb")},
                           "fixed_step_crossings": len(mc.get("crossed_runs") or []),
                           "rechecked": len(mc.get("rechecks") or []),
                           "confirmed": sum(bool(r.get("confirmed")) for r in mc.get("rechecks") or []),
                           "recheck_status": sorted({r.get("status", "") for r in mc.get("rechecks") or []})},
            "theorem_3_2": None if th is None else {
                "applies": th.get("applies"), "closes_at": th.get("closes_at"),
                "shell_refutes": th.get("shell_refutes"),
                "levels": [{k: t.get(k) for k in ("level", "alpha", "beta", "V0_plus_beta_over_alpha", "closes",
                                                  "eps_bar_norm")}
                           for t in th.get("levels", [])]},
            "file": f"certificates/{spec.name}/certificate.md"}


def _g(x, fmt: str = ".4g") -> str:
    return "n/a" if x is None else format(x, fmt)


def _axes(d: dict | None, axes) -> str:
    return "n/a" if not d else ", ".join(f"{a} {_g(d[a])}" for a in axes)


def _set_text(s: dict, axes) -> str:
    z1 = ", ".join(f"{a} [{_g(s['z1_0'][a][0])}, {_g(s['z1_0'][a][1])}]" for a in axes)
    z2 = ", ".join(f"{a} [{_g(s['z2_0'][a][0])}, {_g(s['z2_0'][a][1])}]" for a in axes)
    d = ", ".join(f"{a} {_g(s['d_max'][a])}" for a in axes)
    return f"z1(0): {z1}; z2(0): {z2}; W_hat(0) = 0; \\|d_c\\| <= {d}"


def _theorem_text(th: dict | None) -> str:
    if th is None:
        return ""
    refutes = th.get("shell_refutes") or {}
    shell = ""
    if refutes.get("levels"):
        vals = "; ".join(f"V = {_g(r['level'])}: dV/dt >= {_g(r['dV/dt_at_least'])}" for r in refutes["levels"])
        shell = (f" The direct shell check finds, at every level where it failed, a state on {{V = L}} with dV/dt >= 0 "
                 f"({vals}), so no argument with this V (W* = 0) closes there, whatever alpha and beta.")
    if not th["applies"]:
        return ("(34) is not instantiated: dV2/dt of this law (with W_hat = 0) is not the corrected chain's "
                "-z1^T K1 z1 - z2^T K2 z2 + z2^T (d_c - f), nor that minus eq. (20)'s nonnegative term (exact test)."
                + shell)
    lv = th["levels"]
    if th["closes_at"] is not None:
        return f"(34) redone in the corrected chain with W* = 0 closes at V = {_g(th['closes_at'])}." + shell
    if not lv:
        return "(34): no level below the barrier to try." + shell
    eps = ", ".join(f"{_g(t['eps_bar_norm'])}" for t in lv)
    each = "; ".join(f"{_g(t['V0_plus_beta_over_alpha'])} at L = {_g(t['level'])} (alpha {_g(t['alpha'])}, "
                     f"beta {_g(t['beta'])})" for t in lv)
    return ("(34) redone in the corrected chain with W* = 0 (so eps_bar = sup |f| over each level's set, here "
            f"{eps}; omega_m = 0; alpha, beta are the corrected chain's, alpha(L) = min(lambda_min(K1) min Nb_i^2 "
            "(1 - e^-2L)/L, lambda_min(K2)/lambda_max(M), 2 min sigma_i gamma_i), not the printed formulas) does not "
            f"close at any of the {len(lv)} levels tried: V_0 + beta/alpha exceeds the level at each ({each})." + shell)


def _search_text(mc: dict) -> str:
    """The second method of a certificate that did not close: a search for a crossing, and what became of it."""
    if not mc.get("n"):
        return "no runs"
    text = (f"search for a crossing: {mc['n']} run(s) over {_g(mc.get('horizon_s'))} s; fixed-step RK4 steps past "
            f"the barrier in {mc['fixed_step_crossings']}")
    if mc["rechecked"]:
        text += (f"; DOP853 re-checks (rtol 1e-10): {mc['confirmed']} of {mc['rechecked']} reach the barrier"
                 + ("" if mc["confirmed"] else ", the others stopped without a barrier event ("
                    + "; ".join(mc["recheck_status"]) + "): no crossing confirmed or refuted"))
    return text


def _level_text(s: dict) -> list[str]:
    """What the level search and the ultimate level show, for a proved certificate."""
    out = []
    if s["ultimate_level"] is not None and s["level"] is not None and s["ultimate_level"] < s["level"]:
        out.append(f"ultimate level {_g(s['ultimate_level'])}, entered within {_g(s['ultimate_time_bound'])} s by the "
                   f"certified decay bound (|z1_i| <= {_axes(s['z1_ultimate_bound'], s['axes'])} there)")
    else:
        out.append("no ultimate level below V_bar is certified (the first band tried below it did not close)")
    return out


def _why_not(s: dict) -> str:
    m = s.get("margin") or {}
    tried = s.get("levels_tried") or []
    if tried and all(t["status"] == "budget" for t in tried):
        ups = ", ".join(_g(t["worst_upper"]) for t in tried)
        return (f"at each of the {len(tried)} levels tried ({_g(tried[0]['level'])} to {_g(tried[-1]['level'])}) the "
                f"box budget ended the shell check with undecided boxes (their enclosures' upper bounds {ups}): no "
                "verdict either way")
    text = m.get("text", m.get("condition", "n/a"))
    if s.get("weights") and m.get("V_at_point") and m.get("at") is not None:
        V2 = m["V_at_point"][1] if isinstance(m["V_at_point"], list) else m["V_at_point"]
        level = next((t["level"] for t in reversed(tried) if t["status"] == "failed"), None)
        if level is not None:
            text += (f" (that point has V2 = {_g(V2)}; the state on the shell adds weights with "
                     f"sum_i |W_hat_i|^2/(2 gamma_i) = {_g(level - V2)} on the axis with the smallest sigma_i gamma_i)")
    return text


def _disturbance_text(d: dict | None) -> str:
    if not d:
        return ""
    how = {"failed": "fails (a point with dV/dt >= 0)", "budget": "is undecided within the box budget"}
    if d.get("scale_closes") is not None:
        return (f"at V_bar = {_g(d['level'])} the shell condition closes for every |d_c,i| <= "
                f"{_g(d['scale_closes'])} d_max,i and {how.get(d.get('status_above'), 'is not shown')} at "
                f"{_g(d['scale_fails_or_undecided'])} d_max")
    return (f"at V_bar = {_g(d['level'])} the shell condition was not decided at any disturbance scale tried, down to "
            f"{_g(d['scale_fails_or_undecided'])} d_max ({how.get(d.get('status_above'), 'not shown')} there)")


def certified_section(summaries: list[dict], intro: str = "") -> list[str]:
    """## Certified guarantees: one block per certificate (set, verdict, level, bounds, torque, Monte Carlo)."""
    L = ["## Certified guarantees", ""]
    skipped = [s for s in summaries if s["verdict"] == "not applicable"]
    summaries = [s for s in summaries if s["verdict"] != "not applicable"]
    if not summaries and skipped:
        L += ["No variant of this design is in the scope of `sblf certify`, which handles the log-type SBLF of Zhao, "
              "He and Ge (2014), eq. (8), with a constant symmetric bound:", ""]
        return L + [f"- **{s['title']}**: {s['reason']}" for s in skipped] + [""]
    if intro:
        L += [intro, ""]
    for s in skipped:
        L += [f"**{s['title']}**: not certified, outside what `sblf certify` covers: {s['reason']}", ""]
    if not summaries:
        return L + ["No certificate was computed for this report.", ""]
    L += ["| certificate | verdict | level V_bar | max \\|z1_i\\|/Nb_i | max \\|eta_i\\| | certified \\|tau_i\\| | "
          "Monte Carlo: inside / n, max V/V_bar, peak \\|tau\\|/bound (run length) |", "|---|---|---|---|---|---|---|"]
    for s in summaries:
        axes, mc = s["axes"], s["montecarlo"]
        mc_text = (f"{mc['inside_level']} / {mc['n']}, {_g(mc['max_V_over_level'])}, {_g(mc['max_tau_over_bound'])} "
                   f"({_g(mc.get('horizon_s'))} s)" if s["verdict"] == "proved" and mc.get("n") else _search_text(mc))
        L.append(f"| [{s['title']}]({s['file']}) | **{s['verdict']}** | {_g(s['level'])} | "
                 f"{_axes(s['z1_bound_over_Nb'], axes)} | {_axes(s['eta_bound'], axes)} | {_axes(s['tau_bound'], axes)} | "
                 f"{mc_text} |")
    L.append("")
    for s in summaries:
        L += [f"**{s['title']}** ({s['verdict']}). Set: {_set_text(s['set'], s['axes'])}.", ""]
        w = s.get("weights")
        if w:
            L += [f"V = V1 + 1/2 z2^T M z2 + sum_i |W_hat_i|^2/(2 gamma_i) (Theorem 3.2's, {w['W_star']}); network "
                  f"{', '.join(str(k) for k in w['nodes'])} nodes per axis, gamma {', '.join(_g(g) for g in w['gamma'])}, "
                  f"sigma {', '.join(_g(g) for g in w['sigma'])}, rho = 2 min sigma_i gamma_i = {_g(w['rho'])}.", ""]
        if s["verdict"] == "proved":
            extra = _level_text(s)
            if s.get("W_hat_bound"):
                extra.append(f"|W_hat_i| <= {_axes(s['W_hat_bound'], s['axes'])}")
            if s.get("eta_kept") is not None:
                extra.append("|eta_i| < Nc1_i certified" if s["eta_kept"] else "|eta_i| < Nc1_i NOT certified")
            L += ["; ".join(extra) + ".", ""]
        else:
            L += [f"Why not proved: {_why_not(s)}.", ""]
        dist = _disturbance_text(s.get("disturbance"))
        if dist:
            L += [f"Disturbance: {dist}.", ""]
        th = _theorem_text(s.get("theorem_3_2"))
        if th:
            L += [th, ""]
    return L
