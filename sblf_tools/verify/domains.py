"""Domains of claims: variables with bounds, sampling bands, shells next to trouble, pinned points; claim errors."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from ..util.errors import ClaimError, ClaimsFileError

__all__ = ["ClaimError", "ClaimsFileError", "Var", "Band", "near_bound", "near_zero", "magnitude_band", "Shell", "Pin", "Domain"]


# a definition (z1_dot of (11), z2_dot of (15)) is checked like an identity and never counted among the proved
KINDS = ("identity", "inequality", "definition")

# Double precision samples open bounds down to this gap coordinate g = 1 - r^2 (z1 = Nb sqrt(1 - g) keeps
# ~4 significant digits of Nb^2 - z1^2 there); closer points are sampled and proved in ball arithmetic.
DOUBLE_GAP = 1e-12


# show_eval_warnings: an IPOPT trial point outside the domain (NaN) is part of the search, not news (it printed
# ~90 CasADi warnings per verification of the paper)
IPOPT_SILENT = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "show_eval_warnings": False}


def as_column(value, n: int, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).ravel()
    if arr.size == 1:
        arr = np.full(n, float(arr[0]))
    if arr.size != n:
        raise ClaimError(f"{what}: expected {n} entries, got {arr.size}")
    return arr


@dataclass(frozen=True, eq=False)
class Var:
    """A domain variable: a column SX symbol with a box ``[lo, hi]``.

    Parameters
    ----------
    name : str
        Name used in counterexamples and the report.
    symbol : casadi.SX
        A column of pure symbols (created by :meth:`Var.new`, or an existing one, e.g. a design's ``t``).
    lo, hi : array_like
        Box (broadcast to the symbol's length). The box is the domain the optimizer searches.
    typical : (lo, hi), optional
        Sub-box for the main Sobol sampling (defaults to the box); shells cover the rest.
    gap : float
        The bounds are *open* (e.g. the barrier ``|z1_i| < Nb_i``) and the stated domain is closed at gap
        coordinate ``g = 1 - r^2 >= gap`` (``r = (x - c)/h``, ``c``, ``h`` the box's centre and half-width;
        for the barrier ``g_i = 1 - z1_i^2/Nb_i^2``). Down to ``DOUBLE_GAP`` the double-precision sampler and
        the optimizer reach it; below, the barrier-near (ball-arithmetic) sampler and the proof do, down to
        ``gap`` itself (e.g. 1e-300). The choice is stated in the claim's domain, never a silent default.
    log : bool
        Sample log-uniformly (requires ``lo > 0``); for positive constants spanning decades.
    at_state : casadi.SX, optional
        The variable's value as an expression of a closed loop's state symbols (``t``, ``eta``, ``v``,
        ``W``); needed to evaluate the claim along simulated trajectories.
    unit : str
        Unit, for the report.
    """

    name: str
    symbol: ca.SX
    lo: np.ndarray
    hi: np.ndarray
    typical: tuple | None = None
    gap: float = 0.0
    log: bool = False
    at_state: ca.SX | None = None
    unit: str = ""
    positive: bool = False  # the statement excludes values <= 0 (a gain, a bound): the box must start above 0

    @staticmethod
    def new(name: str, n: int, lo, hi, **kw) -> "Var":
        """A fresh ``n x 1`` SX symbol named ``name`` with box ``[lo, hi]``."""
        return Var.of(ca.SX.sym(name, n), lo, hi, name=name, **kw)

    @staticmethod
    def of(symbol: ca.SX, lo, hi, name: str | None = None, **kw) -> "Var":
        """A domain variable on an existing column of symbols (e.g. a design's ``t`` or ``W``)."""
        symbol = ca.SX(symbol)
        if symbol.shape[1] != 1 or not symbol.is_valid_input():
            raise ClaimError(f"variable {name or symbol}: must be a column of pure symbols")
        n = symbol.shape[0]
        name = name or str(symbol)
        lo = as_column(lo, n, f"variable '{name}' lo")
        hi = as_column(hi, n, f"variable '{name}' hi")
        typ = kw.pop("typical", None)
        if typ is not None:
            typ = (as_column(typ[0], n, f"variable '{name}' typical lo"), as_column(typ[1], n, f"variable '{name}' typical hi"))
        return Var(name=name, symbol=symbol, lo=lo, hi=hi, typical=typ, **kw)

    @property
    def size(self) -> int:
        return int(self.symbol.shape[0])

    def closed_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The closed box double precision searches: gap coordinate ``max(gap, DOUBLE_GAP)``."""
        if self.gap <= 0.0:
            return self.lo.copy(), self.hi.copy()
        c, h = (self.hi + self.lo) / 2, (self.hi - self.lo) / 2
        r = math.sqrt(1.0 - max(self.gap, DOUBLE_GAP))
        return c - h * r, c + h * r

    @property
    def is_open(self) -> bool:
        return self.gap > 0.0

    def typical_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.closed_bounds()
        if self.typical is None:
            return lo, hi
        return np.maximum(lo, self.typical[0]), np.minimum(hi, self.typical[1])

    def describe(self) -> str:
        lo, hi = self.lo, self.hi
        same = np.allclose(lo, lo[0]) and np.allclose(hi, hi[0])
        box = f"[{lo[0]:.6g}, {hi[0]:.6g}]" if same else "[" + ", ".join(f"[{a:.6g}, {b:.6g}]" for a, b in zip(lo, hi)) + "]"
        s = f"{self.name} ({self.size}) in {box}" + ("^%d" % self.size if same and self.size > 1 else "")
        if self.gap > 0:
            s += f" (open; closed at gap coordinate 1 - r^2 >= {self.gap:g})"
        if self.typical is not None:
            tl, th = self.typical_bounds()
            s += f", main sampling in [{tl.min():.6g}, {th.max():.6g}]"
        if self.log:
            s += ", log-uniform"
        if self.unit:
            s += f" [{self.unit}]"
        return s


@dataclass(frozen=True)
class Band:
    """How a shell draws one variable.

    kind ``gap``: ``|x_i - c_i| = h_i sqrt(1 - g)``, the gap coordinate ``g = 1 - r^2`` log-uniform in
    ``[lo, hi]`` (``r`` relative to the box centred at ``c`` with half-width ``h``), random side; the part of
    ``[lo, hi]`` below ``DOUBLE_GAP`` is drawn by the barrier-near sampler in ball arithmetic.
    kind ``magnitude``: ``|x_i|`` log-uniform in ``[lo, hi]`` (absolute), random sign (clipped to the box).
    ``axes``: ``"all"`` components, ``"any"`` (each with probability 1/2, at least one; the others from the
    main distribution) or a tuple of component indices.
    """

    kind: str
    lo: float
    hi: float
    axes: Any = "any"


def near_bound(gap=(1e-300, 1e-2), axes="any") -> Band:
    """Shell band next to the bounds: gap coordinate log-uniform in ``gap``."""
    return Band("gap", float(gap[0]), float(gap[1]), axes)


def near_zero(mag=(1e-12, 1e-3), axes="all") -> Band:
    """Shell band next to 0: ``|x_i|`` log-uniform in ``mag``."""
    return Band("magnitude", float(mag[0]), float(mag[1]), axes)


def magnitude_band(lo: float, hi: float, axes="any") -> Band:
    """Shell band of magnitudes ``|x_i|`` log-uniform in ``[lo, hi]`` (e.g. large velocities)."""
    return Band("magnitude", float(lo), float(hi), axes)


@dataclass(frozen=True)
class Shell:
    """Extra samples: variables named in ``bands`` drawn from their band, the others as in the main set."""

    name: str
    bands: Mapping[str, Band]
    log2: int | None = None  # 2**log2 points (default: Settings.shell_log2)


@dataclass(frozen=True)
class Pin:
    """Special points: ``values`` (var name -> value, broadcast) overwrite those variables in ``n`` points of
    each base group (``"main"`` and shell names; default all). Pins reach sets of measure zero."""

    name: str
    values: Mapping[str, Any]
    base: tuple | None = None
    n: int | None = None  # per base group (default: Settings.pin_n)
    # a point beyond double precision: {var name: {component: g}} puts those components at gap coordinate g
    # (upper side); such a pin is one point, evaluated in ball arithmetic only (group "deep:pin:<name>")
    gaps: Mapping[str, Mapping[int, float]] | None = None


class Domain:
    """Variables (boxes), assumptions ``g(x) >= 0``, a change of variables, shells and pins.

    ``substitute`` is an ordered list of ``(symbol, expression)`` applied to the sides in order (e.g.
    first ``v -> z2 + alpha1(t, eta)``, then ``eta -> z1 + eta_d(t)``); after it the sides may depend on
    the domain variables only.
    """

    def __init__(
        self,
        variables: Sequence[Var],
        assume: Sequence = (),
        substitute: Sequence[tuple] = (),
        shells: Sequence[Shell] = (),
        pins: Sequence[Pin] = (),
        name: str = "",
        description: str = "",
    ):
        self.variables = list(variables)
        self.assume = list(assume)
        self.substitute = list(substitute)
        self.shells = list(shells)
        self.pins = list(pins)
        self.name = name
        self.description = description

    def __getitem__(self, name: str) -> Var:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)

    def names(self) -> list[str]:
        return [v.name for v in self.variables]

    @property
    def x(self) -> ca.SX:
        return ca.vertcat(*[v.symbol for v in self.variables])

    @property
    def size(self) -> int:
        return sum(v.size for v in self.variables)

    def with_(self, variables=None, assume=None, shells=None, pins=None, substitute=None, extra_vars=(),
              extra_assume=(), extra_shells=(), extra_pins=(), drop_pins=(), drop_shells=(), name=None) -> "Domain":
        """A modified copy (variables, assumptions, shells, pins replaced or extended)."""
        return Domain(
            list(variables if variables is not None else self.variables) + list(extra_vars),
            list(assume if assume is not None else self.assume) + list(extra_assume),
            list(substitute if substitute is not None else self.substitute),
            [s for s in (shells if shells is not None else self.shells) if s.name not in drop_shells] + list(extra_shells),
            [p for p in (pins if pins is not None else self.pins) if p.name not in drop_pins] + list(extra_pins),
            name if name is not None else self.name,
            self.description,
        )

    def apply(self, expr) -> ca.SX:
        e = ca.SX(expr)
        for sym, repl in self.substitute:
            e = ca.substitute(e, ca.SX(sym), ca.SX(repl))
        return e

    def describe(self) -> list[str]:
        lines = [v.describe() for v in self.variables]
        if self.assume:
            lines.append(f"assumptions: {len(self.assume)} expression{'' if len(self.assume) == 1 else 's'} >= 0")
        for s in self.shells:
            lines.append("shell " + s.name + ": " + ", ".join(f"{k} {b.kind} [{b.lo:g}, {b.hi:g}] axes {b.axes}" for k, b in s.bands.items()))
        for p in self.pins:
            lines.append("pin " + p.name + ": " + ", ".join(f"{k} = {np.asarray(v).tolist()}" for k, v in p.values.items()))
        return lines
