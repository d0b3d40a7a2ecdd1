"""The error-controlled reference integrator against solutions whose truth is known independently.

- a closed loop with a closed-form solution (quad-ideal law on an exactly known vessel with diagonal
  M, K1, K2 and a constant heading reference: the error dynamics are linear, solved by expm);
- fixed-step RK4 at small dt (fourth order visible against the reference; tolerance from Richardson);
- event location: the located contact time against the closed-form crossing time, and a barrier law's
  stop state against eta - eta_d(t_c) from the hand-written eq. (35);
- the printed adaptive law's breakdown (graze of the psi barrier, then step collapse), by two methods;
- option validation.
"""

from __future__ import annotations

import math
import warnings

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq, minimize_scalar

import sblf_tools as sb
from sblf_tools import codegen
from sblf_tools.model.reference import paper_reference_closed_form
from sblf_tools.paper.preparation import prepare
from sblf_tools.run import make_backend, run, run_reference
from sblf_tools.sim.reference_integrator import ReferenceOptions, casadi_evaluator, integrate_reference


def _need_cc():
    if not codegen.compiler_available():
        pytest.skip("no working C compiler (set CC or install gcc)")


# =================================================================================================
# a closed loop with a closed-form solution
# =================================================================================================
#
# quad-ideal law (18) re-derived for V1 = 1/2 z1^T z1 on an exactly known vessel:
#   alpha1 = J^T (-K1 z1 + eta_d_dot),  tau = C v + D v + M alpha1_dot - K2 z2 - J^T z1.
# With z1 = eta - eta_d, z2 = v - alpha1 and eta_dot = J v:
#   z1_dot = J (z2 + alpha1) - eta_d_dot = -K1 z1 + J z2,
#   M z2_dot = M v_dot - M alpha1_dot = tau - C v - D v - M alpha1_dot = -K2 z2 - J^T z1.
# (So z2(0) = 0 does NOT give z1 = z1(0) exp(-K1 t): z2 is driven by -M^-1 J^T z1.)
# With M, K1, K2 diagonal the heading pair (z1_psi, z2_psi) obeys its own linear ODE (J^T's third
# row is e3): started at 0 it stays 0, so psi = psi_d = PSI and J = R(PSI) is constant. The (x, y)
# errors then obey the constant-coefficient linear ODE
#   d/dt [z1_xy; z2_xy] = A [z1_xy; z2_xy],  A = [[-K1, R], [-M^-1 R^T, -M^-1 K2]]  (R = R(PSI) 2x2),
# solved by the matrix exponential. The plant itself stays nonlinear (C(v), quadratic D(v)).

PSI = 0.3  # rad, constant heading reference
M_DIAG = np.array([25.0, 35.0, 3.0])
K1_DIAG = np.array([1.0, 2.0, 1.0])
K2_DIAG = np.array([20.0, 30.0, 5.0])


def _rot(psi):
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def linear_loop():
    prep = prepare({"gains": {"K1": K1_DIAG.tolist(), "K2": K2_DIAG.tolist()}}, "quad-ideal", "printed")

    def C(v):
        u, w = v[0], v[1]
        return ca.vertcat(ca.horzcat(0, 0, -M_DIAG[1] * w), ca.horzcat(0, 0, M_DIAG[0] * u),
                          ca.horzcat(M_DIAG[1] * w, -M_DIAG[0] * u, 0))

    def D(v):
        return ca.diag(ca.vertcat(0.7, 0.9, 1.9) + ca.vertcat(1.3, 36.0, 0.75) * ca.fabs(v) + 5.9 * v**2)

    vessel = sb.custom_vessel(np.diag(M_DIAG), C=C, D=D)
    t = vessel.t
    ref = sb.reference_from_expr(t, ca.vertcat(0.5 * ca.sin(0.5 * t), 10.0 * ca.cos(1.1 * t), PSI + 0.0 * t))
    loop = sb.build_closed_loop(sb.build_design(prep.scenario, "quad-ideal", "printed", vessel=vessel, reference=ref))
    return prep, loop


def _x0(loop, z1, z2):
    """State with the given errors at t = 0 (eta_d(0) = [0, 10, PSI], eta_d_dot(0) = [0.25, 0, 0])."""
    eta_d0, eta_d_dot0 = np.array([0.0, 10.0, PSI]), np.array([0.25, 0.0, 0.0])
    alpha1 = _rot(PSI).T @ (-K1_DIAG * z1 + eta_d_dot0)
    return loop.initial_state(eta_d0 + z1, alpha1 + z2)


def _exact_errors(ts, z1_0, z2_0):
    """(z1_xy, z2_xy)(t) of the linear error dynamics, by the matrix exponential."""
    R = _rot(PSI)[:2, :2]
    A = np.block([[-np.diag(K1_DIAG[:2]), R], [-R.T / M_DIAG[:2, None], -np.diag(K2_DIAG[:2] / M_DIAG[:2])]])
    y0 = np.concatenate([z1_0[:2], z2_0[:2]])
    ys = np.array([expm(A * tt) @ y0 for tt in np.atleast_1d(ts)])
    return ys[:, :2], ys[:, 2:]


def test_reference_integrator_reproduces_the_closed_form_solution(linear_loop):
    _, loop = linear_loop
    z1_0, z2_0 = np.array([0.1, -0.3, 0.0]), np.array([0.2, 0.1, 0.0])
    store_dt = 0.05
    res = integrate_reference(loop, _x0(loop, z1_0, z2_0), 5.0, casadi_evaluator(loop), ReferenceOptions(),
                              store_dt=store_dt)
    assert res.status == "completed", res.message
    ts = res.arrays["t"]
    # rows on the grid t = j store_dt (no barrier approached here, so no extra rows)
    np.testing.assert_allclose(ts, store_dt * np.arange(len(ts)), rtol=0, atol=1e-12)
    assert ts[-1] == pytest.approx(5.0, abs=1e-12) and len(ts) == 101
    z1_exact, z2_exact = _exact_errors(ts, z1_0, z2_0)
    scale = np.abs(np.concatenate([z1_0, z2_0])).max()
    # rtol 1e-10 per step; the global error stays below 1e-8 of the initial error (measured 1e-9)
    err_z1 = np.abs(res.arrays["z1"][:, :2] - z1_exact).max()
    err_z2 = np.abs(res.arrays["z2"][:, :2] - z2_exact).max()
    assert err_z1 <= 1e-8 * scale, err_z1
    assert err_z2 <= 1e-8 * scale, err_z2
    # the heading pair stays at its equilibrium, and eta = eta_d + z1 exactly along the way
    assert np.abs(res.arrays["z1"][:, 2]).max() <= 1e-12 and np.abs(res.arrays["z2"][:, 2]).max() <= 1e-12
    eta_d = np.stack([0.5 * np.sin(0.5 * ts), 10.0 * np.cos(1.1 * ts), np.full_like(ts, PSI)], axis=1)
    np.testing.assert_allclose(res.arrays["eta"][:, :2], eta_d[:, :2] + z1_exact, rtol=0, atol=1e-8 * scale)
    # the errors decay (all eigenvalues of A have negative real part), so the test is not trivially near 0
    assert np.abs(z1_exact[-1]).max() < 0.05 * np.abs(z1_0).max() and np.abs(z1_exact[10]).max() > 0.1 * scale


def test_event_location_against_the_closed_form_crossing_time(linear_loop):
    """quad law (not terminal): a large initial z2_x pushes z1_x through Nb_x = 0.2 m; the contact time
    located on the dense output equals the root of the closed-form z1_x(t) - Nb_x."""
    prep, loop = linear_loop
    Nb_x = float(prep.scenario.Nb[0])
    z1_0, z2_0 = np.array([0.15, 0.0, 0.0]), np.array([0.6, 0.0, 0.0])
    res = integrate_reference(loop, _x0(loop, z1_0, z2_0), 3.0, casadi_evaluator(loop), ReferenceOptions())
    assert res.status == "completed"  # the quadratic law records the contact and goes on
    events = res.extra["events"]
    assert len(events) == 1 and events[0]["axis"] == "x"
    t_loc = events[0]["t"]
    assert res.metrics["first_violation_t"] == t_loc

    def f(tt):
        return _exact_errors(tt, z1_0, z2_0)[0][0, 0] - Nb_x

    grid = np.linspace(0.0, 1.0, 1001)
    j = int(np.argmax([f(tt) > 0 for tt in grid]))
    t_exact = brentq(f, grid[j - 1], grid[j], xtol=1e-15, rtol=4 * np.finfo(float).eps)
    assert abs(t_loc - t_exact) <= 1e-9 * t_exact, (t_loc, t_exact)
    assert abs(abs(_exact_errors(t_loc, z1_0, z2_0)[0][0, 0]) / Nb_x - 1.0) <= 1e-9
    # the recorded overshoot beyond the barrier, max_t z1_x / Nb_x: the closest-approach refinement works on
    # gaps in (0, 0.5) only, so beyond a barrier the peak is the best of 8 dense-output samples per step
    # (measured 7.5e-6 relative below the closed form's): a lower bound, close to it
    grid = np.linspace(0.0, 1.0, 201)
    k = int(np.argmax(_exact_errors(grid, z1_0, z2_0)[0][:, 0]))
    best = minimize_scalar(lambda tt: -_exact_errors(tt, z1_0, z2_0)[0][0, 0], bounds=(grid[k - 1], grid[k + 1]),
                           method="bounded", options={"xatol": 1e-12})
    peak = -best.fun / Nb_x
    assert peak - 1e-4 * peak <= res.metrics["max_ratio"][0] <= peak + 1e-9, (res.metrics["max_ratio"][0], peak)


# =================================================================================================
# a barrier law that genuinely crosses (sblf-ideal with an actuator limit it cannot track under)
# =================================================================================================

SATURATED = {"sim": {"t_final": 5.0}, "actuator": {"tau_max": [50.0, 50.0, 5.0]}}


@pytest.fixture(scope="module")
def saturated_crossing():
    prep = prepare(SATURATED, "sblf-ideal", "printed")
    return prep, run_reference(prep, "casadi")


def test_barrier_event_state_lies_on_the_barrier(saturated_crossing):
    """The stop state stored at the located time t_c: |eta_y - eta_d,y(t_c)| = Nb_y, with eta_d from the
    hand-differentiated eq. (35); the fixed-step RK4 run crosses at the first step after t_c."""
    prep, ref = saturated_crossing
    assert ref.status == "barrier" and ref.extra["verdict"]["class"] == "crossed"
    stop = ref.extra["stop"]
    assert stop["axis"] == "y" and ref.extra["events"][0]["t"] == stop["t"]
    t_c = stop["t"]
    rows = np.flatnonzero(ref.arrays["t"] == t_c)
    assert len(rows) == 1
    eta = ref.arrays["eta"][rows[0]]
    z1 = eta - paper_reference_closed_form(np.array([t_c]))[0][:, 0]
    Nb = prep.scenario.Nb
    assert abs(abs(z1[1]) / Nb[1] - 1.0) <= 1e-9, z1
    assert np.all(np.abs(z1[[0, 2]]) < Nb[[0, 2]])  # the other axes inside
    assert ref.metrics["first_violation_t"] == t_c
    fixed, _ = run(prep, backend="casadi", recheck=False)
    dt = prep.scenario.dt
    assert fixed.status == "barrier" and fixed.extra["stop"]["axis"] == "y"
    assert 0.0 <= fixed.extra["stop"]["t"] - t_c <= dt + 1e-12, (fixed.extra["stop"]["t"], t_c)


def test_barrier_stop_keeps_no_rows_beyond_the_event(saturated_crossing):
    """For a barrier law the contact is terminal ('the SBLF is undefined beyond'): the stored trajectory
    ends at t_c and the every-step extrema stop there too (max |z1_y|/Nb_y = 1 at t_c)."""
    prep, ref = saturated_crossing
    t_c = ref.extra["stop"]["t"]
    ts = ref.arrays["t"]
    assert ts[-1] == t_c, f"{np.sum(ts > t_c)} stored rows after the barrier stop at t_c = {t_c!r}: {ts[ts > t_c]}"
    ratio = np.abs(ref.arrays["z1"]) / prep.scenario.Nb
    assert ratio.max() <= 1.0 + 1e-9
    assert ref.metrics["max_ratio"][1] == pytest.approx(1.0, abs=1e-9)
    assert ref.metrics["min_gap_t"][1] == pytest.approx(t_c, abs=1e-12)


# =================================================================================================
# against fixed-step RK4
# =================================================================================================


def test_fixed_step_rk4_converges_to_the_reference_at_fourth_order():
    """sblf-ideal corrected over 2 s: |RK4_dt - reference| at the common rows t = 0.02 k shrinks like dt^4,
    and at dt = 1e-3 it lies within 1.5x Richardson's estimate of RK4's own error there."""
    states = {}
    for dt in (4e-3, 2e-3, 1e-3, 5e-4):
        prep = prepare({"sim": {"t_final": 2.0, "dt": dt, "store_every": int(round(0.02 / dt))}}, "sblf-ideal",
                       "corrected")
        res, _ = run(prep, backend="casadi")
        assert res.status == "completed"
        np.testing.assert_allclose(res.arrays["t"], 0.02 * np.arange(101), rtol=0, atol=1e-12)
        states[dt] = np.hstack([res.arrays["eta"], res.arrays["v"]])
    ref = run_reference(prep, "casadi")  # store_dt = dt * store_every = 0.02 s
    assert ref.status == "completed" and ref.extra["verdict"]["class"] == "kept"
    t_ref = ref.arrays["t"]
    assert len(t_ref) == 101  # grid only: no barrier approached
    np.testing.assert_allclose(t_ref, 0.02 * np.arange(101), rtol=0, atol=1e-12)
    x_ref = np.hstack([ref.arrays["eta"], ref.arrays["v"]])
    err = {dt: np.abs(x - x_ref).max() for dt, x in states.items()}
    dts = np.array([4e-3, 2e-3, 1e-3])
    slope = np.polyfit(np.log(dts), np.log([err[d] for d in dts]), 1)[0]
    assert abs(slope - 4.0) < 0.3, (slope, err)
    richardson = 16.0 / 15.0 * np.abs(states[1e-3] - states[5e-4]).max()  # RK4's error at dt = 1e-3
    assert err[1e-3] <= 1.5 * richardson, (err[1e-3], richardson)
    assert err[1e-3] >= 0.5 * richardson  # and the reference is far more accurate than that error


# =================================================================================================
# the printed adaptive law: graze of the psi barrier, then breakdown
# =================================================================================================
#
# Measured: the phenomenon does not depend on the network size (nn.nodes = [4, 4, 4]: fixed-step stop at
# t = 0.873 s, graze at 0.87220 s with gap 7.6e-9, breakdown at 1.53077 s; paper's 512 nodes: 0.875 s,
# 0.87460 s with 9.2e-9, 1.53151 s). The small network runs in a few seconds; the paper's is `slow`.

SMALL_NN = {"sim": {"t_final": 3.0}, "nn": {"nodes": [4, 4, 4]}}


def _check_breakdown(prep, backend, t_graze, t_breakdown, second="Radau"):
    ref = run_reference(prep, backend)
    m, stop, verdict = ref.metrics, ref.extra["stop"], ref.extra["verdict"]
    assert ref.status == "unresolved" and verdict["class"] == "unresolved", ref.message
    assert "breakdown" in stop["reason"]
    # never crossed: no contact event, no violation, every gap positive
    assert ref.extra["events"] == [] and m["first_violation_t"] is None
    assert all(g > 0.0 for g in m["min_gap"])
    assert m["constraint_violated"] is None and "unresolved" in m["constraint_violated_reason"]
    # the graze: closest psi approach, located between steps, at the measured time
    assert 0.0 < m["min_gap"][2] < 1e-4
    assert m["min_gap_t"][2] == pytest.approx(t_graze, abs=2e-5)
    # independently, from the stored rows (near-contact rows are every accepted step) and eq. (35) by hand
    ts = ref.arrays["t"]
    gaps = 1.0 - np.abs(ref.arrays["eta"] - paper_reference_closed_form(ts)[0].T) / prep.scenario.Nb
    near = np.abs(ts - t_graze) < 0.01
    assert gaps[near, 2].min() < 1e-4 and gaps[near, 2].min() >= m["min_gap"][2] - 1e-15
    assert np.all(gaps[:, 2] > 0.0)
    # the breakdown: the y gap has collapsed at the last state, which is the stop time
    assert stop["t"] == pytest.approx(t_breakdown, rel=1e-5) and stop["axis"] == "y"
    assert ts[-1] == stop["t"] and 0.0 < gaps[-1, 1] < 1e-8
    assert stop["gap_at_stop"][1] == pytest.approx(gaps[-1, 1], abs=1e-12)
    # a second, implicit method (exact sparse Jacobian) breaks down at the same time
    ref2 = run_reference(prep, backend, ReferenceOptions(method=second))
    assert ref2.status == "unresolved"
    assert abs(ref2.extra["stop"]["t"] - stop["t"]) <= 1e-6 * stop["t"], (ref2.extra["stop"]["t"], stop["t"])
    assert ref2.metrics["min_gap_t"][2] == pytest.approx(m["min_gap_t"][2], abs=1e-8)
    return ref


@pytest.mark.needs_cc
def test_printed_nn_law_grazes_psi_then_breaks_down_small_network():
    _need_cc()
    prep = prepare(SMALL_NN, "sblf-nn", "printed")
    _check_breakdown(prep, make_backend(prep, "c"), t_graze=0.87220, t_breakdown=1.53077)


@pytest.mark.needs_cc
@pytest.mark.slow
def test_printed_nn_law_grazes_psi_then_breaks_down_paper_network():
    """The paper's 1542-state loop (Radau with its 13k-non-zero Jacobian takes ~1 min)."""
    _need_cc()
    prep = prepare({"sim": {"t_final": 3.0}}, "sblf-nn", "printed")
    ref = _check_breakdown(prep, make_backend(prep, "c"), t_graze=0.87460, t_breakdown=1.53151)
    assert ref.metrics["min_gap"][2] < 1e-7


# =================================================================================================
# a model that leaves its domain: the implicit methods must report, not crash
# =================================================================================================


def _sqrt_damping_loop():
    """quad-ideal on a vessel whose damping sqrt(1 - |v_i|) is defined for |v_i| <= 1 only; the law asks
    for a yaw rate above 1 rad/s within 0.03 s, so every integrator meets NaN there."""
    prep = prepare({"sim": {"t_final": 1.0}}, "quad-ideal", "printed")
    vessel = sb.custom_vessel(np.diag([25.0, 35.0, 3.0]), C=lambda v: ca.SX.zeros(3, 3),
                              D=lambda v: ca.diag(1.0 + ca.sqrt(1.0 - ca.fabs(v))))
    loop = sb.build_closed_loop(sb.build_design(prep.scenario, "quad-ideal", "printed", vessel=vessel))
    return prep, loop


@pytest.mark.parametrize("method", ["DOP853", "Radau", "BDF", "LSODA"])
def test_leaving_the_model_domain_is_reported_by_every_method(method):
    prep, loop = _sqrt_damping_loop()
    x0 = loop.initial_state(prep.scenario.eta0, prep.scenario.v0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # sqrt of a negative number inside the RHS
        res = integrate_reference(loop, x0, 1.0, casadi_evaluator(loop), ReferenceOptions(method=method))
    assert res.status in ("unresolved", "nonfinite"), res.message
    assert 0.02 < res.extra["stop"]["t"] < 0.04
    # the last finite stored state is inside the model's domain
    v = res.arrays["v"][np.isfinite(res.arrays["v"]).all(axis=1)]
    assert np.abs(v).max() <= 1.0


# =================================================================================================
# option validation
# =================================================================================================


@pytest.mark.parametrize(
    "kwargs,needles",
    [
        ({"method": "RK4"}, ["'RK4'", "DOP853", "Radau"]),
        ({"rtol": 0.0}, ["rtol", "0.0", "> 0"]),
        ({"rtol": -1e-8}, ["rtol", "-1e-08"]),
        ({"rtol": float("nan")}, ["rtol", "nan"]),
        ({"atol": float("inf")}, ["atol", "inf"]),
        ({"rtol": 1e-14}, ["rtol", "1e-14", "1e-13"]),
        ({"near_gap": 0.0}, ["near_gap", "0.0"]),
        ({"min_step": -1.0}, ["min_step", "-1.0"]),
        ({"stall_steps": 0}, ["stall_steps", "0"]),
        ({"samples": 2.5}, ["samples", "2.5"]),
        ({"max_steps": True}, ["max_steps", "True"]),
        ({"switch_window": 0}, ["switch_window", "0"]),
        ({"max_wall_s": 0.0}, ["max_wall_s", "0.0"]),
        ({"switch_mean_step": float("nan")}, ["switch_mean_step", "nan"]),
    ],
)
def test_reference_options_refuse_bad_values(kwargs, needles):
    with pytest.raises(ValueError) as info:
        ReferenceOptions(**kwargs)
    for needle in needles:
        assert needle in str(info.value), (needle, str(info.value))


def test_reference_options_accept_the_limits():
    assert ReferenceOptions(rtol=1e-13).rtol == 1e-13
    assert ReferenceOptions(min_step=0.0).min_step == 0.0


def test_cli_refuses_bad_reference_options_before_work(tmp_path, capsys):
    from sblf_tools.cli import main

    for argv, needle in ((["--rtol", "nan"], "rtol = nan"), (["--rtol", "1e-15"], "1e-13"),
                         (["--atol", "0"], "atol = 0.0")):
        code = main(["simulate", "--law", "sblf-ideal", "--backend", "casadi", "--integrator", "reference",
                     *argv, "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err
        assert code == 2 and needle in err and "Traceback" not in err, err
        assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("kwargs,needle", [({"t_final": 0.0}, "t_final"), ({"t_final": float("nan")}, "t_final"),
                                           ({"store_dt": -0.1}, "store_dt")])
def test_integrate_reference_refuses_bad_arguments(linear_loop, kwargs, needle):
    _, loop = linear_loop
    args = {"t_final": 1.0, "store_dt": 0.01, **kwargs}
    with pytest.raises(ValueError, match=needle):
        integrate_reference(loop, _x0(loop, np.zeros(3), np.zeros(3)), args["t_final"], casadi_evaluator(loop),
                            store_dt=args["store_dt"])


@pytest.mark.parametrize("kwargs,needle", [({"max_steps": 5}, "5 accepted steps"), ({"max_wall_s": 1e-9}, "wall time")])
def test_exhausted_budgets_end_unresolved_never_completed(linear_loop, kwargs, needle):
    _, loop = linear_loop
    res = integrate_reference(loop, _x0(loop, np.array([0.1, -0.3, 0.0]), np.zeros(3)), 5.0, casadi_evaluator(loop),
                              ReferenceOptions(**kwargs))
    assert res.status == "unresolved" and "budget exhausted" in res.extra["stop"]["reason"]
    assert needle in res.extra["stop"]["reason"]
    assert 0.0 < res.extra["stop"]["t"] < 5.0 and res.arrays["t"][-1] == res.extra["stop"]["t"]
