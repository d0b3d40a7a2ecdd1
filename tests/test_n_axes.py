"""The numeric layers for n != 3 axes: fixed-step backends, the compiled rollout, stop messages, the reference
integrator's event location under a general (asymmetric, time-varying) constraint.

The closed loops are built by hand (a stand-in for a declared design): n double integrators with damping,
eta_dot = v, v_dot = tau - c v, and either a model-based law or an adaptive RBF law of the form of (20)-(21).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest
from scipy import optimize

from sblf_tools import codegen
from sblf_tools.codegen.cache import BuildCache
from sblf_tools.codegen.functions import nn_kernel_functions
from sblf_tools.design.closed_loop import ClosedLoop
from sblf_tools.model.rbf import build_rbf, gaussian_basis
from sblf_tools.sim.reference_integrator import ReferenceOptions, casadi_evaluator, integrate_reference
from sblf_tools.sim.simulate import CasadiBackend, simulate
from sblf_tools.sim.verdict import classify

DAMPING = 0.7  # c of v_dot = tau - c v [1/s]


@dataclass(frozen=True)
class FakeDesign:
    """The attributes of backstepping.Design that the numeric layers read."""

    law: str
    variant: str
    vessel: object
    reference: object
    rbf: object
    Nb: np.ndarray
    t: ca.SX
    eta: ca.SX
    v: ca.SX
    W: ca.SX
    z1: ca.SX
    alpha1: ca.SX
    alpha1_dot: ca.SX
    z2: ca.SX
    V1: ca.SX
    V2: ca.SX
    f_model: ca.SX
    nn_out: ca.SX
    tau: ca.SX
    W_dot: ca.SX
    Nb_expr: ca.DM
    axis_names: tuple
    Z: ca.SX = field(default_factory=lambda: ca.SX(0, 1))
    p: ca.SX = field(default_factory=lambda: ca.SX(0, 1))
    p_value: np.ndarray = field(default_factory=lambda: np.zeros(0))
    extras: dict = field(default_factory=dict)
    tau_max: np.ndarray | None = None
    constraint_kind: str = "symmetric"
    bounds_function: ca.Function | None = None
    param_layout: tuple = ()
    ratio: ca.SX | None = None  # the monitored ratio (1 at the barrier)

    @property
    def is_parametric(self) -> bool:
        return False

    @property
    def is_nn(self) -> bool:
        return self.law.endswith("-nn")

    @property
    def is_barrier(self) -> bool:
        return self.law.startswith("sblf")

    def node_counts(self) -> dict:
        return {"tau": int(ca.n_nodes(self.tau))}


class _Plant:
    def __init__(self, v, n):
        self.v, self.n = v, n

    def eta_dot(self):
        return self.v

    def v_dot(self, tau):  # ClosedLoop.named_functions passes a 3-vector today; the plant takes its n entries
        return tau[: self.n] - DAMPING * self.v


def make_loop(n: int, nn: bool, names: tuple, Nb, eta_d=None, bounds=None) -> ClosedLoop:
    """A closed loop of n damped double integrators tracking ``eta_d(t)`` (default A_i sin(w_i t)).

    ``bounds = (k_lower(t), k_upper(t))`` (callables of t giving n x 1 SX) makes the constraint general:
    -k_lower_i(t) < z1_i < k_upper_i(t), ratio_i = z1_i/k_upper_i or -z1_i/k_lower_i.
    """
    t, eta, v = ca.SX.sym("t"), ca.SX.sym("eta", n), ca.SX.sym("v", n)
    if eta_d is None:
        eta_d = ca.vertcat(*[0.3 * (i + 1) * ca.sin((0.5 + 0.25 * i) * t) for i in range(n)])
    z1 = eta - eta_d
    K1, K2 = 2.0, 3.0
    alpha1 = -K1 * z1 + ca.jacobian(eta_d, t)
    alpha1_dot = ca.jacobian(alpha1, eta) @ v + ca.jacobian(alpha1, t)
    z2 = v - alpha1
    f_model = DAMPING * v + alpha1_dot
    Nb = np.asarray(Nb, dtype=float)
    V1 = 0.5 * ca.sum1(ca.log(ca.DM(Nb**2) / (ca.DM(Nb**2) - z1**2)))
    extras, rbf, layout, p_value = {}, None, (), np.zeros(0)
    if nn:
        nodes = tuple(4 + 3 * i for i in range(n))
        Z = ca.vertcat(eta, v, alpha1, alpha1_dot)
        rbf = build_rbf(nodes, 2.0, "random-box", 7, n_inputs=int(Z.shape[0]), box=[1.5] * int(Z.shape[0]))
        W = ca.SX.sym("W", rbf.n_weights)
        starts = np.cumsum((0,) + nodes)
        blocks = [W[int(starts[j]) : int(starts[j + 1])] for j in range(n)]
        S = gaussian_basis(rbf, Z, width=ca.SX(2.0))
        S_j = [S[:nj] for nj in nodes]
        nn_out = ca.vertcat(*[ca.dot(blocks[j], S_j[j]) for j in range(n)])
        nn_sym = ca.SX.sym("nn_out", n)

        def law_tau(nn_value):
            return -K2 * z2 - z1 + nn_value

        tau = law_tau(nn_out)
        gamma, sigma = [1.5 + 0.5 * j for j in range(n)], [0.01 * (j + 1) for j in range(n)]
        W_dot = ca.vertcat(*[-gamma[j] * (S_j[j] * z2[j] + sigma[j] * blocks[j]) for j in range(n)])
        extras = {"nn_sym": nn_sym, "tau_of_nn": law_tau(nn_sym)}
        layout = (("gamma", (n, 1)), ("sigma", (n, 1)), ("width", (1, 1)))
        p_value = np.concatenate([gamma, sigma, [2.0]])
        law = "sblf-nn"
    else:
        W, nn_out = ca.SX(0, 1), ca.SX.zeros(n, 1)
        tau = f_model - K2 * z2 - z1
        W_dot = ca.SX(0, 1)
        law = "sblf-ideal"
    kind, bounds_fn, ratio = "symmetric", None, ca.fabs(z1) / ca.DM(Nb)
    if bounds is not None:
        kind = "asymmetric"
        k_lower, k_upper = bounds(t)
        bounds_fn = ca.Function("sblf_bounds", [t], [k_lower, k_upper], ["t"], ["k_lower", "k_upper"])
        ratio = ca.if_else(z1 >= 0, z1 / k_upper, -z1 / k_lower)
    design = FakeDesign(
        law=law, variant="test", vessel=_Plant(v, n), reference=SimpleNamespace(t=t, eta_d=eta_d), rbf=rbf, Nb=Nb,
        t=t, eta=eta, v=v, W=W, z1=z1, alpha1=alpha1, alpha1_dot=alpha1_dot, z2=z2, V1=V1,
        V2=V1 + 0.5 * ca.dot(z2, z2), f_model=f_model, nn_out=nn_out, tau=tau, W_dot=W_dot,
        Nb_expr=ca.DM(Nb), axis_names=names, extras=extras, constraint_kind=kind, bounds_function=bounds_fn,
        param_layout=layout, p_value=p_value, ratio=ratio, **({"Z": Z} if nn else {}),
    )
    x = ca.vertcat(eta, v, W)
    loop = ClosedLoop(design, x, ca.vertcat(v, tau - DAMPING * v, W_dot), tau)
    if bounds is not None:  # the loop's own ratio, whichever way ClosedLoop builds it
        loop.__dict__["z1_ratio"] = ca.Function("sblf_z1_ratio", [t, x], [ratio], ["t", "x"], ["ratio"])
        loop.__dict__["monitor"] = ca.Function("sblf_monitor", [t, x], [ratio, tau], ["t", "x"], ["ratio", "tau"])
    return loop


def _need_cc():
    if not codegen.compiler_available():
        pytest.skip("no working C compiler; set CC or install gcc to run the compile tests")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return BuildCache(tmp_path_factory.mktemp("sblf-n-axes-cache"))


def _x0(loop: ClosedLoop, scale: float = 0.2) -> np.ndarray:
    n = loop.n_axes
    rng = np.random.default_rng(3)
    rest = loop.n_states - 2 * n
    return np.concatenate([rng.uniform(-scale, scale, n), rng.uniform(-scale, scale, n), rng.normal(0, 0.1, rest)])


def _assert_bitwise(a, b):
    assert a.k_last == b.k_last and a.flag == b.flag and a.flag_index == b.flag_index
    assert a.first_violation_k == b.first_violation_k
    assert np.array_equal(a.k_store, b.k_store)
    assert np.array_equal(a.x_store, b.x_store) and np.array_equal(a.x_last, b.x_last)
    assert np.array_equal(a.max_ratio, b.max_ratio) and np.array_equal(a.max_abs_tau, b.max_abs_tau)
    assert np.array_equal(a.max_ratio_k, b.max_ratio_k)


CASES = {
    "n1-ideal": dict(n=1, nn=False, names=("q",), Nb=[0.5]),
    "n1-nn": dict(n=1, nn=True, names=("q",), Nb=[0.5]),
    "n2-ideal": dict(n=2, nn=False, names=("q1", "q2"), Nb=[0.5, 0.6]),
    "n2-nn": dict(n=2, nn=True, names=("q1", "q2"), Nb=[0.5, 0.6]),
}


@pytest.mark.needs_cc
@pytest.mark.parametrize("case", sorted(CASES))
def test_c_backend_is_bitwise_the_casadi_backend(case, cache):
    _need_cc()
    loop = make_loop(**CASES[case])
    assert loop.n_axes == CASES[case]["n"]
    if CASES[case]["nn"]:
        assert nn_kernel_functions(loop) is not None  # the split NN kernel applies to n blocks
    be_c = codegen.CBackend(loop, "rk4", cache=cache, note=None)
    assert be_c.library.manifest["model"]["nn_kernel"] is CASES[case]["nn"]
    x0 = _x0(loop)
    a = CasadiBackend(loop, "rk4").advance(0, x0, 300, 1e-2, 7, True, 1e8)
    b = be_c.advance(0, x0, 300, 1e-2, 7, True, 1e8)
    _assert_bitwise(a, b)
    assert a.max_ratio.shape == (loop.n_axes,)
    ra = simulate(loop, x0, 1e-2, 300, CasadiBackend(loop, "rk4"), store_every=5)
    rc = simulate(loop, x0, 1e-2, 300, be_c, store_every=5)
    for key in ra.arrays:
        assert np.array_equal(ra.arrays[key], rc.arrays[key]), key
    assert ra.metrics == rc.metrics
    assert ra.arrays["eta"].shape[1] == loop.n_axes and ra.arrays["z1"].shape[1] == loop.n_axes
    assert ra.arrays["W_norm"].shape[1] == loop.n_axes
    assert len(ra.metrics["max_ratio"]) == loop.n_axes


@pytest.mark.needs_cc
def test_batch_and_eval_monitor_for_two_axes(cache):
    _need_cc()
    from sblf_tools.codegen.backend import rollout_batch

    loop = make_loop(**CASES["n2-nn"])
    be_c = codegen.CBackend(loop, "rk4", cache=cache, note=None)
    x0s = np.stack([_x0(loop, 0.1), _x0(loop, 0.3)])
    chunks = rollout_batch(be_c, x0s, None, 200, 1e-2, store_every=10, threads=2)
    for x0, chunk in zip(x0s, chunks):
        _assert_bitwise(chunk, CasadiBackend(loop, "rk4").advance(0, x0, 200, 1e-2, 10, True, 1e8))
    from sblf_tools.sim.reference_integrator import compiled_evaluator

    ev, vm = compiled_evaluator(loop, be_c.library), casadi_evaluator(loop)
    for got, want in zip(ev.monitor(0.3, x0s[0]), vm.monitor(0.3, x0s[0])):
        assert np.array_equal(got, want)


def test_barrier_stop_names_the_axis_and_time():
    """Axis q2 starts at z1_2 = 0.3 moving out at 5 m/s against Nb_2 = 0.6: the fixed-step run stops on q2 at the
    first step past the contact (the law's barrier terms are absent here, so the loop does cross)."""
    loop = make_loop(n=2, nn=False, names=("q1", "q2"), Nb=[0.5, 0.6], eta_d=ca.SX.zeros(2, 1))
    x0 = np.array([0.0, 0.3, 0.0, 5.0])
    dt = 1e-3
    result = simulate(loop, x0, dt, 2000, CasadiBackend(loop, "rk4"))
    assert result.status == "barrier"
    assert result.extra["stop"]["axis"] == "q2"
    ratio = np.abs(result.arrays["z1"][:, 1]) / 0.6
    k = int(np.argmax(ratio >= 1.0))
    assert result.extra["stop"]["t"] == pytest.approx(result.arrays["t"][k]) and ratio[k - 1] < 1.0
    assert "on axis q2" in result.message and "Nb1_2 = 0.6" in result.message
    verdict = classify(result, "fixed")
    assert verdict["axis"] == "q2" and len(verdict["min_gap"]) == 2


def _scalar_loop(kb):
    """n = 1, eta_d = 0, tau = 0: z1(t) = eta0 + v0 (1 - exp(-c t)) / c (closed form), bounds (0.3, kb(t))."""
    loop = make_loop(n=1, nn=False, names=("s",), Nb=[1.0], eta_d=ca.SX.zeros(1, 1),
                     bounds=lambda t: (ca.SX(0.3), kb(t)))
    zero = ca.Function("tau0", [loop.design.t, loop.x], [ca.SX.zeros(1, 1)])
    x_dot = ca.vertcat(loop.design.v, -DAMPING * loop.design.v)
    plain = ClosedLoop(loop.design, loop.x, x_dot, zero(loop.design.t, loop.x))
    plain.__dict__["z1_ratio"] = loop.z1_ratio
    d = loop.design
    ratio = loop.z1_ratio(d.t, loop.x)
    plain.__dict__["monitor"] = ca.Function("sblf_monitor", [d.t, loop.x], [ratio, ca.SX.zeros(1, 1)],
                                            ["t", "x"], ["ratio", "tau"])
    return plain


def _z1(t, v0):
    return v0 * (1.0 - np.exp(-DAMPING * t)) / DAMPING


def test_reference_integrator_locates_contact_with_the_lower_bound():
    loop = _scalar_loop(lambda t: ca.SX(0.5))
    v0 = -1.0
    t_star = -np.log(1.0 - 0.3 * DAMPING / -v0) / DAMPING  # z1(t*) = -k_lower = -0.3
    result = integrate_reference(loop, np.array([0.0, v0]), 2.0, casadi_evaluator(loop), ReferenceOptions())
    assert result.status == "barrier"
    assert result.extra["stop"]["axis"] == "s"
    assert abs(result.extra["stop"]["t"] - t_star) < 1e-9
    assert result.extra["events"][0]["axis"] == "s"


def test_reference_integrator_locates_contact_with_a_time_varying_bound():
    loop = _scalar_loop(lambda t: 0.5 - 0.2 * t)
    v0 = 2.0
    t_star = optimize.brentq(lambda t: _z1(t, v0) - (0.5 - 0.2 * t), 0.0, 2.0, xtol=1e-15)
    result = integrate_reference(loop, np.array([0.0, v0]), 2.0, casadi_evaluator(loop), ReferenceOptions())
    assert result.status == "barrier" and result.extra["stop"]["axis"] == "s"
    assert abs(result.extra["stop"]["t"] - t_star) < 1e-9
    assert result.metrics["min_gap"][0] == 0.0
    assert result.metrics["min_gap_t"][0] == pytest.approx(t_star, abs=1e-9)


def test_fixed_step_stop_message_names_the_bound_at_that_time():
    loop = _scalar_loop(lambda t: 0.5 - 0.2 * t)
    v0, dt = 2.0, 1e-3
    t_star = optimize.brentq(lambda t: _z1(t, v0) - (0.5 - 0.2 * t), 0.0, 2.0, xtol=1e-15)
    result = simulate(loop, np.array([0.0, v0]), dt, 2000, CasadiBackend(loop, "rk4"))
    assert result.status == "barrier" and result.extra["stop"]["axis"] == "s"
    t_stop = result.extra["stop"]["t"]
    assert t_star <= t_stop < t_star + dt
    bound = 0.5 - 0.2 * t_stop
    assert f"k_upper_1(t) = {bound:.6g}" in result.message and "on axis s" in result.message


@pytest.mark.needs_cc
def test_standalone_sim_for_two_axes(cache, tmp_path):
    """sblf_sim of an n = 2 loop: the CSV columns of n axes, the rows of the rollout (printed with 17 digits, so
    they parse back to the same doubles), the barrier stop named by the loop's axis."""
    import subprocess

    _need_cc()
    loop = make_loop(n=2, nn=False, names=("q1", "q2"), Nb=[0.5, 0.6], eta_d=ca.SX.zeros(2, 1))
    lib = codegen.CBackend(loop, "rk4", cache=cache, note=None).library
    sim = lib.path / "sblf_sim"
    out = tmp_path / "run.csv"
    proc = subprocess.run([str(sim), "--x0-values", "0,0.3,0,5", "-n", "2000", "--out", str(out)],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 3, proc.stderr
    assert "on axis q2" in proc.stderr and "max |z1_i|/Nb_i = [" in proc.stderr
    header = out.read_text().splitlines()[0].split(",")
    assert header == ["k", "t", "eta_q1", "eta_q2", "v_q1", "v_q2", "ratio_1", "ratio_2", "tau_1", "tau_2"]
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    chunk = CasadiBackend(loop, "rk4").advance(0, np.array([0.0, 0.3, 0.0, 5.0]), 2000, 1e-3, 1, True, 1e8)
    assert np.array_equal(rows[1:, 0].astype(np.int64), chunk.k_store)
    assert np.array_equal(rows[1:, 2:6], chunk.x_store)
    scalar = _scalar_loop(lambda t: 0.5 - 0.2 * t)
    lib1 = codegen.CBackend(scalar, "rk4", cache=cache, note=None).library
    proc = subprocess.run([str(lib1.path / "sblf_sim"), "--x0-values", "0,2", "-n", "2000", "--quiet"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 3 and "on axis s: ratio =" in proc.stderr
    assert proc.stdout.splitlines()[0] == "k,t,eta_s,v_s,ratio_1,tau_1"
