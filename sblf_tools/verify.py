"""Verification engine: claims about a derivation, checked by sampling, adversarial search and simulation.

A :class:`Claim` states ``lhs = rhs`` (kind ``identity``) or ``lhs <= rhs`` (kind ``inequality``) for
every point of a :class:`Domain`; both sides are CasADi SX expressions built from sblf_tools' own
objects (never retyped). The verifier tries three independent ways to break it:

1. **sampling** -- scrambled Sobol points (``scipy.stats.qmc``) over the domain's typical box, extra
   *shells* where trouble lives (next to a barrier, next to a singular point, large magnitudes), and
   *pinned* special points (e.g. ``z2 = 0`` exactly, a set of measure zero that sampling never hits);
   all evaluated at once through ``Function.map`` (threads).
2. **optimizer** -- CasADi ``nlpsol``/IPOPT maximises the violation relative to the tolerance,
   ``(lhs - rhs)/tol`` for ``<=`` and ``+-(lhs - rhs)/tol`` for ``=``, inside the bounds, multistart from
   the worst samples.
3. **trajectory** -- along a simulated closed loop (the package's simulator, CasADi backend) the claim is
   evaluated at every stored state, and for Lyapunov-derivative claims the symbolic ``V_dot`` is compared
   with a finite difference of ``V(t)``.

Tolerance: a residual counts as a violation when it exceeds ``atol + rtol * scale``, ``scale`` =
``|lhs| + |rhs|`` elementwise unless the claim gives its own magnitude (e.g. the sum of the absolute
values of the terms that cancel). Both numbers are written to the output.

Verdict ``fails`` comes with a counterexample (the point, both sides, the violation, the method that found
it, and whether the violation survives a 1e-7 relative perturbation: ``open`` set, or ``isolated`` =
measure zero). Verdict ``holds`` reports the smallest margin and where it occurs.

Claims files are Python modules that define ``claims(ctx) -> list`` (or a module-level ``CLAIMS`` list);
``derivations/`` next to the package is the worked example and the default set.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import importlib.util
import json
import math
import os
import sys
import time
import traceback
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np
from scipy.stats import qmc

from .config import VARIANTS, ConfigError, Scenario, load_toml, resolve

__all__ = [
    "ClaimError",
    "ClaimsFileError",
    "Var",
    "Band",
    "near_bound",
    "near_zero",
    "magnitude_band",
    "Shell",
    "Pin",
    "Domain",
    "Along",
    "Claim",
    "TrajectoryClaim",
    "barrier_measure",
    "Settings",
    "Context",
    "tracking_domain",
    "time_derivative",
    "derivative_magnitude",
    "weight_blocks",
    "augmented_v2",
    "nn_error",
    "ClaimResult",
    "verify_claim",
    "verify_claims",
    "load_claims_file",
    "default_claims_dir",
    "default_claim_files",
    "select_claims",
    "preflight",
    "write_json",
    "write_markdown",
    "run_verify",
    "register_cli",
]

KINDS = ("identity", "inequality")
IPOPT_SILENT = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"}


class ClaimError(ConfigError):
    """A claim that cannot be verified as stated (message names the claim)."""


class ClaimsFileError(ClaimError):
    """A claims file that cannot be loaded (message names the file and, where known, the claim)."""


# ----------------------------------------------------------------------------------------------------
# Domain: variables, shells, pins
# ----------------------------------------------------------------------------------------------------


def _as_col(value, n: int, what: str) -> np.ndarray:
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
        The bounds are *open* (e.g. the barrier ``|z1_i| < Nb_i``): the closed box actually searched
        stops at relative distance ``gap`` of the half-width from each bound.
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
        lo = _as_col(lo, n, f"variable '{name}' lo")
        hi = _as_col(hi, n, f"variable '{name}' hi")
        typ = kw.pop("typical", None)
        if typ is not None:
            typ = (_as_col(typ[0], n, f"variable '{name}' typical lo"), _as_col(typ[1], n, f"variable '{name}' typical hi"))
        return Var(name=name, symbol=symbol, lo=lo, hi=hi, typical=typ, **kw)

    @property
    def size(self) -> int:
        return int(self.symbol.shape[0])

    def closed_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The closed box searched: the bounds pulled in by ``gap`` of the half-width."""
        if self.gap <= 0.0:
            return self.lo.copy(), self.hi.copy()
        c, h = (self.hi + self.lo) / 2, (self.hi - self.lo) / 2
        return c - h * (1 - self.gap), c + h * (1 - self.gap)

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
            s += f" (open; closed at relative gap {self.gap:g})"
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

    kind ``gap``: ``|x_i - c_i| = h_i (1 - g)``, ``g`` log-uniform in ``[lo, hi]`` (relative distance
    from the bound of the box centred at ``c`` with half-width ``h``), random side.
    kind ``magnitude``: ``|x_i|`` log-uniform in ``[lo, hi]`` (absolute), random sign (clipped to the box).
    ``axes``: ``"all"`` components, ``"any"`` (each with probability 1/2, at least one; the others from the
    main distribution) or a tuple of component indices.
    """

    kind: str
    lo: float
    hi: float
    axes: Any = "any"


def near_bound(gap=(1e-6, 1e-2), axes="any") -> Band:
    """Shell band next to the bounds: relative gap log-uniform in ``gap``."""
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
            lines.append(f"assumptions: {len(self.assume)} expression(s) >= 0")
        for s in self.shells:
            lines.append("shell " + s.name + ": " + ", ".join(f"{k} {b.kind} [{b.lo:g}, {b.hi:g}] axes {b.axes}" for k, b in s.bands.items()))
        for p in self.pins:
            lines.append("pin " + p.name + ": " + ", ".join(f"{k} = {np.asarray(v).tolist()}" for k, v in p.values.items()))
        return lines


# ----------------------------------------------------------------------------------------------------
# Claims
# ----------------------------------------------------------------------------------------------------


@dataclass
class Along:
    """Evaluate a claim along a simulated closed loop of ``design`` (built for ``scenario``).

    ``V``: for a Lyapunov-derivative claim (``lhs`` = dV/dt), the function V (an expression in the domain
    variables or the state symbols); its finite difference along the trajectory is compared with ``lhs``.
    ``fixed``: values of domain variables that have no ``at_state`` (e.g. the unknown ideal weights W*).
    """

    design: Any
    scenario: Scenario
    V: Any = None
    fixed: Mapping[str, Any] = field(default_factory=dict)
    horizon: float | None = None
    note: str = ""


def _sx(value, what: str) -> ca.SX:
    try:
        return ca.SX(value)
    except Exception as exc:  # noqa: BLE001 - any conversion failure is the user's claim
        raise ClaimError(f"{what}: not a CasADi expression ({type(value).__name__}): {exc}") from None


class Claim:
    """``lhs = rhs`` (identity) or ``lhs <= rhs`` (inequality; ``sense=">="`` for ``lhs >= rhs``) on ``domain``.

    Parameters
    ----------
    id : str
        Starts with the equation (``"eq13"``, ``"lemma3.1"``), a suffix where one equation gives several.
    statement : str
        The statement in LaTeX, as printed (or as corrected).
    lhs, rhs : casadi.SX
        Same shape; after the domain's substitution, functions of the domain variables only.
    scale : casadi.SX, optional
        Magnitude for the tolerance (same shape or scalar); default ``|lhs| + |rhs|``. Where large terms
        cancel (Lyapunov derivatives next to a barrier) give the sum of their magnitudes, e.g.
        :func:`derivative_magnitude` ``+ |rhs|``: otherwise their rounding counts as a violation.
    rtol, atol : float
        A residual is a violation when it exceeds ``atol + rtol * scale``.
    along : Along, optional
        Trajectory check.
    """

    def __init__(
        self,
        id: str,
        statement: str,
        lhs,
        rhs,
        domain: Domain,
        kind: str = "identity",
        variant: str = "printed",
        sense: str = "<=",
        title: str = "",
        notes: str = "",
        scale=None,
        rtol: float = 1e-8,
        atol: float = 1e-12,
        along: Along | None = None,
        samples_log2: int | None = None,
        starts: int | None = None,
        source: str = "",
    ):
        if not isinstance(id, str) or not id.strip():
            raise ClaimError(f"claim {id!r}: the id must be a non-empty string")
        self.id = id
        label = f"claim '{id}' ({variant})"
        if variant not in VARIANTS:
            raise ClaimError(f"{label}: variant must be one of {', '.join(VARIANTS)}")
        if kind not in KINDS:
            raise ClaimError(f"{label}: kind must be one of {', '.join(KINDS)}, got {kind!r}")
        if sense not in ("<=", ">="):
            raise ClaimError(f"{label}: sense must be '<=' or '>=', got {sense!r}")
        if not isinstance(domain, Domain):
            raise ClaimError(f"{label}: domain must be a verify.Domain, got {type(domain).__name__}")
        self.statement, self.kind, self.variant, self.sense = statement, kind, variant, sense
        self.title, self.notes, self.source = title, notes, source
        self.domain, self.along = domain, along
        self.rtol, self.atol = float(rtol), float(atol)
        self.samples_log2, self.starts = samples_log2, starts
        lhs, rhs = _sx(lhs, f"{label} lhs"), _sx(rhs, f"{label} rhs")
        if lhs.shape != rhs.shape:
            raise ClaimError(
                f"{label}: sides have different shapes: lhs is {lhs.shape[0]}x{lhs.shape[1]}, "
                f"rhs is {rhs.shape[0]}x{rhs.shape[1]}"
            )
        if lhs.numel() == 0:
            raise ClaimError(f"{label}: the sides are empty")
        self.shape = lhs.shape
        self.raw_lhs, self.raw_rhs = lhs, rhs
        self.raw_scale = None if scale is None else _sx(scale, f"{label} scale")
        if self.raw_scale is not None and self.raw_scale.numel() not in (1, lhs.numel()):
            raise ClaimError(f"{label}: scale must be scalar or have the shape of the sides {lhs.shape}")
        self._check_domain(label)
        self._fn = None
        self._fn_map: dict[int, ca.Function] = {}

    # -- validation -----------------------------------------------------------------------------
    def _check_domain(self, label: str) -> None:
        dom = self.domain
        if not dom.variables:
            raise ClaimError(f"{label}: empty domain: no variables")
        names = [v.name for v in dom.variables]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ClaimError(f"{label}: domain variables named twice: {sorted(dup)}")
        for v in dom.variables:
            if not (np.all(np.isfinite(v.lo)) and np.all(np.isfinite(v.hi))):
                raise ClaimError(f"{label}: variable '{v.name}' needs finite bounds")
            bad = np.nonzero(v.lo > v.hi)[0]
            if bad.size:
                i = int(bad[0])
                raise ClaimError(
                    f"{label}: empty domain: variable '{v.name}'[{i}] has lo = {v.lo[i]:g} > hi = {v.hi[i]:g}"
                )
            if v.log and np.any(v.lo <= 0):
                raise ClaimError(f"{label}: variable '{v.name}' is log-uniform but its lower bound is not > 0")
            tl, th = v.typical_bounds()
            if np.any(tl > th):
                raise ClaimError(f"{label}: empty domain: variable '{v.name}' has an empty typical box")
        for s in dom.shells:
            for k in s.bands:
                if k not in names:
                    raise ClaimError(f"{label}: shell '{s.name}' names unknown variable '{k}'")
        for p in dom.pins:
            for k in p.values:
                if k not in names:
                    raise ClaimError(f"{label}: pin '{p.name}' names unknown variable '{k}'")
        x = dom.x
        allowed = {str(s) for s in ca.symvar(x)}
        exprs = [dom.apply(self.raw_lhs), dom.apply(self.raw_rhs)]
        if self.raw_scale is not None:
            exprs.append(dom.apply(self.raw_scale))
        exprs += [dom.apply(a) for a in dom.assume]
        free = set()
        for e in exprs:
            for s in ca.symvar(e):
                if str(s) not in allowed:
                    free.add(str(s))
        if free:
            raise ClaimError(
                f"{label}: after the domain's substitution the sides still depend on symbols that are not domain "
                f"variables: {sorted(free)[:8]}"
            )
        self._lhs, self._rhs = exprs[0], exprs[1]
        self._scale = exprs[2] if self.raw_scale is not None else None
        self._assume = exprs[3 if self.raw_scale is not None else 2:]
        if self.along is not None:
            for v in dom.variables:
                if v.at_state is None and v.name not in self.along.fixed:
                    raise ClaimError(
                        f"{label}: the trajectory check needs a value for variable '{v.name}' "
                        f"(give it at_state or Along.fixed['{v.name}'])"
                    )

    # -- compiled evaluation ----------------------------------------------------------------------
    @property
    def n_out(self) -> int:
        return int(self.shape[0] * self.shape[1])

    def function(self) -> ca.Function:
        """``sblf_verify_<id>(x) -> (lhs, rhs, scale, assume)``, sides flattened column-major."""
        if self._fn is None:
            x = self.domain.x
            lhs, rhs = ca.vec(self._lhs), ca.vec(self._rhs)
            if self._scale is None:
                scale = ca.fabs(lhs) + ca.fabs(rhs)
            else:
                sc = ca.vec(self._scale)
                scale = sc if sc.numel() == lhs.numel() else ca.repmat(sc, lhs.numel(), 1)
            assume = ca.vertcat(*[ca.vec(a) for a in self._assume]) if self._assume else ca.SX.zeros(0, 1)
            self._fn = ca.Function(
                f"sblf_verify_{_safe(self.id)}_{self.variant}", [x], [lhs, rhs, scale, assume],
                ["x"], ["lhs", "rhs", "scale", "assume"],
            )
        return self._fn

    def evaluate(self, X: np.ndarray, threads: int = 2) -> dict[str, np.ndarray]:
        """Evaluate at the columns of X (n_x x N): lhs, rhs, scale (n_out x N), assume (n_g x N).

        One ``Function.map`` per claim (fixed chunk, the last one padded), threads across the chunk.
        """
        f = self.function()
        N = X.shape[1]
        if N == 0:
            return {k: np.zeros((n, 0)) for k, n in zip(("lhs", "rhs", "scale", "assume"),
                                                        (self.n_out, self.n_out, self.n_out, f.size1_out(3)))}
        chunk = 4096 if f.n_instructions() < 5000 else 256
        if N == 1:
            res = f(X)
            return {k: np.asarray(r, dtype=float).reshape(-1, 1) for k, r in zip(("lhs", "rhs", "scale", "assume"), res)}
        n = min(chunk, N)
        if n not in self._fn_map:
            self._fn_map[n] = f.map(n, "thread", threads)
        fm = self._fn_map[n]
        outs = {k: [] for k in ("lhs", "rhs", "scale", "assume")}
        for start in range(0, N, n):
            Xc = X[:, start : start + n]
            m = Xc.shape[1]
            if m < n:
                Xc = np.hstack([Xc, np.repeat(Xc[:, -1:], n - m, axis=1)])
            res = fm(Xc)
            for k, r in zip(outs, res):
                outs[k].append(np.asarray(r, dtype=float).reshape(-1, n)[:, :m])
        return {k: np.concatenate(v, axis=1) for k, v in outs.items()}

    def residual(self, ev: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(signed residual r, violation, tolerance); violation > tolerance (or non-finite) is a failure."""
        r = ev["lhs"] - ev["rhs"]
        if self.sense == ">=":
            r = -r
        tol = self.atol + self.rtol * np.abs(ev["scale"])
        viol = np.abs(r) if self.kind == "identity" else r
        bad = ~(np.isfinite(ev["lhs"]) & np.isfinite(ev["rhs"]))
        viol = np.where(bad, np.inf, viol)
        return r, viol, tol

    def label(self) -> str:
        return f"{self.id} ({self.variant})"


def _safe(s: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in s)


def barrier_measure(result, prep) -> dict:
    """Trajectory measure for a constraint claim: max over t and i of |z1_i(t)|/Nb_i (claim: < 1).

    Decided by the run's verdict (sblf_tools.verdict), never by a fixed-step crossing alone: a fixed-step
    stop is re-examined by the reference integrator, and ``lhs`` is the closest approach of the solution
    that decides (1 - min gap). ``info["class"]`` is the verdict class; ``unresolved`` runs decide nothing.
    """
    verdict = result.extra.get("verdict", {})
    gaps = [g for g in verdict.get("min_gap", []) if g is not None]
    worst = 1.0 - min(gaps) if gaps else float("inf")
    cls = verdict.get("class")
    if cls in ("diverged", "nonfinite"):
        worst = float("inf")
    info = {
        "class": cls,
        "fixed_step_artefact": verdict.get("fixed_step_artefact"),
        "axis": verdict.get("axis"),
        "t": verdict.get("t"),
        "min_gap": verdict.get("min_gap"),
        "min_gap_t": verdict.get("min_gap_t"),
        "peak_abs_tau": verdict.get("peak_abs_tau"),
        "integrator": verdict.get("integrator"),
        "status": result.status,
        "message": result.message,
        "first_violation_t": verdict.get("t") if cls == "crossed" else None,
        "max_ratio": result.metrics.get("max_ratio"),
        "max_abs_tau": result.metrics.get("max_abs_tau"),
    }
    if "fixed_step" in verdict:
        info["fixed_step"] = {k: verdict["fixed_step"].get(k) for k in ("class", "axis", "t")}
    recheck = result.extra.get("recheck")
    if recheck:
        info["reference_stop"] = recheck.get("stop")
        info["reference_message"] = recheck.get("message")
    return {"lhs": worst, "rhs": 1.0, "info": info, "class": cls}


class TrajectoryClaim:
    """A claim about closed-loop solutions: ``measure(result, prep)`` returns ``lhs``, ``rhs`` (strict ``<``).

    Sampled over initial conditions: ``initial`` is a Domain whose point maps to ``(eta0, v0)`` through
    ``initial_state(point) -> (eta0, v0)``; ``pins`` give exact initial conditions (e.g. the paper's).
    Each sample is one simulation with the package's simulator (``sblf_tools.run``, CasADi backend).
    ``refine``: for the decisive counterexample the run is repeated with ``dt / r`` for each ``r``.
    """

    kind = "inequality"

    def __init__(
        self,
        id: str,
        statement: str,
        design,
        scenario: Scenario,
        initial: Domain,
        initial_state: Callable[[dict], tuple],
        measure: Callable = barrier_measure,
        variant: str = "printed",
        horizon: float = 2.0,
        samples: int = 4,
        refine: Sequence[int] = (4,),
        title: str = "",
        notes: str = "",
        source: str = "",
        strict: bool = True,
        integrator: str = "fixed",
    ):
        label = f"claim '{id}' ({variant})"
        if integrator not in ("fixed", "reference"):
            raise ClaimError(f"{label}: integrator must be 'fixed' or 'reference', got {integrator!r}")
        self.integrator = integrator
        if variant not in VARIANTS:
            raise ClaimError(f"{label}: variant must be one of {', '.join(VARIANTS)}")
        if not isinstance(initial, Domain) or not initial.variables:
            raise ClaimError(f"{label}: empty domain: no initial-condition variables")
        for v in initial.variables:
            if np.any(v.lo > v.hi):
                raise ClaimError(f"{label}: empty domain: variable '{v.name}' has lo > hi")
        self.id, self.statement, self.variant = id, statement, variant
        self.design, self.scenario, self.initial = design, scenario, initial
        self.initial_state, self.measure = initial_state, measure
        self.horizon, self.samples, self.refine = float(horizon), int(samples), tuple(refine)
        self.title, self.notes, self.source, self.strict = title, notes, source, strict
        self.shape = (1, 1)
        self.rtol, self.atol = 0.0, 0.0

    def label(self) -> str:
        return f"{self.id} ({self.variant})"


# ----------------------------------------------------------------------------------------------------
# Settings and context
# ----------------------------------------------------------------------------------------------------


@dataclass
class Settings:
    """Verifier settings (written to verification.json under config.verify)."""

    samples_log2: int = 12  # main Sobol set: 2**12 points
    shell_log2: int = 10  # each shell: 2**10 points
    pin_n: int = 256  # per pin and base group
    starts: int = 8  # optimizer starts per claim
    max_iter: int = 150
    seed: int = 0
    threads: int = 2
    trajectory: bool = True
    horizon: float = 2.0  # s, trajectory-check horizon
    ic_samples: int = 4  # initial conditions per trajectory claim (plus pins)
    perturb: float = 1e-7  # relative size of the isolation test around a counterexample
    exact_hessian_max_vars: int = 60
    big_claim_vars: int = 500  # claims with more variables (the NN weights) are costlier per point:
    big_samples_log2: int = 9  # ... they use 2**9 main points,
    big_shell_log2: int = 7  # 2**7 per shell,
    big_pin_n: int = 32  # 32 per pin and base group,
    big_starts: int = 4  # and 4 optimizer starts (limited-memory Hessian)

    def asdict(self) -> dict:
        return dataclasses.asdict(self)


class Context:
    """What a claims module receives: the scenario and cached designs/closed loops built from it."""

    def __init__(self, user_config: Mapping | None = None, settings: Settings | None = None):
        self.config, self.scenario = resolve(user_config)
        self.settings = settings or Settings()
        self._designs: dict = {}
        self.trajectories: dict = {}

    def scenario_with(self, **changes) -> Scenario:
        """The scenario with some fields replaced (e.g. ``pinv_mode="exact"``)."""
        return dataclasses.replace(self.scenario, **changes) if changes else self.scenario

    def design(self, law: str, variant: str, **scenario_changes):
        """``build_design(scenario, law, variant)``, cached (same object, same symbols, one simulation)."""
        from .backstepping import build_design

        key = (law, variant, tuple(sorted(scenario_changes.items())))
        if key not in self._designs:
            sc = self.scenario_with(**scenario_changes)
            self._designs[key] = (build_design(sc, law, variant), sc)
        return self._designs[key][0]

    def design_scenario(self, design) -> Scenario:
        for d, sc in self._designs.values():
            if d is design:
                return sc
        return self.scenario


def tracking_domain(
    design,
    *,
    z2_typical: float = 5.0,
    z2_max: float = 100.0,
    t_range: tuple = (0.0, 20.0 * math.pi),
    gap: float = 1e-6,
    w_typical: float = 1.0,
    w_max: float = 10.0,
    z1_box: Sequence | None = None,
    shells: bool = True,
    pins: bool = True,
    name: str = "",
) -> Domain:
    """The domain of a design's claims in tracking-error coordinates (z1, z2, t[, W_hat]).

    The state is reached through the change of variables of Step 1: ``v = z2 + alpha1(t, eta)``, then
    ``eta = z1 + eta_d(t)``, so every sample is a valid state with the given errors. For barrier laws
    ``z1`` ranges over the open barrier box ``|z1_i| < Nb_i`` (closed at relative ``gap``). ``t`` spans the
    common period of eq. (35), 20 pi s. Shells: next to the barrier (gap 1e-6 ... 1e-2, any axes),
    ``z2`` next to 0 (1e-12 ... 1e-3), both at once, large ``z2`` (up to ``z2_max``). Pins: ``z2 = 0``
    and ``z1 = 0`` exactly.
    """
    Nb = np.asarray(design.Nb, dtype=float)
    box = Nb if z1_box is None else np.asarray(z1_box, dtype=float)
    z1 = Var.new("z1", 3, -box, box, gap=gap if design.is_barrier and z1_box is None else 0.0,
                 at_state=design.z1, unit="m, m, rad")
    z2 = Var.new("z2", 3, -z2_max, z2_max, typical=(-z2_typical, z2_typical), at_state=design.z2,
                 unit="m/s, m/s, rad/s")
    t = Var.of(design.t, t_range[0], t_range[1], name="t", at_state=design.t, unit="s")
    variables = [z1, z2, t]
    if design.W.shape[0] > 0:
        variables.append(Var.of(design.W, -w_max, w_max, name="W_hat", typical=(-w_typical, w_typical),
                                at_state=design.W))
    alpha1_eta = design.alpha1
    substitute = [(design.v, z2.symbol + alpha1_eta), (design.eta, z1.symbol + design.reference.eta_d)]
    sh, pn = [], []
    if shells:
        sh = [
            Shell("barrier", {"z1": near_bound((max(gap, 1e-12), 1e-2))}),
            Shell("z2~0", {"z2": near_zero((1e-12, 1e-3))}),
            Shell("barrier&z2~0", {"z1": near_bound((max(gap, 1e-12), 1e-2)), "z2": near_zero((1e-12, 1e-3))}),
            Shell("large z2", {"z2": magnitude_band(z2_typical, z2_max)}),
        ]
    if pins:
        pn = [Pin("z2=0", {"z2": 0.0}), Pin("z1=0", {"z1": 0.0})]
    return Domain(variables, substitute=substitute, shells=sh, pins=pn, name=name or f"{design.law}/{design.variant}",
                  description="tracking errors z1 = eta - eta_d, z2 = v - alpha1 and time t")


def time_derivative(expr, design, v_dot=None, W_dot=None) -> ca.SX:
    """d/dt of ``expr(t, eta, v, W)`` along eta_dot = J(eta) v (eq. (1)), v_dot and W_dot given (chain rule, AD).

    ``v_dot`` may be any expression (e.g. a free acceleration, or ``vessel.v_dot(tau)``); omitted terms
    are taken as zero (an expression that does not depend on v or W).
    """
    e = ca.SX(expr)
    out = ca.jacobian(e, design.eta) @ design.vessel.eta_dot() + ca.jacobian(e, design.t)
    if v_dot is not None:
        out = out + ca.jacobian(e, design.v) @ ca.SX(v_dot)
    if W_dot is not None and design.W.shape[0] > 0:
        out = out + ca.jacobian(e, design.W) @ ca.SX(W_dot)
    return out


def derivative_magnitude(expr, design, v_dot=None, W_dot=None) -> ca.SX:
    """Magnitude of the chain-rule sum of :func:`time_derivative` (``|grad| . |rate|`` termwise): the scale
    below which rounding of the cancelling terms cannot be told from a genuine residual."""
    e = ca.SX(expr)
    out = ca.fabs(ca.jacobian(e, design.eta)) @ ca.fabs(design.vessel.eta_dot()) + ca.fabs(ca.jacobian(e, design.t))
    if v_dot is not None:
        out = out + ca.fabs(ca.jacobian(e, design.v)) @ ca.fabs(ca.SX(v_dot))
    if W_dot is not None and design.W.shape[0] > 0:
        out = out + ca.fabs(ca.jacobian(e, design.W)) @ ca.fabs(ca.SX(W_dot))
    return out


def weight_blocks(design, vec) -> list:
    """Split a stacked weight vector like ``design.W`` into the per-output blocks W_1, W_2, W_3."""
    blocks, start = [], 0
    for n in design.rbf.nodes:
        blocks.append(vec[start : start + n])
        start += n
    return blocks


def augmented_v2(design, W_star, gamma) -> ca.SX:
    """V2 of eq. (23): V1 + z2^T M z2 / 2 + sum_i W~_i^T Gamma_i^-1 W~_i / 2, W~ = W_hat - W*, Gamma_i = gamma_i I."""
    Wt = weight_blocks(design, design.W - W_star)
    return design.V2 + 0.5 * sum(ca.dot(Wt[i], Wt[i]) / float(gamma[i]) for i in range(3))


def nn_error(design, W_star) -> ca.SX:
    """epsilon(Z) = f_model - W*^T S(Z): what the ideal weights miss of the unknown part (eq. (22))."""
    S = design.S
    blocks = weight_blocks(design, W_star)
    return design.f_model - ca.vertcat(*[ca.dot(blocks[j], S[: design.rbf.nodes[j]]) for j in range(3)])


# ----------------------------------------------------------------------------------------------------
# Sampling
# ----------------------------------------------------------------------------------------------------


def _main_values(var: Var, u: np.ndarray) -> np.ndarray:
    lo, hi = var.typical_bounds()
    if var.log:
        return np.exp(np.log(lo)[:, None] + (np.log(hi) - np.log(lo))[:, None] * u)
    return lo[:, None] + (hi - lo)[:, None] * u


def _band_values(var: Var, band: Band, u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    lo_c, hi_c = var.closed_bounds()
    sign = np.where(rng.random(u.shape) < 0.5, -1.0, 1.0)
    llo, lhi = math.log(band.lo), math.log(band.hi)
    m = np.exp(llo + (lhi - llo) * u)
    if band.kind == "gap":
        c = ((var.hi + var.lo) / 2)[:, None]
        h = ((var.hi - var.lo) / 2)[:, None]
        vals = c + sign * h * (1 - np.maximum(m, var.gap))
    elif band.kind == "magnitude":
        vals = sign * m
    else:
        raise ClaimError(f"band kind {band.kind!r}; valid: gap, magnitude")
    return np.clip(vals, lo_c[:, None], hi_c[:, None])


def _axes_mask(band: Band, n_comp: int, N: int, rng: np.random.Generator) -> np.ndarray:
    if band.axes == "all":
        return np.ones((n_comp, N), dtype=bool)
    if band.axes == "any":
        mask = rng.random((n_comp, N)) < 0.5
        none = ~mask.any(axis=0)
        mask[rng.integers(0, n_comp, size=N)[none], np.nonzero(none)[0]] = True
        return mask
    mask = np.zeros((n_comp, N), dtype=bool)
    mask[list(band.axes), :] = True
    return mask


def sample_domain(domain: Domain, settings: Settings, log2: int | None = None, seed_offset: int = 0) -> dict:
    """All sample groups: {"main": X, "shell:<name>": X, "pin:<name>": X} (columns are points)."""
    n_x = domain.size
    groups: dict[str, np.ndarray] = {}
    m_main = settings.samples_log2 if log2 is None else log2
    seed = settings.seed + 7919 * seed_offset

    def draw(m: int, s: int) -> np.ndarray:
        return qmc.Sobol(n_x, scramble=True, rng=np.random.default_rng(s)).random_base2(m).T

    def assemble(u: np.ndarray, bands: Mapping[str, Band], rng) -> np.ndarray:
        rows, i = [], 0
        for var in domain.variables:
            ui = u[i : i + var.size]
            vals = _main_values(var, ui)
            if var.name in bands:
                band = bands[var.name]
                mask = _axes_mask(band, var.size, u.shape[1], rng)
                vals = np.where(mask, _band_values(var, band, ui, rng), vals)
            rows.append(vals)
            i += var.size
        return np.vstack(rows)

    groups["main"] = assemble(draw(m_main, seed), {}, None)
    for k, sh in enumerate(domain.shells):
        m = sh.log2 if sh.log2 is not None else min(settings.shell_log2, m_main)
        rng = np.random.default_rng(seed + 101 + k)
        groups[f"shell:{sh.name}"] = assemble(draw(m, seed + 1 + k), sh.bands, rng)
    offsets = {}
    i = 0
    for var in domain.variables:
        offsets[var.name] = (i, var.size)
        i += var.size
    for p in domain.pins:
        base = p.base or tuple(groups)
        n = p.n or settings.pin_n
        cols = []
        for b in base:
            key = b if b in groups else f"shell:{b}"
            if key not in groups:
                continue
            cols.append(groups[key][:, :n].copy())
        X = np.hstack(cols) if cols else np.zeros((n_x, 0))
        for name, value in p.values.items():
            j, sz = offsets[name]
            X[j : j + sz, :] = _as_col(value, sz, f"pin '{p.name}' value of '{name}'")[:, None]
        groups[f"pin:{p.name}"] = X
    return groups


def _unpack(domain: Domain, x: np.ndarray) -> dict:
    out, i = {}, 0
    for var in domain.variables:
        vals = x[i : i + var.size]
        out[var.name] = [float(v) for v in vals] if var.size <= 12 else _summarise(vals)
        i += var.size
    return out


def _summarise(vals: np.ndarray) -> dict:
    return {"n": int(vals.size), "norm": float(np.linalg.norm(vals)), "min": float(vals.min()), "max": float(vals.max()),
            "first": [float(v) for v in vals[:4]]}


# ----------------------------------------------------------------------------------------------------
# Results
# ----------------------------------------------------------------------------------------------------


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass
class Worst:
    """The worst point of a method: largest violation relative to the tolerance."""

    rel: float = -np.inf  # violation / tolerance
    viol: float = -np.inf
    x: np.ndarray | None = None
    comp: int = 0
    lhs: float = float("nan")
    rhs: float = float("nan")
    tol: float = float("nan")
    group: str = ""

    def update(self, rel, viol, tol, lhs, rhs, X, group) -> None:
        if rel.size == 0:
            return
        flat = np.where(np.isnan(rel), np.inf, rel)
        k = np.unravel_index(int(np.argmax(flat)), flat.shape)
        if flat[k] > self.rel:
            self.rel, self.viol = float(flat[k]), float(viol[k])
            self.x, self.comp = X[:, k[1]].copy(), int(k[0])
            self.lhs, self.rhs, self.tol, self.group = float(lhs[k]), float(rhs[k]), float(tol[k]), group


@dataclass
class ClaimResult:
    claim: Any
    verdict: str
    worst_violation: float | None
    counterexample: dict | None
    samples: int
    optimizer_starts: int
    methods: list
    seconds: float
    decided_by: str
    margin: dict | None = None
    violation_set: str | None = None
    notes: list = field(default_factory=list)

    def asdict(self) -> dict:
        c = self.claim
        dom = getattr(c, "domain", None) or getattr(c, "initial", None)
        return {
            "id": c.id,
            "variant": c.variant,
            "kind": c.kind,
            "statement": c.statement,
            "verdict": self.verdict,
            "worst_violation": _f(self.worst_violation) if self.worst_violation is not None else None,
            "counterexample": self.counterexample,
            "samples": int(self.samples),
            "optimizer_starts": int(self.optimizer_starts),
            "methods": self.methods,
            "seconds": round(float(self.seconds), 3),
            "decided_by": self.decided_by,
            "title": c.title,
            "tolerance": {"rtol": c.rtol, "atol": c.atol,
                          "rule": "violation if residual > atol + rtol * scale; scale = "
                          + ("|lhs| + |rhs|" if getattr(c, "raw_scale", None) is None else "the claim's magnitude expression")}
            if isinstance(c, Claim) else {"rule": "strict: lhs < rhs along every simulated solution"},
            "smallest_margin": self.margin,
            "violation_set": self.violation_set,
            "domain": dom.describe() if dom is not None else [],
            "shape": list(c.shape),
            "notes": ([c.notes] if c.notes else []) + self.notes,
            "source": c.source,
        }


def _point_record(claim: Claim, w: Worst, method: str) -> dict:
    return {
        "point": _unpack(claim.domain, w.x),
        "component": w.comp,
        "lhs": _f(w.lhs),
        "rhs": _f(w.rhs),
        "violation": _f(w.viol),
        "tolerance": _f(w.tol),
        "relative": _f(w.rel),
        "method": method,
        "group": w.group,
    }


# ----------------------------------------------------------------------------------------------------
# Optimizer
# ----------------------------------------------------------------------------------------------------


def _build_solver(claim: Claim, settings: Settings, n_iter: int):
    dom = claim.domain
    x = dom.x
    n = x.shape[0]
    lhs, rhs = ca.vec(claim._lhs), ca.vec(claim._rhs)
    r = lhs - rhs if claim.sense == "<=" else rhs - lhs
    if claim._scale is None:
        scale = ca.sqrt(lhs**2 + rhs**2)  # smooth stand-in for |lhs| + |rhs| (same order)
    else:
        sc = ca.vec(claim._scale)
        scale = ca.sqrt(sc**2) if sc.numel() == lhs.numel() else ca.repmat(ca.sqrt(sc**2), lhs.numel(), 1)
    tol = claim.atol + claim.rtol * scale
    w = ca.SX.sym("w", lhs.numel())
    f = -ca.dot(w, r / tol)
    g = ca.vertcat(*[ca.vec(a) for a in claim._assume]) if claim._assume else ca.SX.zeros(0, 1)
    opts = dict(IPOPT_SILENT)
    opts.update({
        "ipopt.max_iter": n_iter,
        "ipopt.tol": 1e-9,
        "ipopt.bound_relax_factor": 0.0,
        "ipopt.honor_original_bounds": "yes",
        "ipopt.bound_push": 1e-10,
        "ipopt.bound_frac": 1e-10,
        "ipopt.mu_strategy": "adaptive",
        "ipopt.max_cpu_time": 10.0,
        "error_on_fail": False,
    })
    if n > settings.exact_hessian_max_vars:
        opts["ipopt.hessian_approximation"] = "limited-memory"
    solver = ca.nlpsol(f"sblf_verify_nlp_{_safe(claim.id)}_{claim.variant}", "ipopt", {"x": x, "p": w, "f": f, "g": g}, opts)
    return solver, g.shape[0]


def _pick_starts(rel_by_group: dict, X_by_group: dict, n_starts: int) -> list[tuple[np.ndarray, int, float, str]]:
    """The worst points over all groups (distinct), at least one from each group when possible."""
    cands = []
    for gname, rel in rel_by_group.items():
        if rel.size == 0:
            continue
        score = np.where(np.isnan(rel), -np.inf, rel)
        best_comp = np.argmax(score, axis=0)
        best = score[best_comp, np.arange(score.shape[1])]
        order = np.argsort(-best)[: max(n_starts, 1)]
        for rank, j in enumerate(order):
            if np.isfinite(best[j]):
                cands.append((rank, -best[j], X_by_group[gname][:, j], int(best_comp[j]), gname))
    cands.sort(key=lambda c: (c[0] > 0, c[1]))  # each group's best first, then by score
    picked, seen = [], []
    for rank, negscore, x, comp, gname in cands:
        if any(np.allclose(x, s, rtol=1e-9, atol=1e-12) for s in seen):
            continue
        picked.append((x, comp, -negscore, gname))
        seen.append(x)
        if len(picked) >= n_starts:
            break
    return picked


# ----------------------------------------------------------------------------------------------------
# Trajectories
# ----------------------------------------------------------------------------------------------------


class _RecordingBackend:
    """Wraps a backend and keeps every stored full state (the simulator keeps only eta, v, |W|)."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.k: list = []
        self.x: list = []

    def advance(self, k0, x0, n, dt, store_every, stop_on_barrier, limit):
        ch = self.inner.advance(k0, x0, n, dt, store_every, stop_on_barrier, limit)
        self.k.append(ch.k_store)
        self.x.append(ch.x_store)
        return ch


def _fast_backend() -> str:
    """The right-hand side for the reference integrator: compiled C where a compiler exists (~40x the VM)."""
    from .codegen import compiler_available

    return "c" if compiler_available() else "casadi"


def simulate_design(design, scenario: Scenario, horizon: float, eta0=None, v0=None, dt: float | None = None,
                    config: dict | None = None, cache: dict | None = None, store_all: bool = True,
                    integrator: str = "fixed"):
    """Simulate ``design``'s closed loop with the package's simulator (``run.run``, CasADi backend).

    Returns (result, prep, t, X) with every stored full state ``X`` (rows) at times ``t``.
    """
    from .closed_loop import build_closed_loop
    from .run import Prepared, run
    from .simulate import CasadiBackend

    dt = scenario.dt if dt is None else dt
    key = (id(design), float(horizon), float(dt), None if eta0 is None else tuple(np.round(eta0, 15)),
           None if v0 is None else tuple(np.round(v0, 15)), integrator)
    if cache is not None and key in cache:
        return cache[key]
    eta0 = scenario.eta0 if eta0 is None else np.asarray(eta0, float)
    v0 = scenario.v0 if v0 is None else np.asarray(v0, float)
    sc = dataclasses.replace(scenario, t_final=float(horizon), dt=float(dt), store_every=1, eta0=eta0, v0=v0)
    loop = build_closed_loop(design)
    prep = Prepared(config or {}, sc, design.law, design.variant, loop)
    if integrator == "reference":  # error-controlled solution; rows on the store grid, no full record
        sc = dataclasses.replace(sc, store_every=max(1, int(round(0.01 / sc.dt))))
        prep = Prepared(config or {}, sc, design.law, design.variant, loop)
        result, _ = run(prep, backend=_fast_backend(), integrator="reference")
        out = (result, prep, result.arrays["t"], None)
        if cache is not None:
            cache[key] = out
        return out
    backend = _RecordingBackend(CasadiBackend(loop, sc.method))
    result, _ = run(prep, backend=backend, recheck_backend=_fast_backend())
    x0 = prep.x0()
    ks = np.concatenate([np.array([0])] + [k for k in backend.k if len(k)])
    X = np.vstack([x0[None, :]] + [x for x in backend.x if len(x)])
    out = (result, prep, ks * sc.dt, X)
    if cache is not None:
        cache[key] = out
    return out


def _trajectory_check(claim: Claim, ctx: Context, settings: Settings) -> dict:
    al = claim.along
    t0 = time.perf_counter()
    horizon = al.horizon or settings.horizon
    result, prep, ts, X = simulate_design(al.design, al.scenario, horizon, config=ctx.config, cache=ctx.trajectories)
    d = al.design
    state_syms = [d.t, ca.vertcat(d.eta, d.v, d.W)]
    coords = []
    for var in claim.domain.variables:
        if var.at_state is not None:
            coords.append(ca.SX(var.at_state))
        else:
            coords.append(ca.SX(_as_col(al.fixed[var.name], var.size, f"{claim.label()} fixed '{var.name}'")))
    G = ca.Function("sblf_verify_coords", state_syms, [ca.vertcat(*coords)], ["t", "x"], ["coords"])
    n = X.shape[0]
    C = np.asarray(G.map(n, "thread", settings.threads)(ts[None, :], X.T), dtype=float)
    ok = np.isfinite(C).all(axis=0)
    ev = claim.evaluate(C, settings.threads)
    r, viol, tol = claim.residual(ev)
    feasible = np.ones(n, dtype=bool)
    if ev["assume"].shape[0]:
        feasible = (ev["assume"] >= 0).all(axis=0)
    # states outside an open bound (e.g. the step that crossed the barrier) are outside the domain of
    # definition of the sides: excluded, and counted
    inside = np.ones(n, dtype=bool)
    i = 0
    for var in claim.domain.variables:
        if var.gap > 0:
            c = C[i : i + var.size]
            inside &= ((c > var.lo[:, None]) & (c < var.hi[:, None])).all(axis=0)
        i += var.size
    finite = np.isfinite(ev["lhs"]).all(axis=0) & np.isfinite(ev["rhs"]).all(axis=0)
    use = ok & feasible & inside & finite
    rel = np.where(use[None, :], viol / tol, -np.inf)
    worst = Worst()
    worst.update(rel, viol, tol, ev["lhs"], ev["rhs"], C, "trajectory")
    info: dict = {
        "method": "trajectory",
        "law": d.law,
        "variant": d.variant,
        "points": int(use.sum()),
        "excluded": {"outside_open_bounds": int((~inside).sum()), "non_finite_sides": int((inside & ~finite).sum()),
                     "outside_assumptions": int((~feasible).sum())},
        "horizon_s": float(horizon),
        "dt_s": float(al.scenario.dt),
        "simulation": result.status,
        "simulation_message": result.message,
        "fixed": {k: (np.asarray(v).tolist() if np.asarray(v).size <= 6 else f"{np.asarray(v).size} values")
                  for k, v in al.fixed.items()},
        "worst_relative": _f(worst.rel),
        "worst_violation": _f(worst.viol),
        "found_violation": bool(worst.rel > 1.0),
    }
    if al.note:
        info["note"] = al.note
    if al.V is not None and claim.n_out == 1:
        Vexpr = claim.domain.apply(al.V)
        FV = ca.Function("sblf_verify_V", [claim.domain.x], [Vexpr])
        V = np.asarray(FV.map(n, "thread", settings.threads)(C), dtype=float).ravel()
        h = float(al.scenario.dt)
        lhs = ev["lhs"][0]
        idx = np.arange(2, n - 3)  # central differences with h and 2h; the last stored steps excluded
        if idx.size:
            Dh = (V[idx + 1] - V[idx - 1]) / (2 * h)
            D2h = (V[idx + 2] - V[idx - 2]) / (4 * h)
            good = np.isfinite(Dh) & np.isfinite(D2h) & np.isfinite(lhs[idx]) & use[idx]
            idx, Dh, D2h = idx[good], Dh[good], D2h[good]
            fd_tol = np.abs(Dh - D2h) + 1e-6 * (1 + np.abs(lhs[idx]))
            err = np.abs(lhs[idx] - Dh)
            q = err / fd_tol
            j = int(np.argmax(q)) if q.size else 0
            info["fd_check"] = {
                "what": "symbolic V_dot (the claim's lhs) vs central difference of V(t) along the stored states",
                "points": int(idx.size),
                "max_abs_error": _f(err.max()) if err.size else None,
                "max_error_over_allowance": _f(q.max()) if q.size else None,
                "allowance": "|D_h - D_2h| + 1e-6 (1 + |V_dot|) (Richardson estimate of the FD error)",
                "at_t": _f(ts[idx[j]]) if q.size else None,
                "consistent": bool(q.size == 0 or q.max() <= 1.0),
                "max_rel_error": _f(np.max(err / (1e-12 + np.abs(Dh) + np.abs(lhs[idx])))) if err.size else None,
            }
            # the claim with the finite difference in place of the symbolic lhs (independent of AD)
            rhs = ev["rhs"][0][idx]
            rfd = (Dh - rhs) if claim.sense == "<=" else (rhs - Dh)
            vfd = np.abs(rfd) if claim.kind == "identity" else rfd
            tfd = tol[0][idx] + fd_tol
            relfd = vfd / tfd
            if relfd.size:
                k = int(np.argmax(relfd))
                info["fd_claim"] = {"worst_relative": _f(relfd[k]), "worst_violation": _f(vfd[k]), "at_t": _f(ts[idx[k]]),
                                    "found_violation": bool(relfd[k] > 1.0)}
    info["seconds"] = round(time.perf_counter() - t0, 3)
    return {"info": info, "worst": worst}


# ----------------------------------------------------------------------------------------------------
# Verification of one claim
# ----------------------------------------------------------------------------------------------------


def _isolation(claim: Claim, w: Worst, settings: Settings, rng: np.random.Generator, k: int = 24) -> str:
    """'open' if the violation persists at random perturbations of relative size settings.perturb, else
    'isolated' (the violation lives on a set of measure zero, e.g. the pinned z2 = 0)."""
    dom = claim.domain
    lo = np.concatenate([v.closed_bounds()[0] for v in dom.variables])
    hi = np.concatenate([v.closed_bounds()[1] for v in dom.variables])
    width = np.maximum(hi - lo, 1e-300)
    P = w.x[:, None] + settings.perturb * width[:, None] * rng.uniform(-1, 1, size=(w.x.size, k))
    P = np.clip(P, lo[:, None], hi[:, None])
    ev = claim.evaluate(P, settings.threads)
    _, viol, tol = claim.residual(ev)
    feas = (ev["assume"] >= 0).all(axis=0) if ev["assume"].shape[0] else np.ones(k, dtype=bool)
    hit = ((viol / tol) > 1.0).any(axis=0) & feas
    frac = float(hit.mean()) if feas.any() else 0.0
    if frac == 0.0:
        return f"isolated: no violation at {k} random points within relative {settings.perturb:g} of the counterexample (a set of measure zero)"
    return f"open: {int(hit.sum())}/{k} random points within relative {settings.perturb:g} of the counterexample also violate it"


def verify_claim(claim, ctx: Context, settings: Settings | None = None, log: Callable[[str], None] | None = None) -> ClaimResult:
    """Run the three methods on ``claim`` and return its verdict."""
    settings = settings or ctx.settings
    if isinstance(claim, TrajectoryClaim):
        return _verify_trajectory_claim(claim, ctx, settings, log)
    t_start = time.perf_counter()
    dom = claim.domain
    big = claim.function().n_instructions() > 20000 and dom.size > settings.big_claim_vars
    if big:
        m = min(settings.big_samples_log2, settings.samples_log2) if claim.samples_log2 is None else claim.samples_log2
        sset = dataclasses.replace(settings, shell_log2=min(settings.big_shell_log2, m), pin_n=settings.big_pin_n)
    else:
        m = settings.samples_log2 if claim.samples_log2 is None else claim.samples_log2
        sset = dataclasses.replace(settings, shell_log2=min(settings.shell_log2, m))
    groups = sample_domain(dom, sset, log2=m, seed_offset=zlib.crc32(claim.id.encode()) % 1000)
    methods: list = []
    rel_by_group, X_by_group = {}, {}
    worst_all = Worst()
    margin_pt = None  # (margin, x, comp, group) smallest rhs - lhs for inequalities
    worst_sampling = {"main": Worst(), "shells": Worst(), "pinned": Worst()}
    n_samples, n_infeasible = 0, 0
    t0 = time.perf_counter()
    per_group = {}
    for gname, X in groups.items():
        if X.shape[1] == 0:
            continue
        ev = claim.evaluate(X, settings.threads)
        r, viol, tol = claim.residual(ev)
        feas = (ev["assume"] >= 0).all(axis=0) if ev["assume"].shape[0] else np.ones(X.shape[1], dtype=bool)
        n_infeasible += int((~feas).sum())
        Xf = X[:, feas]
        if gname == "main" and not feas.any():
            raise ClaimError(f"{claim.label()}: empty domain: none of the {X.shape[1]} main samples satisfies the "
                             f"domain's assumptions")
        if not feas.any():
            continue
        lhs, rhs, viol, tol = ev["lhs"][:, feas], ev["rhs"][:, feas], viol[:, feas], tol[:, feas]
        rel = viol / tol
        rel_by_group[gname], X_by_group[gname] = rel, Xf
        n_samples += Xf.shape[1]
        cat = "main" if gname == "main" else ("shells" if gname.startswith("shell:") else "pinned")
        worst_sampling[cat].update(rel, viol, tol, lhs, rhs, Xf, gname)
        worst_all.update(rel, viol, tol, lhs, rhs, Xf, gname)
        per_group[gname] = {"points": int(Xf.shape[1]), "worst_relative": _f(np.nanmax(np.where(np.isnan(rel), np.inf, rel))),
                            "violations": int(((rel > 1.0) | ~np.isfinite(rel)).any(axis=0).sum())}
        if claim.kind == "inequality":
            mar = -np.where(np.isfinite(viol), viol, -np.inf)
            k = np.unravel_index(int(np.argmin(mar)), mar.shape)
            if margin_pt is None or mar[k] < margin_pt[0]:
                margin_pt = (float(mar[k]), Xf[:, k[1]].copy(), int(k[0]), gname, float(tol[k]))
    t_sampling = time.perf_counter() - t0
    for cat in ("main", "shells", "pinned"):
        w = worst_sampling[cat]
        groups_cat = {g: v for g, v in per_group.items()
                      if (g == "main") == (cat == "main") and (g.startswith("shell:") if cat == "shells" else True)
                      and (g.startswith("pin:") if cat == "pinned" else True)}
        methods.append({
            "method": f"sampling:{cat}" if cat != "main" else "sampling:sobol",
            "points": int(sum(v["points"] for v in groups_cat.values())),
            "groups": groups_cat,
            "worst_relative": _f(w.rel) if w.x is not None else None,
            "worst_violation": _f(w.viol) if w.x is not None else None,
            "found_violation": bool(w.x is not None and w.rel > 1.0),
        })
    methods[0]["seconds"] = round(t_sampling, 3)
    if n_infeasible:
        methods[0]["outside_assumptions"] = n_infeasible

    # --- optimizer ---
    n_starts = claim.starts if claim.starts is not None else (min(settings.big_starts, settings.starts) if big else settings.starts)
    t0 = time.perf_counter()
    worst_opt = Worst()
    opt_fail_groups: set = set()
    opt_info = {"method": "optimizer", "solver": "ipopt (casadi nlpsol)", "starts": 0, "improved": 0, "statuses": {}}
    if n_starts > 0:
        try:
            solver, n_g = _build_solver(claim, settings, settings.max_iter if not big else 60)
        except Exception as exc:  # noqa: BLE001 - report, do not abort the run
            solver, n_g = None, 0
            opt_info["error"] = f"could not build the NLP: {exc}"
        if solver is not None:
            lo = np.concatenate([v.closed_bounds()[0] for v in dom.variables])
            hi = np.concatenate([v.closed_bounds()[1] for v in dom.variables])
            starts = _pick_starts(rel_by_group, X_by_group, n_starts)
            opt_info["hessian"] = "exact" if dom.size <= settings.exact_hessian_max_vars else "limited-memory"
            for x0, comp, rel0, gname in starts:
                wv = np.zeros(claim.n_out)
                if claim.kind == "identity":
                    ev0 = claim.evaluate(x0[:, None], 1)
                    r0, _, _ = claim.residual(ev0)
                    wv[comp] = 1.0 if r0[comp, 0] >= 0 else -1.0
                else:
                    wv[comp] = 1.0
                try:
                    sol = solver(x0=np.clip(x0, lo, hi), p=wv, lbx=lo, ubx=hi, lbg=np.zeros(n_g), ubg=np.full(n_g, np.inf))
                    xs = np.clip(np.asarray(sol["x"], dtype=float).ravel(), lo, hi)
                    status = solver.stats().get("return_status", "?")
                except Exception as exc:  # noqa: BLE001
                    status = f"error: {type(exc).__name__}"
                    xs = x0
                if not np.all(np.isfinite(xs)):
                    xs = x0
                opt_info["statuses"][status] = opt_info["statuses"].get(status, 0) + 1
                opt_info["starts"] += 1
                ev = claim.evaluate(xs[:, None], 1)
                r, viol, tol = claim.residual(ev)
                if ev["assume"].shape[0] and not (ev["assume"] >= -1e-12).all():
                    continue
                rel = viol / tol
                relmax = np.nanmax(np.where(np.isnan(rel), np.inf, rel))
                if relmax > rel0 * (1 + 1e-12) + 1e-12:
                    opt_info["improved"] += 1
                if relmax > 1.0:
                    opt_fail_groups.add(gname)
                worst_opt.update(rel, viol, tol, ev["lhs"], ev["rhs"], xs[:, None], f"optimizer from {gname}")
                if claim.kind == "inequality":
                    mar = -np.where(np.isfinite(viol), viol, -np.inf)
                    k = np.unravel_index(int(np.argmin(mar)), mar.shape)
                    if margin_pt is None or mar[k] < margin_pt[0]:
                        margin_pt = (float(mar[k]), xs.copy(), int(k[0]), f"optimizer from {gname}", float(tol[k]))
    opt_info["worst_relative"] = _f(worst_opt.rel) if worst_opt.x is not None else None
    opt_info["worst_violation"] = _f(worst_opt.viol) if worst_opt.x is not None else None
    opt_info["found_violation"] = bool(worst_opt.x is not None and worst_opt.rel > 1.0)
    opt_info["seconds"] = round(time.perf_counter() - t0, 3)
    methods.append(opt_info)

    # --- trajectory ---
    worst_traj = None
    if claim.along is not None and settings.trajectory:
        try:
            tr = _trajectory_check(claim, ctx, settings)
            methods.append(tr["info"])
            worst_traj = tr["worst"]
        except Exception as exc:  # noqa: BLE001
            methods.append({"method": "trajectory", "error": f"{type(exc).__name__}: {exc}"})
    elif claim.along is None:
        methods.append({"method": "trajectory", "ran": False, "reason": "not a closed-loop claim (no Along given)"})
    else:
        methods.append({"method": "trajectory", "ran": False, "reason": "disabled (--no-trajectory)"})

    # --- verdict ---
    candidates = [("sampling:sobol", worst_sampling["main"]), ("sampling:shells", worst_sampling["shells"]),
                  ("sampling:pinned", worst_sampling["pinned"]), ("optimizer", worst_opt)]
    if worst_traj is not None:
        candidates.append(("trajectory", worst_traj))
    fails = [(name, w) for name, w in candidates if w.x is not None and w.rel > 1.0]
    notes = []
    traj_fd = next((mm.get("fd_claim") for mm in methods if mm.get("method") == "trajectory" and "fd_claim" in mm), None)
    fd_chk = next((mm.get("fd_check") for mm in methods if mm.get("method") == "trajectory" and "fd_check" in mm), None)
    if fd_chk is not None and not fd_chk["consistent"]:
        notes.append("WARNING: along the trajectory the symbolic V_dot disagrees with the finite difference of V "
                     f"(max error/allowance {fd_chk['max_error_over_allowance']}); the claim's lhs may be mis-built")
    if traj_fd is not None and traj_fd["found_violation"] and not fails:
        notes.append("the finite-difference form of the trajectory check shows a violation the symbolic evaluation "
                     "does not (see methods)")
    violation_set = None
    margin = None
    if fails:
        # the method that decided: the first in the order sampling, shells, pins, optimizer, trajectory;
        # its worst point is the counterexample, the largest violation found by any method is also kept
        decided, w = fails[0]
        name_all, w_all = max(fails, key=lambda nw: nw[1].rel)
        verdict = "fails"
        cex = _point_record(claim, w, decided)
        if w_all is not w:
            cex["largest"] = _point_record(claim, w_all, name_all)
        violation_set = _isolation(claim, w, settings, np.random.default_rng(settings.seed + 5))
        only_pins = all(n in ("sampling:pinned", "optimizer") for n, _ in fails) and all(
            g.startswith("pin:") for g in opt_fail_groups)
        if only_pins:
            violation_set = "found at pinned points only (and optimizer runs started there); " + violation_set
        cex["violation_set"] = violation_set
        cex["found_by"] = [n for n, _ in fails]
        worst_violation = w_all.viol
    else:
        verdict = "holds"
        decided = "all methods (no violation)"
        cex = None
        best = max((w for _, w in candidates if w.x is not None), key=lambda w: w.rel, default=Worst())
        worst_violation = best.viol if best.x is not None else None
        if claim.kind == "inequality" and margin_pt is not None:
            mval, mx, mc, mg, mt = margin_pt
            margin = {"value": _f(mval), "tolerance_there": _f(mt), "component": mc, "where": _unpack(dom, mx), "group": mg}
        elif best.x is not None:
            margin = {"largest_abs_residual": _f(best.viol), "tolerance_there": _f(best.tol),
                      "relative_to_tolerance": _f(best.rel), "component": best.comp,
                      "where": _unpack(dom, best.x), "group": best.group}
    res = ClaimResult(
        claim=claim,
        verdict=verdict,
        worst_violation=worst_violation,
        counterexample=cex,
        samples=n_samples,
        optimizer_starts=opt_info["starts"],
        methods=methods,
        seconds=time.perf_counter() - t_start,
        decided_by=decided,
        margin=margin,
        violation_set=violation_set,
        notes=notes,
    )
    if log:
        log(_one_line(res))
    return res


def _verify_trajectory_claim(claim: TrajectoryClaim, ctx: Context, settings: Settings, log) -> ClaimResult:
    t_start = time.perf_counter()
    dom = claim.initial
    m = max(0, int(math.ceil(math.log2(max(1, settings.ic_samples if claim.samples is None else claim.samples)))))
    n_main = settings.ic_samples if claim.samples is None else claim.samples
    groups = sample_domain(dom, dataclasses.replace(settings, shell_log2=m, pin_n=1), log2=m, seed_offset=17)
    points: list[tuple[str, np.ndarray]] = []
    for gname, X in groups.items():
        take = X.shape[1] if gname.startswith("pin:") else (n_main if gname == "main" else max(1, n_main // 2))
        for j in range(min(take, X.shape[1])):
            points.append((gname, X[:, j]))
    points.sort(key=lambda p: not p[0].startswith("pin:"))  # pinned (e.g. the paper's) first
    uniq: list = []
    for g, x in points:
        if not any(np.array_equal(x, y) for _, y in uniq):
            uniq.append((g, x))
    points = uniq
    runs = []
    worst = None
    for gname, x in points:
        pt = {v.name: x[i : i + v.size] for v, i in zip(dom.variables, np.cumsum([0] + [v.size for v in dom.variables]))}
        eta0, v0 = claim.initial_state(pt)
        t0 = time.perf_counter()
        result, prep, _, _ = simulate_design(claim.design, claim.scenario, claim.horizon, eta0=eta0, v0=v0,
                                             config=ctx.config, cache=ctx.trajectories, integrator=claim.integrator)
        meas = claim.measure(result, prep)
        viol = meas["lhs"] - meas["rhs"]
        cls = meas.get("class")
        if cls is not None:  # decided by the verdict class (re-checked), not by a fixed-step number
            failed = cls in ("crossed", "diverged", "nonfinite")
        else:
            failed = viol >= 0 if claim.strict else viol > 0
        rec = {"group": gname, "class": cls, "initial": {k: [float(a) for a in np.ravel(v)] for k, v in pt.items()},
               "eta0": [float(a) for a in eta0], "v0": [float(a) for a in v0], "lhs": _f(meas["lhs"]),
               "rhs": _f(meas["rhs"]), "violation": _f(viol), "fails": bool(failed), "info": meas.get("info", {}),
               "seconds": round(time.perf_counter() - t0, 3)}
        runs.append(rec)
        # decisive run: the first failing one (pins first, e.g. the paper's initial condition); else the closest
        if worst is None or (failed and not worst["fails"]) or (not failed and not worst["fails"] and viol > worst["violation_raw"]):
            worst = dict(rec, violation_raw=viol, point=pt, eta0_arr=eta0, v0_arr=v0)
    max_viol = max((r["violation"] for r in runs if r["violation"] is not None), default=None)
    refine = []
    if worst is not None and worst["fails"]:
        t_cross = worst["info"].get("first_violation_t") or claim.horizon
        for r in claim.refine:
            dt = claim.scenario.dt / r
            t0 = time.perf_counter()
            result, prep, _, _ = simulate_design(claim.design, claim.scenario, min(claim.horizon, 1.05 * t_cross + 10 * claim.scenario.dt),
                                                 eta0=worst["eta0_arr"], v0=worst["v0_arr"], dt=dt, config=ctx.config,
                                                 cache=ctx.trajectories)
            meas = claim.measure(result, prep)
            refine.append({"dt_s": dt, "lhs": _f(meas["lhs"]), "first_violation_t": meas["info"].get("first_violation_t"),
                           "info": meas.get("info", {}), "seconds": round(time.perf_counter() - t0, 3)})
    n_fail = sum(r["fails"] for r in runs)
    n_unresolved = sum(r.get("class") == "unresolved" for r in runs)
    if n_fail:
        ts = [r["info"].get("first_violation_t") for r in runs if r["fails"]]
        ts = [t for t in ts if t is not None]
    methods = [
        {"method": "sampling:sobol", "what": "initial conditions (Sobol over the domain, shells, pins); one simulation each",
         "points": len(runs), "violations": n_fail, "unresolved": n_unresolved, "runs": runs,
         "earliest_crossing_t": (min(ts) if n_fail and ts else None)},
        {"method": "optimizer", "ran": False,
         "reason": "maximising over initial conditions needs a derivative through a full closed-loop simulation "
                   "(1542 states for the NN law); out of the time budget -- the worst sampled run is reported instead"},
        {"method": "trajectory", "what": "package simulator (sblf_tools.run, CasADi backend, fixed step; every run "
                                         "that stops re-checked by the error-controlled reference integrator)",
         "horizon_s": claim.horizon, "dt_s": claim.scenario.dt, "refinement": refine},
    ]
    if worst is not None and worst["fails"]:
        verdict = "fails"
        cex = {"point": {k: [float(a) for a in np.ravel(v)] for k, v in worst["point"].items()},
               "eta0": worst["eta0"], "v0": worst["v0"], "lhs": worst["lhs"], "rhs": worst["rhs"],
               "violation": worst["violation"], "method": "trajectory", "group": worst["group"], "info": worst["info"],
               "refinement": refine}
        decided = "trajectory"
    elif n_unresolved:
        verdict, cex = "undecided", None
        decided = (f"trajectory: {n_unresolved} of {len(runs)} runs end in an integration breakdown (unresolved), "
                   f"none crosses")
    else:
        verdict, cex, decided = "holds", None, "trajectory (all sampled initial conditions)"
    margin = None
    if worst is not None and verdict == "holds":
        margin = {"value": _f(-worst["violation_raw"]), "where": worst["initial"], "group": worst["group"]}
    res = ClaimResult(claim=claim, verdict=verdict, worst_violation=max_viol,
                      counterexample=cex, samples=len(runs), optimizer_starts=0, methods=methods,
                      seconds=time.perf_counter() - t_start, decided_by=decided, margin=margin,
                      violation_set=None, notes=_trajectory_notes(claim, worst, refine))
    if log:
        log(_one_line(res))
    return res


def _trajectory_notes(claim, worst, refine) -> list:
    if worst is None or not worst["fails"]:
        return []
    info = worst["info"]
    notes = [f"the decisive run (first failing; pinned initial conditions first) ends {info.get('class')}: "
             f"{info.get('reference_message') or info.get('message', '')}"]
    if refine:
        ts = [info.get("first_violation_t")] + [r.get("first_violation_t") for r in refine]
        dts = [claim.scenario.dt] + [r["dt_s"] for r in refine]
        notes.append("crossing time vs step: " + ", ".join(f"dt = {d:g} s: t = {t}" for d, t in zip(dts, ts)))
    if "max_V2_inside" in info:
        v2max = info["max_V2_inside"]
        gap = float(np.min(claim.design.Nb)) * math.exp(-2 * v2max) / 2
        notes.append(
            f"V2 = V1 + z2^T M z2 / 2 stays bounded up to the crossing (max {v2max:.4g}, last inside "
            f"{info.get('V2_last_inside', float('nan')):.4g}; V1 last inside {info.get('V1_last_inside', float('nan')):.4g}). "
            f"A bounded V2 keeps the exact solution at a gap >= ~Nb e^(-2 V2) ~ {gap:.2g} from the barrier, held by a "
            f"control that grows like 1/gap; no fixed-step double-precision realisation resolves that, so the "
            f"crossing is what every implementation of the law does, while the exact-arithmetic solution is not "
            f"shown to cross"
        )
    return notes


def _one_line(res: ClaimResult) -> str:
    c = res.claim
    w = res.worst_violation
    ws = "n/a" if w is None else f"{w:.3g}"
    return f"  {c.id:<16s} {c.variant:<9s} {res.verdict:<5s}  worst {ws:>10s}  by {res.decided_by:<24s} {res.seconds:6.2f} s"


def preflight(claim, settings: Settings) -> None:
    """Refuse a claim before the long work: it must compile and its domain must contain points
    (2**8 main samples, at least one satisfying the assumptions)."""
    if not isinstance(claim, Claim):
        return
    try:
        f = claim.function()
    except Exception as exc:  # noqa: BLE001
        raise ClaimError(f"{claim.label()}: cannot be compiled: {exc}") from None
    if claim.domain.assume:
        X = sample_domain(claim.domain.with_(shells=[], pins=[]), settings, log2=8)["main"]
        ev = claim.evaluate(X, settings.threads)
        if not (ev["assume"] >= 0).all(axis=0).any():
            raise ClaimError(f"{claim.label()}: empty domain: none of {X.shape[1]} samples satisfies the domain's "
                             f"assumptions")
    del f


def verify_claims(claims: Sequence, ctx: Context, log=None) -> list[ClaimResult]:
    return [verify_claim(c, ctx, ctx.settings, log) for c in claims]


# ----------------------------------------------------------------------------------------------------
# Claims files
# ----------------------------------------------------------------------------------------------------


def default_claims_dir() -> Path:
    """``derivations/`` next to the package (editable installs)."""
    import sblf_tools

    return Path(sblf_tools.__file__).resolve().parent.parent / "derivations"


def default_claim_files() -> list[Path]:
    d = default_claims_dir()
    if not d.is_dir():
        raise ClaimsFileError(f"default claims directory not found: {d} (install with `pip install -e .`)")
    order = ["step1.py", "step2.py", "adaptive.py", "bounds.py", "theorem.py"]
    files = [d / f for f in order if (d / f).exists()]
    files += sorted(p for p in d.glob("*.py") if p.name not in order and not p.name.startswith("_"))
    return files


def load_claims_file(path, ctx: Context) -> list:
    """Import ``path`` as a module and collect its claims (``claims(ctx)`` or ``CLAIMS``)."""
    path = Path(path)
    if not path.is_file():
        raise ClaimsFileError(f"claims file not found: {path}")
    name = f"sblf_claims_{_safe(path.stem)}_{zlib.crc32(str(path.resolve()).encode())}"
    spec = importlib.util.spec_from_file_location(name, str(path))
    if spec is None or spec.loader is None:
        raise ClaimsFileError(f"claims file {path}: cannot be imported as a Python module")
    module = importlib.util.module_from_spec(spec)
    try:
        source = path.read_text()
        compile(source, str(path), "exec")
    except SyntaxError as exc:
        raise ClaimsFileError(f"claims file {path}: syntax error at line {exc.lineno}: {exc.msg}") from None
    try:
        spec.loader.exec_module(module)
    except ClaimError as exc:
        raise ClaimsFileError(f"claims file {path}: {exc}") from None
    except Exception as exc:  # noqa: BLE001
        raise ClaimsFileError(f"claims file {path}: import failed: {type(exc).__name__}: {exc}{_where(exc, path)}") from None
    if hasattr(module, "claims") and callable(module.claims):
        try:
            items = module.claims(ctx)
        except ClaimError as exc:
            raise ClaimsFileError(f"claims file {path}: {exc}") from None
        except Exception as exc:  # noqa: BLE001
            raise ClaimsFileError(
                f"claims file {path}: claims(ctx) failed: {type(exc).__name__}: {exc}{_where(exc, path)}"
            ) from None
    elif hasattr(module, "CLAIMS"):
        items = module.CLAIMS
    else:
        raise ClaimsFileError(f"claims file {path}: defines neither claims(ctx) nor CLAIMS")
    out = []
    for i, c in enumerate(list(items or [])):
        if not isinstance(c, (Claim, TrajectoryClaim)):
            raise ClaimsFileError(f"claims file {path}: item {i} is a {type(c).__name__}, not a verify.Claim")
        c.source = c.source or display_path(path)
        out.append(c)
    if not out:
        raise ClaimsFileError(f"claims file {path}: no claims")
    return out


def _where(exc: BaseException, path: Path) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    lines = [f for f in tb if Path(f.filename).resolve() == path.resolve()]
    return f" (line {lines[-1].lineno})" if lines else ""


def select_claims(claims: Sequence, patterns: str | None) -> list:
    """Claims whose id (or 'id:variant') matches one of the comma-separated fnmatch patterns."""
    seen = {}
    for c in claims:
        key = (c.id, c.variant)
        if key in seen:
            raise ClaimError(f"claim '{c.id}' ({c.variant}) is defined twice ({seen[key]} and {c.source})")
        seen[key] = c.source
    if not patterns:
        return list(claims)
    pats = [p.strip() for p in patterns.split(",") if p.strip()]
    out = [c for c in claims if any(fnmatch.fnmatchcase(c.id, p) or fnmatch.fnmatchcase(f"{c.id}:{c.variant}", p) for p in pats)]
    if not out:
        ids = ", ".join(sorted({c.id for c in claims}))
        raise ClaimError(f"--claims {patterns!r} matches no claim; ids: {ids}")
    return out


# ----------------------------------------------------------------------------------------------------
# Writers
# ----------------------------------------------------------------------------------------------------


def _json_safe(obj):
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return _f(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def write_json(path, results: Sequence[ClaimResult], ctx: Context, extra: dict | None = None) -> dict:
    from .simulate import versions

    payload = {
        "claims": [r.asdict() for r in results],
        "versions": versions(),
        "config": {"scenario": ctx.config, "verify": ctx.settings.asdict(), **(extra or {})},
    }
    payload = _json_safe(payload)
    path = Path(path)
    tmp = path.with_name("." + path.name + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(payload, fh, indent=2)
        fh.write("\n")
    os.replace(tmp, path)
    return payload


def _fmt(x, digits: int = 3) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _fmt_point(p: dict) -> str:
    parts = []
    for k, v in p.items():
        if isinstance(v, list):
            parts.append(f"{k} = [" + ", ".join(f"{a:.6g}" for a in v) + "]")
        elif isinstance(v, dict):
            parts.append(f"{k}: n = {v['n']}, |.| = {v['norm']:.4g}")
        else:
            parts.append(f"{k} = {v}")
    return "; ".join(parts)


def write_markdown(path, payload: dict, total_seconds: float | None = None) -> None:
    claims = payload["claims"]
    v = payload["versions"]
    lines = [
        "# Verification of the derivation (Zhao, He, Ge 2014)",
        "",
        f"`sblf verify` -- sblf_tools {v.get('sblf_tools')} (git {str(v.get('git_commit'))[:10]}), CasADi {v.get('casadi')}, "
        f"numpy {v.get('numpy')}, Python {v.get('python')}."
        + (f" Total {total_seconds:.1f} s." if total_seconds is not None else ""),
        "",
        "Each claim is tried by three methods: Sobol sampling with shells (next to the barrier, z2 next to 0, large z2) "
        "and pinned special points (z2 = 0, z1 = 0 exactly); IPOPT maximising the violation relative to the tolerance "
        "from the worst samples; and, for closed-loop claims, evaluation along a simulated trajectory with the "
        "symbolic V_dot checked against a finite difference of V(t). A residual is a violation when it exceeds "
        "atol + rtol * scale (scale = |lhs| + |rhs| unless stated); rtol, atol per claim below.",
        "",
        "## Verdicts",
        "",
        "| id | variant | kind | verdict | worst violation | rel. to tol | decided by | samples | starts | s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in claims:
        rel = None
        if c["counterexample"]:
            rel = c["counterexample"].get("relative")
        elif c.get("smallest_margin") and "relative_to_tolerance" in c["smallest_margin"]:
            rel = c["smallest_margin"]["relative_to_tolerance"]
        verdict = f"**{c['verdict']}**" if c["verdict"] == "fails" else c["verdict"]
        lines.append(
            f"| {c['id']} | {c['variant']} | {c['kind']} | {verdict} | {_fmt(c['worst_violation'])} | {_fmt(rel)} | "
            f"{c['decided_by']} | {c['samples']} | {c['optimizer_starts']} | {c['seconds']:.2f} |"
        )
    # errata
    by_id: dict = {}
    for c in claims:
        by_id.setdefault(c["id"], {})[c["variant"]] = c
    lines += ["", "## Errata found and their corrections", ""]
    n_err = 0
    for cid, vs in by_id.items():
        p = vs.get("printed")
        if p is None or p["verdict"] != "fails":
            continue
        n_err += 1
        lines.append(f"### {cid}: {p.get('title') or ''}".rstrip(": "))
        lines.append("")
        lines.append(f"Printed: ${p['statement']}$")
        lines.append("")
        cex = p["counterexample"] or {}
        if "point" in cex:
            lines.append(
                f"- fails ({cex.get('method')}, {cex.get('group', '')}): at {_fmt_point(cex['point'])}"
                f"{' (component %d)' % cex['component'] if p['shape'] != [1, 1] and 'component' in cex else ''}: "
                f"lhs = {_fmt(cex.get('lhs'), 8)}, rhs = {_fmt(cex.get('rhs'), 8)}, violation = {_fmt(cex.get('violation'), 4)} "
                f"(tolerance {_fmt(cex.get('tolerance'), 3)})."
            )
            if cex.get("violation_set"):
                lines.append(f"- violation set: {cex['violation_set']}.")
        for n in p.get("notes", []):
            lines.append(f"- {n}")
        cor = vs.get("corrected")
        if cor is not None:
            lines.append("")
            lines.append(f"Corrected: ${cor['statement']}$ -- **{cor['verdict']}**"
                         + (f" (smallest margin {_fmt(cor['smallest_margin'].get('value'))})"
                            if cor.get("smallest_margin") and cor["smallest_margin"].get("value") is not None else ""))
            for n in cor.get("notes", []):
                lines.append(f"- {n}")
        else:
            lines.append("")
            lines.append("No corrected statement in this claim set.")
        lines.append("")
    if n_err == 0:
        lines.append("No printed claim failed.")
    lines += ["", "## Claims in detail", ""]
    for c in claims:
        lines.append(f"### {c['id']} ({c['variant']}) -- {c['verdict']}")
        lines.append("")
        if c.get("title"):
            lines.append(f"{c['title']}.")
            lines.append("")
        lines.append(f"${c['statement']}$")
        lines.append("")
        lines.append("Domain: " + "; ".join(c.get("domain", [])))
        tol = c.get("tolerance", {})
        if "rtol" in tol:
            lines.append(f"Tolerance: rtol = {tol['rtol']:g}, atol = {tol['atol']:g} ({tol['rule']}).")
        if c["verdict"] == "holds" and c.get("smallest_margin"):
            m = c["smallest_margin"]
            where = _fmt_point(m["where"]) if isinstance(m.get("where"), dict) and m["where"] and all(
                isinstance(vv, (list, dict)) for vv in m["where"].values()) else m.get("where")
            if "value" in m:
                lines.append(f"Smallest margin rhs - lhs = {_fmt(m['value'])} at {where} ({m.get('group')}).")
            else:
                lines.append(f"Largest |lhs - rhs| = {_fmt(m['largest_abs_residual'])} "
                             f"({_fmt(m['relative_to_tolerance'])} of the tolerance) at {where} ({m.get('group')}).")
        for mm in c["methods"]:
            desc = mm.get("method")
            if mm.get("ran") is False:
                lines.append(f"- {desc}: not run -- {mm.get('reason')}")
                continue
            if desc == "trajectory" and "fd_check" in mm:
                fd = mm["fd_check"]
                lines.append(f"- trajectory ({mm.get('law')}/{mm.get('variant')}, {mm.get('points')} states, "
                             f"{mm.get('simulation')}): worst rel. {_fmt(mm.get('worst_relative'))}; V_dot vs FD of V: "
                             f"max error/allowance {_fmt(fd.get('max_error_over_allowance'))} (max rel. error "
                             f"{_fmt(fd.get('max_rel_error'))}), consistent: {fd.get('consistent')}")
            elif desc == "trajectory" and "refinement" in mm:
                lines.append(f"- trajectory: horizon {mm.get('horizon_s')} s, dt {mm.get('dt_s')} s, refinements: "
                             + ", ".join(f"dt {r['dt_s']:g}: crossing at {r.get('first_violation_t')}" for r in mm["refinement"]))
            elif desc == "trajectory":
                lines.append(f"- trajectory ({mm.get('law')}/{mm.get('variant')}, {mm.get('points')} states): worst rel. "
                             f"{_fmt(mm.get('worst_relative'))}" + (f" -- {mm['error']}" if "error" in mm else ""))
            elif desc == "optimizer":
                lines.append(f"- optimizer: {mm.get('starts')} starts, {mm.get('improved')} improved on their start, "
                             f"worst rel. {_fmt(mm.get('worst_relative'))}, statuses {mm.get('statuses')}")
            else:
                lines.append(f"- {desc}: {mm.get('points')} points, worst rel. {_fmt(mm.get('worst_relative'))}"
                             + (f", {mm.get('violations')} violating runs" if "violations" in mm else ""))
        for n in c.get("notes", []):
            lines.append(f"- note: {n}")
        lines.append("")
    path = Path(path)
    tmp = path.with_name("." + path.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)


# ----------------------------------------------------------------------------------------------------
# Driver and CLI
# ----------------------------------------------------------------------------------------------------


def display_path(path) -> str:
    """``path`` relative to the project root when it lies inside it (committed outputs hold no absolute
    paths), else as given."""
    root = Path(__file__).resolve().parent.parent
    try:
        return Path(path).resolve().relative_to(root).as_posix()
    except ValueError:
        return str(path)


def run_verify(out_dir, config_file: str | None = None, patterns: str | None = None, claims_files: Sequence | None = None,
               settings: Settings | None = None, log: Callable[[str], None] | None = None, user_config: dict | None = None):
    """Load, select, verify and write: what ``sblf verify`` does. Returns (payload, results)."""
    t_start = time.perf_counter()
    user = load_toml(config_file) if config_file else (user_config or {})
    ctx = Context(user, settings)
    files = [Path(f) for f in claims_files] if claims_files else default_claim_files()
    claims = []
    for f in files:
        claims += load_claims_file(f, ctx)
    selected = select_claims(claims, patterns)
    # refuse bad claims before the long work: compile each and check its domain
    for c in selected:
        if isinstance(c, Claim):
            preflight(c, ctx.settings)
    os.makedirs(out_dir, exist_ok=True)
    if log:
        log(f"sblf verify: {len(selected)} claims from {', '.join(str(f) for f in files)}")
    results = verify_claims(selected, ctx, log)
    total = time.perf_counter() - t_start
    payload = write_json(Path(out_dir) / "verification.json", results, ctx,
                         {"claims_files": [display_path(f) for f in files], "patterns": patterns,
                          "total_seconds": round(total, 2)})
    write_markdown(Path(out_dir) / "verification.md", payload, total)
    return payload, results


def _cmd_verify(args) -> int:
    settings = Settings(
        samples_log2=args.samples_log2, starts=args.starts, seed=args.seed, trajectory=not args.no_trajectory,
        horizon=args.horizon, ic_samples=args.ic_samples,
    )
    if settings.samples_log2 < 4 or settings.samples_log2 > 20:
        raise ConfigError(f"--samples-log2 = {settings.samples_log2} is out of range; valid: 4 ... 20")
    if settings.starts < 0:
        raise ConfigError(f"--starts = {settings.starts} is out of range; valid: >= 0")
    log = None if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    payload, results = run_verify(args.out, args.config, args.claims, args.claims_file, settings, log)
    n_fail = sum(r.verdict == "fails" for r in results)
    if not args.quiet:
        n_und = sum(r.verdict == "undecided" for r in results)
        print(f"{len(results)} claims: {len(results) - n_fail - n_und} hold, {n_fail} fail, {n_und} undecided; "
              f"wrote {args.out}/verification.json "
              f"and {args.out}/verification.md ({payload['config']['total_seconds']:.1f} s)", file=sys.stderr)
    return 1 if (args.strict and n_fail) else 0


def register_cli(subparsers) -> None:
    """Add ``sblf verify`` to the ``sblf`` command line."""
    p = subparsers.add_parser("verify", help="check every claim of a derivation (sampling, IPOPT, trajectories)",
                              description="Verify claims (default: derivations/ of Zhao, He, Ge 2014) and write "
                                          "DIR/verification.json and DIR/verification.md.")
    p.add_argument("--config", metavar="FILE.toml", help="scenario file (see `sblf config show`)")
    p.add_argument("--claims", metavar="PATTERN", help="comma-separated id patterns, e.g. 'eq13,eq2*' or 'eq19:corrected'")
    p.add_argument("--claims-file", metavar="FILE.py", action="append",
                   help="claims module (defines claims(ctx) or CLAIMS); repeatable; replaces the default set")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--samples-log2", type=int, default=Settings.samples_log2, metavar="M",
                   help="main Sobol set of 2**M points per claim (default %(default)s)")
    p.add_argument("--starts", type=int, default=Settings.starts, help="optimizer starts per claim (default %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--horizon", type=float, default=Settings.horizon, metavar="S",
                   help="trajectory-check horizon in s (default %(default)s)")
    p.add_argument("--ic-samples", type=int, default=Settings.ic_samples, metavar="N",
                   help="sampled initial conditions per trajectory claim (default %(default)s)")
    p.add_argument("--no-trajectory", action="store_true",
                   help="skip the trajectory method of identity/inequality claims (trajectory claims still simulate)")
    p.add_argument("--strict", action="store_true", help="exit 1 when a claim fails")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_verify)
