"""The committed reproduction (reports/paper) is current and consistent; report pieces behave."""

import json
import shutil
from pathlib import Path

import pytest

from sblf_tools.paper.config import SCENARIOS
from sblf_tools.report.paper import tuned_pick
from sblf_tools.sim.simulate import source_hash

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "reports" / "paper"


def test_source_hash_tracks_the_sources(tmp_path):
    for sub in ("sblf_tools", "derivations"):
        shutil.copytree(ROOT / sub, tmp_path / sub, ignore=shutil.ignore_patterns("__pycache__"))
    h0 = source_hash(tmp_path)
    assert h0 == source_hash(ROOT)
    with open(tmp_path / "derivations" / "step1.py", "a") as fh:
        fh.write("\n# edit\n")
    assert source_hash(tmp_path) != h0


def test_tuned_pick_rule():
    rows = [
        {"params": {"a": 1}, "status": "completed", "verdict": "kept", "max_ratio": 0.95, "max_abs_tau": [1, 1, 1]},
        {"params": {"a": 2}, "status": "completed", "verdict": "kept", "max_ratio": 0.5, "max_abs_tau": [9, 1, 1]},
        {"params": {"a": 3}, "status": "completed", "verdict": "kept", "max_ratio": 0.8, "max_abs_tau": [5, 6, 1]},
        {"params": {"a": 4}, "status": "barrier", "verdict": "unresolved", "max_ratio": 1.0, "max_abs_tau": [1, 1, 1]},
        # completed with a small peak torque, but its verdict is not `kept`: never picked
        {"params": {"a": 5}, "status": "completed", "verdict": "crossed", "max_ratio": 0.7, "max_abs_tau": [1, 1, 1]},
    ]
    assert tuned_pick(rows)["params"] == {"a": 3}
    assert tuned_pick(rows[:1]) is None


@pytest.fixture(scope="module")
def committed():
    path = PAPER / "metrics.json"
    if not path.exists():
        pytest.fail("reports/paper/metrics.json is missing: run `sblf reproduce --out reports/paper` and commit it")
    return json.loads(path.read_text())


def test_committed_report_is_current(committed):
    assert committed["source_hash"] == source_hash(), (
        "reports/paper was generated from other sources: rerun `sblf reproduce --out reports/paper` and commit it"
    )
    assert (PAPER / "report.md").exists()


def test_committed_report_is_complete_and_consistent(committed):
    runs = committed["runs"]
    assert set(runs) >= {"sblf-nn_printed", "sblf-nn_minimal", "sblf-nn_corrected", "quad-nn_printed",
                         "sblf-ideal_printed", "paper-high-gain_sblf-nn", "paper-high-gain_no-nn"}
    for name in runs:
        run = json.loads((PAPER / "runs" / name / "run.json").read_text())
        assert run["metrics"] == runs[name]["metrics"]
        assert (PAPER / "runs" / name / "trajectory.npz").exists()
        v = run["verdict"]
        # no fixed-step artefact is presented as a crossing; constraint_violated follows the class
        assert not (v["fixed_step_artefact"] is True and v["class"] == "crossed"), name
        expected = {"kept": False, "crossed": True, "diverged": True, "nonfinite": True, "unresolved": None}[v["class"]]
        assert run["metrics"]["constraint_violated"] is expected, name
    assert runs["sblf-nn_printed"]["verdict"]["class"] in ("kept", "unresolved")
    assert runs["sblf-nn_printed"]["verdict"]["fixed_step_artefact"] is True
    assert runs["quad-nn_printed"]["verdict"]["class"] == "crossed"
    assert runs["quad-nn_printed"]["verdict"]["fixed_step_artefact"] is False
    tuned = runs["paper-high-gain_sblf-nn"]
    assert tuned["verdict"]["class"] == "kept" and max(tuned["metrics"]["max_ratio"]) <= 0.9
    assert committed["tuned_pick"] == SCENARIOS["paper-high-gain"]["_sweep_point"] == committed["paper_high_gain"]
    verdicts = {(c["id"], c["variant"]): c["verdict"] for c in committed["verification"]}
    assert verdicts[("eq13", "printed")] == "refuted" and verdicts[("eq13", "corrected")] == "proved"
    assert verdicts[("eq19", "corrected")] == "proved"
    assert verdicts[("thm3.2", "printed")] != "refuted"  # the fixed-step crossing is an artefact
    # the tiers: what must be proved on its whole stated domain, what must be refuted, what must not be proved
    for key in (("eq10", "printed"), ("eq12-jjt", "printed"), ("eq13", "corrected"),
                ("eq19", "corrected"), ("lemma3.1", "printed"), ("lemma3.1-axis", "printed"), ("eq26", "printed"),
                ("eq28", "printed"), ("eq13", "minimal"), ("eq19", "minimal"), ("eq31", "printed"),
                ("eq33-cs", "printed"), ("eq33-young", "printed"), ("eq34-chain", "corrected"),
                ("eq13-bound-diagonal-K1", "minimal"), ("lemma3.1-all-b", "printed")):
        assert verdicts[key] == "proved", key
    for key in (("eq11", "printed"), ("eq15", "printed")):  # definitions: checked, never counted as proved
        assert verdicts[key] == "definition", key
    for key in (("eq13-bound-spd-K1", "printed"), ("eq19-bound", "printed"), ("eq20-literal", "printed"),
                ("eq34-beta-constant", "printed"), ("eq20-pinv-lipschitz", "printed")):
        assert verdicts[key] == "refuted", key
    assert verdicts[("eq13-bound-diagonal-K1", "minimal")] != "refuted"
    assert verdicts[("eq34-impl", "corrected")] == "refuted"  # by the barrier-near witness, in exact arithmetic
    ver = json.loads((PAPER / "verification" / "verification.json").read_text())
    assert sum(ver["summary"].values()) == len(ver["claims"]) and set(ver["summary"]) == {"proved", "refuted", "not-refuted", "definition"}
    learning = json.loads((PAPER / "learning.json").read_text())
    assert {e["run"] for e in learning["runs"]} >= {"sblf-nn_printed", "paper-high-gain_sblf-nn"}
    for e in learning["runs"]:
        assert e["verdict"] in ("learns", "does-not-learn") and len(e["frozen_weight_rel_error"]) == 3
    by_run = {e["run"]: e for e in learning["runs"]}
    assert by_run["nn-box_sblf-nn"]["verdict"] == "learns"
    assert by_run["paper-high-gain_sblf-nn"]["verdict"] == "does-not-learn"
    assert min(by_run["paper-high-gain_sblf-nn"]["frozen_weight_rel_error"]) > 0.9  # explains none of f
    # every kept fixed-step run has a second, independent method behind it, and they agree
    checks = json.loads((PAPER / "cross_check.json").read_text())
    kept = {n for n, r in runs.items() if r["verdict"]["class"] == "kept" and r["verdict"]["fixed_step_artefact"] is None}
    assert set(checks) == kept and all(c["agree"] for c in checks.values())
    text = (PAPER / "report.md").read_text()
    for fig in ("sblf-nn_printed_z1", "quad-nn_printed_z1", "paper-high-gain_sblf-nn_tau", "overlay_z1",
                "approach_zoom", "dt_study", "actuator_study"):
        assert f"figures/{fig}.png" in text and (PAPER / "figures" / f"{fig}.svg").exists()
    for path in PAPER.rglob("*.json"):  # strict JSON: no NaN / Infinity tokens anywhere
        json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"{path}: non-strict JSON token {c}"))


def _tracked(root: Path) -> list[str]:
    import subprocess

    out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "reports/paper"], capture_output=True, text=True)
    if out.returncode != 0 or not out.stdout.strip():
        pytest.skip("not a git checkout: the committed report's file list is unknown")
    return out.stdout.split()


@pytest.mark.slow
def test_redraw_regenerates_the_committed_report_byte_for_byte(tmp_path, committed):
    """Figures, report.md and metrics.json drawn again from the committed runs, studies, sweep and verification are
    the committed bytes: nothing machine- or moment-dependent is in them (that goes to the untracked timings.json),
    and `sblf reproduce` on a fresh clone leaves git clean."""
    from sblf_tools.report.paper import reproduce

    files = _tracked(ROOT)
    copy = tmp_path / "paper"
    for rel in files:
        dst = copy / Path(rel).relative_to("reports/paper")
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / rel, dst)
    reproduce(str(copy), redraw_only=True, quiet=True)  # refused if a committed file were not sblf's (manifests)
    changed = [rel for rel in files if (copy / Path(rel).relative_to("reports/paper")).read_bytes()
               != (ROOT / rel).read_bytes()]
    assert not changed, f"redrawing changes committed files: {changed[:5]}"
    new = {p.relative_to(copy).as_posix() for p in copy.rglob("*") if p.is_file()}
    assert new - {Path(f).relative_to("reports/paper").as_posix() for f in files} == {"timings.json"}
    for rel in files:
        if rel.endswith((".json", ".md", ".csv", ".svg")):
            text = (ROOT / rel).read_text()
            assert "/work/" not in text and "/home/" not in text and "/tmp/" not in text, rel
            assert '"git_commit"' not in text and '"wall_s"' not in text and '"seconds"' not in text, rel


def test_committed_robustness_section_matches_its_studies(committed):
    """Each robustness study under reports/paper/robustness/ is complete, its counts add up, its Wilson interval
    is recomputable from them, and report.md / metrics.json quote exactly those numbers."""
    from sblf_tools.studies.montecarlo import wilson_interval
    from sblf_tools.studies.robustness import STUDIES

    metrics = json.loads((PAPER / "metrics.json").read_text())
    text = (PAPER / "report.md").read_text()
    assert "## Robustness: Monte Carlo over a stated uncertainty set" in text
    for spec in STUDIES:
        d = PAPER / "robustness" / spec.name
        mc = json.loads((d / "montecarlo.json").read_text())
        assert mc["n"] == spec.n and sum(mc["counts"].values()) == spec.n
        rows = (d / "runs.csv").read_text().splitlines()
        assert len(rows) == spec.n + 1
        kept = sum(1 for r in rows[1:] if r.split(",")[1] == "kept")
        assert kept == mc["kept"]["count"] == metrics["robustness"][spec.name]["kept"]["count"]
        assert mc["kept"]["wilson95"] == pytest.approx(list(wilson_interval(kept, spec.n)), abs=1e-15)
        lo, hi = mc["kept"]["wilson95"]
        assert f"| {spec.role} | {spec.n} | {kept} ({kept / spec.n:.3f}; [{lo:.3f}, {hi:.3f}]) |" in text
        near = sum(1 for r in rows[1:] if r.split(",")[1] == "kept" and r.split(",")[7] == "true")
        assert near == mc["kept_near_contact"] and f"kept, {near} of them within" in text
        for fig in ("mc_min_gap_cdf", "mc_peak_tau_cdf", "mc_worst_draws"):
            assert (d / "figures" / f"{fig}.png").exists()
        assert not (d / "runs").exists()  # the main job keeps no per-run resume files


def test_committed_certificates_carry_the_certified_section(committed):
    """Issue 20's section: the model-based vessel law proved on the box with a disturbance (second method inside
    every bound), the adaptive laws decided with Theorem 3.2's argument, each number the certificate's own."""
    from sblf_tools.report.specs import PAPER_CERTIFICATES

    certs = {c["name"]: c for c in committed["certificates"]}
    assert list(certs) == [e[0] for e in PAPER_CERTIFICATES]
    text = (PAPER / "report.md").read_text()
    assert "## Certified guarantees" in text
    for name, c in certs.items():
        rec = json.loads((PAPER / "certificates" / name / "certificate.json").read_text())
        assert c["verdict"] == rec["verdict"] and f"](certificates/{name}/certificate.md)" in text
        assert (PAPER / "certificates" / name / "certificate.md").exists()
        if rec["verdict"] == "proved":
            mc = rec["montecarlo"]
            assert mc["n"] >= 100 and mc["inside_level"] == mc["kept"] == mc["n"] and mc["max_tau_over_bound"] <= 1
            assert all(v < 1 for v in rec["z1_bound_over_Nb"].values())
        else:
            assert rec["margin"] and (rec["margin"].get("text") or rec["margin"].get("condition"))
    mb = certs["sblf-ideal_corrected_box"]
    assert mb["verdict"] == "proved" and mb["eta_kept"] is True and mb["disturbance"]["scale_closes"] >= 1
    for name in ("sblf-nn_corrected_paper-ic", "sblf-nn_corrected_box", "paper-high-gain_sblf-nn_paper-ic",
                 "paper-high-gain_sblf-nn-corrected_box"):
        th = certs[name]["theorem_3_2"]
        assert th is not None and (th["closes_at"] is not None or th["shell_refutes"]["levels"] or th["levels"])
