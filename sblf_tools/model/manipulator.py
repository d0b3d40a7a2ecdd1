"""Rigid 2-link planar revolute manipulator in a vertical plane: M(q) qdd + C(q, qd) qd + g(q) + f(qd) = tau.

Model and parameters: the CICESE 2-DOF direct-drive prototype arm of R. Kelly, V. Santibanez,
A. Loria, *Control of Robot Manipulators in Joint Space*, Springer 2005 (Ch. 5; the parameter tables
are Tables 5.1 and 5.2 by our brief, table numbers not checked against the book).

Convention (Kelly et al.'s): q1 is the angle of link 1 from the downward vertical, q2 the angle of
link 2 relative to link 1, both positive counter-clockwise; the centre of mass of link 1 is at
(lc1 sin q1, -lc1 cos q1), that of link 2 at (l1 sin q1 + lc2 sin(q1+q2), -l1 cos q1 - lc2 cos(q1+q2)),
so q = 0 hangs straight down and g(q) = [(m1 lc1 + m2 l1) g sin q1 + m2 lc2 g sin(q1+q2); m2 lc2 g sin(q1+q2)].

Provenance of the numbers: the book itself was not available here. Every value of ``KELLY_2005``
(m1, m2, l1, l2, lc1, lc2, I1, I2, g, fv1, fv2, fc1, fc2) was confirmed only second-hand, as the same
numbers in several independent public code files that model this arm (found with a code search
over public repositories): a 2-DOF case study of Cruz-Ancona, Estrada, Fridman, IEEE TAC 67(8)
2022 (m, l, lc, I), a MATLAB model citing doi:10.1109/AFRCON.2013.6757809 (m, l, lc, fv, fc; it
uses I = m l^2/12 instead of 1.266/0.093), and course projects giving the full set (one also lists
static friction fe1 = 8.8, fe2 = 1.87 N m, not modelled here) with Kelly's sin-gravity convention.
None of these is the book: check the values against the book before relying on them.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from ..util.errors import UsageError
from ..util.validation import show

__all__ = [
    "TwoLinkParameters",
    "KELLY_2005",
    "TwoLinkTerms",
    "inertia_matrix",
    "coriolis_matrix",
    "gravity_vector",
    "friction_torque",
    "two_link_terms",
]


@dataclass(frozen=True)
class TwoLinkParameters:
    """Inertial, geometric and friction parameters; defaults are the Kelly et al. 2005 prototype arm.

    Coulomb friction is smoothed to fc tanh(qd / coulomb_eps), because the backstepping derivation
    differentiates f(qd); Kelly et al. model fc sign(qd). coulomb_eps is our choice, not theirs:
    at 0.01 rad/s the slope at qd = 0 is fc1 / eps = 717 N m s/rad (~300 x fv1), a stiff term; set
    fc1 = fc2 = 0 with dataclasses.replace for a viscous-only model.
    """

    m1: float = 23.902  # kg, mass of link 1 (Kelly et al. 2005; confirmed second-hand, see module doc)
    m2: float = 3.880  # kg, mass of link 2 (idem)
    l1: float = 0.45  # m, length of link 1 (idem)
    l2: float = 0.45  # m, length of link 2 (idem); enters only the tip position, not M, C, g
    lc1: float = 0.091  # m, joint 1 to centre of mass of link 1 (idem)
    lc2: float = 0.048  # m, joint 2 to centre of mass of link 2 (idem)
    I1: float = 1.266  # kg m^2, inertia of link 1 about its centre of mass (idem)
    I2: float = 0.093  # kg m^2, inertia of link 2 about its centre of mass (idem)
    g: float = 9.81  # m/s^2 (idem)
    fv1: float = 2.288  # N m s/rad, viscous friction, joint 1 (idem)
    fv2: float = 0.175  # N m s/rad, viscous friction, joint 2 (idem)
    fc1: float = 7.17  # N m, Coulomb friction, joint 1 (idem)
    fc2: float = 1.734  # N m, Coulomb friction, joint 2 (idem)
    coulomb_eps: float = 0.01  # rad/s, width of the tanh smoothing (our choice, not from the source)


KELLY_2005 = TwoLinkParameters()


@dataclass(frozen=True)
class TwoLinkTerms:
    """The terms of M(q) qdd + C(q, qd) qd + g(q) + f(qd) = tau as SX in the caller's q, qd."""

    q: ca.SX  # 2x1 [q1, q2], rad
    qd: ca.SX  # 2x1 joint velocities, rad/s
    M: ca.SX  # 2x2 inertia matrix, kg m^2
    C: ca.SX  # 2x2 Coriolis/centripetal matrix (Christoffel symbols: Mdot - 2C skew), kg m^2/s
    g: ca.SX  # 2x1 gravity torques, N m
    friction: ca.SX  # 2x1 viscous + smoothed Coulomb friction torques, N m
    n: ca.SX  # 2x1 C qd + g + friction, N m: what tau must supply at qdd = 0


def _check(q, qd, params) -> None:
    for name, x in (("q", q), ("qd", qd)):
        if not isinstance(x, ca.SX) or x.shape != (2, 1):
            raise UsageError(f"{name} = {show(x)} is not valid; valid: a CasADi SX of shape (2, 1), e.g. "
                             f"ca.SX.sym('{name}', 2)")
    if not isinstance(params, TwoLinkParameters):
        raise UsageError(f"params = {show(params)} is not valid; valid: a TwoLinkParameters (e.g. KELLY_2005)")


def inertia_matrix(q: ca.SX, p: TwoLinkParameters) -> ca.SX:
    """M(q), symmetric positive definite; depends on q2 only."""
    c2 = ca.cos(q[1])
    m11 = p.m1 * p.lc1**2 + p.m2 * (p.l1**2 + p.lc2**2 + 2 * p.l1 * p.lc2 * c2) + p.I1 + p.I2
    m12 = p.m2 * (p.lc2**2 + p.l1 * p.lc2 * c2) + p.I2
    m22 = p.m2 * p.lc2**2 + p.I2
    return ca.vertcat(ca.horzcat(m11, m12), ca.horzcat(m12, m22))


def coriolis_matrix(q: ca.SX, qd: ca.SX, p: TwoLinkParameters) -> ca.SX:
    """C(q, qd) from the Christoffel symbols of M, so that qd^T (Mdot - 2C) qd = 0 and Mdot - 2C = -(.)^T."""
    h = p.m2 * p.l1 * p.lc2 * ca.sin(q[1])
    return ca.vertcat(ca.horzcat(-h * qd[1], -h * (qd[0] + qd[1])), ca.horzcat(h * qd[0], 0))


def gravity_vector(q: ca.SX, p: TwoLinkParameters) -> ca.SX:
    """g(q) = dU/dq with U the potential energy, q1 from the downward vertical."""
    s1, s12 = ca.sin(q[0]), ca.sin(q[0] + q[1])
    return ca.vertcat((p.m1 * p.lc1 + p.m2 * p.l1) * p.g * s1 + p.m2 * p.lc2 * p.g * s12, p.m2 * p.lc2 * p.g * s12)


def friction_torque(qd: ca.SX, p: TwoLinkParameters) -> ca.SX:
    """fv qd + fc tanh(qd / coulomb_eps) per joint; qd^T f(qd) >= 0 (dissipative)."""
    fv, fc = ca.vertcat(p.fv1, p.fv2), ca.vertcat(p.fc1, p.fc2)
    return fv * qd + fc * ca.tanh(qd / p.coulomb_eps)


def two_link_terms(q: ca.SX, qd: ca.SX, params: TwoLinkParameters = KELLY_2005) -> TwoLinkTerms:
    """M, C, g, friction and n = C qd + g + friction of the 2-link arm, as SX in ``q`` and ``qd``.

    ``q``, ``qd`` are 2x1 SX owned by the caller (symbols, or expressions such as q_d + z1).
    """
    _check(q, qd, params)
    M = inertia_matrix(q, params)
    C = coriolis_matrix(q, qd, params)
    g = gravity_vector(q, params)
    f = friction_torque(qd, params)
    return TwoLinkTerms(q=q, qd=qd, M=M, C=C, g=g, friction=f, n=C @ qd + g + f)
