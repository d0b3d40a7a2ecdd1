"""The machine a benchmark ran on (shared by the benchmark scripts; run them as scripts)."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np

from sblf_tools import codegen

__all__ = ["machine_info"]


def machine_info() -> dict:
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import casadi
    import scipy

    cc = codegen.find_compiler()
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "casadi": casadi.__version__,
        "compiler": cc.version if cc else None,
        "load_average_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }
