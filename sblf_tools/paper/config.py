"""Scenario configuration: the paper's Section IV as defaults, TOML in and out, validation.

The configuration is a nested mapping that mirrors the TOML file a user edits
(``sblf config show`` prints it). :func:`resolve` merges a user mapping into the
defaults and validates every value *before* any symbolic or numerical work starts;
errors name the key, the offending value and the valid range.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ..model.reference import PAPER_AMPLITUDE, paper_reference_closed_form
from ..model.vessel import AXES
from ..util.errors import ConfigError
from ..util.toml import merge_tables
from .config_checks import (
    cfg_choice,
    cfg_int,
    cfg_positive_vector,
    cfg_scalar,
    cfg_spd,
    cfg_tau_max,
    cfg_vector,
)

__all__ = [
    "ConfigError",
    "Scenario",
    "default_config",
    "resolve",
    "scenario_from_config",
    "LAWS",
    "VARIANTS",
    "SCENARIOS",
    "scenario_overlay",
]

LAWS = ("sblf-ideal", "sblf-nn", "quad-ideal", "quad-nn")
VARIANTS = ("printed", "corrected", "minimal")


def default_config() -> dict[str, Any]:
    """The paper's Section IV scenario (Zhao, He, Ge 2014) as a nested mapping."""
    return {
        "seed": 0,
        "vessel": {
            # "skjetne2005": M from the published Cybership II coefficients (m23 = m*xg - Y_rdot
            # = 1.0948); "m23-1.0115": the M that many follow-up papers print. See vessel.py.
            "parameter_set": "skjetne2005",
        },
        "disturbance": {
            # The paper gives no disturbance (Sec. IV): none by default. "sinusoid" adds
            # d_i(t) = amplitude_i * sin(frequency_i * t + phase_i) in the body frame [N, N, N m].
            "model": "none",
            "amplitude": [0.0, 0.0, 0.0],
            "frequency": [0.0, 0.0, 0.0],
            "phase": [0.0, 0.0, 0.0],
        },
        "reference": {
            # eq. (35): eta_xd = 0.5 sin 0.5t, eta_yd = 10 cos 1.1t, eta_psid = pi/2 sin t
            "kind": "paper-eq35",
        },
        "constraints": {
            # Sec. IV: |eta| < Nc1 = [0.7, 11.0, 3pi/4], A0 = [0.5, 10.0, pi/2]; Nb1 = Nc1 - A0.
            "Nc1": [0.7, 11.0, 3.0 * math.pi / 4.0],
            "A0": [0.5, 10.0, math.pi / 2.0],
        },
        "initial": {
            # Sec. IV: eta(0) = [0.0500, 9.5000, 0.0873], v(0) = [0.2, 0.0, 0.0]
            "eta0": [0.05, 9.5, 0.0873],
            "v0": [0.2, 0.0, 0.0],
        },
        "gains": {
            # Sec. IV: K1 = diag([1, 1, 1]), K2 = diag([1100, 1600, 110])
            "K1": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            "K2": [[1100.0, 0.0, 0.0], [0.0, 1600.0, 0.0], [0.0, 0.0, 110.0]],
        },
        "nn": {
            # Sec. IV prints "12 x 512" centres with elements +-1 but weight vectors of 50, 100 and
            # 200 entries. Default: 512 nodes per output (the centre matrix), shared centres;
            # nodes = [50, 100, 200] selects the weight-vector reading (first l_j centres).
            "nodes": [512, 512, 512],
            # "random-pm1": each element +-1 drawn with the scenario seed; "corners-pm1": the
            # first l corners of {-1, 1}^12 in binary order.
            "centres": "random-pm1",
            # "random-box" (not the paper's): element j uniform in [-centre_box_j, centre_box_j]. Default
            # half-ranges: the range of Z = [eta; v; alpha1; alpha1_dot] along the paper's reference
            # (measured on the paper-high-gain run, rounded up).
            "centre_box": [0.5, 10.0, 1.6, 11.0, 11.0, 2.2, 11.0, 11.0, 1.6, 17.0, 14.0, 2.2],
            "width": 50.0,  # sigma_k, Sec. IV: "all 50"
            "gamma": [0.01, 0.01, 0.01],  # Gamma_i = gamma_i * I, Sec. IV: Gamma_i = 0.01
            "sigma": [0.1, 0.1, 0.1],  # sigma-modification varsigma_i, eq. (21), Sec. IV: 0.1
            "W0": 0.0,  # W_j(0): zero vectors, Sec. IV
            # false: W_hat_dot = 0, so W_hat stays W0 (W0 = 0: the same gains with no network at
            # all); the learning diagnostics' no-NN baseline.
            "adapt": True,
        },
        "actuator": {
            # Per-axis saturation |tau_i| <= tau_max_i [N, N, N m] applied between the law and the
            # plant (every backend and the generated C). The paper states no limit: [] = none.
            "tau_max": [],
        },
        "pinv": {
            # (z2^T)^dagger in eq. (20). "exact": z2/|z2|^2 (0 at z2 = 0), discontinuous;
            # "regularised": z2/(|z2|^2 + delta). delta in (m/s)^2.
            "mode": "regularised",
            "delta": 1e-6,
        },
        "interpretation": {
            # eq. (20), second (z2^T)^dagger term: its denominator prints N_b1^T I_psi N_b1 - z1^T I_y z1,
            # an evident typo for I_y (the other terms and eq. (24) use one axis throughout).
            # "y" = the evident intent (default); "psi" = the literal print.
            "eq20_y_denominator": "y",
        },
        "sim": {
            "t_final": 100.0,  # s
            "dt": 1e-3,  # s, fixed step
            "method": "rk4",  # "rk4" | "euler"
            "store_every": 10,  # keep every k-th step in trajectory.npz
            "divergence_limit": 1e8,  # |state| beyond this stops the run as diverged
        },
    }


# Named scenarios: overlays on default_config(). "_variant" is the law variant the scenario was
# tuned for (not a configuration key). "paper-tuned" is the pick of the design study in
# reports/paper/report.md (sblf sweep, nn.gamma x gains.K2_scale, 100 s, sblf-nn printed): among the
# points with max_i |z1_i|/Nb_i <= 0.9, the one with the smallest peak |tau| (report.TUNING_RULE).
_HIGH_GAIN = {
    "_variant": "printed",
    "_sweep_point": {"nn.gamma": 10.0, "gains.K2_scale": 3.0},
    "nn": {"gamma": [10.0, 10.0, 10.0]},  # Gamma_i = 10 I (paper: 0.01 I)
    "gains": {"K2": [[3300.0, 0.0, 0.0], [0.0, 4800.0, 0.0], [0.0, 0.0, 330.0]]},  # 3 x the paper's K2
}
# "paper-high-gain" keeps the constraints by high gain, not by learning: its 512 width-50 nodes stay within
# [0.75, 0.92] over the whole run, so W^T S acts as a leaky integral of z2 (a PI loop); see
# reports/paper/learning.json. "paper-tuned" is its former name, kept as an alias.
# "nn-box": a setting in which the network measurably learns (reports/paper/learning.json): 64 nodes per
# output with centres spread over the input range (random-box), width 20, K2 = 10 x the paper's,
# Gamma_i = 2 K2_i / lambda_1 (lambda_1 the largest eigenvalue of the basis Gram matrix along the
# trajectory, so that the network's fastest mode adapts at ~2 1/s per unit gain), varsigma ~ 0.
SCENARIOS: dict[str, dict] = {
    "paper": {"_variant": "printed"},
    "paper-high-gain": _HIGH_GAIN,
    "paper-tuned": _HIGH_GAIN,
    "nn-box": {
        "_variant": "printed",
        "nn": {"nodes": [64, 64, 64], "centres": "random-box", "width": 20.0,
               "gamma": [5480.0, 7980.0, 548.0], "sigma": [1e-8, 1e-8, 1e-8]},
        "gains": {"K2": [[11000.0, 0.0, 0.0], [0.0, 16000.0, 0.0], [0.0, 0.0, 1100.0]]},  # 10 x the paper's K2
    },
}


def scenario_overlay(name: str) -> dict:
    """The configuration overlay of a named scenario (see SCENARIOS)."""
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; valid: {', '.join(SCENARIOS)}")
    return copy.deepcopy({k: v for k, v in SCENARIOS[name].items() if not k.startswith("_")})


@dataclass(frozen=True)
class Scenario:
    """Validated numerical scenario (SI units: m, rad, s, N, N m)."""

    seed: int
    parameter_set: str
    disturbance_model: str
    disturbance_amplitude: np.ndarray
    disturbance_frequency: np.ndarray  # rad/s
    disturbance_phase: np.ndarray  # rad
    reference_kind: str
    Nc1: np.ndarray
    A0: np.ndarray
    Nb: np.ndarray  # Nb1 = Nc1 - A0, the bound on |z1| (eq. (8))
    eta0: np.ndarray
    v0: np.ndarray
    K1: np.ndarray
    K2: np.ndarray
    nodes: tuple[int, int, int]
    centres: str
    centre_box: np.ndarray  # half-ranges of the random-box centres (12)
    width: float
    gamma: np.ndarray
    sigma: np.ndarray
    W0: float
    nn_adapt: bool  # False: W_hat_dot = 0 (no learning)
    tau_max: np.ndarray | None  # actuator saturation |tau_i| <= tau_max_i [N, N, N m]; None: no limit
    pinv_mode: str
    pinv_delta: float
    eq20_y_denominator: str
    t_final: float
    dt: float
    method: str
    store_every: int
    divergence_limit: float

    @property
    def n_steps(self) -> int:
        return int(round(self.t_final / self.dt))


def scenario_from_config(cfg: dict) -> Scenario:
    """Validate a fully merged configuration and turn it into a :class:`Scenario`."""
    seed = cfg["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"'seed' = {seed!r} is out of range; valid: an integer >= 0")
    Nc1 = cfg_vector(cfg, "constraints", "Nc1")
    A0 = cfg_vector(cfg, "constraints", "A0")
    Nb = Nc1 - A0
    for i, axis in enumerate(AXES):
        if Nc1[i] <= 0.0:
            raise ConfigError(
                f"constraints.Nc1[{i}] ({axis}) = {Nc1[i]:.6g} is out of range; valid: Nc1 > 0 (|eta_{axis}| < Nc1)"
            )
        if A0[i] < 0.0:
            raise ConfigError(
                f"constraints.A0[{i}] ({axis}) = {A0[i]:.6g} is out of range; valid: A0 >= 0 (|eta_d,{axis}| <= A0)"
            )
        if Nb[i] <= 0.0:
            raise ConfigError(
                f"Nb1[{axis}] = constraints.Nc1[{i}] - constraints.A0[{i}] = {Nc1[i]:.6g} - {A0[i]:.6g} = {Nb[i]:.6g} "
                f"is out of range; valid: Nb1 > 0 (Nc1 > A0)"
            )
    nodes = cfg["nn"]["nodes"]
    if isinstance(nodes, int) and not isinstance(nodes, bool):
        nodes = [nodes] * 3
    if (
        not isinstance(nodes, list)
        or len(nodes) != 3
        or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in nodes)
    ):
        raise ConfigError(f"'nn.nodes' = {cfg['nn']['nodes']!r} is out of range; valid: 3 integers >= 1 (or one)")
    if max(nodes) > MAX_NODES:
        raise ConfigError(f"'nn.nodes' = {cfg['nn']['nodes']!r} is out of range; valid: 1 to {MAX_NODES} nodes per "
                          f"output (the closed loop carries 6 + sum(nodes) states and its generated C grows with them)")
    gamma = cfg_vector(cfg, "nn", "gamma", broadcast=True)
    sigma = cfg_vector(cfg, "nn", "sigma", broadcast=True)
    for name, arr in (("gamma", gamma), ("sigma", sigma)):
        if np.any(arr <= 0.0):
            raise ConfigError(f"'nn.{name}' = {arr.tolist()} is out of range; valid: every entry > 0")
    dist_amp = cfg_vector(cfg, "disturbance", "amplitude")
    tau_max = cfg_tau_max(cfg)
    adapt = cfg["nn"]["adapt"]
    if not isinstance(adapt, bool):
        raise ConfigError(f"'nn.adapt' = {adapt!r} is out of range; valid: true or false")
    sc = Scenario(
        seed=seed,
        parameter_set=cfg_choice(cfg, "vessel", "parameter_set"),
        disturbance_model=cfg_choice(cfg, "disturbance", "model"),
        disturbance_amplitude=dist_amp,
        disturbance_frequency=cfg_vector(cfg, "disturbance", "frequency"),
        disturbance_phase=cfg_vector(cfg, "disturbance", "phase"),
        reference_kind=cfg_choice(cfg, "reference", "kind"),
        Nc1=Nc1,
        A0=A0,
        Nb=Nb,
        eta0=cfg_vector(cfg, "initial", "eta0"),
        v0=cfg_vector(cfg, "initial", "v0"),
        K1=cfg_spd(cfg, "K1"),
        K2=cfg_spd(cfg, "K2"),
        nodes=tuple(int(n) for n in nodes),
        centres=cfg_choice(cfg, "nn", "centres"),
        centre_box=cfg_positive_vector(cfg, "nn", "centre_box", 12),
        width=cfg_scalar(cfg, "nn", "width", 0.0),
        gamma=gamma,
        sigma=sigma,
        W0=cfg_scalar(cfg, "nn", "W0"),
        nn_adapt=adapt,
        tau_max=tau_max,
        pinv_mode=cfg_choice(cfg, "pinv", "mode"),
        pinv_delta=cfg_scalar(cfg, "pinv", "delta", 0.0, strict=False),
        eq20_y_denominator=cfg_choice(cfg, "interpretation", "eq20_y_denominator"),
        t_final=cfg_scalar(cfg, "sim", "t_final", 0.0),
        dt=cfg_scalar(cfg, "sim", "dt", 0.0),
        method=cfg_choice(cfg, "sim", "method"),
        store_every=cfg_int(cfg, "sim", "store_every", 1),
        divergence_limit=cfg_scalar(cfg, "sim", "divergence_limit", 0.0),
    )
    if sc.pinv_mode == "regularised" and sc.pinv_delta <= 0.0:
        raise ConfigError(
            f"'pinv.delta' = {sc.pinv_delta!r} is out of range for pinv.mode = 'regularised'; valid: delta > 0"
        )

    check_paper_reference_fits(A0, sc.eta0, sc.Nb, "constraints.A0", "initial.eta0")
    check_time_grid(sc)
    return sc


def check_paper_reference_fits(A0, eta0, Nb, A0_name: str, eta0_name: str) -> None:
    """The reference eq. (35) against the scenario: Assumption 2 / Sec. IV (|eta_d,i(t)| <= A0_i for all t; the eq.
    (35) amplitudes are exact) and z1(0) = eta0 - eta_d(0) inside the barrier. ``A0_name``, ``eta0_name``: how
    the message names the two values (configuration keys, or Scenario fields)."""
    eta0, Nb = np.asarray(eta0, dtype=float), np.asarray(Nb, dtype=float)
    for i, axis in enumerate(AXES):
        if A0[i] < PAPER_AMPLITUDE[i]:
            raise ConfigError(
                f"{A0_name}[{i}] ({axis}) = {A0[i]:.6g} is below the amplitude of the reference eq. (35), "
                f"max_t |eta_d,{axis}(t)| = {PAPER_AMPLITUDE[i]:.6g}; valid: A0 >= {PAPER_AMPLITUDE[i]:.6g} "
                f"(Assumption 2: |eta_d| <= A0, which makes |z1| < Nb1 imply |eta| < Nc1)"
            )
    eta_d0 = paper_reference_closed_form(np.array([0.0]))[0][:, 0]
    z1_0 = eta0 - eta_d0
    for i, axis in enumerate(AXES):
        if abs(z1_0[i]) >= Nb[i]:
            raise ConfigError(
                f"{eta0_name}[{i}] = {eta0[i]:.6g} puts z1_{axis}(0) = eta0 - eta_d(0) = {z1_0[i]:.6g} outside the "
                f"barrier; valid: |z1_{axis}(0)| < Nb1[{axis}] = {Nb[i]:.6g}, i.e. eta0[{i}] in "
                f"({eta_d0[i] - Nb[i]:.6g}, {eta_d0[i] + Nb[i]:.6g})"
            )


# Budgets of one run, checked before any work (a horizon of 1e12 s or a step of 1e-300 s would otherwise
# fill the memory with stored rows until the machine gives up).
MAX_STEPS = 10**8  # ~50 min of the paper's 1542-state loop at ~30 us per RK4 step (benchmarks/RESULTS.md)
MAX_STORED_ROWS = 2 * 10**6  # trajectory.npz rows: ~45 doubles each, ~0.7 GB in memory
MAX_NODES = 4096  # RBF nodes per output


def check_time_grid(sc: Scenario) -> None:
    """dt must divide t_final (t_k = k dt end exactly at the horizon); steps and stored rows within budget."""
    if sc.dt > sc.t_final:
        raise ConfigError(f"'sim.dt' = {sc.dt!r} is out of range; valid: 0 < dt <= sim.t_final = {sc.t_final!r}")
    steps = sc.t_final / sc.dt
    if steps > MAX_STEPS:
        raise ConfigError(
            f"sim.t_final / sim.dt = {sc.t_final!r} / {sc.dt!r} = {steps:.4g} steps exceeds the budget of one run; "
            f"valid: at most {MAX_STEPS:.0e} steps (a shorter horizon or a larger dt)")
    n = round(steps)
    if abs(steps - n) > 1e-9 * max(1.0, steps):
        lo, hi = max(1, math.floor(steps)) * sc.dt, math.ceil(steps) * sc.dt
        raise ConfigError(
            f"'sim.t_final' = {sc.t_final!r} is not a whole number of steps of 'sim.dt' = {sc.dt!r} "
            f"({steps:.6g} steps); valid: t_final = k dt for an integer k, e.g. {lo:.6g} or {hi:.6g} s")
    rows = n // sc.store_every + 2
    if rows > MAX_STORED_ROWS:
        raise ConfigError(
            f"{n} steps stored every {sc.store_every} give {rows} trajectory rows, beyond the budget of "
            f"{MAX_STORED_ROWS:.0e}; valid: sim.store_every >= {math.ceil(n / (MAX_STORED_ROWS - 2))} (or fewer steps)")


def resolve(user: Mapping | None = None, overrides: Mapping | None = None) -> tuple[dict, Scenario]:
    """Merge ``user`` then ``overrides`` into the defaults; validate; return (config, scenario)."""
    cfg = default_config()
    for name, layer in (("user configuration", user), ("overrides", overrides)):
        if layer is not None and not isinstance(layer, Mapping):
            raise ConfigError(f"the {name} = {layer!r:.60} ({type(layer).__name__}) is not valid; valid: a mapping of "
                              f"sections, e.g. {{'sim': {{'t_final': 10.0}}}}")
        if layer:
            cfg = merge_tables(cfg, layer)
    return cfg, scenario_from_config(cfg)


