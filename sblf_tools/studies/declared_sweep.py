"""Parameter sweeps of a declared design: ``sblf sweep --design FILE --param K2_scale=0.5,1,2 --param gamma=1,10``.

The swept keys are the runtime parameters of the design's parametric closed loop (design.derive.param_layout):
the constant bounds (``Nb``, or ``k_a`` / ``k_b``), ``K1``, ``K2`` (a number means that multiple of I),
``K1_scale`` / ``K2_scale`` (scale the declared matrix), ``gamma``, ``sigma`` (a number for every axis),
``width``, ``pinv_delta``. One compiled library serves the whole grid (nothing else changes between points).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np

from ..design.declared import prepare_declared
from ..util.errors import ConfigError
from .grid import parse_param_values

__all__ = ["DESIGN_KEY", "declared_base", "is_declared", "parse_declared_param", "declared_p_value",
           "prepare_base"]

DESIGN_KEY = "__design__"
SCALES = {"K1_scale": "K1", "K2_scale": "K2"}


def declared_base(path: str, law: str | None, variant: str | None, t_final: float | None) -> dict:
    """The sweep's base: the declaration file (as given, and its SHA-256) and the options."""
    try:
        sha = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as exc:
        raise ConfigError(f"--design {path}: {exc.strerror}; valid: an existing declaration FILE.py") from None
    return {DESIGN_KEY: {"file": str(path), "sha256": sha, "law": law, "variant": variant, "t_final": t_final}}


def is_declared(base: dict) -> bool:
    return isinstance(base, dict) and DESIGN_KEY in base


def prepare_base(base: dict, parametric: bool = True):
    spec = base[DESIGN_KEY]
    return prepare_declared(spec["file"], law=spec["law"], variant=spec["variant"], t_final=spec["t_final"],
                            parametric=parametric)


def parse_declared_param(spec: str, layout) -> tuple[str, list]:
    """``"K2_scale=0.5,1"`` -> ("K2_scale", [0.5, 1.0]), the key checked against the design's layout."""
    key, vals = parse_param_values(spec)
    names = [name for name, _ in layout]
    valid = names + [k for k, target in SCALES.items() if target in names]
    if key not in valid:
        raise ConfigError(f"--param {key!r}: not a runtime parameter of this design; valid: {', '.join(valid)}")
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"--param {key}: {v!r} is not valid; valid: finite numbers")
        if key not in ("sigma", "pinv_delta") and v <= 0:
            raise ConfigError(f"--param {key}: {v!r} is out of range; valid: a number > 0")
        if key in ("sigma", "pinv_delta") and v < 0:
            raise ConfigError(f"--param {key}: {v!r} is out of range; valid: a number >= 0")
    return key, [float(v) for v in vals]


def declared_p_value(design, point: dict) -> np.ndarray:
    """The design's p with ``point`` applied (numbers broadcast; K = number means number * I)."""
    p = np.array(design.p_value, dtype=float)
    slices, k = {}, 0
    for name, (r, c) in design.param_layout:
        slices[name] = (k, r, c)
        k += r * c
    for key, value in point.items():
        name = SCALES.get(key, key)
        start, r, c = slices[name]
        block = p[start:start + r * c].reshape((r, c), order="F")
        if key in SCALES:
            new = value * block
        elif r == c and r > 1:
            new = value * np.eye(r)
        else:
            new = np.full((r, c), value)
        p[start:start + r * c] = new.flatten(order="F")
    return p
