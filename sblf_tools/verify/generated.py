"""The step claims of a declared design, generated from its declaration (``sblf verify --design FILE``).

For every design, whatever its plant, barrier or law:

- ``V1dot``: V1_dot = -z1^T K1 z1 + z1^T Lambda^-1 J(eta) z2 after alpha1 (Step 1; Lambda the barrier's per-axis
  factor, 1 for the quadratic V1). The left side is V1 differentiated by AD along eta_dot = J v and t (so the
  k_dot/k term of a time-varying bound is in it); the right side is the target, not the design's own alpha1: a
  hand-written alpha1 that misses the barrier factor is refuted here, with a counterexample.
- ``invariance``: z1(0) inside the constraint => z1(t) inside it for all t in the horizon, along closed-loop
  solutions from the declared and sampled initial states (verdict classes: a fixed-step stop is re-examined
  by the reference integrator).

Step 2 depends on the law:

- model-based law: ``V2dot``: V2_dot = -z1^T K1 z1 - z2^T K2 z2 exactly (so V2_dot <= 0), V2 = V1 + 1/2 z2^T M(eta) z2
  differentiated by AD along the plant (v_dot = M^-1 (tau + d - n)); ``compose_invariance`` builds on it.
- learning network law (RBF network with its update law): Theorem 3.2's argument, with the unknown ideal weights W*
  a domain variable, W~ = W_hat - W*, eps = f - W*^T S(Z) (f = f_model = n - d + M alpha1_dot [- M_dot z2/2], what
  the network approximates) and V2 = V1 + 1/2 z2^T M z2 + 1/2 sum_i W~_i^T Gamma_i^-1 W~_i (eq. (23), Gamma_i =
  gamma_i I):

  - ``V2dot`` (identity): V2_dot = -z1^T K1 z1 - z2^T K2 z2 - z2^T eps - sum_i sigma_i W~_i^T W_hat_i
    [+ z2^T tau_(20) when the law declares eq. (20)'s extra term], V2 differentiated by AD along the plant AND the
    declared update law W_hat_dot (eq. (24) corrected). Neither side contains the declared tau or W_hat_dot: an
    update law that does not cancel z2^T W~^T S (wrong sign, wrong rate, a missing S) is refuted;
  - ``sigma-squares`` (inequality, per axis): -sigma_i W~_i^T W_hat_i <= -sigma_i/2 |W~_i|^2 + sigma_i/2 |W*_i|^2;
  - ``V-adaptive-combine`` (identity): the right side of V2dot minus the bound below equals the sum over i of
    (left - right) of sigma-squares, so the two links give the bound;
  - ``V-adaptive-bound`` (chain of the three): V2_dot <= -z1^T K1 z1 - z2^T K2 z2 - z2^T eps
    - sum_i sigma_i/2 |W~_i|^2 + sum_i sigma_i/2 |W*_i|^2;
  - ``V-adaptive-uub`` (inequality, with an obstacle): after Young, V2_dot <= -z1^T K1 z1 - (lambda_min(K2) - 1/2)
    |z2|^2 - sum_i sigma_i/2 |W~_i|^2 + |eps|^2/2 + sum_i sigma_i/2 |W*_i|^2; the constant beta of Theorem 3.2 needs
    |eps| <= eps_bar on the unknown compact set the solutions stay in, which no claim here proves.

  The former V2dot of a network law, "V2_dot = ... + z2^T (tau - tau_model)" with V2 WITHOUT the weight term, held for
  any tau and checked neither the law nor the update law: it is no longer generated. A frozen network
  (``adapt=False``, no update law) is outside Theorem 3.2: its ``V2dot`` (V2 without a weight term) carries the
  frozen network's error eps_0 = f - W_hat^T S(Z) as a named term, V2_dot = -z1^T K1 z1 - z2^T K2 z2 - z2^T eps_0,
  and neither side contains the declared tau.

The domain is in normalised error coordinates s in (-1, 1)^n: z1 = c(t) + h(t) s with h = (k_upper + k_lower)/2,
c = (k_upper - k_lower)/2, so it covers constant, asymmetric and time-varying bounds alike, open at the
barrier (gap coordinate 1 - s_i^2 down to 1e-12 in double precision).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..model.barrier import barrier_gap
from .chains import Chain, Link
from .claims import Claim, TrajectoryClaim
from .context import derivative_magnitude, time_derivative, weight_blocks
from .domains import Domain, Pin, Shell, Var, magnitude_band, near_bound, near_zero
from .engine import DetachedResult

__all__ = ["design_claims", "design_domain", "CLAIM_IDS", "ADAPTIVE_IDS", "EPS_OBSTACLE"]

# Theorem 3.2's claims of a learning network law besides its V2dot (the identity of eq. (24) corrected)
ADAPTIVE_IDS = ("sigma-squares", "V-adaptive-combine", "V-adaptive-bound", "V-adaptive-uub")
CLAIM_IDS = ("V1dot", "V2dot", *ADAPTIVE_IDS, "invariance")

EPS_OBSTACLE = "needs a bound on the NN approximation error eps on the (unknown) compact set of Theorem 3.2"

# V-adaptive-uub is not proved by any prover here (its obstacle); the symbolic ones would only spend minutes and
# gigabytes on the normal form of a residual with one exp atom per node, so only the (declining) ball arithmetic
UUB_PROVERS = ("ball arithmetic",)

# the unknown ideal weights W*: a domain variable with as many entries as W_hat, |W*_j| <= W_STAR_MAX
W_STAR_MAX = 10.0

# Open barrier box closed at gap coordinate 1 - s^2 >= GAP (double precision reaches it).
GAP = 1e-12


def _scale_bounds(design):
    lo, up = design.constraint.bounds(design.t)
    return (up + lo) / 2, (up - lo) / 2


def design_domain(design, horizon: float, z2_typical: float = 2.0, z2_max: float = 50.0, w_max: float = 10.0) -> Domain:
    """(s, z2, t[, W_hat]) with eta = c(t) + h(t) s + eta_d(t), v = z2 + alpha1(t, eta)."""
    n = design.n_axes
    h, c = _scale_bounds(design)
    s = Var.new("s", n, -1.0, 1.0, gap=GAP if design.is_barrier else 0.0,
                at_state=(design.z1 - c) / h, unit="z1 in units of the bound")
    z2 = Var.new("z2", n, -z2_max, z2_max, typical=(-z2_typical, z2_typical), at_state=design.z2)
    t = Var.of(design.t, 0.0, float(horizon), name="t", at_state=design.t, unit="s")
    variables = [s, z2, t]
    if design.W.shape[0] > 0:
        variables.append(Var.of(design.W, -w_max, w_max, name="W_hat", typical=(-1.0, 1.0), at_state=design.W))
    if design.is_parametric:  # gains and bounds as variables pinned to the declared numbers (see design_claims)
        variables.append(Var.of(design.p, design.p_value, design.p_value, name="p", unit="declared numbers"))
    z1_of_s = c + h * s.symbol
    substitute = [(design.v, z2.symbol + design.alpha1), (design.eta, z1_of_s + design.reference.eta_d)]
    shells = [Shell("z2~0", {"z2": near_zero((1e-12, 1e-3))}), Shell("large z2", {"z2": magnitude_band(z2_typical, z2_max)})]
    if design.is_barrier:
        shells = [Shell("barrier", {"s": near_bound((GAP, 1e-2))}),
                  Shell("barrier&z2~0", {"s": near_bound((GAP, 1e-2)), "z2": near_zero((1e-12, 1e-3))})] + shells
    pins = [Pin("z2=0", {"z2": 0.0}), Pin("s=0", {"s": 0.0})]
    return Domain(variables, substitute=substitute, shells=shells, pins=pins, name=f"{design.name}/{design.variant}",
                  description="normalised tracking error s (z1 = c(t) + h(t) s), z2 = v - alpha1, time t")


def _gain(design, name: str):
    """K1 or K2 (or the NN rates gamma, sigma: n x 1) as it enters the design: the slice of p (parametric) or the
    numbers."""
    if not design.is_parametric:
        if name in ("gamma", "sigma"):
            net = design.declaration.law.network
            return ca.DM(np.broadcast_to(np.asarray(getattr(net, name), dtype=float), (design.n_axes,)).copy())
        return ca.DM(getattr(design, name))
    k = 0
    for key, (r, c) in design.param_layout:
        if key == name:
            return ca.reshape(design.p[k : k + r * c], r, c)
        k += r * c
    raise KeyError(name)  # pragma: no cover - every layout has K1, K2, gamma and sigma


def _v1_target(design) -> ca.SX:
    z1, z2, J, K1 = design.z1, design.z2, design.vessel.J, _gain(design, "K1")
    cross = z1 if design.Lambda is None else z1 / design.Lambda
    return -ca.dot(z1, K1 @ z1) + ca.dot(cross, J @ z2)


def _source(d) -> str:
    return f"generated from the declaration of {d.name}"


def _eq20_term(d) -> ca.SX | None:
    """tau's extra term of eq. (20) when the law declares it, -sum_i Nb_i^2 (z2^T)^dagger z1^T K1 z1 / den_i (the
    design's own denominators), else None: a named term of the Step-2 right sides."""
    law = getattr(d.declaration, "law", None)
    if law is None or not law.eq20_term:
        return None
    z1, Nb = d.z1, d.constraint.k_upper
    z1Kz1 = ca.dot(z1, _gain(d, "K1") @ z1)
    den = law.eq20_denominator(z1, Nb) if law.eq20_denominator is not None else barrier_gap(z1, Nb)
    return -d.pinv * z1Kz1 * ca.sum1(Nb**2 / den)


def _v2_claim(d, dom, where) -> Claim:
    """V2dot of the model-based law (V2_dot = -z1^T K1 z1 - z2^T K2 z2) or of a frozen network (no update law:
    - z2^T eps_0 with eps_0 = f - W_hat^T S, the frozen network's error, as a named term)."""
    K1, K2 = _gain(d, "K1"), _gain(d, "K2")
    v_dot = d.vessel.v_dot(d.tau)
    V2_dot = time_derivative(d.V2, d, v_dot=v_dot, W_dot=None)
    rhs2 = -ca.dot(d.z1, K1 @ d.z1) - ca.dot(d.z2, K2 @ d.z2)
    stmt2 = r"\dot V_2 = -z_1^T K_1 z_1 - z_2^T K_2 z_2"
    notes = "V2 = V1 + z2^T M(eta) z2 / 2 by AD along the plant" + (", M_dot included" if not d.vessel.M_is_constant else "")
    scale_terms = 0
    if d.is_nn:  # a frozen network: W_hat stays at W0, Theorem 3.2 does not apply
        eps0 = d.f_model - d.nn_out
        extra = _eq20_term(d)
        rhs2 = rhs2 - ca.dot(d.z2, eps0) + (ca.dot(d.z2, extra) if extra is not None else 0)
        scale_terms = ca.fabs(d.z2).T @ (ca.fabs(d.f_model) + ca.fabs(d.nn_out)) + (
            ca.fabs(ca.dot(d.z2, extra)) if extra is not None else 0)
        stmt2 += r" - z_2^T \varepsilon_0(Z)" + (r" + z_2^T \tau_{(20)}" if extra is not None else "") + \
            r",\ \varepsilon_0 = f - \hat W^T S(Z)\ \text{(frozen network)}"
        notes += ("; frozen network (no update law): outside Theorem 3.2, the frozen network's error eps_0 = f - "
                  "W_hat^T S(Z) stays in V2_dot as a named term (f = n - d + M alpha1_dot [- M_dot z2/2], what the "
                  "network approximates); a bound on V2 needs a bound on eps_0, not claimed")
    scale2 = derivative_magnitude(d.V2, d, v_dot=v_dot) + ca.fabs(rhs2) + scale_terms
    return Claim(
        "V2dot", stmt2, V2_dot, rhs2, dom, kind="identity", variant=d.variant,
        title=f"Step 2 of {where}: V2_dot after tau", scale=scale2, notes=notes, source=_source(d),
    )


def _nn_error(d, W_star) -> ca.SX:
    """eps(Z) = f - W*^T S(Z) for any number of axes (context.nn_error for n axes): f = d.f_model, the part the
    network approximates; output j uses the first nodes_j entries of S (shared centres, derive._rbf_network)."""
    blocks = weight_blocks(d, W_star)
    S = d.S
    return d.f_model - ca.vertcat(*[ca.dot(blocks[j], S[: d.rbf.nodes[j]]) for j in range(d.n_axes)])


def _adaptive_claims(d, dom, where) -> list:
    """Theorem 3.2's claims of a learning network law (module doc): V2dot of eq. (23)'s V2, sigma-squares,
    V-adaptive-combine, the chain V-adaptive-bound and V-adaptive-uub (obstacle: eps on the unknown compact set)."""
    n, var = d.n_axes, d.variant
    K1, K2 = _gain(d, "K1"), _gain(d, "K2")
    gamma, sigma = _gain(d, "gamma"), _gain(d, "sigma")
    ws = Var.new("W_star", int(d.W.shape[0]), -W_STAR_MAX, W_STAR_MAX, typical=(-1.0, 1.0),
                 unit="unknown ideal weights")
    W_star = ws.symbol
    dom_a = dom.with_(extra_vars=[ws], extra_pins=[Pin("W~=0", {"W_hat": 0.0, "W_star": 0.0}), Pin("W*=0", {"W_star": 0.0})])
    z1, z2 = d.z1, d.z2
    Wh, Wt, Ws = weight_blocks(d, d.W), weight_blocks(d, d.W - W_star), weight_blocks(d, W_star)
    # V2 of eq. (23) with Gamma_i = gamma_i I (the update law's rates, p slices when parametric)
    V = d.V2 + 0.5 * sum(ca.dot(Wt[i], Wt[i]) / gamma[i] for i in range(n))
    v_dot = d.vessel.v_dot(d.tau)
    V_dot = time_derivative(V, d, v_dot=v_dot, W_dot=d.W_dot)
    eps = _nn_error(d, W_star)
    z1Kz1, z2Kz2, z2eps = ca.dot(z1, K1 @ z1), ca.dot(z2, K2 @ z2), ca.dot(z2, eps)
    sig = [sigma[i] * ca.dot(Wt[i], Wh[i]) for i in range(n)]  # sigma_i W~_i^T W_hat_i
    half_t = [sigma[i] / 2 * ca.dot(Wt[i], Wt[i]) for i in range(n)]
    half_s = [sigma[i] / 2 * ca.dot(Ws[i], Ws[i]) for i in range(n)]
    extra = _eq20_term(d)
    law20 = ca.dot(z2, extra) if extra is not None else 0
    t20 = r" + z_2^T \tau_{(20)}" if extra is not None else ""
    n20 = ("; tau_(20) = -sum_i Nb_i^2 (z2^T)^dagger z1^T K1 z1 / den_i, the extra term of eq. (20) the law declares"
           if extra is not None else "")
    common = -z1Kz1 - z2Kz2 - z2eps + law20
    R = common - sum(sig)
    B = common - sum(half_t) + sum(half_s)
    vmag = derivative_magnitude(V, d, v_dot=v_dot, W_dot=d.W_dot)
    cmag = (ca.fabs(z1Kz1) + ca.fabs(z2Kz2) + ca.fabs(z2).T @ (ca.fabs(d.f_model) + ca.fabs(eps))
            + (ca.fabs(law20) if extra is not None else 0))
    smag = sum(ca.fabs(t) for t in sig) + sum(half_t) + sum(half_s)
    eps_def = (r"\tilde W = \hat W - W^*,\ \varepsilon = f - W^{*T} S(Z),\ "
               r"V_2 = V_1 + \tfrac12 z_2^T M z_2 + \tfrac12 \sum_i \tilde W_i^T \Gamma_i^{-1} \tilde W_i")
    notes_v = ("V2 = V1 + z2^T M z2 / 2 + 1/2 sum_i W~_i^T W~_i / gamma_i (eq. (23)), differentiated by AD along the "
               "plant and the declared update law W_hat_dot; W* (the unknown ideal weights) is a domain variable; eps = f - W*^T S(Z) with f = n - d + "
               "M alpha1_dot [- M_dot z2/2], what the network approximates. Neither side contains the declared tau or "
               "W_hat_dot: the identity holds only if the update law cancels z2^T W~^T S(Z)" + n20)
    out = [Claim(
        "V2dot",
        r"\dot V_2 = -z_1^T K_1 z_1 - z_2^T K_2 z_2 - z_2^T \varepsilon(Z) - \sum_i \sigma_i \tilde W_i^T \hat W_i" + t20
        + r",\ " + eps_def + r"\ \text{under the declared } \tau, \dot{\hat W}",
        V_dot, R, dom_a, kind="identity", variant=var, scale=vmag + cmag + smag,
        title=f"Step 2 (Theorem 3.2) of {where}: V2_dot of (23) along the closed loop with the update law",
        notes=notes_v,
        source=_source(d),
    )]
    # completion of squares, per axis, on the weights only
    wdom = Domain([dom["W_hat"], ws] + ([dom["p"]] if d.is_parametric else []),
                  shells=[Shell("W_hat~0", {"W_hat": near_zero((1e-8, 1e-2))})],
                  pins=[Pin("W~=0", {"W_hat": 0.0, "W_star": 0.0}), Pin("W*=0", {"W_star": 0.0})],
                  name=f"{d.name}/{var} weights", description="estimated weights W_hat and ideal weights W*")
    L_sq = ca.vertcat(*[-t for t in sig])
    R_sq = ca.vertcat(*[half_s[i] - half_t[i] for i in range(n)])
    out.append(Claim(
        "sigma-squares",
        r"-\sigma_i \tilde W_i^T \hat W_i \le -\frac{\sigma_i}{2}\|\tilde W_i\|^2 + \frac{\sigma_i}{2}\|W_i^*\|^2,"
        r"\ i = 1 \ldots " + str(n),
        L_sq, R_sq, wdom, kind="inequality", variant=var, scale=ca.vertcat(*[ca.fabs(sig[i]) + half_t[i] + half_s[i]
                                                                            for i in range(n)]),
        title=f"completion of squares for the sigma-modification of {where}",
        notes="right - left = sigma_i/2 |W_hat_i|^2 >= 0 (sigma_i >= 0)", source=_source(d),
    ))
    out.append(Claim(
        "V-adaptive-combine",
        r"\Big(\text{right side of V2dot}\Big) - \Big(\text{bound of V-adaptive-bound}\Big) = \sum_i "
        r"\Big(-\sigma_i \tilde W_i^T \hat W_i + \frac{\sigma_i}{2}\|\tilde W_i\|^2 - \frac{\sigma_i}{2}\|W_i^*\|^2\Big)",
        R - B, ca.sum1(L_sq - R_sq), dom_a, kind="identity", variant=var, scale=cmag + smag,
        title="the combining step: V2dot and sigma-squares give V-adaptive-bound",
        notes="V2_dot - bound = (V2_dot - right side of V2dot) + sum_i (left_i - right_i of sigma-squares) <= 0",
        source=_source(d),
    ))
    bound_tex = (r"-z_1^T K_1 z_1 - z_2^T K_2 z_2 - z_2^T \varepsilon(Z)" + t20
                 + r" - \sum_i \frac{\sigma_i}{2}\|\tilde W_i\|^2 + \sum_i \frac{\sigma_i}{2}\|W_i^*\|^2")
    out.append(Chain(
        "V-adaptive-bound", r"\dot V_2 \le " + bound_tex, variant=var,
        links=[Link("V2dot", var, "link", "V2_dot equals the right side exactly (the update law cancels z2^T W~^T S)"),
               Link("sigma-squares", var, "link", "completion of squares for each sigma-modification term"),
               Link("V-adaptive-combine", var, "combine", "right side - bound = sum_i (left_i - right_i) of sigma-squares")],
        title=f"Theorem 3.2 for {where}: the bound on V2_dot before eps is bounded", source=_source(d),
    ))
    lmin2 = float(np.linalg.eigvalsh(np.asarray(d.K2, dtype=float)).min())
    z2z2 = ca.dot(z2, z2)
    U = (-z1Kz1 - (lmin2 - 0.5) * z2z2 + law20 - sum(half_t) + 0.5 * ca.dot(eps, eps) + sum(half_s))
    out.append(Claim(
        "V-adaptive-uub",
        r"\dot V_2 \le -z_1^T K_1 z_1 - (\lambda_{\min}(K_2) - \tfrac12)\|z_2\|^2" + t20
        + r" - \sum_i \frac{\sigma_i}{2}\|\tilde W_i\|^2 + \frac{\|\varepsilon(Z)\|^2}{2} + \sum_i \frac{\sigma_i}{2}"
        r"\|W_i^*\|^2\ \ (\le \ldots + \beta,\ \beta = \tfrac12\bar\varepsilon^2 + \sum_i \tfrac{\sigma_i}{2}\|W_i^*\|^2"
        r"\ \text{where } \|\varepsilon\| \le \bar\varepsilon)",
        V_dot, U, dom_a, kind="inequality", variant=var, obstacle=EPS_OBSTACLE, provers=UUB_PROVERS,
        scale=vmag + cmag + smag + ca.fabs(lmin2 - 0.5) * z2z2 + 0.5 * ca.dot(eps, eps),
        title=f"Theorem 3.2 for {where}: Young's inequality on z2^T eps, towards V2_dot <= -alpha V2 + beta",
        notes=(f"lambda_min(K2) = {lmin2:.6g} of the declared K2; -z2^T eps <= |z2|^2/2 + |eps|^2/2, |eps(Z)| taken "
               "pointwise (the smallest eps_bar that could serve at each point). The constant beta of Theorem 3.2 "
               "needs |eps| <= eps_bar on a compact set that the closed-loop solutions stay in: not proved here. The "
               "symbolic provers are not run on it (eps holds one exp atom per node: the scalar example's 16 nodes "
               "already give a normal form of 141109 terms, 130 s, no certificate)"),
        source=_source(d),
    ))
    return out


def design_claims(design, scenario, horizon: float, ic_samples: int = 4) -> list:
    """The generated claims of ``design`` (from derive) with simulation settings ``scenario``.

    A parametric ``design`` keeps its gains and constant bounds as the symbols p (pinned to the declared numbers
    in the domain): no constant is folded in double precision, so the exact test certifies the identities as
    rational functions of p too, i.e. for every value of the gains and bounds, not only the declared ones.
    """
    d = design
    name = d.name
    dom = design_domain(d, horizon)
    where = f"{name} ({d.variant})"
    V1_dot = time_derivative(d.V1, d)
    rhs1 = _v1_target(d)
    factor = r"\Lambda^{-1}" if d.Lambda is not None else ""
    out = [Claim(
        "V1dot", rf"\dot V_1 = -z_1^T K_1 z_1 + z_1^T {factor} J(\eta) z_2", V1_dot, rhs1, dom, kind="identity",
        variant=d.variant, title=f"Step 1 of {where}: V1_dot after alpha1",
        notes=f"barrier {d.barrier_kind}, constraint {d.constraint_kind}; V1_dot by AD along eta_dot = J v and t",
        scale=derivative_magnitude(d.V1, d) + ca.fabs(rhs1), source=f"generated from the declaration of {name}",
    )]
    if d.is_nn and not ca.SX(d.W_dot).is_zero():  # a learning network (a frozen one has W_hat_dot = 0)
        out += _adaptive_claims(d, dom, where)
    else:
        out.append(_v2_claim(d, dom, where))
    n = d.n_axes
    t0 = d.numeric()
    eta_d0, lo0, up0 = (np.asarray(x, dtype=float).ravel() for x in ca.Function(
        "bounds0", [t0.t], [t0.reference.eta_d, *t0.constraint.bounds(t0.t)])(0.0))
    h0, c0 = (up0 + lo0) / 2, (up0 - lo0) / 2
    s_var = Var.new("s_0", n, -1.0, 1.0, gap=1e-2, unit="z1(0) in units of the bound")
    s_decl = (np.asarray(scenario.eta0, dtype=float) - eta_d0 - c0) / h0
    ic = Domain([s_var], shells=[Shell("z1(0) near the bound", {"s_0": near_bound((1e-2, 1e-1))})],
                pins=[Pin("declared eta(0)", {"s_0": s_decl}, n=1)])

    def initial_state(pt):
        return eta_d0 + c0 + h0 * np.asarray(pt["s_0"], dtype=float), np.asarray(scenario.v0, dtype=float)

    if d.is_barrier:
        d_num = d.numeric()
        out.append(TrajectoryClaim(
            "invariance", r"z_1(0) \in (-k_a(0), k_b(0)) \Rightarrow z_1(t) \in (-k_a(t), k_b(t))\ \forall t",
            d_num, scenario, ic, initial_state, variant=d.variant, horizon=float(horizon), samples=int(ic_samples),
            refine=(), title=f"barrier invariance of {where} along closed-loop solutions",
            notes="from the declared eta(0) and sampled ones with |s_0| <= 0.99; v(0) as declared",
            source=f"generated from the declaration of {name}",
        ))
    for c in out:
        c.design_of = d  # the exact test reads the design's folded constants (constants.design_constants)
    return out


def _v2_at_start(design, scenario) -> float:
    """V2 at the declared initial state (t = 0, W irrelevant: model-based law)."""
    d = design.numeric()
    f = ca.Function("V2_0", [d.t, d.eta, d.v], [d.V2])
    return float(f(0.0, np.asarray(scenario.eta0, float), np.asarray(scenario.v0, float)))


def _ratio_bound(design, v2_0: float) -> list[float] | None:
    """Per-axis bound on z1_i / bound_i implied by V1 <= V2(0): log type sqrt(1 - e^(-2 V2(0))) (each axis's
    V_i = -1/2 log(1 - r_i^2) <= V1); tan type sqrt((2/pi) atan(pi V2(0) / k_i^2)) for constant bounds k_i."""
    n = design.n_axes
    if design.barrier_kind == "log":
        return [float(np.sqrt(-np.expm1(-2.0 * v2_0)))] * n
    if design.barrier_kind == "tan":
        d = design.numeric()
        lo, up = (np.asarray(ca.DM(k), dtype=float).ravel() for k in d.constraint.bounds(d.t))
        k = np.minimum(lo, up)
        return [float(np.sqrt(2.0 / np.pi * np.arctan(np.pi * v2_0 / ki**2))) for ki in k]
    return None


def compose_invariance(results: list, claims: list, log=None) -> list:
    """Upgrade ``invariance`` of a model-based variant whose ``V2dot`` is proved to ``proved``: V2_dot =
    -z1^T K1 z1 - z2^T K2 z2 <= 0 (K1, K2 SPD, checked at declaration) gives V1(t) <= V2(t) <= V2(0) < inf
    along every solution that starts inside, and V1 -> inf at the bound, so z1 never reaches it. The
    trajectory check stays in the record as the second method; if it refutes, nothing is upgraded and the
    disagreement is written into the notes."""
    by_key = {(r.claim.id, r.claim.variant): r for r in results}
    designs = {(c.id, c.variant): getattr(c, "design_of", None) for c in claims}
    out = []
    for r in results:
        key = (r.claim.id, r.claim.variant)
        d = designs.get(key)
        v2 = by_key.get(("V2dot", r.claim.variant))
        if r.claim.id != "invariance" or d is None or v2 is None or v2.verdict != "proved" or d.is_nn \
                or d.tau_max is not None:
            out.append(r)
            continue
        rec = dict(r.asdict())
        sc = next(c.scenario for c in claims if (c.id, c.variant) == key)
        v2_0 = _v2_at_start(d, sc)
        bound = _ratio_bound(d, v2_0)
        eig = [float(np.linalg.eigvalsh(np.asarray(k, float)).min()) for k in (d.K1, d.K2)]
        trajectory = {"verdict": rec["verdict"], "decided_by": rec["decided_by"], "worst_violation": rec["worst_violation"]}
        if rec["verdict"] == "refuted":
            rec["notes"] = list(rec["notes"]) + [
                "DISAGREEMENT: the Lyapunov argument from the proved V2dot would prove invariance, the trajectories "
                "refute it; the refutation stands (check the solver's step and the assumptions: known d, no actuator "
                "limit, solutions that exist)"]
            out.append(DetachedResult(rec, r.vector(), rec["verdict"], "", key[0], key[1]))
            continue
        rec.update(
            verdict="proved", decided_by="certificate: Lyapunov (V2dot proved)",
            proof={"proved": True, "certificate": "Lyapunov composition",
                   "statement": ("V2dot is proved (exact): V2_dot = -z1^T K1 z1 - z2^T K2 z2 <= 0 with min eig K1 = "
                                 f"{eig[0]:.6g}, min eig K2 = {eig[1]:.6g} > 0; so V1(t) <= V2(0) < inf along every "
                                 "solution that starts inside the constraint, and V1 -> inf at the bound: z1 never "
                                 "reaches it"),
                   "uses": ["V2dot"], "V2_at_declared_start": v2_0,
                   "ratio_bound_at_declared_start": bound,
                   "assumptions": "model-based law with the declared d (no actuator limit); the bound holds as long "
                                  "as the solution exists",
                   "trajectory_check": trajectory})
        if log:
            log(f"  invariance ({key[1]}): proved by the Lyapunov argument from V2dot; trajectory check "
                f"{trajectory['verdict']} (second method); V2(0) = {v2_0:.6g}")
        out.append(DetachedResult(rec, r.vector(), "proved", "", key[0], key[1]))
    return out
