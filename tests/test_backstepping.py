"""Pieces of the laws: the Moore-Penrose term of (20) and the coupling terms of (18)."""

import casadi as ca
import numpy as np

from sblf_tools.design.derive import pinv_exact, pinv_row
from sblf_tools.model.vessel import rotation
from sblf_tools.paper.declaration import coupling_expr


def _fn(expr_builder):
    z = ca.SX.sym("z", 3)
    return ca.Function("f", [z], [expr_builder(z)])


def test_exact_pinv_matches_numpy_and_is_zero_at_zero(rng):
    f = _fn(pinv_exact)
    assert np.array_equal(np.asarray(f(np.zeros(3))).ravel(), np.zeros(3))
    for _ in range(200):
        z = rng.normal(size=3) * 10.0 ** rng.uniform(-6, 3)
        got = np.asarray(f(z)).ravel()
        np.testing.assert_allclose(got, np.linalg.pinv(z[None, :]).ravel(), rtol=1e-13)
        assert abs(z @ got - 1.0) < 1e-14  # eq. (25)


def test_regularised_pinv_error_bound(rng):
    delta = 1e-6
    f_reg = _fn(lambda z: pinv_row(z, "regularised", delta))
    f_ex = _fn(pinv_exact)
    for _ in range(200):
        z = rng.normal(size=3) * 10.0 ** rng.uniform(-4, 2)
        reg, ex = np.asarray(f_reg(z)).ravel(), np.asarray(f_ex(z)).ravel()
        n2 = z @ z
        # z/(n2 + delta) = z/n2 * n2/(n2 + delta): relative error delta/(n2 + delta), i.e. < 1e-6/|z2|^2
        np.testing.assert_allclose(reg, ex * (n2 / (n2 + delta)), rtol=1e-14)
        assert np.linalg.norm(ex - reg) <= (delta / n2 + 4e-16) * np.linalg.norm(ex)


def test_printed_coupling_equals_corrected_only_without_rotation(rng):
    psi = ca.SX.sym("psi")
    z1 = ca.SX.sym("z1", 3)
    Nb = ca.DM([0.2, 1.0, np.pi / 4])
    J = rotation(psi)
    f = ca.Function("c", [psi, z1], [coupling_expr("sblf-nn", "printed", J, z1, Nb),
                                     coupling_expr("sblf-nn", "corrected", J, z1, Nb)])
    z = np.array([0.1, -0.5, 0.3])
    a, b = (np.asarray(v).ravel() for v in f(0.0, z))
    np.testing.assert_allclose(a, b, rtol=1e-15)
    a, b = (np.asarray(v).ravel() for v in f(0.7, z))
    lam = np.asarray(Nb).ravel() ** 2 - z**2
    c, s = np.cos(0.7), np.sin(0.7)
    JT = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(a, (JT @ z) / lam, rtol=1e-14)  # Lambda^-1 J^T z1, eq. (18) as printed
    np.testing.assert_allclose(b, JT @ (z / lam), rtol=1e-14)  # J^T Lambda^-1 z1, corrected
    assert np.abs(a - b).max() > 1.0
