"""Monte Carlo robustness studies: distributions and draws, the perturbed plant, the sampled-data (ZOH)
controller, noise seeding, verdicts, determinism across workers, resume, refusals."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import shutil

import casadi as ca
import numpy as np
import pytest

from sblf_tools.cli import main
from sblf_tools.design.uncertain_loop import Q_SLICES, build_uncertain_loop, nominal_q, q_for_draws
from sblf_tools.model.uncertainty import (
    PLANT_COEFFS,
    Uncertainty,
    draw_run,
    noise_samples,
    parse_dist,
    uncertainty_from_table,
)
from sblf_tools.model.vessel import build_cybership
from sblf_tools.paper.config import scenario_overlay
from sblf_tools.paper.preparation import prepare
from sblf_tools.sim.simulate import CasadiBackend, Sampling, simulate
from sblf_tools.studies.montecarlo import Study, run_montecarlo, wilson_interval
from sblf_tools.util.errors import ConfigError

HAVE_CC = shutil.which("cc") is not None or shutil.which("gcc") is not None


@pytest.fixture(scope="module")
def ideal():
    return prepare(None, "sblf-ideal", "corrected")


@pytest.fixture(scope="module")
def small_nn():
    over = scenario_overlay("nn-box")
    over["nn"]["nodes"] = [8, 8, 8]
    return prepare(over, "sblf-nn", "printed")


# --- statistics and draws --------------------------------------------------------------------------------


@pytest.mark.parametrize("k,n", [(0, 10), (8, 10), (10, 10), (183, 200), (1, 3)])
def test_wilson_interval_matches_scipy(k, n):
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(ci.low, abs=1e-12) and hi == pytest.approx(ci.high, abs=1e-12)


def test_wilson_interval_textbook_case():
    # Newcombe (1998), Stat. Med. 17, Table I: 81/263 -> 0.2553 to 0.3662
    lo, hi = wilson_interval(81, 263)
    assert (round(lo, 4), round(hi, 4)) == (0.2553, 0.3662)


@pytest.mark.parametrize("spec,message", [
    ("gauss(0,1)", "not valid"), ("uniform(1,0)", "lo < hi"), ("uniform(0)", "takes 2"),
    ("loguniform(0,1)", "0 < lo"), ("normal(0,-1)", "std >= 0"), ("uniform(a,b)", "numbers"), (True, "not valid"),
    ("uniform(0,inf)", "finite"),
])
def test_bad_distributions_are_refused_naming_the_value(spec, message):
    with pytest.raises(ConfigError, match=message):
        parse_dist(spec, "plant.M")


@pytest.mark.parametrize("table,message", [
    ({"plant": {"Q": "uniform(0,1)"}}, "unknown uncertainty key 'plant.Q'"),
    ({"initial": {"z1_frac": "uniform(-1,0.5)"}}, r"\|fraction\| < 1"),
    ({"plant": {"M": "uniform(-1.5,0)"}}, "> -1"),
    ({"plant": {"M": "normal(0,0.1)"}}, "truncnormal"),
    ({"disturbance": {"bias": ["1", "2"]}}, "2 entries"),
    ({"actuator": {"tau_max": "uniform(-1,1)"}}, "> 0"),
    ({"sampling": {"rate_hz": 0}}, "> 0"),
    ({"noise": {"eta_std": -1}}, ">= 0"),
])
def test_bad_uncertainty_tables_are_refused(table, message):
    with pytest.raises(ConfigError, match=message):
        uncertainty_from_table(table)


def test_vary_options_override_the_table_and_lists_parse():
    unc = uncertainty_from_table({"plant": {"M": "uniform(-0.1,0.1)"}},
                                 ["plant.M=uniform(-0.3,0.3)", "disturbance.bias=[1,uniform(0,1),normal(0,2)]",
                                  "sampling.rate_hz=100"])
    assert [d.text() for d in unc.dists["plant.M"]] == ["uniform(-0.3, 0.3)"] * 4
    assert [d.text() for d in unc.dists["disturbance.bias"]] == ["1.0", "uniform(0.0, 1.0)", "normal(0.0, 2.0)"]
    assert unc.rate_hz == 100.0 and unc.sampled


def test_draws_depend_only_on_seed_and_index():
    unc = uncertainty_from_table({"initial": {"z1_frac": "uniform(-0.9,0.9)"}, "plant": {"D": "truncnormal(0,0.1,-0.3,0.3)"},
                                  "actuator": {"tau_max": "choice(100,200)"}})
    a = draw_run(unc, 7, 5)
    assert a == draw_run(unc, 7, 5)
    assert a != draw_run(unc, 7, 6) and a != draw_run(unc, 8, 5)
    assert all(-0.9 <= f <= 0.9 for f in a["initial.z1_frac"]) and len(a["plant.D"]) == 15
    assert all(-0.3 <= f <= 0.3 for f in a["plant.D"])
    assert set(a["actuator.tau_max"]) <= {100.0, 200.0}
    # the draws of run i never depend on which other runs were drawn, nor in which order
    many = [draw_run(unc, 7, i) for i in range(20)]
    assert many[5] == a


def test_noise_is_seeded_white_or_band_limited_with_the_declared_std():
    white = Uncertainty(eta_std=(0.01, 0.02, 0.0), v_std=(0.0, 0.0, 0.5))
    n1 = noise_samples(white, 3, 0, 40000, 0.01)
    assert np.array_equal(n1, noise_samples(white, 3, 0, 40000, 0.01))
    assert not np.array_equal(n1, noise_samples(white, 3, 1, 40000, 0.01))
    std = n1.std(axis=0)
    np.testing.assert_allclose(std[[0, 1, 5]], [0.01, 0.02, 0.5], rtol=0.03)
    assert std[2] == 0 and abs(np.corrcoef(n1[:-1, 0], n1[1:, 0])[0, 1]) < 0.03
    band = dataclasses.replace(white, bandwidth_hz=2.0)
    n2 = noise_samples(band, 3, 0, 40000, 0.01)
    phi = math.exp(-2 * math.pi * 2.0 * 0.01)
    assert np.corrcoef(n2[:-1, 0], n2[1:, 0])[0, 1] == pytest.approx(phi, abs=0.02)
    np.testing.assert_allclose(n2.std(axis=0)[[0, 1, 5]], [0.01, 0.02, 0.5], rtol=0.1)


# --- the perturbed plant --------------------------------------------------------------------------------


def _rand_state(loop, rng):
    x = rng.uniform(-0.3, 0.3, loop.n_states)
    x[2] = rng.uniform(-1, 1)
    return x


def test_nominal_q_gives_the_nominal_vector_field(small_nn):
    loop = build_uncertain_loop(small_nn.loop.design, saturate=False, sampled=False)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, t = _rand_state(loop, rng), float(rng.uniform(0, 10))
        a = np.asarray(loop.rhs(t, x, loop.p_value)).ravel()
        b = np.asarray(small_nn.loop.rhs(t, x)).ravel()
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9)


def test_perturbed_plant_matches_a_hand_built_vessel(ideal):
    """v_dot of the uncertain loop at perturbed q equals eq. (1) with M, C, D rebuilt from the same numbers."""
    loop = build_uncertain_loop(ideal.loop.design, saturate=True, sampled=False)
    draws = {"plant.M": [0.1, -0.2, 0.3, -0.1], "plant.D": list(np.linspace(-0.5, 0.5, 15)),
             "disturbance.bias": [5.0, -3.0, 1.0], "disturbance.amplitude": [2.0, 0.0, 0.0],
             "disturbance.frequency": [1.5, 0.0, 0.0], "disturbance.phase": [0.3, 0.0, 0.0],
             "disturbance.step": [0.0, 7.0, 0.0], "disturbance.step_time": [0.0, 2.0, 0.0],
             "actuator.tau_max": [50.0, 60.0, 5.0]}
    q = q_for_draws(loop.p_value, draws)
    d = ideal.loop.design
    M0 = np.asarray(d.vessel.M)
    M = M0 * np.array([[1.1, 1, 1], [1, 0.8, 1.3], [1, 1.3, 0.9]])
    from sblf_tools.model.vessel import CYBERSHIP_II

    coeffs = dataclasses.replace(CYBERSHIP_II, **{c: getattr(CYBERSHIP_II, c) * (1 + delta) for c, delta in
                                                  zip(PLANT_COEFFS[7:], draws["plant.D"])})
    hand = build_cybership(coefficients=coeffs)  # C(v) from the nominal M (plant.C not drawn), D perturbed
    tau_fn = ca.Function("tau", [d.t, d.eta, d.v], [d.tau])
    Cv = ca.Function("C", [hand.v], [hand.C @ hand.v])
    Dv = ca.Function("D", [hand.v], [hand.D @ hand.v])
    for t in (0.5, 3.0):
        x = np.array([0.1, 9.6, 0.2, 0.3, -0.1, 0.05])
        tau = np.clip(np.asarray(tau_fn(t, x[:3], x[3:])).ravel(), -q[Q_SLICES["tau_max"]], q[Q_SLICES["tau_max"]])
        dist = np.array([5 + 2 * math.sin(1.5 * t + 0.3), -3 + (7 if t >= 2 else 0), 1.0])
        rhs = tau + dist - np.asarray(Cv(x[3:])).ravel() - np.asarray(Dv(x[3:])).ravel()
        want = np.linalg.solve(M, rhs)
        got = np.asarray(loop.rhs(t, x, q)).ravel()[3:6]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_zoh_controller_against_a_hand_computed_sample_period(small_nn):
    """One control period (m = 4 steps): u = tau(0, y0, W0), W1 = W0 + Tc W_dot(0, y0, W0), y0 = x0 + n0; the
    plant integrated by RK4 under the held u (hand-written here over the nominal vessel model)."""
    d = small_nn.loop.design
    loop = build_uncertain_loop(d, saturate=False, sampled=True)
    sc = small_nn.scenario
    x0 = loop.initial_state(sc.eta0, sc.v0, 0.01)
    dt, m = 1e-3, 4
    noise = np.tile([1e-3, -2e-3, 5e-4, 1e-2, 0.0, -1e-2], (3, 1))
    be = CasadiBackend(loop, "rk4")
    be.sampling = Sampling(noise, m, m * dt)
    ch = be.advance(0, x0, m, dt, 1, True, 1e8)
    n_w = int(d.W.shape[0])
    eta, v, W = x0[:3], x0[3:6], x0[6:6 + n_w]
    tau_fn = ca.Function("tau", [d.t, d.eta, d.v, d.W], [d.tau, d.W_dot])
    u, wdot = (np.asarray(a).ravel() for a in tau_fn(0.0, eta + noise[0, :3], v + noise[0, 3:], W))
    vessel = build_cybership(sc.parameter_set)
    f = ca.Function("f", [vessel.eta, vessel.v], [ca.vertcat(vessel.eta_dot(), vessel.v_dot(ca.DM(u)))])

    def F(s):
        return np.asarray(f(s[:3], s[3:])).ravel()

    s = np.concatenate([eta, v])
    for _ in range(m):
        k1 = F(s)
        k2 = F(s + dt / 2 * k1)
        k3 = F(s + dt / 2 * k2)
        k4 = F(s + dt * k3)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(ch.x_last[:6], s, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ch.x_last[6:6 + n_w], W + m * dt * wdot, rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(ch.x_last[6 + n_w:], u, rtol=1e-14)
    # the next sample (step 5) uses noise row 1 and the state at t = 4 dt: one more step changes u
    ch2 = be.advance(m, ch.x_last, 1, dt, 1, True, 1e8)
    assert not np.array_equal(ch2.x_last[6 + n_w:], u)


def test_sampled_loop_refuses_missing_or_short_noise(small_nn):
    loop = build_uncertain_loop(small_nn.loop.design, saturate=False, sampled=True)
    be = CasadiBackend(loop, "rk4")
    x0 = loop.initial_state(small_nn.scenario.eta0, small_nn.scenario.v0)
    with pytest.raises(ValueError, match="Sampling"):
        be.advance(0, x0, 3, 1e-3, 1, True, 1e8)
    be.sampling = Sampling(np.zeros((2, 6)), 2, 2e-3)
    with pytest.raises(ValueError, match=">= 3 finite rows"):
        be.advance(0, x0, 5, 1e-3, 1, True, 1e8)


@pytest.mark.needs_cc
@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
@pytest.mark.parametrize("sampled", [False, True])
def test_compiled_uncertain_rollout_equals_casadi_bitwise(small_nn, sampled):
    from sblf_tools.codegen import CBackend

    loop = build_uncertain_loop(small_nn.loop.design, saturate=True, sampled=sampled)
    q = q_for_draws(loop.p_value, {"plant.D": [0.2] * 15, "disturbance.amplitude": [30.0, 20.0, 2.0],
                                   "disturbance.frequency": [1.0, 2.0, 3.0], "actuator.tau_max": [400, 900, 60]})
    sc = small_nn.scenario
    x0 = loop.initial_state(sc.eta0, sc.v0)
    backends = [CasadiBackend(loop, "rk4", p_value=q), CBackend(loop, "rk4", p_value=q, note=None)]
    if sampled:
        noise = noise_samples(Uncertainty(eta_std=(1e-3,) * 3, v_std=(1e-3,) * 3), 1, 0, 200, 5e-3)
        for be in backends:
            be.sampling = Sampling(noise, 5, 5e-3)
    a, b = (simulate(loop, x0, 1e-3, 400, be, store_every=20) for be in backends)
    for key in ("eta", "v", "tau", "tau_applied"):
        assert np.array_equal(a.arrays[key], b.arrays[key]), key
    assert a.metrics == b.metrics
    assert np.abs(a.arrays["tau_applied"]).max(axis=0).tolist() <= [400, 900, 60]


def test_nominal_q_keeps_the_scenario_actuator_limit(ideal):
    q = nominal_q(ideal.loop.design, np.array([1.0, 2.0, 3.0]))
    assert q[Q_SLICES["tau_max"]].tolist() == [1.0, 2.0, 3.0]


# --- studies ---------------------------------------------------------------------------------------------


def _study(**kw):
    base = dict(user_config={"sim": {"t_final": 0.6}}, law="sblf-ideal", variant="corrected",
                uncertainty=uncertainty_from_table({"initial": {"z1_frac": "uniform(-0.6,0.6)"},
                                                    "plant": {"M": "uniform(-0.3,0.3)"},
                                                    "disturbance": {"bias": "uniform(-20,20)"}}),
                seed=11, n=6, backend="casadi", store_every=50)
    base.update(kw)
    return Study(**base)


def test_study_is_identical_for_any_number_of_workers_and_resumes(tmp_path):
    s = _study()
    one = run_montecarlo(s, str(tmp_path / "a"), workers=1, quiet=True)
    two = run_montecarlo(s, str(tmp_path / "b"), workers=2, quiet=True)
    assert (tmp_path / "a" / "runs.csv").read_bytes() == (tmp_path / "b" / "runs.csv").read_bytes()
    assert (tmp_path / "a" / "montecarlo.json").read_bytes() == (tmp_path / "b" / "montecarlo.json").read_bytes()
    assert one == two and one["n"] == 6 and sum(one["counts"].values()) == 6
    # the initial condition of each row is the drawn fraction of the barrier
    rows = list(csv.DictReader(open(tmp_path / "a" / "runs.csv")))
    assert len(rows) == 6 and {r["class"] for r in rows} == {"kept"}
    again = run_montecarlo(s, str(tmp_path / "a"), workers=1, quiet=True)
    timings = json.loads((tmp_path / "a" / "timings.json").read_text())["montecarlo"]
    assert again == one and timings["resumed"] == list(range(6))
    changed = run_montecarlo(dataclasses.replace(s, seed=12), str(tmp_path / "a"), workers=1, quiet=True)
    timings = json.loads((tmp_path / "a" / "timings.json").read_text())["montecarlo"]
    assert timings["resumed"] == [] and changed["worst"] != one["worst"]


def test_crossings_are_rechecked_and_counted(tmp_path):
    """A bias on x far beyond the surge actuator's limit: every run crosses a barrier, and the class is the
    reference integrator's (here it crosses on psi, after the fixed-step run stopped on x: the law turns the
    vessel to hold x with sway; a verdict never rests on the fixed-step crossing alone)."""
    s = _study(uncertainty=uncertainty_from_table({"disturbance": {"bias": ["uniform(3000,4000)", 0, 0]},
                                                   "actuator": {"tau_max": [20.0, 1e4, 1e3]}}), n=3,
               user_config={"sim": {"t_final": 2.0}})
    summary = run_montecarlo(s, str(tmp_path / "c"), workers=1, quiet=True)
    assert summary["counts"]["crossed"] == 3 and summary["kept"]["count"] == 0
    lo, hi = summary["kept"]["wilson95"]
    assert lo == 0.0 and hi == pytest.approx(wilson_interval(0, 3)[1])
    rows = list(csv.DictReader(open(tmp_path / "c" / "runs.csv")))
    for r in rows:  # the class is the reference solution's: it crosses on its axis (gap located at 0)
        assert r["fixed_step_artefact"] in ("true", "false") and float(r[f"min_gap_{r['axis']}"]) <= 1e-9
        saved = json.loads((tmp_path / "c" / "runs" / f"{int(r['index']):06d}.json").read_text())["row"]
        assert saved["recheck"].startswith("barrier at t =")


def test_initial_fraction_sets_eta0(tmp_path, ideal):
    s = _study(uncertainty=uncertainty_from_table({"initial": {"z1_frac": [0.5, -0.25, 0.0]}}), n=1)
    run_montecarlo(s, str(tmp_path / "d"), workers=1, quiet=True)
    from sblf_tools.studies.montecarlo import _Context

    ctx = _Context(s)
    eta0, _ = ctx.initial({"initial.z1_frac": [0.5, -0.25, 0.0]})
    eta_d0 = np.array([0.0, 10.0, 0.0])  # eq. (35) at t = 0
    np.testing.assert_allclose(eta0 - eta_d0, [0.5 * 0.2, -0.25 * 1.0, 0.0], atol=1e-15)


def test_cli_refusals_are_one_line(tmp_path, capsys):
    out = str(tmp_path / "o")
    cases = [
        (["--vary", "plant.M"], "KEY=DIST"),
        (["--vary", "plant.M=gauss(0,1)"], "not valid"),
        (["--vary", "sampling.rate_hz=300"], "whole number of steps"),
        (["--vary", "noise.eta_std=1e-3", "--integrator", "reference"], "sampled-data"),
        (["--n", "0"], "out of range"),
    ]
    for extra, message in cases:
        argv = ["montecarlo", "--law", "sblf-ideal", "--n", "2", "--t-final", "0.1", "--backend", "casadi",
                "--out", out, "--quiet", *extra]
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's own refusals
            code = exc.code
        assert code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err


def test_config_file_uncertainty_table(tmp_path):
    cfg = tmp_path / "study.toml"
    cfg.write_text('[sim]\nt_final = 0.2\n\n[uncertainty.plant]\nD = "uniform(-0.5, 0.5)"\n'
                   '[uncertainty.initial]\nz1_frac = "uniform(-0.5, 0.5)"\n')
    out = tmp_path / "o"
    assert main(["montecarlo", "--law", "sblf-ideal", "--variant", "corrected", "--config", str(cfg), "--n", "3",
                 "--backend", "casadi", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "montecarlo.json").read_text())
    assert summary["uncertainty"]["draws"]["plant.D"] == ["uniform(-0.5, 0.5)"] * 15
    assert summary["config"]["sim"]["t_final"] == 0.2
    header = (out / "runs.csv").read_text().splitlines()[0].split(",")
    assert "plant.D[Xu]" in header and "initial.z1_frac[psi]" in header
    # the same file runs as a plain scenario (its [uncertainty] table is the study's, not the scenario's)
    assert main(["simulate", "--law", "sblf-ideal", "--variant", "corrected", "--config", str(cfg), "--backend",
                 "casadi", "--out", str(tmp_path / "s"), "--quiet"]) == 0


# --- batched compiled rollouts ----------------------------------------------------------------------------


@pytest.mark.needs_cc
@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
@pytest.mark.parametrize("sampled", [False, True])
def test_batched_rollouts_equal_single_rollouts_bitwise_for_any_thread_count(small_nn, sampled):
    from sblf_tools.codegen import CBackend, rollout_batch

    loop = build_uncertain_loop(small_nn.loop.design, saturate=False, sampled=sampled)
    sc = small_nn.scenario
    rng = np.random.default_rng(3)
    B, n = 5, 700
    x0s = np.stack([loop.initial_state(sc.eta0 + rng.uniform(-0.1, 0.1, 3), sc.v0) for _ in range(B)])
    x0s[4, 2] = 2.0  # far outside the psi barrier: this run stops at its first step, the others go on
    ps = np.stack([q_for_draws(loop.p_value, {"plant.M": list(rng.uniform(-0.3, 0.3, 4)),
                                               "disturbance.bias": list(rng.uniform(-50, 50, 3))}) for _ in range(B)])
    samplings = None
    if sampled:
        unc = Uncertainty(eta_std=(1e-3,) * 3, v_std=(1e-3,) * 3)
        samplings = [Sampling(noise_samples(unc, 0, b, 200, 4e-3), 4, 4e-3) for b in range(B)]
    be = CBackend(loop, "rk4", note=None)
    batches = {th: rollout_batch(be, x0s, ps, n, 1e-3, store_every=50, threads=th, samplings=samplings)
               for th in (1, 2, 3)}
    for b in range(B):
        be.p_value = ps[b]
        be.sampling = samplings[b] if sampled else None
        single = be.advance(0, x0s[b], n, 1e-3, 50, True, 1e8)
        for th, chunks in batches.items():
            c = chunks[b]
            assert np.array_equal(c.x_store, single.x_store) and np.array_equal(c.k_store, single.k_store), (b, th)
            assert (c.k_last, c.flag, c.flag_index, c.first_violation_k) == (
                single.k_last, single.flag, single.flag_index, single.first_violation_k)
            assert np.array_equal(c.max_ratio, single.max_ratio) and np.array_equal(c.max_abs_tau, single.max_abs_tau)
    assert batches[1][4].flag != 0 and batches[1][4].k_last == 1 and max(c.k_last for c in batches[1]) > 100


@pytest.mark.needs_cc
@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
def test_batched_rollout_refuses_bad_arguments(small_nn):
    from sblf_tools.codegen import CBackend, rollout_batch

    loop = build_uncertain_loop(small_nn.loop.design, saturate=False, sampled=False)
    be = CBackend(loop, "rk4", note=None)
    x0 = loop.initial_state(small_nn.scenario.eta0, small_nn.scenario.v0)
    with pytest.raises(ValueError, match="shape"):
        rollout_batch(be, x0, [loop.p_value], 10, 1e-3)
    with pytest.raises(ValueError, match="threads = 0"):
        rollout_batch(be, [x0], [loop.p_value], 10, 1e-3, threads=0)
    with pytest.raises(ValueError, match="1 x"):
        rollout_batch(be, [x0], [loop.p_value[:-1]], 10, 1e-3)


@pytest.mark.needs_cc
@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
def test_study_on_c_with_threads_equals_the_casadi_study(tmp_path):
    """The C study (batched rollouts on 2 threads, 2 processes) gives the same bytes as the CasADi VM one."""
    s = _study(n=5)
    run_montecarlo(s, str(tmp_path / "vm"), workers=1, quiet=True)
    run_montecarlo(dataclasses.replace(s, backend="c"), str(tmp_path / "c"), workers=2, threads=2, block=2,
                   quiet=True)
    assert (tmp_path / "vm" / "runs.csv").read_bytes() == (tmp_path / "c" / "runs.csv").read_bytes()


@pytest.mark.slow
def test_interrupted_study_resumes_to_the_same_bytes(tmp_path):
    """Ctrl-C in the middle: exit 130, the finished runs stay; the same command resumes and its runs.csv equals
    that of an uninterrupted study."""
    import os
    import signal
    import subprocess
    import sys
    import time

    def argv(out):
        return [sys.executable, "-m", "sblf_tools", "montecarlo", "--law", "sblf-ideal", "--variant", "corrected",
                "--n", "30", "--t-final", "1.0", "--backend", "casadi", "--workers", "1", "--seed", "4",
                "--vary", "initial.z1_frac=uniform(-0.5,0.5)", "--vary", "plant.D=uniform(-0.5,0.5)", "--quiet",
                "--out", str(out)]

    out = tmp_path / "mc"
    proc = subprocess.Popen(argv(out), stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "runs").glob("*.json"))) < 3:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, (err, sorted(p.name for p in (out / "runs").glob("*")))
    saved = len(list((out / "runs").glob("*.json")))
    assert 3 <= saved < 30 and "resumes from them" in err
    assert not (out / "montecarlo.json").exists()
    assert subprocess.run(argv(out), capture_output=True).returncode == 0
    resumed = json.loads((out / "timings.json").read_text())["montecarlo"]["resumed"]
    assert len(resumed) >= saved - 1  # a run being written at the signal may be redone, never half-read
    assert subprocess.run(argv(tmp_path / "whole"), capture_output=True).returncode == 0
    assert (out / "runs.csv").read_bytes() == (tmp_path / "whole" / "runs.csv").read_bytes()
    assert os.path.exists(out / "figures" / "mc_min_gap_cdf.png")


@pytest.mark.needs_cc
@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
def test_generated_c_builds_without_threads_for_targets_without_pthreads(tmp_path, ideal):
    """-DSBLF_NO_THREADS: the library compiles as strict C99 with no POSIX threads (the batch then runs serially)."""
    import subprocess

    from sblf_tools.codegen import find_compiler, generate_sources
    from sblf_tools.codegen.compiler import BASE_CFLAGS, WARNING_CFLAGS

    src = generate_sources(ideal.loop, "rk4")
    for name, text in src.files.items():
        (tmp_path / name).write_text(text)
    cc = find_compiler()
    cmd = [*cc.argv, *BASE_CFLAGS, "-O1", *WARNING_CFLAGS, "-Wno-unused-parameter", "-DSBLF_NO_THREADS", "-c",
           "sblf_codegen.c", "-o", "lib.o"]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    nm = subprocess.run(["nm", "lib.o"], cwd=tmp_path, capture_output=True, text=True)
    if nm.returncode == 0:
        assert "sblf_rollout_batch" in nm.stdout and "pthread_create" not in nm.stdout


def test_reference_integrator_sees_the_design_barrier_on_an_uncertain_loop():
    """Two methods on one perturbed run agree on the closest approach (the reference integrator once read the
    barrier from p, which in an uncertain loop holds plant coefficients)."""
    from sblf_tools.run import run
    from sblf_tools.studies.montecarlo import _Context

    gaps = {}
    for integ in ("fixed", "reference"):
        s = _study(uncertainty=uncertainty_from_table(None, ["plant.M=uniform(-0.3,0.3)"]), integrator=integ,
                   user_config={"sim": {"t_final": 0.5}}, seed=0)
        ctx = _Context(s)
        draws, prep, q, _ = ctx.setup(1)
        ctx.backend.p_value = q
        res, _ = run(prep, backend=ctx.backend, integrator=integ, recheck=False)
        gaps[integ] = res.metrics["min_gap"]
    assert gaps["fixed"][0] < 0.7  # the run leaves its initial gap of 0.75 on x
    np.testing.assert_allclose(gaps["reference"], gaps["fixed"], atol=1e-8)
    loop = build_uncertain_loop(prepare(None, "sblf-ideal", "corrected").loop.design, saturate=False, sampled=False)
    np.testing.assert_array_equal(loop.barrier_numbers(q), loop.design.Nb)  # Nc1 - A0 = [0.2, 1, pi/4]
