"""Every exception class of sblf_tools, in one place.

Bad input is a ValueError: :class:`UsageError` (an argument, a path, a file) or :class:`ConfigError` (a
configuration value); the ``sblf`` command reports both in one line with exit code 2. Internal control-flow
exceptions that never leave their module (``verify.exact``'s resampling signals, ``codegen.process``'s
SIGTERM exit) stay private there.
"""

from __future__ import annotations

__all__ = [
    "UsageError",
    "ConfigError",
    "DeclarationError",
    "CacheError",
    "CompileError",
    "CompilerNotFound",
    "ClaimError",
    "ClaimsFileError",
    "NotExact",
    "UnsupportedOp",
]


class UsageError(ValueError):
    """Bad command-line or API input: an argument, a path, a file (one line naming it and what is valid)."""


class ConfigError(ValueError):
    """A configuration value outside its valid range (message names key, value, range)."""


class DeclarationError(UsageError):
    """A design declaration that cannot be used (message names the field)."""


class CacheError(UsageError, RuntimeError):
    """The cache directory cannot be used (a file, not writable, or a build could not be published).

    A :class:`~sblf_tools.util.errors.UsageError` (the ``sblf`` command reports it in one line, exit code 2)
    and, as before, a RuntimeError.
    """


class CompileError(RuntimeError):
    """The C compiler rejected a generated file (the message carries the command and its output)."""


class CompilerNotFound(RuntimeError):
    """No working C compiler (``$CC``, else ``cc``)."""


class ClaimError(ConfigError):
    """A claim that cannot be verified as stated (message names the claim)."""


class ClaimsFileError(ClaimError):
    """A claims file that cannot be loaded (message names the file and, where known, the claim)."""


class NotExact(Exception):
    """The tape has no exact replay (an operation or constant outside the rational/atom model)."""


class UnsupportedOp(Exception):
    """The graph uses an operation the arithmetic (or the tape) does not provide."""
