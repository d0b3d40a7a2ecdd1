"""The bounds of the stability proof, eqs. (26)-(34) and Lemma 3.1.

Notation: s := z2^T (z2^T)^dagger (the Moore-Penrose inverse, eq. (25): s = 0 at z2 = 0, else 1),
den_i := N_b1^T I_i N_b1 - z1^T I_i z1 = Nb_i^2 - z1_i^2, lambda_min(K1) from the scenario's K1.
(26)-(28) are printed for the x axis; (30) says "similarly" for y and psi: (26)-(28) are checked for all three
axes at once (vector claims), (29) for x and (30) for y and psi.

Claims and what the verifier finds (see derivations/README.md):

- eq26          holds.
- eq27          printed fails exactly at z2 = 0 (s = 0) with z1_i != 0: a set of measure zero, reached by the
                pinned points z2 = 0 (sampling never hits it). Corrected: the same inequality for z2 != 0.
- eq28          holds.
- eq29, eq30    printed fail at z2 = 0 (the whole -z1^T K1 z1 cannot dominate Nb_i^2 z1_i^2/den_i near the
                barrier). Corrected: with the coefficient 1 of the corrected (24) split in thirds,
                -(1/3) z1^T K1 z1 - Nb_i^2 s z1^T K1 z1/den_i <= -lambda_min(K1) s Nb_i^2 z1_i^2/den_i, for every
                s in [0, 1] (z2 = 0 included).
- eq31          holds (completion of squares).
- eq32          printed fails: one i on the left, the sum over i on the right (false as soon as another
                W~_j != 0). Corrected: per i, -(sigma_i/2)|W~_i|^2 <= -(1/2) sigma_i/lambda_max(Gamma_i^-1)
                W~_i^T Gamma_i^-1 W~_i (equality for Gamma_i = gamma_i I).
- eq33-cs,      -z2^T eps <= |z2||eps| <= |z2|^2/(2 d1) + d1 |eps_bar|^2/2 for |eps_i| <= eps_bar_i, any d1 > 0:
  eq33-young    hold.
- lemma3.1      log(b^T b/(b^T b - x^T x)) <= x^T x/(b^T b - x^T x) for |x| < b: holds.
- lemma3.1-axis the per-axis form (34) actually uses, with the package's SBLF: holds.
- eq34          V2_dot <= -alpha V2 + beta along the closed loop of (20)-(21), alpha and beta as printed. The printed
                beta contains |z2|^2/(2 d1), a state: it is evaluated pointwise at the state (as printed); eps_bar
                and omega_im are taken pointwise as |eps| and |W*_i| (the most favourable constants, so a failure
                is genuine); d1 > 0 is a domain variable. Printed (laws and constants) fails. Corrected: corrected
                laws, beta = d1 |eps_bar|^2/2 + 1/2 sum sigma_i omega_im^2 (a constant) and alpha's z2 entry
                (2 lambda_min(K2) - 1/d1)/lambda_max(M), d1 > 1/(2 lambda_min(K2)), on the domain z2 != 0 (where
                s = 1 supplies the -lambda_min(K1) Nb_i^2 z1_i^2/den_i terms): holds. At z2 = 0 the z1 part of
                V2_dot is only -z1^T K1 z1, bounded, while alpha V1 -> infinity at the barrier, so no choice of
                constants covers z2 = 0 (for the configured alpha this needs 1 - |z1_i|/Nb_i below ~e^(-2|z1|^2/alpha),
                far below double precision: an analytic finding the sampling cannot reach).
- eq34-impl     the corrected (34) for the configured (regularised) pseudo-inverse, z2 = 0 included.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from sblf_tools.design.derive import pinv_row
from sblf_tools.model.barrier import sblf_scalar
from sblf_tools.verify import (
    Along,
    Chain,
    Claim,
    Domain,
    Link,
    Pin,
    Shell,
    Var,
    augmented_v2,
    derivative_magnitude,
    magnitude_band,
    near_bound,
    near_zero,
    nn_error,
    time_derivative,
    tracking_domain,
    weight_blocks,
)

AXES = ("x", "y", "psi")
W_MAX = 10.0
GAP = 1e-300  # open barrier boxes are closed at gap coordinate 1 - z1_i^2/Nb_i^2 >= 1e-300 (stated domain)


def error_domain(Nb, name="z1, z2"):
    """z1 in the open barrier box, z2 anywhere (|z2_i| <= 100), with the usual shells and pins."""
    Nb = np.asarray(Nb, dtype=float)
    z1 = Var.new("z1", 3, -Nb, Nb, gap=GAP, unit="m, m, rad")
    z2 = Var.new("z2", 3, -100.0, 100.0, typical=(-5.0, 5.0), unit="m/s, m/s, rad/s")
    shells = [
        Shell("barrier", {"z1": near_bound((GAP, 1e-2))}),
        Shell("z2~0", {"z2": near_zero((1e-12, 1e-3))}),
        Shell("barrier&z2~0", {"z1": near_bound((GAP, 1e-2)), "z2": near_zero((1e-12, 1e-3))}),
        Shell("large z2", {"z2": magnitude_band(5.0, 100.0)}),
    ]
    pins = [Pin("z2=0", {"z2": 0.0}), Pin("z1=0", {"z1": 0.0})]
    return Domain([z1, z2], shells=shells, pins=pins, name=name), z1.symbol, z2.symbol


# eq34-impl at z2 = 0: V2_dot = -z1^T K1 z1 while -alpha V2 + beta -> -infinity as log(1/g_x)/2 grows, once
# beta is small. beta >= min over W* of [d1 |f - W*^T S|^2 + sigma |W*|^2]/2 (ridge regression, W_hat = W*); a
# random search over z1_y, z1_psi and t (40000 states, x axis at its barrier, d1 at its lower bound) minimised
# the required log(1/g_x) = 2 (z1^T K1 z1 + beta_min)/alpha - log terms of the other axes: 321 at the state
# below, so the claim is false for g_x < ~e^-321 ~ 1e-140, inside the stated domain g >= 1e-300.
WITNESS_34 = {"z1_y": 0.31016680, "z1_psi": 0.03278639, "t": 45.37529554, "g_x": 1e-300}


def eq34_witness(d, dom, sigma) -> Pin:
    """The barrier-near point where eq34-impl is false in exact arithmetic (see WITNESS_34): z2 = 0, z1 on the x
    barrier at gap 1e-300, W_hat = W* = the ridge minimiser of beta at that state, d1 at its lower bound."""
    offsets, i = {}, 0
    for v in dom.variables:
        offsets[v.name] = (i, v.size)
        i += v.size
    x = np.zeros(dom.size)
    Nb = np.asarray(d.Nb, dtype=float)
    x[0], x[1], x[2] = Nb[0] * (1 - 1e-12), WITNESS_34["z1_y"], WITNESS_34["z1_psi"]
    x[offsets["t"][0]] = WITNESS_34["t"]
    d1 = float(dom["d1"].lo[0])
    x[offsets["d1"][0]] = d1
    F = ca.Function("eq34_witness", [dom.x], [dom.apply(nn_error(d, dom["W_star"].symbol)), dom.apply(d.S)])
    f, S = (np.asarray(v, dtype=float).ravel() for v in F(x))
    blocks = []
    for j, n in enumerate(d.rbf.nodes):  # argmin_w d1 |f_j - w.S_j|^2 + sigma_j |w|^2
        s = S[:n]
        blocks.append(d1 * f[j] * s / (float(sigma[j]) + d1 * float(s @ s)))
    w = np.concatenate(blocks)
    return Pin("witness", {"z1": [0.0, WITNESS_34["z1_y"], WITNESS_34["z1_psi"]], "z2": 0.0, "t": WITNESS_34["t"],
                           "W_hat": w, "W_star": w, "d1": d1}, gaps={"z1": {0: WITNESS_34["g_x"]}})


def claims(ctx):
    sc = ctx.scenario
    Nb = ca.DM(sc.Nb)
    K1 = ca.DM(sc.K1)
    lmin1 = float(np.linalg.eigvalsh(sc.K1).min())
    out = []

    # ---- (26)-(30): the z1 terms ------------------------------------------------------------------
    dom, z1, z2 = error_domain(sc.Nb)
    s = ca.dot(z2, pinv_row(z2, "exact", 0.0))
    z1Kz1 = ca.dot(z1, K1 @ z1)
    den = Nb**2 - z1**2
    zz = ca.dot(z1, z1)
    lhs26 = ca.vertcat(*[-z1Kz1 - Nb[i] ** 2 * s * z1Kz1 / den[i] for i in range(3)])
    rhs26 = ca.vertcat(*[-lmin1 * (den[i] + Nb[i] ** 2 * s) * zz / den[i] for i in range(3)])
    mag26 = ca.vertcat(*[ca.fabs(z1Kz1) * (1 + Nb[i] ** 2 / den[i]) for i in range(3)])
    out.append(Claim(
        "eq26",
        r"-z_1^T K_1 z_1 - \frac{N_{b_1}^T I_i N_{b_1} z_2^T (z_2^T)^\dagger z_1^T K_1 z_1}{N_{b_1}^T I_i N_{b_1} - z_1^T I_i z_1}"
        r" \le -\frac{\lambda_{\min}(K_1)[(N_{b_1}^T I_i N_{b_1} - z_1^T I_i z_1) + N_{b_1}^T I_i N_{b_1} z_2^T (z_2^T)^\dagger]"
        r" z_1^T z_1}{N_{b_1}^T I_i N_{b_1} - z_1^T I_i z_1},\ i = x, y, \psi",
        lhs26, rhs26, dom, kind="inequality", title="z1^T K1 z1 >= lambda_min(K1) |z1|^2 in the z1 terms", scale=mag26,
    ))
    lhs27 = ca.vertcat(*[den[i] + Nb[i] ** 2 * s for i in range(3)])
    rhs27 = Nb**2
    stmt27 = (r"(N_{b_1}^T I_i N_{b_1} - z_1^T I_i z_1) + N_{b_1}^T I_i N_{b_1} z_2^T (z_2^T)^\dagger \ge N_{b_1}^T I_i N_{b_1}"
              r",\ |z_1| < N_{b_1}")
    out.append(Claim("eq27", stmt27, lhs27, rhs27, dom, kind="inequality", sense=">=", variant="printed",
                     title="the step that needs s = 1", scale=Nb**2,
                     notes="with s = 0 (z2 = 0) it reads Nb_i^2 - z1_i^2 >= Nb_i^2, false for every z1_i != 0"))
    dom_nz = dom.with_(extra_assume=[ca.dot(z2, z2) - 1e-300], drop_pins=("z2=0",))
    out.append(Claim("eq27", stmt27 + r",\ z_2 \ne 0", lhs27, rhs27, dom_nz, kind="inequality", sense=">=",
                     variant="corrected", title="(27) on its valid domain z2 != 0", scale=Nb**2))
    out.append(Claim(
        "eq28", r"z_1^T z_1 \ge z_1^T I_i z_1,\ i = x, y, \psi", ca.vertcat(*[zz] * 3), z1**2, dom,
        kind="inequality", sense=">=", title="", scale=zz,
    ))
    for cid, axes in (("eq29", (0,)), ("eq30", (1, 2))):
        lhs = ca.vertcat(*[-z1Kz1 - Nb[i] ** 2 * s * z1Kz1 / den[i] for i in axes])
        rhs = ca.vertcat(*[-lmin1 * Nb[i] ** 2 * z1[i] ** 2 / den[i] for i in axes])
        mag = ca.vertcat(*[ca.fabs(z1Kz1) * (1 + Nb[i] ** 2 / den[i]) + lmin1 * Nb[i] ** 2 * z1[i] ** 2 / den[i] for i in axes])
        ax = ", ".join(r"\psi" if a == 2 else AXES[a] for a in axes)
        out.append(Claim(
            cid,
            r"-z_1^T K_1 z_1 - \frac{N_{b_1}^T I_i N_{b_1} z_2^T (z_2^T)^\dagger z_1^T K_1 z_1}{N_{b_1}^T I_i N_{b_1} - z_1^T I_i z_1}"
            r" \le -\frac{\lambda_{\min}(K_1) N_{b_1}^T I_i N_{b_1} z_1^T I_i z_1}{N_{b_1}^T I_i N_{b_1} - z_1^T I_i z_1},\ i = " + ax,
            lhs, rhs, dom, kind="inequality", variant="printed", scale=mag,
            title="combination of (26)-(28)" if cid == "eq29" else "(29) for the other axes",
            notes="at z2 = 0 (s = 0): -z1^T K1 z1 <= -lambda_min Nb_i^2 z1_i^2/den_i fails as |z1_i| -> Nb_i",
        ))
        lhs_c = ca.vertcat(*[-z1Kz1 / 3 - Nb[i] ** 2 * s * z1Kz1 / den[i] for i in axes])
        rhs_c = ca.vertcat(*[-lmin1 * s * Nb[i] ** 2 * z1[i] ** 2 / den[i] for i in axes])
        out.append(Claim(
            cid,
            r"-\tfrac13 z_1^T K_1 z_1 - \frac{N_{b_1,i}^2 z_2^T (z_2^T)^\dagger z_1^T K_1 z_1}{N_{b_1,i}^2 - z_{1,i}^2}"
            r" \le -\lambda_{\min}(K_1)\, z_2^T (z_2^T)^\dagger \frac{N_{b_1,i}^2 z_{1,i}^2}{N_{b_1,i}^2 - z_{1,i}^2},\ i = " + ax,
            lhs_c, rhs_c, dom, kind="inequality", variant="corrected", scale=mag,
            title="each axis gets a third of the single -z1^T K1 z1 of the corrected (24); the barrier term keeps s",
        ))

    # ---- (31)-(32): weight terms ------------------------------------------------------------------
    dnn = ctx.design("sblf-nn", "corrected", pinv_mode="exact")
    nW = dnn.W.shape[0]
    gamma, sigma = sc.gamma, sc.sigma
    wt = Var.new("W_tilde", nW, -W_MAX, W_MAX, typical=(-1.0, 1.0))
    wst = Var.new("W_star", nW, -W_MAX, W_MAX, typical=(-1.0, 1.0))
    domw = Domain([wt, wst], pins=[Pin("W~=0", {"W_tilde": 0.0}), Pin("W*=0", {"W_star": 0.0})],
                  shells=[Shell("small W~", {"W_tilde": near_zero((1e-8, 1e-2))})])
    Wt = weight_blocks(dnn, wt.symbol)
    Ws = weight_blocks(dnn, wst.symbol)
    Wh = [Wt[i] + Ws[i] for i in range(3)]
    lhs31 = ca.vertcat(*[-sigma[i] * ca.dot(Wt[i], Wh[i]) for i in range(3)])
    rhs31 = ca.vertcat(*[-sigma[i] / 2 * ca.dot(Wt[i], Wt[i]) + sigma[i] / 2 * ca.dot(Ws[i], Ws[i]) for i in range(3)])
    out.append(Claim(
        "eq31",
        r"-\sigma_i \tilde W_i^T \hat W_i = -\sigma_i \tilde W_i^T(\tilde W_i + W_i^*) \le -\frac{\sigma_i}{2}\|\tilde W_i\|^2"
        r" + \frac{\sigma_i}{2}\|W_i^*\|^2",
        lhs31, rhs31, domw, kind="inequality", title="completion of squares (sigma_i = varsigma_i of (21))",
        scale=ca.vertcat(*[sigma[i] * (ca.dot(Wt[i], Wt[i]) + ca.dot(Ws[i], Ws[i])) for i in range(3)]),
        samples_log2=10,
    ))
    # Gamma_i = gamma_i I: lambda_max(Gamma_i^-1) = 1/gamma_i, W~^T Gamma^-1 W~ = |W~|^2/gamma_i
    # sigma_i/lambda_max(Gamma_i^-1) W~^T Gamma_i^-1 W~, written so that no product of two constants is folded:
    # fl(sigma_i gamma_i) = 0.001 is also fl(0.1^3), and a double cannot say which exact number it stands for
    q = [sigma[i] * (gamma[i] * (ca.dot(Wt[i], Wt[i]) / gamma[i])) for i in range(3)]
    domt = Domain([wt], pins=[Pin("W~=0", {"W_tilde": 0.0})] + [
        Pin(f"only W~_{i + 1}", {"W_tilde": np.concatenate([np.full(n, 1.0 if j == i else 0.0)
                                                          for j, n in enumerate(dnn.rbf.nodes)])}, n=1) for i in range(3)])
    lhs32 = ca.vertcat(*[-sigma[i] / 2 * ca.dot(Wt[i], Wt[i]) for i in range(3)])
    out.append(Claim(
        "eq32",
        r"-\frac{\sigma_i}{2}\|\tilde W_i\|^2 \le -\frac12 \sum_{i=1}^3 \frac{\sigma_i}{\lambda_{\max}(\Gamma_i^{-1})}"
        r" \tilde W_i^T \Gamma_i^{-1}\tilde W_i",
        lhs32, ca.vertcat(*[-0.5 * sum(q)] * 3), domt, kind="inequality", variant="printed", samples_log2=10,
        title="one i on the left, the sum over i on the right", scale=ca.vertcat(*[sum(ca.fabs(t) for t in q)] * 3),
    ))
    out.append(Claim(
        "eq32",
        r"-\frac{\sigma_i}{2}\|\tilde W_i\|^2 \le -\frac12 \frac{\sigma_i}{\lambda_{\max}(\Gamma_i^{-1})}"
        r" \tilde W_i^T \Gamma_i^{-1}\tilde W_i\ \text{for each } i \text{ (and summed over } i)",
        lhs32, ca.vertcat(*[-0.5 * q[i] for i in range(3)]), domt, kind="inequality", variant="corrected",
        samples_log2=10, title="per i", scale=ca.vertcat(*[ca.fabs(t) for t in q]),
    ))

    # ---- (33): Young ----------------------------------------------------------------------------------
    z2v = Var.new("z2", 3, -100.0, 100.0, typical=(-5.0, 5.0), unit="m/s, m/s, rad/s")
    epsv = Var.new("eps", 3, -1e3, 1e3, typical=(-100.0, 100.0), unit="N, N, N m")
    dom33 = Domain([z2v, epsv], shells=[Shell("z2~0", {"z2": near_zero()}), Shell("eps~0", {"eps": near_zero()})])
    zn, en = ca.norm_2(z2v.symbol), ca.norm_2(epsv.symbol)
    out.append(Claim(
        "eq33-cs", r"-z_2^T\varepsilon(Z) \le |z_2^T||\varepsilon(Z)|", -ca.dot(z2v.symbol, epsv.symbol), zn * en, dom33,
        kind="inequality", title="Cauchy-Schwarz (|.| read as the Euclidean norm)", scale=zn * en,
    ))
    # Young's inequality (33) as the paper uses it, composed of three exact steps: Young for the norms, the
    # componentwise bound |eps_i| <= eps_bar_i giving |eps| <= |eps_bar|, and monotonicity of the bound in |eps|^2
    d1 = Var.new("d1", 1, 1e-3, 1e3, log=True, positive=True)
    dom_y = Domain([z2v, epsv, d1], shells=[Shell("z2~0", {"z2": near_zero()}), Shell("eps~0", {"eps": near_zero()})])
    out.append(Claim(
        "eq33-young-norms", r"|z_2||\varepsilon| \le \frac{\|z_2\|^2}{2 d_1} + \frac{d_1\|\varepsilon\|^2}{2},\ d_1 > 0",
        zn * en, ca.dot(z2v.symbol, z2v.symbol) / (2 * d1.symbol) + d1.symbol * ca.dot(epsv.symbol, epsv.symbol) / 2,
        dom_y, kind="inequality", title="Young's inequality ab <= a^2/(2 d1) + d1 b^2/2 for the norms a = |z2|, b = |eps|",
        scale=zn * en,
    ))
    ebar = Var.new("eps_bar", 3, 0.0, 1e3, typical=(0.0, 100.0), unit="N, N, N m")
    rho = Var.new("rho", 3, -1.0, 1.0)
    eps_sym = ca.SX.sym("eps", 3)
    dom_e = Domain([ebar, rho], substitute=[(eps_sym, rho.symbol * ebar.symbol)],
                   shells=[Shell("|eps| = eps_bar", {"rho": near_bound((1e-12, 1e-6), axes="all")})])
    out.append(Claim(
        "eq33-eps-bound", r"\|\varepsilon\|^2 \le \|\bar\varepsilon\|^2\ \text{for}\ |\varepsilon_i| \le \bar\varepsilon_i",
        ca.dot(eps_sym, eps_sym), ca.dot(ebar.symbol, ebar.symbol), dom_e, kind="inequality",
        title="the componentwise bound of Assumption 2.3 bounds the norm", scale=ca.dot(ebar.symbol, ebar.symbol),
    ))
    zz = Var.new("zz", 1, 0.0, 3e4, unit="(m/s)^2")  # |z2|^2, |z2_i| <= 100
    eb2 = Var.new("eb2", 1, 0.0, 3e6, unit="N^2")  # |eps_bar|^2, eps_bar_i <= 1e3
    ratio = Var.new("r", 1, 0.0, 1.0)  # |eps|^2 = r |eps_bar|^2
    d1c = Var.new("d1", 1, 1e-3, 1e3, log=True, positive=True)
    dom_c = Domain([zz, eb2, ratio, d1c])
    out.append(Claim(
        "eq33-young-monotone", r"\frac{\|z_2\|^2}{2 d_1} + \frac{d_1\|\varepsilon\|^2}{2} \le \frac{\|z_2\|^2}{2 d_1} + "
                               r"\frac{d_1\|\bar\varepsilon\|^2}{2}\ \text{for}\ \|\varepsilon\|^2 \le \|\bar\varepsilon\|^2",
        zz.symbol / (2 * d1c.symbol) + d1c.symbol * ratio.symbol * eb2.symbol / 2,
        zz.symbol / (2 * d1c.symbol) + d1c.symbol * eb2.symbol / 2, dom_c, kind="inequality",
        title="the combining step of (33): the bound grows with |eps|^2 (d1 > 0)",
    ))
    out.append(Chain(
        "eq33-young", r"|z_2^T||\varepsilon(Z)| \le \frac{\|z_2\|^2}{2 d_1} + \frac{d_1\|\bar\varepsilon\|^2}{2},"
                      r"\ |\varepsilon_i| \le \bar\varepsilon_i,\ d_1 > 0",
        [Link("eq33-young-norms", why="Young for a = |z2|, b = |eps|"),
         Link("eq33-eps-bound", why="|eps|^2 <= |eps_bar|^2"),
         Link("eq33-young-monotone", role="combine", why="the right side grows with |eps|^2")],
        title="Young's inequality (33), composed",
    ))

    # ---- Lemma 3.1 -------------------------------------------------------------------------------------
    # x = rho b with one scalar rho in (-1, 1): the sides depend on x only through x^T x = rho^2 b^T b, and
    # rho ranges over every value |x|/|b| that |x| < b allows, so this domain states Lemma 3.1 exactly (x
    # never leaves |x_i| < b_i); rho's open bounds are reached in gap coordinates down to 1 - rho^2 = 1e-300
    b = Var.new("b", 3, 1e-2, 1e2, log=True, positive=True)
    r = Var.new("rho", 1, -1.0, 1.0, gap=GAP)
    x_sym = ca.SX.sym("x", 3)
    doml = Domain([b, r], substitute=[(x_sym, r.symbol * b.symbol)],
                  shells=[Shell("|x| -> b", {"rho": near_bound((GAP, 1e-2), axes="all")}),
                          Shell("x -> 0", {"rho": near_zero((1e-12, 1e-3), axes="all")})],
                  pins=[Pin("x=0", {"rho": 0.0})])
    bb, xx = ca.dot(b.symbol, b.symbol), ca.dot(x_sym, x_sym)
    out.append(Claim(
        "lemma3.1", r"\log\frac{b^T b}{b^T b - x^T x} \le \frac{x^T x}{b^T b - x^T x},\ |x| < b",
        ca.log(bb / (bb - xx)), xx / (bb - xx), doml, kind="inequality", title="Lemma 3.1",
        scale=xx / (bb - xx),
        notes="x = rho b (rho scalar): x^T x = rho^2 b^T b takes every value in [0, b^T b) that |x| < b allows, "
              "and both sides depend on x only through x^T x",
    ))
    # Lemma 3.1 for every b > 0 (not a box of b): the residual does not depend on b at all (x = rho b), an identity
    # of rational functions in b and the log atom, so the lemma for every b is the lemma at b = (1, 1, 1): a
    # one-variable claim that the branch and bound proves exactly
    r1 = Var.new("rho", 1, -1.0, 1.0, gap=GAP)
    dom1 = Domain([r1], shells=[Shell("|x| -> b", {"rho": near_bound((GAP, 1e-2), axes="all")})],
                  pins=[Pin("x=0", {"rho": 0.0})])
    q = r1.symbol**2
    lhs_unit, rhs_unit = ca.log(1 / (1 - q)), q / (1 - q)
    res_b = ca.log(bb / (bb - xx)) - xx / (bb - xx)
    res_1 = ca.substitute(ca.substitute(res_b, b.symbol, ca.DM.ones(3)), x_sym, r.symbol * ca.DM.ones(3))
    out.append(Claim(
        "lemma3.1-scale", r"\log\frac{b^T b}{b^T b - x^T x} - \frac{x^T x}{b^T b - x^T x}\ \text{at}\ x = \rho b\ "
                          r"\text{is the same for every}\ b > 0",
        res_b, res_1, doml, kind="identity", title="Lemma 3.1 does not depend on b (scaling)",
        scale=ca.fabs(ca.log(bb / (bb - xx))) + xx / (bb - xx),
        notes="an identity of rational functions in b, rho and the log atom (keyed by its reduced argument 1/(1 - rho^2)):"
              " it holds for every b > 0, the sampled box is only where it is also evaluated",
    ))
    out.append(Claim(
        "lemma3.1-unit", r"\log\frac{1}{1 - \rho^2} \le \frac{\rho^2}{1 - \rho^2},\ |\rho| < 1",
        lhs_unit, rhs_unit, dom1, kind="inequality", title="Lemma 3.1 at b = (1, 1, 1)", scale=rhs_unit,
    ))
    out.append(Chain(
        "lemma3.1-all-b", r"\log\frac{b^T b}{b^T b - x^T x} \le \frac{x^T x}{b^T b - x^T x}\ \text{for every}\ b > 0,"
                          r"\ x = \rho b,\ |\rho| < 1",
        [Link("lemma3.1-scale", why="the residual is the same for every b > 0"),
         Link("lemma3.1-unit", role="combine", why="the lemma at b = (1, 1, 1)")],
        title="Lemma 3.1 on the unbounded domain b > 0 (the lemma's quantifier)",
        notes="the numeric-instance row lemma3.1 covers b in [1e-2, 1e2]^3 only; this chain covers every b > 0, with "
              "|rho| closed at gap 1 - rho^2 >= 1e-300 as the other barrier claims",
    ))
    doma, z1a, _ = error_domain(sc.Nb)
    doma = Domain([doma["z1"]], shells=[doma.shells[0]], pins=[Pin("z1=0", {"z1": 0.0})])
    out.append(Claim(
        "lemma3.1-axis",
        r"\log\frac{N_{b_1,i}^2}{N_{b_1,i}^2 - z_{1,i}^2} \le \frac{z_{1,i}^2}{N_{b_1,i}^2 - z_{1,i}^2},\ i = x, y, \psi",
        sblf_scalar(z1a, Nb), z1a**2 / (Nb**2 - z1a**2), doma, kind="inequality",
        title="Lemma 3.1 per axis with the package's SBLF (the form (34) uses)", scale=z1a**2 / (Nb**2 - z1a**2),
    ))

    # ---- (34) ---------------------------------------------------------------------------------------------
    K2 = np.asarray(sc.K2, dtype=float)
    lmin2 = float(np.linalg.eigvalsh(K2).min())
    for variant, mode in (("printed", "exact"), ("corrected", "exact"), ("corrected-impl", None)):
        law_variant = "printed" if variant == "printed" else "corrected"
        changes = {"pinv_mode": mode} if mode else {}
        d = ctx.design("sblf-nn", law_variant, **changes)
        dsc = ctx.design_scenario(d)
        lmaxM = float(np.linalg.eigvalsh(d.vessel.M).max())
        dom34 = tracking_domain(d)
        ws = Var.new("W_star", d.W.shape[0], -W_MAX, W_MAX, typical=(-1.0, 1.0))
        if variant == "printed":
            d1v = Var.new("d1", 1, 1e-3, 1e3, log=True, positive=True)
        else:
            d1v = Var.new("d1", 1, (1 + 1e-3) / (2 * lmin2), 1e3, log=True)
        extra_assume = [ca.dot(d.z2, d.z2) - 1e-300] if variant == "corrected" else []
        dom34 = dom34.with_(extra_vars=[ws, d1v], extra_assume=extra_assume,
                            extra_pins=[Pin("W~=0", {"W_star": 0.0, "W_hat": 0.0})],
                            drop_pins=("z2=0",) if variant == "corrected" else ())
        if variant == "corrected-impl":
            dom34 = dom34.with_(extra_pins=[eq34_witness(d, dom34, sigma)])
        W_star, dd1 = ws.symbol, d1v.symbol
        V2 = augmented_v2(d, W_star, gamma)
        v_dot = d.vessel.v_dot(d.tau)
        V2_dot = time_derivative(V2, d, v_dot=v_dot, W_dot=d.W_dot)
        eps = nn_error(d, W_star)
        eps2 = ca.dot(eps, eps)  # eps_bar := |eps| pointwise
        om2 = [ca.dot(b_, b_) for b_ in weight_blocks(d, W_star)]  # omega_im := |W*_i| pointwise
        a_z1 = [2 * lmin1 * float(sc.Nb[i]) ** 2 for i in range(3)]
        a_w = [sigma[i] * gamma[i] for i in range(3)]  # sigma_i / lambda_max(Gamma_i^-1)
        if variant == "printed":
            alpha = min(a_z1 + [2 * lmin2 / lmaxM] + a_w)
            beta = ca.dot(d.z2, d.z2) / (2 * dd1) + dd1 * eps2 / 2 + 0.5 * sum(sigma[i] * om2[i] for i in range(3))
            stmt = (r"\dot V_2 \le -\alpha V_2 + \beta,\ \alpha = \min\{2\lambda_{\min}(K_1)N_{b_1,i}^2, "
                    r"2\lambda_{\min}(K_2)/\lambda_{\max}(M), \sigma_i/\lambda_{\max}(\Gamma_i^{-1})\},\ "
                    r"\beta = \|z_2\|^2/2d_1 + d_1\|\bar\varepsilon\|^2/2 + \tfrac12\sum_i\sigma_i\omega_{im}^2")
            notes = (f"alpha = {alpha:.6g} (the min is sigma_i gamma_i = {min(a_w):g} for the configured gains); "
                     "beta's |z2|^2/(2 d1) is a state, evaluated pointwise as printed; eps_bar = |eps|, omega_im = |W*_i| "
                     "pointwise (most favourable)")
            cid = "eq34"
        else:
            a_z2 = (2 * lmin2 - 1 / dd1) / lmaxM
            alpha = ca.fmin(min(a_z1 + a_w), a_z2)
            beta = dd1 * eps2 / 2 + 0.5 * sum(sigma[i] * om2[i] for i in range(3))
            stmt = (r"\dot V_2 \le -\alpha V_2 + \beta,\ \alpha = \min\{2\lambda_{\min}(K_1)N_{b_1,i}^2, "
                    r"(2\lambda_{\min}(K_2) - 1/d_1)/\lambda_{\max}(M), \sigma_i/\lambda_{\max}(\Gamma_i^{-1})\},\ "
                    r"\beta = d_1\bar\varepsilon^2/2 + \tfrac12\sum_i\sigma_i\omega_{im}^2,\ d_1 > 1/(2\lambda_{\min}(K_2))")
            if variant == "corrected":
                stmt += r",\ z_2 \ne 0"
                notes = ("corrected laws; beta constant; z2 != 0 (s = 1). At z2 = 0 the z1 part of V2_dot is only "
                         "-z1^T K1 z1 and cannot dominate alpha V1 -> infinity at the barrier (analytic; for the "
                         "configured alpha only below double-precision distance from the barrier)")
                cid = "eq34"
            else:
                stmt += r",\ (z_2^T)^\dagger\ \text{as configured}"
                notes = (f"pinv.mode = {dsc.pinv_mode}, delta = {dsc.pinv_delta:g}: s = |z2|^2/(|z2|^2 + delta) < 1 near z2 = 0")
                cid = "eq34-impl"
        rhs = -alpha * V2 + beta
        scale = (derivative_magnitude(V2, d, v_dot=v_dot, W_dot=d.W_dot) + ca.fabs(alpha * V2) + ca.fabs(beta))
        out.append(Claim(
            cid, stmt, V2_dot, rhs, dom34, kind="inequality",
            variant="printed" if variant == "printed" else "corrected",
            title="the bound that proves boundedness (Lemma 3.3)" if cid == "eq34" else "(34) with the configured pseudo-inverse",
            scale=scale, notes=notes,
            along=Along(d, dsc, fixed={"W_star": 0.0, "d1": 1.0}, note="W* = 0, d1 = 1 along the trajectory"),
        ))
    return out
