"""A declared BLF backstepping design: plant, reference, output constraint, barrier, law, simulation settings.

A declaration file is a Python module that defines ``declare(**options) -> Declaration`` (keyword options
such as ``variant`` or ``law`` are passed through from the command line when the function takes them) and,
optionally, ``VARIANTS`` (the values ``variant`` may take). :func:`load_declaration` imports it and checks it
(:func:`check_declaration`) before any derivation: every refusal is one line naming the field.
"""

from __future__ import annotations

import importlib.util
import inspect
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import casadi as ca
import numpy as np

from ..model.barrier import BARRIER_ALIASES
from ..model.constraint import Constraint
from ..model.plant import Plant, as_sx_matrix, check_plant
from ..model.rbf import CENTRE_KINDS
from ..model.reference import Reference
from ..util.errors import DeclarationError
from ..util.validation import foreign_symbols, show

__all__ = ["Declaration", "Law", "Network", "Simulation", "DeclarationError", "make_plant", "make_reference",
           "load_declaration", "check_declaration", "LAW_KINDS", "gain_matrix"]

LAW_KINDS = ("model-based", "adaptive-rbf")


@dataclass(frozen=True)
class Network:
    """RBF network of the adaptive law (eqs. (5), (20)-(21)): ``nodes`` per axis, Gaussian ``width``, centres
    (rbf.CENTRE_KINDS; "random-box" in [-centre_box, centre_box]), update rates ``gamma`` and leakage ``sigma``
    per axis, initial weight ``W0``; ``adapt=False`` freezes the weights (no learning)."""

    nodes: tuple
    width: float
    gamma: tuple
    sigma: tuple
    centres: str = "random-box"
    centre_box: tuple | None = None
    seed: int = 0
    W0: float = 0.0
    adapt: bool = True


@dataclass(frozen=True)
class Law:
    """``kind`` (LAW_KINDS), gains K1, K2 (n x n, SPD), the network of an adaptive law.

    ``alpha1`` / ``coupling``: hand-written replacements, called as f(ctx) with ctx the derivation's
    namespace (J, J_inv, z1, eta_d_dot, K1, k_lower, k_upper, Lambda, t, eta): the generated claims then
    check them (the paper's printed (12) and (18) are declared this way). ``eq20_term``: the extra term
    -sum_i Nb_i^2 (z2^T)^dagger z1^T K1 z1 / (Nb_i^2 - z1_i^2) of eq. (20) (symmetric log barrier only);
    ``eq20_denominator(z1, Nb)``: its denominators if not Nb_i^2 - z1_i^2 (the paper's literal reading).
    """

    kind: str
    K1: object
    K2: object
    network: Network | None = None
    alpha1: Callable | None = None
    coupling: Callable | None = None
    eq20_term: bool = False
    eq20_denominator: Callable | None = None
    pinv_mode: str = "exact"
    pinv_delta: float = 1e-3


@dataclass(frozen=True)
class Simulation:
    """Defaults of ``sblf simulate --design`` (SI units). ``tau_max``: per-axis actuator limit or None."""

    t_final: float
    dt: float
    eta0: tuple
    v0: tuple
    method: str = "rk4"
    store_every: int = 1
    divergence_limit: float = 1e6
    seed: int = 0
    tau_max: tuple | None = None


@dataclass(frozen=True)
class Declaration:
    name: str
    plant: Plant
    reference: Reference
    constraint: Constraint
    barrier: str
    law: Law
    sim: Simulation
    variant: str = ""
    description: str = ""
    source: str = ""
    info: dict = field(default_factory=dict)

    @property
    def n_axes(self) -> int:
        return self.plant.n_axes


def _symbol(x, name: str, n: int | None = None) -> ca.SX:
    if not isinstance(x, ca.SX) or x.shape[1] != 1 or not x.is_valid_input() or (n is not None and x.shape[0] != n):
        size = "a column" if n is None else f"an {n} x 1 column"
        raise DeclarationError(f"{name} = {show(x)} is not valid; valid: {size} of CasADi SX symbols (ca.SX.sym)")
    return x


def make_plant(eta, v, t, J, M, n, d=None, J_inv=None, name: str = "plant",
               axis_names: tuple | None = None, info: dict | None = None) -> Plant:
    """A :class:`~sblf_tools.model.plant.Plant` from CasADi expressions of the symbols ``eta``, ``v`` (n x 1), ``t``.

    ``J``, ``M``: n x n (a scalar means that multiple of I); ``n``: n x 1 n(eta, v); ``d``: n x 1 (default 0);
    ``J_inv``: default J^-1 by CasADi (give it when it is known, e.g. J^T for a rotation)."""
    eta = _symbol(eta, "plant.eta")
    k = int(eta.shape[0])
    v = _symbol(v, "plant.v", k)
    t = _symbol(t, "plant.t", 1)
    J = as_sx_matrix(J, "plant.J", (k, k))
    M = as_sx_matrix(M, "plant.M", (k, k))
    nf = as_sx_matrix(n, "plant.n", (k, 1))
    d = ca.SX.zeros(k, 1) if d is None else as_sx_matrix(d, "plant.d", (k, 1))
    J_inv = ca.inv(J) if J_inv is None else as_sx_matrix(J_inv, "plant.J_inv", (k, k))
    names = tuple(axis_names) if axis_names is not None else tuple(f"q{i + 1}" for i in range(k))
    if len(names) != k or not all(isinstance(s, str) and s for s in names) or len(set(names)) != k:
        raise DeclarationError(f"plant.axis_names = {show(axis_names)} is not valid; valid: {k} distinct names")
    return check_plant(Plant(name, eta, v, t, J, M, nf, d, J_inv, names, dict(info or {})))


def make_reference(t: ca.SX, eta_d, name: str = "reference") -> Reference:
    """eta_d(t) (n x 1 expression of ``t``) with eta_d_dot, eta_d_ddot by AD."""
    eta_d = as_sx_matrix(eta_d, "reference.eta_d", (ca.SX(eta_d).shape[0], 1))
    free = foreign_symbols(eta_d, [t])
    if free:
        raise DeclarationError(f"reference.eta_d depends on {', '.join(free)}; valid: an expression of the plant's t only")
    eta_d_dot = ca.jacobian(eta_d, t)
    return Reference(name, t, eta_d, eta_d_dot, ca.jacobian(eta_d_dot, t))


def gain_matrix(value, n: int, name: str = "K") -> np.ndarray:
    """A gain as an n x n matrix: a number means that multiple of I, n numbers the diagonal."""
    return _matrix(value, name, n)


def _matrix(value, name: str, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = arr * np.eye(n)
    elif arr.ndim == 1 and arr.size == n:
        arr = np.diag(arr)
    if arr.shape != (n, n) or not np.all(np.isfinite(arr)):
        raise DeclarationError(f"law.{name} = {show(value)} is not valid; valid: a number, {n} numbers (diagonal) "
                               f"or an {n} x {n} matrix")
    if np.max(np.abs(arr - arr.T)) > 0 or np.linalg.eigvalsh(arr)[0] <= 0:
        raise DeclarationError(f"law.{name} = {show(arr)} is not symmetric positive definite; valid: K = K^T > 0")
    return arr


def _per_axis(value, name: str, n: int, lo: float = 0.0, strict: bool = True) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
    if arr.size == 1:
        arr = np.full(n, float(arr[0]))
    bad = arr.size != n or not np.all(np.isfinite(arr)) or np.any(arr <= lo if strict else arr < lo)
    if bad:
        raise DeclarationError(f"{name} = {show(value)} is not valid; valid: one number or {n} numbers, each "
                               f"{'>' if strict else '>='} {lo:g}")
    return arr


def check_declaration(decl) -> Declaration:
    """Everything :func:`~sblf_tools.design.derive.derive` relies on; one-line DeclarationError otherwise."""
    if not isinstance(decl, Declaration):
        raise DeclarationError(f"declare() returned {show(decl)}; valid: a sblf_tools.design.declaration.Declaration")
    if not isinstance(decl.name, str) or not decl.name or "/" in decl.name:
        raise DeclarationError(f"name = {show(decl.name)} is not valid; valid: a non-empty name without '/'")
    if not isinstance(decl.plant, Plant):
        raise DeclarationError(f"plant = {show(decl.plant)} is not valid; valid: a Plant from make_plant")
    n = decl.n_axes
    ref = decl.reference
    if not isinstance(ref, Reference) or ref.eta_d.shape != (n, 1):
        shape = getattr(getattr(ref, "eta_d", None), "shape", None)
        raise DeclarationError(f"reference.eta_d has shape {shape}; valid: {n} x 1 (one entry per output)")
    if not ca.is_equal(ref.t, decl.plant.t):
        raise DeclarationError("reference.t is not the plant's t; valid: build eta_d from the plant's time symbol")
    if decl.barrier not in BARRIER_ALIASES:
        raise DeclarationError(f"barrier = {show(decl.barrier)} is not valid; valid: {', '.join(BARRIER_ALIASES)}")
    c = decl.constraint
    if not isinstance(c, Constraint):
        raise DeclarationError(f"constraint = {show(c)} is not valid; valid: constraint.symmetric / asymmetric / "
                               f"time_varying")
    for key in ("k_lower", "k_upper"):
        size = ca.SX(getattr(c, key)).shape[0]
        if size != n:
            raise DeclarationError(f"constraint.{key} has {size} entries; valid: {n} (one per output)")
    if decl.barrier == "sblf" and c.kind != "symmetric":
        raise DeclarationError(f"barrier = 'sblf' needs a constant symmetric constraint, not {c.kind!r}; valid: "
                               f"'ablf' / 'log' for asymmetric or time-varying bounds")
    if decl.barrier == "tv-log" and c.kind != "time-varying":
        raise DeclarationError(f"barrier = 'tv-log' needs a time-varying constraint, not {c.kind!r}")
    law = decl.law
    if not isinstance(law, Law) or law.kind not in LAW_KINDS:
        raise DeclarationError(f"law.kind = {show(getattr(law, 'kind', law))} is not valid; valid: {', '.join(LAW_KINDS)}")
    _matrix(law.K1, "K1", n)
    _matrix(law.K2, "K2", n)
    if law.kind == "adaptive-rbf":
        net = law.network
        if not isinstance(net, Network):
            raise DeclarationError("law.network is missing; valid: a Network for law.kind = 'adaptive-rbf'")
        nodes = tuple(net.nodes) if isinstance(net.nodes, (tuple, list)) else (net.nodes,) * n
        if len(nodes) != n or not all(isinstance(k, (int, np.integer)) and not isinstance(k, bool) and 1 <= k <= 4096
                                      for k in nodes):
            raise DeclarationError(f"law.network.nodes = {show(net.nodes)} is not valid; valid: {n} integers in [1, 4096]")
        if net.centres not in CENTRE_KINDS:
            raise DeclarationError(f"law.network.centres = {show(net.centres)} is not valid; valid: {', '.join(CENTRE_KINDS)}")
        _per_axis(net.width, "law.network.width", 1)
        _per_axis(net.gamma, "law.network.gamma", n)
        _per_axis(net.sigma, "law.network.sigma", n, strict=False)
    elif law.network is not None:
        raise DeclarationError("law.network is given for law.kind = 'model-based'; valid: None (or kind 'adaptive-rbf')")
    if law.eq20_term and not (decl.barrier in ("log", "sblf") and c.kind == "symmetric" and law.kind == "adaptive-rbf"):
        raise DeclarationError("law.eq20_term needs the adaptive law with the symmetric log barrier of eq. (8)")
    for key, fn in (("alpha1", law.alpha1), ("coupling", law.coupling)):
        if fn is not None and not callable(fn):
            raise DeclarationError(f"law.{key} = {show(fn)} is not valid; valid: None or a function of the derivation's namespace")
    sim = decl.sim
    if not isinstance(sim, Simulation):
        raise DeclarationError(f"sim = {show(sim)} is not valid; valid: a Simulation")
    _per_axis(sim.t_final, "sim.t_final", 1)
    _per_axis(sim.dt, "sim.dt", 1)
    steps = sim.t_final / sim.dt
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise DeclarationError(f"sim.t_final = {sim.t_final:g} is not a whole number of steps of sim.dt = {sim.dt:g}; "
                               f"valid: e.g. {max(1, int(steps)) * sim.dt:g} or {(int(steps) + 1) * sim.dt:g} s")
    eta0 = np.atleast_1d(np.asarray(sim.eta0, dtype=float)).ravel()
    v0 = np.atleast_1d(np.asarray(sim.v0, dtype=float)).ravel()
    for key, val in (("eta0", eta0), ("v0", v0)):
        if val.size != n or not np.all(np.isfinite(val)):
            raise DeclarationError(f"sim.{key} = {show(getattr(sim, key))} is not valid; valid: {n} finite numbers")
    if sim.tau_max is not None:
        _per_axis(sim.tau_max, "sim.tau_max", n)
    _check_start(decl, eta0)
    return decl


def _check_start(decl: Declaration, eta0: np.ndarray) -> None:
    """z1(0) = eta0 - eta_d(0) strictly inside the constraint when the barrier enforces it."""
    if decl.barrier == "quadratic":
        return
    t = decl.plant.t
    lo, up = decl.constraint.bounds(t)
    fn = ca.Function("start", [t], [decl.reference.eta_d, lo, up])
    eta_d0, lo0, up0 = (np.asarray(x, dtype=float).ravel() for x in fn(0.0))
    z0 = eta0 - eta_d0
    if not (np.all(np.isfinite(lo0)) and np.all(lo0 > 0) and np.all(up0 > 0)):
        raise DeclarationError(f"constraint bounds at t = 0 are k_lower = {show(lo0)}, k_upper = {show(up0)}; "
                               f"valid: finite and > 0")
    for i, name in enumerate(decl.plant.axis_names):
        if not (-lo0[i] < z0[i] < up0[i]):
            raise DeclarationError(
                f"sim.eta0[{i}] ({name}) = {eta0[i]:.6g} gives z1(0) = {z0[i]:.6g} outside the constraint "
                f"({-lo0[i]:.6g}, {up0[i]:.6g}); valid: -k_lower(0) < eta0 - eta_d(0) < k_upper(0)")


def _accepts(fn, key: str) -> bool:
    params = inspect.signature(fn).parameters
    return key in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


def load_declaration(path, **options) -> Declaration:
    """Import the declaration file ``path`` and call its ``declare``; options it does not take are refused,
    options given as None are left to its defaults."""
    p = Path(path)
    if not p.is_file() or p.suffix != ".py":
        raise DeclarationError(f"--design {path}: not a Python declaration file; valid: an existing FILE.py "
                               f"defining declare() (e.g. from `sblf new-design NAME`)")
    name = "sblf_design_" + "".join(ch if ch.isalnum() else "_" for ch in p.stem)
    spec = importlib.util.spec_from_file_location(name, p)
    module = importlib.util.module_from_spec(spec)
    try:
        sys.modules[name] = module
        spec.loader.exec_module(module)
    except DeclarationError:
        raise
    except Exception as exc:  # noqa: BLE001 - a user file: its error is reported in one line
        line = ""
        tb = exc.__traceback__
        while tb is not None:
            if tb.tb_frame.f_code.co_filename == str(p):
                line = f" (line {tb.tb_lineno})"
            tb = tb.tb_next
        raise DeclarationError(f"--design {path}{line}: {type(exc).__name__}: {exc}") from None
    finally:
        sys.modules.pop(name, None)
    declare = getattr(module, "declare", None)
    if not callable(declare):
        raise DeclarationError(f"--design {path}: defines no declare(); valid: a function declare(**options) -> Declaration")
    given = {k: v for k, v in options.items() if v is not None}
    variants = getattr(module, "VARIANTS", None)
    if "variant" in given and variants is not None and given["variant"] not in variants:
        raise DeclarationError(f"variant = {given['variant']!r} is not valid for {p.name}; valid: {', '.join(variants)}")
    for key in given:
        if not _accepts(declare, key):
            raise DeclarationError(f"--{key} is not an option of {p.name}'s declare(); valid options: "
                                   f"{', '.join(inspect.signature(declare).parameters) or 'none'}")
    try:
        decl = declare(**given)
    except DeclarationError as exc:
        raise DeclarationError(f"--design {path}: {exc}") from None
    except Exception as exc:  # noqa: BLE001
        raise DeclarationError(f"--design {path}: declare() failed: {type(exc).__name__}: {exc}") from None
    return check_declaration(decl)
