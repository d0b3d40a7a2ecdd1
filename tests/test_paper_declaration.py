"""The paper's design through the generic derivation is bitwise the pre-issue-12 paper-specific derivation.

``tests/legacy/paper_backstepping.py`` is a frozen copy of the old ``build_design``. Equality is checked on the
C code CasADi generates for every expression (the same code means the same operations in the same order, so
the same doubles on any machine), for every law and variant, numeric and parametric, and for the literal
reading of eq. (20) and a custom vessel.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from sblf_tools.design.closed_loop import build_closed_loop
from sblf_tools.paper.config import resolve
from sblf_tools.paper.design import build_design
from tests.legacy import paper_backstepping as legacy

FIELDS = ("z1", "alpha1", "alpha1_dot", "z2", "V1", "V2", "f_model", "Z", "S", "nn_out", "pinv", "tau", "W_dot",
          "Nb_expr")


def _code(design) -> str:
    ins = [design.t, design.eta, design.v, design.W] + ([design.p] if design.is_parametric else [])
    outs = [ca.SX(getattr(design, f)) for f in FIELDS] + [design.extras["coupling"]]
    if "tau_of_nn" in design.extras:
        ins.append(design.extras["nn_sym"])
        outs.append(design.extras["tau_of_nn"])
    return ca.Function("all", ins, outs).serialize()


@pytest.fixture(scope="module")
def scenario():
    return resolve(None)[1]


@pytest.mark.parametrize("law", ["sblf-nn", "sblf-ideal", "quad-nn", "quad-ideal"])
@pytest.mark.parametrize("variant", ["printed", "minimal", "corrected"])
@pytest.mark.parametrize("parametric", [False, True])
def test_declared_paper_design_is_bitwise_the_legacy_one(scenario, law, variant, parametric):
    new = build_design(scenario, law, variant, parametric=parametric)
    old = legacy.build_design(scenario, law, variant, parametric=parametric)
    assert _code(new) == _code(old)
    assert np.array_equal(new.p_value, old.p_value)
    assert new.rbf is None and old.rbf is None or np.array_equal(new.rbf.centres, old.rbf.centres)


def test_literal_eq20_and_custom_vessel_are_bitwise_the_legacy_ones(scenario):
    from sblf_tools.model.vessel import build_cybership
    from sblf_tools.paper.design import Interpretation

    ves = build_cybership("m23-1.0115", disturbance=((0.1, 0.2, 0.0), (0.5, 1.0, 2.0), (0.0, 0.3, 1.0)))
    new = build_design(scenario, "sblf-nn", "printed", vessel=ves, interpretation=Interpretation("psi"))
    old = legacy.build_design(scenario, "sblf-nn", "printed", vessel=ves, interpretation=legacy.Interpretation("psi"))
    assert _code(new) == _code(old)


def test_closed_loop_of_the_declared_paper_design_matches_the_legacy_loop(scenario):
    """The closed-loop right-hand side and monitor (what every simulator integrates) are the same code."""
    sc = dataclasses.replace(scenario, tau_max=np.array([2.0, 2.0, 1.5]))
    new = build_closed_loop(build_design(sc, "sblf-nn", "corrected"))
    old_design = legacy.build_design(sc, "sblf-nn", "corrected")
    x_old = ca.vertcat(old_design.eta, old_design.v, old_design.W)
    from sblf_tools.design.closed_loop import saturate

    tau_app = saturate(old_design.tau, old_design.tau_max)
    xdot_old = ca.vertcat(old_design.vessel.eta_dot(), old_design.vessel.v_dot(tau_app), old_design.W_dot)
    ratio_old = ca.fabs(old_design.z1) / old_design.Nb_expr
    f_new = ca.Function("f", [new.design.t, new.x], [new.x_dot, new.design.ratio]).serialize()
    f_old = ca.Function("f", [old_design.t, x_old], [xdot_old, ratio_old]).serialize()
    assert f_new == f_old


@pytest.mark.parametrize("law", ["sblf-nn", "sblf-ideal", "quad-nn", "quad-ideal"])
@pytest.mark.parametrize("variant", ["printed", "minimal", "corrected"])
def test_closed_loop_rhs_is_instruction_for_instruction_the_legacy_one(scenario, law, variant):
    """What code generation turns into C: the closed loop x_dot = [J v; M^-1 (tau - forces); W_dot] of the declared
    paper design serialises to the same string as the legacy one (the same instructions in the same order)."""
    new = build_closed_loop(build_design(scenario, law, variant))
    old = legacy.build_design(scenario, law, variant)
    x_old = ca.vertcat(old.eta, old.v, old.W)
    xdot_old = ca.vertcat(old.vessel.eta_dot(), old.vessel.v_dot(old.tau), old.W_dot)
    f_old = ca.Function("sblf_closed_loop_rhs", [old.t, x_old], [xdot_old], ["t", "x"], ["x_dot"])
    assert new.rhs.serialize() == f_old.serialize()
