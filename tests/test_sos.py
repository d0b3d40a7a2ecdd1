"""Exact SOS prover (sblf_tools.verify.sos): certificates that re-check exactly, and no certificate for false or
non-SOS polynomials."""

from __future__ import annotations

import copy
import itertools
import json
import random
import subprocess
import sys
import time
from fractions import Fraction

import pytest

flint = pytest.importorskip("flint")
pytest.importorskip("cvxpy")

from sblf_tools.verify.sos import METHOD, check_certificate, prove_nonnegative  # noqa: E402


def gens(*names):
    return flint.fmpq_mpoly_ctx.get(names, "lex").gens()


@pytest.fixture(scope="module")
def lagrange():
    a1, a2, a3, b1, b2, b3 = gens("a1", "a2", "a3", "b1", "b2", "b3")
    p = (a1**2 + a2**2 + a3**2) * (b1**2 + b2**2 + b3**2) - (a1 * b1 + a2 * b2 + a3 * b3) ** 2
    return p, prove_nonnegative(p)


def _young_cases():
    s1, s2, d, u = gens("s1", "s2", "d", "u")
    x, = gens("x")
    uu, a, b = gens("u", "a", "b")
    return {
        "square with d >= 0": (s1**2 + d**2 * s2**2 - 2 * d * s1 * s2, (d,), ()),
        # Young: 2 s1 s2 <= s1^2/d + d s2^2 for d > 0, with u = 1/d as the equality u d = 1
        "Young with u d = 1": (u * s1**2 + d * s2**2 - 2 * s1 * s2, (d,), (u * d - 1,)),
        "1 - x^4 on 1 - x^2 >= 0": (1 - x**4, (1 - x**2,), ()),
        "u - a^2 on u = a^2 + b^2": (uu - a**2, (), (uu - a**2 - b**2,)),
    }


@pytest.fixture(scope="module")
def young():
    return {name: (case, prove_nonnegative(*case)) for name, case in _young_cases().items()}


def _fraction_eval(poly_terms, point):
    """sum c x^e at a rational point, in Fraction arithmetic (independent of FLINT)."""
    total = Fraction(0)
    for e, c in poly_terms:
        term = Fraction(c)
        for xi, ei in zip(point, e):
            term *= Fraction(xi) ** int(ei)
        total += term
    return total


def _p_terms(p):
    return [(e, Fraction(int(c.p), int(c.q))) for e, c in p.to_dict().items()]


def _det(M):
    """Determinant by Fraction Gaussian elimination."""
    M = [row[:] for row in M]
    n, det = len(M), Fraction(1)
    for c in range(n):
        piv = next((r for r in range(c, n) if M[r][c] != 0), None)
        if piv is None:
            return Fraction(0)
        if piv != c:
            M[c], M[piv], det = M[piv], M[c], -det
        det *= M[c][c]
        for r in range(c + 1, n):
            f = M[r][c] / M[c][c]
            M[r] = [x - f * y for x, y in zip(M[r], M[c])]
    return det


def _independent_check(cert, p, nonneg, zero, points=5):
    """A second computation: PSD by all principal minors >= 0, the identity at random rational points."""
    for blk in cert["blocks"]:
        G = [[Fraction(s) for s in row] for row in blk["gram"]]
        n = len(G)
        assert n <= 10, "principal-minor check is for small blocks"
        for k in range(1, n + 1):
            for idx in itertools.combinations(range(n), k):
                assert _det([[G[i][j] for j in idx] for i in idx]) >= 0
    rng = random.Random(7)
    mults = {"1": [((0,) * len(cert["variables"]), 1)], **{str(g): _p_terms(g) for g in nonneg}}
    eqs = {str(h): _p_terms(h) for h in zero}
    for _ in range(points):
        x = [Fraction(rng.randint(-40, 40), rng.randint(1, 9)) for _ in cert["variables"]]
        total = Fraction(0)
        for blk in cert["blocks"]:
            m = [_fraction_eval([(e, 1)], x) for e in blk["basis"]]
            G = [[Fraction(s) for s in row] for row in blk["gram"]]
            quad = sum(m[i] * G[i][j] * m[j] for i in range(len(m)) for j in range(len(m)))
            total += quad * _fraction_eval(mults[blk["multiplier"]], x)
        for em in cert["equality_multipliers"]:
            l_j = _fraction_eval([(e, Fraction(c)) for e, c in em["terms"]], x)
            total += l_j * _fraction_eval(eqs[em["equality"]], x)
        assert total == _fraction_eval(_p_terms(p), x)


def test_lagrange_identity_is_certified_and_rechecks_from_json(lagrange):
    p, res = lagrange
    assert res["certified"] is True and res["method"] == METHOD and "reason" not in res
    cert = json.loads(json.dumps(res))["certificate"]  # JSON-serialisable, re-checked from the JSON form
    assert cert["degree"] == 4 and cert["variables"] == ["a1", "a2", "a3", "b1", "b2", "b3"]
    assert check_certificate(cert, p)
    # the 2x2 minors a_i b_j - a_j b_i: the certificate uses only the monomials a_i b_j, i != j (Newton polytope)
    basis = [tuple(e) for blk in cert["blocks"] for e in blk["basis"]]
    assert all(sum(e[:3]) == 1 and sum(e[3:]) == 1 and e[:3] != e[3:] for e in basis)
    _independent_check(cert, p, (), ())


def test_tampered_or_foreign_certificates_are_rejected(lagrange):
    p, res = lagrange
    cert = res["certificate"]
    a1 = p.context().gens()[0]
    tampered = copy.deepcopy(cert)
    tampered["blocks"][0]["gram"][0][0] = str(Fraction(tampered["blocks"][0]["gram"][0][0]) + Fraction(1, 10**6))
    assert not check_certificate(tampered, p)
    asym = copy.deepcopy(cert)  # one off-diagonal entry changed: not symmetric
    asym["blocks"][0]["gram"][0][2] = str(Fraction(asym["blocks"][0]["gram"][0][2]) + 1)
    assert not check_certificate(asym, p)
    indefinite = copy.deepcopy(cert)  # the identity survives (a1 b2)^2 - (a1 b2)^2, PSD does not
    indefinite["blocks"].append({"multiplier": "1", "basis": [[1, 0, 0, 0, 1, 0]], "gram": [["-1"]]})
    indefinite["blocks"].append({"multiplier": "1", "basis": [[1, 0, 0, 0, 1, 0]], "gram": [["1"]]})
    assert not check_certificate(indefinite, p)
    assert not check_certificate(cert, p + a1**2 / 10**6)
    foreign = copy.deepcopy(cert)  # a multiplier the caller did not give is never trusted
    foreign["blocks"][0]["multiplier"] = "a1"
    assert not check_certificate(foreign, p)
    assert not check_certificate({"variables": cert["variables"]}, p)
    assert check_certificate(cert, p)  # the originals were not touched


@pytest.mark.parametrize("name", list(_young_cases()))
def test_young_putinar_and_equality_cases_are_certified(young, name):
    (p, nonneg, zero), res = young[name]
    assert res["certified"] is True, res.get("reason")
    cert = json.loads(json.dumps(res["certificate"]))
    assert check_certificate(cert, p, nonneg, zero)
    used = {blk["multiplier"] for blk in cert["blocks"]}
    if name == "1 - x^4 on 1 - x^2 >= 0":
        assert str(nonneg[0]) in used  # it needs the constraint: 1 - x^4 < 0 for |x| > 1
    if zero:
        assert cert["equality_multipliers"], "the equality must carry a multiplier"
        assert not check_certificate(dict(cert, equality_multipliers=[]), p, nonneg, zero)
    _independent_check(cert, p, nonneg, zero)


def test_the_constraints_are_needed():
    """Without the constraint each inequality is false: no certificate."""
    x, = gens("x")
    u, a, b = gens("u", "a", "b")
    for p in (1 - x**4, u - a**2):
        res = prove_nonnegative(p)
        assert res["certified"] is False and res["certificate"] is None and res["reason"]


@pytest.mark.parametrize("case", ["x^2 - 1", "1 - x^2 - y^2", "x on 1 - x^2 >= 0"])
def test_false_polynomials_are_never_certified(case):
    x, y = gens("x", "y")
    p, nonneg = {"x^2 - 1": (x**2 - 1, ()), "1 - x^2 - y^2": (1 - x**2 - y**2, ()),
                 "x on 1 - x^2 >= 0": (x + 0 * y, (1 - x**2,))}[case]
    res = prove_nonnegative(p, nonneg)
    assert res["certified"] is False and res["certificate"] is None
    assert "infeasible" in res["reason"] and "\n" not in res["reason"]


def test_motzkin_is_not_certified_at_degree_6_in_bounded_time():
    x, y = gens("x", "y")
    motzkin = x**4 * y**2 + x**2 * y**4 - 3 * x**2 * y**2 + 1
    t0 = time.perf_counter()
    res = prove_nonnegative(motzkin, degree=6, seconds=20.0)
    assert time.perf_counter() - t0 < 20.0
    assert res["certified"] is False and res["certificate"] is None and "degree 6" in res["reason"]
    # the same machinery does certify Motzkin * (x^2 + y^2 + 1), an SOS with singular Gram matrices
    res = prove_nonnegative(motzkin * (x**2 + y**2 + 1))
    assert res["certified"] is True, res.get("reason")
    _independent_check(res["certificate"], motzkin * (x**2 + y**2 + 1), (), ())


def test_deterministic(lagrange):
    p, res = lagrange
    assert prove_nonnegative(p)["certificate"] == res["certificate"]


def test_without_cvxpy_the_answer_is_not_certified(monkeypatch):
    x, = gens("x")
    monkeypatch.setitem(sys.modules, "cvxpy", None)  # import cvxpy now raises ImportError
    res = prove_nonnegative(x**2)
    assert res["certified"] is False and res["reason"] == "cvxpy not installed"


def test_cvxpy_is_imported_lazily():
    code = "import sys, sblf_tools.verify.sos; print('cvxpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() \
        == "False"
