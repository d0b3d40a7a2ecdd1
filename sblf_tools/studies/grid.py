"""A sweep's grid on the command line: ``--param KEY=V1,V2,...`` parsed, values typed."""

from __future__ import annotations

from typing import Any

from ..util.errors import ConfigError

__all__ = ["parse_param_values"]


def _parse_value(text: str) -> Any:
    text = text.strip()
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    return text


def parse_param_values(spec: str) -> tuple[str, list]:
    """``"KEY=V1,V2"`` -> (KEY, [V1, V2]): no empty or repeated items, at least one value."""
    if "=" not in spec:
        raise ConfigError(f"--param {spec!r}: expected KEY=V1,V2,... (e.g. nn.gamma=0.01,0.1)")
    key, values = spec.split("=", 1)
    key = key.strip()
    items = values.split(",")
    empty = [i + 1 for i, v in enumerate(items) if not v.strip()]
    if empty and values.strip():
        raise ConfigError(f"--param {spec!r}: empty value at position {empty[0]}; valid: KEY=V1,V2,... with "
                          f"no empty item")
    vals = [_parse_value(v) for v in items if v.strip()]
    if not vals:
        raise ConfigError(f"--param {spec!r}: no values given; valid: KEY=V1,V2,...")
    repeated = sorted({repr(v) for v in vals if vals.count(v) > 1})
    if repeated:
        raise ConfigError(f"--param {spec!r}: value {repeated[0]} given twice; valid: distinct values")
    return key, vals
