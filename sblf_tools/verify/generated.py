"""The step claims of a declared design, generated from its declaration (``sblf verify --design FILE``).

For every design the same three claims, whatever its plant, barrier or law:

- ``V1dot``: V1_dot = -z1^T K1 z1 + z1^T Lambda^-1 J(eta) z2 after alpha1 (Step 1; Lambda the barrier's per-axis
  factor, 1 for the quadratic V1). The left side is V1 differentiated by AD along eta_dot = J v and t (so the
  k_dot/k term of a time-varying bound is in it); the right side is the target, not the design's own alpha1: a
  hand-written alpha1 that misses the barrier factor is refuted here, with a counterexample.
- ``V2dot``: V2_dot = -z1^T K1 z1 - z2^T K2 z2 + z2^T (tau - tau_model) after tau (Step 2), with
  V2 = V1 + 1/2 z2^T M(eta) z2 differentiated by AD along the plant (v_dot = M^-1 (tau + d - n)) and
  tau_model the model-based law; for the model-based law the last term is absent: V2_dot <= 0 exactly.
- ``invariance``: z1(0) inside the constraint => z1(t) inside it for all t in the horizon, along closed-loop
  solutions from the declared and sampled initial states (verdict classes: a fixed-step stop is re-examined
  by the reference integrator).

The domain is in normalised error coordinates s in (-1, 1)^n: z1 = c(t) + h(t) s with h = (k_upper + k_lower)/2,
c = (k_upper - k_lower)/2, so it covers constant, asymmetric and time-varying bounds alike, open at the
barrier (gap coordinate 1 - s_i^2 down to 1e-12 in double precision).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .claims import Claim, TrajectoryClaim
from .context import derivative_magnitude, time_derivative
from .domains import Domain, Pin, Shell, Var, magnitude_band, near_bound, near_zero
from .engine import DetachedResult

__all__ = ["design_claims", "design_domain", "CLAIM_IDS"]

CLAIM_IDS = ("V1dot", "V2dot", "invariance")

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
    """K1 or K2 as it enters the design: the slice of p (parametric) or the numbers."""
    if not design.is_parametric:
        return ca.DM(getattr(design, name))
    k = 0
    for key, (r, c) in design.param_layout:
        if key == name:
            return ca.reshape(design.p[k : k + r * c], r, c)
        k += r * c
    raise KeyError(name)  # pragma: no cover - every layout has K1 and K2


def _v1_target(design) -> ca.SX:
    z1, z2, J, K1 = design.z1, design.z2, design.vessel.J, _gain(design, "K1")
    cross = z1 if design.Lambda is None else z1 / design.Lambda
    return -ca.dot(z1, K1 @ z1) + ca.dot(cross, J @ z2)


def _tau_model(design) -> ca.SX:
    """The model-based law of the same design: f_model - K2 z2 - coupling (eq. (18) generalised)."""
    return design.f_model - _gain(design, "K2") @ design.z2 - design.extras["coupling"]


def design_claims(design, scenario, horizon: float, ic_samples: int = 4) -> list:
    """The generated claims of ``design`` (from derive) with simulation settings ``scenario``.

    A parametric ``design`` keeps its gains and constant bounds as the symbols p (pinned to the declared numbers
    in the domain): no constant is folded in double precision, so the exact test certifies the identities as
    rational functions of p too, i.e. for every value of the gains and bounds, not only the declared ones.
    """
    d = design
    name = d.name
    dom = design_domain(d, horizon)
    K1, K2 = _gain(d, "K1"), _gain(d, "K2")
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
    v_dot = d.vessel.v_dot(d.tau)
    V2_dot = time_derivative(d.V2, d, v_dot=v_dot, W_dot=None)
    rhs2 = -ca.dot(d.z1, K1 @ d.z1) - ca.dot(d.z2, K2 @ d.z2)
    if d.is_nn:
        rhs2 = rhs2 + ca.dot(d.z2, d.tau - _tau_model(d))
    scale2 = derivative_magnitude(d.V2, d, v_dot=v_dot) + ca.fabs(rhs2)
    stmt2 = r"\dot V_2 = -z_1^T K_1 z_1 - z_2^T K_2 z_2" + (r" + z_2^T(\tau - \tau_{model})" if d.is_nn else "")
    out.append(Claim(
        "V2dot", stmt2, V2_dot, rhs2, dom, kind="identity", variant=d.variant,
        title=f"Step 2 of {where}: V2_dot after tau", scale=scale2,
        notes="V2 = V1 + z2^T M(eta) z2 / 2 by AD along the plant" + (", M_dot included" if not d.vessel.M_is_constant else ""),
        source=f"generated from the declaration of {name}",
    ))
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
