"""Studies over many runs: parameter sweeps (also of declared designs), Monte Carlo robustness, learning
diagnostics, the report's cross-checks (dt and actuator studies), distributed execution."""

from __future__ import annotations

from .cross_checks import actuator_study, barrier_study, cross_check_kept
from .learning import diagnose_run
from .montecarlo import Study, run_montecarlo, wilson_interval
from .sweep import run_sweep

__all__ = ["run_sweep", "Study", "run_montecarlo", "wilson_interval", "diagnose_run", "barrier_study", "actuator_study", "cross_check_kept"]
