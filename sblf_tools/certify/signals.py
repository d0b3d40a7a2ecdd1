"""The shell problem in signal coordinates: dV/dt as a function of the errors and the reference's *values*.

In the time coordinate the derivative holds the reference twice, in dV1/dt and in alpha1 (eta_d_dot), and
J(psi) J(psi)^T in J alpha1: terms that cancel exactly but whose interval enclosures over a time box do not,
so the branch and bound would have to cut t into ~10^5 pieces. Here the design is derived once more from its
own declaration with a *symbolic* reference r0 = eta_d, r1 = eta_d_dot (``design.derive``), and the
certificate's coordinates are

    y = [z1 (n); z2 (n); the components of r0 and r1 the derivative depends on; d_c (n)],

each reference component boxed by its range over the certified times (interval enclosures over 4096 pieces
of the range). The mean-value form differentiates by AD, which gives d/dr1 of ``(a + r1) - r1`` as exactly 0.
Covering every value of the signals in their ranges (not only the combinations the reference takes) is a
superset: a proof here holds for every reference whose signals stay in the ranges.

The derivative used, dV/dt = dV1/deta (J v - r1) + z2^T (-K2 z2 - coupling + d_c), is the model-based law on the
plant it was built for; with r0, r1 replaced by eta_d(t), eta_d_dot(t) it must equal the derivative of V along
the closed loop as built, which :func:`verify.exact.certify_zero` decides exactly (folded constants read as the
values they were rounded from). When it does not, or the design saturates (sat(tau) - tau needs alpha1_dot,
which a symbolic reference cannot give), the time coordinate is used instead.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from ..design.derive import Design, derive
from ..model.reference import Reference
from ..verify.constants import design_constants
from ..verify.exact import certify_zero
from ..verify.tape import Tape, tape_of
from .intervals import evaluate
from .normal import NormalForm, normal_form
from .plant_box import mismatch_term

__all__ = ["ShellProblem", "shell_problem", "signal_ranges", "with_gradient"]

RANGE_PIECES = 4096


@dataclass(frozen=True)
class ShellProblem:
    """V and dV/dt of y; ``fixed_boxes``: the box of every coordinate that is not z1, z2 or d_c."""

    n: int
    names: tuple
    extra: tuple  # (index, name, lo, hi) of the signal (or t) coordinates
    V: ca.Function
    V_grad: ca.Function
    Vdot: ca.Function
    Vdot_grad: ca.Function
    form: str
    identity: dict = field(default_factory=dict)
    normal: NormalForm | None = None  # dV/dt in exact normal form, when it has one (certify.normal)

    @property
    def size(self) -> int:
        return len(self.names)

    @property
    def z1(self) -> slice:
        return slice(0, self.n)

    @property
    def z2(self) -> slice:
        return slice(self.n, 2 * self.n)

    @property
    def d(self) -> slice:
        return slice(self.size - self.n, self.size)

    @property
    def split(self) -> tuple:
        return tuple(range(self.size - self.n))

    @cached_property
    def tapes(self) -> dict:
        out = {k: tape_of(getattr(self, k)) for k in ("V", "V_grad", "Vdot", "Vdot_grad")}
        if self.normal is not None:
            out["Vdot"], out["Vdot_grad"] = self.normal.value, self.normal.grad
        return out

    def box(self, rho: np.ndarray, zeta: np.ndarray, d_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo = np.empty(self.size)
        hi = np.empty(self.size)
        lo[self.z1], hi[self.z1] = -rho, rho
        lo[self.z2], hi[self.z2] = -zeta, zeta
        for i, _, a, b in self.extra:
            lo[i], hi[i] = a, b
        lo[self.d], hi[self.d] = -d_max, d_max
        return lo, hi

    def record(self) -> dict:
        out = {"form": self.form, "coordinates": list(self.names),
               "signal_ranges": {name: [a, b] for _, name, a, b in self.extra},
               "identity_certificate": self.identity,
               "normal_form": None if self.normal is None else self.normal.text}
        return out


def with_gradient(name: str, y: ca.SX, expr: ca.SX) -> ca.Function:
    """[expr; d expr/dy] stacked, dense (the tapes index outputs by their non-zeros)."""
    jac = ca.jacobian(expr, y)
    return ca.Function(name, [y], [ca.densify(ca.vertcat(expr, ca.reshape(jac, -1, 1)))], {"cse": True})


def signal_ranges(reference: Reference, t_range) -> tuple[np.ndarray, ...]:
    """Enclosures of eta_d, eta_d_dot and eta_d_ddot over t in t_range: (lo0, hi0, lo1, hi1, lo2, hi2)."""
    f = ca.Function("cert_signals", [reference.t], [ca.densify(ca.vertcat(reference.eta_d, reference.eta_d_dot,
                                                                          reference.eta_d_ddot))])
    edges = np.linspace(t_range[0], t_range[1], RANGE_PIECES + 1)
    lo, hi = evaluate(tape_of(f), edges[None, :-1], edges[None, 1:])
    n = reference.eta_d.shape[0]
    lo, hi = lo.min(axis=1), hi.max(axis=1)
    return lo[:n], hi[:n], lo[n:2 * n], hi[n:2 * n], lo[2 * n:], hi[2 * n:]


def _coordinates(design: Design, z1, z2, used, dc, t_range, box=None):
    """y = [z1; z2; the signals used; the boxed plant coefficients; d_c], the names, and the signals' and
    coefficients' (index, name, lo, hi)."""
    n = design.n_axes
    ranges = signal_ranges(design.reference, t_range)
    bounds = {}
    for k, prefix in enumerate(("eta_d", "eta_d_dot", "eta_d_ddot")):
        bounds.update({f"{prefix}_{a}": (ranges[2 * k][i], ranges[2 * k + 1][i]) for i, a in enumerate(design.axis_names)})
    q = [] if box is None else [(f"plant.{c}", box.symbols[k], box.lo[k], box.hi[k]) for k, c in enumerate(box.names)]
    bounds.update({name: (lo, hi) for name, _, lo, hi in q})
    used = list(used) + [(name, sym) for name, sym, _, _ in q]
    y = ca.vertcat(z1, z2, *[s for _, s in used], dc)
    names = tuple([f"z1_{a}" for a in design.axis_names] + [f"z2_{a}" for a in design.axis_names]
                  + [name for name, _ in used] + [f"d_{a}" for a in design.axis_names])
    extra = tuple((2 * n + k, name, float(bounds[name][0]), float(bounds[name][1])) for k, (name, _) in enumerate(used))
    return y, names, extra


def _signals(design: Design, r0, r1, r2) -> list:
    axes = design.axis_names
    return ([(f"eta_d_{a}", r0[i]) for i, a in enumerate(axes)] + [(f"eta_d_dot_{a}", r1[i]) for i, a in enumerate(axes)]
            + [(f"eta_d_ddot_{a}", r2[i]) for i, a in enumerate(axes)])


def _signal_design(design: Design):
    decl = design.declaration
    n = design.n_axes
    r0, r1, r2 = ca.SX.sym("r0", n), ca.SX.sym("r1", n), ca.SX.sym("r2", n)
    ref = Reference(decl.reference.name + " (signals)", decl.reference.t, r0, r1, r2)
    sd = derive(dataclasses.replace(decl, reference=ref), parametric=False, law_name=design.law,
                variant=design.variant, interpretation=design.interpretation, layout=design.param_layout,
                p_value=design.p_value)
    return sd, r0, r1, r2


def shell_problem(design: Design, t_range, Vdot_true: ca.SX, dc: ca.SX, fallback, box=None) -> ShellProblem:
    """The signal-coordinate problem when its derivative is certified equal to ``Vdot_true`` (an expression of
    design.t, eta, v and ``dc``, and of the boxed plant coefficients ``box``, certify.plant_box), else
    ``fallback()`` (the time coordinate)."""
    if design.tau_max is not None or design.declaration is None:
        return fallback("time coordinate: " + ("the actuator limit's sat(tau) - tau needs alpha1_dot"
                                               if design.tau_max is not None else "no declaration to re-derive"))
    sd, r0, r1, r2 = _signal_design(design)
    n = design.n_axes
    plant = sd.plant
    coupling = sd.extras.get("coupling", ca.SX.zeros(n, 1))
    Vdot_s = (ca.jacobian(sd.V1, sd.eta) @ (plant.eta_dot() - r1)
              + ca.dot(sd.z2, -ca.DM(sd.K2) @ sd.z2 - coupling + dc))
    q, mismatch = ca.SX(0, 1), ca.SX(1, 1)
    z2_factor = ca.SX.sym("z2_factor", n)  # the box term's z2^T factor, kept a symbol: substituted by the coordinate
    if box is not None:  # the perturbed plant's added term: it holds tau, so alpha1_dot in signal coordinates
        # the signal design's alpha1_dot misses the reference's own motion (r0, r1 are symbols): the law (18) holds
        # M alpha1_dot linearly, so add M (d alpha1/d r0 r1 + d alpha1/d r1 r2); the exact test below checks it
        tau_s = sd.tau + sd.plant.M_expr @ (ca.jacobian(sd.alpha1, r0) @ r1 + ca.jacobian(sd.alpha1, r1) @ r2)
        mismatch = mismatch_term(sd, box, tau_s + dc, z2=z2_factor)
        q = box.symbols
    nominal_s = Vdot_s
    Vdot_s = Vdot_s + ca.substitute(mismatch, z2_factor, sd.z2)
    ref = design.reference
    back = ca.substitute(Vdot_s, ca.vertcat(r0, r1, r2), ca.vertcat(ref.eta_d, ref.eta_d_dot, ref.eta_d_ddot))
    sym_all = ca.vertcat(design.t, design.eta, design.v, dc, q)
    x_all = ca.SX.sym("x", sym_all.shape[0])
    identity = certify_zero(ca.Function("cert_signal_identity", [x_all],
                                        [ca.densify(ca.substitute(back - Vdot_true, sym_all, x_all))]),
                            constants=design_constants([design]))
    if identity.get("zero") is not True:
        return fallback("time coordinate: the signal form is not certified equal to dV/dt as built")
    z1, z2 = ca.SX.sym("z1", n), ca.SX.sym("z2", n)
    eta = r0 + z1
    alpha1 = ca.substitute(sd.alpha1, sd.eta, eta)
    v = alpha1 + z2
    V_y = ca.substitute(sd.V2, ca.vertcat(sd.eta, sd.v), ca.vertcat(eta, v))
    Vdot_y = ca.substitute(Vdot_s, ca.vertcat(sd.eta, sd.v), ca.vertcat(eta, v))
    used = [(name, s) for name, s in _signals(design, r0, r1, r2) if ca.depends_on(ca.vertcat(V_y, Vdot_y), s)]
    y, names, extra = _coordinates(design, z1, z2, used, dc, t_range, box)
    Vdot_fn = ca.Function("cert_shell_Vdot", [y], [ca.densify(Vdot_y)], {"cse": True})
    in_sd = ca.vertcat(sd.eta, sd.v)
    nominal_fn = ca.Function("cert_shell_Vdot_nominal", [y], [ca.densify(ca.substitute(nominal_s, in_sd, ca.vertcat(eta, v)))])
    # the z2^T factor is the coordinate z2 itself (substituted, sd.z2 = (alpha1 + z2) - alpha1 would not cancel
    # in interval arithmetic)
    mismatch_fn = ca.Function("cert_shell_box_term", [y], [ca.densify(ca.substitute(
        mismatch, ca.vertcat(in_sd, z2_factor), ca.vertcat(eta, v, z2)))])
    nf = normal_form(nominal_fn, list(names), design_constants([design]), extra=None if box is None else mismatch_fn)
    return ShellProblem(
        n=n, names=names, extra=extra,
        V=ca.Function("cert_shell_V", [y], [ca.densify(V_y)], {"cse": True}),
        V_grad=with_gradient("cert_shell_V_grad", y, V_y),
        Vdot=Vdot_fn,
        Vdot_grad=with_gradient("cert_shell_Vdot_grad", y, Vdot_y),
        form="signal coordinates (z1, z2, reference values, d_c)"
             + (", dV/dt in exact normal form" if nf is not None else ""),
        identity=identity, normal=nf,
    )
