"""Declared uncertainty of a Monte Carlo study: distributions, keys, and the draws of one run.

A study is a mapping KEY -> DIST (the ``[uncertainty]`` table of a scenario file, or ``--vary KEY=DIST``):

===========================  ======  ===========================================================
key                          shape   meaning (units)
===========================  ======  ===========================================================
initial.z1_frac              3       z1_i(0) = frac_i * Nb1_i, so eta(0) = eta_d(0) + z1(0) (-)
initial.v0                   3       v(0) [m/s, m/s, rad/s] (replaces initial.v0 of the scenario)
plant.M / plant.C / plant.D  4/3/15  relative error delta of every plant coefficient of the group:
                                     plant coefficient = nominal * (1 + delta), drawn per coefficient
plant.<coefficient>          1       the same for one coefficient (overrides its group), see PLANT_COEFFS
disturbance.bias             3       constant d_i [N, N, N m]
disturbance.amplitude        3       d_i += a_i sin(w_i t + phi_i) [N, N, N m]
disturbance.frequency        3       w_i [rad/s]
disturbance.phase            3       phi_i [rad]
disturbance.step             3       d_i += s_i for t >= t_s,i [N, N, N m]
disturbance.step_time        3       t_s,i [s]
actuator.tau_max             3       |tau_i| <= tau_max_i at the plant [N, N, N m]
===========================  ======  ===========================================================

and settings that are not drawn (numbers, not distributions):

===========================  ======  ===========================================================
sampling.rate_hz             1       sampled-data controller: zero-order hold at this rate (Hz);
                                     the plant is integrated with the fixed step in between
noise.eta_std / noise.v_std  3       standard deviation of the measurement noise on eta / v fed to
                                     the controller at each sample [m, m, rad] / [m/s, m/s, rad/s]
noise.bandwidth_hz           1       band-limited noise: first-order (AR(1)) at this bandwidth;
                                     absent: white at the control rate
===========================  ======  ===========================================================

DIST is a number (a constant), ``uniform(lo, hi)``, ``normal(mean, std)``, ``truncnormal(mean, std, lo, hi)``
(conditioned on [lo, hi]), ``loguniform(lo, hi)`` or ``choice(a, b, ...)``; a per-axis key takes one DIST for every axis or a list ``[D1, D2, D3]``.

Draws are reproducible and independent of how runs are distributed: run i of seed s draws from
``numpy.random.default_rng(SeedSequence(s, spawn_key=(i, 0)))`` in the fixed order of KEYS, and its
noise from ``spawn_key=(i, 1)``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from ..util.errors import ConfigError

__all__ = ["Dist", "parse_dist", "parse_vary", "Uncertainty", "uncertainty_from_table", "PLANT_COEFFS",
           "PLANT_GROUPS", "draw_run", "noise_samples", "DRAWN_KEYS", "SETTING_KEYS"]

# The plant coefficients a study can perturb (Cybership II, vessel.build_cybership): the inertia entries of
# M (m32 = m23, M stays symmetric), the entries of M as they enter C(v) (perturbed on their own, C stays
# skew-symmetric), and the 15 damping coefficients of D(v) (Skjetne et al. 2005).
PLANT_GROUPS: dict[str, tuple[str, ...]] = {
    "M": ("m11", "m22", "m23", "m33"),
    "C": ("c_m11", "c_m22", "c_m23"),
    "D": ("Xu", "X_absu_u", "Xuuu", "Yv", "Y_absv_v", "Y_absr_v", "Yr", "Y_absv_r", "Y_absr_r",
          "Nv", "N_absv_v", "N_absr_v", "Nr", "N_absv_r", "N_absr_r"),
}
PLANT_COEFFS: tuple[str, ...] = tuple(c for group in PLANT_GROUPS.values() for c in group)

_AXIS_KEYS = {
    "initial.z1_frac": "fraction of Nb1 (-)",
    "initial.v0": "m/s, m/s, rad/s",
    "disturbance.bias": "N, N, N m",
    "disturbance.amplitude": "N, N, N m",
    "disturbance.frequency": "rad/s",
    "disturbance.phase": "rad",
    "disturbance.step": "N, N, N m",
    "disturbance.step_time": "s",
    "actuator.tau_max": "N, N, N m",
}
# Every drawn key in draw order (the order is part of the reproducibility contract: append only).
DRAWN_KEYS: tuple[str, ...] = (tuple(_AXIS_KEYS) + tuple(f"plant.{g}" for g in PLANT_GROUPS)
                               + tuple(f"plant.{c}" for c in PLANT_COEFFS))
SETTING_KEYS = ("sampling.rate_hz", "noise.eta_std", "noise.v_std", "noise.bandwidth_hz")
_KINDS = {"uniform": 2, "normal": 2, "truncnormal": 4, "loguniform": 2, "choice": None}


def _size(key: str) -> int:
    if key in _AXIS_KEYS:
        return 3
    if key.startswith("plant.") and key[6:] in PLANT_GROUPS:
        return len(PLANT_GROUPS[key[6:]])
    return 1


@dataclass(frozen=True)
class Dist:
    """One scalar distribution: kind in const, uniform, normal, loguniform, choice."""

    kind: str
    args: tuple[float, ...]

    def sample(self, rng: np.random.Generator) -> float:
        a = self.args
        if self.kind == "const":
            return a[0]
        if self.kind == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.kind == "normal":
            return float(rng.normal(a[0], a[1]))
        if self.kind == "truncnormal":  # N(mean, std^2) conditioned on [lo, hi], by rejection
            for _ in range(10000):
                value = float(rng.normal(a[0], a[1]))
                if a[2] <= value <= a[3]:
                    return value
            raise ConfigError(f"{self.text()}: [lo, hi] holds almost none of the normal's mass")
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        return float(a[int(rng.integers(len(a)))])  # choice

    def text(self) -> str:
        if self.kind == "const":
            return f"{self.args[0]!r}"
        return f"{self.kind}({', '.join(repr(v) for v in self.args)})"

    @property
    def bounds(self) -> tuple[float, float]:
        if self.kind in ("const", "choice"):
            return min(self.args), max(self.args)
        if self.kind == "normal":
            return -math.inf, math.inf
        if self.kind == "truncnormal":
            return self.args[2], self.args[3]
        return self.args[0], self.args[1]


_CALL = re.compile(r"^\s*([a-z]+)\s*\((.*)\)\s*$")


def _split_top(text: str) -> list[str]:
    """Split at commas outside parentheses."""
    parts, depth, cur = [], 0, []
    for ch in text:
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        depth += ch == "("
        depth -= ch == ")"
        cur.append(ch)
    parts.append("".join(cur))
    return parts


def parse_dist(spec, key: str = "value") -> Dist:
    """A number or ``kind(args)`` -> Dist; bad input names the key and the valid forms."""
    valid = ("a number, uniform(lo, hi), normal(mean, std), truncnormal(mean, std, lo, hi), loguniform(lo, hi) "
             "or choice(a, b, ...)")
    if isinstance(spec, bool):
        raise ConfigError(f"{key} = {spec!r} is not valid; valid: {valid}")
    if isinstance(spec, (int, float)):
        if not math.isfinite(spec):
            raise ConfigError(f"{key} = {spec!r} is not valid; valid: a finite number")
        return Dist("const", (float(spec),))
    if not isinstance(spec, str):
        raise ConfigError(f"{key} = {spec!r} is not valid; valid: {valid}")
    text = spec.strip()
    try:
        return parse_dist(float(text), key)
    except ValueError:
        pass
    m = _CALL.match(text)
    if not m or m.group(1) not in _KINDS:
        raise ConfigError(f"{key} = {spec!r} is not valid; valid: {valid}")
    kind = m.group(1)
    try:
        args = tuple(float(a) for a in _split_top(m.group(2)))
    except ValueError:
        raise ConfigError(f"{key} = {spec!r}: the arguments must be numbers; valid: {valid}") from None
    if not all(math.isfinite(a) for a in args):
        raise ConfigError(f"{key} = {spec!r}: the arguments must be finite numbers")
    n = _KINDS[kind]
    if (n is not None and len(args) != n) or (n is None and not args):
        want = f"{n} numbers" if n is not None else "at least one number"
        raise ConfigError(f"{key} = {spec!r}: {kind} takes {want}, got {len(args)}")
    if kind in ("uniform", "loguniform") and not args[0] < args[1]:
        raise ConfigError(f"{key} = {spec!r}: lo < hi is required")
    if kind == "loguniform" and args[0] <= 0:
        raise ConfigError(f"{key} = {spec!r}: loguniform needs 0 < lo < hi")
    if kind in ("normal", "truncnormal") and args[1] < 0:
        raise ConfigError(f"{key} = {spec!r}: std >= 0 is required")
    if kind == "truncnormal" and not args[2] < args[3]:
        raise ConfigError(f"{key} = {spec!r}: truncnormal(mean, std, lo, hi) needs lo < hi")
    return Dist(kind, args)


def _dist_list(key: str, spec) -> tuple[Dist, ...]:
    size = _size(key)
    if isinstance(spec, str) and spec.strip().startswith("["):
        inner = spec.strip()
        if not inner.endswith("]"):
            raise ConfigError(f"{key} = {spec!r} is not valid; valid: DIST or [D1, D2, D3]")
        spec = [s.strip() for s in _split_top(inner[1:-1])]
    if isinstance(spec, (list, tuple)):
        if len(spec) != size:
            raise ConfigError(f"{key} has {len(spec)} entries; valid: one DIST or a list of {size}")
        return tuple(parse_dist(s, f"{key}[{i}]") for i, s in enumerate(spec))
    return (parse_dist(spec, key),) * size


def _setting(key: str, value) -> float | tuple[float, ...] | None:
    if key == "noise.bandwidth_hz" and value is None:
        return None
    if key in ("noise.eta_std", "noise.v_std"):
        vals = value if isinstance(value, (list, tuple)) else [value] * 3
        if len(vals) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                                     and v >= 0 for v in vals):
            raise ConfigError(f"{key} = {value!r} is out of range; valid: a number >= 0 or 3 of them")
        return tuple(float(v) for v in vals)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{key} = {value!r} is out of range; valid: a number > 0")
    return float(value)


@dataclass(frozen=True)
class Uncertainty:
    """The declared uncertainty set: drawn keys and fixed settings (see the module docstring)."""

    dists: dict[str, tuple[Dist, ...]] = field(default_factory=dict)
    rate_hz: float | None = None
    eta_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    v_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bandwidth_hz: float | None = None

    @property
    def has_noise(self) -> bool:
        return any(self.eta_std) or any(self.v_std)

    @property
    def sampled(self) -> bool:
        """A sampled-data (ZOH) controller: a control rate is declared, or noise (fed at the control rate)."""
        return self.rate_hz is not None or self.has_noise

    def control_period(self, dt: float) -> tuple[int, float]:
        """(steps per sample m, T_c = m dt); the control period must be a whole number of steps."""
        if self.rate_hz is None:
            return 1, dt
        m = round(1.0 / (self.rate_hz * dt))
        if m < 1 or abs(m * dt * self.rate_hz - 1.0) > 1e-9:
            raise ConfigError(f"sampling.rate_hz = {self.rate_hz:g} is not valid with sim.dt = {dt:g} s: the control "
                              f"period 1/rate must be a whole number of steps (e.g. rate = {1.0 / (max(m, 1) * dt):g} Hz)")
        return m, m * dt

    def describe(self) -> dict:
        """The exact distributions and settings (for montecarlo.json)."""
        out = {k: [d.text() for d in v] for k, v in sorted(self.dists.items())}
        return {"draws": out, "sampling.rate_hz": self.rate_hz, "noise.eta_std": list(self.eta_std),
                "noise.v_std": list(self.v_std), "noise.bandwidth_hz": self.bandwidth_hz}


def _flatten(table, prefix: str = "") -> dict:
    flat = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            flat.update(_flatten(v, key + "."))
        else:
            flat[key] = v
    return flat


def uncertainty_from_table(table: dict | None, vary: list[str] | None = None) -> Uncertainty:
    """The ``[uncertainty]`` table (nested or dotted keys) updated by ``--vary KEY=DIST`` options."""
    if table is not None and not isinstance(table, dict):
        raise ConfigError(f"[uncertainty] must be a table, got {table!r}")
    flat = _flatten(table or {})
    for spec in vary or ():
        key, value = parse_vary(spec)
        flat[key] = value
    dists, settings = {}, {}
    valid = ", ".join(DRAWN_KEYS[: len(_AXIS_KEYS) + len(PLANT_GROUPS)]) + ", plant.<coefficient>, " + ", ".join(SETTING_KEYS)
    for key, value in flat.items():
        if key in SETTING_KEYS:
            settings[key] = _setting(key, value)
        elif key in DRAWN_KEYS:
            dists[key] = _dist_list(key, value)
        else:
            raise ConfigError(f"unknown uncertainty key {key!r}; valid: {valid}")
    if "disturbance.frequency" in dists and any(d.bounds[0] < 0 for d in dists["disturbance.frequency"]):
        raise ConfigError("disturbance.frequency: frequencies must be >= 0 rad/s")
    if "disturbance.step_time" in dists and any(d.bounds[0] < 0 for d in dists["disturbance.step_time"]):
        raise ConfigError("disturbance.step_time: step times must be >= 0 s")
    if "actuator.tau_max" in dists and any(d.bounds[0] <= 0 for d in dists["actuator.tau_max"]):
        raise ConfigError("actuator.tau_max: limits must be > 0 (a distribution with support in (0, inf))")
    for key in [k for k in dists if k.startswith("plant.")]:
        if any(d.bounds[0] <= -1 for d in dists[key]):
            raise ConfigError(f"{key}: relative errors must be > -1 (a coefficient keeps its sign); a normal "
                              f"error has unbounded support: use truncnormal(mean, std, lo, hi) with lo > -1")
    if "initial.z1_frac" in dists and any(max(abs(b) for b in d.bounds) >= 1 for d in dists["initial.z1_frac"]):
        raise ConfigError("initial.z1_frac: |fraction| < 1 is required (z1(0) inside the barrier)")
    return Uncertainty(dists=dists, rate_hz=settings.get("sampling.rate_hz"),
                       eta_std=settings.get("noise.eta_std", (0.0, 0.0, 0.0)),
                       v_std=settings.get("noise.v_std", (0.0, 0.0, 0.0)),
                       bandwidth_hz=settings.get("noise.bandwidth_hz"))


def parse_vary(spec: str) -> tuple[str, object]:
    """``"plant.M=uniform(-0.3,0.3)"`` -> ("plant.M", "uniform(-0.3,0.3)")."""
    if not isinstance(spec, str) or "=" not in spec:
        raise ConfigError(f"--vary {spec!r} is not valid; valid: KEY=DIST, e.g. plant.M=uniform(-0.3,0.3)")
    key, _, value = spec.partition("=")
    key, value = key.strip(), value.strip()
    if not key or not value:
        raise ConfigError(f"--vary {spec!r} is not valid; valid: KEY=DIST, e.g. plant.M=uniform(-0.3,0.3)")
    if key in SETTING_KEYS:
        if value.startswith("["):
            return key, [float(v) for v in value.strip("[]").split(",")]
        return key, None if value.lower() == "none" else float(value)
    return key, value


def draw_run(unc: Uncertainty, seed: int, index: int) -> dict[str, list[float]]:
    """The draws of run ``index``: every declared key, in DRAWN_KEYS order, from its own generator."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, 0)))
    out = {}
    for key in DRAWN_KEYS:
        if key in unc.dists:
            out[key] = [d.sample(rng) for d in unc.dists[key]]
    return out


def noise_samples(unc: Uncertainty, seed: int, index: int, n_samples: int, period: float) -> np.ndarray:
    """(n_samples, 6) measurement noise [eta; v] at the control instants of run ``index``.

    White: independent N(0, std^2) per sample. Band-limited at f_c: the stationary AR(1)
    n_j = phi n_{j-1} + sqrt(1 - phi^2) std xi_j, phi = exp(-2 pi f_c T_c) (a first-order low-pass with
    the same standard deviation)."""
    std = np.array(unc.eta_std + unc.v_std, dtype=float)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, 1)))
    xi = rng.standard_normal((n_samples, 6))
    if unc.bandwidth_hz is None:
        return xi * std
    phi = math.exp(-2.0 * math.pi * unc.bandwidth_hz * period)
    out = np.empty_like(xi)
    out[0] = xi[0]
    c = math.sqrt(1.0 - phi * phi)
    for j in range(1, n_samples):
        out[j] = phi * out[j - 1] + c * xi[j]
    return out * std
