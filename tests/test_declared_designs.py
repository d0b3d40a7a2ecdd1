"""Declared designs (issue 12): barrier types, time-varying constraints, generated claims, refusals, the shipped
designs and the paper's declaration through --design.

Independent computations: barrier derivatives against central finite differences and closed forms; the
generated claims against a deliberately wrong declaration (refuted, with a counterexample); the declared
manipulator plant against numpy's solve of the hand-written equation of motion; the paper's declaration file
against the default path (same code, same trajectory bytes); a sweep point against a direct run.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import sblf_tools.verify as V
from sblf_tools.design.closed_loop import build_closed_loop
from sblf_tools.design.declaration import (
    Declaration,
    Law,
    Network,
    Simulation,
    check_declaration,
    make_plant,
    make_reference,
)
from sblf_tools.design.declared import declared_scenario, prepare_declared
from sblf_tools.design.derive import derive
from sblf_tools.model.barrier import barrier_terms
from sblf_tools.model.constraint import asymmetric, symmetric, time_varying
from sblf_tools.util.errors import DeclarationError
from sblf_tools.verify.constants import design_constants
from sblf_tools.verify.generated import design_claims

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ROOT / "designs"


def _scalar(barrier="sblf", constraint=None, law_kind="model-based", alpha1=None, eta0=0.05):
    """x1_dot = x2, x2_dot = -x1 - 0.5 x2 + u with the reference 0.25 sin t (dyadic numbers: exact folding)."""
    x1, x2, t = ca.SX.sym("x1"), ca.SX.sym("x2"), ca.SX.sym("t")
    plant = make_plant(eta=x1, v=x2, t=t, J=1, M=1, n=x1 + 0.5 * x2, name="scalar-test", axis_names=("x1",))
    ref = make_reference(t, 0.25 * ca.sin(t))
    net = Network(nodes=(8,), width=1.0, gamma=(2.0,), sigma=(0.125,), centre_box=(1, 1, 1, 1)) \
        if law_kind == "adaptive-rbf" else None
    law = Law(kind=law_kind, K1=2.0, K2=4.0, network=net, alpha1=alpha1)
    c = constraint(t) if callable(constraint) else (constraint or symmetric(0.25))
    return check_declaration(Declaration(
        name="scalar-test", plant=plant, reference=ref, constraint=c, barrier=barrier, law=law,
        sim=Simulation(t_final=2.0, dt=0.002, eta0=(eta0,), v0=(0.0,)), variant="test"))


def _ctx():
    return V.Context(settings=V.Settings(samples_log2=9, shell_log2=7, starts=2, trajectory=False, ic_samples=2))


def _verify(decl, ids=("V1dot", "V2dot")):
    d = derive(decl, parametric=True)
    sc = declared_scenario(decl)
    claims = [c for c in design_claims(d, sc, horizon=2.0, ic_samples=2) if c.id in ids]
    ctx = _ctx()
    ctx._constants = design_constants([d])
    return {c.id: V.verify_claim(c, ctx) for c in claims}


# --- barrier types -------------------------------------------------------------------------------

BARRIERS = [
    ("log-symmetric", "sblf", lambda t: symmetric(0.25)),
    ("log-asymmetric", "ablf", lambda t: asymmetric(0.125, 0.375)),
    ("log-time-varying", "tv-log", lambda t: time_varying(t, k_b=0.25 + 0.125 * ca.exp(-t), k_a=0.375 - 0.125 * ca.sin(t))),
    ("tan", "tan", lambda t: asymmetric(0.25, 0.375)),
    ("quadratic", "quadratic", lambda t: symmetric(0.25)),
]


@pytest.mark.parametrize("label, barrier, constraint", BARRIERS, ids=[b[0] for b in BARRIERS])
def test_barrier_derivative_factor_and_time_term_match_finite_differences(label, barrier, constraint):
    """dV/dz = z / Lambda and dV/dt|_z = z psi / Lambda (the per-axis form of eq. (10)) at random points."""
    from sblf_tools.model.barrier import BARRIER_ALIASES

    t = ca.SX.sym("t")
    z = ca.SX.sym("z")
    c = constraint(t)
    V1, lam, psi = barrier_terms(BARRIER_ALIASES[barrier], z, c, t)
    lam = 1.0 if lam is None else lam
    psi = 0.0 if psi is None else psi
    f = ca.Function("f", [z, t], [V1, z / lam, z * psi / lam, *c.bounds(t)])
    rng = np.random.default_rng(1)
    for _ in range(50):
        tt = rng.uniform(0, 5)
        lo, up = (float(x) for x in f(0.0, tt)[3:])
        zz = rng.uniform(-0.95 * lo, 0.95 * up)
        h = 1e-6
        dz = (float(f(zz + h, tt)[0]) - float(f(zz - h, tt)[0])) / (2 * h)
        dt = (float(f(zz, tt + h)[0]) - float(f(zz, tt - h)[0])) / (2 * h)
        _, grad, tterm = (float(x) for x in f(zz, tt)[:3])
        assert dz == pytest.approx(grad, rel=1e-6, abs=1e-9), (label, zz, tt)
        assert dt == pytest.approx(tterm, rel=1e-5, abs=1e-8), (label, zz, tt)


@pytest.mark.parametrize("label, barrier, constraint", BARRIERS[:4], ids=[b[0] for b in BARRIERS[:4]])
def test_barrier_grows_without_bound_at_the_constraint(label, barrier, constraint):
    """The invariance argument needs V1 -> inf as z1 -> either bound (V1 finite inside)."""
    from sblf_tools.model.barrier import BARRIER_ALIASES

    t, z = ca.SX.sym("t"), ca.SX.sym("z")
    c = constraint(t)
    V1 = ca.Function("V", [z, t], [barrier_terms(BARRIER_ALIASES[barrier], z, c, t)[0]])
    B = ca.Function("B", [t], list(c.bounds(t)))
    for tt in (0.0, 1.5):
        lo, up = (float(x) for x in B(tt))
        for side, k in ((1, up), (-1, lo)):
            values = [float(V1(side * k * (1 - g), tt)) for g in (1e-2, 1e-4, 1e-8)]
            assert all(np.isfinite(values)) and values[0] < values[1] < values[2], (label, side, values)
            assert values[2] > 3.0  # log-type: ~ -1/2 log(2 g); tan-type: ~ k^2 / (pi^2 g)


@pytest.mark.parametrize("label, barrier, constraint", BARRIERS, ids=[b[0] for b in BARRIERS])
def test_generated_step_claims_are_proved_for_every_barrier(label, barrier, constraint):
    r = _verify(_scalar(barrier=barrier, constraint=constraint, eta0=0.125))
    assert r["V1dot"].verdict == "proved", (label, r["V1dot"].proof)
    assert r["V2dot"].verdict == "proved", (label, r["V2dot"].proof)


def test_adaptive_law_step_claims_are_proved():
    r = _verify(_scalar(law_kind="adaptive-rbf", eta0=0.125))
    assert r["V1dot"].verdict == "proved" and r["V2dot"].verdict == "proved"


# --- deliberately wrong declarations -------------------------------------------------------------

def test_hand_written_alpha1_without_the_barrier_factor_is_refuted_with_a_counterexample():
    """alpha1 = J^-1 (-K1 z1 + eta_d_dot): the quadratic design's alpha1 under an SBLF."""
    wrong = _scalar(alpha1=lambda ctx: ctx.J_inv @ (-ctx.K1 @ ctx.z1 + ctx.eta_d_dot), eta0=0.125)
    r = _verify(wrong, ids=("V1dot",))["V1dot"]
    assert r.verdict == "refuted"
    cx = r.counterexample
    assert cx["precision_check"]["outcome"] == "survives"
    # at the counterexample the two sides differ by far more than rounding
    assert abs(cx["lhs"] - cx["rhs"]) > 1e-6 * max(1.0, abs(cx["rhs"]))


def test_time_varying_bound_without_the_kdot_term_is_refuted():
    """A time-varying log barrier with the constant-bound alpha1 (no -psi = z1 k_dot / k term)."""
    def no_kdot(ctx):
        return ctx.J_inv @ (-ctx.Lambda * (ctx.K1 @ ctx.z1) + ctx.eta_d_dot)

    cons = BARRIERS[2][2]
    good = _verify(_scalar(barrier="tv-log", constraint=cons, eta0=0.125), ids=("V1dot",))["V1dot"]
    bad = _verify(_scalar(barrier="tv-log", constraint=cons, eta0=0.125, alpha1=no_kdot), ids=("V1dot",))["V1dot"]
    assert good.verdict == "proved"
    assert bad.verdict == "refuted" and bad.counterexample["precision_check"]["outcome"] == "survives"


def test_time_varying_constraint_enters_the_monitor_ratio_at_its_time():
    decl = _scalar(barrier="tv-log", constraint=BARRIERS[2][2], eta0=0.125)
    loop = build_closed_loop(derive(decl))
    d = loop.design
    for tt, z in ((0.0, 0.2), (1.0, -0.2), (3.0, 0.1)):
        lo = 0.375 - 0.125 * np.sin(tt)
        up = 0.25 + 0.125 * np.exp(-tt)
        eta = z + 0.25 * np.sin(tt)
        x = np.array([eta, 0.0])
        expected = z / up if z >= 0 else -z / lo
        assert float(loop.z1_ratio(tt, x)) == pytest.approx(expected, rel=1e-14)
        lo_f, up_f = (float(v) for v in d.bounds_function(tt))
        assert (lo_f, up_f) == pytest.approx((lo, up), rel=1e-15)


# --- the manipulator against its hand-written equation of motion ---------------------------------

def test_declared_manipulator_plant_is_the_hand_written_equation_of_motion():
    from sblf_tools.model.manipulator import KELLY_2005 as p

    d = prepare_declared(DESIGNS / "two-link-manipulator.py").loop.design
    tau = ca.SX.sym("tau", 2)
    f = ca.Function("vdot", [d.eta, d.v, tau], [d.vessel.v_dot(tau)])
    rng = np.random.default_rng(2)
    for _ in range(20):
        q, qd, tq = rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2), rng.uniform(-50, 50, 2)
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        M = np.array([[p.m1 * p.lc1**2 + p.m2 * (p.l1**2 + p.lc2**2 + 2 * p.l1 * p.lc2 * c2) + p.I1 + p.I2,
                       p.m2 * (p.lc2**2 + p.l1 * p.lc2 * c2) + p.I2],
                      [p.m2 * (p.lc2**2 + p.l1 * p.lc2 * c2) + p.I2, p.m2 * p.lc2**2 + p.I2]])
        h = p.m2 * p.l1 * p.lc2 * s2
        C = np.array([[-h * qd[1], -h * (qd[0] + qd[1])], [h * qd[0], 0.0]])
        g = np.array([(p.m1 * p.lc1 + p.m2 * p.l1) * p.g * np.sin(q[0]) + p.m2 * p.lc2 * p.g * np.sin(q[0] + q[1]),
                      p.m2 * p.lc2 * p.g * np.sin(q[0] + q[1])])
        fr = np.array([p.fv1, p.fv2]) * qd + np.array([p.fc1, p.fc2]) * np.tanh(qd / p.coulomb_eps)
        expected = np.linalg.solve(M, tq - C @ qd - g - fr)
        assert np.asarray(f(q, qd, tq)).ravel() == pytest.approx(expected, rel=1e-12, abs=1e-12)


# --- refusals -------------------------------------------------------------------------------------

def _with(decl, **changes):
    return dataclasses.replace(decl, **changes)


def _bad_cases():
    base = _scalar()
    t = base.plant.t
    x1, x2 = base.plant.eta, base.plant.v
    y = ca.SX.sym("y")
    return [
        ("reference.eta_d", lambda: _with(base, reference=make_reference(t, ca.vertcat(ca.sin(t), ca.cos(t))))),
        ("law.K1", lambda: _with(base, law=dataclasses.replace(base.law, K1=np.ones((2, 2))))),
        ("law.K2", lambda: _with(base, law=dataclasses.replace(base.law, K2=-1.0))),
        ("plant.M", lambda: make_plant(eta=x1, v=x2, t=t, J=1, M=1 - 2 * x1**2, n=x1)),
        ("plant.n", lambda: make_plant(eta=x1, v=x2, t=t, J=1, M=1, n=x1 + y)),
        ("plant.J", lambda: make_plant(eta=x1, v=x2, t=t, J=ca.SX.eye(2), M=1, n=x1)),
        ("sim.eta0", lambda: _with(base, sim=dataclasses.replace(base.sim, eta0=(0.3,)))),
        ("constraint.k_b", lambda: asymmetric(0.1, -0.2)),
        ("law.network", lambda: _with(base, law=dataclasses.replace(base.law, kind="adaptive-rbf"))),
        ("barrier", lambda: _with(base, barrier="cubic")),
        ("sim.t_final", lambda: _with(base, sim=dataclasses.replace(base.sim, t_final=1.0005))),
    ]


@pytest.mark.parametrize("field, build", _bad_cases(), ids=[c[0] for c in _bad_cases()])
def test_bad_declarations_are_refused_in_one_line_naming_the_field(field, build):
    with pytest.raises(DeclarationError) as info:
        check_declaration(build())
    msg = str(info.value)
    assert "\n" not in msg and field.split(".")[-1] in msg and "valid" in msg, msg


def test_bad_declaration_files_fail_in_one_line_with_exit_2(tmp_path):
    cases = {
        "nodeclare.py": ("x = 1\n", "defines no declare()"),
        "syntax.py": ("def declare(:\n", "SyntaxError"),
        "outside.py": ((DESIGNS / "scalar.py").read_text().replace("eta0=(0.1,)", "eta0=(0.9,)"), "sim.eta0[0] (x1)"),
    }
    for name, (text, expected) in cases.items():
        f = tmp_path / name
        f.write_text(text)
        res = subprocess.run([sys.executable, "-m", "sblf_tools", "simulate", "--design", str(f), "--out",
                              str(tmp_path / ("out-" + name))], capture_output=True, text=True)
        assert res.returncode == 2, res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and expected in lines[0], res.stderr
        assert not (tmp_path / ("out-" + name)).exists()


# --- shipped designs, the paper's declaration, new-design, sweep ----------------------------------

@pytest.mark.parametrize("name", ["scalar", "two-link-manipulator", "vessel-corridor"])
def test_shipped_designs_keep_their_constraint_and_their_step_claims_are_proved(name):
    from sblf_tools.design.declared import design_variants
    from sblf_tools.run import run

    for variant in design_variants(DESIGNS / f"{name}.py"):
        prep = prepare_declared(DESIGNS / f"{name}.py", variant=variant, t_final=2.0)
        result, _ = run(prep, backend="casadi")
        assert result.extra["verdict"]["class"] == "kept", (name, variant, result.message)
        d = derive(prep.loop.design.declaration, parametric=True)
        ctx = _ctx()
        ctx._constants = design_constants([d])
        for claim in design_claims(d, prep.scenario, horizon=2.0)[:2]:
            r = V.verify_claim(claim, ctx)
            assert r.verdict == "proved", (name, variant, claim.id, r.proof)


def test_paper_declaration_file_is_the_default_paper_design_bit_for_bit(tmp_path):
    from sblf_tools.paper.preparation import prepare
    from sblf_tools.run import run

    for law, variant in (("sblf-nn", "printed"), ("sblf-ideal", "corrected")):
        declared = prepare_declared(DESIGNS / "zhao-he-ge-2014.py", law=law, variant=variant, t_final=0.5)
        default = prepare({"sim": {"t_final": 0.5}}, law, variant)
        assert declared.loop.rhs.serialize() == default.loop.rhs.serialize()
        a, _ = run(declared, backend="casadi", recheck=False)
        b, _ = run(default, backend="casadi", recheck=False)
        for key in ("t", "eta", "v", "z1", "tau"):
            assert np.array_equal(a.arrays[key], b.arrays[key]), key


def test_new_design_template_runs_and_its_claims_are_proved(tmp_path):
    from sblf_tools.design.new_design import write_new_design
    from sblf_tools.run import run

    path = write_new_design("my-design", tmp_path)
    for variant in ("model-based", "adaptive"):
        prep = prepare_declared(path, variant=variant, t_final=1.0)
        result, _ = run(prep, backend="casadi")
        assert result.extra["verdict"]["class"] == "kept"
    with pytest.raises(Exception, match="exists"):
        write_new_design("my-design", tmp_path)


def test_sweep_point_of_a_declared_design_equals_a_direct_run_with_that_gain(tmp_path):
    from sblf_tools.run import run
    from sblf_tools.studies.declared_sweep import declared_base
    from sblf_tools.studies.sweep import run_sweep

    f = DESIGNS / "scalar.py"
    base = declared_base(str(f), None, None, 1.0)
    rows = run_sweep([("K2_scale", [0.5, 2.0])], base, "sblf-ideal", "model-based", str(tmp_path / "sw"),
                     workers=1, backend="casadi", quiet=True)
    decl = prepare_declared(f, t_final=1.0).loop.design.declaration
    direct = dataclasses.replace(decl, law=dataclasses.replace(decl.law, K2=2.0 * 4.0))
    from sblf_tools.design.prepared import Prepared

    d = derive(direct)
    res, _ = run(Prepared({}, declared_scenario(direct, t_final=1.0), d.law, d.variant, build_closed_loop(d)),
                 backend="casadi")
    row = next(r for r in rows if r["params"]["K2_scale"] == 2.0)
    assert row["max_abs_tau"] == pytest.approx(res.metrics["max_abs_tau"], rel=1e-12)
    assert row["rms_z1_tail"] == pytest.approx(res.metrics["rms_z1_tail"], rel=1e-9)
    saved = json.loads((tmp_path / "sw" / "results.json").read_text())
    assert saved["base_config"]["__design__"]["file"] == str(f)
