"""The paper's design (Zhao, He, Ge 2014) as a declaration: Cybership II (eq. (1)), reference (35), the SBLF (8)
on |z1_i| < Nb1_i = Nc1_i - A0_i, and the laws (18) and (20)-(21), in three variants.

Variants
--------
``printed``   the equations as printed: alpha1 (12) with the scalar factor Nb^T Nb - z1^T z1, and the coupling
              term of (18)/(20) as sum_i I_i J^T z1 / (Nb_i^2 - z1_i^2) = Lambda^-1 J^T z1 (both declared as
              hand-written overrides, which the generated claims check). Where the print is an evident typo
              we follow the evident intent and make the literal reading selectable (``Interpretation``).
``minimal``   the printed alpha1 (12) (stabilising for diagonal K1, with V1_dot <= -z1^T K1 z1 + coupling)
              with the derived coupling term J^T Lambda^-1 z1.
``corrected`` nothing hand-written: the generic derivation's alpha1 with the per-axis factor
              Lambda = diag(Nb_i^2 - z1_i^2) and the coupling J^T Lambda^-1 z1, which make the printed
              Lyapunov identities true (derivations/).
The quadratic laws (``quad-*``) are textbook (alpha1 = J^T(-K1 z1 + eta_d_dot), coupling J^T z1); the variants
coincide for them.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..design.declaration import Declaration, Law, Network, Simulation
from ..model.barrier import barrier_gap
from ..model.constraint import symmetric
from ..model.reference import Reference, paper_reference
from ..model.vessel import Vessel, build_cybership, vessel_plant
from ..util.errors import UsageError
from ..util.validation import show
from .checks import check_law, check_variant
from .config import Scenario

__all__ = ["paper_declaration", "alpha1_expr", "coupling_expr", "NAME"]

NAME = "zhao-he-ge-2014"


def alpha1_expr(law: str, variant: str, J, z1, eta_d_dot, K1, Nb) -> ca.SX:
    """Virtual control alpha1, eq. (12), per law and variant."""
    check_law(law)
    check_variant(variant)
    if law.startswith("quad"):
        return J.T @ (-K1 @ z1 + eta_d_dot)
    if variant in ("printed", "minimal"):
        # eq. (12): alpha1 = J^T [-(Nb^T Nb - z1^T z1) K1 z1 + eta_d_dot]
        factor = ca.dot(Nb, Nb) - ca.dot(z1, z1)
        return J.T @ (-factor * (K1 @ z1) + eta_d_dot)
    lam = barrier_gap(z1, Nb)
    return J.T @ (-lam * (K1 @ z1) + eta_d_dot)


def coupling_expr(law: str, variant: str, J, z1, Nb) -> ca.SX:
    """The term of (18)/(20) that cancels the z1-z2 coupling of (13) (enters tau with a minus sign)."""
    check_law(law)
    check_variant(variant)
    if law.startswith("quad"):
        return J.T @ z1
    lam = barrier_gap(z1, Nb)
    if variant == "printed":
        # eq. (18): sum_i I_i J^T z1 / (Nb_i^2 - z1_i^2) = Lambda^-1 J^T z1
        return (J.T @ z1) / lam
    return J.T @ (z1 / lam)


def literal_psi_denominator(z1, Nb) -> ca.SX:
    """The denominators of eq. (20)'s extra term as printed: the y term reads N_b1^T I_psi N_b1 - z1^T I_y z1
    (``interpretation.eq20_y_denominator = "psi"``); the x and psi terms are Nb_i^2 - z1_i^2."""
    den = barrier_gap(z1, Nb)
    return ca.vertcat(den[0], Nb[2] ** 2 - z1[1] ** 2, den[2])


def build_vessel(scenario) -> Vessel:
    """The vessel a :class:`~sblf_tools.paper.config.Scenario` describes."""
    if not isinstance(scenario, Scenario):
        raise UsageError(f"scenario = {show(scenario)} is not a Scenario; valid: a sblf_tools.paper.config.Scenario")
    disturbance = None
    if scenario.disturbance_model == "sinusoid":
        disturbance = (
            scenario.disturbance_amplitude,
            scenario.disturbance_frequency,
            scenario.disturbance_phase,
        )
    return build_cybership(scenario.parameter_set, disturbance)


def paper_declaration(scenario, law: str = "sblf-nn", variant: str = "corrected", vessel=None,
                      reference: Reference | None = None, interpretation=None) -> Declaration:
    """The declaration of ``law``/``variant`` for a validated ``scenario`` (config.Scenario).

    ``vessel``: a custom Vessel (default: Cybership II of the scenario); ``reference``: a custom eta_d(t)
    (default eq. (35)), re-expressed in the vessel's t.
    """
    vessel = vessel if vessel is not None else build_vessel(scenario)
    plant = vessel_plant(vessel)
    t = plant.t
    if reference is None:
        reference = paper_reference(t)
    elif not ca.is_equal(reference.t, t):
        reference = Reference(reference.name, t, *[ca.substitute(e, reference.t, t)
                                                   for e in (reference.eta_d, reference.eta_d_dot, reference.eta_d_ddot)])
    barrier = "quadratic" if law.startswith("quad") else "sblf"
    hand_alpha1 = barrier == "sblf" and variant in ("printed", "minimal")

    def printed_alpha1(ctx):  # eq. (12) as printed: scalar factor Nb^T Nb - z1^T z1
        return alpha1_expr(law, variant, ctx.J, ctx.z1, ctx.eta_d_dot, ctx.K1, ctx.Nb)

    def printed_coupling(ctx):  # eq. (18) as printed: Lambda^-1 J^T z1
        return coupling_expr(law, variant, ctx.J, ctx.z1, ctx.Nb)

    reading = interpretation.eq20_y_denominator if interpretation is not None else scenario.eq20_y_denominator
    network = None
    if law.endswith("-nn"):
        network = Network(nodes=tuple(scenario.nodes), width=float(scenario.width), gamma=tuple(scenario.gamma),
                          sigma=tuple(scenario.sigma), centres=scenario.centres,
                          centre_box=None if scenario.centre_box is None else tuple(scenario.centre_box),
                          seed=int(scenario.seed), W0=float(scenario.W0), adapt=bool(scenario.nn_adapt))
    rule = Law(
        kind="adaptive-rbf" if network is not None else "model-based",
        K1=np.asarray(scenario.K1, dtype=float),
        K2=np.asarray(scenario.K2, dtype=float),
        network=network,
        alpha1=printed_alpha1 if hand_alpha1 else None,
        coupling=printed_coupling if barrier == "sblf" and variant == "printed" else None,
        eq20_term=network is not None and barrier == "sblf",
        eq20_denominator=literal_psi_denominator if reading == "psi" else None,
        pinv_mode=scenario.pinv_mode,
        pinv_delta=float(scenario.pinv_delta),
    )
    sim = Simulation(t_final=float(scenario.t_final), dt=float(scenario.dt), eta0=tuple(scenario.eta0),
                     v0=tuple(scenario.v0), method=scenario.method, store_every=int(scenario.store_every),
                     divergence_limit=float(scenario.divergence_limit), seed=int(scenario.seed),
                     tau_max=None if scenario.tau_max is None else tuple(scenario.tau_max))
    return Declaration(name=NAME, plant=plant, reference=reference, constraint=symmetric(scenario.Nb),
                       barrier=barrier, law=rule, sim=sim, variant=variant, info={"law": law},
                       description="Zhao, He, Ge, IEEE TCST 2014: Cybership II with the SBLF (8), laws (18), (20)-(21)",
                       source="Zhao, He, Ge, Adaptive Neural Network Control of a Fully Actuated Marine Surface "
                              "Vessel With Multiple Output Constraints, IEEE TCST 22(4), 2014")
