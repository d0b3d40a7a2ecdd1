"""The one exception type of bad input that is not a configuration value (exit code 2, no traceback)."""

from __future__ import annotations

__all__ = ["UsageError"]


class UsageError(ValueError):
    """Bad command-line or API input: an argument, a path, a file (one line naming it and what is valid)."""
