"""Closed-loop vector field x_dot = F(t, x), x = [eta; v; W_hat], and the named CasADi Functions.

Every Function is named ``sblf_<quantity>`` with named ports; the names become C symbols.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ..util.errors import UsageError
from ..util.validation import check_array, check_number, show
from .derive import Design

__all__ = ["ClosedLoop", "build_closed_loop", "saturate", "OUTPUT_NAMES", "state_labels"]

# Per-sample outputs stored in trajectory.npz (all 3-vectors except V1, V2).
# ``tau`` is what the law commands, ``tau_applied`` what reaches the plant (saturated, [actuator]).
OUTPUT_NAMES = ("eta_d", "z1", "z2", "alpha1", "alpha1_dot", "tau", "V1", "V2", "nn_out", "f_model", "tau_applied")


def state_labels(plant_labels: tuple[str, ...], n_weights_per_axis: tuple[int, ...] = ()) -> list[str]:
    """Human-readable names of the state entries (used in stop messages): the plant's labels of eta and v
    (``Plant.labels``), then the network weights."""
    labels = list(plant_labels)
    for j, n in enumerate(n_weights_per_axis):
        labels += [f"W_hat_{j + 1}[{k}]" for k in range(n)]
    return labels


@dataclass(frozen=True)
class ClosedLoop:
    design: Design
    x: ca.SX
    x_dot: ca.SX
    tau_applied: ca.SX  # sat(tau) under the actuator limit, tau itself without one
    # "nominal": the design's own plant; "continuous" / "sampled": a perturbed plant (uncertain_loop.py),
    # "sampled" with a jump x+ = jump(t, x, *jump_inputs) at the control instants
    kind: str = "nominal"
    jump: ca.SX | None = None
    jump_inputs: tuple = ()

    @property
    def n_states(self) -> int:
        return int(self.x.shape[0])

    @property
    def n_weights(self) -> int:
        return int(self.design.W.shape[0])

    @property
    def n_axes(self) -> int:
        """n, the number of outputs eta (and of velocities v, torques tau)."""
        return int(self.design.eta.shape[0])

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(self.design.axis_names)

    def plant_labels(self) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
        """(axis labels, labels of eta and v, sblf_sim's CSV column names of eta and v): the plant's own
        (``Plant.labels``), or made from the axis names for a plant that declares none."""
        own = getattr(self.design.vessel, "labels", None)
        if callable(own):
            return own()
        names = self.axis_names
        columns = tuple(f"eta_{a}" for a in names) + tuple(f"v_{a}" for a in names)
        return names, columns, columns

    @property
    def labels(self) -> list[str]:
        labels = state_labels(self.plant_labels()[1], self.design.rbf.nodes if self.design.rbf is not None else ())
        if self.kind == "sampled":
            labels += [f"u_{i + 1} (held tau_{i + 1})" for i in range(self.n_axes)]
        return labels

    def barrier_numbers(self, p_value=None) -> np.ndarray:
        """Nb1 as the monitors see it: numbers, or (parametric design) Nb from ``p_value``. The runtime vector of
        an uncertain loop (uncertain_loop.Q_LAYOUT) holds no barrier: there Nb is the design's own."""
        expr = self.design.Nb_expr
        if isinstance(expr, ca.DM) or not ca.depends_on(expr, self.design.p):
            return np.asarray(ca.evalf(expr), dtype=float).ravel()
        value = self.p_value if p_value is None else np.asarray(p_value, dtype=float)
        return np.asarray(ca.Function("Nb", [self.design.p], [expr])(value), dtype=float).ravel()

    @cached_property
    def jump_function(self) -> ca.Function | None:
        """``sblf_jump(t, x, noise, Tc[, p]) -> x_plus`` of a sampled-data loop (None otherwise)."""
        if self.jump is None:
            return None
        noise, Tc = self.jump_inputs
        return self.function("sblf_jump", [self.design.t, self.x, noise, Tc], [self.jump],
                             ["t", "x", "noise", "Tc"], ["x_plus"])

    @property
    def is_parametric(self) -> bool:
        return self.design.is_parametric

    @property
    def p_value(self) -> np.ndarray:
        return self.design.p_value

    def function(self, name: str, inputs, outputs, in_names, out_names) -> ca.Function:
        """A named Function; in a parametric loop the runtime parameters p are appended as last input."""
        if self.is_parametric:
            inputs, in_names = list(inputs) + [self.design.p], list(in_names) + ["p"]
        return ca.Function(name, list(inputs), list(outputs), list(in_names), list(out_names))

    @cached_property
    def rhs(self) -> ca.Function:
        return self.function("sblf_closed_loop_rhs", [self.design.t, self.x], [self.x_dot], ["t", "x"], ["x_dot"])

    jacobian_loader = None  # where jacobian_x comes from when set (codegen.jacobians: the build cache)

    @cached_property
    def jacobian_x(self) -> ca.Function:
        """d(x_dot)/dx, once per loop: the implicit reference methods ask for it at every switch. On the 1542-state
        adaptive loop building it takes ~4.3 s, hence ``jacobian_loader``."""
        if self.jacobian_loader is not None:
            return self.jacobian_loader(self)
        return self.build_jacobian_x()

    def build_jacobian_x(self) -> ca.Function:
        """d(x_dot)/dx by AD."""
        jac = ca.jacobian(self.x_dot, self.x)
        return self.function("sblf_closed_loop_jac_x", [self.design.t, self.x], [jac], ["t", "x"], ["jac_x"])

    @cached_property
    def outputs(self) -> ca.Function:
        d = self.design
        exprs = [d.reference.eta_d, d.z1, d.z2, d.alpha1, d.alpha1_dot, d.tau, d.V1, d.V2, d.nn_out, d.f_model,
                 self.tau_applied]
        return self.function("sblf_outputs", [d.t, self.x], exprs, ["t", "x"], list(OUTPUT_NAMES))

    @cached_property
    def z1_ratio(self) -> ca.Function:
        """|z1_i| / Nb_i (constraint.ratio in general: 1 at the barrier), the barrier check done after every step."""
        d = self.design
        return self.function("sblf_z1_ratio", [d.t, self.x], [d.ratio], ["t", "x"], ["ratio"])

    @cached_property
    def monitor(self) -> ca.Function:
        """(|z1|/Nb, tau) at (t, x): what the stop conditions and metrics need after each step."""
        d = self.design
        return self.function(
            "sblf_monitor", [d.t, self.x], [d.ratio, d.tau], ["t", "x"], ["ratio", "tau"]
        )

    def named_functions(self) -> dict[str, ca.Function]:
        """The controller and model as separate Functions (for code generation and verification)."""
        d = self.design
        tau_sym = ca.SX.sym("tau", self.n_axes)
        fn = self.function
        fns = {
            "sblf_alpha1": fn("sblf_alpha1", [d.t, d.eta], [d.alpha1], ["t", "eta"], ["alpha1"]),
            "sblf_alpha1_dot": fn(
                "sblf_alpha1_dot", [d.t, d.eta, d.v], [d.alpha1_dot], ["t", "eta", "v"], ["alpha1_dot"]
            ),
            "sblf_tau": fn("sblf_tau", [d.t, d.eta, d.v, d.W], [d.tau], ["t", "eta", "v", "W"], ["tau"]),
            "sblf_w_dot": fn("sblf_w_dot", [d.t, d.eta, d.v, d.W], [d.W_dot], ["t", "eta", "v", "W"], ["W_dot"]),
            "sblf_vessel_rhs": ca.Function(
                "sblf_vessel_rhs",
                [d.t, d.eta, d.v, tau_sym],
                [d.vessel.eta_dot(), d.vessel.v_dot(tau_sym)],
                ["t", "eta", "v", "tau"],
                ["eta_dot", "v_dot"],
            ),
            "sblf_closed_loop_rhs": self.rhs,
            "sblf_outputs": self.outputs,
            "sblf_z1_ratio": self.z1_ratio,
        }
        return fns

    def initial_state(self, eta0, v0, W0: float = 0.0) -> np.ndarray:
        n = self.n_axes
        check_array(eta0, "eta0", (n,), exact=False)
        check_array(v0, "v0", (n,), exact=False)
        check_number(W0, "W0")
        n_w = int(self.design.W.shape[0])
        held = np.zeros(n if self.kind == "sampled" else 0)  # u before the first sample (set at t = 0)
        return np.concatenate([np.asarray(eta0, float), np.asarray(v0, float), np.full(n_w, float(W0)), held])


def saturate(tau: ca.SX, tau_max: np.ndarray | None) -> ca.SX:
    """Per-axis actuator saturation min(max(tau_i, -tau_max_i), tau_max_i); ``tau`` itself for no limit."""
    if not isinstance(tau, (ca.SX, ca.MX)) or tau.shape[1] != 1:
        raise UsageError(f"tau = {show(tau)} is not valid; valid: an n x 1 CasADi SX or MX expression")
    if tau_max is None:
        return tau
    n = tau.shape[0]
    check_array(tau_max, "tau_max", (n,), lo=0.0, exact=False,
                what=f"None (no limit) or {n} finite numbers > 0 (one per axis)")
    limit = ca.DM(np.asarray(tau_max, dtype=float).reshape(n, 1))
    return ca.fmin(ca.fmax(tau, -limit), limit)


def build_closed_loop(design: Design) -> ClosedLoop:
    """x = [eta; v; W_hat], x_dot = [J v; M^-1 (sat(tau) + d - C v - D v - g); W_hat_dot] under ``design``.

    The plant sees the saturated torque (``design.tau_max``); the adaptation law (21) and the monitors
    see the commanded one, as an implementation that clips at the actuator would.
    """
    if not isinstance(design, Design):
        raise UsageError(f"design = {show(design)} is not valid; valid: a Design from build_design")
    vessel = design.vessel
    x = ca.vertcat(design.eta, design.v, design.W)
    tau_applied = saturate(design.tau, design.tau_max)
    x_dot = ca.vertcat(vessel.eta_dot(), vessel.v_dot(tau_applied), design.W_dot)
    return ClosedLoop(design, x, x_dot, tau_applied)
