"""Reports: the paper's (``sblf reproduce``: runs, studies, verification, figures, report.md) and a declared
design's (``sblf report --design``)."""

from __future__ import annotations

from .paper import reproduce
from .specs import RunSpec, default_runs

__all__ = ["reproduce", "RunSpec", "default_runs"]
