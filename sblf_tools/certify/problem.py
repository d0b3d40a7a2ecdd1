"""The functions a sublevel-set certificate evaluates, in the error coordinates of a model-based design.

Coordinates y = [z1 (n); z2 (n); t; d_c (n)]: the tracking error z1 = eta - eta_d(t), the second error
z2 = v - alpha1, the time t over the certified range, and an unknown disturbance d_c added to the plant,
M(eta) v_dot + n(eta, v) = tau + d(t) + d_c (any time dependence, |d_c,i| <= d_max,i). A point y gives the state

    eta = eta_d(t) + z1,   v = alpha1(t, eta) + z2,

so the box of y covers every state of the set, at every time of the range. On it the certificate evaluates
the design's own V = V2 (V1 + 1/2 z2^T M z2, eq. (14)) and its true derivative along the closed loop as built,

    dV/dt = dV/dt|_x + dV/deta J(eta) v + dV/dv M(eta)^-1 (sat(tau) + d - n + d_c),

with tau the law's expression and sat the declared actuator limit: the derivative of the function, by AD
through every expression, never the identity the derivation claims (the printed (19) is refuted, and a
certificate of the printed law must be of that law). d_c enters linearly, so its box costs no splitting.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca

from ..design.closed_loop import saturate
from ..design.derive import Design
from ..util.errors import UsageError
from ..verify.constants import design_constants
from ..verify.exact import certify_zero
from ..verify.tape import Tape, tape_of
from .plant_box import PlantBox, mismatch_term
from .signals import ShellProblem, shell_problem, with_gradient

__all__ = ["Layout", "CertificateFunctions", "certificate_functions", "FROZEN"]

FROZEN = "frozen-adaptive"  # Design.law_kind of an adaptive law with W_hat fixed (certify.weights.frozen_design)


@dataclass(frozen=True)
class Layout:
    """Where each coordinate sits in y."""

    n: int

    @property
    def z1(self) -> slice:
        return slice(0, self.n)

    @property
    def z2(self) -> slice:
        return slice(self.n, 2 * self.n)

    @property
    def t(self) -> int:
        return 2 * self.n

    @property
    def d(self) -> slice:
        return slice(2 * self.n + 1, 3 * self.n + 1)

    @property
    def size(self) -> int:
        return 3 * self.n + 1

    @property
    def split(self) -> list[int]:
        """The coordinates the branch and bound splits (d_c enters linearly: never split)."""
        return list(range(2 * self.n + 1))

    def names(self, axes) -> list[str]:
        return [f"z1_{a}" for a in axes] + [f"z2_{a}" for a in axes] + ["t"] + [f"d_{a}" for a in axes]


@dataclass(frozen=True)
class CertificateFunctions:
    """SX Functions of y (one input, one stacked output each) and their tapes."""

    layout: Layout
    V: ca.Function  # [V]
    V_grad: ca.Function  # [V; dV/dy]
    Vdot: ca.Function  # [dV/dt]
    Vdot_grad: ca.Function  # [dV/dt; d(dV/dt)/dy]
    tau: ca.Function  # commanded tau (n)
    tau_grad: ca.Function  # [tau (n); d tau/dy (n x size, column-major)]
    eta: ca.Function  # eta (n)
    eta_grad: ca.Function  # [eta (n); d eta/dy]
    eta_d: ca.Function  # eta_d(t) of the scalar t
    alpha1: ca.Function  # alpha1 (n): v = alpha1 + z2
    identity: dict  # exact certificate (verify.exact) that dV/dt along the plant equals the structured form used
    shell: ShellProblem | None = None  # what the invariance conditions are decided on (signals.py)
    in_y: object = None  # expression of (t, eta, v) -> the same expression of y (further bounds: certify.adaptive)

    @cached_property
    def tapes(self) -> dict[str, Tape]:
        return {name: tape_of(getattr(self, name)) for name in ("V", "V_grad", "Vdot", "Vdot_grad", "tau", "tau_grad",
                                                                  "eta", "eta_grad")}


def _structured_derivative(design: Design, tau_applied: ca.SX, dc: ca.SX) -> ca.SX:
    """dV/dt written so that nothing large cancels: V1_dot = dV1/dt + dV1/deta J v and
    M z2_dot + 1/2 M_dot z2 = -K2 z2 - coupling + d_c + (sat(tau) - tau), which is the model-based law (18),
    tau = f_model - K2 z2 - coupling, on the plant it was built for. Used only when the exact test proves it
    equal to the derivative as built (:func:`certificate_functions`)."""
    plant = design.plant
    # V1 depends on t only through z1 = eta - eta_d (constant bounds): V1_dot = dV1/deta (J v - eta_d_dot), with
    # the very eta_d_dot node that alpha1 holds, so that in the error coordinates (J v - eta_d_dot) simplifies
    # where alpha1 cancels it (CasADi folds (a + b) - b); equal to dV1/dt + dV1/deta J v by AD when the folded
    # constants are read as the values they were rounded from (verify.constants)
    V1_dot = ca.jacobian(design.V1, design.eta) @ (plant.eta_dot() - design.reference.eta_d_dot)
    if design.law_kind == FROZEN:
        # an adaptive law frozen at W* (certify.weights): M z2_dot + 1/2 M_dot z2 = tau - f_model + d_c, f_model of
        # eq. (22); nothing of tau cancels against f_model here (the network stands where the model would)
        return V1_dot + ca.dot(design.z2, tau_applied - design.f_model + dc)
    coupling = design.extras.get("coupling", ca.SX.zeros(design.n_axes, 1))
    u = -ca.DM(design.K2) @ design.z2 - coupling + dc + (tau_applied - design.tau)
    return V1_dot + ca.dot(design.z2, u)


def certificate_functions(design: Design, t_range=None, box: PlantBox | None = None) -> CertificateFunctions:
    """The certificate's Functions for a model-based ``design`` (numeric, no weights; or an adaptive law frozen
    at W*, ``certify.weights``); with ``t_range`` also the shell problem (signal coordinates where certified, else the time coordinate over t_range)."""
    if design.W.shape[0] != 0:
        raise UsageError(f"design {design.name} ({design.law}/{design.variant}) has {design.W.shape[0]} network "
                         "weights; valid here: a model-based law (the adaptive certificate bounds the weights "
                         "analytically, sblf_tools.certify.adaptive)")
    if design.is_parametric:
        design = design.numeric()
    plant = design.plant
    n = design.n_axes
    lay = Layout(n)
    y = ca.SX.sym("y", lay.size)
    z1, z2, t, dc = y[lay.z1], y[lay.z2], y[lay.t], y[lay.d]
    M = plant.M_expr
    tau_applied = saturate(design.tau, design.tau_max)
    V = design.V2
    # the physical plant M(eta) v_dot = sat(tau) + d - n + d_c: dV/dv M^-1 = z2^T exactly (checked below), so
    # the derivative needs no M^-1 (the simulator's numeric inverse is rounded: z2^T M M_num^-1 != z2^T over Q)
    rhs = tau_applied - plant.forces() + dc
    Vdot_true = (ca.jacobian(V, design.t) + ca.jacobian(V, design.eta) @ plant.eta_dot() + ca.dot(design.z2, rhs))
    Vdot_struct = _structured_derivative(design, tau_applied, dc)
    q = ca.SX(0, 1) if box is None else box.symbols
    if box is not None:  # the perturbed plant (certify.plant_box): the same added term in both forms
        extra = mismatch_term(design, box, tau_applied + dc)
        Vdot_true, Vdot_struct = Vdot_true + extra, Vdot_struct + extra
    sym_all = ca.vertcat(design.t, design.eta, design.v, dc, q)
    x_all = ca.SX.sym("x", sym_all.shape[0])

    constants = design_constants([design])

    def exact_zero(expr):
        return certify_zero(ca.Function("cert_identity", [x_all], [ca.densify(ca.substitute(expr, sym_all, x_all))]),
                            constants=constants)

    gradient_v = exact_zero(ca.jacobian(V, design.v).T - M @ design.z2)
    identity = exact_zero(Vdot_true - Vdot_struct) if gradient_v.get("zero") is True else {"zero": None}
    if gradient_v.get("zero") is not True:
        raise UsageError(f"design {design.name}: dV2/dv = (M z2)^T is not certified exactly ({gradient_v.get('reason')}"
                         "); valid: V2 = V1 + 1/2 z2^T M z2 with a symmetric M (eq. (14))")
    Vdot = Vdot_struct if identity.get("zero") is True else Vdot_true
    eta_d = ca.substitute(design.reference.eta_d, design.reference.t, t)
    eta = eta_d + z1
    alpha1 = ca.substitute(design.alpha1, ca.vertcat(design.t, design.eta), ca.vertcat(t, eta))
    v = alpha1 + z2

    old, new = [design.t, design.eta, design.v], [t, eta, v]
    for s in (plant.t, design.reference.t):
        if not any(ca.is_equal(s, o) for o in old):
            old.append(s)
            new.append(t)

    def in_y(expr):
        return ca.substitute(expr, ca.vertcat(*old), ca.vertcat(*new))

    V_y, Vdot_y, tau_y = in_y(V), in_y(Vdot), in_y(design.tau)
    for what, e in (("V", V_y), ("dV/dt", Vdot_y), ("tau", tau_y)):
        free = [s.name() for s in ca.symvar(e) if not ca.depends_on(ca.vertcat(y, q), s)]
        if free:
            raise UsageError(f"the certificate's {what} depends on {', '.join(free)} besides the state and t; "
                             "valid: a numeric design (no runtime parameters)")
    nominal_Vdot = Vdot_y if box is None else ca.substitute(Vdot_y, q, ca.DM([box.nominal[c] for c in box.names]))
    fns = dict(
        layout=lay,
        identity=identity,
        in_y=in_y,
        V=ca.Function("cert_V", [y], [ca.densify(V_y)], {"cse": True}),
        V_grad=with_gradient("cert_V_grad", y, V_y),
        Vdot=ca.Function("cert_Vdot", [y], [ca.densify(nominal_Vdot)], {"cse": True}),
        Vdot_grad=with_gradient("cert_Vdot_grad", y, nominal_Vdot),
        tau=ca.Function("cert_tau", [y], [ca.densify(tau_y)], {"cse": True}),
        tau_grad=with_gradient("cert_tau_grad", y, tau_y),
        eta=ca.Function("cert_eta", [y], [ca.densify(eta)], {"cse": True}),
        eta_grad=with_gradient("cert_eta_grad", y, eta),
        eta_d=ca.Function("cert_eta_d", [t], [eta_d]),
        alpha1=ca.Function("cert_alpha1", [y], [alpha1], {"cse": True}),
    )
    if t_range is None:
        return CertificateFunctions(**fns)

    def in_time(why: str) -> ShellProblem:
        if box is not None:
            return _in_time_with_box(design, lay, t_range, box, fns, in_y(Vdot), y, why, identity)
        return ShellProblem(n=n, names=tuple(lay.names(design.axis_names)),
                            extra=((lay.t, "t", float(t_range[0]), float(t_range[1])),),
                            V=fns["V"], V_grad=fns["V_grad"], Vdot=fns["Vdot"], Vdot_grad=fns["Vdot_grad"],
                            form=why, identity=identity)


    if design.law_kind == FROZEN:  # the signal form is the model-based law's: f_model would need eta_d_ddot too
        return CertificateFunctions(**fns, shell=in_time("time coordinate: an adaptive law frozen at W*"))
    return CertificateFunctions(**fns, shell=shell_problem(design, t_range, Vdot_true, dc, in_time, box))


def _in_time_with_box(design: Design, lay: Layout, t_range, box: PlantBox, fns: dict, Vdot_y: ca.SX, y: ca.SX,
                      why: str, identity: dict) -> ShellProblem:
    """The time-coordinate shell problem with the boxed plant coefficients as coordinates after t:
    y_q = [z1; z2; t; q; d_c]."""
    n = lay.n
    yq = ca.SX.sym("yq", lay.size + box.size)
    t_at = lay.t
    old = ca.vertcat(y, box.symbols)
    new = ca.vertcat(yq[: t_at + 1], yq[t_at + 1 + box.size:], yq[t_at + 1: t_at + 1 + box.size])
    Vq = ca.substitute(fns["V"](y), old, new)
    Vdq = ca.substitute(Vdot_y, old, new)
    names = list(lay.names(design.axis_names))
    names = names[: t_at + 1] + [f"plant.{c}" for c in box.names] + names[t_at + 1:]
    extra = ((t_at, "t", float(t_range[0]), float(t_range[1])),) + tuple(
        (t_at + 1 + k, f"plant.{c}", float(box.lo[k]), float(box.hi[k])) for k, c in enumerate(box.names))
    return ShellProblem(n=n, names=tuple(names), extra=extra,
                        V=ca.Function("cert_box_V", [yq], [ca.densify(Vq)], {"cse": True}),
                        V_grad=with_gradient("cert_box_V_grad", yq, Vq),
                        Vdot=ca.Function("cert_box_Vdot", [yq], [ca.densify(Vdq)], {"cse": True}),
                        Vdot_grad=with_gradient("cert_box_Vdot_grad", yq, Vdq),
                        form=why, identity=identity)
