"""The adaptive NN law, eqs. (20)-(25): tau of (20), update (21), V2 of (23) and its derivative (24).

Symbols: W_hat (the design's W), the unknown ideal weights W* (a domain variable, |W*_ij| <= 10), W~ = W_hat - W*,
epsilon := f_model - W*^T S(Z) (eq. (22), the part of the unknown dynamics the ideal weights miss; the print
reads "W_hat^T S = W*^T S + eps ~ f", we take the standard reading f = W*^T S + eps), Gamma_i = gamma_i I,
and sigma_i of (24)/(31) is the varsigma_i of (21). (z2^T)^dagger is the Moore-Penrose inverse, as printed
(pinv.mode = "exact" for these claims whatever the scenario says; eq25-impl checks the configured one).

Claims:

- eq21       the update law (21) cancels the NN term: z2^T W~^T S + sum_i W~_i^T Gamma_i^-1 W_hat_i_dot
             = -sum_i varsigma_i W~_i^T W_hat_i.
- eq24       V2_dot of (23) along the closed loop of (1) under (20)-(21) equals the printed (24).
             Printed fails (the -3 of (13) and the uncancelled coupling); corrected: coefficient 1 under the
             corrected laws.
- eq25       z2^T (z2^T)^dagger = 0 at z2 = 0, 1 otherwise (Moore-Penrose): holds.
- eq25-impl  the same for the configured (z2^T)^dagger (default regularised z2/(|z2|^2 + delta)): fails next to
             z2 = 0, where it is |z2|^2/(|z2|^2 + delta) < 1.
"""

from __future__ import annotations

import casadi as ca

from sblf_tools.design.derive import pinv_row
from sblf_tools.verify import (
    Along,
    Claim,
    Domain,
    Pin,
    Shell,
    Var,
    augmented_v2,
    derivative_magnitude,
    near_zero,
    nn_error,
    time_derivative,
    tracking_domain,
    weight_blocks,
)

W_STAR_MAX = 10.0


def nn_domain(d):
    """Tracking domain of the NN design plus the unknown ideal weights W* (same layout as W_hat)."""
    dom = tracking_domain(d)
    ws = Var.new("W_star", d.W.shape[0], -W_STAR_MAX, W_STAR_MAX, typical=(-1.0, 1.0))
    pins = [Pin("W~=0", {"W_star": 0.0, "W_hat": 0.0})]
    return dom.with_(extra_vars=[ws], extra_pins=pins), ws


def claims(ctx):
    out = []
    sc0 = ctx.scenario
    gamma, sigma = sc0.gamma, sc0.sigma
    for variant in ("printed", "corrected"):
        d = ctx.design("sblf-nn", variant, pinv_mode="exact")
        sc = ctx.design_scenario(d)
        dom, ws = nn_domain(d)
        W_star = ws.symbol
        K1, K2 = ca.DM(d.K1), ca.DM(d.K2)
        Nb = ca.DM(d.Nb)
        z1, z2 = d.z1, d.z2
        Wh = weight_blocks(d, d.W)
        Wt = weight_blocks(d, d.W - W_star)
        Whd = weight_blocks(d, d.W_dot)
        S = d.S
        S_j = [S[: n] for n in d.rbf.nodes]
        sig_term = [sigma[i] * ca.dot(Wt[i], Wh[i]) for i in range(3)]
        along = Along(d, sc, fixed={"W_star": 0.0}, note="W* = 0 along the trajectory (any constant W* gives the same V_dot check)")
        if variant == "printed":
            lhs21 = sum(z2[i] * ca.dot(Wt[i], S_j[i]) + ca.dot(Wt[i], Whd[i]) / gamma[i] for i in range(3))
            rhs21 = -sum(sig_term)
            scale21 = sum(ca.fabs(z2[i]) * ca.fabs(Wt[i]).T @ S_j[i] + ca.fabs(Wt[i]).T @ ca.fabs(Whd[i]) / gamma[i]
                          for i in range(3)) + sum(ca.fabs(t) for t in sig_term)
            out.append(Claim(
                "eq21",
                r"z_2^T \tilde W^T S(Z) + \sum_i \tilde W_i^T \Gamma_i^{-1}\dot{\hat W}_i = -\sum_i \varsigma_i \tilde W_i^T \hat W_i"
                r"\ \text{under (21)}",
                lhs21, rhs21, dom, title="the update law (21) cancels the weight-error term", scale=scale21,
                along=along,
            ))
        V2 = augmented_v2(d, W_star, gamma)
        x_dot_v = d.vessel.v_dot(d.tau)
        V2_dot = time_derivative(V2, d, v_dot=x_dot_v, W_dot=d.W_dot)
        eps = nn_error(d, W_star)
        s = ca.dot(z2, d.pinv)  # z2^T (z2^T)^dagger
        z1Kz1 = ca.dot(z1, K1 @ z1)
        den = Nb**2 - z1**2
        pinv_terms = [Nb[i] ** 2 * s * z1Kz1 / den[i] for i in range(3)]
        coeff = 3.0 if variant == "printed" else 1.0
        rhs24 = -coeff * z1Kz1 - ca.dot(z2, K2 @ z2) - sum(pinv_terms) - ca.dot(z2, eps) - sum(sig_term)
        scale24 = (derivative_magnitude(V2, d, v_dot=x_dot_v, W_dot=d.W_dot) + coeff * ca.fabs(z1Kz1)
                   + ca.fabs(ca.dot(z2, K2 @ z2)) + sum(ca.fabs(t) for t in pinv_terms)
                   + ca.fabs(z2).T @ (ca.fabs(d.f_model) + ca.fabs(eps)) + sum(ca.fabs(t) for t in sig_term))
        out.append(Claim(
            "eq24",
            (r"\dot V_2 = -3 z_1^T K_1 z_1 - z_2^T K_2 z_2 - \sum_i \frac{N_{b_1}^T I_i N_{b_1} z_2^T (z_2^T)^\dagger "
             r"z_1^T K_1 z_1}{N_{b_1}^T I_i N_{b_1} - z_1^T I_i z_1} - z_2^T \varepsilon(Z) - \sum_i \sigma_i \tilde W_i^T "
             r"\hat W_i\ \text{under (20)-(21)}") if variant == "printed" else
            (r"\dot V_2 = -z_1^T K_1 z_1 - z_2^T K_2 z_2 - \sum_i \frac{N_{b_1,i}^2 z_2^T (z_2^T)^\dagger "
             r"z_1^T K_1 z_1}{N_{b_1,i}^2 - z_{1,i}^2} - z_2^T \varepsilon(Z) - \sum_i \varsigma_i \tilde W_i^T "
             r"\hat W_i\ \text{under the corrected (12), (20)}"),
            V2_dot, rhs24, dom, variant=variant, title="V2_dot of (23) along the closed loop of the adaptive law",
            scale=scale24,
            notes="" if variant == "printed" else
            "corrected laws: alpha1 with Lambda = diag(Nb_i^2 - z1_i^2), coupling J^T Lambda^-1 z1 in (20)",
            along=Along(d, sc, V=V2, fixed={"W_star": 0.0}, note="W* = 0 along the trajectory"),
        ))
    # (25): Moore-Penrose, and the configured pseudo-inverse
    z2v = Var.new("z2", 3, -100.0, 100.0, typical=(-5.0, 5.0), unit="m/s, m/s, rad/s")
    dom25 = Domain([z2v], shells=[Shell("z2~0", {"z2": near_zero((1e-12, 1e-2))})], pins=[Pin("z2=0", {"z2": 0.0}, n=1)])
    n2 = ca.dot(z2v.symbol, z2v.symbol)
    rhs25 = ca.if_else(n2 > 0, 1.0, 0.0)
    out.append(Claim(
        "eq25", r"z_2^T (z_2^T)^\dagger = \begin{cases} 0 & z_2 = 0 \\ 1 & \text{otherwise}\end{cases}",
        ca.dot(z2v.symbol, pinv_row(z2v.symbol, "exact", 0.0)), rhs25, dom25,
        title="the Moore-Penrose inverse of the row z2^T", scale=1.0,
    ))
    mode, delta = sc0.pinv_mode, sc0.pinv_delta
    out.append(Claim(
        "eq25-impl",
        r"z_2^T (z_2^T)^\dagger_{\rm configured} = \begin{cases} 0 & z_2 = 0 \\ 1 & \text{otherwise}\end{cases}",
        ca.dot(z2v.symbol, pinv_row(z2v.symbol, mode, delta)), rhs25, dom25,
        title=f"(25) for the configured pseudo-inverse (pinv.mode = {mode}, delta = {delta:g})", scale=1.0,
        notes="regularised: z2^T z2/(|z2|^2 + delta) < 1 for z2 != 0, so (25) and every bound that uses it "
              "(27), (29), (30), (34) hold only where |z2|^2 >> delta" if mode == "regularised" else "",
    ))
    return out
