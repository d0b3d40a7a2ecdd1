"""``sblf reproduce``: the paper's Section IV, the verification, and a Markdown derivation report.

Computing and drawing are separate: every run is saved as ``sblf simulate`` saves it
(``runs/<name>/trajectory.npz`` + ``run.json``), figures are drawn from the saved runs, and the
report is written from the saved runs, the sweep table and ``verification/verification.json``.
``metrics.json`` holds only deterministic numbers (no wall times), so two runs give identical files.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..paper.config import SCENARIOS, resolve, scenario_overlay
from ..paper.preparation import prepare
from ..plots.runs import FIGURES, load_run, plot_actuator_study, plot_approach, plot_dt_study, plot_overlay, save_figure
from ..run import run
from ..studies.cross_checks import actuator_study, barrier_study, cross_check_kept
from ..studies.learning import diagnose_run, no_nn_baseline, summary_from_record
from ..studies.robustness import load_robustness, robustness_studies
from ..studies.sweep import run_sweep
from ..util import interrupt
from ..util.atomic import save_npz_atomic, write_json_atomic, write_text_atomic
from ..util.errors import ConfigError
from ..util.outdir import claim
from ..util.provenance import TIMINGS_FILE, source_hash, write_timings
from ..util.toml import merge_tables
from ..verify.context import Settings
from ..verify.run import run_verify
from .certificates import CertificateSpec, load_certificates, run_certificates
from .specs import (
    ADAPTIVE_RUNS,
    PAPER_CERTIFICATES,
    BASELINE_RUNS,
    NO_NN,
    OVERLAY_RUNS,
    REPORT_STORE_EVERY,
    SWEEP_GRID,
    RunSpec,
    default_runs,
    spec_config,
    tuned_pick,
)
from .tables import (
    load_saved,
)
from .text import report_markdown

__all__ = ["RunSpec", "default_runs", "reproduce", "source_hash", "SWEEP_GRID"]


def _run_all(specs: list[RunSpec], out: Path, backend: str, quiet: bool, outdir=None) -> tuple[dict, dict]:
    """Every run, and for each one that ends ``kept`` its cross-check by the reference integrator."""
    timings, checks = {}, {}
    for spec in specs:
        prep = prepare(spec_config(spec), spec.law, spec.variant)
        t0 = time.perf_counter()
        with interrupt.guard():  # Ctrl-C: this run ends "interrupted" and is saved, then reproduce stops
            result, record = run(prep, backend=backend, out_dir=str(out / "runs" / spec.name), quiet=True,
                                 timings=False)
            stopped_by = interrupt.requested()
        if outdir is not None:
            outdir.record(*(f"runs/{spec.name}/{f}" for f in record["files"]))
        if stopped_by:
            raise KeyboardInterrupt
        timings[spec.name] = time.perf_counter() - t0
        v = result.extra["verdict"]
        check = cross_check_kept(prep, v, backend) if "fixed_step" not in v else None
        if check is not None:
            checks[spec.name] = check
        if not quiet:
            agree = "" if check is None else f", reference {check['reference']['class']} (agree: {check['agree']})"
            print(f"  run {spec.name:26s} {result.status:9s} verdict {v['class']:10s} t_end = "
                  f"{result.arrays['t'][-1]:7.3f} s{agree}, {timings[spec.name]:.1f} s", file=sys.stderr)
    return timings, checks


def _learning(specs: list[RunSpec], out: Path, backend: str) -> list[dict]:
    """learning.json: what the network of every adaptive run contributes (sblf_tools.learning)."""
    by_name = {s.name: s for s in specs}
    entries = []
    for name in ADAPTIVE_RUNS:
        spec = by_name[name]
        if name in BASELINE_RUNS:
            rec = load_saved(out, BASELINE_RUNS[name])[0]
            baseline = summary_from_record(rec)
        else:
            cfg = merge_tables(merge_tables(resolve()[0], spec_config(spec)), NO_NN)
            baseline = no_nn_baseline(cfg, spec.law, spec.variant, backend)
        entries.append(diagnose_run(spec_config(spec), spec.law, spec.variant, str(out / "runs" / name), name,
                                    backend=backend, baseline=baseline))
    return entries


def _draw(specs: list[RunSpec], out: Path, study: dict | None = None, series: dict | None = None,
          actuator: dict | None = None) -> dict[str, list[str]]:
    figs: dict[str, list[str]] = {}  # stale figures of an earlier run set: removed by OutDir.finish (own files only)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    for spec in specs:
        saved = load_run(str(out / "runs" / spec.name))
        for fig_name in spec.figures:
            stem = out / "figures" / f"{spec.name}_{fig_name}"
            save_figure(FIGURES[fig_name](saved), str(stem))
            figs.setdefault(spec.name, []).append(f"figures/{spec.name}_{fig_name}.png")
    names = [n for n in OVERLAY_RUNS if n in {s.name for s in specs}]
    save_figure(plot_overlay({n: load_run(str(out / "runs" / n)) for n in names}), str(out / "figures" / "overlay_z1"))
    figs["_overlay"] = ["figures/overlay_z1.png"]
    if series:
        save_figure(plot_approach(series, APPROACH_WINDOWS), str(out / "figures" / "approach_zoom"))
        figs["_approach"] = ["figures/approach_zoom.png"]
    if study:
        save_figure(plot_dt_study(study), str(out / "figures" / "dt_study"))
        figs["_dt_study"] = ["figures/dt_study.png"]
    if actuator:
        save_figure(plot_actuator_study(actuator), str(out / "figures" / "actuator_study"))
        figs["_actuator"] = ["figures/actuator_study.png"]
    return figs


def _verification(out: Path, quiet: bool, force: bool = False) -> dict | None:
    """``sblf verify --out out/verification`` with its defaults (Settings(), 2 workers), as a function call."""
    vdir = out / "verification"
    log = None if quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    run_verify(str(vdir), settings=Settings(), log=log, workers=min(2, os.cpu_count() or 1), force=force)
    if not (vdir / "verification.json").exists():
        raise ConfigError(f"the verification did not produce {vdir / 'verification.json'}")
    return json.loads((vdir / "verification.json").read_text())


def _metrics_json(specs, out: Path, sweep_rows, verification) -> dict:
    runs = {}
    for spec in specs:
        run, _ = load_saved(out, spec.name)
        runs[spec.name] = {"law": spec.law, "variant": spec.variant, "scenario": spec.scenario,
                           "status": run["status"], "message": run["message"], "metrics": run["metrics"],
                           "verdict": {k: run["verdict"].get(k) for k in ("class", "axis", "t", "min_gap",
                                                                         "fixed_step_artefact")}}
    sweep = [{"params": r["params"], "status": r["status"], "verdict": r.get("verdict"),
              "fixed_step_artefact": r.get("fixed_step_artefact"), "constraint_kept": r.get("constraint_kept"),
              "max_ratio": r.get("max_ratio"), "first_crossing_t": r.get("first_crossing_t"),
              "max_abs_tau": r.get("max_abs_tau")} for r in sweep_rows]
    ver = None
    if verification is not None:
        ver = [{"id": c["id"], "variant": c["variant"], "verdict": c["verdict"]} for c in verification["claims"]]
    pick = tuned_pick(sweep_rows) if sweep_rows else None
    return {"source_hash": source_hash(), "runs": runs, "sweep": sweep, "verification": ver,
            "tuned_pick": None if pick is None else pick["params"],
            "paper_high_gain": SCENARIOS["paper-high-gain"].get("_sweep_point")}


@dataclass
class _Results:
    """What figures, metrics.json and report.md are made from (computed, or loaded back by --redraw)."""

    sweep_rows: list = field(default_factory=list)
    verification: dict | None = None
    study: dict = field(default_factory=dict)
    series: dict = field(default_factory=dict)
    actuator: dict = field(default_factory=dict)
    learning: list = field(default_factory=list)
    robust: dict = field(default_factory=dict)
    checks: dict = field(default_factory=dict)
    certificates: list = field(default_factory=list)


def reproduce(out: str = "reports/paper", backend: str = "casadi", quiet: bool = False,
              with_sweep: bool = True, with_verification: bool = True, redraw_only: bool = False,
              force: bool = False) -> Path:
    """Run everything, draw every figure, write ``report.md`` and ``metrics.json`` under ``out``.

    ``redraw_only=True`` simulates nothing: figures and report are redrawn from the saved runs,
    ``sweep/results.json``, ``verification/verification.json``, ``barrier_study.json``,
    ``actuator_study.json`` and ``learning.json`` (restyling without recomputing).
    ``out`` is claimed (sblf_tools.outdir): files sblf did not write there are refused unless ``force`` and
    never deleted. Everything written is deterministic except ``timings.json`` (wall times, machine).
    """
    out_path = Path(out)
    specs = default_runs()
    if redraw_only:
        _require_saved_runs(specs, out_path)
    outdir = claim(out_path, "reproduce", force=force)
    if not quiet:
        what = "redrawing figures and report from the saved runs" if redraw_only else f"backend {backend}"
        print(f"sblf reproduce: writing {out_path} ({what})", file=sys.stderr)
    t_all = time.perf_counter()
    walls: dict = {}
    try:
        if redraw_only:
            res = _load_results(out_path, outdir)
        else:
            res = _compute_results(specs, out_path, outdir, backend, quiet, force, with_sweep, with_verification,
                                   walls)
        figs = _draw_and_record(specs, out_path, outdir, res)
        _write_metrics(specs, out_path, outdir, res)
        _write_report(specs, out_path, outdir, figs, res, backend)
        walls["total_s"] = time.perf_counter() - t_all
        write_timings(out_path, "redraw" if redraw_only else "reproduce", walls)
        outdir.record(TIMINGS_FILE)
    except BaseException:
        outdir.finish(remove_stale=False)  # what was written so far stays sblf's (a rerun may replace it)
        raise
    outdir.finish()
    return out_path


def _require_saved_runs(specs: list[RunSpec], out_path: Path) -> None:
    """--redraw: refuse unless every run is saved under ``out_path/runs``."""
    missing = [s.name for s in specs if not (out_path / "runs" / s.name / "run.json").exists()]
    if missing:
        raise ConfigError(f"--redraw: no saved runs {missing} under {out_path}/runs; run `sblf reproduce` first")


def _load_results(out_path: Path, outdir) -> _Results:
    """--redraw: the saved sweep, verification, studies, approach series and robustness studies, recorded as kept."""
    res = _Results()
    outdir.record(*(f for f in outdir.previous if f.startswith("runs/")))  # kept as they are
    if (out_path / "sweep" / "results.json").exists():
        res.sweep_rows = json.loads((out_path / "sweep" / "results.json").read_text())["points"]
    if (out_path / "verification" / "verification.json").exists():
        res.verification = json.loads((out_path / "verification" / "verification.json").read_text())
    loaded = {name: json.loads((out_path / name).read_text()) for name in
              ("barrier_study.json", "actuator_study.json", "learning.json", "cross_check.json")
              if (out_path / name).exists()}
    outdir.record(*loaded)
    if (out_path / APPROACH_FILE).exists():
        res.series = _load_series(out_path / APPROACH_FILE)
        outdir.record(APPROACH_FILE)
    res.robust = load_robustness(out_path)  # robustness/<study>/ keeps its files (its own manifest)
    res.study = loaded.get("barrier_study.json", {})
    res.actuator = loaded.get("actuator_study.json", {})
    res.learning = loaded.get("learning.json", {}).get("runs", [])
    res.checks = loaded.get("cross_check.json", {})
    res.certificates = load_certificates(out_path, [_cert_spec(c) for c in PAPER_CERTIFICATES])
    return res


def _compute_results(specs: list[RunSpec], out_path: Path, outdir, backend: str, quiet: bool, force: bool,
                     with_sweep: bool, with_verification: bool, walls: dict) -> _Results:
    """Every run and study, the sweep and the verification, each saved as it ends; wall times into ``walls``."""
    res = _Results()
    walls["runs_s"], res.checks = _run_all(specs, out_path, backend, quiet, outdir)
    _write_json(outdir.file("cross_check.json"), res.checks)
    _run_studies(specs, out_path, outdir, backend, quiet, force, res, walls)
    if with_sweep:
        t0 = time.perf_counter()
        res.sweep_rows = _design_study(out_path, backend, quiet, force)
        walls["sweep_s"] = time.perf_counter() - t0
    if with_verification:
        t0 = time.perf_counter()
        res.verification = _verification(out_path, quiet, force)
        walls["verification_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    res.certificates, walls["certificates"] = _certificates(out_path, outdir, quiet)
    walls["certificates_s"] = time.perf_counter() - t0
    return res


def _cert_spec(entry) -> CertificateSpec:
    name, _, _, _, table, title = entry
    return CertificateSpec(name, title, table)


def _certificates(out_path: Path, outdir, quiet: bool) -> tuple[list[dict], dict]:
    """``sblf certify`` of PAPER_CERTIFICATES into out/certificates/<name>/ (section "Certified guarantees")."""
    jobs = []
    for entry in PAPER_CERTIFICATES:
        _, scenario, law, variant, _, _ = entry
        prep = prepare(scenario_overlay(scenario), law, variant or SCENARIOS[scenario]["_variant"])
        jobs.append((_cert_spec(entry), prep))
    log = None if quiet else (lambda s: print(f"sblf reproduce: {s}", file=sys.stderr, flush=True))
    # each certificates/<name>/ is claimed by its own certify (its manifest makes it sblf's, like verification/)
    summaries, _, walls = run_certificates(out_path, jobs, progress=log)
    return summaries, walls


def _run_studies(specs: list[RunSpec], out_path: Path, outdir, backend: str, quiet: bool, force: bool,
                 res: _Results, walls: dict) -> None:
    """The barrier (dt) study, the actuator study, the learning diagnostics and the robustness studies, in order."""
    t0 = time.perf_counter()
    res.study, res.series = barrier_study(backend, quiet=quiet)
    _write_json(outdir.file("barrier_study.json"), res.study)
    _save_series(outdir.file(APPROACH_FILE), res.series)
    walls["barrier_study_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    res.actuator = actuator_study(backend, quiet=quiet)
    _write_json(outdir.file("actuator_study.json"), res.actuator)
    walls["actuator_study_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    res.learning = _learning(specs, out_path, backend)
    _write_json(outdir.file("learning.json"), {"runs": res.learning})
    walls["learning_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    res.robust = robustness_studies(out_path, backend, quiet, force)
    walls["robustness_s"] = time.perf_counter() - t0


def _design_study(out_path: Path, backend: str, quiet: bool, force: bool) -> list[dict]:
    """The design study: `sblf sweep` over SWEEP_GRID on sblf-nn, into ``out_path/sweep``."""
    # the main job recomputes the design study (resume is for interrupted sweeps); the sweep claims
    # out/sweep itself and replaces only its own files there
    base = {"sim": {"store_every": REPORT_STORE_EVERY}}
    return run_sweep(SWEEP_GRID, base, "sblf-nn", SCENARIOS["paper-high-gain"]["_variant"],
                     str(out_path / "sweep"), backend=backend, quiet=quiet, keep_trajectories=False,
                     resume=False, force=force)


def _draw_and_record(specs: list[RunSpec], out_path: Path, outdir, res: _Results) -> dict[str, list[str]]:
    """Every figure drawn from the saved runs and studies, its PNG and SVG recorded as sblf's."""
    figs = _draw(specs, out_path, res.study, res.series, res.actuator)
    outdir.record(*(f for files in figs.values() for f in files))
    outdir.record(*(f.replace(".png", ".svg") for files in figs.values() for f in files))
    return figs


def _write_metrics(specs: list[RunSpec], out_path: Path, outdir, res: _Results) -> None:
    """metrics.json: the deterministic numbers of the runs, sweep, verification, barrier and robustness studies."""
    metrics = _metrics_json(specs, out_path, res.sweep_rows, res.verification)
    metrics["barrier_study"] = res.study
    metrics["certificates"] = res.certificates
    metrics["robustness"] = {name: {"n": r["n"], "counts": r["counts"], "kept": r["kept"],
                                    "min_gap_all": r["quantiles"]["min_gap"]["all"]} for name, r in res.robust.items()}
    _write_json(outdir.file("metrics.json"), metrics)


def _write_report(specs: list[RunSpec], out_path: Path, outdir, figs, res: _Results, backend: str) -> None:
    """report.md (sblf_tools.report.text)."""
    text = report_markdown(specs, out_path, figs, res.sweep_rows, res.verification, backend, res.study, res.actuator,
                           res.learning, res.checks, res.robust, res.certificates)
    write_text_atomic(outdir.file("report.md"), text)


APPROACH_FILE = "approach_series.npz"  # the rows of the barrier study inside the windows of figures/approach_zoom
APPROACH_WINDOWS = ((0.80, 0.95), (1.40, 1.54))  # s: the psi graze and the y breakdown


def _save_series(path: Path, series: dict) -> None:
    arrays = {}
    for name, s in series.items():
        t = np.asarray(s["t"])
        sel = np.zeros(t.shape, dtype=bool)
        for lo, hi in APPROACH_WINDOWS:
            sel |= (t >= lo) & (t <= hi)
        arrays[f"{name}|t"], arrays[f"{name}|gap"] = t[sel], np.asarray(s["gap"])[sel]
    save_npz_atomic(str(path), arrays)


def _load_series(path: Path) -> dict:
    with np.load(path) as data:
        names = list(dict.fromkeys(k.rsplit("|", 1)[0] for k in data.files))
        return {n: {"t": data[f"{n}|t"], "gap": data[f"{n}|gap"]} for n in names}


def _write_json(path: Path, payload) -> None:
    write_json_atomic(path, payload)
