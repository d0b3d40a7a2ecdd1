"""Barrier Lyapunov functions: SBLF eqs. (2), (8)-(9), ABLF eq. (3), and the quadratic counterpart.

All written with log1p so that they stay accurate near z = 0 (where log(Nb^2/(Nb^2 - z^2)) would
cancel catastrophically) and return +inf/NaN only at and beyond the barrier.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..util.errors import UsageError
from ..util.validation import check_bound, check_int, show

__all__ = ["sblf_scalar", "ablf_scalar", "sblf_v1", "quadratic_v1", "barrier_gap", "barrier_terms", "BARRIERS",
           "BARRIER_ALIASES"]


def sblf_scalar(x, Nb):
    """eq. (2): log(Nb^2 / (Nb^2 - x^2)) = -log1p(-(x/Nb)^2), defined for |x| < Nb."""
    check_bound(Nb, "Nb", x)
    return -ca.log1p(-(x / Nb) ** 2)


def ablf_scalar(x, Na, Nb, p: int = 1):
    """eq. (3): q(x)/(2p) log(Nb^2/(Nb^2-x^2)) + (1-q(x))/(2p) log(Na^2/(Na^2-x^2)), q = [x > 0].

    Note eq. (3) prints exponent 2 where Tee, Ge, Tay (2009) use 2p; we follow the printed 2.
    Both branches are evaluated (CasADi if_else), so outside (-Na, Nb) the result is NaN.
    """
    check_bound(Na, "Na", x)
    check_bound(Nb, "Nb", x)
    check_int(p, "p", 1)
    q = x > 0
    return ca.if_else(q, sblf_scalar(x, Nb) / (2 * p), sblf_scalar(x, Na) / (2 * p))


def sblf_v1(z1, Nb):
    """eq. (8): V1 = sum_i 1/2 log(Nb_i^2 / (Nb_i^2 - z1_i^2)) (identical to eq. (9))."""
    check_bound(Nb, "Nb", z1)
    return 0.5 * ca.sum1(sblf_scalar(z1, Nb))


def barrier_gap(z1, Nb):
    """Nb_i^2 - z1_i^2: the per-axis denominators of eqs. (10)-(20) (dV1/dz1_i = z1_i / gap_i).

    Written (Nb - z1)(Nb + z1): next to the barrier Nb - z1 is exact in double precision (Sterbenz), so the
    gap keeps full relative accuracy, where Nb^2 - z1^2 would cancel to an absolute error of one ulp of Nb^2;
    and it has no folded constant Nb^2 (a rounded double whose zero sits ~1e-17 away from V1's barrier).
    """
    check_bound(Nb, "Nb", z1)
    return (Nb - z1) * (Nb + z1)


def quadratic_v1(z1):
    """V1 = 1/2 z1^T z1, the Lyapunov function of the design "without constraints" (Figs. 6-9)."""
    if not isinstance(z1, (ca.SX, ca.MX, ca.DM)) or z1.shape[1] != 1:
        raise UsageError(f"z1 = {show(z1)} is not valid; valid: a CasADi column vector (SX, MX or DM, n x 1)")
    return 0.5 * ca.dot(z1, z1)


# Barrier kinds of a declared design. Each gives, per axis, V_i(z1_i, t), the factor Lambda_i with
# dV_i/dz1_i = z1_i / Lambda_i, and psi_i with dV_i/dt|_z = (z1_i / Lambda_i) psi_i, so that
# V1_dot = sum_i z1_i / Lambda_i (z1_dot_i + psi_i) (the per-axis form of eq. (10)).
BARRIERS = ("log", "tan", "quadratic")
BARRIER_ALIASES = {"sblf": "log", "ablf": "log", "tv-log": "log", "log": "log", "tan": "tan", "quadratic": "quadratic"}


def barrier_terms(kind: str, z1, constraint, t):
    """(V1, Lambda, psi) of barrier ``kind`` under ``constraint`` (constraint.Constraint).

    "log": eq. (8) for a constant symmetric constraint (Lambda = Nb_i^2 - z1_i^2), the switching ABLF of eq. (3)
    (p = 1) for an asymmetric one, and with k(t) the time-varying log-type BLF (Tee, Ge, Tay 2011), whose
    dV/dt|_z gives psi_i = -z1_i k_dot_i / k_i. "tan": V_i = k_i^2/pi tan(pi z1_i^2 / (2 k_i^2)),
    Lambda_i = cos^2(pi z1_i^2 / (2 k_i^2)) (constant bounds). "quadratic": V1 = 1/2 z1^T z1, Lambda = None
    (no constraint enforced). psi is None for constant bounds.
    """
    if kind == "quadratic":
        return quadratic_v1(z1), None, None
    if constraint.kind == "symmetric" and kind == "log":
        Nb = constraint.k_upper
        return sblf_v1(z1, Nb), barrier_gap(z1, Nb), None
    k = constraint.active_bound(z1)
    varying = constraint.is_time_varying(t)
    if kind == "log":
        V1 = 0.5 * ca.sum1(-ca.log1p(-(z1 / k) ** 2))
        lam = (k - z1) * (k + z1)
        psi = -z1 * ca.jacobian(k, t) / k if varying else None
        return V1, lam, psi
    if kind == "tan":
        if varying:
            raise UsageError("barrier = 'tan' with time-varying bounds is not supported; valid: 'log' for "
                             "time-varying bounds, 'tan' for constant ones")
        theta = np.pi * z1**2 / (2 * k**2)
        V1 = ca.sum1(k**2 / np.pi * ca.tan(theta))
        return V1, ca.cos(theta) ** 2, None
    raise UsageError(f"barrier = {show(kind)} is not valid; valid: {', '.join(BARRIER_ALIASES)}")  # pragma: no cover
