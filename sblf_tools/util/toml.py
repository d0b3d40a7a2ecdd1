"""Nested configuration tables: TOML in and out, and a checked merge of a user's table into defaults."""

from __future__ import annotations

import copy
import math
from typing import Any, Mapping

import numpy as np

from .errors import ConfigError

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["merge_tables", "load_toml", "dump_toml"]


def merge_tables(base: dict, user: Mapping, path: str = "") -> dict:
    out = copy.deepcopy(base)
    for key, value in user.items():
        dotted = f"{path}{key}"
        if key not in base:
            valid = ", ".join(sorted(base))
            raise ConfigError(f"unknown key '{dotted}'; valid keys here: {valid}")
        if isinstance(base[key], dict):
            if not isinstance(value, Mapping):
                raise ConfigError(f"'{dotted}' must be a table, got {value!r}")
            out[key] = merge_tables(base[key], value, dotted + ".")
        else:
            if isinstance(value, Mapping):
                raise ConfigError(f"'{dotted}' must be a value, not a table")
            out[key] = copy.deepcopy(value)
    return out


def load_toml(path: str) -> dict:
    """Read a TOML configuration file (errors name the file and the position)."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}; valid: a TOML file (see `sblf config show`)") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {path} is a directory; valid: a TOML file (see `sblf config show`)") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {path} is not UTF-8 text (byte {exc.start}); valid: a UTF-8 TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"config file {path} cannot be read ({exc.strerror or exc}); valid: a readable TOML file") from None


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf") if not math.isnan(value) else "nan"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, np.ndarray):
        return _toml_value(value.tolist())
    raise TypeError(f"cannot write {value!r} as TOML")


def dump_toml(cfg: Mapping, comments: bool = True) -> str:
    """Write a nested configuration as TOML that :func:`load_toml` reads back unchanged."""
    lines: list[str] = []
    if comments:
        lines.append("# sblf_tools scenario; defaults = Zhao, He, Ge (2014), Section IV. Edit a copy.")
    for key, value in cfg.items():
        if not isinstance(value, Mapping):
            lines.append(f"{key} = {_toml_value(value)}")
    for key, value in cfg.items():
        if isinstance(value, Mapping):
            lines.append("")
            lines.append(f"[{key}]")
            for sub, subval in value.items():
                lines.append(f"{sub} = {_toml_value(subval)}")
    return "\n".join(lines) + "\n"
