"""The paper scenario's checks: a Scenario re-validated field by field, the law and variant names, and a
custom reference against the scenario's start (z1(0) inside the barrier) and Assumption 2."""

from __future__ import annotations

import numbers

import casadi as ca
import numpy as np

from ..model.vessel import AXES
from ..util.errors import ConfigError, UsageError
from ..util.validation import check_array, check_choice, check_int, check_number, check_spd, show
from .config import LAWS, MAX_NODES, VARIANTS, Scenario, check_paper_reference_fits, check_time_grid
from .config_checks import CHOICES

__all__ = ["check_reference_start", "check_law", "check_variant", "check_scenario"]


def _inside_barrier_at_start(sc: Scenario, eta_d0: np.ndarray, name: str) -> None:
    """z1(0) = eta0 - eta_d(0) of a custom reference inside the barrier (eq. (35): config.check_paper_reference_fits)."""
    eta0, Nb = np.asarray(sc.eta0, dtype=float), np.asarray(sc.Nb, dtype=float)
    for i, axis in enumerate(AXES):
        z = eta0[i] - eta_d0[i]
        if abs(z) < Nb[i]:
            continue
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
    _inside_barrier_at_start(sc, values[0], name)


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

    The ranges are those of :func:`~sblf_tools.paper.config.scenario_from_config`; messages name the Scenario
    field and its configuration key. ``paper_reference``: also check Assumption 2 (A0 >= the amplitudes of
    eq. (35)) and z1(0) inside the barrier for eq. (35); a custom reference is checked by
    :func:`check_reference_start`.
    """
    if not isinstance(sc, Scenario):
        raise UsageError(f"scenario = {show(sc)} ({type(sc).__name__}) is not a Scenario; valid: a "
                         f"sblf_tools.paper.config.Scenario, e.g. sblf_tools.paper.config.resolve(user_config)[1]")
    E = ConfigError
    check_int(sc.seed, _field("seed"), 0, exc=E)
    for name, key in (("parameter_set", ("vessel", "parameter_set")), ("disturbance_model", ("disturbance", "model")),
                      ("reference_kind", ("reference", "kind")), ("centres", ("nn", "centres")),
                      ("pinv_mode", ("pinv", "mode")), ("method", ("sim", "method")),
                      ("eq20_y_denominator", ("interpretation", "eq20_y_denominator"))):
        check_choice(getattr(sc, name), _field(name), CHOICES[key], exc=E)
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
    check_time_grid(sc)  # config's own: dt divides t_final, step and stored-row budgets (messages: sim.* keys)
    check_number(sc.divergence_limit, _field("divergence_limit"), lo=0.0, exc=E)
    if paper_reference:
        check_paper_reference_fits(A0, sc.eta0, sc.Nb, "Scenario.A0", "Scenario.eta0")
    return sc
