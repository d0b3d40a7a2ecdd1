"""Argument checks of the symbolic core's Python API (vessel, reference, barrier, RBF layer, design, loop).

Every public builder checks its arguments here before it builds anything, so that bad input fails at
once with one line that names the argument, the offending value and what is valid, instead of deep
inside CasADi (or, worse, as a NaN trajectory). Fields of a :class:`~sblf_tools.config.Scenario`
(configuration values) raise :class:`~sblf_tools.config.ConfigError`; other API arguments raise
:class:`~sblf_tools.errors.UsageError`. Both are ValueErrors.

The checks only read their arguments: no expression built for valid input changes.
"""

from __future__ import annotations

import numbers
from typing import Any, Callable, Sequence

import casadi as ca
import numpy as np

from .config import _CHOICES, LAWS, MAX_NODES, VARIANTS, ConfigError, Scenario, _check_time_grid
from .errors import UsageError

__all__ = [
    "M_COND_LIMIT",
    "SAMPLE_POINTS",
    "show",
    "check_number",
    "check_int",
    "check_choice",
    "check_array",
    "check_spd",
    "check_symbol",
    "as_sx",
    "foreign_symbols",
    "check_expr",
    "check_bound",
    "check_mass_matrix",
    "vessel_term",
    "check_vessel",
    "check_reference",
    "check_reference_start",
    "check_law",
    "check_variant",
    "check_scenario",
]

# cond(M) = lambda_max / lambda_min above which M is refused. Vessels span cond(M) ~ 10 (Cybership II,
# 12.4) to ~1e4 (full-scale ships in SI units, Iz / m ~ (L/4)^2); v_dot = M^-1 (...) in double precision
# carries a relative error up to cond(M) * eps, i.e. 2e-6 at 1e10: beyond it the accelerations keep fewer
# than 6 correct digits and M is numerically singular for this package's purposes (fixed-step simulation,
# verification tolerances of 1e-12 relative on the paper's vessel).
M_COND_LIMIT = 1e10

_AXES = ("x", "y", "psi")

# Where custom vessel terms are evaluated once to catch NaN/inf (a vessel at rest, where most runs start,
# and a generic point with every entry non-zero).
SAMPLE_POINTS = (
    ("eta = 0, v = 0, t = 0 (at rest)", np.zeros(3), np.zeros(3), 0.0),
    ("eta = [0.1, -0.2, 0.3], v = [0.2, -0.1, 0.05], t = 0.5", np.array([0.1, -0.2, 0.3]),
     np.array([0.2, -0.1, 0.05]), 0.5),
)


def show(value: Any, limit: int = 160) -> str:
    """A one-line repr of ``value`` (arrays as nested lists, CasADi matrices with their shape), shortened."""
    if isinstance(value, np.ndarray):
        text = repr(value.tolist())
    elif isinstance(value, (ca.SX, ca.MX, ca.DM)):
        r, c = value.shape
        body = ""
        if isinstance(value, ca.DM) or (value.numel() <= 9 and ca.n_nodes(value) < 100):
            body = " " + str(value)
        text = f"{type(value).__name__} {r}x{c}{body}"
    else:
        text = repr(value)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _one_line(exc: BaseException, limit: int = 200) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _bound_text(lo: float | None, strict: bool) -> str:
    if lo is None:
        return ""
    return f" {'>' if strict else '>='} {lo:g}"


def check_number(value, name: str, lo: float | None = None, strict: bool = True, exc=UsageError,
                 unit: str = "") -> float:
    """``value`` as a finite float (> lo, or >= lo when not ``strict``); bools, strings, arrays refused."""
    valid = f"a finite number{_bound_text(lo, strict)}{' ' + unit if unit else ''}"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise exc(f"{name} = {show(value)} is not a number; valid: {valid}")
    x = float(value)
    if not np.isfinite(x):
        raise exc(f"{name} = {x!r} is not finite; valid: {valid}")
    if lo is not None and (x <= lo if strict else x < lo):
        raise exc(f"{name} = {x!r} is out of range; valid: {valid}")
    return x


def check_int(value, name: str, lo: int, exc=UsageError) -> int:
    """``value`` as an int >= lo (bools and floats refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < lo:
        raise exc(f"{name} = {show(value)} is out of range; valid: an integer >= {lo}")
    return int(value)


def check_choice(value, name: str, valid: Sequence[str], exc=UsageError) -> str:
    if not isinstance(value, str) or value not in valid:
        raise exc(f"{name} = {show(value)} is not valid; valid: {', '.join(valid)}")
    return value


def _shape_text(shape: tuple[int, ...]) -> str:
    if len(shape) == 0:
        return "a finite number"
    if len(shape) == 1:
        return f"{shape[0]} finite numbers"
    return f"a finite {shape[0]}x{shape[1]} matrix"


def check_array(value, name: str, shape: tuple[int, ...], lo: float | None = None, strict: bool = True,
                exc=UsageError, exact: bool = True, what: str = "") -> np.ndarray:
    """``value`` as a finite float array of ``shape`` with entries > lo (>= lo when not ``strict``).

    ``exact=False`` also takes a column or row of the same length for a vector (numpy (3, 1), casadi.DM).
    """
    valid = what or (_shape_text(shape) + (f", each{_bound_text(lo, strict)}" if lo is not None else ""))
    if isinstance(value, (str, bytes, ca.SX, ca.MX)) or value is None:
        raise exc(f"{name} = {show(value)} is not numeric; valid: {valid}")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as e:
        raise exc(f"{name} = {show(value)} is not numeric ({_one_line(e, 80)}); valid: {valid}") from None
    if raw.dtype.kind not in "iuf":
        raise exc(f"{name} = {show(value)} is not numeric (dtype {raw.dtype}); valid: {valid}")
    arr = raw.astype(float)
    if arr.shape != shape:
        column = len(shape) == 1 and arr.ndim == 2 and 1 in arr.shape and arr.size == shape[0]
        if exact or not column:
            raise exc(f"{name} = {show(value)} has shape {arr.shape}; valid: {valid}")
        arr = arr.reshape(shape)
    if not np.all(np.isfinite(arr)):
        raise exc(f"{name} = {show(arr)} is not finite; valid: {valid}")
    if lo is not None and np.any(arr <= lo if strict else arr < lo):
        raise exc(f"{name} = {show(arr)} is out of range; valid: {valid}")
    return arr


def check_spd(value, name: str, short: str, exc=UsageError, cond_limit: float | None = None) -> np.ndarray:
    """A finite symmetric positive definite 3x3 matrix (symmetric to 1e-12 relative, as config checks gains)."""
    arr = check_array(value, name, (3, 3), exc=exc, what=f"a finite 3x3 matrix {short} = {short}^T > 0")
    if not np.allclose(arr, arr.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(arr).max())):
        raise exc(f"{name} = {show(arr)} is not symmetric; valid: {short} = {short}^T > 0")
    eig = np.linalg.eigvalsh(arr)
    if eig.min() <= 0.0:
        raise exc(f"{name} = {show(arr)} is not positive definite (eigenvalues {show(eig)}); "
                  f"valid: {short} = {short}^T with all eigenvalues > 0")
    if cond_limit is not None and eig.max() / eig.min() > cond_limit:
        raise exc(f"{name} = {show(arr)} is ill-conditioned: cond({short}) = {eig.max() / eig.min():.3g} "
                  f"(eigenvalues {show(eig)}); valid: cond({short}) <= {cond_limit:g}")
    return arr


def check_symbol(value, name: str, n: int, exc=UsageError) -> ca.SX:
    """A purely symbolic SX column of ``n`` entries (what a casadi.Function takes as an input)."""
    if not isinstance(value, ca.SX) or value.shape != (n, 1) or not value.is_valid_input():
        hint = "ca.SX.sym('t')" if n == 1 else f"ca.SX.sym('x', {n})"
        raise exc(f"{name} = {show(value)} is not a symbol of shape ({n}, 1); "
                  f"valid: a purely symbolic CasADi SX, e.g. {hint}")
    return value


def as_sx(value, name: str, valid: str, exc=UsageError) -> ca.SX:
    """``ca.SX(value)`` (exactly what the builders did before), with a message naming ``name`` on failure."""
    if isinstance(value, ca.MX):
        raise exc(f"{name} is an MX expression; valid: {valid} (SX, as its arguments are)")
    try:
        return ca.SX(value)
    except (NotImplementedError, TypeError, ValueError, RuntimeError):
        raise exc(f"{name} = {show(value)} is not a CasADi expression; valid: {valid}") from None


def foreign_symbols(expr: ca.SX, allowed: Sequence[ca.SX]) -> list[str]:
    """Names of the symbols of ``expr`` that are not entries of ``allowed`` (identity, not name)."""
    ok = [a[i] for a in allowed for i in range(a.numel())]
    return [str(s) for s in ca.symvar(expr) if not any(ca.is_equal(s, a) for a in ok)]


def check_expr(expr, name: str, shape: tuple[int, int], allowed: Sequence[ca.SX], allowed_text: str,
               exc=UsageError) -> ca.SX:
    """An SX expression of ``shape`` in the symbols ``allowed`` only."""
    valid = f"a {shape[0]}x{shape[1]} CasADi SX expression of {allowed_text} only"
    if not isinstance(expr, ca.SX):
        raise exc(f"{name} = {show(expr)} is not an SX expression; valid: {valid}")
    if expr.shape != shape:
        raise exc(f"{name} has shape {expr.shape[0]}x{expr.shape[1]}; valid: {valid}")
    foreign = foreign_symbols(expr, allowed)
    if foreign:
        raise exc(f"{name} depends on symbols that are not {allowed_text}: {', '.join(foreign)} (a symbol "
                  f"created elsewhere is a different symbol, even with the same name); valid: {valid}")
    return expr


def _numel(x) -> int:
    return int(x.numel()) if isinstance(x, (ca.SX, ca.MX, ca.DM)) else int(np.size(x))


def check_bound(bound, name: str, x) -> None:
    """A barrier ``bound`` (Nb, Na) for ``x``: one entry or one per entry of x; numbers finite and > 0.

    Symbolic bounds (runtime parameters) are checked for their size only (their values are checked as
    Scenario.Nb by ``build_design``). Raises UsageError.
    """
    n_x = _numel(x)
    valid = "a finite number > 0" + (f" or {n_x} of them (one per entry of the argument)" if n_x > 1 else "")
    valid += ", or a CasADi symbol"
    if isinstance(bound, (ca.SX, ca.MX)) and not bound.is_constant():
        n = _numel(bound)
    else:
        try:
            arr = np.asarray(ca.evalf(bound) if isinstance(bound, (ca.SX, ca.MX)) else bound)
            ok = arr.dtype.kind in "iuf"
        except (TypeError, ValueError, RuntimeError):
            ok = False
        if not ok:
            raise UsageError(f"{name} = {show(bound)} is not numeric; valid: {valid}")
        arr = arr.astype(float)
        if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
            raise UsageError(f"{name} = {show(arr)} is out of range; valid: {valid}")
        n = arr.size
    if n not in (1, n_x):
        raise UsageError(f"{name} has {n} entries for an argument of {n_x}; valid: {valid}")


def check_mass_matrix(M, name: str = "M") -> np.ndarray:
    """The constant inertia matrix M of eq. (1): finite, 3x3, symmetric, positive definite, cond <= M_COND_LIMIT."""
    return check_spd(M, name, "M", cond_limit=M_COND_LIMIT)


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
        raise UsageError(f"{sig} raised {type(e).__name__}: {_one_line(e)}; valid: {valid}") from e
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
    """A :class:`~sblf_tools.vessel.Vessel` whose expressions are in its own eta, v, t only (no evaluation)."""
    from .vessel import Vessel

    if not isinstance(vessel, Vessel):
        raise UsageError(f"{name} = {show(vessel)} ({type(vessel).__name__}) is not a Vessel; valid: None (the "
                         f"scenario's) or a sblf_tools.vessel.Vessel from build_cybership or custom_vessel")
    syms = (check_symbol(vessel.eta, f"{name}.eta", 3), check_symbol(vessel.v, f"{name}.v", 3),
            check_symbol(vessel.t, f"{name}.t", 1))
    check_mass_matrix(vessel.M, f"{name}.M")
    text = f"{name}.eta, {name}.v, {name}.t"
    for field, shape in (("J", (3, 3)), ("C", (3, 3)), ("D", (3, 3)), ("g", (3, 1)), ("d", (3, 1))):
        check_expr(getattr(vessel, field), f"{name}.{field}", shape, syms, text)
    return vessel


def check_reference(reference, name: str = "reference"):
    """A :class:`~sblf_tools.reference.Reference` of its scalar symbol t only (3x1 eta_d and derivatives)."""
    from .reference import Reference

    if not isinstance(reference, Reference):
        raise UsageError(f"{name} = {show(reference)} ({type(reference).__name__}) is not a Reference; valid: None "
                         f"(eq. (35)) or a sblf_tools.reference.Reference from reference_from_expr(t, eta_d)")
    t = check_symbol(reference.t, f"{name}.t", 1)
    for field in ("eta_d", "eta_d_dot", "eta_d_ddot"):
        check_expr(getattr(reference, field), f"{name}.{field}", (3, 1), (t,), f"{name}.t")
    return reference


def _inside_barrier_at_start(sc: Scenario, eta_d0: np.ndarray, paper: bool, name: str) -> None:
    eta0, Nb = np.asarray(sc.eta0, dtype=float), np.asarray(sc.Nb, dtype=float)
    for i, axis in enumerate(_AXES):
        z = eta0[i] - eta_d0[i]
        if abs(z) < Nb[i]:
            continue
        if paper:  # the scenario's own reference eq. (35): the scenario's eta0 is what is wrong
            raise ConfigError(
                f"Scenario.eta0[{i}] = {eta0[i]:.6g} puts z1_{axis}(0) = eta0 - eta_d(0) = {z:.6g} outside the barrier; "
                f"valid: |z1_{axis}(0)| < Nb1[{axis}] = {Nb[i]:.6g}, i.e. eta0[{i}] in "
                f"({eta_d0[i] - Nb[i]:.6g}, {eta_d0[i] + Nb[i]:.6g})"
            )
        raise UsageError(
            f"{name} eta_d,{axis}(0) = {eta_d0[i]:.6g} puts z1_{axis}(0) = Scenario.eta0[{i}] - eta_d,{axis}(0) = "
            f"{eta0[i]:.6g} - {eta_d0[i]:.6g} = {z:.6g} outside the barrier; valid: |z1_{axis}(0)| < "
            f"Nb1[{axis}] = {Nb[i]:.6g}, i.e. eta_d,{axis}(0) in ({eta0[i] - Nb[i]:.6g}, {eta0[i] + Nb[i]:.6g})"
        )


def check_reference_start(sc: Scenario, reference, name: str = "reference") -> None:
    """A custom reference at t = 0: eta_d and its derivatives finite, |eta0_i - eta_d,i(0)| < Nb_i on every axis."""
    f = ca.Function("sblf_check_reference", [reference.t],
                    [reference.eta_d, reference.eta_d_dot, reference.eta_d_ddot])
    values = [np.asarray(x, dtype=float).ravel() for x in f(0.0)]
    for label, val in zip(("eta_d", "eta_d_dot", "eta_d_ddot"), values):
        if not np.all(np.isfinite(val)):
            raise UsageError(f"{name}.{label}(0) = {show(val)} is not finite; valid: eta_d, eta_d_dot, eta_d_ddot "
                             f"finite at t = 0, where every run starts")
    _inside_barrier_at_start(sc, values[0], False, name)


def check_law(law) -> str:
    return check_choice(law, "law", LAWS)


def check_variant(variant) -> str:
    return check_choice(variant, "variant", VARIANTS)


# Scenario field -> its configuration key, and the choice fields.
_KEYS = {
    "seed": "seed", "parameter_set": "vessel.parameter_set", "disturbance_model": "disturbance.model",
    "disturbance_amplitude": "disturbance.amplitude", "disturbance_frequency": "disturbance.frequency",
    "disturbance_phase": "disturbance.phase", "reference_kind": "reference.kind", "Nc1": "constraints.Nc1",
    "A0": "constraints.A0", "Nb": "constraints.Nc1 - constraints.A0", "eta0": "initial.eta0", "v0": "initial.v0",
    "K1": "gains.K1", "K2": "gains.K2", "nodes": "nn.nodes", "centres": "nn.centres", "centre_box": "nn.centre_box",
    "width": "nn.width", "gamma": "nn.gamma", "sigma": "nn.sigma", "W0": "nn.W0", "nn_adapt": "nn.adapt",
    "tau_max": "actuator.tau_max", "pinv_mode": "pinv.mode", "pinv_delta": "pinv.delta",
    "eq20_y_denominator": "interpretation.eq20_y_denominator", "t_final": "sim.t_final", "dt": "sim.dt",
    "method": "sim.method", "store_every": "sim.store_every", "divergence_limit": "sim.divergence_limit",
}


def _field(name: str) -> str:
    return f"Scenario.{name} ({_KEYS[name]})"


def check_scenario(sc, paper_reference: bool = True) -> Scenario:
    """Re-validate every field of a Scenario (e.g. one made by ``dataclasses.replace``) as config does.

    The ranges are those of :func:`~sblf_tools.config.scenario_from_config`; messages name the Scenario
    field and its configuration key. ``paper_reference``: also check Assumption 2 (A0 >= the amplitudes of
    eq. (35)) and z1(0) inside the barrier for eq. (35); a custom reference is checked by
    :func:`check_reference_start`.
    """
    if not isinstance(sc, Scenario):
        raise UsageError(f"scenario = {show(sc)} ({type(sc).__name__}) is not a Scenario; valid: a "
                         f"sblf_tools.config.Scenario, e.g. sblf_tools.config.resolve(user_config)[1]")
    E = ConfigError
    check_int(sc.seed, _field("seed"), 0, exc=E)
    for name, key in (("parameter_set", ("vessel", "parameter_set")), ("disturbance_model", ("disturbance", "model")),
                      ("reference_kind", ("reference", "kind")), ("centres", ("nn", "centres")),
                      ("pinv_mode", ("pinv", "mode")), ("method", ("sim", "method")),
                      ("eq20_y_denominator", ("interpretation", "eq20_y_denominator"))):
        check_choice(getattr(sc, name), _field(name), _CHOICES[key], exc=E)
    for name in ("disturbance_amplitude", "disturbance_frequency", "disturbance_phase", "eta0", "v0"):
        check_array(getattr(sc, name), _field(name), (3,), exc=E)
    Nc1 = check_array(sc.Nc1, _field("Nc1"), (3,), lo=0.0, exc=E)
    A0 = check_array(sc.A0, _field("A0"), (3,), lo=0.0, strict=False, exc=E)
    Nb = check_array(sc.Nb, _field("Nb"), (3,), lo=0.0, exc=E)
    if np.any(np.abs(Nb - (Nc1 - A0)) > 4 * np.finfo(float).eps * (np.abs(Nc1) + np.abs(A0))):
        raise E(f"Scenario.Nb = {show(Nb)} is not Scenario.Nc1 - Scenario.A0 = {show(Nc1 - A0)}; valid: Nb = Nc1 - A0 "
                f"(replace Nc1 or A0 and Nb together)")
    for name in ("K1", "K2"):
        check_spd(getattr(sc, name), _field(name), name, exc=E)
    nodes = sc.nodes
    if (not isinstance(nodes, (tuple, list)) or len(nodes) != 3
            or not all(isinstance(n, numbers.Integral) and not isinstance(n, (bool, np.bool_)) and n >= 1
                       for n in nodes) or max(nodes) > MAX_NODES):
        raise E(f"{_field('nodes')} = {show(nodes)} is out of range; valid: a tuple of 3 integers in [1, {MAX_NODES}]")
    check_array(sc.centre_box, _field("centre_box"), (12,), lo=0.0, exc=E)
    check_number(sc.width, _field("width"), lo=0.0, exc=E)
    check_array(sc.gamma, _field("gamma"), (3,), lo=0.0, exc=E)
    check_array(sc.sigma, _field("sigma"), (3,), lo=0.0, exc=E)
    check_number(sc.W0, _field("W0"), exc=E)
    if not isinstance(sc.nn_adapt, (bool, np.bool_)):
        raise E(f"{_field('nn_adapt')} = {show(sc.nn_adapt)} is not valid; valid: True or False")
    if sc.tau_max is not None:
        check_array(sc.tau_max, _field("tau_max"), (3,), lo=0.0, exc=E,
                    what="None (no limit) or 3 finite numbers > 0 [N, N, N m]")
    delta = check_number(sc.pinv_delta, _field("pinv_delta"), lo=0.0, strict=False, exc=E)
    if sc.pinv_mode == "regularised" and delta <= 0.0:
        raise E(f"{_field('pinv_delta')} = {delta!r} is out of range for pinv_mode = 'regularised'; valid: delta > 0")
    t_final = check_number(sc.t_final, _field("t_final"), lo=0.0, exc=E, unit="[s]")
    dt = check_number(sc.dt, _field("dt"), lo=0.0, exc=E, unit="[s]")
    if dt > t_final:
        raise E(f"{_field('dt')} = {dt!r} is out of range; valid: 0 < dt <= Scenario.t_final = {t_final!r}")
    check_int(sc.store_every, _field("store_every"), 1, exc=E)
    _check_time_grid(sc)  # config's own: dt divides t_final, step and stored-row budgets (messages: sim.* keys)
    check_number(sc.divergence_limit, _field("divergence_limit"), lo=0.0, exc=E)
    if paper_reference:
        from .reference import PAPER_AMPLITUDE, paper_reference_closed_form

        for i, axis in enumerate(_AXES):
            if A0[i] < PAPER_AMPLITUDE[i]:
                raise E(f"Scenario.A0[{i}] ({axis}) = {A0[i]:.6g} is below the amplitude of the reference eq. (35), "
                        f"max_t |eta_d,{axis}(t)| = {PAPER_AMPLITUDE[i]:.6g}; valid: A0 >= {PAPER_AMPLITUDE[i]:.6g} "
                        f"(Assumption 2)")
        _inside_barrier_at_start(sc, paper_reference_closed_form(np.array([0.0]))[0][:, 0], True, "reference")
    return sc
