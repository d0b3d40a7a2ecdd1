"""The paper scenario, from a configuration to a closed loop (what ``sblf simulate`` runs first)."""

from __future__ import annotations

from ..design.closed_loop import build_closed_loop
from ..design.prepared import Prepared
from ..util import interrupt
from ..util.errors import ConfigError
from .config import LAWS, VARIANTS, resolve
from .design import build_design

__all__ = ["prepare"]


def prepare(user_config: dict | None = None, law: str = "sblf-nn", variant: str = "printed",
            overrides: dict | None = None, parametric: bool = False) -> Prepared:
    """Validate the configuration (before any heavy work) and build the closed loop.

    ``parametric=True`` keeps gains, barrier, NN rates and widths as runtime inputs p (one compiled
    library then serves a whole parameter sweep).
    """
    if law not in LAWS:
        raise ConfigError(f"law = {law!r} is not valid; valid: {', '.join(LAWS)}")
    if variant not in VARIANTS:
        raise ConfigError(f"variant = {variant!r} is not valid; valid: {', '.join(VARIANTS)}")
    config, scenario = resolve(user_config, overrides)
    with interrupt.watched():  # CasADi's overload dispatch swallows a KeyboardInterrupt now and then
        loop = build_closed_loop(build_design(scenario, law, variant, parametric=parametric))
        interrupt.check()
    return Prepared(config, scenario, law, variant, loop)
