"""The set a certificate covers: initial errors, disturbance bound, time range; parsed and checked before work.

Sources, later ones overriding: the declared initial state (a point, d = 0), the ``[certify]`` table of a TOML
file, the CLI flags. Keys of the table (one number for every axis, or one per axis):

    z1_frac   |z1_i(0)| <= z1_frac_i Nb_i         (0 <= z1_frac_i < 1)
    z2_max    |z2_i(0)| <= z2_max_i               (z2 = v - alpha1, in the plant's velocity units)
    d_max     |d_c,i(t)| <= d_max_i for all t     (an added plant disturbance, any time dependence)
    t_range   [t0, t1] the times covered          (default: one period of the reference, else [0, t_final])
    budget_boxes, budget_seconds                  the branch-and-bound budget of each condition
    montecarlo_runs, montecarlo_horizon           the second method (default 100 runs, the reference period)
    param_box     {KEY = REL}: plant coefficient c in [c0 (1 - REL), c0 (1 + REL)], the controller on the nominal
                  model (KEY as ``sblf montecarlo``: plant.M, plant.C, plant.D or plant.<coefficient>; Cybership II)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model.uncertainty import PLANT_COEFFS, PLANT_GROUPS
from ..util.errors import UsageError

__all__ = ["CertifySet", "resolve_set", "KEYS"]

KEYS = ("z1_frac", "z2_max", "d_max", "t_range", "budget_boxes", "budget_seconds", "montecarlo_runs",
        "montecarlo_horizon", "seed", "param_box")


@dataclass(frozen=True)
class CertifySet:
    """The resolved set: boxes of z1(0) and z2(0) (absolute units), the disturbance bound, the time range."""

    z1_lo: np.ndarray
    z1_hi: np.ndarray
    z2_lo: np.ndarray
    z2_hi: np.ndarray
    d_max: np.ndarray
    t_range: tuple | None  # None: from the reference (period) or the simulation horizon
    source: dict = field(default_factory=dict)  # where each part came from
    budget_boxes: int = 2_000_000
    budget_seconds: float = 300.0
    montecarlo_runs: int = 100
    montecarlo_horizon: float | None = None
    seed: int = 0
    param_box: dict = field(default_factory=dict)  # plant coefficient (PLANT_COEFFS) -> relative half-width

    def record(self, axes) -> dict:
        return {
            "z1_0": {a: [float(lo), float(hi)] for a, lo, hi in zip(axes, self.z1_lo, self.z1_hi)},
            "z2_0": {a: [float(lo), float(hi)] for a, lo, hi in zip(axes, self.z2_lo, self.z2_hi)},
            "W_hat_0": 0.0,
            "d_max": {a: float(d) for a, d in zip(axes, self.d_max)},
            "t_range": None if self.t_range is None else [float(v) for v in self.t_range],
            "param_box": {k: float(v) for k, v in self.param_box.items()},
            "source": dict(self.source),
        }


def _per_axis(value, name: str, n: int, axes) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float)) if not isinstance(value, str) else None
    if arr is None or arr.ndim != 1 or arr.size not in (1, n):
        raise UsageError(f"{name} = {value!r} is not valid; valid: one number or {n} numbers (axes "
                         f"{', '.join(axes)})")
    if arr.size == 1 and n > 1:
        arr = np.repeat(arr, n)
    if not np.isfinite(arr).all():
        raise UsageError(f"{name} = {value!r} is not valid; valid: finite numbers")
    return arr


def _nonnegative(value, name: str, n: int, axes) -> np.ndarray:
    arr = _per_axis(value, name, n, axes)
    bad = np.flatnonzero(arr < 0)
    if bad.size:
        i = int(bad[0])
        raise UsageError(f"{name}[{axes[i]}] = {arr[i]:g} is out of range; valid: >= 0")
    return arr


def _number(value, name: str, lo: float, integer: bool = False):
    try:
        v = int(value) if integer else float(value)
    except (TypeError, ValueError):
        v = None
    if v is None or (integer and float(value) != v) or not math.isfinite(v) or v < lo:
        kind = "an integer" if integer else "a number"
        raise UsageError(f"{name} = {value!r} is not valid; valid: {kind} >= {lo:g}")
    return v


def resolve_set(Nb: np.ndarray, z1_point: np.ndarray, z2_point: np.ndarray, axes, table: dict | None = None,
                overrides: dict | None = None) -> CertifySet:
    """The set from the declared initial point, the ``[certify]`` table and the CLI overrides (None: absent)."""
    n = len(Nb)
    merged: dict = {}
    source = {"z1_0": "declared initial state", "z2_0": "declared initial state", "d_max": "none (d_c = 0)"}
    for origin, part in (("[certify] table", table or {}), ("command line", overrides or {})):
        for key, value in part.items():
            if value is None:
                continue
            if key not in KEYS:
                raise UsageError(f"certify key '{key}' is not known; valid: {', '.join(KEYS)}")
            merged[key] = value
            src_key = {"z1_frac": "z1_0", "z2_max": "z2_0"}.get(key, key)
            source[src_key] = origin
    z1_lo = z1_hi = np.asarray(z1_point, dtype=float)
    z2_lo = z2_hi = np.asarray(z2_point, dtype=float)
    if "z1_frac" in merged:
        f = _per_axis(merged["z1_frac"], "z1_frac", n, axes)
        bad = np.flatnonzero((f < 0) | (f >= 1))
        if bad.size:
            i = int(bad[0])
            raise UsageError(f"z1_frac[{axes[i]}] = {f[i]:g} is out of range; valid: 0 <= z1_frac < 1 (the initial set "
                             "must lie strictly inside the constraint |z1_i| < Nb_i)")
        z1_lo, z1_hi = -f * Nb, f * Nb
    else:
        bad = np.flatnonzero(np.abs(z1_lo) >= Nb)
        if bad.size:
            i = int(bad[0])
            raise UsageError(f"the declared z1_{axes[i]}(0) = {z1_lo[i]:g} is not strictly inside the constraint; "
                             f"valid: |z1(0)| < Nb = {Nb[i]:g}")
    if "z2_max" in merged:
        z = _nonnegative(merged["z2_max"], "z2_max", n, axes)
        z2_lo, z2_hi = -z, z
    d = _nonnegative(merged["d_max"], "d_max", n, axes) if "d_max" in merged else np.zeros(n)
    t_range = None
    if "t_range" in merged:
        tr = np.asarray(merged["t_range"], dtype=float)
        if tr.shape != (2,) or not np.isfinite(tr).all() or not 0 <= tr[0] < tr[1]:
            raise UsageError(f"t_range = {merged['t_range']!r} is not valid; valid: [t0, t1] with 0 <= t0 < t1")
        t_range = (float(tr[0]), float(tr[1]))
    return CertifySet(
        z1_lo=np.array(z1_lo, dtype=float), z1_hi=np.array(z1_hi, dtype=float),
        z2_lo=np.array(z2_lo, dtype=float), z2_hi=np.array(z2_hi, dtype=float), d_max=d, t_range=t_range,
        source=source,
        budget_boxes=_number(merged.get("budget_boxes", 2_000_000), "budget_boxes", 1, integer=True),
        budget_seconds=_number(merged.get("budget_seconds", 300.0), "budget_seconds", 1e-3),
        montecarlo_runs=_number(merged.get("montecarlo_runs", 100), "montecarlo_runs", 0, integer=True),
        montecarlo_horizon=(None if merged.get("montecarlo_horizon") is None
                            else _number(merged["montecarlo_horizon"], "montecarlo_horizon", 1e-6)),
        seed=_number(merged.get("seed", 0), "seed", 0, integer=True),
        param_box=param_box(merged.get("param_box") or {}),
    )


def param_box(table: dict) -> dict:
    """{plant coefficient: REL} from {KEY: REL} (KEY: plant.M / plant.C / plant.D or plant.<coefficient>; a single
    coefficient overrides its group); 0 <= REL < 1."""
    if not isinstance(table, dict):
        raise UsageError(f"param_box = {table!r} is not valid; valid: a table KEY = REL, e.g. plant.M = 0.1")
    out: dict = {}
    groups = sorted(table, key=lambda k: k.split(".", 1)[-1] not in PLANT_GROUPS)  # groups first, then single ones
    for key in groups:
        rel = _number(table[key], f"param_box {key}", 0.0)
        if rel >= 1:
            raise UsageError(f"param_box {key} = {rel:g} is out of range; valid: 0 <= REL < 1 (a coefficient keeps "
                             "its sign)")
        name = key[len("plant."):] if key.startswith("plant.") else None
        if name in PLANT_GROUPS:
            out.update({c: rel for c in PLANT_GROUPS[name]})
        elif name in PLANT_COEFFS:
            out[name] = rel
        else:
            raise UsageError(f"param_box key '{key}' is not known; valid: plant.M, plant.C, plant.D or "
                             f"plant.<coefficient> ({', '.join(PLANT_COEFFS)})")
    return {c: out[c] for c in PLANT_COEFFS if c in out and out[c] > 0}
