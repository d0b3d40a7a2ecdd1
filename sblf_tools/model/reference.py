"""Desired trajectories eta_d(t) and their exact time derivatives (eq. (35), Assumption 2)."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..util.errors import UsageError
from ..util.validation import as_sx, check_expr, check_symbol, foreign_symbols, show

__all__ = ["Reference", "reference_from_expr", "paper_reference", "paper_reference_closed_form", "PAPER_AMPLITUDE"]

# max_t |eta_d,i(t)| of eq. (35), exactly (each component is a pure sinusoid): Assumption 2's A0 must be
# at least this for |z1| < Nb1 to imply |eta| < Nc1.
PAPER_AMPLITUDE = (0.5, 10.0, np.pi / 2)


@dataclass(frozen=True)
class Reference:
    """eta_d(t) with eta_d_dot and eta_d_ddot obtained by CasADi AD in ``t`` (exact)."""

    name: str
    t: ca.SX
    eta_d: ca.SX
    eta_d_dot: ca.SX
    eta_d_ddot: ca.SX

    def function(self) -> ca.Function:
        return ca.Function(
            "sblf_reference", [self.t], [self.eta_d, self.eta_d_dot, self.eta_d_ddot],
            ["t"], ["eta_d", "eta_d_dot", "eta_d_ddot"],
        )


def reference_from_expr(t: ca.SX, eta_d: ca.SX, name: str = "custom") -> Reference:
    """Any reference given as a CasADi SX expression of the scalar symbol ``t`` (3x1).

    Raises UsageError for a ``t`` that is not a scalar SX symbol, an ``eta_d`` that is not 3x1 or depends on
    other symbols. Finiteness at t = 0 and the barrier at t = 0 are checked by ``build_design``.
    """
    check_symbol(t, "t", 1)
    if not isinstance(name, str) or not name:
        raise UsageError(f"name = {show(name)} is not valid; valid: a non-empty string")
    eta_d = as_sx(eta_d, "eta_d", "a 3x1 CasADi SX expression of t")
    if eta_d.shape != (3, 1):
        raise UsageError(f"eta_d has shape {eta_d.shape[0]}x{eta_d.shape[1]}; valid: a 3x1 expression of t")
    free = foreign_symbols(eta_d, [t])
    if free:
        raise UsageError(f"eta_d depends on symbols other than t, free symbols: {', '.join(free)}; valid: a 3x1 "
                         f"expression of t only (a symbol named t created elsewhere is a different symbol)")
    eta_d_dot = ca.jacobian(eta_d, t)
    eta_d_ddot = ca.jacobian(eta_d_dot, t)
    return Reference(name, t, eta_d, eta_d_dot, eta_d_ddot)


def paper_reference(t: ca.SX) -> Reference:
    """eq. (35): eta_xd = 0.5 sin 0.5t, eta_yd = 10 cos 1.1t, eta_psid = (pi/2) sin t."""
    eta_d = ca.vertcat(0.5 * ca.sin(0.5 * t), 10.0 * ca.cos(1.1 * t), (np.pi / 2) * ca.sin(t))
    return reference_from_expr(t, eta_d, name="paper-eq35")


def paper_reference_closed_form(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hand-differentiated eq. (35), for testing the AD derivatives (arrays of shape (3, n))."""
    t = np.asarray(t, dtype=float)
    eta_d = np.array([0.5 * np.sin(0.5 * t), 10.0 * np.cos(1.1 * t), np.pi / 2 * np.sin(t)])
    eta_d_dot = np.array([0.25 * np.cos(0.5 * t), -11.0 * np.sin(1.1 * t), np.pi / 2 * np.cos(t)])
    eta_d_ddot = np.array([-0.125 * np.sin(0.5 * t), -12.1 * np.cos(1.1 * t), -np.pi / 2 * np.sin(t)])
    return eta_d, eta_d_dot, eta_d_ddot


def check_reference(reference, name: str = "reference"):
    """A :class:`~sblf_tools.model.reference.Reference` of its scalar symbol t only (3x1 eta_d and derivatives)."""
    if not isinstance(reference, Reference):
        raise UsageError(f"{name} = {show(reference)} ({type(reference).__name__}) is not a Reference; valid: None "
                         f"(eq. (35)) or a sblf_tools.model.reference.Reference from reference_from_expr(t, eta_d)")
    t = check_symbol(reference.t, f"{name}.t", 1)
    for field in ("eta_d", "eta_d_dot", "eta_d_ddot"):
        check_expr(getattr(reference, field), f"{name}.{field}", (3, 1), (t,), f"{name}.t")
    return reference
