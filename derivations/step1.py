"""Step 1 of the backstepping design, eqs. (8)-(13): the SBLF V1, its derivative, z1_dot, alpha1.

Claims (as printed, and corrected where the print fails):

- eq10     V1_dot = sum_i z1^T I_i z1_dot / (Nb^T I_i Nb - z1^T I_i z1)            (gradient of (8))
- eq11     z1_dot = J(eta)(z2 + alpha1) - eta_d_dot
- eq12-jjt J J^T = I (used to choose (12))
- eq13     V1_dot = -3 z1^T K1 z1 + sum_i z1^T I_i J z2 / (...) under alpha1 of (12).
           Printed fails: with the scalar factor (Nb^T Nb - z1^T z1) of (12) the first term is
           -(Nb^T Nb - z1^T z1) sum_i z1_i (K1 z1)_i / (Nb_i^2 - z1_i^2), not -3 z1^T K1 z1.
           Corrected: alpha1 with Lambda = diag(Nb_i^2 - z1_i^2) (backstepping.alpha1_expr "corrected")
           gives V1_dot = -z1^T K1 z1 + z1^T Lambda^-1 J z2 exactly (coefficient 1, not 3).

Every side is built from the package's own objects: the design's V1 (barrier.sblf_v1), z1, z2, alpha1,
the vessel's J(eta) and eta_dot = J v, the reference's eta_d_dot. Time derivatives are taken by AD
along the vessel (verify.time_derivative), never by hand.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from sblf_tools.verify import Along, Claim, derivative_magnitude, time_derivative, tracking_domain

AXES = ("x", "y", "psi")


def _I(i: int) -> ca.DM:
    """I_x, I_y, I_psi of eq. (9)."""
    e = np.zeros((3, 3))
    e[i, i] = 1.0
    return ca.DM(e)


def _axis_den(design, i):
    """N_b1^T I_i N_b1 - z1^T I_i z1, the denominators of (9)-(13)."""
    Nb = ca.DM(design.Nb)
    return ca.dot(Nb, _I(i) @ Nb) - ca.dot(design.z1, _I(i) @ design.z1)


def coupling_13(design):
    """The coupling term of (13): sum_i z1^T I_i J(eta) z2 / (N_b1^T I_i N_b1 - z1^T I_i z1) (list of terms)."""
    J, z1, z2 = design.vessel.J, design.z1, design.z2
    return [ca.dot(z1, _I(i) @ J @ z2) / _axis_den(design, i) for i in range(3)]


def _abs_sum(terms):
    return sum(ca.fabs(t) for t in terms)


def claims(ctx):
    out = []
    for variant in ("printed", "corrected"):
        d = ctx.design("sblf-ideal", variant)
        sc = ctx.design_scenario(d)
        dom = tracking_domain(d)
        K1 = ca.DM(d.K1)
        z1, z2 = d.z1, d.z2
        V1_dot = time_derivative(d.V1, d)  # V1 depends on eta and t only
        V1_dot_mag = derivative_magnitude(d.V1, d)
        z1_dot = time_derivative(z1, d)
        if variant == "printed":
            # (10): the gradient of (8) contracted with the true z1_dot
            terms10 = [ca.dot(z1, _I(i) @ z1_dot) / _axis_den(d, i) for i in range(3)]
            out.append(Claim(
                "eq10",
                r"\dot V_1 = \sum_{i\in\{x,y,\psi\}} \frac{z_1^T I_i \dot z_1}{N_{b_1}^T I_i N_{b_1} - z_1^T I_i z_1}",
                V1_dot, sum(terms10), dom, kind="identity", variant="printed",
                title="time derivative of the SBLF (8)/(9)",
                scale=V1_dot_mag + _abs_sum(terms10),
                along=Along(d, sc, V=d.V1),
            ))
            rhs11 = d.vessel.J @ (z2 + d.alpha1) - d.reference.eta_d_dot
            out.append(Claim(
                "eq11", r"\dot z_1 = J(\eta)(z_2 + \alpha_1) - \dot\eta_d", z1_dot, rhs11, dom,
                kind="definition", title="derivative of z1 = eta - eta_d (with v = z2 + alpha1: a definition)",
                scale=ca.fabs(z1_dot) + ca.fabs(d.vessel.J @ d.v) + ca.fabs(d.reference.eta_d_dot),
            ))
            J = d.vessel.J
            out.append(Claim(
                "eq12-jjt", r"J(\eta) J(\eta)^T = I", J @ J.T, ca.DM.eye(3), dom, kind="identity",
                title="orthogonality of J used to choose alpha1 (12)", scale=1.0,
            ))
        coeff = 3.0 if variant == "printed" else 1.0
        cpl = coupling_13(d)
        rhs13 = -coeff * ca.dot(z1, K1 @ z1) + sum(cpl)
        stmt = (r"\dot V_1 = -3 z_1^T K_1 z_1 + \sum_i \frac{z_1^T I_i J(\eta) z_2}{N_{b_1}^T I_i N_{b_1} - z_1^T I_i z_1}"
                r"\ \text{under } \alpha_1 = J^T[-(N_{b_1}^T N_{b_1} - z_1^T z_1) K_1 z_1 + \dot\eta_d]"
                if variant == "printed" else
                r"\dot V_1 = -z_1^T K_1 z_1 + z_1^T \Lambda^{-1} J(\eta) z_2\ \text{under } "
                r"\alpha_1 = J^T[-\Lambda K_1 z_1 + \dot\eta_d],\ \Lambda = \mathrm{diag}(N_{b_1,i}^2 - z_{1,i}^2)")
        notes = ("" if variant == "printed" else
                 "corrected alpha1 (12): the per-axis factor Lambda = diag(Nb_i^2 - z1_i^2) replaces the scalar "
                 "Nb^T Nb - z1^T z1; then the first term of (13) is -z1^T K1 z1 (coefficient 1, not 3)")
        out.append(Claim(
            "eq13", stmt, V1_dot, rhs13, dom, kind="identity", variant=variant,
            title="V1_dot after substituting alpha1 (12) into (10)",
            scale=V1_dot_mag + coeff * ca.fabs(ca.dot(z1, K1 @ z1)) + _abs_sum(cpl),
            notes=notes,
            along=Along(d, sc, V=d.V1),
        ))
    # minimal correction: the printed alpha1 (12) is stabilising for diagonal K1, since
    # Nb^T Nb - z1^T z1 >= Nb_i^2 - z1_i^2 on every axis; only (13)'s constant is wrong
    d = ctx.design("sblf-ideal", "minimal")
    dom = tracking_domain(d)
    K1 = ca.DM(d.K1)
    V1_dot = time_derivative(d.V1, d)
    cpl = coupling_13(d)
    rhs = -ca.dot(d.z1, K1 @ d.z1) + sum(cpl)
    out.append(Claim(
        "eq13", r"\dot V_1 \le -z_1^T K_1 z_1 + z_1^T \Lambda^{-1} J(\eta) z_2\ \text{under the printed } \alpha_1\ (12),"
                r"\ K_1\ \text{diagonal}",
        V1_dot, rhs, dom, kind="inequality", variant="minimal",
        title="V1_dot under the printed alpha1 (12): an inequality with coefficient 1",
        scale=derivative_magnitude(d.V1, d) + ca.fabs(ca.dot(d.z1, K1 @ d.z1)) + _abs_sum(cpl),
        notes="for diagonal K1 = diag(k_i): V1_dot - coupling = -(Nb^T Nb - z1^T z1) sum_i k_i z1_i^2/(Nb_i^2 - z1_i^2) "
              "<= -sum_i k_i z1_i^2; a non-diagonal K1 breaks it",
        along=Along(d, ctx.design_scenario(d), V=d.V1),
    ))
    return out
