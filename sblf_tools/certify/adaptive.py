"""The sublevel-set certificate of an adaptive law (20)-(21): Theorem 3.2's V, the weights handled analytically.

V = V2 + sum_i |W_hat_i|^2 / (2 gamma_i) (Theorem 3.2's function with W* = 0, ``certify.weights``), and exactly

    dV/dt = G(z, t, d_c) - sum_i sigma_i |W_hat_i|^2 = G - sum_i 2 sigma_i gamma_i w_i,   w_i = |W_hat_i|^2/(2 gamma_i),

with G the derivative of V2 under the law with W_hat = 0. On the shell {V = L}, V2(z) = L - sum_i w_i, so
sum_i 2 sigma_i gamma_i w_i >= rho (L - V2(z)) with rho = 2 min_i sigma_i gamma_i, and

    dV/dt <= H_L(z, t, d_c) := G(z, t, d_c) + rho (V2(z) - L).

**Invariance of {V <= L}**: H_L < 0 on the whole z-sublevel set {V2 <= L} (every t of the range, every |d_c| <= d_max):
a branch and bound over the error coordinates (z1, z2, t, d_c), never over the weights. V(0) = V2(0) for
W_hat(0) = 0, so the level search starts at V_0 = sup V2 over the initial set, as for the model-based laws.

**Ultimate level V_u < L**: dV/dt < 0 whenever V_u <= V <= L follows from G < 0 on {V_u <= V2 <= L} and
H_{V_u} < 0 on {V2 <= V_u}. Every solution then enters {V <= V_u} in finite time and stays.

**Bounds** over {V <= L}: |z1_i| and |z2_i| from the level, |eta_i| by branch and bound, |W_hat_i| <= sqrt(2 gamma_i L),
|tau_i| <= sup |tau_i(W_hat = 0)| + sqrt(2 gamma_i L) sup |S_i(Z)| (Cauchy-Schwarz on W_hat_i^T S_i).

**Theorem 3.2's own argument**, instantiated: (34) in the corrected chain (``eq34-chain``) reads
dV/dt <= -alpha V + beta with eps_bar = sup |f(Z)| over the set (W* = 0, omega_m = 0), d1 = 1/lambda_min(K2),

    alpha(L) = min(lambda_min(K1) min_i Nb_i^2 (1 - e^-2L) / L,  lambda_min(K2) / lambda_max(M),  rho),
    beta(L)  = (eps_bar(L) + |d_max|)^2 / (2 lambda_min(K2)),

(-z1^T K1 z1 <= -alpha V1 on {V1 <= L} because (1 - e^-2u)/u decreases). The proof's V(t) <= V(0) + beta/alpha
closes at L when V_0 + beta(L)/alpha(L) < L: a trajectory that stays in {V <= L} has eps <= eps_bar(L), so it
cannot reach L. eps_bar grows with L (alpha1_dot grows like 1/gap), so the search says at which level, if any.
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from ..design.derive import Design
from ..model.barrier import barrier_gap
from ..util.errors import UsageError
from ..verify.constants import design_constants
from ..verify.exact import certify_zero
from ..verify.tape import tape_of
from .certificate import (LEVEL_FACTORS, ULTIMATE_STEPS, axes_record, finite_or_none, hypotheses, level_box,
                          margin_record, shell_box, time_range, worst_d_setter, z1_bound_of_level)
from .intervals import evaluate
from .problem import certificate_functions
from .search import Band, Budget, certified_max, prove_negative
from .sets import CertifySet
from .signals import with_gradient
from .weights import WeightTerms, frozen_design, weight_terms

__all__ = ["certify_adaptive"]

BOUND_BOXES = 100_000  # per bound (eps_bar, |S_i|, eta, tau): a count, so the record is the same on every machine


class _Shifted:
    """H_L = G + rho (V2 - L) on the shell problem's coordinates: the tapes for one level L."""

    def __init__(self, S, rho: float, level: float):
        y = ca.SX.sym("y", S.size)
        h = S.Vdot(y) + rho * (S.V(y) - level)
        self.value = tape_of(ca.Function("cert_H", [y], [ca.densify(h)], {"cse": True}))
        self.grad = tape_of(with_gradient("cert_H_grad", y, h))


def _negative(S, value, grad, band: Band, budget: Budget, worst_d):
    tp = S.tapes
    return prove_negative(value, grad, tp["V"], tp["V_grad"], band, budget, S.d, worst_d)


class _Accounting:
    def __init__(self):
        self.work = {"boxes": 0, "seconds": 0.0, "conditions": []}

    def __call__(self, name, res):
        w = self.work
        w["boxes"] += int(res.boxes)
        w["conditions"].append({"condition": name, "status": getattr(res, "status", "bound"), "boxes": int(res.boxes),
                                "seconds": round(res.seconds, 3), "ended_by_time": bool(res.by_time)})
        w["reproducible"] = w.get("reproducible", True) and not res.by_time


def _bound_tapes(F, expr: ca.SX, name: str):
    """(value, grad) tapes of an expression of (t, eta, v) in the certificate's coordinates y."""
    y = F.V.sx_in(0)  # the very symbol in_y substitutes into (an SX Function keeps its input primitives)
    e = F.in_y(expr)
    free = [v.name() for v in ca.symvar(e) if not ca.depends_on(y, v)]
    if free:
        raise UsageError(f"the certificate's {name} depends on {', '.join(free)} besides the state and t")
    return (tape_of(ca.Function(name, [y], [ca.densify(e)], {"cse": True})), tape_of(with_gradient(name + "_grad", y, e)))


def chain_form(frozen: Design) -> dict:
    """Whether G (dV2/dt of the law with W_hat = 0, as built) is exactly the corrected chain's
    -z1^T K1 z1 - z2^T K2 z2 + z2^T (d_c - f): the form (34)'s constants are instantiated for."""
    plant = frozen.plant
    n = frozen.n_axes
    dc = ca.SX.sym("d_c", n)
    rhs = frozen.tau - plant.forces() + dc
    G = (ca.jacobian(frozen.V2, frozen.t) + ca.jacobian(frozen.V2, frozen.eta) @ plant.eta_dot()
         + ca.dot(frozen.z2, rhs))
    K1, K2 = ca.DM(np.asarray(frozen.K1, dtype=float)), ca.DM(np.asarray(frozen.K2, dtype=float))
    chain = (-ca.dot(frozen.z1, K1 @ frozen.z1) - ca.dot(frozen.z2, K2 @ frozen.z2)
             + ca.dot(frozen.z2, dc - frozen.f_model))
    x_all = ca.vertcat(frozen.t, frozen.eta, frozen.v, dc)
    y = ca.SX.sym("x", x_all.shape[0])

    def zero(expr, name):
        return certify_zero(ca.Function(name, [y], [ca.densify(ca.substitute(expr, x_all, y))]),
                            constants=design_constants([frozen]))

    equal = zero(G - chain, "cert_chain_form")
    if equal.get("zero") is True:
        return {**equal, "form": "G = -z1^T K1 z1 - z2^T K2 z2 + z2^T (d_c - f)"}
    law = None if frozen.declaration is None else frozen.declaration.law
    lam_K1 = float(np.linalg.eigvalsh(0.5 * (np.asarray(frozen.K1, float) + np.asarray(frozen.K1, float).T)).min())
    if (law is not None and law.eq20_term and law.pinv_mode == "regularised" and law.eq20_denominator is None
            and lam_K1 > 0):
        # eq. (20)'s extra term with the regularised (z2^T)^dagger = z2 / (|z2|^2 + delta): G = chain - s/(s + delta) Q,
        # s = |z2|^2 >= 0, Q = z1^T K1 z1 sum_i Nb_i^2 / (Nb_i^2 - z1_i^2) >= 0 on the constraint set (K1 > 0)
        s2 = ca.dot(frozen.z2, frozen.z2)
        Nb = ca.DM(np.asarray(frozen.Nb, dtype=float))
        Q = ca.dot(frozen.z1, K1 @ frozen.z1) * ca.sum1(Nb**2 / barrier_gap(frozen.z1, Nb))
        below = zero(G - chain + s2 / (s2 + float(law.pinv_delta)) * Q, "cert_chain_form_eq20")
        if below.get("zero") is True:
            return {**below, "form": "G = -z1^T K1 z1 - z2^T K2 z2 + z2^T (d_c - f) - |z2|^2/(|z2|^2 + delta) "
                                     "z1^T K1 z1 sum_i Nb_i^2/(Nb_i^2 - z1_i^2) <= the chain's form (K1 > 0)"}
    return {**equal, "form": None}


def _theorem_constants(design: Design, weights: WeightTerms, level: float, eps_bar: np.ndarray,
                       d_max: np.ndarray, V0: float) -> dict:
    """alpha(L), beta(L) of (34) in the corrected chain (module docstring) and whether V_0 + beta/alpha < L."""
    K1, K2 = np.asarray(design.K1, dtype=float), np.asarray(design.K2, dtype=float)
    lam_K1 = float(np.linalg.eigvalsh(0.5 * (K1 + K1.T)).min())
    lam_K2 = float(np.linalg.eigvalsh(0.5 * (K2 + K2.T)).min())
    plant = design.plant
    lam_M = float(np.linalg.eigvalsh(np.asarray(plant.M, dtype=float)).max()) if plant.M_is_constant else None
    Nb = np.asarray(design.Nb, dtype=float)
    shrink = -math.expm1(-2.0 * level) / level
    terms = {"z1: lambda_min(K1) min_i Nb_i^2 (1 - e^-2L)/L": lam_K1 * float(np.min(Nb**2)) * shrink,
             "z2: lambda_min(K2)/lambda_max(M)": None if lam_M is None else lam_K2 / lam_M,
             "weights: 2 min_i sigma_i gamma_i": weights.rho}
    finite = [v for v in terms.values() if v is not None]
    alpha = min(finite) if len(finite) == 3 else None
    eps_norm = float(np.linalg.norm(eps_bar))
    beta = (eps_norm + float(np.linalg.norm(d_max))) ** 2 / (2.0 * lam_K2)
    bound = None if alpha is None else V0 + beta / alpha
    return {"level": level, "alpha": alpha, "alpha_terms": terms, "eps_bar": [float(v) for v in eps_bar],
            "eps_bar_norm": eps_norm, "d1": 1.0 / lam_K2, "omega_m": 0.0, "beta": beta,
            "V0_plus_beta_over_alpha": bound, "closes": bool(bound is not None and bound < level)}


def _initial_level(F, cset: CertifySet, budget: Budget, account) -> float:
    lay, tp = F.layout, F.tapes
    lo0 = np.concatenate([cset.z1_lo, cset.z2_lo, [0.0], np.zeros(lay.n)])
    hi0 = np.concatenate([cset.z1_hi, cset.z2_hi, [0.0], np.zeros(lay.n)])
    band0 = Band(lo0, hi0, -np.inf, np.inf, tuple(range(2 * lay.n)))
    v0 = certified_max(tp["V"], tp["V_grad"], 1, tp["V"], tp["V_grad"], band0, budget, None, rel_tol=1e-2)[0]
    account("V_0 = sup V over the initial set at t = 0 (W_hat(0) = 0: V = V2)", v0)
    return max(float(v0.upper), 1e-12), v0


def _level_sup(F, design, tapes, n_out: int, level: float, t_range, d_max, account, what: str) -> list:
    """sup |f_k| over {V2 <= level} x t_range x d box, per output (BOUND_BOXES each)."""
    lay, tp = F.layout, F.tapes
    lo, hi = level_box(F, design, level, t_range, d_max)
    band = Band(lo, hi, -np.inf, level, tuple(lay.split))
    res = certified_max(tapes[0], tapes[1], n_out, tp["V"], tp["V_grad"], band, Budget(BOUND_BOXES, 3600.0), lay.d,
                        rel_tol=0.05)
    for k, r in enumerate(res):
        account(f"sup {what}_{k} over {{V <= {level:.6g}}}", r)
    return res


def _levels(design, V0) -> list:
    Nb = np.asarray(design.Nb, dtype=float)
    return [V0 * f for f in LEVEL_FACTORS if not np.any(z1_bound_of_level(Nb, V0 * f) >= Nb * (1 - 1e-12))]


def _theorem_levels(F, design, weights, V0, t_range, d_max, account, eps_tapes, chain: dict) -> list:
    """Theorem 3.2's instantiated constants at every level tried (eps_bar(L) by branch and bound); empty when G is
    not the corrected chain's form (the printed (34) is refuted: its constants bound nothing)."""
    if chain.get("zero") is not True:
        return []
    out = []
    for L in _levels(design, V0):
        eps = _level_sup(F, design, eps_tapes, design.n_axes, L, t_range, np.zeros_like(d_max), account, "|f|")
        out.append(_theorem_constants(design, weights, L, np.array([r.upper for r in eps]), d_max, V0))
    return out


def _invariant_level(S, F, design, weights, V0, t_range, d_max, budget, worst_d, account, note):
    """The first level V_0 x 2^k with H_L < 0 on {V2 <= L}; the tries; the margin of the last failure."""
    tried, margin = [], None
    for L in _levels(design, V0):
        H = _Shifted(S, weights.rho, L)
        lo, hi = shell_box(S, F, design, L, t_range, d_max)
        res = _negative(S, H.value, H.grad, Band(lo, hi, -np.inf, L, S.split), budget, worst_d)
        account(f"H < 0 on {{V2 <= {L:.6g}}} (dV/dt < 0 on {{V = {L:.6g}}})", res)
        tried.append({"level": L, "status": res.status, "boxes": res.boxes, "worst_upper": finite_or_none(res.worst_upper),
                      "shell_dVdt_at_least": None if res.witness is None else float(res.witness["f_lower"])})
        note(f"level {L:.6g}: {res.status} ({res.boxes} boxes, {res.seconds:.1f} s)")
        if res.status == "proved":
            return L, res, tried, None
        if margin is None or res.status == "failed":
            margin = margin_record(res, L, S.names)
            margin["condition"] = (f"dV/dt < 0 on the shell V = {L:.6g}, i.e. G + rho (V2 - {L:.6g}) < 0 on "
                                   f"{{V2 <= {L:.6g}}} (rho = {weights.rho:.6g})")
    return None, None, tried, margin


def _ultimate_level(S, F, design, weights, level, t_range, d_max, budget, worst_d, account, note):
    """The smallest V_bar / 4^k with dV/dt < 0 on {V_u <= V <= V_bar} (module docstring), its decay rate, the
    tries."""
    tp = S.tapes
    ultimate, rate, tries = level, None, []
    small = Budget(max(1, budget.boxes // 4), budget.seconds / 4)
    lo_L, hi_L = shell_box(S, F, design, level, t_range, d_max)
    for k in range(1, ULTIMATE_STEPS + 1):
        Vu = level / 4.0**k
        outer = _negative(S, tp["Vdot"], tp["Vdot_grad"], Band(lo_L, hi_L, Vu, level, S.split), small, worst_d)
        account(f"G < 0 on {{{Vu:.6g} <= V2 <= {level:.6g}}}", outer)
        inner = None
        if outer.status == "proved":
            H = _Shifted(S, weights.rho, Vu)
            lo, hi = shell_box(S, F, design, Vu, t_range, d_max)
            inner = _negative(S, H.value, H.grad, Band(lo, hi, -np.inf, Vu, S.split), small, worst_d)
            account(f"H < 0 on {{V2 <= {Vu:.6g}}}", inner)
        status = "proved" if inner is not None and inner.status == "proved" else (inner or outer).status
        tries.append({"level": Vu, "status": status, "boxes": outer.boxes + (inner.boxes if inner else 0)})
        note(f"band [{Vu:.6g}, {level:.6g}]: {status}")
        if status != "proved":
            break
        ultimate, rate = Vu, float(-max(outer.certified_upper, inner.certified_upper))
    return ultimate, rate, tries


def _shell_refutes(tried: list, weights: WeightTerms) -> dict:
    """The levels at which no argument with this V can close: H_L(z) >= 0 at a point of {V2 <= L} is dV/dt at a
    state of the shell {V = L} (all of the weight budget L - V2(z) on an axis with the smallest sigma_i gamma_i),
    so no constants alpha, beta with V_0 + beta/alpha < L exist there (they would give dV/dt < 0 on the shell)."""
    bad = [{"level": t["level"], "dV/dt_at_least": t["shell_dVdt_at_least"]} for t in tried
           if t["status"] == "failed" and t["shell_dVdt_at_least"] is not None]
    return {"levels": bad, "axis_of_smallest_rate": int(np.argmin(weights.sigma * weights.gamma)),
            "text": ("at every level tried a state on the shell {V = L} has dV/dt >= 0: Theorem 3.2's argument with "
                     "W* = 0 cannot close there, for any alpha, beta" if bad and len(bad) == len(tried) else
                     f"{len(bad)} of {len(tried)} levels tried have a shell state with dV/dt >= 0")}


def certify_adaptive(design: Design, cset: CertifySet, t_final: float, Nc1: np.ndarray | None = None,
                     progress=None) -> dict:
    """The certificate record of an adaptive ``design`` on ``cset`` (module docstring)."""
    if design.Nb is None or design.barrier_kind != "log":
        raise UsageError(f"design {design.name} ({design.law}/{design.variant}): barrier '{design.barrier_kind}'; "
                         "valid here: the log-type SBLF of eq. (8) with a constant symmetric bound")
    note = progress or (lambda msg: None)
    t_start = time.perf_counter()
    if design.is_parametric:
        design = design.numeric()
    if cset.param_box:
        raise UsageError(f"--param-box with the adaptive law {design.law} ({design.variant}): with M_p != M the network "
                         "term z2^T M M_p^-1 W_hat^T S no longer cancels against the update law (21), so Theorem 3.2's "
                         "V has no weight-free derivative; valid: a model-based law, or no --param-box")
    weights = weight_terms(design)
    frozen = frozen_design(design)
    axes = tuple(design.axis_names)
    Nb = np.asarray(design.Nb, dtype=float)
    t_range, covers, period = time_range(design, cset, t_final)
    F = certificate_functions(frozen, t_range)
    S, lay = F.shell, F.layout
    budget = Budget(cset.budget_boxes, cset.budget_seconds)
    d_max = np.asarray(cset.d_max, dtype=float)
    acc = _Accounting()
    eps_tapes = _bound_tapes(F, frozen.f_model, "cert_f_model")
    V0, v0 = _initial_level(F, cset, budget, acc)
    note(f"initial level V_0 <= {V0:.6g} ({v0.boxes} boxes); rho = 2 min sigma_i gamma_i = {weights.rho:.6g}")
    worst_d = worst_d_setter(S, d_max)
    level, shell, tried, margin = _invariant_level(S, F, frozen, weights, V0, t_range, d_max, budget, worst_d, acc,
                                                   note)
    chain = chain_form(frozen)
    theorem = _theorem_levels(F, frozen, weights, V0, t_range, d_max, acc, eps_tapes, chain)
    closes_at = next((t["level"] for t in theorem if t["closes"]), None)
    note("Theorem 3.2's argument (34): " + ("not instantiated (G is not the corrected chain's form)" if not theorem else
         f"closes at V = {closes_at:.6g}" if closes_at is not None else
         f"does not close at any level tried (V_0 + beta/alpha >= L at each of {len(theorem)})"))
    record = {
        "argument": "sublevel set of Theorem 3.2's V = V2 + sum_i |W_hat_i|^2/(2 gamma_i) (W* = 0); dV/dt = G - "
                    "sum_i sigma_i |W_hat_i|^2 exactly (identity certificate), so dV/dt < 0 on {V = L} follows from "
                    "G + rho (V2 - L) < 0 on {V2 <= L}, decided over (z1, z2, t, d_c) by branch and bound",
        "law": "adaptive (20)-(21)",
        "covers": covers, "t_range": list(t_range), "reference_period": period,
        "arithmetic": "interval arithmetic on IEEE doubles, outward rounded; sin, cos, exp, log by argument "
                      "reduction and series with remainder and rounding bounds (certify.elementary); mean-value form "
                      "with AD gradients",
        "hypotheses": hypotheses(F),
        "weights": weights.record(),
        "initial_level": V0, "levels_tried": tried,
        "initial_argmax": None if v0.argmax is None else [float(v) for v in v0.argmax[:2 * lay.n]],
        "derivative": S.record(),
        "theorem_3_2": {
            "form": "(34) in the corrected chain with W* = 0: dV/dt <= -alpha(L) V + beta(L) on {V <= L}; the proof's "
                    "V(t) <= V(0) + beta/alpha closes at L when V_0 + beta(L)/alpha(L) < L",
            "chain_form_certificate": chain,
            "applies": bool(theorem),
            "levels": theorem,
            "closes_at": closes_at,
            "shell_refutes": _shell_refutes(tried, weights),
        },
    }
    if level is None:
        record.update({"verdict": "not-proved", "level": None, "ultimate_level": None, "margin": margin})
        acc.work["seconds"] = round(time.perf_counter() - t_start, 3)
        record["work"] = acc.work
        return record
    ultimate, ultimate_rate, ultimate_tries = _ultimate_level(S, F, frozen, weights, level, t_range, d_max,
                                                              budget, worst_d, acc, note)
    if ultimate_rate is None:
        ultimate_rate = float(-shell.certified_upper)
    record.update(_bounds(F, design, frozen, weights, level, t_range, d_max, acc, axes, Nb))
    record.update({
        "verdict": "proved",
        "level": level,
        "ultimate_level": ultimate,
        "ultimate_decay_rate": ultimate_rate,
        "ultimate_time_bound": (level - ultimate) / ultimate_rate if ultimate < level and ultimate_rate > 0 else 0.0,
        "ultimate_levels_tried": ultimate_tries,
        "z1_ultimate_bound": axes_record(axes, z1_bound_of_level(Nb, ultimate)),
        "margin": None,
        "decay_rate_on_shell": float(-shell.certified_upper),
    })
    if Nc1 is not None:
        record["eta_constraint"] = axes_record(axes, Nc1)
        record["eta_kept"] = bool(all(record["eta_bound"][a] < c for a, c in zip(axes, Nc1)))
    acc.work["seconds"] = round(time.perf_counter() - t_start, 3)
    record["work"] = acc.work
    return record


def _bounds(F, design: Design, frozen: Design, weights: WeightTerms, level: float, t_range, d_max, account, axes,
            Nb) -> dict:
    """z1, z2, eta, W_hat and tau bounds over {V <= level} (module docstring)."""
    lay, tp = F.layout, F.tapes
    n = design.n_axes
    lo, hi = level_box(F, frozen, level, t_range, d_max)
    band = Band(lo, hi, -np.inf, level, tuple(lay.split))
    eta = certified_max(tp["eta"], tp["eta_grad"], n, tp["V"], tp["V_grad"], band, Budget(BOUND_BOXES, 3600.0), lay.d)
    for k, r in enumerate(eta):
        account(f"sup |eta_{axes[k]}| over {{V <= V_bar}}", r)
    tau0 = _level_sup(F, frozen, (tp["tau"], tp["tau_grad"]), n, level, t_range, d_max, account, "|tau(W_hat = 0)|")
    starts = np.concatenate([[0], np.cumsum(weights.nodes)])
    S2 = ca.vertcat(*[ca.sumsqr(design.S[int(starts[i]):int(starts[i + 1])]) for i in range(n)]) \
        if design.S.shape[0] == int(starts[-1]) else ca.vertcat(*[ca.sumsqr(design.S[:k]) for k in weights.nodes])
    s2 = _level_sup(F, frozen, _bound_tapes(F, S2, "cert_S_norm2"), n, level, t_range, d_max, account, "|S|^2")
    S_bound = np.array([min(math.sqrt(r.upper), math.sqrt(k)) for r, k in zip(s2, weights.nodes)]) * (1 + 1e-15)
    W_bound = weights.w_hat_bound(level)
    tau_bound = np.array([r.upper for r in tau0]) + W_bound * S_bound
    z1_bound = z1_bound_of_level(Nb, level)
    return {
        "z1_bound": axes_record(axes, z1_bound),
        "z1_bound_over_Nb": axes_record(axes, z1_bound / Nb),
        "z2_bound": axes_record(axes, hi[lay.z2]),
        "eta_bound": axes_record(axes, [r.upper for r in eta]),
        "eta_attained": axes_record(axes, [r.lower for r in eta]),
        "W_hat_bound": axes_record(axes, W_bound),
        "S_norm_bound": axes_record(axes, S_bound),
        "tau_bound": axes_record(axes, tau_bound),
        "tau_bound_parts": {"frozen_law": axes_record(axes, [r.upper for r in tau0]),
                            "network": axes_record(axes, W_bound * S_bound),
                            "text": "sup |tau_i(W_hat = 0)| + sqrt(2 gamma_i V_bar) sup |S_i(Z)|"},
        "tau_attained": axes_record(axes, [r.lower for r in tau0]),
        "tau_converged": all(r.converged for r in tau0),
        "tau_coordinates": "time coordinate",
    }
