"""The exact certificate (verify.exact): GF(p) replay of a tape, Schwartz-Zippel with a stated error bound.

Each test checks the certificate against an independent fact: a double-precision evaluation of the same
expression, an exact integer identity, or the structure of the branch model.
"""

from __future__ import annotations

import json
import math
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

from sblf_tools.verify.exact import certify_zero

x = ca.SX.sym("x", 3)


def fn(expr, inp=x) -> ca.Function:
    return ca.Function("r", [inp], [ca.densify(ca.vec(expr))])


def values(f: ca.Function, point) -> np.ndarray:
    return np.asarray(f(np.asarray(point, dtype=float))).ravel()


def rotation(psi):
    return ca.vertcat(ca.horzcat(ca.cos(psi), -ca.sin(psi), 0), ca.horzcat(ca.sin(psi), ca.cos(psi), 0),
                      ca.horzcat(0, 0, 1))


def test_rotation_orthogonal_is_certified_and_perturbation_is_not():
    J = rotation(x[2])
    res = certify_zero(fn(J @ J.T - ca.DM.eye(3)))
    assert res["zero"] is True
    assert res["atoms"] == {"sin/cos": 1}  # sin and cos of psi share one circle parameter
    assert res["log2_error_bound"] < -400 and res["error_bound"] < 2.0**-400
    bad = certify_zero(fn(J @ J.T - ca.DM.eye(3) + 1e-30 * x[2]))
    assert bad["zero"] is False
    assert bad["components"] == list(range(9))  # 1e-30 psi was added to every entry


t, w, a = x[0], x[1], x[2]
E = [ca.sin(w * t) * ca.exp(a * t) / (1 + t**2),
     ca.log(1 + w**2 * t**2) * ca.cos(w * t),
     ca.tanh(a * t) + ca.expm1(w * t) / (1 + a**2)]


def hand_derivative(c: float = 2.0):
    """d/dt of E by hand; ``c`` is the coefficient 2 of d/dt log(1 + w^2 t^2) = 2 w^2 t / (1 + w^2 t^2)."""
    s, co, ex = ca.sin(w * t), ca.cos(w * t), ca.exp(a * t)
    return ca.vertcat(
        (w * co * ex + a * s * ex) / (1 + t**2) - 2 * t * s * ex / (1 + t**2) ** 2,
        c * w**2 * t / (1 + w**2 * t**2) * co - w * s * ca.log(1 + w**2 * t**2),
        a * (1 - ca.tanh(a * t) ** 2) + w * ca.exp(w * t) / (1 + a**2),
    )


def test_time_derivative_against_hand_derivative():
    ad = ca.jacobian(ca.vertcat(*E), t)
    right, wrong = fn(ad - hand_derivative()), fn(ad - hand_derivative(3.0))
    point = [0.7, 1.3, -0.4]
    assert np.max(np.abs(values(right, point))) < 1e-12  # the premise, in doubles
    assert abs(values(wrong, point)[1]) > 1e-3
    res = certify_zero(right)
    assert res["zero"] is True
    assert set(res["atoms"]) == {"sin/cos", "exp", "log"}  # tanh and expm1 are built from exp atoms
    bad = certify_zero(wrong)
    assert bad["zero"] is False and bad["components"] == [1]


def test_free_choices_lose_the_branch_correlation():
    """if_else(x > 0, x, -x) = |x| is true, but the model has independent bits for x > 0 and |x|: the leaf
    (x > 0, |x| = -x) gives 2x, so the sound answer of this sufficient test is zero=False (not certified)."""
    f = fn(ca.if_else(x[0] > 0, x[0], -x[0]) - ca.fabs(x[0]))
    assert all(values(f, [v, 0, 0])[0] == 0 for v in (-2.5, 0.0, 3.0))  # true in doubles
    res = certify_zero(f)
    assert res["zero"] is False and res["components"] == [0]
    assert res["choices"] == 2 and res["combinations"] == 4
    # |a| and |-a| share their sign bit, and sign(a) a = |a| holds on both leaves
    sym = certify_zero(fn(ca.vertcat(ca.fabs(x[0] - x[1]) - ca.fabs(x[1] - x[0]),
                                     ca.sign(x[0]) * x[0] - ca.fabs(x[0]))))
    assert sym["zero"] is True and sym["choices"] == 2


def test_pseudo_inverse_branches():
    """s z^T (z^T)^dagger with the exact pseudo-inverse (if_else on z^T z > 0, as backstepping.pinv_exact)."""
    z, s = x[:2], x[2]
    n2 = ca.dot(z, z)
    zpinv = ca.dot(z, ca.if_else(n2 > 0, z / n2, ca.DM.zeros(2, 1)))
    # = s [z != 0]: zero on both leaves (c = 1: s n2/n2 - s; c = 0: 0 - 0), z = 0 included
    good = fn(s * zpinv - s * ca.if_else(n2 > 0, 1, 0))
    assert values(good, [0, 0, 1.5])[0] == 0 and abs(values(good, [0.3, -2, 1.5])[0]) < 1e-15
    res = certify_zero(good)
    assert res["zero"] is True and res["choices"] == 1 and res["combinations"] == 2
    # = s: false at z = 0 (a real counterexample: 0 - s), found on the leaf z^T z > 0 false
    bad = fn(s * zpinv - s)
    assert values(bad, [0, 0, 1.5])[0] == -1.5
    assert certify_zero(bad)["zero"] is False
    # the regularised z / (z^T z + delta) is not the pseudo-inverse anywhere
    assert certify_zero(fn(s * ca.dot(z, z / (n2 + 1e-6)) - s * ca.if_else(n2 > 0, 1, 0)))["zero"] is False


@pytest.mark.parametrize("expr, op", [(ca.sqrt(x[0] ** 2 + 1) - 1, "sqrt"), (ca.atan2(x[0], x[1]), "atan2"),
                                      (x[0] ** 1.5, "pow"), (x[0] ** x[1], "pow")])
def test_not_applicable_names_the_operation(expr, op):
    res = certify_zero(fn(expr))
    assert res["zero"] is None and op in res["reason"]


def test_division_by_zero_everywhere():
    # sin^2 + cos^2 - 1 (times x1, so that CasADi does not fold it) is 0 in the model at every point
    d = ca.sin(x[0]) * x[1] * ca.sin(x[0]) + ca.cos(x[0]) * ca.cos(x[0]) * x[1] - x[1]
    res = certify_zero(fn(x[2] / d))
    assert res["zero"] is None and "division by zero" in res["reason"]


def test_integer_powers_and_hyperbolics():
    f = fn(ca.vertcat(x[0] ** -100 * x[0] ** 101 - x[0], ca.cosh(x[1]) ** 2 - ca.sinh(x[1]) ** 2 - 1,
                      ca.jacobian(ca.tan(x[2]), x[2]) - 1 / ca.cos(x[2]) ** 2, ca.expm1(x[1]) - ca.exp(x[1]) + 1))
    res = certify_zero(f)
    assert res["zero"] is True and res["degree_bound"] >= 101


def test_fixed_mersenne_prime_would_be_fooled():
    """x 2^521 - x is 0 mod the Mersenne prime 2^521 - 1: the random primes do not all divide 2^521 - 1."""
    assert (2**521 - 1) % (2**521 - 1) == 0 and Fraction(2.0**521) == 2**521
    res = certify_zero(fn(x[0] * 2.0**521 - x[0]))
    assert res["zero"] is False


def test_too_many_choices_refused():
    res = certify_zero(fn(ca.fabs(x[0]) + ca.fabs(x[1]) + ca.fabs(x[2])), max_choices=2)
    assert res["zero"] is None and "max_choices" in res["reason"]
    assert certify_zero(fn(ca.fabs(x[0]) + ca.fabs(x[1]) + ca.fabs(x[2])))["combinations"] == 8


def test_deterministic_and_json():
    f = fn(ca.jacobian(ca.vertcat(*E), t) - hand_derivative())
    r1, r2 = certify_zero(f, seed=7), certify_zero(f, seed=7)
    assert r1 == r2 and json.loads(json.dumps(r1)) == r1
    assert r1["points"] == r1["trials"] == 2 and math.isfinite(r1["log2_error_bound"])


def _eq13(ctx):
    from sblf_tools.verify import Claim, default_claim_files, load_claims_file

    out = {}
    for f in default_claim_files():
        if "step1" in str(f):
            for c in load_claims_file(f, ctx):
                if isinstance(c, Claim) and c.id == "eq13":
                    out[c.variant] = certify_zero(ca.Function("r", [c.domain.x], [ca.densify(ca.vec(c._lhs - c._rhs))]))
    return out


def test_claims_eq13():
    """(13) of the claims files: the corrected alpha1 gives an exact identity, the printed one does not.

    With the paper's Nb = Nc1 - A0 = (0.7 - 0.5, 1, 3pi/4 - pi/2) the tape holds doubles such as
    fl(0.7 - 0.5) and their folded squares, for which the identity of the reals is off by rounding: exact
    zero needs constants whose products CasADi folds exactly, e.g. Nb = (0.25, 1, 0.5)."""
    from sblf_tools.verify import Context

    assert Fraction(0.7 - 0.5) ** 2 != Fraction((0.7 - 0.5) ** 2)  # why the default constants are inexact
    dyadic = _eq13(Context({"constraints": {"Nc1": [0.75, 11.0, 2.5], "A0": [0.5, 10.0, 2.0]}}))
    assert dyadic["corrected"]["zero"] is True and dyadic["corrected"]["log2_error_bound"] < -400
    assert dyadic["printed"]["zero"] is False
    paper = _eq13(Context({}))
    assert paper["printed"]["zero"] is False and paper["corrected"]["zero"] is False and "note" in paper["corrected"]
