"""The paper's design: :func:`build_design` (eqs. (11)-(21)) = the paper's declaration through the generic
:func:`~sblf_tools.design.derive.derive`, its reading decisions (:class:`Interpretation`) and its runtime
parameter layout (:data:`PARAM_LAYOUT`, :func:`param_values`).

The paper's laws are ``sblf-ideal`` (18), ``sblf-nn`` (20)-(21), and ``quad-ideal`` / ``quad-nn`` re-derived
for V1 = 1/2 z1^T z1 (the paper's "without constraints"); its variants ``printed``, ``minimal`` and
``corrected`` are described in :mod:`sblf_tools.paper.declaration`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..design.derive import Design, derive
from ..model.reference import Reference, check_reference
from ..model.vessel import Vessel, check_vessel
from ..util.errors import UsageError
from ..util.validation import check_choice, show
from .checks import check_law, check_reference_start, check_scenario, check_variant
from .config import Scenario
from .declaration import paper_declaration

__all__ = ["Interpretation", "build_design", "PARAM_LAYOUT", "param_values"]


@dataclass(frozen=True)
class Interpretation:
    """Decisions on the printed text that a user may want to flip.

    eq20_y_denominator : "y" (default) or "psi". The second (z2^T)^dagger term of (20) prints
        N_b1^T I_psi N_b1 - z1^T I_y z1 in its denominator; the other two terms and (24) use the
        same axis throughout, so we read I_y. "psi" keeps the literal print.
    """

    eq20_y_denominator: str = "y"


# Runtime parameter vector p of the paper's design (order fixed; matrices column-major as CasADi reshapes): a
# compiled library with p as an input serves every gain/barrier/NN-rate setting without recompiling.
PARAM_LAYOUT: tuple[tuple[str, tuple[int, int]], ...] = (
    ("Nb", (3, 1)),
    ("K1", (3, 3)),
    ("K2", (3, 3)),
    ("gamma", (3, 1)),
    ("sigma", (3, 1)),
    ("width", (1, 1)),
    ("pinv_delta", (1, 1)),
)


def param_values(scenario: Scenario) -> np.ndarray:
    """The numeric p of the paper's ``scenario`` in PARAM_LAYOUT order (the NN numbers also for the ideal laws,
    so that one sweep library serves both)."""
    parts = {
        "Nb": scenario.Nb,
        "K1": np.asarray(scenario.K1).flatten(order="F"),
        "K2": np.asarray(scenario.K2).flatten(order="F"),
        "gamma": scenario.gamma,
        "sigma": scenario.sigma,
        "width": [scenario.width],
        "pinv_delta": [scenario.pinv_delta],
    }
    return np.concatenate([np.asarray(parts[name], dtype=float).ravel() for name, _ in PARAM_LAYOUT])


def build_design(
    scenario: Scenario,
    law: str = "sblf-nn",
    variant: str = "printed",
    vessel: Vessel | None = None,
    reference: Reference | None = None,
    interpretation: Interpretation | None = None,
    parametric: bool = False,
) -> Design:
    """The paper's design ``law``/``variant`` for ``scenario`` (eqs. (11)-(21)): its declaration
    (:func:`sblf_tools.paper.paper_declaration`) through the generic :func:`derive`.

    ``parametric=False`` (default) substitutes the scenario's numbers, so every expression depends
    on t, eta, v, W only; ``parametric=True`` keeps p free (``Design.p``, value ``Design.p_value``).
    """
    # Every argument is checked before any symbolic work (api_checks: one-line errors naming the argument).
    check_scenario(scenario, paper_reference=reference is None)
    check_law(law)
    check_variant(variant)
    if not isinstance(parametric, bool):
        raise UsageError(f"parametric = {show(parametric)} is not valid; valid: True or False")
    if interpretation is None:
        interpretation = Interpretation(eq20_y_denominator=scenario.eq20_y_denominator)
    elif not isinstance(interpretation, Interpretation):
        raise UsageError(f"interpretation = {show(interpretation)} is not valid; valid: None or an Interpretation")
    check_choice(interpretation.eq20_y_denominator, "interpretation.eq20_y_denominator", ("y", "psi"))
    if vessel is not None:
        check_vessel(vessel)
    if reference is not None:
        check_reference(reference)
        check_reference_start(scenario, reference)
    decl = paper_declaration(scenario, law, variant, vessel=vessel, reference=reference,
                             interpretation=interpretation)
    return derive(decl, parametric=parametric, law_name=law, variant=variant, interpretation=interpretation,
                  layout=PARAM_LAYOUT, p_value=param_values(scenario))
