"""2-link planar arm (manipulator.py) against an independent Lagrangian derivation written here.

The test builds T and U from its own forward kinematics of the centres of mass (Kelly et al.'s
convention: q1 from the downward vertical, q2 relative to link 1) and differentiates them with
CasADi; the module's M, C, g are closed forms. Agreement at random points checks both.
"""

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from sblf_tools.model.manipulator import KELLY_2005, TwoLinkParameters, two_link_terms
from sblf_tools.util.errors import UsageError

NO_FRICTION = replace(KELLY_2005, fv1=0.0, fv2=0.0, fc1=0.0, fc2=0.0)
# A second, made-up parameter set (not physical data) so that no check passes by a coincidence of the
# Kelly numbers (e.g. lc2 small against l1).
OTHER = TwoLinkParameters(m1=1.3, m2=0.7, l1=0.8, l2=0.6, lc1=0.35, lc2=0.4, I1=0.05, I2=0.02, g=9.81,
                          fv1=0.3, fv2=0.1, fc1=0.5, fc2=0.2, coulomb_eps=0.05)
PARAMS = [KELLY_2005, OTHER]
IDS = ["kelly2005", "other"]


def _symbols():
    return ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("qdd", 2), ca.SX.sym("tau", 2)


def _energies(q, qd, p):
    """T, U from the centre-of-mass kinematics, independent of the module's closed forms."""
    q1, q12 = q[0], q[0] + q[1]
    pc1 = ca.vertcat(p.lc1 * ca.sin(q1), -p.lc1 * ca.cos(q1))
    pc2 = ca.vertcat(p.l1 * ca.sin(q1) + p.lc2 * ca.sin(q12), -p.l1 * ca.cos(q1) - p.lc2 * ca.cos(q12))
    v1, v2 = ca.jtimes(pc1, q, qd), ca.jtimes(pc2, q, qd)
    w1, w2 = qd[0], qd[0] + qd[1]  # absolute angular velocities of the links
    T = 0.5 * (p.m1 * ca.dot(v1, v1) + p.m2 * ca.dot(v2, v2) + p.I1 * w1**2 + p.I2 * w2**2)
    U = p.g * (p.m1 * pc1[1] + p.m2 * pc2[1])
    return T, U


def _points(rng, n):
    return (rng.uniform(-np.pi, np.pi, (n, 2)), rng.uniform(-3, 3, (n, 2)), rng.uniform(-10, 10, (n, 2)),
            rng.uniform(-50, 50, (n, 2)))


@pytest.mark.parametrize("p", PARAMS, ids=IDS)
def test_terms_match_lagrange_equations(p, rng):
    # (a) d/dt dT/dqd - dT/dq + dU/dq = M qdd + C qd + g, with d/dt by the chain rule.
    q, qd, qdd, _ = _symbols()
    T, U = _energies(q, qd, p)
    dT_dqd = ca.gradient(T, qd)
    lagrange = ca.jtimes(dT_dqd, q, qd) + ca.jtimes(dT_dqd, qd, qdd) - ca.gradient(T, q) + ca.gradient(U, q)
    m = two_link_terms(q, qd, p)
    f = ca.Function("f", [q, qd, qdd], [lagrange, m.M @ qdd + m.C @ qd + m.g, ca.hessian(T, qd)[0], m.M,
                                        ca.gradient(U, q), m.g])
    for qv, qdv, qddv, _ in zip(*_points(rng, 300)):
        lag, mod, M_lag, M_mod, g_lag, g_mod = (np.asarray(x) for x in f(qv, qdv, qddv))
        np.testing.assert_allclose(mod, lag, rtol=1e-12, atol=1e-12 * np.abs(lag).max())
        np.testing.assert_allclose(M_mod, M_lag, rtol=1e-12, atol=0)
        np.testing.assert_allclose(g_mod, g_lag, rtol=1e-12, atol=1e-12 * np.abs(g_lag).max())


@pytest.mark.parametrize("p", PARAMS, ids=IDS)
def test_inertia_spd_and_textbook_closed_form(p, rng):
    # (b) M = M^T > 0 and the textbook entries (Kelly et al. 2005, Ch. 5), typed in by hand here.
    q, qd, _, _ = _symbols()
    m = two_link_terms(q, qd, p)
    f = ca.Function("f", [q, qd], [m.M, m.g, m.friction, m.n, m.C @ qd + m.g + m.friction])
    for qv, qdv, _, _ in zip(*_points(rng, 300)):
        M, g, fr, n, n_parts = (np.asarray(x) for x in f(qv, qdv))
        c2 = np.cos(qv[1])
        M11 = p.m1 * p.lc1**2 + p.m2 * (p.l1**2 + p.lc2**2 + 2 * p.l1 * p.lc2 * c2) + p.I1 + p.I2
        M12 = p.m2 * (p.lc2**2 + p.l1 * p.lc2 * c2) + p.I2
        M22 = p.m2 * p.lc2**2 + p.I2
        np.testing.assert_allclose(M, [[M11, M12], [M12, M22]], rtol=1e-14)
        assert np.array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0
        s1, s12 = np.sin(qv[0]), np.sin(qv[0] + qv[1])
        g_book = [(p.m1 * p.lc1 + p.m2 * p.l1) * p.g * s1 + p.m2 * p.lc2 * p.g * s12, p.m2 * p.lc2 * p.g * s12]
        np.testing.assert_allclose(g.ravel(), g_book, rtol=1e-13, atol=1e-13)
        fv, fc = np.array([p.fv1, p.fv2]), np.array([p.fc1, p.fc2])
        np.testing.assert_allclose(fr.ravel(), fv * qdv + fc * np.tanh(qdv / p.coulomb_eps), rtol=1e-14)
        np.testing.assert_allclose(n, n_parts, rtol=1e-15)


def test_kelly_values_and_gravity_sign():
    p = KELLY_2005
    assert (p.m1, p.m2, p.l1, p.lc1, p.lc2, p.I1, p.I2) == (23.902, 3.880, 0.45, 0.091, 0.048, 1.266, 0.093)
    assert (p.fv1, p.fv2, p.fc1, p.fc2, p.g) == (2.288, 0.175, 7.17, 1.734, 9.81)
    q, qd, _, _ = _symbols()
    g = ca.Function("g", [q], [two_link_terms(q, qd).g])
    np.testing.assert_allclose(np.asarray(g([0.0, 0.0])).ravel(), 0.0, atol=1e-15)  # hanging down: equilibrium
    # link 1 horizontal (q1 = pi/2), link 2 along it: the full static moment about joint 1
    expected = (p.m1 * p.lc1 + p.m2 * (p.l1 + p.lc2)) * p.g
    assert float(g([np.pi / 2, 0.0])[0]) == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize("p", PARAMS, ids=IDS)
def test_mdot_minus_2c_is_skew(p, rng):
    # (c) N = Mdot - 2C with Mdot = dM/dq qd by AD; N + N^T = 0 (the Christoffel C), to 1e-12.
    q, qd, _, _ = _symbols()
    m = two_link_terms(q, qd, p)
    Mdot = ca.jacobian(ca.vec(m.M), q) @ qd
    Mdot = ca.reshape(Mdot, 2, 2)
    h = p.m2 * p.l1 * p.lc2 * ca.sin(q[1])
    # Another factorisation with the same C qd (common in the literature), but not skew: the test must see it.
    C_alt = ca.vertcat(ca.horzcat(-2 * h * qd[1], -h * qd[1]), ca.horzcat(h * qd[0], 0))
    f = ca.Function("f", [q, qd], [Mdot - 2 * m.C, Mdot - 2 * C_alt, m.C @ qd - C_alt @ qd])
    alt_max = 0.0
    for qv, qdv, _, _ in zip(*_points(rng, 300)):
        N, N_alt, diff = (np.asarray(x) for x in f(qv, qdv))
        scale = max(np.abs(N).max(), 1.0)
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-12 * scale)
        np.testing.assert_allclose(diff, 0.0, atol=1e-12 * scale)
        alt_max = max(alt_max, np.abs(N_alt + N_alt.T).max() / scale)
    assert alt_max > 1e-3


def _rk4_energy_drift(p, dt, t_end, x0):
    q, qd, _, _ = _symbols()
    m = two_link_terms(q, qd, p)
    x = ca.vertcat(q, qd)
    rhs = ca.Function("rhs", [x], [ca.vertcat(qd, ca.solve(m.M, -m.n))])
    k1 = rhs(x)
    k2 = rhs(x + dt / 2 * k1)
    k3 = rhs(x + dt / 2 * k2)
    k4 = rhs(x + dt * k3)
    step = ca.Function("step", [x], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    n = int(round(t_end / dt))
    xs = np.asarray(step.mapaccum(n)(x0))  # states after each of the n steps
    T, U = _energies(q, qd, p)
    E = ca.Function("E", [x], [T + U]).map(n)
    e0 = float(ca.Function("E0", [x], [T + U])(x0))
    return np.abs(np.asarray(E(xs)).ravel() - e0).max(), e0


@pytest.mark.parametrize("p", [NO_FRICTION, replace(OTHER, fv1=0.0, fv2=0.0, fc1=0.0, fc2=0.0)], ids=IDS)
def test_energy_conserved_without_friction(p):
    # (d) tau = 0, no friction: T + U constant. RK4 over 1 s from a swinging start; the max drift is
    # below 1e-9 of the energy above rest at dt = 1e-3 (measured: 1.2e-12 Kelly, 4.4e-10 other) and falls ~dt^4
    # (measured ratio ~15.5 per halving; asserted > 12).
    x0 = [1.2, -0.8, 2.0, -3.0]
    q, qd, _, _ = _symbols()
    T, U = _energies(q, qd, p)
    e_rest = float(ca.Function("U", [q], [U])([0.0, 0.0]))
    drifts = []
    for dt in (4e-3, 2e-3, 1e-3):
        drift, e0 = _rk4_energy_drift(p, dt, 1.0, x0)
        drifts.append(drift / (e0 - e_rest))
    assert drifts[-1] < 1e-9
    assert drifts[0] / drifts[1] > 12 and drifts[1] / drifts[2] > 12


@pytest.mark.parametrize("p", PARAMS, ids=IDS)
def test_power_balance_with_friction(p, rng):
    # (e) along M qdd = tau - n: d/dt (T + U) = qd^T (tau - friction), by AD, to 1e-12.
    q, qd, _, tau = _symbols()
    m = two_link_terms(q, qd, p)
    T, U = _energies(q, qd, p)
    E = T + U
    qdd = ca.solve(m.M, tau - m.n)
    Edot = ca.jtimes(E, q, qd) + ca.jtimes(E, qd, qdd)
    supplied = ca.dot(qd, tau - m.friction)
    f = ca.Function("f", [q, qd, tau], [Edot, supplied, ca.dot(qd, m.friction), ca.dot(qd, tau)])
    for qv, qdv, _, tv in zip(*_points(rng, 300)):
        edot, sup, loss, inflow = (float(x) for x in f(qv, qdv, tv))
        assert edot == pytest.approx(sup, rel=1e-12, abs=1e-12 * max(abs(loss), abs(inflow)))
        assert loss >= 0.0


def test_rejects_bad_inputs():
    q, qd, _, _ = _symbols()
    with pytest.raises(UsageError, match="shape"):
        two_link_terms(ca.SX.sym("q", 3), qd)
    with pytest.raises(UsageError, match="TwoLinkParameters"):
        two_link_terms(q, qd, {"m1": 1.0})
    # expressions of the caller's symbols are accepted (e.g. q = q_d + z1 in a backstepping design)
    z = ca.SX.sym("z", 2)
    assert ca.depends_on(two_link_terms(z + 1.0, 2 * z).n, z)
