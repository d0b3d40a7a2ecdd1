"""The paper (Zhao, He, Ge, IEEE TCST 2014) as one declaration among others: its scenario and configuration
(Section IV), its checks, its declaration (eqs. (12), (18), (20) as printed and corrected), its runtime parameter
layout, and :func:`prepare`."""

from __future__ import annotations

from .config import LAWS, SCENARIOS, VARIANTS, Scenario, default_config, resolve, scenario_from_config, scenario_overlay
from .declaration import build_vessel, paper_declaration
from .design import PARAM_LAYOUT, Interpretation, build_design, param_values
from .preparation import prepare

__all__ = ["Scenario", "default_config", "resolve", "scenario_from_config", "scenario_overlay", "LAWS", "VARIANTS", "SCENARIOS", "paper_declaration", "build_vessel", "Interpretation", "build_design", "PARAM_LAYOUT", "param_values", "prepare"]
