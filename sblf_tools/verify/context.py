"""What a claims module receives (Context, Settings) and the building blocks it uses: tracking-error domains, time derivatives along the vessel."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from ..paper.config import Scenario, resolve
from ..paper.design import build_design
from .constants import exact_constants
from .domains import Domain, Pin, Shell, Var, magnitude_band, near_bound, near_zero
from .proof import ProofSettings

__all__ = ["Settings", "Context", "tracking_domain", "time_derivative", "derivative_magnitude", "weight_blocks", "augmented_v2", "nn_error"]


@dataclass
class Settings:
    """Verifier settings (written to verification.json under config.verify)."""

    samples_log2: int = 12  # main Sobol set: 2**12 points
    shell_log2: int = 10  # each shell: 2**10 points
    pin_n: int = 256  # per pin and base group
    starts: int = 8  # optimizer starts per claim
    max_iter: int = 150
    seed: int = 0
    threads: int = 2
    trajectory: bool = True
    horizon: float = 2.0  # s, trajectory-check horizon
    ic_samples: int = 4  # initial conditions per trajectory claim (plus pins)
    perturb: float = 1e-7  # relative size of the isolation test around a counterexample
    exact_hessian_max_vars: int = 60
    big_claim_vars: int = 500  # claims with more variables (the NN weights) are costlier per point:
    big_samples_log2: int = 9  # ... they use 2**9 main points,
    big_shell_log2: int = 7  # 2**7 per shell,
    big_pin_n: int = 32  # 32 per pin and base group,
    big_starts: int = 4  # and 4 optimizer starts (limited-memory Hessian)
    deep_samples: int = 64  # barrier-near points (ball arithmetic) per shell that reaches below 1e-12
    big_deep_samples: int = 16
    prove: bool = True  # attempt a certificate for every claim not refuted
    prove_work: int = 10_000_000  # ball-arithmetic instructions per claim for the branch and bound (--prove-work)
    prove_budget: float = 300.0  # s per claim, a wall-clock safety cap on the branch and bound (--prove-budget)

    def proof_settings(self):
        return ProofSettings(seconds=self.prove_budget, max_work=self.prove_work)

    def asdict(self) -> dict:
        return dataclasses.asdict(self)


class Context:
    """What a claims module receives: the scenario and cached designs/closed loops built from it."""

    def __init__(self, user_config: Mapping | None = None, settings: Settings | None = None):
        self.config, self.scenario = resolve(user_config)
        self.settings = settings or Settings()
        self._designs: dict = {}
        # the process-level memo of closed-loop simulations (verify.trajectory.memo_of creates it on first use: a
        # run of the same content is simulated once for every claim and variant that needs it)
        self.trajectories = None

    def exact_constants(self):
        """Double constants of the designs read as the exact rationals they were rounded from (see
        :mod:`constants`); None when not available."""
        if not hasattr(self, "_constants"):
            self._constants = exact_constants(self)
        return self._constants

    def scenario_with(self, **changes) -> Scenario:
        """The scenario with some fields replaced (e.g. ``pinv_mode="exact"``)."""
        return dataclasses.replace(self.scenario, **changes) if changes else self.scenario

    def design(self, law: str, variant: str, **scenario_changes):
        """``build_design(scenario, law, variant)``, cached (same object, same symbols, one simulation)."""
        key = (law, variant, tuple(sorted(scenario_changes.items())))
        if key not in self._designs:
            sc = self.scenario_with(**scenario_changes)
            self._designs[key] = (build_design(sc, law, variant), sc)
        return self._designs[key][0]

    def design_scenario(self, design) -> Scenario:
        for d, sc in self._designs.values():
            if d is design:
                return sc
        return self.scenario


def tracking_domain(
    design,
    *,
    z2_typical: float = 5.0,
    z2_max: float = 100.0,
    t_range: tuple = (0.0, 20.0 * math.pi),
    gap: float = 1e-300,
    w_typical: float = 1.0,
    w_max: float = 10.0,
    z1_box: Sequence | None = None,
    shells: bool = True,
    pins: bool = True,
    name: str = "",
) -> Domain:
    """The domain of a design's claims in tracking-error coordinates (z1, z2, t[, W_hat]).

    The state is reached through the change of variables of Step 1: ``v = z2 + alpha1(t, eta)``, then
    ``eta = z1 + eta_d(t)``, so every sample is a valid state with the given errors. For barrier laws
    ``z1`` ranges over the open barrier box ``|z1_i| < Nb_i``, closed at gap coordinate
    ``g_i = 1 - z1_i^2/Nb_i^2 >= gap`` (default 1e-300: double precision samples down to 1e-12, ball
    arithmetic below). ``t`` spans the common period of eq. (35), 20 pi s. Shells: next to the barrier
    (gap ... 1e-2, any axes),
    ``z2`` next to 0 (1e-12 ... 1e-3), both at once, large ``z2`` (up to ``z2_max``). Pins: ``z2 = 0``
    and ``z1 = 0`` exactly.
    """
    Nb = np.asarray(design.Nb, dtype=float)
    box = Nb if z1_box is None else np.asarray(z1_box, dtype=float)
    z1 = Var.new("z1", 3, -box, box, gap=gap if design.is_barrier and z1_box is None else 0.0,
                 at_state=design.z1, unit="m, m, rad")
    z2 = Var.new("z2", 3, -z2_max, z2_max, typical=(-z2_typical, z2_typical), at_state=design.z2,
                 unit="m/s, m/s, rad/s")
    t = Var.of(design.t, t_range[0], t_range[1], name="t", at_state=design.t, unit="s")
    variables = [z1, z2, t]
    if design.W.shape[0] > 0:
        variables.append(Var.of(design.W, -w_max, w_max, name="W_hat", typical=(-w_typical, w_typical),
                                at_state=design.W))
    alpha1_eta = design.alpha1
    substitute = [(design.v, z2.symbol + alpha1_eta), (design.eta, z1.symbol + design.reference.eta_d)]
    sh, pn = [], []
    if shells:
        sh = [
            Shell("barrier", {"z1": near_bound((gap, 1e-2))}),
            Shell("z2~0", {"z2": near_zero((1e-12, 1e-3))}),
            Shell("barrier&z2~0", {"z1": near_bound((gap, 1e-2)), "z2": near_zero((1e-12, 1e-3))}),
            Shell("large z2", {"z2": magnitude_band(z2_typical, z2_max)}),
        ]
    if pins:
        pn = [Pin("z2=0", {"z2": 0.0}), Pin("z1=0", {"z1": 0.0})]
    return Domain(variables, substitute=substitute, shells=sh, pins=pn, name=name or f"{design.law}/{design.variant}",
                  description="tracking errors z1 = eta - eta_d, z2 = v - alpha1 and time t")


def time_derivative(expr, design, v_dot=None, W_dot=None) -> ca.SX:
    """d/dt of ``expr(t, eta, v, W)`` along eta_dot = J(eta) v (eq. (1)), v_dot and W_dot given (chain rule, AD).

    ``v_dot`` may be any expression (e.g. a free acceleration, or ``vessel.v_dot(tau)``); omitted terms
    are taken as zero (an expression that does not depend on v or W).
    """
    e = ca.SX(expr)
    out = ca.jacobian(e, design.eta) @ design.vessel.eta_dot() + ca.jacobian(e, design.t)
    if v_dot is not None:
        out = out + ca.jacobian(e, design.v) @ ca.SX(v_dot)
    if W_dot is not None and design.W.shape[0] > 0:
        out = out + ca.jacobian(e, design.W) @ ca.SX(W_dot)
    return out


def derivative_magnitude(expr, design, v_dot=None, W_dot=None) -> ca.SX:
    """Magnitude of the chain-rule sum of :func:`time_derivative` (``|grad| . |rate|`` termwise): the scale
    below which rounding of the cancelling terms cannot be told from a genuine residual."""
    e = ca.SX(expr)
    out = ca.fabs(ca.jacobian(e, design.eta)) @ ca.fabs(design.vessel.eta_dot()) + ca.fabs(ca.jacobian(e, design.t))
    if v_dot is not None:
        out = out + ca.fabs(ca.jacobian(e, design.v)) @ ca.fabs(ca.SX(v_dot))
    if W_dot is not None and design.W.shape[0] > 0:
        out = out + ca.fabs(ca.jacobian(e, design.W)) @ ca.fabs(ca.SX(W_dot))
    return out


def weight_blocks(design, vec) -> list:
    """Split a stacked weight vector like ``design.W`` into the per-output blocks W_1, W_2, W_3."""
    blocks, start = [], 0
    for n in design.rbf.nodes:
        blocks.append(vec[start : start + n])
        start += n
    return blocks


def augmented_v2(design, W_star, gamma) -> ca.SX:
    """V2 of eq. (23): V1 + z2^T M z2 / 2 + sum_i W~_i^T Gamma_i^-1 W~_i / 2, W~ = W_hat - W*, Gamma_i = gamma_i I."""
    Wt = weight_blocks(design, design.W - W_star)
    return design.V2 + 0.5 * sum(ca.dot(Wt[i], Wt[i]) / float(gamma[i]) for i in range(3))


def nn_error(design, W_star) -> ca.SX:
    """epsilon(Z) = f_model - W*^T S(Z): what the ideal weights miss of the unknown part (eq. (22))."""
    S = design.S
    blocks = weight_blocks(design, W_star)
    return design.f_model - ca.vertcat(*[ca.dot(blocks[j], S[: design.rbf.nodes[j]]) for j in range(3)])
