"""Cybership II model, eq. (1): structure of M, C(v), D(v) and energy balance."""

import casadi as ca
import numpy as np
import pytest

from sblf_tools.model.vessel import build_cybership, custom_vessel, cybership_mass_matrix


def _fun(vessel, expr):
    return ca.Function("f", [vessel.eta, vessel.v, vessel.t], [expr])


def test_mass_matrix_from_coefficients():
    M = cybership_mass_matrix()
    np.testing.assert_allclose(M, [[25.8, 0, 0], [0, 33.8, 23.8 * 0.046], [0, 23.8 * 0.046, 2.76]], rtol=1e-15)
    assert M[1, 2] == pytest.approx(1.0948, abs=1e-12)
    assert np.linalg.eigvalsh(M).min() > 0
    assert build_cybership("m23-1.0115").M[1, 2] == 1.0115


@pytest.mark.parametrize("pset", ["skjetne2005", "m23-1.0115"])
def test_coriolis_is_skew_and_damping_dissipates(pset, rng):
    vs = build_cybership(pset)
    C = _fun(vs, vs.C)
    D = _fun(vs, vs.D)
    for _ in range(200):
        v = rng.uniform(-3, 3, 3)
        Cv = np.asarray(C(np.zeros(3), v, 0.0))
        np.testing.assert_allclose(Cv + Cv.T, 0.0, atol=1e-13)
        assert v @ np.asarray(D(np.zeros(3), v, 0.0)) @ v > 0


def test_unforced_energy_decays_at_damping_rate(rng):
    # tau = 0, d = 0, g = 0: d/dt (1/2 v^T M v) = -v^T D(v) v because v^T C(v) v = 0
    vs = build_cybership()
    tau = ca.SX.zeros(3)
    vdot = _fun(vs, vs.v_dot(tau))
    D = _fun(vs, vs.D)
    for _ in range(100):
        v = rng.uniform(-2, 2, 3)
        power = v @ vs.M @ np.asarray(vdot(np.zeros(3), v, 0.0)).ravel()
        assert power == pytest.approx(-(v @ np.asarray(D(np.zeros(3), v, 0.0)) @ v), rel=1e-12)


def test_sinusoidal_disturbance_and_custom_vessel():
    vs = build_cybership(disturbance=([1.0, 2.0, 0.5], [0.3, 0.0, 1.0], [0.0, np.pi / 2, 0.0]))
    d = np.asarray(_fun(vs, vs.d)(np.zeros(3), np.zeros(3), 2.0)).ravel()
    np.testing.assert_allclose(d, [np.sin(0.6), 2.0, 0.5 * np.sin(2.0)], rtol=1e-15)
    cv = custom_vessel(np.eye(3) * 2.0, C=lambda v: ca.SX.zeros(3, 3), D=lambda v: ca.diag(ca.fabs(v) + 1))
    out = np.asarray(_fun(cv, cv.v_dot(ca.DM([2.0, 0, 0])))(np.zeros(3), [1.0, 0, 0], 0.0)).ravel()
    np.testing.assert_allclose(out, [(2.0 - 2.0) / 2.0, 0, 0])
    with pytest.raises(ValueError, match="positive definite"):
        custom_vessel(np.diag([1.0, -1.0, 1.0]), C=lambda v: ca.SX.zeros(3, 3), D=lambda v: ca.SX.eye(3))
