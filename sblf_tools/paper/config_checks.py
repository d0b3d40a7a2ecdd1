"""Validators of single configuration values: each names the key, the offending value and the valid range."""

from __future__ import annotations

import math

import numpy as np

from ..util.errors import ConfigError

__all__ = ["ConfigError"]


CHOICES = {
    ("vessel", "parameter_set"): ("skjetne2005", "m23-1.0115"),
    ("disturbance", "model"): ("none", "sinusoid"),
    ("reference", "kind"): ("paper-eq35",),
    ("nn", "centres"): ("random-pm1", "corners-pm1", "random-box"),
    ("pinv", "mode"): ("regularised", "exact"),
    ("sim", "method"): ("rk4", "euler"),
    ("interpretation", "eq20_y_denominator"): ("y", "psi"),
}


def cfg_vector(cfg: dict, section: str, key: str, n: int = 3, broadcast: bool = False) -> np.ndarray:
    value = cfg[section][key]
    if broadcast and isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * n  # one number for every axis, as `--param nn.gamma=0.5` gives
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"'{section}.{key}' must be a list of {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise ConfigError(
            f"'{section}.{key}' must have shape ({n},), got shape {arr.shape}: {value!r}"
        )
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"'{section}.{key}' must be finite, got {value!r}")
    return arr


def cfg_scalar(cfg: dict, section: str, key: str, lo: float | None = None, strict: bool = True) -> float:
    value = cfg[section][key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"'{section}.{key}' must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"'{section}.{key}' must be finite, got {value!r}")
    if lo is not None and (value <= lo if strict else value < lo):
        rel = ">" if strict else ">="
        raise ConfigError(f"'{section}.{key}' = {value!r} is out of range; valid: {section}.{key} {rel} {lo}")
    return value


def cfg_spd(cfg: dict, key: str) -> np.ndarray:
    value = cfg["gains"][key]
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"'gains.{key}' must be a 3x3 matrix (or 3 diagonal entries), got {value!r}") from None
    if arr.shape == ():
        arr = float(arr) * np.eye(3)  # a scalar gain c means c I, as `--param gains.K1=c`
    if arr.shape == (3,):
        arr = np.diag(arr)
    if arr.shape != (3, 3):
        raise ConfigError(
            f"'gains.{key}' must be a 3x3 matrix (or 3 diagonal entries, or one number c for c I), got shape {arr.shape}: {value!r}"
        )
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"'gains.{key}' must be finite, got {value!r}")
    if not np.allclose(arr, arr.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(arr).max())):
        raise ConfigError(f"'gains.{key}' = {arr.tolist()} is not symmetric; valid: {key} = {key}^T > 0")
    eig = np.linalg.eigvalsh(arr)
    if eig.min() <= 0.0:
        raise ConfigError(
            f"'gains.{key}' = {arr.tolist()} is not positive definite (eigenvalues {eig.tolist()}); "
            f"valid: {key} = {key}^T with all eigenvalues > 0"
        )
    return arr


def cfg_choice(cfg: dict, section: str, key: str) -> str:
    value = cfg[section][key]
    valid = CHOICES[(section, key)]
    if value not in valid:
        raise ConfigError(f"'{section}.{key}' = {value!r} is not valid; valid: {', '.join(valid)}")
    return value


def cfg_positive_vector(cfg: dict, section: str, key: str, n: int) -> np.ndarray:
    arr = cfg_vector(cfg, section, key, n)
    if np.any(arr <= 0.0):
        raise ConfigError(f"'{section}.{key}' = {arr.tolist()} is out of range; valid: {n} numbers > 0")
    return arr


def cfg_tau_max(cfg: dict) -> np.ndarray | None:
    value = cfg["actuator"]["tau_max"]
    if isinstance(value, (list, tuple)) and len(value) == 0:
        return None
    arr = cfg_vector(cfg, "actuator", "tau_max")
    if np.any(arr <= 0.0):
        raise ConfigError(
            f"'actuator.tau_max' = {arr.tolist()} is out of range; valid: [] (no limit) or 3 numbers > 0 [N, N, N m]"
        )
    return arr


def cfg_int(cfg: dict, section: str, key: str, lo: int) -> int:
    value = cfg[section][key]
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ConfigError(f"'{section}.{key}' = {value!r} is out of range; valid: an integer >= {lo}")
    return int(value)


