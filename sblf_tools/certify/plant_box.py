"""Plant coefficients in boxes (``--param-box``): the certificate's derivative along a perturbed plant under the
nominal controller, as ``sblf montecarlo`` perturbs Cybership II.

The controller (alpha1, tau) and V = V2 (with the nominal M) stay the design's; the plant is eq. (1) with the
coefficients c_k in [c_k0 (1 - REL_k), c_k0 (1 + REL_k)] (``design.uncertain_loop``'s M_p, C_p, D_p). Along it

    dV/dt = dV/dt|_nominal + z2^T (M M_p^-1 (tau + d + d_c - C_p v - D_p v) - (tau + d + d_c - C v - D v)),

the added term being zero at the nominal coefficients. The boxed coefficients become coordinates of the shell
problem (split by the branch and bound like t), so a certificate holds for every plant in the box, constant in
time. M_p must be positive definite over the whole box (checked before any work).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..design.derive import Design
from ..design.uncertain_loop import N_Q, Q_SLICES, m_inverse_times, nominal_plant, plant_matrices
from ..model.uncertainty import PLANT_COEFFS
from ..util.errors import UsageError

__all__ = ["PlantBox", "plant_box", "mismatch_term"]


@dataclass(frozen=True)
class PlantBox:
    """The boxed coefficients: names, their symbols, lower and upper ends, the nominal values of all."""

    names: tuple
    symbols: ca.SX
    lo: np.ndarray
    hi: np.ndarray
    nominal: dict

    @property
    def size(self) -> int:
        return len(self.names)

    def q(self) -> ca.SX:
        """The uncertain loop's q with the boxed coefficients symbolic, the others nominal, no extra disturbance."""
        q = ca.SX.zeros(N_Q, 1)
        plant = Q_SLICES["plant"]
        for i, c in enumerate(PLANT_COEFFS):
            k = self.names.index(c) if c in self.names else None
            q[plant.start + i] = self.symbols[k] if k is not None else self.nominal[c]
        return q

    def nominal_q(self) -> ca.SX:
        """q with every coefficient nominal (no extra disturbance)."""
        q = ca.SX.zeros(N_Q, 1)
        plant = Q_SLICES["plant"]
        for i, c in enumerate(PLANT_COEFFS):
            q[plant.start + i] = self.nominal[c]
        return q

    def draw(self, rng: np.random.Generator, runs: int) -> np.ndarray:
        """(size, runs) coefficients: the box's corners first (up to half the runs), then uniform draws."""
        out = rng.uniform(self.lo[:, None], self.hi[:, None], size=(self.size, runs))
        corners = min(runs // 2, 2 ** self.size)
        for j in range(corners):
            bits = [(j >> k) & 1 for k in range(self.size)]
            out[:, j] = np.where(bits, self.hi, self.lo)
        return out

    def record(self) -> dict:
        return {c: {"nominal": self.nominal[c], "box": [float(a), float(b)]}
                for c, a, b in zip(self.names, self.lo, self.hi)}


def plant_box(design: Design, rel: dict) -> PlantBox | None:
    """The box of ``rel`` (coefficient -> REL, ``certify.sets.param_box``) on the design's plant, checked: a
    Cybership II plant, M_p positive definite for every coefficient in the box."""
    if not rel:
        return None
    if design.vessel is None or not getattr(design.vessel, "name", "").startswith("cybership2/"):
        name = getattr(design.vessel, "name", design.name)
        raise UsageError(f"--param-box perturbs the Cybership II plant (as sblf montecarlo); this design's plant is "
                         f"{name!r}; valid: the paper's design, or no --param-box")
    nominal = nominal_plant(design)
    names = tuple(c for c in PLANT_COEFFS if c in rel)
    ends = np.array([sorted((nominal[c] * (1 - rel[c]), nominal[c] * (1 + rel[c]))) for c in names], dtype=float)
    box = PlantBox(names=names, symbols=ca.SX.sym("q_plant", len(names)), lo=ends[:, 0], hi=ends[:, 1],
                   nominal=nominal)
    _check_positive_definite(box)
    return box


def _range(box: PlantBox, c: str) -> tuple[float, float]:
    if c in box.names:
        k = box.names.index(c)
        return float(box.lo[k]), float(box.hi[k])
    return box.nominal[c], box.nominal[c]


def _check_positive_definite(box: PlantBox) -> None:
    """M_p = [[m11, 0, 0], [0, m22, m23], [0, m23, m33]] is SPD iff m11 > 0, m22 > 0, m22 m33 > m23^2: checked at
    the box's worst ends (a sufficient condition over the whole box)."""
    m11, m22, m23, m33 = (_range(box, c) for c in ("m11", "m22", "m23", "m33"))
    det = m22[0] * m33[0] - max(m23[0] ** 2, m23[1] ** 2)
    if not (m11[0] > 0 and m22[0] > 0 and m33[0] > 0 and det > 0):
        raise UsageError(f"--param-box: M_p is not positive definite over the box (m11 >= {m11[0]:g}, m22 >= "
                         f"{m22[0]:g}, m33 >= {m33[0]:g}, m22 m33 - m23^2 >= {det:g}); valid: boxes with "
                         "m11, m22, m33 > 0 and m22 m33 > m23^2 everywhere (smaller REL)")


def mismatch_term(design: Design, box: PlantBox, force: ca.SX, z2: ca.SX | None = None) -> ca.SX:
    """z2^T (M v_dot_p - (force - n)) with force = the applied tau + d_c (module docstring), in t, eta, v, d_c and
    the box's symbols, written as z2^T ((M - M_p) M_p^-1 (force + d - n_p) - (n_p - n)): the large force enters
    only through M - M_p, which is exactly 0 unless M is boxed (interval arithmetic would not cancel
    M M_p^-1 force - force). ``z2``: the factor z2^T as given (default the design's v - alpha1)."""
    v, t = design.v, design.t
    M_p, C_p, D_p, d_p = plant_matrices(box.q(), v, t)
    # C and D are linear in the coefficients: n_p - n = C(c_p - c) v + D(c_p - c) v, built from the differences so
    # that the unboxed coefficients drop out exactly (computed apart, X|u| - X|u| would not cancel in intervals)
    _, C_delta, D_delta, _ = plant_matrices(box.q() - box.nominal_q(), v, t)
    M = ca.DM(np.asarray(design.plant.M, dtype=float))
    n_p = C_p @ v + D_p @ v - d_p
    return ca.dot(design.z2 if z2 is None else z2, (M - M_p) @ m_inverse_times(M_p, force + design.vessel.d - n_p)
                  - (C_delta @ v + D_delta @ v))
