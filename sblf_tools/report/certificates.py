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
    return {"name": spec.name, "title": spec.title, "verdict": rec["verdict"], "set": rec["set"],
            "axes": rec["design"]["axes"], "level": rec.get("level"), "ultimate_level": rec.get("ultimate_level"),
            "z1_bound_over_Nb": rec.get("z1_bound_over_Nb"), "eta_bound": rec.get("eta_bound"),
            "eta_kept": rec.get("eta_kept"), "tau_bound": rec.get("tau_bound"), "W_hat_bound": rec.get("W_hat_bound"),
            "margin": rec.get("margin"), "summary": rec.get("summary"),
            "disturbance_margin": (rec.get("disturbance_margin") or {}).get("text")
            or ((rec.get("margin") or {}).get("would_close") or {}).get("text"),
            "montecarlo": {**{k: mc.get(k) for k in ("n", "kept", "inside_level", "max_V_over_level",
                                                     "max_tau_over_bound", "peak_abs_tau", "horizon_s", "integrator")},
                           "fixed_step_crossings": len(mc.get("crossed_runs") or []),
                           "rechecked": len(mc.get("rechecks") or []),
                           "confirmed": sum(bool(r.get("confirmed")) for r in mc.get("rechecks") or []),
                           "recheck_status": sorted({r.get("status", "") for r in mc.get("rechecks") or []})},
            "theorem_3_2": None if th is None else {
                "applies": th.get("applies"), "closes_at": th.get("closes_at"),
                "shell_refutes": th.get("shell_refutes"),
                "levels": [{k: t.get(k) for k in ("level", "alpha", "beta", "V0_plus_beta_over_alpha", "closes")}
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
        shell = (f" On the shells tried a state has dV/dt >= 0 ({vals}): {refutes['text']}.")
    if not th["applies"]:
        return ("Theorem 3.2's constants (34) are not instantiated (dV2/dt of this law is not exactly the corrected "
                "chain's -z1^T K1 z1 - z2^T K2 z2 + z2^T (d_c - f)); the direct shell condition decides." + shell)
    if th["closes_at"] is not None:
        return f"Theorem 3.2's own argument (34) closes at V = {_g(th['closes_at'])}."
    worst = min(th["levels"], key=lambda t: t["V0_plus_beta_over_alpha"] / t["level"]) if th["levels"] else None
    if worst is None:
        return "Theorem 3.2's own argument: no level below the barrier to try."
    return (f"Theorem 3.2's own argument (34) does not close at any of the {len(th['levels'])} levels tried: its "
            f"bound V_0 + beta/alpha is at best {_g(worst['V0_plus_beta_over_alpha'])} against the level "
            f"{_g(worst['level'])} (alpha {_g(worst['alpha'])}, beta {_g(worst['beta'])})." + shell)


def _search_text(mc: dict) -> str:
    """The second method of a certificate that did not close: a search for a crossing, and what became of it."""
    if not mc.get("n"):
        return "no runs"
    text = (f"search for a crossing: {mc['n']} run(s) over {_g(mc.get('horizon_s'))} s, "
            f"{mc['fixed_step_crossings']} reach the barrier in fixed-step RK4")
    if mc["rechecked"]:
        text += (f"; DOP853 re-checks: {mc['confirmed']} of {mc['rechecked']} confirm "
                 f"({'; '.join(mc['recheck_status'])})")
    return text


def certified_section(summaries: list[dict], intro: str = "") -> list[str]:
    """## Certified guarantees: one block per certificate (set, verdict, level, bounds, torque, Monte Carlo)."""
    L = ["## Certified guarantees", ""]
    if intro:
        L += [intro, ""]
    if not summaries:
        return L + ["No certificate was computed for this report.", ""]
    skipped = [s for s in summaries if s["verdict"] == "not applicable"]
    summaries = [s for s in summaries if s["verdict"] != "not applicable"]
    for s in skipped:
        L += [f"**{s['title']}**: not certified, outside what `sblf certify` covers: {s['reason']}", ""]
    if not summaries:
        return L
    L += ["| certificate | verdict | level V_bar | max \\|z1_i\\|/Nb_i | max \\|eta_i\\| | certified \\|tau_i\\| | "
          "Monte Carlo: inside / n, max V/V_bar, peak \\|tau\\|/bound |", "|---|---|---|---|---|---|---|"]
    for s in summaries:
        axes, mc = s["axes"], s["montecarlo"]
        mc_text = (f"{mc['inside_level']} / {mc['n']}, {_g(mc['max_V_over_level'])}, {_g(mc['max_tau_over_bound'])}"
                   if s["verdict"] == "proved" and mc.get("n") else _search_text(mc))
        L.append(f"| [{s['title']}]({s['file']}) | **{s['verdict']}** | {_g(s['level'])} | "
                 f"{_axes(s['z1_bound_over_Nb'], axes)} | {_axes(s['eta_bound'], axes)} | {_axes(s['tau_bound'], axes)} | "
                 f"{mc_text} |")
    L.append("")
    for s in summaries:
        L += [f"**{s['title']}** ({s['verdict']}). Set: {_set_text(s['set'], s['axes'])}.", ""]
        if s["verdict"] == "proved":
            extra = [f"ultimate level {_g(s['ultimate_level'])}"]
            if s.get("W_hat_bound"):
                extra.append(f"|W_hat_i| <= {_axes(s['W_hat_bound'], s['axes'])}")
            if s.get("eta_kept") is not None:
                extra.append("|eta_i| < Nc1_i certified" if s["eta_kept"] else "|eta_i| < Nc1_i NOT certified")
            L += ["; ".join(extra) + ".", ""]
        else:
            m = s.get("margin") or {}
            L += [f"Why not proved: {m.get('text', m.get('condition', 'n/a'))}.", ""]
        if s.get("disturbance_margin"):
            L += [f"Disturbance: {s['disturbance_margin']}.", ""]
        th = _theorem_text(s.get("theorem_3_2"))
        if th:
            L += [th, ""]
    return L
