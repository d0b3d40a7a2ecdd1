"""3-DOF surface vessel, eq. (1): eta_dot = J(eta) v, M v_dot + C(v) v + D(v) v + g(eta) = tau + d.

Cybership II (1:70 supply-vessel model, NTNU) from the hydrodynamic coefficients published in
R. Skjetne, T. I. Fossen, P. V. Kokotovic, "Adaptive maneuvering, with experiments, for a model
ship in a marine control laboratory", Automatica 41(2), 2005 (the paper's ref. [40]).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from ..util.errors import UsageError
from ..util.validation import as_sx, check_array, check_choice, check_expr, check_symbol, one_line, show
from .plant import Plant, check_mass_matrix

__all__ = [
    "CybershipCoefficients",
    "CYBERSHIP_II",
    "PARAMETER_SETS",
    "Vessel",
    "rotation",
    "cybership_mass_matrix",
    "build_cybership",
    "custom_vessel",
    "vessel_plant",
]

AXES = ("x", "y", "psi")  # the generalised coordinates eta = [x, y, psi] of eq. (1): their names everywhere
AXIS_LABELS = ("x (north)", "y (east)", "psi (heading)")  # in messages (earth-fixed frame, eq. (1))
STATE_LABELS = ("eta_x", "eta_y", "eta_psi", "v_u (surge)", "v_v (sway)", "v_r (yaw rate)")  # v: body-fixed u, v, r
COLUMN_NAMES = ("eta_x", "eta_y", "eta_psi", "v_u", "v_v", "v_r")  # sblf_sim's CSV


@dataclass(frozen=True)
class CybershipCoefficients:
    """Rigid-body and hydrodynamic coefficients (SNAME notation), Skjetne et al. 2005, Table/Sec. 5."""

    m: float = 23.8  # kg
    Iz: float = 1.76  # kg m^2
    xg: float = 0.046  # m
    X_udot: float = -2.0  # kg
    Y_vdot: float = -10.0  # kg
    Y_rdot: float = 0.0  # kg m
    N_vdot: float = 0.0  # kg m
    N_rdot: float = -1.0  # kg m^2
    Xu: float = -0.72253  # kg/s
    X_absu_u: float = -1.32742  # kg/m
    Xuuu: float = -5.86643  # kg s/m^2
    Yv: float = -0.88965  # kg/s
    Y_absv_v: float = -36.47287  # kg/m
    Y_absr_v: float = -0.805  # kg
    Yr: float = -7.250  # kg m/s
    Y_absv_r: float = -0.845  # kg
    Y_absr_r: float = -3.450  # kg m
    Nv: float = 0.03130  # kg m/s
    N_absv_v: float = 3.95645  # kg
    N_absr_v: float = 0.130  # kg m
    Nr: float = -1.900  # kg m^2/s
    N_absv_r: float = 0.080  # kg m
    N_absr_r: float = -0.750  # kg m^2


CYBERSHIP_II = CybershipCoefficients()


def cybership_mass_matrix(c: CybershipCoefficients = CYBERSHIP_II) -> np.ndarray:
    """M = M_RB + M_A (Skjetne et al. 2005): m11 = 25.8, m22 = 33.8, m23 = m32 = 1.0948, m33 = 2.76."""
    return np.array(
        [
            [c.m - c.X_udot, 0.0, 0.0],
            [0.0, c.m - c.Y_vdot, c.m * c.xg - c.Y_rdot],
            [0.0, c.m * c.xg - c.N_vdot, c.Iz - c.N_rdot],
        ]
    )


def _m_printed_1_0115() -> np.ndarray:
    # The inertia matrix printed in many Cybership II papers, e.g. Tee & Ge, IEEE TCST 14(4) 2006
    # (the paper's ref. [17]): m23 = m32 = 1.0115 instead of m*xg - Y_rdot = 1.0948.
    return np.array([[25.8, 0.0, 0.0], [0.0, 33.8, 1.0115], [0.0, 1.0115, 2.76]])


PARAMETER_SETS: dict[str, Callable[[], np.ndarray]] = {
    "skjetne2005": cybership_mass_matrix,
    "m23-1.0115": _m_printed_1_0115,
}


def rotation(psi: ca.SX) -> ca.SX:
    """J(eta) of eq. (1): rotation about the z axis by the heading psi."""
    c, s = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(
        ca.horzcat(c, -s, 0),
        ca.horzcat(s, c, 0),
        ca.horzcat(0, 0, 1),
    )


@dataclass(frozen=True)
class Vessel:
    """Symbolic vessel model: expressions in the symbols ``eta``, ``v``, ``t`` (all SX)."""

    name: str
    eta: ca.SX  # 3x1 [x, y, psi] earth frame, m, m, rad
    v: ca.SX  # 3x1 [u, v, r] body frame, m/s, m/s, rad/s
    t: ca.SX  # scalar time, s
    M: np.ndarray  # 3x3 constant inertia matrix, kg / kg m / kg m^2
    J: ca.SX  # 3x3 rotation J(eta)
    C: ca.SX  # 3x3 Coriolis-centripetal C(v)
    D: ca.SX  # 3x3 damping D(v)
    g: ca.SX  # 3x1 restoring g(eta)
    d: ca.SX  # 3x1 disturbance d(eta, v, t)
    info: dict = field(default_factory=dict)

    @property
    def M_inv(self) -> np.ndarray:
        return np.linalg.inv(self.M)

    def forces(self) -> ca.SX:
        """C(v) v + D(v) v + g(eta) - d(eta, v, t): what tau must supply at v_dot = 0."""
        return self.C @ self.v + self.D @ self.v + self.g - self.d

    def v_dot(self, tau: ca.SX) -> ca.SX:
        """v_dot from eq. (1): M^-1 (tau + d - C v - D v - g)."""
        return ca.DM(self.M_inv) @ (tau - self.forces())

    def eta_dot(self) -> ca.SX:
        return self.J @ self.v


def _symbols() -> tuple[ca.SX, ca.SX, ca.SX]:
    return ca.SX.sym("eta", 3), ca.SX.sym("v", 3), ca.SX.sym("t")


def _sinusoid(t: ca.SX, amplitude, frequency, phase) -> ca.SX:
    return ca.vertcat(*[amplitude[i] * ca.sin(frequency[i] * t + phase[i]) for i in range(3)])


def _check_disturbance(disturbance) -> None:
    if disturbance is None:
        return
    valid = "None or (amplitude, frequency, phase), each 3 finite numbers [N, N, N m], [rad/s], [rad]"
    if isinstance(disturbance, (str, bytes)) or not hasattr(disturbance, "__len__") or len(disturbance) != 3:
        raise UsageError(f"disturbance = {show(disturbance)} is not valid; valid: {valid}")
    for i, (part, label) in enumerate(zip(disturbance, ("amplitude", "frequency", "phase"))):
        check_array(part, f"disturbance[{i}] ({label})", (3,), exact=False)


def _check_coefficients(c) -> None:
    if not isinstance(c, CybershipCoefficients):
        raise UsageError(f"coefficients = {show(c)} is not valid; valid: a CybershipCoefficients (e.g. "
                         f"dataclasses.replace(CYBERSHIP_II, Xu=...))")
    for name, value in vars(c).items():
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not np.isfinite(value):
            raise UsageError(f"coefficients.{name} = {show(value)} is not valid; valid: a finite number")


def _check_symbols(symbols) -> tuple[ca.SX, ca.SX, ca.SX]:
    if not isinstance(symbols, (tuple, list)) or len(symbols) != 3:
        raise UsageError(f"symbols = {show(symbols)} is not valid; valid: None or (eta, v, t), SX symbols 3x1, 3x1, 1x1")
    return (check_symbol(symbols[0], "symbols[0] (eta)", 3), check_symbol(symbols[1], "symbols[1] (v)", 3),
            check_symbol(symbols[2], "symbols[2] (t)", 1))


def build_cybership(
    parameter_set: str = "skjetne2005",
    disturbance: tuple | None = None,
    coefficients: CybershipCoefficients = CYBERSHIP_II,
    symbols: tuple[ca.SX, ca.SX, ca.SX] | None = None,
) -> Vessel:
    """Cybership II, eq. (1), with M from ``parameter_set`` and D(v), C(v) from ``coefficients``.

    ``disturbance`` = (amplitude, frequency, phase) selects the bounded sinusoid
    d_i = a_i sin(w_i t + phi_i); None gives d = 0 (the paper prints no disturbance).
    """
    check_choice(parameter_set, "parameter_set", tuple(PARAMETER_SETS))
    _check_disturbance(disturbance)
    _check_coefficients(coefficients)
    eta, v, t = _check_symbols(symbols) if symbols is not None else _symbols()
    c = coefficients
    M = PARAMETER_SETS[parameter_set]()
    u, vv, r = v[0], v[1], v[2]
    m11, m22, m23 = M[0, 0], M[1, 1], M[1, 2]
    # C(v) = -C(v)^T, the Coriolis matrix consistent with M (Skjetne et al. 2005, eq. (38)).
    C = ca.vertcat(
        ca.horzcat(0, 0, -m22 * vv - m23 * r),
        ca.horzcat(0, 0, m11 * u),
        ca.horzcat(m22 * vv + m23 * r, -m11 * u, 0),
    )
    au, av, ar = ca.fabs(u), ca.fabs(vv), ca.fabs(r)
    # D(v) (Skjetne et al. 2005, eq. (39)): positive damping from the negative SNAME coefficients.
    d11 = -c.Xu - c.X_absu_u * au - c.Xuuu * u * u
    d22 = -c.Yv - c.Y_absv_v * av - c.Y_absr_v * ar
    d23 = -c.Yr - c.Y_absv_r * av - c.Y_absr_r * ar
    d32 = -c.Nv - c.N_absv_v * av - c.N_absr_v * ar
    d33 = -c.Nr - c.N_absv_r * av - c.N_absr_r * ar
    D = ca.vertcat(ca.horzcat(d11, 0, 0), ca.horzcat(0, d22, d23), ca.horzcat(0, d32, d33))
    g = ca.SX.zeros(3, 1)  # horizontal-plane model: no restoring forces
    if disturbance is None:
        d = ca.SX.zeros(3, 1)
    else:
        d = _sinusoid(t, *disturbance)
    return Vessel(
        name=f"cybership2/{parameter_set}",
        eta=eta,
        v=v,
        t=t,
        M=M,
        J=rotation(eta[2]),
        C=C,
        D=D,
        g=g,
        d=d,
        info={"parameter_set": parameter_set, "M": M.tolist()},
    )


def custom_vessel(
    M: np.ndarray,
    C: Callable[[ca.SX], ca.SX],
    D: Callable[[ca.SX], ca.SX],
    g: Callable[[ca.SX], ca.SX] | None = None,
    d: Callable[[ca.SX, ca.SX, ca.SX], ca.SX] | None = None,
    name: str = "custom",
) -> Vessel:
    """A user-supplied vessel: constant SPD ``M`` and callables building C(v), D(v), g(eta), d(eta, v, t).

    Checked before use (:mod:`~sblf_tools.util.validation`, UsageError): M finite, symmetric, positive definite
    with cond(M) <= ``api_checks.M_COND_LIMIT``; each callable returns a 3x3 (C, D) or 3x1 (g, d) SX
    expression of its own arguments only, finite at ``api_checks.SAMPLE_POINTS``.
    """
    M = check_mass_matrix(M, "M")
    if not isinstance(name, str) or not name:
        raise UsageError(f"name = {show(name)} is not valid; valid: a non-empty string")
    eta, v, t = _symbols()
    syms = (eta, v, t)
    C_expr = vessel_term(C, "C", {"v": v}, (3, 3), syms)
    D_expr = vessel_term(D, "D", {"v": v}, (3, 3), syms)
    g_expr = vessel_term(g, "g", {"eta": eta}, (3, 1), syms) if g is not None else ca.SX.zeros(3, 1)
    d_expr = vessel_term(d, "d", {"eta": eta, "v": v, "t": t}, (3, 1), syms) if d is not None else ca.SX.zeros(3, 1)
    return Vessel(
        name=name,
        eta=eta,
        v=v,
        t=t,
        M=M,
        J=rotation(eta[2]),
        C=C_expr,
        D=D_expr,
        g=g_expr,
        d=d_expr,
        info={"parameter_set": "custom", "M": M.tolist()},
    )


def vessel_plant(vessel: Vessel):
    """The vessel as the generic plant of eq. (1): n(eta, v) = C(v) v + D(v) v + g(eta), J^-1 = J^T (a rotation)."""
    def n_forces():
        return vessel.C @ vessel.v + vessel.D @ vessel.v + vessel.g

    return Plant(name=vessel.name, eta=vessel.eta, v=vessel.v, t=vessel.t, J=vessel.J, M_expr=ca.SX(ca.DM(vessel.M)),
                 n_forces=n_forces(), d=vessel.d, J_inv=vessel.J.T, axis_names=AXES,
                 info={**vessel.info, "C": vessel.C, "D": vessel.D, "g": vessel.g}, forces_builder=n_forces,
                 axis_labels=AXIS_LABELS, state_labels=STATE_LABELS, column_names=COLUMN_NAMES)


# Where custom vessel terms are evaluated once to catch NaN/inf (a vessel at rest, where most runs start,
# and a generic point with every entry non-zero).
SAMPLE_POINTS = (
    ("eta = 0, v = 0, t = 0 (at rest)", np.zeros(3), np.zeros(3), 0.0),
    ("eta = [0.1, -0.2, 0.3], v = [0.2, -0.1, 0.05], t = 0.5", np.array([0.1, -0.2, 0.3]),
     np.array([0.2, -0.1, 0.05]), 0.5),
)


def vessel_term(fn: Callable, name: str, args: dict[str, ca.SX], shape: tuple[int, int],
                symbols: tuple[ca.SX, ca.SX, ca.SX]) -> ca.SX:
    """``ca.SX(fn(*args))`` for a custom vessel's C, D, g or d, checked.

    Shape ``shape``; symbols of ``args`` only; finite at :data:`SAMPLE_POINTS` (``symbols`` = eta, v, t).
    """
    sig = f"{name}({', '.join(args)})"
    valid = f"a callable {sig} returning a {shape[0]}x{shape[1]} CasADi SX expression of {', '.join(args)} only"
    if not callable(fn):
        raise UsageError(f"{name} = {show(fn)} is not callable; valid: {valid}")
    try:
        out = fn(*args.values())
    except Exception as e:  # a bug in the user's callable: name it rather than fail later without context
        raise UsageError(f"{sig} raised {type(e).__name__}: {one_line(e)}; valid: {valid}") from e
    expr = as_sx(out, sig, valid)
    check_expr(expr, sig, shape, tuple(args.values()), " and ".join(args))
    f = ca.Function(f"sblf_check_{name}", list(symbols), [expr], ["eta", "v", "t"], [name])
    for where, eta, v, t in SAMPLE_POINTS:
        val = np.asarray(f(eta, v, t), dtype=float)
        if not np.all(np.isfinite(val)):
            raise UsageError(f"{sig} = {show(val)} is not finite at {where}; valid: finite values wherever the "
                             f"vessel can be")
    return expr


def check_vessel(vessel, name: str = "vessel"):
    """A :class:`~sblf_tools.model.vessel.Vessel` whose expressions are in its own eta, v, t only (no evaluation)."""
    if not isinstance(vessel, Vessel):
        raise UsageError(f"{name} = {show(vessel)} ({type(vessel).__name__}) is not a Vessel; valid: None (the "
                         f"scenario's) or a sblf_tools.model.vessel.Vessel from build_cybership or custom_vessel")
    syms = (check_symbol(vessel.eta, f"{name}.eta", 3), check_symbol(vessel.v, f"{name}.v", 3),
            check_symbol(vessel.t, f"{name}.t", 1))
    check_mass_matrix(vessel.M, f"{name}.M")
    text = f"{name}.eta, {name}.v, {name}.t"
    for part, shape in (("J", (3, 3)), ("C", (3, 3)), ("D", (3, 3)), ("g", (3, 1)), ("d", (3, 1))):
        check_expr(getattr(vessel, part), f"{name}.{part}", shape, syms, text)
    return vessel
