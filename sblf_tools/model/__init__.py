"""The mathematical objects of a design problem: plants (the Cybership II vessel, a two-link manipulator, any
declared plant), references, output constraints, barrier functions, RBF networks, and the uncertainty of a
robustness study."""

from __future__ import annotations

from .barrier import ablf_scalar, barrier_terms, quadratic_v1, sblf_scalar, sblf_v1
from .constraint import Constraint, asymmetric, symmetric, time_varying
from .plant import Plant, check_plant
from .rbf import RBFLayer, build_rbf, gaussian_basis
from .reference import Reference, paper_reference, reference_from_expr
from .vessel import AXES, CYBERSHIP_II, Vessel, build_cybership, custom_vessel, rotation, vessel_plant

__all__ = ["Plant", "check_plant", "AXES", "Vessel", "build_cybership", "custom_vessel", "vessel_plant", "rotation", "CYBERSHIP_II", "Reference", "paper_reference", "reference_from_expr", "Constraint", "symmetric", "asymmetric", "time_varying", "barrier_terms", "sblf_scalar", "ablf_scalar", "sblf_v1", "quadratic_v1", "RBFLayer", "build_rbf", "gaussian_basis"]
