"""The exact provers of `sblf verify` (issue 19): each decides what it should, and nothing else.

- the rational normal form replays the claim's own graph exactly (J J^T = I with a circle variable);
- the sign-evident normal form proves the barrier residual of (13) for a diagonal gain family, and covers k >= 0;
- a true inequality that the cheapest prover cannot prove (Cauchy-Schwarz in the plane) is proved by the next one
  (sum of squares), and the record says which prover failed first;
- a false inequality that fails only in a small corner of a parameter range is refuted, never proved;
- a definition is checked and listed, not counted among the proved; a false one is refuted;
- a chain is proved only if every link is, and names its weakest link otherwise.
"""

from __future__ import annotations

from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

from sblf_tools import verify as V
from sblf_tools.verify.chains import Chain, Link, decide_chain
from sblf_tools.verify.precise import flat_names
from sblf_tools.verify.rational import branches, residual_tape
from sblf_tools.verify.symbolic import SIGN_EVIDENT, SOS, prove_symbolic


@pytest.fixture(scope="module")
def ctx():
    return V.Context({}, V.Settings(samples_log2=8, starts=2, trajectory=False))


def _claim(name, lhs, rhs, variables, kind="inequality", **kw):
    return V.Claim(name, name, lhs, rhs, V.Domain(variables), kind=kind, **kw)


def test_rational_normal_form_of_a_rotation_is_exact():
    """J(psi) J(psi)^T - I is the zero rational function (sin and cos share one circle variable); evaluated at a
    point, the replayed form agrees with CasADi's double evaluation."""
    psi, x = ca.SX.sym("psi"), ca.SX.sym("x")
    J = ca.vertcat(ca.horzcat(ca.cos(psi), -ca.sin(psi)), ca.horzcat(ca.sin(psi), ca.cos(psi)))
    c = _claim("jjt", ca.vec(J @ J.T) * x, ca.vec(ca.DM.eye(2)) * x,
               [V.Var.of(psi, -3.0, 3.0, name="psi"), V.Var.of(x, -1.0, 1.0, name="x")], kind="identity")
    (ar, br), = list(branches(residual_tape(c), flat_names(c.domain)))
    assert all(n.is_zero() for n, _ in br.outputs[0])
    # an independent evaluation of a nonzero form: (x + 1)^2 / (1 + x^2) at x = 1/3
    y = ca.SX.sym("y")
    c2 = _claim("r", (y + 1) ** 2 / (1 + y**2), ca.SX(0), [V.Var.of(y, -1.0, 1.0, name="y")])
    (ar, br), = list(branches(residual_tape(c2), flat_names(c2.domain)))
    n, d = br.outputs[0][0]
    q = Fraction(1, 3)

    def at(p):
        return sum(Fraction(str(c)) * q ** int(e[0]) for e, c in p.to_dict().items())

    assert at(n) / at(d) == (q + 1) ** 2 / (1 + q**2)


def test_barrier_residual_of_eq13_is_sign_evident_for_every_diagonal_gain():
    """-sum_i k_i z_i^2 (sum_{j != i} den_j)/den_i <= 0 on |z_i| < Nb_i, den_i = Nb_i^2 - z_i^2: proved by the normal
    form, which covers every k_i >= 0 (the box [0.01, 100] is only where the sampler draws)."""
    z, k = ca.SX.sym("z", 2), ca.SX.sym("k", 2)
    Nb = [0.2, 1.0]
    den = [(Nb[i] - z[i]) * (Nb[i] + z[i]) for i in range(2)]
    r = -(k[0] * z[0] ** 2 * den[1] / den[0] + k[1] * z[1] ** 2 * den[0] / den[1])
    c = _claim("eq13-like", r, ca.SX(0), [V.Var.of(z, [-0.2, -1.0], [0.2, 1.0], name="z", gap=1e-300),
                                           V.Var.of(k, 0.01, 100.0, name="k", positive=True)])
    res = prove_symbolic(c)
    assert res["proved"] and res["method"] == SIGN_EVIDENT, res
    subs = res["branches"][0]["substitutions"]
    assert subs["k[0]"]["covers"] == "x >= 0" and subs["z[0]"]["map"].startswith("even")
    # the same residual with one wrong sign is not proved
    c_bad = _claim("eq13-bad", r + 2 * k[0] * z[0] ** 2 * den[1] / den[0], ca.SX(0), c.domain.variables)
    assert not prove_symbolic(c_bad, use_sos=False)["proved"]


def test_a_true_inequality_beyond_the_cheapest_prover_is_proved_by_the_next(ctx):
    """(x.y)^2 <= |x|^2 |y|^2 in the plane: the normal form cannot prove it (a cross term), the sum of squares can
    (Lagrange's identity)."""
    x, y = ca.SX.sym("x", 2), ca.SX.sym("y", 2)
    c = _claim("cs2", ca.dot(x, y) ** 2, ca.dot(x, x) * ca.dot(y, y),
               [V.Var.of(x, -2.0, 2.0, name="x"), V.Var.of(y, -3.0, 3.0, name="y")])
    r = V.verify_claim(c, ctx)
    assert r.verdict == "proved" and r.proof["method"] == SOS, r.proof
    comp = r.proof["symbolic"]["branches"][0]
    assert "no evident sign" in comp["tried"][SIGN_EVIDENT]
    # the check of the certificate is exact: the Gram matrices are rational and the identity is re-verified
    assert comp["certificate"]["blocks"]


def test_a_false_inequality_in_a_small_corner_of_a_parameter_range_is_refuted(ctx):
    """x k <= 1.98 for x in [0, 1], k in [0.5, 2]: false only where k > 1.98 and x > 1.98/k (0.01 % of the box)."""
    x, k = ca.SX.sym("x"), ca.SX.sym("k")
    c = _claim("corner", x * k, ca.SX(1.98), [V.Var.of(x, 0.0, 1.0, name="x"), V.Var.of(k, 0.5, 2.0, name="k")])
    assert not prove_symbolic(c)["proved"]
    r = V.verify_claim(c, ctx)
    assert r.verdict == "refuted", r.decided_by
    pt = r.counterexample["point"]
    assert pt["x"][0] * pt["k"][0] > 1.98


def test_a_definition_is_checked_but_not_counted_as_proved(ctx):
    u = ca.SX.sym("u")
    dom = V.Domain([V.Var.of(u, -1.0, 1.0, name="u")])
    good = V.Claim("def", "v := u^2 + 1", u**2 + 1, (u - 1) ** 2 + 2 * u, dom, kind="definition")
    bad = V.Claim("def-bad", "v := u^2 + 1", u**2 + 1, (u - 1) ** 2 + u, dom, kind="definition")
    rg, rb = V.verify_claim(good, ctx), V.verify_claim(bad, ctx)
    assert rg.verdict == "definition" and rb.verdict == "refuted"


def _rec(verdict, reason=None):
    return {"verdict": verdict, "reason": reason, "proof": {"method": "m"}}


def test_a_chain_is_proved_only_when_every_link_is():
    ch = Chain("c", "A and B", [Link("a"), Link("b", role="combine")])
    assert decide_chain(ch, {("a", "printed"): _rec("proved"), ("b", "printed"): _rec("proved")}).verdict == "proved"
    weak = decide_chain(ch, {("a", "printed"): _rec("not-refuted", "budget"), ("b", "printed"): _rec("proved")})
    assert weak.verdict == "not-refuted" and "weakest link: a (printed)" in weak.asdict()["reason"]
    bad = decide_chain(ch, {("a", "printed"): _rec("proved"), ("b", "printed"): _rec("refuted")})
    assert bad.verdict == "refuted" and bad.weakest["id"] == "b"
    missing = decide_chain(ch, {("a", "printed"): _rec("proved")})
    assert missing.verdict == "not-refuted"
    with pytest.raises(V.ClaimError):
        Chain("c", "x", [Link("a", role="combine"), Link("b", role="combine")])


def test_proved_means_exact_not_within_tolerance(ctx):
    """u^2 + 1e-14 <= u^2 + 1e-13 ... holds; u^2 - 1e-13 <= u^2 - 1e-13 * (1 - 1e-6) is true too, but
    u^2 <= u^2 - 1e-15 is false by less than atol: never proved (the tolerance is evidence, not a proof)."""
    u = ca.SX.sym("u")
    c = _claim("within-tol", u**2, u**2 - 1e-15, [V.Var.of(u, -1.0, 1.0, name="u")], atol=1e-12)
    r = V.verify_claim(c, ctx)
    assert r.verdict != "proved"
    assert np.isfinite(r.samples)


def test_stored_sos_certificates_are_rechecked_exactly_and_a_tampered_one_fails(ctx):
    """`sblf verify --recheck`: the certificates in the record are checked against the claim's residual rebuilt
    from its graph, without solving an SDP; one changed Gram entry fails."""
    import copy

    from sblf_tools.verify.symbolic import stored_certificates

    x, y = ca.SX.sym("x", 2), ca.SX.sym("y", 2)
    c = _claim("cs2r", ca.dot(x, y) ** 2, ca.dot(x, x) * ca.dot(y, y),
               [V.Var.of(x, -2.0, 2.0, name="x"), V.Var.of(y, -3.0, 3.0, name="y")])
    first = prove_symbolic(c)
    stored = stored_certificates(first)
    assert first["proved"] and len(stored) == 1
    assert prove_symbolic(c, stored=stored)["proved"]
    bad = copy.deepcopy(stored)
    g = bad[0]["blocks"][0]["gram"]
    g[0][0] = str(Fraction(g[0][0]) + 1)
    assert not prove_symbolic(c, stored=bad)["proved"]
