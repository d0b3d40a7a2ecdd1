"""The ``sblf`` command: every subcommand's argument parsing and handler (the only package that imports this one).

Entry point: :func:`main` (``sblf = "sblf_tools.cli:main"``).
"""

from __future__ import annotations

from .commands import build_parser, main

__all__ = ["main", "build_parser"]
