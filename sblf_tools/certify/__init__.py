"""Certificates of the closed loop: sublevel sets of the Lyapunov function, decided by interval branch and bound.

``sblf certify`` proves, for every initial state of a set, every admissible disturbance and every time, that
{V <= V_bar} is invariant (so the output constraints hold), the ultimate level it converges to, and certified
bounds on z1, eta and the commanded torque; a second method (closed-loop runs from the set) checks each bound.
"""

from .certificate import certify_model_based, level_box, z1_bound_of_level
from .intervals import IntervalArithmetic, Iv, evaluate
from .period import reference_period
from .problem import CertificateFunctions, Layout, certificate_functions
from .run import certificate_markdown, certify_prepared, write_certificate
from .search import Band, Budget, certified_max, prove_negative
from .sets import CertifySet, resolve_set

__all__ = ["certify_model_based", "level_box", "z1_bound_of_level", "IntervalArithmetic", "Iv", "evaluate",
           "reference_period", "CertificateFunctions", "Layout", "certificate_functions", "certificate_markdown",
           "certify_prepared", "write_certificate", "Band", "Budget", "certified_max", "prove_negative",
           "CertifySet", "resolve_set"]
