"""The weight part of Theorem 3.2's Lyapunov function, handled analytically: the adaptive law frozen at W*.

Theorem 3.2 (the proof of (34)) uses V = V2 + 1/2 sum_i W_tilde_i^T Gamma_i^-1 W_tilde_i with W_tilde = W_hat - W*.
The certificate takes **W* = 0**:

- the update law (21) with Gamma_i = gamma_i I gives, exactly,

      dV/dt = G(z, t, d_c) - sum_i sigma_i |W_hat_i|^2,

  where G is dV2/dt of the same law with W_hat = 0 (the network's output removed), because W_hat enters tau
  only through W_hat^T S(Z) and z2^T W_hat^T S cancels against W_hat^T Gamma^-1 W_hat_dot. No Young
  inequality (31) is needed, and the weight term is -2 sigma_i gamma_i w_i with w_i = |W_hat_i|^2 / (2 gamma_i);
- V(0) = V2(0) for W_hat(0) = 0 (no |W*|^2 / gamma term, which for the paper's Gamma = 0.01 I would be 50 |W*|^2);
- the approximation error is f itself, epsilon = f - 0^T S: it is bounded by ball arithmetic over the compact set
  each level induces, which is what the theorem's eps_bar needs (a least-squares W* shrinks epsilon but adds
  sigma |W*|^2 / 2 to beta and |W*|^2 / (2 gamma) to V(0); for the printed gamma = 0.01 that is the larger cost).

The identity above is certified exactly (:func:`verify.exact.certify_zero`) on the design as built, with its
1536 (or however many) weights as variables: the reduction to the z-space is a theorem about the law, not an
assumption.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..design.derive import Design
from ..util.errors import UsageError
from ..verify.constants import design_constants
from ..verify.exact import certify_zero

__all__ = ["WeightTerms", "weight_terms", "frozen_design", "W_STAR"]

W_STAR = "W* = 0"


@dataclass(frozen=True)
class WeightTerms:
    """Per axis: gamma_i (Gamma_i = gamma_i I), sigma_i, the node count l_i; rho = 2 min_i sigma_i gamma_i, the
    rate of the weight part; the exact identity certificate."""

    gamma: np.ndarray
    sigma: np.ndarray
    nodes: tuple
    identity: dict

    @property
    def rho(self) -> float:
        return float(2.0 * np.min(self.sigma * self.gamma))

    def w_hat_bound(self, level: float) -> np.ndarray:
        """max |W_hat_i| over {V <= level}: sum_i |W_hat_i|^2 / (2 gamma_i) <= level."""
        return np.sqrt(2.0 * self.gamma * float(level)) * (1 + 1e-15)

    def record(self) -> dict:
        return {"W_star": W_STAR, "gamma": [float(g) for g in self.gamma], "sigma": [float(s) for s in self.sigma],
                "nodes": list(self.nodes), "rho": self.rho, "identity_certificate": self.identity,
                "form": "dV/dt = G(z, t, d_c) - sum_i sigma_i |W_hat_i|^2, G = dV2/dt of the law with W_hat = 0"}


def _network_of(design: Design):
    decl = design.declaration
    net = None if decl is None else decl.law.network
    if net is None or design.rbf is None:
        raise UsageError(f"design {design.name} ({design.law}/{design.variant}) declares no RBF network; valid: "
                         "an adaptive law (20)-(21)")
    return net


def frozen_design(design: Design, weights: np.ndarray | None = None) -> Design:
    """The law with W_hat fixed at ``weights`` (default W* = 0): a design without weights, the same V2."""
    if design.is_parametric:
        design = design.numeric()
    value = ca.DM.zeros(design.W.shape[0], 1) if weights is None else ca.DM(np.asarray(weights, dtype=float))
    tau, nn_out = (ca.substitute(e, design.W, value) for e in (design.tau, design.nn_out))
    return dataclasses.replace(design, W=ca.SX(0, 1), tau=tau, nn_out=nn_out, W_dot=ca.SX(0, 1), S=ca.SX(0, 1),
                               rbf=None, law_kind="frozen-adaptive")


def weight_terms(design: Design) -> WeightTerms:
    """gamma, sigma of the declared network, checked against the update law as built, and the identity of the
    module docstring certified exactly."""
    if design.is_parametric:
        design = design.numeric()
    net = _network_of(design)
    if design.tau_max is not None:
        raise UsageError(f"design {design.name}: an actuator limit (tau_max) makes sat(tau) non-affine in W_hat; "
                         "valid for the adaptive certificate: no tau_max")
    n = design.n_axes
    gamma = np.broadcast_to(np.asarray(net.gamma, dtype=float), (n,)).copy()
    sigma = np.broadcast_to(np.asarray(net.sigma, dtype=float), (n,)).copy()
    if not (np.all(gamma > 0) and np.all(sigma > 0)):
        raise UsageError(f"design {design.name}: gamma = {gamma.tolist()}, sigma = {sigma.tolist()}; valid: all > 0 "
                         "(the sigma-modification of (21) is what bounds the weights)")
    nodes = tuple(int(k) for k in design.rbf.nodes)
    blocks, start = [], 0
    for k in nodes:
        blocks.append(design.W[start:start + k])
        start += k
    plant = design.plant
    dc = ca.SX.sym("d_c", n)
    frozen = frozen_design(design)

    def vdot2(tau):
        rhs = tau - plant.forces() + dc
        return (ca.jacobian(design.V2, design.t) + ca.jacobian(design.V2, design.eta) @ plant.eta_dot()
                + ca.dot(design.z2, rhs))

    weight_part = sum(ca.dot(blocks[i], design.W_dot[sum(nodes[:i]):sum(nodes[:i + 1])]) / gamma[i] for i in range(n))
    full = vdot2(design.tau) + weight_part
    claimed = vdot2(frozen.tau) - sum(sigma[i] * ca.dot(blocks[i], blocks[i]) for i in range(n))
    x_all = ca.vertcat(design.t, design.eta, design.v, design.W, dc)
    y = ca.SX.sym("x", x_all.shape[0])
    fn = ca.Function("cert_weight_identity", [y], [ca.densify(ca.substitute(full - claimed, x_all, y))])
    identity = certify_zero(fn, constants=design_constants([design]))
    if identity.get("zero") is not True:
        raise UsageError(f"design {design.name} ({design.law}/{design.variant}): dV/dt = G - sum_i sigma_i |W_hat_i|^2 "
                         f"is not certified exactly for gamma = {gamma.tolist()}, sigma = {sigma.tolist()} "
                         f"({identity.get('reason', 'the residual is not identically zero')}); valid: the update law "
                         "(21), W_hat_i_dot = -Gamma_i (S_i z2_i + sigma_i W_hat_i), with W_hat entering tau as W_hat^T S")
    return WeightTerms(gamma=gamma, sigma=sigma, nodes=nodes, identity=identity)
