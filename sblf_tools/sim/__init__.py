"""Simulation: the fixed-step simulator (CasADi backend), run metrics, verdict classes, and the error-controlled
reference integrator with its right-hand side."""

from __future__ import annotations

from .reference_integrator import ReferenceOptions, integrate_reference
from .simulate import CasadiBackend, SimulationResult, simulate, step_function
from .verdict import apply_verdict, classify, combine_with_recheck

__all__ = ["simulate", "step_function", "CasadiBackend", "SimulationResult", "classify", "combine_with_recheck", "apply_verdict", "integrate_reference", "ReferenceOptions"]
