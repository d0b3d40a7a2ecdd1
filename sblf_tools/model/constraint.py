"""Output constraints -k_lower_i(t) < z1_i < k_upper_i(t): constant symmetric (the paper's |z1_i| < Nb1_i,
eq. (8)), constant asymmetric (k_a, k_b of the ABLF, eq. (3)), or time-varying (derivatives by AD in t)."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..util.errors import DeclarationError
from ..util.validation import foreign_symbols, show

__all__ = ["Constraint", "KINDS", "symmetric", "asymmetric", "time_varying"]

KINDS = ("symmetric", "asymmetric", "time-varying")


@dataclass(frozen=True)
class Constraint:
    """``kind`` (KINDS); ``k_lower``, ``k_upper``: n x 1 positive bounds, numbers or SX expressions of ``t``
    (time-varying) or of the runtime parameters (a parametric design). For "symmetric" both are the same Nb."""

    kind: str
    k_lower: object
    k_upper: object

    def bounds(self, t: ca.SX) -> tuple[ca.SX, ca.SX]:
        return ca.SX(self.k_lower), ca.SX(self.k_upper)

    def ratio(self, z1: ca.SX) -> ca.SX:
        """The monitors' per-axis ratio: |z1_i| / Nb_i (symmetric), z1_i / k_upper_i or -z1_i / k_lower_i."""
        if self.kind == "symmetric":
            return ca.fabs(z1) / self.k_upper
        lo, up = ca.SX(self.k_lower), ca.SX(self.k_upper)
        return ca.vertcat(*[ca.if_else(z1[i] >= 0, z1[i] / up[i], -z1[i] / lo[i]) for i in range(z1.shape[0])])

    def active_bound(self, z1: ca.SX) -> ca.SX:
        """k_upper_i where z1_i > 0, k_lower_i otherwise: the bound the switching barrier of eq. (3) uses."""
        if self.kind == "symmetric":
            return ca.SX(self.k_upper)
        lo, up = ca.SX(self.k_lower), ca.SX(self.k_upper)
        return ca.vertcat(*[ca.if_else(z1[i] > 0, up[i], lo[i]) for i in range(z1.shape[0])])

    def is_time_varying(self, t: ca.SX) -> bool:
        return self.kind == "time-varying" and bool(
            ca.depends_on(ca.vertcat(ca.SX(self.k_lower), ca.SX(self.k_upper)), t))


def _bound(value, name: str, n: int | None, t: ca.SX | None):
    if isinstance(value, (ca.SX, ca.MX)):
        expr = ca.SX(value)
        if expr.shape[1] != 1:
            raise DeclarationError(f"constraint.{name} has shape {expr.shape[0]}x{expr.shape[1]}; valid: n x 1")
        free = foreign_symbols(expr, [t] if t is not None else [])
        if free:
            raise DeclarationError(f"constraint.{name} depends on {', '.join(free)}; valid: numbers or an "
                                   f"expression of the reference's time t only")
        return expr
    arr = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
    if arr.size == 0 or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise DeclarationError(f"constraint.{name} = {show(value)} is not valid; valid: finite numbers > 0")
    return arr


def symmetric(Nb) -> Constraint:
    """|z1_i| < Nb_i (eq. (8): Nb1 = Nc1 - A0 under Assumption 2)."""
    Nb = _bound(Nb, "Nb", None, None)
    return Constraint("symmetric", Nb, Nb)


def asymmetric(k_a, k_b) -> Constraint:
    """-k_a_i < z1_i < k_b_i (eq. (3))."""
    ka, kb = _bound(k_a, "k_a", None, None), _bound(k_b, "k_b", None, None)
    if ka.shape != kb.shape:
        raise DeclarationError(f"constraint.k_a has {ka.size} entries and constraint.k_b {kb.size}; valid: one per axis")
    return Constraint("asymmetric", ka, kb)


def time_varying(t: ca.SX, k_b, k_a=None) -> Constraint:
    """-k_a_i(t) < z1_i < k_b_i(t) (k_a = k_b when omitted); k_a, k_b expressions of ``t`` or numbers."""
    kb = _bound(k_b, "k_b", None, t)
    ka = kb if k_a is None else _bound(k_a, "k_a", None, t)
    return Constraint("time-varying", ca.SX(ka), ca.SX(kb))
