"""The verdict tiers on claims whose truth is known by hand.

- proved: a true inequality next to a barrier, certified by ball arithmetic down to gap 1e-300; an identity
  whose double-precision evaluation cancels catastrophically, certified exactly.
- refuted: a claim false only below gap 1e-7 (and one false only below 1e-13, where double precision cannot
  go), found in gap coordinates and confirmed in >= 128-bit arithmetic.
- floating-point artefact: the double-precision "violation" of the cancelling identity does not survive.
- scale guard: a false identity hidden behind a huge user scale is flagged and never proved.
- quantified gains: the same bound is not refuted for every diagonal K1 and refuted for a general SPD K1.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from sblf_tools import verify as V
from sblf_tools.cli import main
from sblf_tools.verify.exact import certify_zero
from sblf_tools.verify.precise import BallClaim, PrecisePoint, recheck

NB = 0.3  # not a dyadic number: the barrier's constants are rounded (and read back exactly)


@pytest.fixture(scope="module")
def ctx():
    return V.Context(settings=V.Settings(samples_log2=10, shell_log2=8, starts=2, trajectory=False))


def _barrier_var(name="z"):
    z = ca.SX.sym(name)
    return z, V.Var.of(z, -NB, NB, name=name, gap=1e-300)


def _blf_domain():
    z, var = _barrier_var()
    dom = V.Domain([var], shells=[V.Shell("barrier", {"z": V.near_bound((1e-300, 1e-2))})],
                   pins=[V.Pin("z=0", {"z": 0.0})])
    return z, dom


def test_true_inequality_next_to_the_barrier_is_proved_down_to_gap_1e300(ctx):
    """Lemma 3.1 in one variable: log(Nb^2/(Nb^2 - z^2)) <= z^2/(Nb^2 - z^2) on |z| < Nb (1 - z^2/Nb^2 >= 1e-300)."""
    z, dom = _blf_domain()
    # (NB - z)(NB + z), not NB**2 - z**2: with NB**2 folded into a double the encoded claim is false by one
    # rounding for |z| < ~3e-9 (+4e-36 at z = 1e-10 in 400-bit arithmetic), and an exact proof must not pass it
    den = (NB - z) * (NB + z)
    claim = V.Claim("blf-lemma", "lemma", -ca.log1p(-(z / NB) ** 2), z**2 / den, dom, kind="inequality",
                    scale=z**2 / den)
    r = V.verify_claim(claim, ctx)
    assert r.verdict == "proved", r.proof
    folded = V.Claim("blf-lemma-folded", "lemma", -ca.log1p(-(z / NB) ** 2), z**2 / (NB**2 - z**2), dom,
                     kind="inequality", scale=z**2 / den)
    assert V.verify_claim(folded, ctx).verdict != "proved"
    bb = r.proof["branch_and_bound"]
    assert bb["certified"] and bb["open_boxes"] == 0
    assert bb["smallest_gap_certified"] == 1e-300  # the layer next to the barrier was certified too
    deep = next(m for m in r.methods if m["method"] == "sampling:barrier-near")
    assert deep["ran"] and deep["points"] > 0 and not deep["found_violation"]


@pytest.mark.parametrize("c, g_fail", [(16.0, math.exp(-16.0)), (35.0, math.exp(-35.0))])
def test_claim_false_only_below_a_tiny_gap_is_refuted(ctx, c, g_fail):
    """V1 = log(1/(1 - u)) <= c u (u = z^2/Nb^2) fails exactly where log(1/g) > c (1 - g), g = 1 - u, i.e. for
    g below ~e^-c: 1.1e-7 for c = 16 (double precision reaches it), 6e-16 for c = 35 (it does not)."""
    z, dom = _blf_domain()
    u = (z / NB) ** 2
    claim = V.Claim(f"blf-bound-{c:g}", "V1 <= c u", -ca.log1p(-u), c * u, dom, kind="inequality", scale=c * u)
    r = V.verify_claim(claim, ctx)
    assert r.verdict == "refuted"
    chk = r.counterexample["precision_check"]
    assert chk["outcome"] == "survives" and chk["bits"] >= 128
    gaps = r.counterexample.get("gap_coordinates")
    if gaps:  # found in gap coordinates: check the point by hand, with mpmath-free exact reasoning
        g = gaps["z"]["g"]
        assert g < g_fail and math.log(1 / g) > c * (1 - g)
    else:
        zz = r.counterexample["point"]["z"][0]
        g = 1 - (zz / NB) ** 2
        assert g < 1.5 * g_fail
    if c == 35.0:  # beyond double precision: only the barrier-near sampler in ball arithmetic reaches it
        assert r.decided_by == "sampling:barrier-near"
        assert not any(m.get("found_violation") for m in r.methods if m["method"] in ("sampling:sobol", "sampling:shells"))


def test_double_precision_artefact_is_not_a_counterexample_and_the_identity_is_proved(ctx):
    """(x y + y^2)/y - y = x for y ~ 1e12: in double x y + y^2 keeps x y only to ~1e8 (an ulp of 1e24), so the left
    side is off by ~1e-4, far above the tolerance; in balls it is exact, and the residual is identically zero
    (exact certificate)."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    dom = V.Domain([V.Var.of(x, 0.1, 0.9, name="x"), V.Var.of(y, 1e12, 2e12, name="y")])
    lhs = (x * y + y * y) / y - y
    r = V.verify_claim(V.Claim("cancel", "(x y + y^2)/y - y = x", lhs, x, dom), ctx)
    assert r.verdict == "proved" and r.proof["certificate"] == "exact"
    assert any(c["outcome"] == "artefact" for c in r.precision_checks)
    assert any("floating-point artefact" in n for n in r.notes)
    # by hand at (0.3, 1.3e12): double residual far above the tolerance, ball residual below it
    pt = np.array([0.3, 1.3e12])
    f = ca.Function("f", [x, y], [lhs - x])
    assert abs(float(f(*pt))) > 1e-6
    bc = BallClaim(V.Claim("cancel", "", lhs, x, dom))
    assert recheck(bc, PrecisePoint(pt), 0)["outcome"] == "artefact"


def test_scale_abuse_is_flagged_and_never_proved(ctx):
    """lhs = rhs + 5e7 hidden behind scale = 1e20 (tolerance 1e12): no violation at the claim's scale, but the
    residual exceeds the unscaled tolerance everywhere, which the guard reports."""
    x = ca.SX.sym("x")
    dom = V.Domain([V.Var.of(x, -1.0, 1.0, name="x")])
    r = V.verify_claim(V.Claim("abuse", "x + 5e7 = x", x + 5e7, x, dom, scale=1e20), ctx)
    assert r.verdict == "not-refuted"
    assert any(w.startswith("scale guard") for w in r.weaknesses)
    assert r.proof["exact"]["zero"] is False  # and the exact test sees the residual is not zero


@pytest.mark.parametrize("kw, needle", [({"rtol": -1e-8}, "rtol"), ({"atol": float("nan")}, "atol"),
                                        ({"rtol": 0.0, "atol": 0.0}, "not both 0"), ({"samples_log2": 0}, "samples_log2")])
def test_bad_tolerances_and_counts_are_refused(kw, needle):
    x = ca.SX.sym("x")
    dom = V.Domain([V.Var.of(x, -1.0, 1.0, name="x")])
    with pytest.raises(V.ClaimError, match=needle):
        V.Claim("bad", "x = x", x, x, dom, **kw)


@pytest.mark.parametrize("args, needle", [(["--horizon", "nan"], "--horizon"), (["--horizon", "-1"], "--horizon"),
                                          (["--prove-budget", "0"], "--prove-budget"), (["--ic-samples", "0"], "--ic-samples")])
def test_bad_verify_options_exit_2_before_any_work(tmp_path, capsys, args, needle):
    assert main(["verify", "--out", str(tmp_path / "v"), "--claims", "eq11"] + args) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "v").exists()


def test_general_spd_gains_refute_a_bound_that_holds_for_diagonal_gains(ctx):
    """x^T K x >= min_i K_ii |x|^2: true for every diagonal K > 0, false for SPD K = L L^T + eps I (e.g. K with
    strong off-diagonal coupling has x^T K x ~ eps along (1, -1))."""
    xv = V.Var.new("x", 2, -1.0, 1.0)
    k = V.Var.new("k", 2, 0.1, 10.0, log=True)
    L = V.Var.new("L", 3, [0.1, -3.0, 0.1], [3.0, 3.0, 3.0])
    x = xv.symbol
    Kd = ca.diag(k.symbol)
    l = L.symbol
    Lm = ca.vertcat(ca.horzcat(l[0], 0), ca.horzcat(l[1], l[2]))
    Ks = Lm @ Lm.T + 1e-3 * ca.DM.eye(2)
    kmin_d = ca.fmin(Kd[0, 0], Kd[1, 1])
    kmin_s = ca.fmin(Ks[0, 0], Ks[1, 1])
    diag = V.Claim("bound-diagonal", "", kmin_d * ca.dot(x, x), ca.dot(x, Kd @ x), V.Domain([xv, k]),
                   kind="inequality")
    spd = V.Claim("bound-spd", "", kmin_s * ca.dot(x, x), ca.dot(x, Ks @ x), V.Domain([xv, L]), kind="inequality")
    rd, rs = V.verify_claim(diag, ctx), V.verify_claim(spd, ctx)
    assert rd.verdict in ("proved", "not-refuted")
    assert rs.verdict == "refuted"
    p = rs.counterexample["point"]
    l0, l1, l2 = p["L"]
    K = np.array([[l0 * l0, l0 * l1], [l0 * l1, l1 * l1 + l2 * l2]]) + 1e-3 * np.eye(2)
    xx = np.array(p["x"])
    assert min(K[0, 0], K[1, 1]) * xx @ xx > xx @ K @ xx  # the counterexample, checked with numpy


def test_exact_certificate_reads_folded_constants_exactly(ctx):
    """CasADi folds (0.3)^2 into the double 0.09 (not 0.3 * 0.3 exactly): read as stored, the identity
    z^2/Nb^2 = (z/Nb)^2 is not zero; with the scenario's constant map it is."""
    z = ca.SX.sym("z")
    f = ca.Function("r", [z], [(z / NB) ** 2 - z**2 / ca.DM(NB) ** 2])
    assert certify_zero(f)["zero"] is False
    from fractions import Fraction

    from sblf_tools.verify.constants import ConstantMap

    cm = ConstantMap()
    cm.add(NB**2, Fraction(NB) ** 2, "Nb^2")
    cm.add(1 / NB, 1 / Fraction(NB), "1/Nb")
    cm.add(1 / NB**2, Fraction(NB) ** -2, "Nb^-2")
    assert certify_zero(f, constants=cm)["zero"] is True


def test_recheck_reruns_saved_counterexamples(tmp_path, capsys):
    out = tmp_path / "v"
    assert main(["verify", "--claims", "eq13,eq11", "--out", str(out), "--quiet", "--samples-log2", "8",
                 "--starts", "1", "--no-trajectory", "--no-proof"]) == 0
    capsys.readouterr()
    assert main(["verify", "--recheck", str(out)]) == 0
    table = capsys.readouterr().out
    assert "eq13" in table and "survives" in table
    assert main(["verify", "--claims", "eq13:printed", "--out", str(tmp_path / "w"), "--quiet", "--samples-log2", "8",
                 "--starts", "1", "--no-trajectory", "--no-proof", "--strict"]) == 1
    assert main(["verify", "--recheck", str(tmp_path / "nothing")]) == 2
    assert "verification.json not found" in capsys.readouterr().err


def test_results_do_not_depend_on_the_number_of_workers(tmp_path, monkeypatch):
    """Each claim is seeded by its id: one process or two give the same verdicts, numbers and certificates (the
    records hold no wall time: that is in timings.json)."""
    from sblf_tools.util import provenance

    monkeypatch.setattr(provenance, "source_hash", lambda root=None: "0" * 64)  # the checkout may change meanwhile
    settings = dict(samples_log2=8, starts=1, trajectory=False, prove_work=3_000_000)
    out = {}
    for w in (1, 2):
        payload, _ = V.run_verify(tmp_path / f"w{w}", patterns="eq11,eq13,lemma3.1-axis",
                                  settings=V.Settings(**settings), workers=w)
        out[w] = payload["claims"]
    assert [c["verdict"] for c in out[1]] == [c["verdict"] for c in out[2]]
    for a, b in zip(out[1], out[2]):  # the proof's budget is boxes, not seconds: identical evidence too
        assert a == b, a["id"]
    for name in ("verification.json", "verification.md", "counterexamples.npz"):
        assert (tmp_path / "w1" / name).read_bytes() == (tmp_path / "w2" / name).read_bytes(), name


def test_recheck_judges_points_beyond_double_precision_exactly(tmp_path, capsys):
    """A barrier-near counterexample (gap coordinates) re-runs from the npz and survives in exact arithmetic."""
    f = tmp_path / "deep.py"
    f.write_text(
        "import casadi as ca\n"
        "from sblf_tools.verify import Claim, Domain, Var, Shell, near_bound\n"
        "def claims(ctx):\n"
        "    z = ca.SX.sym('z')\n"
        f"    dom = Domain([Var.of(z, -{NB}, {NB}, name='z', gap=1e-300)], shells=[Shell('b', {{'z': near_bound((1e-300, 1e-2))}})])\n"
        f"    u = (z / {NB}) ** 2\n"
        "    return [Claim('deep35', 'V1 <= 35 u', -ca.log1p(-u), 35 * u, dom, kind='inequality', scale=35 * u)]\n")
    out = tmp_path / "v"
    assert main(["verify", "--claims-file", str(f), "--out", str(out), "--quiet", "--samples-log2", "8", "--starts", "1",
                 "--no-proof"]) == 0
    capsys.readouterr()
    assert main(["verify", "--recheck", str(out), "--claims-file", str(f)]) == 0
    table = capsys.readouterr().out
    row = next(line for line in table.splitlines() if line.startswith("deep35"))
    assert "survives" in row and "gap coords" in row
