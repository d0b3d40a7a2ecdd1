"""Layer 0, beneath everything: exception classes, argument validation, atomic writers, strict JSON, TOML tables,
signal handling, provenance, output directories."""

from __future__ import annotations

from .atomic import atomic_open, copy_atomic, save_npz_atomic, write_bytes_atomic, write_json_atomic, write_text_atomic
from .errors import (
    CacheError,
    ClaimError,
    ClaimsFileError,
    CompileError,
    CompilerNotFound,
    ConfigError,
    DeclarationError,
    NotExact,
    UnsupportedOp,
    UsageError,
)
from .toml import dump_toml, load_toml, merge_tables

__all__ = ["UsageError", "ConfigError", "DeclarationError", "CacheError", "CompileError", "CompilerNotFound", "ClaimError", "ClaimsFileError", "NotExact", "UnsupportedOp", "atomic_open", "write_text_atomic", "write_bytes_atomic", "write_json_atomic", "save_npz_atomic", "copy_atomic", "load_toml", "dump_toml", "merge_tables"]
