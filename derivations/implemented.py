"""What the regularised pseudo-inverse of the implemented law costs in (24) and (34), at z2 != 0 (issue 19, item 7).

The derivation uses the Moore-Penrose inverse (z2^T)^dagger = z2/|z2|^2 (0 at z2 = 0), so that
s := z2^T (z2^T)^dagger = 1 for z2 != 0 (eq. (25)). Every simulation uses the regularised inverse of the
configuration (config keys ``pinv.mode = "regularised"``, ``pinv.delta``; ``design.derive.pinv_row``):

    (z2^T)^dagger_delta = z2/(|z2|^2 + delta),   s_delta := z2^T (z2^T)^dagger_delta = |z2|^2/(|z2|^2 + delta),

delta = 1e-6 (m/s)^2 in the scenario, i.e. sqrt(delta) = 1e-3 m/s. eq25-impl and eq34-impl (adaptive.py,
bounds.py) are refuted at z2 = 0 (and eq34-impl at a barrier gap 1e-300), which says nothing about what the
regularisation costs where the vessel actually is. These claims state that cost.

Units. z1 = eta - eta_d in (m, m, rad), z2 = v - alpha1 in (m/s, m/s, rad/s), delta in (m/s)^2 (|z2|^2 mixes
(m/s)^2 and (rad/s)^2, as the paper's z2^T does). V1 = (1/2) sum_i log(Nb_i^2/(Nb_i^2 - z1_i^2)) is
dimensionless, so V1_dot and the barrier term B below are in 1/s (K1 read as 1/(m^2 s), 1/(rad^2 s)); the
kinetic part z2^T M z2/2 of V2 is in J and its derivative in W. The paper adds the two: V2 and V2_dot have no
single unit, and every number here is the SI value that the claims of (24) and (34) compare.

Notation. B := z1^T K1 z1 sum_i Nb_i^2/(Nb_i^2 - z1_i^2) >= 0, the barrier damping that the (z2^T)^dagger terms
of (20) inject into V2_dot as -s B (it is what turns -z1^T K1 z1 into the -lambda_min(K1) Nb_i^2 z1_i^2/den_i
terms of (26)-(30)). With the exact inverse the law supplies all of it (s = 1); with the regularised one a
fraction s_delta, and the rest

    R_delta := (1 - s_delta) B = delta/(|z2|^2 + delta) B >= 0

is left in V2_dot. Nothing else changes: the coupling z1^T Lambda^-1 J z2 of V1_dot is cancelled by the
J^T Lambda^-1 z1 term of the corrected (20), which does not involve (z2^T)^dagger (eq24-impl-cost, proved, has
no other residual).

Claims (all about the implemented, regularised inverse; "corrected" = the corrected laws (12), (20)):

- eq25-impl-s          s_delta = |z2|^2/(|z2|^2 + delta), every z2 (z2 = 0 included): identity.
- eq25-impl-deficit    1 - s_delta <= delta/|z2|^2 for z2 != 0: the fraction of the damping lost.
- eq25-impl-half-sign  s_delta - 1/2 = (|z2|^2 - delta)/(2(|z2|^2 + delta)): identity; the sign of s_delta - 1/2 is
                       that of |z2|^2 - delta, so s_delta >= 1/2 iff |z2| >= sqrt(delta) = 1e-3 m/s.
- eq25-impl-half       s_delta >= 1/2 on |z2|^2 >= delta (the "if").
- eq25-impl-below      s_delta <= 1/2 - (delta - |z2|^2)/(4 delta) on |z2|^2 <= delta, hence s_delta < 1/2 wherever
                       |z2|^2 < delta (the "only if", quantitatively).
- eq24-impl-cost       V2_dot along the closed loop of the implemented law = (24) with s = 1 + R_delta: identity on
                       the full closed loop (z1, z2, t, W_hat, W*), z2 = 0 included (there R_delta = B).
- eq24-impl-cost-bound |R_delta| <= (delta/|z2|^2) B on z2 != 0 (z1 in the barrier box).
- eq24-impl-cost-loop  chain of the two: |V2_dot - (24)_{s=1}| <= (delta/|z2|^2) B along the closed loop, z2 != 0.
- eq34-impl-cost-1pct  R_delta <= 0.01 B on |z2| >= 1e-2 m/s = 10 sqrt(delta) (sharp constant 1/101).
- eq34-impl-cost-composed  the corrected (34) for the implemented law with the extra term: V2_dot <= -alpha V2 +
                       beta + 0.01 B on |z2| >= 1e-2 m/s, alpha and beta of the corrected (34), as a chain: eq24
                       (corrected, exact inverse), eq34-chain (corrected), eq24-impl-cost and eq34-impl-cost-1pct.
- eq34-impl-far-z1     the z1 part with s_delta, -z1^T K1 z1 - s_delta B <= -0.99 lambda_min(K1) sum_i Nb_i^2
                       z1_i^2/den_i on |z2| >= 1e-2 m/s: at the configured gains the lost 1 % of B is absorbed by
                       (34), which needs only alpha <= 2 lambda_min(K1) s_delta Nb_i^2 (>= 0.079 here) while alpha = 1e-3.

eq34-impl-cost-1pct and eq34-impl-far-z1 are stated in z1 and q := |z2|^2 in [1e-4, 3e4] (m/s)^2: they depend on
z2 only through |z2|^2 (eq25-impl-s), and with q a variable the bound q >= 1e-4 is a box side, which the
sign-evident normal form uses (as the assumption |z2|^2 >= 1e-4 on a vector z2 it does not).

What `sblf verify --claims '*-impl-*'` finds: every eq25-impl-* claim, eq24-impl-cost-bound, eq34-impl-cost-1pct
and eq34-impl-far-z1 proved (exact zero test or sign-evident normal form); eq24-impl-cost proved (exact zero test
on the full closed loop, GF(p), 8 branch combinations); the chain eq24-impl-cost-loop proved by composition;
and the chain eq34-impl-cost-composed proved from eq34-chain. The direct closed-loop statements (3080 variables,
~1e5 instructions) are not in the default set: no prover decides them and their sampling cost ~100 s each.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from sblf_tools.design.derive import pinv_row
from sblf_tools.model.barrier import barrier_gap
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

GAP = 1e-300  # the barrier box |z1_i| < Nb_i closed at gap coordinate 1 - z1_i^2/Nb_i^2 >= 1e-300 (as bounds.py)
W_MAX = 10.0  # |W*_ij| <= 10 (as adaptive.py, bounds.py)
Z2_FAR = 1e-2  # m/s: |z2| >= Z2_FAR = 10 sqrt(delta) for delta = 1e-6 (m/s)^2
FRACTION = 0.01  # R_delta <= FRACTION * B on |z2| >= Z2_FAR (sharp: delta/(Z2_FAR^2 + delta) = 1/101)
NONZERO = 1e-300  # z2 != 0 stated as |z2|^2 >= 1e-300 (as bounds.py's corrected (27), (34))

UNITS = ("units: z1 in (m, m, rad), z2 in (m/s, m/s, rad/s), delta in (m/s)^2; V1 is dimensionless, so B and "
         "R_delta are in 1/s (the unit of V1_dot, K1 read as 1/(m^2 s), 1/(rad^2 s)); V2_dot adds them to the "
         "kinetic part's W as SI numbers, as the paper does")


def _z2_var(lim=100.0, typical=5.0):
    return Var.new("z2", 3, -lim, lim, typical=(-min(typical, lim), min(typical, lim)), unit="m/s, m/s, rad/s")


def _error_domain(Nb, *, assume=(), name="z1, z2"):
    """z1 in the open barrier box, z2 in [-100, 100]^3 (main sampling [-5, 5]^3), shells next to the barrier,
    next to z2 = 0 and large z2."""
    Nb = np.asarray(Nb, dtype=float)
    z1 = Var.new("z1", 3, -Nb, Nb, gap=GAP, unit="m, m, rad")
    z2 = _z2_var()
    small = {"z2": near_zero((1e-12, 1e-3))}
    shells = [
        Shell("barrier", {"z1": near_bound((GAP, 1e-2))}),
        Shell("small z2", small),
        Shell("barrier&small z2", {"z1": near_bound((GAP, 1e-2)), **small}),
        Shell("large z2", {"z2": magnitude_band(5.0, 100.0)}),
    ]
    pins = [Pin("z1=0", {"z1": 0.0})]
    dom = Domain([z1, z2], shells=shells, pins=pins, name=name)
    if assume:
        dom = dom.with_(extra_assume=[a(z1.symbol, z2.symbol) for a in assume])
    return dom, z1.symbol, z2.symbol


def barrier_damping(z1, K1, Nb):
    """B = z1^T K1 z1 sum_i Nb_i^2/(Nb_i^2 - z1_i^2): the term -s B the (z2^T)^dagger terms of (20) put in V2_dot."""
    den = barrier_gap(z1, Nb)
    return ca.dot(z1, K1 @ z1) * ca.sum1(Nb**2 / den)


def s_delta(z2, delta):
    """z2^T (z2^T)^dagger_delta with the package's regularised pseudo-inverse."""
    return ca.dot(z2, pinv_row(z2, "regularised", delta))


def claims(ctx):
    sc = ctx.scenario
    delta = float(sc.pinv_delta) if sc.pinv_delta > 0 else 1e-6
    src = (f"pinv.mode = {sc.pinv_mode!r}, pinv.delta = {delta:g} (m/s)^2"
           + ("" if sc.pinv_mode == "regularised" else "; these claims use the regularised inverse with this delta"))
    Nb = ca.DM(sc.Nb)
    K1 = ca.DM(sc.K1)
    lmin1 = float(np.linalg.eigvalsh(np.asarray(sc.K1, dtype=float)).min())
    far2 = Z2_FAR**2
    out = []

    # ---- 1. s_delta in z2 alone ---------------------------------------------------------------------------
    z2v = _z2_var()
    z2 = z2v.symbol
    n2 = ca.dot(z2, z2)
    s = s_delta(z2, delta)
    dom_all = Domain([z2v], shells=[Shell("z2~0", {"z2": near_zero((1e-12, 1e-2))}),
                                     Shell("|z2|~sqrt(delta)", {"z2": magnitude_band(1e-4, 1e-2, axes="all")})],
                     pins=[Pin("z2=0", {"z2": 0.0}, n=1)], name="z2")
    out.append(Claim(
        "eq25-impl-s", r"z_2^T (z_2^T)^\dagger_\delta = \frac{|z_2|^2}{|z_2|^2 + \delta},\ "
                       r"(z_2^T)^\dagger_\delta := \frac{z_2}{|z_2|^2 + \delta}",
        s, n2 / (n2 + delta), dom_all, title="s_delta: what z2^T (z2^T)^dagger is for the implemented inverse",
        notes=f"{src}. s_delta is 0 at z2 = 0, 1/2 at |z2| = sqrt(delta) = {np.sqrt(delta):g} m/s, "
              f"1 - 1e-4 at |z2| = 0.1 m/s; (25) with the exact inverse has 1 for every z2 != 0",
    ))
    dom_nz = dom_all.with_(extra_assume=[n2 - NONZERO], drop_pins=("z2=0",), name="z2 != 0")
    out.append(Claim(
        "eq25-impl-deficit", r"1 - z_2^T (z_2^T)^\dagger_\delta \le \frac{\delta}{|z_2|^2},\ z_2 \ne 0",
        1 - s, delta / n2, dom_nz, kind="inequality",
        title="the fraction of (25) the regularised inverse misses",
        notes=f"{src}. 1 - s_delta = delta/(|z2|^2 + delta) exactly, so the bound is tight to a factor "
              f"1 + delta/|z2|^2: <= 1 % at |z2| >= 1e-2 m/s, <= 1e-4 at |z2| >= 0.1 m/s (|z2| in m/s, rad/s)",
    ))
    out.append(Claim(
        "eq25-impl-half-sign", r"z_2^T (z_2^T)^\dagger_\delta - \tfrac12 = \frac{|z_2|^2 - \delta}{2(|z_2|^2 + \delta)}",
        s - 0.5, (n2 - delta) / (2 * (n2 + delta)), dom_all, title="the sign of s_delta - 1/2 is that of |z2|^2 - delta",
        notes=f"{src}. The denominator is > 0, so s_delta >= 1/2 iff |z2| >= sqrt(delta) = {np.sqrt(delta):g} m/s "
              f"(both directions at once; eq25-impl-half and eq25-impl-below state them as inequalities)",
    ))
    dom_half = dom_all.with_(extra_assume=[n2 - delta], drop_pins=("z2=0",), name="|z2|^2 >= delta")
    out.append(Claim(
        "eq25-impl-half", r"z_2^T (z_2^T)^\dagger_\delta \ge \tfrac12\ \text{for}\ |z_2|^2 \ge \delta",
        s, ca.SX(0.5), dom_half, kind="inequality", sense=">=",
        title="above |z2| = sqrt(delta) the implemented law supplies at least half of the barrier damping",
        notes=f"{src}: |z2| >= {np.sqrt(delta):g} m/s (rad/s for yaw). Equality at |z2|^2 = delta",
    ))
    lim = 2 * np.sqrt(delta)
    z2b = _z2_var(lim=lim, typical=lim)
    nb2 = ca.dot(z2b.symbol, z2b.symbol)
    dom_below = Domain([z2b], assume=[delta - nb2],
                       shells=[Shell("z2~0", {"z2": near_zero((1e-12, 1e-4))})],
                       pins=[Pin("z2=0", {"z2": 0.0}, n=1)], name="|z2|^2 <= delta")
    out.append(Claim(
        "eq25-impl-below",
        r"z_2^T (z_2^T)^\dagger_\delta \le \tfrac12 - \frac{\delta - |z_2|^2}{4\delta}\ \text{for}\ |z_2|^2 \le \delta"
        r"\ (\text{so}\ < \tfrac12\ \text{for}\ |z_2|^2 < \delta)",
        s_delta(z2b.symbol, delta), 0.5 - (delta - nb2) / (4 * delta), dom_below, kind="inequality",
        title="below |z2| = sqrt(delta) the implemented law supplies less than half of the barrier damping",
        notes=f"{src}. The residual is -(delta - |z2|^2)^2/(4 delta (|z2|^2 + delta)): the inequality holds for every "
              f"z2; on |z2|^2 < delta its right side is < 1/2, the converse of eq25-impl-half. At z2 = 0: s = 0 <= 1/4",
    ))

    # ---- 2. the cost in (24): the full closed loop ----------------------------------------------------------
    d = (ctx.design("sblf-nn", "corrected") if sc.pinv_mode == "regularised"
         else ctx.design("sblf-nn", "corrected", pinv_mode="regularised", pinv_delta=delta))
    dsc = ctx.design_scenario(d)
    gamma, sigma = dsc.gamma, dsc.sigma
    dom = tracking_domain(d)
    ws = Var.new("W_star", d.W.shape[0], -W_MAX, W_MAX, typical=(-1.0, 1.0))
    dom = dom.with_(extra_vars=[ws], extra_pins=[Pin("W~=0", {"W_star": 0.0, "W_hat": 0.0})])
    W_star = ws.symbol
    z1d, z2d = d.z1, d.z2
    K2d = ca.DM(d.K2)
    Wt = weight_blocks(d, d.W - W_star)
    Wh = weight_blocks(d, d.W)
    sig_term = [sigma[i] * ca.dot(Wt[i], Wh[i]) for i in range(3)]
    V2 = augmented_v2(d, W_star, gamma)
    v_dot = d.vessel.v_dot(d.tau)
    V2_dot = time_derivative(V2, d, v_dot=v_dot, W_dot=d.W_dot)
    eps = nn_error(d, W_star)
    Nbd, K1d = ca.DM(d.Nb), ca.DM(d.K1)
    z1Kz1 = ca.dot(z1d, K1d @ z1d)
    Bd = barrier_damping(z1d, K1d, Nbd)
    nd = ca.dot(z2d, z2d)
    Rd = delta / (nd + delta) * Bd
    rhs24 = -z1Kz1 - ca.dot(z2d, K2d @ z2d) - Bd - ca.dot(z2d, eps) - sum(sig_term)
    mag = derivative_magnitude(V2, d, v_dot=v_dot, W_dot=d.W_dot)
    scale24 = (mag + ca.fabs(z1Kz1) + ca.fabs(ca.dot(z2d, K2d @ z2d)) + ca.fabs(Bd) + ca.fabs(Rd)
               + ca.fabs(z2d).T @ (ca.fabs(d.f_model) + ca.fabs(eps)) + sum(ca.fabs(t) for t in sig_term))
    out.append(Claim(
        "eq24-impl-cost",
        r"\dot V_2 = \underbrace{-z_1^T K_1 z_1 - z_2^T K_2 z_2 - B - z_2^T\varepsilon(Z) - \sum_i \varsigma_i \tilde W_i^T"
        r" \hat W_i}_{(24),\ z_2^T (z_2^T)^\dagger = 1} + R_\delta,\ B = z_1^T K_1 z_1 \sum_i \frac{N_{b_1,i}^2}"
        r"{N_{b_1,i}^2 - z_{1,i}^2},\ R_\delta = \frac{\delta}{|z_2|^2 + \delta} B\ \text{under the implemented (20)}",
        V2_dot, rhs24 + Rd, dom, variant="corrected",
        title="V2_dot of the implemented law: (24) with s = 1 plus the damping the regularised inverse leaves out",
        scale=scale24,
        notes=f"{src}; corrected laws (12), (20). R_delta = (1 - s_delta) B >= 0 is the only difference from the "
              "exact-inverse (24) at z2 != 0 (the coupling is cancelled by J^T Lambda^-1 z1, not by the "
              "pseudo-inverse); at z2 = 0 R_delta = B and the identity is (24) with s = 0. " + UNITS,
        along=Along(d, dsc, V=V2, fixed={"W_star": 0.0}, note="W* = 0 along the trajectory"),
    ))

    dom_e, z1, z2e = _error_domain(sc.Nb, assume=[lambda a, b: ca.dot(b, b) - NONZERO], name="z1, z2 != 0")
    B = barrier_damping(z1, K1, Nb)
    ne = ca.dot(z2e, z2e)
    R = (1 - s_delta(z2e, delta)) * B
    out.append(Claim(
        "eq24-impl-cost-bound",
        r"|R_\delta| = |1 - z_2^T (z_2^T)^\dagger_\delta|\, B \le \frac{\delta}{|z_2|^2} B,\ z_2 \ne 0,\ |z_1| < N_{b_1}",
        ca.fabs(R), delta / ne * B, dom_e, kind="inequality", variant="corrected",
        title="the residual of the implemented (24) is at most delta/|z2|^2 of the barrier damping",
        scale=delta / ne * B,
        notes=f"{src}. B = z1^T K1 z1 sum_i Nb_i^2/(Nb_i^2 - z1_i^2) >= 0 (K1 >= 0, den_i > 0), R_delta = "
              "(1 - s_delta) B built with the package's pinv_row. Follows from eq25-impl-deficit. " + UNITS,
    ))
    out.append(Chain(
        "eq24-impl-cost-loop",
        r"|\dot V_2 - (24)_{z_2^T (z_2^T)^\dagger = 1}| \le \frac{\delta}{|z_2|^2} z_1^T K_1 z_1 \sum_i "
        r"\frac{N_{b_1,i}^2}{N_{b_1,i}^2 - z_{1,i}^2}\ \text{along the implemented closed loop},\ z_2 \ne 0",
        [Link("eq24-impl-cost", "corrected", why="V2_dot - (24)_{s=1} = R_delta (full closed loop, exact)"),
         Link("eq24-impl-cost-bound", "corrected", role="combine",
              why="|R_delta| <= (delta/|z2|^2) B, a function of (z1, z2) only")],
        variant="corrected", title="what the regularisation costs in (24), along the closed loop",
        notes=f"{src}. At |z2| = 1e-2 m/s the implemented V2_dot exceeds the exact-inverse one by at most 1 % of B, at "
              "0.1 m/s by 1e-4 of B",
    ))

    # ---- 3. the cost in (34) ------------------------------------------------------------------------------
    # R_delta and the z1 part depend on z2 only through q := |z2|^2 (eq25-impl-s, proved, for the package's
    # pinv_row): the domain is z1 and q in [1e-4, 3e4] (m/s)^2, |z2_i| <= 100, where the exact provers see
    # q >= 1e-4 as a box side (as a vector z2 with the assumption |z2|^2 >= 1e-4 they do not)
    Nbn = np.asarray(sc.Nb, dtype=float)
    z1v = Var.new("z1", 3, -Nbn, Nbn, gap=GAP, unit="m, m, rad")
    qv = Var.new("q", 1, far2, 3e4, log=True, unit="(m/s)^2")
    dom_f = Domain([z1v, qv], shells=[Shell("barrier", {"z1": near_bound((GAP, 1e-2))}),
                                      Shell("|z2| ~ 1e-2", {"q": magnitude_band(far2, 4 * far2)}),
                                      Shell("barrier&|z2| ~ 1e-2", {"z1": near_bound((GAP, 1e-2)),
                                                                   "q": magnitude_band(far2, 4 * far2)})],
                   pins=[Pin("z1=0", {"z1": 0.0}), Pin("|z2| = 1e-2", {"q": far2})],
                   name=f"z1, q = |z2|^2 >= {far2:g}")
    z1f, q = z1v.symbol, qv.symbol
    s_q = q / (q + delta)  # = z2^T (z2^T)^dagger_delta at |z2|^2 = q (eq25-impl-s)
    Bf = barrier_damping(z1f, K1, Nb)
    Rf = (1 - s_q) * Bf
    out.append(Claim(
        "eq34-impl-cost-1pct",
        r"R_\delta = \frac{\delta}{q + \delta} B \le 0.01\, B\ \text{for}\ q = |z_2|^2 \ge 100\,\delta = 10^{-4},"
        r"\ |z_1| < N_{b_1}",
        Rf, FRACTION * Bf, dom_f, kind="inequality", variant="corrected",
        title="beyond |z2| = 1e-2 m/s the implemented law leaves out at most 1 % of the barrier damping",
        scale=Bf,
        notes=f"{src}: |z2| >= {Z2_FAR:g} m/s (rad/s for yaw) = 10 sqrt(delta); sharp constant "
              f"delta/(1e-4 + delta) = 1/101. 1 - s_delta = delta/(q + delta) at |z2|^2 = q by eq25-impl-s (the "
              f"package's pinv_row). " + UNITS,
    ))
    # (34) for the implemented law is composed from the proved chain of the exact-inverse (34) and the cost: the
    # direct closed-loop statement (3080 variables, ~1e5 instructions) is decided by no prover and cost ~100 s
    # of sampling per claim
    stmt34 = (r"\dot V_2 \le -\alpha V_2 + \beta + 0.01\, B\ \text{under the implemented (20)},\ |z_2| \ge 10^{-2},\ "
              r"\alpha, \beta\ \text{of the corrected (34)}")
    out.append(Chain(
        "eq34-impl-cost-composed", stmt34,
        [Link("eq24", "corrected", why="exact inverse: V2_dot_exact = (24) with s; s = 1 for z2 != 0 (eq25)"),
         Link("eq25-impl-s", why="s_delta = |z2|^2/(|z2|^2 + delta): eq34-impl-cost-1pct is stated in q = |z2|^2"),
         Link("eq25", "printed", why="s = 1 for z2 != 0"),
         Link("eq34-chain", "corrected", why="exact inverse: V2_dot_exact <= -alpha V2 + beta on z2 != 0 (composed)"),
         Link("eq24-impl-cost", "corrected", why="implemented: V2_dot = (24)_{s=1} + R_delta = V2_dot_exact + R_delta"),
         Link("eq34-impl-cost-1pct", "corrected", role="combine", why="R_delta <= 0.01 B on |z2| >= 1e-2 m/s")],
        variant="corrected", title="(34) for the implemented law, composed from the exact-inverse (34) and the cost",
        notes=f"{src}. V2 and alpha, beta are the same for both inverses; the combination is "
              "V2_dot = V2_dot_exact + R_delta <= -alpha V2 + beta + 0.01 B",
    ))
    den_f = barrier_gap(z1f, Nb)
    lhs_z1 = -ca.dot(z1f, K1 @ z1f) - s_q * Bf
    rhs_z1 = -0.99 * lmin1 * ca.sum1(Nb**2 * z1f**2 / den_f)
    out.append(Claim(
        "eq34-impl-far-z1",
        r"-z_1^T K_1 z_1 - \frac{q}{q + \delta} B \le -0.99\,\lambda_{\min}(K_1) \sum_i \frac{N_{b_1,i}^2 z_{1,i}^2}"
        r"{N_{b_1,i}^2 - z_{1,i}^2},\ q = |z_2|^2 \ge 10^{-4},\ |z_1| < N_{b_1}",
        lhs_z1, rhs_z1, dom_f, kind="inequality", variant="corrected",
        title="(26)-(30) with the implemented inverse: the z1 entries of alpha shrink by at most 1 %",
        scale=ca.fabs(ca.dot(z1f, K1 @ z1f)) + Bf + ca.fabs(rhs_z1),
        notes=f"{src}. With Lemma 3.1 (z1_i^2/den_i >= log(Nb_i^2/den_i) = 2 V1_i) the z1 part of V2_dot is "
              "<= -0.99 x 2 lambda_min(K1) Nb_i^2 V1_i per axis (the -z1^T K1 z1 itself is kept, not split)",
    ))
    return out
