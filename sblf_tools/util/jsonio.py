"""Strict JSON out: no NaN or Infinity anywhere (RFC 8259), written atomically.

A non-finite number becomes ``null``, and its place and value are listed under the top-level key
``nonfinite`` (``{"metrics.max_ratio[1]": "nan"}``), so that a reader sees why it is missing.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["strict", "dumps_strict"]


def strict(obj: Any, path: str = "", found: dict[str, str] | None = None) -> Any:
    """``obj`` with numpy scalars/arrays turned into Python values and non-finite floats into None.

    ``found`` (if given) collects ``{path: "nan" | "inf" | "-inf"}`` of every replaced number.
    """
    if isinstance(obj, dict):
        return {k: strict(v, f"{path}.{k}" if path else str(k), found) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v, f"{path}[{i}]", found) for i, v in enumerate(obj)]
    if isinstance(obj, np.ndarray):
        return strict(obj.tolist(), path, found)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        if math.isfinite(value):
            return value
        if found is not None:
            found[path] = "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        return None
    return obj


def dumps_strict(payload: dict, indent: int | None = 2) -> str:
    """JSON text of ``payload`` with every non-finite number replaced (and listed under ``nonfinite``)."""
    found: dict[str, str] = {}
    clean = strict(payload, "", found)
    if found:
        clean = dict(clean)
        clean["nonfinite"] = {**clean.get("nonfinite", {}), **found}
    return json.dumps(clean, indent=indent, allow_nan=False) + "\n"


