"""Fixed-step simulator: convergence order, the paper scenario under the ideal law, stop conditions, determinism."""

import numpy as np
import pytest

from sblf_tools.paper.preparation import prepare
from sblf_tools.run import run


def _final_state(law, dt, method, t_final=1.0):
    prep = prepare({"sim": {"t_final": t_final, "dt": dt, "method": method, "store_every": 1}}, law, "printed")
    result, _ = run(prep, backend="casadi")
    assert result.status == "completed", result.message
    return np.concatenate([result.arrays["eta"][-1], result.arrays["v"][-1]])


@pytest.mark.parametrize("method,order", [("rk4", 4.0), ("euler", 1.0)])
def test_integrator_order_from_log_log_fit(method, order):
    ref = _final_state("sblf-ideal", 1e-4 if method == "rk4" else 1e-5, "rk4")
    dts = np.array([0.01, 0.005, 0.0025, 0.00125]) if method == "rk4" else np.array([0.004, 0.002, 0.001, 0.0005])
    errs = np.array([np.abs(_final_state("sblf-ideal", dt, method) - ref).max() for dt in dts])
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert abs(slope - order) < 0.3, (slope, errs)


def test_ideal_law_tracks_paper_reference_inside_barriers():
    prep = prepare({"sim": {"t_final": 30.0}}, "sblf-ideal", "printed")
    result, _ = run(prep, backend="casadi")
    m = result.metrics
    assert result.status == "completed"
    assert not m["constraint_violated"] and max(m["max_ratio"]) < 0.6
    z1 = result.arrays["z1"]
    assert np.all(np.abs(z1) < prep.scenario.Nb)
    assert max(m["rms_z1_tail"]) < 1e-8
    # initial error decays: |z1(0)| = [0.05, 0.5, 0.0873]
    assert np.abs(z1[-1]).max() < 1e-8 * np.abs(z1[0]).max()


def test_printed_nn_law_stops_at_the_psi_barrier_with_a_message():
    prep = prepare({"sim": {"t_final": 3.0}}, "sblf-nn", "printed")
    result, _ = run(prep, backend="casadi")
    assert result.status == "barrier"
    assert "psi" in result.message and "t = 0.875" in result.message
    assert result.metrics["first_violation_t"] == pytest.approx(0.875)
    # ... but the fixed-step stop is an artefact: the reference solution grazes psi and breaks down later
    v = result.extra["verdict"]
    assert v["fixed_step_artefact"] is True and v["class"] == "unresolved"
    assert v["fixed_step"]["class"] == "crossed" and v["fixed_step"]["axis"] == "psi"
    assert 0.0 < v["min_gap"][2] < 1e-6 and v["min_gap_t"][2] == pytest.approx(0.8746, abs=1e-3)
    assert result.metrics["constraint_violated"] is None and "unresolved" in result.metrics["constraint_violated_reason"]
    # partial trajectory kept, ending at the crossing
    assert result.arrays["t"][-1] == pytest.approx(0.875)
    assert np.abs(result.arrays["z1"][-1, 2]) >= prep.scenario.Nb[2]
    assert np.all(np.abs(result.arrays["z1"][:-1, 2]) < prep.scenario.Nb[2])


def test_quadratic_design_records_violation_but_continues():
    prep = prepare({"sim": {"t_final": 2.0}}, "quad-nn", "printed")
    result, _ = run(prep, backend="casadi")
    m = result.metrics
    assert result.status == "completed" and result.arrays["t"][-1] == pytest.approx(2.0)
    assert m["constraint_violated"] and 0 < m["first_violation_t"] < 2.0
    ratios = np.abs(result.arrays["z1"]) / prep.scenario.Nb
    assert ratios.max() <= max(m["max_ratio"]) + 1e-12


def test_divergence_and_nonfinite_stop_with_where_and_when():
    # dt = 0.2 s puts K2/M ~ 43 1/s far outside RK4's stability region: the state explodes
    prep = prepare({"sim": {"t_final": 50.0, "dt": 0.2, "store_every": 1}}, "quad-ideal", "printed")
    result, _ = run(prep, backend="casadi")
    assert result.status == "diverged" and "divergence at t = " in result.message
    assert any(lbl in result.message for lbl in ("eta_", "v_"))
    prep = prepare({"sim": {"t_final": 50.0, "dt": 0.2, "store_every": 1, "divergence_limit": 1e308}}, "quad-ideal", "printed")
    result, _ = run(prep, backend="casadi")
    assert result.status == "nonfinite" and "non-finite state at t = " in result.message
    assert result.arrays["t"][-1] < 50.0


def test_two_identical_runs_are_bit_identical(tmp_path):
    outs = []
    for k in range(2):
        prep = prepare({"sim": {"t_final": 0.5}}, "sblf-nn", "printed")
        result, _ = run(prep, backend="casadi", out_dir=str(tmp_path / f"r{k}"))
        outs.append(np.load(tmp_path / f"r{k}" / "trajectory.npz"))
    assert set(outs[0].files) == set(outs[1].files)
    for name in outs[0].files:
        assert np.array_equal(outs[0][name], outs[1][name], equal_nan=True), name


def test_ideal_law_tracks_a_user_reference_on_a_user_vessel():
    import casadi as ca

    import sblf_tools as sb

    prep = prepare({"sim": {"t_final": 5.0}}, "sblf-ideal", "printed")
    vessel = sb.custom_vessel(np.diag([30.0, 40.0, 3.0]), C=lambda v: ca.SX.zeros(3, 3),
                              D=lambda v: ca.diag(ca.vertcat(2.0, 3.0, 1.0) + ca.fabs(v)))
    t = vessel.t
    ref = sb.reference_from_expr(t, ca.vertcat(0.1 * ca.sin(t), 10.0 * ca.cos(0.3 * t), 0.2 * t))
    loop = sb.build_closed_loop(sb.build_design(prep.scenario, "sblf-ideal", "printed", vessel=vessel, reference=ref))
    x0 = loop.initial_state([0.05, 9.7, 0.1], [0.0, 0.0, 0.0])
    result = sb.simulate(loop, x0, 1e-3, 20000, sb.CasadiBackend(loop), store_every=100)
    assert result.status == "completed"
    z1 = result.arrays["z1"]
    assert np.abs(z1[0]).max() > 0.05 and np.abs(z1[-1]).max() < 1e-3 * np.abs(z1[0]).max()
    np.testing.assert_allclose(result.arrays["eta_d"][-1], [0.1 * np.sin(20.0), 10 * np.cos(6.0), 4.0], rtol=1e-12)
