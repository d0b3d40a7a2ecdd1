"""A design ready to run: its configuration record, scenario (numbers), law, variant and closed loop."""

from __future__ import annotations

from dataclasses import dataclass

from .closed_loop import ClosedLoop

__all__ = ["Prepared"]


@dataclass
class Prepared:
    config: dict
    scenario: object  # paper.config.Scenario or design.declared.DeclaredScenario (eta0, v0, W0, dt, ...)
    law: str
    variant: str
    loop: ClosedLoop

    def x0(self):
        sc = self.scenario
        return self.loop.initial_state(sc.eta0, sc.v0, sc.W0)
