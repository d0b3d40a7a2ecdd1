"""alpha1_dot (exact, by the chain rule) against finite differences and a hand derivation."""

import numpy as np
import pytest

from sblf_tools.model.reference import paper_reference_closed_form
from sblf_tools.paper.preparation import prepare
from sblf_tools.run import run

K1_FULL = [[1.3, 0.2, -0.1], [0.2, 0.9, 0.05], [-0.1, 0.05, 1.1]]  # SPD, not diagonal: catches index slips


def _hand_alpha1_and_dot(law, variant, Nb, K1, eta, v, t):
    """Independent derivation of alpha1 (12) and its time derivative, by hand, in numpy."""
    eta_d, eta_d_dot, eta_d_ddot = (a[:, 0] for a in paper_reference_closed_form(np.array([t])))
    psi = eta[2]
    c, s = np.cos(psi), np.sin(psi)
    J = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    dJT = np.array([[-s, c, 0], [-c, -s, 0], [0, 0, 0]])  # d(J^T)/d(psi)
    z1 = eta - eta_d
    z1_dot = J @ v - eta_d_dot
    Kz, Kz_dot = K1 @ z1, K1 @ z1_dot
    if law.startswith("quad"):
        w = -Kz + eta_d_dot
        w_dot = -Kz_dot + eta_d_ddot
    elif variant == "printed":
        fac = Nb @ Nb - z1 @ z1
        w = -fac * Kz + eta_d_dot
        w_dot = 2 * (z1 @ z1_dot) * Kz - fac * Kz_dot + eta_d_ddot
    else:
        lam = Nb**2 - z1**2
        w = -lam * Kz + eta_d_dot
        w_dot = 2 * z1 * z1_dot * Kz - lam * Kz_dot + eta_d_ddot
    return J.T @ w, v[2] * dJT @ w + J.T @ w_dot


@pytest.mark.parametrize("law,variant", [("sblf-ideal", "printed"), ("sblf-ideal", "corrected"), ("quad-ideal", "printed")])
def test_alpha1_dot_matches_hand_derivation_at_random_points(law, variant, rng):
    prep = prepare({"gains": {"K1": K1_FULL}}, law, variant)
    fns = prep.loop.named_functions()
    Nb = prep.scenario.Nb
    worst = 0.0
    for _ in range(300):
        t = rng.uniform(0, 100)
        eta_d = paper_reference_closed_form(np.array([t]))[0][:, 0]
        eta = eta_d + rng.uniform(-0.999, 0.999, 3) * Nb
        v = rng.uniform(-5, 5, 3)
        a_hand, ad_hand = _hand_alpha1_and_dot(law, variant, Nb, np.array(K1_FULL), eta, v, t)
        a = np.asarray(fns["sblf_alpha1"](t, eta)).ravel()
        ad = np.asarray(fns["sblf_alpha1_dot"](t, eta, v)).ravel()
        np.testing.assert_allclose(a, a_hand, rtol=0, atol=1e-12 * max(1, np.abs(a_hand).max()))
        worst = max(worst, np.abs(ad - ad_hand).max() / max(1.0, np.abs(ad_hand).max()))
    assert worst <= 1e-12, worst


@pytest.mark.parametrize("variant", ["printed", "corrected"])
def test_alpha1_dot_matches_central_differences_along_trajectory(variant):
    # sblf-nn under the paper's parameters moves fast (v up to several m/s) for the first 0.8 s:
    # a demanding trajectory. Central differences of alpha1(t) have error ~ dt^2/6 |alpha1'''|.
    dt = 1e-3
    prep = prepare({"gains": {"K1": K1_FULL}, "sim": {"t_final": 0.8, "dt": dt, "store_every": 1}}, "sblf-nn", variant)
    result, _ = run(prep, backend="casadi")
    assert result.status == "completed"
    a = result.arrays["alpha1"]
    ad = result.arrays["alpha1_dot"]
    fd = (a[2:] - a[:-2]) / (2 * dt)
    scale = np.abs(ad).max()
    err = np.abs(fd - ad[1:-1]).max()
    # measured: err ~ 3e-5 * scale; dropping the eta_d_ddot term alone would give ~ 12 rad/s^2 ~ scale
    assert err <= 1e-4 * scale, (err, scale)
