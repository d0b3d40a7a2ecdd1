"""sblf certify on an adaptive law: Theorem 3.2's V with W* = 0, the weight part exact, the reduction to z-space.

Independent references: the closed form of the scalar design (V0, the level bound on z1 and W_hat, the constants of
(34)); the full closed loop's dV/dt by AD at states built on the shell {V = L} (against the reduced H_L the branch and
bound decides); dense samples of (z, W_hat) in {V <= L} for the torque bound; a wrong gamma for the identity.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from sblf_tools.certify import certify_prepared
from sblf_tools.certify.adaptive import _Shifted, chain_form
from sblf_tools.certify.intervals import evaluate
from sblf_tools.certify.problem import certificate_functions
from sblf_tools.certify.weights import frozen_design, weight_terms
from sblf_tools.design.declared import prepare_declared
from sblf_tools.util.errors import UsageError

ROOT = Path(__file__).resolve().parents[1]
SCALAR = ROOT / "designs" / "scalar.py"
NB, K1, K2, GAMMA, SIGMA = 0.2, 2.0, 4.0, 5.0, 0.01  # designs/scalar.py, variant "adaptive"
SET = {"z1_frac": 0.5, "z2_max": 0.1, "d_max": 0.1, "montecarlo_runs": 12}


@pytest.fixture(scope="module")
def prep():
    return prepare_declared(str(SCALAR), variant="adaptive")


@pytest.fixture(scope="module")
def cert(prep):
    return certify_prepared(prep, None, dict(SET))


def test_the_adaptive_scalar_certificate_matches_the_hand_calculation(cert):
    assert cert["verdict"] == "proved"
    V0 = 0.5 * math.log(1 / (1 - 0.25)) + 0.5 * 0.1**2  # the corner of the box, W_hat(0) = 0
    assert V0 <= cert["initial_level"] <= V0 * (1 + 1e-2)
    L = cert["level"]
    assert cert["z1_bound"]["x1"] == pytest.approx(NB * math.sqrt(1 - math.exp(-2 * L)), rel=1e-12)
    assert cert["W_hat_bound"]["x1"] == pytest.approx(math.sqrt(2 * GAMMA * L), rel=1e-12)
    assert cert["weights"]["rho"] == pytest.approx(2 * SIGMA * GAMMA)
    assert cert["weights"]["identity_certificate"]["zero"] is True
    # Theorem 3.2's constants at each level, by hand: alpha = min(K1 Nb^2 (1 - e^-2L)/L, K2/M, 2 sigma gamma)
    th = cert["theorem_3_2"]
    assert th["applies"] and th["levels"]
    for lev in th["levels"]:
        Lk = lev["level"]
        alpha = min(K1 * NB**2 * -math.expm1(-2 * Lk) / Lk, K2 / 1.0, 2 * SIGMA * GAMMA)
        assert lev["alpha"] == pytest.approx(alpha, rel=1e-12)
        assert lev["beta"] == pytest.approx((lev["eps_bar_norm"] + 0.1) ** 2 / (2 * K2), rel=1e-12)
        assert lev["closes"] == (cert["initial_level"] + lev["beta"] / lev["alpha"] < Lk)
    mc = cert["montecarlo"]
    assert mc["n"] == 12 and mc["inside_level"] == 12 and mc["kept"] == 12
    assert mc["max_tau_over_bound"] <= 1.0


def test_the_reduced_condition_is_dV_dt_at_states_on_the_shell(prep, cert):
    """H_L(z) = G(z) + rho (V2(z) - L) equals the full loop's dV/dt (AD, with the 16 weights) at the shell state with
    |W_hat|^2 = 2 gamma (L - V2(z)): the reduction is exact, not a bound, for one axis."""
    d = prep.loop.design
    frozen = frozen_design(d)
    L = cert["level"]
    F = certificate_functions(frozen, tuple(cert["t_range"]))
    H = _Shifted(F.shell, weight_terms(d).rho, L)
    Vfull = d.V2 + ca.sumsqr(d.W) / (2 * GAMMA)
    dc = ca.SX.sym("dc", 1)
    plant = d.plant
    x = ca.vertcat(d.eta, d.v, d.W)
    x_dot = ca.vertcat(plant.eta_dot(), plant.v_dot(d.tau) + dc, d.W_dot)  # M = 1
    Vdot = ca.jacobian(Vfull, d.t) + ca.jacobian(Vfull, x) @ x_dot
    f = ca.Function("f", [d.t, x, dc], [Vdot, d.V2])
    alpha1 = ca.Function("a", [d.t, d.eta], [d.alpha1])
    eta_d = ca.Function("e", [d.t], [ca.substitute(d.reference.eta_d, d.reference.t, d.t)])
    rng = np.random.default_rng(4)
    for _ in range(25):
        t = rng.uniform(0, 2 * math.pi)
        z1, z2, dcv = rng.uniform(-0.1, 0.1), rng.uniform(-0.4, 0.4), rng.uniform(-0.1, 0.1)
        eta = float(eta_d(t)) + z1
        v = float(alpha1(t, eta)) + z2
        V2 = 0.5 * math.log(NB**2 / (NB**2 - z1**2)) + 0.5 * z2**2
        if V2 > L:
            continue
        w = rng.normal(size=16)
        w *= math.sqrt(2 * GAMMA * (L - V2)) / np.linalg.norm(w)  # on the shell {V = L}
        full, _ = f(t, np.concatenate([[eta, v], w]), dcv)
        y = np.array([z1, z2, t, dcv])
        lo, hi = evaluate(H.value, y[:, None], y[:, None])
        assert lo[0, 0] - 1e-9 * (1 + abs(float(full))) <= float(full) <= hi[0, 0] + 1e-9 * (1 + abs(float(full)))


def test_the_torque_bound_covers_dense_samples_of_states_and_weights(prep, cert):
    d = prep.loop.design
    L = cert["level"]
    tau = ca.Function("tau", [d.t, d.eta, d.v, d.W], [d.tau])
    alpha1 = ca.Function("a", [d.t, d.eta], [d.alpha1])
    eta_d = ca.Function("e", [d.t], [ca.substitute(d.reference.eta_d, d.reference.t, d.t)])
    rng = np.random.default_rng(5)
    zb = cert["z1_bound"]["x1"]
    peak = 0.0
    for _ in range(3000):
        t, z1, z2 = rng.uniform(0, 2 * math.pi), rng.uniform(-zb, zb), rng.uniform(-0.6, 0.6)
        V2 = 0.5 * math.log(NB**2 / (NB**2 - z1**2)) + 0.5 * z2**2
        if V2 > L:
            continue
        w = rng.normal(size=16)
        w *= math.sqrt(2 * GAMMA * (L - V2)) * rng.uniform(0, 1) ** (1 / 16) / np.linalg.norm(w)
        eta = float(eta_d(t)) + z1
        peak = max(peak, abs(float(tau(t, eta, float(alpha1(t, eta)) + z2, w))))
    assert peak <= cert["tau_bound"]["x1"]
    assert cert["tau_bound"]["x1"] <= 3 * peak  # and not vacuous: within a factor 3 of the sampled peak


def test_a_wrong_gamma_fails_the_exact_weight_identity(prep):
    d = prep.loop.design
    net = d.declaration.law.network
    wrong = dataclasses.replace(d.declaration, law=dataclasses.replace(d.declaration.law, network=dataclasses.replace(
        net, gamma=(2 * GAMMA,))))
    with pytest.raises(UsageError, match="not certified exactly"):
        weight_terms(dataclasses.replace(d, declaration=wrong))


def test_the_chain_form_is_exact_for_the_scalar_law_and_refused_for_a_different_one(prep):
    frozen = frozen_design(prep.loop.design)
    assert chain_form(frozen)["zero"] is True
    # the same law with a tau the chain does not describe (an extra 0.1 z2): the exact test says not zero
    other = dataclasses.replace(frozen, tau=frozen.tau + 0.1 * frozen.z2)
    assert chain_form(other).get("zero") is False
