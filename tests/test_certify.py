"""sblf certify: the arithmetic is rigorous, the certificate agrees with a hand calculation, a crossing set is
never proved, bad input is refused before work.

Independent references: flint arb balls at 200 bits for the elementary functions and for tape evaluations; the
scalar design's closed form (V, its sublevel bound, dV/dt = -K1 z1^2 - K2 z2^2 + z2 d); dense sampling for the
torque bound; closed-loop runs for the crossing.
"""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from flint import arb, ctx

from sblf_tools.certify import certificate_functions, certify_prepared, evaluate, reference_period
from sblf_tools.certify.elementary import cos_at, exp_at, log1p_at, log_at, sin_at
from sblf_tools.cli import main
from sblf_tools.design.declared import prepare_declared
from sblf_tools.verify.tape import tape_of

ROOT = Path(__file__).resolve().parents[1]
SCALAR = ROOT / "designs" / "scalar.py"
NB, K1, K2 = 0.2, 2.0, 4.0  # designs/scalar.py
KEYS = ("verdict", "set", "level", "ultimate_level", "z1_bound", "eta_bound", "tau_bound", "margin", "work",
        "montecarlo")


def _contains(lo, hi, exact: arb) -> bool:
    """[lo, hi] holds the value the 200-bit ball encloses (its midpoint, within the ball's radius < 1e-50: a ball
    around cos(1e-300) = 1 - 5e-601 pokes above 1 at any practical precision; the radius is relative)."""
    assert exact.rad() <= abs(exact.mid()) * arb(1e-50) + arb(1e-50)
    m = exact.mid()
    return bool(arb(float(lo)) <= m) and bool(m <= arb(float(hi)))


@pytest.mark.parametrize("name", ["sin", "cos", "exp", "log", "log1p"])
def test_elementary_enclosures_hold_the_200_bit_value(name):
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-100, 100, 300), rng.uniform(-1e-6, 1e-6, 50), [0.0, math.pi / 2, math.pi,
                                                                                      1e-300, 12.5 * math.pi]])
    fn = {"sin": sin_at, "cos": cos_at, "exp": exp_at, "log": log_at, "log1p": log1p_at}[name]
    if name == "exp":
        x = np.clip(x, -700, 700)
    if name == "log":
        x = np.abs(x) + 1e-300
    if name == "log1p":
        x = np.concatenate([rng.uniform(-0.999, 50, 300), rng.uniform(-1e-5, 1e-5, 50), [0.0, 2.0**-11, -2.0**-10]])
    lo, hi = fn(x)
    old = ctx.prec
    ctx.prec = 200
    try:
        for xi, l, h in zip(x, lo, hi):
            exact = getattr(arb(float(xi)), name)()
            assert _contains(l, h, exact), (name, xi, l, h)
            assert h - l <= 1e-12 * max(1.0, abs(float(exact.mid()))), (name, xi, h - l)  # and they are tight
    finally:
        ctx.prec = old


def test_tape_enclosures_hold_every_point_of_the_box():
    """A graph with every operation class the certificates use, on random boxes: the interval enclosure holds
    the 200-bit value at sampled points of each box."""
    x = ca.SX.sym("x", 3)
    e = ca.vertcat(ca.sin(x[0] * x[1]) / (1.5 + ca.cos(x[2])) - ca.fabs(x[0]) * x[2] ** 3,
                   ca.log1p(x[1] ** 2) * ca.exp(-x[2]) + ca.sqrt(x[0] ** 2 + 1) - ca.fmax(x[0], x[1]))
    f = ca.Function("f", [x], [e])
    rng = np.random.default_rng(5)
    c = rng.uniform(-3, 3, size=(3, 200))
    w = 10.0 ** rng.uniform(-6, 0, size=(3, 200))
    lo, hi = evaluate(tape_of(f), c - w, c + w)
    old = ctx.prec
    ctx.prec = 200
    try:
        for k in range(0, 200, 7):
            for s in (0.0, 0.37, 1.0):
                p = c[:, k] - w[:, k] + 2 * s * w[:, k]
                a = [arb(float(v)) for v in p]
                vals = [(a[0] * a[1]).sin() / (arb(1.5) + a[2].cos()) - abs(a[0]) * a[2] ** 3,
                        (a[1] ** 2).log1p() * (-a[2]).exp() + (a[0] ** 2 + 1).sqrt() - max(a[0], a[1],
                                                                                             key=lambda b: b.mid())]
                for i, v in enumerate(vals):
                    assert _contains(lo[i, k], hi[i, k], v), (k, s, i)
    finally:
        ctx.prec = old


def test_reference_period_from_the_graph():
    t = ca.SX.sym("t")
    eq35 = ca.vertcat(0.5 * ca.sin(0.5 * t), 10 * ca.cos(1.1 * t), math.pi / 2 * ca.sin(t))
    assert reference_period(eq35, t)["period"] == pytest.approx(20 * math.pi, rel=1e-15)
    assert reference_period(ca.vertcat(ca.sin(2 * t + 1), ca.cos(3 * t)), t)["period"] == pytest.approx(2 * math.pi)
    for aperiodic in (ca.vertcat(ca.sin(t), t), ca.sin(t * t), ca.sin(math.sqrt(2) * t) + ca.sin(t)):
        assert reference_period(aperiodic, t)["period"] is None


@pytest.fixture(scope="module")
def scalar_prep():
    return prepare_declared(str(SCALAR), variant="model-based")


@pytest.fixture(scope="module")
def scalar_cert(scalar_prep):
    return certify_prepared(scalar_prep, None, {"z1_frac": 0.5, "z2_max": 0.2, "d_max": 0.1, "montecarlo_runs": 16})


def _V(z1, z2):
    return 0.5 * np.log(NB**2 / (NB**2 - z1**2)) + 0.5 * z2**2


def test_scalar_certificate_matches_the_hand_calculation(scalar_cert, scalar_prep):
    rec = scalar_cert
    assert rec["verdict"] == "proved" and all(k in rec for k in KEYS)
    V0 = _V(0.1, 0.2)  # the corner of the initial box
    assert V0 <= rec["initial_level"] <= V0 * (1 + 1e-2)
    L = rec["level"]
    assert L >= rec["initial_level"]
    # the sublevel bound on z1, by hand
    assert rec["z1_bound"]["x1"] == pytest.approx(NB * math.sqrt(1 - math.exp(-2 * L)), rel=1e-12)
    assert rec["z1_bound"]["x1"] < NB
    # dV/dt of this law is -K1 z1^2 - K2 z2^2 + z2 d exactly (its derivation): negative on the shell by hand
    z1 = np.linspace(-1, 1, 2001)[1:-1] * rec["z1_bound"]["x1"]
    z2 = np.sqrt(np.maximum(2 * (L - 0.5 * np.log(NB**2 / (NB**2 - z1**2))), 0.0))
    assert np.max(-K1 * z1**2 - K2 * z2**2 + 0.1 * z2) < 0
    # the disturbance margin is sound: at the scale it says closes, the hand shell maximum is still negative
    dm = rec["disturbance_margin"]
    assert dm["scale_closes"] >= 1.0 and dm["scale_fails_or_undecided"] > dm["scale_closes"]
    assert np.max(-K1 * z1**2 - K2 * z2**2 + dm["d_max_closes"][0] * z2) < 0
    # ... and the certificate's own derivative agrees with that formula at random points (independent of the proof)
    S = certificate_functions(scalar_prep.loop.design, tuple(rec["t_range"])).shell
    assert S.normal is not None and S.identity["zero"] is True
    rng = np.random.default_rng(0)
    for _ in range(20):
        y = np.array([rng.uniform(-0.19, 0.19), rng.uniform(-1, 1)] + [rng.uniform(a, b) for _, _, a, b in S.extra]
                     + [rng.uniform(-0.1, 0.1)])
        lo, hi = evaluate(S.tapes["Vdot"], y[:, None], y[:, None])
        assert lo[0, 0] <= -K1 * y[0] ** 2 - K2 * y[1] ** 2 + y[1] * y[-1] + 1e-12 and \
            hi[0, 0] >= -K1 * y[0] ** 2 - K2 * y[1] ** 2 + y[1] * y[-1] - 1e-12
    # the ultimate level is sound: dV/dt < 0 (worst d) at every sampled point of the certified band [Lu, L] ...
    Lu = rec["ultimate_level"]
    assert Lu < L
    g1, g2 = np.meshgrid(np.linspace(-1, 1, 801)[1:-1] * rec["z1_bound"]["x1"], np.linspace(-0.6, 0.6, 801))
    Vg = _V(g1, g2)
    worst = -K1 * g1**2 - K2 * g2**2 + 0.1 * np.abs(g2)
    assert np.max(np.where((Vg >= Lu) & (Vg <= L), worst, -np.inf)) < 0
    # ... and the next band tried, down to Lu / 4, does hold a point with dV/dt > 0 (the failure is genuine)
    assert np.max(np.where((Vg >= Lu / 4) & (Vg <= L), worst, -np.inf)) > 0


def test_scalar_torque_bound_covers_dense_samples_and_is_tight(scalar_cert, scalar_prep):
    rec = scalar_cert
    d = scalar_prep.loop.design
    F = certificate_functions(d)
    L = rec["level"]
    rng = np.random.default_rng(1)
    N = 200000
    z1 = rng.uniform(-1, 1, N) * rec["z1_bound"]["x1"]
    z2 = rng.uniform(-1, 1, N) * rec["z2_bound"]["x1"]
    t = rng.uniform(*rec["t_range"], N)
    inside = _V(z1, z2) <= L
    Y = np.vstack([z1, z2, t, np.zeros(N)])[:, inside]
    tau = np.abs(np.asarray(F.tau.map(Y.shape[1])(Y))).ravel()
    bound = rec["tau_bound"]["x1"]
    assert tau.max() <= bound
    assert bound <= 1.1 * tau.max()  # within the stated 5 % of the attained value, and the sampling's shortfall
    mc = rec["montecarlo"]
    assert mc["n"] == 16 and mc["inside_level"] == 16 and mc["kept"] == 16
    assert mc["max_tau_over_bound"] <= 1.0 and mc["max_V_over_level"] <= 1.0


CROSSING = textwrap.dedent('''
    """designs/scalar.py with an actuator limit of 0.3: from z1 near the barrier moving outward it crosses."""
    import casadi as ca
    from sblf_tools.design.declaration import Declaration, Law, Simulation, make_plant, make_reference
    from sblf_tools.model.constraint import symmetric

    VARIANTS = ("model-based",)


    def declare(variant="model-based"):
        x1, x2, t = ca.SX.sym("x1"), ca.SX.sym("x2"), ca.SX.sym("t")
        f = -x1 - 0.5 * x2 + 0.3 * ca.sin(x1)
        plant = make_plant(eta=x1, v=x2, t=t, J=1, M=1, n=-f, name="scalar-limited", axis_names=("x1",))
        reference = make_reference(t, 0.5 * ca.sin(t), name="0.5 sin t")
        law = Law(kind="model-based", K1=2.0, K2=4.0)
        return Declaration(name="scalar-limited", plant=plant, reference=reference, constraint=symmetric(0.2),
                           barrier="sblf", law=law,
                           sim=Simulation(t_final=5.0, dt=0.001, eta0=(0.1,), v0=(0.0,), tau_max=(0.3,)),
                           variant=variant, description="scalar with |tau| <= 0.3")
''')


def test_a_set_that_holds_a_crossing_start_is_refuted_never_proved(tmp_path):
    path = tmp_path / "scalar_limited.py"
    path.write_text(CROSSING)
    out = tmp_path / "cert"
    code = main(["certify", "--design", str(path), "--z1-frac", "0.9", "--z2-max", "2", "--mc-runs", "8",
                 "--budget-seconds", "20", "--out", str(out), "--quiet"])
    rec = json.loads((out / "certificate.json").read_text())
    assert code == 3 and rec["verdict"] == "refuted"
    r = rec["refutation"]
    assert r["reached_barrier_at"] > 0 and "DOP853" in r["confirmed_by"]
    run = np.load(out / "refutation.npz")
    x_end, t_end = run["x"][-1], run["t"][-1]
    assert abs(abs(x_end[0] - 0.5 * math.sin(t_end)) - NB) < 1e-6  # the saved run ends on the barrier
    assert not any(c["status"] == "proved" for c in rec["work"]["conditions"] if c["condition"].startswith("dV/dt"))


def test_cli_proves_the_scalar_set_and_writes_deterministic_outputs(tmp_path):
    args = ["certify", "--design", str(SCALAR), "--variant", "model-based", "--z1-frac", "0.5", "--z2-max", "0.2",
            "--d-max", "0.1", "--mc-runs", "8", "--quiet"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    assert main(args + ["--out", str(tmp_path / "b")]) == 0
    for name in ("certificate.json", "certificate.md"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    rec = json.loads((tmp_path / "a" / "certificate.json").read_text())
    assert all(k in rec for k in KEYS) and "seconds" not in json.dumps(rec)
    assert str(tmp_path) not in (tmp_path / "a" / "certificate.json").read_text()


@pytest.mark.parametrize("extra, needle", [
    (["--z1-frac", "1.0"], "z1_frac[x1] = 1 is out of range"),
    (["--z1-frac", "0.5,0.5"], "z1_frac"),
    (["--d-max", "-1"], "d_max[x1] = -1 is out of range"),
    (["--d-max", "1,2"], "d_max"),
    (["--z2-max", "-0.1"], "z2_max[x1]"),
    (["--param-box", "M=0.1"], "param_box key 'M' is not known"),
    (["--param-box", "plant.M=0.1"], "perturbs the Cybership II plant"),
    (["--param-box", "plant.M"], "--param-box 'plant.M' is not valid"),
    (["--variant", "adaptive", "--param-box", "plant.M=0.1"], "perturbs the Cybership II plant"),
])
def test_bad_input_is_refused_in_one_line_before_work(tmp_path, capsys, extra, needle):
    args = ["certify", "--design", str(SCALAR), "--out", str(tmp_path / "o"), "--quiet"]
    if "--variant" not in extra:
        args += ["--variant", "model-based"]
    assert main(args + extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "o" / "certificate.json").exists()


@pytest.mark.parametrize("extra, needle", [
    (["--param-box", "plant.M=0.99"], "M_p is not positive definite over the box"),
    (["--param-box", "plant.m23=1.5"], "out of range; valid: 0 <= REL < 1"),
    (["--law", "sblf-nn", "--param-box", "plant.M=0.1"], "no longer cancels against the update law"),
])
def test_a_bad_plant_box_on_the_vessel_is_refused_in_one_line(tmp_path, capsys, extra, needle):
    args = ["certify", "--variant", "corrected", "--out", str(tmp_path / "o"), "--quiet"]
    if "--law" not in extra:
        args += ["--law", "sblf-ideal"]
    assert main(args + extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "o" / "certificate.json").exists()


def test_the_plant_box_derivative_is_dV_dt_along_the_uncertain_loop():
    """The certificate's dV/dt with plant coefficients as coordinates (signal coordinates, the nominal part in exact
    normal form) equals grad V . x_dot of the robustness study's perturbed loop (design.uncertain_loop, a separate
    construction) at random states and coefficients."""
    from sblf_tools.certify.plant_box import plant_box
    from sblf_tools.design.uncertain_loop import Q_SLICES, build_uncertain_loop, nominal_q
    from sblf_tools.model.uncertainty import PLANT_COEFFS
    from sblf_tools.paper.preparation import prepare

    d = prepare(law="sblf-ideal", variant="corrected").loop.design.numeric()
    box = plant_box(d, {"m11": 0.2, "m22": 0.2, "m23": 0.2, "m33": 0.2, "Xu": 0.3, "Yv": 0.3})
    F = certificate_functions(d, (0.0, 20 * math.pi), box)
    S = F.shell
    loop = build_uncertain_loop(d, saturate=False, sampled=False)
    grad = ca.Function("g", [d.t, loop.x], [ca.jacobian(d.V2, ca.vertcat(d.t, loop.x))])
    xdot = ca.Function("f", [d.t, loop.x, loop.design.p], [loop.x_dot])
    ref = d.reference
    signals = ca.Function("s", [ref.t], [ref.eta_d, ref.eta_d_dot, ref.eta_d_ddot])
    eta_d = ca.Function("e", [d.t], [ca.substitute(d.reference.eta_d, d.reference.t, d.t)])
    alpha1 = ca.Function("a", [d.t, d.eta], [d.alpha1])
    q0 = nominal_q(d)
    rng = np.random.default_rng(7)
    for _ in range(20):
        t = rng.uniform(0, 60)
        z1 = rng.uniform(-0.5, 0.5, 3) * np.asarray(d.Nb)
        z2 = rng.uniform(-0.1, 0.1, 3)
        qb = rng.uniform(box.lo, box.hi)
        eta = np.asarray(eta_d(t)).ravel() + z1
        x = np.concatenate([eta, np.asarray(alpha1(t, eta)).ravel() + z2])
        q = q0.copy()
        for c, val in zip(box.names, qb):
            q[Q_SLICES["plant"].start + PLANT_COEFFS.index(c)] = val
        g = np.asarray(grad(t, x)).ravel()
        expected = g[0] + g[1:] @ np.asarray(xdot(t, x, q)).ravel()
        r0, r1, r2 = (np.asarray(v).ravel() for v in signals(t))
        values = {**{f"z1_{a}": z1[i] for i, a in enumerate(d.axis_names)},
                  **{f"z2_{a}": z2[i] for i, a in enumerate(d.axis_names)},
                  **{f"{p}_{a}": r[i] for p, r in (("eta_d", r0), ("eta_d_dot", r1), ("eta_d_ddot", r2))
                     for i, a in enumerate(d.axis_names)},
                  **{f"plant.{c}": v for c, v in zip(box.names, qb)}, "t": t,
                  **{f"d_{a}": 0.0 for a in d.axis_names}}
        y = np.array([values[name] for name in S.names])  # whatever coordinates the shell problem chose
        lo, hi = evaluate(S.tapes["Vdot"], y[:, None], y[:, None])
        tol = 1e-9 * (1 + abs(expected))
        assert lo[0, 0] - tol <= expected <= hi[0, 0] + tol
