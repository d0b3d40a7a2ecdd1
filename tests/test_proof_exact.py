"""Ball-arithmetic certificates are exact: ``certified`` means sup(lhs - rhs) <= 0 on every box, not within the
claim's tolerance.

- true inequalities whose equality set lies inside the domain (z^T z >= z_0^2 at z_1 = z_2 = 0, log(1 + x) <= x
  at x = 0) are certified exactly, the equality boxes by the monotone / taylor enclosures;
- a claim true only within atol (x^2 >= 1e-14, false for |x| < 1e-7) is certified within tolerance and is
  not a certificate;
- a claim false only in a corner (x y <= 0.9999 on [0, 1]^2) is never certified and yields a refuting box;
- a piecewise-constant variable (s = z^T (z^T)^dagger, zero derivative, 0 at z = 0 and 1 elsewhere) is not
  judged at one of its pieces only;
- the paper's eq28 and lemma3.1-axis (derivations/bounds.py) are certified exactly within the default budget.
"""

from __future__ import annotations

import casadi as ca
import pytest

from sblf_tools import verify as V
from sblf_tools.design.derive import pinv_exact
from sblf_tools.verify.proof import ProofSettings, prove_inequality


def _claim(cid, lhs, rhs, variables, sense="<=", **kw):
    return V.Claim(cid, cid, lhs, rhs, V.Domain(variables), kind="inequality", sense=sense, **kw)


def _exact(res):
    assert res["certified"] is True, res.get("reason")
    assert res["certified_within_tolerance"] is True
    assert res["exact_fraction"] == 1.0 and res["certified_fraction"] == 1.0 and res["open_boxes"] == 0
    assert "covers" in res and "reason" not in res


def test_equality_set_inside_the_domain_is_certified_exactly():
    """z^T z >= z_0^2: r = z_0^2 - z^T z = -(z_1^2 + z_2^2), 0 on the line z_1 = z_2 = 0."""
    z = ca.SX.sym("z", 3)
    # 0 is no midpoint of these ranges: the boxes are split at 0, where z_1 = 0, z_2 = 0 become faces
    dom = [V.Var.of(z, [-1.0, -1.5, -0.5], [2.0, 1.0, 3.0], name="z")]
    res = prove_inequality(_claim("sq", ca.dot(z, z), z[0] ** 2, dom, sense=">="))
    _exact(res)
    comp = res["components"][0]
    assert comp["frozen"] == ["z[0]"] and comp["variables"] == ["z[1]", "z[2]"]
    # the boxes at z_1 = z_2 = 0: the natural enclosure leaves sup r a few ulps above 0 there
    assert comp["decided_by"]["monotone"] + comp["decided_by"]["taylor"] >= 1


def test_log_1_plus_x_le_x_is_certified_exactly_at_its_equality_point():
    x = ca.SX.sym("x")
    res = prove_inequality(_claim("log1px", ca.log(1 + x), x, [V.Var.of(x, 0.0, 1.0, name="x")]))
    _exact(res)
    # r' = 1/(1 + x) - 1 has no certified sign on [0, w] (its ball overlaps 0): r'' < 0 and r'(0) = 0 show it
    assert res["decided_by"]["taylor"] >= 1


def test_a_claim_true_only_within_atol_is_not_a_certificate():
    x = ca.SX.sym("x")
    res = prove_inequality(_claim("tol", x**2, 1e-14, [V.Var.of(x, -1.0, 1.0, name="x")], sense=">="),
                           ProofSettings(max_work=20_000))
    assert res["certified"] is False
    assert res["certified_within_tolerance"] is True and res["certified_fraction"] == 1.0
    assert res["tolerance"] == {"atol": 1e-12, "rtol": 1e-8}
    assert 0.99 < res["exact_fraction"] < 1.0 and res["open_boxes"] > 0
    assert "certified within atol 1e-12, rtol 1e-08 on every box" in res["reason"]
    assert "not a proof" in res["reason"] and "covers" not in res
    # through the verdict tiers: not proved
    from sblf_tools.verify.tiers import prove
    pr = prove(_claim("tol", x**2, 1e-14, [V.Var.of(x, -1.0, 1.0, name="x")], sense=">="), ProofSettings(max_work=20_000))
    assert pr["proved"] is False


def test_a_claim_false_only_in_a_corner_is_refuted_by_a_box():
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    res = prove_inequality(_claim("corner", x * y, 0.9999, [V.Var.of(x, 0.0, 1.0, name="x"), V.Var.of(y, 0.0, 1.0, name="y")]))
    assert res["certified"] is False and res["certified_within_tolerance"] is False
    box = res["refuting_box"]["box"]
    # every point of it violates x y <= 0.9999: x, y > 0.9999
    assert all(b["lo"] * 1.0 > 0.9999 for b in box) and box[0]["lo"] * box[1]["lo"] > 0.9999 + 1e-12
    assert 0.99 < res["exact_fraction"] < 1.0


def test_a_piecewise_constant_variable_is_not_judged_at_one_piece():
    """y + s(z) <= 0.5, s = z^T (z^T)^dagger (0 at z = 0, else 1): false for y > -0.5, z != 0. The derivative in z
    is identically zero; taking z at one point (its midpoint 0: s = 0) would certify the claim."""
    y, z = ca.SX.sym("y"), ca.SX.sym("z", 2)
    s = ca.dot(z, pinv_exact(z))
    claim = _claim("jump", y + s, 0.5, [V.Var.of(y, -1.0, 0.0, name="y"), V.Var.of(z, -1.0, 1.0, name="z")])
    res = prove_inequality(claim, ProofSettings(max_work=200_000))
    assert res["certified"] is False and res["certified_within_tolerance"] is False
    assert 0.45 < res["certified_fraction"] < 0.51  # y <= -0.5 only: there both pieces hold
    # the same bound with s's largest value on the right is true on every piece, and certified
    _exact(prove_inequality(_claim("jump-ok", y + s, 1.0, claim.domain.variables)))


@pytest.fixture(scope="module")
def paper():
    ctx = V.Context()
    files = {f.stem: f for f in V.default_claim_files()}
    claims = {c.id: c for c in V.load_claims_file(files["bounds"], ctx) if c.id in ("eq28", "lemma3.1-axis")}
    return ctx, claims


@pytest.mark.parametrize("cid", ["eq28", "lemma3.1-axis"])
def test_paper_bounds_with_equality_sets_are_certified_exactly(paper, cid):
    ctx, claims = paper
    res = prove_inequality(claims[cid], ctx.settings.proof_settings(), ctx.exact_constants())
    _exact(res)
    assert res["smallest_gap_certified"] == 1e-300  # the barrier layers too
    assert res["work"] < ctx.settings.prove_work
    # z1_j = 0 (eq28) and z1_i = 0 (lemma3.1-axis, r ~ -z^4/(2 Nb^4)) decided by derivatives, exactly
    for comp in res["components"]:
        assert comp["certified"] and comp["decided_by"]["monotone"] + comp["decided_by"]["taylor"] >= 1
