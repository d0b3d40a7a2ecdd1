"""Bad input to the symbolic core's Python API fails at once, with one line naming the argument, the value and
what is valid (sblf_tools.util.validation); valid custom vessels, references and replaced Scenarios build the same
numbers as before."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from sblf_tools.design.closed_loop import build_closed_loop, saturate
from sblf_tools.design.derive import pinv_row
from sblf_tools.model.barrier import ablf_scalar, quadratic_v1, sblf_scalar, sblf_v1
from sblf_tools.model.plant import M_COND_LIMIT
from sblf_tools.model.rbf import RBFLayer, build_rbf, gaussian_basis, make_centres
from sblf_tools.model.reference import Reference, paper_reference, reference_from_expr
from sblf_tools.model.vessel import CYBERSHIP_II, build_cybership, custom_vessel, cybership_mass_matrix
from sblf_tools.paper.config import resolve
from sblf_tools.paper.declaration import alpha1_expr
from sblf_tools.paper.design import Interpretation, build_design
from sblf_tools.util.errors import ConfigError, UsageError

SC = resolve()[1]  # the paper's scenario
M0 = np.diag([25.0, 35.0, 3.0])
W_FOREIGN = ca.SX.sym("w")
V_FOREIGN = ca.SX.sym("v", 3)  # same name as custom_vessel's v, a different symbol
T_FOREIGN = ca.SX.sym("t")


def C0(v):
    return ca.SX.zeros(3, 3)


def D0(v):
    return ca.diag(ca.vertcat(2.0, 3.0, 1.0) + ca.fabs(v))


def _vessel(**kw):
    args = {"M": M0, "C": C0, "D": D0, **kw}
    return custom_vessel(args.pop("M"), **args)


def _ref(expr_of_t):
    t = ca.SX.sym("t")
    return reference_from_expr(t, expr_of_t(t))


def _sc(**changes):
    return dataclasses.replace(SC, **changes)


def _hand_reference(eta_d, eta_d_dot=None, eta_d_ddot=None):
    t = ca.SX.sym("t")
    parts = [e(t) if callable(e) else ca.SX.zeros(3, 1) for e in (eta_d, eta_d_dot, eta_d_ddot)]
    return Reference("hand", t, *parts)


LAYER = build_rbf((5, 5, 5), 2.0, "random-pm1", 0)
Z12 = ca.SX.sym("Z", 12)
X3 = ca.SX.sym("x", 3)
NAN = float("nan")
NB = SC.Nb

CASES = [
    # custom_vessel: M
    (lambda: _vessel(M=np.diag([1.0, np.inf, 1.0])), UsageError, ["M = ", "not finite", "3x3"]),
    (lambda: _vessel(M=np.diag([1.0, 1.0, 1e-11])), UsageError, ["M = ", "ill-conditioned", f"cond(M) <= {M_COND_LIMIT:g}"]),
    (lambda: _vessel(M=[[2.0, 1.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]]), UsageError, ["M = ", "not symmetric", "M = M^T"]),
    (lambda: _vessel(M=np.diag([1.0, -1.0, 1.0])), UsageError, ["M = ", "positive definite", "eigenvalues > 0"]),
    (lambda: _vessel(M=np.eye(2)), UsageError, ["M = ", "shape (2, 2)", "3x3"]),
    (lambda: _vessel(M=ca.SX.sym("m", 3, 3)), UsageError, ["M = ", "not numeric", "3x3"]),
    (lambda: _vessel(M="eye"), UsageError, ["M = 'eye'", "not numeric"]),
    # custom_vessel: C, D, g, d
    (lambda: _vessel(C=np.eye(3)), UsageError, ["C = ", "not callable", "C(v) returning a 3x3"]),
    (lambda: _vessel(C=lambda v: ca.SX.zeros(2, 3)), UsageError, ["C(v) has shape 2x3", "3x3", "of v only"]),
    (lambda: _vessel(C=lambda v: W_FOREIGN * ca.SX.eye(3)), UsageError, ["C(v) depends on", "w", "of v only"]),
    (lambda: _vessel(C=lambda v: ca.MX.eye(3)), UsageError, ["C(v) is an MX expression", "3x3"]),
    (lambda: _vessel(C=lambda v: v[7] * ca.SX.eye(3)), UsageError, ["C(v) raised", "3x3"]),
    (lambda: _vessel(D=lambda v: ca.diag(V_FOREIGN)), UsageError, ["D(v) depends on", "v_0", "of v only"]),
    (lambda: _vessel(D=lambda v: ca.diag(ca.vertcat(1.0, NAN, 1.0))), UsageError, ["D(v) = ", "not finite", "finite"]),
    (lambda: _vessel(D=lambda v: ca.diag(1.0 + v / ca.fabs(v))), UsageError, ["D(v) = ", "not finite at eta = 0, v = 0"]),
    (lambda: _vessel(D=lambda v: "damping"), UsageError, ["D(v) = 'damping'", "not a CasADi expression"]),
    (lambda: _vessel(g=lambda eta: ca.SX.zeros(3, 3)), UsageError, ["g(eta) has shape 3x3", "3x1"]),
    (lambda: _vessel(g=lambda eta: ca.vertcat(T_FOREIGN, 0, 0)), UsageError, ["g(eta) depends on", "t", "of eta only"]),
    (lambda: _vessel(d=lambda eta, v, t: ca.vertcat(1.0 / t, 0, 0)), UsageError, ["d(eta, v, t) = ", "not finite"]),
    (lambda: _vessel(d=lambda eta, v: ca.SX.zeros(3)), UsageError, ["d(eta, v, t) raised TypeError", "3x1"]),
    (lambda: _vessel(name=3), UsageError, ["name = 3", "non-empty string"]),
    # build_cybership
    (lambda: build_cybership("bogus"), UsageError, ["parameter_set = 'bogus'", "skjetne2005, m23-1.0115"]),
    (lambda: build_cybership(disturbance=([1.0, 2.0], [0.0] * 3, [0.0] * 3)), UsageError,
     ["disturbance[0] (amplitude)", "3 finite numbers"]),
    (lambda: build_cybership(disturbance=([1.0] * 3, [0.1, NAN, 0.1], [0.0] * 3)), UsageError,
     ["disturbance[1] (frequency)", "not finite"]),
    (lambda: build_cybership(disturbance=5), UsageError, ["disturbance = 5", "(amplitude, frequency, phase)"]),
    (lambda: build_cybership(coefficients=dataclasses.replace(CYBERSHIP_II, Xu=NAN)), UsageError,
     ["coefficients.Xu = nan", "finite number"]),
    (lambda: build_cybership(coefficients={}), UsageError, ["coefficients = {}", "CybershipCoefficients"]),
    (lambda: build_cybership(symbols=(2 * ca.SX.sym("e", 3), ca.SX.sym("v", 3), ca.SX.sym("t"))), UsageError,
     ["symbols[0] (eta)", "purely symbolic"]),
    # reference_from_expr
    (lambda: reference_from_expr(2 * ca.SX.sym("t"), ca.SX.zeros(3)), UsageError, ["t = ", "purely symbolic"]),
    (lambda: _ref(lambda t: ca.vertcat(t, t)), UsageError, ["eta_d has shape 2x1", "3x1"]),
    (lambda: _ref(lambda t: ca.vertcat(t, W_FOREIGN, t)), UsageError, ["eta_d depends on", "free symbols: w", "t only"]),
    (lambda: _ref(lambda t: ca.MX.zeros(3)), UsageError, ["eta_d is an MX expression", "3x1"]),
    # build_design: the arguments
    (lambda: build_design({"seed": 0}), UsageError, ["scenario = {'seed': 0}", "not a Scenario", "resolve"]),
    (lambda: build_design(SC, "sblf-bad"), UsageError, ["law = 'sblf-bad'", "sblf-ideal, sblf-nn, quad-ideal, quad-nn"]),
    (lambda: build_design(SC, "sblf-nn", "fixed"), UsageError, ["variant = 'fixed'", "printed, corrected, minimal"]),
    (lambda: build_design(SC, parametric="yes"), UsageError, ["parametric = 'yes'", "True or False"]),
    (lambda: build_design(SC, interpretation="y"), UsageError, ["interpretation = 'y'", "Interpretation"]),
    (lambda: build_design(SC, interpretation=Interpretation("z")), UsageError,
     ["interpretation.eq20_y_denominator = 'z'", "y, psi"]),
    (lambda: build_design(SC, vessel="cybership"), UsageError, ["vessel = 'cybership'", "not a Vessel"]),
    (lambda: build_design(SC, vessel=dataclasses.replace(build_cybership(), C=W_FOREIGN * ca.SX.eye(3))), UsageError,
     ["vessel.C depends on", "w", "vessel.eta, vessel.v, vessel.t"]),
    (lambda: build_design(SC, vessel=dataclasses.replace(build_cybership(), M=np.diag([1.0, 1.0, 0.0]))), UsageError,
     ["vessel.M = ", "positive definite"]),
    (lambda: build_design(SC, reference="paper"), UsageError, ["reference = 'paper'", "not a Reference"]),
    (lambda: build_design(SC, reference=_hand_reference(lambda t: ca.vertcat(t, t))), UsageError,
     ["reference.eta_d has shape 2x1", "3x1"]),
    (lambda: build_design(SC, reference=_hand_reference(lambda t: ca.SX.zeros(3), lambda t: W_FOREIGN * ca.SX.ones(3))),
     UsageError, ["reference.eta_d_dot depends on", "w", "reference.t only"]),
    # build_design: a custom reference at t = 0
    (lambda: build_design(SC, reference=_ref(lambda t: ca.vertcat(0.5 + 0 * t, 10.0, 0.0))), UsageError,
     ["eta_d,x(0) = 0.5", "z1_x(0) = Scenario.eta0[0] - eta_d,x(0) = 0.05 - 0.5 = -0.45", "|z1_x(0)| < Nb1[x] = 0.2",
      "(-0.15, 0.25)"]),
    (lambda: build_design(SC, reference=_ref(lambda t: ca.vertcat(0.0, 10.0, 1.0 + t))), UsageError,
     ["eta_d,psi(0) = 1", "Nb1[psi] = 0.785398"]),
    (lambda: build_design(SC, reference=_ref(lambda t: ca.vertcat(ca.log(t), 10.0, 0.0))), UsageError,
     ["reference.eta_d(0) = [-inf, 10.0, 0.0] is not finite", "t = 0"]),
    (lambda: build_design(SC, reference=_ref(lambda t: ca.vertcat(ca.sqrt(t), 10.0, 0.0))), UsageError,
     ["reference.eta_d_dot(0)", "not finite"]),
    # build_design: a dataclasses.replace'd Scenario
    (lambda: build_design(_sc(Nb=np.array([-0.2, 1.0, 0.785]))), ConfigError, ["Scenario.Nb", "out of range", "> 0"]),
    (lambda: build_design(_sc(Nb=0.5 * NB)), ConfigError, ["Scenario.Nb = ", "Nb = Nc1 - A0"]),
    (lambda: build_design(_sc(Nc1=np.array([0.0, 11.0, 2.0]))), ConfigError, ["Scenario.Nc1 (constraints.Nc1)", "> 0"]),
    (lambda: build_design(_sc(K1=np.diag([1.0, -1.0, 1.0]))), ConfigError,
     ["Scenario.K1 (gains.K1)", "not positive definite", "all eigenvalues > 0"]),
    (lambda: build_design(_sc(K1=np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))), ConfigError,
     ["Scenario.K1 (gains.K1)", "not symmetric", "K1 = K1^T > 0"]),
    (lambda: build_design(_sc(K1=np.ones(3))), ConfigError, ["Scenario.K1 (gains.K1)", "shape (3,)", "3x3"]),
    (lambda: build_design(_sc(K2=np.diag([1100.0, NAN, 110.0]))), ConfigError, ["Scenario.K2 (gains.K2)", "not finite"]),
    (lambda: build_design(_sc(nodes=(0, 512, 512))), ConfigError, ["Scenario.nodes (nn.nodes) = (0, 512, 512)", "integers in [1, "]),
    (lambda: build_design(_sc(nodes=512)), ConfigError, ["Scenario.nodes (nn.nodes) = 512", "a tuple of 3 integers"]),
    (lambda: build_design(_sc(dt=0.0)), ConfigError, ["Scenario.dt (sim.dt) = 0.0", "> 0 [s]"]),
    (lambda: build_design(_sc(dt=-1e-3)), ConfigError, ["Scenario.dt (sim.dt) = -0.001", "> 0 [s]"]),
    (lambda: build_design(_sc(dt=200.0)), ConfigError, ["Scenario.dt (sim.dt) = 200.0", "dt <= Scenario.t_final = 100.0"]),
    (lambda: build_design(_sc(t_final=100.0005)), ConfigError, ["t_final", "100.0005", "dt"]),  # config's time grid
    (lambda: build_design(_sc(t_final=NAN)), ConfigError, ["Scenario.t_final (sim.t_final) = nan", "finite number > 0"]),
    (lambda: build_design(_sc(gamma=np.array([0.01, NAN, 0.01]))), ConfigError, ["Scenario.gamma (nn.gamma)", "not finite"]),
    (lambda: build_design(_sc(sigma=(0.1, -0.1, 0.1))), ConfigError, ["Scenario.sigma (nn.sigma)", "each > 0"]),
    (lambda: build_design(_sc(width=0.0)), ConfigError, ["Scenario.width (nn.width) = 0.0", "> 0"]),
    (lambda: build_design(_sc(width="50")), ConfigError, ["Scenario.width (nn.width) = '50'", "not a number"]),
    (lambda: build_design(_sc(seed=-1)), ConfigError, ["Scenario.seed (seed) = -1", "integer >= 0"]),
    (lambda: build_design(_sc(seed=1.5)), ConfigError, ["Scenario.seed (seed) = 1.5", "integer >= 0"]),
    (lambda: build_design(_sc(pinv_delta=0.0)), ConfigError, ["Scenario.pinv_delta (pinv.delta) = 0.0", "regularised", "delta > 0"]),
    (lambda: build_design(_sc(pinv_mode="bogus")), ConfigError, ["Scenario.pinv_mode (pinv.mode) = 'bogus'", "regularised, exact"]),
    (lambda: build_design(_sc(centres="grid")), ConfigError, ["Scenario.centres (nn.centres) = 'grid'", "random-pm1"]),
    (lambda: build_design(_sc(centre_box=np.ones(3))), ConfigError, ["Scenario.centre_box (nn.centre_box)", "12 finite numbers"]),
    (lambda: build_design(_sc(tau_max=np.array([1.0, -1.0, 1.0]))), ConfigError, ["Scenario.tau_max (actuator.tau_max)", "None (no limit)"]),
    (lambda: build_design(_sc(nn_adapt=1)), ConfigError, ["Scenario.nn_adapt (nn.adapt) = 1", "True or False"]),
    (lambda: build_design(_sc(store_every=0)), ConfigError, ["Scenario.store_every (sim.store_every) = 0", "integer >= 1"]),
    (lambda: build_design(_sc(divergence_limit=np.inf)), ConfigError, ["Scenario.divergence_limit", "finite number > 0"]),
    (lambda: build_design(_sc(parameter_set="bogus")), ConfigError, ["Scenario.parameter_set (vessel.parameter_set)", "skjetne2005"]),
    (lambda: build_design(_sc(eta0=np.array([0.5, 9.5, 0.0873]))), ConfigError,
     ["Scenario.eta0[0] = 0.5", "outside the barrier", "|z1_x(0)| < Nb1[x] = 0.2", "(-0.2, 0.2)"]),
    (lambda: build_design(_sc(A0=SC.A0 - [0.1, 0, 0], Nb=SC.Nc1 - (SC.A0 - [0.1, 0, 0]))), ConfigError,
     ["Scenario.A0[0] (x) = 0.4", "valid: A0 >= 0.5", "Assumption 2"]),
    (lambda: build_design(_sc(eta0=np.array([0.05, NAN, 0.0]))), ConfigError, ["Scenario.eta0 (initial.eta0)", "not finite"]),
    # rbf
    (lambda: build_rbf((0, 5, 5), 2.0, "random-pm1", 0), UsageError, ["nodes = (0, 5, 5)", "integers >= 1"]),
    (lambda: build_rbf((5, 5, 5), 0.0, "random-pm1", 0), UsageError, ["width = 0.0", "finite number > 0"]),
    (lambda: build_rbf((5, 5, 5), NAN, "random-pm1", 0), UsageError, ["width = nan", "not finite"]),
    (lambda: build_rbf((5,), 2.0, "grid", 0), UsageError, ["centre kind = 'grid'", "random-pm1, corners-pm1, random-box"]),
    (lambda: build_rbf((5,), 2.0, "random-pm1", -1), UsageError, ["seed = -1", "integer >= 0"]),
    (lambda: make_centres("random-box", 10, 12, 0, -np.ones(12)), UsageError, ["box = ", "half-ranges", "> 0"]),
    (lambda: make_centres("corners-pm1", 10, 3, 0), UsageError, ["n_nodes = 10", "2^n_inputs = 8"]),
    (lambda: gaussian_basis(LAYER, ca.SX.sym("Z", 11)), UsageError, ["Z = SX 11x1", "12x1"]),
    (lambda: gaussian_basis(LAYER, Z12, width=-1.0), UsageError, ["width = -1.0", "> 0"]),
    (lambda: gaussian_basis("layer", Z12), UsageError, ["layer = 'layer'", "RBFLayer"]),
    (lambda: gaussian_basis(RBFLayer(np.full((5, 12), NAN), np.ones(5), (5,)), Z12), UsageError, ["layer.centres", "finite"]),
    (lambda: gaussian_basis(RBFLayer(np.ones((5, 12)), np.ones(5), (9,)), Z12), UsageError, ["layer.nodes = (9,)", "[1, 5]"]),
    # barrier
    (lambda: sblf_v1(X3, [0.2, -1.0, 0.7]), UsageError, ["Nb = [0.2, -1.0, 0.7]", "out of range", "> 0"]),
    (lambda: sblf_v1(X3, [0.2, 1.0]), UsageError, ["Nb has 2 entries for an argument of 3", "> 0"]),
    (lambda: sblf_scalar(X3[0], NAN), UsageError, ["Nb = nan", "> 0"]),
    (lambda: ablf_scalar(X3[0], 0.5, 0.5, p=0), UsageError, ["p = 0", "integer >= 1"]),
    (lambda: ablf_scalar(X3[0], -0.5, 0.5), UsageError, ["Na = -0.5", "> 0"]),
    (lambda: quadratic_v1([1.0, 2.0, 3.0]), UsageError, ["z1 = [1.0, 2.0, 3.0]", "column vector"]),
    # backstepping pieces
    (lambda: pinv_row(X3, "bogus", 1e-6), UsageError, ["pinv mode = 'bogus'", "exact, regularised"]),
    (lambda: pinv_row(X3, "regularised", 0.0), UsageError, ["delta = 0.0", "> 0"]),
    (lambda: alpha1_expr("bad", "printed", ca.SX.eye(3), X3, X3, ca.DM.eye(3), ca.DM(NB)), UsageError, ["law = 'bad'", "sblf-ideal"]),
    # closed loop
    (lambda: build_closed_loop("design"), UsageError, ["design = 'design'", "build_design"]),
    (lambda: saturate(X3, [1.0, 0.0, 1.0]), UsageError, ["tau_max = [1.0, 0.0, 1.0]", "3 finite numbers > 0"]),
    (lambda: saturate(X3, [1.0, 2.0]), UsageError, ["tau_max = [1.0, 2.0]", "shape (2,)", "3 finite numbers > 0"]),
    (lambda: saturate(ca.SX.sym("u", 2, 2), None), UsageError, ["tau = SX 2x2", "n x 1"]),
]


@pytest.mark.parametrize("call,exc_type,fragments", CASES, ids=[f"case{i:03d}-{c[2][0][:28]}" for i, c in enumerate(CASES)])
def test_bad_input_raises_one_line_naming_argument_and_valid_range(call, exc_type, fragments):
    with pytest.raises(exc_type) as info:
        call()
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert "valid" in msg, msg
    for frag in fragments:
        assert frag in msg, (frag, msg)


@pytest.fixture(scope="module")
def ideal_loop():
    return build_closed_loop(build_design(SC, "sblf-ideal", "printed", parametric=True))


def test_closed_loop_and_parametric_arguments(ideal_loop):
    with pytest.raises(UsageError, match=r"eta0 = \[0.0, 0.0\] has shape \(2,\); valid: 3 finite numbers"):
        ideal_loop.initial_state([0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(UsageError, match=r"W0 = nan is not finite; valid: a finite number"):
        ideal_loop.initial_state([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], W0=NAN)
    with pytest.raises(UsageError, match=r"p_value = .* has shape \(3,\); valid: 29 finite numbers in param_layout"):
        ideal_loop.design.numeric(np.zeros(3))


def _point(rng, t=0.37):
    eta_d = np.asarray(paper_reference(T_FOREIGN).function()(t)[0]).ravel()
    return t, eta_d + rng.uniform(-0.5, 0.5, 3) * NB, rng.uniform(-1.0, 1.0, 3)


def _eval(design, name, t, eta, v, W=None):
    fns = build_closed_loop(design).named_functions()
    if name in ("sblf_tau", "sblf_w_dot"):
        return np.asarray(fns[name](t, eta, v, W)).ravel()
    if name == "sblf_alpha1":
        return np.asarray(fns[name](t, eta)).ravel()
    return np.asarray(fns[name](t, eta, v)).ravel()


def _cybership_as_custom():
    """Cybership II rebuilt through custom_vessel's callables (C, D from build_cybership in the given v)."""
    def part(field):
        return lambda v: getattr(build_cybership(symbols=(ca.SX.sym("e", 3), v, ca.SX.sym("s"))), field)
    return custom_vessel(cybership_mass_matrix(), C=part("C"), D=part("D"), g=lambda eta: ca.SX.zeros(3),
                         d=lambda eta, v, t: ca.SX.zeros(3, 1), name="cybership-as-custom")


@pytest.mark.parametrize("law,variant", [("sblf-nn", "printed"), ("sblf-ideal", "corrected")])
def test_custom_vessel_and_reference_reproduce_the_default_design(law, variant, rng):
    default = build_design(SC, law, variant)
    custom = build_design(SC, law, variant, vessel=_cybership_as_custom(),
                          reference=_ref(lambda t: ca.vertcat(0.5 * ca.sin(0.5 * t), 10.0 * ca.cos(1.1 * t),
                                                              (np.pi / 2) * ca.sin(t))))
    t, eta, v = _point(rng)
    W = rng.normal(0.0, 1.0, int(default.W.shape[0]))
    for name in ("sblf_alpha1", "sblf_alpha1_dot", "sblf_tau"):
        a, b = _eval(default, name, t, eta, v, W), _eval(custom, name, t, eta, v, W)
        np.testing.assert_array_equal(b, a, err_msg=name)  # the same operations on the same numbers


def test_valid_custom_inputs_still_build_with_the_printed_alpha1(rng):
    # a diagonal vessel with numeric C, restoring force, disturbance, and a user reference (as tests/test_simulate)
    vessel = custom_vessel(np.diag([30.0, 40.0, 3.0]), C=lambda v: np.zeros((3, 3)), D=D0,
                           g=lambda eta: 0.1 * eta, d=lambda eta, v, t: ca.vertcat(ca.sin(t), 0, 0))
    ref = _ref(lambda t: ca.vertcat(0.1 * ca.sin(t), 10.0 * ca.cos(0.3 * t), 0.2 * t))
    design = build_design(SC, "sblf-ideal", "printed", vessel=vessel, reference=ref)
    t, eta, v = _point(rng)
    eta_d = np.array([0.1 * np.sin(t), 10.0 * np.cos(0.3 * t), 0.2 * t])
    eta_d_dot = np.array([0.1 * np.cos(t), -3.0 * np.sin(0.3 * t), 0.2])
    c, s = np.cos(eta[2]), np.sin(eta[2])
    J = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    z1 = eta - eta_d
    want = J.T @ (-(NB @ NB - z1 @ z1) * (SC.K1 @ z1) + eta_d_dot)  # eq. (12) as printed
    np.testing.assert_allclose(_eval(design, "sblf_alpha1", t, eta, v), want, rtol=1e-14, atol=1e-14)
    # alpha1 depends on the reference and the gains only: the same on the paper's vessel
    other = build_design(SC, "sblf-ideal", "printed", reference=ref)
    np.testing.assert_array_equal(_eval(design, "sblf_alpha1", t, eta, v), _eval(other, "sblf_alpha1", t, eta, v))


def test_replaced_scenario_with_valid_fields_equals_the_configured_one(rng):
    # what derivations/ does through Context.design: tuples for arrays, another pinv mode
    K2 = 3.0 * np.asarray(SC.K2)
    replaced = _sc(gamma=(10.0, 10.0, 10.0), K2=tuple(map(tuple, K2)), pinv_mode="exact")
    configured = resolve({"nn": {"gamma": [10.0] * 3}, "gains": {"K2": K2.tolist()}, "pinv": {"mode": "exact"}})[1]
    a, b = build_design(replaced, "sblf-nn", "printed"), build_design(configured, "sblf-nn", "printed")
    t, eta, v = _point(rng)
    W = rng.normal(0.0, 1.0, int(a.W.shape[0]))
    for name in ("sblf_tau", "sblf_w_dot"):
        np.testing.assert_array_equal(_eval(a, name, t, eta, v, W), _eval(b, name, t, eta, v, W), err_msg=name)
    # and a valid disturbance given as plain lists builds the same d as the Scenario's arrays
    dist = ([1.0, 2.0, 0.5], [0.3, 0.0, 1.0], [0.0, np.pi / 2, 0.0])
    vs = build_cybership(disturbance=dist)
    f = ca.Function("d", [vs.t], [vs.d])
    np.testing.assert_allclose(np.asarray(f(2.0)).ravel(), [np.sin(0.6), 2.0, 0.5 * np.sin(2.0)], rtol=1e-15)
