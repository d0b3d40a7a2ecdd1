"""The closed loop of a robustness study: a perturbed plant under the nominal controller.

The controller (alpha1, tau, the NN and its update law (21)) is the design's, built on the nominal model.
The plant is Cybership II, eq. (1), with runtime coefficients q (a Monte Carlo run changes q, not the code):

    eta_dot = J(eta) v,   M_p v_dot = sat(tau) + d(t) + d_p(t) - C_p(v) v - D_p(v) v

M_p, C_p, D_p from the coefficients in q (uncertainty.PLANT_COEFFS), d(t) the scenario's disturbance and
d_p(t) = bias + a sin(w t + phi) + s [t >= t_s] per axis (q), sat the actuator limit of q (where declared).

Two controller implementations:

``continuous`` the controller acts on the exact state in continuous time: x = [eta; v; W_hat], one ODE
               (the fixed-step simulator and the reference integrator both apply).
``sampled``    a sampled-data (digital) controller: at t_j = j T_c it measures y_j = [eta; v](t_j) + n_j,
               commands u_j = tau(t_j, y_j, W_j) and updates W_{j+1} = W_j + T_c W_hat_dot(t_j, y_j, W_j)
               (forward Euler, as an implementation at rate 1/T_c would); u_j is held (zero-order hold)
               while the plant is integrated with the fixed step. x = [eta; v; W_hat; u]: a flow (W, u
               constant) and the jump x <- G(t_j, x, n_j, T_c) at every sample.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from ..model.uncertainty import PLANT_COEFFS, PLANT_GROUPS
from ..model.vessel import CYBERSHIP_II
from ..util.errors import UsageError
from .closed_loop import ClosedLoop
from .derive import Design

__all__ = ["Q_LAYOUT", "nominal_q", "q_for_draws", "build_uncertain_loop", "plant_v_dot", "plant_matrices",
           "m_inverse_times", "NO_LIMIT"]

# Runtime vector q of the uncertain loop (order fixed).
Q_LAYOUT: tuple[tuple[str, int], ...] = (
    ("plant", len(PLANT_COEFFS)),
    ("bias", 3),
    ("amplitude", 3),
    ("frequency", 3),
    ("phase", 3),
    ("step", 3),
    ("step_time", 3),
    ("tau_max", 3),
)
N_Q = sum(n for _, n in Q_LAYOUT)
NO_LIMIT = 1e300  # tau_max entry of a loop with saturation but no limit on that axis (finite: p must be)


def _offsets() -> dict[str, slice]:
    out, k = {}, 0
    for name, n in Q_LAYOUT:
        out[name] = slice(k, k + n)
        k += n
    return out


Q_SLICES = _offsets()


def nominal_plant(design: Design) -> dict[str, float]:
    """The nominal plant coefficients (M from the scenario's parameter set, D from Skjetne et al. 2005)."""
    vessel = design.vessel
    if not vessel.name.startswith("cybership2/"):
        raise UsageError(f"a robustness study perturbs the Cybership II plant; this design's vessel is {vessel.name!r}")
    M = np.asarray(vessel.M, dtype=float)
    values = {"m11": M[0, 0], "m22": M[1, 1], "m23": M[1, 2], "m33": M[2, 2],
              "c_m11": M[0, 0], "c_m22": M[1, 1], "c_m23": M[1, 2]}
    for name in PLANT_GROUPS["D"]:
        values[name] = float(getattr(CYBERSHIP_II, name))
    return {k: float(v) for k, v in values.items()}


def nominal_q(design: Design, tau_max: np.ndarray | None = None) -> np.ndarray:
    """q of the unperturbed plant, no extra disturbance, the scenario's actuator limit (NO_LIMIT: none)."""
    q = np.zeros(N_Q)
    plant = nominal_plant(design)
    q[Q_SLICES["plant"]] = [plant[c] for c in PLANT_COEFFS]
    q[Q_SLICES["tau_max"]] = NO_LIMIT if tau_max is None else np.asarray(tau_max, dtype=float)
    return q


def q_for_draws(q0: np.ndarray, draws: dict[str, list[float]]) -> np.ndarray:
    """q of one run: relative plant errors (group, then single coefficients), disturbance, actuator limit."""
    q = np.array(q0, dtype=float)
    plant = q[Q_SLICES["plant"]]
    nominal = plant.copy()
    for group, coeffs in PLANT_GROUPS.items():
        deltas = draws.get(f"plant.{group}")
        if deltas is not None:
            for c, delta in zip(coeffs, deltas):
                plant[PLANT_COEFFS.index(c)] = nominal[PLANT_COEFFS.index(c)] * (1.0 + delta)
    for i, c in enumerate(PLANT_COEFFS):
        if f"plant.{c}" in draws:
            plant[i] = nominal[i] * (1.0 + draws[f"plant.{c}"][0])
    q[Q_SLICES["plant"]] = plant
    for name in ("bias", "amplitude", "frequency", "phase", "step", "step_time"):
        if f"disturbance.{name}" in draws:
            q[Q_SLICES[name]] = draws[f"disturbance.{name}"]
    if "actuator.tau_max" in draws:
        q[Q_SLICES["tau_max"]] = draws["actuator.tau_max"]
    return q


def plant_matrices(q: ca.SX, v: ca.SX, t: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """(M_p, C_p(v), D_p(v), d_p(t)) of eq. (1) with the coefficients and the extra disturbance in q."""
    c = {name: q[Q_SLICES["plant"]][i] for i, name in enumerate(PLANT_COEFFS)}
    u, vv, r = v[0], v[1], v[2]
    # C(v) = -C(v)^T with the M entries c_m11, c_m22, c_m23 (Skjetne et al. 2005, eq. (38))
    C = ca.vertcat(
        ca.horzcat(0, 0, -c["c_m22"] * vv - c["c_m23"] * r),
        ca.horzcat(0, 0, c["c_m11"] * u),
        ca.horzcat(c["c_m22"] * vv + c["c_m23"] * r, -c["c_m11"] * u, 0),
    )
    au, av, ar = ca.fabs(u), ca.fabs(vv), ca.fabs(r)
    # D(v) (Skjetne et al. 2005, eq. (39)), as vessel.build_cybership
    d11 = -c["Xu"] - c["X_absu_u"] * au - c["Xuuu"] * u * u
    d22 = -c["Yv"] - c["Y_absv_v"] * av - c["Y_absr_v"] * ar
    d23 = -c["Yr"] - c["Y_absv_r"] * av - c["Y_absr_r"] * ar
    d32 = -c["Nv"] - c["N_absv_v"] * av - c["N_absr_v"] * ar
    d33 = -c["Nr"] - c["N_absv_r"] * av - c["N_absr_r"] * ar
    D = ca.vertcat(ca.horzcat(d11, 0, 0), ca.horzcat(0, d22, d23), ca.horzcat(0, d32, d33))
    bias, amp, freq = q[Q_SLICES["bias"]], q[Q_SLICES["amplitude"]], q[Q_SLICES["frequency"]]
    phase, step, t_step = q[Q_SLICES["phase"]], q[Q_SLICES["step"]], q[Q_SLICES["step_time"]]
    d_p = ca.vertcat(*[bias[i] + amp[i] * ca.sin(freq[i] * t + phase[i]) + ca.if_else(t >= t_step[i], step[i], 0)
                       for i in range(3)])
    M = ca.vertcat(ca.horzcat(c["m11"], 0, 0), ca.horzcat(0, c["m22"], c["m23"]), ca.horzcat(0, c["m23"], c["m33"]))
    return M, C, D, d_p


def m_inverse_times(M: ca.SX, rhs: ca.SX) -> ca.SX:
    """M^-1 rhs for M = [[m11, 0, 0], [0, m22, m23], [0, m23, m33]] in closed form (block diagonal)."""
    det = M[1, 1] * M[2, 2] - M[1, 2] * M[1, 2]
    return ca.vertcat(rhs[0] / M[0, 0], (M[2, 2] * rhs[1] - M[1, 2] * rhs[2]) / det,
                      (M[1, 1] * rhs[2] - M[1, 2] * rhs[1]) / det)


def plant_v_dot(design: Design, q: ca.SX, v: ca.SX, t: ca.SX, force: ca.SX) -> ca.SX:
    """M_p^-1 (force + d + d_p - C_p v - D_p v): eq. (1) with the coefficients in q."""
    M, C, D, d_p = plant_matrices(q, v, t)
    return m_inverse_times(M, force + design.vessel.d + d_p - C @ v - D @ v)


def build_uncertain_loop(design: Design, *, saturate: bool, sampled: bool) -> ClosedLoop:
    """The closed loop of the module docstring; its runtime parameters are q (``loop.p``, nominal ``loop.p_value``).

    ``saturate``: apply sat with the limits in q (a study that declares an actuator limit); otherwise the plant
    sees tau itself (as the nominal loop without [actuator]). ``sampled``: the sampled-data controller.
    """
    if not isinstance(design, Design):
        raise UsageError(f"design = {design!r} is not valid; valid: a Design from build_design")
    if design.is_parametric:
        raise UsageError("a robustness study needs a numeric design (build_design(..., parametric=False))")
    q = ca.SX.sym("q", N_Q)
    q0 = nominal_q(design, design.tau_max)
    t, eta, v, W = design.t, design.eta, design.v, design.W
    limit = q[Q_SLICES["tau_max"]]

    def sat(tau):
        return ca.fmin(ca.fmax(tau, -limit), limit) if saturate else tau

    J = design.vessel.J
    if not sampled:
        tau_applied = sat(design.tau)
        x = ca.vertcat(eta, v, W)
        x_dot = ca.vertcat(J @ v, plant_v_dot(design, q, v, t, tau_applied), design.W_dot)
        d = dataclasses.replace(design, p=q, p_value=q0)
        return ClosedLoop(d, x, x_dot, tau_applied, kind="continuous")
    u = ca.SX.sym("u", 3)
    noise = ca.SX.sym("noise", 6)
    Tc = ca.SX.sym("Tc")
    tau_applied = sat(u)
    x = ca.vertcat(eta, v, W, u)
    x_dot = ca.vertcat(J @ v, plant_v_dot(design, q, v, t, tau_applied), ca.SX.zeros(W.shape[0] + 3, 1))
    y_subs = ca.substitute([design.tau, design.W_dot], [eta, v], [eta + noise[0:3], v + noise[3:6]])
    jump = ca.vertcat(eta, v, W + Tc * y_subs[1], y_subs[0])
    d = dataclasses.replace(design, p=q, p_value=q0, tau=u)
    return ClosedLoop(d, x, x_dot, tau_applied, kind="sampled", jump=jump, jump_inputs=(noise, Tc))
