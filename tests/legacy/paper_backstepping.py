"""FROZEN COPY of sblf_tools/backstepping.py before issue 12 (the paper-specific derivation): the bitwise
reference that the declared paper design (sblf_tools/paper.py through the generic derivation) is held to.
Do not edit.

Backstepping design, eqs. (11)-(21): z1, alpha1, exact alpha1_dot, z2, the control laws, adaptation.

Laws
----
``sblf-ideal``  model-based law (18) with the SBLF (8)
``sblf-nn``     adaptive NN law (20) with update law (21)
``quad-ideal``  law (18) re-derived for V1 = 1/2 z1^T z1 (the paper's "without constraints")
``quad-nn``     law (20)-(21) re-derived for V1 = 1/2 z1^T z1

Variants
--------
``printed``   the equations as printed. Where the print is an evident typo we follow the evident
              intent and make the literal reading selectable (see ``Interpretation``).
``minimal``   the smallest change that makes the printed design consistent: the printed alpha1
              (12) (stabilising for diagonal K1, with V1_dot <= -z1^T K1 z1 + coupling) and the
              coupling term J^T Lambda^-1 z1 of the corrected variant in (18)/(20).
``corrected`` the laws that make the printed Lyapunov identities true (see derivations/):
              alpha1 (12) with the per-axis factor Lambda = diag(Nb_i^2 - z1_i^2) instead of the
              scalar Nb^T Nb - z1^T z1, and the coupling term of (18)/(20) as J^T Lambda^-1 z1
              instead of sum_i I_i J^T z1 / (Nb_i^2 - z1_i^2) = Lambda^-1 J^T z1.
The quadratic designs are textbook (alpha1 = J^T(-K1 z1 + eta_d_dot), coupling J^T z1); both
variants coincide for them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from sblf_tools.model.barrier import barrier_gap, quadratic_v1, sblf_v1
from sblf_tools.model.rbf import RBFLayer, build_rbf, gaussian_basis
from sblf_tools.model.reference import Reference, check_reference, paper_reference
from sblf_tools.model.vessel import Vessel, check_vessel
from sblf_tools.paper.checks import check_law, check_reference_start, check_scenario, check_variant
from sblf_tools.paper.config import Scenario
from sblf_tools.paper.declaration import build_vessel
from sblf_tools.util.errors import UsageError
from sblf_tools.util.validation import check_array, check_choice, show

__all__ = [
    "Interpretation",
    "Design",
    "build_design",
    "alpha1_expr",
    "alpha1_dot_expr",
    "coupling_expr",
    "pinv_row",
    "pinv_exact",
    "PARAM_LAYOUT",
    "param_values",
    "param_symbols",
]


@dataclass(frozen=True)
class Interpretation:
    """Decisions on the printed text that a user may want to flip.

    eq20_y_denominator : "y" (default) or "psi". The second (z2^T)^dagger term of (20) prints
        N_b1^T I_psi N_b1 - z1^T I_y z1 in its denominator; the other two terms and (24) use the
        same axis throughout, so we read I_y. "psi" keeps the literal print.
    """

    eq20_y_denominator: str = "y"


def pinv_exact(z2: ca.SX) -> ca.SX:
    """(z2^T)^dagger of eq. (20): the Moore-Penrose inverse of the row z2^T, z2 / |z2|^2, 0 at z2 = 0.

    CasADi's if_else discards the unselected branch's NaN (if_else_zero), so z2 = 0 gives exactly 0.
    """
    n2 = ca.dot(z2, z2)
    return ca.if_else(n2 > 0, z2 / n2, ca.DM.zeros(3, 1))


def pinv_row(z2: ca.SX, mode: str, delta: float) -> ca.SX:
    """(z2^T)^dagger, exact (discontinuous at 0) or regularised z2 / (|z2|^2 + delta)."""
    check_choice(mode, "pinv mode", ("exact", "regularised"))
    if mode == "exact":
        return pinv_exact(z2)
    if not isinstance(delta, (ca.SX, ca.MX)):  # a runtime parameter is checked as Scenario.pinv_delta
        check_array(delta, "delta", (), lo=0.0, what="a finite number > 0 [(m/s)^2] for mode 'regularised'")
    return z2 / (ca.dot(z2, z2) + delta)


def alpha1_expr(law: str, variant: str, J, z1, eta_d_dot, K1, Nb) -> ca.SX:
    """Virtual control alpha1, eq. (12), per law and variant."""
    check_law(law)
    check_variant(variant)
    if law.startswith("quad"):
        return J.T @ (-K1 @ z1 + eta_d_dot)
    if variant in ("printed", "minimal"):
        # eq. (12): alpha1 = J^T [-(Nb^T Nb - z1^T z1) K1 z1 + eta_d_dot]
        factor = ca.dot(Nb, Nb) - ca.dot(z1, z1)
        return J.T @ (-factor * (K1 @ z1) + eta_d_dot)
    # corrected: per-axis factor Lambda = diag(Nb_i^2 - z1_i^2), so that (13) holds with
    # V1_dot = -z1^T K1 z1 + z1^T Lambda^-1 J z2.
    lam = barrier_gap(z1, Nb)
    return J.T @ (-lam * (K1 @ z1) + eta_d_dot)


def alpha1_dot_expr(alpha1, eta, v, t, J) -> ca.SX:
    """Exact alpha1_dot = d(alpha1)/d(eta) J(eta) v + d(alpha1)/dt (eta_d, eta_d_dot are functions of t).

    Chain rule through eta_dot = J(eta) v (eq. (1)) and the reference derivatives: a function of the
    measured eta, v and of t only, never of v_dot.
    """
    return ca.jacobian(alpha1, eta) @ (J @ v) + ca.jacobian(alpha1, t)


def coupling_expr(law: str, variant: str, J, z1, Nb) -> ca.SX:
    """The term of (18)/(20) that cancels the z1-z2 coupling of (13) (enters tau with a minus sign)."""
    check_law(law)
    check_variant(variant)
    if law.startswith("quad"):
        return J.T @ z1
    lam = barrier_gap(z1, Nb)
    if variant == "printed":
        # eq. (18): sum_i I_i J^T z1 / (Nb_i^2 - z1_i^2) = Lambda^-1 J^T z1
        return (J.T @ z1) / lam
    return J.T @ (z1 / lam)


@dataclass(frozen=True)
class Design:
    """All expressions of one law and variant, built once, in the symbols t, eta, v, W.

    ``W`` stacks the weight vectors W_hat_1, W_hat_2, W_hat_3 (0x1 for the ideal laws).
    """

    law: str
    variant: str
    vessel: Vessel
    reference: Reference
    rbf: RBFLayer | None
    interpretation: Interpretation
    Nb: np.ndarray
    K1: np.ndarray
    K2: np.ndarray
    t: ca.SX
    eta: ca.SX
    v: ca.SX
    W: ca.SX
    z1: ca.SX
    alpha1: ca.SX
    alpha1_dot: ca.SX
    z2: ca.SX
    V1: ca.SX
    V2: ca.SX  # V1 + 1/2 z2^T M z2 (eq. (14)); the W_tilde term of (23) needs the unknown W*
    f_model: ca.SX  # C v + D v + g - d + M alpha1_dot: what the NN must learn, eq. (22)
    Z: ca.SX  # NN input [eta; v; alpha1; alpha1_dot]
    S: ca.SX  # all l Gaussian nodes S(Z), eq. (5)
    nn_out: ca.SX  # W_hat^T S(Z) (zeros for the ideal laws)
    pinv: ca.SX  # (z2^T)^dagger as configured
    tau: ca.SX
    W_dot: ca.SX  # eq. (21), stacked like W
    p: ca.SX  # runtime parameters (PARAM_LAYOUT); 0x1 once substituted
    p_value: np.ndarray  # the scenario's numbers for p
    Nb_expr: ca.SX  # Nb as it enters the expressions (from p, or numbers)
    extras: dict = field(default_factory=dict)
    tau_max: np.ndarray | None = None  # actuator limit applied by the closed loop (None: no limit)

    @property
    def is_parametric(self) -> bool:
        return int(self.p.shape[0]) > 0

    def numeric(self, p_value: np.ndarray | None = None) -> "Design":
        """This design with p replaced by numbers (default: the scenario's) in every expression."""
        if not self.is_parametric:
            return self
        if p_value is not None:
            check_array(p_value, "p_value", (int(self.p.shape[0]),), exact=False,
                        what=f"{int(self.p.shape[0])} finite numbers in PARAM_LAYOUT order")
        value = ca.DM(self.p_value if p_value is None else np.asarray(p_value, dtype=float))
        names = [n for n in _EXPR_FIELDS]
        exprs = [getattr(self, n) for n in names] + [self.Nb_expr, self.extras["coupling"]]
        subs = ca.substitute(exprs, [self.p], [value])
        fields = dict(zip(names, subs[: len(names)]))
        extras = {**self.extras, "coupling": subs[-1]}
        if "tau_of_nn" in extras:  # substituted on its own: the expressions above are not affected by it
            extras["tau_of_nn"] = ca.substitute(extras["tau_of_nn"], self.p, value)
        return replace(
            self,
            **fields,
            Nb_expr=ca.DM(ca.evalf(subs[len(names)])),
            extras=extras,
            p=ca.SX(0, 1),
            p_value=np.asarray(value, dtype=float).ravel(),
        )

    @property
    def axis_names(self) -> tuple[str, ...]:
        return ("x", "y", "psi")

    @property
    def constraint_kind(self) -> str:
        """"symmetric": constant |z1_i| < Nb_i (monitors use |z1|/Nb); otherwise see ``bounds_function``."""
        return "symmetric"

    @property
    def is_nn(self) -> bool:
        return self.law.endswith("-nn")

    @property
    def is_barrier(self) -> bool:
        return self.law.startswith("sblf")

    def node_counts(self) -> dict[str, int]:
        """CasADi SX node counts of the key expressions (code size grows with them)."""
        return {
            "alpha1": int(ca.n_nodes(self.alpha1)),
            "alpha1_dot": int(ca.n_nodes(self.alpha1_dot)),
            "tau": int(ca.n_nodes(self.tau)),
            "W_dot": int(ca.n_nodes(self.W_dot)),
        }


_EXPR_FIELDS = ("z1", "alpha1", "alpha1_dot", "z2", "V1", "V2", "f_model", "Z", "S", "nn_out", "pinv", "tau", "W_dot")


def _nn_weights(rbf: RBFLayer) -> tuple[ca.SX, list[ca.SX]]:
    W = ca.SX.sym("W", rbf.n_weights)
    blocks, start = [], 0
    for n in rbf.nodes:
        blocks.append(W[start : start + n])
        start += n
    return W, blocks


# Runtime parameter vector p (order fixed; matrices column-major as CasADi reshapes): a compiled
# library with p as an input serves every gain/barrier/NN-rate setting without recompiling.
PARAM_LAYOUT: tuple[tuple[str, tuple[int, int]], ...] = (
    ("Nb", (3, 1)),
    ("K1", (3, 3)),
    ("K2", (3, 3)),
    ("gamma", (3, 1)),
    ("sigma", (3, 1)),
    ("width", (1, 1)),
    ("pinv_delta", (1, 1)),
)


def param_values(scenario: Scenario) -> np.ndarray:
    """The numeric p of ``scenario`` in PARAM_LAYOUT order."""
    parts = {
        "Nb": scenario.Nb,
        "K1": np.asarray(scenario.K1).flatten(order="F"),
        "K2": np.asarray(scenario.K2).flatten(order="F"),
        "gamma": scenario.gamma,
        "sigma": scenario.sigma,
        "width": [scenario.width],
        "pinv_delta": [scenario.pinv_delta],
    }
    return np.concatenate([np.asarray(parts[name], dtype=float).ravel() for name, _ in PARAM_LAYOUT])


def param_symbols() -> tuple[ca.SX, dict[str, ca.SX]]:
    size = sum(r * c for _, (r, c) in PARAM_LAYOUT)
    p = ca.SX.sym("p", size)
    out, k = {}, 0
    for name, (r, c) in PARAM_LAYOUT:
        out[name] = ca.reshape(p[k : k + r * c], r, c)
        k += r * c
    return p, out


def build_design(
    scenario: Scenario,
    law: str = "sblf-nn",
    variant: str = "printed",
    vessel: Vessel | None = None,
    reference: Reference | None = None,
    interpretation: Interpretation | None = None,
    parametric: bool = False,
) -> Design:
    """Build every expression of ``law``/``variant`` for ``scenario`` (eqs. (11)-(21)).

    The graph is always built with the runtime parameters p (PARAM_LAYOUT) as symbols, once.
    ``parametric=False`` (default) substitutes the scenario's numbers, so every expression depends
    on t, eta, v, W only; ``parametric=True`` keeps p free (``Design.p``, value ``Design.p_value``).
    """
    # Every argument is checked before any symbolic work (api_checks: one-line errors naming the argument).
    check_scenario(scenario, paper_reference=reference is None)
    check_law(law)
    check_variant(variant)
    if not isinstance(parametric, bool):
        raise UsageError(f"parametric = {show(parametric)} is not valid; valid: True or False")
    if interpretation is None:
        interpretation = Interpretation(eq20_y_denominator=scenario.eq20_y_denominator)
    elif not isinstance(interpretation, Interpretation):
        raise UsageError(f"interpretation = {show(interpretation)} is not valid; valid: None or an Interpretation")
    check_choice(interpretation.eq20_y_denominator, "interpretation.eq20_y_denominator", ("y", "psi"))
    if vessel is not None:
        check_vessel(vessel)
    if reference is not None:
        check_reference(reference)
        check_reference_start(scenario, reference)
    vessel = vessel if vessel is not None else build_vessel(scenario)
    eta, v, t = vessel.eta, vessel.v, vessel.t
    if reference is None:
        reference = paper_reference(t)
    elif not ca.is_equal(reference.t, t):
        reference = Reference(
            reference.name,
            t,
            *[ca.substitute(e, reference.t, t) for e in (reference.eta_d, reference.eta_d_dot, reference.eta_d_ddot)],
        )
    p, prm = param_symbols()
    Nb, K1, K2 = prm["Nb"], prm["K1"], prm["K2"]
    J = vessel.J
    M = ca.DM(vessel.M)

    z1 = eta - reference.eta_d  # Step 1: z1 := eta - eta_d
    alpha1 = alpha1_expr(law, variant, J, z1, reference.eta_d_dot, K1, Nb)
    alpha1_dot = alpha1_dot_expr(alpha1, eta, v, t, J)
    z2 = v - alpha1  # z2 := v - alpha1
    V1 = sblf_v1(z1, Nb) if law.startswith("sblf") else quadratic_v1(z1)
    V2 = V1 + 0.5 * ca.dot(z2, M @ z2)
    f_model = vessel.forces() + M @ alpha1_dot
    coupling = coupling_expr(law, variant, J, z1, Nb)
    pinv = pinv_row(z2, scenario.pinv_mode, prm["pinv_delta"])
    Z = ca.vertcat(eta, v, alpha1, alpha1_dot)

    rbf = None
    if law.endswith("-ideal"):
        # eq. (18): tau = C v + D v + g - d + M alpha1_dot - K2 z2 - (coupling)
        W = ca.SX(0, 1)
        S = ca.SX(0, 1)
        nn_out = ca.SX.zeros(3, 1)
        tau = f_model - K2 @ z2 - coupling
        W_dot = ca.SX(0, 1)
        extras_nn = {}
    else:
        rbf = build_rbf(scenario.nodes, scenario.width, scenario.centres, scenario.seed, n_inputs=Z.shape[0],
                        box=scenario.centre_box)
        W, blocks = _nn_weights(rbf)
        S = gaussian_basis(rbf, Z, width=prm["width"])
        S_j = [S[:n] for n in rbf.nodes]
        nn_out = ca.vertcat(*[ca.dot(blocks[j], S_j[j]) for j in range(3)])

        def law_tau(nn):
            """tau of eq. (20) given the network's output ``nn`` (3x1)."""
            tau = -K2 @ z2 - coupling + nn
            if law.startswith("sblf"):
                # eq. (20): - sum_i Nb_i^2 (z2^T)^dagger z1^T K1 z1 / (Nb_i^2 - z1_i^2)
                z1Kz1 = ca.dot(z1, K1 @ z1)
                den = barrier_gap(z1, Nb)
                if interpretation.eq20_y_denominator == "psi":
                    den = ca.vertcat(den[0], Nb[2] ** 2 - z1[1] ** 2, den[2])
                tau = tau - pinv * z1Kz1 * ca.sum1(Nb**2 / den)
            return tau

        tau = law_tau(nn_out)
        # The same law with the network's output as a symbol, built by the same operations: what the compiled
        # rollout evaluates after its own loop over the nodes (codegen/functions.py, nn_kernel_functions).
        nn_sym = ca.SX.sym("nn_out", 3)
        extras_nn = {"nn_sym": nn_sym, "tau_of_nn": law_tau(nn_sym)}
        # eq. (21): W_hat_i_dot = -Gamma_i (S_i(Z) z2_i + varsigma_i W_hat_i), Gamma_i = gamma_i I
        gamma, sigma = prm["gamma"], prm["sigma"]
        W_dot = ca.vertcat(*[-gamma[j] * (S_j[j] * z2[j] + sigma[j] * blocks[j]) for j in range(3)])
        if not scenario.nn_adapt:  # nn.adapt = false: the network is frozen at W0 (no-NN baseline)
            W_dot = ca.SX.zeros(W_dot.shape)
    design = Design(
        law=law,
        variant=variant,
        vessel=vessel,
        reference=reference,
        rbf=rbf,
        interpretation=interpretation,
        Nb=np.asarray(scenario.Nb, dtype=float),
        K1=np.asarray(scenario.K1, dtype=float),
        K2=np.asarray(scenario.K2, dtype=float),
        t=t,
        eta=eta,
        v=v,
        W=W,
        z1=z1,
        alpha1=alpha1,
        alpha1_dot=alpha1_dot,
        z2=z2,
        V1=V1,
        V2=V2,
        f_model=f_model,
        Z=Z,
        S=S,
        nn_out=nn_out,
        pinv=pinv,
        tau=tau,
        W_dot=W_dot,
        p=p,
        p_value=param_values(scenario),
        Nb_expr=Nb,
        extras={"coupling": coupling, **extras_nn},
        tau_max=None if scenario.tau_max is None else np.asarray(scenario.tau_max, dtype=float),
    )
    return design if parametric else design.numeric()
