"""The corrected (34) as a composed chain (issue 19): V2_dot <= -alpha V2 + beta on z2 != 0 from its links.

The single inequality eq34 (corrected) of bounds.py lives on the whole closed loop (1542 variables with the
NN weights); no prover decides it directly. The paper's own argument ("combining Lemma 3.1 and (26), (27),
(31), (32), and (33), (24) becomes (34)") is a chain: each step is a claim decided on its own, and one
combining step over abstract scalar quantities turns the steps' conclusions into (34).

Notation (s := z2^T (z2^T)^dagger = 1 on z2 != 0 by (25); den_i := Nb_i^2 - z1_i^2):

    A    = z1^T K1 z1                        T_i  = Nb_i^2 s z1^T K1 z1/den_i   (the (z2^T)^dagger terms of (24))
    R_i  = z1_i^2/den_i                      L_i  = log(Nb_i^2/den_i) = 2 V1_i   (the package's SBLF, V1 = sum L_i/2)
    Kz   = z2^T K2 z2                        Z    = |z2|^2,   Q = z2^T M z2
    En   = -z2^T eps                         Nrm  = |z2| |eps|,   eb2 = |eps_bar|^2
    G_i  = varsigma_i W~_i^T W_hat_i         Wt2_i = |W~_i|^2,   Ws2_i = |W*_i|^2
    U_i  = W~_i^T Gamma_i^-1 W~_i            Om2_i = omega_im^2

Links (each a claim of its own; their verdicts decide the chain):

- eq24 (corrected)       V2_dot = -A - Kz - sum_i T_i + En - sum_i G_i
- eq25                   s = 1 on z2 != 0
- eq29, eq30 (corrected) A/3 + T_i >= lambda_min(K1) Nb_i^2 R_i (s = 1)
- lemma3.1-axis          L_i <= R_i, i.e. 2 Nb_i^2 V1_i <= Nb_i^2 z1_i^2/den_i (V1_i = L_i/2: the factor 1/2 of (8))
- eq34-chain-v1          L_i >= 0 (V1_i >= 0: -alpha V1_i <= -2 lambda_min(K1) Nb_i^2 V1_i needs it)
- eq34-chain-eigK2       Kz >= lambda_min(K2) Z
- eq34-chain-eigM        lam_lo Z <= Q <= lam_hi Z, lam_lo <= lambda_min(M), lam_hi >= lambda_max(M) (decimal
                         roundings of the eigenvalues: M's are irrational, and an exact proof needs a margin)
- eq33-cs                En <= Nrm
- eq33-young (chain)     Nrm <= Z/(2 d1) + d1 eb2/2 for |eps_i| <= eps_bar_i, d1 > 0
- eq31                   -G_i <= -(varsigma_i/2) Wt2_i + (varsigma_i/2) Ws2_i
- eq32 (corrected)       -(varsigma_i/2) Wt2_i <= -(1/2) varsigma_i gamma_i U_i
- eq34-chain-combine     the combining step (below).

The combining step is a Claim over the abstract quantities, not the state. Every quantity a link bounds in terms
of another (R_i, T_i, Z, Kz, Nrm, En, Wt2_i, Ws2_i, G_i) is written through that link's slack (the domain's
substitution), e.g. T_i = lambda_min(K1) Nb_i^2 R_i - A/3 + t_i: each link's conclusion evaluates to its slack
(tests/test_chain34.py checks it), and slack >= 0 (the slack's box side) is the link. So the domain is exactly
the set the links' conclusions describe; the conclusions that are not used to eliminate a quantity (Q >=
lam_lo Z, Z >= 0) are the domain's assumptions. (The exact provers only use facts in the variables of the
target: a quantity such as R_i, bounded by two links but absent from (34), would otherwise be invisible to them.)
Hypotheses that are no link: |W*_i| <= omega_im (omega_im's definition; eps_bar's, |eps_i| <= eps_bar_i, is inside
eq33-young), U_i >= 0 (a square over Gamma_i > 0) and d1 in [1/(2 lambda_min(K2)), 1e3] (the range of eq34's d1,
closed at its lower end). d1 enters as d1 = 1/e (a change of variables of the domain): alpha's z2 entry
(2 lambda_min(K2) - e)/lam_hi and the Young term Z e/2 are then polynomial, d1 eb2/2 cancels between the Young
bound and beta, and alpha's min is a choice of two branches with a linear condition. The conclusion is (34)
corrected with alpha, beta as bounds.py states them (ca.fmin of the same entries), lambda_max(M) replaced by its
upper bound lam_hi (alpha no larger; the min is sigma_i gamma_i = 1e-3 either way for d1 >= 0.004546, which
includes eq34's range d1 >= 1.001/(2 lambda_min(K2)); below, the z2 entry decides).

Proof of the combining step: a Handelman/Farkas certificate per branch of the min (the slacks, L_i, U_i and
Q - lam_lo Z, alone and multiplied by d1's range sides and the branch condition, with nonnegative exact rational
coefficients; scipy's LP proposes, python-flint checks exactly). It uses no upper side of the quantities' boxes
(the test checks it), so it holds for every magnitude (e.g. R_i, T_i -> infinity at the barrier); the boxes only
bound where the claim is sampled. The claim's provers stop there: a sum-of-squares attempt over its 32
variables exhausts the memory, and ball arithmetic cannot prove unbounded quantities.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from sblf_tools.model.barrier import sblf_scalar
from sblf_tools.verify import Chain, Claim, Domain, Link, Pin, Shell, Var, near_bound, near_zero

GAP = 1e-300  # as bounds.py: the open barrier box closed at gap coordinate 1 - z1_i^2/Nb_i^2 >= 1e-300
BIG = 1e6  # boxes of the abstract quantities; the certificate uses none of their upper sides (see the test)
AXES = ("x", "y", "psi")


def eig_bounds(M, digits: int = 4) -> tuple[float, float]:
    """(lam_lo, lam_hi): lambda_min(M) rounded down and lambda_max(M) rounded up to ``digits`` decimals."""
    ev = np.linalg.eigvalsh(np.asarray(M, dtype=float))
    s = 10.0**digits
    return math.floor(ev.min() * s) / s, math.ceil(ev.max() * s) / s


def combine_parts(sc, lam_lo: float, lam_hi: float, alpha_factor: float = 1.0):
    """The combining step: (domain, lhs, rhs, scale, info). ``alpha_factor`` scales alpha (the test's perturbation)."""
    Nb = [float(v) for v in np.asarray(sc.Nb, dtype=float)]
    lmin1 = float(np.linalg.eigvalsh(np.asarray(sc.K1, dtype=float)).min())
    lmin2 = float(np.linalg.eigvalsh(np.asarray(sc.K2, dtype=float)).min())
    sigma = [float(v) for v in sc.sigma]
    gamma = [float(v) for v in sc.gamma]

    def sym(name, n=3):
        s = ca.SX.sym(name, n)
        return [s[i] for i in range(n)] if n > 1 else s

    # the quantities the links bound (symbols substituted away by the domain) ...
    T, R, G, Wt2, Ws2 = sym("T"), sym("R"), sym("G"), sym("Wt2"), sym("Ws2")
    Kz, Z, Nrm, En, d1 = (ca.SX.sym(n) for n in ("Kz", "Z", "Nrm", "En", "d1"))
    # ... the free quantities (domain variables) ...
    A = Var.new("A", 1, -BIG, BIG)  # z1^T K1 z1 (its sign is not used: it cancels)
    # L_i >= 0 (eq34-chain-v1) and U_i >= 0 (a square over Gamma_i > 0) are box sides; Q's box side -1/2 is true
    # but unused: its sign comes from eq34-chain-eigM. (With L's sign from the assumption R_i = L_i + r_i >= 0
    # instead, the LP's float solution has no exact nonnegative rounding: the test records that the upper box
    # sides, which the quantities need not satisfy, are not used.)
    L = [Var.new(f"L_{a}", 1, 0.0, 1e3) for a in AXES]  # 2 V1_i in [0, log(1/1e-300) = 691]
    Q = Var.new("Q", 1, -0.5, BIG)  # z2^T M z2
    U = [Var.new(f"U_{a}", 1, 0.0, BIG) for a in AXES]  # W~_i^T Gamma_i^-1 W~_i
    Om2 = [Var.new(f"Om2_{a}", 1, 0.0, BIG) for a in AXES]  # omega_im^2
    eb2 = Var.new("eb2", 1, 0.0, BIG)  # |eps_bar|^2
    e = Var.new("e", 1, 1e-3, 2 * lmin2)  # e = 1/d1: d1 in [1/(2 lambda_min(K2)), 1e3]
    # ... and one slack per link conclusion (>= 0 is the link)
    def slack(name):
        return Var.new(name, 1, 0.0, BIG)

    t = [slack(f"t_{a}") for a in AXES]  # eq29/eq30
    r = [slack(f"r_{a}") for a in AXES]  # lemma3.1-axis
    k, m_lo, y, c = slack("k"), slack("m"), slack("y"), slack("c")  # eigK2, eigM (upper), Young, Cauchy-Schwarz
    w = [slack(f"w_{a}") for a in AXES]  # eq32
    o = [slack(f"o_{a}") for a in AXES]  # |W*_i| <= omega_im
    g = [slack(f"g_{a}") for a in AXES]  # eq31
    s_ = lambda v: v.symbol  # noqa: E731
    c1 = [lmin1 * Nb[i] ** 2 for i in range(3)]  # lambda_min(K1) Nb_i^2
    cw = [sigma[i] * gamma[i] for i in range(3)]  # sigma_i / lambda_max(Gamma_i^-1), Gamma_i = gamma_i I

    # substitution, in order (each right side may hold symbols substituted later)
    subst = []
    for i in range(3):
        subst.append((T[i], c1[i] * R[i] - s_(A) / 3 + s_(t[i])))  # eq29c/eq30c at s = 1
        subst.append((G[i], sigma[i] / 2 * (Wt2[i] - Ws2[i]) + s_(g[i])))  # eq31
    subst += [(En, Nrm - s_(c)),  # eq33-cs
              (Nrm, Z / (2 * d1) + d1 * s_(eb2) / 2 - s_(y)),  # eq33-young
              (Kz, lmin2 * Z + s_(k))]  # eigK2
    for i in range(3):
        subst.append((R[i], s_(L[i]) + s_(r[i])))  # lemma3.1-axis: L_i <= R_i
        subst.append((Wt2[i], (cw[i] * s_(U[i]) + 2 * s_(w[i])) / sigma[i]))  # eq32c: sigma/2 Wt2 - cw/2 U = w
        subst.append((Ws2[i], s_(Om2[i]) - s_(o[i])))  # |W*_i|^2 <= omega_im^2
    subst += [(Z, (s_(Q) + s_(m_lo)) / lam_hi),  # eigM upper: lam_hi Z - Q = m
              (d1, 1 / s_(e))]

    # the links' conclusions (each >= 0), in the quantities. Those of a slack read slack >= 0 on the substituted
    # domain (the slack's box side: not repeated as an assumption, a duplicate fact makes the LP's support
    # singular); the others are the domain's assumptions
    conclusions = []  # (what, expression >= 0, its slack or None)
    for i in range(3):
        conclusions += [(f"eq29/eq30 corrected ({AXES[i]}), s = 1", s_(A) / 3 + T[i] - c1[i] * R[i], t[i]),
                        (f"lemma3.1-axis ({AXES[i]})", R[i] - s_(L[i]), r[i]),
                        (f"eq34-chain-v1 ({AXES[i]})", s_(L[i]), L[i])]
    conclusions += [("eq34-chain-eigK2", Kz - lmin2 * Z, k),
                    ("eq34-chain-eigM (upper)", lam_hi * Z - Q.symbol, m_lo),
                    ("eq34-chain-eigM (lower)", Q.symbol - lam_lo * Z, None),
                    ("|z2|^2 >= 0 (definition)", Z, None),
                    ("eq33-cs", Nrm - En, c),
                    ("eq33-young", Z / (2 * d1) + d1 * s_(eb2) / 2 - Nrm, y)]
    for i in range(3):
        conclusions += [(f"eq31 ({AXES[i]})", G[i] - sigma[i] / 2 * Wt2[i] + sigma[i] / 2 * Ws2[i], g[i]),
                        (f"eq32 corrected ({AXES[i]})", sigma[i] / 2 * Wt2[i] - cw[i] / 2 * s_(U[i]), w[i]),
                        (f"hypothesis |W*_{AXES[i]}| <= omega_{AXES[i]}m", s_(Om2[i]) - Ws2[i], o[i]),
                        (f"W~^T Gamma^-1 W~ >= 0 ({AXES[i]}, definition)", s_(U[i]), U[i])]
    assume = [ex for _, ex, sl in conclusions if sl is None]  # the box side of a slack is its conclusion

    a_z1 = [2 * lmin1 * Nb[i] ** 2 for i in range(3)]
    a_z2 = (2 * lmin2 - 1 / d1) / lam_hi
    alpha = alpha_factor * ca.fmin(min(a_z1 + cw), a_z2)
    V2 = sum(s_(L[i]) / 2 for i in range(3)) + s_(Q) / 2 + sum(s_(U[i]) / 2 for i in range(3))
    beta = d1 * s_(eb2) / 2 + 0.5 * sum(sigma[i] * s_(Om2[i]) for i in range(3))
    lhs = -s_(A) - Kz - sum(T) + En - sum(G)  # the corrected (24) at s = 1, En = -z2^T eps
    rhs = -alpha * V2 + beta
    terms = ([s_(A), Kz, En, Nrm, Z / (2 * d1), lmin2 * Z, d1 * s_(eb2) / 2, alpha * V2, beta]
             + [T[i] for i in range(3)] + [G[i] for i in range(3)] + [c1[i] * R[i] for i in range(3)]
             + [sigma[i] / 2 * Wt2[i] for i in range(3)] + [sigma[i] / 2 * Ws2[i] for i in range(3)])
    scale = sum(ca.fabs(x) for x in terms)

    free = [A] + L + [Q] + U + Om2 + [eb2, e]
    slacks = t + r + [k, m_lo, y, c] + w + o + g
    tight = Pin("links tight", {v.name: 0.0 for v in slacks})
    # every link tight and only the weight errors U_i left: the margin is (sigma_i gamma_i - alpha) U_i/2, zero
    # for the axes where alpha = sigma_i gamma_i (the case that decides alpha's weight entry)
    only_u = Pin("links tight, only U", {**{v.name: 0.0 for v in slacks + L + Om2}, "Q": 0.0, "eb2": 0.0})
    dom = Domain(free + slacks, assume=assume, substitute=subst, pins=[tight, only_u],
                 shells=[Shell("d1 -> 1/(2 lambda_min(K2))", {"e": near_bound((1e-12, 1e-2))}),
                         Shell("tight links", {v.name: near_zero((1e-12, 1e-3)) for v in slacks})],
                 name="the links' conclusions (abstract quantities)",
                 description="each link's conclusion is slack >= 0; d1 = 1/e")
    info = {"a_z1": a_z1, "a_w": cw, "lmin1": lmin1, "lmin2": lmin2, "lam_lo": lam_lo, "lam_hi": lam_hi,
            "alpha_on_range": min(a_z1 + cw), "conclusions": conclusions}
    return dom, lhs, rhs, scale, info


STATEMENT_34 = (r"\dot V_2 \le -\alpha V_2 + \beta,\ \alpha = \min\{2\lambda_{\min}(K_1)N_{b_1,i}^2, "
                r"(2\lambda_{\min}(K_2) - 1/d_1)/\bar\lambda_M, \sigma_i/\lambda_{\max}(\Gamma_i^{-1})\},\ "
                r"\beta = d_1\|\bar\varepsilon\|^2/2 + \tfrac12\sum_i\sigma_i\omega_{im}^2,\ "
                r"d_1 \ge 1/(2\lambda_{\min}(K_2)),\ z_2 \ne 0")


def combine_claim(sc, lam_lo: float, lam_hi: float, alpha_factor: float = 1.0, variant: str = "corrected") -> Claim:
    dom, lhs, rhs, scale, info = combine_parts(sc, lam_lo, lam_hi, alpha_factor)
    return Claim(
        "eq34-chain-combine",
        r"\text{links' conclusions} \Rightarrow -A - K_z - \textstyle\sum_i T_i + E - \sum_i G_i \le -\alpha\big(\sum_i"
        r" \tfrac{L_i}{2} + \tfrac{Q}{2} + \sum_i \tfrac{U_i}{2}\big) + \frac{d_1\|\bar\varepsilon\|^2}{2} + \tfrac12\sum_i"
        r"\sigma_i\omega_{im}^2\ (" + STATEMENT_34 + ")",
        lhs, rhs, dom, kind="inequality", variant=variant, scale=scale,
        title="the combining step of (34): the corrected (24) bounded by the links' conclusions",
        notes=(f"abstract quantities (module doc); alpha = min({', '.join(f'{a:g}' for a in info['a_z1'])}, "
               f"(2 x {info['lmin2']:g} - 1/d1)/{lam_hi:g}, {', '.join(f'{a:g}' for a in info['a_w'])}) = "
               f"{info['alpha_on_range']:g} for d1 >= 1/(2 lambda_min(K2) - {info['alpha_on_range']:g} x {lam_hi:g}); "
               f"lambda_max(M) <= {lam_hi:g} (eq34-chain-eigM)"),
        provers=("exact zero test", "sign-evident normal form", "Handelman representation (LP, exact)"),
    )


def claims(ctx):
    sc = ctx.scenario
    Nb = ca.DM(sc.Nb)
    d = ctx.design("sblf-nn", "corrected", pinv_mode="exact")
    M = np.asarray(d.vessel.M, dtype=float)
    K2 = np.asarray(sc.K2, dtype=float)
    lmin2 = float(np.linalg.eigvalsh(K2).min())
    lam_lo, lam_hi = eig_bounds(M)
    out = []

    # ---- the eigenvalue links and V1_i >= 0 ----------------------------------------------------------
    z2v = Var.new("z2", 3, -100.0, 100.0, typical=(-5.0, 5.0), unit="m/s, m/s, rad/s")
    z2 = z2v.symbol
    dom2 = Domain([z2v], shells=[Shell("z2~0", {"z2": near_zero()})], pins=[Pin("z2=0", {"z2": 0.0}, n=1)])
    zz = ca.dot(z2, z2)
    out.append(Claim(
        "eq34-chain-eigK2", r"z_2^T K_2 z_2 \ge \lambda_{\min}(K_2)\|z_2\|^2",
        ca.dot(z2, ca.DM(K2) @ z2), lmin2 * zz, dom2, kind="inequality", sense=">=",
        title=f"Rayleigh quotient of K2 (lambda_min(K2) = {lmin2:g})", scale=ca.dot(z2, ca.DM(np.abs(K2)) @ z2) + lmin2 * zz,
        notes="homogeneous of degree 2 in z2: the box |z2_i| <= 100 only bounds where it is sampled",
    ))
    zMz = ca.dot(z2, ca.DM(M) @ z2)
    out.append(Claim(
        "eq34-chain-eigM", r"\underline\lambda_M\|z_2\|^2 \le z_2^T M z_2 \le \bar\lambda_M\|z_2\|^2,\ "
                           r"\underline\lambda_M \le \lambda_{\min}(M),\ \bar\lambda_M \ge \lambda_{\max}(M)",
        ca.vertcat(lam_lo * zz, zMz), ca.vertcat(zMz, lam_hi * zz), dom2, kind="inequality",
        title=f"Rayleigh quotient of M: {lam_lo:g} |z2|^2 <= z2^T M z2 <= {lam_hi:g} |z2|^2",
        scale=ca.dot(z2, ca.DM(np.abs(M)) @ z2) + lam_hi * zz,
        notes=f"eigenvalues of M {np.array2string(np.linalg.eigvalsh(M), precision=10)} rounded outwards to 4 "
              f"decimals (irrational: an exact certificate needs the margin)",
    ))
    z1v = Var.new("z1", 3, -np.asarray(sc.Nb, dtype=float), np.asarray(sc.Nb, dtype=float), gap=GAP, unit="m, m, rad")
    z1 = z1v.symbol
    dom1 = Domain([z1v], shells=[Shell("barrier", {"z1": near_bound((GAP, 1e-2))})], pins=[Pin("z1=0", {"z1": 0.0})])
    v1 = sblf_scalar(z1, Nb)
    out.append(Claim(
        "eq34-chain-v1", r"\log\frac{N_{b_1,i}^2}{N_{b_1,i}^2 - z_{1,i}^2} = 2 V_{1,i} \ge 0,\ |z_{1,i}| < N_{b_1,i},\ "
                         r"i = x, y, \psi",
        v1, ca.DM.zeros(3), dom1, kind="inequality", sense=">=", scale=v1 + 1e-300,
        title="the SBLF (2) is nonnegative per axis (V1 = sum_i V1_i of (8), V1_i = half of it)",
    ))

    # ---- the combining step ---------------------------------------------------------------------------
    comb = combine_claim(sc, lam_lo, lam_hi)
    out.append(comb)

    # ---- the chain ------------------------------------------------------------------------------------
    a0 = min([2 * float(np.linalg.eigvalsh(sc.K1).min()) * float(v) ** 2 for v in sc.Nb]
             + [float(sc.sigma[i]) * float(sc.gamma[i]) for i in range(3)])
    links = [
        Link("eq24", "corrected", why="V2_dot = -A - Kz - sum_i T_i - z2^T eps - sum_i varsigma_i W~_i^T W_hat_i "
                                       "along the closed loop of the corrected laws"),
        Link("eq25", "printed", why="s = z2^T (z2^T)^dagger = 1 on z2 != 0"),
        Link("eq29", "corrected", why="A/3 + T_x >= lambda_min(K1) Nb_x^2 R_x (a third of -z1^T K1 z1 per axis)"),
        Link("eq30", "corrected", why="the same for y and psi"),
        Link("lemma3.1-axis", "printed", why="2 V1_i = log(Nb_i^2/den_i) <= R_i = z1_i^2/den_i"),
        Link("eq34-chain-v1", "printed", why="2 V1_i >= 0, so that -alpha V1_i <= -2 lambda_min(K1) Nb_i^2 V1_i"),
        Link("eq34-chain-eigK2", "printed", why="z2^T K2 z2 >= lambda_min(K2) |z2|^2"),
        Link("eq34-chain-eigM", "printed", why=f"{lam_lo:g} |z2|^2 <= z2^T M z2 <= {lam_hi:g} |z2|^2"),
        Link("eq33-cs", "printed", why="-z2^T eps <= |z2||eps|"),
        Link("eq33-young", "printed", why="|z2||eps| <= |z2|^2/(2 d1) + d1 |eps_bar|^2/2 for |eps_i| <= eps_bar_i"),
        Link("eq31", "printed", why="-varsigma_i W~_i^T W_hat_i <= -varsigma_i/2 |W~_i|^2 + varsigma_i/2 |W*_i|^2"),
        Link("eq32", "corrected", why="-varsigma_i/2 |W~_i|^2 <= -1/2 varsigma_i gamma_i W~_i^T Gamma_i^-1 W~_i, per i"),
        Link("eq34-chain-combine", "corrected", role="combine",
             why="the corrected (24) bounded by the links' conclusions is <= -alpha V2 + beta (exact certificate)"),
    ]
    out.append(Chain(
        "eq34-chain", r"\text{(34) corrected: }" + STATEMENT_34, links, variant="corrected",
        title="the corrected (34), composed of (24), (25), (29)-(33), Lemma 3.1 and the eigenvalue bounds",
        notes=(f"Proves, on z2 != 0 (s = 1) and d1 >= 1/(2 lambda_min(K2)): V2_dot <= -alpha V2 + beta along the closed "
               f"loop of the corrected laws (12), (20), (21), with V2 of (23), alpha = min{{2 lambda_min(K1) Nb_i^2, "
               f"(2 lambda_min(K2) - 1/d1)/{lam_hi:g}, sigma_i gamma_i}} (= {a0:g} for d1 >= "
               f"{1 / (2 * lmin2 - a0 * lam_hi):.6g}; {lam_hi:g} >= lambda_max(M)) and beta = d1 |eps_bar|^2/2 + 1/2 "
               f"sum_i sigma_i omega_im^2, where eps_bar (|eps_i| <= eps_bar_i) and omega_im (|W*_i| <= omega_im) are read "
               f"as the constants of Assumption 2.3 / Lemma 3.3: hypotheses of the links eq33-young and of the combining "
               f"step, not derived. Each link holds on its own stated domain (the links' boxes: |z2_i| <= 100, "
               f"|W~_ij|, |W*_ij| <= 10, ...; the combining step's certificate uses no upper bound of its quantities). "
               f"Does not prove: z2 = 0, where s = 0 and the z1 part of V2_dot is only -z1^T K1 z1, which cannot dominate "
               f"alpha V1 -> infinity at the barrier (eq34 fails there; see bounds.py), nor the regularised "
               f"pseudo-inverse (eq34-impl)."),
        obstacle=("eps_bar and omega_im are unknown bounds: |eps(Z)| <= eps_bar holds only while the NN input Z stays in "
                  "the compact set on which W*^T S approximates f, and omega_im bounds the unknown ideal weights; the "
                  "chain takes both as hypotheses (as the paper does), so it bounds V2_dot only on the set where they "
                  "hold, and boundedness via Lemma 3.3 still needs the trajectory to stay in that set (not proved here)."),
    ))
    return out
