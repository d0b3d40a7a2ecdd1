"""Claims quantified over the design parameters, and three properties the proof takes for granted.

The paper states its gains as "K1 = K1^T > 0", but every other claims file checks its statements at the scenario's
numbers only (K1 = I). Here the gain is a *domain variable*: the design's alpha1, alpha1_dot, z2, tau and V2 are
rebuilt with a symbolic K1 from the design's own symbols (t, eta, v, J(eta), eta_d_dot) and the package's
``backstepping.alpha1_expr`` / ``alpha1_dot_expr`` / ``coupling_expr``, and the domain's change of variables reaches
the state through ``v = z2 + alpha1(t, eta; K1)``, ``eta = z1 + eta_d(t)`` with that alpha1. Two families of gains:

- diagonal  K1 = diag(k), k_i log-uniform in [1e-2, 1e2] (pinned: k = 1, the scenario's K1 = I);
- SPD       K1 = L L^T + 1e-3 I, L lower-triangular, diagonal entries in [0.1, 3], off-diagonal in [-3, 3]
            (pinned: the non-diagonal K1 = [[1, .9, 0], [.9, 1, 0], [0, 0, 1]] of the issue, and K1 = I).

Claims (variant; whether the statement is true):

- eq13-bound-diagonal-K1 (minimal; true)  V1_dot <= -z1^T K1 z1 + z1^T Lambda^-1 J z2 under the printed alpha1 (12),
    every diagonal K1 > 0. Under (12), V1_dot - coupling = -(Nb^T Nb - z1^T z1) sum_i z1_i (K1 z1)_i/(Nb_i^2 - z1_i^2);
    for K1 = diag(k) each term is k_i z1_i^2 (Nb^T Nb - z1^T z1)/(Nb_i^2 - z1_i^2) >= k_i z1_i^2.
- eq13-bound-spd-K1 (printed; false)  the same for every K1 = K1^T > 0, the paper's quantifier: the cross terms
    z1_i (K1 z1)_i can be negative, and divided by Nb_i^2 - z1_i^2 they grow without bound at the barrier.
- eq19-bound (printed, SPD K1; false) and (minimal, diagonal K1; true)  V2_dot <= -z1^T K1 z1 - z2^T K2 z2 along
    the closed loop of (18) with the printed alpha1 (12) and the corrected coupling term J^T Lambda^-1 z1, K2 the
    scenario's. The z2 terms cancel exactly, so V2_dot + z2^T K2 z2 is the same expression as in (13).
- eq20-literal (printed; false)  the corrected (24) identity under the corrected laws with (20)'s second
    (z2^T)^dagger term read literally, denominator N_b1^T I_psi N_b1 - z1^T I_y z1 (the default reads I_y). The
    residual is -s z1^T K1 z1 Nb_y^2 [1/(Nb_psi^2 - z1_y^2) - 1/(Nb_y^2 - z1_y^2)], s = z2^T (z2^T)^dagger; it is
    singular at |z1_y| = Nb_psi = pi/4, inside the constraint set |z1_y| < Nb_y = 1.
- eq34-beta-constant (printed; false)  beta of (34) as printed is the same at any two states: it contains
    |z2|^2/(2 d1), so beta(z2_a) - beta(z2_b) = (|z2_a|^2 - |z2_b|^2)/(2 d1).
- eq20-pinv-lipschitz (printed; false)  (z2^T)^dagger = z2/|z2|^2 (0 at 0) is Lipschitz with constant L = 1e6 on
    the ball |z2| <= 1e-3, as Lemma 3.2 needs of the closed-loop vector field (locally Lipschitz in the state).
    Inversion satisfies |pinv(a) - pinv(b)| = |a - b|/(|a||b|) and |pinv(z2)| = 1/|z2|: no L works on any ball.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from sblf_tools.design.derive import alpha1_dot_expr, pinv_row
from sblf_tools.paper.declaration import alpha1_expr, coupling_expr
from sblf_tools.verify import (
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

K1_EPS = 1e-3  # K1 = L L^T + K1_EPS I
K1_DIAG_RANGE = (1e-2, 1e2)  # k_i of K1 = diag(k), log-uniform
L_DIAG_RANGE = (0.1, 3.0)
L_OFF_RANGE = (-3.0, 3.0)
K1_ISSUE = np.array([[1.0, 0.9, 0.0], [0.9, 1.0, 0.0], [0.0, 0.0, 1.0]])  # the issue's non-diagonal SPD K1
W_STAR_MAX = 10.0
LIP_L = 1e6  # the Lipschitz constant tried for (z2^T)^dagger
LIP_RADIUS = 1e-3  # ... on the ball |z2| <= LIP_RADIUS
# rows of the lower-triangular factor L, in the order of the domain variable "L"
_L_INDEX = ((0, 0), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2))


# ---- quantified gains ---------------------------------------------------------------------------------------------
def diagonal_gain():
    """K1 = diag(k), k log-uniform in K1_DIAG_RANGE; pin k = 1 (the scenario's K1 = I)."""
    k = Var.new("k1", 3, K1_DIAG_RANGE[0], K1_DIAG_RANGE[1], log=True, positive=True)
    return k, ca.diag(k.symbol), [Pin("K1=I", {"k1": 1.0})]


def cholesky_entries(K1) -> np.ndarray:
    """The entries of L (order _L_INDEX) with L L^T + K1_EPS I = K1 (to pin a given SPD K1)."""
    L = np.linalg.cholesky(np.asarray(K1, dtype=float) - K1_EPS * np.eye(3))
    return np.array([L[i, j] for i, j in _L_INDEX])


def spd_gain():
    """K1 = L L^T + K1_EPS I over a box of lower-triangular L; pins: the issue's K1 and K1 = I."""
    lo = [L_DIAG_RANGE[0] if i == j else L_OFF_RANGE[0] for i, j in _L_INDEX]
    hi = [L_DIAG_RANGE[1] if i == j else L_OFF_RANGE[1] for i, j in _L_INDEX]
    Lv = Var.new("L", 6, lo, hi)
    L = ca.SX.zeros(3, 3)
    for n, (i, j) in enumerate(_L_INDEX):
        L[i, j] = Lv.symbol[n]
    K1 = L @ L.T + K1_EPS * ca.DM.eye(3)
    pins = [Pin("K1=[[1,.9,0],[.9,1,0],[0,0,1]]", {"L": cholesky_entries(K1_ISSUE)}),
            Pin("K1=I", {"L": cholesky_entries(np.eye(3))})]
    return Lv, K1, pins


def gain_domain(d, alpha1_K, gain_var, gain_pins, name):
    """tracking_domain(d) with the state reached through alpha1(t, eta; K1) and the gain a domain variable.

    The design's own alpha1 has the scenario's numeric K1; the substitution ``v = z2 + alpha1_K`` replaces it so
    that z2 is the error of the quantified design, ``z2 = v - alpha1_K``.
    """
    base = tracking_domain(d)
    z1, z2, t = base["z1"], base["z2"], base["t"]
    z2 = dataclasses.replace(z2, at_state=d.v - alpha1_K)
    substitute = [(d.v, z2.symbol + alpha1_K), (d.eta, z1.symbol + d.reference.eta_d)]
    return base.with_(variables=[z1, z2, t], substitute=substitute, extra_vars=[gain_var], extra_pins=gain_pins,
                      name=name)


def _coupling_13(z1, J, z2, Nb):
    """The terms z1^T I_i J z2 / (Nb_i^2 - z1_i^2) of (13).

    The denominator is written (Nb_i - z1_i)(Nb_i + z1_i): in exact arithmetic on the double Nb_i it is the
    denominator of V1's gradient (CasADi's derivative of log1p(-(z1_i/Nb_i)^2) has Nb_i^2 - z1_i^2 exactly,
    up to a constant relative factor), whereas Nb_i^2 - z1_i^2 with Nb_i^2 folded into a double constant is off
    by fl(Nb_i^2) - Nb_i^2 (3.3e-18 for Nb_x = 0.2), which next to the barrier is amplified by 1/(Nb_i^2 - z1_i^2).
    """
    Jz2 = J @ z2
    return [z1[i] * Jz2[i] / ((Nb[i] - z1[i]) * (Nb[i] + z1[i])) for i in range(3)]


GAIN_TEXT = {
    "diagonal": (r"K_1 = \mathrm{diag}(k),\ k_i \in [10^{-2}, 10^2]",
                 "K1 = diag(k), k_i log-uniform in [1e-2, 1e2]"),
    "spd": (r"K_1 = L L^T + 10^{-3} I\ (\text{every } K_1 = K_1^T > 0 \text{ in the box of } L)",
            "K1 = L L^T + 1e-3 I, L lower-triangular, diag in [0.1, 3], off-diagonal in [-3, 3]; pinned: "
            "K1 = [[1, .9, 0], [.9, 1, 0], [0, 0, 1]] and K1 = I"),
}


def _eq13_bound(ctx, family):
    d = ctx.design("sblf-ideal", "printed")
    gain_var, K1, pins = diagonal_gain() if family == "diagonal" else spd_gain()
    J, z1, Nb = d.vessel.J, d.z1, ca.DM(d.Nb)
    alpha1_K = alpha1_expr("sblf-ideal", "printed", J, z1, d.reference.eta_d_dot, K1, Nb)
    z2_K = d.v - alpha1_K
    dom = gain_domain(d, alpha1_K, gain_var, pins, f"sblf-ideal/printed alpha1, {family} K1")
    V1_dot = time_derivative(d.V1, d)  # along eta_dot = J v, v = z2 + alpha1_K through the domain
    cpl = _coupling_13(z1, J, z2_K, Nb)
    z1Kz1 = ca.dot(z1, K1 @ z1)
    rhs = -z1Kz1 + sum(cpl)
    tex, text = GAIN_TEXT[family]
    if family == "diagonal":
        cid, variant = "eq13-bound-diagonal-K1", "minimal"
        notes = ("expected: true (no counterexample). Under (12), V1_dot - coupling = -(Nb^T Nb - z1^T z1) sum_i z1_i"
                 " (K1 z1)_i/(Nb_i^2 - z1_i^2); for K1 = diag(k) each term is k_i z1_i^2 (Nb^T Nb - z1^T z1)/(Nb_i^2 "
                 "- z1_i^2) >= k_i z1_i^2 because Nb^T Nb - z1^T z1 = sum_j (Nb_j^2 - z1_j^2) >= Nb_i^2 - z1_i^2. "
                 "Variant minimal: the restriction to diagonal K1 is the smallest change to the printed quantifier "
                 f"that makes (13) true (as an inequality, coefficient 1). Gains: {text}.")
    else:
        cid, variant = "eq13-bound-spd-K1", "printed"
        notes = ("expected: false (counterexample). The paper's quantifier K1 = K1^T > 0: the residual is z1^T K1 z1 "
                 "- (Nb^T Nb - z1^T z1) sum_i z1_i (K1 z1)_i/(Nb_i^2 - z1_i^2), and a cross term z1_i (K1 z1)_i < 0 "
                 "(e.g. z1_x (z1_x + 0.9 z1_y) < 0 for the pinned K1, z1_y of opposite sign and |z1_y| > |z1_x|/0.9) "
                 "divided by Nb_i^2 - z1_i^2 grows without bound as |z1_i| -> Nb_i: the violation is unbounded on the"
                 " barrier box (~1/(Nb_x^2 - z1_x^2)). Failing the weaker inequality (coefficient 1) refutes the "
                 f"printed identity (13) with -3 a fortiori. Gains: {text}.")
    return Claim(
        cid,
        r"\dot V_1 \le -z_1^T K_1 z_1 + \sum_i \frac{z_1^T I_i J(\eta) z_2}{N_{b_1}^T I_i N_{b_1} - z_1^T I_i z_1}"
        r"\ \text{under } \alpha_1 = J^T[-(N_{b_1}^T N_{b_1} - z_1^T z_1) K_1 z_1 + \dot\eta_d]\ (12),\ " + tex,
        V1_dot, rhs, dom, kind="inequality", variant=variant,
        title=f"(13) as an inequality under the printed alpha1 (12), for every {family} K1",
        scale=derivative_magnitude(d.V1, d) + ca.fabs(z1Kz1) + sum(ca.fabs(c) for c in cpl),
        notes=notes,
    )


def _eq19_bound(ctx, family):
    d = ctx.design("sblf-ideal", "minimal")
    gain_var, K1, pins = diagonal_gain() if family == "diagonal" else spd_gain()
    ves = d.vessel
    J, z1, Nb, M, K2 = ves.J, d.z1, ca.DM(d.Nb), ca.DM(ves.M), ca.DM(d.K2)
    alpha1_K = alpha1_expr("sblf-ideal", "printed", J, z1, d.reference.eta_d_dot, K1, Nb)
    alpha1_dot_K = alpha1_dot_expr(alpha1_K, d.eta, d.v, d.t, J)
    z2_K = d.v - alpha1_K
    V2_K = d.V1 + 0.5 * ca.dot(z2_K, M @ z2_K)
    # (18) with the coupling term J^T Lambda^-1 z1 (the minimal/corrected variant's; it does not depend on K1)
    tau_K = ves.forces() + M @ alpha1_dot_K - K2 @ z2_K - coupling_expr("sblf-ideal", "minimal", J, z1, Nb)
    v_dot = ves.v_dot(tau_K)
    V2_dot = time_derivative(V2_K, d, v_dot=v_dot)
    rhs = -ca.dot(z1, K1 @ z1) - ca.dot(z2_K, K2 @ z2_K)
    dom = gain_domain(d, alpha1_K, gain_var, pins, f"sblf-ideal/minimal, {family} K1")
    tex, text = GAIN_TEXT[family]
    k2 = ", ".join(f"{x:g}" for x in np.diag(d.K2))
    if family == "diagonal":
        variant = "minimal"
        notes = ("expected: true (no counterexample). Along (18) with J^T Lambda^-1 z1 the coupling and the model "
                 "terms cancel exactly: V2_dot + z2^T K2 z2 = -(Nb^T Nb - z1^T z1) sum_i z1_i (K1 z1)_i/(Nb_i^2 - "
                 f"z1_i^2), the expression of eq13-bound, <= -z1^T K1 z1 for diagonal K1. Gains: {text}; K2 = "
                 f"diag({k2}) (the scenario's). The law's coupling is the package's coupling_expr, denominator "
                 "barrier_gap = (Nb_i - z1_i)(Nb_i + z1_i): no folded Nb_i^2, so it cancels V1's coupling exactly "
                 "(a folded fl(Nb_i^2) would leave the relative (fl(Nb_i^2) - Nb_i^2)/(Nb_i^2 - z1_i^2), 3.3e-18 "
                 "for Nb_x, which outgrows the margin within ~1e-11 of the barrier; the verifier also reads folded "
                 "constants exactly, verify/constants.py).")
    else:
        variant = "printed"
        notes = ("expected: false (counterexample), exactly where eq13-bound-spd-K1 is (the z2 terms cancel, V2_dot +"
                 " z2^T K2 z2 is the same expression); the violation is unbounded next to the barrier. (19) as an "
                 "inequality is false for the paper's K1 = K1^T > 0 even with the corrected coupling term; with the "
                 f"printed coupling (eq19-law18) it fails already at K1 = I. Gains: {text}; K2 = diag({k2}) (the "
                 "scenario's).")
    return Claim(
        "eq19-bound",
        r"\dot V_2 \le -z_1^T K_1 z_1 - z_2^T K_2 z_2\ \text{under the printed } \alpha_1\ (12)\ \text{and }"
        r"\tau = Cv + Dv + g - d + M\dot\alpha_1 - K_2 z_2 - J^T\Lambda^{-1} z_1,\ " + tex,
        V2_dot, rhs, dom, kind="inequality", variant=variant,
        title=f"(19) as an inequality for every {family} K1 (printed alpha1, corrected coupling)",
        scale=derivative_magnitude(V2_K, d, v_dot=v_dot) + ca.fabs(rhs),
        notes=notes,
    )


# ---- (20) with the literal I_psi denominator ----------------------------------------------------------------------
def _eq20_literal(ctx):
    sc0 = ctx.scenario
    gamma, sigma = sc0.gamma, sc0.sigma
    d = ctx.design("sblf-nn", "corrected", pinv_mode="exact", eq20_y_denominator="psi")
    dom = tracking_domain(d)
    ws = Var.new("W_star", d.W.shape[0], -W_STAR_MAX, W_STAR_MAX, typical=(-1.0, 1.0))
    Nb = ca.DM(d.Nb)
    # next to the literal denominator's zero Nb_psi^2 - z1_y^2 = 0, inside the barrier box (|z1_y| < Nb_y)
    z1_sing = [0.5 * float(d.Nb[0]), float(d.Nb[2]) * (1.0 - 1e-6), 0.5 * float(d.Nb[2])]
    dom = dom.with_(extra_vars=[ws], extra_pins=[Pin("W~=0", {"W_star": 0.0, "W_hat": 0.0}),
                                                 Pin("z1_y~Nb_psi", {"z1": z1_sing}, base=("main",))])
    W_star = ws.symbol
    K1, K2 = ca.DM(d.K1), ca.DM(d.K2)
    z1, z2 = d.z1, d.z2
    Wt, Wh = weight_blocks(d, d.W - W_star), weight_blocks(d, d.W)
    sig_term = [sigma[i] * ca.dot(Wt[i], Wh[i]) for i in range(3)]
    V2 = augmented_v2(d, W_star, gamma)
    v_dot = d.vessel.v_dot(d.tau)
    V2_dot = time_derivative(V2, d, v_dot=v_dot, W_dot=d.W_dot)
    eps = nn_error(d, W_star)
    s = ca.dot(z2, d.pinv)
    z1Kz1 = ca.dot(z1, K1 @ z1)
    den = Nb**2 - z1**2
    pinv_terms = [Nb[i] ** 2 * s * z1Kz1 / den[i] for i in range(3)]
    # the term the literal law puts in V2_dot instead of pinv_terms[1] (for the scale: it is what is cancelled)
    literal_y = Nb[1] ** 2 * s * z1Kz1 / (Nb[2] ** 2 - z1[1] ** 2)
    rhs = -z1Kz1 - ca.dot(z2, K2 @ z2) - sum(pinv_terms) - ca.dot(z2, eps) - sum(sig_term)
    scale = (derivative_magnitude(V2, d, v_dot=v_dot, W_dot=d.W_dot) + ca.fabs(z1Kz1) + ca.fabs(ca.dot(z2, K2 @ z2))
             + sum(ca.fabs(t) for t in pinv_terms) + ca.fabs(literal_y)
             + ca.fabs(z2).T @ (ca.fabs(d.f_model) + ca.fabs(eps)) + sum(ca.fabs(t) for t in sig_term))
    return Claim(
        "eq20-literal",
        r"\dot V_2 = -z_1^T K_1 z_1 - z_2^T K_2 z_2 - \sum_i \frac{N_{b_1,i}^2 z_2^T (z_2^T)^\dagger z_1^T K_1 z_1}"
        r"{N_{b_1,i}^2 - z_{1,i}^2} - z_2^T \varepsilon(Z) - \sum_i \varsigma_i \tilde W_i^T \hat W_i\ "
        r"\text{under (20) with the printed } \frac{N_{b_1}^T I_y N_{b_1} (z_2^T)^\dagger z_1^T K_1 z_1}"
        r"{N_{b_1}^T I_\psi N_{b_1} - z_1^T I_y z_1}\ \text{(corrected (12), coupling } J^T\Lambda^{-1} z_1)",
        V2_dot, rhs, dom, variant="printed",
        title="the corrected (24) under (20) read literally (I_psi in the second pseudo-inverse term's denominator)",
        scale=scale,
        notes=("expected: false (counterexample). interpretation.eq20_y_denominator = psi, otherwise the corrected "
               "laws (exact Moore-Penrose inverse). V2_dot - rhs = -s z1^T K1 z1 Nb_y^2 [1/(Nb_psi^2 - z1_y^2) - "
               "1/(Nb_y^2 - z1_y^2)], s = z2^T (z2^T)^dagger: nonzero wherever z2 != 0 and z1 != 0, and singular at "
               "|z1_y| = Nb_psi = pi/4, inside the constraint set |z1_y| < Nb_y = 1 (pinned next to it); beyond it "
               "the term changes sign and destabilises. With the default reading I_y it is eq24 (corrected), which is"
               " true."),
    )


# ---- beta of (34) is a state --------------------------------------------------------------------------------------
def beta_printed(z2, d1, eps_bar, omega_m, sigma):
    """beta of (34) as printed: |z2|^2/(2 d1) + d1 |eps_bar|^2/2 + 1/2 sum_i sigma_i omega_im^2."""
    return (ca.dot(z2, z2) / (2 * d1) + d1 * ca.dot(eps_bar, eps_bar) / 2
            + 0.5 * sum(float(sigma[i]) * omega_m[i] ** 2 for i in range(3)))


def _eq34_beta(ctx):
    sigma = ctx.scenario.sigma
    za = Var.new("z2_a", 3, -100.0, 100.0, typical=(-5.0, 5.0), unit="m/s, m/s, rad/s")
    zb = Var.new("z2_b", 3, -100.0, 100.0, typical=(-5.0, 5.0), unit="m/s, m/s, rad/s")
    d1 = Var.new("d1", 1, 1e-3, 1e3, log=True)
    eb = Var.new("eps_bar", 3, 0.0, 1e3, typical=(0.0, 100.0), unit="N, N, N m")
    om = Var.new("omega_m", 3, 0.0, 100.0, typical=(0.0, 10.0))
    dom = Domain([za, zb, d1, eb, om], shells=[Shell("z2_a~0", {"z2_a": near_zero((1e-12, 1e-3))})],
                 pins=[Pin("z2_b=0", {"z2_b": 0.0})], name="two states z2_a, z2_b; constants d1, eps_bar, omega_m")
    ba = beta_printed(za.symbol, d1.symbol, eb.symbol, om.symbol, sigma)
    bb = beta_printed(zb.symbol, d1.symbol, eb.symbol, om.symbol, sigma)
    return Claim(
        "eq34-beta-constant",
        r"\beta(z_{2,a}) = \beta(z_{2,b}),\ \beta = \|z_2\|^2/2d_1 + d_1\|\bar\varepsilon\|^2/2 + \tfrac12\sum_i "
        r"\sigma_i\omega_{im}^2\ \text{(34): } \beta \text{ is a constant}",
        ba, bb, dom, variant="printed",
        title="beta of (34) as printed does not depend on the state",
        scale=ca.fabs(ba) + ca.fabs(bb),
        notes=("expected: false (counterexample) wherever |z2_a| != |z2_b|: beta(z2_a) - beta(z2_b) = (|z2_a|^2 - "
               "|z2_b|^2)/(2 d1), and d beta/d z2 = z2/d1 != 0. The proof solves V2_dot <= -alpha V2 + beta as a "
               "linear differential inequality with constant beta (V2(t) <= beta/alpha + V2(0)); with |z2|^2/(2 d1) "
               "in beta it is not one. The corrected (34) (bounds.py) moves |z2|^2/(2 d1) into alpha's z2 entry."),
    )


# ---- (z2^T)^dagger is not locally Lipschitz at 0 ------------------------------------------------------------------
def _eq20_pinv_lipschitz(ctx):
    za = Var.new("z2_a", 3, -LIP_RADIUS, LIP_RADIUS, unit="m/s, m/s, rad/s")
    zb = Var.new("z2_b", 3, -LIP_RADIUS, LIP_RADIUS, unit="m/s, m/s, rad/s")
    a, b = za.symbol, zb.symbol
    ball = [LIP_RADIUS**2 - ca.dot(a, a), LIP_RADIUS**2 - ca.dot(b, b)]
    dom = Domain([za, zb], assume=ball,
                 shells=[Shell("z2_a~0", {"z2_a": near_zero((1e-12, 1e-4))}),
                         Shell("both~0", {"z2_a": near_zero((1e-12, 1e-4)), "z2_b": near_zero((1e-12, 1e-4))})],
                 pins=[Pin("z2_b=0", {"z2_b": 0.0})], name=f"|z2_a|, |z2_b| <= {LIP_RADIUS:g}")
    pa, pb = pinv_row(a, "exact", 0.0), pinv_row(b, "exact", 0.0)
    lhs = ca.norm_2(pa - pb)
    rhs = LIP_L * ca.norm_2(a - b)
    return Claim(
        "eq20-pinv-lipschitz",
        r"\|(z_{2,a}^T)^\dagger - (z_{2,b}^T)^\dagger\| \le L \|z_{2,a} - z_{2,b}\|,\ L = 10^6,\ "
        r"\|z_{2,a}\|, \|z_{2,b}\| \le 10^{-3}\ \text{(locally Lipschitz at } z_2 = 0\text{, Lemma 3.2)}",
        lhs, rhs, dom, kind="inequality", variant="printed",
        title="the Moore-Penrose (z2^T)^dagger of (20) is locally Lipschitz at z2 = 0 (as Lemma 3.2 needs)",
        scale=ca.fabs(lhs) + ca.fabs(rhs),
        notes=("expected: false (counterexample) for every L and every ball. (z2^T)^dagger = z2/|z2|^2 (0 at 0) has "
               "|(z2^T)^dagger| = 1/|z2| (growth rate: unbounded as z2 -> 0, and a jump at z2 = 0, so it is not even "
               "continuous there), and for a, b != 0 the inversion identity |pinv(a) - pinv(b)| = |a - b|/(|a||b|) "
               f"makes the Lipschitz quotient 1/(|a||b|) > L = {LIP_L:g} wherever |a||b| < 1/L = {1 / LIP_L:g}, i.e. "
               f"on most of the ball |z2| <= {LIP_RADIUS:g}. tau of (20) contains (z2^T)^dagger z1^T K1 z1 sum_i "
               "Nb_i^2/den_i, so for z1 != 0 the closed-loop vector field is discontinuous at z2 = 0 and Lemma 3.2's "
               "hypothesis (h locally Lipschitz in the state) fails; existence of solutions there needs another "
               "argument (Filippov, or the regularised z2/(|z2|^2 + delta) of pinv.mode = regularised, which is "
               "Lipschitz)."),
    )


def _corrected_family(ctx, which):
    """(13) and (19) corrected, as identities, for every K1 = L L^T + 1e-3 I in the box of L: the corrected alpha1
    (Lambda K1 z1) and the corrected law (18) with the coupling J^T Lambda^-1 z1, rebuilt with the symbolic K1."""
    d = ctx.design("sblf-ideal", "corrected")
    gain_var, K1, pins = spd_gain()
    ves = d.vessel
    J, z1, Nb, M, K2 = ves.J, d.z1, ca.DM(d.Nb), ca.DM(ves.M), ca.DM(d.K2)
    alpha1_K = alpha1_expr("sblf-ideal", "corrected", J, z1, d.reference.eta_d_dot, K1, Nb)
    z2_K = d.v - alpha1_K
    dom = gain_domain(d, alpha1_K, gain_var, pins, "sblf-ideal/corrected, SPD K1")
    tex = GAIN_TEXT["spd"][0]
    z1Kz1 = ca.dot(z1, K1 @ z1)
    if which == "eq13":
        V1_dot = time_derivative(d.V1, d)
        cpl = _coupling_13(z1, J, z2_K, Nb)
        return Claim(
            "eq13-spd-K1", r"\dot V_1 = -z_1^T K_1 z_1 + z_1^T \Lambda^{-1} J(\eta) z_2\ \text{under the corrected } "
                           r"\alpha_1 = J^T[-\Lambda K_1 z_1 + \dot\eta_d],\ " + tex,
            V1_dot, -z1Kz1 + sum(cpl), dom, kind="identity", variant="corrected",
            title="the corrected (13) for every SPD K1 (the paper's quantifier)",
            scale=derivative_magnitude(d.V1, d) + ca.fabs(z1Kz1) + sum(ca.fabs(c) for c in cpl),
            notes="an identity of rational functions in the entries of L: the exact test covers every K1 = L L^T + "
                  "1e-3 I, not only the box the sampler draws from")
    alpha1_dot_K = alpha1_dot_expr(alpha1_K, d.eta, d.v, d.t, J)
    V2_K = d.V1 + 0.5 * ca.dot(z2_K, M @ z2_K)
    tau_K = ves.forces() + M @ alpha1_dot_K - K2 @ z2_K - coupling_expr("sblf-ideal", "corrected", J, z1, Nb)
    v_dot = ves.v_dot(tau_K)
    V2_dot = time_derivative(V2_K, d, v_dot=v_dot)
    rhs = -z1Kz1 - ca.dot(z2_K, K2 @ z2_K)
    return Claim(
        "eq19-spd-K1", r"\dot V_2 = -z_1^T K_1 z_1 - z_2^T K_2 z_2\ \text{along the corrected (18)},\ " + tex,
        V2_dot, rhs, dom, kind="identity", variant="corrected",
        title="the corrected (19) for every SPD K1", scale=derivative_magnitude(V2_K, d, v_dot=v_dot) + ca.fabs(rhs),
        notes="an identity in the entries of L (and K2 the scenario's): every K1 = L L^T + 1e-3 I")


def claims(ctx):
    return [
        _corrected_family(ctx, "eq13"),
        _corrected_family(ctx, "eq19"),
        _eq13_bound(ctx, "diagonal"),
        _eq13_bound(ctx, "spd"),
        _eq19_bound(ctx, "spd"),
        _eq19_bound(ctx, "diagonal"),
        _eq20_literal(ctx),
        _eq34_beta(ctx),
        _eq20_pinv_lipschitz(ctx),
    ]
