"""The report of a declared design (``--design FILE.py``): every variant simulated and judged, its generated claims
verified, the size of its C code, as metrics.json + report.md + figures/.

Layout of ``out_dir`` (all deterministic: the same declaration, sources and settings give the same bytes;
wall times go to the untracked timings.json only):

- ``runs/<variant>/run.json``, ``trajectory.npz``: run.run() of each variant (fixed step; a run that does not
  end ``kept`` is re-checked by the reference integrator, as for ``sblf simulate``);
- ``figures/<variant>_tracking.png``, ``<variant>_control.png``, ``constraint_margin.png`` (design_plots.py),
  drawn from the saved trajectories;
- ``verification/``: ``sblf verify --design FILE`` over all variants (the generated claims);
- ``metrics.json``, ``report.md`` (relative links only).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from ..codegen import generate_sources
from ..design.declaration import gain_matrix, load_declaration
from ..design.declared import design_certify_table, design_variants, prepare_declared
from ..design.prepared import Prepared
from ..plots import design as design_plots
from ..run import BACKENDS, run
from ..util.atomic import write_json_atomic, write_text_atomic
from ..util.errors import UsageError
from ..util.outdir import claim
from ..util.provenance import TIMINGS_FILE, versions, write_timings
from ..verify.context import Settings
from ..verify.run import run_verify
from .certificates import CertificateSpec, certified_section, run_certificates

__all__ = ["write_design_report", "prepare_variants", "bounds_along", "constraint_ratio", "c_code_size",
           "variant_summary", "verification_summary", "design_markdown"]


def prepare_variants(design_file, t_final: float | None = None, dt: float | None = None) -> dict[str, Prepared]:
    """Every variant of the declaration, loaded, checked and derived (a one-line DeclarationError otherwise);
    keyed by the name its files take ("default" for a file without VARIANTS)."""
    load_declaration(design_file)  # its one-line refusal of a path that is no FILE.py, before VARIANTS is read
    return {(v or "default"): prepare_declared(design_file, variant=v or None, t_final=t_final, dt=dt)
            for v in design_variants(design_file)}


def bounds_along(loop, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k_lower, k_upper) at the times ``t``, N x n each (the corridor z1_i in (-k_lower_i, k_upper_i))."""
    t = np.asarray(t, float).ravel()
    lo, up = loop.design.bounds_function.map(t.size)(t.reshape(1, -1))
    return np.asarray(lo, float).T, np.asarray(up, float).T


def constraint_ratio(z1: np.ndarray, k_lower: np.ndarray, k_upper: np.ndarray) -> np.ndarray:
    """ratio_i = z1_i / k_upper_i (z1_i >= 0) or -z1_i / k_lower_i: constraint.Constraint.ratio on samples
    (1 at the constraint); for a symmetric constraint |z1_i| / Nb_i."""
    z1 = np.asarray(z1, float).reshape(np.shape(k_upper))
    return np.where(z1 >= 0, z1 / k_upper, -z1 / k_lower)


def c_code_size(loop, method: str) -> dict:
    """Lines and bytes of the generated C of the closed loop (codegen.generate_sources: the texts only, nothing
    written or compiled) and the CasADi instruction count of each generated Function."""
    sources = generate_sources(loop, method)
    files = {name: {"lines": text.count("\n"), "bytes": len(text.encode())} for name, text in sorted(sources.files.items())}
    instructions = {name: f["n_instructions"] for name, f in sorted(sources.functions.items()) if "n_instructions" in f}
    return {"files": files, "total_lines": sum(f["lines"] for f in files.values()),
            "total_bytes": sum(f["bytes"] for f in files.values()), "n_instructions": instructions}


def _per_axis(values, names) -> dict | None:
    return None if values is None else {name: v for name, v in zip(names, values)}


def variant_summary(run_json: dict, axis_names, c_code: dict | None, rel_dir: str) -> dict:
    """The report's numbers of one variant, all read from its saved run.json (so they agree with it)."""
    m, v = run_json["metrics"], run_json["verdict"]
    gaps = v.get("min_gap")
    closest = None
    if gaps is not None and all(g is not None for g in gaps):
        i = int(np.argmin(gaps))  # the first axis on a tie: deterministic
        closest = {"value": gaps[i], "axis": axis_names[i], "t": (v.get("min_gap_t") or [None] * len(gaps))[i]}
    return {
        "run": f"{rel_dir}/run.json",
        "status": run_json["status"],
        "message": run_json["message"],
        "verdict": {"class": v["class"], "axis": v.get("axis"), "t": v.get("t"),
                    "min_gap": _per_axis(gaps, axis_names), "min_gap_t": _per_axis(v.get("min_gap_t"), axis_names),
                    "fixed_step_artefact": v.get("fixed_step_artefact"), "integrator": v.get("integrator"),
                    "reason": v.get("reason")},
        "max_ratio": _per_axis(m.get("max_ratio"), axis_names),
        "closest_gap": closest,
        "rms_z1_tail": _per_axis(m.get("rms_z1_tail"), axis_names),
        "max_abs_tau": _per_axis(m.get("max_abs_tau"), axis_names),
        "node_counts": run_json["node_counts"],
        "n_states": run_json["n_states"],
        "c_code": c_code,
    }


def verification_summary(payload: dict) -> dict:
    """Counts per verdict, per claim id (over the variants), and one row per claim of verification.json."""
    rows = [{"id": c["id"], "variant": c["variant"], "verdict": c["verdict"], "decided_by": c.get("decided_by"),
             "worst_violation": c.get("worst_violation")} for c in payload["claims"]]
    by_claim: dict[str, dict[str, int]] = {}
    for r in rows:
        counts = by_claim.setdefault(r["id"], {})
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    return {"dir": "verification", "counts": dict(payload["summary"]), "by_claim": by_claim, "claims": rows}


def _design_record(preps: dict[str, Prepared]) -> dict:
    """The declaration's record common to all variants (prep.config["design"] without the per-variant keys)."""
    first = next(iter(preps.values()))
    rec = {k: v for k, v in first.config["design"].items() if k not in ("options", "variant", "law")}
    rec["description"] = first.loop.design.declaration.description
    return rec


def _draw(name: str, prep: Prepared, run_dir: Path, fig_dir: Path, run_json: dict) -> tuple[list[str], dict]:
    """The two figures of a variant from its saved trajectory; returns their names and its margin series."""
    with np.load(run_dir / "trajectory.npz") as data:
        arrays = {k: data[k] for k in data.files}
    loop = prep.loop
    lo, up = bounds_along(loop, arrays["t"])
    completed = run_json["status"] == "completed"
    verdict = run_json["verdict"]["class"]
    title = f"{prep.config['design']['name']} ({name}): verdict {verdict}"
    files = [f"{name}_tracking.png", f"{name}_control.png"]
    design_plots.save_png(design_plots.plot_tracking(arrays, lo, up, loop.axis_names, title, completed),
                          fig_dir / files[0])
    design_plots.save_png(design_plots.plot_control(arrays, loop.axis_names, title, completed), fig_dir / files[1])
    gap = 1.0 - constraint_ratio(arrays["z1"], lo, up)
    return files, {"t": arrays["t"], "gap": gap.min(axis=1), "label": f"{name} ({verdict})"}


def _verify(out_path: Path, design_file, settings, quiet: bool) -> tuple[dict, list[str]]:
    vdir = out_path / "verification"
    log = None if quiet else (lambda s: print(s, flush=True))
    # force=True is safe here: claim() of the report directory already refused foreign files anywhere below it
    payload, _ = run_verify(str(vdir), design_file=str(design_file), design_options={"law": None, "variant": None},
                            settings=settings or Settings(), log=log, workers=min(2, os.cpu_count() or 1), force=True)
    written = sorted(p.relative_to(out_path).as_posix() for p in vdir.rglob("*") if p.is_file())
    return json.loads((vdir / "verification.json").read_text()), written


def write_design_report(design_file, out_dir, backend: str = "c", quiet: bool = True, force: bool = False,
                        verify: bool = True, settings=None, t_final: float | None = None,
                        dt: float | None = None, certify: bool = True) -> dict:
    """Simulate, draw, verify and report every variant of the declaration ``design_file`` into ``out_dir``.

    ``t_final`` / ``dt`` override the declaration's Simulation (as ``--t-final`` / ``--dt``); ``settings``: the
    verifier's (verify.context.Settings, default its defaults); ``verify=False`` skips the verification.
    The declaration is loaded and checked, and ``out_dir`` claimed (sblf_tools.util.outdir), before any work: a bad
    file or directory is a one-line UsageError (DeclarationError) and no directory is created for it.
    Returns the content of metrics.json.
    """
    if backend not in BACKENDS:
        raise UsageError(f"backend = {backend!r} is not valid; valid: {', '.join(BACKENDS)}")
    design_file = Path(design_file)
    t_all = time.perf_counter()
    preps = prepare_variants(design_file, t_final, dt)
    out = claim(out_dir, "report", force=force)
    walls: dict = {"runs": {}, "c_code_s": {}}
    try:
        variants, series, figures = {}, {}, {}
        fig_dir = out.path / "figures"
        fig_dir.mkdir(parents=True, exist_ok=True)
        for name, prep in preps.items():
            rel = f"runs/{name}"
            result, record = run(prep, backend=backend, out_dir=str(out.path / rel), quiet=quiet)
            out.record(*(f"{rel}/{f}" for f in record["files"]))
            walls["runs"][name] = {"wall_s": result.wall_s}
            run_json = json.loads((out.path / rel / "run.json").read_text())
            t0 = time.perf_counter()
            size = c_code_size(prep.loop, prep.scenario.method)
            walls["c_code_s"][name] = time.perf_counter() - t0
            variants[name] = variant_summary(run_json, prep.loop.axis_names, size, rel)
            variants[name]["config"] = prep.config
            figures[name], series[name] = _draw(name, prep, out.path / rel, fig_dir, run_json)
            out.record(*(f"figures/{f}" for f in figures[name]))
            if result.status == "interrupted":
                raise KeyboardInterrupt
        design = _design_record(preps)
        design_plots.save_png(design_plots.plot_margin(series, f"{design['name']}: closest constraint margin"),
                              out.file("figures/constraint_margin.png"))
        t0 = time.perf_counter()
        certificates = None
        if certify:
            certificates, written = _certify(out.path, design_file, preps)
            out.record(*written)
        walls["certificates_s"] = time.perf_counter() - t0
        verification = None
        if verify:
            t0 = time.perf_counter()
            payload, written = _verify(out.path, design_file, settings, quiet)
            out.record(*written)
            verification = verification_summary(payload)
            walls["verification_s"] = time.perf_counter() - t0
        metrics = {"design": design, "versions": versions(), "backend": backend,
                   "seed": next(iter(preps.values())).scenario.seed, "variants": variants,
                   "verification": verification, "certificates": certificates}
        write_json_atomic(out.file("metrics.json"), metrics)
        write_text_atomic(out.file("report.md"), design_markdown(metrics, preps, figures))
        walls["total_s"] = time.perf_counter() - t_all
        write_timings(out.path, "design_report", walls)
        out.record(TIMINGS_FILE)
    except BaseException:
        out.finish(remove_stale=False)  # what was written so far stays sblf's (a rerun may replace it)
        raise
    out.finish()
    return json.loads((out.path / "metrics.json").read_text())


CERTIFIED_INTRO = ("`sblf certify` on each variant, on the set the declaration's `CERTIFY` table states (else its "
                   "declared initial state with d_c = 0): a sublevel set {V <= V_bar} certified invariant by interval "
                   "branch and bound, for every disturbance in the bound and every t of the reference's period, then "
                   "checked by Monte Carlo runs from the set (run length in the table). An adaptive variant's V is "
                   "Theorem 3.2's with W* = 0, V2 + sum_i |W_hat_i|^2/(2 gamma_i); its '(34) redone' line is the "
                   "design's analogue of the paper's (34) in the corrected chain. Each certificate: "
                   "`certificates/<variant>/`.")


def _certify(out_path: Path, design_file: Path, preps: dict[str, Prepared]) -> tuple[list[dict], list[str]]:
    """``sblf certify`` of every variant on the declaration's CERTIFY set, into certificates/<variant>/."""
    table = design_certify_table(design_file)
    set_text = "the declared set" if table else "the declared initial state, d_c = 0"
    jobs = [(CertificateSpec(name, f"{name} ({set_text})", table), prep) for name, prep in preps.items()]
    summaries, written, _ = run_certificates(out_path, jobs)
    return summaries, written


# ---- report.md -------------------------------------------------------------------------------------------------

def _g(x, fmt: str = ".4g") -> str:
    return "n/a" if x is None else format(x, fmt)


def _list(values) -> str:
    return ", ".join(_g(x) for x in np.atleast_1d(values))


def _gain(value, n: int, name: str) -> str:
    K = gain_matrix(value, n, name)
    if np.count_nonzero(K - np.diag(np.diag(K))) == 0:
        return "diag(" + ", ".join(_g(k) for k in np.diag(K)) + ")"
    return "[" + "; ".join(", ".join(_g(k) for k in row) for row in K) + "]"


def _law_text(decl) -> str:
    law = decl.law
    net = law.network
    text = f"{law.kind}; K1 = {_gain(law.K1, decl.n_axes, 'K1')}, K2 = {_gain(law.K2, decl.n_axes, 'K2')}"
    if net is not None:
        nodes = net.nodes if isinstance(net.nodes, (tuple, list)) else (net.nodes,) * decl.n_axes
        text += (f"; RBF network: {', '.join(str(k) for k in nodes)} nodes, width {_g(net.width)}, centres "
                 f"{net.centres}, Gamma = {', '.join(_g(g) for g in np.atleast_1d(net.gamma))}, sigma = "
                 f"{', '.join(_g(s) for s in np.atleast_1d(net.sigma))}" + ("" if net.adapt else ", frozen"))
    return text


def _bounds_text(prep: Prepared) -> str:
    names, sc = prep.loop.axis_names, prep.scenario
    parts = []
    for t in sorted({0.0, float(sc.t_final)}):
        lo, up = (np.asarray(b, float).ravel() for b in prep.loop.design.bounds_function(t))
        parts.append(f"t = {t:g} s: " + ", ".join(f"{n} in ({-a:.4g}, {b:.4g})" for n, a, b in zip(names, lo, up)))
    return "; ".join(parts)


def _design_section(metrics: dict, preps: dict[str, Prepared]) -> list[str]:
    first = next(iter(preps.values()))
    d = first.loop.design
    decl = d.declaration
    sc = first.scenario
    rec = metrics["design"]
    lines = ["## The design", "", "| | |", "|---|---|",
             f"| plant | {decl.plant.name}, {decl.n_axes} output{'s' if decl.n_axes != 1 else ''} "
             f"({', '.join(d.axis_names)}) |",
             f"| reference | {decl.reference.name} |",
             f"| constraint | {d.constraint_kind}: z1 in (-k_lower(t), k_upper(t)); {_bounds_text(first)} |",
             f"| barrier | {rec['barrier']} (derived as the {d.barrier_kind}-type barrier) |"]
    for name, prep in preps.items():
        lines.append(f"| law, {name} | {_law_text(prep.loop.design.declaration)} |")
    lines += [f"| simulation | {sc.method}, dt = {sc.dt:g} s, t_final = {sc.t_final:g} s, stored every "
              f"{sc.store_every} steps, eta0 = ({_list(sc.eta0)}), v0 = ({_list(sc.v0)}) |",
              f"| source | {rec.get('source') or 'not stated in the declaration'} |",
              f"| file | `{rec['file']}` (SHA-256 {rec['sha256'][:16]}...) |", ""]
    return lines


def _variant_section(name: str, v: dict, figures: list[str]) -> list[str]:
    verdict = v["verdict"]
    closest = v["closest_gap"]
    lines = [f"### {name}", "", f"Verdict **{verdict['class']}** ({verdict['integrator']}): {verdict['reason']}."]
    if verdict.get("fixed_step_artefact") is not None:
        how = "an artefact of the fixed step" if verdict["fixed_step_artefact"] else "confirmed"
        lines[-1] += f" Re-checked by the reference integrator: the fixed-step stop is {how}."
    if closest is not None:
        lines[-1] += (f" Closest approach: gap {_g(closest['value'])} on {closest['axis']} at t = "
                      f"{_g(closest['t'], '.6g')} s.")
    lines += ["", "| axis | max ratio | min gap | at t [s] | rms z1 (tail) | max abs tau |", "|---|---|---|---|---|---|"]
    gaps, gap_t = verdict["min_gap"] or {}, verdict["min_gap_t"] or {}
    for axis in (v["max_ratio"] or {}):
        lines.append(f"| {axis} | {_g(v['max_ratio'][axis])} | {_g(gaps.get(axis))} | {_g(gap_t.get(axis), '.6g')} | "
                     f"{_g((v['rms_z1_tail'] or {}).get(axis))} | {_g((v['max_abs_tau'] or {}).get(axis))} |")
    lines += ["", *(f"![{f[:-4]}](figures/{f})" for f in figures), "",
              f"Run: [`{v['run']}`]({v['run']}), trajectory `{v['run'].rsplit('/', 1)[0]}/trajectory.npz`.", ""]
    return lines


def _verification_section(ver: dict | None) -> list[str]:
    lines = ["## Verification of the generated claims", ""]
    if ver is None:
        return lines + ["Not run for this report (verify=False).", ""]
    counts = ", ".join(f"{n} {k}" for k, n in ver["counts"].items())
    lines += [f"Counts: {counts}. Details, domains and counterexamples: "
              f"[`verification/verification.md`](verification/verification.md).", "",
              "| claim | variant | verdict | decided by | worst violation |", "|---|---|---|---|---|"]
    lines += [f"| {r['id']} | {r['variant']} | {r['verdict']} | {r['decided_by']} | {_g(r['worst_violation'])} |"
              for r in ver["claims"]]
    return lines + [""]


def _c_code_section(variants: dict) -> list[str]:
    lines = ["## C code size", "",
             "Generated C of each closed loop (`sblf codegen`: CasADi's code of every library Function plus the "
             "hand-written rollout, and the standalone `sblf_sim.c`; not written here, a build artefact) and the "
             "SX node counts of the key expressions.", "",
             "| variant | file | lines | bytes |", "|---|---|---|---|"]
    for name, v in variants.items():
        c = v["c_code"]
        for fname, f in c["files"].items():
            lines.append(f"| {name} | `{fname}` | {f['lines']} | {f['bytes']} |")
        lines.append(f"| {name} | total | {c['total_lines']} | {c['total_bytes']} |")
    keys = sorted({k for v in variants.values() for k in v["node_counts"]})
    lines += ["", "| variant | states | " + " | ".join(f"nodes {k}" for k in keys) + " |",
              "|---|---|" + "---|" * len(keys)]
    for name, v in variants.items():
        lines.append(f"| {name} | {v['n_states']} | " + " | ".join(str(v["node_counts"].get(k, "")) for k in keys) + " |")
    return lines + [""]


def design_markdown(metrics: dict, preps: dict[str, Prepared], figures: dict[str, list[str]]) -> str:
    """report.md: the design, each variant's run, the constraint margin, the verification, the C code size."""
    ver = metrics["versions"]
    rec = metrics["design"]
    lines = [f"# {rec.get('description') or rec['name']}", "",
             f"Report of the declared design `{rec['file']}` (`{rec['name']}`), variants "
             f"{', '.join(f'`{n}`' for n in metrics['variants'])}; sblf_tools {ver['sblf_tools']} (source hash "
             f"{ver['source_hash'][:12]}), CasADi {ver['casadi']}, numpy {ver['numpy']}, scipy {ver['scipy']}, "
             f"{metrics['backend']} backend, seed {metrics['seed']}. Numbers: [`metrics.json`](metrics.json); "
             f"wall times: `timings.json`.", ""]
    lines += _design_section(metrics, preps)
    lines += ["## Runs", "",
              "Fixed-step simulation of each variant; a run that does not end `kept` is re-checked by the "
              "error-controlled reference integrator. ratio_i = z1_i / k_upper_i (z1_i >= 0) or -z1_i / k_lower_i, "
              "gap = 1 - ratio (0 at the constraint); rms z1 (tail) over the last part of the run (metrics.py).", ""]
    for name, v in metrics["variants"].items():
        lines += _variant_section(name, v, figures[name])
    lines += ["## Constraint margin", "", "min over the axes of 1 - ratio_i(t), all variants (log axis).", "",
              "![constraint margin](figures/constraint_margin.png)", ""]
    lines += _verification_section(metrics["verification"])
    if metrics.get("certificates") is not None:
        lines += certified_section(metrics["certificates"], CERTIFIED_INTRO)
    lines += _c_code_section(metrics["variants"])
    return "\n".join(lines).rstrip("\n") + "\n"

