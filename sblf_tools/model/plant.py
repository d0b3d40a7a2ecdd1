"""A fully actuated Euler-Lagrange plant: eta_dot = J(eta) v, M(eta) v_dot + n(eta, v) = tau + d(eta, v, t).

The vessel of eq. (1) is one instance (J the rotation, n = C(v) v + D(v) v + g(eta), M constant); a rigid
manipulator is another (J = I, n = C(q, q_dot) q_dot + g(q) + friction, M(q)). Every controller expression
of :mod:`~sblf_tools.design.derive` is built from this interface only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from ..util.errors import DeclarationError
from ..util.validation import check_spd, foreign_symbols, show

__all__ = ["Plant", "DeclarationError", "as_sx_matrix", "check_plant"]

# cond(M) = lambda_max / lambda_min above which M is refused. Vessels span cond(M) ~ 10 (Cybership II,
# 12.4) to ~1e4 (full-scale ships in SI units, Iz / m ~ (L/4)^2); v_dot = M^-1 (...) in double precision
# carries a relative error up to cond(M) * eps, i.e. 2e-6 at 1e10: beyond it the accelerations keep fewer
# than 6 correct digits and M is numerically singular for this package's purposes (fixed-step simulation,
# verification tolerances of 1e-12 relative on the paper's vessel).
M_COND_LIMIT = 1e10


def check_mass_matrix(M, name: str = "M") -> np.ndarray:
    """The constant inertia matrix M of eq. (1): finite, 3x3, symmetric, positive definite, cond <= M_COND_LIMIT."""
    return check_spd(M, name, "M", cond_limit=M_COND_LIMIT)



def as_sx_matrix(value, field_name: str, shape: tuple[int, int]) -> ca.SX:
    """``value`` (SX, DM, number or nested list) as an SX of ``shape``; a scalar fills a 1x1 or n x n diagonal."""
    try:
        expr = ca.SX(value) if not isinstance(value, (list, tuple)) else ca.SX(ca.DM(np.asarray(value, float)))
    except Exception:  # noqa: BLE001 - a list of SX entries
        try:
            expr = ca.SX(ca.vertcat(*[ca.horzcat(*row) if isinstance(row, (list, tuple)) else row for row in value]))
        except Exception as exc:  # noqa: BLE001
            raise DeclarationError(f"{field_name} = {show(value)} is not a CasADi expression ({exc})") from None
    if expr.shape == (1, 1) and shape[0] == shape[1] and shape != (1, 1):
        expr = expr * ca.SX.eye(shape[0])
    if expr.shape != shape:
        raise DeclarationError(f"{field_name} has shape {expr.shape[0]}x{expr.shape[1]}; valid: "
                               f"{shape[0]}x{shape[1]}")
    return expr


@dataclass(frozen=True)
class Plant:
    """Symbolic plant in the symbols ``eta`` (n x 1), ``v`` (n x 1), ``t``.

    ``M`` is an n x n SX (constant or a function of eta), ``n_forces`` the n x 1 n(eta, v), ``d`` the
    n x 1 disturbance (known to the model-based law). ``J_inv`` is J(eta)^-1 as the design writes it (e.g.
    J^T for a rotation); None: ``ca.inv(J)`` (``ca.solve`` where J is not constant).
    """

    name: str
    eta: ca.SX
    v: ca.SX
    t: ca.SX
    J: ca.SX
    M_expr: ca.SX
    n_forces: ca.SX
    d: ca.SX
    J_inv: ca.SX
    axis_names: tuple[str, ...]
    info: dict = field(default_factory=dict)
    # Rebuilds n(eta, v) on every forces() call instead of sharing ``n_forces``: the paper's vessel always did,
    # so its laws' generated code stays instruction for instruction what it was (tests/test_paper_declaration.py;
    # sharing would save 15 of the 313 instructions of the model-based loop and change the optimizer's traces).
    forces_builder: Callable[[], ca.SX] | None = field(default=None, compare=False, repr=False)
    # How messages and the standalone simulator name things (None: from axis_names): the axes in stop messages
    # ("x (north)"), the 2n entries of eta and v in messages, and the eta, v column names of sblf_sim's CSV.
    axis_labels: tuple[str, ...] | None = None
    state_labels: tuple[str, ...] | None = None
    column_names: tuple[str, ...] | None = None

    def labels(self) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
        """(axis labels, state labels of eta and v, CSV column names of eta and v), defaults filled in."""
        names = tuple(self.axis_names)
        columns = self.column_names or tuple(f"eta_{a}" for a in names) + tuple(f"v_{a}" for a in names)
        return self.axis_labels or names, self.state_labels or columns, columns

    @property
    def n_axes(self) -> int:
        return int(self.eta.shape[0])

    @property
    def M_is_constant(self) -> bool:
        return not ca.depends_on(self.M_expr, self.eta)

    @property
    def M(self):
        """The inertia matrix: numbers (np.ndarray) when constant, else the SX M(eta)."""
        if self.M_is_constant:
            return np.asarray(ca.evalf(self.M_expr), dtype=float)
        return self.M_expr

    @property
    def M_inv(self) -> np.ndarray:
        return np.linalg.inv(self.M)

    def forces(self) -> ca.SX:
        """n(eta, v) - d(eta, v, t): what tau must supply at v_dot = 0."""
        n_forces = self.forces_builder() if self.forces_builder is not None else self.n_forces
        return n_forces - self.d

    def v_dot(self, tau: ca.SX) -> ca.SX:
        """M(eta)^-1 (tau + d - n): the numbers of M^-1 when M is constant; otherwise the inverse by minors (rational
        operations only, so that the exact identity test applies) up to n = 4, a symbolic solve beyond."""
        if self.M_is_constant:
            return ca.DM(np.linalg.inv(self.M)) @ (tau - self.forces())
        if self.n_axes <= 4:
            return ca.inv_minor(self.M_expr) @ (tau - self.forces())
        return ca.solve(self.M_expr, tau - self.forces())

    def eta_dot(self) -> ca.SX:
        return self.J @ self.v

    def M_dot(self) -> ca.SX:
        """dM/dt along eta_dot = J v (AD), zero for constant M."""
        n = self.n_axes
        if self.M_is_constant:
            return ca.SX.zeros(n, n)
        flat = ca.reshape(self.M_expr, n * n, 1)
        return ca.reshape(ca.jacobian(flat, self.eta) @ self.eta_dot(), n, n)


# Sample points of the checks: the plant at rest, then uniform boxes of these half-widths (seeded, reproducible).
_CHECK_SCALES = (0.3, 1.0, 3.0, 3.0, 3.0)


def check_plant(plant: Plant, where: str = "plant") -> Plant:
    """Shapes, free symbols, and M(eta) symmetric positive definite (cond <= M_COND_LIMIT) and J(eta)
    invertible at sample points: each refusal one line naming the field."""
    n = plant.n_axes
    allowed = {"J": [plant.eta], "J_inv": [plant.eta], "M": [plant.eta], "n": [plant.eta, plant.v],
               "d": [plant.eta, plant.v, plant.t]}
    exprs = {"J": plant.J, "J_inv": plant.J_inv, "M": plant.M_expr, "n": plant.n_forces, "d": plant.d}
    for key, expr in exprs.items():
        free = foreign_symbols(expr, allowed[key])
        if free:
            names = {"J": "eta", "J_inv": "eta", "M": "eta", "n": "eta, v", "d": "eta, v, t"}[key]
            raise DeclarationError(f"{where}.{key} depends on {', '.join(free)}; valid: an expression of the "
                                   f"plant's {names} only")
    fn = ca.Function("plant_check", [plant.eta, plant.v, plant.t], [plant.M_expr, plant.J, plant.J_inv,
                                                                    plant.n_forces, plant.d])
    rng = np.random.default_rng(0)
    points = [np.zeros(2 * n + 1)] + [rng.uniform(-s, s, 2 * n + 1) for s in _CHECK_SCALES]
    for pt in points:
        eta, v, t = pt[:n], pt[n:2 * n], pt[2 * n]
        M, J, J_inv, nf, d = (np.asarray(x, dtype=float) for x in fn(eta, v, t))
        at = f"at eta = {show(eta)}, v = {show(v)}, t = {t:.3g}"
        for key, value in (("M", M), ("J", J), ("J_inv", J_inv), ("n", nf), ("d", d)):
            if not np.all(np.isfinite(value)):
                raise DeclarationError(f"{where}.{key} is not finite {at}; valid: finite everywhere")
        if np.max(np.abs(M - M.T)) > 1e-12 * max(1.0, np.max(np.abs(M))):
            raise DeclarationError(f"{where}.M is not symmetric {at}: M = {show(M)}; valid: M(eta) = M(eta)^T")
        eig = np.linalg.eigvalsh(M)
        if eig[0] <= 0.0:
            raise DeclarationError(f"{where}.M is not positive definite {at}: eigenvalues {show(eig)}; valid: "
                                   f"M(eta) symmetric positive definite")
        if eig[-1] / eig[0] > M_COND_LIMIT:
            raise DeclarationError(f"{where}.M is ill-conditioned {at}: cond = {eig[-1] / eig[0]:.3g}; valid: "
                                   f"cond(M) <= {M_COND_LIMIT:g}")
        if np.max(np.abs(J_inv @ J - np.eye(n))) > 1e-9:
            raise DeclarationError(f"{where}.J_inv is not the inverse of J {at}: |J_inv J - I| = "
                                   f"{np.max(np.abs(J_inv @ J - np.eye(n))):.3g}; valid: J_inv(eta) J(eta) = I")
    return plant
