"""Verification engine: claims about a derivation, checked by sampling, adversarial search and simulation.

A :class:`Claim` states ``lhs = rhs`` (kind ``identity``) or ``lhs <= rhs`` (kind ``inequality``) for
every point of a :class:`Domain`; both sides are CasADi SX expressions built from sblf_tools' own
objects (never retyped). The verifier tries three independent ways to break it:

1. **sampling** -- scrambled Sobol points (``scipy.stats.qmc``) over the domain's typical box, extra
   *shells* where trouble lives (next to a barrier, next to a singular point, large magnitudes), and
   *pinned* special points (e.g. ``z2 = 0`` exactly, a set of measure zero that sampling never hits);
   all evaluated at once through ``Function.map`` (threads).
2. **optimizer** -- CasADi ``nlpsol``/IPOPT maximises the violation relative to the tolerance,
   ``(lhs - rhs)/tol`` for ``<=`` and ``+-(lhs - rhs)/tol`` for ``=``, inside the bounds, multistart from
   the worst samples.
3. **trajectory** -- along a simulated closed loop (the package's simulator, CasADi backend) the claim is
   evaluated at every stored state, and for Lyapunov-derivative claims the symbolic ``V_dot`` is compared
   with a finite difference of ``V(t)``.

Tolerance: a residual counts as a violation when it exceeds ``atol + rtol * scale``, ``scale`` =
``|lhs| + |rhs|`` elementwise unless the claim gives its own magnitude (e.g. the sum of the absolute
values of the terms that cancel). Both numbers are written to the output.

Beyond double precision: barrier-near points in gap coordinates (``g = 1 - r^2`` down to the domain's stated
gap, e.g. 1e-300) are evaluated in ball arithmetic (python-flint ``arb``) on the claim's own instruction list
(:mod:`.tape`, :mod:`.balls`, :mod:`.precise`).

Three verdicts (:mod:`.tiers`): ``refuted`` -- a counterexample that survives re-evaluation in >= 128-bit ball
arithmetic (the point, both sides, the violation, the method that found it, the re-evaluation, and whether
the violation survives a 1e-7 relative perturbation: ``open`` set, or ``isolated`` = measure zero);
``proved`` -- a certificate covers the whole stated domain (:mod:`.exact`: the residual is identically zero,
GF(p) evaluation with a Schwartz-Zippel bound; :mod:`.proof`: ball-arithmetic branch and bound);
``not-refuted`` -- neither, with the evidence (smallest margin and where, samples per region, optimizer
outcomes, the certified fraction) and its weaknesses.

Claims files are Python modules that define ``claims(ctx) -> list`` (or a module-level ``CLAIMS`` list);
``derivations/`` next to the package is the worked example and the default set.


The engine is split by responsibility into the modules of this package; the public API is re-exported here.
"""

from __future__ import annotations

from ..util.errors import ClaimError, ClaimsFileError
from .chains import Chain, Link
from .claims import Along, Claim, TrajectoryClaim, barrier_measure
from .context import (
    Context,
    Settings,
    augmented_v2,
    derivative_magnitude,
    nn_error,
    time_derivative,
    tracking_domain,
    weight_blocks,
)
from .domains import Band, Domain, Pin, Shell, Var, magnitude_band, near_bound, near_zero
from .engine import preflight, verify_claim, verify_claims
from .loading import default_claim_files, default_claims_dir, load_claims_file, select_claims
from .markdown import write_markdown
from .output import write_json
from .results import ClaimResult
from .run import run_verify

__all__ = [
    "ClaimError",
    "ClaimsFileError",
    "Var",
    "Band",
    "near_bound",
    "near_zero",
    "magnitude_band",
    "Shell",
    "Pin",
    "Domain",
    "Along",
    "Claim",
    "TrajectoryClaim",
    "Chain",
    "Link",
    "barrier_measure",
    "Settings",
    "Context",
    "tracking_domain",
    "time_derivative",
    "derivative_magnitude",
    "weight_blocks",
    "augmented_v2",
    "nn_error",
    "ClaimResult",
    "verify_claim",
    "verify_claims",
    "load_claims_file",
    "default_claims_dir",
    "default_claim_files",
    "select_claims",
    "preflight",
    "write_json",
    "write_markdown",
    "run_verify",
]
