"""Verdict classes of a run (kept, crossed, unresolved, diverged, nonfinite), the fixed-step re-check,
actuator saturation, the A0/Nc1 refusals, strict JSON and max_eta_ratio.

Each class comes from a case whose outcome is known for a reason stated in the test; the re-check is
judged against the reference solution's own events.
"""

from __future__ import annotations

import json
import math
import warnings

import casadi as ca
import numpy as np
import pytest

import sblf_tools as sb
from sblf_tools import codegen
from sblf_tools.cli import main
from sblf_tools.design.prepared import Prepared
from sblf_tools.model.reference import PAPER_AMPLITUDE, paper_reference_closed_form
from sblf_tools.paper.preparation import prepare
from sblf_tools.run import make_backend, run
from sblf_tools.sim.reference_integrator import ReferenceOptions, compiled_evaluator
from sblf_tools.util.errors import ConfigError
from sblf_tools.util.jsonio import dumps_strict

SMALL_NN = [4, 4, 4]  # the printed adaptive law behaves as with 512 nodes (tests/test_reference_integrator.py)


def _need_cc():
    if not codegen.compiler_available():
        pytest.skip("no working C compiler (set CC or install gcc)")


def _toml(tmp_path, text, name="c.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _strict_loads(text):
    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token!r} in run.json")

    return json.loads(text, parse_constant=refuse)


def _read_run(out):
    return _strict_loads((out / "run.json").read_text())


def _stored_gaps(traj, Nb):
    """1 - |eta - eta_d(t)|/Nb from the stored rows, eta_d from the hand-written eq. (35)."""
    return 1.0 - np.abs(traj["eta"] - paper_reference_closed_form(traj["t"])[0].T) / Nb


# =================================================================================================
# one test per class
# =================================================================================================


def test_kept(tmp_path):
    """The ideal law on the exact model keeps every |z1_i| < Nb_i (V1 stays bounded); exit 0, no re-check."""
    out = tmp_path / "o"
    code = main(["simulate", "--law", "sblf-ideal", "--backend", "casadi", "--t-final", "3", "--quiet",
                 "--out", str(out)])
    assert code == 0
    rec, traj = _read_run(out), np.load(out / "trajectory.npz")
    v, m = rec["verdict"], rec["metrics"]
    assert v["class"] == "kept" and v["axis"] is None and v["t"] is None and v["fixed_step_artefact"] is None
    assert m["constraint_violated"] is False and "constraint_violated_reason" not in m
    assert "recheck" not in rec and not (out / "recheck_trajectory.npz").exists()
    Nb = np.array(rec["config"]["constraints"]["Nc1"]) - np.array(rec["config"]["constraints"]["A0"])
    gaps = _stored_gaps(traj, Nb)
    assert gaps.min() > 0.0
    # every-step minimum over a superset of the stored rows
    assert np.all(np.array(v["min_gap"]) <= gaps.min(axis=0) + 1e-15)
    assert max(m["max_eta_ratio"]) < 1.0  # |z1| < Nb and |eta_d| <= A0 give |eta| < Nc1


def test_crossed_is_confirmed_by_the_reference(tmp_path):
    """quad-nn (no barrier in V1) leaves the psi constraint at t ~ 0.855 s: the fixed-step run records it,
    the re-check reproduces it (fixed_step_artefact false); RK4 sees it at the first step after the
    reference's located contact."""
    out = tmp_path / "o"
    cfg = _toml(tmp_path, "[nn]\nnodes = [4, 4, 4]\n[sim]\nt_final = 2.0\n")
    code = main(["simulate", "--law", "quad-nn", "--backend", "casadi", "--config", cfg, "--quiet", "--out", str(out)])
    assert code == 3
    rec = _read_run(out)
    v, m = rec["verdict"], rec["metrics"]
    assert rec["status"] == "completed"  # the quadratic law does not stop at the barrier
    assert v["class"] == "crossed" and v["axis"] == "psi" and v["fixed_step_artefact"] is False
    assert m["constraint_violated"] is True
    events = rec["recheck"]["events"]
    assert events and events[0]["axis"] == "psi" and v["t"] == events[0]["t"]
    dt = rec["config"]["sim"]["dt"]
    assert v["fixed_step"]["class"] == "crossed" and 0.0 <= v["fixed_step"]["t"] - v["t"] <= dt + 1e-12
    # the crossing is in the stored rows too (hand-written eq. (35)), and in the reference's rows
    Nb = np.array(rec["config"]["constraints"]["Nc1"]) - np.array(rec["config"]["constraints"]["A0"])
    for name in ("trajectory.npz", "recheck_trajectory.npz"):
        traj = np.load(out / name)
        gaps = _stored_gaps(traj, Nb)
        assert gaps[:, 2].min() < 0.0, name
        assert np.all(gaps[traj["t"] < v["t"] - 1e-9, 2] > 0.0), name


@pytest.mark.needs_cc
def test_unresolved(tmp_path):
    """The printed adaptive law: the reference integrator's step collapses at t ~ 1.531 s with the y gap
    ~1e-11 (after grazing psi): nobody can say whether it crosses; constraint_violated is null with a reason."""
    _need_cc()
    out = tmp_path / "o"
    cfg = _toml(tmp_path, "[nn]\nnodes = [4, 4, 4]\n[sim]\nt_final = 3.0\n")
    code = main(["simulate", "--law", "sblf-nn", "--backend", "c", "--integrator", "reference", "--config", cfg,
                 "--quiet", "--out", str(out)])
    assert code == 3
    rec = _read_run(out)
    v, m = rec["verdict"], rec["metrics"]
    assert rec["status"] == "unresolved" and v["class"] == "unresolved"
    assert m["constraint_violated"] is None
    assert m["constraint_violated_reason"].startswith("unresolved") and "breakdown" in m["constraint_violated_reason"]
    assert v["t"] == pytest.approx(1.5308, abs=1e-3) and v["axis"] == "y"
    assert rec["integrator"]["name"] == "reference" and rec["integrator"]["method"] == "DOP853"
    traj = np.load(out / "trajectory.npz")
    Nb = np.array(rec["config"]["constraints"]["Nc1"]) - np.array(rec["config"]["constraints"]["A0"])
    gaps = _stored_gaps(traj, Nb)
    assert gaps.min() > 0.0 and gaps[-1, 1] < 1e-8  # never crossed; the y gap has collapsed at the end


def test_diverged_when_the_state_exceeds_the_limit():
    """sim.divergence_limit = 9 m: |eta_y| starts at 9.5 m, so both integrators stop at their first step
    with the state eta_y named; the reference reproduces it (artefact false)."""
    prep = prepare({"sim": {"t_final": 2.0, "divergence_limit": 9.0}}, "sblf-ideal", "printed")
    result, _ = run(prep, backend="casadi")
    v, m = result.extra["verdict"], result.metrics
    assert result.status == "diverged" and v["class"] == "diverged" and v["fixed_step_artefact"] is False
    assert m["constraint_violated"] is True and "constraint_violated_reason" not in m
    assert v["state"] == "eta_y" and v["fixed_step"]["state"] == "eta_y"
    assert 0.0 < v["t"] <= v["fixed_step"]["t"] == pytest.approx(prep.scenario.dt)
    assert "eta_y" in result.message and "divergence_limit" in result.message


def test_rk4_instability_is_an_artefact_the_reference_does_not_share():
    """dt = 0.2 s puts K2/M ~ 43 1/s far outside RK4's stability region: the fixed-step state explodes
    (diverged), the exact closed loop of the ideal quadratic law is exponentially stable (kept)."""
    prep = prepare({"sim": {"t_final": 3.0, "dt": 0.2, "store_every": 1}}, "quad-ideal", "printed")
    result, _ = run(prep, backend="casadi")
    v = result.extra["verdict"]
    assert result.status == "diverged" and v["fixed_step"]["class"] == "diverged"
    assert v["class"] == "kept" and v["fixed_step_artefact"] is True
    assert result.metrics["constraint_violated"] is False
    assert result.extra["recheck"]["status"] == "completed"
    ref = result.extra["recheck_result"]
    assert np.abs(ref.arrays["z1"][-1]).max() < 0.1 * np.abs(ref.arrays["z1"][0]).max()


def _sqrt_damping_prep():
    """quad-ideal on a vessel whose damping sqrt(1 - |v_i|) is defined for |v_i| <= 1 only: the law asks for
    a yaw rate above 1 rad/s within 0.03 s, and the model's right-hand side becomes NaN there."""
    prep = prepare({"sim": {"t_final": 1.0, "store_every": 1}}, "quad-ideal", "printed")
    vessel = sb.custom_vessel(np.diag([25.0, 35.0, 3.0]), C=lambda v: ca.SX.zeros(3, 3),
                              D=lambda v: ca.diag(1.0 + ca.sqrt(1.0 - ca.fabs(v))))
    loop = sb.build_closed_loop(sb.build_design(prep.scenario, "quad-ideal", "printed", vessel=vessel))
    return Prepared(prep.config, prep.scenario, "quad-ideal", "printed", loop)


def test_nonfinite(tmp_path):
    prep = _sqrt_damping_prep()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # LSODA accepts the NaN state (the explicit methods reject NaN error estimates and break down first)
        result, _ = run(prep, backend="casadi", reference_options=ReferenceOptions(method="LSODA"),
                        out_dir=str(tmp_path / "o"))
        plain, _ = run(prep, backend="casadi", recheck=False)
        dop, _ = run(prep, backend="casadi")
    v, m = result.extra["verdict"], result.metrics
    assert result.status == "nonfinite" and v["class"] == "nonfinite" and v["fixed_step_artefact"] is False
    assert m["constraint_violated"] is True
    assert v["state"].startswith(("eta_", "v_")) and result.extra["recheck"]["status"] == "nonfinite"
    assert 0.0 < v["t"] <= v["fixed_step"]["t"] < 0.04
    # the fixed-step run's last row is the non-finite state; the one before is finite and inside the domain
    assert not np.isfinite(result.arrays["v"][-1]).all() and np.isfinite(result.arrays["v"][:-1]).all()
    assert np.abs(result.arrays["v"][:-1]).max() <= 1.0
    # without re-check the class is the fixed-step one, the artefact flag null
    assert plain.extra["verdict"]["class"] == "nonfinite" and plain.extra["verdict"]["fixed_step_artefact"] is None
    assert plain.metrics["constraint_violated"] is True
    # DOP853 breaks down just before the fixed-step stop: undecidable whether that stop is an artefact
    assert dop.extra["verdict"]["class"] == "unresolved" and dop.extra["verdict"]["fixed_step_artefact"] is None
    assert dop.extra["recheck"]["stop"]["t"] < plain.extra["stop"]["t"]
    assert dop.metrics["constraint_violated"] is None and dop.metrics["constraint_violated_reason"]
    # run.json of a non-finite run is strict JSON
    rec = _read_run(tmp_path / "o")
    assert rec["verdict"]["class"] == "nonfinite"


# =================================================================================================
# the artefact re-check of the printed adaptive law
# =================================================================================================


@pytest.mark.needs_cc
def test_fixed_step_barrier_stop_of_the_printed_nn_law_is_an_artefact(tmp_path):
    """RK4 at dt = 1e-3 steps across the psi barrier at t = 0.873 s; the error-controlled solution only grazes
    it (gap ~7.6e-9 at 0.8722 s) and is still inside every barrier at 1.2 s."""
    _need_cc()
    prep = prepare({"sim": {"t_final": 1.2}, "nn": {"nodes": SMALL_NN}}, "sblf-nn", "printed")
    result, _ = run(prep, backend="c", out_dir=str(tmp_path / "o"))
    v = result.extra["verdict"]
    assert result.status == "barrier" and result.extra["stop"]["axis"] == "psi"
    assert v["fixed_step"]["class"] == "crossed" and v["fixed_step"]["t"] == pytest.approx(0.873)
    assert v["class"] != "crossed" and v["class"] == "kept" and v["fixed_step_artefact"] is True
    assert result.metrics["constraint_violated"] is False
    ref = result.extra["recheck_result"]
    assert ref.status == "completed" and ref.arrays["t"][-1] == pytest.approx(1.2)
    gaps = _stored_gaps(ref.arrays, prep.scenario.Nb)
    assert gaps.min() > 0.0 and 0.0 < v["min_gap"][2] < 1e-4 and v["near_contact"] is True
    # ... while the fixed-step trajectory's last row is beyond the psi barrier
    assert _stored_gaps(result.arrays, prep.scenario.Nb)[-1, 2] < 0.0
    rec = _read_run(tmp_path / "o")
    assert rec["verdict"]["fixed_step_artefact"] is True and rec["recheck"]["status"] == "completed"
    assert (tmp_path / "o" / "recheck_trajectory.npz").exists()


def test_an_early_fixed_step_stop_is_an_artefact_even_if_the_reference_crosses_later():
    """sblf-ideal under tau_max = [6000, 1200, 300] at a coarse dt = 0.05 s: RK4 stops at the y barrier at
    t = 1.75 s; the error-controlled solution never comes closer to the y barrier than its initial gap 0.5
    and reaches the x barrier only at t = 3.785 s. The reference passes the fixed-step stop time without
    that event, which is the documented definition of fixed_step_artefact = true (verdict.py)."""
    cfg = {"sim": {"t_final": 5.0, "dt": 0.05, "store_every": 1}, "actuator": {"tau_max": TAU_MAX}}
    result, _ = run(prepare(cfg, "sblf-ideal", "printed"), backend="casadi")
    v, ref = result.extra["verdict"], result.extra["recheck"]
    fixed = v["fixed_step"]
    assert fixed["class"] == "crossed" and fixed["axis"] == "y" and fixed["t"] == pytest.approx(1.75)
    assert v["class"] == "crossed" and v["axis"] == "x" and v["t"] == pytest.approx(3.7854, abs=1e-3)
    assert ref["metrics"]["min_gap"][1] == pytest.approx(0.5, abs=1e-12)  # y never approached
    assert v["t"] > fixed["t"] + 1.0
    assert v["fixed_step_artefact"] is True, (
        f"fixed-step stop on y at {fixed['t']} s, reference first event on x at {v['t']:.6g} s, "
        f"yet fixed_step_artefact = {v['fixed_step_artefact']}")


@pytest.mark.needs_cc
def test_no_recheck_leaves_the_artefact_flag_null(tmp_path):
    _need_cc()
    out = tmp_path / "o"
    cfg = _toml(tmp_path, "[nn]\nnodes = [4, 4, 4]\n")
    code = main(["simulate", "--law", "sblf-nn", "--backend", "c", "--t-final", "1.2", "--no-recheck", "--config",
                 cfg, "--quiet", "--out", str(out)])
    assert code == 3
    rec = _read_run(out)
    assert rec["verdict"]["class"] == "crossed" and rec["verdict"]["fixed_step_artefact"] is None
    assert rec["metrics"]["constraint_violated"] is True
    assert "recheck" not in rec and not (out / "recheck_trajectory.npz").exists()


@pytest.mark.needs_cc
@pytest.mark.slow
def test_fixed_step_barrier_stop_of_the_paper_run_is_an_artefact():
    """The paper's 1542-state loop: fixed-step stop at t = 0.875 s, reference graze at 0.8746 s."""
    _need_cc()
    prep = prepare({"sim": {"t_final": 1.2}}, "sblf-nn", "printed")
    result, _ = run(prep, backend="c")
    v = result.extra["verdict"]
    assert v["fixed_step"]["t"] == pytest.approx(0.875) and v["fixed_step"]["axis"] == "psi"
    assert v["class"] == "kept" and v["fixed_step_artefact"] is True
    assert v["min_gap_t"][2] == pytest.approx(0.87460, abs=2e-5) and 0.0 < v["min_gap"][2] < 1e-7


# =================================================================================================
# actuator saturation
# =================================================================================================

TAU_MAX = [6000.0, 1200.0, 300.0]  # below the ideal law's peaks [7811, 1556, 450] on every axis


@pytest.mark.needs_cc
def test_saturation_c_and_casadi_agree_bitwise_and_the_plant_sees_the_clipped_torque():
    _need_cc()
    prep = prepare({"sim": {"t_final": 5.0}, "actuator": {"tau_max": TAU_MAX}}, "sblf-ideal", "printed")
    rc, _ = run(prep, backend="c", recheck=False)
    rv, _ = run(prep, backend="casadi", recheck=False)
    assert rc.backend == "c" and rv.backend == "casadi"
    assert rc.status == rv.status and rc.message == rv.message
    assert set(rc.arrays) == set(rv.arrays)
    for name in rv.arrays:
        assert np.array_equal(rc.arrays[name], rv.arrays[name], equal_nan=True), name
    assert rc.metrics == rv.metrics
    tau, applied, limit = rc.arrays["tau"], rc.arrays["tau_applied"], np.array(TAU_MAX)
    assert np.array_equal(applied, np.clip(tau, -limit, limit))
    binding = np.abs(tau) > limit
    assert binding.any(axis=0).all(), binding.mean(axis=0)  # the limit binds on every axis
    assert rc.arrays["t"][-1] > 1.0  # over a stretch of the run, not one step
    # the plant sees sat(tau): v_dot = M^-1 (clip(tau) - C v - D v) at the rows where it binds
    loop = prep.loop
    vessel = loop.design.vessel
    forces = ca.Function("forces", [vessel.eta, vessel.v, vessel.t], [vessel.forces()])
    rows = np.flatnonzero(binding.any(axis=1))
    compiled = compiled_evaluator(loop, make_backend(prep, "c").library)  # the reference integrator's C RHS
    for k in rows[:: max(1, len(rows) // 10)]:
        t, x = rc.arrays["t"][k], np.concatenate([rc.arrays["eta"][k], rc.arrays["v"][k]])
        x_dot = np.asarray(loop.rhs(t, x)).ravel()
        want = np.linalg.solve(vessel.M, np.clip(tau[k], -limit, limit) - np.asarray(forces(x[:3], x[3:], t)).ravel())
        np.testing.assert_allclose(x_dot[3:6], want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
        assert np.array_equal(compiled.monitor(t, x)[0], x_dot)
    # and the compiled loop applies it: the unsaturated C run differs
    free, _ = run(prepare({"sim": {"t_final": 5.0}}, "sblf-ideal", "printed"), backend="c", recheck=False)
    n = min(len(free.arrays["t"]), len(rc.arrays["t"]))
    assert np.abs(free.arrays["v"][:n] - rc.arrays["v"][:n]).max() > 1e-3
    assert np.array_equal(free.arrays["tau_applied"], free.arrays["tau"])


# =================================================================================================
# A0 / Nc1 refusals
# =================================================================================================


@pytest.mark.parametrize(
    "constraints,needles",
    [
        ({"A0": [0.4, 10.0, math.pi / 2]}, ["constraints.A0[0]", "0.4", "0.5", "amplitude"]),
        ({"A0": [0.5, 9.0, math.pi / 2]}, ["constraints.A0[1]", "9", "10", "amplitude"]),
        ({"A0": [0.5, 10.0, 1.5]}, ["constraints.A0[2]", "1.5", "1.5708", "amplitude"]),
        ({"Nc1": [0.0, 11.0, 3 * math.pi / 4]}, ["constraints.Nc1[0]", "= 0", "Nc1 > 0"]),
        ({"Nc1": [0.7, -11.0, 3 * math.pi / 4]}, ["constraints.Nc1[1]", "-11", "Nc1 > 0"]),
        ({"Nc1": [0.5, 11.0, 3 * math.pi / 4]}, ["constraints.Nc1[0]", "constraints.A0[0]", "= 0", "Nc1 > A0"]),
        ({"Nc1": [0.7, 11.0, 1.0]}, ["constraints.Nc1[2]", "constraints.A0[2]", "-0.570796", "Nc1 > A0"]),
        ({"A0": [-0.1, 10.0, math.pi / 2]}, ["constraints.A0[0]", "-0.1", "A0 >= 0"]),
    ],
)
def test_constraint_refusals_name_key_and_value(tmp_path, capsys, constraints, needles):
    with pytest.raises(ConfigError) as info:
        prepare({"constraints": constraints}, "sblf-ideal", "printed")
    for needle in needles:
        assert needle in str(info.value), (needle, str(info.value))
    body = "\n".join(f"{k} = [{', '.join(repr(float(x)) for x in v)}]" for k, v in constraints.items())
    out = tmp_path / "o"
    code = main(["simulate", "--law", "sblf-ideal", "--backend", "casadi", "--config",
                 _toml(tmp_path, f"[constraints]\n{body}\n"), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    for needle in needles:
        assert needle in err, (needle, err)
    assert not out.exists()


def test_amplitudes_at_their_exact_values_are_accepted():
    """max_t |eta_d,i| of eq. (35) is exactly [0.5, 10, pi/2]: A0 equal to it passes (Assumption 2 with equality)."""
    prep = prepare({"constraints": {"A0": list(PAPER_AMPLITUDE)}}, "sblf-ideal", "printed")
    ts = np.linspace(0.0, 100.0, 200001)
    assert np.all(np.abs(paper_reference_closed_form(ts)[0]).max(axis=1) <= np.array(PAPER_AMPLITUDE) + 1e-15)
    np.testing.assert_allclose(prep.scenario.Nb, np.array([0.7, 11.0, 3 * math.pi / 4]) - np.array(PAPER_AMPLITUDE))


# =================================================================================================
# strict JSON, max_eta_ratio
# =================================================================================================


def test_blown_up_run_writes_strict_json(tmp_path):
    """RK4 at dt = 0.2 s on quad-ideal with no divergence stop: the state overflows to NaN (exit 3)."""
    out = tmp_path / "o"
    cfg = _toml(tmp_path, "[sim]\nstore_every = 1\ndivergence_limit = 1e308\n")
    code = main(["simulate", "--law", "quad-ideal", "--backend", "casadi", "--t-final", "50", "--dt", "0.2",
                 "--no-recheck", "--config", cfg, "--quiet", "--out", str(out)])
    assert code == 3
    traj = np.load(out / "trajectory.npz")
    assert not np.isfinite(traj["v"][-1]).all()  # the run really blew up
    text = (out / "run.json").read_text()
    rec = _strict_loads(text)
    assert "NaN" not in text and "Infinity" not in text
    assert rec["status"] == "nonfinite" and rec["verdict"]["class"] == "nonfinite"

    def numbers(obj):
        if isinstance(obj, dict):
            for v in obj.values():
                yield from numbers(v)
        elif isinstance(obj, list):
            for v in obj:
                yield from numbers(v)
        elif isinstance(obj, float):
            yield obj

    assert all(math.isfinite(x) for x in numbers(rec))


def test_dumps_strict_lists_every_replaced_number():
    payload = {"a": float("nan"), "m": {"r": [1.0, float("inf"), np.float32("-inf")], "ok": np.float64(2.5)},
               "arr": np.array([[0.0, np.nan]]), "flag": np.bool_(True), "n": np.int64(3)}
    text = dumps_strict(payload)
    rec = _strict_loads(text)
    assert rec["a"] is None and rec["m"]["r"] == [1.0, None, None] and rec["m"]["ok"] == 2.5
    assert rec["arr"] == [[0.0, None]] and rec["flag"] is True and rec["n"] == 3
    assert rec["nonfinite"] == {"a": "nan", "m.r[1]": "inf", "m.r[2]": "-inf", "arr[0][1]": "nan"}
    assert _strict_loads(dumps_strict({"x": 1.0})) == {"x": 1.0}  # nothing replaced, no "nonfinite" key


@pytest.mark.parametrize("integrator", ["fixed", "reference"])
def test_max_eta_ratio_from_the_trajectory_file(tmp_path, integrator):
    prep = prepare({"sim": {"t_final": 4.0}}, "sblf-ideal", "printed")
    run(prep, backend="casadi", integrator=integrator, out_dir=str(tmp_path / "o"))
    rec, traj = _read_run(tmp_path / "o"), np.load(tmp_path / "o" / "trajectory.npz")
    Nc1 = np.array(rec["config"]["constraints"]["Nc1"])
    want = (np.abs(traj["eta"]) / Nc1).max(axis=0)
    np.testing.assert_allclose(rec["metrics"]["max_eta_ratio"], want, rtol=1e-15, atol=0)
    assert want[1] > 0.85  # |eta_y| ~ 9.5 of 11 m: a number that could be wrong
