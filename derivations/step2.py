"""Step 2 of the backstepping design, eqs. (14)-(19): V2 = V1 + z2^T M z2 / 2 and the model-based law (18).

Claims:

- eq15       z2_dot = v_dot - alpha1_dot for any acceleration v_dot (checks the package's exact alpha1_dot)
- eq16       M z2_dot = -C v - D v - g + tau + d - M alpha1_dot along the vessel (1), any tau
- eq17       V2_dot = -3 z1^T K1 z1 + (coupling of (13)) + z2^T [-Cv - Dv - g + tau + d - M alpha1_dot], any tau.
             Printed fails (the -3 of (13)); corrected: coefficient 1 with the corrected alpha1.
- eq19       V2_dot = -z1^T K1 z1 - z2^T K2 z2 along the closed loop of (1) with the law (18).
             Printed (printed (12) and (18)) fails. Corrected (alpha1 with Lambda = diag(Nb_i^2 - z1_i^2) and the
             coupling term J^T Lambda^-1 z1 in (18)) holds.
- eq19-law18 (printed) (19) with the corrected alpha1 but the coupling term of (18) as printed,
             sum_i I_i J^T z1 / (Nb_i^2 - z1_i^2) = Lambda^-1 J^T z1: still fails, because it cancels
             z2^T Lambda^-1 J^T z1 while (13) leaves z2^T J^T Lambda^-1 z1 (J mixes x and y, Nb_x != Nb_y).
             This isolates the second erratum: the law (18) itself must change, not only (12).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from sblf_tools.paper.declaration import coupling_expr
from sblf_tools.verify import Along, Claim, Var, derivative_magnitude, time_derivative, tracking_domain

ACC = 100.0  # |v_dot| box, m/s^2 (rad/s^2)
TAU = 5000.0  # |tau| box, N (N m)


def _I(i):
    e = np.zeros((3, 3))
    e[i, i] = 1.0
    return ca.DM(e)


def _coupling_13(d):
    Nb = ca.DM(d.Nb)
    J, z1, z2 = d.vessel.J, d.z1, d.z2
    return [ca.dot(z1, _I(i) @ J @ z2) / (ca.dot(Nb, _I(i) @ Nb) - ca.dot(z1, _I(i) @ z1)) for i in range(3)]


def claims(ctx):
    out = []
    for variant in ("printed", "corrected"):
        d = ctx.design("sblf-ideal", variant)
        sc = ctx.design_scenario(d)
        ves = d.vessel
        M = ca.DM(ves.M)
        K1, K2 = ca.DM(d.K1), ca.DM(d.K2)
        z1, z2 = d.z1, d.z2
        dom = tracking_domain(d)
        coeff = 3.0 if variant == "printed" else 1.0
        cpl = _coupling_13(d)
        z1Kz1 = ca.dot(z1, K1 @ z1)

        if variant == "printed":
            vd = Var.new("v_dot", 3, -ACC, ACC, unit="m/s^2, m/s^2, rad/s^2")
            dom15 = dom.with_(extra_vars=[vd])
            z2_dot = time_derivative(z2, d, v_dot=vd.symbol)
            out.append(Claim(
                "eq15", r"\dot z_2 = \dot v - \dot\alpha_1", z2_dot, vd.symbol - d.alpha1_dot, dom15, kind="definition",
                title="derivative of z2 = v - alpha1 (a definition; alpha1_dot exact, by the chain rule)",
                scale=derivative_magnitude(z2, d, v_dot=vd.symbol) + ca.fabs(d.alpha1_dot),
            ))
        tau = Var.new("tau", 3, -TAU, TAU, unit="N, N, N m")
        v_dot = ves.v_dot(tau.symbol)
        domtau = dom.with_(extra_vars=[tau])
        C, D, g = ves.info["C"], ves.info["D"], ves.info["g"]  # the vessel's terms of eq. (1) (vessel.vessel_plant)
        model = -C @ d.v - D @ d.v - g + tau.symbol + ves.d - M @ d.alpha1_dot
        model_mag = ca.fabs(C @ d.v) + ca.fabs(D @ d.v) + ca.fabs(tau.symbol) + ca.fabs(M @ d.alpha1_dot)
        if variant == "printed":
            Mz2dot = M @ time_derivative(z2, d, v_dot=v_dot)
            out.append(Claim(
                "eq16", r"M\dot z_2 = -C(v)v - D(v)v - g(\eta) + \tau + d(\eta,v,t) - M\dot\alpha_1",
                Mz2dot, model, domtau, title="z2 dynamics from (1) and (15)",
                scale=ca.fabs(M) @ derivative_magnitude(z2, d, v_dot=v_dot) + model_mag,
            ))
        V2_dot_tau = time_derivative(d.V2, d, v_dot=v_dot)
        rhs17 = -coeff * z1Kz1 + sum(cpl) + ca.dot(z2, model)
        out.append(Claim(
            "eq17",
            (r"\dot V_2 = -3 z_1^T K_1 z_1 + \sum_i \frac{z_1^T I_i J z_2}{N_{b_1}^T I_i N_{b_1} - z_1^T I_i z_1}"
             r" + z_2^T[-Cv - Dv - g + \tau + d - M\dot\alpha_1]") if variant == "printed" else
            (r"\dot V_2 = -z_1^T K_1 z_1 + z_1^T\Lambda^{-1} J z_2 + z_2^T[-Cv - Dv - g + \tau + d - M\dot\alpha_1]"
             r"\ \text{(corrected } \alpha_1)"),
            V2_dot_tau, rhs17, domtau, variant=variant, title="V2_dot for an arbitrary tau",
            scale=derivative_magnitude(d.V2, d, v_dot=v_dot) + coeff * ca.fabs(z1Kz1)
            + sum(ca.fabs(c) for c in cpl) + ca.fabs(z2).T @ model_mag,
            notes="" if variant == "printed" else "inherits the corrected (13)",
        ))
        # (19) along the closed loop of the law (18): the design's tau
        v_dot_cl = ves.v_dot(d.tau)
        V2_dot = time_derivative(d.V2, d, v_dot=v_dot_cl)
        rhs19 = -z1Kz1 - ca.dot(z2, K2 @ z2)
        scale19 = derivative_magnitude(d.V2, d, v_dot=v_dot_cl) + ca.fabs(rhs19)
        out.append(Claim(
            "eq19",
            (r"\dot V_2 = -z_1^T K_1 z_1 - z_2^T K_2 z_2\ \text{under (18): } \tau = Cv + Dv + g - d + M\dot\alpha_1"
             r" - K_2 z_2 - \sum_i \frac{I_i J^T z_1}{N_{b_1}^T I_i N_{b_1} - z_1^T I_i z_1}") if variant == "printed" else
            (r"\dot V_2 = -z_1^T K_1 z_1 - z_2^T K_2 z_2\ \text{under } \tau = Cv + Dv + g - d + M\dot\alpha_1 - K_2 z_2"
             r" - J^T\Lambda^{-1} z_1,\ \alpha_1 = J^T[-\Lambda K_1 z_1 + \dot\eta_d]"),
            V2_dot, rhs19, dom, variant=variant, title="closed loop of the model-based law (18)",
            scale=scale19,
            notes="" if variant == "printed" else
            "corrected laws: alpha1 with Lambda = diag(Nb_i^2 - z1_i^2) and the coupling term J^T Lambda^-1 z1 in (18) "
            "(backstepping.alpha1_expr / coupling_expr, variant 'corrected')",
            along=Along(d, sc, V=d.V2),
        ))
        if variant == "corrected":
            # minimal correction: printed alpha1 (12), coupling term J^T Lambda^-1 z1; (19) as an inequality
            dm = ctx.design("sblf-ideal", "minimal")
            v_dot_m = dm.vessel.v_dot(dm.tau)
            V2_dot_min = time_derivative(dm.V2, dm, v_dot=v_dot_m)
            rhs_min = -ca.dot(dm.z1, K1 @ dm.z1) - ca.dot(dm.z2, K2 @ dm.z2)
            out.append(Claim(
                "eq19", r"\dot V_2 \le -z_1^T K_1 z_1 - z_2^T K_2 z_2\ \text{under the printed } \alpha_1\ (12)\ \text{and }"
                        r"\tau = Cv + Dv + g - d + M\dot\alpha_1 - K_2 z_2 - J^T\Lambda^{-1} z_1",
                V2_dot_min, rhs_min, tracking_domain(dm), kind="inequality", variant="minimal",
                title="closed loop of (18) with only the coupling term corrected",
                scale=derivative_magnitude(dm.V2, dm, v_dot=v_dot_m) + ca.fabs(rhs_min),
                notes="K1 diagonal; the printed alpha1's factor Nb^T Nb - z1^T z1 dominates each Nb_i^2 - z1_i^2",
                along=Along(dm, ctx.design_scenario(dm), V=dm.V2),
            ))
            # corrected alpha1, coupling of (18) as printed (Lambda^-1 J^T z1): isolates the erratum in (18)
            cpl_printed = coupling_expr("sblf-ideal", "printed", ves.J, z1, ca.DM(d.Nb))
            tau_mixed = d.f_model - K2 @ z2 - cpl_printed
            v_dot_mixed = ves.v_dot(tau_mixed)
            V2_dot_m = time_derivative(d.V2, d, v_dot=v_dot_mixed)
            out.append(Claim(
                "eq19-law18",
                r"\dot V_2 = -z_1^T K_1 z_1 - z_2^T K_2 z_2\ \text{under (18) as printed with the corrected } \alpha_1",
                V2_dot_m, rhs19, dom, variant="printed",
                title="(18)'s coupling term alone: corrected alpha1, printed (18)",
                scale=derivative_magnitude(d.V2, d, v_dot=v_dot_mixed) + ca.fabs(rhs19),
                notes="the printed coupling sum_i I_i J^T z1/(Nb_i^2 - z1_i^2) = Lambda^-1 J^T z1 leaves "
                      "z2^T (J^T Lambda^-1 - Lambda^-1 J^T) z1 uncancelled, nonzero whenever psi mixes x and y",
            ))
    return out
