"""eq. (35) derivatives and the barrier functions (2), (3), (8)."""

import casadi as ca
import numpy as np
import pytest

from sblf_tools.model.barrier import ablf_scalar, quadratic_v1, sblf_scalar, sblf_v1
from sblf_tools.model.reference import paper_reference, paper_reference_closed_form, reference_from_expr


def test_eq35_ad_derivatives_match_hand_derivation(rng):
    t = ca.SX.sym("t")
    f = paper_reference(t).function()
    ts = rng.uniform(0.0, 200.0, 500)
    got = [np.asarray(x) for x in f.map(ts.size)(ts[None, :])]
    want = paper_reference_closed_form(ts)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-12 * max(1.0, np.abs(w).max()))


def test_custom_reference_rejects_bad_shape_and_free_symbols():
    t = ca.SX.sym("t")
    with pytest.raises(ValueError, match="3x1"):
        reference_from_expr(t, ca.vertcat(t, t))
    a = ca.SX.sym("a")
    with pytest.raises(ValueError, match="free symbols"):
        reference_from_expr(t, ca.vertcat(t, a, t))


def test_custom_reference_second_derivative_is_exact():
    t = ca.SX.sym("t")
    ref = reference_from_expr(t, ca.vertcat(t**3, ca.exp(2 * t), ca.sin(t) * t))
    f = ref.function()
    tv = 0.7
    _, d1, d2 = (np.asarray(v).ravel() for v in f(tv))
    np.testing.assert_allclose(d1, [3 * tv**2, 2 * np.exp(2 * tv), np.cos(tv) * tv + np.sin(tv)], rtol=1e-14)
    np.testing.assert_allclose(d2, [6 * tv, 4 * np.exp(2 * tv), -np.sin(tv) * tv + 2 * np.cos(tv)], rtol=1e-14)


def _num(expr_fn, *vals):
    syms = [ca.SX.sym(f"s{i}", np.size(v)) for i, v in enumerate(vals)]
    f = ca.Function("f", syms, [expr_fn(*syms)])
    return np.asarray(f(*vals)).ravel()


def test_sblf_blows_up_at_barrier_and_is_undefined_beyond():
    Nb = 0.2
    eps = np.array([1e-2, 1e-4, 1e-6, 1e-8, 1e-10])
    x = Nb * (1 - eps)
    V = np.array([_num(lambda s: sblf_scalar(s, Nb), xi)[0] for xi in x])
    assert np.all(np.diff(V) > 0)
    # V = -log(1 - (1-eps)^2) = -log(eps (2 - eps)) exactly
    np.testing.assert_allclose(V, -np.log(eps * (2 - eps)), rtol=1e-6)
    assert V[-1] > 20
    assert _num(lambda s: sblf_scalar(s, Nb), Nb)[0] == np.inf
    assert np.isnan(_num(lambda s: sblf_scalar(s, Nb), 1.01 * Nb)[0])


def test_sblf_v1_matches_taylor_expansion_near_zero(rng):
    Nb = np.array([0.2, 1.0, np.pi / 4])
    for scale in (1e-2, 1e-4, 1e-8):
        z = rng.uniform(-1, 1, 3) * Nb * scale
        u = (z / Nb) ** 2
        V = _num(lambda s: sblf_v1(s, ca.DM(Nb)), z)[0]
        taylor = 0.5 * np.sum(u + u**2 / 2 + u**3 / 3)
        assert abs(V - taylor) <= 0.5 * np.sum(u**4) + 1e-16 * taylor
        # log1p keeps full relative accuracy where the naive log would cancel
        assert abs(V - taylor) <= 1e-14 * taylor


def test_ablf_reduces_to_sblf_pieces_and_quadratic():
    Na, Nb = 0.5, 0.2
    for x in (0.1, -0.3, 0.0):
        got = _num(lambda s: ablf_scalar(s, Na, Nb, p=1), x)[0]
        bound = Nb if x > 0 else Na
        want = 0.5 * np.log(bound**2 / (bound**2 - x**2))
        assert got == pytest.approx(want, rel=1e-14, abs=1e-300)
    assert _num(lambda s: quadratic_v1(s), np.array([3.0, 4.0, 0.0]))[0] == pytest.approx(12.5, rel=1e-15)
