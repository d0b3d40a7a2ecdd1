"""From a declaration to a closed loop: the declaration format, the generic backstepping derivation (eqs.
(10)-(21) generalised), the closed loop (nominal and uncertain), declared designs loaded from files."""

from __future__ import annotations

from .closed_loop import ClosedLoop, build_closed_loop, saturate
from .declaration import Declaration, Law, Network, Simulation, load_declaration
from .declared import declared_design, declared_scenario, prepare_declared
from .derive import Design, alpha1_dot_expr, derive, param_layout, param_symbols, pinv_exact, pinv_row
from .prepared import Prepared

__all__ = ["Declaration", "Law", "Network", "Simulation", "load_declaration", "Design", "derive", "alpha1_dot_expr", "pinv_row", "pinv_exact", "param_layout", "param_symbols", "ClosedLoop", "build_closed_loop", "saturate", "Prepared", "prepare_declared", "declared_scenario", "declared_design"]
