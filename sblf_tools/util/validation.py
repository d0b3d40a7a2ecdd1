"""Generic argument checks: numbers, arrays, choices, SPD matrices, CasADi symbols and expressions.

Every public builder checks its arguments here before it builds anything, so that bad input fails at
once with one line that names the argument, the offending value and what is valid, instead of deep
inside CasADi (or, worse, as a NaN trajectory). Fields of a :class:`~sblf_tools.paper.config.Scenario`
(configuration values) raise :class:`~sblf_tools.util.errors.ConfigError`; other API arguments raise
:class:`~sblf_tools.util.errors.UsageError`. Both are ValueErrors.

The checks only read their arguments: no expression built for valid input changes.
"""

from __future__ import annotations

import numbers
from typing import Any, Sequence

import casadi as ca
import numpy as np

from .errors import UsageError

__all__ = [
    "show",
    "one_line",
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
]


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


def one_line(exc: BaseException, limit: int = 200) -> str:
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
        raise exc(f"{name} = {show(value)} is not numeric ({one_line(e, 80)}); valid: {valid}") from None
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


