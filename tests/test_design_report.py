"""The report of a declared design (design_report.py, design_plots.py): byte-identical reruns, numbers that agree
with the saved runs, every variant named, a bad declaration refused before any directory exists."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sblf_tools.design.declared import design_variants
from sblf_tools.report.design import constraint_ratio, write_design_report
from sblf_tools.util.errors import UsageError

DESIGNS = Path(__file__).resolve().parents[1] / "designs"
SCALAR = DESIGNS / "scalar.py"
DETERMINISTIC = ("metrics.json", "report.md")


@pytest.fixture(scope="module")
def two_reports(tmp_path_factory):
    """The scalar design's report written twice (2 s horizon, no verification: the verifier has its own tests)."""
    outs = [tmp_path_factory.mktemp(f"report{i}") / "out" for i in range(2)]
    metrics = [write_design_report(SCALAR, out, backend="casadi", verify=False, t_final=2.0) for out in outs]
    return outs, metrics


def test_rerun_is_byte_identical(two_reports):
    (a, b), _ = two_reports
    figures = sorted(p.relative_to(a).as_posix() for p in (a / "figures").glob("*.png"))
    assert figures == ["figures/adaptive_control.png", "figures/adaptive_tracking.png",
                       "figures/constraint_margin.png", "figures/model-based_control.png",
                       "figures/model-based_tracking.png"]
    for rel in (*DETERMINISTIC, *figures):
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


def test_metrics_agree_with_the_saved_runs(two_reports):
    (out, _), (metrics, _) = two_reports
    assert json.loads((out / "metrics.json").read_text()) == metrics
    assert list(metrics["variants"]) == list(design_variants(SCALAR))
    assert metrics["versions"]["source_hash"] and metrics["design"]["file"] == "scalar.py"
    for name, v in metrics["variants"].items():
        run = json.loads((out / v["run"]).read_text())
        assert v["run"] == f"runs/{name}/run.json"
        assert v["verdict"]["class"] == run["verdict"]["class"] == "kept"
        assert list(v["max_ratio"].values()) == run["metrics"]["max_ratio"]
        assert list(v["rms_z1_tail"].values()) == run["metrics"]["rms_z1_tail"]
        assert list(v["max_abs_tau"].values()) == run["metrics"]["max_abs_tau"]
        assert v["closest_gap"]["value"] == min(run["verdict"]["min_gap"])
        assert v["node_counts"] == run["node_counts"] and v["config"] == run["config"]
        c = v["c_code"]
        assert c["total_lines"] == sum(f["lines"] for f in c["files"].values()) > 100
        assert "sblf_codegen.c" in c["files"]
        # the stored trajectory's ratio (bounds 0.2 both sides) reaches the recorded max ratio of the stored rows
        with np.load(out / "runs" / name / "trajectory.npz") as data:
            ratio = constraint_ratio(data["z1"], np.full_like(data["z1"], 0.2), np.full_like(data["z1"], 0.2))
        assert np.max(ratio) <= run["metrics"]["max_ratio"][0] + 1e-15
    assert metrics["verification"] is None


def test_report_names_every_variant_with_relative_links(two_reports):
    (out, _), (metrics, _) = two_reports
    text = (out / "report.md").read_text()
    assert text.startswith("# x1_dot = x2, x2_dot = f(x) + u")
    for name in design_variants(SCALAR):
        assert f"### {name}" in text
        assert f"](figures/{name}_tracking.png)" in text and f"](runs/{name}/run.json)" in text
    assert "## C code size" in text and "## Verification" in text and "## Certified guarantees" in text
    assert str(out) not in text and "/tmp" not in text and "/work" not in text
    assert str(out) not in (out / "metrics.json").read_text()
    manifest = json.loads((out / ".sblf-outputs.json").read_text())["files"]
    assert {"metrics.json", "report.md", "runs/adaptive/run.json", "figures/constraint_margin.png",
            "certificates/model-based/certificate.json", "certificates/adaptive/certificate.json"} <= set(manifest)


def test_the_certified_section_matches_each_certificate(two_reports):
    """Both variants of the scalar design are certified on its CERTIFY set (designs/scalar.py); the section's
    numbers are the certificates' own, and the Monte Carlo runs stay inside every certified bound."""
    (out, _), (metrics, _) = two_reports
    text = (out / "report.md").read_text()
    assert [c["name"] for c in metrics["certificates"]] == list(design_variants(SCALAR))
    for c in metrics["certificates"]:
        rec = json.loads((out / "certificates" / c["name"] / "certificate.json").read_text())
        assert c["verdict"] == rec["verdict"] == "proved"
        assert rec["set"]["z1_0"]["x1"] == [-0.1, 0.1] and rec["set"]["d_max"]["x1"] == 0.1
        assert c["level"] == rec["level"] and c["tau_bound"] == rec["tau_bound"]
        mc = rec["montecarlo"]
        assert mc["inside_level"] == mc["n"] == mc["kept"] and mc["max_tau_over_bound"] <= 1
        assert f"{rec['level']:.4g}" in text and f"{rec['tau_bound']['x1']:.4g}" in text


@pytest.mark.parametrize("bad", ["missing.py", "not-python.txt"])
def test_bad_design_refused_before_any_directory(tmp_path, bad):
    path = tmp_path / bad
    if bad.endswith(".txt"):
        path.write_text("declare = 1\n")
    out = tmp_path / "never"
    with pytest.raises(UsageError) as info:
        write_design_report(path, out, verify=False)
    assert "\n" not in str(info.value) and bad in str(info.value)
    assert not out.exists()


def test_bad_declaration_refused_before_any_directory(tmp_path):
    path = tmp_path / "broken.py"
    path.write_text("VARIANTS = ('a',)\n\ndef declare(variant='a'):\n    return 42\n")
    out = tmp_path / "never"
    with pytest.raises(UsageError) as info:
        write_design_report(path, out, verify=False)
    assert "\n" not in str(info.value) and "Declaration" in str(info.value)
    assert not out.exists()


@pytest.mark.parametrize("name", ["two-link-manipulator", "vessel-corridor", "scalar"])
def test_committed_design_report_is_current_and_its_claims_verify(name):
    """reports/<design>/ (written by `sblf reproduce`) comes from these sources and says what issue 12 asks:
    every variant keeps its constraint, every V1dot / V2dot is proved, invariance is proved for the model-based
    variants (Lyapunov, from V2dot) and not refuted for the adaptive ones."""
    from sblf_tools.util.provenance import source_hash

    root = Path(__file__).resolve().parents[1] / "reports" / name
    metrics = json.loads((root / "metrics.json").read_text())
    assert metrics["versions"]["source_hash"] == source_hash(), (
        f"reports/{name} was generated from other sources: rerun `sblf reproduce` and commit it")
    listed = set(json.loads((root / ".sblf-outputs.json").read_text())["files"])
    for variant, v in metrics["variants"].items():
        assert v["verdict"]["class"] == "kept", (name, variant)
        run = json.loads((root / "runs" / variant / "run.json").read_text())
        assert run["metrics"]["max_abs_tau"] == pytest.approx(list(v["max_abs_tau"].values()))
        assert f"runs/{variant}/trajectory.npz" in listed and f"figures/{variant}_tracking.png" in listed
    claims = json.loads((root / "verification" / "verification.json").read_text())["claims"]
    verdicts = {(c["id"], c["variant"]): c["verdict"] for c in claims}
    for variant in metrics["variants"]:
        assert verdicts[("V1dot", variant)] == "proved" and verdicts[("V2dot", variant)] == "proved"
        expected = "proved" if variant == "model-based" else "not-refuted"
        assert verdicts[("invariance", variant)] == expected, (name, variant)


def test_figures_do_not_depend_on_what_the_process_imported_before(tmp_path):
    """`sblf reproduce` draws the design reports after the paper's figures, which leave process-wide rcParams
    behind (plots.runs sets some at import; the figure code more): the PNG bytes must not depend on them. Since
    plots.design imports the plots package (and so plots.runs), the "paper-first" process changes the settings
    that decide a PNG's bytes itself before drawing."""
    code = (
        "import sys, numpy as np\n"
        "from sblf_tools.plots import design as dp\n"
        "if sys.argv[2] == 'paper-first':\n"
        "    import matplotlib\n"
        "    matplotlib.rcParams.update({'savefig.dpi': 37, 'figure.dpi': 37, 'font.size': 5, 'lines.linewidth': 4})\n"
        "t = np.linspace(0, 1, 50)\n"
        "arr = {'t': t, 'z1': np.sin(t)[:, None], 'eta': np.sin(t)[:, None], 'eta_d': np.cos(t)[:, None]}\n"
        "dp.save_png(dp.plot_tracking(arr, np.ones((50, 1)), np.ones((50, 1)), ('x1',), 'T'), sys.argv[1])\n"
    )
    import subprocess
    import sys

    outs = []
    for mode in ("alone", "paper-first"):
        path = tmp_path / f"{mode}.png"
        subprocess.run([sys.executable, "-c", code, str(path), mode], check=True)
        outs.append(path.read_bytes())
    assert outs[0] == outs[1]
