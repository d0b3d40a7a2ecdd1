"""The verifier proves itself on claims whose truth is known, then gives the paper's key verdicts.

Known claims: a true inequality (log(1+u) <= u), a false one with a known counterexample (u^2 <= u), an identity
wrong only in a small corner (sampling must miss it, the optimizer must find it), and a claim false only on a set
of measure zero (z^T (z^T)^dagger = 1, false at z = 0 only): without a pin the tool reports ``not-refuted`` (no
sampler hits a measure-zero set), with the pin ``z = 0`` it reports ``refuted``, decided by ``sampling:pinned``, with
``violation_set`` saying "isolated" (no violation within relative 1e-7 of the point).
"""

from __future__ import annotations

import json
import textwrap

import casadi as ca
import numpy as np
import pytest

from sblf_tools import verify as V
from sblf_tools.cli import main
from sblf_tools.design.derive import pinv_exact
from sblf_tools.util.errors import ConfigError


@pytest.fixture(scope="module")
def ctx():
    return V.Context()


def _by(results, cid, variant="printed"):
    return next(r for r in results if r.claim.id == cid and r.claim.variant == variant)


@pytest.fixture(scope="module")
def paper(ctx):
    """The fast part of the default claims (no NN closed loop), verified once."""
    files = {f.stem: f for f in V.default_claim_files()}
    claims = []
    for stem in ("step1", "step2", "bounds"):
        claims += V.load_claims_file(files[stem], ctx)
    wanted = {"eq10", "eq13", "eq17", "eq19", "eq19-law18", "eq27", "eq29", "eq32", "lemma3.1", "lemma3.1-axis"}
    return [V.verify_claim(c, ctx) for c in claims if c.id in wanted]


# ---------------------------------------------------------------------------------------------------
# claims whose truth is known
# ---------------------------------------------------------------------------------------------------


def test_true_inequality_not_refuted_with_smallest_margin_at_zero(ctx):
    u = ca.SX.sym("u")
    dom = V.Domain([V.Var.of(u, -1.0, 10.0, name="u", gap=1e-9)])
    res = V.verify_claim(V.Claim("log1p", r"\log(1+u) \le u", ca.log1p(u), u, dom, kind="inequality"), ctx)
    assert res.verdict in ("proved", "not-refuted")
    assert res.counterexample is None
    assert res.samples == 2 ** ctx.settings.samples_log2
    assert res.optimizer_starts == ctx.settings.starts
    # equality at u = 0: the smallest margin is ~0 and found next to u = 0
    assert abs(res.margin["value"]) < 1e-12
    assert abs(res.margin["where"]["u"][0]) < 1e-3
    assert res.worst_violation <= 1e-12


def test_false_inequality_reports_a_valid_counterexample_and_the_worst_point(ctx):
    u = ca.SX.sym("u")
    dom = V.Domain([V.Var.of(u, 0.0, 2.0, name="u")])
    res = V.verify_claim(V.Claim("square", r"u^2 \le u", u**2, u, dom, kind="inequality"), ctx)
    assert res.verdict == "refuted"
    cex = res.counterexample
    x = cex["point"]["u"][0]
    assert 1.0 < x <= 2.0
    assert cex["lhs"] == pytest.approx(x**2) and cex["rhs"] == pytest.approx(x)
    assert cex["violation"] == pytest.approx(x**2 - x)
    # the largest violation, u^2 - u at u = 2, is reached (the optimizer drives the worst sample to the bound)
    assert res.worst_violation == pytest.approx(2.0, abs=1e-6)
    assert "open" in res.violation_set


def test_identity_wrong_in_a_small_corner_is_missed_by_sampling_and_found_by_the_optimizer(ctx):
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    r2 = (1 - x) ** 2 + (1 - y) ** 2
    bump = 1e-3 / (1 + r2 / (1.4e-6) ** 2)  # exceeds the tolerance only within ~1e-3 of the corner (1, 1)
    dom = V.Domain([V.Var.of(x, 0.0, 1.0, name="x"), V.Var.of(y, 0.0, 1.0, name="y")])
    res = V.verify_claim(V.Claim("corner", "x + y = x + y", x + y, x + y + bump, dom), ctx)
    sampling = [m for m in res.methods if m["method"].startswith("sampling")]
    assert sampling and not any(m.get("found_violation") for m in sampling)
    assert next(m for m in res.methods if m["method"] == "optimizer")["found_violation"]
    assert res.verdict == "refuted" and res.decided_by == "optimizer"
    px, py = res.counterexample["point"]["x"][0], res.counterexample["point"]["y"][0]
    assert np.hypot(1 - px, 1 - py) < 1e-3


def test_claim_false_only_on_a_measure_zero_set(ctx):
    z = ca.SX.sym("z", 3)
    lhs = ca.dot(z, pinv_exact(z))  # 1 for z != 0, 0 at z = 0
    dom = V.Domain([V.Var.of(z, -1.0, 1.0, name="z")])
    unpinned = V.verify_claim(V.Claim("mz", r"z^T (z^T)^\dagger = 1", lhs, 1.0, dom), ctx)
    # documented verdict: sampling and optimisation cannot see a measure-zero set
    assert unpinned.verdict == "not-refuted"
    pinned = V.verify_claim(V.Claim("mz", r"z^T (z^T)^\dagger = 1", lhs, 1.0,
                                    dom.with_(extra_pins=[V.Pin("z=0", {"z": 0.0})])), ctx)
    assert pinned.verdict == "refuted"
    assert pinned.decided_by == "sampling:pinned"
    assert pinned.counterexample["point"]["z"] == [0.0, 0.0, 0.0]
    assert "isolated" in pinned.violation_set and "pinned points only" in pinned.violation_set


def test_trajectory_fd_check_detects_a_wrong_derivative(ctx):
    d = ctx.design("sblf-ideal", "corrected")
    dom = V.tracking_domain(d)
    V1_dot = V.time_derivative(d.V1, d)
    along = V.Along(d, ctx.design_scenario(d), V=d.V1)
    ok = V.verify_claim(V.Claim("vdot", "V1_dot = V1_dot", V1_dot, V1_dot, dom, along=along, starts=0,
                                samples_log2=6), ctx)
    fd = next(m for m in ok.methods if m["method"] == "trajectory")["fd_check"]
    assert fd["consistent"] and fd["points"] > 1000
    bad = V.verify_claim(V.Claim("vdot2", "2 V1_dot = 2 V1_dot", 2 * V1_dot, 2 * V1_dot, dom, along=along,
                                 starts=0, samples_log2=6), ctx)
    fd_bad = next(m for m in bad.methods if m["method"] == "trajectory")["fd_check"]
    assert not fd_bad["consistent"]
    assert any("finite difference" in n for n in bad.weaknesses)  # listed as a weakness of the evidence


# ---------------------------------------------------------------------------------------------------
# refusals
# ---------------------------------------------------------------------------------------------------


def test_sides_of_different_shapes_are_refused_naming_the_claim():
    u = ca.SX.sym("u", 3)
    with pytest.raises(V.ClaimError, match=r"claim 'eq99'.*different shapes.*3x1.*1x1"):
        V.Claim("eq99", "", u, ca.SX(1.0), V.Domain([V.Var.of(u, -1, 1, name="u")]))


def test_empty_domains_are_refused_naming_the_claim(ctx):
    u = ca.SX.sym("u")
    with pytest.raises(V.ClaimError, match=r"claim 'eq98'.*empty domain.*'u'"):
        V.Claim("eq98", "", u, u, V.Domain([V.Var.of(u, 1.0, -1.0, name="u")]))
    with pytest.raises(V.ClaimError, match=r"claim 'eq97'.*empty domain: no variables"):
        V.Claim("eq97", "", ca.SX(1.0), ca.SX(1.0), V.Domain([]))
    c = V.Claim("eq96", "", u, u, V.Domain([V.Var.of(u, -1.0, 1.0, name="u")], assume=[u - 2.0]))
    with pytest.raises(V.ClaimError, match=r"eq96.*empty domain.*assumptions"):
        V.preflight(c, ctx.settings)
    assert issubclass(V.ClaimError, ConfigError)


def test_free_symbols_outside_the_domain_are_refused():
    u, w = ca.SX.sym("u"), ca.SX.sym("w")
    with pytest.raises(V.ClaimError, match=r"eq95.*not domain variables.*'w'"):
        V.Claim("eq95", "", u + w, u, V.Domain([V.Var.of(u, -1, 1, name="u")]))


GOOD = textwrap.dedent('''
    import casadi as ca
    from sblf_tools.verify import Claim, Domain, Var

    def claims(ctx):
        u = ca.SX.sym("u")
        dom = Domain([Var.of(u, -0.5, 3.0, name="u")])
        return [
            Claim("mine1", r"\\log(1+u) \\le u", ca.log1p(u), u, dom, kind="inequality"),
            Claim("mine2", r"u^2 \\le u", u**2, u, dom, kind="inequality"),
        ]
''')


@pytest.mark.parametrize(
    "source,needles",
    [
        ("def claims(ctx):\n    return [\n", ["syntax error", "line"]),
        (GOOD.replace("ca.log1p(u), u, dom", "ca.log1p(u), ca.vertcat(u, u), dom"),
         ["claim 'mine1'", "different shapes"]),
        (GOOD.replace('Var.of(u, -0.5, 3.0, name="u")', 'Var.of(u, 3.0, -0.5, name="u")'),
         ["claim 'mine1'", "empty domain"]),
        ("X = 1\n", ["defines neither claims(ctx) nor CLAIMS"]),
    ],
)
def test_bad_claims_files_exit_2_with_one_line(tmp_path, capsys, source, needles):
    f = tmp_path / "mine.py"
    f.write_text(source)
    code = main(["verify", "--claims-file", str(f), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert str(f) in err
    for n in needles:
        assert n in err


def test_patterns_select_and_duplicates_are_refused(ctx):
    u = ca.SX.sym("u")
    dom = V.Domain([V.Var.of(u, 0, 1, name="u")])
    a = V.Claim("eq1", "", u, u, dom)
    b = V.Claim("eq1", "", u, u, dom, variant="corrected")
    c = V.Claim("eq2-x", "", u, u, dom)
    assert [x.variant for x in V.select_claims([a, b, c], "eq1:corrected")] == ["corrected"]
    assert {x.id for x in V.select_claims([a, b, c], "eq2*")} == {"eq2-x"}
    with pytest.raises(V.ClaimError, match="matches no claim"):
        V.select_claims([a, b, c], "eq7")
    with pytest.raises(V.ClaimError, match=r"'eq1' \(printed\) is defined twice"):
        V.select_claims([a, a], None)


# ---------------------------------------------------------------------------------------------------
# output schema
# ---------------------------------------------------------------------------------------------------

CLAIM_KEYS = {"id", "variant", "kind", "statement", "verdict", "worst_violation", "counterexample", "samples",
              "optimizer_starts", "methods", "reproducible"}  # wall times: timings.json (test_verify_hardening)


def test_cli_writes_the_verification_json_schema_and_markdown(tmp_path):
    f = tmp_path / "mine.py"
    f.write_text(GOOD)
    out = tmp_path / "v"
    assert main(["verify", "--claims-file", str(f), "--out", str(out), "--quiet", "--samples-log2", "8"]) == 0
    payload = json.loads((out / "verification.json").read_text())
    assert set(payload) == {"summary", "verdicts", "claims", "counterexamples_file", "versions", "config"}
    assert set(payload["summary"]) == {"proved", "refuted", "not-refuted", "definition"}  # definitions: not proofs
    assert sum(payload["summary"].values()) == len(payload["claims"])
    assert {"casadi", "numpy", "scipy", "python-flint", "sblf_tools", "source_hash"} <= set(payload["versions"])
    assert payload["config"]["verify"]["samples_log2"] == 8
    assert "scenario" in payload["config"]
    by_id = {c["id"]: c for c in payload["claims"]}
    assert set(by_id) == {"mine1", "mine2"}
    for c in payload["claims"]:
        assert CLAIM_KEYS <= set(c)
        assert c["variant"] in ("printed", "corrected") and c["kind"] in ("identity", "inequality")
        assert c["verdict"] in ("proved", "refuted", "not-refuted")
        assert isinstance(c["samples"], int) and c["samples"] > 0
        assert isinstance(c["optimizer_starts"], int) and "seconds" not in c
        assert {m["method"] for m in c["methods"]} >= {"sampling:sobol", "optimizer", "trajectory"}
        assert c["tolerance"]["rtol"] > 0
    assert by_id["mine1"]["verdict"] in ("proved", "not-refuted") and by_id["mine1"]["counterexample"] is None
    cex = by_id["mine2"]["counterexample"]
    assert by_id["mine2"]["verdict"] == "refuted"
    assert {"point", "lhs", "rhs", "violation", "method"} <= set(cex)
    assert cex["lhs"] - cex["rhs"] == pytest.approx(cex["violation"])
    md = (out / "verification.md").read_text()
    assert "| mine2 | printed | inequality | **refuted** |" in md
    assert md.startswith("# Verification of the claims in `mine.py`")  # a user's claims, not the paper
    assert " holds" not in md and "| holds" not in md  # the word is never used alone
    # the counterexample is saved whole and re-runs from the npz
    assert payload["counterexamples_file"] == "counterexamples.npz"
    data = np.load(out / "counterexamples.npz")
    assert "mine2|printed|x" in data.files
    assert "## Errata found and their corrections" in md


# ---------------------------------------------------------------------------------------------------
# the paper's key verdicts (derivations/)
# ---------------------------------------------------------------------------------------------------


def test_default_claims_cover_the_issue_list(ctx):
    ids = set()
    for f in V.default_claim_files():
        ids |= {(c.id, c.variant) for c in V.load_claims_file(f, ctx)}
    for cid in ("eq10", "eq11", "eq13", "eq19", "eq24", "eq25", "eq26", "eq27", "eq28", "eq29", "eq30", "eq31",
                "eq32", "eq33-cs", "eq33-young", "lemma3.1", "eq34", "thm3.2", "eq21"):
        assert (cid, "printed") in ids, cid
    for cid in ("eq13", "eq19", "eq24", "eq27", "eq29", "eq30", "eq32", "eq34"):
        assert (cid, "corrected") in ids, cid


def test_eq13_printed_refuted_and_corrected_proved(paper):
    p, c = _by(paper, "eq13"), _by(paper, "eq13", "corrected")
    assert p.verdict == "refuted" and "open" in p.violation_set
    assert p.counterexample["precision_check"]["outcome"] == "survives"
    assert p.counterexample["precision_check"]["bits"] >= 128
    # the printed -3 z1^T K1 z1 is off by far more than rounding
    assert p.counterexample["relative"] > 1e3
    assert c.verdict == "proved" and c.proof["certificate"] == "exact"
    assert c.proof["exact"]["log2_error_bound"] < -400
    traj = next(m for m in c.methods if m["method"] == "trajectory")
    assert traj["fd_check"]["consistent"] and not traj["found_violation"]


def test_eq19_printed_law_refuted_even_with_corrected_alpha1_and_corrected_laws_proved(paper):
    assert _by(paper, "eq19").verdict == "refuted"
    assert _by(paper, "eq19-law18").verdict == "refuted"
    assert _by(paper, "eq19", "corrected").verdict == "proved"
    assert _by(paper, "eq17", "corrected").verdict == "proved"


def test_measure_zero_erratum_eq27_and_corrected_bounds(paper):
    p = _by(paper, "eq27")
    assert p.verdict == "refuted" and p.decided_by == "sampling:pinned"
    assert p.counterexample["point"]["z2"] == [0.0, 0.0, 0.0]
    assert "isolated" in p.violation_set
    assert _by(paper, "eq27", "corrected").verdict in ("proved", "not-refuted")
    assert _by(paper, "eq29").verdict == "refuted"
    assert _by(paper, "eq29", "corrected").verdict in ("proved", "not-refuted")
    assert _by(paper, "eq32").verdict == "refuted"
    assert _by(paper, "eq32", "corrected").verdict in ("proved", "not-refuted")


def test_lemma_3_1_and_eq10_proved_down_to_gap_1e300(paper):
    for cid in ("lemma3.1", "lemma3.1-axis", "eq10"):
        r = _by(paper, cid)
        assert r.verdict == "proved", cid
        assert r.samples > 1000 and r.optimizer_starts > 0
    for cid in ("lemma3.1", "lemma3.1-axis"):
        bb = _by(paper, cid).proof["branch_and_bound"]
        assert bb["certified"] and bb["open_boxes"] == 0 and bb["smallest_gap_certified"] == 1e-300, cid


@pytest.mark.slow
def test_adaptive_law_eq24_printed_refuted_corrected_proved(ctx):
    f = next(f for f in V.default_claim_files() if f.stem == "adaptive")
    claims = [c for c in V.load_claims_file(f, ctx) if c.id == "eq24"]
    res = {c.variant: V.verify_claim(c, ctx) for c in claims}
    assert res["printed"].verdict == "refuted"
    assert res["corrected"].verdict == "proved"
    traj = next(m for m in res["corrected"].methods if m["method"] == "trajectory")
    assert traj["fd_check"]["consistent"]


@pytest.mark.slow
def test_theorem_3_2_constraint_claim_is_undecided_not_refuted_by_a_fixed_step_crossing(ctx):
    """Every fixed-step run of the printed adaptive law stops at the psi barrier, but each is re-examined by the
    reference integrator: the solution grazes (gap < 1e-6) and its integration breaks down, so the claim is
    undecided, never `fails` on the strength of a fixed-step crossing."""
    f = next(f for f in V.default_claim_files() if f.stem == "theorem")
    claims = [c for c in V.load_claims_file(f, ctx) if c.id == "thm3.2" and c.variant == "printed"]
    r = V.verify_claim(claims[0], ctx)
    assert r.verdict == "not-refuted" and r.detail.startswith("undecided") and r.counterexample is None
    runs = next(m for m in r.methods if m["method"] == "sampling:sobol")["runs"]
    pin = next(run for run in runs if run["group"].startswith("pin:"))  # the paper's initial condition
    info = pin["info"]
    assert pin["class"] == "unresolved" and not pin["fails"]
    assert info["fixed_step"]["class"] == "crossed" and info["fixed_step"]["t"] == pytest.approx(0.875, abs=1e-9)
    assert info["fixed_step_artefact"] is True
    assert 0.0 < info["min_gap"][2] < 1e-6 and info["min_gap_t"][2] == pytest.approx(0.8746, abs=1e-3)
    assert all(run["class"] != "crossed" for run in runs)
